"""The consumer commands of docs/release.md, run as written against a local repo + remote."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from negobs.pipeline.release.build import build_release

REPO = Path(__file__).resolve().parents[1]
URL = "https://github.com/<org>/negobs"
STORAGE = "/path/to/negobs-dvc-storage"


def consumer_commands() -> list[list[str]]:
    """The sh blocks of docs/release.md's consumer section, one list of lines per block."""
    text = (REPO / "docs/release.md").read_text()
    section = text.split("## Getting a release (consumers)", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```sh\n(.*?)```", section, flags=re.S)
    return [[ln.strip() for ln in b.splitlines() if ln.strip()] for b in blocks]


def run(cmd: str, cwd: Path, env: dict) -> None:
    proc = subprocess.run(cmd, shell=True, cwd=cwd, env=env, capture_output=True, text=True)
    assert proc.returncode == 0, f"{cmd}\n{proc.stdout}\n{proc.stderr}"


def git(root: Path, *args: str) -> None:
    subprocess.run(["git", *args], cwd=root, check=True, capture_output=True)


def _producer(tmp_path: Path, env: dict) -> Path:
    """A project with releases 1.0.0 and 1.1.0 tagged and pushed to a local DVC remote."""
    from test_release_build import _project

    root = _project(tmp_path / "negobs", [f"a{k}" for k in range(6)])
    for args in (["init", "-q"], ["config", "user.email", "t@t"], ["config", "user.name", "t"]):
        git(root, *args)
    run("dvc init -q && dvc config core.autostage false && "
        f"dvc remote add -d store {tmp_path / 'remote'}", root, env)
    git(root, "add", "-A")
    git(root, "commit", "-qm", "data")
    build_release("1.0.0", root, check_dvc=False)
    _project(root, [f"a{k}" for k in range(9)])  # three more photos
    git(root, "add", "-A")
    git(root, "commit", "-qm", "more data")
    build_release("1.1.0", root, check_dvc=False)
    return root


@pytest.mark.slow
def test_documented_consumer_commands_work(tmp_path: Path) -> None:
    if shutil.which("sha256sum") is None:
        pytest.skip("sha256sum not installed")
    env = {**os.environ, "DVC_NO_ANALYTICS": "1",
           "PATH": os.pathsep.join([str(Path(sys.executable).parent), os.environ["PATH"]]),
           "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t",
           "GIT_COMMITTER_EMAIL": "t@t"}
    root = _producer(tmp_path, env)
    blocks = consumer_commands()
    assert len(blocks) == 4 and any("dvc update" in ln for ln in blocks[2])
    for k, block in enumerate(blocks):
        work = tmp_path / f"consumer{k}"
        work.mkdir()
        if any(ln.startswith("dvc import") for ln in block):
            git(work, "init", "-q")
            run("dvc init -q", work, env)
            git(work, "commit", "-qm", "dvc init")
        if k == 3:  # from elsewhere: a clone (file://) whose configured storage is gone
            moved = tmp_path / "moved-storage"
            (tmp_path / "remote").rename(moved)
            plain = block[0].replace(URL, f"file://{root}").split(" --remote-config")[0]
            proc = subprocess.run(plain, shell=True, cwd=work, env=env, capture_output=True,
                                  text=True)
            assert proc.returncode != 0 and "failed to load directory" in proc.stderr
        for line in block:
            if k == 3:
                line = line.replace(URL, f"file://{root}").replace(STORAGE, str(moved))
            run(line.replace(URL, str(root)), work, env)
    for got in (tmp_path / "consumer2/data/negobs", tmp_path / "consumer3/data/negobs"):
        assert '"version": "1.1.0"' in (got / "release.json").read_text()  # updated
        assert len(list((got / "images").rglob("*.jpg"))) == 9
    assert (tmp_path / "consumer0/negobs-dataset-1.1.0.tar.gz.sha256").is_file()
    assert (tmp_path / "consumer3/negobs-1.1.0/release.json").is_file()
