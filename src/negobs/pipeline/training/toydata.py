"""A tiny dataset in the layout training reads, for tests and smoke runs.

Dark ellipses ("potholes") on a textured grey road, with exact YOLO labels:
``<root>/data/images/<id>.jpg``, ``<root>/labels/yolo/<id>.txt``, ``<root>/labels/classes.txt``
and ``<root>/data/splits/{train,val,test}.txt``. (The project's real default data comes from
``negobs synth photos``; this is only a fixture.)
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np


def make_toy_dataset(
    root: str | Path,
    n_train: int = 8,
    n_val: int = 4,
    n_test: int = 4,
    *,
    width: int = 160,
    height: int = 120,
    max_boxes: int = 2,
    background_every: int = 0,
    seed: int = 0,
) -> Path:
    """Write the dataset under ``root``; every ``background_every``-th image has no box."""
    root = Path(root)
    rng = np.random.default_rng(seed)
    (root / "data" / "images").mkdir(parents=True, exist_ok=True)
    (root / "labels" / "yolo").mkdir(parents=True, exist_ok=True)
    (root / "data" / "splits").mkdir(parents=True, exist_ok=True)
    (root / "labels" / "classes.txt").write_text("pothole\n")
    lists: dict[str, list[str]] = {"train": [], "val": [], "test": []}
    for i in range(n_train + n_val + n_test):
        split = "train" if i < n_train else "val" if i < n_train + n_val else "test"
        name = f"toy{i:04d}"
        img = rng.normal(150, 18, (height, width, 1)).clip(0, 255).astype(np.uint8)
        img = cv2.GaussianBlur(np.repeat(img, 3, axis=2), (3, 3), 0)
        lines = []
        background = background_every and i % background_every == 0
        n = 0 if background else int(rng.integers(1, max_boxes + 1))
        for _ in range(n):
            bw = int(rng.integers(width // 6, width // 2.5))
            bh = int(rng.integers(height // 8, height // 3))
            cx = int(rng.integers(bw // 2 + 1, width - bw // 2 - 1))
            cy = int(rng.integers(bh // 2 + 1, height - bh // 2 - 1))
            shade = int(rng.integers(20, 60))
            cv2.ellipse(img, (cx, cy), (bw // 2, bh // 2), 0, 0, 360, (shade,) * 3, -1)
            lines.append(f"0 {cx / width:.6f} {cy / height:.6f} {(bw // 2 * 2 + 1) / width:.6f} "
                         f"{(bh // 2 * 2 + 1) / height:.6f}\n")
        cv2.imwrite(str(root / "data" / "images" / f"{name}.jpg"), img[:, :, ::-1],
                    [cv2.IMWRITE_JPEG_QUALITY, 95])
        (root / "labels" / "yolo" / f"{name}.txt").write_text("".join(lines))
        lists[split].append(f"data/images/{name}.jpg")
    for split, names in lists.items():
        (root / "data" / "splits" / f"{split}.txt").write_text("\n".join(names) + "\n")
    return root
