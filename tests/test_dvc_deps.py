"""Every dvc.yaml stage lists exactly the negobs code and the params.yaml sections it runs on.

For each stage, the ``negobs`` commands of its ``cmd`` are resolved to their CLI functions.

Code (``deps:``): a command runs the entry point (``negobs.cli``, its static imports followed),
its CLI function and the functions of the same CLI module that function names (transitively),
with the imports inside them and the module-level imports of that CLI module; then every import
(module level AND inside functions) of every negobs module reached, transitively, and the
``__init__`` of each reached module's packages when it holds more than a docstring (Python runs
it on import). Two edges are not followed: from the params tree (``negobs.cli.params``) into
the modules of the section types the command never reads (Python imports them all, but an
unread section's code only checks its values), and the other CLI modules' module-level
imports (``negobs.cli`` loads them to register the other commands). A shipped data file
(``negobs/reference/*.csv``) is reached when a reached module spells its name in a string.
Every file reached must be covered by a ``deps`` entry (the file or a folder above it); a
negobs entry that covers nothing the stage runs (or, a folder, also code it never runs), is
listed twice or lies in another entry is stale: ``dvc repro`` would re-run the stage for it.
dvc.yaml lists the files one by one: a folder's hash would also count its ``__pycache__``.

Params (``params:``): a command reads params.yaml with ``project_params(...)`` (or builds a
``Params()``), then takes sections as attributes. The heuristic: a name bound to such a call
(or to a same-module helper annotated ``-> Params``), a parameter annotated ``Params``, or one
that receives such a name from a same-module call, is the tree; each attribute chain on it that
follows the fields of ``negobs.cli.params.Params`` (through nested dataclass fields) is a read
key (``params.hazards`` -> ``hazards``, ``p.ingest.near_duplicate_phash`` -> that dotted key).
The stage's ``params:`` (keys of ``params.yaml``, bare or under ``- params.yaml:``; other files
are not compared) must cover every read key and list nothing never read. Handing the whole tree
to a library, or reading the file the old way (``section``, ``section_params``,
``load_params``, ``wants_defaults`` outside ``negobs.cli.params``), fails: the check could not
see what such code reads.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import shlex
import typing
from collections.abc import Callable
from pathlib import Path
from textwrap import dedent

import typer.main
import yaml

from negobs.cli import app
from negobs.cli.params import Params
from test_layers import SRC, imports_of, module_names

ROOT = SRC.parent
PARAMS_FILE = "params.yaml"
ENTRY = "negobs.cli"
#: negobs.core.params's readers of the file: only negobs.cli.params may call them
LEGACY_READERS = frozenset({"load_params", "section", "section_params", "wants_defaults"})
SANCTIONED = ("negobs.core.params", "negobs.cli.params")
#: what returns the whole typed tree
TREE_SOURCES = frozenset({"project_params", "Params"})

Schema = dict[str, "Schema"]
FunctionNode = ast.FunctionDef | ast.AsyncFunctionDef


@dataclasses.dataclass(frozen=True)
class Command:
    """Where a ``negobs`` invocation's code starts: its CLI function (``line``: the first
    line of its code object, which picks among functions of the same name)."""

    module: str
    function: str
    line: int | None = None


# -- dvc.yaml -------------------------------------------------------------------------------

def stages(root: Path = ROOT) -> dict[str, dict]:
    """Stage name -> definition (a ``foreach`` stage by its ``do`` template)."""
    data = yaml.safe_load((root / "dvc.yaml").read_text(encoding="utf-8"))["stages"]
    return {name: (spec["do"] if "foreach" in spec else spec) for name, spec in data.items()}


def commands(cmd: str) -> list[list[str]]:
    """The argument lists of the ``negobs`` invocations in a stage's ``cmd``."""
    out = []
    for part in cmd.replace("\n", " ").split("&&"):
        words = shlex.split(part)
        if words and words[0] == "negobs":
            out.append(words[1:])
    return out


def callback_of(args: list[str]) -> Callable:
    """The Python function a ``negobs`` argument list runs (subcommands followed)."""
    command = typer.main.get_command(app)
    for word in args:
        subs = getattr(command, "commands", {})
        sub = subs.get(word, subs.get(getattr(command, "default_command", None)))
        if sub is None:
            break
        command = sub
    return command.callback


