"""File formats in one place (like evo's file_interface): TUM trajectories and file lists,
JSON, and atomic writes so that a crash never leaves a half-written file or folder."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import tempfile
from collections.abc import Callable, Iterable, Iterator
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
    except IsADirectoryError:
        raise InputError(f"{path}: expected a file, found a folder") from None
    except json.JSONDecodeError as e:
        raise InputError(f"{path}:{e.lineno}: not valid JSON ({e.msg})") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file; expected JSON") from None
    except RecursionError:
        raise InputError(f"{path}: not valid JSON (nested too deeply)") from None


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

# Every output folder slamscope writes carries this file, so that a later command recognises an
# earlier output of its own kind (the only thing besides nothing and an empty folder it may replace).
OUTPUT_MARKER = "slamscope-output.json"


@dataclass(frozen=True)
class OutputKind:
    """What a command writes: a folder (with OUTPUT_MARKER) or a single file with a recognisable start.

    `legacy` names the files that mark a folder written before the marker existed; `recognise`
    tells an earlier file output of this kind from anything else."""

    name: str
    what: str
    legacy: tuple[str, ...] = ()
    recognise: Callable[[Path], bool] | None = None
    is_file: bool = False


def _starts_with(prefix: bytes, *inside: bytes) -> Callable[[Path], bool]:
    def recognise(path: Path) -> bool:
        try:
            with path.open("rb") as f:
                head = f.read(4096)
        except OSError:
            return False
        return head.startswith(prefix) and all(s in head for s in inside)

    return recognise


CORRECTED_HEADER = "corrected by "
RERUN_APPLICATION_ID = "slamscope"
# An .rrd's first message holds its application id as a length-prefixed protobuf string.
_RERUN_ID_BYTES = b"\n" + bytes([len(RERUN_APPLICATION_ID)]) + RERUN_APPLICATION_ID.encode()
OUTPUT_KINDS: dict[str, OutputKind] = {k.name: k for k in (
    OutputKind("sequence", "a simulated sequence", ("simulation.json", "rgb.txt", "depth.txt")),
    OutputKind("run", "a run folder", ("settings.json", "metrics.json", "estimate.txt")),
    OutputKind("dataset", "a dataset", ("dataset.json",)),
    OutputKind("experiment", "an experiment", ("results.json", "table3.md")),
    OutputKind("search", "a search", ("search.json", "search.md")),
    OutputKind("scores", "a score table", ("scores.md", "scores.csv")),
    OutputKind("map", "a map export", ("map.json",)),
    # A rerun recording whose application id (in the first message) is slamscope's.
    OutputKind("recording", "a slamscope rerun recording", recognise=_starts_with(b"RRF2", _RERUN_ID_BYTES),
               is_file=True),
    OutputKind("corrected", "a corrected trajectory", recognise=_starts_with(f"# {CORRECTED_HEADER}".encode()),
               is_file=True),
    OutputKind("bag", "a ROS bag", is_file=True),  # bags are never replaced
)}

# Outputs moved into place by this process: an interrupt after that finds the work complete.
completed_outputs: list[Path] = []


def _files_under(folder: Path) -> set[str]:
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*") if not p.is_dir()}


def output_kind_of(path: Path) -> tuple[str | None, str | None]:
    """The kind of slamscope output folder `path` is (or None), and a file in it that slamscope did
    not write there (or None): a user's file added to an output is never replaced with it."""
    marker = path / OUTPUT_MARKER
    if marker.is_file():
        try:
            meta = json.loads(marker.read_text())
            kind, written = meta["output"], set(meta["files"])
        except (OSError, ValueError, KeyError, TypeError):
            return None, None
        if kind not in OUTPUT_KINDS:
            return None, None
        foreign = sorted(_files_under(path) - written - {OUTPUT_MARKER})
        return kind, foreign[0] if foreign else None
    for kind in OUTPUT_KINDS.values():
        if kind.legacy and all((path / name).exists() for name in kind.legacy):
            return kind.name, None
    return None, None


def _resolved(path: str | Path) -> Path:
    return Path(os.path.realpath(Path(path).expanduser()))


