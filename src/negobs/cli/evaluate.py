"""CLI commands of the `eval` stage (registered by negobs.cli)."""

from __future__ import annotations

from pathlib import Path

import typer


def evaluate_cmd(
    model: str = typer.Option(None, "--model", "-m",
                              help="tinyyolo|resnet|densenet: uses training/<model>/best.pt."),
    checkpoint: Path = typer.Option(None, "--checkpoint", "-c", help="A checkpoint file."),
    data_root: Path = typer.Option(Path("."), "--data-root",
                                   help="Folder holding data/splits, data/images, labels/."),
    split: Path = typer.Option(None, "--split",
                               help="Split list (default <data-root>/data/splits/test.txt: "
                                    "held out; val chose the checkpoint)."),
    out: Path = typer.Option(None, "--out", "-o", help="Output folder (default eval/<model>)."),
    params: Path = typer.Option(Path("params.yaml"), "--params", help="The params file."),
    device: str = typer.Option(None, "--device", help="cpu or cuda (default cuda if present)."),
    input_size: int = typer.Option(None, "--input-size",
                                   help="Letterbox to this size (multiple of 32) instead of "
                                        "the checkpoint's: a test-time input size."),
) -> None:
    """Evaluate a detector: metrics.json, pr_curve.png, predictions.json (COCO results)."""
    from negobs.cli.params import project_params
    from negobs.core.errors import UsageError
    from negobs.pipeline.evaluation.evaluate import evaluate

    if checkpoint is None:
        if model is None:
            raise UsageError("give --model or --checkpoint")
        checkpoint = Path("training") / model / "best.pt"
    tree = project_params(params)
    evaluate(checkpoint, data_root=data_root, split=split,
             out_dir=out or (Path("eval") / model if model else None), params=tree.evaluate,
             device=device, input_size=input_size,
             deployed_threshold=tree.localize.conf_threshold, log=typer.echo)


def compare_cmd(
    eval_dir: Path = typer.Option(Path("eval"), "--eval-dir",
                                  help="Folder with <model>/metrics.json (and bench.json)."),
    bench: Path = typer.Option(None, "--bench",
                               help="negobs bench report (default <eval-dir>/bench.json)."),
    out: Path = typer.Option(None, "--out", "-o",
                             help="Output stem for .md, .csv, .json (default <eval-dir>/compare)."),
    models: str = typer.Option("tinyyolo,resnet,densenet", "--models",
                               help="Comma-separated models to include."),
) -> None:
    """Compare the detectors in the layout of the thesis's Table 4.1 (+ speed)."""
    from negobs.pipeline.evaluation.compare import compare, markdown

    rows = compare(eval_dir, models=[m.strip() for m in models.split(",") if m.strip()],
                   bench=bench, out=out)
    typer.echo(markdown(rows))


def register(app: typer.Typer, synth: typer.Typer) -> None:
    """Add this stage's commands to the root app (and to `negobs synth`)."""
    app.command("evaluate")(evaluate_cmd)
    app.command("compare")(compare_cmd)
