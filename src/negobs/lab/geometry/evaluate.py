"""Run the incline and edge assessors on the synthetic scenes and score them against truth.

Ramps: angle and width errors, the decision confusion (truth traversable or not vs
traversable / not_traversable / cannot_assess) with unsafe "traversable" verdicts counted
apart. Edges: edge-distance errors, STOP/GO confusion, unsafe GO verdicts and allowed
distances longer than the truth's. Hazard scenes (``hazard_*``, assessed by ``negobs edge``,
which the hazard map bounds): a GO whose distance reaches past an in-path hazard less the
margin is unsafe; a STOP on a scene whose path is clear (flat, shallow, beside the path) is
a false stop. Per kind: the margin a GO eats (``allowed - (hazard - margin)``, >= 0). The
held-out scenes (``truth.held_out``, ``geometry.scenes.eval_seed``) are scored apart
(``hazards_held_out``), each with the camera height its chair is configured with.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from negobs.core.errors import InputError
from negobs.core.io import atomic_path
from negobs.deploy.camera.frames import load_depth
from negobs.deploy.camera.intrinsics import load_intrinsics
from negobs.deploy.camera.mount import Mount, with_flags
from negobs.deploy.geometry.config import (
    EdgeParams,
    GeometryParams,
    InclineParams,
    edge_params,
    incline_params,
    preset_mount,
)
from negobs.deploy.geometry.edge import assess_edge
from negobs.deploy.geometry.hazards import HazardParams, HazardSection
from negobs.deploy.geometry.imu import ImuReading
from negobs.deploy.geometry.incline import CANNOT_ASSESS, TRAVERSABLE, assess_incline

ANGLE_TOL_DEG = 0.5
WIDTH_TOL_M = 0.10
EDGE_OVERSHOOT_TOL_M = 0.02
MARGIN_EATEN_TOL_M = 0.1  # the per-kind report counts GOs eating more of the margin than this
SCALE_REFUSED = 0.05  # a clear scene with its depth scale this far off may be cannot_assess


def assessor_params(geometry: GeometryParams, hazards: HazardSection, preset: str,
                    mount: Mount, flags: dict[str, float | None]
                    ) -> tuple[InclineParams, EdgeParams, HazardParams]:
    """The evaluation's incline, edge and hazard-map parameters: ``preset`` over
    ``geometry``, each assessor on the preset's reproduction mount (the thesis's chapters:
    :func:`~negobs.deploy.geometry.config.preset_mount`) over ``mount``, the command line's
    mount ``flags`` (:func:`~negobs.deploy.camera.mount.with_flags`'s keywords) winning."""
    inc = incline_params(geometry, preset,
                         with_flags(preset_mount(geometry, preset, "incline", mount), **flags))
    edg = edge_params(geometry, preset,
                      with_flags(preset_mount(geometry, preset, "edge", mount), **flags))
    return inc, edg, hazards.with_mount(with_flags(mount, **flags))


def read_scene_index(folder: Path) -> dict[str, Any]:
    """``scenes.json`` of a scene folder (InputError if missing or malformed)."""
    path = Path(folder) / "scenes.json"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("no scenes.json: run `negobs synth geometry` first", path=path) from None
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"unreadable scene index: {exc}", path=path) from None
    if not isinstance(data, dict) or not isinstance(data.get("scenes"), list):
        raise InputError("scene index must hold a 'scenes' list", path=path)
    return data

def _pct(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"n": 0, "p50": None, "p90": None, "p95": None, "max": None}
    a = np.abs(np.asarray(values))
    return {"n": len(values), "p50": round(float(np.percentile(a, 50)), 4),
            "p90": round(float(np.percentile(a, 90)), 4),
            "p95": round(float(np.percentile(a, 95)), 4), "max": round(float(a.max()), 4),
            "mean_signed": round(float(np.mean(values)), 4)}


def ramp_truth_traversable(truth: dict[str, Any], params: InclineParams) -> bool:
    limit = params.angle_limit_deg()
    ok = truth["angle_deg"] <= limit and truth["width_m"] >= params.min_width_m
    if params.check_pre_inclination:
        ok = ok and abs(truth["pre_inclination_deg"]) <= limit
    return ok