def check_output(path: str | Path, kind: str, inputs: Iterable[str | Path | None] = ()) -> None:
    """Refuse an output path that would replace what the command did not write, or touch an input.

    An output may replace nothing, an empty folder, or an earlier output of the same kind; and it
    may not be an input, hold one, or lie inside one."""
    out_kind = OUTPUT_KINDS[kind]
    given = Path(path)
    out = _resolved(given)
    for inp in inputs:
        if inp is None:
            continue
        source = _resolved(inp)
        if out == source:
            raise InputError(f"{given}: is the input {inp}; expected an output path of its own")
        if out in source.parents:
            raise InputError(f"{given}: holds the input {inp}; expected an output path outside it")
        if source in out.parents and source.is_dir():
            raise InputError(f"{given}: lies inside the input {inp}; expected an output path outside it")
    if given.is_symlink() and not given.exists():
        raise InputError(f"{given}: is a dangling link; expected a new path, an empty folder or {out_kind.what}")
    if not given.exists():
        parent = out.parent
        while not parent.exists():
            parent = parent.parent
        if not parent.is_dir():
            raise InputError(f"{given}: {parent} is a file, not a folder; expected an output path in a folder")
        return
    if out_kind.is_file:
        if given.is_dir():
            raise InputError(f"{given}: is a folder; expected a file path for {out_kind.what}")
        if out_kind.recognise is None or not out_kind.recognise(given):
            raise InputError(f"{given}: already exists and is not {out_kind.what} written by slamscope; "
                             "expected a new path (slamscope replaces only its own earlier output)")
        return
    if not given.is_dir():
        raise InputError(f"{given}: is a file; expected a folder path for {out_kind.what}")
    try:
        empty = not any(given.iterdir())
    except OSError as e:
        raise InputError(f"{given}: cannot be read ({e.strerror}); expected a new path or an empty folder") from None
    if empty:
        return
    found, foreign = output_kind_of(given)
    if found == kind and foreign is not None:
        raise InputError(f"{given}: is {out_kind.what} but also holds {foreign}, which slamscope did not write; "
                         "expected a new path (move that file out first)")
    if found != kind:
        what = "not slamscope's output" if found is None else f"{OUTPUT_KINDS[found].what}, not {out_kind.what}"
        raise InputError(f"{given}: already holds files ({what}); expected a new path, an empty folder or "
                         f"{out_kind.what} written by slamscope (slamscope replaces only its own earlier output)")


@contextlib.contextmanager
def _interrupts_deferred() -> Iterator[None]:
    """Hold SIGINT while an output is swapped into place: an interrupt lands before or after, never between."""
    blockable = hasattr(signal, "pthread_sigmask")
    if blockable:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        if blockable:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


def temporary_sibling(path: Path, kind: str = "partial") -> Path:
    """A new empty folder beside `path` (hidden, named after it) with the permissions an ordinary
    mkdir would give (mkdtemp's are owner-only); a folder that cannot be written is one InputError."""
    _writable_parent(path)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.{kind}-", dir=path.parent))
    except OSError as e:
        raise InputError(f"{path}: cannot write in {path.parent} ({e.strerror})") from None
    tmp.chmod(0o777 & ~_UMASK)
    return tmp


def _writable_parent(path: Path) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"{path}: cannot make its folder {path.parent} ({e.strerror})") from None


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write a file atomically: a temporary file beside it, then a rename."""
    path = Path(path)
    _writable_parent(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    except OSError as e:
        raise InputError(f"{path}: cannot write in {path.parent} ({e.strerror})") from None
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
def atomic_output_file(path: str | Path, kind: str, inputs: Iterable[str | Path | None] = ()) -> Iterator[Path]:
    """A user-facing output file: checked (see check_output), written to a temporary sibling that
    the caller fills, and renamed into place only on success."""
    inputs = list(inputs)
    check_output(path, kind, inputs)
    path = Path(path)
    _writable_parent(path)
    tmp = path.parent / f".{path.name}.partial-{os.getpid()}"
    try:
        tmp.touch()
    except OSError as e:
        raise InputError(f"{path}: cannot write in {path.parent} ({e.strerror})") from None
    try:
        yield tmp
        with _interrupts_deferred():
            check_output(path, kind, inputs)
            os.replace(tmp, path)
            completed_outputs.append(path)
    finally:
        tmp.unlink(missing_ok=True)


def write_output_text(path: str | Path, kind: str, text: str, inputs: Iterable[str | Path | None] = ()) -> None:
    with atomic_output_file(path, kind, inputs) as tmp:
        tmp.write_text(text)


@contextlib.contextmanager
def atomic_directory(path: str | Path, kind: str, inputs: Iterable[str | Path | None] = ()) -> Iterator[Path]:
    """Build an output folder in a temporary sibling and move it into place only on success.

    `path` may be new, an empty folder, or an earlier output of the same `kind` (check_output);
    on any error the temporary folder is removed and an existing `path` is left untouched."""
    inputs = list(inputs)
    check_output(path, kind, inputs)
    path = Path(path).absolute()
    tmp = temporary_sibling(path)
    try:
        yield tmp
        marker = {"kind": "slamscope-output", "output": kind, "schema": 1, "files": sorted(_files_under(tmp))}
        (tmp / OUTPUT_MARKER).write_text(json.dumps(marker) + "\n")
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    with _interrupts_deferred():
        try:
            check_output(path, kind, inputs)  # again: something may have appeared there meanwhile
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        old = None
        if path.exists():
            old = path.parent / f".{path.name}.old-{os.getpid()}"
            os.replace(path, old)
        os.replace(tmp, path)
        completed_outputs.append(path)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
