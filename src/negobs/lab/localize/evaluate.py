"""Evaluate localisation over a folder of RGB-D scenes, with given boxes or end to end.

A scene folder holds, per scene ``<id>``: a colour image ``<id>.png`` (or .jpg), aligned
depth ``<id>.depth.png`` (16-bit) or ``<id>.depth.npy`` (metres), boxes ``<id>.txt`` (YOLO)
or ``<id>.xml`` (VOC), and the truth: ``<id>.truth.json`` (synthetic scenes, written by
``negobs synth rgbd``) or one row of ``truth.csv`` (real scenes: tape-measured, the thesis's
Table 4.3 layout ``scene,tl_real,tr_real,bl_real,br_real,c_real``). Intrinsics:
``<id>.intrinsics.json`` or one ``intrinsics.json`` for the folder.

The 1 m decision is counted per true pothole: *timely* (both warn), *clear* (neither),
*early* (system warns, truth is beyond the safety distance) and *late* (the truth is within
it and the system does not warn; a missed detection is a late warning too). It is counted
for three systems side by side: the *detector* channel alone (the thesis's: a box's B, C or
D within the distance, whatever the pothole's place), the *depth* channel alone
(``negobs.deploy.localize.fusion``: a depression, drop or unknown region of the hazard map in the
chair's corridor within it) and the *fused* warning (either). The depth and fused warnings
are scored by the corridor: a pothole beside it (truth ``pothole.in_corridor`` false, from
its footprint and the corridor the depth channel uses) is never to be warned, so a warning
for it is *early*; a pothole without a footprint (real scenes) counts as in the corridor.
The depth channel needs the camera's attitude: ``imu`` of the truth file, else its
``mount`` tilt (synthetic scenes), else ``<id>.imu.json`` / ``imu.json`` (``pitch_deg``,
``roll_deg``, optional ``camera_height_m``); without one it cannot assess (and warns). A
synthetic truth's attitude is exact, so the depth channel gets it as an IMU would read it:
plus gaussian noise of ``localize.imu_noise_deg`` on pitch and roll, drawn from
``imu_noise_seed`` and the scene id (the same every run); an imu.json is a real reading and
is used as it is. Scoring uses the exact truth.
A scene's own camera height (imu.json, else the truth's ``mount``) wins over params.yaml's
``mount:`` (or the CLI's); a truth ``mount`` is the whole mount: its camera sits on the
chair's centreline unless it gives ``lateral_offset_m``.
"""

from __future__ import annotations

import csv
import json
import zlib
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from negobs.core.errors import InputError
from negobs.core.io import atomic_path
from negobs.deploy.camera.frames import check_frame, load_color, load_depth, read_boxes
from negobs.deploy.camera.intrinsics import Intrinsics, load_intrinsics
from negobs.deploy.localize.fusion import depth_channel, fuse
from negobs.deploy.localize.points import (
    DECISION_POINTS,
    POINT_NAMES,
    LocalizeConfig,
    localize_frame,
)
from negobs.deploy.runtime.postprocess import box_iou

#: Thesis column prefixes of Table 4.3 -> our point names.
THESIS_COLUMNS = {"tl": "A", "bl": "B", "tr": "C", "br": "D", "c": "E"}
_COLOR_SUFFIXES = (".png", ".jpg", ".jpeg")


