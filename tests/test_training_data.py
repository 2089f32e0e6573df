"""Training data: split lists, labels, letterbox and augmentations; bad input is named."""

from __future__ import annotations

import numpy as np
import pytest

from negobs.errors import InputError
from negobs.training.augment import Augment
from negobs.training.dataset import load_samples
from negobs.training.toydata import make_toy_dataset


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
    aug = Augment(96, {"flip": 1.0, "mosaic": 1.0}, seed=1)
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
