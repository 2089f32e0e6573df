"""The perception loop: every frame through detector + localisation, hazard map, incline and
edge, one decision per frame with hysteresis, and the timeline / video / summary outputs.

Budget policy (``ride.budget``, docs/ride.md): when a frame with every stage takes longer
than ``1 / target_fps`` (an exponential average over the frames that ran every stage, so
the skipping does not switch itself off), the incline and edge stages run on
every ``ride.geometry_every``-th frame (both on the same frames: they share the frame's level
cloud and planes,
:class:`~negobs.deploy.geometry.frame.FrameGeometry`, the bulk of their cost) instead of delaying
every frame; the detector, localisation and hazard map run on every frame. A skipped stage's last
finding is reused at most ``max_age_frames`` frames, with every distance shortened by
``max_speed_mps`` times its age (the chair may have come that much nearer); older, it is
unknown. By default the policy applies to a live camera only: a recording is processed
frame by frame whatever the speed, so its results do not depend on the machine.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import itertools
import json
import queue
import threading
import time
from collections.abc import Iterable, Iterator
from concurrent.futures import Executor, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

from negobs.core.errors import InputError
from negobs.core.io import atomic_path, atomic_write_json, atomic_write_text
from negobs.deploy.geometry.config import EdgeParams, InclineParams
from negobs.deploy.geometry.edge import assess_edge
from negobs.deploy.geometry.frame import FrameGeometry
from negobs.deploy.geometry.incline import assess_incline
from negobs.deploy.localize.points import LocalizeConfig, localize_frame
from negobs.deploy.ride import channels as ch
from negobs.deploy.ride.annotate import annotate_frame
from negobs.deploy.ride.blind import BlindZoneMemory, apply_blind_zone
from negobs.deploy.ride.decide import CANNOT, Hysteresis, RideParams, raw_decision
from negobs.deploy.ride.sources import Frame
from negobs.deploy.runtime.media import open_video_writer

STAGES = ("read", "detect", "localize", "hazards", "incline", "edge", "decide")
# frame number (modulo ride.geometry_every) on which each runs when over budget: the same
# for both, so that the frames they run on compute the shared cloud and planes once
ALTERNATE = {"edge": 1, "incline": 1}
PREFETCH = 2  # frames of a recording read ahead in a background thread
#: the version of every timeline.jsonl record (docs/ride-timeline.md: a field added keeps
#: it; one removed, renamed or changed in meaning or unit raises it)
TIMELINE_SCHEMA = 1


@dataclass
class Stages:
    """What the loop runs with."""

    ride: RideParams
    localize: LocalizeConfig
    incline: InclineParams
    edge: EdgeParams
    detector: Any = None  # an OnnxDetector, or None: no detector channel
    hazards: Any = None  # negobs.deploy.ride.hazards.HazardStage, or None when not available
    hazards_missing: str | None = None  # why the hazard channel is not available


@dataclass
class LoopState:
    hysteresis: Hysteresis
    ema_ms: float = 0.0  # exponential average latency of the frames that ran every stage
    last: dict[str, tuple[int, float, dict[str, Any]]] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)
    blind: BlindZoneMemory | None = None  # made with the loop's RideParams on first use


def _reused(name: str, frame: Frame, st: LoopState, p: RideParams) -> dict[str, Any]:
    """A skipped stage's last finding, distances shortened by its age, or unknown."""
    if name not in st.last:
        return {"obstacles": [], "unknowns": ["skipped for the budget, no earlier result"],
                "skipped": True}
    n, t, found = st.last[name]
    age = frame.index - n
    if age > p.max_age_frames or age < 0:
        return {"obstacles": [], "unknowns": [f"skipped for the budget, last result {age} "
                                              "frames old"], "skipped": True}
    shift = p.max_speed_mps * max(frame.t - t, 0.0)
    out = copy.deepcopy(found)
    for key in ("obstacles", "limits"):
        for item in out.get(key, []):
            item["distance_m"] = round(max(item["distance_m"] - shift, 0.0), 3)
    out["skipped"] = True
    out["reused_from_frame"] = n
    return out


