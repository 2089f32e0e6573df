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

from negobs.errors import OPTIONAL_MODULES

SRC = Path(__file__).resolve().parents[1] / "src"

#: Floors, bottom up: a component may import any component of a lower floor.
FLOORS: list[tuple[str, list[str]]] = [
    ("foundations", ["negobs", "negobs.errors", "negobs.io", "negobs.params",
                     "negobs.cli_options", "negobs.labels.types", "negobs.labels.problems"]),
    ("shared", ["negobs.labels", "negobs.imageio", "negobs.camera", "negobs.metrics",
                "negobs.dataset", "negobs.runtime.letterbox", "negobs.runtime.postprocess",
                "negobs.runtime.metadata"]),
    ("stages", ["negobs.data", "negobs.training", "negobs.export", "negobs.eval",
                "negobs.localize", "negobs.geometry", "negobs.ride",
                "negobs.release", "negobs.synth", "negobs.runtime", "negobs.summary"]),
    ("cli", ["negobs.cli"]),
]
#: Imports allowed between components of the same floor (importer -> imported).
SIDEWAYS: dict[str, set[str]] = {
    "negobs.params": {"negobs.errors"},
    "negobs.io": {"negobs.errors"},
    "negobs.cli_options": {"negobs.errors"},
    "negobs.labels": {"negobs.imageio"},
    "negobs.camera": {"negobs.labels", "negobs.imageio"},
    "negobs.metrics": {"negobs.labels", "negobs.runtime.postprocess"},
    "negobs.dataset": {"negobs.labels", "negobs.imageio"},
    "negobs.eval": {"negobs.training", "negobs.runtime"},
    "negobs.export": {"negobs.training", "negobs.runtime"},
    "negobs.localize": {"negobs.runtime", "negobs.geometry"},  # the depth channel: hazards
    "negobs.ride": {"negobs.runtime", "negobs.localize", "negobs.geometry"},
    "negobs.synth": {"negobs.geometry", "negobs.localize"},
    "negobs.release": {"negobs.data"},
}
#: What runs on the wheelchair's computer (the base install): never reaches these.
DEPLOYABLE = ["negobs.runtime", "negobs.camera", "negobs.localize", "negobs.geometry",
              "negobs.ride"]
NOT_DEPLOYABLE = ["negobs.training", "negobs.synth", "negobs.export", "negobs.eval",
                  "negobs.data", "negobs.release"]
HEAVY = {name for name, extra in OPTIONAL_MODULES.items() if extra in ("train", "data")}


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
    top = {id(n) for n in tree.body}
    found = []

    def visit(node: ast.AST, module_level: bool) -> None:
        for child in ast.iter_child_nodes(node):
            level = module_level and (id(child) in top or isinstance(child, (ast.If, ast.Try)))
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                level = False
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


def component(module: str) -> str | None:
    """The longest component prefix of a negobs module (None outside negobs)."""
    best = None
    for _, comps in FLOORS:
        for c in comps:
            match = module == c if c == "negobs" else (module == c or module.startswith(c + "."))
            if match and (best is None or len(c) > len(best)):
                best = c
    return best


def floor_of(comp: str) -> int:
    return next(i for i, (_, comps) in enumerate(FLOORS) if comp in comps)


def allowed(src_comp: str, dst_comp: str) -> bool:
    return (src_comp == dst_comp or floor_of(dst_comp) < floor_of(src_comp)
            or dst_comp in SIDEWAYS.get(src_comp, set()))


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


