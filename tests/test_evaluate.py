"""`negobs evaluate` on a tiny trained detector: metrics, PR curve, COCO predictions."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import yaml

from negobs.cli import main
from negobs.core.params import build
from negobs.pipeline.training.config import TrainParams, model_config
from negobs.pipeline.training.toydata import make_toy_dataset
from negobs.pipeline.training.train import train

PARAMS = {"families": {"t": {
    "input_size": 96, "batch_size": 4, "lr": 0.01, "epochs": 100, "ema_decay": 0.9,
    "ema_tau": 10, "val_interval": 100, "threads": 1,
    "augment": {"flip": 0, "hsv": 0, "brightness_contrast": 0, "affine": 0, "blur": 0,
                "noise": 0},
    "models": {"tinyyolo": {"arch": {"width": 0.25}}}}}}


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("evaluate")
    root = make_toy_dataset(tmp / "d", 4, 4, width=128, height=96)
    shutil.copy(root / "data/splits/train.txt", root / "data/splits/val.txt")
    shutil.copy(root / "data/splits/train.txt", root / "data/splits/test.txt")  # overfit check
    cfg = model_config(build(TrainParams, PARAMS, "train"), "tinyyolo", "t")
    train("tinyyolo", cfg, family="t", data_root=root, out_dir=tmp / "training",
          log=lambda _m: None, progress_bar=False)
    return root, tmp / "training" / "best.pt"


def test_evaluate_writes_metrics_curve_and_coco_results(trained, tmp_path) -> None:
    root, ckpt = trained
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"evaluate": {"latency_runs": 3}}))
    out = tmp_path / "eval"
    rc = main(["evaluate", "--checkpoint", str(ckpt), "--data-root", str(root), "--out", str(out),
               "--params", str(params)])
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["model"] == "tinyyolo" and m["images"] == 4 and m["iou_threshold"] == 0.7
    assert m["split_name"] == "test" and m["split"].endswith("splits/test.txt")  # the default
    assert m["coco"]["ap50"] >= 0.9  # it overfitted these four images
    assert set(m["conf25"]) >= {"tp", "fp", "fn", "precision", "recall", "f1"}
    assert m["conf60"]["conf_threshold"] == 0.6
    assert m["conf25"]["tp"] + m["conf25"]["fn"] == m["boxes"]
    assert m["params"] > 0 and m["gflops"] > 0 and m["latency_ms_torch_cpu"] > 0
    assert m["train_seconds"] > 0  # from training/summary.json beside the checkpoint
    preds = json.loads((out / "predictions.json").read_text())
    assert preds and {"image_id", "category_id", "bbox", "score"} <= set(preds[0])
    assert all(0 <= p["bbox"][0] <= 128 and p["bbox"][2] > 0 for p in preds)  # original px
    assert (out / "pr_curve.png").read_bytes()[:4] == b"\x89PNG"
    import csv

    for iou in (50, 70):  # the curves dvc plots show (dvc.yaml)
        rows = list(csv.DictReader((out / f"pr_ap{iou}.csv").open()))
        assert list(rows[0]) == ["recall", "precision", "confidence"]
        assert rows[0] == {"recall": "0.0", "precision": "1.0", "confidence": "1.0"}
        recall = [float(r["recall"]) for r in rows]
        assert recall == sorted(recall) and len(rows) > 1
    assert float(rows[-1]["recall"]) >= 0.9 or iou == 70


def test_evaluate_bad_inputs_exit_codes(trained, tmp_path) -> None:
    root, ckpt = trained
    assert main(["evaluate", "--checkpoint", str(tmp_path / "none.pt"),
                 "--data-root", str(root)]) == 4
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(ckpt.read_bytes()[:1000])
    assert main(["evaluate", "--checkpoint", str(corrupt), "--data-root", str(root)]) == 4
    bad_split = tmp_path / "split.txt"
    bad_split.write_text("../../etc/passwd\n")
    assert main(["evaluate", "--checkpoint", str(ckpt), "--data-root", str(root),
                 "--split", str(bad_split), "--out", str(tmp_path / "e")]) == 3
    assert main(["evaluate"]) == 2


def test_evaluate_at_another_input_size(trained, tmp_path) -> None:
    root, ckpt = trained
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump({"evaluate": {"latency_runs": 2}}))
    out = tmp_path / "eval128"
    assert main(["evaluate", "--checkpoint", str(ckpt), "--data-root", str(root), "--out",
                 str(out), "--params", str(params), "--input-size", "128"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["input_size"] == 128 and m["trained_input_size"] == 96
    assert main(["evaluate", "--checkpoint", str(ckpt), "--data-root", str(root), "--out",
                 str(tmp_path / "eval96"), "--params", str(params)]) == 0
    base = json.loads((tmp_path / "eval96" / "metrics.json").read_text())
    assert base["input_size"] == 96 and m["gflops"] > 1.5 * base["gflops"]  # (128/96)^2
    preds = json.loads((out / "predictions.json").read_text())
    assert all(p["bbox"][0] + p["bbox"][2] <= 128.5 for p in preds)  # still original pixels
    assert main(["evaluate", "--checkpoint", str(ckpt), "--data-root", str(root), "--out",
                 str(tmp_path / "bad"), "--input-size", "100"]) == 2
