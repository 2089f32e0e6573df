"""Atomic output and the error type."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from negobs.core.errors import InputError, NegobsError
from negobs.core.io import (
    atomic_dir,
    atomic_path,
    atomic_write_json,
    atomic_write_text,
    sha256_file,
)


def test_atomic_write_replaces_and_leaves_no_temp(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "out.json"
    atomic_write_json(target, {"a": 1})
    atomic_write_json(target, {"a": 2})
    assert json.loads(target.read_text()) == {"a": 2}
    assert sorted(p.name for p in target.parent.iterdir()) == ["out.json"]


def test_atomic_path_keeps_old_file_when_writer_fails(tmp_path: Path) -> None:
    target = tmp_path / "model.bin"
    atomic_write_text(target, "old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half-written")
        raise RuntimeError("crash halfway")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["model.bin"]


def test_atomic_path_keeps_suffix_for_extension_sniffing_writers(tmp_path: Path) -> None:
    with atomic_path(tmp_path / "x.png") as tmp:
        assert tmp.suffix == ".png"
        tmp.write_bytes(b"data")
    assert (tmp_path / "x.png").read_bytes() == b"data"


def test_atomic_dir_swaps_whole_directory(tmp_path: Path) -> None:
    out = tmp_path / "release"
    with atomic_dir(out) as d:
        (d / "a.txt").write_text("1")
    with pytest.raises(KeyError), atomic_dir(out) as d:
        (d / "b.txt").write_text("2")
        raise KeyError("interrupted")
    assert sorted(os.listdir(out)) == ["a.txt"]
    assert sorted(os.listdir(tmp_path)) == ["release"]
    with atomic_dir(out) as d:
        (d / "c.txt").write_text("3")
    assert sorted(os.listdir(out)) == ["c.txt"]


def test_sha256_file(tmp_path: Path) -> None:
    p = tmp_path / "f"
    p.write_bytes(b"abc")
    assert sha256_file(p) == "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"


def test_error_names_file_line_and_field() -> None:
    err = InputError("not a number", path="a/b.txt", line=3, field="cx")
    assert str(err) == "a/b.txt: line 3, field 'cx': not a number"
    assert err.exit_code == 3
    assert str(NegobsError("plain")) == "plain"


@pytest.mark.parametrize("umask", [0o022, 0o027])
def test_outputs_get_the_users_umask_not_tempfiles_0600(tmp_path: Path, umask: int) -> None:
    old = os.umask(umask)
    try:
        text = atomic_write_text(tmp_path / "summary.json", "{}\n")
        with atomic_path(tmp_path / "model.onnx") as tmp:
            tmp.write_bytes(b"onnx")
        with atomic_dir(tmp_path / "eval") as d:
            (d / "metrics.json").write_text("{}")
        with atomic_dir(tmp_path / "eval") as d:  # replacing an existing folder
            (d / "metrics.json").write_text("{}")
    finally:
        os.umask(old)
    for f in (text, tmp_path / "model.onnx", tmp_path / "eval" / "metrics.json"):
        assert f.stat().st_mode & 0o777 == 0o666 & ~umask, f
    assert (tmp_path / "eval").stat().st_mode & 0o777 == 0o777 & ~umask
    assert sorted(os.listdir(tmp_path)) == ["eval", "model.onnx", "summary.json"]


def test_temp_token_names_the_temp_file_a_killed_write_leaves(tmp_path: Path) -> None:
    from negobs.core.io import new_token, temp_name, temp_token

    token = new_token()
    with temp_token(token), atomic_path(tmp_path / "images" / "a.jpg") as tmp:
        assert tmp == temp_name(tmp_path / "images" / "a.jpg", token)
        assert tmp.name == f".a.jpg.{token}.jpg"
        tmp.write_bytes(b"x")
    with atomic_path(tmp_path / "b.txt") as tmp:  # outside: a random name
        assert tmp.name.startswith(".b.txt.") and token not in tmp.name
        tmp.write_text("y")
    assert (tmp_path / "images" / "a.jpg").read_bytes() == b"x"
