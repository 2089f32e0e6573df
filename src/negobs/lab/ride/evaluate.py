"""`negobs ride evaluate`: a ride's decisions against the synthetic ride's exact truth.

Reads the ride folder's ``truth.json`` (written by `negobs synth ride`) and the ride's
``timeline.jsonl``; never imports the generator (`negobs synth ride --held-out` writes the
held-out rides, :func:`held_out_rides` rides and scores them). Per obstacle (docs/ride.md
"The synthetic ride and its evaluation"): the true distance at the first shown WARN/STOP,
WARN and STOP of its approach (within ``warn_m + match_margin_m``); *late* (no warning
before the obstacle came within ``stop_m``); *stop_late* (no STOP shown, or the first shown
on a frame after the first one with the obstacle within ``stop_m``); *unsafe GO* frames
(shown GO while the obstacle is within ``stop_m``, or whose allowed distance reaches past
``obstacle - stop_m``). False warnings (a warning raised while no obstacle lies within that
window) per 100 m of the road where none does (the only road that can hold one); a warning
whose raw frames each saw a patch of ground the sensor left unread (the truth's
``sensor_gaps``, a 10 cm square in the corridor within 2 m) is counted apart, *warned on
unread ground* (:func:`false_warnings`); cannot-assess frames. *Start-up* frames
(:func:`startup_flags`: after a new start, the ride's start
or a segment change, until the first shown GO, the frames not GO because the blind zone was
not seen yet, or because the hysteresis waits for clear frames after them) are counted
apart: cannot-assess ones as ``startup_frames``, not as other cannot-assess frames; a
warning held from before the new start through them (``startup_held_alarm_frames``) is not a
false warning.
"""

from __future__ import annotations

import json
import shutil
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from negobs.core.errors import InputError, RefusedError
from negobs.core.io import (
    OUTPUT_MARKER,
    atomic_path,
    atomic_write_json,
    atomic_write_text,
    is_negobs_output,
    mark_output,
    usable_cores,
)
from negobs.deploy.ride.decide import ALARMS, GO, STOP, WARN, RideParams
from negobs.deploy.ride.loop import TIMELINE_SCHEMA, run_ride
from negobs.deploy.ride.sources import open_source
from negobs.deploy.ride.stages import RideSetup, load_stages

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
                schema = int(row.get("schema", 1))  # no field: written before schema 1
                rows[int(row["frame"])] = row
            except (ValueError, KeyError, TypeError, AttributeError) as exc:
                raise InputError(f"not a timeline row: {exc}", path=path, line=line) from None
            if schema > TIMELINE_SCHEMA:
                raise InputError(f"timeline schema {schema} is newer than this negobs reads "
                                 f"({TIMELINE_SCHEMA}): update negobs (docs/ride-timeline.md)",
                                 path=path, line=line)
    return rows


