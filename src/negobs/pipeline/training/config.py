"""``train:`` of params.yaml as typed, validated structures (the one config pattern).

``negobs train`` builds :class:`TrainParams` from the section (through
``negobs.core.params.section_params``) so that an unknown key, a wrong type or an out-of-range value
anywhere in it (``train.families.cpu.models.resnet.batch_size``) is refused with its dotted
path and exit 3 before anything runs. Training itself merges the raw mapping, defaults <
family < family.models.<model> (:func:`negobs.pipeline.training.train.model_config`), so valid
params
train exactly as before. Every settings field is None here: "not set at this level".
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from negobs.core.params import between


@dataclass(frozen=True)
class AugmentParams:
    """``augment:`` (defaults: negobs.pipeline.training.augment.DEFAULTS); probabilities in [0,
    1]."""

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

    models: dict[Literal["tinyyolo", "resnet", "densenet", "darknet"], ModelEntry] = field(
        default_factory=dict)


@dataclass(frozen=True)
class TrainParams:
    """params.yaml ``train:`` (docs/training.md)."""

    family: str = "cpu"
    families: dict[str, FamilyParams] = field(default_factory=dict)
