"""File formats in one place (like evo's file_interface): TUM trajectories and file lists,
JSON, and atomic writes so that a crash never leaves a half-written file or folder."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from slam.errors import InputError


@dataclass
class TumTrajectory:
    """A TUM-format trajectory: stamps (N,), positions (N,3), quaternions (N,4) as qx qy qz qw."""

    stamps: np.ndarray
    xyz: np.ndarray
    quat: np.ndarray

    def __len__(self) -> int:
        return len(self.stamps)


def _data_lines(path: Path, text: str | None = None) -> Iterator[tuple[int, list[str]]]:
    """Numbered, split data lines of a file (or of `text`, with `path` naming where it came from)."""
    try:
        if text is None:
            text = path.read_text()
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise InputError(f"{path}: expected a file, found a folder") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file") from None
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if stripped and not stripped.startswith("#"):
            yield number, stripped.replace(",", " ").split()


def _check_increasing(path: Path, stamps: list[float], numbers: list[int]) -> None:
    for i in range(1, len(stamps)):
        # Equal stamps occur in the real TUM ground truth; only going back in time is an error.
        if stamps[i] < stamps[i - 1]:
            raise InputError(
                f"{path}:{numbers[i]}: timestamp {stamps[i]:.6f} is before the previous one "
                f"({stamps[i - 1]:.6f}); expected timestamps in increasing order"
            )


def read_tum_trajectory(path: str | Path, text: str | None = None) -> TumTrajectory:
    """Read `timestamp tx ty tz qx qy qz qw` lines; '#' lines are comments."""
    path = Path(path)
    rows, numbers = [], []
    for number, fields in _data_lines(path, text):
        if len(fields) != 8:
            raise InputError(
                f"{path}:{number}: expected 8 numbers 'timestamp tx ty tz qx qy qz qw', found {len(fields)} fields"
            )
        try:
            values = [float(f) for f in fields]
        except ValueError:
            raise InputError(f"{path}:{number}: expected 8 numbers, found {' '.join(fields)!r}") from None
        if not np.all(np.isfinite(values)):
            raise InputError(f"{path}:{number}: expected finite numbers, found {' '.join(fields)!r}")
        norm = np.linalg.norm(values[4:])
        if abs(norm - 1.0) > 0.1:
            raise InputError(f"{path}:{number}: expected a unit quaternion qx qy qz qw, its norm is {norm:.3f}")
        rows.append(values)
        numbers.append(number)
    if not rows:
        raise InputError(f"{path}: no poses; expected lines 'timestamp tx ty tz qx qy qz qw'")
    data = np.array(rows)
    _check_increasing(path, list(data[:, 0]), numbers)
    quat = data[:, 4:8] / np.linalg.norm(data[:, 4:8], axis=1, keepdims=True)
    return TumTrajectory(data[:, 0], data[:, 1:4], quat)


def format_tum_trajectory(traj: TumTrajectory, header: str = "") -> str:
    lines = [f"# {line}" for line in header.splitlines()] + ["# timestamp tx ty tz qx qy qz qw"]
    for t, p, q in zip(traj.stamps, traj.xyz, traj.quat, strict=True):
        lines.append(f"{t:.6f} {p[0]:.6f} {p[1]:.6f} {p[2]:.6f} {q[0]:.6f} {q[1]:.6f} {q[2]:.6f} {q[3]:.6f}")
    return "\n".join(lines) + "\n"


def read_file_list(path: str | Path, text: str | None = None) -> tuple[np.ndarray, list[str]]:
    """Read a TUM file list (`timestamp filename` lines, e.g. rgb.txt)."""
    path = Path(path)
    stamps, names, numbers = [], [], []
    for number, fields in _data_lines(path, text):
        if len(fields) < 2:
            raise InputError(f"{path}:{number}: expected 'timestamp filename', found {' '.join(fields)!r}")
        try:
            stamps.append(float(fields[0]))
        except ValueError:
            raise InputError(f"{path}:{number}: expected a timestamp, found {fields[0]!r}") from None
        names.append(fields[1])
        numbers.append(number)
    if not stamps:
        raise InputError(f"{path}: no entries; expected lines 'timestamp filename'")
    _check_increasing(path, stamps, numbers)
    return np.array(stamps), names


def format_file_list(stamps: np.ndarray, names: list[str], what: str) -> str:
    lines = [f"# {what}", "# timestamp filename"]
    lines += [f"{t:.6f} {n}" for t, n in zip(stamps, names, strict=True)]
    return "\n".join(lines) + "\n"


def read_json(path: str | Path) -> dict:
    path = Path(path)
    try:
        with path.open() as f:
            return json.load(f)
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except json.JSONDecodeError as e:
        raise InputError(f"{path}:{e.lineno}: not valid JSON ({e.msg})") from None


def to_json(data: object) -> str:
    return json.dumps(data, indent=1, default=_json_default) + "\n"


def _json_default(o: object) -> object:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


# mkstemp/mkdtemp make owner-only files; outputs get the permissions an ordinary open() would give.
_UMASK = os.umask(0)
os.umask(_UMASK)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write a file atomically: a temporary file beside it, then a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_directory(path: str | Path) -> Iterator[Path]:
    """Build an output folder in a temporary sibling and move it into place only on success.

    On any error the temporary folder is removed and an existing `path` is left untouched.
    """
    path = Path(path).absolute()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.partial-", dir=path.parent))
    tmp.chmod(0o777 & ~_UMASK)
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    if path.exists():
        old = path.parent / f".{path.name}.old-{os.getpid()}"
        os.replace(path, old)
    os.replace(tmp, path)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
