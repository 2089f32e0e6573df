"""From a fresh project: add a batch, bring labels back, release 1.0.0 and 1.1.0, verify, diff.

A real git + DVC project in ``tmp_path`` with the repo's curation stages (ingest, labels,
split, stats) and a local directory DVC remote; `dvc repro` runs the real `negobs` stages.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from PIL import Image

from negobs.cli import main
from negobs.pipeline.release.build import build_release
from negobs.pipeline.release.dvc import dvc_bin
from test_add_batch import reencoded, smooth_photo, snapshot

REPO = Path(__file__).resolve().parents[1]
CURATION = ("ingest", "labels", "split", "stats")

pytestmark = pytest.mark.skipif(shutil.which("git") is None, reason="needs git")


def sh(root: Path, *cmd: str) -> str:
    env = {"PATH": f"{Path(sys.executable).parent}:/usr/bin:/bin", "HOME": str(root.parent),
           "DVC_NO_ANALYTICS": "1", "GIT_AUTHOR_DATE": "2026-01-01T00:00:00Z",
           "GIT_COMMITTER_DATE": "2026-01-01T00:00:00Z",
           # the stages run the negobs under test (a source tree given on PYTHONPATH)
           **{k: os.environ[k] for k in ("PYTHONPATH",) if k in os.environ}}
    proc = subprocess.run(list(cmd), cwd=root, capture_output=True, text=True, env=env)
    assert proc.returncode == 0, f"{cmd}: {proc.stderr[-2000:]}"
    return proc.stdout


def commit(root: Path, message: str) -> None:
    sh(root, "git", "add", "-A")
    sh(root, "git", "commit", "-qm", message, "--allow-empty")


def run_stages(root: Path) -> None:
    """The curation stages' commands from dvc.yaml, in process (what `dvc repro` runs)."""
    stages = yaml.safe_load((root / "dvc.yaml").read_text())["stages"]
    for name in CURATION:
        assert main(shlex.split(stages[name]["cmd"])[1:]) == 0, name


def fresh_project(tmp: Path, dvc: bool) -> Path:
    """git init (+ dvc init), the repo's params.yaml and curation stages, 4 synthetic photos.

    Without ``dvc`` the stages run in process (fast); with it `dvc repro` runs them.
    """
    root = tmp / "proj"
    (root / "data/synthetic").mkdir(parents=True, exist_ok=True)
    (root / "data/raw").mkdir(parents=True, exist_ok=True)
    shutil.copy(REPO / "data/raw/README.md", root / "data/raw/README.md")
    shutil.copy(REPO / "params.yaml", root / "params.yaml")
    stages = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]
    trimmed = {}
    for name in CURATION:
        stage = dict(stages[name])
        stage["deps"] = [d for d in stage["deps"] if not str(d).startswith(("src/",
                         "data/synthetic/scenes.json"))]
        trimmed[name] = stage
    (root / "dvc.yaml").write_text(yaml.safe_dump({"stages": trimmed}, sort_keys=False))
    for k in range(4):
        (root / f"data/synthetic/s{k}.jpg").write_bytes(smooth_photo(100 + k))
        (root / f"data/synthetic/s{k}.txt").write_text("0 0.5 0.5 0.3 0.2\n")
    (root / "data/synthetic/classes.txt").write_text("pothole\n")
    sh(root, "git", "init", "-q")
    sh(root, "git", "config", "user.email", "t@example.org")
    sh(root, "git", "config", "user.name", "t")
    if dvc:
        sh(root, dvc_bin(), "init", "-q")
        sh(root, dvc_bin(), "config", "core.analytics", "false")
        sh(root, dvc_bin(), "remote", "add", "-d", "local", str(tmp / "dvc-storage"))
        sh(root, dvc_bin(), "repro", "stats")
    else:
        run_stages(root)
    commit(root, "pipeline")
    return root


def manifest_rows(root: Path) -> dict[str, dict[str, str]]:
    text = (root / "data/manifest.csv").read_text()
    return {r["id"]: r for r in csv.DictReader(io.StringIO(text))}


def ids_of_split(root: Path, split: str) -> set[str]:
    return {Path(x).stem for x in (root / f"data/splits/{split}.txt").read_text().split()}


