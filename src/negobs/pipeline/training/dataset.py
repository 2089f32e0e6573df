"""The training/validation data: split lists, images, YOLO labels, letterboxed to the input.

A split file (``data/splits/train.txt``) lists one image per line, relative to the data root
(``data/images/<id>.jpg``); the labels are ``<root>/labels/yolo/<id>.txt`` and the class names
``<root>/labels/classes.txt`` (the ``labels`` stage's canonical output). Images are decoded once
through :func:`negobs.core.imageio.open_untrusted` and letterboxed with
:func:`negobs.deploy.runtime.letterbox.letterbox` (the runtime's exact pixels), then kept in memory.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from PIL import ImageOps

from negobs.core.errors import InputError
from negobs.core.imageio import open_untrusted
from negobs.deploy.runtime.letterbox import Letterbox, letterbox
from negobs.labels.types import Annotation
from negobs.pipeline.dataset import label_path, read_annotation, read_split


@dataclass
class Sample:
    """One image letterboxed to the input: canvas, boxes in input pixels, the original label."""

    canvas: np.ndarray  # S x S x 3 uint8 RGB
    boxes: np.ndarray  # [n, 4] xyxy in input pixels
    classes: np.ndarray  # [n] int
    annotation: Annotation  # in original-image pixels
    lb: Letterbox


def read_image(path: Path) -> np.ndarray:
    """An image as displayed (EXIF orientation applied), RGB uint8."""
    img = open_untrusted(path)
    try:
        img.load()
        rgb = ImageOps.exif_transpose(img).convert("RGB")
    except (OSError, SyntaxError, ValueError) as exc:
        raise InputError(f"cannot decode image: {exc}", path=path) from None
    finally:
        img.close()
    return np.asarray(rgb)


def load_samples(
    split_file: str | Path,
    root: str | Path,
    input_size: int,
    num_classes: int,
    progress: Callable[[int, int], None] | None = None,
) -> list[Sample]:
    """Every image of a split, letterboxed to ``input_size``, with its boxes."""
    samples = []
    paths = read_split(split_file, root)
    for i, path in enumerate(paths):
        image = read_image(path)
        h, w = image.shape[:2]
        ann = read_annotation(path, root, w, h, num_classes)
        canvas, lb = letterbox(image, input_size)
        xyxy = np.array([b.xyxy() for b in ann.boxes], dtype=np.float64).reshape(-1, 4)
        boxes = lb.to_input(xyxy).astype(np.float32)
        classes = np.array([b.cls for b in ann.boxes], dtype=np.int64)
        samples.append(Sample(canvas, boxes, classes, ann, lb))
        if progress:
            progress(i + 1, len(paths))
    return samples


def dataset_version(split_file: str | Path, root: str | Path) -> str:
    """sha256 over the split list and every label file it implies (the training data version)."""
    h = hashlib.sha256(Path(split_file).read_bytes())
    for path in read_split(split_file, root):
        lp = label_path(path, root)
        h.update(path.name.encode())
        h.update(lp.read_bytes() if lp.is_file() else b"<missing>")
    return h.hexdigest()


class DetectionDataset(torch.utils.data.Dataset):
    """Samples as ``(image [3, S, S] float in [0, 1], targets [n, 5] cls x0 y0 x1 y1)``."""

    def __init__(self, samples: Sequence[Sample], transform=None) -> None:  # noqa: ANN001
        self.samples = list(samples)
        self.transform = transform  # an augment.Augment or None

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, index: int) -> tuple[torch.Tensor, torch.Tensor]:
        s = self.samples[index]
        if self.transform is not None:
            canvas, boxes, classes = self.transform(self.samples, index)
        else:
            canvas, boxes, classes = s.canvas, s.boxes, s.classes
        image = torch.from_numpy(np.ascontiguousarray(canvas.transpose(2, 0, 1))).float() / 255.0
        targets = torch.zeros((len(boxes), 5), dtype=torch.float32)
        if len(boxes):
            targets[:, 0] = torch.as_tensor(classes, dtype=torch.float32)
            targets[:, 1:] = torch.as_tensor(np.asarray(boxes, dtype=np.float32))
        return image, targets


def collate(
    batch: Sequence[tuple[torch.Tensor, torch.Tensor]],
) -> tuple[torch.Tensor, torch.Tensor]:
    """Stack images; targets become ``[M, 6]`` rows ``image_index, cls, x0, y0, x1, y1``."""
    images = torch.stack([b[0] for b in batch])
    rows = [torch.cat([torch.full((len(t), 1), float(i)), t], dim=1)
            for i, (_, t) in enumerate(batch)]
    return images, torch.cat(rows) if rows else torch.zeros((0, 6))
