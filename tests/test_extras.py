"""A command whose optional dependency is missing names the extra to install and exits 6."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from negobs.core.errors import EXIT_MISSING_EXTRA, OPTIONAL_MODULES, missing_extra

# Run `negobs` in a fresh interpreter in which `import <module>` fails as if not installed.
SCRIPT = """
import sys
sys.modules[{module!r}] = None
from negobs.cli import main
sys.exit(main({argv!r}))
"""


ROOT = Path(__file__).resolve().parents[1]  # the project: its params.yaml


def _run(module: str, argv: list[str], cwd=ROOT) -> subprocess.CompletedProcess:
    code = SCRIPT.format(module=module, argv=argv)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=cwd, timeout=120)


def test_missing_torch_names_the_train_extra(tmp_path) -> None:
    r = _run("torch", ["evaluate", "--model", "tinyyolo", "--out", str(tmp_path / "e")])
    assert r.returncode == EXIT_MISSING_EXTRA, r.stderr
    assert "pip install 'negobs[train]'" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_missing_matplotlib_names_the_plots_extra(tmp_path) -> None:
    r = _run("matplotlib", ["localize", "reproduce", "--plot", str(tmp_path / "e.png")])
    assert r.returncode == EXIT_MISSING_EXTRA, r.stderr
    assert "negobs[plots]" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "e.png").exists()


def test_help_needs_no_extra(tmp_path) -> None:
    for module in ("torch", "albumentations", "imagehash", "matplotlib", "scipy"):
        r = _run(module, ["--help"], tmp_path)
        assert r.returncode == 0, (module, r.stderr)


def test_unknown_module_stays_an_internal_error() -> None:
    assert missing_extra(ModuleNotFoundError("No module named 'nosuch'", name="nosuch")) is None
    err = missing_extra(ModuleNotFoundError("x", name="torch.nn"))
    assert err is not None and err.exit_code == EXIT_MISSING_EXTRA
    assert set(OPTIONAL_MODULES.values()) <= {"train", "data", "plots", "realsense", "peer"}
