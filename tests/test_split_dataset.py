"""`negobs split`: group-aware, stable, seeded; the files it writes."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from negobs.cli import main
from negobs.pipeline.data.manifest import write_manifest
from negobs.pipeline.data.split import (
    apply_split,
    assign_splits,
    load_dataset,
    read_manifest,
    val_score,
)


def make_dataset(root: Path, rows: list[dict], *, size: tuple[int, int] = (64, 48)) -> Path:
    """A tiny ingested dataset under ``root``: images, YOLO labels, classes, manifest.

    Each row: ``id``, optional ``group``, ``boxes`` (list of YOLO lines), ``dup_of``
    (an exact duplicate without an image), ``source``, ``label`` (False: no label file),
    ``sha`` (source sha256; default: a hash of the source name, or of the original's id).
    """
    images, labels = root / "data" / "images", root / "labels" / "yolo"
    images.mkdir(parents=True, exist_ok=True)
    labels.mkdir(parents=True, exist_ok=True)
    (root / "labels" / "classes.txt").write_text("pothole\n")
    manifest = []
    for r in rows:
        dup = r.get("dup_of")
        manifest.append({
            "id": r["id"], "source_path": r.get("source", f"data/raw/b/{r['id']}.jpg"),
            "source_sha256": r.get("sha") or hashlib.sha256(
                (dup or r.get("source") or r["id"]).encode()).hexdigest(),
            "output_path": "" if dup else f"images/{r['id']}.jpg",
            "output_sha256": "" if dup else "cd" * 32, "output_width": size[0],
            "output_height": size[1], "duplicate_group": r.get("group", ""),
            "duplicate_of": dup or "",
        })
        if dup:
            continue
        img = images / f"{r['id']}.jpg"
        if not img.exists():
            Image.new("RGB", r.get("size", size), (90, 90, 90)).save(img, quality=50)
        if r.get("label", True):
            (labels / f"{r['id']}.txt").write_text("".join(f"{b}\n" for b in r.get("boxes", [])))
    write_manifest(root / "data" / "manifest.csv", manifest)
    return root


def run_split(root: Path, *args: str) -> int:
    return main(["split", "--manifest", str(root / "data/manifest.csv"),
                 "--labels", str(root / "labels/yolo"), "--images", str(root / "data/images"),
                 "--out", str(root / "data/splits"),
                 "--dataset-yaml", str(root / "data/dataset.yaml"),
                 "--params", str(root / "params.yaml"), *args])


# --------------------------------------------------------------------------- properties


@settings(max_examples=60, deadline=None)
@given(
    groups=st.dictionaries(st.text("abcdefgh0123456789", min_size=1, max_size=6),
                           st.integers(0, 30), min_size=1, max_size=80),
    fraction=st.floats(0, 1),
    seed=st.integers(0, 2**31),
)
def test_groups_never_straddle(groups: dict[str, int], fraction: float, seed: int) -> None:
    splits = assign_splits({k: f"g{v}" for k, v in groups.items()}, fraction, seed)
    by_group: dict[int, set[str]] = {}
    for image_id, g in groups.items():
        by_group.setdefault(g, set()).add(splits[image_id])
    assert all(len(s) == 1 for s in by_group.values())


@settings(max_examples=40, deadline=None)
@given(
    old=st.lists(st.integers(0, 200), min_size=1, max_size=60),
    new=st.lists(st.integers(0, 400), max_size=60),
    seed=st.integers(0, 1000),
)
def test_adding_images_never_moves_an_existing_one(old: list[int], new: list[int],
                                                   seed: int) -> None:
    before = assign_splits({f"a{i}": f"g{g}" for i, g in enumerate(old)}, 0.2, seed)
    grown = {f"a{i}": f"g{g}" for i, g in enumerate(old)}
    grown |= {f"b{i}": f"g{g}" for i, g in enumerate(new)}
    after = assign_splits(grown, 0.2, seed)
    assert all(after[k] == v for k, v in before.items())


def test_ratio_near_fraction_on_1000_groups_and_monotone_in_fraction() -> None:
    groups = {f"img{i}": f"group{i}" for i in range(1000)}
    for seed in (0, 1, 2):
        val = sum(s == "val" for s in assign_splits(groups, 0.2, seed).values())
        assert 150 <= val <= 250, (seed, val)  # 0.2 +- 4 sigma of the binomial
    at20 = assign_splits(groups, 0.2, 0)
    at30 = assign_splits(groups, 0.3, 0)
    assert all(at30[k] == "val" for k, v in at20.items() if v == "val")
    assert assign_splits(groups, 0.2, 0) == at20  # deterministic
    assert assign_splits(groups, 0.2, 1) != at20  # the seed matters
    assert 0 <= val_score("x", 0) < 1


# --------------------------------------------------------------------------- manifest


def test_manifest_duplicates_groups_and_errors(tmp_path: Path) -> None:
    make_dataset(tmp_path, [
        {"id": "a", "group": "g1"}, {"id": "b", "group": "g1"}, {"id": "c"},
        {"id": "d", "dup_of": "a", "group": "g1"},
    ])
    rows = read_manifest(tmp_path / "data/manifest.csv")
    assert [(r.id, r.group, r.listed) for r in rows] == [
        ("a", "g1", True), ("b", "g1", True), ("c", "c", True), ("d", "g1", False)]
    bad = tmp_path / "bad.csv"
    bad.write_text("name,group\nx,y\n")
    from negobs.core.errors import InputError
    with pytest.raises(InputError, match="no 'id' column"):
        read_manifest(bad)
    bad.write_text("id,duplicate_group\nx,g\nx,g\n")
    with pytest.raises(InputError, match="line 3"):
        read_manifest(bad)
    bad.write_text("id,duplicate_group\n../etc,g\n")
    with pytest.raises(InputError, match="invalid image id"):
        read_manifest(bad)
    bad.write_text('id,duplicate_group\na,"g\n1"\nc,g,extra\n')  # a quoted newline is fine
    with pytest.raises(InputError, match="line 4.*3 fields"):
        read_manifest(bad)
    bad.write_bytes(b"id\n\xff\n")
    with pytest.raises(InputError, match="not UTF-8"):
        read_manifest(bad)
    bad.write_text('id\n"a\tb"\n')
    with pytest.raises(InputError, match="invalid image id"):
        read_manifest(bad)


# --------------------------------------------------------------------------- the command


def test_split_writes_everything(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rows = [{"id": f"im{i:03d}", "group": f"g{i // 3}",
             "boxes": ["0 0.5 0.5 0.25 0.5"] * (1 + i % 2) if i % 2 else ["0 0.5 0.5 0.5 0.5"]}
            for i in range(60)]
    rows[0]["boxes"] = []  # a background image
    rows.append({"id": "dupe", "dup_of": "im000", "group": "g0"})
    make_dataset(tmp_path, rows)
    (tmp_path / "params.yaml").write_text(
        "split:\n  val_fraction: 0.25\n  test_fraction: 0.2\n  seed: 3\n")
    assert run_split(tmp_path) == 0
    out = capsys.readouterr().out
    assert "seed 3, val fraction 0.25, test fraction 0.2" in out and "not listed" in out
    splits = tmp_path / "data/splits"
    train = (splits / "train.txt").read_text().splitlines()
    val = (splits / "val.txt").read_text().splitlines()
    test = (splits / "test.txt").read_text().splitlines()
    assert len(train) + len(val) + len(test) == 60
    assert train == sorted(train) and val == sorted(val) and test == sorted(test)
    assert not any("dupe" in p for p in train + val + test)
    assert all(p.endswith(".jpg") and "/data/images/im" in p for p in train + val + test)
    group_of = {f"im{i:03d}": i // 3 for i in range(60)}
    val_groups = {group_of[Path(p).stem] for p in val}
    test_groups = {group_of[Path(p).stem] for p in test}
    train_groups = {group_of[Path(p).stem] for p in train}
    assert val_groups and train_groups and test_groups
    assert not (val_groups & train_groups) and not (test_groups & (train_groups | val_groups))
    for name, lines in (("train", train), ("val", val), ("test", test)):
        coco = json.loads((splits / f"{name}.coco.json").read_text())
        assert sorted(im["file_name"] for im in coco["images"]) == sorted(
            Path(p).name for p in lines)
        assert coco["categories"][0]["name"] == "pothole"
        assert coco["annotations"] and coco["annotations"][0]["bbox"][2] > 0
    ids = [im["id"] for n in ("train", "val", "test")
           for im in json.loads((splits / f"{n}.coco.json").read_text())["images"]]
    assert len(set(ids)) == 60  # one id space across both files
    summary = json.loads((splits / "summary.json").read_text())
    assert summary["train"]["images"] == len(train) and summary["val"]["images"] == len(val)
    ds = yaml.safe_load((tmp_path / "data/dataset.yaml").read_text())
    assert ds["names"] == {0: "pothole"} and ds["train"].endswith("splits/train.txt")
    assert ds["val"].endswith("splits/val.txt") and ds["test"].endswith("splits/test.txt")
    assert ds["nc"] == 1
    # the options win over params; a rerun with the same inputs gives the same files
    before = (splits / "val.txt").read_text()
    assert run_split(tmp_path, "--seed", "3", "--val-fraction", "0.25") == 0
    assert (splits / "val.txt").read_text() == before
    assert run_split(tmp_path, "--seed", "4") == 0
    assert (splits / "val.txt").read_text() != before


def test_split_is_stable_when_the_dataset_grows(tmp_path: Path) -> None:
    rows = [{"id": f"im{i:03d}", "group": f"g{i // 2}", "boxes": ["0 0.5 0.5 0.2 0.2"]}
            for i in range(40)]
    make_dataset(tmp_path / "v1", rows)
    grown = rows + [{"id": f"new{i:03d}", "group": f"h{i // 3}", "boxes": []} for i in range(40)]
    make_dataset(tmp_path / "v2", grown)
    for v in ("v1", "v2"):
        assert run_split(tmp_path / v) == 0
    lists = {v: {s: set((tmp_path / v / f"data/splits/{s}.txt").read_text().replace(
        str(tmp_path / v), "").splitlines()) for s in ("train", "val", "test")}
        for v in ("v1", "v2")}
    old_ids = {f"/data/images/im{i:03d}.jpg" for i in range(40)}
    for side in ("train", "val", "test"):
        assert lists["v1"][side] == lists["v2"][side] & old_ids
    assert lists["v1"]["val"] and lists["v1"]["train"]
    # new images in groups of three never straddle either
    for g in range(14):
        members = {f"/data/images/new{i:03d}.jpg" for i in range(40) if i // 3 == g}
        assert any(members <= lists["v2"][side] for side in ("train", "val", "test"))


def test_bad_inputs_give_clear_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    make_dataset(tmp_path, [{"id": "a", "boxes": ["0 0.5 0.5 2.0 0.5"]}])
    assert run_split(tmp_path) == 3
    err = capsys.readouterr().err
    assert "a.txt" in err and "line 1" in err and "labels validate" in err
    (tmp_path / "labels/yolo/a.txt").write_text("0 0.5 0.5 0.5 0.5\n")
    (tmp_path / "data/images/a.jpg").unlink()
    assert run_split(tmp_path) == 3
    assert "a.jpg" in capsys.readouterr().err
    assert run_split(tmp_path, "--val-fraction", "1.5") == 2
    assert main(["split", "--manifest", str(tmp_path / "missing.csv"),
                 "--labels", str(tmp_path / "labels/yolo"),
                 "--images", str(tmp_path / "data/images"),
                 "--params", str(tmp_path / "params.yaml")]) == 3


def test_missing_labels_and_orphans_are_reported(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    make_dataset(tmp_path, [{"id": "a", "label": False}, {"id": "b", "boxes": []}])
    (tmp_path / "labels/yolo/zzz.txt").write_text("")
    ds = apply_split(load_dataset(tmp_path / "data/manifest.csv", tmp_path / "labels/yolo",
                                  tmp_path / "data/images"), 0.2, 0)
    assert [i.id for i in ds.items] == ["b"]  # no label: left out, not background
    assert any("no label file" in w and "left out" in w and ": a" in w for w in ds.warnings)
    assert any("no manifest row" in w and "zzz" in w for w in ds.warnings)
    assert run_split(tmp_path) == 0
    err = capsys.readouterr().err
    assert "no label file" in err and "zzz" in err
    assert sum((tmp_path / f"data/splits/{s}.txt").read_text().count(".jpg")
               for s in ("train", "val", "test")) == 1


def test_list_paths_are_relative_to_the_working_directory(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    make_dataset(tmp_path, [{"id": f"i{k}", "boxes": []} for k in range(12)])
    monkeypatch.chdir(tmp_path)
    assert main(["split", "--params", "params.yaml"]) == 0  # every default path
    lines = [line for s in ("train", "val", "test")
             for line in Path(f"data/splits/{s}.txt").read_text().splitlines()]
    assert sorted(lines) == [f"data/images/i{k}.jpg" for k in sorted(range(12), key=str)]
    ds = yaml.safe_load(Path("data/dataset.yaml").read_text())
    assert (ds["path"], ds["train"], ds["val"]) == (".", "data/splits/train.txt",
                                                    "data/splits/val.txt")


def test_sides_follow_the_photo_bytes_not_its_id(tmp_path: Path) -> None:
    """Ingest ids change when another source folder is added (a root prefix appears); the
    split key is the source sha256, so every photo keeps its side."""
    rows = [{"id": f"im{i:03d}", "sha": f"{i:064x}", "boxes": []} for i in range(60)]
    make_dataset(tmp_path / "v1", rows)
    renamed = [{**r, "id": f"synthetic__{r['id']}"} for r in rows]
    renamed += [{"id": f"b2__x{i}", "sha": f"{1000 + i:064x}"} for i in range(20)]
    make_dataset(tmp_path / "v2", renamed)
    sides = []
    for v in ("v1", "v2"):
        ds = apply_split(load_dataset(tmp_path / v / "data/manifest.csv",
                                      tmp_path / v / "labels/yolo", tmp_path / v / "data/images"),
                         0.2, 0)
        sides.append({i.id.removeprefix("synthetic__"): i.split for i in ds.items})
    assert all(sides[1][k] == v for k, v in sides[0].items())
    assert "val" in sides[0].values() and "train" in sides[0].values()
    # a group's key is its smallest member sha: the same whichever member is named first
    grouped = [{"id": "a", "group": "a", "sha": "f" * 64}, {"id": "b", "group": "a",
                                                            "sha": "0" * 64}]
    make_dataset(tmp_path / "g1", grouped)
    make_dataset(tmp_path / "g2", [{**r, "group": "b"} for r in grouped])
    keys = [{i.id: i.key for i in load_dataset(tmp_path / g / "data/manifest.csv",
                                               tmp_path / g / "labels/yolo",
                                               tmp_path / g / "data/images").items}
            for g in ("g1", "g2")]
    assert keys[0] == keys[1] == {"a": "sha256:" + "0" * 64, "b": "sha256:" + "0" * 64}


def test_hash_groups_are_verified_pairwise(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    """An ingest group of look-alike hashes splits where the photos differ (docs/split.md)."""
    import csv

    import numpy as np

    rng = np.random.default_rng(0)
    rows = [{"id": i, "group": "g", "boxes": []} for i in ("a", "a2", "b")]
    make_dataset(tmp_path, rows, size=(320, 240))
    textures = {k: Image.fromarray(rng.integers(0, 255, (30, 40), np.uint8)).resize(
        (320, 240), Image.NEAREST) for k in ("a", "b")}
    textures["a"].save(tmp_path / "data/images/a.jpg", quality=95)
    textures["a"].save(tmp_path / "data/images/a2.jpg", quality=60)  # a re-encode
    textures["b"].save(tmp_path / "data/images/b.jpg", quality=95)
    manifest = tmp_path / "data/manifest.csv"
    with open(manifest, newline="") as fh:
        table = list(csv.DictReader(fh))
    for row in table:  # the hashes say: all three alike
        row["phash"], row["dhash"] = "0" * 16, "0" * 15 + "1"
    write_manifest(manifest, table)
    assert run_split(tmp_path) == 0
    assert "1 near-duplicate group(s) verified pairwise -> 2 group(s)" in capsys.readouterr().out
    summary = json.loads((tmp_path / "data/splits/summary.json").read_text())
    assert summary["groups"] == 2
    ds = load_dataset(manifest, tmp_path / "labels/yolo", tmp_path / "data/images")
    from negobs.pipeline.data.dedupe import SceneCheck
    from negobs.pipeline.data.split import verify_groups

    verify_groups(ds, SceneCheck())
    group = {i.id: i.group for i in ds.items}
    assert group["a"] == group["a2"] != group["b"]
    keys = {i.id: i.key for i in ds.items}
    assert keys["a"] == keys["a2"] != keys["b"]