def evaluate_ride(truth_dir: Path, ride: Path, p: RideParams) -> dict[str, Any]:
    """The ride's metrics (module docstring; docs/ride.md "The synthetic ride and its
    evaluation"): per obstacle, then the whole ride."""
    truth = read_truth(truth_dir)
    rows = read_timeline(ride)
    frames = truth["frames"]
    missing = [f["frame"] for f in frames if f["frame"] not in rows]
    if missing:
        raise InputError(f"the timeline lacks {len(missing)} frames of the ride (first "
                         f"{missing[:5]}): ride the whole folder", path=ride / "timeline.jsonl")
    window = p.warn_m + MATCH_MARGIN_M
    # each frame is scored against its nearest in-corridor obstacle ahead (``obstacle``);
    # an obstacle never that one (beside the path on the continuous road) is not scored
    own = {ob["id"]: [f for f in frames if f["obstacle"] == ob["id"]] for ob in truth["obstacles"]}
    per = [score_obstacle(ob, own[ob["id"]], rows, p) for ob in truth["obstacles"]
           if own[ob["id"]]]
    cannot = sum(r["decision"] == "cannot_assess" for r in rows.values())
    flags = startup_flags([rows[f["frame"]] for f in frames])
    startup = {f["frame"] for f, on in zip(frames, flags, strict=True) if on}
    held = sum(rows[n]["decision"] in ALARMS for n in startup)
    after_clear = cleared_held(frames, rows, p.clear_m)
    fw = false_warnings(frames, rows, startup | after_clear, window)
    false_events, false_frames = fw["false"], fw["false_frames"]
    dist = float(truth.get("distance_m") or 0.0)
    road = warnable_road_m(frames, window)
    config = truth.get("config") or {}
    return {
        "obstacles": per,
        "late_warnings": sum(o["late"] for o in per),
        "stop_late": sum(o["stop_late"] for o in per),
        "unsafe_go_frames": sum(o["unsafe_go_frames"] for o in per),
        "go_within_stop_frames": sum(o["go_within_stop_frames"] for o in per),
        "go_past_frames": sum(o["go_past_frames"] for o in per),
        "within_stop_not_stop_frames": sum(o["within_stop_not_stop_frames"] for o in per),
        "false_warnings": false_events,
        "false_warning_frames": false_frames,
        "distance_m": dist,
        "false_warning_road_m": road,  # road where no obstacle is within match_window_m
        "false_warnings_per_100m": round(100.0 * false_events / road, 3) if road > 0 else None,
        "false_warnings_per_100m_driven": (round(100.0 * false_events / dist, 3) if dist > 0
                                           else None),
        # warnings raised on unread ground (the sensor's gaps in the truth): justified
        "unread_warnings": fw["unread"], "unread_warning_frames": fw["unread_frames"],
        "unread_warnings_per_100m": (round(100.0 * fw["unread"] / road, 3) if road > 0
                                     else None),
        "unread_road_frames": fw["unread_road_frames"],  # frames with a gap, no obstacle near
        "sensor_gaps_in_truth": any("sensor_gaps" in f for f in frames),
        "cannot_assess_frames": cannot,
        "startup_frames": len(startup) - held,  # of them: blind zone not seen since a start
        "cannot_assess_other_frames": cannot - (len(startup) - held),
        "startup_held_alarm_frames": held,  # a warning held from before the start
        "cleared_held_alarm_frames": len(after_clear),  # ... from before the way was cleared
        "beside_obstacles": [ob["id"] for ob in truth["obstacles"] if not own[ob["id"]]],
        "blind_zone_refused_frames": sum(bool((r.get("blind_zone") or {}).get("refused_go"))
                                         for r in rows.values()),
        "frames": len(frames),
        "seed": config.get("seed"), "speed_mps": config.get("speed_mps"),
        "warn_m": p.warn_m, "stop_m": p.stop_m, "match_window_m": window,
    }


def score_obstacle(ob: dict[str, Any], frames: list[dict[str, Any]],
                   rows: dict[int, dict[str, Any]], p: RideParams) -> dict[str, Any]:
    """One obstacle's approach (its frames in ride order) against the shown decisions."""
    window = p.warn_m + MATCH_MARGIN_M
    first = first_warn = first_stop = stop_frame = None
    within_go = past_go = not_stop = 0
    for f in frames:
        d, row = f["obstacle_distance_m"], rows[f["frame"]]
        shown = row["decision"]
        if d <= window:
            first = d if first is None and shown in ALARMS else first
            first_warn = d if first_warn is None and shown == WARN else first_warn
            first_stop = d if first_stop is None and shown == STOP else first_stop
        if d <= p.stop_m:
            stop_frame = d if stop_frame is None else stop_frame
            not_stop += shown != STOP
        if shown == GO and d <= p.stop_m:
            within_go += 1
        elif shown == GO and (row.get("allowed_m") is None
                              or row["allowed_m"] > d - p.stop_m + GO_TOLERANCE_M):
            past_go += 1
    # late STOP: none shown, or first shown on a frame after the first one within stop_m
    stop_late = first_stop is None or (stop_frame is not None and first_stop < stop_frame)
    return {"id": ob["id"], "kind": ob["kind"], "first_warning_m": first,
            "first_warn_m": first_warn, "first_stop_m": first_stop,
            "stop_frame_m": stop_frame, "late": first is None or first < p.stop_m,
            "stop_late": stop_late,
            "stop_inside_m": (None if first_stop is None
                              else round(max(0.0, p.stop_m - first_stop), 4)),
            "unsafe_go_frames": within_go + past_go, "go_within_stop_frames": within_go,
            "go_past_frames": past_go, "within_stop_not_stop_frames": not_stop,
            "closest_m": min(f["obstacle_distance_m"] for f in frames)}


