"""A toy detector that follows the training engineer's contract, for the export/runtime tests.

``forward(x, decode=False)`` returns 2 raw head tensors (strides 32 and 16); ``decode=True``
returns ``[B, N, 5 + C]`` (x0 y0 x1 y1 in input pixels, objectness, class probabilities).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

STRIDES = [32, 16]
ANCHORS = [[[40.0, 36.0], [56.0, 48.0], [64.0, 64.0]], [[10.0, 12.0], [18.0, 16.0], [28.0, 24.0]]]


def toy_meta(size: int = 64, class_names: tuple[str, ...] = ("pothole",)) -> dict:
    return {
        "model": "toy",
        "family": "cpu",
        "config": {"width": 8},
        "input_size": size,
        "class_names": list(class_names),
        "anchors": ANCHORS,
        "strides": STRIDES,
        "normalization": {"scale": 1 / 255, "mean": [0.0, 0.0, 0.0], "std": [1.0, 1.0, 1.0]},
        "letterbox": {"pad_value": 114, "centred": True},
        "params_hash": "abc123",
        "dataset_version": "test-1",
    }


class ToyDetector(nn.Module):
    """Two-head YOLO-style detector (random weights, objectness biased up)."""

    def __init__(self, num_classes: int = 1, seed: int = 0) -> None:
        super().__init__()
        torch.manual_seed(seed)
        self.num_classes = num_classes
        self.num_anchors = 3
        out = self.num_anchors * (5 + num_classes)
        self.stem = nn.Sequential(
            nn.Conv2d(3, 8, 3, 2, 1), nn.BatchNorm2d(8), nn.LeakyReLU(0.1),
            nn.Conv2d(8, 16, 3, 2, 1), nn.BatchNorm2d(16), nn.LeakyReLU(0.1),
            nn.Conv2d(16, 16, 3, 2, 1), nn.LeakyReLU(0.1),
            nn.Conv2d(16, 16, 3, 2, 1), nn.LeakyReLU(0.1),
        )
        self.down = nn.Sequential(nn.Conv2d(16, 32, 3, 2, 1), nn.LeakyReLU(0.1))
        self.head32 = nn.Conv2d(32, out, 1)
        self.head16 = nn.Conv2d(16, out, 1)
        for head in (self.head32, self.head16):
            bias = head.bias.data.view(self.num_anchors, 5 + num_classes)
            bias[:, 4:] += 2.5
        for m in self.modules():  # non-trivial BN statistics
            if isinstance(m, nn.BatchNorm2d):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 1.5)
        self.register_buffer("anchors", torch.tensor(ANCHORS))
        self.eval()

    def forward(self, x: torch.Tensor, decode: bool = False):
        f16 = self.stem(x)
        raw = [self.head32(self.down(f16)), self.head16(f16)]
        return self._decode(raw) if decode else raw

    def _decode(self, raw: list[torch.Tensor]) -> torch.Tensor:
        outs = []
        c = 5 + self.num_classes
        for r, stride, anchors in zip(raw, STRIDES, self.anchors, strict=True):
            h, w = r.shape[2], r.shape[3]
            p = r.view(-1, self.num_anchors, c, h, w).permute(0, 1, 3, 4, 2)
            gy, gx = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
            grid = torch.stack([gx, gy], dim=-1).to(r.dtype)
            xy = (torch.sigmoid(p[..., :2]) + grid) * stride
            wh = torch.exp(p[..., 2:4].clamp(max=4.0)) * anchors.view(1, -1, 1, 1, 2)
            rest = torch.sigmoid(p[..., 4:])
            boxes = torch.cat([xy - wh / 2, xy + wh / 2], dim=-1)
            outs.append(torch.cat([boxes, rest], dim=-1).reshape(p.shape[0], -1, c))
        return torch.cat(outs, dim=1)


class ToyDetectorWithDecode(ToyDetector):
    """The same, exposing ``decode(raw)`` (one-pass export with raw outputs)."""

    def decode(self, raw: list[torch.Tensor]) -> torch.Tensor:
        return self._decode(raw)


def random_images(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    shapes = [(48, 80), (90, 60), (64, 64), (41, 77), (100, 130)]
    return [rng.integers(0, 256, (*shapes[i % len(shapes)], 3), dtype=np.uint8) for i in range(n)]


def test_toy_follows_contract() -> None:
    det = ToyDetector(num_classes=2)
    raw = det(torch.zeros(2, 3, 64, 64))
    assert len(raw) == 2 and raw[0].shape == (2, 21, 2, 2) and raw[1].shape == (2, 21, 4, 4)
    with torch.no_grad():
        dec = det(torch.zeros(2, 3, 64, 64), decode=True)
    assert dec.shape == (2, 3 * (4 + 16), 7)
    assert float(dec[..., 4:].min()) >= 0 and float(dec[..., 4:].max()) <= 1


def export_toy(path, *, size: int = 64, class_names=("pothole",), nms: bool = False,
               with_decode: bool = True, seed: int = 0):
    """Export a toy detector to ``path``; return (detector, path, raw_proto)."""
    from negobs.pipeline.export.to_onnx import export_onnx

    cls = ToyDetectorWithDecode if with_decode else ToyDetector
    det = cls(num_classes=len(class_names), seed=seed)
    out, raw = export_onnx(det, toy_meta(size, tuple(class_names)), path, nms=nms)
    return det, out, raw
