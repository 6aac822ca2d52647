"""Benchmark: the debugger on a 4,600-frame sequence (the length of TUM pioneer_slam), or on 900 (--frames 900).

(i) live tuning: from a change of a slider (set as a browser would, `viewer.gui.sliders[k].value = x`) to
    the exact solution (`slamscope run`'s at the new values) redrawn (goal: 1.5 s on 900 frames, 4 s on
    4,600), and to the preview redrawn where one shows first (goal: 0.3 s on 900); thresholds up and down
    (the solve resumes where the decisions part), one tried before (at once), and the noise scales (a full
    solve); beside each, the frame the solve resumed at and the poses' marginals added after the redraw;
(ii) stepping: frames drawn per second by `Viewer.show()`, and the RSS before and after 5,000 steps (goal:
    a sequence of 5,000 frames steps without memory growth);
(iii) A/B: with the solution pinned as B, the same slider change to the redraw, the A/B diff's own time,
    and stepping with B's ghost, column and curve drawn.

    .venv/bin/python bench/bench_app.py [--frames 4600] [--steps 5000] [--browser]

The sequence is the one bench/bench_pipeline.py simulates once into ~/.cache/slamscope/bench, and its front-end
comes from the cache, so only the first run of either benchmark is slow. With --browser a headless chromium
(/usr/bin/chromium) has the page open throughout, so every redraw is also sent to a client, and (i) also
reports when the page showed the new before/after table.
"""

from __future__ import annotations

import argparse
import socket
import sys
import time
from contextlib import ExitStack
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_dataset import machine  # noqa: E402
from bench_live import prepared  # noqa: E402
from bench_pipeline import sequence  # noqa: E402

from app.navigator import association_differences  # noqa: E402
from app.state import AppState  # noqa: E402
from app.viewer import serve  # noqa: E402
from slam.io.cache import default_cache_dir
from slam.pipeline import RunSettings

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"]


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 2**20


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait(condition, timeout: float = 120.0) -> float:
    """Poll `condition` every millisecond; the time it became true (perf_counter)."""
    deadline = time.perf_counter() + timeout
    while not condition():
        if time.perf_counter() > deadline:
            raise TimeoutError("no redraw")
        time.sleep(0.001)
    return time.perf_counter()


def open_page(stack: ExitStack, url: str):
    from playwright.sync_api import sync_playwright

    p = stack.enter_context(sync_playwright())
    browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
    stack.callback(browser.close)
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    page.goto(url)
    page.locator("strong", has_text="frame ").first.wait_for(timeout=120_000)
    return page


CHANGES = [("threshold", 0.5), ("threshold", 1.5), ("threshold", 0.8), ("threshold", 2.0), ("threshold", 3.0),
           ("threshold", 1.5), ("threshold", 1.0), ("odometry_noise", 2.0), ("measurement_noise", 0.5),
           ("odometry_noise", 1.0), ("measurement_noise", 1.0)]


