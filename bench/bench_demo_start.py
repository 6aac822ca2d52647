"""Benchmark: the first minute. From an empty cache, the time from starting the demo to its page
answering (HTTP 200 at http://127.0.0.1:PORT), to its first frames being steppable (goal 15 s), and to
the debugger being fully loaded: every frame simulated, through the front-end and solved (goal 60 s).

    .venv/bin/python bench/bench_demo_start.py [--frames 900] [--script] [--keep-cache]

Starts `slamscope app` on the built-in demo (with --script, `bash scripts/demo`, the set-up's checks
included: "on an installed machine") with SLAMSCOPE_CACHE set to a fresh empty folder, polls the
address every 0.1 s, reads the command's output for its lines, then stops it (SIGINT) and removes
the folder. Steppable is the line "slamscope app: steppable" (the viewer is up on the frames made so
far; with --browser, when a headless chromium has stepped from frame 0 to frame 1 in the page); a
slamscope from before the progressive start had the viewer up only when fully loaded. Fully loaded is
the line "slamscope app: ready"; a slamscope from before the page showed its preparation printed only
its address, once loaded, and that line stands for both.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "bench"))
from bench_dataset import machine  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def answers(url: str) -> bool:
    try:
        with urllib.request.urlopen(url, timeout=1.0) as r:
            return r.status == 200
    except (urllib.error.URLError, OSError):
        return False


def stepped_in_page(url: str, t0: float) -> float:
    """When a headless chromium, the page open, stepped from frame 0 to frame 1 (seconds from t0)."""
    import re

    from bench_app import CHROMIUM_ARGS  # (imported only here: the app's own imports are heavy)
    from playwright.sync_api import expect, sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.set_default_timeout(120_000)
        page.goto(url)
        status = page.locator("strong").filter(has_text=re.compile(r"^frame \d+ / \d+$")).first
        status.wait_for()
        page.get_by_role("button", name="next ▶").click()
        expect(status).to_have_text(re.compile(r"^frame 1 / \d+$"), timeout=120_000)
        at = time.perf_counter() - t0
        browser.close()
    return at


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=900, help="demo frames (default 900, the demo's own)")
    p.add_argument("--script", action="store_true", help="run `bash scripts/demo` (set-up checks included)")
    p.add_argument("--timeout", type=float, default=900.0, help="give up after this many seconds")
    p.add_argument("--with-weights", action="store_true", help="the empty cache given YOLOv3-tiny's weights (a "
                   "copy of ~/.cache/slamscope/weights, which the set-up fetches once on installing)")
    p.add_argument("--keep-cache", action="store_true", help="leave the cache folder (its path is printed)")
    p.add_argument("--browser", action="store_true", help="steppable when a headless chromium stepped a frame")
    args = p.parse_args()

    cache = Path(tempfile.mkdtemp(prefix="slamscope-bench-demo-"))
    if args.with_weights:
        shutil.copytree(Path.home() / ".cache" / "slamscope" / "weights", cache / "weights")
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    demo = ["--port", str(port), "--demo-frames", str(args.frames)]
    cmd = ["bash", "scripts/demo", *demo] if args.script else [sys.executable, "-m", "app.cli", "app", *demo]
    env = {**os.environ, "SLAMSCOPE_CACHE": str(cache), "PYTHONUNBUFFERED": "1"}
    lines: list[tuple[float, str]] = []
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append((time.perf_counter() - t0, line.rstrip()))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()

    def first(needle: str) -> tuple[float, str] | tuple[None, None]:
        return next(((t, line) for t, line in list(lines) if needle in line), (None, None))

    def loaded_at() -> float | None:
        """When the "ready" line came; from an older slamscope, which printed its address once loaded
        (and said nothing of a preparation), when the address came."""
        ready, _ = first("slamscope app: ready")
        if ready is not None:
            return ready
        address, line = first(f"open {url}")
        return address if address is not None and "prepar" not in line else None

    page, stepped = None, None
    try:
        while time.perf_counter() - t0 < args.timeout and proc.poll() is None:
            if page is None and answers(url):
                page = time.perf_counter() - t0
            if stepped is None and (first("slamscope app: steppable")[0] is not None or loaded_at() is not None):
                stepped = stepped_in_page(url, t0) if args.browser else None
            if page is not None and loaded_at() is not None:
                break
            time.sleep(0.1)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
        reader.join(5)
        if args.keep_cache:
            print(f"cache kept at {cache}")
        else:
            shutil.rmtree(cache, ignore_errors=True)

    loaded = loaded_at()
    steppable = first("slamscope app: steppable")[0] or loaded
    empty = "empty cache but the weights" if args.with_weights else "empty cache"
    print(f"command: {' '.join(cmd)}  ({empty}, {args.frames} demo frames; {machine()})")
    for t, line in lines:
        if "slamscope app" in line or "simulating" in line or "weights" in line:
            print(f"  {t:7.1f} s  {line[:200]}")
    print(f"page answers (HTTP 200):  {'n/a' if page is None else f'{page:.1f} s'}")
    print(f"first frames steppable:   {'n/a' if steppable is None else f'{steppable:.1f} s'} (goal 15 s)"
          + ("" if stepped is None else f"; a frame stepped in chromium at {stepped:.1f} s"))
    print(f"fully loaded:             {'n/a' if loaded is None else f'{loaded:.1f} s'} (goal 60 s)")
    if page is None or loaded is None:
        print("\n".join(line for _, line in lines[-15:]), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
