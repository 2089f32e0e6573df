"""The Darknet reader: cfg layers, .weights files (full, partial, wrong), real COCO models.

Small cfg and weights files are generated here; the Yolo-Fastest 1.1 / 1.1-xl COCO files
(``../shared/weights``, see its SOURCE.md) are used when present, else those tests skip.
"""

from __future__ import annotations

import struct
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import SHARED
from negobs.core.errors import EXIT_MODEL, InputError, ModelError
from negobs.core.params import build
from negobs.pipeline.training import darknet
from negobs.pipeline.training.darknet import DarknetDetector, parse_cfg, read_weights, write_weights

WEIGHTS = SHARED / "weights"
FASTEST = WEIGHTS / "yolo-fastest-1.1"

# every layer kind: grouped route, maxpool size 2 stride 1, depthwise conv, shortcut,
# dropout, upsample, two [yolo] heads (stride 32 first, as Darknet cfgs list them)
SMALL_CFG = """[net]
width=64
height=64
channels=3

[convolutional]
batch_normalize=1
filters=8
size=3
stride=2
pad=1
activation=leaky

[route]
layers=-1
groups=2
group_id=1

[maxpool]
size=2
stride=1

[convolutional]
batch_normalize=1
filters=4
size=3
stride=1
groups=4
pad=1
activation=relu

[shortcut]
from=-2
activation=linear

[dropout]
probability=.2

[maxpool]
size=2
stride=2

[maxpool]
size=2
stride=2

[convolutional]
batch_normalize=1
filters=16
size=3
stride=2
pad=1
activation=mish

[convolutional]
batch_normalize=1
filters=16
size=3
stride=2
pad=1
activation=leaky

[convolutional]
size=1
stride=1
pad=1
filters=24
activation=linear

[yolo]
mask=3,4,5
anchors=4,5, 8,9, 12,14, 20,22, 30,33, 50,55
classes=3
num=6
scale_x_y=1.05

[route]
layers=-3

[upsample]
stride=2

[route]
layers=-1,-6

[convolutional]
size=1
stride=1
pad=1
filters=24
activation=linear

[yolo]
mask=0,1,2
anchors=4,5, 8,9, 12,14, 20,22, 30,33, 50,55
classes=3
num=6
"""


def _model(num_classes: int | None = None, seed: int = 0) -> DarknetDetector:
    torch.manual_seed(seed)
    model = DarknetDetector(SMALL_CFG, num_classes, 64, cfg_name="small.cfg")
    with torch.no_grad():  # batch norm statistics that are not the defaults
        for layer in model.layers:
            if getattr(layer, "bn", None) is not None:
                layer.bn.running_mean.uniform_(-0.5, 0.5)
                layer.bn.running_var.uniform_(0.5, 2.0)
                layer.bn.weight.uniform_(0.5, 1.5)
                layer.bn.bias.uniform_(-0.2, 0.2)
    return model.eval()


def test_small_cfg_builds_the_detector_contract() -> None:
    model = _model()
    assert model.strides == (16, 32) and list(model.anchors.shape) == [2, 3, 2]
    assert model.anchors[0].tolist() == [[4, 5], [8, 9], [12, 14]]  # stride 16: mask 0,1,2
    assert model.box_param == ("darknet", (1.0, 1.05))
    x = torch.rand(2, 3, 64, 64)
    raw = model(x)
    assert [tuple(r.shape) for r in raw] == [(2, 3, 4, 4, 8), (2, 3, 2, 2, 8)]
    dec = model(x, decode=True)
    assert dec.shape == (2, 3 * 16 + 3 * 4, 8)
    # Darknet's decode: x = (sigmoid(tx) * s - (s - 1) / 2 + gx) * stride, w = exp(tw) * anchor
    p = raw[1][0, 2, 1, 0]
    s = 1.05
    cx = (torch.sigmoid(p[0]) * s - (s - 1) / 2 + 0) * 32
    w = torch.exp(p[2]) * 50
    row = dec[0, 3 * 16 + 2 * 4 + 1 * 2 + 0]
    assert torch.allclose((row[0] + row[2]) / 2, cx, atol=1e-4)
    assert torch.allclose(row[2] - row[0], w, atol=1e-4)
    assert torch.allclose(row[4:], torch.sigmoid(p[4:]), atol=1e-6)


