"""Darknet ``.cfg`` / ``.weights`` reader: a torch detector built from a Darknet network.

``parse_cfg`` reads the sections; :class:`DarknetDetector` builds one small block per layer
(``[convolutional]`` with groups and batch norm, ``[shortcut]``, ``[route]`` with
``groups``/``group_id``, ``[maxpool]`` padded as Darknet pads it, ``[upsample]``,
``[dropout]``, ``[yolo]``) and satisfies the :class:`~negobs.pipeline.training.detector.Detector`
contract: ``forward(x)`` returns the raw head outputs ``[B, A, H, W, 5 + C]`` (stride 16
first), ``forward(x, decode=True)`` the decoded ``[B, N, 5 + C]`` in input pixels.

Box decoding is Darknet's ``[yolo]`` (``box_param = ("darknet", scale_x_y per head)``), not
the YOLOv5 form of ``Detector``: ``cx = (sigmoid(tx) * s - (s - 1) / 2 + gx) * stride`` and
``w = exp(tw) * anchor``, so COCO weights decode as Darknet decodes them; the loss
(:class:`~negobs.pipeline.training.loss.YoloLoss`) uses the same parameterisation.

``.weights``: int32 major, minor, revision, then uint64 ``seen`` (``major*10+minor >= 2``,
else int32), then float32 per convolutional layer in cfg order: with batch norm beta, gamma,
running mean, running variance, then the kernel; without: bias, then the kernel. A file
holding the first N convolutional layers only (``darknet partial``, e.g.
``yolov4-tiny.conv.29``) loads exactly those; any other float count is refused
(:class:`~negobs.core.errors.ModelError`, exit 4) naming both counts.
"""

from __future__ import annotations

import hashlib
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F  # noqa: N812

from negobs.core.errors import InputError, ModelError

#: Published Darknet weight files by size: (name, sha256 or None, where the figures come from).
KNOWN_WEIGHTS: dict[int, tuple[str, str | None, str]] = {
    1_384_268: ("yolo-fastest-1.1.weights",
                "1c445c42bbd6df63edea2cc69f99667b5650d663ca11e34b116240740cd42890",
                "github.com/dog-qiuqiu/Yolo-Fastest@96a2900 ModelZoo/yolo-fastest-1.1_coco"),
    3_693_964: ("yolo-fastest-1.1-xl.weights",
                "fac5fb41786c1f38f04972a658443b189f48720d7d117f9a044100e98a35b0c5",
                "github.com/dog-qiuqiu/Yolo-Fastest@96a2900 ModelZoo/yolo-fastest-1.1_coco"),
    24_251_276: ("yolov4-tiny.weights",
                 "cf9fbfd0f6d4869b35762f56100f50ed05268084078805f0e7989efe5bb8ca87",
                 "github.com/AlexeyAB/darknet releases (darknet_yolo_v4_pre)"),
    19_789_716: ("yolov4-tiny.conv.29", None,
                 "`darknet partial` of yolov4-tiny.weights: its first 19,789,716 bytes "
                 "(no sha256 published)"),
}

SECTIONS = ("net", "convolutional", "shortcut", "route", "maxpool", "upsample", "dropout",
            "yolo")
ACTIVATIONS = {"leaky": lambda: nn.LeakyReLU(0.1), "linear": nn.Identity, "relu": nn.ReLU,
               "mish": nn.Mish, "logistic": nn.Sigmoid, "swish": nn.SiLU}


@dataclass
class Section:
    """One ``[type]`` block of a cfg: its options (strings) and its line."""

    type: str
    options: dict[str, str]
    line: int
    path: str = "cfg"

    def int(self, key: str, default: int) -> int:
        return self._num(int, key, default)

    def float(self, key: str, default: float) -> float:
        return self._num(float, key, default)

    def ints(self, key: str, default: Sequence[int] = ()) -> list[int]:
        value = self.options.get(key)
        if value is None:
            return list(default)
        return [self._num(int, key, v.strip()) for v in value.split(",") if v.strip()]

    def _num(self, kind: type, key: str, default: Any) -> Any:
        value = self.options.get(key, default) if isinstance(default, int | float) else default
        try:
            return kind(value)
        except (TypeError, ValueError):
            raise InputError(f"[{self.type}] {key}={value!r} is not a number", path=self.path,
                             line=self.line, field=key) from None

    def error(self, message: str) -> InputError:
        """An InputError naming this section's file and line."""
        return InputError(message, path=self.path, line=self.line)


