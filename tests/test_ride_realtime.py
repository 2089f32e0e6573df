"""Live sources that keep up: the keep-newest holder, a frame folder played in real time
(`negobs ride --realtime`), and the live camera's feed thread (a fake pipeline)."""

from __future__ import annotations

import json
import threading
import time
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import pytest

from negobs.cli import main
from negobs.deploy.ride.sources import Frame, Newest, RealtimeSource, _camera_feed


def test_newest_keeps_only_the_newest_and_counts_the_rest() -> None:
    holder = Newest()
    for i in range(3):
        holder.put(i)
    assert holder.get() == (2, 2)  # 0 and 1 skipped on purpose, counted on the one taken
    holder.put("lost 3", droppable=False)  # a frame the source lost: never replaced
    holder.put(4)
    holder.put(5)
    holder.close()
    assert [holder.get(), holder.get(), holder.get()] == [("lost 3", 0), (5, 1), None]
    assert (holder.offered, holder.skipped) == (6, 3)


def test_newest_raises_the_producers_error() -> None:
    holder = Newest()
    holder.put(1)
    holder.close(RuntimeError("camera unplugged"))
    assert holder.get() == (1, 0)
    with pytest.raises(RuntimeError, match="unplugged"):
        holder.get()


def test_newest_get_waits_for_the_producer() -> None:
    holder = Newest()
    threading.Timer(0.05, holder.put, args=(7,)).start()
    assert holder.get() == (7, 0)


