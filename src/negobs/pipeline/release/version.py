"""Semantic versions of dataset releases (https://semver.org, MAJOR.MINOR.PATCH[-pre])."""

from __future__ import annotations

import re
from dataclasses import dataclass

from negobs.core.errors import UsageError

_SEMVER = re.compile(
    r"^(0|[1-9]\d*)\.(0|[1-9]\d*)\.(0|[1-9]\d*)"
    r"(?:-((?:0|[1-9]\d*|\d*[a-zA-Z-][0-9a-zA-Z-]*)(?:\.(?:0|[1-9]\d*|\d*[a-zA-Z-][0-9a-zA-Z-]*))*))?$"
)


@dataclass(frozen=True, order=False)
class Version:
    """A parsed semantic version; build metadata (``+...``) is not allowed in a release name."""

    major: int
    minor: int
    patch: int
    pre: tuple[str, ...] = ()

    def __str__(self) -> str:
        core = f"{self.major}.{self.minor}.{self.patch}"
        return core + ("-" + ".".join(self.pre) if self.pre else "")

    def _key(self) -> tuple:
        # a pre-release sorts before its release; numeric identifiers sort numerically
        pre = tuple((0, int(p), "") if p.isdigit() else (1, 0, p) for p in self.pre)
        return (self.major, self.minor, self.patch, 0 if self.pre else 1, pre)

    def __lt__(self, other: Version) -> bool:
        return self._key() < other._key()


def parse_version(text: str) -> Version:
    """Parse ``MAJOR.MINOR.PATCH[-pre]``; a leading ``v`` is refused to keep names unique."""
    m = _SEMVER.match(text.strip())
    if not m:
        raise UsageError(
            f"'{text}' is not a semantic version (expected MAJOR.MINOR.PATCH, e.g. 1.0.0)",
            field="VERSION",
        )
    pre = tuple(m.group(4).split(".")) if m.group(4) else ()
    return Version(int(m.group(1)), int(m.group(2)), int(m.group(3)), pre)
