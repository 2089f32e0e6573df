"""CLI commands of the `training` stage (registered by negobs.cli)."""

from __future__ import annotations

from pathlib import Path

import typer


def train_cmd(
    model: str = typer.Option(..., "--model", "-m", help="tinyyolo, resnet or densenet."),
    family: str = typer.Option(None, "--family", "-f",
                               help="Config family in params.yaml (cpu|thesis); default "
                                    "train.family."),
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
    no_progress: bool = typer.Option(False, "--no-progress", help="No progress bar."),
    train_split: Path = typer.Option(None, "--train-split",
                                     help="Training list (default <data-root>/data/splits/"
                                          "train.txt)."),
    val_split: Path = typer.Option(None, "--val-split",
                                   help="Validation list: picks best.pt, stops training "
                                        "(default <data-root>/data/splits/val.txt)."),
) -> None:
    """Train one detector on the train split; writes best.pt, last.pt, summary.json, dvclive/."""
    from negobs.params import check, load_params, section_params
    from negobs.training.config import TrainParams
    from negobs.training.train import train

    all_params = load_params(params)
    section_params(TrainParams, "train", params)  # refuses a bad key by its dotted path
    section = all_params.get("train") or {}
    if seed is None:
        seed = check(int, all_params.get("seed", 0), "seed", path=params)
    family = family or section.get("family", "cpu")
    train(
        model, section, family=family, data_root=data_root,
        out_dir=out or Path("training") / model, epochs=epochs,
        time_budget_minutes=time_budget, resume=resume,
        seed=seed,
        device=device, max_steps=max_steps, train_split=train_split, val_split=val_split,
        log=typer.echo, progress_bar=not no_progress,
    )


def register(app: typer.Typer, synth: typer.Typer) -> None:
    """Add this stage's commands to the root app (and to `negobs synth`)."""
    app.command("train")(train_cmd)
