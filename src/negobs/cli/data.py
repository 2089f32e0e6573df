"""CLI commands of the data stages: ``ingest``, ``split``, ``stats``."""

from __future__ import annotations

import typer

from negobs.cli import ingest, split, stats


def register(app: typer.Typer, synth: typer.Typer) -> None:
    """Add the data stages' commands to the root app."""
    for module in (ingest, split, stats):
        module.register(app, synth)
