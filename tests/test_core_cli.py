"""The CLI root: help, version, exit codes, and no torch at start-up."""

from __future__ import annotations

import subprocess
import sys

from negobs.cli import main


def test_help_and_version(capsys) -> None:
    assert main(["--help"]) == 0
    assert "negobs" in capsys.readouterr().out
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("negobs ")


def test_unknown_command_is_usage_error(capsys) -> None:
    assert main(["no-such-command"]) == 2


def test_cli_start_up_imports_no_torch() -> None:
    code = (
        "import sys; import negobs.cli; "
        "bad = [m for m in ('torch', 'torchvision', 'albumentations') if m in sys.modules]; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