def _detector_channel(frame: Frame, stages: Stages) -> tuple[dict[str, Any], dict[str, float]]:
    """Detections localised in the aligned depth: the channel and its latencies."""
    lat: dict[str, float] = {}
    t0 = time.perf_counter()
    dets = stages.detector.detect(frame.color, conf_threshold=stages.localize.conf_threshold)
    lat["detect"] = _ms(t0)
    t0 = time.perf_counter()
    loc = localize_frame(frame.aligned, frame.color_intr, dets, stages.localize)
    lat["localize"] = _ms(t0)
    return ch.pothole_channel(loc, frame.imu), lat


def _depth_channels(frame: Frame, stages: Stages, st: LoopState, budget_on: bool,
                    chans: dict[str, dict[str, Any]], lat: dict[str, float],
                    heavy: dict[str, Any], skipped: list[str]) -> None:
    """The hazard map, incline and edge of one frame (one level cloud, one set of planes and
    one hazard map per frame, for every channel), into ``chans``/``lat``/``heavy``."""
    p = stages.ride
    geo = FrameGeometry(frame.depth, frame.depth_intr, frame.imu)
    if stages.hazards is not None and "hazards" in p.stages:
        t0 = time.perf_counter()
        chans["hazards"], heavy["hazards"] = stages.hazards(frame, geo)
        lat["hazards"] = _ms(t0)
    else:
        chans["hazards"] = {"obstacles": [], "unknowns": [],
                            "off": stages.hazards_missing or "not in ride.stages"}
    over = budget_on and st.ema_ms > 1000.0 / p.target_fps
    for name, run in (("incline", assess_incline), ("edge", assess_edge)):
        if name not in p.stages:
            chans[name] = {"obstacles": [], "unknowns": [], "off": "not in ride.stages"}
            continue
        if over and frame.index % p.geometry_every != ALTERNATE[name] % p.geometry_every:
            chans[name] = _reused(name, frame, st, p)
            skipped.append(name)
            st.skipped[name] = st.skipped.get(name, 0) + 1
            continue
        t0 = time.perf_counter()
        res = run(frame.depth, frame.depth_intr, frame.imu,
                  stages.incline if name == "incline" else stages.edge, shared=geo)
        found = ch.incline_channel(res) if name == "incline" else ch.edge_channel(res)
        lat[name] = _ms(t0)
        chans[name] = found
        heavy[name] = res
        st.last[name] = (frame.index, frame.t, found)


def process_frame(frame: Frame, stages: Stages, st: LoopState, budget_on: bool,
                  read_ms: float, executor: Executor | None = None,
                  ) -> tuple[dict[str, Any], dict[str, Any]]:
    """The timeline row of one frame and the heavy results (for the video).

    With ``executor`` the detector channel runs in its thread while this one computes the
    depth channels (onnxruntime and numpy release the GIL); the findings are the same."""
    p = stages.ride
    start = time.perf_counter()
    lat: dict[str, float] = {"read": round(read_ms, 2)}
    heavy: dict[str, Any] = {}
    chans: dict[str, dict[str, Any]] = {}
    skipped: list[str] = []
    if frame.problems or frame.color is None:
        chans = ch.frame_problem_channels(frame.problems or ["no frame data"])
    else:
        detector_on = stages.detector is not None and "detector" in p.stages
        pending = None
        if detector_on and executor is not None:
            pending = executor.submit(_detector_channel, frame, stages)
            chans["detector"] = {}  # (its place in the row)
        elif detector_on:
            chans["detector"], found_lat = _detector_channel(frame, stages)
            lat.update(found_lat)
        else:
            chans["detector"] = {"obstacles": [], "unknowns": [],
                                 "off": "no --model given" if stages.detector is None
                                 else "not in ride.stages"}
        _depth_channels(frame, stages, st, budget_on, chans, lat, heavy, skipped)
        if pending is not None:
            chans["detector"], found_lat = pending.result()
            lat.update(found_lat)
    t0 = time.perf_counter()
    if st.blind is None:
        st.blind = BlindZoneMemory(p)
    blind = st.blind.assess(frame, chans)
    own = raw_decision(chans, p)
    raw = apply_blind_zone(own, blind)
    blind["refused_go"] = raw["decision"] != own["decision"]
    shown = st.hysteresis.update(raw)
    lat["decide"] = _ms(t0)
    # the frame's wall time (stages in parallel overlap: not the sum of their latencies)
    lat["total"] = round(read_ms + (time.perf_counter() - start) * 1000.0, 2)
    if not frame.problems and not skipped:  # what a frame costs with every stage
        st.ema_ms = lat["total"] if st.ema_ms == 0 else 0.8 * st.ema_ms + 0.2 * lat["total"]
    row = {"schema": TIMELINE_SCHEMA, "frame": frame.index, "t": round(frame.t, 4),
           "decision": shown["decision"],
           "raw_decision": shown["raw_decision"], "allowed_m": shown["allowed_m"],
           "limited_by": shown.get("limited_by"),
           "obstacle": _slim(shown.get("obstacle")), "reason": shown["reason"],
           "held": shown["held"], "blind_zone": {k: v for k, v in blind.items() if k != "ok"},
           "problems": frame.problems, "skipped": skipped,
           "frames_skipped": frame.skipped_before,
           "channels": {k: _slim_channel(v) for k, v in chans.items()}, "latency_ms": lat}
    return row, heavy