def _slow_ride(ride_folder: Path, tmp_path: Path, monkeypatch, delay_s: float) -> dict:
    """A real-time ride (the recording's 10 frames/s) whose depth stage sleeps ``delay_s``."""
    import negobs.deploy.ride.loop as loop
    from test_ride_cli import stages_from

    slow = loop._depth_channels

    def sleepy(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        time.sleep(delay_s)
        return slow(*args, **kwargs)

    monkeypatch.setattr(loop, "_depth_channels", sleepy)
    stages = stages_from()
    stages = replace(stages, ride=replace(stages.ride, budget="live", target_fps=10000.0))
    src = RealtimeSource(ride_folder)
    summary = loop.run_ride(src, stages, tmp_path / "run", video=False, progress=False)
    summary["offered"], summary["holder_skipped"] = src.feed.offered, src.feed.skipped
    return summary


def test_a_slow_loop_skips_frames_counted_never_problem_frames(
        ride_folder: Path, tmp_path: Path, monkeypatch) -> None:
    summary = _slow_ride(ride_folder, tmp_path, monkeypatch, delay_s=0.25)  # 2.5 frame times
    rows = [json.loads(x) for x in (tmp_path / "run" / "timeline.jsonl").read_text()
            .splitlines()]
    assert summary["frames_skipped"] > 0
    assert summary["frames_skipped"] == summary["holder_skipped"]
    assert summary["frames"] + summary["frames_skipped"] == summary["offered"]
    assert summary["frames_with_problems"] == 0 and summary["problems"] == []
    assert summary["decisions"]["cannot_assess"] < summary["frames"]
    assert all(not r["problems"] for r in rows)
    frames = [r["frame"] for r in rows]
    assert rows[0]["frames_skipped"] == rows[0]["frame"] == 0
    assert frames == sorted(set(frames))  # the order is kept
    assert frames[-1] == summary["offered"] - 1  # the last frame is taken
    for prev, row in zip(rows, rows[1:], strict=False):
        assert row["frames_skipped"] == row["frame"] - prev["frame"] - 1  # the gap, counted
    # ride.budget: live applies to it (incline + edge on frames 1, 4, 7... when over)
    assert summary["skipped_for_budget"] or all(f % 3 == 1 for f in frames[1:])


def test_a_loop_that_keeps_up_skips_nothing(ride_folder: Path, tmp_path: Path,
                                            monkeypatch) -> None:
    src = RealtimeSource(ride_folder, speed=0.5)
    assert src.live and src.fps == pytest.approx(5.0)
    frames = list(src.frames())
    assert [f.index for f in frames] == list(range(src.total))
    assert src.feed.skipped == 0 and all(f.skipped_before == 0 for f in frames)


def test_ride_realtime_cli(ride_folder: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    assert main(["ride", str(ride_folder), "--realtime", "--out", str(out), "--quiet",
                 "--no-video", "--max-frames", "4"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["source"].endswith("(real time)") and "frames_skipped" in summary
    assert main(["ride", "camera", "--realtime", "--out", str(out), "--quiet"]) != 0
    assert "--realtime is for a frame folder" in capsys.readouterr().err


class _Depth:
    def __init__(self, n: int) -> None:
        self.n = n

    def get_frame_number(self) -> int:
        return self.n

    def get_timestamp(self) -> float:
        return 1000.0 + 33.0 * self.n

    def __bool__(self) -> bool:
        return True


class _Frameset:
    def __init__(self, n: int) -> None:
        self.n, self.kept = n, False

    def get_depth_frame(self) -> _Depth:
        return _Depth(self.n)

    def first_or_default(self, _stream: object) -> None:
        return None

    def keep(self) -> None:
        self.kept = True


class _Pipeline:
    """Framesets 0-5 and 8-9 (6 and 7 lost by the camera); ``stop`` set with the last."""

    def __init__(self, stop: threading.Event) -> None:
        self.numbers, self.stop = [0, 1, 2, 3, 4, 5, 8, 9], stop

    def try_wait_for_frames(self, _timeout_ms: int) -> tuple[bool, object]:
        if len(self.numbers) == 1:
            self.stop.set()
        return True, _Frameset(self.numbers.pop(0))


def test_camera_feed_keeps_the_newest_and_reports_lost_frames() -> None:
    holder, stop = Newest(), threading.Event()
    rs = SimpleNamespace(stream=SimpleNamespace(accel="accel"))
    _camera_feed(rs, _Pipeline(stop), holder, stop)  # the loop never took one meanwhile
    got = []
    while (item := holder.get()) is not None:
        got.append(item)
    # 0-5 replaced by the lost-frame notices (in order, never replaced), then the newest
    lost = [(g[0].index, g[1]) for g in got if isinstance(g[0], Frame)]
    assert lost == [(6, 6), (7, 0)]  # 0-5 skipped right before the notice of 6
    assert all(g[0].dropped for g in got if isinstance(g[0], Frame))
    packed = [g for g in got if not isinstance(g[0], Frame)]
    assert [(p[0][1], p[1]) for p in packed] == [(9, 1)] and packed[0][0][0].kept
    assert [g[1] for g in got] == [6, 0, 1] and holder.skipped == 7


def _bench():
    import importlib.util

    path = Path(__file__).parents[1] / "benchmarks" / "bench_ride.py"
    spec = importlib.util.spec_from_file_location("bench_ride", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_bench_states_the_goal_and_the_gap() -> None:
    goal_check = _bench().goal_check
    run = {"fps": 29.6, "recording_fps": 30.03, "frames_offered": 30, "frames_processed": 30,
           "frames_skipped_stale": 0, "frames_budget_skipped_stages": 0, "skipped": {}}
    assert goal_check(run, 30.0) == {"fps": 30.0, "every_stage_every_frame": True,
                                     "met": True, "missing": [], "gap": None}  # kept up
    slow = {**run, "fps": 14.5, "frames_processed": 15, "frames_skipped_stale": 15,
            "frames_budget_skipped_stages": 10, "skipped": {"incline": 10, "edge": 10}}
    g = goal_check(slow, 30.0)
    assert not g["met"] and g["gap"].startswith("gap: 14.5 frames/s end to end, 15.5 short")
    assert "15 of 30 frames skipped as stale" in g["gap"]
    assert "the budget skipped stages on 10 of 15 frames" in g["gap"]
    # the video's goal (20) is below the recording's rate: skipping stale frames is allowed,
    # skipping stages is not
    video = goal_check({**slow, "fps": 21.0, "frames_budget_skipped_stages": 0}, 20.0)
    assert video["met"] and video["gap"] is None
    assert not goal_check({**slow, "fps": 21.0}, 20.0)["met"]
