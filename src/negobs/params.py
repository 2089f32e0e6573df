"""``params.yaml``: every tunable of the pipeline, one section per stage."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from negobs.errors import InputError

DEFAULT_PARAMS = Path("params.yaml")


def load_params(path: str | Path = DEFAULT_PARAMS) -> dict[str, Any]:
    """Load the whole params file (an empty dict if it does not exist)."""
    path = Path(path)
    if not path.exists():
        return {}
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError as exc:
        raise InputError(f"not valid YAML: {exc}", path=path) from None
    if not isinstance(data, dict):
        raise InputError("expected a mapping at the top level", path=path)
    return data


def section(name: str, path: str | Path = DEFAULT_PARAMS) -> dict[str, Any]:
    """One stage's section of the params file (an empty dict if absent)."""
    value = load_params(path).get(name) or {}
    if not isinstance(value, dict):
        raise InputError(f"section '{name}' must be a mapping", path=path, field=name)
    return value