def real_command(args: list[str]) -> Command:
    """The :class:`Command` of a ``negobs`` argument list in the real app."""
    fn = callback_of(args)
    while hasattr(fn, "__wrapped__"):
        fn = fn.__wrapped__
    return Command(fn.__module__, fn.__name__, fn.__code__.co_firstlineno)


def listed_params(spec: dict, schema: Schema) -> set[str]:
    """The params.yaml keys a stage's ``params:`` lists (``- params.yaml:`` with nothing under
    it: every section)."""
    out = set()
    for entry in spec.get("params", []) or []:
        if isinstance(entry, str):
            out.add(entry)
            continue
        for file, keys in entry.items():
            if file == PARAMS_FILE:
                out |= set(schema) if keys is None else {str(k) for k in keys}
    return out


# -- the source tree ------------------------------------------------------------------------

@functools.cache
def modules(src: Path) -> dict[str, Path]:
    """Dotted module name -> file under ``src``."""
    return module_names(src)


@functools.cache
def imports(src: Path, module: str) -> list[tuple[str, int, bool]]:
    """(imported module, line, at module level) for each import of a module under ``src``."""
    mods = modules(src)
    return imports_of(module, mods[module], set(mods))


@functools.cache
def parsed(path: Path) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"), str(path))


def inert(path: Path) -> bool:
    """A module that is only a docstring (and ``from __future__``): importing it runs nothing."""
    body = parsed(path).body
    return all((isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant))
               or (isinstance(n, ast.ImportFrom) and n.module == "__future__") for n in body)


def find_function(tree: ast.Module, command: Command) -> FunctionNode:
    """The def of a command's function (nested ones too, e.g. inside ``register``)."""
    found = [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))
             and n.name == command.function]
    for node in found:
        first = min([node.lineno] + [d.lineno for d in node.decorator_list])
        if command.line in (first, node.lineno):
            return node
    assert found, f"{command.module} has no function {command.function}"
    return found[0]


def module_functions(tree: ast.Module) -> dict[str, FunctionNode]:
    """The module-level functions of a module, by name."""
    return {n.name: n for n in tree.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))}


def functions_run(src: Path, command: Command) -> list[FunctionNode]:
    """The command's function and the same-module functions it names, transitively."""
    tree = parsed(modules(src)[command.module])
    helpers = module_functions(tree)
    todo, seen = [find_function(tree, command)], []
    while todo:
        fn = todo.pop()
        if any(fn is s for s in seen):
            continue
        seen.append(fn)
        todo += [helpers[n.id] for n in ast.walk(fn)
                 if isinstance(n, ast.Name) and n.id in helpers and helpers[n.id] is not fn]
    return seen


def _lines(fns: list[FunctionNode]) -> set[int]:
    return {line for fn in fns for line in range(fn.lineno, (fn.end_lineno or fn.lineno) + 1)}


def _packages(module: str, mods: dict[str, Path]) -> list[str]:
    """The packages above ``module`` whose ``__init__`` runs code (Python imports them first)."""
    parts = module.split(".")
    names = [".".join(parts[:i]) for i in range(1, len(parts))]
    return [n for n in names if n in mods and not inert(mods[n])]


@functools.cache
def closure(src: Path, command: Command, tree: ParamsTree) -> frozenset[str]:
    """Every negobs module a command runs (the module docstring says which edges count)."""
    mods = modules(src)
    unread = set().union(*tree.homes.values()) - tree.homes_of(
        sections_read(src, command, tree)[0]) - {tree.module}
    lines = _lines(functions_run(src, command))
    start = [t for t, line, top in imports(src, command.module) if top or line in lines]
    start += [t for t, _, top in imports(src, ENTRY) if top]
    start += _packages(command.module, mods)
    seen, todo = {command.module, ENTRY}, [m for m in start if m in mods]
    while todo:
        m = todo.pop()
        if m in seen:
            continue
        seen.add(m)
        todo.extend(t for t, _, _ in imports(src, m)
                    if t in mods and not (m == tree.module and t in unread))
        todo.extend(_packages(m, mods))
    return frozenset(seen)


