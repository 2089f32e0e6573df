"""The currency between stages: a box in pixel xyxy and an annotation of one image.

Coordinates are continuous pixel coordinates of the *displayed* (EXIF-corrected) image:
the top-left corner of the image is (0, 0), the bottom-right corner is (width, height), and
pixel ``i`` covers ``[i, i + 1)``. Format-specific conventions (YOLO's normalised centres,
VOC's 1-based inclusive integers, COCO's xywh) are handled by their readers and writers.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace


@dataclass(frozen=True)
class Box:
    """An axis-aligned box ``x0 < x1``, ``y0 < y1`` in pixels, with a class id."""

    x0: float
    y0: float
    x1: float
    y1: float
    cls: int = 0
    difficult: bool = False
    truncated: bool = False

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def height(self) -> float:
        return self.y1 - self.y0

    @property
    def area(self) -> float:
        return max(0.0, self.width) * max(0.0, self.height)

    def xyxy(self) -> tuple[float, float, float, float]:
        return (self.x0, self.y0, self.x1, self.y1)

    def scaled(self, sx: float, sy: float) -> Box:
        """The same box in an image resized by ``sx`` horizontally and ``sy`` vertically."""
        return replace(self, x0=self.x0 * sx, y0=self.y0 * sy, x1=self.x1 * sx, y1=self.y1 * sy)


@dataclass
class Annotation:
    """All boxes of one image. ``image`` is the image's file name (its id in the dataset)."""

    image: str
    width: int
    height: int
    boxes: list[Box] = field(default_factory=list)

    def scaled_to(self, width: int, height: int) -> Annotation:
        """The annotation of the same image resized to ``width`` x ``height``."""
        sx, sy = width / self.width, height / self.height
        return Annotation(self.image, width, height, [b.scaled(sx, sy) for b in self.boxes])


DEFAULT_CLASSES: tuple[str, ...] = ("pothole",)
