"""Dataset releases on a small project laid out as the pipeline leaves it."""

from __future__ import annotations

import hashlib
import io
import subprocess
import tarfile
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from negobs.cli import main
from negobs.core.errors import InputError, RefusedError, UsageError
from negobs.pipeline.release.archive import build_archive, safe_members
from negobs.pipeline.release.build import build_release, verify_release
from negobs.pipeline.release.version import parse_version


def _project(root: Path, ids: list[str], boxes: dict[str, str] | None = None) -> Path:
    """A project after `dvc repro`: images, canonical labels, splits, manifest, report."""
    boxes = boxes or {}
    for d in ("data/images", "labels/yolo", "data/splits", "eval/dataset"):
        (root / d).mkdir(parents=True, exist_ok=True)
    rows = ["id,source_sha256,contributor,licence,capture_time,duplicate_group"]
    train, val = [], []
    rng = np.random.default_rng(0)
    for n, i in enumerate(ids):
        img = (rng.random((40, 60, 3)) * 255).astype(np.uint8)
        Image.fromarray(img).save(root / "data/images" / f"{i}.jpg", quality=90)
        (root / "labels/yolo" / f"{i}.txt").write_text(boxes.get(i, "0 0.5 0.5 0.2 0.2\n"))
        rows.append(f"{i},{'ab' * 32},alice,CC-BY-4.0,,g{n}")
        (val if n % 5 == 0 else train).append(f"data/images/{i}.jpg")
    (root / "data/manifest.csv").write_text("\n".join(rows) + "\n")
    (root / "data/splits/train.txt").write_text("\n".join(train) + "\n")
    (root / "data/splits/val.txt").write_text("\n".join(val) + "\n")
    (root / "labels/classes.txt").write_text("pothole\n")
    (root / "labels/report.json").write_text('{"files_checked": 1, "problems": []}')
    (root / "eval/dataset/stats.json").write_text(f'{{"images": {len(ids)}}}')
    return root


def _git_init(root: Path) -> None:
    for cmd in (["init", "-q"], ["config", "user.email", "t@t"], ["config", "user.name", "t"],
                ["add", "-A"], ["commit", "-qm", "data"]):
        subprocess.run(["git", *cmd], cwd=root, check=True, capture_output=True)


def test_semver() -> None:
    assert parse_version("1.2.3-rc.1") < parse_version("1.2.3") < parse_version("1.10.0")
    for bad in ("1.0", "v1.0.0", "01.0.0", "1.0.0+build", "latest", "../1.0.0"):
        with pytest.raises(UsageError):
            parse_version(bad)


