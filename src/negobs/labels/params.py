"""``labels:`` of params.yaml (``negobs labels``): the expected classes and the checks'
tolerances."""

from __future__ import annotations

from dataclasses import dataclass

from negobs.core.errors import InputError
from negobs.core.params import between


@dataclass(frozen=True)
class LabelsParams:
    """``params.yaml`` ``labels:`` (``negobs labels``)."""

    classes: list[str] | None = None  # expected class names (class id = position)
    agreement_iou: float = between(0.9, lo=0.0, hi=1.0)  # YOLO and VOC box of an image agree
    agreement_px: float = between(1.0, lo=0.0)  # ... or every edge within this
    yolo_tolerance: float = between(1e-4, lo=0.0)  # spill over the border (normalised)
    voc_tolerance_px: float = between(1.0, lo=0.0)  # ... (pixels)
    require_labels: bool = False  # an image without a label is an error
    skip_invalid: bool = False  # drop images whose labels have errors instead of failing
    workers: int = between(0, lo=0)  # processes checking labels (0: one per core) ...
    parallel_min_files: int = between(4000, lo=1)  # ... from this many label stems on

    def __post_init__(self) -> None:
        if self.classes is not None and (not self.classes
                                         or not all(n.strip() for n in self.classes)):
            raise InputError("must be a list of class names", field="labels.classes")

    def checks(self) -> dict[str, float]:
        """validate_dir's tolerance (and process pool) keyword arguments."""
        return {k: getattr(self, k) for k in
                ("agreement_iou", "agreement_px", "yolo_tolerance", "voc_tolerance_px",
                 "workers", "parallel_min_files")}