def parse_cfg(text: str, path: str | Path = "cfg") -> list[Section]:
    """The sections of a Darknet cfg (``[net]`` first); InputError naming file and line."""
    sections: list[Section] = []
    for n, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].split(";", 1)[0].strip()
        if not line:
            continue
        if line.startswith("["):
            if not line.endswith("]"):
                raise InputError(f"unclosed section header {line!r}", path=path, line=n)
            kind = line[1:-1].strip().lower()
            if kind not in SECTIONS:
                raise InputError(f"unsupported Darknet layer [{kind}] (supported: "
                                 f"{', '.join(SECTIONS)})", path=path, line=n)
            sections.append(Section(kind, {}, n, str(path)))
        elif "=" in line and sections:
            key, value = (s.strip() for s in line.split("=", 1))
            sections[-1].options[key] = value
        else:
            raise InputError(f"expected 'key=value' or '[section]', got {line!r}", path=path,
                             line=n)
    if not sections or sections[0].type != "net":
        raise InputError("a Darknet cfg starts with a [net] section", path=path)
    if not any(s.type == "yolo" for s in sections):
        raise InputError("no [yolo] layer: not a YOLO detector cfg", path=path)
    return sections


# ---------------------------------------------------------------------------- blocks


class ConvLayer(nn.Module):
    """``[convolutional]``: conv (+ batch norm) + activation."""

    def __init__(self, c_in: int, filters: int, size: int, stride: int, padding: int,
                 groups: int, bn: bool, activation: str) -> None:
        super().__init__()
        self.conv = nn.Conv2d(c_in, filters, size, stride, padding, groups=groups, bias=not bn)
        self.bn = nn.BatchNorm2d(filters, eps=1e-5, momentum=0.03) if bn else None
        self.act = ACTIVATIONS[activation]()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.conv(x)
        return self.act(self.bn(x) if self.bn is not None else x)