def _ms(t0: float) -> float:
    return round((time.perf_counter() - t0) * 1000.0, 2)


def _slim(o: dict[str, Any] | None) -> dict[str, Any] | None:
    return None if o is None else {k: v for k, v in o.items() if k != "reason"} | (
        {"reason": o["reason"]} if "reason" in o else {})


def _slim_channel(c: dict[str, Any]) -> dict[str, Any]:
    out = {k: v for k, v in c.items() if k != "detections"}
    if "detections" in c:
        out["detections"] = [{"box": d["box"], "confidence": d["confidence"],
                              "nearest_bcd": d["nearest_bcd"], "valid": d["valid"],
                              "warning": d["warning"]} for d in c["detections"]]
    return out


def _stats(rows: list[dict[str, Any]]) -> dict[str, Any]:
    per: dict[str, Any] = {}
    for stage in (*STAGES, "total"):
        vals = [r["latency_ms"][stage] for r in rows if stage in r["latency_ms"]]
        if not vals:
            continue
        mean = float(np.mean(vals))
        per[stage] = {"runs": len(vals), "mean_ms": round(mean, 2),
                      "p95_ms": round(float(np.percentile(vals, 95)), 2),
                      "fps": round(1000.0 / mean, 2) if mean > 0 else None}
    total = per.get("total", {}).get("mean_ms") or 0.0
    for stage, s in per.items():
        if stage != "total" and total:
            s["share"] = round(s["mean_ms"] * s["runs"] / (total * per["total"]["runs"]), 4)
    return per


def summarize(rows: list[dict[str, Any]], wall_s: float, source: str, problems: list[str],
              stages: Stages, skipped: dict[str, int]) -> dict[str, Any]:
    decisions = ("GO", "WARN", "STOP", CANNOT)
    assessed = [r for r in rows if not r["problems"]]
    return {
        "source": source,
        "frames": len(rows),
        "frames_with_problems": len(rows) - len(assessed),
        # a live source's frames skipped on purpose (a newer one came): no decision row
        "frames_skipped": sum(r.get("frames_skipped", 0) for r in rows),
        "frames_budget_skipped_stages": sum(bool(r["skipped"]) for r in rows),
        "decisions": {d: sum(r["decision"] == d for r in rows) for d in decisions},
        "raw_decisions": {d: sum(r["raw_decision"] == d for r in rows) for d in decisions},
        "stages": _stats(assessed),
        "end_to_end_fps": round(len(rows) / wall_s, 2) if wall_s > 0 else None,
        "wall_s": round(wall_s, 3),
        "skipped_for_budget": skipped,
        "blind_zone": _blind_counts(rows, stages.ride),
        "detector": "on" if stages.detector is not None else "off (no --model)",
        "hazards": "on" if stages.hazards is not None else
                   f"not available: {stages.hazards_missing}",
        "params": _ride_params(stages.ride),
        "problems": problems,
    }