def resources(src: Path) -> dict[str, Path]:
    """The shipped data files under ``src/negobs`` (not Python, not caches), by file name."""
    return {p.name: p for p in sorted((src / "negobs").rglob("*"))
            if p.is_file() and p.suffix not in (".py", ".pyc") and "__pycache__" not in p.parts}


def _strings(tree: ast.Module) -> set[str]:
    """The string constants of a module, docstrings left out."""
    docs = {id(n.body[0].value) for n in ast.walk(tree)
            if isinstance(n, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))
            and n.body and isinstance(n.body[0], ast.Expr)
            and isinstance(n.body[0].value, ast.Constant)}
    return {n.value for n in ast.walk(tree)
            if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docs}


@functools.cache
def code_run_by(src: Path, command: Command, tree: ParamsTree) -> frozenset[str]:
    """The files (relative to ``src``'s parent, POSIX) a command runs or reads as code."""
    mods, root = modules(src), src.parent
    reached = closure(src, command, tree)
    files = {mods[m] for m in reached}
    words = set().union(*(_strings(parsed(mods[m])) for m in reached))
    for name, path in resources(src).items():
        if any(w == name or w.endswith("/" + name) for w in words):
            files.add(path)
    return frozenset(p.relative_to(root).as_posix() for p in files)


# -- deps -----------------------------------------------------------------------------------

def _covers(dep: str, file: str) -> bool:
    return file == dep or file.startswith(dep.rstrip("/") + "/")


def stage_code(spec: dict, resolve: Callable[[list[str]], Command], src: Path,
               tree: ParamsTree | None) -> set[str]:
    """Every file the stage's ``negobs`` commands run."""
    tree = tree or real_tree()
    return set().union(*(code_run_by(src, resolve(a), tree) for a in commands(spec["cmd"])))


def missing_deps(specs: dict[str, dict], resolve: Callable[[list[str]], Command] = real_command,
                 src: Path = SRC, tree: ParamsTree | None = None) -> dict[str, list[str]]:
    """Stage -> the files it runs that no ``deps`` entry covers."""
    out = {}
    for name, spec in specs.items():
        deps = [str(d) for d in spec.get("deps", [])]
        lost = sorted(f for f in stage_code(spec, resolve, src, tree)
                      if not any(_covers(d, f) for d in deps))
        if lost:
            out[name] = lost
    return out


def _code_files(folder: Path, src: Path) -> set[str]:
    """The files under a folder that count as code (a docstring-only module does not)."""
    names = set(resources(src).values())
    return {p.relative_to(src.parent).as_posix() for p in folder.rglob("*")
            if p.is_file() and "__pycache__" not in p.parts
            and ((p.suffix == ".py" and not inert(p)) or p in names)}


def _stale(dep: str, deps: list[str], needed: set[str], src: Path) -> str | None:
    """Why a negobs ``deps`` entry is stale, or None."""
    path = src.parent / dep
    if deps.count(dep) > 1:
        return f"{dep}: listed {deps.count(dep)} times"
    above = [d for d in deps if d != dep and _covers(d, dep)]
    if above:
        return f"{dep}: already covered by {above[0]}"
    if not path.exists():
        return f"{dep}: no such file"
    if path.is_file():
        return None if dep in needed else f"{dep}: the stage never runs it"
    unused = sorted(_code_files(path, src) - needed)
    if not any(_covers(dep, f) for f in needed):
        return f"{dep}: the stage runs nothing in it"
    if unused:
        return f"{dep}: also holds code the stage never runs ({', '.join(unused)})"
    return None


def stale_deps(specs: dict[str, dict], resolve: Callable[[list[str]], Command] = real_command,
               src: Path = SRC, tree: ParamsTree | None = None) -> dict[str, list[str]]:
    """Stage -> its negobs ``deps`` entries that cover nothing (or more than) it runs."""
    out = {}
    prefix = (src / "negobs").relative_to(src.parent).as_posix()
    for name, spec in specs.items():
        deps = [str(d) for d in spec.get("deps", [])]
        needed = stage_code(spec, resolve, src, tree)
        found = sorted({why for d in deps if _covers(prefix, d)
                        if (why := _stale(d, deps, needed, src))})
        if found:
            out[name] = found
    return out