def test_grouped_route_and_stride_one_maxpool_follow_darknet() -> None:
    model = _model()
    x = torch.rand(1, 3, 64, 64)
    first = model.layers[0](x)
    route = model.layers[1]([first])
    assert torch.equal(route, first[:, 4:])  # groups=2 group_id=1: the second half
    pooled = model.layers[2](route)
    assert pooled.shape == route.shape  # size 2 stride 1 keeps the size
    r = route[0].detach().numpy()
    h, w = r.shape[1:]
    ref = np.empty_like(r)
    for y in range(h):  # Darknet: window from the pixel right/down, outside skipped
        for xx in range(w):
            ref[:, y, xx] = r[:, y:min(y + 2, h), xx:min(xx + 2, w)].max(axis=(1, 2))
    assert np.allclose(pooled[0].detach().numpy(), ref)


def test_weights_round_trip(tmp_path: Path) -> None:
    src = _model(seed=1)
    path = write_weights(tmp_path / "small.weights", src)
    n_floats = sum(s.floats for s in src.specs)
    assert path.stat().st_size == 20 + 4 * n_floats
    dst = _model(seed=2)
    report = dst.load_darknet(path)
    assert report["conv_layers_loaded"] == 6 and report["header"]["minor"] == 2
    x = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        assert torch.allclose(src(x, decode=True), dst.eval()(x, decode=True), atol=1e-6)
    old = write_weights(tmp_path / "old.weights", src, major=0, minor=1)  # int32 seen
    assert old.stat().st_size == 16 + 4 * n_floats
    assert _model(seed=3).load_darknet(old)["conv_layers_loaded"] == 6


def test_float_count_mismatch_is_refused_naming_both_counts(tmp_path: Path) -> None:
    src = _model()
    path = write_weights(tmp_path / "small.weights", src)
    total = sum(s.floats for s in src.specs)
    path.write_bytes(path.read_bytes()[:-8])  # two floats short: not at a layer boundary
    with pytest.raises(ModelError) as err:
        _model().load_darknet(path)
    assert err.value.exit_code == EXIT_MODEL == 4
    assert f"{total - 2:,}" in str(err.value) and f"{total:,}" in str(err.value)
    path.write_bytes(path.read_bytes() + b"\0" * 40)  # too long
    with pytest.raises(ModelError, match=f"{total + 8:,}"):
        _model().load_darknet(path)


def test_partial_file_loads_exactly_its_layers(tmp_path: Path) -> None:
    src = _model(seed=1)
    path = write_weights(tmp_path / "small.conv.3", src, conv_layers=3)  # darknet partial
    dst = _model(seed=2)
    before = {k: v.clone() for k, v in dst.state_dict().items()}
    report = dst.load_darknet(path)
    loaded = [s.layer for s in src.specs[:3]]
    assert report["conv_layers_in_file"] == 3 and report["loaded_layers"] == loaded
    assert report["layers"] == 9  # layers 0-8: up to the 4th convolution (layer 9)
    assert darknet.init_label({**report, "file": "small.conv.9"}) == "small.conv.9 (9 layers)"
    state = dst.state_dict()
    for key, value in state.items():
        if not key.startswith("layers."):
            continue
        layer = int(key.split(".")[1])
        expect = src.state_dict()[key] if layer in loaded else before[key]
        assert torch.equal(value, expect), key


def test_heads_remade_for_one_class_keep_the_rest(tmp_path: Path) -> None:
    src = _model(seed=1)  # 3 classes, as the file is
    path = write_weights(tmp_path / "small.weights", src)
    one = DarknetDetector(SMALL_CFG, 1, 64, cfg_name="small.cfg")
    report = one.load_darknet(path)
    assert one.remade == [10, 15] and report["remade_skipped"] == [10, 15]
    assert one.layers[10].conv.out_channels == 3 * 6
    assert torch.equal(one.layers[8].conv.weight, src.layers[8].conv.weight)
    assert [tuple(r.shape) for r in one.eval()(torch.rand(1, 3, 64, 64))] == [
        (1, 3, 4, 4, 6), (1, 3, 2, 2, 6)]
    one.freeze(True)
    assert not one.layers[0].conv.weight.requires_grad and one.layers[10].conv.weight.requires_grad
    one.train()
    assert not one.layers[0].training and one.layers[10].training  # frozen BN in eval
    one.freeze(False)
    assert one.layers[0].conv.weight.requires_grad


def test_known_size_with_another_sha256_is_refused(tmp_path: Path, monkeypatch) -> None:
    path = write_weights(tmp_path / "small.weights", _model())
    size = path.stat().st_size
    monkeypatch.setitem(darknet.KNOWN_WEIGHTS, size, ("x.weights", "0" * 64, "test"))
    with pytest.raises(ModelError, match="sha256"):
        _model().load_darknet(path)
    monkeypatch.setitem(darknet.KNOWN_WEIGHTS, size, ("x.conv.6", None, "test"))
    assert _model().load_darknet(path)["sha256"] == "size of x.conv.6 (test)"


