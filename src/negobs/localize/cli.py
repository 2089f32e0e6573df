"""CLI commands of the `localize` stage (registered by negobs.cli)."""

from __future__ import annotations

import typer


def register(app: typer.Typer, synth: typer.Typer) -> None:
    """Add this stage's commands to the root app (and to `negobs synth`)."""
