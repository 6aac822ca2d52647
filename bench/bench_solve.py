"""Benchmark: the exact solve (slam.backend: `solve`, what `slamscope run` writes, and the app's resumable
`Solver`) on the 900-frame demo sequence and the 4,600-frame one, with the C library's malloc and with
jemalloc (which the slamscope command runs itself with where it is installed; SLAMSCOPE_JEMALLOC=0 keeps
the C library's), back to back, in the same run:

(i) the whole `slamscope run SEQ --out DIR` command as a user runs it (the front-end from the cache):
    wall and CPU seconds, and whether the two allocators wrote the same estimate.txt and landmarks.json;
(ii) in a process of each allocator: the full solve, the poses' marginals in it, and threshold changes
    (1.0 m -> t) as the app makes them (Solver: resumed from the last checkpoint before the first frame
    whose decisions change, or at once where none changes).

    .venv/bin/python bench/bench_solve.py [--frames 900,4600] [--thresholds 1.05,1.2,0.5,3.0] [--repeats 2]

The sequences are the ones bench/bench_pipeline.py simulates once into ~/.cache/slamscope/bench.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_dataset import machine, timed_command  # noqa: E402

JEMALLOC = "/usr/lib/x86_64-linux-gnu/libjemalloc.so.2"
ALLOCATORS = {"glibc malloc": {"SLAMSCOPE_JEMALLOC": "0"}, "jemalloc": {"LD_PRELOAD": JEMALLOC}}


def solver_figures(frames: int, thresholds: list[float], repeats: int) -> dict:
    """(ii), in this process (its allocator the caller's choice)."""
    from bench_pipeline import sequence

    from slam.backend.solve import solve
    from slam.backend.solver import Solver
    from slam.io.cache import default_cache_dir
    from slam.pipeline import RunSettings, frontend_for

    frontend = frontend_for(sequence(frames, seed=7 if frames == 900 else 1), RunSettings(), default_cache_dir())
    full = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        solution = solve(frontend)
        full.append(time.perf_counter() - t0)
    changes = []
    for t in thresholds:
        solver = Solver(frontend)
        solver.solve(1.0, pose_covariances=False)
        t0 = time.perf_counter()
        solver.solve(t, pose_covariances=False)
        shown = time.perf_counter() - t0
        t1 = time.perf_counter()
        solver.pose_covariances()
        changes.append({"threshold": t, "seconds": shown, "marginals_s": time.perf_counter() - t1,
                        "resumed_from": solver.last.resumed_from})
    t0 = time.perf_counter()
    Solver(frontend).solve(1.0, pose_covariances=True)
    first = time.perf_counter() - t0
    digest = hashlib.sha256(solution.trajectory.tobytes()).hexdigest()[:16]
    return {"full": full, "changes": changes, "first_solver": first, "digest": digest}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", default="900,4600")
    p.add_argument("--thresholds", default="1.05,1.2,0.5,3.0")
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--child", help=argparse.SUPPRESS)  # frames: (ii) in this process, as JSON
    args = p.parse_args()
    thresholds = [float(t) for t in args.thresholds.split(",")]
    if args.child:
        print(json.dumps(solver_figures(int(args.child), thresholds, args.repeats)))
        return
    print(machine())
    slamscope = str(Path(sys.executable).with_name("slamscope"))
    for frames in (int(f) for f in args.frames.split(",")):
        from bench_pipeline import sequence

        seq = sequence(frames, seed=7 if frames == 900 else 1).path
        print(f"{frames} frames ({seq}):")
        outputs = {}
        for name, env in ALLOCATORS.items():
            os.environ.update(env)
            out = Path(f"/tmp/bench-solve-{frames}-{name.split()[0]}")  # a run folder of its own, replaced by the next
            wall, user, system = timed_command([slamscope, "run", str(seq), "--out", str(out), "--quiet"])
            outputs[name] = [(out / f).read_bytes() for f in ("estimate.txt", "landmarks.json")]
            child = subprocess.run([sys.executable, __file__, "--child", str(frames), "--thresholds", args.thresholds,
                                    "--repeats", str(args.repeats)], capture_output=True, text=True, check=True)
            for k in env:
                os.environ.pop(k)
            f = json.loads(child.stdout.strip().splitlines()[-1])
            changes = "; ".join(f"-> {c['threshold']:g}: {c['seconds']:.2f} s (resumed at frame {c['resumed_from']}, "
                                f"marginals after {c['marginals_s']:.2f} s)" for c in f["changes"])
            print(f"  {name}: `slamscope run` {wall:.2f} s wall, {user + system:.2f} s CPU; full solve "
                  f"{min(f['full']):.2f} s (runs {', '.join(f'{x:.2f}' for x in f['full'])}), the app's first solve "
                  f"{f['first_solver']:.2f} s; threshold 1.0 {changes}; trajectory {f['digest']}; load "
                  f"{os.getloadavg()[0]:.1f}", flush=True)
        same = outputs["glibc malloc"] == outputs["jemalloc"]
        print(f"  the two allocators' estimate.txt and landmarks.json: {'identical' if same else 'DIFFERENT'}")


if __name__ == "__main__":
    main()