def test_bad_cfg_names_file_and_line() -> None:
    with pytest.raises(InputError, match="line 2"):
        parse_cfg("[net]\n[region]\n", "bad.cfg")
    bad = SMALL_CFG.replace("groups=2\ngroup_id=1", "groups=3\ngroup_id=1")
    with pytest.raises(InputError, match="groups=3"):
        DarknetDetector(bad, cfg_name="bad.cfg")
    with pytest.raises(InputError, match="filters='abc' is not a number") as err:
        DarknetDetector(SMALL_CFG.replace("filters=16", "filters=abc", 1), cfg_name="bad.cfg")
    lines = SMALL_CFG.splitlines()
    header = max(i for i in range(lines.index("filters=16")) if lines[i].startswith("["))
    assert err.value.path == "bad.cfg" and err.value.line == header + 1  # its section's line


def _cli_params(tmp_path: Path) -> Path:
    (tmp_path / "small.cfg").write_text(SMALL_CFG)
    params = tmp_path / "params.yaml"
    params.write_text("train:\n  families:\n    t:\n      input_size: 64\n      models:\n"
                      "        darknet:\n          arch: {cfg: small.cfg}\n")
    return params


def test_train_cli_refuses_a_wrong_weights_file_with_exit_4(tmp_path: Path, capsys) -> None:
    from negobs.cli import main

    params = _cli_params(tmp_path)
    path = write_weights(tmp_path / "w.weights", _model())
    path.write_bytes(path.read_bytes()[:-4])
    total = sum(s.floats for s in _model().specs)
    code = main(["train", "--family", "t", "--params", str(params), "--data-root",
                 str(tmp_path), "--weights", str(path)])
    err = capsys.readouterr().err
    assert code == 4, err
    assert f"{total - 1:,}" in err and f"{total:,}" in err and "w.weights" in err
    assert "Traceback" not in err


def test_train_export_parity_on_a_small_darknet(tmp_path: Path) -> None:
    """The loss, training loop, checkpoint, ONNX export and parity on a Darknet model."""
    from negobs.pipeline.export.parity import parity_report
    from negobs.pipeline.export.to_onnx import export_onnx
    from negobs.pipeline.training.checkpoint import load_checkpoint
    from negobs.pipeline.training.config import TrainParams, model_config
    from negobs.pipeline.training.toydata import make_toy_dataset
    from negobs.pipeline.training.train import train

    root = make_toy_dataset(tmp_path / "toy", 8, 4, width=96, height=64)
    (tmp_path / "small.cfg").write_text(SMALL_CFG)
    weights = write_weights(tmp_path / "coco.weights", _model(seed=1))
    fam = {"input_size": 64, "batch_size": 4, "epochs": 2, "val_interval": 1, "lr": 0.005,
           "freeze_epochs": 1, "ema_tau": 5, "models": {"darknet": {"arch": {
               "cfg": str(tmp_path / "small.cfg")}}}}
    cfg = model_config(build(TrainParams, {"families": {"t": fam}}, "train"), "darknet", "t")
    summary = train("darknet", replace(cfg, weights=str(weights)), family="t", data_root=root,
                    out_dir=tmp_path / "run", log=lambda _m: None, progress_bar=False)
    assert summary["init"] == "coco.weights (all 17 layers, 2 heads re-made)"
    model, ckpt = load_checkpoint(tmp_path / "run" / "best.pt")
    assert ckpt["meta"]["model"] == "darknet" and ckpt["meta"]["strides"] == [16, 32]
    assert ckpt["meta"]["init_detail"]["conv_layers_loaded"] == 4
    onnx_path, raw = export_onnx(model, ckpt["meta"], tmp_path / "m.onnx")
    images = [np.random.default_rng(i).integers(0, 255, (64, 96, 3), dtype=np.uint8)
              for i in range(3)]
    report = parity_report(model, onnx_path, images, raw_proto=raw, conf_threshold=0.01)
    assert report["raw_max_abs_diff"] <= 1e-4 and report["passed"], report


def test_darknet_loss_uses_the_darknet_decoding() -> None:
    from negobs.pipeline.training.loss import YoloLoss

    model = _model(1).train()
    loss = YoloLoss(model.anchors, model.strides, 1, box_param=model.box_param)
    targets = torch.tensor([[0, 0, 10.3, 12.2, 30.0, 33.0]])  # centre (20.15, 22.6)
    b, a, gj, gi, tbox, _ = loss._assign(0, (1, 3, 4, 4, 6), targets)
    assert set(zip(gj.tolist(), gi.tolist(), strict=True)) == {(1, 1)}  # s = 1: its cell only
    total, parts = loss(model(torch.rand(1, 3, 64, 64)), targets)
    total.backward()
    assert torch.isfinite(total) and parts["box"] > 0
    assert model.layers[0].conv.weight.grad is not None


