"""Backbones, detector outputs, decode, anchors and ONNX traceability."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from negobs.labels.types import Annotation, Box
from negobs.pipeline.training.anchors import compute_anchors, kmeans_iou, wh_iou
from negobs.pipeline.training.backbones import build_backbone
from negobs.pipeline.training.detector import Detector, count_gflops, count_parameters

ANCHORS = [[[10, 14], [23, 27], [37, 58]], [[81, 82], [135, 169], [344, 319]]]
SMALL = {
    "tinyyolo": {"width": 0.25},
    "resnet": {"block": "basic", "layers": [1, 1, 1, 1], "width": 0.25},
    "densenet": {"growth_rate": 8, "block_config": [1, 2, 2, 2], "num_init_features": 16},
}


@pytest.mark.parametrize("name", ["tinyyolo", "resnet", "densenet"])
def test_output_shapes_and_decode(name: str) -> None:
    torch.manual_seed(0)
    model = Detector(name, SMALL[name], 2, ANCHORS, 96).eval()
    x = torch.rand(2, 3, 96, 96)
    raw = model(x)
    assert [tuple(o.shape) for o in raw] == [(2, 3, 6, 6, 7), (2, 3, 3, 3, 7)]
    dec = model(x, decode=True)
    assert dec.shape == (2, 3 * (36 + 9), 7)
    assert torch.all(dec[..., 4:] >= 0) and torch.all(dec[..., 4:] <= 1)
    assert torch.all(dec[..., 2] > dec[..., 0]) and torch.all(dec[..., 3] > dec[..., 1])
    # one cell by hand: stride 16, anchor 1, cell (row 2, col 4)
    p = raw[0][1, 1, 2, 4]
    s = p.sigmoid()
    cx = (s[0] * 2 - 0.5 + 4) * 16
    cy = (s[1] * 2 - 0.5 + 2) * 16
    w = (s[2] * 2) ** 2 * 23
    h = (s[3] * 2) ** 2 * 27
    row = dec[1, 1 * 36 + 2 * 6 + 4]
    expected = torch.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2])
    torch.testing.assert_close(row[:4], expected)
    torch.testing.assert_close(row[4:], s[4:])


def test_tinyyolo_matches_yolov4_tiny_cfg_parameter_count() -> None:
    # yolov4-tiny.cfg's convolutional layers (c_in, c_out, size), in cfg order; each has
    # batch_normalize=1 (scale + shift, no bias) except the two 255-filter heads (bias).
    cfg = [(3, 32, 3), (32, 64, 3), (64, 64, 3), (32, 32, 3), (32, 32, 3), (64, 64, 1),
           (128, 128, 3), (64, 64, 3), (64, 64, 3), (128, 128, 1), (256, 256, 3),
           (128, 128, 3), (128, 128, 3), (256, 256, 1), (512, 512, 3), (512, 256, 1),
           (256, 512, 3), (256, 128, 1), (384, 256, 3)]
    expected = sum(k * k * a * b + 2 * b for a, b, k in cfg) + (512 + 1) * 255 + (256 + 1) * 255
    model = Detector("tinyyolo", {"width": 1.0}, 80, ANCHORS, 416)
    assert count_parameters(model) == expected == 6_056_606
    # Darknet prints 6.9 BFLOPs for yolov4-tiny at 416 (2 x multiply-adds)
    assert 6.7 < count_gflops(model, 416) < 7.1


def test_torchvision_backbones_are_the_thesis_networks() -> None:
    from torchvision.models import densenet201, resnet50

    r50, _ = build_backbone("resnet", {})
    ref = resnet50(weights=None)
    assert count_parameters(r50) == count_parameters(ref) - count_parameters(ref.fc)
    d201, (c16, c32) = build_backbone("densenet", {})
    ref = densenet201(weights=None)
    assert count_parameters(d201) == count_parameters(ref) - count_parameters(ref.classifier)
    assert c32 == 1920


def test_backbone_strides_and_configurable_widths() -> None:
    for name, cfg in SMALL.items():
        net, (c16, c32) = build_backbone(name, cfg)
        f16, f32 = net(torch.rand(1, 3, 128, 128))
        assert f16.shape[1:] == (c16, 8, 8) and f32.shape[1:] == (c32, 4, 4)
    small, _ = build_backbone("densenet", {"growth_rate": 8, "block_config": [1, 1, 1, 1]})
    big, _ = build_backbone("densenet", {"growth_rate": 16, "block_config": [1, 1, 1, 1]})
    assert count_parameters(big) > count_parameters(small)
    half, _ = build_backbone("resnet", {"block": "basic", "layers": [1, 1, 1, 1], "width": 0.5})
    full, _ = build_backbone("resnet", {"block": "basic", "layers": [1, 1, 1, 1], "width": 1.0})
    assert count_parameters(full) > 3 * count_parameters(half)


def test_input_size_must_be_multiple_of_32() -> None:
    with pytest.raises(ValueError, match="multiple of 32"):
        Detector("tinyyolo", SMALL["tinyyolo"], 1, ANCHORS, 412)


def test_kmeans_iou_recovers_clusters() -> None:
    rng = np.random.default_rng(0)
    centres = np.array([[10, 10], [30, 60], [80, 40], [120, 120], [200, 90], [300, 280]], float)
    wh = np.concatenate([c * rng.uniform(0.95, 1.05, (40, 2)) for c in centres])
    found = kmeans_iou(wh, 6, seed=1)
    assert wh_iou(centres, found).max(axis=1).min() > 0.9


def test_compute_anchors_in_letterboxed_pixels() -> None:
    anns = [Annotation(f"{i}.jpg", 640, 480, [Box(0, 0, 64 * (1 + i % 3), 32 * (1 + i % 2))])
            for i in range(12)]
    anchors, iou = compute_anchors(anns, 320)
    assert len(anchors) == 2 and all(len(a) == 3 for a in anchors)
    flat = np.array(anchors).reshape(-1, 2)
    assert flat[:, 0].max() <= 96.5  # 192 px box scaled by 320 / 640
    assert iou > 0.95
    few, _ = compute_anchors(anns[:2], 416)  # too few boxes: yolov4-tiny's anchors
    assert few[0][0] == [10.0, 14.0]


def test_decode_exports_to_onnx(tmp_path) -> None:
    ort = pytest.importorskip("onnxruntime")
    model = Detector("tinyyolo", SMALL["tinyyolo"], 1, ANCHORS, 64).eval()

    class Decoded(torch.nn.Module):
        def __init__(self, m):
            super().__init__()
            self.m = m

        def forward(self, x):
            return self.m(x, decode=True)

    x = torch.rand(1, 3, 64, 64)
    path = tmp_path / "m.onnx"
    torch.onnx.export(Decoded(model).eval(), (x,), str(path), dynamo=False, opset_version=17,
                      input_names=["images"], output_names=["decoded"])
    out = ort.InferenceSession(str(path)).run(None, {"images": x.numpy()})[0]
    np.testing.assert_allclose(out, model(x, decode=True).detach().numpy(), rtol=1e-4, atol=1e-4)