# -- params ---------------------------------------------------------------------------------

@dataclasses.dataclass(eq=False)
class ParamsTree:
    """The typed params tree as the checks see it: the module defining it, its fields
    (``schema``, nested through dataclass-typed fields) and, per dataclass-typed field's dotted
    key, the negobs modules defining its type (``homes``, base classes included)."""

    module: str
    schema: Schema
    homes: dict[str, set[str]]

    def homes_of(self, reads: set[str]) -> set[str]:
        """The modules of the section types the keys ``reads`` go through or contain."""
        return {m for key, mods in self.homes.items()
                if any(_within(key, r) or _within(r, key) for r in reads) for m in mods}


def tree_of(cls: type, src: Path = SRC) -> ParamsTree:
    """The :class:`ParamsTree` of a dataclass (``negobs.cli.params.Params``); a section type's
    homes: the modules of its classes and those the tree's module imports them from."""
    homes: dict[str, set[str]] = {}
    imported = {a.asname or a.name: target
                for target, node in _from_imports(src, cls.__module__) for a in node.names}

    def walk(c: type, prefix: str) -> Schema:
        try:
            hints = typing.get_type_hints(c)
        except Exception:  # an unresolvable annotation: its fields stay leaves
            hints = {}
        out = {}
        for f in dataclasses.fields(c):
            hint, key = hints.get(f.name), prefix + f.name
            out[f.name] = {}
            if isinstance(hint, type) and dataclasses.is_dataclass(hint):
                classes = [k for k in hint.__mro__ if k.__module__.split(".")[0] == "negobs"]
                homes[key] = ({k.__module__ for k in classes}
                              | {imported[k.__name__] for k in classes if k.__name__ in imported})
                out[f.name] = walk(hint, key + ".")
        return out

    return ParamsTree(cls.__module__, walk(cls, ""), homes)


def _from_imports(src: Path, module: str) -> list[tuple[str, ast.ImportFrom]]:
    """(imported module, statement) for each module-level ``from ... import`` of a module."""
    lines = {line: target for target, line, top in imports(src, module) if top}
    return [(lines[n.lineno], n) for n in parsed(modules(src)[module]).body
            if isinstance(n, ast.ImportFrom) and n.lineno in lines]


@functools.cache
def real_tree() -> ParamsTree:
    return tree_of(Params)


def _callee(call: ast.Call) -> str | None:
    func = call.func
    return func.id if isinstance(func, ast.Name) else getattr(func, "attr", None)


def _is_tree(expr: ast.AST | None, sources: set[str]) -> bool:
    """Whether an expression yields the whole tree (``project_params(...)``, ``Params()``)."""
    if isinstance(expr, ast.Call):
        return _callee(expr) in sources
    if isinstance(expr, ast.IfExp):
        return _is_tree(expr.body, sources) or _is_tree(expr.orelse, sources)
    if isinstance(expr, ast.BoolOp):
        return any(_is_tree(v, sources) for v in expr.values)
    return False


