"""The ride video: H.264 (yuv420p) that browsers play, and a banner that says what limits
the shown decision (the text, not the pixels)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from negobs.core.errors import InputError
from negobs.deploy.ride.annotate import banner_lines, go_limit
from negobs.deploy.runtime.media import open_video_writer

av = pytest.importorskip("av")


def _probe(path: Path) -> tuple[str, str, int, int, int]:
    """(codec, pixel format, width, height, decoded frames) of a video file."""
    with av.open(str(path)) as box:
        stream = box.streams.video[0]
        frames = sum(1 for _ in box.decode(stream))
        return (stream.codec_context.name, stream.codec_context.pix_fmt, stream.width,
                stream.height, frames)


def test_writer_makes_h264_yuv420p_with_even_size(tmp_path: Path) -> None:
    path = tmp_path / "odd.mp4"
    writer = open_video_writer(path, 15.0, (65, 49))  # odd: padded to 66 x 50
    for i in range(7):
        writer.write(np.full((49, 65, 3), 30 * i, np.uint8))
    writer.release()
    writer.release()  # twice: nothing more
    assert _probe(path) == ("h264", "yuv420p", 66, 50, 7)
    data = path.read_bytes()
    assert data.find(b"moov") < data.find(b"mdat")  # faststart: a browser plays it at once
    with pytest.raises(ValueError, match="frame is 10x10"):
        open_video_writer(tmp_path / "b.mp4", 15.0, (20, 20)).write(np.zeros((10, 10, 3),
                                                                               np.uint8))


def test_writer_refuses_what_it_cannot_write(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no video codec for '.gif'"):
        open_video_writer(tmp_path / "a.gif", 15.0, (64, 48))
    for fps in (0, float("inf"), float("nan")):
        with pytest.raises(InputError, match="frames/s"):
            open_video_writer(tmp_path / "a.mp4", fps, (64, 48))
    assert not (tmp_path / "a.mp4").exists()


def test_ride_video_is_h264_with_a_frame_per_row(ride_folder: Path, tmp_path: Path) -> None:
    from negobs.cli import main

    out = tmp_path / "run"
    assert main(["ride", str(ride_folder), "--out", str(out), "--quiet",
                 "--max-frames", "6"]) == 0
    rows = (out / "timeline.jsonl").read_text().splitlines()
    codec, pix_fmt, w, h, n = _probe(out / "ride.mp4")
    assert (codec, pix_fmt, n) == ("h264", "yuv420p", len(rows)) and n == 6
    assert w % 2 == 0 and h % 2 == 0
    assert not list(out.glob(".ride.mp4.*"))  # the temp file was renamed
    assert all(json.loads(r)["frame"] == i for i, r in enumerate(rows))


def _row(decision: str, reason: str, **kw) -> dict:
    return {"decision": decision, "reason": reason, "allowed_m": kw.pop("allowed_m", None),
            "obstacle": kw.pop("obstacle", None), "held": kw.pop("held", False), **kw}


def test_banner_names_what_limits_a_go() -> None:
    own = _row("GO", "GO 1.52 m (hazards: ground in view up to here)", allowed_m=1.52)
    assert banner_lines(own) == ["GO 1.52 m", "limited by: hazard map: ground in view up to "
                                              "here"]
    old = _row("GO", "GO 0.73 m (as seen 2 frames ago: edge: edge (curb) at 1.73 m; this "
                     "frame: GO 0.83 m (hazards: ground in view up to here))", allowed_m=0.73)
    assert go_limit(old) == "edge: edge (curb) at 1.73 m (2 frames ago)"
    unconfirmed = _row("GO", "GO 0.80 m: WARN not confirmed (1 of the last 3 frames, 2 "
                             "needed; pothole at 1.80 m (detector))", allowed_m=0.8)
    assert go_limit(unconfirmed) == "pothole at 1.80 m (detector) (WARN not confirmed)"
    # the loop's structured field wins over the reason's words
    assert go_limit({**own, "limited_by": "detector: pothole at 2.52 m"}) == (
        "detector+depth: pothole at 2.52 m")


def test_banner_of_an_alarm_and_of_cannot_assess() -> None:
    ob = {"kind": "pothole", "distance_m": 0.84, "channel": "detector"}
    stop = _row("STOP", "pothole at 0.84 m (detector)", obstacle=ob)
    assert banner_lines(stop) == ["STOP - pothole 0.84 m (detector+depth)", ""]
    held = _row("STOP", "held STOP: pothole at 0.84 m (detector) (1 frame ago); ...",
                obstacle=ob, held=True)
    assert banner_lines(held)[1].startswith("held STOP: pothole")
    cannot = _row("cannot_assess", "edge: no ground in view")
    assert banner_lines(cannot) == ["CANNOT ASSESS", "edge: no ground in view"]
