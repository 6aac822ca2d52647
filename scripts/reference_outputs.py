"""Reference outputs of every command, to show that a change of the code's layout changes no result.

    python scripts/reference_outputs.py make OUT [--tum-data DIR]   # every command into OUT, OUT/manifest.json
    python scripts/reference_outputs.py compare A B   # the files whose content differs between two manifests

Each command runs as a user runs it (`python -m app.cli ...`) on small inputs made here: a simulated
sequence (default and --preset paper), a run of each, evaluate, a dataset, an experiment, score,
correct (a TUM estimate and a run folder), export-map, export-rerun, to-bag; and the app's state at
a few live values, a session saved from it. A file's digest is that of its bytes, except where the
bytes hold a wall clock or a random id: JSON loses its timing keys, .npz is digested array by
array (zip headers carry the write time), .rrd by its logged data (rerun's chunks carry log times
and ids), and a session's timestamps are left out. Two makes from the same code give the same
manifest (checked by making twice), so any difference is the change's.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# Keys whose values are wall-clock figures (timing in metrics.json, training and scoring times).
CLOCK_KEYS = {"timing", "seconds", "elapsed_s", "wall_s", "train_seconds", "minutes_used", "time_s", "duration_s",
              "frontend_s", "backend_s", "training_seconds", "time_total_s", "created", "saved_at", "date"}


def _slamscope(*args: str, cwd: Path) -> str:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "SLAMSCOPE_CACHE": str(cwd / "cache")}
    done = subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=cwd, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"slamscope {' '.join(args)} failed ({done.returncode}):\n{done.stderr[-3000:]}")
    return done.stdout


def _strip_clock(value: object) -> object:
    if isinstance(value, dict):
        return {k: _strip_clock(v) for k, v in value.items() if k not in CLOCK_KEYS}
    if isinstance(value, list):
        return [_strip_clock(v) for v in value]
    return value


def _digest_npz(path: Path) -> str:
    import numpy as np

    h = hashlib.sha256()
    with np.load(path, allow_pickle=False) as z:
        for name in sorted(z.files):
            a = z[name]
            h.update(name.encode() + str(a.dtype).encode() + str(a.shape).encode() + a.tobytes())
    return h.hexdigest()


def _digest(path: Path) -> str:
    if path.suffix == ".npz":
        return _digest_npz(path)
    if path.suffix == ".rrd":
        return "rrd"  # compared by `rerun rrd compare` (its chunks carry log times and random ids)
    data = path.read_bytes()
    if path.suffix == ".json":
        try:
            parsed = json.loads(data)
        except ValueError:
            pass
        else:
            data = json.dumps(_strip_clock(parsed), sort_keys=True).encode()
    return hashlib.sha256(data).hexdigest()


def make(out: Path, tum_data: Path | None = None) -> None:
    """Every command into `out`; with `tum_data` (a folder of TUM ground truths and RGBD-SLAM estimates,
    e.g. freiburg2_pioneer_360's) evaluate on a real estimate too."""
    out = out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    gt = tum_data.resolve() if tum_data is not None else None
    c = lambda *a: _slamscope(*a, cwd=out)  # noqa: E731
    c("simulate", "--world", "paper-room", "--trajectory", "loop", "--seed", "3", "--frames", "120", "--out", "seq")
    c("simulate", "--world", "paper-room", "--trajectory", "loop", "--seed", "4", "--frames", "120", "--preset",
      "paper", "--out", "seq-paper")
    c("run", "seq", "--out", "run", "--quiet")
    c("run", "seq", "--out", "run-3m", "--assoc-threshold", "3.0", "--quiet")
    c("run", "seq", "--out", "run-maha", "--mahalanobis", "--quiet")
    c("run", "seq-paper", "--out", "run-paper", "--preset", "paper", "--quiet")
    (out / "evaluate.txt").write_text(c("evaluate", "run/groundtruth.txt", "run/estimate.txt", "--align", "se2", "--json"))
    c("correct", "run-paper", "--out", "corrected-run.txt")
    c("correct", "run/estimate.txt", "--model", "pioneer", "--out", "corrected-tum.txt")
    c("export-map", "run", "--trajectory", "estimate", "--out", "map", "--every", "20", "--quiet")
    c("export-map", "run-paper", "--trajectory", "corrected", "--out", "map-corrected", "--every", "20", "--quiet")
    c("export-rerun", "run", "--out", "run.rrd", "--every", "10", "--quiet")
    c("to-bag", "seq", "seq.bag")
    c("dataset", "--world", "paper-room", "--count", "3", "--frames", "90", "--seed", "11", "--workers", "1",
      "--out", "dataset")
    c("experiment", "dataset", "--out", "experiment", "--methods", "stacked-stream,shallow,svr", "--epochs", "2",
      "--test", "paper-room-loop-seed13")
    c("score", "dataset", "--model", f"pioneer={ROOT / 'model/shipped/pioneer.pt'}", "--out", "scores")
    if gt is not None:
        est, truth = gt / "freiburg2_pioneer_360-rgbdslam.txt", gt / "rgbd_dataset_freiburg2_pioneer_360-groundtruth.txt"
        if est.exists() and truth.exists():
            (out / "evaluate-tum.txt").write_text(c("evaluate", str(truth), str(est), "--align", "se3", "--json"))
    _app_states(out)
    manifest = {}
    for p in sorted(out.rglob("*")):
        rel = p.relative_to(out).as_posix()
        if p.is_dir() or rel.startswith("cache/") or rel == "manifest.json" or "/." in f"/{rel}":
            continue
        manifest[rel] = _digest(p)
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    print(f"{len(manifest)} files in {out / 'manifest.json'}")


def _app_states(out: Path) -> None:
    """The app's settled solution at a few live values, and a session saved from it (in a child process,
    so that the cache and the threads are its own)."""
    code = r"""
import json, sys
from pathlib import Path
import numpy as np
from app.state import AppState
from app.session import session_of, write_session
out = Path(sys.argv[1])
state = AppState.open(out / "seq", cache_dir=out / "cache")
rows = {}
for threshold, odo, meas in ((1.0, 1.0, 1.0), (0.3, 1.0, 1.0), (2.5, 1.0, 1.0), (1.0, 2.0, 0.5)):
    t = state.tuning
    t = type(t)(**{**t.__dict__, "threshold": threshold, "odometry_noise": odo, "measurement_noise": meas})
    state.retune(t)
    s = state.solution
    rows[f"{threshold}/{odo}/{meas}"] = {
        "trajectory": np.round(s.trajectory, 9).tolist(), "landmarks": len(s.landmarks),
        "associations": [[(a.observation, a.landmark, a.new) for a in r.associations] for r in s.records]}
(out / "app-states.json").write_text(json.dumps(rows, sort_keys=True))
write_session(session_of(state, "seq", {}), out / "session.json")
"""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "SLAMSCOPE_CACHE": str(out / "cache")}
    done = subprocess.run([sys.executable, "-c", code, str(out)], cwd=ROOT, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"the app's states failed:\n{done.stderr[-3000:]}")