def test_release_is_byte_reproducible_and_verifies(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    sums = []
    for name in ("a", "b"):
        root = _project(tmp_path / name, [f"img{k}" for k in range(10)])
        result = build_release("1.0.0", root, tag=False, push=False, check_dvc=False)
        sums.append(result["archive_sha256"])
        report = verify_release(Path(result["archive"]))
        assert report["problems"] == [] and report["archive_sha256_ok"] is True
        assert verify_release(Path(result["folder"]))["problems"] == []
    assert sums[0] == sums[1]
    rel = tmp_path / "a/releases/1.0.0"
    assert (rel / "dataset.yaml").read_text().startswith("# Ultralytics")
    assert len(list((rel / "images/train").iterdir())) == 8
    assert "| total | 10 | 10 |" in (rel / "README.md").read_text()


def test_release_refuses_existing_version_dirty_validation_and_bad_semver(tmp_path: Path
                                                                           ) -> None:
    root = _project(tmp_path, ["x1", "x2"])
    build_release("1.0.0", root, tag=False, push=False, check_dvc=False)
    before = hashlib.sha256((root / "releases/negobs-dataset-1.0.0.tar.gz").read_bytes())
    with pytest.raises(RefusedError, match="already exists"):
        build_release("1.0.0", root, tag=False, push=False, check_dvc=False)
    after = hashlib.sha256((root / "releases/negobs-dataset-1.0.0.tar.gz").read_bytes())
    assert before.hexdigest() == after.hexdigest()
    (root / "labels/report.json").write_text(
        '{"files_checked": 1, "problems": [{"file": "x1.txt", "line": 1, "code": "nan", '
        '"severity": "error", "message": "NaN"}]}'
    )
    with pytest.raises(RefusedError, match="not clean"):
        build_release("1.1.0", root, tag=False, push=False, check_dvc=False)
    assert not (root / "releases/1.1.0").exists()
    assert main(["release", "not-a-version", "--root", str(root)]) == 2


def test_tampered_release_fails_verify(tmp_path: Path) -> None:
    root = _project(tmp_path, ["t1", "t2", "t3"])
    result = build_release("0.1.0", root, tag=False, push=False, check_dvc=False)
    label = next(Path(result["folder"]).glob("labels/*/*.txt"))
    label.write_text("0 0.1 0.1 0.1 0.1\n")
    problems = verify_release(Path(result["folder"]))["problems"]
    assert [p["problem"] for p in problems] == ["checksum mismatch"]
    assert main(["release", "verify", result["folder"]]) == 1


def test_changelog_and_diff_between_releases(tmp_path: Path, capsys) -> None:
    root = _project(tmp_path, ["a1", "a2", "a3"])
    _git_init(root)
    build_release("1.0.0", root, tag=True, push=False, check_dvc=False)
    # 1.1.0: a3 removed, b1 added (2 boxes), a1 relabelled (one box moved)
    _project(root, ["a1", "a2", "b1"],
             {"a1": "0 0.3 0.3 0.2 0.2\n", "b1": "0 0.5 0.5 0.2 0.2\n0 0.2 0.2 0.1 0.1\n"})
    (root / "data/images/a3.jpg").unlink()
    result = build_release("1.1.0", root, tag=True, push=False, check_dvc=False)
    d = result["diff"]
    assert (d["images_added"], d["images_removed"], d["images_relabelled"]) == (1, 1, 1)
    assert (d["boxes_added"], d["boxes_removed"]) == (3, 2)
    changelog = (root / "releases/1.1.0/CHANGELOG.md").read_text()
    assert changelog.index("## 1.1.0") < changelog.index("## 1.0.0")
    tags = subprocess.run(["git", "tag"], cwd=root, capture_output=True, text=True).stdout
    assert tags.split() == ["dataset-v1.0.0", "dataset-v1.1.0"]
    with pytest.raises(RefusedError, match="tag"):
        (root / "releases/1.1.0").rename(root / "moved")
        (root / "releases/negobs-dataset-1.1.0.tar.gz").unlink()
        build_release("1.1.0", root, tag=True, push=False, check_dvc=False)
    assert main(["release", "diff", "1.0.0", str(root / "moved"), "--releases-dir",
                 str(root / "releases")]) == 0
    out = capsys.readouterr().out
    assert "added: b1" in out and "removed: a3" in out and "relabelled: a1" in out


def _tar_with(path: Path, name: str, data: bytes = b"x", kind: bytes = tarfile.REGTYPE,
              link: str = "") -> Path:
    with tarfile.open(path, "w:gz") as tar:
        info = tarfile.TarInfo(name)
        info.type = kind
        info.linkname = link
        info.size = len(data) if kind == tarfile.REGTYPE else 0
        tar.addfile(info, io.BytesIO(data) if kind == tarfile.REGTYPE else None)
    return path


@pytest.mark.parametrize(
    ("name", "kind", "link", "match"),
    [
        ("../../evil.txt", tarfile.REGTYPE, "", "escapes"),
        ("/etc/passwd", tarfile.REGTYPE, "", "escapes"),
        ("rel/link", tarfile.SYMTYPE, "/etc/passwd", "link"),
        ("rel/hard", tarfile.LNKTYPE, "rel/x", "link"),
        ("rel/dev", tarfile.CHRTYPE, "", "not a regular file"),
    ],
)
def test_hostile_archives_are_refused(tmp_path: Path, name, kind, link, match) -> None:
    archive = _tar_with(tmp_path / "a.tar.gz", name, kind=kind, link=link)
    with pytest.raises(InputError, match=match):
        safe_members(archive)
    assert main(["release", "verify", str(archive)]) == 3


def test_not_an_archive_and_symlink_in_release(tmp_path: Path) -> None:
    junk = tmp_path / "junk.tar.gz"
    junk.write_bytes(b"definitely not gzip")
    with pytest.raises(InputError, match="not a readable"):
        safe_members(junk)
    src = tmp_path / "src"
    src.mkdir()
    (src / "ok.txt").write_text("1")
    (src / "link").symlink_to("/etc/passwd")
    with pytest.raises(InputError, match="symbolic link|regular file"):
        build_archive(src, tmp_path / "out.tar.gz", prefix="p")
    assert not (tmp_path / "out.tar.gz").exists()


def test_push_without_remote_is_refused_before_anything_is_built(tmp_path: Path) -> None:
    root = _project(tmp_path, ["r1", "r2"])
    _git_init(root)
    with pytest.raises(RefusedError, match="DVC remote|dvc"):
        build_release("1.0.0", root, tag=True, push=True, check_dvc=False)
    assert not (root / "releases").exists() or not list((root / "releases").iterdir())
    tags = subprocess.run(["git", "tag"], cwd=root, capture_output=True, text=True).stdout
    assert tags == ""


def test_failed_push_or_interrupt_leaves_no_partial_release(tmp_path: Path,
                                                           monkeypatch) -> None:
    import negobs.pipeline.release.build as build_module

    root = _project(tmp_path, ["f1", "f2"])
    _git_init(root)
    monkeypatch.setattr(build_module, "check_remote", lambda root, remote: None)

    def failing_push(*args, **kwargs):  # noqa: ANN002, ANN003
        raise RefusedError("`dvc push` failed: remote unreachable")

    monkeypatch.setattr(build_module, "push_release", failing_push)
    with pytest.raises(RefusedError, match="unreachable"):
        build_release("1.0.0", root, tag=True, push=True, check_dvc=False)
    assert sorted(p.name for p in (root / "releases").iterdir()) == []

    def interrupted(*args, **kwargs):  # noqa: ANN002, ANN003
        raise KeyboardInterrupt

    monkeypatch.setattr(build_module, "build_archive", interrupted)
    with pytest.raises(KeyboardInterrupt):
        build_release("1.0.0", root, tag=True, push=False, check_dvc=False)
    assert sorted(p.name for p in (root / "releases").iterdir()) == []
    assert subprocess.run(["git", "tag"], cwd=root, capture_output=True,
                          text=True).stdout == ""


def test_release_carries_the_test_split(tmp_path: Path) -> None:
    root = _project(tmp_path / "p", [f"img{k}" for k in range(10)])
    val = (root / "data/splits/val.txt").read_text().split()
    (root / "data/splits/val.txt").write_text(val[0] + "\n")
    (root / "data/splits/test.txt").write_text("\n".join(val[1:]) + "\n")
    result = build_release("1.0.0", root, tag=False, push=False, check_dvc=False)
    rel = Path(result["folder"])
    assert "test: images/test" in (rel / "dataset.yaml").read_text()
    assert len(list((rel / "images/test").iterdir())) == 1
    assert (rel / "splits/test.txt").read_text().split() == ["images/test/img5.jpg"]
    assert "| test | 1 | 1 |" in (rel / "README.md").read_text()
    assert verify_release(Path(result["archive"]))["problems"] == []


def _splits(root: Path, ids: list[str], counts: dict[str, int]) -> None:
    """Put the first counts['train'] ids in train, the next in val, the rest in test."""
    start = 0
    for split, n in counts.items():
        lines = [f"data/images/{i}.jpg" for i in ids[start:start + n]]
        (root / f"data/splits/{split}.txt").write_text("\n".join(lines) + "\n")
        start += n


def test_datasheet_computes_split_shares_and_warns_when_far_off(tmp_path: Path,
                                                                capsys) -> None:
    ids = [f"img{k:02d}" for k in range(25)]
    root = _project(tmp_path / "p", ids)
    (root / "params.yaml").write_text("split:\n  val_fraction: 0.1\n  test_fraction: 0.1\n")
    _splits(root, ids, {"train": 22, "val": 1, "test": 2})  # 88/4/8 %
    capsys.readouterr()
    rel = Path(build_release("1.0.0", root, tag=False, push=False, check_dvc=False)["folder"])
    sheet = (rel / "README.md").read_text()
    assert "| train | 22 | 22 | 88.0% | 80% |" in sheet
    assert "| val | 1 | 1 | 4.0% | 10% |" in sheet and "| test | 2 | 2 | 8.0% | 10% |" in sheet
    warned = "the val split holds 4.0% of the images (1 of 25); its configured share is 10%"
    assert f"**Warning**: {warned}" in sheet and warned in capsys.readouterr().err
    assert sheet.count("**Warning**") == 1  # train 88 % of 80 %, test 8 % of 10 %: within half
    for claim in ("80/20", "0.5-2 m", "never moves an existing one"):
        assert claim not in sheet
    _splits(root, ids, {"train": 20, "val": 3, "test": 2})  # 80/12/8 %: no warning
    rel = Path(build_release("1.0.1", root, tag=False, push=False, check_dvc=False)["folder"])
    assert "Warning" not in (rel / "README.md").read_text()
    assert "warning" not in capsys.readouterr().err


def test_licences_contributors_to_cite_and_coco_provenance(tmp_path: Path) -> None:
    import csv
    import json
    import re

    from negobs.labels.coco import to_coco
    from negobs.labels.types import Annotation

    ids = [f"img{k}" for k in range(10)]
    root = _project(tmp_path / "p", ids)
    who = {0: "bob,CC0-1.0", 1: "carol,CC-BY-NC-4.0", 2: "unknown,unknown", 3: "unknown,unknown"}
    lines = (root / "data/manifest.csv").read_text().splitlines()
    (root / "data/manifest.csv").write_text("\n".join([lines[0] + ",source_root"] + [
        ln.replace("alice,CC-BY-4.0", who.get(k, "alice,CC-BY-4.0"))
        + (",data/synthetic" if k in (2, 3) else ",data/elsewhere")
        for k, ln in enumerate(lines[1:])]) + "\n")
    (root / "data/synthetic").mkdir()
    (root / "data/synthetic/scenes.json").write_text("[]")
    for split in ("train", "val"):
        listed = (root / f"data/splits/{split}.txt").read_text().split()
        anns = [Annotation(Path(p).name, 60, 40, []) for p in listed]
        coco = to_coco(anns, ["pothole"], image_ids=[ids.index(Path(p).stem) + 1 for p in listed])
        (root / f"data/splits/{split}.coco.json").write_text(json.dumps(coco))
    rel = Path(build_release("2.1.0", root, tag=False, push=False, check_dvc=False)["folder"])
    project = (Path(__file__).parents[1] / "pyproject.toml").read_text()
    ours = re.search(r'^license = \{ text = "([^"]+)" \}', project, re.M)[1]  # negobs's
    rows = {r["id"]: r for r in csv.DictReader((rel / "manifest.csv").open())}
    assert [rows[f"img{k}"]["licence"] for k in (0, 1, 2, 3, 4)] == [
        "CC0-1.0", "CC-BY-NC-4.0", ours, ours, "CC-BY-4.0"]
    sheet = (rel / "README.md").read_text()
    assert "The images carry 4 licences" in sheet
    assert "- 1 image(s) (CC-BY-NC-4.0) may not be used commercially." in sheet
    assert (f"Images by: alice (CC-BY-4.0, 6 images); carol (CC-BY-NC-4.0, 1 images); "
            f"negobs-synth ({ours}, 2 images).") in sheet  # bob's CC0 asks for none
    for split in ("train", "val"):
        coco = json.loads((rel / f"coco/{split}.json").read_text())
        assert coco["info"]["version"] == "2.1.0"
        assert coco["info"]["date_created"] == json.loads(
            (rel / "release.json").read_text())["date"]
        names = {lic["id"]: lic["name"] for lic in coco["licenses"]}
        used = [rows[Path(img["file_name"]).stem] for img in coco["images"]]
        assert [names[img["license"]] for img in coco["images"]] == [r["licence"] for r in used]
        assert sorted(names.values()) == sorted({r["licence"] for r in used})
        assert coco["info"]["contributor"] == ", ".join(sorted({r["contributor"] for r in used}))
    assert verify_release(rel)["problems"] == []


def test_failed_push_puts_back_the_previous_current_and_its_dvc_file(tmp_path: Path,
                                                                     monkeypatch) -> None:
    import negobs.pipeline.release.build as build_module

    root = _project(tmp_path, ["c1", "c2", "c3"])
    build_release("1.0.0", root, tag=False, push=False, check_dvc=False)
    releases = root / "releases"
    (releases / "current.dvc").write_text("outs:\n- path: current  # committed to git\n")
    (releases / ".current.previous").mkdir()  # a name the old code removed unasked
    (releases / ".current.previous" / "mine.txt").write_text("mine\n")
    before = snapshot(releases)
    monkeypatch.setattr(build_module, "check_remote", lambda root, remote: None)

    def push_then_fail(root, target, archive, remote, current):  # noqa: ANN001
        (current.with_name("current.dvc")).write_text("outs: [rewritten by dvc add]\n")
        (archive.with_name(archive.name + ".dvc")).write_text("outs: []\n")
        raise RefusedError("`dvc push` failed: remote unreachable")

    monkeypatch.setattr(build_module, "push_release", push_then_fail)
    with pytest.raises(RefusedError, match="unreachable"):
        build_release("1.1.0", root, tag=False, push=True, check_dvc=False)
    assert snapshot(releases) == before  # 1.0.0, current, current.dvc, the user's folder
    (releases / "negobs-dataset-1.2.0.tar.gz.sha256").write_text("left over\n")
    with pytest.raises(RefusedError, match="exists without its release"):
        build_release("1.2.0", root, tag=False, push=False, check_dvc=False)
    assert (releases / "negobs-dataset-1.2.0.tar.gz.sha256").read_text() == "left over\n"


def snapshot(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` with its sha256."""
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}
