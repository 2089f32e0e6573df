"""The hazard-map channel of the ride (negobs.hazards, issue 10), when it is installed."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def hazard_stage(params_file: Path) -> tuple[Any, str | None]:
    """``(stage, None)`` or ``(None, why it is not available)``."""
    try:
        import negobs.hazards  # noqa: F401
    except ImportError:
        return None, "negobs.hazards (the depth hazard map, issue 10) is not in this install"
    return None, "negobs.hazards found but not wired yet"
