"""CLI of the `synth` stage (registered through negobs.data.cli)."""

from __future__ import annotations

import typer


def register(app: typer.Typer, synth: typer.Typer) -> None:
    """Add this stage's commands."""