def false_warnings(frames: list[dict[str, Any]], rows: dict[int, dict[str, Any]],
                   startup: set[int], window: float) -> dict[str, int]:
    """Warnings shown while no obstacle lies within ``window`` (start-up frames, a warning
    held from before a new start, left out): ``false`` / ``false_frames`` (warnings raised
    there, frames shown WARN/STOP) and, apart, ``unread`` / ``unread_frames``: a warning on
    unread ground, each of whose raw WARN/STOP frames has a patch of the sensor's unread
    ground in the truth (``sensor_gaps``) within ``window``; the first raw warning of such a
    run on a frame without one makes the rest of it a false warning (one more raised).
    ``unread_road_frames``: frames with such a patch and no obstacle within ``window``."""
    out = {"false": 0, "false_frames": 0, "unread": 0, "unread_frames": 0,
           "unread_road_frames": 0}
    state, prev_alarm = None, False  # state: the run's kind, "unread" or "false"
    for f in frames:
        row = rows[f["frame"]]
        d = f["obstacle_distance_m"]
        clear = d is None or d > window
        gap = any(g["along_path_m"] <= window for g in f.get("sensor_gaps") or ())
        out["unread_road_frames"] += clear and gap
        alarm = row["decision"] in ALARMS
        raw = row["raw_decision"] in ALARMS
        if not alarm or not clear or f["frame"] in startup:
            state = None
        elif state is None:  # an event only where it is raised (not carried on from before)
            state = "unread" if raw and gap else "false"
            out[state] += not prev_alarm
        elif state == "unread" and raw and not gap:
            state = "false"
            out["false"] += 1
        if state is not None:
            out[f"{state}_frames"] += 1
        prev_alarm = alarm
    return out


def cleared_held(frames: list[dict[str, Any]], rows: dict[int, dict[str, Any]],
                 hold: int) -> set[int]:
    """Frames of a warning held from before the way was cleared (the continuous ride's
    synthetic device: an obstacle taken out while the chair stands before it): from the
    first frame without it, while the shown decision stays WARN/STOP, at most ``hold``
    frames (the hysteresis' clear window)."""
    out: set[int] = set()
    prev: set[str] = set()
    run = 0
    for f in frames:
        now = set(f.get("cleared") or ())
        run = hold if now - prev else run
        prev = now
        if run > 0 and rows[f["frame"]]["decision"] in ALARMS:
            out.add(f["frame"])
            run -= 1
        else:
            run = 0
    return out


def warnable_road_m(frames: list[dict[str, Any]], window: float) -> float:
    """Metres of road that could hold a false warning: each frame where no obstacle lies
    within ``window`` counts the distance driven to the next frame (the last: the step
    before it). A warning anywhere else belongs to an obstacle."""
    odo = [float(f["odometer_m"]) for f in frames]
    steps = [b - a for a, b in zip(odo, odo[1:], strict=False)]
    steps.append(steps[-1] if steps else 0.0)
    return round(sum(s for f, s in zip(frames, steps, strict=True)
                     if f["obstacle_distance_m"] is None or f["obstacle_distance_m"] > window), 4)


def unsafe_findings(metrics: dict[str, Any]) -> list[str]:
    """One line per obstacle with a late STOP, a late warning or unsafe GO frames (a ride
    that could not be ridden: one line saying why)."""
    if "error" in metrics:
        return [f"the ride failed: {metrics['error']}"]
    out = []
    for o in metrics["obstacles"]:
        what = []
        if o["stop_late"]:
            what.append("STOP never shown" if o["first_stop_m"] is None else
                        f"first STOP at {o['first_stop_m']:.2f} m, "
                        f"{o['stop_inside_m']:.2f} m inside stop_m")
        if o["late"]:
            what.append("late warning")
        if o["unsafe_go_frames"]:
            what.append(f"{o['unsafe_go_frames']} unsafe GO frames")
        if what:
            out.append(f"{o['id']}: {', '.join(what)}")
    return out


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


def _m(v: float | None) -> str:
    return "never" if v is None else f"{v:.2f} m"


def _per100(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.2f}"