def _same_recording(a: Path, b: Path) -> bool:
    """`rerun rrd compare`: the same data logged (log times and ids aside)."""
    rerun = Path(sys.executable).parent / "rerun"
    return subprocess.run([str(rerun), "rrd", "compare", "--unordered", str(a), str(b)], capture_output=True).returncode == 0


def compare(a: Path, b: Path) -> int:
    left, right = (json.loads((p / "manifest.json").read_text()) for p in (a, b))
    differ = sorted(k for k in left.keys() & right.keys() if left[k] != right[k]
                    or (left[k] == "rrd" and not _same_recording(a / k, b / k)))
    only = sorted(left.keys() ^ right.keys())
    for k in differ:
        print(f"differs: {k}")
    for k in only:
        print(f"only in {'A' if k in left else 'B'}: {k}")
    same = len(left.keys() & right.keys()) - len(differ)
    print(f"{same} identical, {len(differ)} differ, {len(only)} in one only")
    return 1 if differ or only else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="what", required=True)
    mk = sub.add_parser("make")
    mk.add_argument("out", type=Path)
    mk.add_argument("--tum-data", type=Path, help="a folder holding freiburg2_pioneer_360-rgbdslam.txt and its "
                    "ground truth: evaluate on that real estimate too")
    cmp = sub.add_parser("compare")
    cmp.add_argument("a", type=Path)
    cmp.add_argument("b", type=Path)
    args = parser.parse_args()
    if args.what == "make":
        if args.tum_data is not None and not args.tum_data.is_dir():
            parser.error(f"--tum-data {args.tum_data}: no such folder")
        make(args.out, args.tum_data)
        return 0
    return compare(args.a, args.b)


if __name__ == "__main__":
    raise SystemExit(main())
