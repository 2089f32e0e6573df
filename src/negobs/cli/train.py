"""CLI commands of the `training` stage (registered by negobs.cli)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from negobs.cli.options import deprecated_option, quiet_option

if TYPE_CHECKING:
    from negobs.pipeline.training.config import TrainConfig, TrainParams


def train_cmd(
    model: str = typer.Option(None, "--model", "-m",
                              help="tinyyolo, resnet, densenet or darknet (default: the "
                                   "family's model when it has only one)."),
    family: str = typer.Option(None, "--family", "-f",
                               help="Config family in params.yaml (cpu|thesis|fastest|"
                                    "fastest_xl|...); default train.family."),
    params: Path = typer.Option(Path("params.yaml"), "--params", help="The params file."),
    data_root: Path = typer.Option(Path("."), "--data-root",
                                   help="Folder holding data/splits, data/images, labels/."),
    out: Path = typer.Option(None, "--out", "-o", help="Output folder (default training/<model>)."),
    epochs: int = typer.Option(None, "--epochs", min=1, help="Override the family's epochs."),
    time_budget: float = typer.Option(None, "--time-budget", min=0.01,
                                      help="Stop after this many minutes of training."),
    resume: bool = typer.Option(False, "--resume", help="Continue from <out>/last.pt."),
    seed: int = typer.Option(None, "--seed", help="Random seed (default: params.yaml seed)."),
    device: str = typer.Option(None, "--device", help="cpu, cuda, cuda:N (default: cuda if any)."),
    max_steps: int = typer.Option(None, "--max-steps", min=1,
                                  help="Stop after N optimiser steps."),
    quiet: bool = quiet_option(),
    no_progress: bool = deprecated_option("--no-progress", "--quiet", False),
    train_split: Path = typer.Option(None, "--train-split",
                                     help="Training list (default <data-root>/data/splits/"
                                          "train.txt)."),
    val_split: Path = typer.Option(None, "--val-split",
                                   help="Validation list: picks best.pt, stops training "
                                        "(default <data-root>/data/splits/val.txt)."),
    weights: Path = typer.Option(None, "--weights",
                                 help="darknet: a Darknet .weights file of the family's cfg "
                                      "(full, or its first N conv layers as `darknet "
                                      "partial` writes); heads re-made for our classes."),
) -> None:
    """Train one detector on the train split; writes best.pt, last.pt, summary.json, dvclive/."""
    from negobs.cli.params import project_params
    from negobs.pipeline.training.config import model_config

    tree = project_params(params)  # a bad value: exit 3 before torch loads
    family = family or tree.train.family
    model = model or family_model(tree.train, family)
    cfg = with_paths(model_config(tree.train, model, family), params.parent)
    overrides = {"epochs": epochs, "time_budget_minutes": time_budget,
                 "weights": None if weights is None else str(weights)}
    cfg = replace(cfg, **{k: v for k, v in overrides.items() if v is not None})
    from negobs.pipeline.training.train import train

    train(
        model, cfg, family=family, data_root=data_root,
        out_dir=out or Path("training") / model, resume=resume,
        seed=tree.seed if seed is None else seed,
        device=device, max_steps=max_steps, train_split=train_split, val_split=val_split,
        log=typer.echo, progress_bar=not (quiet or no_progress),
    )


def family_model(train: TrainParams, family: str) -> str:
    """The model of a family that lists exactly one (``--model`` may then be left out)."""
    from negobs.core.errors import UsageError

    fam = train.families.get(family)
    models = list(fam.models) if fam is not None else []
    if len(models) != 1:
        raise UsageError(f"--model is required: family {family!r} has "
                         f"{', '.join(models) or 'no'} models")
    return models[0]


def with_paths(cfg: TrainConfig, base: Path) -> TrainConfig:
    """Relative ``arch.cfg`` and ``weights`` paths of params.yaml taken from the params
    file's folder (``--weights`` is the caller's: relative to the current folder)."""
    def resolved(value: object) -> object:
        if isinstance(value, str) and value and not Path(value).is_absolute():
            return str((base / value).resolve())
        return value

    arch = {k: resolved(v) if k in ("cfg", "weights") else v for k, v in cfg.arch.items()}
    return replace(cfg, arch=arch, weights=resolved(cfg.weights))


def register(app: typer.Typer, synth: typer.Typer) -> None:
    """Add this stage's commands to the root app (and to `negobs synth`)."""
    app.command("train")(train_cmd)
