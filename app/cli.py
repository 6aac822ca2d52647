"""The `slamscope` command line: thin entry points over slam/ (each command in app/commands/)."""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path

from slam.core.errors import InputError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit code 2
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


JEMALLOC_ENV = "SLAMSCOPE_JEMALLOC"  # "0": the C library's malloc, not jemalloc
JEMALLOC = ("/usr/lib/x86_64-linux-gnu/libjemalloc.so.2", "/usr/lib/aarch64-linux-gnu/libjemalloc.so.2")  # libjemalloc2


def with_jemalloc() -> None:
    """Run this command again with jemalloc as the allocator, where it is installed (the set-up installs
    Debian's libjemalloc2) and not in already: gtsam's iSAM2 makes and frees a great many small
    objects, and the solve takes about a quarter less time with it (bench/bench_solve.py), bit for bit
    the same results (scripts/reference_outputs.py: the same manifest). SLAMSCOPE_JEMALLOC=0 keeps the
    C library's malloc. Only for a command line of its own: `main(argv)` called in a process never is."""
    preloaded = os.environ.get("LD_PRELOAD", "")
    if os.environ.get(JEMALLOC_ENV, "1") == "0" or "jemalloc" in preloaded:
        return
    lib = next((p for p in JEMALLOC if Path(p).exists()), None)
    if lib is None:
        return
    env = {**os.environ, "LD_PRELOAD": f"{lib} {preloaded}".strip()}
    try:
        os.execve(sys.executable, [sys.executable, *sys.orig_argv[1:]], env)
    except OSError:
        pass  # as it is, then


def main(argv: list[str] | None = None) -> int:
    if argv is None:
        with_jemalloc()  # before the commands' imports (1.4 s), which the process run again would repeat
    from app.commands import COMMANDS

    # Ray's C++ failure-signal handler (absl) is installed in the driver by ray.init, for the instants
    # before model.cluster puts slamscope's SIGTERM handler back: a SIGTERM landing then printed
    # "*** SIGTERM received" and ended `search` with SIGABRT (ray-project/ray#37288), not 143 and one
    # line. Read when ray is imported, so set before. Its price: no C++ stack trace from a crashing worker.
    os.environ.setdefault("RAY_DISABLE_FAILURE_SIGNAL_HANDLER", "1")
    parser = _Parser(prog="slamscope", description="Object-based semantic SLAM, inspected.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for command in COMMANDS:
        command.add_parser(sub)
    args = parser.parse_args(argv)
    previous = _terminate_as_interrupt()
    try:
        return args.func(args)
    except InputError as e:
        one_line = " ".join(str(e).split())  # library messages (tarfile, rosbags) may span lines
        sys.stderr.write(f"slamscope: error: {one_line}\n")
        return 2
    except OSError as e:  # a folder that cannot be written (read-only, full, a file in the way) deep in a library
        where = f"{e.filename}: " if e.filename else ""
        sys.stderr.write(f"slamscope: error: {where}{e.strerror or e}\n")
        return 2
    except KeyboardInterrupt as e:
        from slam.io.outputs import completed_outputs

        if completed_outputs:  # the interrupt landed after the output was moved into place
            done = ", ".join(str(p) for p in completed_outputs)
            sys.stderr.write(f"slamscope: interrupted after the output was complete: {done} is complete\n")
            return 0
        # A library may catch the Terminated and raise an interrupt of its own (Ray Tune does): the flag tells.
        terminated = isinstance(e, Terminated) or Terminated.received
        sys.stderr.write(f"slamscope: {'terminated' if terminated else 'interrupted'}; nothing was written\n")
        return 143 if terminated else 130
    finally:
        if argv is None and previous is not None:
            # The program's end: whatever the command did is done (an output complete, or removed), so a
            # signal landing while the interpreter shuts down (seconds, with torch and open3d) changes
            # nothing and must not end it with 130 or 143 and no word.
            # Ignored, not blocked: the interpreter's shutdown puts a Python handler back to the default
            # action, and other threads take what one thread blocks. A SIGTERM while this is set does
            # nothing (the flag), a SIGINT is caught by `program`.
            Terminated.finished = True
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        elif previous is not None:
            signal.signal(signal.SIGTERM, previous)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that a half-built output is removed on the way out (the default
    action would end the process where it stands and leave the temporary folder behind)."""

    received = False  # set by the handler, whatever becomes of the exception
    finished = False  # the command is done (its output complete or removed): a SIGTERM changes nothing


def _terminate_as_interrupt():
    """Install the SIGTERM handler (main thread only: signal handlers live there); the previous one."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None

    def raise_terminated(signum, frame):
        if Terminated.finished:
            return
        Terminated.received = True
        raise Terminated

    return signal.signal(signal.SIGTERM, raise_terminated)


def program() -> int:
    """main() as the program: a signal landing in the instants between its clean-up and the end (after
    its own handlers are done with) is dealt with as main deals with one."""
    try:
        code = main()
    except KeyboardInterrupt:
        from slam.io.outputs import completed_outputs

        code = 0 if completed_outputs else 130
    if "ray._raylet" in sys.modules:
        _end_now(code)
    return code


def _end_now(code: int) -> None:
    """End the process with `code` at once, past the interpreter's shutdown: once Ray's C++ core has been
    in this process, its threads may abort in that shutdown (gRPC "Check failed: grpc_cq_begin_op",
    SIGABRT) after a command that was over, `search` stopped by a SIGTERM 2 times in 3 here. Everything
    the command writes is complete or removed by now; what is buffered is flushed first."""
    import logging

    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)


if __name__ == "__main__":
    raise SystemExit(program())
