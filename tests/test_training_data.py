"""Training data: split lists, labels, letterbox and augmentations; bad input is named."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from negobs.core.errors import InputError
from negobs.pipeline.training.augment import Augment
from negobs.pipeline.training.config import AugmentConfig
from negobs.pipeline.training.dataset import load_samples
from negobs.pipeline.training.toydata import make_toy_dataset


def test_samples_are_letterboxed_with_boxes_in_input_pixels(tmp_path) -> None:
    root = make_toy_dataset(tmp_path, 3, 1, width=160, height=120)
    samples = load_samples(root / "data/splits/train.txt", root, 96, 1)
    s = samples[0]
    assert s.canvas.shape == (96, 96, 3) and s.canvas[0, 0, 0] == 114  # grey padding on top
    ann_box = np.array([s.annotation.boxes[0].xyxy()])
    np.testing.assert_allclose(s.lb.to_original(s.boxes[:1]), ann_box, atol=1e-3)
    assert s.boxes[:, 1].min() >= s.lb.pad_y  # inside the image part of the canvas


def test_augment_keeps_boxes_valid_and_is_reseedable(tmp_path) -> None:
    root = make_toy_dataset(tmp_path, 6, 1, width=160, height=120)
    samples = load_samples(root / "data/splits/train.txt", root, 96, 1)
    aug = Augment(96, AugmentConfig(flip=1.0, mosaic=1.0), seed=1)
    out = []
    for seed in (5, 5):
        aug.reseed(seed)
        out.append(aug(samples, 0))
    image, boxes, classes = out[0]
    assert image.shape == (96, 96, 3) and len(boxes) == len(classes)
    assert np.all(boxes[:, :2] >= 0) and np.all(boxes[:, 2:] <= 96)
    assert np.all(boxes[:, 2] > boxes[:, 0]) and np.all(boxes[:, 3] > boxes[:, 1])
    np.testing.assert_array_equal(out[0][0], out[1][0])  # same seed, same sample


def test_bad_training_data_names_the_file(tmp_path) -> None:
    root = make_toy_dataset(tmp_path, 2, 1)
    split = root / "data/splits/train.txt"
    first = split.read_text().split()[0]
    label = root / "labels/yolo" / (first.split("/")[-1][:-4] + ".txt")
    label.write_text("0 0.5 0.5 0.2 0.2\n0 0.5 0.5 two 0.2\n")
    with pytest.raises(InputError) as err:
        load_samples(split, root, 64, 1)
    assert str(label) in str(err.value) and "line 2" in str(err.value)
    label.unlink()
    with pytest.raises(InputError, match="no label"):
        load_samples(split, root, 64, 1)
    split.write_text("../outside.jpg\n")
    with pytest.raises(InputError, match="outside the data root"):
        load_samples(split, root, 64, 1)
    split.write_text("data/images/missing.jpg\n")
    with pytest.raises(InputError, match="line 1"):
        load_samples(split, root, 64, 1)
    (root / "data/images/fake.jpg").write_bytes(b"not an image")
    split.write_text("data/images/fake.jpg\n")
    with pytest.raises(InputError, match="fake.jpg"):
        load_samples(split, root, 64, 1)


def test_zoom_in_enlarges_a_box_and_keeps_it_inside(tmp_path) -> None:
    root = make_toy_dataset(tmp_path, 4, 1, width=160, height=120)
    samples = load_samples(root / "data/splits/train.txt", root, 96, 1)
    plain = Augment(96, AugmentConfig(flip=0, hsv=0, brightness_contrast=0, affine=0, blur=0,
                                      noise=0), seed=0)
    zoom = Augment(96, replace(plain.cfg, zoom=1.0, zoom_range=(2.0, 3.0)), seed=0)
    i = next(k for k, s in enumerate(samples) if len(s.boxes))
    _, before, _ = plain(samples, i)
    gains = []
    for seed in range(8):
        zoom.reseed(seed)
        image, boxes, classes = zoom(samples, i)
        assert image.shape == (96, 96, 3) and len(boxes) >= 1 and len(boxes) == len(classes)
        assert np.all(boxes[:, :2] >= 0) and np.all(boxes[:, 2:] <= 96)
        gains.append((boxes[:, 2] - boxes[:, 0]).max() / (before[:, 2] - before[:, 0]).max())
    assert min(gains) > 1.4  # every zoomed view enlarges the box (>= 2x unless clipped)
    with pytest.raises(ValueError, match="zoom_range"):
        Augment(96, AugmentConfig(zoom=0.5, zoom_range=(0.5, 2.0)))


def test_multi_scale_resizes_the_batch_and_its_boxes() -> None:
    import torch

    from negobs.pipeline.training.train import multi_scale

    images = torch.rand(2, 3, 64, 64)
    targets = torch.tensor([[0, 0, 8.0, 8.0, 32.0, 40.0], [1, 0, 0.0, 0.0, 64.0, 64.0]])
    assert multi_scale(images, targets, None, 64)[0] is images
    torch.manual_seed(0)
    sizes = set()
    for _ in range(40):
        out, t = multi_scale(images, targets, [0.5, 1.5], 64)
        s = out.shape[-1]
        sizes.add(s)
        assert out.shape[:2] == (2, 3) and s % 32 == 0 and s == out.shape[-2]
        torch.testing.assert_close(t[:, 2:], targets[:, 2:] * s / 64)
        torch.testing.assert_close(t[:, :2], targets[:, :2])
    assert sizes == {32, 64, 96}


def test_anchors_from_data_or_yolov4_tiny(tmp_path) -> None:
    from negobs.pipeline.training.anchors import YOLOV4_TINY_ANCHORS, compute_anchors

    root = make_toy_dataset(tmp_path, 6, 1, width=160, height=120)
    anns = [s.annotation for s in load_samples(root / "data/splits/train.txt", root, 96, 1)]
    data, _ = compute_anchors(anns, 96, per_stride=1, method="data")
    fixed, _ = compute_anchors(anns, 96, per_stride=3, method="yolov4-tiny")
    expected = np.asarray(YOLOV4_TINY_ANCHORS) * 96 / 416
    np.testing.assert_allclose(np.asarray(fixed).reshape(-1, 2), expected, atol=0.01)
    assert np.asarray(data).reshape(-1, 2).tolist() != expected[:2].round(2).tolist()
    with pytest.raises(ValueError, match="anchors"):
        compute_anchors(anns, 96, method="kmeans")


def test_bad_scale_ranges_name_the_params_field() -> None:
    from negobs.core.params import build
    from negobs.pipeline.training.config import TrainParams, model_config

    def config(family: dict) -> object:
        return model_config(build(TrainParams, {"families": {"f": family}}, "train"),
                            "tinyyolo", "f")

    fam = {"input_size": 64, "models": {"tinyyolo": {}}}
    assert config({**fam, "multi_scale": [0.5, 1.5]}).multi_scale == (0.5, 1.5)
    for bad in ({"multi_scale": [1.5, 0.5]}, {"multi_scale": [0, 1]},
                {"augment": {"zoom_range": [0.5, 2.0]}}):
        with pytest.raises(InputError) as err:
            config({**fam, **bad})
        key = "multi_scale" if "multi_scale" in bad else "augment.zoom_range"
        assert err.value.field == f"train.families.f.{key}"
    with pytest.raises(InputError) as err:  # not a pair: refused by the type itself
        config({**fam, "augment": {"zoom_range": [2.0]}})
    assert err.value.field == "train.families.f.augment.zoom_range"