def summary_markdown(metrics: dict[str, Any], title: str = "Ride evaluation") -> str:
    """``summary.md``: the obstacles' table and the ride's counts (docs/ride.md)."""
    m = metrics
    lines = [f"# {title}", "",
             f"seed {m.get('seed')}, {m.get('speed_mps')} m/s, {m['frames']} frames, "
             f"{m['distance_m']:.1f} m; warn_m {m['warn_m']}, stop_m {m['stop_m']}", "",
             "| obstacle | kind | first WARN | first STOP | STOP inside stop_m | late STOP | "
             "late warning | unsafe GO frames (within stop_m / past) |",
             "|---|---|---:|---:|---:|---|---|---:|"]
    for o in m["obstacles"]:
        inside = "" if o["stop_inside_m"] is None else f"{o['stop_inside_m']:.2f} m"
        lines.append(f"| {o['id']} | {o['kind']} | {_m(o['first_warn_m'])} | "
                     f"{_m(o['first_stop_m'])} | {inside} | "
                     f"{'**yes**' if o['stop_late'] else 'no'} | "
                     f"{'**yes**' if o['late'] else 'no'} | {o['unsafe_go_frames']} "
                     f"({o['go_within_stop_frames']} / {o['go_past_frames']}) |")
    fw = m["false_warnings_per_100m"]
    lines += ["", f"* late STOPs: **{m['stop_late']}**; late warnings: **{m['late_warnings']}**;"
              f" unsafe GO frames: **{m['unsafe_go_frames']}**",
              f"* false warnings: {m['false_warnings']} over {m['false_warning_road_m']:.1f} m of "
              f"road that could hold one = **{'n/a' if fw is None else f'{fw:.2f}'} per 100 m** "
              f"(per 100 m driven: {m['false_warnings_per_100m_driven']})",
              f"* warned on unread ground (a patch the sensor left unread, in the truth): "
              f"{m.get('unread_warnings', 0)} = {_per100(m.get('unread_warnings_per_100m'))} "
              f"per 100 m of that road; frames with such a patch there: "
              f"{m.get('unread_road_frames', 0)}",
              f"* frames inside stop_m not shown STOP: {m['within_stop_not_stop_frames']}",
              f"* cannot-assess frames {m['cannot_assess_frames']} (start-up "
              f"{m['startup_frames']}, other {m['cannot_assess_other_frames']}); a warning held "
              f"through a start-up: {m['startup_held_alarm_frames']}", ""]
    found = unsafe_findings(m)
    lines += (["**Unsafe:**", "", *[f"* {u}" for u in found], ""] if found
              else ["No late STOP, late warning or unsafe GO.", ""])
    return "\n".join(lines)


def report_lines(m: dict[str, Any]) -> list[str]:
    """What `negobs ride evaluate` prints for one ride."""
    lines = []
    for o in m["obstacles"]:
        inside = "" if not o["stop_inside_m"] else f" ({o['stop_inside_m']:.2f} m inside stop_m)"
        flags = "".join(["  LATE STOP" if o["stop_late"] else "",
                         "  LATE warning" if o["late"] else "",
                         f"  {o['unsafe_go_frames']} UNSAFE GO" if o["unsafe_go_frames"] else ""])
        lines.append(f"  {o['id']:<12} {o['kind']:<8} first WARN {_m(o['first_warn_m'])}, "
                     f"first STOP {_m(o['first_stop_m'])}{inside}{flags}")
    fw = m["false_warnings_per_100m"]
    lines.append(f"late STOPs {m['stop_late']}, late warnings {m['late_warnings']} of "
                 f"{len(m['obstacles'])}; unsafe GO frames {m['unsafe_go_frames']} (within "
                 f"stop_m {m['go_within_stop_frames']}, past the obstacle less stop_m "
                 f"{m['go_past_frames']}); false warnings {m['false_warnings']} over "
                 f"{m['false_warning_road_m']:.1f} m of road that could hold one = "
                 f"{'n/a' if fw is None else f'{fw:.2f}'} per 100 m; warned on unread "
                 f"ground {m.get('unread_warnings', 0)} "
                 f"({_per100(m.get('unread_warnings_per_100m'))} per 100 m); cannot-assess "
                 f"frames "
                 f"{m['cannot_assess_frames']} (start-up, blind zone not yet seen: "
                 f"{m['startup_frames']}; other {m['cannot_assess_other_frames']}; a warning "
                 f"held through a start-up: {m['startup_held_alarm_frames']})")
    return lines


def held_out_rides(folder: Path, out: Path, setup: RideSetup,
                   model: Path | None = None) -> dict[str, Any]:
    """Ride (the loop with ``setup``, budget off, no video) and score
    each ride folder in ``folder`` (`negobs synth ride --held-out`), one per usable core at
    once; ``out``/held_out/<name>/ keeps its timeline, summary, metrics and plot. Returns
    held_out.json."""
    rides = sorted(p for p in Path(folder).iterdir() if (p / "truth.json").is_file()) \
        if Path(folder).is_dir() else []
    if not rides:
        raise InputError("no ride folders with truth.json (negobs synth ride --held-out)",
                         path=folder)
    if (out / "held_out").exists():  # rides of earlier params: only if negobs wrote them
        if not is_negobs_output(out / "held_out"):
            raise RefusedError(f"not written by negobs (no {OUTPUT_MARKER}): move it away or "
                             "give another --out", path=out / "held_out")
        shutil.rmtree(out / "held_out")
    (out / "held_out").mkdir(parents=True)
    mark_output(out / "held_out", "negobs ride evaluate --held-out")
    jobs = [(r, out / "held_out" / r.name, setup, model) for r in rides]
    workers = min(len(jobs), usable_cores())
    if workers <= 1:
        results = [_held_out_one(*job) for job in jobs]
    else:
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
            results = list(pool.map(_held_out_one, *zip(*jobs, strict=True)))
    ok = [r for r in results if "error" not in r]
    return {"rides": results, "detector": model is not None,
            "failed": [f"{r['name']}: {r['error']}" for r in results if "error" in r],
            "stop_late": sum(r["stop_late"] for r in ok),
            "late_warnings": sum(r["late_warnings"] for r in ok),
            "unsafe_go_frames": sum(r["unsafe_go_frames"] for r in ok),
            "false_warnings": sum(r["false_warnings"] for r in ok),
            "unread_warnings": sum(r.get("unread_warnings", 0) for r in ok),
            "false_warning_road_m": round(sum(r["false_warning_road_m"] for r in ok), 4)}


