"""CLI commands of the `training` stage (registered by negobs.cli)."""

from __future__ import annotations

from pathlib import Path

import typer

from negobs.cli.options import deprecated_option, quiet_option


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
    from negobs.core.params import check, load_params, section_params
    from negobs.pipeline.training.config import TrainParams
    from negobs.pipeline.training.train import train

    all_params = load_params(params)
    section_params(TrainParams, "train", params)  # refuses a bad key by its dotted path
    section = all_params.get("train") or {}
    if seed is None:
        seed = check(int, all_params.get("seed", 0), "seed", path=params)
    family = family or section.get("family", "cpu")
    model = model or family_model(section, family)
    resolve_cfg_paths(section, params.parent)
    train(
        model, section, family=family, data_root=data_root,
        out_dir=out or Path("training") / model, epochs=epochs,
        time_budget_minutes=time_budget, resume=resume,
        seed=seed,
        device=device, max_steps=max_steps, train_split=train_split, val_split=val_split,
        log=typer.echo, progress_bar=not (quiet or no_progress), weights=weights,
    )


def family_model(section: dict, family: str) -> str:
    """The model of a family that lists exactly one (``--model`` may then be left out)."""
    from negobs.core.errors import UsageError

    models = list(((section.get("families") or {}).get(family) or {}).get("models") or {})
    if len(models) != 1:
        raise UsageError(f"--model is required: family {family!r} has "
                         f"{', '.join(models) or 'no'} models")
    return models[0]


def resolve_cfg_paths(section: dict, base: Path) -> None:
    """Relative ``arch.cfg`` and ``weights`` paths of params.yaml taken from the params
    file's folder (``--weights`` is the caller's: relative to the current folder)."""
    for fam in (section.get("families") or {}).values():
        entries = [fam or {}, *((fam or {}).get("models") or {}).values()]
        for holder in [*entries, *((e or {}).get("arch") or {} for e in entries)]:
            for key in ("cfg", "weights"):
                value = (holder or {}).get(key)
                if isinstance(value, str) and value and not Path(value).is_absolute():
                    holder[key] = str((base / value).resolve())


def register(app: typer.Typer, synth: typer.Typer) -> None:
    """Add this stage's commands to the root app (and to `negobs synth`)."""
    app.command("train")(train_cmd)
