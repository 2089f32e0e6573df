"""The negobs metadata an exported ONNX model carries, so that it runs with nothing else.

Stored as ONNX ``metadata_props`` (string key/value pairs). Every value is JSON, so a model
opened in Netron or ``onnx.load`` is readable, and ``detect`` needs no checkpoint or config:

* ``negobs.format`` - version of this layout (``1``)
* ``model``, ``family`` - e.g. ``tinyyolo`` / ``cpu``
* ``class_names`` - list of names, index = class id
* ``input_size`` - square network input in pixels (multiple of 32)
* ``letterbox`` - ``{"pad_value": 114, "centred": true}``
* ``normalization`` - ``{"scale": 1/255, "mean": [...], "std": [...]}`` (RGB order)
* ``anchors`` (per stride, list of ``[w, h]`` in input pixels), ``strides``
* ``params_hash``, ``dataset_version`` - which training run and data made it
* ``outputs`` - ``{"decoded": name, "raw": [names], "nms": bool, "detections": name|null}``

numpy/stdlib only: the deployed runtime imports this.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from negobs.core.errors import ModelError

FORMAT_VERSION = 1
FORMAT_KEY = "negobs.format"

#: keys every negobs model must carry (besides ``negobs.format``)
REQUIRED_KEYS = (
    "model",
    "family",
    "class_names",
    "input_size",
    "letterbox",
    "normalization",
    "anchors",
    "strides",
    "params_hash",
    "dataset_version",
    "outputs",
)

DECODED_OUTPUT = "decoded"
DETECTIONS_OUTPUT = "detections"
INPUT_NAME = "images"


@dataclass(frozen=True)
class ModelMeta:
    """Parsed negobs metadata of an exported model."""

    model: str
    family: str
    class_names: tuple[str, ...]
    input_size: int
    letterbox: dict[str, Any]
    normalization: dict[str, Any]
    anchors: list[list[list[float]]]
    strides: list[int]
    params_hash: str
    dataset_version: str
    outputs: dict[str, Any]
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def nms_in_graph(self) -> bool:
        return bool(self.outputs.get("nms", False))

    def as_dict(self) -> dict[str, Any]:
        """Plain dict (JSON-serialisable), ``extra`` keys merged in."""
        out = {k: getattr(self, k) for k in REQUIRED_KEYS}
        out["class_names"] = list(self.class_names)
        out.update(self.extra)
        return out


def encode_metadata(meta: dict[str, Any]) -> dict[str, str]:
    """The ``metadata_props`` key/value strings for ``meta`` (a checkpoint's meta + outputs)."""
    missing = [k for k in REQUIRED_KEYS if k not in meta]
    if missing:
        raise ValueError(f"model metadata lacks {', '.join(missing)}")
    props = {FORMAT_KEY: json.dumps(FORMAT_VERSION)}
    for key, value in meta.items():
        props[key] = json.dumps(value, sort_keys=True)
    return props


def decode_metadata(props: dict[str, str], path: str | Path) -> ModelMeta:
    """Parse and check ``metadata_props``; :class:`ModelError` naming ``path`` when wrong."""
    if FORMAT_KEY not in props:
        raise ModelError(
            "not a negobs model: the ONNX file carries no negobs metadata "
            "(export it with `negobs export`)",
            path=path,
        )
    values: dict[str, Any] = {}
    for key, text in props.items():
        try:
            values[key] = json.loads(text)
        except json.JSONDecodeError:
            if key in REQUIRED_KEYS or key == FORMAT_KEY:
                raise ModelError("metadata is not valid JSON", path=path, field=key) from None
            values[key] = text
    if values[FORMAT_KEY] != FORMAT_VERSION:
        raise ModelError(
            f"metadata format {values[FORMAT_KEY]!r} is not supported (expected "
            f"{FORMAT_VERSION})",
            path=path,
        )
    missing = [k for k in REQUIRED_KEYS if k not in values]
    if missing:
        raise ModelError(f"metadata lacks {', '.join(missing)}", path=path)
    names = values["class_names"]
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise ModelError("must be a non-empty list of names", path=path, field="class_names")
    size = values["input_size"]
    if not isinstance(size, int) or size <= 0 or size % 32:
        raise ModelError(
            f"must be a positive multiple of 32, got {size!r}", path=path, field="input_size"
        )
    norm = values["normalization"]
    if not isinstance(norm, dict) or "scale" not in norm:
        raise ModelError("must be a mapping with 'scale'", path=path, field="normalization")
    outputs = values["outputs"]
    if not isinstance(outputs, dict) or DECODED_OUTPUT not in outputs:
        raise ModelError("must name the decoded output", path=path, field="outputs")
    extra = {
        k: v for k, v in values.items() if k not in REQUIRED_KEYS and k != FORMAT_KEY
    }
    return ModelMeta(
        model=str(values["model"]),
        family=str(values["family"]),
        class_names=tuple(names),
        input_size=size,
        letterbox=dict(values["letterbox"] or {}),
        normalization=dict(norm),
        anchors=values["anchors"],
        strides=[int(s) for s in values["strides"]],
        params_hash=str(values["params_hash"]),
        dataset_version=str(values["dataset_version"]),
        outputs=dict(outputs),
        extra=extra,
    )