def _annotation(node: ast.AST | None) -> str | None:
    """The type an annotation names (``Params``, ``params.Params``, ``"Params"``)."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value.rpartition(".")[2]
    return getattr(node, "id", None) or getattr(node, "attr", None)


def _arg_names(fn: FunctionNode) -> list[ast.arg]:
    a = fn.args
    return a.posonlyargs + a.args + a.kwonlyargs


def _tree_names(fn: FunctionNode, sources: set[str]) -> set[str]:
    """The names a function binds to the whole tree (or takes annotated ``Params``)."""
    names = {a.arg for a in _arg_names(fn) if _annotation(a.annotation) == "Params"}
    for node in ast.walk(fn):
        if isinstance(node, ast.Assign) and _is_tree(node.value, sources):
            names |= {t.id for t in node.targets if isinstance(t, ast.Name)}
        elif (isinstance(node, (ast.AnnAssign, ast.NamedExpr))
              and _is_tree(node.value, sources) and isinstance(node.target, ast.Name)):
            names.add(node.target.id)
    return names


def _key(attrs: list[str], schema: Schema) -> str | None:
    """The dotted params key an attribute chain on the tree reads (None: not a field)."""
    keys, level = [], schema
    for attr in attrs:
        if attr not in level:
            break
        keys.append(attr)
        level = level[attr]
    return ".".join(keys) or None


def _tree_uses(fn: FunctionNode, names: set[str], sources: set[str]):
    """(attribute chain, node, parent) for each use of the tree in a function."""
    parents = {c: n for n in ast.walk(fn) for c in ast.iter_child_nodes(n)}
    for node in ast.walk(fn):
        named = isinstance(node, ast.Name) and node.id in names and isinstance(node.ctx, ast.Load)
        if not (named or _is_tree(node, sources)):
            continue
        attrs, cur = [], node
        while isinstance(parents.get(cur), ast.Attribute) and parents[cur].value is cur:
            cur = parents[cur]
            attrs.append(cur.attr)
        yield attrs, node, parents.get(cur)


def _sources(tree: ast.Module) -> set[str]:
    """What yields the tree here: ``project_params``, ``Params`` and helpers ``-> Params``."""
    return set(TREE_SOURCES) | {
        name for name, fn in module_functions(tree).items()
        if _annotation(fn.returns) == "Params"}


def _passes(call: ast.Call, node: ast.AST, helper: FunctionNode) -> str | None:
    """The parameter of a same-module helper that ``node`` is passed to by ``call``."""
    params = [a.arg for a in helper.args.posonlyargs + helper.args.args]
    for i, arg in enumerate(call.args):
        if arg is node and i < len(params):
            return params[i]
    return next((k.arg for k in call.keywords if k.value is node), None)


def _bound(fns: list[FunctionNode], sources: set[str],
           helpers: dict[str, FunctionNode]) -> dict[int, set[str]]:
    """id(function) -> its names for the tree, passed on through same-module calls."""
    bound = {id(fn): _tree_names(fn, sources) for fn in fns}
    changed = True
    while changed:
        changed = False
        for fn in fns:
            for attrs, node, parent in _tree_uses(fn, bound[id(fn)], sources):
                helper = helpers.get(_callee(parent)) if isinstance(parent, ast.Call) else None
                target = helper and not attrs and _passes(parent, node, helper)
                if target and id(helper) in bound and target not in bound[id(helper)]:
                    bound[id(helper)].add(target)
                    changed = True
    return bound


@functools.cache
def sections_read(src: Path, command: Command, tree: ParamsTree) -> tuple[set[str], list[str]]:
    """The params keys a command reads, and the tree uses the heuristic cannot follow."""
    path = modules(src)[command.module]
    code = parsed(path)
    fns, helpers, sources = functions_run(src, command), module_functions(code), _sources(code)
    bound = _bound(fns, sources, helpers)
    reads, blind = set(), []
    rel = path.relative_to(src.parent).as_posix()
    for fn in fns:
        for attrs, node, parent in _tree_uses(fn, bound[id(fn)], sources):
            if attrs:
                if key := _key(attrs, tree.schema):
                    reads.add(key)
                continue
            if isinstance(parent, (ast.Assign, ast.AnnAssign, ast.NamedExpr, ast.IfExp,
                                   ast.BoolOp)) or (isinstance(parent, ast.Call)
                                                    and _callee(parent) in helpers):
                continue
            blind.append(f"{rel}:{node.lineno}: {fn.name} hands the whole params tree on "
                         "(give the library its typed section)")
    return reads, blind


def legacy_reads(src: Path, command: Command, tree: ParamsTree) -> list[str]:
    """Where a command's code reads params.yaml itself (not through ``project_params``)."""
    mods, out = modules(src), []
    lines = _lines(functions_run(src, command))
    for m in sorted(closure(src, command, tree) | {command.module}):
        if m in SANCTIONED:
            continue
        code, rel = parsed(mods[m]), mods[m].relative_to(src.parent).as_posix()
        names = {a.asname or a.name for n in ast.walk(code) if isinstance(n, ast.ImportFrom)
                 and n.module == "negobs.core.params" for a in n.names if a.name in LEGACY_READERS}
        mod_alias = {a.asname for n in ast.walk(code) if isinstance(n, ast.Import)
                     for a in n.names if a.name == "negobs.core.params" and a.asname}
        for n in ast.walk(code):
            if not isinstance(n, ast.Call) or (m == command.module and n.lineno not in lines):
                continue
            f = n.func
            if (isinstance(f, ast.Name) and f.id in names) or (
                    isinstance(f, ast.Attribute) and f.attr in LEGACY_READERS
                    and getattr(f.value, "id", None) in mod_alias):
                out.append(f"{rel}:{n.lineno} calls {_callee(n)} (read the tree with "
                           "project_params in the CLI, hand the library its section)")
    return out


