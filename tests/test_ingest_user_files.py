"""A user's own files inside ingest's output folders are never deleted or replaced.

Temp files are known by the run token recorded before writing (negobs.core.io.temp_name), never
by the look of their name: a user's ``.IMG_0001.txt.original`` survives every run.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from negobs.core.errors import RefusedError
from negobs.core.io import sha256_file, temp_name
from negobs.pipeline.data.ingest import ingest
from test_ingest import manifest, photo

SRC = str(Path(__file__).resolve().parents[1] / "src")
#: A user's dotfiles and backups (two of them matched the old temp-file pattern).
USER_FILES = {"labels/.IMG_0001.txt.original": b"my original label\n",
              "images/.notes.20241231": b"notes\n",
              "images/IMG_0001.jpg~": b"editor backup\n",
              "images/.DS_Store": b"\x00\x00\x00\x01Bud1",
              "labels/.DS_Store": b"\x00\x00\x00\x01Bud1"}


def _put_user_files(out: Path) -> dict[str, str]:
    for rel, data in USER_FILES.items():
        (out / rel).write_bytes(data)
    return {rel: sha256_file(out / rel) for rel in USER_FILES}


def _user_files(out: Path) -> dict[str, str]:
    return {rel: sha256_file(out / rel) for rel in USER_FILES if (out / rel).is_file()}


def _dotfiles(out: Path) -> set[str]:
    return {p.relative_to(out).as_posix() for p in out.rglob(".*") if p.is_file()}


def test_users_dotfiles_and_backups_survive_ingest_and_reingest(tmp_path: Path) -> None:
    src, out = tmp_path / "src", tmp_path / "out"
    for i in range(3):
        photo(src / f"p{i}.jpg", seed=i)
    (src / "p0.txt").write_text("0 0.5 0.5 0.2 0.2\n")
    ingest([src], out, workers=1)
    before = _put_user_files(out)
    res = ingest([src], out, workers=1)  # re-ingest, nothing changed
    assert res.exit_code == 0 and _user_files(out) == before
    (src / "p2.jpg").unlink()  # its outputs are stale: removed, the user's files are not
    (src / "p0.txt").unlink()
    photo(src / "p3.jpg", seed=3)
    res = ingest([src], out, workers=2)
    assert res.exit_code == 0 and _user_files(out) == before
    assert res.report["counts"]["outputs_removed"] == 1  # images/p2.jpg
    assert not (out / "labels" / "p0.txt").exists()  # p0 reprocessed without its label
    assert sorted(p.name for p in (out / "images").glob("p*.jpg")) == [
        "p0.jpg", "p1.jpg", "p3.jpg"]
    listed = {p.file for p in res.problems if p.code == "not-written-by-negobs"}
    assert listed == {str(out / rel) for rel in USER_FILES}


def test_a_killed_ingest_then_a_rerun_removes_only_its_own_temp_file(tmp_path: Path) -> None:
    src, out = tmp_path / "src", tmp_path / "out"
    for i in range(3):
        photo(src / f"p{i}.jpg", seed=i)
    ingest([src], out, workers=1)
    before = _put_user_files(out)
    photo(src / "p1.jpg", seed=50)  # changed: reprocessed
    photo(src / "p3.jpg", seed=51)  # new
    child = subprocess.Popen([sys.executable, "-c", _KILLED_RUN, str(src), str(out)],
                             stdout=subprocess.PIPE, text=True,
                             env={**os.environ, "PYTHONPATH": SRC})
    try:
        assert child.stdout.readline().strip() == "writing"
        os.kill(child.pid, signal.SIGKILL)  # a kill in the middle of an atomic write
    finally:
        child.wait()
    pending = json.loads((out / ".ingest.pending").read_text())
    (token,) = pending["tokens"]
    left = temp_name("images/p3.jpg", token).as_posix()
    assert _dotfiles(out) - set(USER_FILES) == {  # what the killed run left
        ".negobs-output", ".negobs.lock", ".ingest.pending", ".manifest.previous.csv", left}
    res = ingest([src], out, workers=1)
    assert res.exit_code == 0
    assert {r["id"] for r in manifest(out)} == {"p0", "p1", "p2", "p3"}
    assert _user_files(out) == before
    users = {rel for rel in USER_FILES if rel.split("/")[1].startswith(".")}
    assert _dotfiles(out) == users | {".negobs-output", ".negobs.lock"}


#: Ingest in a child process that stops, half-way through writing p3's image, until killed.
_KILLED_RUN = """
import sys, time
from negobs.pipeline.data import ingest as mod
from negobs.core.io import atomic_path

real = mod._process_one

def slow(item, problems):
    if item["id"] == "p3":
        with atomic_path(mod.Path(item["out"]) / "images" / "p3.jpg") as tmp:
            tmp.write_bytes(b"half a jpeg")
            print("writing", flush=True)
            time.sleep(60)
    return real(item, problems)

mod._process_one = slow
mod.ingest([sys.argv[1]], sys.argv[2], workers=1)
"""


def test_a_users_file_where_ingest_would_write_is_refused_untouched(tmp_path: Path) -> None:
    src, out = tmp_path / "src", tmp_path / "out"
    photo(src / "p0.jpg")
    ingest([src], out, workers=1)
    photo(src / "p1.jpg", seed=1)
    (out / "labels" / "p1.xml").write_text("<my own notes/>\n")  # p1 has no VOC label
    with pytest.raises(RefusedError, match=r"would replace them \(labels/p1.xml\)"):
        ingest([src], out, workers=1)
    assert (out / "labels" / "p1.xml").read_text() == "<my own notes/>\n"
    assert not (out / "images" / "p1.jpg").exists()