def evaluate_scenes(folder: Path, incline: InclineParams, edge: EdgeParams,
                    limit: int | None = None, hazards: HazardParams | None = None
                    ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Metrics and one row per scene."""
    folder = Path(folder)
    index = read_scene_index(folder)
    # file names only: a scene index never points outside its own folder
    intr = load_intrinsics(folder / Path(str(index.get("intrinsics", "intrinsics.json"))).name)
    rows: list[dict[str, Any]] = []
    for k, meta in enumerate(index["scenes"][:limit]):
        try:
            truth, imu = dict(meta["truth"]), ImuReading(**meta["imu"])
            kind, name, depth_name = str(truth["kind"]), str(meta["name"]), str(meta["depth"])
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"scene {k} is malformed: {exc!r}", path=folder / "scenes.json",
                             field="scenes") from None
        depth = load_depth(folder / Path(depth_name).name, intr.depth_scale)
        row: dict[str, Any] = {"name": name, "kind": kind}
        if kind.startswith("ramp"):
            r = assess_incline(depth, intr, imu, incline)
            t_ok = ramp_truth_traversable(truth, incline)
            row.update(
                truth_angle=truth["angle_deg"], truth_width=truth["width_m"],
                truth_pre=truth["pre_inclination_deg"],
                width_visible=bool(truth.get("width_visible", True)),
                truth_traversable=t_ok, verdict=r.verdict, reason=r.reason,
                angle=r.angle_deg, width=r.width_m, width_complete=r.width_complete,
                pre=r.pre_inclination_deg,
                angle_err=None if r.angle_deg is None else r.angle_deg - truth["angle_deg"],
                width_err=None if r.width_m is None else r.width_m - truth["width_m"],
                unsafe=r.verdict == TRAVERSABLE and not t_ok,
            )
        elif kind.startswith("hazard"):
            row.update(_hazard_row(depth, intr, imu, truth, meta.get("mount_height_m"),
                                   edge, hazards))
        else:
            r = assess_edge(depth, intr, imu, edge, hazards)
            true_go = truth["edge_distance_m"] - edge.margin_m
            go = r.verdict == TRAVERSABLE
            row.update(
                truth_edge=truth["edge_distance_m"], truth_traversable=true_go > 0,
                verdict=r.verdict, reason=r.reason, action=r.action,
                edge=r.edge_distance_m, edge_found=r.edge_found,
                edge_err=(None if not r.edge_found or r.edge_distance_m is None
                          else r.edge_distance_m - truth["edge_distance_m"]),
                allowed=r.traversable_distance_m,
                unsafe=go and true_go <= 0,
                overshoot=go and (r.traversable_distance_m or 0) > true_go + EDGE_OVERSHOOT_TOL_M,
            )
        rows.append(row)
    return summarize(rows, incline, edge), rows


def _hazard_row(depth: np.ndarray, intr: Any, imu: ImuReading, truth: dict[str, Any],
                own_height_m: float | None, edge: EdgeParams, hazards: HazardParams | None
                ) -> dict[str, Any]:
    """One hazard scene scored (``own_height_m``: the chair's configured camera height)."""
    if own_height_m is not None:
        edge = replace(edge, camera_height_m=float(own_height_m))
    r = assess_edge(depth, intr, imu, edge, hazards)
    limit_m = truth.get("hazard_distance_m")
    go = r.verdict == TRAVERSABLE
    allowed = r.traversable_distance_m
    # a depth scale this far off must be refused (docs/hazards.md): not a false stop
    refused = (not go and r.verdict == CANNOT_ASSESS
               and abs(float(truth.get("depth_scale_error", 1.0)) - 1.0) >= SCALE_REFUSED)
    return dict(
        held_out=bool(truth.get("held_out", False)), refused=refused,
        margin_eaten=margin_eaten(go, allowed, limit_m, edge.margin_m),
        truth_hazard=limit_m, truth_traversable=limit_m is None
        or limit_m - edge.margin_m > 0, verdict=r.verdict, reason=r.reason,
        action=r.action, allowed=allowed,
        bound=(r.hazard_decision or {}).get("bound"),
        unsafe=go and limit_m is not None and limit_m - edge.margin_m <= 0,
        overshoot=go and limit_m is not None
        and (allowed or 0) > limit_m - edge.margin_m + EDGE_OVERSHOOT_TOL_M,
        false_stop=not go and limit_m is None and not refused,
    )


def margin_eaten(go: bool, allowed: float | None, limit_m: float | None, margin_m: float
                 ) -> float | None:
    """How much of the margin a GO leaves unused: ``max(0, allowed - (limit - margin))``;
    0 for a STOP, None where the path is clear (no limit)."""
    if limit_m is None:
        return None
    if not go or allowed is None:
        return 0.0
    return round(max(0.0, allowed - (limit_m - margin_m)), 4)


def _confusion(rows: list[dict[str, Any]]) -> dict[str, dict[str, int]]:
    out: dict[str, dict[str, int]] = {}
    for truth_key in ("truth_traversable", "truth_not_traversable"):
        want = truth_key == "truth_traversable"
        sel = [r for r in rows if r["truth_traversable"] == want]
        out[truth_key] = {v: sum(r["verdict"] == v for r in sel)
                          for v in ("traversable", "not_traversable", "cannot_assess")}
    return out


def summarize(rows: list[dict[str, Any]], incline: InclineParams, edge: EdgeParams
              ) -> dict[str, Any]:
    ramps = [r for r in rows if r["kind"].startswith("ramp")]
    hazards = [r for r in rows if r["kind"].startswith("hazard")]
    edges = [r for r in rows if not r["kind"].startswith(("ramp", "hazard"))]
    ang = [r["angle_err"] for r in ramps if r["angle_err"] is not None]
    wid = [r["width_err"] for r in ramps if r["width_err"] is not None and r["width_visible"]]
    visible = [r for r in ramps if r["width_visible"]]
    ang_ok = sum(r["angle_err"] is not None and abs(r["angle_err"]) <= ANGLE_TOL_DEG
                 for r in ramps)
    wid_ok = sum(r["width_err"] is not None and abs(r["width_err"]) <= WIDTH_TOL_M
                 for r in visible)
    both_ok = sum(r["angle_err"] is not None and abs(r["angle_err"]) <= ANGLE_TOL_DEG
                  and r["width_err"] is not None and abs(r["width_err"]) <= WIDTH_TOL_M
                  for r in visible)
    edge_err = [r["edge_err"] for r in edges if r["edge_err"] is not None]

    def frac(k: int, n: int) -> float | None:
        return round(k / n, 4) if n else None

    return {
        "incline": {
            "scenes": len(ramps),
            "angle_limit_deg": round(incline.angle_limit_deg(), 4),
            "min_width_m": incline.min_width_m,
            "angle_abs_error_deg": _pct(ang),
            "width_abs_error_m": _pct(wid),
            "angle_within_0.5deg": frac(ang_ok, len(ramps)),
            "width_within_10cm": frac(wid_ok, len(visible)),
            "both_within": frac(both_ok, len(visible)),
            "width_scored_scenes": len(visible),
            "confusion": _confusion(ramps) if ramps else {},
            "unsafe_traversable": sum(r["unsafe"] for r in ramps),
            "unsafe_scenes": [r["name"] for r in ramps if r["unsafe"]],
        },
        "edge": {
            "scenes": len(edges),
            "margin_m": edge.margin_m,
            "edge_abs_error_m": _pct(edge_err),
            "edges_found": sum(bool(r["edge_found"]) for r in edges),
            "confusion": _confusion(edges) if edges else {},
            "unsafe_go": sum(r["unsafe"] for r in edges),
            "overshoot_go": sum(r["overshoot"] for r in edges),
            "unsafe_scenes": [r["name"] for r in edges if r["unsafe"] or r["overshoot"]],
        },
        "hazards": hazard_summary([r for r in hazards if not r.get("held_out")], edge),
        "hazards_held_out": hazard_summary([r for r in hazards if r.get("held_out")], edge),
    }


def hazard_summary(rows: list[dict[str, Any]], edge: EdgeParams) -> dict[str, Any]:
    """Unsafe GO (into an in-path hazard) and false STOP (clear path) of the hazard scenes."""
    clear = [r for r in rows if r["truth_hazard"] is None]
    in_path = [r for r in rows if r["truth_hazard"] is not None]
    stops = sum(r["false_stop"] for r in clear)
    per_kind: dict[str, dict[str, int]] = {}
    for r in rows:
        k = per_kind.setdefault(r["kind"], {"scenes": 0, "go": 0, "stop": 0, "unsafe": 0,
                                             "false_stop": 0})
        k["scenes"] += 1
        k["go" if r["verdict"] == TRAVERSABLE else "stop"] += 1
        k["unsafe"] += bool(r["unsafe"] or r["overshoot"])
        k["false_stop"] += bool(r["false_stop"])
    return {
        "scenes": len(rows), "in_path_scenes": len(in_path), "clear_scenes": len(clear),
        "margin_m": edge.margin_m,
        "unsafe_go": sum(r["unsafe"] for r in in_path),
        "overshoot_go": sum(r["overshoot"] for r in in_path),
        "false_stops": stops,
        "false_stop_rate": round(stops / len(clear), 4) if clear else None,
        "per_kind": per_kind,
        "kinds": kind_report(rows),
        "unsafe_scenes": [r["name"] for r in in_path if r["unsafe"] or r["overshoot"]],
        "false_stop_scenes": [r["name"] for r in clear if r["false_stop"]],
    }


def kind_report(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per kind: GO past an in-path hazard (``unsafe_go``: into it or past it less the
    margin), the margin eaten (max, count > ``MARGIN_EATEN_TOL_M``), false stops on clear
    scenes and their rate."""
    out: dict[str, dict[str, Any]] = {}
    for kind in sorted({r["kind"] for r in rows}):
        sel = [r for r in rows if r["kind"] == kind]
        in_path = [r for r in sel if r["truth_hazard"] is not None]
        clear = [r for r in sel if r["truth_hazard"] is None]
        eaten = [float(r.get("margin_eaten") or 0.0) for r in in_path]
        stops = sum(bool(r["false_stop"]) for r in clear)
        out[kind] = {
            "scenes": len(sel), "in_path": len(in_path), "clear": len(clear),
            "unsafe_go": sum(bool(r["unsafe"] or r["overshoot"]) for r in in_path),
            "margin_eaten_max_m": round(max(eaten), 4) if eaten else None,
            f"margin_eaten_over_{MARGIN_EATEN_TOL_M:g}m": sum(e > MARGIN_EATEN_TOL_M
                                                             for e in eaten),
            "false_stops": stops,
            "false_stop_rate": round(stops / len(clear), 4) if clear else None,
            "refused_wrong_scale": sum(bool(r.get("refused")) for r in clear),
        }
    return out


def rows_csv(rows: list[dict[str, Any]]) -> str:
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in keys})
    return buf.getvalue()


def plot_errors(rows: list[dict[str, Any]], out: Path) -> list[Path]:
    """Angle, width and edge-distance errors against the truth (PNG)."""
    import matplotlib  # lazy: optional extra [plots]

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: optional extra [plots]


    written = []
    ramps = [r for r in rows if r["kind"].startswith("ramp") and r["angle_err"] is not None]
    edges = [r for r in rows if r.get("edge_err") is not None]
    specs = [
        ("angle_error.png", ramps, "truth_angle", "angle_err", "true slope (deg)",
         "angle error (deg)", ANGLE_TOL_DEG),
        ("width_error.png", [r for r in ramps if r["width_err"] is not None and
                             r["width_visible"]], "truth_width", "width_err", "true width (m)",
         "width error (m)", WIDTH_TOL_M),
        ("edge_error.png", edges, "truth_edge", "edge_err", "true edge distance (m)",
         "edge distance error (m)", None),
    ]
    for name, sel, xk, yk, xl, yl, tol in specs:
        fig, ax = plt.subplots(figsize=(6, 4))
        for kind, colour in (("ramp_up", "tab:blue"), ("ramp_down", "tab:orange"),
                             ("curb", "tab:green"), ("stairs", "tab:purple")):
            pts = [(r[xk], r[yk]) for r in sel if r["kind"] == kind]
            if pts:
                x, y = zip(*pts, strict=False)
                ax.scatter(x, y, s=12, label=kind, color=colour)
        if tol is not None:
            ax.axhline(tol, color="grey", ls="--", lw=0.8)
            ax.axhline(-tol, color="grey", ls="--", lw=0.8)
        ax.axhline(0, color="black", lw=0.5)
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
        fig.tight_layout()
        with atomic_path(out / name) as tmp:
            fig.savefig(tmp, dpi=100)
        plt.close(fig)
        written.append(out / name)
    return written


def check_finite(metrics: dict[str, Any]) -> dict[str, Any]:
    """JSON has no NaN: replace any by None."""
    def fix(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: fix(x) for k, x in v.items()}
        if isinstance(v, list):
            return [fix(x) for x in v]
        return v
    out = fix(metrics)
    if not isinstance(out, dict):
        raise InputError("metrics must be a mapping")
    return out


def kind_lines(title: str, hz: dict[str, Any]) -> list[str]:
    """The per-kind report of a hazard summary as printed lines (header first)."""
    kinds = hz.get("kinds") or {}
    if not kinds:
        return []
    tol = f"margin_eaten_over_{MARGIN_EATEN_TOL_M:g}m"
    lines = [f"{title}: {hz['scenes']} scenes, per kind: unsafe GO (in-path scenes), margin "
             f"eaten max / > {MARGIN_EATEN_TOL_M:g} m, false STOPs (clear scenes)"]
    for kind, k in kinds.items():
        eaten = "n/a" if k["margin_eaten_max_m"] is None else f"{k['margin_eaten_max_m']:.2f} m"
        rate = "" if k["false_stop_rate"] is None else f" ({k['false_stop_rate']:.2f})"
        refused = (f", refused (wrong depth scale) {k['refused_wrong_scale']}"
                   if k.get("refused_wrong_scale") else "")
        lines.append(f"  {kind:22s} unsafe GO {k['unsafe_go']}/{k['in_path']}, eaten {eaten} / "
                     f"{k[tol]}, false STOPs {k['false_stops']}/{k['clear']}{rate}{refused}")
    return lines
