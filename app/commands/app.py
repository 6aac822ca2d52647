"""`slamscope app`: its parser and what it runs."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

from app.argtypes import PORT, ZERO_OR_MORE, integer
from slam.core.errors import InputError
from slam.core.progress import Progress


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("app", help="the debugger in the browser: step through a sequence, tune live, save sessions")
    p.add_argument("target", nargs="?", type=Path,
                   help="a sequence (folder, .tgz, bag), a run folder or a session .json; default: the built-in demo")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default: loopback only)")
    p.add_argument("--port", type=PORT, default=8080)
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
    import time

    from app.session import checked_session
    from app.viewer import open_server, serve, server_url
    from app.viewer.gui import PreparationGui
    from model.correction import load_model
    from slam.core.progress import Progress

    if args.model:
        from model.correction import load_model

        load_model(args.model)  # a bad --model is refused before the front-end runs and the server starts
    if args.compare is not None:
        from slam.io.runfolder import open_run

        _compare(lambda: open_run(args.compare))  # not a run folder: refused before A's front-end runs
    session_file, layers = None, None
    if args.target is None:
        kind, what, frames = "demo", f"the built-in paper-room demo ({args.demo_frames} frames)", args.demo_frames
    elif args.target.suffix == ".json" and args.target.is_file():
        checked_session(args.target)
        kind, what, frames = "session", str(args.target), None
    elif not args.target.exists():
        raise InputError(f"{args.target}: no such sequence, run folder or session")
    else:
        kind, what, frames = "path", str(args.target), None
    try:
        server = open_server(args.host, args.port)
    except OSError as e:
        raise InputError(f"cannot listen on {args.host}:{args.port} ({e.strerror or e})") from None
    url = server_url(server)
    print(f"slamscope app: open {url} in a browser (it shows the preparation until the debugger is ready; "
          "Ctrl-C stops)", flush=True)
    viewer = None
    try:
        preparing = PreparationGui(server, what, frames)
        t0 = time.perf_counter()
        state, source, session_file, layers = _prepared(args, kind, Progress(preparing.show, bar=True))
        preparing.show("opening the viewer", 0.0)
        viewer = serve(state, source, args.host, args.port, session_file, layers, server)
        took = preparing.timings()
        preparing.done()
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


def _prepared(args: argparse.Namespace, kind: str, progress: Progress) -> tuple:
    """What the app opens, prepared (the demo simulated on first use, the front-end, the first solve;
    `progress` on the page and the terminal), with its model: the state, what to save in sessions as
    its source, the session file and its layers."""
    from app.session import open_session
    from app.state import AppState

    session_file, layers = None, None
    if kind == "demo":
        from app.demo import demo_sequence

        source: str | dict = {"demo": {"frames": args.demo_frames, "seed": args.demo_seed}}
        state = AppState.open(demo_sequence(args.demo_frames, args.demo_seed, progress=progress), progress=progress)
    elif kind == "session":
        state, session = open_session(args.target, progress=progress)
        source, session_file, layers = session.sequence, args.target, session.layers
    else:
        source = str(args.target.resolve())
        state = AppState.open(args.target, progress=progress)
    if args.compare is not None:
        _compare(lambda: state.compare_run(args.compare))
    if args.model:
        state.set_model(args.model)
    elif session_file is None:
        from model.shipped import model_for

        # The shipped model made in the world and at the preset the sequence was simulated with, if any.
        world = (state.sequence.world or {}).get("name")
        shipped = model_for(world, _simulation_preset(state.sequence))
        if shipped:
            state.set_model(shipped)
    return state, source, session_file, layers


def _compare(check: Callable[[], object]) -> None:
    """`check()`, its InputError said as one line naming the flag (the message names the folder)."""
    try:
        check()
    except InputError as e:
        raise InputError(f"--compare: {e}") from None


def _simulation_preset(sequence) -> str | None:
    """The preset (slam.presets) a simulated sequence was made at, from its simulation.json."""
    from slam.io.formats import read_json

    path = sequence.path
    if path is None or not (path / "simulation.json").is_file():
        return None
    return read_json(path / "simulation.json").get("preset")
