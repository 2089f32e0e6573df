"""The deployed detector: results, bad model files, and no torch in a fresh interpreter."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch

from negobs.core.errors import InputError, ModelError
from negobs.deploy.runtime.detector import OnnxDetector
from negobs.deploy.runtime.letterbox import letterbox
from negobs.deploy.runtime.postprocess import select_detections
from test_export_toy import export_toy, random_images

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("toy")
    det, path, _ = export_toy(tmp / "toy.onnx", class_names=("pothole", "curb"))
    return det, path


def test_api_and_detections_in_original_pixels(toy) -> None:
    det, path = toy
    onnx_det = OnnxDetector(path, threads=1)
    assert onnx_det.input_size == 64 and onnx_det.class_names == ("pothole", "curb")
    assert onnx_det.meta.family == "cpu" and onnx_det.meta.strides == [32, 16]
    img = random_images(5)[4]  # 100 x 130
    found = onnx_det.detect(img, conf_threshold=0.5)
    # reference: torch on the same letterboxed input, the shared selection, mapped back
    canvas, lb = letterbox(img, 64)
    x = torch.from_numpy(canvas.transpose(2, 0, 1)[None].astype(np.float32) / 255.0)
    with torch.no_grad():
        ref = select_detections(det(x, decode=True)[0].numpy(), 0.5, 0.45)
    ref[:, :4] = lb.to_original(ref[:, :4])
    assert len(found) > 0 and found.shape == ref.shape and found.dtype == np.float32
    np.testing.assert_allclose(found, ref, atol=1e-3)
    assert found[:, [0, 2]].max() <= 130 and found[:, [1, 3]].max() <= 100
    assert np.all(np.diff(found[:, 4]) <= 0)  # best first
    assert set(np.unique(found[:, 5])) <= {0.0, 1.0}
    # the 0.60 default, and a batch of mixed sizes equals one image at a time
    assert np.all(onnx_det.detect(img)[:, 4] >= 0.60)
    imgs = random_images(4)
    batch = onnx_det.detect_batch(imgs, 0.5)
    for im, b in zip(imgs, batch, strict=True):
        np.testing.assert_allclose(b, onnx_det.detect(im, 0.5), atol=1e-4)
    assert onnx_det.detect_batch([]) == []


def test_bad_image_is_an_input_error(toy) -> None:
    onnx_det = OnnxDetector(toy[1])
    with pytest.raises(InputError, match="H x W x 3 uint8"):
        onnx_det.detect(np.zeros((10, 10), np.uint8))
    with pytest.raises(InputError):
        onnx_det.detect(np.zeros((10, 10, 3), np.float32))


def _with_props(path: Path, out: Path, change) -> Path:
    model = onnx.load(str(path))
    props = {p.key: p.value for p in model.metadata_props}
    change(props)
    del model.metadata_props[:]
    for k, v in props.items():
        model.metadata_props.add(key=k, value=v)
    onnx.save(model, str(out))
    return out


def test_bad_model_files_are_model_errors_naming_the_file(toy, tmp_path: Path) -> None:
    path = toy[1]
    rng = np.random.default_rng(0)
    cases = {}
    cases["random"] = tmp_path / "random.onnx"
    cases["random"].write_bytes(rng.integers(0, 256, 5000, dtype=np.uint8).tobytes())
    cases["truncated"] = tmp_path / "truncated.onnx"
    cases["truncated"].write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    cases["empty"] = tmp_path / "empty.onnx"
    cases["empty"].write_bytes(b"")
    cases["missing"] = tmp_path / "missing.onnx"
    cases["no metadata"] = _with_props(path, tmp_path / "nometa.onnx", lambda p: p.clear())
    cases["lacks key"] = _with_props(path, tmp_path / "lacks.onnx",
                                     lambda p: p.pop("class_names"))
    cases["bad json"] = _with_props(path, tmp_path / "badjson.onnx",
                                    lambda p: p.update(anchors="[[1, 2"))
    cases["wrong input size"] = _with_props(
        path, tmp_path / "size.onnx", lambda p: p.update(input_size=json.dumps(128)))
    cases["wrong class count"] = _with_props(
        path, tmp_path / "classes.onnx", lambda p: p.update(class_names='["a", "b", "c"]'))
    cases["not multiple of 32"] = _with_props(
        path, tmp_path / "m32.onnx", lambda p: p.update(input_size="100"))
    expected = {"random": "not a valid ONNX", "truncated": "not a valid ONNX",
                "empty": "empty", "missing": "not found", "no metadata": "no negobs metadata",
                "lacks key": "lacks class_names", "bad json": "not valid JSON",
                "wrong input size": "input size mismatch", "wrong class count": "class count",
                "not multiple of 32": "multiple of 32"}
    for name, bad in cases.items():
        with pytest.raises(ModelError) as info:
            OnnxDetector(bad)
        assert str(bad) in str(info.value), name
        assert expected[name] in str(info.value), (name, str(info.value))
        assert info.value.exit_code == 4


def test_runtime_imports_no_torch_in_a_fresh_interpreter(toy, tmp_path: Path) -> None:
    path = toy[1]
    img_path = tmp_path / "img.png"
    import cv2

    cv2.imwrite(str(img_path), random_images(2)[1])
    code = f"""
import sys
import numpy as np
from negobs.deploy.runtime.detector import OnnxDetector
from negobs.deploy.runtime.media import read_image_rgb
from negobs.deploy.runtime import bench, detect, letterbox, postprocess, metadata  # noqa: F401
import negobs.cli.runtime  # noqa: F401
det = OnnxDetector({str(path)!r})
found = det.detect(read_image_rgb({str(img_path)!r}), 0.5)
assert found.ndim == 2 and found.shape[1] == 6 and len(found) > 0, found.shape
from negobs.cli import main
rc = main(["detect", {str(img_path)!r}, "--model", {str(path)!r},
           "--out", {str(tmp_path / "out")!r}, "--conf", "0.5"])
assert rc == 0, rc
heavy = sorted(m for m in ("torch", "torchvision", "albumentations") if m in sys.modules)
assert not heavy, heavy
print("OK", len(found))
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=tmp_path, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip().splitlines()[-1].startswith("OK")
    assert (tmp_path / "out" / "detections.json").is_file()
