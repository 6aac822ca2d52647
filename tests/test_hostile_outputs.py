"""The second hostile sweep (issue 21), outputs and processes: what an --out may replace (links, mount
points, slashes), temporary siblings of dead processes, a full disk, signals at any moment, processes
that must not outlive their command (the app's helper, Ray's agents), the server's address and port,
paths stored in run folders and sessions, and the page's reach. Real commands, real signals, a real
tmpfs (as root; skipped elsewhere)."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import assert_clean_error, free_port, refused, slamscope, wait_until

from app.cli import main
from slam.core.errors import InputError
from slam.io.outputs import OUTPUT_MARKER

REPO = Path(__file__).resolve().parent.parent


def _run(seq: Path, out: Path, cache: Path) -> list[str]:
    return ["run", str(seq), "--out", str(out), "--quiet", "--cache-dir", str(cache)]


def _hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _popen(*args: str, cwd: Path = REPO) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "app.cli", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=cwd)


# -- 1. what an --out may replace ----------------------------------------------------------------------

@pytest.mark.parametrize("target", ["an earlier run", "an empty folder"])
def test_an_out_that_is_a_link_replaces_what_it_points_to(small_run: dict[str, Path], tmp_path: Path, target: str) -> None:
    real = tmp_path / "real"
    if target == "an earlier run":
        shutil.copytree(small_run["run"], real)
    else:
        real.mkdir()
    link = tmp_path / "link"
    link.symlink_to(real)
    assert main(_run(small_run["seq"], link, small_run["cache"])) == 0
    assert link.is_symlink() and link.resolve() == real.resolve()
    assert json.loads((real / OUTPUT_MARKER).read_text())["output"] == "run" and (real / "estimate.txt").is_file()
    assert _hidden(tmp_path) == []  # no .link.old-PID, no .real.partial-*


@pytest.mark.parametrize("argv", [["correct", "EST", "--out", "newdir/"], ["export-rerun", "RUN", "--out", "x.rrd/"],
                                  ["to-bag", "SEQ", "x.bag/"]], ids=["correct", "export-rerun", "to-bag"])
def test_a_file_output_refuses_a_folders_path(argv: list[str], capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "expected a file path" in err[0] and "ends with '/'" in err[0], err


@pytest.fixture()
def tmpfs(tmp_path: Path) -> Iterator[Path]:
    """A 2 MB tmpfs (root only; skipped where it cannot be mounted)."""
    mount = tmp_path / "small"
    mount.mkdir()
    made = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mount)], capture_output=True)
    if made.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (not root?): the full-disk cases need one")
    yield mount
    subprocess.run(["umount", "-l", str(mount)], capture_output=True)


def test_an_out_on_a_mount_point_is_refused(small_run: dict[str, Path], tmpfs: Path, capsys: pytest.CaptureFixture) -> None:
    refused(capsys, _run(small_run["seq"], tmpfs, small_run["cache"]), str(tmpfs), "is a mount point", "a new path inside it")
    assert main(_run(small_run["seq"], tmpfs / "run", small_run["cache"])) == 0  # inside it: fine


def test_stale_partials_of_dead_processes_are_cleaned_on_the_next_write(small_run: dict[str, Path], tmp_path: Path) -> None:
    dead, out = _dead_pid(), tmp_path / "run"
    stale = tmp_path / f".run.partial-{dead}-abc123"
    (stale / "records").mkdir(parents=True)
    (stale / "records" / "frames.jsonl").write_text("half a run\n")
    (tmp_path / f".run.partial-{dead}-file").write_text("half a file\n")
    live = tmp_path / f".run.partial-{os.getpid()}-mine"  # this process's: alive, left alone
    live.mkdir()
    assert main(_run(small_run["seq"], out, small_run["cache"])) == 0
    assert _hidden(tmp_path) == [live.name]


def test_an_earlier_output_moved_aside_by_a_killed_swap_is_put_back(small_run: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "run"
    aside = tmp_path / f".run.old-{_dead_pid()}"
    shutil.copytree(small_run["run"], aside)  # killed between moving the old run aside and moving the new one in
    from slam.io.outputs import clean_stale

    clean_stale(out)
    assert (out / "estimate.txt").is_file() and not aside.exists()


def test_run_over_a_run_folder_holding_its_corrected_trajectory(small_run: dict[str, Path], tmp_path: Path,
                                                                capsys: pytest.CaptureFixture) -> None:
    rundir = tmp_path / "run"
    shutil.copytree(small_run["run"], rundir)
    # (--force: the small run's robot is not the shipped model's, which correct refuses otherwise)
    assert main(["correct", str(rundir), "--out", str(rundir / "corrected.txt"), "--force"]) == 0
    assert main(_run(small_run["seq"], rundir, small_run["cache"])) == 0  # corrected.txt is slamscope's own: no "did not write"
    (rundir / "notes.md").write_text("mine\n")
    refused(capsys, _run(small_run["seq"], rundir, small_run["cache"]), "notes.md", "did not write")


def test_to_bag_over_its_own_bag_says_what_it_does(small_run: dict[str, Path], tmp_path: Path,
                                                   capsys: pytest.CaptureFixture) -> None:
    bag = tmp_path / "seq.bag"
    assert main(["to-bag", str(small_run["seq"]), str(bag)]) == 0
    line = refused(capsys, ["to-bag", str(small_run["seq"]), str(bag)], str(bag), "never replaces a ROS bag, even one it wrote")
    assert "not a ROS bag written by slamscope" not in line


@pytest.mark.parametrize("voxel", ["1e300", "1e-9", "5"])
def test_export_map_refuses_a_voxel_no_map_has(voxel: str, capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit):
        main(["export-map", "RUN", "--out", "M", "--voxel", voxel])
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--voxel" in err[0] and "from 0.001 to 1" in err[0], err


def test_export_map_of_a_run_without_landmarks(small_run: dict[str, Path], tmp_path: Path) -> None:
    import open3d as o3d

    rundir = tmp_path / "none"
    assert main(["run", str(small_run["seq"]), "--out", str(rundir), "--miss-rate", "1", "--quiet", "--no-cache"]) == 0
    assert json.loads((rundir / "metrics.json").read_text())["landmarks"] == 0
    assert main(["export-map", str(rundir), "--out", str(tmp_path / "map"), "--every", "10", "--quiet"]) == 0
    assert len(o3d.io.read_point_cloud(str(tmp_path / "map" / "landmarks.ply")).points) == 0
    cloud = o3d.io.read_point_cloud(str(tmp_path / "map" / "map.ply"))
    assert len(cloud.points) > 1000 and cloud.has_colors()


# -- 2. a full disk ---------------------------------------------------------------------------------------

def _filled(mount: Path, leave: int) -> None:
    (mount / "filler").write_bytes(b"\0" * max(0, shutil.disk_usage(mount).free - leave))


@pytest.mark.parametrize("case", ["export-rerun", "simulate", "export-map", "run --cache-dir"])
def test_a_full_disk_is_one_line_naming_the_output(small_run: dict[str, Path], tmpfs: Path, case: str) -> None:
    out = {"export-rerun": tmpfs / "x.rrd", "simulate": tmpfs / "sim", "export-map": tmpfs / "map",
           "run --cache-dir": tmpfs / "cache"}[case]
    argv = {"export-rerun": ["export-rerun", str(small_run["run"]), "--out", str(out), "--quiet"],
            "simulate": ["simulate", "--frames", "30", "--out", str(out)],
            "export-map": ["export-map", str(small_run["run"]), "--out", str(out), "--every", "1", "--voxel", "0.005", "--quiet"],
            "run --cache-dir": ["run", str(small_run["seq"]), "--out", str(small_run["root"] / "run-full-cache"), "--quiet",
                                "--cache-dir", str(out)]}[case]
    _filled(tmpfs, 64 * 1024 if case != "export-map" else 0)
    t0 = time.monotonic()
    result = slamscope(*argv)
    assert time.monotonic() - t0 < 300  # no hang
    lines = [ln for ln in result.stderr.splitlines() if ln.strip() and "%|" not in ln]  # simulate's progress bar aside
    assert result.returncode == 2 and len(lines) == 1 and str(out) in lines[0] and "No space left" in lines[0], lines
    assert "libpng" not in result.stderr and "RPly" not in result.stderr
    assert [p.name for p in tmpfs.iterdir() if p.name != "filler" and p != out] == []  # no .partial left
    if case != "run --cache-dir":
        assert not out.exists()


# -- 3. signals ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("command", ["run", "correct"])
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=lambda s: s.name)
def test_a_signal_after_wrote_leaves_rc_0(small_run: dict[str, Path], tmp_path: Path, command: str,
                                         sig: signal.Signals) -> None:
    """The output is complete once "wrote" is said: a signal then (the interpreter's shutdown takes a
    while, with torch and open3d loaded) must not end the command with 130 or 143 and no word."""
    out = tmp_path / ("run" if command == "run" else "corrected.txt")
    argv = (["run", str(small_run["seq"]), "--out", str(out), "--cache-dir", str(small_run["cache"])] if command == "run"
            else ["correct", str(small_run["run"]), "--out", str(out), "--force"])
    p = _popen(*argv)
    for line in p.stdout:
        if "wrote " in line:
            p.send_signal(sig)
            break
    _, err = p.communicate(timeout=120)
    assert p.returncode == 0, err
    assert "Traceback" not in err and out.exists()


def test_stopping_the_app_after_an_export_says_it_stopped(small_run: dict[str, Path], tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch,
                                                          capsys: pytest.CaptureFixture) -> None:
    """A page's export puts its file among the outputs the command completed; Ctrl-C then is the app's
    stop, not "interrupted after the output was complete: ... is complete"."""
    import app.commands.app as command
    from slam.io import outputs

    def exported_then_stopped(args, kind, what, frames, server, url, reach, simulation) -> int:
        server.stop()
        monkeypatch.setattr(outputs, "completed_outputs", [tmp_path / "export.rrd"])
        raise KeyboardInterrupt

    monkeypatch.setattr(command, "_serve", exported_then_stopped)
    assert main(["app", str(small_run["run"]), "--port", str(free_port())]) == 0
    captured = capsys.readouterr()
    assert "slamscope app: stopped" in captured.out and "is complete" not in captured.out + captured.err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL], ids=lambda s: s.name)
def test_an_interrupted_simulation_leaves_no_partial(tmp_path: Path, sig: signal.Signals) -> None:
    out = tmp_path / "sim"
    p = _popen("simulate", "--frames", "300", "--out", str(out))
    assert wait_until(lambda: any(q.name.startswith(".sim.partial-") for q in tmp_path.iterdir()), timeout=120)
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode == {signal.SIGINT: 130, signal.SIGTERM: 143, signal.SIGKILL: -9}[sig], err
    if sig != signal.SIGKILL:
        assert err.strip().splitlines()[-1] == f"slamscope: {'interrupted' if sig == signal.SIGINT else 'terminated'}; " \
                                               "nothing was written"
        assert _hidden(tmp_path) == [] and not out.exists()
    else:  # no chance to clean up: the next write to the same --out does
        assert _hidden(tmp_path)
        assert main(["simulate", "--frames", "2", "--out", str(out)]) == 0
        assert _hidden(tmp_path) == []


# -- 4. the app: stops on a signal, its helper ends with it, its address ---------------------------------------

def _ready(p: subprocess.Popen) -> list[str]:
    lines = []
    for line in p.stdout:
        lines.append(line)
        if line.startswith("slamscope app: ready at"):
            return lines
    raise AssertionError(f"no 'ready': {lines} {p.stderr.read()}")


def _children(pid: int) -> list[int]:
    found = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
    return [int(c) for c in found]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL], ids=lambda s: s.name)
def test_the_app_stops_on_a_signal_and_leaves_no_process(small_run: dict[str, Path], sig: signal.Signals) -> None:
    p = _popen("app", str(small_run["run"]), "--port", str(free_port()))
    _ready(p)
    time.sleep(1.0)  # the live front-end's pass (and its helper process) start just after "ready"
    children = _children(p.pid)
    p.send_signal(sig)
    out, err = p.communicate(timeout=60)
    if sig != signal.SIGKILL:
        assert p.returncode == 0 and "slamscope app: stopped" in out, err
        assert "Traceback" not in err and "RuntimeError" not in err, err
    assert wait_until(lambda: not any(os.path.exists(f"/proc/{c}") for c in children), timeout=15), children


def test_the_app_refuses_an_empty_host_and_a_busy_port(small_run: dict[str, Path]) -> None:
    assert_clean_error(slamscope("app", str(small_run["run"]), "--host", ""), "--host ''", "expected an address")
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        r = slamscope("app", str(small_run["run"]), "--port", str(port), "--exit-after", "1")
        assert_clean_error(r, f"--port {port}", "already in use")
        assert "viser" not in r.stdout  # it did not announce another port


def test_serving_beyond_loopback_needs_a_flag_and_warns(small_run: dict[str, Path]) -> None:
    assert_clean_error(slamscope("app", str(small_run["run"]), "--host", "0.0.0.0"), "--allow-remote", "no access control")
    port = free_port()
    r = slamscope("app", str(small_run["run"]), "--host", "0.0.0.0", "--allow-remote", "--port", str(port), "--exit-after", "1")
    assert r.returncode == 0, r.stderr
    warning = [ln for ln in r.stderr.splitlines() if ln.startswith("slamscope: warning: serving on 0.0.0.0")]
    assert len(warning) == 1 and "no access control" in warning[0] and f"ssh -L {port}:127.0.0.1:{port}" in warning[0]


@pytest.mark.parametrize("host,url", [("::", "http://[::1]:"), ("::1", "http://[::1]:"), ("127.0.0.1", "http://127.0.0.1:")])
def test_the_printed_url_is_one_a_browser_opens(small_run: dict[str, Path], host: str, url: str) -> None:
    if not socket.has_ipv6 and ":" in host:
        pytest.skip("no IPv6 here")
    r = slamscope("app", str(small_run["run"]), "--host", host, "--allow-remote", "--port", str(free_port()), "--exit-after", "1")
    assert r.returncode == 0, r.stderr
    assert re.search(re.escape(url) + r"\d+ in a browser", r.stdout), r.stdout


# -- 5. Ray: addresses, signals, its processes ------------------------------------------------------------

@pytest.mark.parametrize("address,needle", [("not an address", "not an address"),
                                            ("ray://nohost.invalid:10001", "no such host 'nohost.invalid'"),
                                            ("127.0.0.1:1", "nothing answers at 127.0.0.1:1"),
                                            ("host:99999", "not an address")])
def test_a_ray_address_is_checked_in_seconds(tmp_path: Path, address: str, needle: str) -> None:
    t0 = time.monotonic()
    r = slamscope("dataset", "--count", "1", "--frames", "10", "--out", str(tmp_path / "ds"), "--address", address)
    assert_clean_error(r, "--address", needle)
    assert time.monotonic() - t0 < 60 and not (tmp_path / "ds").exists()


def test_a_ray_client_address_without_ray_client_says_so(monkeypatch: pytest.MonkeyPatch) -> None:
    from model.cluster import checked_address

    monkeypatch.setitem(sys.modules, "grpc", None)  # as where ray[client] is not installed
    with pytest.raises(InputError, match=r"needs ray\[client\], which is not installed"):
        checked_address("ray://127.0.0.1:10001")


def test_dataset_ends_without_a_word_of_leaked_semaphores(tmp_path: Path) -> None:
    r = slamscope("dataset", "--count", "2", "--frames", "20", "--out", str(tmp_path / "ds"))
    assert r.returncode == 0, r.stderr
    assert "leaked semaphore" not in r.stderr and "resource_tracker" not in r.stderr, r.stderr


def _ray_processes(driver: int) -> list[int]:
    """Processes of the local Ray session `driver` started (its folder /tmp/ray/session_..._DRIVER in their
    command line or among their open files, as model.cluster's reaper finds them)."""
    session = re.compile(rf"/session_[0-9_-]+_{driver}(/|$)")
    found = []
    for pid in (int(p) for p in os.listdir("/proc") if p.isdigit() and int(p) != driver):
        try:
            held = [Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")]
            held += [os.readlink(f"/proc/{pid}/fd/{fd}") for fd in os.listdir(f"/proc/{pid}/fd")]
        except OSError:
            continue
        if any(session.search(h) for h in held):
            found.append(pid)
    return found


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ds") / "ds"
    assert main(["dataset", "--count", "6", "--frames", "60", "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=lambda s: s.name)
def test_a_signalled_search_leaves_no_ray_process_and_no_partial(dataset: Path, tmp_path: Path,
                                                                 sig: signal.Signals) -> None:
    out = tmp_path / "search"
    p = _popen("search", str(dataset), "--out", str(out), "--grid", "tiny", "--epochs", "200", "--quiet")
    # Signalled once its trials run (Ray's session folder is there, and its workers with it).
    assert wait_until(lambda: len(_ray_processes(p.pid)) >= 3, timeout=240, poll=0.5), p.stderr.read()
    time.sleep(3)
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    if sig == signal.SIGTERM:
        assert p.returncode == 143 and err.strip().splitlines()[-1] == "slamscope: terminated; nothing was written", err
        assert "SIGTERM received" not in err and "Traceback" not in err
        assert _hidden(tmp_path) == [] and not out.exists()
    assert wait_until(lambda: not _ray_processes(p.pid), timeout=30), _ray_processes(p.pid)


# -- 6. paths a run folder or a session stores ---------------------------------------------------------------

def test_a_run_made_with_relative_paths_opens_from_anywhere(small_run: dict[str, Path], tmp_path: Path) -> None:
    shutil.copytree(small_run["seq"], tmp_path / "seq")
    made = subprocess.run([sys.executable, "-m", "app.cli", "run", "seq", "--out", "run", "--quiet", "--no-cache"],
                          cwd=tmp_path, capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert made.returncode == 0, made.stderr
    assert Path(json.loads((tmp_path / "run" / "settings.json").read_text())["sequence"]).is_absolute()
    moved = subprocess.run([sys.executable, "-m", "app.cli", "export-map", str(tmp_path / "run"), "--out",
                            str(tmp_path / "map"), "--every", "15", "--quiet"], cwd="/", capture_output=True, text=True,
                           env={**os.environ, "PYTHONPATH": str(REPO)})
    assert moved.returncode == 0, moved.stderr


def test_an_old_run_with_a_relative_sequence_still_opens(small_run: dict[str, Path], tmp_path: Path) -> None:
    from app.state import AppState

    rundir = tmp_path / "runs" / "old"
    shutil.copytree(small_run["run"], rundir)
    shutil.copytree(small_run["seq"], tmp_path / "seq")
    settings = json.loads((rundir / "settings.json").read_text())
    settings["sequence"] = "seq"  # as runs before this issue wrote it: from the working folder they ran in
    (rundir / "settings.json").write_text(json.dumps(settings))
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        assert AppState.open(rundir, cache_dir=small_run["cache"]).frames == 30
    finally:
        os.chdir(cwd)
    settings["sequence"] = "../../seq"  # relative to the run folder itself: found from anywhere
    (rundir / "settings.json").write_text(json.dumps(settings))
    assert AppState.open(rundir, cache_dir=small_run["cache"]).frames == 30


def test_a_sessions_model_path_is_taken_from_the_session_file(small_run: dict[str, Path], tmp_path: Path) -> None:
    from app.session import Session, checked_session, read_session, write_session

    folder = tmp_path / "sessions"
    folder.mkdir()
    shipped = REPO / "model" / "shipped" / "pioneer.pt"
    for suffix in (".pt", ".json"):
        shutil.copy(shipped.with_suffix(suffix), folder / f"m{suffix}")
    (folder / "s.json").write_text(json.dumps({**Session(str(small_run["seq"]), model="m.pt").as_dict()}))
    cwd = os.getcwd()
    os.chdir("/")
    try:
        assert read_session(folder / "s.json").model == str(folder / "m.pt")
        checked_session(folder / "s.json")  # loads the model: no "checkpoint not found"
        write_session(Session(str(small_run["seq"]), model="tmp/elsewhere.pt"), folder / "t.json")
    finally:
        os.chdir(cwd)
    assert json.loads((folder / "t.json").read_text())["model"] == "/tmp/elsewhere.pt"  # absolute, as saved from /


# -- 7. the page's reach ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def page(small_run: dict[str, Path], tmp_path_factory: pytest.TempPathFactory):
    from app.state import AppState
    from app.viewer import serve
    from app.viewer.reach import Reach

    root = tmp_path_factory.mktemp("page")
    allowed, outside = root / "exports", root / "outside"
    allowed.mkdir()
    outside.mkdir()
    (allowed / "escape").symlink_to(outside)  # a link inside the root that leads out of it
    state = AppState.open(small_run["seq"], cache_dir=small_run["cache"])
    viewer = serve(state, str(small_run["seq"]), "127.0.0.1", free_port(), reach=Reach.of(allowed))
    yield viewer, allowed, outside
    viewer.close()


ESCAPES = ["../outside/x", "escape/x", "{outside}/x", "~/x", "exports/../../outside/x"]


@pytest.mark.parametrize("typed", ESCAPES)
@pytest.mark.parametrize("action", ["save_session", "open_session", "export_rerun", "compare_run", "choose_model"])
def test_the_page_touches_nothing_outside_its_folders(page, typed: str, action: str) -> None:
    viewer, allowed, outside = page
    (outside / "x").mkdir(exist_ok=True)  # something real to open out there: a folder, a session
    shutil.copy(REPO / "sessions" / "threshold-tuning.json", outside / "x.json")
    before = {p: p.stat().st_mtime_ns for p in outside.rglob("*")}
    suffix = {"save_session": ".json", "open_session": ".json", "export_rerun": ".rrd", "choose_model": ".pt"}
    typed = typed.format(outside=outside) + suffix.get(action, "")
    result = getattr(viewer, action)(typed if action in ("compare_run", "choose_model") else Path(typed))
    assert result in (None, False), result
    shown = {"compare_run": viewer.gui.ab_status, "choose_model": viewer.gui.model_status}.get(action, viewer.gui.file_status)
    assert "outside the folders this page may use" in shown.content and str(allowed) in shown.content, shown.content
    assert {p: p.stat().st_mtime_ns for p in outside.rglob("*")} == before  # nothing written or replaced out there
    assert viewer.state.model_name == "none" and viewer.state.pinned is None


def test_the_page_saves_and_exports_inside_its_folder(page) -> None:
    viewer, allowed, _ = page
    assert viewer.save_session(Path("mine.json")) is not None and (allowed / "mine.json").is_file()
    assert viewer.open_session(Path("mine.json")) is not None
    viewer.export_rerun(Path("sub/run.rrd"))  # the page's exports run on a worker of their own (app.viewer.exporting)
    deadline = time.monotonic() + 120
    while not viewer.gui.file_status.content.startswith("wrote ") and time.monotonic() < deadline:
        time.sleep(0.05)
    assert viewer.gui.file_status.content.startswith("wrote ") and (allowed / "sub" / "run.rrd").is_file()
    shipped = REPO / "model" / "shipped" / "pioneer.pt"
    for suffix in (".pt", ".json"):
        shutil.copy(shipped.with_suffix(suffix), allowed / f"m{suffix}")
    viewer.choose_model("m.pt")
    assert viewer.state.model_name == str(allowed / "m.pt")
    viewer.choose_model("none")


def test_a_slamscope_app_page_uses_its_exports_folder(small_run: dict[str, Path], tmp_path: Path) -> None:
    r = slamscope("app", str(small_run["run"]), "--port", str(free_port()), "--exports", str(tmp_path), "--exit-after", "1")
    assert r.returncode == 0, r.stderr
    assert f"the page may save and open files under {tmp_path.resolve()}, {small_run['run'].resolve()}" in r.stdout
    missing = slamscope("app", str(small_run["run"]), "--exports", str(tmp_path / "none"))
    assert_clean_error(missing, "--exports", "no such folder")
