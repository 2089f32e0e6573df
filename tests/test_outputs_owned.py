"""Only what negobs wrote is removed or replaced; two runs at once; verify on hostile input."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from negobs.cli import main
from negobs.core.errors import RefusedError
from negobs.core.io import sha256_file
from negobs.pipeline.data.ingest import ingest
from test_ingest import photo
from test_labels_validate import make_dataset
from test_release_build import _project

SRC = str(Path(__file__).resolve().parents[1] / "src")


def test_a_users_folder_as_out_is_refused_untouched(tmp_path: Path) -> None:
    src, out = tmp_path / "src", tmp_path / "mine"
    photo(src / "a.jpg")
    photo(out / "images" / "holiday.jpg", seed=3)
    (out / "labels").mkdir()
    (out / "labels" / "holiday.txt").write_text("my notes\n")
    before = {p: sha256_file(p) for p in out.rglob("*") if p.is_file()}
    with pytest.raises(RefusedError, match="not written by negobs"):
        ingest([src], out, workers=1)
    after = {p: sha256_file(p) for p in out.rglob("*") if p.is_file()}
    assert after == before | {out / ".negobs.lock": sha256_file(out / ".negobs.lock")}
    assert not (out / "manifest.csv").exists()  # only the (empty) lock file was added


def test_foreign_file_in_a_negobs_folder_is_left_and_listed(tmp_path: Path) -> None:
    src, out = tmp_path / "src", tmp_path / "out"
    photo(src / "a.jpg")
    photo(src / "b.jpg", seed=1)
    ingest([src], out, workers=1)
    photo(out / "images" / "dropped-in.jpg", seed=4)
    (src / "b.jpg").unlink()
    res = ingest([src], out, workers=1)
    assert sorted(p.name for p in (out / "images").iterdir()) == ["a.jpg", "dropped-in.jpg"]
    assert res.report["counts"]["outputs_removed"] == 1  # b.jpg: ours
    assert any(p.code == "not-written-by-negobs" for p in res.problems)


def test_ingest_lock_is_held_across_processes(tmp_path: Path) -> None:
    src, out = tmp_path / "src", tmp_path / "out"
    photo(src / "a.jpg")
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from negobs.core.io import exclusive_lock\n"
         "with exclusive_lock(sys.argv[1], 'test'):\n print('held', flush=True)\n"
         " time.sleep(30)", str(out)],
        stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": SRC})
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(RefusedError, match="another negobs command"):
            ingest([src], out, workers=1)
    finally:
        holder.kill()
        holder.wait()
    assert ingest([src], out, workers=1).exit_code == 0
    assert (out / ".negobs.lock").exists()  # never unlinked (that would split the lock)


def test_labels_convert_never_replaces_a_source_or_a_users_folder(tmp_path: Path) -> None:
    labels, images = make_dataset(tmp_path / "ds")
    ds = tmp_path / "ds"
    (ds / "yolo").mkdir()
    for p in labels.glob("*.txt"):
        (ds / "yolo" / p.name).write_bytes(p.read_bytes())
    (ds / "yolo" / "notes.md").write_text("mine\n")
    before = {p.name: sha256_file(p) for p in (ds / "yolo").iterdir()}
    assert main(["labels", "convert", str(ds / "yolo"), "--images", str(images),
                 "--out", str(ds), "--from", "yolo"]) == 2  # the output is the source
    assert main(["labels", "convert", str(labels), "--images", str(images),
                 "--out", str(ds)]) == 5  # DS/yolo exists and is not negobs's
    assert {p.name: sha256_file(p) for p in (ds / "yolo").iterdir()} == before
    out = tmp_path / "out"
    for _ in range(2):  # negobs's own output folder is replaced on the next run
        assert main(["labels", "convert", str(labels), "--images", str(images),
                     "--out", str(out)]) == 0


def test_verify_ignores_reader_caches_and_refuses_bad_text(tmp_path: Path, capsys) -> None:
    from negobs.pipeline.release.build import build_release, verify_release

    root = _project(tmp_path, ["v1", "v2", "v3"])
    rel = Path(build_release("1.0.0", root, tag=False, push=False, check_dvc=False)["folder"])
    (rel / "labels/train.cache").write_bytes(b"ultralytics cache")
    (rel / "images/train/v2.npy").write_bytes(b"\x93NUMPY")
    report = verify_release(rel)
    assert report["problems"] == [] and sorted(report["ignored"]) == [
        "images/train/v2.npy", "labels/train.cache"]
    (rel / "stray.txt").write_text("x")
    assert [p["file"] for p in verify_release(rel)["problems"]] == ["stray.txt"]
    (rel / "SHA256SUMS").write_bytes(b"\xff\xfe\x00bad")
    assert main(["release", "verify", str(rel)]) == 3
    assert "SHA256SUMS" in capsys.readouterr().err


def test_datasheet_of_an_all_synthetic_release(tmp_path: Path) -> None:
    from negobs.pipeline.release.build import build_release

    root = _project(tmp_path, ["s1", "s2", "s3"])
    manifest = root / "data/manifest.csv"
    lines = manifest.read_text().splitlines()
    manifest.write_text("\n".join([lines[0] + ",source_root"] + [
        ln.replace("alice,CC-BY-4.0", "unknown,unknown") + ",data/synthetic"
        for ln in lines[1:]]) + "\n")
    (root / "data/synthetic").mkdir()
    (root / "data/synthetic/scenes.json").write_text("[]")
    rel = Path(build_release("1.0.0", root, tag=False, push=False, check_dvc=False)["folder"])
    sheet = (rel / "README.md").read_text()
    assert "3 images are synthetic" in sheet
    assert "contributed in batches" not in sheet and "| unknown |" not in sheet
    assert "| negobs-synth | 3 |" in sheet
    assert "Every image is licensed Apache-2.0" in sheet  # negobs made them: its licence
    assert "Images by: negobs-synth (Apache-2.0, 3 images)." in sheet
    assert (rel / "manifest.csv").read_text().count(",synthetic") == 3


def test_results_record_no_machine_paths(tmp_path: Path) -> None:
    import runpy

    repo = Path(__file__).resolve().parents[1]
    # one helper for every benchmark (bench_peer and bench_real_combos import it)
    recorded_path = runpy.run_path(str(repo / "benchmarks" / "bench_peer.py"))["recorded_path"]
    work = tmp_path / "negobs-peer-x"
    assert recorded_path(work / "data/splits/test.txt", work) == "data/splits/test.txt"
    assert recorded_path(repo / "export/tinyyolo.onnx", work) == "export/tinyyolo.onnx"
    assert recorded_path(tmp_path / "elsewhere/m.onnx", work) == "<outside>/m.onnx"
    assert recorded_path(tmp_path / "sets/a", placeholder="<datasets>") == "<datasets>/a"
    assert recorded_path(Path("lists/test_a.txt"), work) == "lists/test_a.txt"  # as given
    committed = [p for p in sorted((repo / "eval/results").iterdir()) if p.is_file()]
    assert committed
    for path in committed:  # the committed results: paths relative to the repo or <placeholders>
        text = path.read_text(encoding="utf-8")
        assert "/tmp/" not in text and "/work/" not in text, path