def _ride_params(p: RideParams) -> dict[str, Any]:
    """The loop's ``ride:`` keys for summary.json (not the tree's ``synth``/``evaluate``,
    which a ``RideSection`` carries beside them)."""
    keys = {f.name for f in dataclasses.fields(RideParams)}
    return {k: list(v) if isinstance(v, tuple) else v
            for k, v in dataclasses.asdict(p).items() if k in keys}


def _blind_counts(rows: list[dict[str, Any]], p: RideParams) -> dict[str, Any]:
    """Frames per blind-zone status, GOs it refused, and a warning when never verified."""
    counts: dict[str, int] = {}
    for r in rows:
        st = r["blind_zone"]["status"]
        counts[st] = counts.get(st, 0) + 1
    refused = sum(r["blind_zone"]["refused_go"] for r in rows)
    warning = None
    if counts.get("unverified"):
        warning = (f"the blind zone was unverified on {counts['unverified']} frames (the "
                   "source gives no odometry, or no hazard map ran): those frames are never "
                   "GO; ride.blind_zone: assume_clear rides on your word that the ground "
                   "next to the chair is clear (docs/ride.md)")
    elif counts.get("assumed_clear"):
        warning = (f"the blind zone was assumed clear, not seen, on "
                   f"{counts['assumed_clear']} frames (ride.blind_zone: assume_clear)")
    return {"mode": p.blind_zone, "frames": counts, "go_refused": refused,
            "warning": warning}


def summary_markdown(s: dict[str, Any]) -> str:
    lines = [f"# negobs ride: {s['source']}", "",
             f"{s['frames']} frames ({s['frames_with_problems']} with input problems, "
             f"{s['frames_skipped']} more skipped as stale: a newer frame had come), "
             f"{s['end_to_end_fps']} frames/s end to end (outputs included), "
             f"{s['wall_s']} s.", "",
             "| decision | frames | raw |", "|---|---:|---:|"]
    lines += [f"| {d} | {n} | {s['raw_decisions'][d]} |" for d, n in s["decisions"].items()]
    lines += ["", "| stage | runs | mean ms | p95 ms | frames/s | share |",
              "|---|---:|---:|---:|---:|---:|"]
    for stage, v in s["stages"].items():
        share = f"{v['share']:.0%}" if "share" in v else ""
        lines.append(f"| {stage} | {v['runs']} | {v['mean_ms']} | {v['p95_ms']} | "
                     f"{v['fps']} | {share} |")
    lines += ["", f"detector: {s['detector']}; hazard map: {s['hazards']}; "
              f"skipped for the budget: {s['skipped_for_budget'] or 'none'}"]
    b = s["blind_zone"]
    lines += ["", f"blind zone (ride.blind_zone: {b['mode']}): "
              + ", ".join(f"{k} {n}" for k, n in b["frames"].items())
              + f"; GO refused for it on {b['go_refused']} frames"]
    if b["warning"]:
        lines += ["", f"**{b['warning']}**"]
    if s["problems"]:
        lines += ["", f"## Input problems ({len(s['problems'])})", ""]
        lines += [f"- {p}" for p in s["problems"]]
    return "\n".join(lines) + "\n"


