"""The one-way layering of docs/architecture.md, checked on every import in src/negobs.

An AST walk over every module (imports at module level AND inside functions): each import
must go down a floor, stay in its own component, or follow an edge listed below; the
deployable packages reach none of the pipeline's heavy dependencies; the package graph has no
cycle; the CLI's module-level imports need no optional extra. A failure names the contract.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from negobs.core.errors import OPTIONAL_MODULES

SRC = Path(__file__).resolve().parents[1] / "src"

#: The folders of src/negobs, bottom up, one per install profile (docs/architecture.md): a
#: module may import its own folder and the folders below it, never one above.
FOLDERS: list[tuple[str, str]] = [
    ("negobs.core", "base: errors, files, the typed params, image decoding"),
    ("negobs.labels", "base: boxes, YOLO / VOC / COCO, validation"),
    ("negobs.deploy", "base: what the wheelchair runs"),
    ("negobs.pipeline", "extras data / train: dataset and detector pipeline"),
    ("negobs.lab", "extras: the evaluations and reproductions only a researcher runs"),
    ("negobs.cli", "base, lazy extras: the typer app, one module per command group"),
]
#: Inside deploy/, bottom up (the same rule): the camera, the detector runtime, the depth
#: geometry (with its hazard map), localisation (detector + depth), the ride loop.
DEPLOY_ORDER = ["camera", "runtime", "geometry", "localize", "ride"]
#: What may import a negobs module inside a function: the CLI (its commands import their
#: library when run, so `negobs --help` and the deployed commands stay light). Elsewhere an
#: import inside a function must say why on its line (``# lazy: <reason>``).
LAZY_ALLOWED = ("negobs.cli",)
HEAVY = {name for name, extra in OPTIONAL_MODULES.items() if extra in ("train", "data")}
DEPLOYABLE = ("negobs", "negobs.core", "negobs.labels", "negobs.deploy")


def module_names(src: Path) -> dict[str, Path]:
    """Dotted module name -> file, for every module of the ``negobs`` tree under ``src``."""
    out = {}
    for path in sorted((src / "negobs").rglob("*.py")):
        parts = list(path.relative_to(src).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


def imports_of(name: str, path: Path, known: set[str]) -> list[tuple[str, int, bool]]:
    """(imported module, line, at module level) for every import statement of a module."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []

    def visit(node: ast.AST, module_level: bool) -> None:
        """``module_level``: run when the module is imported (not inside a function)."""
        for child in ast.iter_child_nodes(node):
            level = module_level and not isinstance(
                child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                found.extend((a.name, child.lineno, level) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    anchor = package.split(".")[: len(package.split(".")) - child.level + 1]
                    base = ".".join(anchor + ([child.module] if child.module else []))
                for a in child.names:
                    sub = f"{base}.{a.name}"
                    found.append((sub if sub in known else base, child.lineno, level))
            visit(child, level)

    visit(tree, True)
    return found


def folder(module: str) -> str | None:
    """The folder of FOLDERS a negobs module lies in (the root ``negobs`` counts as core)."""
    if module == "negobs":
        return "negobs.core"
    return next((f for f, _ in FOLDERS if module == f or module.startswith(f + ".")), None)


def rank(module: str) -> tuple[int, int]:
    """Where a module stands: its folder's floor, then (inside deploy/) its subpackage's."""
    f = folder(module)
    names = [name for name, _ in FOLDERS]
    sub = module.split(".")[2] if f == "negobs.deploy" and module.count(".") >= 2 else None
    return names.index(f), (DEPLOY_ORDER.index(sub) if sub in DEPLOY_ORDER else -1)


def _closure(start: list[str], graph: dict[str, set[str]]) -> dict[str, list[str]]:
    """Every module reachable from ``start``, with one import chain leading to it."""
    chains = {m: [m] for m in start}
    todo = list(start)
    while todo:
        m = todo.pop()
        for dep in sorted(graph.get(m, ())):
            if dep not in chains:
                chains[dep] = chains[m] + [dep]
                todo.append(dep)
    return chains


def _import_problems(name: str, path: Path, rel: Path, known: set[str],
                     graph: dict, top_graph: dict, lazy_allowed: tuple[str, ...]) -> list[str]:
    """[folder], [layers], [deploy-order] and [lazy] problems of one module's imports."""
    problems = []
    lines = path.read_text(encoding="utf-8").splitlines()
    for target, line, module_level in imports_of(name, path, known):
        graph[name].add(target)
        if module_level:
            top_graph[name].add(target)
        if (not module_level and not name.startswith(lazy_allowed)
                and "# lazy:" not in lines[line - 1]):
            problems.append(f"[lazy] {rel}:{line}: {name} imports {target} inside a function "
                            "without saying why (`# lazy: <reason>` on the line)")
        if target.split(".")[0] != "negobs":
            continue
        if folder(target) is None:
            problems.append(f"[folder] {rel}:{line}: {target} lies in no folder of FOLDERS")
            continue
        (src_floor, src_sub), (dst_floor, dst_sub) = rank(name), rank(target)
        if dst_floor > src_floor:
            problems.append(f"[layers] {rel}:{line}: {name} imports {target}: "
                            f"{folder(name)} may not import {folder(target)} (a folder above)")
        elif dst_floor == src_floor and 0 <= src_sub < dst_sub:
            problems.append(f"[deploy-order] {rel}:{line}: {name} imports {target}: deploy's "
                            f"{DEPLOY_ORDER[src_sub]} may not import its {DEPLOY_ORDER[dst_sub]}")
    return problems


def violations(src: Path, lazy_allowed: tuple[str, ...] = LAZY_ALLOWED) -> list[str]:
    """Every broken contract in the tree under ``src``, one line each, naming the contract."""
    mods = module_names(src)
    known = set(mods)
    graph: dict[str, set[str]] = {m: set() for m in mods}
    top_graph: dict[str, set[str]] = {m: set() for m in mods}
    problems = [f"[folder] {p.relative_to(src)}: {m} lies in no folder of FOLDERS"
                for m, p in mods.items() if folder(m) is None]
    for name, path in mods.items():
        if folder(name) is not None:
            problems += _import_problems(name, path, path.relative_to(src), known, graph,
                                         top_graph, lazy_allowed)
    start = [m for m in mods if folder(m) in DEPLOYABLE and m != "negobs.cli"]
    for reached, chain in _closure(start, graph).items():
        outside = reached.split(".")[0] == "negobs" and folder(reached) not in DEPLOYABLE
        if reached.split(".")[0] in HEAVY or outside:
            problems.append(f"[deployable] the base install's {chain[0]} reaches {reached}: "
                            f"{' -> '.join(chain)}")
    # `negobs` starts, and loads its params tree (the deployed commands too), on the base
    # install: neither may need an optional extra at import
    for reached, chain in _closure([m for m in ("negobs.cli", "negobs.cli.params")
                                    if m in mods], top_graph).items():
        if reached.split(".")[0] in OPTIONAL_MODULES:
            problems.append(f"[cli-base] `negobs` imports {reached} at start-up: "
                            f"{' -> '.join(chain)}")
    problems.extend(package_cycles(graph))
    return problems


def package_cycles(graph: dict[str, set[str]]) -> list[str]:
    """One line per cycle among the packages (folder + subpackage, e.g.
    ``negobs.pipeline.data``) of the import graph."""
    def pkg(m: str) -> str:
        parts = m.split(".")
        return ".".join(parts[:3] if len(parts) > 2 and parts[1] != "core" else parts[:2])

    pg: dict[str, set[str]] = {}
    for m, deps in graph.items():
        for d in deps:
            if d.split(".")[0] == "negobs" and pkg(d) != pkg(m) and pkg(m) != "negobs":
                pg.setdefault(pkg(m), set()).add(pkg(d))
    cycles, state = [], {}

    def dfs(node: str, stack: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(pg.get(node, ())):
            if state.get(nxt) == 1:
                cycles.append("[no-cycle] package cycle: "
                              + " -> ".join(stack[stack.index(nxt):] + [nxt]))
            elif nxt not in state:
                dfs(nxt, stack + [nxt])
        state[node] = 2

    for node in sorted(pg):
        if node not in state:
            dfs(node, [node])
    return cycles


def test_every_module_lies_in_a_folder() -> None:
    missing = [m for m in module_names(SRC) if folder(m) is None]
    assert not missing, f"modules outside docs/architecture.md's folders: {missing}"


def test_layering_contracts_hold() -> None:
    problems = violations(SRC)
    assert not problems, "broken layering contracts:\n" + "\n".join(problems)


def test_folders_are_the_documented_ones() -> None:
    """docs/architecture.md's table of folders names exactly FOLDERS, in order."""
    doc = (SRC.parent / "docs" / "architecture.md").read_text(encoding="utf-8")
    rows = [line.split("|")[1].strip().strip("`") for line in doc.splitlines()
            if line.startswith("| `negobs.")]
    assert [f.removeprefix("negobs.") for f, _ in FOLDERS] == [
        r.removeprefix("negobs.").rstrip("/") for r in rows[:len(FOLDERS)]]
    on_disk = sorted(p.name for p in (SRC / "negobs").iterdir()
                     if p.is_dir() and (p / "__init__.py").is_file())
    assert on_disk == sorted(f.split(".")[1] for f, _ in FOLDERS)


def _tree(root: Path, files: dict[str, str]) -> Path:
    for rel, text in {"negobs/__init__.py": "", **files}.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        for parent in p.relative_to(root).parents:
            init = root / parent / "__init__.py"
            if parent.parts and not init.exists():
                init.write_text("")
        p.write_text(text)
    return root


@pytest.mark.parametrize(("files", "contract", "needle"), [
    ({"negobs/labels/yolo.py": "import negobs.pipeline.data.split\n"},
     "[layers]", "negobs.labels may not import negobs.pipeline"),
    ({"negobs/deploy/localize/points.py": "from negobs.pipeline.training import train\n",
      "negobs/pipeline/training/train.py": ""}, "[layers]", "negobs.deploy may not import"),
    ({"negobs/deploy/localize/points.py": "import negobs.deploy.ride.loop\n",
      "negobs/deploy/ride/loop.py": ""}, "[deploy-order]", "localize may not import its ride"),
    ({"negobs/deploy/geometry/cloud.py": "def f():\n    import torch  # lazy: a test\n"},
     "[deployable]", "reaches torch"),
    ({"negobs/deploy/geometry/cloud.py": "def f():\n    import numpy\n"},
     "[lazy]", "inside a function without saying why"),
    ({"negobs/tools.py": ""}, "[folder]", "negobs.tools lies in no folder"),
    ({"negobs/cli/__init__.py": "import negobs.cli.train\n",
      "negobs/cli/train.py": "import albumentations\n"}, "[cli-base]", "albumentations"),
    ({"negobs/pipeline/data/split.py": "import negobs.pipeline.release.build\n",
      "negobs/pipeline/release/build.py": "import negobs.pipeline.data.split\n"}, "[no-cycle]",
     "negobs.pipeline.data -> negobs.pipeline.release -> negobs.pipeline.data"),
])
def test_checker_catches_a_violation(tmp_path: Path, files, contract, needle) -> None:
    problems = violations(_tree(tmp_path, files), lazy_allowed=("negobs.cli",))
    hits = [p for p in problems if p.startswith(contract)]
    assert hits and any(needle in p for p in hits), problems


def test_checker_passes_a_clean_tree(tmp_path: Path) -> None:
    files = {"negobs/deploy/localize/points.py": "from negobs.deploy.runtime import detector\n",
             "negobs/deploy/runtime/detector.py": "from negobs.core.errors import InputError\n",
             "negobs/cli/detect.py": "def f():\n    import negobs.deploy.runtime.detector\n",
             "negobs/core/errors.py": ""}
    assert violations(_tree(tmp_path, files), lazy_allowed=("negobs.cli",)) == []