def test_yolov4_tiny_layout_full_and_conv29(tmp_path: Path, monkeypatch) -> None:
    """The thesis's cfg: the published float counts, a conv.29-sized file loads 29 layers."""
    cfg = WEIGHTS / "yolov4-tiny.cfg"
    if not cfg.is_file():
        pytest.skip(f"{cfg} not found")
    model = DarknetDetector(cfg.read_text(), 1, 416, cfg_name=cfg.name)
    specs = model.source_specs
    cumulative = np.cumsum([s.floats for s in specs])
    assert cumulative[-1] == 6_062_814
    n29 = int(np.searchsorted(cumulative, 4_947_424)) + 1
    assert cumulative[n29 - 1] == 4_947_424 and specs[n29 - 1].layer == 28
    assert model.strides == (16, 32) and model.box_param == ("darknet", (1.05, 1.05))
    rng = np.random.default_rng(0)
    body = (rng.standard_normal(4_947_424).astype("<f4") * 0.01).tobytes()
    conv29 = tmp_path / "yolov4-tiny.conv.29"
    conv29.write_bytes(struct.pack("<3iQ", 0, 2, 5, 32032000) + body)
    assert conv29.stat().st_size == 19_789_716
    report = model.load_darknet(conv29)
    assert report["layers"] == 29 and report["conv_layers_loaded"] == n29
    assert "no sha256 published" in report["sha256"]
    assert darknet.init_label(report) == "yolov4-tiny.conv.29 (29 layers)"
    full = tmp_path / "yolov4-tiny.weights"
    full.write_bytes(conv29.read_bytes() + b"\0" * (4 * (6_062_814 - 4_947_424)))
    assert full.stat().st_size == 24_251_276
    with pytest.raises(ModelError, match="cf9fbfd0f6d4"):  # not the published file
        read_weights(full, specs)
    monkeypatch.delitem(darknet.KNOWN_WEIGHTS, 24_251_276)
    assert model.load_darknet(full)["conv_layers_loaded"] == len(specs) - 2


@pytest.mark.parametrize(("name", "expect"), [("yolo-fastest-1.1", 0.25),
                                              ("yolo-fastest-1.1-xl", 0.5)])
def test_yolo_fastest_finds_dog_bicycle_and_car_on_dog_jpg(name: str, expect: float) -> None:
    if not (FASTEST / f"{name}.weights").is_file():
        pytest.skip(f"{FASTEST} not found")
    from PIL import Image

    from negobs.deploy.runtime.letterbox import letterbox
    from negobs.deploy.runtime.postprocess import select_detections

    names = (FASTEST / "coco.names").read_text().split("\n")
    model = DarknetDetector((FASTEST / f"{name}.cfg").read_text(), None, 320, cfg_name=name)
    report = model.load_darknet(FASTEST / f"{name}.weights")
    assert report["sha256"].startswith("sha256 of") and report["conv_layers_loaded"] == 84
    image = np.asarray(Image.open(FASTEST / "images" / "dog.jpg").convert("RGB"))
    canvas, _ = letterbox(image, 320)
    x = torch.from_numpy(canvas.transpose(2, 0, 1)[None].copy()).float() / 255
    with torch.no_grad():
        dets = select_detections(model.eval()(x, decode=True)[0].numpy(), 0.3, 0.45)
    best: dict[str, float] = {}
    for row in dets:
        best.setdefault(names[int(row[5])], float(row[4]))
    assert best["dog"] > expect and best["bicycle"] > expect
    assert max(best.get("car", 0.0), best.get("truck", 0.0)) > expect, best


def test_fastest_needs_weights_and_weights_need_darknet(tmp_path: Path, capsys) -> None:
    from conftest import REPO
    from negobs.cli import main

    if not (FASTEST / "yolo-fastest-1.1.cfg").is_file():
        pytest.skip(f"{FASTEST} not found")
    params = str(REPO / "params.yaml")
    assert main(["train", "--family", "fastest", "--params", params, "--data-root",
                 str(tmp_path)]) == 2
    assert "--weights PATH" in capsys.readouterr().err
    weights = write_weights(tmp_path / "w.weights", _model())
    assert main(["train", "--model", "tinyyolo", "--family", "cpu", "--params", params,
                 "--data-root", str(tmp_path), "--weights", str(weights)]) == 2
    assert "--model darknet" in capsys.readouterr().err
    assert main(["train", "--family", "fastest_xl", "--params", params, "--data-root",
                 str(tmp_path), "--weights", str(FASTEST / "yolo-fastest-1.1.weights")]) == 4
    assert "923,486" in capsys.readouterr().err  # 1.1's file for the xl cfg: both counts
