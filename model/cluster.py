"""The one way slamscope joins Ray (`dataset --address`, `search`): the address checked before Ray sees it
(its form, a Ray Client address's ray[client], whether anything answers there within a few seconds: Ray
itself retries for minutes, or raises a traceback), a new local Ray started with the options it takes,
slamscope's own SIGINT and SIGTERM kept (Ray and Ray Tune replace them: a signal then ended the command
with Ray's lines and rc 1), and Ray shut down whatever happens."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Iterator

from slam.core.errors import InputError

# "auto" (the cluster this machine runs), "local" (a new Ray here), HOST:PORT (a head's GCS address) or
# ray://HOST:PORT (Ray Client); a host is a name, an IPv4 address or an IPv6 one in brackets.
ADDRESS = re.compile(r"(?P<client>ray://)?(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+):(?P<port>\d{1,5})")
CONNECT_TIMEOUT_S = 5.0
EXPECTED = (
    "expected auto, local, HOST:PORT (a running Ray head, e.g. 10.0.0.5:6379) or ray://HOST:PORT (Ray Client, "
    "e.g. ray://10.0.0.5:10001)"
)


def checked_address(address: str | None) -> str | None:
    """`address` as given, once it is one Ray can join: one InputError (naming --address) otherwise."""
    if address in (None, "auto", "local"):
        return address
    found = ADDRESS.fullmatch(address.strip())
    if found is None or not 1 <= int(found["port"]) <= 65535:
        raise InputError(f"--address {address!r}: not an address; {EXPECTED}")
    if found["client"]:
        try:
            import grpc  # noqa: F401  (what ray[client] adds to ray)
        except ImportError:
            raise InputError(
                f"--address {address}: a Ray Client address needs ray[client], which is not installed "
                "(pip install 'ray[client]'); or give the head's HOST:PORT"
            ) from None
    host, port = found["host"].strip("[]"), int(found["port"])
    try:
        with socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S):
            pass
    except socket.gaierror:
        raise InputError(f"--address {address}: no such host {host!r}; {EXPECTED}") from None
    except OSError as e:
        why = f"no answer in {CONNECT_TIMEOUT_S:g} s" if isinstance(e, TimeoutError) else (e.strerror or str(e)).lower()
        raise InputError(
            f"--address {address}: nothing answers at {host}:{port} ({why}); "
            "expected a running Ray cluster there ('ray start --head')"
        ) from None
    return address


@contextlib.contextmanager
def ray_session(address: str | None, **local: object) -> Iterator[None]:
    """Ray joined at `address` (checked_address; None or "local": a new Ray on this machine, started with
    the options `local`, which an existing cluster refuses), slamscope's signal handlers kept, and Ray
    shut down on the way out, if this started it (and its processes reaped, if this started them)."""
    import ray

    address = checked_address(address)
    started = not ray.is_initialized()
    reaper = _start_reaper() if started and address in (None, "local") else None
    try:
        if started:
            _init(ray, address, local)
        yield
    finally:
        if started:  # initialized or not: a signal inside ray.init may leave its core worker half made
            ray.shutdown()
        if reaper is not None:
            reaper.stdin.close()  # type: ignore[union-attr]
            reaper.wait(30)


def _init(ray, address: str | None, local: dict) -> None:
    """ray.init at `address`, with slamscope's SIGINT and SIGTERM handlers as they were before it."""
    # Ray Tune's own SIGINT handler stops the trials and returns what they made, so that a Ctrl-C
    # would write partial results as if complete: slamscope's interrupt is an interrupt.
    os.environ.setdefault("TUNE_DISABLE_SIGINT_HANDLER", "1")
    kept = _handlers()
    try:
        if address in (None, "local"):
            ray.init(address="local" if address else None, **local)
        else:
            ray.init(address=address, **{k: v for k, v in local.items() if k == "log_to_driver"})
    except (ConnectionError, ValueError, RuntimeError) as e:
        raise InputError(f"--address {address}: Ray could not join it ({' '.join(str(e).split())[:300]})") from None
    except SystemExit as e:  # a SIGTERM during ray.init met Ray's handler (sys.exit(15)): said as slamscope's
        _restore(kept)
        handler = kept.get(signal.SIGTERM)
        if e.code == signal.SIGTERM and callable(handler):
            handler(signal.SIGTERM, None)
        raise
    finally:
        _restore(kept)


# Run by a process of its own beside a local Ray this process starts: when this process ends, however
# (its end closes the reaper's stdin; a SIGKILL gives it no other chance), every process of that Ray's
# session is ended: the session's folder (/tmp/ray/session_..._PID, PID this process's id) is in its
# workers' command lines and among the files every one of them holds open (its agents rename their
# command line). Ray's own fate-sharing ends its raylet and GCS, but its agents outlived a killed
# `search` by minutes. Started before Ray, so that a kill during ray.init is covered too.
_REAPER = r"""
import os, re, signal, sys
driver = int(sys.argv[1])
session = re.compile(rb"/session_[0-9_-]+_" + sys.argv[1].encode() + rb"(/|$)")
sys.stdin.buffer.read()
for pid in (int(p) for p in os.listdir("/proc") if p.isdigit() and int(p) not in (os.getpid(), driver)):
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            held = [f.read().replace(b"\0", b" ")]
        held += [os.readlink(f"/proc/{pid}/fd/{fd}").encode() for fd in os.listdir(f"/proc/{pid}/fd")]
    except OSError:
        continue
    if any(session.search(h) for h in held):
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
"""


def _start_reaper() -> subprocess.Popen | None:
    """The reaper of the local Ray this process is about to start (Linux: it reads /proc), or None."""
    if not os.path.isdir("/proc/self/fd"):
        return None
    return subprocess.Popen(
        [sys.executable, "-c", _REAPER, str(os.getpid())], stdin=subprocess.PIPE, start_new_session=True
    )  # not in the terminal's group: a Ctrl-C reaches Ray first


def _handlers() -> dict[int, object]:
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}


def _restore(handlers: dict[int, object]) -> None:
    for sig, handler in handlers.items():
        if handler is not None:
            signal.signal(sig, handler)  # type: ignore[arg-type]
