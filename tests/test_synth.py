"""`negobs synth photos`: determinism, phone-like files, labels in the displayed frame."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import defusedxml.ElementTree as DET
import numpy as np
import pytest
from PIL import Image, ImageOps

from negobs.cli import main
from negobs.core import imageio
from negobs.core.errors import InputError
from negobs.core.io import sha256_file
from negobs.core.params import build
from negobs.pipeline.synth import photos as synth
from negobs.pipeline.synth import render

SMALL = {
    "count": 10, "size": [640, 480], "work_size": [320, 240], "background_fraction": 0.15,
    "portrait_fraction": 0.4, "sideways_fraction": 1.0, "gps_fraction": 0.5,
    "heic_fraction": 0.1, "png_fraction": 0.1, "duplicate_fraction": 0.1,
    "reencoded_fraction": 0.1, "reshot_fraction": 0.1, "reencoded_long_side": 400,
}


def small_config(seed: int = 5, **over: object) -> synth.SynthConfig:
    return build(synth.SynthConfig, {**SMALL, "seed": seed, **over}, "synth")


@pytest.fixture(scope="module")
def photo_set(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("synth") / "photos"
    summary = synth.generate_photos(out, small_config())
    return out, summary


def read_yolo(path: Path, w: int, h: int) -> list[tuple[float, float, float, float]]:
    boxes = []
    for line in path.read_text().splitlines():
        cls, cx, cy, bw, bh = line.split()
        assert cls == "0"
        cx, cy, bw, bh = float(cx) * w, float(cy) * h, float(bw) * w, float(bh) * h
        boxes.append((cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2))
    return boxes


def read_voc(path: Path) -> tuple[str, int, int, list[tuple[int, int, int, int]]]:
    root = DET.parse(path).getroot()
    w = int(root.findtext("size/width"))
    h = int(root.findtext("size/height"))
    assert root.findtext("size/depth") == "3"
    boxes = []
    for obj in root.findall("object"):
        assert obj.findtext("name") == "pothole"
        assert obj.findtext("pose") == "Unspecified"
        assert obj.findtext("difficult") == "0"
        b = obj.find("bndbox")
        boxes.append(tuple(int(b.findtext(k)) for k in ("xmin", "ymin", "xmax", "ymax")))
    return root.findtext("filename"), w, h, boxes


def displayed(path: Path) -> np.ndarray:
    with imageio.open_untrusted(path) as im:
        return np.asarray(ImageOps.exif_transpose(im).convert("RGB"))


def test_every_file_and_kind_is_there(photo_set: tuple[Path, dict]) -> None:
    out, summary = photo_set
    images = summary["images"]
    assert len(images) == 10
    assert json.loads((out / "scenes.json").read_text()) == summary
    assert (out / "classes.txt").read_text() == "pothole\n"
    kinds = {r["kind"] for r in images}
    assert kinds == {"original", "exact_duplicate", "reencoded", "reshot"}
    formats = {r["format"] for r in images}
    assert formats == {"jpeg", "heic", "png"}
    for r in images:
        stem = Path(r["file"]).stem
        assert (out / r["file"]).is_file()
        assert (out / f"{stem}.txt").is_file() and (out / f"{stem}.xml").is_file()
        for key in ("surface", "fill", "lighting", "camera", "n_potholes"):
            assert key in r
        assert r["surface"] in render.SURFACES and r["lighting"] in render.LIGHTINGS
    names = sorted(p.name for p in out.iterdir())
    assert len(names) == 3 * 10 + 2  # image + txt + xml each, classes.txt, scenes.json


def test_same_seed_same_bytes_other_seed_differs(tmp_path: Path,
                                                 photo_set: tuple[Path, dict]) -> None:
    out, _ = photo_set
    again = tmp_path / "again"
    synth.generate_photos(again, small_config())
    first = {p.name: sha256_file(p) for p in out.iterdir()}
    second = {p.name: sha256_file(p) for p in again.iterdir()}
    assert first == second
    other = tmp_path / "other"
    synth.generate_photos(other, small_config(seed=6, count=3))
    assert {sha256_file(p) for p in other.glob("*.jpg")}.isdisjoint(set(first.values()))


def test_files_are_phone_like(photo_set: tuple[Path, dict]) -> None:
    out, summary = photo_set
    seen_gps = seen_sideways = 0
    for r in summary["images"]:
        path = out / r["file"]
        with imageio.open_untrusted(path) as im:
            im.load()  # decodable (HEIC and PNG included)
            assert im.format == {"jpeg": "JPEG", "heic": "HEIF", "png": "PNG"}[r["format"]]
            exif = im.getexif()
            if r["kind"] in ("original", "exact_duplicate", "reshot") and r["exif"]:
                assert exif.get(0x010F) and exif.get(0x0110)
                assert exif.get_ifd(synth.EXIF_IFD).get(0x9003)  # DateTimeOriginal
            if r["kind"] == "reencoded" or r["format"] == "png":
                assert 0x010F not in exif  # stripped, like a messenger app
            gps = exif.get_ifd(synth.GPS_IFD)
            assert bool(gps) == r["gps"]
            if gps:
                seen_gps += 1
                assert gps[1] in ("N", "S") and len(gps[2]) == 3
            orientation = imageio.exif_orientation(im)
            assert orientation == r["orientation"]
            if orientation in (6, 8):
                seen_sideways += 1
                assert im.size[0] > im.size[1]  # pixel data landscape ...
        w, h = imageio.displayed_size(path)
        assert [w, h] == r["displayed_size"]
        if orientation in (6, 8):
            assert h > w  # ... displayed portrait
        if r["kind"] != "reencoded":
            assert max(w, h) == 640
    assert seen_gps >= 1 and seen_sideways >= 1


def test_yolo_and_voc_agree(photo_set: tuple[Path, dict]) -> None:
    out, summary = photo_set
    for r in summary["images"]:
        stem = Path(r["file"]).stem
        filename, w, h, voc = read_voc(out / f"{stem}.xml")
        assert filename == r["file"]
        assert [w, h] == r["displayed_size"]
        yolo = read_yolo(out / f"{stem}.txt", w, h)
        assert len(yolo) == len(voc) == r["n_potholes"]
        for (x0, y0, x1, y1), (xmin, ymin, xmax, ymax) in zip(yolo, voc, strict=True):
            assert 1 <= xmin <= xmax <= w and 1 <= ymin <= ymax <= h
            assert np.allclose([x0, y0, x1, y1], [xmin - 1, ymin - 1, xmax, ymax], atol=0.01)


def test_background_images_have_empty_labels(photo_set: tuple[Path, dict]) -> None:
    out, summary = photo_set
    backgrounds = [r for r in summary["images"] if r["fill"] == "none"]
    assert backgrounds
    for r in backgrounds:
        stem = Path(r["file"]).stem
        assert r["n_potholes_in_scene"] == 0
        assert (out / f"{stem}.txt").read_text() == ""
        assert read_voc(out / f"{stem}.xml")[3] == []


def test_duplicates_and_near_duplicates(photo_set: tuple[Path, dict]) -> None:
    out, summary = photo_set
    by_file = {r["file"]: r for r in summary["images"]}
    for r in summary["images"]:
        if r["kind"] == "original":
            continue
        src = by_file[r["source"]]
        a, b = out / r["file"], out / src["file"]
        if r["kind"] == "exact_duplicate":
            assert a.read_bytes() == b.read_bytes()
            assert (out / f"{a.stem}.txt").read_bytes() == (out / f"{b.stem}.txt").read_bytes()
            assert read_voc(out / f"{a.stem}.xml")[1:] == read_voc(out / f"{b.stem}.xml")[1:]
            continue
        assert a.read_bytes() != b.read_bytes()
        img_a, img_b = displayed(a), displayed(b)
        small = (160, 120) if img_b.shape[1] > img_b.shape[0] else (120, 160)
        diff = np.abs(cv2.resize(img_a, small, interpolation=cv2.INTER_AREA).astype(float)
                      - cv2.resize(img_b, small, interpolation=cv2.INTER_AREA))
        if r["kind"] == "reencoded":  # same picture, smaller, no metadata
            assert max(img_a.shape) == 400 and diff.mean() < 4
            ratio = 400 / max(img_b.shape)
            src_boxes = np.array(src["boxes"]) * ratio
            assert np.abs(np.array(r["boxes"]).reshape(-1, 4) - src_boxes.reshape(-1, 4)
                          ).max(initial=0) <= 1.0
        else:  # reshot: the same scene from a slightly different pose
            assert r["camera"] != src["camera"]
            assert r["n_potholes_in_scene"] == src["n_potholes_in_scene"]
            assert r["surface"] == src["surface"] and r["fill"] == src["fill"]


def test_boxes_contain_the_projected_pothole_masks(photo_set: tuple[Path, dict]) -> None:
    out, summary = photo_set
    cfg = small_config()
    plan = synth._plan(cfg)
    originals = [r for r in summary["images"] if r["kind"] == "original"]
    checked = 0
    for i, r in enumerate(originals):
        photo = synth.render_original(cfg, i, plan, with_masks=True)
        assert photo.meta.filename == r["file"]
        # the stored file, displayed, is the rendered image (EXIF orientation applied right)
        shown = displayed(out / r["file"])
        wh = (photo.image.shape[1], photo.image.shape[0])
        back = cv2.resize(shown, wh, interpolation=cv2.INTER_AREA).astype(float)
        err = np.abs(back - photo.image).mean()
        flipped = np.abs(back[::-1, ::-1] - photo.image).mean()
        assert err < 6 and err < flipped
        sx, sy = wh[0] / r["displayed_size"][0], wh[1] / r["displayed_size"][1]
        boxes = iter(r["boxes"])
        for mask, lp in zip(photo.masks, photo.labelled, strict=True):
            if not lp.labelled:
                continue
            x0, y0, x1, y1 = next(boxes)
            ys, xs = np.nonzero(mask)
            assert len(xs) > 0
            # mask pixel centres (pixel i covers [i, i + 1)) lie inside the box, 1 px slack
            # (rasterising the outline in texels and resampling blur its edge by a pixel)
            assert xs.min() + 0.5 >= x0 * sx - 1 and xs.max() + 0.5 <= x1 * sx + 1
            assert ys.min() + 0.5 >= y0 * sy - 1 and ys.max() + 0.5 <= y1 * sy + 1
            # ... and fill a good part of it: the box is over the pothole, not beside it
            inside = mask[int(y0 * sy):int(np.ceil(y1 * sy)), int(x0 * sx):int(np.ceil(x1 * sx))]
            assert inside.mean() > 0.3
            checked += 1
    assert checked >= 3


def test_pothole_pixels_differ_from_the_road() -> None:
    rng = np.random.default_rng(1)
    tex = render.road_texture(rng, 400, 300, "asphalt", m_per_px=0.004)
    outline = render.pothole_outline(rng, 0.2, 250.0) + [200, 150]
    mask = render.paint_pothole(tex, outline, rng, "dry", 250.0)
    gray = tex.astype(float).mean(axis=2)
    ring = cv2.dilate(mask.astype(np.uint8), np.ones((41, 41), np.uint8)).astype(bool) & ~mask
    assert mask.sum() > 0.5 * np.pi * 50**2
    assert gray[mask].mean() < gray[ring].mean() - 15  # a dry hole is darker than the road


def test_ground_homography_projects_a_known_point() -> None:
    K = render.camera_matrix(1000, 750, 70.0)
    H = render.ground_to_image(K, 1.0, 45.0)
    # the optical axis at 45 degrees meets the ground 1 m ahead: the image centre
    assert np.allclose(render.project_points(H, np.array([[0.0, 1.0]])), [[500, 375]])
    near, far = render.project_points(H, np.array([[0.0, 0.5], [0.0, 3.0]]))
    assert near[1] > 375 > far[1]  # nearer ground lower in the image


def test_bad_params_name_the_field(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="synth.colour"):
        build(synth.SynthConfig, {"colour": 1}, "synth")
    with pytest.raises(InputError, match="synth.png_fraction"):
        build(synth.SynthConfig, {"png_fraction": 2}, "synth")
    with pytest.raises(InputError, match="synth.size"):
        build(synth.SynthConfig, {"size": "big"}, "synth")


def test_cli_writes_the_set_and_refuses_bad_options(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture) -> None:
    params = tmp_path / "params.yaml"
    small = {k: v for k, v in SMALL.items() if k != "count"}
    params.write_text("seed: 3\nsynth:\n" + "".join(f"  {k}: {json.dumps(v)}\n"
                                                     for k, v in small.items()))
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.jpg").write_bytes(b"someone's photo")
    # a non-empty folder that is not an earlier output is never replaced (exit 5)
    assert main(["synth", "photos", "--out", str(out), "--count", "4",
                 "--params", str(params)]) == 5
    assert (out / "mine.jpg").read_bytes() == b"someone's photo"
    (out / "mine.jpg").rename(tmp_path / "mine.jpg")
    assert main(["synth", "photos", "--out", str(out), "--count", "4",
                 "--params", str(params)]) == 0
    (out / "stale.jpg").write_bytes(b"old")
    assert main(["synth", "photos", "--out", str(out), "--count", "4",
                 "--params", str(params)]) == 0
    assert not (out / "stale.jpg").exists()  # an earlier output is replaced whole
    summary = json.loads((out / "scenes.json").read_text())
    assert summary["count"] == 4 and summary["seed"] == 3
    assert main(["synth", "photos", "--out", str(out), "--count", "0",
                 "--params", str(params)]) == 2
    params.write_text("synth:\n  count: many\n")
    assert main(["synth", "photos", "--out", str(out), "--params", str(params)]) == 3
    assert "synth.count" in capsys.readouterr().err
    assert (out / "scenes.json").exists()  # a failed run leaves the old output alone
    with Image.open(next(out.glob("*.jpg"))) as im:
        assert im.size[0] in (640, 480) or max(im.size) == 400


def test_sideways_portraits_in_every_format_display_upright(tmp_path: Path) -> None:
    cfg = small_config(count=3, heic_fraction=0.34, png_fraction=0.34, portrait_fraction=1.0,
                       duplicate_fraction=0, reencoded_fraction=0, reshot_fraction=0,
                       background_fraction=0)
    summary = synth.generate_photos(tmp_path / "out", cfg)
    assert {r["format"] for r in summary["images"]} == {"jpeg", "heic", "png"}
    for i, r in enumerate(summary["images"]):
        shown = displayed(tmp_path / "out" / r["file"])
        assert shown.shape[0] > shown.shape[1]  # portrait as displayed, whatever the storage
        assert [shown.shape[1], shown.shape[0]] == r["displayed_size"]
        photo = synth.render_original(cfg, i)
        back = cv2.resize(shown, (photo.image.shape[1], photo.image.shape[0]),
                          interpolation=cv2.INTER_AREA).astype(float)
        assert np.abs(back - photo.image).mean() < 6


def test_photos_are_the_same_made_by_one_or_two_processes(tmp_path: Path) -> None:
    cfg = small_config(count=6)
    one = synth.generate_photos(tmp_path / "one", cfg, workers=1)
    two = synth.generate_photos(tmp_path / "two", cfg, workers=2)
    assert one == two
    files = sorted(p.name for p in (tmp_path / "one").iterdir())
    assert files == sorted(p.name for p in (tmp_path / "two").iterdir()) and len(files) > 6
    for name in files:
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "two" / name).read_bytes()
