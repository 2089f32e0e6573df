"""Bounding-box-aware augmentations (albumentations) on letterboxed canvases.

Order: optional mosaic (4 canvases), optional zoom (a square crop holding at least one box,
``zoom_range`` times smaller than the input, resized back: small potholes become large ones),
horizontal flip, scale/translate (``Affine``, grey 114 fill), HSV, brightness/contrast, blur,
Gaussian noise. Boxes follow every geometric change; boxes less than ``min_visibility``
visible after cropping are dropped.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from negobs.deploy.runtime.letterbox import PAD_VALUE
from negobs.pipeline.training.config import AugmentConfig


class Augment:
    """Callable ``(samples, index) -> (canvas, boxes, classes)`` for one training sample."""

    def __init__(self, size: int, config: AugmentConfig | None = None, seed: int = 0) -> None:
        import albumentations as A  # lazy: optional extra [train]

        cfg = config or AugmentConfig()
        self.cfg, self.size = cfg, size
        self.rng = np.random.default_rng(seed)
        bbox = A.BboxParams(format="pascal_voc", label_fields=["classes"],
                            min_visibility=float(cfg.min_visibility), clip=True)
        self.mosaic = None
        if cfg.mosaic > 0:
            self.mosaic = A.Compose(
                [A.Mosaic(grid_yx=(2, 2), target_size=(size, size), cell_shape=(size, size),
                          fill=PAD_VALUE, p=1.0)],
                bbox_params=bbox, seed=seed,
            )
        lo, hi = cfg.scale
        t = float(cfg.translate)
        self.pipeline = A.Compose(
            [
                *zoom_in(size, cfg.zoom_range, float(cfg.zoom)),
                A.HorizontalFlip(p=cfg.flip),
                A.Affine(scale=(lo, hi), translate_percent=(-t, t), border_mode=cv2.BORDER_CONSTANT,
                         fill=PAD_VALUE, p=cfg.affine),
                A.HueSaturationValue(cfg.hue, cfg.saturation, cfg.value, p=cfg.hsv),
                A.RandomBrightnessContrast(p=cfg.brightness_contrast),
                A.OneOf([A.Blur(blur_limit=(3, 5)), A.GaussianBlur(blur_limit=(3, 5))],
                        p=cfg.blur),
                A.GaussNoise(std_range=(0.02, 0.08), p=cfg.noise),
            ],
            bbox_params=bbox, seed=seed,
        )

    def reseed(self, seed: int) -> None:
        """Restart every random stream from ``seed`` (called at each epoch: resumable)."""
        self.rng = np.random.default_rng(seed)
        self.pipeline.set_random_seed(seed)
        if self.mosaic is not None:
            self.mosaic.set_random_seed(seed)

    def __call__(self, samples: Sequence, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = samples[index]
        image, boxes, classes = s.canvas, s.boxes, s.classes
        if self.mosaic is not None and len(samples) >= 4 and self.rng.random() < self.cfg.mosaic:
            others = self.rng.choice(len(samples), size=3, replace=True)
            meta = [{"image": samples[j].canvas, "bboxes": samples[j].boxes,
                     "classes": samples[j].classes} for j in others]
            out = self.mosaic(image=image, bboxes=boxes, classes=classes, mosaic_metadata=meta)
            image, boxes, classes = out["image"], out["bboxes"], out["classes"]
        out = self.pipeline(image=image, bboxes=np.asarray(boxes, dtype=np.float32).reshape(-1, 4),
                            classes=np.asarray(classes))
        boxes = np.asarray(out["bboxes"], dtype=np.float32).reshape(-1, 4)
        keep = ((boxes[:, 2] - boxes[:, 0]) > 1) & ((boxes[:, 3] - boxes[:, 1]) > 1)
        return out["image"], boxes[keep], np.asarray(out["classes"], dtype=np.int64)[keep]


def zoom_in(size: int, zoom_range: Sequence[float], p: float) -> list:
    """With probability ``p``: a square crop ``size / z`` px (``z`` one of four steps over
    ``zoom_range``) that holds at least one box, resized back to ``size`` (no transform at 0)."""
    import albumentations as A  # lazy: optional extra [train]

    if p <= 0:
        return []
    lo, hi = (float(v) for v in zoom_range)
    if not 1.0 <= lo <= hi:
        raise ValueError(f"zoom_range must be 1 <= lo <= hi, got {list(zoom_range)}")
    sides = sorted({max(32, round(size / z)) for z in np.geomspace(lo, hi, 4)})
    crops = [A.AtLeastOneBBoxRandomCrop(height=c, width=c) for c in sides]
    return [A.Sequential([A.OneOf(crops, p=1.0), A.Resize(size, size)], p=p)]
