"""The safe writer: an output never replaces what slamscope did not write, never an input, and is
moved into place only when complete (a temporary sibling, then a rename). Each kind of output is
registered by the module that writes it (`register_output`)."""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import tempfile
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from slam.core.errors import InputError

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


def starts_with(prefix: bytes, *inside: bytes) -> Callable[[Path], bool]:
    """A file output's recogniser: its first 4 KB start with `prefix` and hold each of `inside`."""

    def recognise(path: Path) -> bool:
        try:
            with path.open("rb") as f:
                head = f.read(4096)
        except OSError:
            return False
        return head.startswith(prefix) and all(s in head for s in inside)

    return recognise


# Each kind is registered by the module that writes it (register_output), so that this writer knows
# none of them: a folder of an unregistered kind is still told apart by its marker's name.
OUTPUT_KINDS: dict[str, OutputKind] = {}


def register_output(kind: OutputKind) -> OutputKind:
    """Make `kind` known to the checks (its module does this once, at import); returns it, to be passed
    to check_output and the atomic writers."""
    OUTPUT_KINDS.setdefault(kind.name, kind)
    return OUTPUT_KINDS[kind.name]


def _what(name: str) -> str:
    kind = OUTPUT_KINDS.get(name)
    return kind.what if kind is not None else f"a slamscope {name} output"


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
        if not isinstance(kind, str) or not kind:
            return None, None
        foreign = sorted(f for f in _files_under(path) - written - {OUTPUT_MARKER} if not _own_file(path / f))
        return kind, foreign[0] if foreign else None
    for kind in list(OUTPUT_KINDS.values()):
        if kind.legacy and all((path / name).exists() for name in kind.legacy):
            return kind.name, None
    return None, None


def _own_file(path: Path) -> bool:
    """A file slamscope wrote as an output of its own (e.g. a corrected.txt that `correct` put in a run
    folder): recognised by its kind's start."""
    return any(k.is_file and k.recognise is not None and k.recognise(path) for k in list(OUTPUT_KINDS.values()))


def _resolved(path: str | Path) -> Path:
    return Path(os.path.realpath(Path(path).expanduser()))


def check_output(path: str | Path, kind: OutputKind, inputs: Iterable[str | Path | None] = ()) -> None:
    """Refuse an output path that would replace what the command did not write, or touch an input.

    An output may replace nothing, an empty folder, or an earlier output of the same kind; and it
    may not be an input, hold one, or lie inside one."""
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
        raise InputError(f"{given}: is a dangling link; expected a new path, an empty folder or {kind.what}")
    if given.exists() and os.path.ismount(out):
        raise InputError(f"{given}: is a mount point, which cannot be replaced; expected a new path inside it "
                         f"(e.g. {given / 'out'})")
    if not given.exists():
        parent = out.parent
        while not parent.exists():
            parent = parent.parent
        if not parent.is_dir():
            raise InputError(f"{given}: {parent} is a file, not a folder; expected an output path in a folder")
        return
    if kind.is_file:
        if given.is_dir():
            raise InputError(f"{given}: is a folder; expected a file path for {kind.what}")
        if kind.recognise is None:
            raise InputError(f"{given}: already exists; slamscope never replaces {kind.what}, even one it wrote; "
                             "expected a new path")
        if not kind.recognise(given):
            raise InputError(f"{given}: already exists and is not {kind.what} written by slamscope; "
                             "expected a new path (slamscope replaces only its own earlier output)")
        return
    if not given.is_dir():
        raise InputError(f"{given}: is a file; expected a folder path for {kind.what}")
    try:
        empty = not any(given.iterdir())
    except OSError as e:
        raise InputError(f"{given}: cannot be read ({e.strerror}); expected a new path or an empty folder") from None
    if empty:
        return
    found, foreign = output_kind_of(given)
    if found == kind.name and foreign is not None:
        raise InputError(f"{given}: is {kind.what} but also holds {foreign}, which slamscope did not write; "
                         "expected a new path (move that file out first)")
    if found != kind.name:
        what = "not slamscope's output" if found is None else f"{_what(found)}, not {kind.what}"
        raise InputError(f"{given}: already holds files ({what}); expected a new path, an empty folder or "
                         f"{kind.what} written by slamscope (slamscope replaces only its own earlier output)")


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


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True  # another user's process (or not a pid at all): not ours to judge
    return True


