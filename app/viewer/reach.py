"""What the page may touch: the files under a few folders chosen when `slamscope app` starts (its
`--exports DIR`, by default the folder it started in; the session's folder; the run's folder), by their
real paths, so that neither `..` nor a link leads out of them. The page has no authentication: whoever
can reach it can type any path into its file fields, and every one of them (session save and open, the
rerun export, the compare run, a checkpoint) goes through `Reach.path` first (docs/safety.md)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from slam.core.errors import InputError


def _real(path: Path) -> Path:
    return Path(os.path.realpath(path.expanduser()))


@dataclass(frozen=True)
class Reach:
    roots: tuple[Path, ...]  # real paths; the first is where a relative path typed on the page starts

    @classmethod
    def of(cls, *folders: Path | None) -> Reach:
        """The folders given (None left out, each once, by its real path), the first first."""
        roots: list[Path] = []
        for folder in folders:
            if folder is not None and _real(folder) not in roots:
                roots.append(_real(folder))
        if not roots:
            raise ValueError("a reach needs at least one folder")
        return cls(tuple(roots))

    def allows(self, path: Path) -> bool:
        real = _real(path)
        return any(real == root or root in real.parents for root in self.roots)

    def path(self, typed: str | Path, what: str) -> Path:
        """The real path of what the page typed for `what` (a relative one from the first root), or one
        InputError where it is empty or lies outside every root (after `..` and links are resolved)."""
        text = str(typed).strip()
        if not text:
            raise InputError(f"give the {what}'s path")
        path = Path(text).expanduser()
        if not path.is_absolute():
            path = self.roots[0] / path
        real = _real(path)
        if not self.allows(real):
            shown = ", ".join(str(r) for r in self.roots)
            raise InputError(f"{text}: outside the folders this page may use ({shown}); start slamscope app with "
                             "--exports DIR to let it use another")
        return real

    def describe(self) -> str:
        return ", ".join(str(r) for r in self.roots)