class MaxPoolLayer(nn.Module):
    """``[maxpool]`` as Darknet: ``size - 1`` padding, ``(size - 1) // 2`` of it before.

    Edge (replicate) padding equals Darknet's "skip what is outside" for a max: every
    window holds the border pixel it replicates. ``size=2 stride=1`` keeps the size."""

    def __init__(self, size: int, stride: int, padding: int) -> None:
        super().__init__()
        self.size, self.stride = size, stride
        self.pad = (padding // 2, padding - padding // 2) * 2  # left, right, top, bottom

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if any(self.pad):
            x = F.pad(x, self.pad, mode="replicate")
        return F.max_pool2d(x, self.size, self.stride)


class Upsample(nn.Module):
    """``[upsample]``: nearest neighbour by ``stride``."""

    def __init__(self, stride: int) -> None:
        super().__init__()
        self.stride = stride

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.interpolate(x, scale_factor=float(self.stride), mode="nearest")


class Route(nn.Module):
    """``[route]``: concatenation of earlier outputs, each cut in ``groups``, ``group_id`` kept."""

    def __init__(self, sources: list[int], groups: int, group_id: int) -> None:
        super().__init__()
        self.sources, self.groups, self.group_id = sources, groups, group_id

    def forward(self, outputs: list[torch.Tensor | None]) -> torch.Tensor:
        parts = []
        for i in self.sources:
            x = outputs[i]
            if self.groups > 1:
                x = x.chunk(self.groups, dim=1)[self.group_id]
            parts.append(x)
        return parts[0] if len(parts) == 1 else torch.cat(parts, dim=1)


class Shortcut(nn.Module):
    """``[shortcut]``: the previous output plus earlier ones, then the activation."""

    def __init__(self, sources: list[int], activation: str) -> None:
        super().__init__()
        self.sources = sources
        self.act = ACTIVATIONS[activation]()

    def forward(self, x: torch.Tensor, outputs: list[torch.Tensor | None]) -> torch.Tensor:
        for i in self.sources:
            x = x + outputs[i]
        return self.act(x)


@dataclass
class YoloHead:
    """One ``[yolo]`` layer: its anchors (input px), scale_x_y, stride and class count."""

    layer: int
    anchors: list[list[float]]
    scale_x_y: float
    stride: int
    classes: int


@dataclass
class ConvSpec:
    """Shape of one ``[convolutional]`` layer as the weights file stores it."""

    layer: int
    filters: int
    c_in_per_group: int
    size: int
    bn: bool

    @property
    def floats(self) -> int:
        kernel = self.filters * self.c_in_per_group * self.size ** 2
        return self.filters * (4 if self.bn else 1) + kernel


# ---------------------------------------------------------------------------- building


def _resolve(index: int, i: int, path: str | Path, line: int) -> int:
    j = index + i if index < 0 else index
    if not 0 <= j < i:
        raise InputError(f"layer {i} refers to layer {index}, which is not an earlier layer",
                         path=path, line=line)
    return j


def _conv(s: Section, c: int) -> tuple[ConvLayer, int, int, ConvSpec]:
    """A conv layer from its section (input channels ``c``): block, channels, stride, spec."""
    filters, size = s.int("filters", 1), s.int("size", 1)
    stride, groups = s.int("stride", 1), s.int("groups", 1)
    padding = size // 2 if s.int("pad", 0) else s.int("padding", 0)
    act = s.options.get("activation", "logistic")
    if s.int("dilation", 1) != 1 or {s.int("stride_x", stride), s.int("stride_y", stride)} != {
            stride}:
        raise s.error("unsupported dilation or stride_x/stride_y")
    if act not in ACTIVATIONS:
        raise s.error(f"unsupported activation {act!r} (supported: {', '.join(ACTIVATIONS)})")
    if groups < 1 or c % groups or filters % groups or filters < 1 or size < 1 or stride < 1:
        raise s.error(f"filters={filters} size={size} stride={stride} groups={groups}: not a "
                      f"valid convolution of {c} input channels")
    bn = bool(s.int("batch_normalize", 0))
    block = ConvLayer(c, filters, size, stride, padding, groups, bn, act)
    return block, filters, stride, ConvSpec(-1, filters, c // groups, size, bn)


def _yolo(s: Section, i: int, stride: int, c: int, path: str | Path) -> YoloHead:
    anchors = s.ints("anchors")
    mask = s.ints("mask", range(s.int("num", len(anchors) // 2)))
    classes = s.int("classes", 20)
    if s.int("new_coords", 0):
        raise InputError("[yolo] new_coords=1 (Scaled-YOLOv4) is not supported", path=path,
                         line=s.line)
    if len(anchors) % 2 or any(m >= len(anchors) // 2 for m in mask):
        raise InputError(f"[yolo] anchors {anchors} and mask {mask} do not agree", path=path,
                         line=s.line)
    if c != len(mask) * (5 + classes):
        raise InputError(f"[yolo] needs {len(mask)} x (5 + {classes}) = "
                         f"{len(mask) * (5 + classes)} channels, the layer before gives {c}",
                         path=path, line=s.line)
    pairs = [[float(anchors[2 * m]), float(anchors[2 * m + 1])] for m in mask]
    return YoloHead(i, pairs, s.float("scale_x_y", 1.0), stride, classes)


def remake_heads(sections: list[Section], num_classes: int) -> tuple[list[Section], list[int]]:
    """The cfg with every ``[yolo]`` set to ``num_classes`` and its conv's filters to match;
    returns the sections and the (layer) indices of the re-made convs."""
    out = [Section(s.type, dict(s.options), s.line, s.path) for s in sections]
    remade = []
    for k, s in enumerate(out):
        if s.type != "yolo" or s.int("classes", 20) == num_classes:
            continue
        mask = s.ints("mask", range(s.int("num", len(s.ints("anchors")) // 2)))
        s.options["classes"] = str(num_classes)
        conv = next((j for j in range(k - 1, 0, -1) if out[j].type == "convolutional"), None)
        if conv is None or any(out[j].type != "dropout" for j in range(conv + 1, k)):
            raise s.error("[yolo] does not follow a [convolutional]")
        out[conv].options["filters"] = str(len(mask) * (5 + num_classes))
        remade.append(conv - 1)  # layer index: sections[0] is [net]
    return out, remade


# ---------------------------------------------------------------------------- the model


class DarknetDetector(nn.Module):
    """A Darknet YOLO network as a negobs detector (raw head outputs, decode, anchors)."""

    model_name = "darknet"

    def __init__(self, cfg_text: str, num_classes: int | None = None, input_size: int | None = None,
                 anchors: Sequence[Sequence[Sequence[float]]] | None = None,
                 cfg_name: str = "cfg") -> None:
        super().__init__()
        self.cfg_text, self.cfg_name = cfg_text, cfg_name
        source = parse_cfg(cfg_text, cfg_name)
        self.source_specs = _conv_specs(source, cfg_name)  # what a COCO .weights file holds
        heads0 = [s for s in source if s.type == "yolo"]
        num_classes = heads0[0].int("classes", 20) if num_classes is None else num_classes
        sections, self.remade = remake_heads(source, num_classes)
        net = sections[0]
        self.input_size = int(input_size or net.int("width", 416))
        self.channels_in = net.int("channels", 3)
        self.num_classes = num_classes
        self.layers, self.heads, specs = _build_layers(sections[1:], self.channels_in, cfg_name)
        self.specs = specs
        order = sorted(range(len(self.heads)), key=lambda k: self.heads[k].stride)
        self.heads = [self.heads[k] for k in order]
        self.strides = tuple(h.stride for h in self.heads)
        if len({len(h.anchors) for h in self.heads}) != 1:
            raise InputError("every [yolo] layer must have the same number of anchors (mask)",
                             path=cfg_name)
        if self.input_size % max(self.strides) or self.input_size <= 0:
            raise InputError(f"input size {self.input_size} is not a multiple of the largest "
                             f"stride {max(self.strides)}", path=cfg_name)
        self.box_param = ("darknet", tuple(h.scale_x_y for h in self.heads))
        cfg_anchors = [h.anchors for h in self.heads]
        self.register_buffer("anchors", torch.tensor(anchors if anchors is not None
                                                     else cfg_anchors, dtype=torch.float32))
        if list(self.anchors.shape) != [len(self.heads), len(self.heads[0].anchors), 2]:
            raise ValueError(f"anchors must be [{len(self.heads)}, "
                             f"{len(self.heads[0].anchors)}, 2], got {list(self.anchors.shape)}")
        self.num_anchors = int(self.anchors.shape[1])
        self._keep = _kept_outputs(self.layers)
        self._yolo_layers = {h.layer for h in self.heads}
        self.pretrained: list[int] = []  # layers whose weights came from a Darknet file
        self._frozen = False
        self._init_remade()

    def _init_remade(self) -> None:
        """Objectness prior of ~8 objects per 640 px image; class prior 0.6 (as Detector)."""
        head_of = {h.layer: h for h in self.heads}
        for li in self.remade:
            nxt = next(j for j in range(li + 1, len(self.layers)) if j in head_of)
            b = self.layers[li].conv.bias.view(self.num_anchors, -1)
            with torch.no_grad():
                b[:, 4] = math.log(8 / (640 / head_of[nxt].stride) ** 2)
                b[:, 5:] = math.log(0.6 / max(self.num_classes - 0.99, 0.01))

    def forward(self, x: torch.Tensor, decode: bool = False) -> list[torch.Tensor] | torch.Tensor:
        outputs: list[torch.Tensor | None] = []
        raw: dict[int, torch.Tensor] = {}
        for i, layer in enumerate(self.layers):
            if isinstance(layer, Route):
                x = layer(outputs)
            elif isinstance(layer, Shortcut):
                x = layer(x, outputs)
            elif isinstance(layer, nn.Identity) and i in self._yolo_layers:
                b, _, h, w = x.shape
                p = x.view(b, self.num_anchors, 5 + self.num_classes, h, w)
                raw[i] = p.permute(0, 1, 3, 4, 2)
            else:
                x = layer(x)
            outputs.append(x if i in self._keep else None)
        outs = [raw[h.layer] for h in self.heads]
        return self.decode(outs) if decode else outs

    def decode(self, outs: list[torch.Tensor]) -> torch.Tensor:
        """Raw head outputs to ``[B, N, 5 + C]``, Darknet's ``[yolo]`` decoding."""
        decoded = []
        for i, p in enumerate(outs):
            b, a, h, w, no = p.shape
            gy, gx = torch.meshgrid(torch.arange(h, device=p.device, dtype=p.dtype),
                                    torch.arange(w, device=p.device, dtype=p.dtype), indexing="ij")
            grid = torch.stack((gx, gy), dim=-1).view(1, 1, h, w, 2)
            scale = float(self.heads[i].scale_x_y)
            xy = (p[..., 0:2].sigmoid() * scale - (scale - 1) / 2 + grid) * float(self.strides[i])
            wh = p[..., 2:4].exp() * self.anchors[i].view(1, a, 1, 1, 2)
            box = torch.cat([xy - wh / 2, xy + wh / 2, p[..., 4:].sigmoid()], dim=-1)
            decoded.append(box.reshape(b, a * h * w, no))
        return torch.cat(decoded, dim=1)

    def freeze(self, on: bool) -> None:
        """Freeze (or thaw) the layers loaded from a Darknet file, their batch norms in eval."""
        self._frozen = on
        for i in self.pretrained:
            for p in self.layers[i].parameters():
                p.requires_grad_(not on)
        self.train(self.training)

    def train(self, mode: bool = True) -> DarknetDetector:
        super().train(mode)
        if mode and self._frozen:
            for i in self.pretrained:
                self.layers[i].eval()
        return self

    def load_darknet(self, path: str | Path) -> dict[str, Any]:
        """Load a ``.weights`` file of this cfg (the full network or its first N convolutional
        layers); re-made head convs are skipped. Returns what was loaded."""
        header, floats, check = read_weights(path, self.source_specs, self.cfg_name)
        n_loaded, offset = 0, 0
        loaded_layers = []
        for spec in self.source_specs:
            if offset >= len(floats):
                break
            chunk = floats[offset : offset + spec.floats]
            offset += spec.floats
            n_loaded += 1
            if spec.layer in self.remade:
                continue
            _set_conv(self.layers[spec.layer], spec, chunk)
            loaded_layers.append(spec.layer)
        self.pretrained = loaded_layers
        # the file holds the first N layers: up to the first convolution it does not hold
        specs = self.source_specs
        upto = specs[n_loaded].layer if n_loaded < len(specs) else len(self.layers)
        return {"file": str(path), "header": header, "sha256": check,
                "conv_layers_in_file": n_loaded, "conv_layers_total": len(specs),
                "layers": upto, "conv_layers_loaded": len(loaded_layers),
                "remade_skipped": [i for i in self.remade if i < upto],
                "loaded_layers": loaded_layers}


def _build_layers(sections: list[Section], c_in: int, path: str | Path
                  ) -> tuple[nn.ModuleList, list[YoloHead], list[ConvSpec]]:
    """One block per layer; tracks channels and stride of every output."""
    layers, heads, specs = nn.ModuleList(), [], []
    chans: list[int] = []
    strides: list[int] = []
    c, stride = c_in, 1
    for i, s in enumerate(sections):
        if s.type == "convolutional":
            block, c, st, spec = _conv(s, c)
            spec.layer = i
            specs.append(spec)
            stride *= st
        elif s.type in ("route", "shortcut"):
            block, c, stride = _join(s, i, chans, strides, c, path)
        elif s.type == "maxpool":
            st = s.int("stride", 1)
            size = s.int("size", st)
            block = MaxPoolLayer(size, st, s.int("padding", size - 1))
            stride *= st
        elif s.type == "upsample":
            block = Upsample(s.int("stride", 2))
            stride //= s.int("stride", 2)
        elif s.type == "dropout":
            block = nn.Dropout(s.float("probability", 0.5))
        else:  # yolo
            heads.append(_yolo(s, i, stride, c, path))
            block = nn.Identity()
        layers.append(block)
        chans.append(c)
        strides.append(stride)
    return layers, heads, specs


def _join(s: Section, i: int, chans: list[int], strides: list[int], c: int, path: str | Path
          ) -> tuple[nn.Module, int, int]:
    """A route or shortcut block: the block, its output channels and stride."""
    key = "layers" if s.type == "route" else "from"
    srcs = [_resolve(j, i, path, s.line) for j in s.ints(key)]
    if not srcs:
        raise InputError(f"[{s.type}] without '{key}'", path=path, line=s.line)
    if s.type == "shortcut":
        if any(chans[j] != c or strides[j] != strides[-1] for j in srcs):
            raise InputError("[shortcut] adds layers of another shape", path=path, line=s.line)
        if "weights_type" in s.options and s.options["weights_type"] != "none":
            raise InputError("weighted [shortcut] is not supported", path=path, line=s.line)
        return Shortcut(srcs, s.options.get("activation", "linear")), c, strides[-1]
    groups, gid = s.int("groups", 1), s.int("group_id", 0)
    if any(chans[j] % groups for j in srcs) or not 0 <= gid < groups:
        raise InputError(f"[route] groups={groups} group_id={gid} does not split its layers",
                         path=path, line=s.line)
    if len({strides[j] for j in srcs}) != 1:
        raise InputError("[route] joins layers of different sizes", path=path, line=s.line)
    return Route(srcs, groups, gid), sum(chans[j] // groups for j in srcs), strides[srcs[0]]


def _kept_outputs(layers: nn.ModuleList) -> set[int]:
    keep = set()
    for layer in layers:
        if isinstance(layer, Route | Shortcut):
            keep.update(layer.sources)
    return keep


def _conv_specs(sections: list[Section], path: str | Path) -> list[ConvSpec]:
    """The conv layers' shapes of a cfg as written (classes untouched)."""
    return _build_layers(sections[1:], sections[0].int("channels", 3), path)[2]


def _set_conv(layer: ConvLayer, spec: ConvSpec, chunk: np.ndarray) -> None:
    f = spec.filters
    parts = [f] * (4 if spec.bn else 1)
    vecs, k = [], 0
    for n in parts:
        vecs.append(torch.from_numpy(chunk[k : k + n].copy()))
        k += n
    kernel = torch.from_numpy(chunk[k:].copy()).view_as(layer.conv.weight)
    with torch.no_grad():
        if spec.bn:
            layer.bn.bias.copy_(vecs[0])
            layer.bn.weight.copy_(vecs[1])
            layer.bn.running_mean.copy_(vecs[2])
            layer.bn.running_var.copy_(vecs[3])
        else:
            layer.conv.bias.copy_(vecs[0])
        layer.conv.weight.copy_(kernel)


# ---------------------------------------------------------------------------- weights files


def check_known(path: Path, size: int) -> str:
    """sha256 against the published figure when the size is a known file's; what was found."""
    known = KNOWN_WEIGHTS.get(size)
    if known is None:
        return "not a published file (size unknown): no sha256 to check"
    name, sha, source = known
    if sha is None:
        return f"size of {name} ({source})"
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    if digest != sha:
        raise ModelError(f"has the size of {name} ({size:,} bytes) but sha256 {digest}, not "
                         f"the published {sha} ({source}): damaged or another file", path=path)
    return f"sha256 of {name} verified ({source})"


def read_weights(path: str | Path, specs: Sequence[ConvSpec], cfg_name: str = "the cfg"
                 ) -> tuple[dict[str, int], np.ndarray, str]:
    """Header, float32 values and the sha256 verdict of a ``.weights`` file; ModelError (exit
    4) unless its floats are exactly the cfg's, or those of its first N conv layers."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ModelError(f"cannot read Darknet weights: {exc.strerror or exc}", path=path) from None
    if len(data) < 16:
        raise ModelError(f"{len(data)} bytes: too short for a Darknet weights header", path=path)
    major, minor, revision = struct.unpack("<3i", data[:12])
    wide = major * 10 + minor >= 2 and major < 1000 and minor < 1000
    seen = struct.unpack("<Q", data[12:20])[0] if wide else struct.unpack("<i", data[12:16])[0]
    start = 20 if wide else 16
    header = {"major": major, "minor": minor, "revision": revision, "seen": int(seen)}
    body = len(data) - start
    cumulative = np.cumsum([s.floats for s in specs]).tolist()
    total = cumulative[-1] if cumulative else 0
    if body % 4 or body // 4 not in cumulative:
        got = f"{body / 4:,.2f}" if body % 4 else f"{body // 4:,}"
        raise ModelError(f"holds {got} floats after its {start}-byte header but {cfg_name} needs "
                         f"{total:,} ({len(specs)} convolutional layers; a partial file must end "
                         "at a layer: "
                         + ", ".join(f"{c:,}" for c in cumulative[:3]) + ", ...)", path=path)
    check = check_known(path, len(data))
    return header, np.frombuffer(data, dtype="<f4", offset=start).astype(np.float32), check


def write_weights(path: str | Path, model: DarknetDetector, *, major: int = 0, minor: int = 2,
                  seen: int = 0, conv_layers: int | None = None) -> Path:
    """Write ``model``'s convolutional layers (the first ``conv_layers``) as Darknet weights."""
    chunks = [struct.pack("<3i", major, minor, 0)]
    chunks.append(struct.pack("<Q", seen) if major * 10 + minor >= 2 else struct.pack("<i", seen))
    for spec in model.specs[:conv_layers]:
        layer = model.layers[spec.layer]
        if spec.bn:
            vecs = [layer.bn.bias, layer.bn.weight, layer.bn.running_mean, layer.bn.running_var]
        else:
            vecs = [layer.conv.bias]
        for t in [*vecs, layer.conv.weight]:
            chunks.append(t.detach().cpu().float().numpy().astype("<f4").tobytes())
    path = Path(path)
    path.write_bytes(b"".join(chunks))
    return path


# ---------------------------------------------------------------------------- negobs glue


def read_cfg_file(path: str | Path, field: str | None = None) -> str:
    """The text of a Darknet cfg; InputError naming the file (and params field) if absent."""
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read the Darknet cfg: {getattr(exc, 'strerror', None) or exc}",
                         path=path, field=field) from None


def resolve_arch(arch: dict[str, Any], field: str) -> dict[str, Any]:
    """``arch: {cfg: PATH}`` of params.yaml to the checkpoint's self-contained config."""
    if "darknet_cfg" in arch:
        return dict(arch)
    if not arch.get("cfg"):
        raise InputError("the darknet model needs arch.cfg: the path of a Darknet .cfg",
                         path="params.yaml", field=field)
    text = read_cfg_file(arch["cfg"], field=f"{field}.cfg")
    parse_cfg(text, arch["cfg"])
    return {"cfg_file": Path(arch["cfg"]).name, "darknet_cfg": text,
            "cfg_sha256": hashlib.sha256(text.encode()).hexdigest()}


def check_weights(path: str | Path, arch: dict[str, Any]) -> str:
    """Refuse (ModelError, exit 4) a weights file that does not fit ``arch``'s cfg as
    written (COCO classes); returns the sha256 verdict."""
    sections = parse_cfg(arch["darknet_cfg"], arch.get("cfg_file", "cfg"))
    name = arch.get("cfg_file", "cfg")
    return read_weights(path, _conv_specs(sections, name), name)[2]


def build_from_meta(meta: dict[str, Any]) -> DarknetDetector:
    """The (untrained) darknet detector a checkpoint's ``meta`` describes."""
    config = meta.get("config") or {}
    if "darknet_cfg" not in config:
        raise ModelError("darknet checkpoint meta lacks config.darknet_cfg")
    return DarknetDetector(config["darknet_cfg"], len(meta["class_names"]),
                           int(meta["input_size"]), meta["anchors"],
                           cfg_name=config.get("cfg_file", "cfg"))


def cfg_anchors(arch: dict[str, Any]) -> list[list[list[float]]]:
    """The anchors the cfg's ``[yolo]`` layers give, stride 16 first."""
    model = DarknetDetector(arch["darknet_cfg"], 1, cfg_name=arch.get("cfg_file", "cfg"))
    return model.anchors.tolist()


def init_label(report: dict[str, Any] | None) -> str:
    """What a run was initialised from, as ``negobs compare`` shows it."""
    if not report:
        return "scratch"
    name = Path(report["file"]).name
    if report["conv_layers_in_file"] < report["conv_layers_total"]:
        return f"{name} ({report['layers']} layers)"
    return f"{name} (all {report['layers']} layers, {len(report['remade_skipped'])} heads re-made)"