def violations(src: Path) -> list[str]:
    """Every broken contract in the tree under ``src``, one line each, naming the contract."""
    mods = module_names(src)
    known = set(mods)
    graph: dict[str, set[str]] = {m: set() for m in mods}
    top_graph: dict[str, set[str]] = {m: set() for m in mods}
    problems = []
    for name, path in mods.items():
        src_comp = component(name)
        for target, line, module_level in imports_of(name, path, known):
            graph[name].add(target)
            if module_level:
                top_graph[name].add(target)
            dst_comp = component(target) if target.split(".")[0] == "negobs" else None
            if src_comp is None or dst_comp is None:
                continue
            if not allowed(src_comp, dst_comp):
                problems.append(
                    f"[layers] {path.relative_to(src)}:{line}: {name} imports {target}: "
                    f"{src_comp} ({FLOORS[floor_of(src_comp)][0]}) may not import {dst_comp} "
                    f"({FLOORS[floor_of(dst_comp)][0]})")
    for comp in DEPLOYABLE:
        start = [m for m in mods if m == comp or m.startswith(comp + ".")]
        for reached, chain in _closure(start, graph).items():
            top = reached.split(".")[0]
            bad_pkg = next((p for p in NOT_DEPLOYABLE
                            if reached == p or reached.startswith(p + ".")), None)
            if top in HEAVY or bad_pkg:
                problems.append(f"[deployable] {comp} reaches {reached}: "
                                f"{' -> '.join(chain)}")
    for reached, chain in _closure(["negobs.cli"], top_graph).items():
        if reached.split(".")[0] in OPTIONAL_MODULES:
            problems.append(f"[cli-base] `negobs` imports {reached} at start-up: "
                            f"{' -> '.join(chain)}")
    problems.extend(package_cycles(graph))
    return problems


def package_cycles(graph: dict[str, set[str]]) -> list[str]:
    """One line per cycle among the packages (negobs.<first part>) of the import graph."""
    def pkg(m: str) -> str:
        return ".".join(m.split(".")[:2])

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


def test_every_module_has_a_component() -> None:
    missing = [m for m in module_names(SRC) if component(m) is None]
    assert not missing, f"modules outside docs/architecture.md's floors: {missing}"


def test_layering_contracts_hold() -> None:
    problems = violations(SRC)
    assert not problems, "broken layering contracts:\n" + "\n".join(problems)


def test_sideways_edges_have_no_cycle() -> None:
    looped = [c for c in SIDEWAYS if c in _closure(sorted(SIDEWAYS[c]), SIDEWAYS)]
    assert not looped, f"the same-floor edges of SIDEWAYS loop through {looped}"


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
    ({"negobs/labels/yolo.py": "def f():\n    import negobs.data.split\n"},
     "[layers]", "negobs.labels (shared) may not import negobs.data"),
    ({"negobs/localize/points.py": "from negobs.training import train\n",
      "negobs/training/train.py": ""}, "[deployable]", "negobs.localize reaches"),
    ({"negobs/geometry/cloud.py": "def f():\n    import torch\n"},
     "[deployable]", "reaches torch"),
    ({"negobs/ride/loop.py": "import negobs.synth.rgbd\n", "negobs/synth/rgbd.py": ""},
     "[layers]", "negobs.ride (stages) may not import negobs.synth"),
    ({"negobs/cli.py": "import negobs.training.cli\n",
      "negobs/training/cli.py": "import albumentations\n"}, "[cli-base]", "albumentations"),
    ({"negobs/data/split.py": "import negobs.release.build\n",
      "negobs/release/build.py": "import negobs.data.split\n"}, "[no-cycle]",
     "negobs.data -> negobs.release -> negobs.data"),
])
def test_checker_catches_a_violation(tmp_path: Path, files, contract, needle) -> None:
    problems = violations(_tree(tmp_path, files))
    hits = [p for p in problems if p.startswith(contract)]
    assert hits and any(needle in p for p in hits), problems


def test_checker_passes_a_clean_tree(tmp_path: Path) -> None:
    files = {"negobs/localize/points.py": "from negobs.runtime import detector\n",
             "negobs/runtime/detector.py": "from negobs.errors import InputError\n",
             "negobs/errors.py": ""}
    assert violations(_tree(tmp_path, files)) == []
