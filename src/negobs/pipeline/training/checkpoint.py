"""Checkpoints: tensors and plain Python values only, loaded with ``weights_only=True``.

A checkpoint is ``{"model": state_dict, "meta": {...}, ...training state...}``. In ``best.pt``
``model`` holds the EMA weights; ``last.pt`` also carries ``raw_model``, ``optimizer``,
``ema_updates``, ``epoch``, ``step``, ``best_fitness``, ``stale_epochs`` and ``elapsed`` for
``--resume``. ``meta`` describes the model completely (see ``META_KEYS``), so evaluation and
export need nothing else.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from negobs.core.errors import ModelError, NegobsError
from negobs.core.io import atomic_path
from negobs.pipeline.training.detector import MODEL_NAMES, Detector, build_detector

META_KEYS = (
    "model",  # tinyyolo | resnet | densenet | darknet
    "family",  # cpu | thesis | fastest | ...
    "config",  # architecture parameters of the backbone/neck (darknet: the cfg's text)
    "init",  # what the weights started from: "scratch" or the Darknet file and its layers
    "input_size",  # network input, a multiple of 32
    "class_names",
    "anchors",  # per stride, [[w, h], ...] in input pixels
    "strides",  # [16, 32]
    "normalization",  # {"scale": 1/255, "mean": [...], "std": [...]}
    "letterbox",  # {"pad_value": 114, "centred": True}
    "params_hash",  # sha256 of the train params
    "dataset_version",  # sha256 of the train split list + its labels
    "epoch",
    "metrics",
)


def save_checkpoint(path: str | Path, checkpoint: dict[str, Any]) -> Path:
    """Write ``checkpoint`` atomically."""
    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save(checkpoint, tmp)
    return path


def read_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """The checkpoint dict, or :class:`ModelError` naming the file."""
    path = Path(path)
    if not path.is_file():
        raise ModelError("checkpoint not found", path=path)
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # a hostile or damaged file can fail anywhere in the unpickler
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ModelError(f"not a readable negobs checkpoint ({msg})", path=path) from None
    if not isinstance(ckpt, dict) or "model" not in ckpt or "meta" not in ckpt:
        raise ModelError("not a negobs checkpoint (no 'model' and 'meta' entries)", path=path)
    meta = ckpt["meta"]
    missing = [k for k in ("model", "config", "input_size", "class_names", "anchors")
               if not isinstance(meta, dict) or k not in meta]
    if missing:
        raise ModelError(f"checkpoint meta lacks {', '.join(missing)}", path=path)
    if meta["model"] not in MODEL_NAMES:
        raise ModelError(f"unknown model {meta['model']!r} in checkpoint meta", path=path)
    return ckpt


def load_checkpoint(
    path: str | Path, map_location: str | torch.device = "cpu"
) -> tuple[Detector | torch.nn.Module, dict[str, Any]]:
    """The detector (eval mode, weights loaded) and the whole checkpoint dict."""
    ckpt = read_checkpoint(path, map_location)
    try:
        model = build_detector(ckpt["meta"])
        model.load_state_dict(ckpt["model"])
    except (RuntimeError, ValueError, KeyError, TypeError, NegobsError) as exc:
        msg = str(exc).splitlines()[0]
        raise ModelError(f"weights do not match the model in its meta ({msg})", path=path) from None
    return model.to(map_location).eval(), ckpt
