"""The training loop on tiny datasets the tests draw: overfit, background images, resume."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch

from negobs.core.errors import ModelError
from negobs.core.params import build
from negobs.pipeline.training.checkpoint import load_checkpoint, read_checkpoint
from negobs.pipeline.training.config import TrainConfig, TrainParams, model_config
from negobs.pipeline.training.dataset import DetectionDataset, collate, load_samples
from negobs.pipeline.training.detector import Detector
from negobs.pipeline.training.loss import YoloLoss
from negobs.pipeline.training.toydata import make_toy_dataset
from negobs.pipeline.training.train import train

NO_AUG = {"flip": 0, "hsv": 0, "brightness_contrast": 0, "affine": 0, "blur": 0, "noise": 0}
ARCH = {
    "tinyyolo": {"width": 0.25},
    "resnet": {"block": "basic", "layers": [1, 1, 1, 1], "width": 0.25},
    "densenet": {"growth_rate": 8, "block_config": [1, 2, 2, 2], "num_init_features": 16},
}


def _params(epochs: int, **extra) -> dict:
    fam = {"input_size": 128, "batch_size": 4, "lr": 0.01, "warmup_epochs": 3, "ema_tau": 10,
           "ema_decay": 0.9, "epochs": epochs, "final_lr_ratio": 0.2, "augment": NO_AUG,
           "val_interval": 25, "patience": 1000,
           "models": {m: {"arch": a} for m, a in ARCH.items()}, **extra}
    return {"families": {"t": fam}}


def _cfg(model: str, params: dict) -> TrainConfig:
    """The run's typed settings, as `negobs train` resolves them (family t)."""
    return model_config(build(TrainParams, params, "train"), model, "t")


@pytest.fixture(scope="module")
def four_images(tmp_path_factory) -> Path:
    root = make_toy_dataset(tmp_path_factory.mktemp("toy4"), 4, 4, width=128, height=96)
    shutil.copy(root / "data/splits/train.txt", root / "data/splits/val.txt")  # overfit
    return root


@pytest.mark.parametrize("model", ["tinyyolo", "resnet", "densenet"])
def test_each_model_overfits_a_batch_of_four(model: str, four_images: Path, tmp_path) -> None:
    summary = train(model, _cfg(model, _params(120, input_size=96)), family="t",
                    data_root=four_images, out_dir=tmp_path, log=lambda _m: None,
                    progress_bar=False)
    hist = summary["last_epoch"]
    assert summary["steps"] == 120
    assert hist["train/loss"] < 0.6 * _first_loss(tmp_path)
    assert summary["best_val_ap50"] >= 0.9, summary
    model_, ckpt = load_checkpoint(tmp_path / "best.pt")
    assert ckpt["meta"]["model"] == model and ckpt["meta"]["metrics"]["ap50"] >= 0.9
    assert (tmp_path / "dvclive" / "plots" / "metrics" / "val" / "ap50.tsv").is_file()


def _first_loss(out: Path) -> float:
    rows = (out / "dvclive" / "plots" / "metrics" / "train" / "loss.tsv").read_text().splitlines()
    return float(rows[1].split("\t")[-1])


def test_loss_is_finite_on_background_images(tmp_path) -> None:
    root = make_toy_dataset(tmp_path, 4, 2, width=96, height=96, background_every=1)
    samples = load_samples(root / "data/splits/train.txt", root, 96, 1)
    assert all(len(s.boxes) == 0 for s in samples)
    model = Detector("tinyyolo", ARCH["tinyyolo"], 1, [[[10, 10]] * 3, [[40, 40]] * 3], 96)
    crit = YoloLoss(model.anchors, (16, 32), 1)
    images, targets = collate([DetectionDataset(samples)[i] for i in range(4)])
    assert targets.shape == (0, 6)
    loss, parts = crit(model(images), targets)
    assert torch.isfinite(loss) and loss > 0 and parts["box"] == 0.0
    loss.backward()
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)
    # and a whole (short) training run with half the images background
    mixed = make_toy_dataset(tmp_path / "mixed", 6, 2, width=96, height=96, background_every=2)
    s = train("tinyyolo", _cfg("tinyyolo", _params(3, input_size=96)), family="t",
              data_root=mixed, out_dir=tmp_path / "out", log=lambda _m: None, progress_bar=False)
    assert s["last_epoch"]["train/loss"] == pytest.approx(s["last_epoch"]["train/loss"])  # finite


def test_resume_continues_from_the_same_state(tmp_path) -> None:
    root = make_toy_dataset(tmp_path / "d", 8, 2, width=128, height=96)
    params = _params(4, augment={})  # augmentations on: their RNG must be restored too
    params["families"]["t"].update(val_interval=1, threads=1)
    quiet = {"log": lambda _m: None, "progress_bar": False, "family": "t", "data_root": root}
    cfg = _cfg("tinyyolo", params)
    train("tinyyolo", cfg, out_dir=tmp_path / "full", **quiet)
    # interrupted after 2 epochs (8 images, batch 4: 2 steps per epoch)
    train("tinyyolo", cfg, out_dir=tmp_path / "part", max_steps=4, **quiet)
    part = read_checkpoint(tmp_path / "part" / "last.pt")
    assert part["epoch"] == 1
    train("tinyyolo", cfg, out_dir=tmp_path / "part", resume=True, **quiet)
    full = read_checkpoint(tmp_path / "full" / "last.pt")
    resumed = read_checkpoint(tmp_path / "part" / "last.pt")
    assert resumed["epoch"] == full["epoch"] == 3 and resumed["step"] == full["step"]
    for key in ("raw_model", "model"):
        for name, value in full[key].items():
            torch.testing.assert_close(resumed[key][name], value, msg=f"{key}.{name}")


def test_bad_checkpoints_are_model_errors(tmp_path) -> None:
    with pytest.raises(ModelError, match="not found"):
        load_checkpoint(tmp_path / "missing.pt")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"this is not a checkpoint")
    with pytest.raises(ModelError, match="bad.pt"):
        load_checkpoint(bad)
    other = tmp_path / "other.pt"
    torch.save({"state": 1}, other)
    with pytest.raises(ModelError, match="not a negobs checkpoint"):
        load_checkpoint(other)
    pickled = tmp_path / "pickle.pt"
    torch.save({"model": {}, "meta": {"model": object}}, pickled)  # needs unpickling code
    with pytest.raises(ModelError, match="pickle.pt"):
        load_checkpoint(pickled)