def clean_stale(path: Path) -> None:
    """What a process that died while writing `path` left beside it (a SIGKILL gives it no chance to
    clean up): its `.NAME.partial-PID-*` temporaries are removed, and a `.NAME.old-PID` (the earlier
    output, moved aside for the swap) is put back where `path` is missing, else removed."""
    prefix = f".{path.name}."
    try:
        siblings = [e for e in path.parent.iterdir() if e.name.startswith(prefix)]
    except OSError:
        return
    for entry in siblings:
        found = re.fullmatch(r"(partial|old)-(\d+)(-.*)?", entry.name[len(prefix):])
        if found is None or int(found[2]) == os.getpid() or _alive(int(found[2])):
            continue
        with contextlib.suppress(OSError):
            if found[1] == "old" and not os.path.lexists(path):
                os.replace(entry, path)
            elif entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()


def _partial_prefix(path: Path, kind: str = "partial") -> str:
    """A temporary sibling's name: hidden, after `path`, with this process's id (clean_stale reads it)."""
    return f".{path.name}.{kind}-{os.getpid()}-"


def write_error(error: BaseException, path: Path) -> BaseException:
    """An OSError met while writing `path` (a full disk, a folder gone) as one InputError naming `path`,
    not the temporary file it struck; anything else as it was."""
    if not isinstance(error, OSError):
        return error
    return InputError(f"{path}: cannot be written ({error.strerror or error}); nothing was written there")


def temporary_sibling(path: Path, kind: str = "partial") -> Path:
    """A new empty folder beside `path` (hidden, named after it) with the permissions an ordinary
    mkdir would give (mkdtemp's are owner-only); a folder that cannot be written is one InputError."""
    _writable_parent(path)
    clean_stale(path)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=_partial_prefix(path, kind), dir=path.parent))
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
    clean_stale(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=_partial_prefix(path), dir=path.parent)
    except OSError as e:
        raise InputError(f"{path}: cannot write in {path.parent} ({e.strerror})") from None
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise write_error(e, path) from None


@contextlib.contextmanager
def atomic_output_file(path: str | Path, kind: OutputKind, inputs: Iterable[str | Path | None] = ()) -> Iterator[Path]:
    """A user-facing output file: checked (see check_output), written to a temporary sibling that
    the caller fills, and renamed into place only on success."""
    inputs = list(inputs)
    check_output(path, kind, inputs)
    path = _resolved(path)  # a link to an earlier output: that output is replaced, the link stays
    _writable_parent(path)
    clean_stale(path)
    tmp = path.parent / f"{_partial_prefix(path)}file"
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
    except OSError as e:
        raise write_error(e, path) from None
    finally:
        tmp.unlink(missing_ok=True)


def write_output_text(path: str | Path, kind: OutputKind, text: str, inputs: Iterable[str | Path | None] = ()) -> None:
    with atomic_output_file(path, kind, inputs) as tmp:
        tmp.write_text(text)


@contextlib.contextmanager
def atomic_directory(path: str | Path, kind: OutputKind, inputs: Iterable[str | Path | None] = ()) -> Iterator[Path]:
    """Build an output folder in a temporary sibling and move it into place only on success.

    `path` may be new, an empty folder, or an earlier output of the same `kind` (check_output);
    on any error the temporary folder is removed and an existing `path` is left untouched."""
    inputs = list(inputs)
    check_output(path, kind, inputs)
    path = _resolved(path)  # a link to an earlier output or an empty folder: that is replaced, the link stays
    tmp = temporary_sibling(path)
    try:
        yield tmp
        marker = {"kind": "slamscope-output", "output": kind.name, "schema": 1, "files": sorted(_files_under(tmp))}
        (tmp / OUTPUT_MARKER).write_text(json.dumps(marker) + "\n")
    except BaseException as e:
        shutil.rmtree(tmp, ignore_errors=True)
        raise write_error(e, path) from None
    with _interrupts_deferred():
        try:
            check_output(path, kind, inputs)  # again: something may have appeared there meanwhile
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        old = None
        if path.exists():
            old = path.parent / f".{path.name}.old-{os.getpid()}"
            os.replace(path, old)  # a mount point refuses (EBUSY): check_output refused it already
        os.replace(tmp, path)
        completed_outputs.append(path)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
