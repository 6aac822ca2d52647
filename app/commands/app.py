"""`slamscope app`: its parser and what it runs."""

from __future__ import annotations

import argparse
import contextlib
import errno
from collections.abc import Callable
from pathlib import Path

from app.argtypes import PORT, ZERO_OR_MORE, integer
from slam.core.errors import InputError, warn
from slam.core.progress import Progress
from slam.io.cache import default_cache_dir


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("app", help="the debugger in the browser: step through a sequence, tune live, save sessions")
    p.add_argument("target", nargs="?", type=Path,
                   help="a sequence (folder, .tgz, bag), a run folder or a session .json; default: the built-in demo")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default: loopback only; another "
                   "needs --allow-remote)")
    p.add_argument("--allow-remote", action="store_true", help="serve on a --host beyond loopback: the page has no "
                   "access control (docs/safety.md: an SSH tunnel is the safe way to share it)")
    p.add_argument("--port", type=PORT, default=8080, help="port to listen on (refused when busy; 0: any free one)")
    p.add_argument("--exports", type=Path, metavar="DIR", help="the folder the page may save sessions and recordings in "
                   "and open files from, beside the session's and the run's folders (default: this folder)")
    p.add_argument("--model", help="correction model: a shipped model's name or a checkpoint")
    p.add_argument("--compare", type=Path, metavar="RUN_B",
                   help="a run folder of the same sequence ('slamscope run --out'), shown as B beside the target (A)")
    p.add_argument("--demo-frames", type=integer(2), default=900)
    p.add_argument("--demo-seed", type=ZERO_OR_MORE, default=7)
    p.add_argument("--exit-after", type=float, help=argparse.SUPPRESS)  # seconds; for smoke tests
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Refuse bad input first (one line, before the server starts); then the server, whose page answers
    at once and shows the preparation (the demo's simulation on first use, the front-end) until the
    viewer takes the page over."""
    remote = _checked_host(args.host, args.allow_remote)
    if args.model:
        from model.correction import load_model

        load_model(args.model)  # a bad --model is refused before the front-end runs and the server starts
    if args.compare is not None:
        from slam.io.runfolder import open_run

        _compare(lambda: open_run(args.compare))  # not a run folder: refused before A's front-end runs
    if args.target is None:
        kind, what, frames = "demo", f"the built-in paper-room demo ({args.demo_frames} frames)", args.demo_frames
    elif args.target.suffix == ".json" and args.target.is_file():
        from app.session import checked_session

        checked_session(args.target)
        kind, what, frames = "session", str(args.target), None
    elif not args.target.exists():
        raise InputError(f"{args.target}: no such sequence, run folder or session")
    else:
        kind, what, frames = "path", str(args.target), None
    reach = _reach(args, session_file=args.target if kind == "session" else None)
    simulation = _demo_simulation(args) if kind == "demo" else None
    try:
        return _listening_and_served(args, kind, what, frames, remote, reach, simulation)
    finally:
        if simulation is not None:
            simulation.stop()  # (after the start took every frame: nothing left to stop)


def _listening_and_served(args: argparse.Namespace, kind: str, what: str, frames: int | None, remote: bool, reach,
                          simulation) -> int:
    from app.viewer import server_url

    server = _listening(args.host, args.port)
    url = server_url(server)
    if remote:
        shown = f"[{args.host}]" if ":" in args.host else args.host
        warn(f"serving on {shown}:{server.get_port()}, open to anyone who can reach this machine: viser has no "
             f"access control (no login, no TLS), and the page can save and open files under {reach.describe()}; "
             f"the safe way to share it is loopback and an SSH tunnel (ssh -L {server.get_port()}:127.0.0.1:"
             f"{server.get_port()} THIS_HOST; docs/safety.md)")
    print(f"slamscope app: open {url} in a browser (it shows the preparation until the debugger is ready; "
          f"Ctrl-C stops); the page may save and open files under {reach.describe()}", flush=True)
    try:
        return _serve(args, kind, what, frames, server, url, reach, simulation)
    except KeyboardInterrupt:  # Ctrl-C (or SIGTERM) is how the app stops: nothing it wrote is in question
        _quiet_threads()
        print("slamscope app: stopped", flush=True)
        return 0


def _serve(args: argparse.Namespace, kind: str, what: str, frames: int | None, server, url: str, reach,
           simulation) -> int:
    import time

    from app.viewer.gui import PreparationGui
    from slam.core.progress import Progress

    viewer = None
    try:
        preparing = PreparationGui(server, what, frames)
        t0 = time.perf_counter()
        state, source, session_file, layers, start = _prepared(args, kind, Progress(preparing.show, bar=True),
                                                                simulation)
        preparing.show("opening the viewer", 0.0)
        viewer = _viewer(args, server, state, source, session_file, layers, start, reach)
        took = preparing.timings()
        preparing.done()
        if start is not None:
            took = _steppable(start, url, t0)
        print(f"slamscope app: ready at {url} ({state.frames} frames, prepared in {time.perf_counter() - t0:.1f} s: "
              f"{took})", flush=True)
        deadline = None if args.exit_after is None else time.monotonic() + args.exit_after
        while deadline is None or time.monotonic() < deadline:
            time.sleep(0.2)
    finally:
        if viewer is not None:
            viewer.close()
        else:
            server.stop()
    return 0


def _reach(args: argparse.Namespace, session_file: Path | None):
    """The folders the page may use: --exports (else the working folder), the session's, the run's."""
    from app.viewer.reach import Reach
    from slam.io.runfolder import is_run_folder

    if args.exports is not None and not args.exports.is_dir():
        raise InputError(f"--exports {args.exports}: no such folder; expected the folder the page may use")
    run = args.target if args.target is not None and is_run_folder(args.target) else None
    return Reach.of(args.exports or Path.cwd(), session_file.parent if session_file else None, run)


def _checked_host(host: str, allow_remote: bool) -> bool:
    """Whether `host` serves beyond this machine (refused without --allow-remote); '' (an unset $HOST,
    say) would listen on every interface while looking like the default, so it is refused."""
    import ipaddress

    if not host.strip():
        raise InputError("--host '': expected an address to listen on (default 127.0.0.1: this machine only)")
    try:
        loopback = ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        loopback = host == "localhost"
    if not loopback and not allow_remote:
        raise InputError(f"--host {host}: serves beyond this machine, and the page has no access control; give "
                         "--allow-remote to do so anyway, or share it through an SSH tunnel (docs/safety.md)")
    return not loopback


def _listening(host: str, port: int):
    """The server on exactly `port` (viser moves to the next free port by itself: a busy one is refused)."""
    import socket

    from app.viewer import open_server

    busy = InputError(f"--port {port}: already in use on {host}; expected a free port (or --port 0: any free one)")
    if port:  # tried first, so that viser does not announce the port it would have moved to
        try:
            with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as probe:
                probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                probe.bind((host.strip("[]"), port))
        except OSError as e:
            if e.errno == errno.EADDRINUSE:
                raise busy from None
    try:
        server = open_server(host.strip("[]"), port)
    except OSError as e:
        raise InputError(f"cannot listen on {host}:{port} ({e.strerror or e})") from None
    if port and server.get_port() != port:  # taken between the probe and now
        server.stop()
        raise busy
    return server


def _quiet_threads() -> None:
    """Background threads (the re-solve, the live front-end's pass) that a stop cuts short may fail as the
    interpreter shuts down (RuntimeError: cannot schedule new futures): not worth a traceback."""
    import threading

    threading.excepthook = lambda args: None


def _viewer(args: argparse.Namespace, server, state, source, session_file, layers, start, reach):
    """The viewer on the prepared state (a start that goes on hands its growth to it once it draws it)."""
    from app.viewer import serve

    with start.paused() if start is not None else contextlib.nullcontext():
        viewer = serve(state, source, args.host, args.port, session_file, layers, server, reach)
        if start is not None:
            start.attach(viewer.grow)
    return viewer


def _steppable(start, url: str, t0: float) -> str:
    """Say that the frames made so far step, wait for the rest (made as they come); how it went."""
    import time

    steppable = time.perf_counter() - t0
    print(f"slamscope app: steppable at {url} ({start.made} of {len(start.sequence)} frames after {steppable:.1f} s; "
          "the rest follows as it is made)", flush=True)
    start.done.wait()
    if start.error is not None:
        print(f"slamscope app: the start stopped at frame {start.made}: {start.error}", flush=True)
    return f"steppable after {steppable:.1f} s, every frame made and solved as it came"


def _prepared(args: argparse.Namespace, kind: str, progress: Progress, simulation=None) -> tuple:
    """What the app opens, prepared (the demo simulated on first use, the front-end, the first solve;
    `progress` on the page and the terminal), with its model: the state, what to save in sessions as
    its source, the session file and its layers, and the Start that still makes its frames (None: all in)."""
    from app.session import open_session
    from app.starting import opened

    session_file, layers, start = None, None, None
    if kind == "demo":
        source: str | dict = {"demo": {"frames": args.demo_frames, "seed": args.demo_seed}}
        state, start = _demo(args.demo_frames, args.demo_seed, progress, simulation)
    elif kind == "session":
        state, session = open_session(args.target, progress=progress)
        source, session_file, layers = session.sequence, args.target, session.layers
    else:
        source = str(args.target.resolve())
        state, start = opened(args.target, default_cache_dir(), progress)
    if args.compare is not None:
        _compare(lambda: state.compare_run(args.compare))
    if args.model:
        state.set_model(args.model)
    elif session_file is None:
        from model.robot import model_for, settings_robot

        # The shipped model made for the sequence's robot (world, preset, wheels, camera), if any.
        shipped = model_for(settings_robot(state.sequence, state.settings))
        if shipped:
            state.set_model(shipped)
            print(f"slamscope app: correcting with the shipped {shipped}, made for this sequence's robot", flush=True)
    return state, source, session_file, layers, start


def _demo_simulation(args: argparse.Namespace):
    """The demo's simulation, started before anything else where its sequence is not cached: its process
    imports and renders while this one imports the server and the page starts (3-4 s of a first start)."""
    from app.demo import DemoSimulation, demo_path, demo_settings

    path = demo_path(args.demo_frames, args.demo_seed)
    if (path / "simulation.json").exists():
        return None
    return DemoSimulation(demo_settings(args.demo_frames, args.demo_seed), path)


def _demo(frames: int, seed: int, progress: Progress, simulation=None) -> tuple:
    """The demo's state (and the Start still making it): its cached sequence opened (`simulation` None:
    `_demo_simulation` found it cached), else simulated into the cache by that process of its own while
    the frames made so far step."""
    from app.demo import demo_path
    from app.starting import Start, opened
    from slam.pipeline import RunSettings

    path = demo_path(frames, seed)
    if simulation is None:
        return opened(path, default_cache_dir(), progress)
    print(f"simulating the demo sequence into {path} (once; later runs reuse it); its frames step as they come",
          flush=True)
    simulation.progress = progress
    start = Start(simulation.sequence(), RunSettings(), default_cache_dir(), simulation.frames(), simulation.final)
    return start.start().first_state(), start


def _compare(check: Callable[[], object]) -> None:
    """`check()`, its InputError said as one line naming the flag (the message names the folder)."""
    try:
        check()
    except InputError as e:
        raise InputError(f"--compare: {e}") from None
