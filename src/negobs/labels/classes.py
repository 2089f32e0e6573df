"""``classes.txt``: the class names of a dataset, one per line, line ``i`` = class id ``i``."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from negobs.core.errors import InputError
from negobs.core.io import atomic_write_text

MAX_CLASSES_BYTES = 1 << 20


def parse_classes(text: str, *, path: str | Path = "classes.txt") -> list[str]:
    """Class names from the text of a classes file.

    Trailing whitespace, CRLF and trailing blank lines are fine; a blank line between names,
    a duplicate name or a name containing whitespace is an :class:`InputError` naming the line.
    """
    lines = text.splitlines()
    while lines and not lines[-1].strip():
        lines.pop()
    names: list[str] = []
    seen: dict[str, int] = {}
    for number, raw in enumerate(lines, start=1):
        name = raw.strip()
        if not name:
            raise InputError("blank line between class names (ids would shift)", path=path,
                             line=number)
        if any(ch.isspace() for ch in name):
            raise InputError(f"class name {name!r} contains whitespace", path=path, line=number)
        if name in seen:
            raise InputError(f"duplicate class name {name!r} (first on line {seen[name]})",
                             path=path, line=number)
        seen[name] = number
        names.append(name)
    if not names:
        raise InputError("no class names", path=path)
    return names


def read_classes(path: str | Path) -> list[str]:
    """Read a ``classes.txt`` (UTF-8, BOM allowed)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", path=path) from None
    if len(data) > MAX_CLASSES_BYTES:
        raise InputError(f"too large for a classes file ({len(data)} bytes)", path=path)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise InputError("not UTF-8 text", path=path, line=line) from None
    return parse_classes(text, path=path)


def format_classes(names: Sequence[str]) -> str:
    """The text of a classes file (LF, one name per line)."""
    names = list(names)
    if not names:
        raise ValueError("no class names")
    for name in names:
        if not name or any(ch.isspace() for ch in name):
            raise ValueError(f"invalid class name {name!r}")
    if len(set(names)) != len(names):
        raise ValueError(f"duplicate class names in {names}")
    return "".join(f"{name}\n" for name in names)


def write_classes(names: Sequence[str], path: str | Path) -> Path:
    """Write ``names`` to ``path`` atomically."""
    return atomic_write_text(path, format_classes(names))
