"""``release:`` of params.yaml (``negobs add`` and ``negobs release``) and what a release
takes of its project's params file (:class:`ReleaseInputs`)."""

from __future__ import annotations

from dataclasses import dataclass, field

from negobs.core.errors import InputError
from negobs.core.params import between
from negobs.labels.types import DEFAULT_CLASSES
from negobs.pipeline.data.ingest import IngestParams
from negobs.pipeline.data.split import SplitParams
from negobs.pipeline.release.incoming import Limits


@dataclass(frozen=True)
class AddParams:
    """The ``release:`` section of ``params.yaml`` (``negobs add`` and ``negobs release``)."""

    max_file_mb: float = between(50.0, lo=0.0)     # > 0
    max_batch_files: int = between(5000, lo=1)
    max_batch_mb: float = between(4096.0, lo=0.0)  # > 0
    max_compression_ratio: float = between(100.0, lo=0.0)  # > 0
    keep_icc: bool = True
    repro_target: str = "stats"  # "" = every stage

    def __post_init__(self) -> None:
        for name in ("max_file_mb", "max_batch_mb", "max_compression_ratio"):
            if getattr(self, name) <= 0:
                raise InputError(f"must be a number > 0, got {getattr(self, name)!r}",
                                 field=f"release.{name}")

    @property
    def max_file_bytes(self) -> int:
        return int(self.max_file_mb * 1024 * 1024)

    def limits(self) -> Limits:
        return Limits(self.max_file_bytes, self.max_batch_files,
                      int(self.max_batch_mb * 1024 * 1024), float(self.max_compression_ratio))


@dataclass(frozen=True)
class ReleaseInputs:
    """What ``negobs add`` and ``negobs release`` take of the dataset project's params.yaml
    (its typed sections; the CLI reads the file once)."""

    release: AddParams = field(default_factory=AddParams)
    ingest: IngestParams = field(default_factory=IngestParams)  # queue images, hashes
    split: SplitParams = field(default_factory=SplitParams)  # the datasheet's targets
    classes: tuple[str, ...] = DEFAULT_CLASSES  # labels.classes
