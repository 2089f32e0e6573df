"""``params.yaml``: the reader and the one validating builder of its typed tree.

Each section is a frozen dataclass (defaults beside the field, a range in the field's
metadata: ``voxel_m: float = between(0.06, lo=0.0)``) beside the code that uses it;
``negobs.cli.params.Params`` gathers them and ``build`` makes the tree from the file's
mapping, refusing unknown keys, wrong types and out-of-range values with the key's dotted
path (``geometry.cloud.voxel_m``) and exit 3. Only the CLI reads the file
(``negobs.cli.params.project_params``); a missing file is an error unless the caller asks for
the defaults (``defaults=True``: the deployed commands, through ``wants_defaults``).
"""

from __future__ import annotations

import dataclasses
import sys
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

from negobs.core.errors import InputError

DEFAULT_PARAMS = Path("params.yaml")
T = TypeVar("T")


def between(default: Any = dataclasses.MISSING, lo: float | None = None,
            hi: float | None = None) -> Any:
    """A dataclass field with a default (none: a required key) and an inclusive range."""
    return dataclasses.field(default=default, metadata={"range": (lo, hi)})


def load_params(path: str | Path = DEFAULT_PARAMS, *, defaults: bool = False) -> dict[str, Any]:
    """The whole params file; a missing file is an error unless ``defaults`` (then ``{}``)."""
    path = Path(path)
    if not path.exists():
        if defaults:
            return {}
        raise InputError(f"no params file: looked for {path.resolve()} (run in the project "
                         "folder, or pass --params PATH)", path=path)
    if path.is_dir():
        raise InputError("is a folder, expected a params.yaml file", path=path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise InputError(f"not valid YAML: {problem}", path=path,
                         line=None if mark is None else mark.line + 1) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read: {exc}", path=path) from None
    if not isinstance(data, dict):
        raise InputError("expected a mapping at the top level", path=path)
    return data


def wants_defaults(path: str | Path) -> bool:
    """For the deployed commands (``localize``, ``incline``, ``edge``), which run on the
    wheelchair's computer without a project: True when ``path`` is the implicit
    ``params.yaml`` and there is none, after saying so on stderr. A named file must exist.
    """
    if Path(path) != DEFAULT_PARAMS or DEFAULT_PARAMS.exists():
        return False
    sys.stderr.write("note: no params.yaml here: using the built-in defaults\n")
    return True


def build(cls: type[T], data: Any, where: str, *, path: str | Path | None = None) -> T:
    """The dataclass ``cls`` from a mapping (nested dataclasses too), every value checked."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise InputError(f"must be a mapping, got {data!r}", path=path, field=where)
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in dataclasses.fields(cls) if f.init}
    values = {}
    for key, value in data.items():
        if key not in known:
            raise InputError(f"unknown key '{key}' (known: {', '.join(known)})",
                             path=path, field=_join(where, key))
        values[key] = _check(hints[key], value, _join(where, key), path, known[key])
    try:
        return cls(**values)
    except InputError as exc:  # a __post_init__ cross-field check names its field
        if exc.path is None and path is not None:
            exc.path = str(path)
        raise
    except (TypeError, ValueError) as exc:
        raise InputError(str(exc), path=path, field=where or None) from None


def _join(where: str, key: str) -> str:
    """The dotted path of ``key`` under ``where`` (the tree's root: ``""``)."""
    return f"{where}.{key}" if where else key


def check(hint: Any, value: Any, where: str, *, path: str | Path | None = None) -> Any:
    """One top-level value (e.g. ``seed``) checked against a type like a dataclass field."""
    return _check(hint, value, where, path, None)


def _check(hint: Any, value: Any, where: str, path: Any, f: dataclasses.Field | None) -> Any:
    """``value`` converted to ``hint`` (int -> float allowed), or an InputError naming ``where``."""
    def bad(what: str) -> InputError:
        return InputError(f"must be {what}, got {value!r}", path=path, field=where)

    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        options = [a for a in args if a is not type(None)]
        if len(options) == 1:  # X | None: X's own message (its range, its choices)
            return _check(options[0], value, where, path, f)
        for arg in options:
            try:
                return _check(arg, value, where, path, f)
            except InputError:
                continue
        raise bad(" or ".join(getattr(a, "__name__", str(a)) for a in args))
    if origin is typing.Literal:
        if value not in args:
            raise bad("one of " + ", ".join(repr(a) for a in args))
        return value
    if dataclasses.is_dataclass(hint):
        return build(hint, value, where, path=path)
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise bad("a list")
        fixed = origin is tuple and not (len(args) == 2 and args[1] is Ellipsis)
        if fixed and len(value) != len(args):
            raise bad(f"a list of {len(args)}")
        items = args if fixed else [args[0] if args else Any] * len(value)
        out = [_check(a, v, f"{where}[{i}]", path, None)
               for i, (a, v) in enumerate(zip(items, value, strict=True))]
        return tuple(out) if origin is tuple else out
    if origin is dict or hint is dict:
        if not isinstance(value, dict):
            raise bad("a mapping")
        if len(args) != 2:
            return value
        for key in value:  # dict[K, V]: every key a K, every value a V
            _check(args[0], key, f"{where}.{key}", path, None)
        return {k: _check(args[1], v, f"{where}.{k}", path, None) for k, v in value.items()}
    if hint is Any:
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise bad("true or false")
        return value
    if hint in (int, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad("a number" if hint is float else "an integer")
        if hint is int and not float(value).is_integer():
            raise bad("an integer")
        value = hint(value)
        lo, hi = (f.metadata.get("range", (None, None)) if f is not None else (None, None))
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise bad(f"in [{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise bad("a string")
        return value
    return value
