"""Every dvc.yaml stage depends on all the negobs code its command runs.

For each stage, the ``negobs`` commands in its ``cmd`` are resolved to their CLI functions;
the imports of each function (and of its module at module level) are followed through
negobs; every module file reached must be covered by a ``deps`` entry (the file or a folder
above it). A stage that misses one would leave its outputs stale after a code change.
"""

from __future__ import annotations

import ast
import shlex

import typer.main
import yaml

from negobs.cli import app
from test_layers import SRC, imports_of, module_names

ROOT = SRC.parent


def stages() -> dict[str, dict]:
    """Stage name -> definition (a ``foreach`` stage by its ``do`` template)."""
    data = yaml.safe_load((ROOT / "dvc.yaml").read_text(encoding="utf-8"))["stages"]
    return {name: (spec["do"] if "foreach" in spec else spec) for name, spec in data.items()}


def commands(cmd: str) -> list[list[str]]:
    """The argument lists of the ``negobs`` invocations in a stage's ``cmd``."""
    out = []
    for part in cmd.replace("\n", " ").split("&&"):
        words = shlex.split(part)
        if words and words[0] == "negobs":
            out.append(words[1:])
    return out


def callback_of(args: list[str]):
    """The Python function a ``negobs`` argument list runs (subcommands followed)."""
    command = typer.main.get_command(app)
    for word in args:
        commands = getattr(command, "commands", {})
        sub = commands.get(word, commands.get(getattr(command, "default_command", None)))
        if sub is None:
            break
        command = sub
    return command.callback


def code_run_by(args: list[str]) -> set[str]:
    """Module files (relative to the repository) that a ``negobs`` invocation imports."""
    mods = module_names(SRC)
    known = set(mods)
    fn = callback_of(args)
    module = fn.__module__
    tree = ast.parse(mods[module].read_text(encoding="utf-8"))
    body = next(n for n in ast.walk(tree)
                if isinstance(n, ast.FunctionDef) and n.name == fn.__name__)
    lines = set(range(body.lineno, (body.end_lineno or body.lineno) + 1))
    start = {t for t, line, top in imports_of(module, mods[module], known)
             if top or line in lines}
    # the CLI module and the entry point run, but only this command's imports are followed
    seen, todo = {module, "negobs.cli"}, [m for m in start if m in mods]
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        todo.extend(t for t, _, _ in imports_of(m, mods[m], known) if t in mods)
    return {mods[m].relative_to(ROOT).as_posix() for m in seen}


def missing_deps() -> dict[str, list[str]]:
    out = {}
    for name, spec in stages().items():
        deps = [str(d) for d in spec.get("deps", [])]
        needed = set()
        for args in commands(spec["cmd"]):
            needed |= code_run_by(args)
        lost = sorted(f for f in needed
                      if not any(f == d or f.startswith(d.rstrip("/") + "/") for d in deps))
        if lost:
            out[name] = lost
    return out


def test_every_stage_command_resolves() -> None:
    for name, spec in stages().items():
        for args in commands(spec["cmd"]):
            assert callback_of(args).__module__.startswith("negobs."), (name, args)


def test_dvc_stages_depend_on_all_the_code_they_run() -> None:
    missing = missing_deps()
    assert not missing, "dvc.yaml deps miss code the stage runs:\n" + "\n".join(
        f"  {stage}: {', '.join(files)}" for stage, files in missing.items())


def test_the_check_sees_a_missing_dep(monkeypatch) -> None:
    real = stages()
    spec = dict(real["split"])
    spec["deps"] = [d for d in spec["deps"] if "split.py" not in str(d)]
    monkeypatch.setitem(globals(), "stages", lambda: {"split": spec})
    assert "src/negobs/pipeline/data/split.py" in missing_deps()["split"]
