"""`negobs ride evaluate`: a ride's decisions against the synthetic ride's exact truth.

Reads the ride folder's ``truth.json`` (written by `negobs synth ride`) and the ride's
``timeline.jsonl``; never imports the generator. Per obstacle: the true distance at the
first shown WARN/STOP of its approach (within ``warn_m + match_margin_m``) and whether it
was *late* (no warning before the obstacle came within ``stop_m``); GO frames whose allowed
distance reaches past ``obstacle - stop_m``; false warnings (a warning raised while no
obstacle lies within that window) per 100 m driven; cannot-assess frames. *Start-up*
frames (:func:`startup_flags`: after a new start, the ride's start or a segment change,
until the first shown GO, the frames not GO because the blind zone was not seen yet, or
because the hysteresis waits for clear frames after them) are counted apart: cannot-assess
ones as ``startup_frames``, not as other cannot-assess frames; a warning held from before
the new start through them (``startup_held_alarm_frames``) is not a false warning.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from negobs.errors import InputError
from negobs.ride.decide import ALARMS, RideParams

MATCH_MARGIN_M = 1.0  # a warning this far beyond warn_m still belongs to the obstacle
GO_TOLERANCE_M = 0.05


def read_truth(folder: Path) -> dict[str, Any]:
    path = folder / "truth.json"
    if not path.is_file():
        raise InputError("no truth.json: not a synthetic ride folder (negobs synth ride)",
                         path=path)
    try:
        truth = json.loads(path.read_text(encoding="utf-8"))
        truth["frames"], truth["obstacles"]  # noqa: B018 - the keys must be there
    except (ValueError, KeyError, TypeError) as exc:
        raise InputError(f"not a ride truth file: {exc}", path=path) from None
    return truth


def read_timeline(ride: Path) -> dict[int, dict[str, Any]]:
    path = ride / "timeline.jsonl"
    if not path.is_file():
        raise InputError("no timeline.jsonl (run `negobs ride` first)", path=path)
    rows: dict[int, dict[str, Any]] = {}
    with path.open(encoding="utf-8") as fh:
        for line, text in enumerate(fh, start=1):
            try:
                row = json.loads(text)
                rows[int(row["frame"])] = row
            except (ValueError, KeyError, TypeError) as exc:
                raise InputError(f"not a timeline row: {exc}", path=path, line=line) from None
    return rows


def evaluate_ride(truth_dir: Path, ride: Path, p: RideParams) -> dict[str, Any]:
    truth = read_truth(truth_dir)
    rows = read_timeline(ride)
    missing = [f["frame"] for f in truth["frames"] if f["frame"] not in rows]
    if missing:
        raise InputError(f"the timeline lacks {len(missing)} frames of the ride (first "
                         f"{missing[:5]}): ride the whole folder", path=ride / "timeline.jsonl")
    window = p.warn_m + MATCH_MARGIN_M
    per: list[dict[str, Any]] = []
    for ob in truth["obstacles"]:
        frames = [f for f in truth["frames"] if f["obstacle"] == ob["id"]]
        first = None
        unsafe_go = 0
        for f in frames:
            d, row = f["obstacle_distance_m"], rows[f["frame"]]
            if first is None and row["decision"] in ALARMS and d <= window:
                first = d
            if (row["decision"] == "GO" and row["allowed_m"] is not None
                    and row["allowed_m"] > d - p.stop_m + GO_TOLERANCE_M):
                unsafe_go += 1
        per.append({"id": ob["id"], "kind": ob["kind"], "first_warning_m": first,
                    "late": first is None or first < p.stop_m, "unsafe_go_frames": unsafe_go,
                    "closest_m": min(f["obstacle_distance_m"] for f in frames)})
    cannot = sum(r["decision"] == "cannot_assess" for r in rows.values())
    flags = startup_flags([rows[f["frame"]] for f in truth["frames"]])
    startup = {f["frame"] for f, on in zip(truth["frames"], flags, strict=True) if on}
    held = sum(rows[n]["decision"] in ALARMS for n in startup)
    false_events, false_frames, prev_alarm = 0, 0, False
    for f in truth["frames"]:
        row = rows[f["frame"]]
        alarm = row["decision"] in ALARMS
        d = f["obstacle_distance_m"]
        unexplained = (d is None or d > window) and f["frame"] not in startup
        if alarm and unexplained:
            false_frames += 1
            if not prev_alarm:
                false_events += 1
        prev_alarm = alarm
    dist = float(truth.get("distance_m") or 0.0)
    return {
        "obstacles": per,
        "late_warnings": sum(o["late"] for o in per),
        "unsafe_go_frames": sum(o["unsafe_go_frames"] for o in per),
        "false_warnings": false_events,
        "false_warning_frames": false_frames,
        "distance_m": dist,
        "false_warnings_per_100m": round(100.0 * false_events / dist, 3) if dist > 0 else None,
        "cannot_assess_frames": cannot,
        "startup_frames": len(startup) - held,  # of them: blind zone not seen since a start
        "cannot_assess_other_frames": cannot - (len(startup) - held),
        "startup_held_alarm_frames": held,  # a warning held from before the start
        "blind_zone_refused_frames": sum(bool((r.get("blind_zone") or {}).get("refused_go"))
                                         for r in rows.values()),
        "frames": len(truth["frames"]),
        "warn_m": p.warn_m, "stop_m": p.stop_m, "match_window_m": window,
    }


def startup_flags(rows: list[dict[str, Any]]) -> list[bool]:
    """Per row (in ride order): a start-up frame? From a row whose blind zone is ``startup``
    (not seen since a new start) to the first shown GO or raw warning, the rows whose raw
    decision is the blind zone's refusal (``blind_zone.refused_go``) or a GO (the hysteresis
    waiting for clear frames); a raw warning or another channel's unknown is not one."""
    flags, starting = [], False
    for row in rows:
        bz = row.get("blind_zone") or {}
        starting = ((starting or bool(bz.get("startup"))) and row["decision"] != "GO"
                    and row["raw_decision"] not in ALARMS)
        flags.append(starting and (bool(bz.get("refused_go")) or row["raw_decision"] == "GO"))
    return flags