def live_change(viewer, slider: str, value: float, page) -> str:
    """One slider change timed to the preview's redraw (if one shows) and the exact solution's, as a line."""
    state, drawn = viewer.state, []
    show = viewer.show

    def timed_show(frame: int, force: bool = False) -> None:  # each redraw, with what it drew
        show(frame, force)
        drawn.append((time.perf_counter(), state.exact, state.last_change))

    before = state.last_change
    viewer.show = timed_show
    try:
        start = time.perf_counter()
        viewer.gui.sliders[slider].value = value
        wait(lambda: any(exact and change is not before for _, exact, change in drawn), timeout=600)
    finally:
        viewer.show = show
    exact_at = next(t for t, exact, change in drawn if exact and change is not before)
    preview_at = next((t for t, exact, change in drawn if not exact and change is not None and not change.exact), None)
    change, run = state.last_change, state.solves.solver.last
    t0 = time.perf_counter()
    wait(lambda: state.solution.pose_covariances is not None, timeout=60)  # added by the worker after the redraw
    how = (f"solve resumed at frame {run.resumed_from} of {state.frames}" if run.solution is state.solution
           else "a solution kept from before")
    line = (f"  {slider.replace('_', ' ')} {value:g}: exact redrawn {exact_at - start:.3f} s"
            + (f" (preview redrawn {preview_at - start:.3f} s)" if preview_at is not None else " (no preview)")
            + f"; {how}; pose marginals after it {time.perf_counter() - t0:.2f} s more; "
            f"ATE {change.ate_before:.3f} -> {change.ate_after:.3f} m, {change.landmarks_after} landmarks")
    if page is not None:
        page.wait_for_function("(s) => document.body.innerText.includes(s)", arg=f"re-solved in {change.seconds:.2f} s",
                               timeout=120_000)
        line += f"; the page showed it after {time.perf_counter() - start:.3f} s"
    return line


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=4600)
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--browser", action="store_true", help="keep a headless chromium page open on the viewer")
    args = parser.parse_args()

    seq = sequence(args.frames, seed=7 if args.frames == 900 else 1)  # 900: the demo's sequence
    t0 = time.perf_counter()
    state = AppState(seq, RunSettings(), default_cache_dir())  # front-end from the cache, then the iSAM2 solve
    print(f"{state.frames} frames: app state (cached front-end + the exact solve) in {time.perf_counter() - t0:.1f} s")
    viewer = serve(state, "bench", "127.0.0.1", free_port())
    with ExitStack() as stack:
        stack.callback(viewer.close)
        page = open_page(stack, viewer.url) if args.browser else None
        if page is not None:
            print("a headless chromium page is open on the viewer")
        # The viewer began the pass that front-end changes re-run from (slam.live) as it opened; (ii)'s
        # memory is measured after it, as (i)'s latencies are, not beside it.
        prepared(state, "the viewer's pass for front-end changes, done")

        goal = "1.5 s" if state.frames <= 900 else "4 s" if state.frames <= 4600 else "none set"
        print(f"(i) live tuning: slider change -> exact solution redrawn (goal {goal}), preview redrawn first where shown"
              f"{' (goal 0.3 s)' if state.frames <= 900 else ''}; {machine()}")
        for slider, value in CHANGES:
            print(live_change(viewer, slider, value, page), flush=True)

        print(f"(ii) stepping: {args.steps} show() calls, frame after frame over the {state.frames} frames")
        n = state.frames
        for i in range(50):  # warm-up
            viewer.show(i % n, force=True)
        rss_before = rss_mb()
        start = time.perf_counter()
        marks = []
        for k in range(args.steps):
            viewer.show(k % n, force=True)
            if (k + 1) % 1000 == 0:
                marks.append(f"{k + 1}: {rss_mb():.0f} MB")
        took = time.perf_counter() - start
        rss_after = rss_mb()
        print(f"  {args.steps / took:.1f} frames/s ({1000 * took / args.steps:.1f} ms a frame)")
        print(f"  RSS {rss_before:.0f} MB before, {rss_after:.0f} MB after ({rss_after - rss_before:+.1f} MB); "
              f"along the way {', '.join(marks)}")

        print("(iii) A/B: the solution at 1.0 m pinned as B, A's threshold moved, stepping with B's ghost drawn")
        viewer.pin()
        for threshold in (0.5, 2.0):
            before = state.last_change
            start = time.perf_counter()
            viewer.gui.sliders["threshold"].value = threshold
            wait(lambda: state.exact and state.last_change is not before, timeout=600)  # noqa: B023
            drawn = time.perf_counter()
            t0 = time.perf_counter()
            diffs = association_differences(state.pinned.solution.records, state.solution.records)
            diff_s = time.perf_counter() - t0
            print(f"  threshold {threshold:.1f} m with B pinned: {drawn - start:.3f} s to the redraw (re-solve "
                  f"{state.last_change.seconds:.3f} s); the A/B diff over {state.frames} frames {1000 * diff_s:.0f} ms, "
                  f"{len(diffs)} frames differ")
        steps = min(args.steps, 2000)
        start = time.perf_counter()
        for k in range(steps):
            viewer.show(k % n, force=True)
        took = time.perf_counter() - start
        print(f"  stepping with B pinned: {steps / took:.1f} frames/s ({1000 * took / steps:.1f} ms a frame); "
              f"RSS {rss_mb():.0f} MB")


if __name__ == "__main__":
    main()
