"""Functions with one job: no function in src/negobs or benchmarks/ spans more than 80 lines.

A longer function passes only when its docstring says why, with the phrase
``Long on purpose:`` followed by a reason.
"""

from __future__ import annotations

import ast
from pathlib import Path

MAX_LINES = 80
MARKER = "Long on purpose:"
ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "negobs"
BENCHMARKS = ROOT / "benchmarks"
#: benchmarks not checked yet, by name: bench_peer.py's main() is 101 lines (issue 22 item 7:
#: its owner splits it, then it leaves this list)
UNCHECKED_BENCHMARKS = frozenset({"bench_peer.py"})


def _excused(node: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    doc = ast.get_docstring(node) or ""
    _, found, reason = doc.partition(MARKER)
    return bool(found) and bool(reason.strip())


def long_functions(root: Path, max_lines: int = MAX_LINES,
                   skip: frozenset[str] = frozenset()) -> list[str]:
    """Unexcused functions under ``root`` over ``max_lines`` lines, as file:line:name (n lines);
    files named in ``skip`` are not read."""
    found = []
    for path in sorted(root.rglob("*.py")):
        if path.name in skip:
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            length = node.end_lineno - node.lineno + 1
            if length > max_lines and not _excused(node):
                found.append(f"{path}:{node.lineno}:{node.name} ({length} lines)")
    return found


def test_no_function_in_src_is_over_80_lines():
    offenders = long_functions(SRC)
    assert not offenders, (
        f"functions over {MAX_LINES} lines (split them, or say why in the docstring "
        f"with '{MARKER} <reason>'):\n" + "\n".join(offenders)
    )


def test_no_function_in_benchmarks_is_over_80_lines():
    assert {p.name for p in BENCHMARKS.glob("*.py")} >= UNCHECKED_BENCHMARKS  # names stay true
    offenders = long_functions(BENCHMARKS, skip=UNCHECKED_BENCHMARKS)
    assert not offenders, (
        f"benchmark functions over {MAX_LINES} lines (split them, or say why in the docstring "
        f"with '{MARKER} <reason>'):\n" + "\n".join(offenders)
    )


def _function(name: str, body_lines: int, doc: str = "") -> str:
    lines = [f"def {name}():"]
    if doc:
        lines.append(f'    """{doc}"""')
    lines += [f"    x{i} = {i}" for i in range(body_lines)]
    return "\n".join(lines) + "\n"


def test_checker_catches_a_long_function(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "short.py").write_text(_function("short", 10))
    (pkg / "mod.py").write_text("import os\n\n\n" + _function("too_long", 85))
    offenders = long_functions(pkg)
    assert offenders == [f"{pkg / 'mod.py'}:4:too_long (86 lines)"]


def test_checker_catches_a_long_method(tmp_path):
    body = _function("run", 90).replace("\n", "\n    ")
    (tmp_path / "cls.py").write_text("class A:\n    " + body)
    assert [o.rsplit(":", 1)[-1] for o in long_functions(tmp_path)] == ["run (91 lines)"]


def test_checker_accepts_a_reason_and_only_a_reason(tmp_path):
    (tmp_path / "ok.py").write_text(
        _function("declared", 90, doc="Long on purpose: one option per line.")
    )
    (tmp_path / "bare.py").write_text(_function("bare", 90, doc="Long on purpose:"))
    (tmp_path / "vague.py").write_text(_function("vague", 90, doc="This is long."))
    names = sorted(o.rsplit(":", 1)[-1] for o in long_functions(tmp_path))
    assert names == ["bare (92 lines)", "vague (92 lines)"]


def test_exactly_80_lines_is_allowed(tmp_path):
    (tmp_path / "edge.py").write_text(_function("edge", 79))
    assert long_functions(tmp_path) == []