def params_problems(specs: dict[str, dict],
                    resolve: Callable[[list[str]], Command] = real_command, src: Path = SRC,
                    tree: ParamsTree | None = None) -> dict[str, list[str]]:
    """Stage -> each section it reads but its ``params:`` lacks, or lists but never reads."""
    tree = tree or real_tree()
    out = {}
    for name, spec in specs.items():
        reads, problems = set(), []
        for args in commands(spec["cmd"]):
            command = resolve(args)
            got, blind = sections_read(src, command, tree)
            reads |= got
            problems += [f"negobs {' '.join(args[:2])}: {p}"
                         for p in blind + legacy_reads(src, command, tree)]
        listed = listed_params(spec, tree.schema)
        problems += [f"reads `{r}`, not in its params:" for r in sorted(reads)
                     if not any(_within(key, r) for key in listed)]
        problems += [f"lists `{key}` in params: but never reads it" for key in sorted(listed)
                     if not any(_within(key, r) or _within(r, key) for r in reads)]
        if problems:
            out[name] = list(dict.fromkeys(problems))  # a command run twice: said once
    return out


def _within(key: str, read: str) -> bool:
    """Whether the params key ``read`` lies in (or is) the listed key ``key``."""
    return read == key or read.startswith(key + ".")


def _report(title: str, found: dict[str, list[str]]) -> str:
    return title + "\n" + "\n".join(f"  {stage}:\n" + "\n".join(f"    {p}" for p in lines)
                                    for stage, lines in found.items())


# -- the real dvc.yaml ----------------------------------------------------------------------

def test_every_stage_command_resolves() -> None:
    for name, spec in stages().items():
        for args in commands(spec["cmd"]):
            assert callback_of(args).__module__.startswith("negobs."), (name, args)


def test_dvc_stages_depend_on_all_the_code_they_run() -> None:
    missing = missing_deps(stages())
    assert not missing, _report("dvc.yaml deps miss code the stage runs:", missing)


def test_dvc_stages_depend_on_no_code_they_never_run() -> None:
    stale = stale_deps(stages())
    assert not stale, _report("dvc.yaml deps list negobs code the stage never runs:", stale)


def test_dvc_stages_list_exactly_the_params_they_read() -> None:
    problems = params_problems(stages())
    assert not problems, _report("dvc.yaml params: disagree with the code:", problems)


def test_the_checks_see_a_wrong_dep_or_param_in_the_real_tree() -> None:
    spec = dict(stages()["split"])
    spec["deps"] = [d for d in spec["deps"] if "split.py" not in str(d)]
    assert "src/negobs/pipeline/data/split.py" in missing_deps({"split": spec})["split"]
    spec = dict(stages()["synth"])
    spec["deps"] = [*spec["deps"], "src/negobs/deploy/ride/loop.py"]
    assert stale_deps({"synth": spec}) == {
        "synth": ["src/negobs/deploy/ride/loop.py: the stage never runs it"]}
    spec = dict(stages()["localize"])
    spec["params"] = [k for k in spec["params"] if k != "hazards"] + ["train"]
    assert params_problems({"localize": spec}) == {"localize": [
        "reads `hazards`, not in its params:", "lists `train` in params: but never reads it"]}


# -- the checks themselves, on a small fake tree ----------------------------------------------

