"""``train:`` of params.yaml as typed, validated structures (the one config pattern).

``negobs train`` builds :class:`TrainParams` with the rest of params.yaml (so an unknown key,
a wrong type or an out-of-range value anywhere in it,
``train.families.cpu.models.resnet.batch_size``, is refused with its dotted path and exit 3
before anything runs). A family and its model entries are override levels
(:class:`TrainSettings`: every field None, "not set at this level"); :func:`model_config`
resolves defaults < family < family.models.<model> into one :class:`TrainConfig`, whose
fields hold the defaults, with :func:`dataclasses.replace`. The loop takes that config.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, Literal

from negobs.core.errors import InputError, UsageError
from negobs.core.params import between

#: The detectors ``negobs train --model`` knows (negobs.pipeline.training.detector)
MODEL_NAMES = ("tinyyolo", "resnet", "densenet", "darknet")


@dataclass(frozen=True)
class AugmentParams:
    """``augment:`` of a family or model entry (defaults: :class:`AugmentConfig`);
    probabilities in [0, 1]."""

    flip: float | None = between(None, lo=0.0, hi=1.0)
    hsv: float | None = between(None, lo=0.0, hi=1.0)
    hue: float | None = between(None, lo=0.0)
    saturation: float | None = between(None, lo=0.0)
    value: float | None = between(None, lo=0.0)
    brightness_contrast: float | None = between(None, lo=0.0, hi=1.0)
    scale: tuple[float, float] | None = None
    translate: float | None = between(None, lo=0.0, hi=1.0)
    affine: float | None = between(None, lo=0.0, hi=1.0)
    blur: float | None = between(None, lo=0.0, hi=1.0)
    noise: float | None = between(None, lo=0.0, hi=1.0)
    mosaic: float | None = between(None, lo=0.0, hi=1.0)
    zoom: float | None = between(None, lo=0.0, hi=1.0)
    zoom_range: tuple[float, float] | None = None
    min_visibility: float | None = between(None, lo=0.0, hi=1.0)


@dataclass(frozen=True)
class AugmentConfig:
    """The augmentations of a run (negobs.pipeline.training.augment.Augment): every
    :class:`AugmentParams` key with its default."""

    flip: float = 0.5
    hsv: float = 0.5
    hue: float = 5
    saturation: float = 30
    value: float = 20
    brightness_contrast: float = 0.3
    scale: tuple[float, float] = (0.75, 1.25)
    translate: float = 0.1
    affine: float = 0.7
    blur: float = 0.05
    noise: float = 0.05
    mosaic: float = 0.0
    zoom: float = 0.0
    zoom_range: tuple[float, float] = (1.5, 4.0)
    min_visibility: float = 0.3


@dataclass(frozen=True)
class LossParams:
    """``loss:``: negobs.pipeline.training.loss.YoloLoss keyword arguments (its defaults)."""

    box_gain: float | None = between(None, lo=0.0)
    obj_gain: float | None = between(None, lo=0.0)
    cls_gain: float | None = between(None, lo=0.0)
    anchor_t: float | None = between(None, lo=1.0)
    balance: tuple[float, ...] | None = None


@dataclass(frozen=True)
class TrainSettings:
    """The settings a family sets and a model entry may override (train.DEFAULTS: defaults)."""

    input_size: int | None = between(None, lo=32)  # a multiple of 32 (checked when merged)
    batch_size: int | None = between(None, lo=1)
    epochs: int | None = between(None, lo=1)
    time_budget_minutes: float | None = between(None, lo=0.0)
    optimizer: Literal["adamw", "sgd"] | None = None
    lr: float | None = between(None, lo=0.0)
    final_lr_ratio: float | None = between(None, lo=0.0)
    momentum: float | None = between(None, lo=0.0, hi=1.0)
    weight_decay: float | None = between(None, lo=0.0)
    warmup_epochs: float | None = between(None, lo=0.0)
    ema_decay: float | None = between(None, lo=0.0, hi=1.0)
    ema_tau: float | None = between(None, lo=0.0)
    patience: int | None = between(None, lo=0)
    val_interval: int | None = between(None, lo=1)
    grad_clip: float | None = between(None, lo=0.0)
    anchors_per_stride: int | None = between(None, lo=1)
    anchors: Literal["data", "yolov4-tiny", "cfg"] | None = None  # cfg: a Darknet cfg's
    multi_scale: tuple[float, float] | None = None
    conf_threshold_val: float | None = between(None, lo=0.0, hi=1.0)
    nms_iou: float | None = between(None, lo=0.0, hi=1.0)
    loss: LossParams | None = None
    augment: AugmentParams | None = None
    threads: int | None = between(None, lo=0)
    weights: str | None = None  # darknet: a Darknet .weights file (``--weights`` overrides)
    require_weights: bool | None = None  # darknet: refuse to start without weights
    freeze_epochs: float | None = between(None, lo=0.0)  # loaded layers frozen this long


@dataclass(frozen=True)
class ModelEntry(TrainSettings):
    """``train.families.<family>.models.<model>``: overrides and the architecture."""

    arch: dict = field(default_factory=dict)  # the detector's own keyword arguments


@dataclass(frozen=True)
class FamilyParams(TrainSettings):
    """``train.families.<family>``."""

    models: dict[Literal[MODEL_NAMES], ModelEntry] = field(  # type: ignore[valid-type]
        default_factory=dict)


@dataclass(frozen=True)
class TrainParams:
    """params.yaml ``train:`` (docs/training.md)."""

    family: str = "cpu"
    families: dict[str, FamilyParams] = field(default_factory=dict)


@dataclass(frozen=True)
class TrainConfig:
    """The settings one run trains with: the defaults, then the family's, then the model
    entry's (:func:`model_config`), then the command line's (``--epochs``, ``--time-budget``,
    ``--weights``). ``loss`` keeps None for "YoloLoss's own default"
    (negobs.pipeline.training.loss.YoloLoss's keyword arguments)."""

    input_size: int = 320
    batch_size: int = 16
    epochs: int = 100
    time_budget_minutes: float | None = None
    optimizer: Literal["adamw", "sgd"] = "adamw"
    lr: float = 1e-3
    final_lr_ratio: float = 0.05
    momentum: float = 0.937
    weight_decay: float = 5e-4
    warmup_epochs: float = 1.0
    ema_decay: float = 0.9999
    ema_tau: float = 2000
    patience: int = 30
    val_interval: int = 1  # validate (and consider best.pt) every N epochs, and at the end
    grad_clip: float = 10.0
    anchors_per_stride: int = 3
    anchors: Literal["data", "yolov4-tiny", "cfg"] = "data"  # k-means | yolov4-tiny's, scaled
    multi_scale: tuple[float, float] | None = None  # each batch resized by a factor in it
    conf_threshold_val: float = 0.001
    nms_iou: float = 0.45
    loss: LossParams = field(default_factory=LossParams)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    threads: int | None = None
    weights: str | None = None  # darknet: a Darknet .weights file to start from
    require_weights: bool = False  # darknet: refuse to train from scratch
    freeze_epochs: float = 0  # darknet: layers loaded from the weights frozen this long
    arch: dict = field(default_factory=dict)  # the detector's own keyword arguments

    def record(self) -> dict[str, Any]:
        """The settings as plain values (the checkpoint's ``params_hash`` is their hash);
        ``loss``: only the keys set."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["loss"], out["augment"] = given(self.loss), asdict(self.augment)
        return out


def given(level: Any) -> dict[str, Any]:
    """The fields an override level sets (not None), e.g. YoloLoss's keyword arguments."""
    return {k: v for k, v in asdict(level).items() if v is not None}


def _over(base: Any, level: Any, *, skip: tuple[str, ...] = ()) -> Any:
    """``base`` with the fields ``level`` sets (not None); ``loss`` / ``augment`` merged."""
    values = {f.name: getattr(level, f.name) for f in fields(level)
              if f.name in {g.name for g in fields(base)} and f.name not in skip}
    for key in ("loss", "augment"):
        if values.get(key) is not None:
            values[key] = _over(getattr(base, key), values[key])
    return replace(base, **{k: v for k, v in values.items() if v is not None})


def model_config(train: TrainParams, model: str, family: str) -> TrainConfig:
    """Settings of ``model`` in ``family``: defaults < family < family.models.<model> (the
    architecture: the model entry's ``arch``)."""
    if model not in MODEL_NAMES:
        raise UsageError(f"unknown model {model!r}: expected one of {', '.join(MODEL_NAMES)}")
    if family not in train.families:
        known = ", ".join(train.families) or "none"
        raise UsageError(f"unknown family {family!r} in params.yaml train.families "
                         f"(known: {known})")
    fam = train.families[family]
    entry = fam.models.get(model, ModelEntry())
    cfg = _over(_over(TrainConfig(), fam, skip=("models",)), entry, skip=("arch",))
    cfg = replace(cfg, arch=dict(entry.arch))
    _check_config(cfg, f"train.families.{family}")
    return cfg


def _check_config(cfg: TrainConfig, where: str) -> None:
    """The resolved settings' cross-field checks (InputError naming ``where.key``)."""
    if cfg.input_size <= 0 or cfg.input_size % 32:
        raise InputError(f"input_size {cfg.input_size} is not a positive multiple of 32",
                         path="params.yaml", field=f"{where}.input_size")
    ranges = {"multi_scale": (cfg.multi_scale, 0.0),  # [lo, hi], lo > 0
              "augment.zoom_range": (cfg.augment.zoom_range, 1.0)}  # lo >= 1
    for key, (ranged, floor) in ranges.items():
        if ranged is None:
            continue
        ok = len(ranged) == 2 and ranged[0] <= ranged[1] and (
            ranged[0] >= floor if floor else ranged[0] > 0)
        if not ok:
            raise InputError(f"{key} must be [lo, hi] with lo <= hi and lo "
                             f"{'>= 1' if floor else '> 0'}, got {list(ranged)}",
                             path="params.yaml", field=f"{where}.{key}")
