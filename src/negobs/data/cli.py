"""CLI commands of the data stages: ``synth photos``, ``ingest``, ``split``, ``stats``."""

from __future__ import annotations

import typer

from negobs.data import ingest_cli, split_cli, stats_cli, synth_cli


def register(app: typer.Typer, synth: typer.Typer) -> None:
    """Add the data stages' commands to the root app and to ``negobs synth``."""
    for module in (synth_cli, ingest_cli, split_cli, stats_cli):
        module.register(app, synth)
