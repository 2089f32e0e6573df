"""Every problem of a batch in one run: the files and reasons, refused together."""

from __future__ import annotations

from collections.abc import Iterable

from negobs.core.errors import InputError


class BatchRefused(InputError):
    """A batch with bad files (exit 3): ``problems`` lists every one, nothing was added."""

    def __init__(self, problems: Iterable[tuple[str, str]]) -> None:
        self.problems = [{"file": f, "problem": p} for f, p in problems]
        lines = "\n".join(f"  {p['file']}: {p['problem']}" for p in self.problems)
        n = len(self.problems)
        super().__init__(f"{n} problem{'s' * (n != 1)} in the batch; nothing was added:\n"
                         f"{lines}", path=self.problems[0]["file"] if n == 1 else None)

    def __str__(self) -> str:
        return self.message


class Problems(list):
    """``(file, reason)`` pairs collected while a batch is read and checked."""

    def add(self, file: object, reason: str) -> None:
        self.append((str(file), reason))

    def refuse_if_any(self) -> None:
        """Raise :class:`BatchRefused` listing every problem so far."""
        if self:
            raise BatchRefused(self)
