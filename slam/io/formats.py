"""File formats in one place (like evo's file_interface): TUM trajectories and file lists, the
association of two lists of stamps, and JSON. Each writes what it is handed and computes nothing."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from slam.core.errors import InputError
from slam.core.trajectory import TumTrajectory


def data_lines(path: Path, text: str | None = None) -> Iterator[tuple[int, list[str]]]:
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


def check_increasing(path: Path, stamps: list[float], numbers: list[int]) -> None:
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
    for number, fields in data_lines(path, text):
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
    check_increasing(path, list(data[:, 0]), numbers)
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
    for number, fields in data_lines(path, text):
        if len(fields) < 2:
            raise InputError(f"{path}:{number}: expected 'timestamp filename', found {' '.join(fields)!r}")
        try:
            stamp = float(fields[0])
        except ValueError:
            stamp = math.nan
        if not math.isfinite(stamp):  # float() reads "nan" and "inf" too
            raise InputError(f"{path}:{number}: expected a timestamp, found {fields[0]!r}")
        stamps.append(stamp)
        names.append(fields[1])
        numbers.append(number)
    if not stamps:
        raise InputError(f"{path}: no entries; expected lines 'timestamp filename'")
    check_increasing(path, stamps, numbers)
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


def match_stamps(stamps_ref: np.ndarray, stamps_est: np.ndarray, max_diff: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """Indices (i_ref, i_est) of pairs of poses whose timestamps differ by at most max_diff.

    As evo: each pose of the shorter trajectory is matched to the nearest stamp of the longer.
    """
    second_longer = len(stamps_est) > len(stamps_ref)
    short, long_ = (stamps_ref, stamps_est) if second_longer else (stamps_est, stamps_ref)
    idx = np.clip(np.searchsorted(long_, short, side="right"), 0, len(long_) - 1)
    diff_ub = long_[idx] - short
    prev = np.clip(idx - 1, 0, len(long_) - 1)
    diff_lb = np.where(idx > 0, short - long_[prev], np.inf)
    take_ub = (diff_ub <= max_diff) & (diff_ub < diff_lb)
    take_lb = ~take_ub & (diff_lb <= max_diff) & (diff_lb <= diff_ub)
    in_range = (short >= long_[0] - max_diff) & (short <= long_[-1] + max_diff)
    keep = (take_ub | take_lb) & in_range
    i_short = np.nonzero(keep)[0]
    i_long = np.where(take_ub, idx, prev)[keep]
    return (i_short, i_long) if second_longer else (i_long, i_short)