@pytest.fixture(params=["library", pytest.param("dvc", marks=pytest.mark.slow)])
def with_dvc(request) -> bool:  # noqa: ANN001
    """``library``: stages in process, no DVC (fast); ``dvc``: real `dvc repro`/`push`."""
    return request.param == "dvc"


def test_add_label_release_verify_diff(tmp_path: Path, monkeypatch, capsys,
                                       with_dvc: bool) -> None:
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1767225600")
    (tmp_path / "proj").mkdir()
    monkeypatch.chdir(tmp_path / "proj")  # the stages' commands use relative paths
    root = fresh_project(tmp_path, with_dvc)
    opts = [] if with_dvc else ["--no-repro"]

    def after_add() -> None:
        if not with_dvc:
            run_stages(root)

    def release(version: str) -> None:
        if with_dvc:
            assert main(["release", version, "--root", str(root)]) == 0
        else:
            build_release(version, root, tag=True, push=False, check_dvc=False)
    syn = root / "data/synthetic"

    # --- batch 1: one labelled photo, two unlabelled (one near-duplicate of the dataset),
    # an exact duplicate of the dataset and one within the batch
    c1 = tmp_path / "alice"
    c1.mkdir()
    (c1 / "a1.jpg").write_bytes(smooth_photo(201))
    (c1 / "a1.txt").write_text("0 0.4 0.4 0.2 0.2\n")
    (c1 / "a2.jpg").write_bytes(smooth_photo(202, gps=True))
    (c1 / "near.jpg").write_bytes(reencoded((syn / "s1.jpg").read_bytes()))
    shutil.copy(syn / "s2.jpg", c1 / "copy.jpg")
    shutil.copy(c1 / "a2.jpg", c1 / "a2copy.jpg")
    before = snapshot(c1)
    rc = main(["add", str(c1), "--contributor", "Alice Example", "--licence", "CC-BY-4.0",
               "--batch", "alice-1", "--root", str(root), *opts])
    after_add()
    err = capsys.readouterr().err
    assert rc == 1  # exact duplicates refused (listed); the rest was added
    assert "copy.jpg: refused: exact duplicate of data/synthetic/s2.jpg" in err
    assert "a2copy.jpg: refused: exact duplicate of" in err
    assert "near-duplicates" in err and "near.jpg" in err
    assert (root / "data/raw/alice-1.dvc").is_file() == with_dvc
    rows = manifest_rows(root)
    assert rows["raw__alice-1__a1"]["contributor"] == "Alice Example"
    assert rows["raw__alice-1__a1"]["licence"] == "CC-BY-4.0"
    assert "raw__alice-1__a2" not in rows  # unlabelled photos wait for their labels
    commit(root, "batch alice-1")

    # --- labels back (in the frame of the queued 412-px images)
    queue = root / "data/labelling/alice-1"
    (queue / "labels/a2.txt").write_text("0 0.5 0.5 0.2 0.2\n")
    (queue / "labels/near.txt").write_text("0 0.5 0.5 0.3 0.2\n")
    assert main(["add", "--labels", str(queue / "labels"), "--batch", "alice-1",
                 "--root", str(root), *opts]) == 0
    after_add()
    rows = manifest_rows(root)
    near, s1 = rows["raw__alice-1__near"], rows["synthetic__s1"]
    assert near["duplicate_group"] and near["duplicate_group"] == s1["duplicate_group"]
    group = {"raw__alice-1__near", "synthetic__s1"}  # a duplicate group stays whole
    assert any(group <= ids_of_split(root, split) for split in ("train", "val", "test"))
    for r in rows.values():  # outputs carry no EXIF (so no GPS)
        if not r["duplicate_of"]:
            assert not Image.open(root / "data" / r["output_path"]).getexif()
    commit(root, "labels alice-1")

    # --- release 1.0.0
    release("1.0.0")
    rel1 = root / "releases/1.0.0"
    assert len(list(rel1.glob("images/*/*.jpg"))) == 7
    tags = sh(root, "git", "tag").split()
    assert tags == ["dataset-v1.0.0"]
    if with_dvc:
        assert any((tmp_path / "dvc-storage").rglob("*"))  # pushed to the local remote
    assert main(["release", "1.0.0", "--root", str(root)]) == 5  # never overwritten
    assert main(["release", "1.0", "--root", str(root)]) == 2

    # --- batch 2 (keeps location): a name colliding with batch 1 is refused, nothing added
    c2 = tmp_path / "bob"
    c2.mkdir()
    (c2 / "q1.jpg").write_bytes(smooth_photo(301, gps=True))
    (c2 / "q1.txt").write_text("0 0.5 0.5 0.2 0.2\n0 0.2 0.2 0.1 0.1\n")
    (c2 / "q2.jpg").write_bytes(smooth_photo(302))
    (c2 / "q2.txt").write_text("0 0.6 0.6 0.2 0.2\n")
    (c2 / "a1.jpg").write_bytes(smooth_photo(303))
    assert main(["add", str(c2), "--contributor", "Bob", "--licence", "CC0-1.0", "--batch",
                 "bob-1", "--keep-location", "--root", str(root), *opts]) == 3
    assert not (root / "data/raw/bob-1").exists()
    (c2 / "a1.jpg").unlink()
    assert main(["add", str(c2), "--contributor", "Bob", "--licence", "CC0-1.0", "--batch",
                 "bob-1", "--keep-location", "--root", str(root), *opts]) == 0
    after_add()
    if with_dvc:  # refused until the data is committed (git), and while DVC sees changes
        assert main(["release", "1.1.0", "--root", str(root)]) == 5
        commit(root, "batch bob-1")
        label = root / "data/raw/bob-1/q2.txt"
        good = label.read_text()
        label.write_text("0 0.6 0.6 0.3 0.3\n")
        assert main(["release", "1.1.0", "--root", str(root)]) == 5
        assert "not committed to DVC" in capsys.readouterr().err
        label.write_text(good)
        assert not (root / "releases/1.1.0").exists()
    commit(root, "batch bob-1")

    # --- the same release built twice gives the same archive (same commit, same data)
    other = tmp_path / "other-releases"
    other.mkdir()
    shutil.copytree(rel1, other / "1.0.0")
    twin = build_release("1.1.0", root, releases_dir=other, tag=False, push=False,
                         check_dvc=with_dvc)
    release("1.1.0")
    archive = root / "releases/negobs-dataset-1.1.0.tar.gz"
    assert hashlib.sha256(archive.read_bytes()).hexdigest() == twin["archive_sha256"]
    assert sh(root, "git", "tag").split() == ["dataset-v1.0.0", "dataset-v1.1.0"]

    rel2 = root / "releases/1.1.0"
    manifest = {r["id"]: r for r in csv.DictReader(io.StringIO(
        (rel2 / "manifest.csv").read_text()))}
    assert manifest["raw__bob-1__q1"]["location"] == "51.291667,-1.083333"
    assert manifest["raw__alice-1__a2"]["location"] == ""  # added without --keep-location
    assert manifest["raw__bob-1__q1"]["contributor"] == "Bob"
    assert manifest["raw__alice-1__a1"]["batch"] == "alice-1"
    readme = (rel2 / "README.md").read_text()
    assert "| Bob | 2 |" in readme and "| CC0-1.0 | 2 |" in readme
    assert "| Bob | CC0-1.0 | 2 |" in readme  # the batch table
    changelog = (rel2 / "CHANGELOG.md").read_text()
    assert "- images added: 2" in changelog and "- boxes added: 3" in changelog

    # --- verify both (folder and archive), diff them
    for target in ("1.0.0", "1.1.0", str(archive)):
        assert main(["release", "verify", target, "--releases-dir",
                     str(root / "releases")]) == 0
    capsys.readouterr()
    assert main(["release", "diff", "1.0.0", "1.1.0", "--releases-dir",
                 str(root / "releases"), "--json", str(tmp_path / "diff.json")]) == 0
    assert "1.0.0 -> 1.1.0" in capsys.readouterr().out
    d = json.loads((tmp_path / "diff.json").read_text())
    assert d["added"] == ["raw__bob-1__q1", "raw__bob-1__q2"]
    assert (d["images_removed"], d["images_relabelled"], d["boxes_added"]) == (0, 0, 3)
    assert snapshot(c1) == before  # the contributor's files were never touched
