"""One detector, three backbones: a yolov4-tiny neck and two YOLO heads (strides 16, 32).

``Detector.forward(x)`` returns the raw head outputs, a list of two tensors
``[B, A, H, W, 5 + C]`` (stride 16 first), which the loss consumes.
``Detector.forward(x, decode=True)`` returns one tensor ``[B, N, 5 + C]``: ``x0 y0 x1 y1`` in
network-input pixels, objectness and ``C`` class probabilities, all after the sigmoid: the
convention of :mod:`negobs.deploy.runtime.postprocess`. The decode is plain tensor algebra (no
data-dependent control flow), so it traces and exports to ONNX.

Box decoding (YOLOv4's ``scale_x_y`` / YOLOv5 form): for a cell ``(gx, gy)`` at stride ``s``
with anchor ``(aw, ah)``, ``cx = (2 sigmoid(tx) - 0.5 + gx) s`` and ``w = aw (2 sigmoid(tw))^2``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
from torch import nn

from negobs.pipeline.training.backbones import ConvBNLeaky, _ch, build_backbone
from negobs.pipeline.training.config import MODEL_NAMES
from negobs.pipeline.training.darknet import build_from_meta

STRIDES = (16, 32)


class TinyNeck(nn.Module):
    """yolov4-tiny.cfg's neck (layers 27-35).

    1x1 256, 3x3 512 -> head (stride 32); from the 1x1: 1x1 128, upsample, concat with the
    backbone's stride-16 route, 3x3 256 -> head (stride 16).
    """

    def __init__(self, c16: int, c32: int, width: float = 1.0) -> None:
        super().__init__()
        c128, c256, c512 = _ch(128, width), _ch(256, width), _ch(512, width)
        self.reduce32 = ConvBNLeaky(c32, c256, 1)
        self.out32 = ConvBNLeaky(c256, c512, 3)
        self.lateral = ConvBNLeaky(c256, c128, 1)
        self.up = nn.Upsample(scale_factor=2, mode="nearest")
        self.out16 = ConvBNLeaky(c128 + c16, c256, 3)
        self.channels = (c256, c512)

    def forward(self, c16: torch.Tensor, c32: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        p32 = self.reduce32(c32)
        p16 = self.out16(torch.cat([self.up(self.lateral(p32)), c16], dim=1))
        return p16, self.out32(p32)


class Detector(nn.Module):
    """Backbone + neck + two YOLO heads with their anchors (a buffer: saved with the weights)."""

    def __init__(
        self,
        model: str,
        config: dict[str, Any],
        num_classes: int,
        anchors: Sequence[Sequence[Sequence[float]]],
        input_size: int,
        strides: Sequence[int] = STRIDES,
    ) -> None:
        super().__init__()
        if model not in MODEL_NAMES[:3]:  # darknet: training.darknet.DarknetDetector
            raise ValueError(f"unknown model {model!r}: expected one of "
                             f"{', '.join(MODEL_NAMES[:3])}")
        if input_size % 32:
            raise ValueError(f"input size must be a multiple of 32, got {input_size}")
        self.model_name, self.num_classes, self.input_size = model, num_classes, input_size
        self.strides = tuple(int(s) for s in strides)
        anchors_t = torch.tensor(anchors, dtype=torch.float32)
        shape = list(anchors_t.shape)
        if len(shape) != 3 or shape[0] != len(self.strides) or shape[2] != 2:
            raise ValueError(f"anchors must be [{len(self.strides)}, A, 2], got {shape}")
        self.register_buffer("anchors", anchors_t)
        self.num_anchors = anchors_t.shape[1]
        self.backbone, (c16, c32) = build_backbone(model, config)
        neck_width = float(config.get("neck_width", config.get("width", 1.0)))
        self.neck = TinyNeck(c16, c32, neck_width)
        no = self.num_anchors * (5 + num_classes)
        self.heads = nn.ModuleList(nn.Conv2d(c, no, 1) for c in self.neck.channels)
        self._init_head_bias()

    def _init_head_bias(self) -> None:
        """Objectness prior of ~8 objects per 640 px image; class prior 0.6 (as YOLOv5)."""
        for head, s in zip(self.heads, self.strides, strict=True):
            b = head.bias.view(self.num_anchors, -1)
            with torch.no_grad():
                b[:, 4] = math.log(8 / (640 / s) ** 2)
                b[:, 5:] = math.log(0.6 / max(self.num_classes - 0.99, 0.01))

    def forward(self, x: torch.Tensor, decode: bool = False) -> list[torch.Tensor] | torch.Tensor:
        c16, c32 = self.backbone(x)
        feats = self.neck(c16, c32)
        outs = []
        for head, f in zip(self.heads, feats, strict=True):
            p = head(f)
            b, _, h, w = p.shape
            p = p.view(b, self.num_anchors, 5 + self.num_classes, h, w)
            outs.append(p.permute(0, 1, 3, 4, 2))
        return self.decode(outs) if decode else outs

    def decode(self, outs: list[torch.Tensor]) -> torch.Tensor:
        """Raw head outputs to ``[B, N, 5 + C]`` (boxes in input pixels, probabilities)."""
        decoded = []
        for i, p in enumerate(outs):
            b, a, h, w, no = p.shape
            gy, gx = torch.meshgrid(
                torch.arange(h, device=p.device, dtype=p.dtype),
                torch.arange(w, device=p.device, dtype=p.dtype),
                indexing="ij",
            )
            grid = torch.stack((gx, gy), dim=-1).view(1, 1, h, w, 2)
            s = p.sigmoid()
            xy = (s[..., 0:2] * 2.0 - 0.5 + grid) * float(self.strides[i])
            wh = (s[..., 2:4] * 2.0) ** 2 * self.anchors[i].view(1, a, 1, 1, 2)
            box = torch.cat([xy - wh / 2, xy + wh / 2, s[..., 4:]], dim=-1)
            decoded.append(box.reshape(b, a * h * w, no))
        return torch.cat(decoded, dim=1)


def build_detector(meta: dict[str, Any]) -> nn.Module:
    """The (untrained) detector a checkpoint's ``meta`` describes (a Darknet cfg's for
    ``model: darknet``)."""
    if meta["model"] == "darknet":
        return build_from_meta(meta)
    return Detector(
        meta["model"],
        meta.get("config", {}),
        len(meta["class_names"]),
        meta["anchors"],
        int(meta["input_size"]),
        meta.get("strides", STRIDES),
    )


def count_parameters(model: nn.Module) -> int:
    """Number of parameters."""
    return sum(p.numel() for p in model.parameters())


def count_gflops(model: nn.Module, input_size: int) -> float:
    """GFLOPs of one forward pass at batch 1 (FLOPs = 2 x multiply-adds, as Darknet's BFLOPS)."""
    from torch.utils.flop_counter import FlopCounterMode  # lazy: optional extra [train]

    was_training = model.training
    model.eval()
    x = torch.zeros(1, 3, input_size, input_size, device=next(model.parameters()).device)
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        model(x)
    model.train(was_training)
    return counter.get_total_flops() / 1e9
