"""ONNX export: graph check, metadata, dynamic batch, raw/decoded parity, NMS in the graph."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from negobs.cli import main
from negobs.deploy.runtime.detector import OnnxDetector
from negobs.deploy.runtime.postprocess import select_detections
from negobs.pipeline.export.nms_graph import add_nms
from negobs.pipeline.export.parity import parity_report
from test_export_toy import export_toy, random_images, toy_meta


@pytest.mark.parametrize("with_decode", [True, False])
def test_export_is_valid_onnx_with_metadata(tmp_path: Path, with_decode: bool) -> None:
    _, path, raw = export_toy(tmp_path / "m.onnx", with_decode=with_decode)
    model = onnx.load(str(path))
    onnx.checker.check_model(model, full_check=True)
    assert any(o.domain in ("", "ai.onnx") and o.version >= 17 for o in model.opset_import)
    props = {p.key: json.loads(p.value) for p in model.metadata_props}
    meta = toy_meta()
    for key in ("class_names", "input_size", "letterbox", "normalization", "anchors",
                "strides", "family", "params_hash", "dataset_version", "model"):
        assert props[key] == meta[key], key
    assert props["negobs.format"] == 1
    outs = [o.name for o in model.graph.output]
    assert outs[0] == "decoded"
    assert (raw is None) == with_decode  # one-pass raw outputs only when `decode` exists
    assert (outs[1:] == ["raw_0", "raw_1"]) == with_decode


def test_dynamic_batch_matches_torch(tmp_path: Path) -> None:
    det, path, _ = export_toy(tmp_path / "m.onnx")
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    for b in (1, 3, 5):
        x = np.random.default_rng(b).random((b, 3, 64, 64), dtype=np.float32)
        dec = sess.run(["decoded"], {"images": x})[0]
        with torch.no_grad():
            ref = det(torch.from_numpy(x), decode=True).numpy()
        assert dec.shape == ref.shape == (b, 60, 6)
        assert np.abs(dec - ref).max() < 1e-4


@pytest.mark.parametrize("with_decode", [True, False])
def test_parity_report_passes_and_detects_a_broken_export(tmp_path: Path,
                                                          with_decode: bool) -> None:
    det, path, raw = export_toy(tmp_path / "m.onnx", with_decode=with_decode)
    images = random_images(7)
    report = parity_report(det, path, images, raw_proto=raw, batch_size=3)
    assert report["passed"], report
    assert report["images"] == 7 and report["raw_max_abs_diff"] <= 1e-4
    assert report["images_with_identical_detections"] == 7 and report["torch_detections"] > 0
    # a different torch model (other weights) must fail the check
    other = type(det)(num_classes=1, seed=1)
    bad = parity_report(other, path, images, raw_proto=raw)
    assert not bad["passed"] and bad["raw_max_abs_diff"] > 1e-4 and bad["mismatched_images"]


def _decoded_session(num_classes: int, tmp_path: Path) -> ort.InferenceSession:
    """A graph that passes ``decoded`` through, with the NMS tail appended."""
    from onnx import TensorProto, helper

    inp = helper.make_tensor_value_info("x", TensorProto.FLOAT, ["b", "n", 5 + num_classes])
    out = helper.make_tensor_value_info("decoded", TensorProto.FLOAT, ["b", "n", 5 + num_classes])
    graph = helper.make_graph([helper.make_node("Identity", ["x"], ["decoded"])], "g",
                              [inp], [out])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model = add_nms(model, num_classes)
    onnx.checker.check_model(model, full_check=True)
    path = tmp_path / "nms.onnx"
    onnx.save(model, str(path))
    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


@pytest.mark.parametrize("num_classes", [1, 3])
def test_graph_nms_equals_numpy_select_detections(tmp_path: Path, num_classes: int) -> None:
    sess = _decoded_session(num_classes, tmp_path)
    rng = np.random.default_rng(num_classes)
    b, n = 3, 200
    xy = rng.uniform(0, 300, (b, n, 2))
    wh = rng.uniform(5, 80, (b, n, 2))
    probs = rng.uniform(0, 1, (b, n, 1 + num_classes))
    dec = np.concatenate([xy, xy + wh, probs], axis=2).astype(np.float32)
    for conf, iou in ((0.3, 0.45), (0.6, 0.3), (0.05, 0.7)):
        rows = sess.run(["detections"], {"x": dec, "conf_threshold": np.asarray(conf, np.float32),
                                         "iou_threshold": np.asarray(iou, np.float32)})[0]
        for i in range(b):
            ref = select_detections(dec[i], conf, iou)
            got = rows[rows[:, 0] == i, 1:]
            got = got[np.lexsort((got[:, 5], -got[:, 4]))]
            ref = ref[np.lexsort((ref[:, 5], -ref[:, 4]))]
            assert got.shape == ref.shape and len(ref) > 0
            np.testing.assert_allclose(got, ref, atol=1e-5)


def test_nms_in_graph_export_agrees_with_numpy_runtime(tmp_path: Path) -> None:
    det, path, raw = export_toy(tmp_path / "nms.onnx", nms=True, class_names=("a", "b"))
    report = parity_report(det, path, random_images(5), raw_proto=raw)
    assert report["nms_in_graph"] and report["passed"], report
    assert report["images_with_identical_graph_nms"] == 5
    onnx_det = OnnxDetector(path)
    assert onnx_det.meta.nms_in_graph
    img = random_images(1)[0]
    a = onnx_det.detect(img, 0.5, 0.45)
    batch, lbs = onnx_det.preprocess([img])
    ref = select_detections(onnx_det.run_decoded(batch)[0], 0.5, 0.45)
    ref[:, :4] = lbs[0].to_original(ref[:, :4])
    assert len(a) > 0 and a.shape == ref.shape
    np.testing.assert_allclose(a, ref, atol=1e-3)


def _tiny_checkpoint(tmp_path: Path) -> Path:
    """A real (untrained) negobs Detector checkpoint, saved the way training saves it."""
    from negobs.pipeline.training.checkpoint import save_checkpoint
    from negobs.pipeline.training.detector import Detector

    meta = toy_meta(64)
    meta.update(model="tinyyolo", config={"width": 0.125}, strides=[16, 32],
                anchors=[[[10, 12], [18, 16], [28, 24]], [[40, 36], [56, 48], [64, 64]]],
                epoch=0, metrics={})
    torch.manual_seed(0)
    det = Detector("tinyyolo", meta["config"], 1, meta["anchors"], 64)
    with torch.no_grad():  # distinct, confident scores: no near-ties in the NMS
        for m in det.modules():  # random-init features are nearly constant: spread them
            if isinstance(m, torch.nn.BatchNorm2d):
                m.weight.uniform_(1.5, 2.5)
                m.bias.uniform_(-0.2, 0.2)
        for head in det.heads:
            head.bias.view(3, -1)[:, 4:] += 6.0
    return save_checkpoint(tmp_path / "training" / "tinyyolo" / "best.pt",
                           {"model": det.state_dict(), "meta": meta})


def test_export_cli_writes_model_and_parity_report(tmp_path: Path, monkeypatch) -> None:
    import cv2

    _tiny_checkpoint(tmp_path)
    images = tmp_path / "data" / "images"
    images.mkdir(parents=True)
    lines = []
    for i, img in enumerate(random_images(5)):
        cv2.imwrite(str(images / f"im{i}.png"), img)
        lines.append(f"data/images/im{i}.png")
    (tmp_path / "val.txt").write_text("\n".join(lines) + "\n")
    (tmp_path / "params.yaml").write_text("seed: 0\n")  # a project (defaults for `export`)
    monkeypatch.chdir(tmp_path)
    rc = main(["export", "training/tinyyolo/best.pt", "--out", "export/tinyyolo.onnx",
               "--val", "val.txt"])
    assert rc == 0
    report = json.loads(Path("export/tinyyolo.parity.json").read_text())
    assert report["passed"] and report["images"] == 5 and report["raw_max_abs_diff"] <= 1e-4
    assert report["images_with_identical_detections"] == 5 and report["torch_detections"] > 0
    det = OnnxDetector("export/tinyyolo.onnx")
    assert det.meta.model == "tinyyolo" and det.meta.outputs["raw"] == ["raw_0", "raw_1"]
    assert len(det.meta.extra["checkpoint_sha256"]) == 64


def test_export_cli_refuses_a_corrupt_checkpoint(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "best.pt"
    bad.write_bytes(b"\x00not a checkpoint" * 10)
    rc = main(["export", str(bad), "--out", str(tmp_path / "x.onnx"), "--no-parity"])
    assert rc == 4
    err = capsys.readouterr().err
    assert str(bad) in err and "checkpoint" in err
    assert not (tmp_path / "x.onnx").exists()


def test_export_at_a_test_time_input_size(tmp_path: Path, monkeypatch) -> None:
    import cv2

    _tiny_checkpoint(tmp_path)  # trained at 64 px
    (tmp_path / "data" / "images").mkdir(parents=True)
    for i, img in enumerate(random_images(3)):
        cv2.imwrite(str(tmp_path / "data" / "images" / f"im{i}.png"), img)
    (tmp_path / "val.txt").write_text("".join(f"data/images/im{i}.png\n" for i in range(3)))
    (tmp_path / "params.yaml").write_text("seed: 0\n")
    monkeypatch.chdir(tmp_path)
    assert main(["export", "training/tinyyolo/best.pt", "--out", "export/t96.onnx",
                 "--val", "val.txt", "--input-size", "96"]) == 0
    det = OnnxDetector("export/t96.onnx")
    assert det.meta.input_size == 96 and det.meta.extra["trained_input_size"] == 64
    assert json.loads(Path("export/t96.parity.json").read_text())["passed"]
    assert main(["export", "training/tinyyolo/best.pt", "--out", "export/bad.onnx",
                 "--no-parity", "--input-size", "100"]) == 2
    assert not Path("export/bad.onnx").exists()