def run_ride(source: Any, stages: Stages, out: Path, *, video: bool = True,
             max_frames: int | None = None, progress: bool = True,
             budget: str | None = None) -> dict[str, Any]:
    """Run the loop over ``source``; write ``out``/timeline.jsonl, ride.mp4, summary.json/md."""
    p = stages.ride
    mode = budget or p.budget
    budget_on = mode == "always" or (mode == "live" and source.live)
    st = LoopState(Hysteresis(p))
    rows: list[dict[str, Any]] = []
    out.mkdir(parents=True, exist_ok=True)
    with contextlib.ExitStack() as stack:
        tl_tmp = stack.enter_context(atomic_path(out / "timeline.jsonl"))
        tl = stack.enter_context(open(tl_tmp, "w", encoding="utf-8"))
        vid_tmp = stack.enter_context(atomic_path(out / "ride.mp4")) if video else None
        writer = None
        show = stack.enter_context(_Progress(source, progress, max_frames))
        executor = stack.enter_context(ThreadPoolExecutor(
            1, thread_name_prefix="negobs-detector")) if p.parallel and stages.detector \
            is not None and "detector" in p.stages else None
        start = time.perf_counter()
        # a recording's next frames are read while this one is processed (a live camera's
        # come from its own queue); never past max_frames (a frame read counts its problems)
        frames = iter(source.frames()) if source.live else stack.enter_context(
            prefetched(itertools.islice(source.frames(), max_frames), PREFETCH))
        while max_frames is None or len(rows) < max_frames:
            t0 = time.perf_counter()
            try:
                frame = next(frames)
            except StopIteration:
                break
            row, heavy = process_frame(frame, stages, st, budget_on, _ms(t0), executor)
            rows.append(row)
            tl.write(json.dumps(row, allow_nan=False) + "\n")
            if video:
                img = annotate_frame(frame, row, heavy)
                if writer is None:
                    size = img.shape[1], img.shape[0]
                    writer = _open_writer(vid_tmp, getattr(source, "fps", 15.0), img)
                    stack.callback(writer.release)
                if (img.shape[1], img.shape[0]) != size:
                    img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
                writer.write(img)
            show.update(row)
        wall = time.perf_counter() - start
        if not rows:
            raise InputError("the source gave no frame", path=source.name)
    summary = summarize(rows, wall, source.name, list(source.problems), stages, st.skipped)
    atomic_write_json(out / "summary.json", summary)
    atomic_write_text(out / "summary.md", summary_markdown(summary))
    return summary


@contextlib.contextmanager
def prefetched(items: Iterable[Any], depth: int) -> Iterator[Iterator[Any]]:
    """``items`` in order, produced by a background thread at most ``depth`` ahead of the
    consumer (a bounded queue); the producer's exception is raised in the consumer, and
    leaving the context early stops the producer."""
    q: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()
    done = object()

    def put(item: Any) -> bool:
        while not stop.is_set():
            try:
                q.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        try:
            for item in items:
                if not put((None, item)):
                    return
        except BaseException as exc:  # handed to the consumer, raised there
            put((exc, None))
            return
        put((None, done))

    def consume() -> Iterator[Any]:
        while True:
            exc, item = q.get()
            if exc is not None:
                raise exc
            if item is done:
                return
            yield item

    worker = threading.Thread(target=produce, name="negobs-prefetch", daemon=True)
    worker.start()
    try:
        yield consume()
    finally:
        stop.set()
        worker.join()


def _open_writer(path: Path, fps: float, img: np.ndarray):
    h, w = img.shape[:2]
    return open_video_writer(path, fps, (w, h))


class _Progress:
    """A rich progress bar on a recording, one live status line on a camera."""

    def __init__(self, source: Any, enabled: bool, max_frames: int | None) -> None:
        self.source, self.enabled = source, enabled
        total = source.total if max_frames is None else min(source.total or max_frames,
                                                            max_frames)
        self.total = total
        self.bar = None

    def __enter__(self) -> _Progress:
        if not self.enabled:
            return self
        console = Console(stderr=True)
        if self.source.live:
            self.status = console.status("waiting for the camera...")
            self.status.__enter__()
        else:
            self.bar = Progress(TextColumn("ride"), BarColumn(), MofNCompleteColumn(),
                                TextColumn("{task.fields[line]}"), console=console,
                                transient=False)
            self.bar.__enter__()
            self.task = self.bar.add_task("ride", total=self.total, line="")
        return self

    def update(self, row: dict[str, Any]) -> None:
        if not self.enabled:
            return
        text = (f"frame {row['frame']} {row['decision']}"
                + (f" {row['allowed_m']:.2f} m" if row["allowed_m"] is not None else "")
                + f" ({row['latency_ms']['total']:.0f} ms)")
        if self.bar is not None:
            self.bar.update(self.task, advance=1, line=text)
        else:
            self.status.update(text + ": " + row["reason"][:80])

    def __exit__(self, *exc: Any) -> None:
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.__exit__(*exc)
        else:
            self.status.__exit__(*exc)