def _held_out_one(ride_folder: Path, keep: Path, setup: RideSetup,
                  model: Path | None) -> dict[str, Any]:
    """One held-out ride: ride it into ``keep``, score it, plot it."""
    stages = load_stages(setup, model)
    try:
        run_ride(open_source(str(ride_folder)), stages, keep, video=False, progress=False,
                 budget="off")
    except Exception as exc:  # noqa: BLE001 - reported per ride, and fails --fail-on-unsafe
        config = read_truth(ride_folder).get("config") or {}
        return {"name": ride_folder.name, "seed": config.get("seed"),
                "speed_mps": config.get("speed_mps"), "error": f"{type(exc).__name__}: {exc}"}
    metrics = evaluate_ride(ride_folder, keep, stages.ride)
    plot_timeline(ride_folder, keep, metrics, keep / "timeline.png")
    atomic_write_json(keep / "metrics.json", metrics)
    atomic_write_text(keep / "summary_eval.md", summary_markdown(
        metrics, f"Held-out ride {ride_folder.name}"))
    return {"name": ride_folder.name, **metrics}


def held_out_markdown(held: dict[str, Any]) -> str:
    """``held_out.md``: one row per held-out ride, then its unsafe findings."""
    lines = ["# Held-out rides", "",
             f"Rides no setting was chosen on (params.yaml `ride.evaluate`, `negobs synth ride "
             f"--held-out`); detector "
             f"{'on' if held['detector'] else 'off'}.", "",
             "| ride | seed | m/s | frames | late STOP | first STOPs (m) | late warnings | "
             "unsafe GO frames | false warnings / 100 m (road m) | warned on unread ground "
             "/ 100 m |",
             "|---|---:|---:|---:|---:|---|---:|---:|---:|---:|"]
    for r in held["rides"]:
        if "error" in r:
            lines.append(f"| {r['name']} | {r['seed']} | {r['speed_mps']} | failed: "
                         f"{r['error']} | | | | | | |")
            continue
        stops = ", ".join("never" if o["first_stop_m"] is None else f"{o['first_stop_m']:.2f}"
                          for o in r["obstacles"])
        lines.append(f"| {r['name']} | {r['seed']} | {r['speed_mps']:g} | {r['frames']} | "
                     f"{r['stop_late']} | {stops} | {r['late_warnings']} | "
                     f"{r['unsafe_go_frames']} | {r['false_warnings_per_100m']} "
                     f"({r['false_warning_road_m']:.1f}) | "
                     f"{_per100(r.get('unread_warnings_per_100m'))} |")
    found = [f"{r['name']} {u}" for r in held["rides"] for u in unsafe_findings(r)]
    lines += ["", *([f"* {u}" for u in found] or ["No late STOP, late warning or unsafe GO."]),
              ""]
    return "\n".join(lines)


def plot_timeline(truth_dir: Path, ride: Path, metrics: dict[str, Any], out: Path) -> Path:
    """Decision timeline (shown and raw) against each obstacle's true distance."""
    import matplotlib  # lazy: optional extra [plots]

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: optional extra [plots]


    truth, rows = read_truth(truth_dir), read_timeline(ride)
    colours = {"GO": "#2ca02c", "WARN": "#ff7f0e", "STOP": "#d62728", "cannot_assess": "#7f7f7f"}
    fig, (ax, strip) = plt.subplots(2, 1, figsize=(11, 4.8), sharex=True,
                                    gridspec_kw={"height_ratios": [3, 1]})
    frames = truth["frames"]
    for ob in truth["obstacles"]:
        fs = [f for f in frames if f["obstacle"] == ob["id"]]
        if not fs:  # beside the path: never the one a frame is scored against
            continue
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
