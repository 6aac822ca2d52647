"""Benchmark: the whole `slamscope run` command as a user runs it, on a 600-frame simulated sequence:
reading and decoding the PNGs, the front-end, iSAM2, and writing the run folder (goal >= 60 fps, stretch 120).

    .venv/bin/python bench/bench_run.py [--frames 600] [--repeat 3] [--before DIR]

Each run is `slamscope run SEQ --out OUT --quiet --no-cache` in a subprocess. Its start-up (the
interpreter and the imports a run makes, timed as `slamscope --help` after importing slam.run, in the
same benchmark run) is taken off, so the figure is frames per second of the work itself. Rows are
measured in turn, `--repeat` times each, and the median is shown; the machine may be busy, so each row
also gives user + sys CPU seconds per frame (getrusage of the children), which load changes less.

`--before DIR` adds rows for another checkout of slamscope (e.g. `git worktree add /tmp/old HEAD`), run
with this virtualenv's Python, and checks that both wrote the same outputs (metrics.json without its
timing, and every other file byte for byte). `SLAMSCOPE_PREFETCH=0` (frames decoded on the main thread
only) is a row of its own. The sequence is simulated once into ~/.cache/slamscope/bench.
"""

from __future__ import annotations

import argparse
import filecmp
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_pipeline import sequence  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
ENTRY = "import sys; from app.cli import main; sys.exit(main())"  # what the `slamscope` script runs
STARTUP = "import slam.run; from app.cli import main; main(['--help'])"


def timed(code: str, args: list[str], tree: Path, env: dict[str, str]) -> tuple[float, float]:
    """Wall seconds and user + sys CPU seconds of `python -c code args` with `tree` first on the path."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", code, *args], check=True, stdout=subprocess.DEVNULL, cwd=tree,
                   env={**os.environ, "PYTHONPATH": str(tree), **env})
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def same_outputs(a: Path, b: Path) -> list[str]:
    """The files in which two run folders differ (metrics.json compared without its timing)."""
    names = sorted({p.relative_to(root) for root in (a, b) for p in root.rglob("*") if p.is_file()})
    differ = []
    for name in names:
        x, y = a / name, b / name
        if not (x.exists() and y.exists()):
            differ.append(str(name))
        elif name.name == "metrics.json":
            mx, my = (json.loads(p.read_text()) for p in (x, y))
            mx.pop("timing"), my.pop("timing")
            if mx != my:
                differ.append(str(name))
        elif not filecmp.cmp(x, y, shallow=False):
            differ.append(str(name))
    return differ


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--before", type=Path, help="another slamscope checkout to compare with (its tree root)")
    args = parser.parse_args()

    seq = sequence(args.frames, seed=7).path
    rows: dict[str, tuple[Path, dict[str, str]]] = {"this tree": (ROOT, {}),
                                                    "this tree, SLAMSCOPE_PREFETCH=0": (ROOT, {"SLAMSCOPE_PREFETCH": "0"})}
    if args.before:
        rows = {f"before ({args.before})": (args.before.resolve(), {}), **rows}
    work = Path(tempfile.mkdtemp(prefix="bench-run-"))
    try:
        startup = {name: [] for name in rows}
        runs = {name: [] for name in rows}
        for k in range(args.repeat):
            for name, (tree, env) in rows.items():
                startup[name].append(timed(STARTUP, [], tree, env))
                out = work / f"{list(rows).index(name)}-{k}"
                runs[name].append(timed(ENTRY, ["run", str(seq), "--out", str(out), "--quiet", "--no-cache"], tree, env))
        print(f"slamscope run on {args.frames} frames ({seq}), median of {args.repeat}, start-up taken off:")
        for name in rows:
            wall0 = statistics.median(w for w, _ in startup[name])
            cpu0 = statistics.median(c for _, c in startup[name])
            wall = statistics.median(w for w, _ in runs[name])
            cpu = statistics.median(c for _, c in runs[name])
            print(f"  {name}: {args.frames / (wall - wall0):.1f} fps (wall {wall:.2f} s - start-up {wall0:.2f} s); "
                  f"CPU (user + sys) {1000 * (cpu - cpu0) / args.frames:.2f} ms a frame")
        if args.before:
            differ = same_outputs(work / "0-0", work / "1-0")
            print("  outputs before and after: " + ("identical" if not differ else f"DIFFER in {', '.join(differ)}"))
        differ = same_outputs(work / f"{len(rows) - 2}-0", work / f"{len(rows) - 1}-0")
        print("  outputs with and without prefetching: " + ("identical" if not differ else f"DIFFER in {', '.join(differ)}"))
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