def find_scenes(folder: str | Path) -> list[dict[str, Any]]:
    """The scenes of a folder with their files and truth; InputError when none or broken."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError("scene folder does not exist", path=folder)
    csv_truth = _read_truth_csv(folder / "truth.csv") if (folder / "truth.csv").exists() else {}
    scenes = []
    for color in sorted(folder.iterdir()):
        name = color.name
        if color.suffix.lower() not in _COLOR_SUFFIXES or ".depth." in name:
            continue
        sid = color.stem
        depth = next((p for p in (folder / f"{sid}.depth.png", folder / f"{sid}.depth.npy")
                      if p.exists()), None)
        if depth is None:
            raise InputError(f"scene {sid} has no {sid}.depth.png or {sid}.depth.npy",
                             path=color)
        labels = next((p for p in (folder / f"{sid}.txt", folder / f"{sid}.xml") if p.exists()),
                      None)
        intr = folder / f"{sid}.intrinsics.json"
        if not intr.exists():
            intr = folder / "intrinsics.json"
        truth_json = folder / f"{sid}.truth.json"
        imu, height = _read_imu(folder, sid)
        imu_source = "file" if imu is not None else None
        lateral = None  # a synthetic scene's mount is whole: its camera's offset too (0)
        pothole = None
        if truth_json.exists():
            try:
                truth = json.loads(truth_json.read_text(encoding="utf-8"))
                distances = {n: float(truth["points"][n]["distance"]) for n in POINT_NAMES}
                box = [float(c) for c in truth["box"]]
                mount = truth.get("mount") or {}
                pothole = truth.get("pothole") if isinstance(truth.get("pothole"), dict) \
                    else None
                if imu is None and isinstance(truth.get("imu"), dict):
                    imu, imu_source = dict(truth["imu"]), "truth"
                elif imu is None and "tilt_deg" in mount:
                    imu, imu_source = {"pitch_deg": float(mount["tilt_deg"])}, "truth"
                if height is None and "height_m" in mount:
                    height = float(mount["height_m"])
                    lateral = float(mount.get("lateral_offset_m", 0.0))
            except (OSError, ValueError, KeyError, TypeError) as exc:
                raise InputError(f"bad truth file: {exc}", path=truth_json) from None
        elif sid in csv_truth:
            distances, box = csv_truth[sid], None
        else:
            raise InputError(f"scene {sid} has no {sid}.truth.json and no row in truth.csv",
                             path=color)
        scenes.append({"id": sid, "color": color, "depth": depth, "labels": labels,
                       "intrinsics": intr, "truth": distances, "truth_box": box, "imu": imu,
                       "imu_source": imu_source, "pothole": pothole,
                       "camera_height_m": height, "lateral_offset_m": lateral})
    if not scenes:
        raise InputError("no scenes (colour image + <id>.depth.png/.npy) in the folder",
                         path=folder)
    return scenes


def _read_imu(folder: Path, sid: str) -> tuple[dict[str, Any] | None, float | None]:
    """``<id>.imu.json`` or ``imu.json``: the attitude (and camera height) of a scene."""
    for path in (folder / f"{sid}.imu.json", folder / "imu.json"):
        if path.exists():
            try:
                data = json.loads(path.read_text(encoding="utf-8"))
                height = data.pop("camera_height_m", None)
                imu = {k: float(data[k]) for k in ("pitch_deg", "roll_deg", "yaw_deg")
                       if k in data}
                if "pitch_deg" not in imu:
                    raise KeyError("pitch_deg")
                return imu, None if height is None else float(height)
            except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
                raise InputError(f"bad IMU file: {exc!r}", path=path) from None
    return None, None


def _read_truth_csv(path: Path) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        need = ["scene"] + [f"{k}_real" for k in THESIS_COLUMNS]
        missing = [c for c in need if c not in (reader.fieldnames or [])]
        if missing:
            raise InputError(f"missing columns {', '.join(missing)}", path=path, line=1)
        for i, row in enumerate(reader, start=2):
            try:
                out[row["scene"]] = {THESIS_COLUMNS[k]: float(row[f"{k}_real"])
                                     for k in THESIS_COLUMNS}
            except (TypeError, ValueError):
                raise InputError("distances must be numbers", path=path, line=i) from None
    return out


def decision_case(truth_warn: bool, system_warn: bool) -> str:
    """``timely``, ``clear``, ``early`` or ``late``: one cell of the decision table."""
    if truth_warn:
        return "timely" if system_warn else "late"
    return "early" if system_warn else "clear"


def noisy_imu(imu: dict[str, Any] | None, scene_id: str,
              cfg: LocalizeConfig) -> dict[str, Any] | None:
    """The IMU reading of an exact attitude: pitch and roll plus gaussian noise of
    ``cfg.imu_noise_deg``, seeded by ``cfg.imu_noise_seed`` and the scene id (repeatable)."""
    if imu is None or cfg.imu_noise_deg <= 0:
        return imu
    rng = np.random.default_rng([cfg.imu_noise_seed, zlib.crc32(scene_id.encode("utf-8"))])
    dp, dr = rng.normal(0.0, cfg.imu_noise_deg, 2)
    return dict(imu) | {"pitch_deg": round(float(imu["pitch_deg"]) + float(dp), 4),
                        "roll_deg": round(float(imu.get("roll_deg", 0.0)) + float(dr), 4)}


def truth_in_corridor(pothole: dict[str, Any] | None, hazards: Any) -> bool:
    """Does the true pothole reach into the corridor the depth channel uses (``hazards``,
    the scene's own mount applied)? From its footprint, else its truth's ``in_corridor``;
    a pothole without either (real scenes) counts as in the corridor."""
    if not pothole:
        return True
    foot = pothole.get("footprint_m")
    if hazards is not None and isinstance(foot, list) and len(foot) == 4:
        centre, half = -hazards.lateral_offset_m, hazards.corridor_half_width_m
        return bool(foot[0] < centre + half and foot[1] > centre - half)
    return bool(pothole.get("in_corridor", True))


def _match(dets: list[dict[str, Any]], box: list[float] | None) -> dict[str, Any] | None:
    """The detection that best overlaps the true box (IoU >= 0.5), or the only one."""
    if not dets:
        return None
    if box is None:
        return dets[0] if len(dets) == 1 else max(dets, key=lambda d: d["confidence"])

    ious = box_iou(np.array([d["box"] for d in dets]), np.array([box]))[:, 0]
    best = int(np.argmax(ious))
    return dets[best] if ious[best] >= 0.5 else None


def evaluate_scenes(
    folder: str | Path, cfg: LocalizeConfig = LocalizeConfig(), detector: Any = None,
    hazards: Any = None, depth_cache: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Localise every scene (boxes from ``detector`` or from the label files) and score it.

    With ``hazards`` (``negobs.deploy.geometry.hazards.HazardParams``) the depth channel runs as
    well (its
    result per scene is kept in ``depth_cache``: it does not depend on the boxes).
    Returns the metrics and the per-case rows.
    """
    rows = []
    for scene in find_scenes(folder):
        intr: Intrinsics = load_intrinsics(scene["intrinsics"])
        color = load_color(scene["color"])
        depth = load_depth(scene["depth"], intr.depth_scale)
        check_frame(color.shape, depth, intr, color=scene["color"], depth_path=scene["depth"])
        if detector is None:
            if scene["labels"] is None:
                raise InputError(f"scene {scene['id']} has no label file (.txt or .xml)",
                                 path=scene["color"])
            dets = read_boxes(scene["labels"], intr.width, intr.height)
        else:
            dets = detector.detect(color, conf_threshold=cfg.conf_threshold)
        result = localize_frame(depth, intr, dets, cfg)
        det = _match(result["detections"], scene["truth_box"])
        truth = scene["truth"]
        truth_near = min(truth[n] for n in DECISION_POINTS)
        truth_warn = truth_near <= cfg.warn_distance_m
        row: dict[str, Any] = {
            "scene": scene["id"], "detected": det is not None,
            "truth": truth, "truth_nearest_bcd": truth_near,
            "system": {n: (det["points"][n]["distance"] if det else None) for n in POINT_NAMES},
            "nearest_bcd": det["nearest_bcd"] if det else None,
            "valid": bool(det and det["valid"]), "reason": det["reason"] if det else "missed",
            "confidence": det["confidence"] if det else None,
            "warning": bool(det and det["warning"]),
            "frame_warning": result["warning"],
            "extra_detections": len(result["detections"]) - (det is not None),
        }
        row["decision"] = decision_case(truth_warn, row["warning"])
        row["frame_decision"] = decision_case(truth_warn, row["frame_warning"])
        if hazards is not None:
            cache = depth_cache if depth_cache is not None else {}
            row.update(_depth_row(scene, depth, intr, cfg, hazards, cache, row["warning"],
                                  truth_warn))
        rows.append(row)
    return {"metrics": summarize(rows, cfg), "cases": rows}


def _depth_row(scene: dict[str, Any], depth: np.ndarray, intr: Intrinsics, cfg: LocalizeConfig,
               hazards: Any, cache: dict[str, Any], detector_warning: bool,
               truth_warn: bool) -> dict[str, Any]:
    """The depth channel (cached per scene), the fusion and their decisions: scored by the
    corridor (a pothole beside it is never to be warned)."""
    own = {k: scene[k] for k in ("camera_height_m", "lateral_offset_m")
           if scene.get(k) is not None}  # the scene's own mount wins
    hp = replace(hazards, **own) if own else hazards
    imu = (noisy_imu(scene["imu"], scene["id"], cfg) if scene.get("imu_source") == "truth"
           else scene["imu"])
    if scene["id"] not in cache:
        cache[scene["id"]] = depth_channel(depth, intr, imu, hp, cfg)
    depth_result = cache[scene["id"]]
    fused = fuse(detector_warning, depth_result)
    in_corridor = truth_in_corridor(scene.get("pothole"), hp)
    return {"imu": imu, "truth_in_corridor": in_corridor,
            "depth_warning": depth_result["warning"], "depth_nearest_m": depth_result["nearest_m"],
            "depth_reason": depth_result["reason"], "fused_warning": fused["warning"],
            "channels": fused["channels"],
            "decision_depth": decision_case(truth_warn and in_corridor, depth_result["warning"]),
            "decision_fused": decision_case(truth_warn and in_corridor, fused["warning"])}


def point_errors(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per point and overall: mean absolute and mean signed error (system - truth), counts."""
    out: dict[str, Any] = {}
    everything = []
    for n in POINT_NAMES:
        errs = [r["system"][n] - r["truth"][n] for r in rows if r["system"][n] is not None]
        no_depth = sum(1 for r in rows if r["detected"] and r["system"][n] is None)
        everything += errs
        out[n] = _stats(errs) | {"no_depth": no_depth}
    out["all"] = _stats(everything)
    return out


def _stats(errs: list[float]) -> dict[str, Any]:
    if not errs:
        return {"n": 0, "mean_abs_m": None, "mean_signed_m": None, "max_abs_m": None}
    e = np.asarray(errs)
    return {"n": int(e.size), "mean_abs_m": round(float(np.abs(e).mean()), 5),
            "mean_signed_m": round(float(e.mean()), 5),
            "max_abs_m": round(float(np.abs(e).max()), 5)}


def summarize(rows: list[dict[str, Any]], cfg: LocalizeConfig) -> dict[str, Any]:
    """Point errors, the decision table and detection counts of evaluated cases."""
    table = {k: sum(1 for r in rows if r["decision"] == k)
             for k in ("timely", "clear", "early", "late")}
    return {
        "cases": len(rows),
        "detected": sum(r["detected"] for r in rows),
        "invalid": sum(1 for r in rows if r["detected"] and not r["valid"]),
        "errors": point_errors(rows),
        "decision": table | {
            "late_missed": sum(1 for r in rows if r["decision"] == "late" and not r["detected"]),
            "late_scenes": [r["scene"] for r in rows if r["decision"] == "late"],
            "early_scenes": [r["scene"] for r in rows if r["decision"] == "early"],
        },
        # the same per frame: any detection's warning counts (false detections included)
        "frame_decision": {k: sum(1 for r in rows if r["frame_decision"] == k)
                           for k in ("timely", "clear", "early", "late")},
        "extra_detections": sum(r["extra_detections"] for r in rows),
        # detector-only, depth-only and fused side by side (with the depth channel run)
        "channels": ({name: _table(rows, key) for name, key in (
            ("detector", "decision"), ("depth", "decision_depth"), ("fused", "decision_fused"))}
            if rows and "decision_fused" in rows[0] else None),
        "beside": beside_summary(rows, cfg) if rows and "truth_in_corridor" in rows[0] else None,
        "config": {"window_px": cfg.window_px, "min_valid_px": cfg.min_valid_px,
                   "warn_distance_m": cfg.warn_distance_m, "margin_m": cfg.margin_m,
                   "warn_on_invalid": cfg.warn_on_invalid, "conf_threshold": cfg.conf_threshold},
    }


def _table(rows: list[dict[str, Any]], key: str) -> dict[str, Any]:
    table: dict[str, Any] = {k: sum(1 for r in rows if r[key] == k)
                             for k in ("timely", "clear", "early", "late")}
    table["late_scenes"] = [r["scene"] for r in rows if r[key] == "late"]
    table["early_scenes"] = [r["scene"] for r in rows if r[key] == "early"]
    return table


def beside_summary(rows: list[dict[str, Any]], cfg: LocalizeConfig) -> dict[str, Any]:
    """The potholes beside the corridor: how many, how many within the distance (the thesis's
    truth) and how many each channel warned for (for the depth channel a false warning)."""
    side = [r for r in rows if not r["truth_in_corridor"]]
    return {"scenes": len(side),
            "within": sum(1 for r in side if r["truth_nearest_bcd"] <= cfg.warn_distance_m),
            "detector_warns": sum(1 for r in side if r["warning"]),
            "depth_warns": sum(1 for r in side if r["depth_warning"]),
            "fused_warns": sum(1 for r in side if r["fused_warning"]),
            "depth_warned_scenes": [r["scene"] for r in side if r["depth_warning"]]}


def channels_text(channels: dict[str, Any]) -> str:
    """Late / early / timely / clear per channel, side by side."""
    lines = [f"  {'channel':10} {'timely':>7} {'early':>7} {'LATE':>7} {'clear':>7}"]
    for name, t in channels.items():
        lines.append(f"  {name:10} {t['timely']:>7} {t['early']:>7} {t['late']:>7} "
                     f"{t['clear']:>7}")
    return "\n".join(lines)


def decision_table_text(decision: dict[str, Any], warn_distance_m: float) -> str:
    """The 1 m decision as a 2x2 table with early and late warnings named."""
    d = decision
    return (
        f"{'':22}truth <= {warn_distance_m:.2f} m   truth > {warn_distance_m:.2f} m\n"
        f"  system warns        {d['timely']:>8} (timely)   {d['early']:>8} (early)\n"
        f"  system silent       {d['late']:>8} (LATE)     {d['clear']:>8} (clear)"
    )


def plot_errors(series: dict[str, list[float]], path: str | Path, title: str) -> Path:
    """Histogram of localisation errors per point (the thesis's Fig. 4.17), written atomically."""
    import matplotlib  # lazy: optional extra [plots]

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: optional extra [plots]


    fig, ax = plt.subplots(figsize=(7, 4))
    allv = [v for vs in series.values() for v in vs]
    if allv:
        lo, hi = min(allv), max(allv)
        bins = np.linspace(min(lo, -0.05), max(hi, 0.05), 41)
        ax.hist([series[k] for k in series], bins=bins, label=list(series), stacked=True)
    ax.axvline(0, color="k", lw=0.8)
    ax.set_xlabel("error: system - truth (m)")
    ax.set_ylabel("readings")
    ax.set_title(title)
    ax.legend(title="point")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return Path(path)


def error_series(rows: list[dict[str, Any]]) -> dict[str, list[float]]:
    """Errors per point name for :func:`plot_errors`."""
    return {n: [r["system"][n] - r["truth"][n] for r in rows if r["system"][n] is not None]
            for n in POINT_NAMES}