def plot_timeline(truth_dir: Path, ride: Path, metrics: dict[str, Any], out: Path) -> Path:
    """Decision timeline (shown and raw) against each obstacle's true distance."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from negobs.io import atomic_path

    truth, rows = read_truth(truth_dir), read_timeline(ride)
    colours = {"GO": "#2ca02c", "WARN": "#ff7f0e", "STOP": "#d62728", "cannot_assess": "#7f7f7f"}
    fig, (ax, strip) = plt.subplots(2, 1, figsize=(11, 4.8), sharex=True,
                                    gridspec_kw={"height_ratios": [3, 1]})
    frames = truth["frames"]
    for ob in truth["obstacles"]:
        fs = [f for f in frames if f["obstacle"] == ob["id"]]
        ax.plot([f["odometer_m"] for f in fs], [f["obstacle_distance_m"] for f in fs], "k-",
                lw=1.2)
        ax.annotate(ob["id"], (fs[0]["odometer_m"], fs[0]["obstacle_distance_m"]),
                    fontsize=8, xytext=(2, 4), textcoords="offset points")
        m = next(o for o in metrics["obstacles"] if o["id"] == ob["id"])
        if m["first_warning_m"] is not None:
            at = next(f for f in fs if f["obstacle_distance_m"] == m["first_warning_m"])
            ax.plot(at["odometer_m"], m["first_warning_m"], "v", color="#d62728" if m["late"]
                    else "#ff7f0e", ms=8)
    ax.axhline(metrics["stop_m"], color="#d62728", ls="--", lw=0.8, label="stop distance")
    ax.axhline(metrics["warn_m"], color="#ff7f0e", ls="--", lw=0.8, label="warn distance")
    ax.set_ylabel("true distance to obstacle (m)")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"ride: late warnings {metrics['late_warnings']}, false warnings "
                 f"{metrics['false_warnings_per_100m']} per 100 m (▼ first warning)")
    step = (frames[1]["odometer_m"] - frames[0]["odometer_m"]) if len(frames) > 1 else 0.05
    for f in frames:
        row = rows[f["frame"]]
        strip.barh(1, step, left=f["odometer_m"], color=colours[row["decision"]], height=0.8)
        strip.barh(0, step, left=f["odometer_m"], color=colours[row["raw_decision"]],
                   height=0.8)
    strip.set_yticks([0, 1], ["raw", "shown"])
    strip.set_xlabel("distance driven (m)")
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in colours.values()]
    strip.legend(handles, list(colours), ncol=4, fontsize=7, loc="upper right",
                 bbox_to_anchor=(1.0, -0.45))
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return out