FAKE = {
    "negobs/__init__.py": '"""Root."""\n__version__ = "0"\n',
    "negobs/core/__init__.py": '"""Core."""\n',
    "negobs/core/params.py": "def section(name, path):\n    return {}\n",
    "negobs/core/util.py": '"""Util."""\nX = 1\n',
    "negobs/core/table.py": 'NAME = "table.csv"\n',
    "negobs/reference/table.csv": "a,b\n",
    "negobs/lib/__init__.py": '"""Lib."""\n',
    "negobs/lib/hz.py": "from negobs.core.util import X\n",
    "negobs/lib/loc.py": "N = 3\n",
    "negobs/lib/inner.py": "from negobs.core.util import X\n",
    "negobs/lib/run.py": """\
        def run(cfg):
            from negobs.lib.inner import X  # an import inside a function: followed too
            return X
        """,
    "negobs/lib/unused.py": "Y = 2\n",
    "negobs/lib/old.py": """\
        from negobs.core.params import section

        def old():
            return section("hazards", "params.yaml")
        """,
    "negobs/cli/__init__.py": "from negobs import __version__\n",
    "negobs/cli/params.py": """\
        from negobs.lib.hz import X
        from negobs.lib.loc import N


        def project_params(path):
            return None
        """,
    "negobs/cli/fake.py": """\
        from negobs.cli.params import Params, project_params


        def go_cmd(params_file="params.yaml"):
            params = project_params(params_file)
            _helper(params)
            return params.seed


        def _helper(tree):
            from negobs.lib.run import run
            return run(tree.hazards)


        def nested_cmd(params_file="params.yaml"):
            return _sub(project_params(params_file).localize.synth.n)


        def _sub(n):
            return n


        def table_cmd():
            from negobs.core.table import NAME
            return NAME


        def both_cmd(p: Params, defaults=False):
            tree = Params() if defaults else project_params("params.yaml")
            return p.mount, tree.ride.model


        def leak_cmd():
            from negobs.lib.run import run
            return run(project_params("params.yaml"))


        def old_cmd():
            from negobs.lib.old import old
            return old()
        """,
}
#: the fake tree's params: hazards typed in lib/hz.py, localize (and localize.synth) in
#: lib/loc.py
FAKE_TREE = ParamsTree(
    "negobs.cli.params",
    {"seed": {}, "hazards": {"cell_m": {}}, "mount": {},
     "localize": {"synth": {"n": {}}, "model": {}}, "ride": {"model": {}, "synth": {}}},
    {"hazards": {"negobs.lib.hz"}, "localize": {"negobs.lib.loc"},
     "localize.synth": {"negobs.lib.loc"}})
CORE = ["src/negobs/__init__.py", "src/negobs/cli/__init__.py", "src/negobs/cli/fake.py",
        "src/negobs/cli/params.py"]
GO = CORE + ["src/negobs/lib/run.py", "src/negobs/lib/inner.py", "src/negobs/core/util.py",
             "src/negobs/lib/hz.py"]


def fake_tree(tmp_path: Path) -> Path:
    """The fake ``src`` folder of FAKE."""
    for rel, text in FAKE.items():
        path = tmp_path / "src" / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(dedent(text), encoding="utf-8")
    return tmp_path / "src"


def fake(args: list[str]) -> Command:
    return Command("negobs.cli.fake", f"{args[0]}_cmd")


def stage(cmd: str, deps: list[str], params: list | None = None) -> dict[str, dict]:
    return {"s": {"cmd": cmd, "deps": deps, "params": params or []}}


def test_the_closure_follows_helpers_function_imports_and_data_files(tmp_path) -> None:
    src = fake_tree(tmp_path)
    assert code_run_by(src, fake(["go"]), FAKE_TREE) == set(GO)
    table = code_run_by(src, fake(["table"]), FAKE_TREE)
    assert "src/negobs/reference/table.csv" in table
    assert "src/negobs/lib/hz.py" not in table  # the tree imports it; table reads no hazards
    nested = code_run_by(src, fake(["nested"]), FAKE_TREE)
    assert "src/negobs/lib/loc.py" in nested
    assert "src/negobs/lib/run.py" not in nested


