"""Calling DVC from negobs (``dvc add``, ``dvc repro``, ``dvc push``) as a subprocess."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from negobs.core.errors import RefusedError


def dvc_bin() -> str:
    """The ``dvc`` executable: on PATH, else beside this Python (a virtual environment)."""
    found = shutil.which("dvc")
    if found:
        return found
    beside = Path(sys.executable).with_name("dvc")
    return str(beside) if beside.exists() else "dvc"


def _env() -> dict[str, str]:
    env = {**os.environ, "DVC_NO_ANALYTICS": "1", "ITERATIVE_DO_NOT_TRACK": "1"}
    # stage commands call `negobs`: make the one beside this Python findable
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
    return env


def is_dvc_project(root: Path) -> bool:
    """True when ``root`` holds a DVC project (``.dvc/``) and a pipeline (``dvc.yaml``)."""
    return (root / ".dvc").is_dir() and (root / "dvc.yaml").is_file()


def run_dvc(root: Path, *args: str, what: str = "") -> subprocess.CompletedProcess:
    """Run ``dvc ARGS`` in ``root``; a failure is a RefusedError with DVC's last words."""
    cmd = [dvc_bin(), *args]
    try:
        proc = subprocess.run(cmd, cwd=root, capture_output=True, text=True, env=_env())
    except OSError as exc:
        raise RefusedError(f"cannot run dvc: {exc.strerror}", path=root) from None
    if proc.returncode != 0:
        tail = (proc.stderr.strip() or proc.stdout.strip())[-600:]
        raise RefusedError(f"`dvc {' '.join(args[:2])}` failed: {tail}"
                           + (f" ({what})" if what else ""), path=root)
    return proc
