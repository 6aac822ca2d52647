"""Benchmark: what a page shows while the debugger plays, in a real headless chromium (Playwright), and
what limits it (issue 18 §2).

    .venv/bin/python bench/bench_playback.py [--frames 900] [--speeds 15,30,60] [--seconds 10]

On the built-in demo (made once into ~/.cache/slamscope/demo, as `slamscope app` makes it):

(i) the server's own cost of a frame: `Viewer.show()` frame after frame, wall and CPU (the whole
    process: decoding, encoding, scene messages, the websocket's thread), with the frame's images
    decoded in the call, and decoded ahead as playback and stepping have them (the next frame's
    decoded on the reader's thread while this one is drawn; where the viewer has no reader, an older
    checkout, the call decodes them), with no page open and with one; and a redraw of the frame
    after a change that is not a step (a landmark selected, a layer turned on);
(ii) playback in the page: for each speed the player is set to, played from frame 0 for `--seconds`,
    the distinct frames the page drew a second, counted in the page itself on every animation frame
    (the status line's frame number, the RGB image's loaded source, the camera node in the page's
    scene tree), the frames the server showed, how far the frame number went against real time
    (speed x seconds), the rate the player says it reached, and the page's animation-frame rate;
(iii) what limits it: the same at the highest speed with the 3-D layers off (images and panels only),
    and the page's animation-frame rate with the scene drawn and nothing playing (software WebGL:
    swiftshader, as the tests use).

The machine's load is printed beside the figures. Works on older checkouts too (the player's own
rate is then "n/a").
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import sys
import time
from contextlib import ExitStack
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_dataset import machine  # noqa: E402

from app.demo import demo_sequence  # noqa: E402
from app.state import AppState  # noqa: E402
from app.viewer import serve  # noqa: E402

CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--use-gl=swiftshader",
    "--enable-unsafe-swiftshader",
]

# Runs in the page: on every animation frame, what it shows (the frame number of the status line, the
# RGB image's source once loaded, the camera node's position in the scene tree); a change is a new frame.
SAMPLER = """() => {
    const pb = window.__pb = {ticks: 0, frames: [], images: 0, cams: 0, lastImg: null, lastCam: null, lastFrame: null,
                              t0: performance.now()};
    const re = /^frame (\\d+) \\/ \\d+$/;
    const img = () => document.evaluate("//p[normalize-space()='RGB + detections']/following-sibling::div//img",
                                        document, null, XPathResult.FIRST_ORDERED_NODE_TYPE, null).singleNodeValue;
    function tick(now) {
        pb.ticks += 1;
        for (const s of document.getElementsByTagName('strong')) {
            const m = re.exec(s.textContent.trim());
            if (m) { const f = +m[1]; if (f !== pb.lastFrame) { pb.frames.push([now, f]); pb.lastFrame = f; } break; }
        }
        const i = img();
        if (i && i.complete && i.naturalWidth > 0 && i.src !== pb.lastImg) { pb.images += 1; pb.lastImg = i.src; }
        const cam = window.__viserSceneTree?.getState()['/frame/camera'];
        const p = cam ? JSON.stringify([cam.message.props.position, cam.message.props.wxyz]) : null;
        if (p !== pb.lastCam) { pb.cams += 1; pb.lastCam = p; }
        requestAnimationFrame(tick);
    }
    requestAnimationFrame(tick);
}"""

RESET = "() => { const pb = window.__pb; pb.ticks = 0; pb.frames = []; pb.images = 0; pb.cams = 0; pb.t0 = performance.now(); }"
READ = (
    "() => { const pb = window.__pb; return {ticks: pb.ticks, frames: pb.frames, images: pb.images, cams: pb.cams, "
    "ms: performance.now() - pb.t0}; }"
)
SCENE_LAYERS = (
    "odometry",
    "estimate",
    "corrected",
    "corrections",
    "ground_truth",
    "point_cloud",
    "clusters",
    "landmarks",
    "ellipses",
    "rays",
    "true_objects",
    "camera",
    "pinned",
    "corrected_map",
)


def load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Timed:
    """Viewer.show wrapped: the wall time of each call that drew (the server's cost of a frame)."""

    def __init__(self, viewer) -> None:
        self.viewer, self.calls = viewer, []
        inner = viewer.show

        def show(frame: int, force: bool = False) -> None:
            t0 = time.perf_counter()
            redraws = viewer.redraws
            inner(frame, force)
            if viewer.redraws > redraws:
                self.calls.append(time.perf_counter() - t0)

        viewer.show = show


def server_cost(viewer, n: int, start: int, ahead: bool = False) -> str:
    """show() over n frames: its mean and 90th-percentile wall time, and the whole process's CPU a frame.
    `ahead`: each frame's images asked for while the one before is on its way (a 20 ms pause between
    frames, as at a playback speed of 30-50 frames/s, lets the reader decode them)."""
    reader = getattr(viewer, "reader", None)
    for i in range(10):
        viewer.show(start + i, force=True)
    calls, cpu = [], time.process_time()
    for i in range(start + 10, start + 10 + n):
        if ahead and reader is not None:
            reader.ahead(i)
            time.sleep(0.02)
        t0 = time.perf_counter()
        viewer.show(i)
        calls.append(time.perf_counter() - t0)
    cpu = time.process_time() - cpu
    calls.sort()
    return (
        f"show() {1000 * statistics.mean(calls):.1f} ms a frame (p90 {1000 * calls[int(0.9 * n)]:.1f}), "
        f"{1000 * cpu / n:.1f} ms CPU a frame (the whole process)"
    )


def redraw_cost(viewer, n: int = 40) -> str:
    """The frame redrawn after a change that is not a step: a landmark selected and let go, a layer
    turned off and on (where the viewer has them)."""
    out = []
    landmarks = [lm.id for lm in viewer.state.solution.landmarks]
    if hasattr(viewer, "select_landmark") and landmarks:
        t0 = time.perf_counter()
        for k in range(n):
            viewer.select_landmark(landmarks[k % len(landmarks)] if k % 2 == 0 else None)
        out.append(f"a landmark selected or let go {1000 * (time.perf_counter() - t0) / n:.1f} ms")
    t0 = time.perf_counter()
    for k in range(n):
        viewer.set_layer("clusters", k % 2 == 1)
    out.append(f"a layer turned off or on {1000 * (time.perf_counter() - t0) / n:.1f} ms")
    return ", ".join(out)


class Socket:
    """The page's websocket as Playwright sees it: each message the page received, when, and its size."""

    def __init__(self, page) -> None:
        self.got: list[tuple[float, int]] = []
        page.on("websocket", lambda ws: ws.on("framereceived", self._frame))

    def _frame(self, payload) -> None:
        self.got.append((time.perf_counter(), len(payload) if payload else 0))

    def rate(self, since: float, until: float) -> tuple[float, float]:
        """Messages a second and MB a second between two times."""
        inside = [n for t, n in self.got if since <= t <= until]
        return len(inside) / (until - since), sum(inside) / 1e6 / (until - since)


def play(viewer, page, timed: Timed, speed: int, seconds: float, socket: Socket) -> dict:
    gui = viewer.gui
    gui.play.value = False
    time.sleep(0.3)
    viewer.show(0)
    time.sleep(1.0)
    gui.speed.value = speed
    page.evaluate(RESET)
    timed.calls.clear()
    redraws, t0 = viewer.redraws, time.perf_counter()
    gui.play.value = True
    time.sleep(seconds)
    gui.play.value = False
    took = time.perf_counter() - t0
    messages, megabytes = socket.rate(t0, t0 + took)
    reached = getattr(viewer.player, "rate", None)  # the player's own figure, where it has one
    server_frames, last = viewer.redraws - redraws, viewer.state.frame
    time.sleep(0.5)
    got = page.evaluate(READ)
    shown = [f for t, f in got["frames"] if t - got["frames"][0][0] <= 1000 * seconds] if got["frames"] else []
    return {
        "speed": speed,
        "seconds": took,
        "server": server_frames / took,
        "advanced": last / took,
        "page": len(set(shown)) / seconds,
        "images": got["images"] / seconds,
        "cams": got["cams"] / seconds,
        "raf": 1000 * got["ticks"] / got["ms"],
        "reached": reached,
        "messages": messages,
        "mb": megabytes,
        "show_ms": 1000 * statistics.mean(timed.calls) if timed.calls else float("nan"),
        "show_p90": 1000 * sorted(timed.calls)[int(0.9 * len(timed.calls))] if timed.calls else float("nan"),
    }


def line(r: dict) -> str:
    reached = "n/a" if r["reached"] is None else f"{r['reached'].shown:.1f}"
    return (
        f"  speed {r['speed']:>2}: page drew {r['page']:5.1f} distinct frames/s (RGB images {r['images']:.1f}/s, "
        f"3-D camera {r['cams']:.1f}/s); server showed {r['server']:.1f}/s, show() {r['show_ms']:.1f} ms "
        f"(p90 {r['show_p90']:.1f}); frame number moved {r['advanced']:.1f}/s; player reports {reached}; "
        f"websocket {r['messages']:.1f} messages/s, {r['mb']:.2f} MB/s; page animation frames {r['raf']:.0f}/s; "
        f"load {load()}"
    )


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=900)
    parser.add_argument("--speeds", default="15,30,60")
    parser.add_argument("--seconds", type=float, default=10.0)
    args = parser.parse_args()
    speeds = [int(s) for s in args.speeds.split(",")]

    state = AppState.open(demo_sequence(args.frames, 7))
    viewer = serve(state, {"demo": {"frames": args.frames, "seed": 7}}, "127.0.0.1", free_port())
    state.live_frontend().prepare()  # the pass the viewer begins as it opens, done before anything is timed
    print(f"the demo, {state.frames} frames, 640 x 480; {machine()}")
    with ExitStack() as stack:
        stack.callback(viewer.close)
        print("(i) the server's cost of a frame, no page open")
        print(f"  images decoded in the call: {server_cost(viewer, 200, 100)}; load {load()}")
        print(f"  images decoded ahead:       {server_cost(viewer, 200, 320, ahead=True)}; load {load()}")
        print(f"  a redraw: {redraw_cost(viewer)}; load {load()}")
        from playwright.sync_api import sync_playwright

        p = stack.enter_context(sync_playwright())
        browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS)
        stack.callback(browser.close)
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        socket = Socket(page)
        page.goto(viewer.url)
        page.locator("strong", has_text="frame ").first.wait_for(timeout=120_000)
        page.evaluate(SAMPLER)
        time.sleep(2.0)
        print(f"  with a page open, images decoded ahead: {server_cost(viewer, 200, 540, ahead=True)}; load {load()}")
        timed = Timed(viewer)
        print(f"(ii) playing for {args.seconds:g} s from frame 0, every layer as the app opens")
        for speed in speeds:
            print(line(play(viewer, page, timed, speed, args.seconds, socket)), flush=True)
        print("(iii) what limits it")
        page.evaluate(RESET)
        time.sleep(3.0)
        idle = page.evaluate(READ)
        print(
            f"  nothing playing, the scene drawn: the page's animation frames {1000 * idle['ticks'] / idle['ms']:.0f}/s "
            f"(software WebGL)"
        )
        for layer in SCENE_LAYERS:
            if layer in viewer.layers and viewer.layers[layer]:
                viewer.set_layer(layer, False)
        print(f"  3-D layers off: {server_cost(viewer, 200, 100, ahead=True)}")
        print(line(play(viewer, page, timed, max(speeds), args.seconds, socket)), flush=True)


if __name__ == "__main__":
    main()