def test_a_missing_dep_is_named_by_stage(tmp_path) -> None:
    src = fake_tree(tmp_path)
    deps = [d for d in GO if not d.endswith("inner.py")]
    assert missing_deps(stage("negobs go", deps), fake, src, FAKE_TREE) == {
        "s": ["src/negobs/lib/inner.py"]}
    assert missing_deps(stage("negobs go", CORE + ["src/negobs/lib", "src/negobs/core"]),
                        fake, src, FAKE_TREE) == {}
    assert missing_deps(stage("negobs table", CORE), fake, src, FAKE_TREE) == {
        "s": ["src/negobs/core/table.py", "src/negobs/reference/table.csv"]}


def test_a_stale_dep_is_named_by_stage(tmp_path) -> None:
    src = fake_tree(tmp_path)
    assert stale_deps(stage("negobs go", GO + ["data/x"]), fake, src, FAKE_TREE) == {}
    found = stale_deps(stage("negobs go", GO + [
        "src/negobs/lib/unused.py", "src/negobs/lib", "src/negobs/gone.py",
        "src/negobs/core/util.py", "src/negobs/reference"]), fake, src, FAKE_TREE)["s"]
    assert found == [
        "src/negobs/core/util.py: listed 2 times",
        "src/negobs/gone.py: no such file",
        "src/negobs/lib/hz.py: already covered by src/negobs/lib",
        "src/negobs/lib/inner.py: already covered by src/negobs/lib",
        "src/negobs/lib/run.py: already covered by src/negobs/lib",
        "src/negobs/lib/unused.py: already covered by src/negobs/lib",
        "src/negobs/lib: also holds code the stage never runs (src/negobs/lib/loc.py, "
        "src/negobs/lib/old.py, src/negobs/lib/unused.py)",
        "src/negobs/reference: the stage runs nothing in it",
    ]
    assert stale_deps(stage("negobs table", CORE + ["src/negobs/lib/hz.py"]), fake, src,
                      FAKE_TREE) == {"s": ["src/negobs/lib/hz.py: the stage never runs it"]}


def test_params_read_through_the_tree_are_checked(tmp_path) -> None:
    src = fake_tree(tmp_path)

    def check(cmd: str, params: list) -> list[str]:
        return params_problems(stage(cmd, [], params), fake, src, FAKE_TREE).get("s", [])

    assert check("negobs go", ["seed", "hazards"]) == []
    assert check("negobs go", [{"params.yaml": ["hazards", "seed"]}, {"other.yaml": ["x"]}]) == []
    assert check("negobs go", ["seed"]) == ["reads `hazards`, not in its params:"]
    assert check("negobs go", ["seed", "hazards", "mount"]) == [
        "lists `mount` in params: but never reads it"]
    assert check("negobs nested", ["localize"]) == []
    assert check("negobs nested", ["localize.synth.n"]) == []
    assert check("negobs nested", ["localize.model"]) == [
        "reads `localize.synth.n`, not in its params:",
        "lists `localize.model` in params: but never reads it"]
    assert check("negobs both", ["mount", "ride.model"]) == []
    assert check("negobs table && negobs go", [{"params.yaml": None}]) == [
        "lists `localize` in params: but never reads it",
        "lists `mount` in params: but never reads it",
        "lists `ride` in params: but never reads it"]


def test_params_the_check_cannot_follow_fail(tmp_path) -> None:
    src = fake_tree(tmp_path)
    leak = params_problems(stage("negobs leak", []), fake, src, FAKE_TREE)["s"]
    assert leak == ["negobs leak: src/negobs/cli/fake.py:35: leak_cmd hands the whole params "
                    "tree on (give the library its typed section)"]
    old = params_problems(stage("negobs old", []), fake, src, FAKE_TREE)["s"]
    assert old == ["negobs old: src/negobs/lib/old.py:4 calls section (read the tree with "
                   "project_params in the CLI, hand the library its section)"]


def test_the_real_params_tree_is_seen_with_its_sections_types() -> None:
    tree = real_tree()
    assert {"seed", "ingest", "mount"} <= set(tree.schema)
    assert tree.homes["mount"] == {"negobs.deploy.camera.mount"}
