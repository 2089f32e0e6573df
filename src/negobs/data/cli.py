"""CLI commands of the data stages: ``ingest``, ``split``, ``stats``."""

from __future__ import annotations

import typer

from negobs.data import ingest_cli, split_cli, stats_cli


def register(app: typer.Typer, synth: typer.Typer) -> None:
    """Add the data stages' commands to the root app."""
    for module in (ingest_cli, split_cli, stats_cli):
        module.register(app, synth)
