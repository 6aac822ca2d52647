"""An output never replaces what slamscope did not write, nor an input (issue: --out destroyed files).

Each case drives the real command line in-process (`app.cli.main`) on real sequences and runs."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest
from conftest import refused

import slam.io.outputs
import slam.pipeline
from app.cli import main
from slam.io.outputs import OUTPUT_MARKER, check_output
from slam.io.runfolder import RUN


def tree_digest(folder: Path) -> dict[str, str]:
    """Every file under `folder` (or `folder` itself) with the sha1 of its bytes."""
    if folder.is_file():
        return {folder.name: hashlib.sha1(folder.read_bytes()).hexdigest()}
    return {p.relative_to(folder).as_posix(): hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def precious(folder: Path) -> Path:
    (folder / "sub").mkdir(parents=True)
    (folder / "thesis.tex").write_text("thesis\n")
    (folder / "sub" / "data.csv").write_text("1,2\n")
    return folder


def run_argv(seq: Path, out: Path, cache: Path) -> list[str]:
    return ["run", str(seq), "--out", str(out), "--quiet", "--cache-dir", str(cache)]


@pytest.fixture()
def seq(short_sequence: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "parent" / "seqA"
    shutil.copytree(short_sequence, copy)
    return copy


def test_run_refuses_a_folder_of_the_users_files(seq: Path, tmp_path: Path, capsys) -> None:
    folder = precious(tmp_path / "precious")
    before = tree_digest(folder)
    refused(capsys, run_argv(seq, folder, tmp_path / "cache"), str(folder), "not slamscope's output")
    assert tree_digest(folder) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["parent", "precious"]  # no partial folder left


def test_run_refuses_its_input_its_parent_and_a_path_inside_it(seq: Path, tmp_path: Path, capsys) -> None:
    before = tree_digest(seq.parent)
    refused(capsys, run_argv(seq, seq, tmp_path / "cache"), "is the input")
    refused(capsys, run_argv(seq, seq.parent, tmp_path / "cache"), "holds the input")
    refused(capsys, run_argv(seq, seq / "run", tmp_path / "cache"), "lies inside the input")
    assert tree_digest(seq.parent) == before


def test_run_refuses_a_file_and_leaves_no_hidden_copy(seq: Path, tmp_path: Path, capsys) -> None:
    afile = tmp_path / "afile.txt"
    afile.write_text("keep me\n")
    refused(capsys, run_argv(seq, afile, tmp_path / "cache"), "afile.txt", "is a file")
    assert afile.read_text() == "keep me\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile.txt", "parent"]


def test_run_replaces_an_empty_folder_and_its_own_earlier_run(seq: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    out.mkdir()
    assert main(run_argv(seq, out, tmp_path / "cache")) == 0
    marker = json.loads((out / OUTPUT_MARKER).read_text())
    assert marker["output"] == "run" and "metrics.json" in marker["files"]
    (out / "metrics.json").write_text("{}\n")  # a changed file of its own is still its own
    assert main(run_argv(seq, out, tmp_path / "cache")) == 0
    assert json.loads((out / "metrics.json").read_text())["frames"] == 120
    # A user's file added to the run folder is never replaced with it.
    (out / "notes.md").write_text("my notes\n")
    refused(capsys, run_argv(seq, out, tmp_path / "cache"), "notes.md", "did not write")
    assert (out / "notes.md").read_text() == "my notes\n"


def test_outputs_of_another_kind_are_not_replaced(seq: Path, tmp_path: Path, capsys) -> None:
    run_dir = tmp_path / "run"
    assert main(run_argv(seq, run_dir, tmp_path / "cache")) == 0
    before = tree_digest(run_dir)
    refused(capsys, ["simulate", "--frames", "5", "--out", str(run_dir)], "a run folder, not a simulated sequence")
    refused(capsys, ["export-map", str(run_dir), "--trajectory", "groundtruth", "--out", str(seq)],
            "a simulated sequence, not a map export")
    assert tree_digest(run_dir) == before


def test_sweep_refuses_what_it_did_not_write_and_replaces_its_own(seq: Path, tmp_path: Path, capsys) -> None:
    """`slamscope sweep --out`: a folder of the user's files, a run folder and the input are refused and
    left as they were; its own earlier sweep is replaced."""
    cache = tmp_path / "cache"

    def sweep_argv(out: Path) -> list[str]:
        return ["sweep", str(seq), "--assoc-threshold", "0.5,1.0", "--out", str(out), "--quiet", "--cache-dir", str(cache)]

    folder = precious(tmp_path / "precious")
    run_dir = tmp_path / "run"
    assert main(run_argv(seq, run_dir, cache)) == 0
    before = {f: tree_digest(f) for f in (folder, run_dir, seq.parent)}
    refused(capsys, sweep_argv(folder), str(folder), "not slamscope's output")
    refused(capsys, sweep_argv(run_dir), "a run folder, not a sweep")
    refused(capsys, sweep_argv(seq), "is the input")
    assert {f: tree_digest(f) for f in before} == before
    out = tmp_path / "sweep"
    assert main(sweep_argv(out)) == 0
    (out / "sweep.csv").write_text("changed\n")
    assert main(sweep_argv(out)) == 0 and (out / "sweep.csv").read_text().startswith("value,")
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]  # no partial folder left


def test_export_map_refuses_a_folder_of_the_users_files(drift_run: tuple[Path, dict], tmp_path: Path, capsys) -> None:
    folder = precious(tmp_path / "precious2")
    before = tree_digest(folder)
    refused(capsys, ["export-map", str(drift_run[0]), "--trajectory", "groundtruth", "--out", str(folder), "--quiet"],
            "precious2", "not slamscope's output")
    assert tree_digest(folder) == before
    refused(capsys, ["export-map", str(drift_run[0]), "--trajectory", "groundtruth", "--out",
                     str(drift_run[0] / "map"), "--quiet"], "lies inside the input")


def test_export_rerun_replaces_only_its_own_recording(drift_run: tuple[Path, dict], tmp_path: Path, capsys) -> None:
    out = tmp_path / "run.rrd"
    out.write_bytes(b"RRF2 someone else's recording")
    refused(capsys, ["export-rerun", str(drift_run[0]), "--out", str(out), "--every", "50", "--quiet"],
            "not a slamscope rerun recording")
    assert out.read_bytes() == b"RRF2 someone else's recording"
    out.unlink()
    assert main(["export-rerun", str(drift_run[0]), "--out", str(out), "--every", "50", "--quiet"]) == 0
    size = out.stat().st_size
    assert main(["export-rerun", str(drift_run[0]), "--out", str(out), "--every", "100", "--quiet"]) == 0
    assert out.stat().st_size < size  # replaced by the sparser recording
    refused(capsys, ["export-rerun", str(drift_run[0]), "--out", str(drift_run[0] / "metrics.json")], "lies inside the input")


def test_correct_never_writes_over_its_input_or_a_foreign_file(drift_run: tuple[Path, dict], tmp_path: Path,
                                                              capsys) -> None:
    est = tmp_path / "estimate.txt"
    shutil.copy(drift_run[0] / "estimate.txt", est)
    before = est.read_bytes()
    refused(capsys, ["correct", str(est), "--out", str(est)], "is the input")
    other = tmp_path / "other.txt"
    other.write_text("not a trajectory of ours\n")
    refused(capsys, ["correct", str(est), "--out", str(other)], "not a corrected trajectory")
    assert est.read_bytes() == before and other.read_text() == "not a trajectory of ours\n"
    out = tmp_path / "corrected.txt"
    odometry = tmp_path / "odometry.txt"  # the shipped model reads the wheel odometry beside the estimate
    shutil.copy(drift_run[0] / "odometry.txt", odometry)
    refused(capsys, ["correct", str(est), "--odometry", str(odometry), "--out", str(odometry)], "is the input")
    assert main(["correct", str(est), "--odometry", str(odometry), "--out", str(out)]) == 0
    assert main(["correct", str(est), "--odometry", str(odometry), "--out", str(out)]) == 0  # its own earlier output


def test_to_bag_never_replaces_a_file(short_sequence: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "out.bag"
    out.write_text("precious\n")
    refused(capsys, ["to-bag", str(short_sequence), str(out)], "out.bag", "a ROS bag")
    assert out.read_text() == "precious\n"


def test_model_commands_check_before_they_work(tmp_path: Path, capsys) -> None:
    from conftest import circle_pairs

    from model.dataset import write_dataset

    dataset = tmp_path / "dataset"
    write_dataset(dataset, circle_pairs(3, 80), {"generator": "test"})
    folder = precious(tmp_path / "precious")
    before = tree_digest(folder)
    refused(capsys, ["experiment", str(dataset), "--out", str(folder), "--methods", "shallow"], "not slamscope's output")
    refused(capsys, ["experiment", str(dataset), "--out", str(dataset), "--methods", "shallow"], "is the input")
    refused(capsys, ["search", str(dataset), "--out", str(folder), "--grid", "tiny"], "not slamscope's output")
    refused(capsys, ["score", str(dataset), "--model", f"m={tmp_path / 'none.pt'}", "--out", str(folder)],
            "not slamscope's output")
    refused(capsys, ["dataset", "--count", "1", "--frames", "30", "--out", str(folder)], "not slamscope's output")
    assert tree_digest(folder) == before


def test_an_interrupt_after_the_output_is_in_place_exits_0(seq: Path, tmp_path: Path, capsys,
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    real_write_run = slam.pipeline.write_run

    def then_interrupted(*args, **kwargs):  # the user's Ctrl-C lands just after the folder was moved into place
        real_write_run(*args, **kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(slam.pipeline, "write_run", then_interrupted)
    monkeypatch.setattr(slam.io.outputs, "completed_outputs", [])
    out = tmp_path / "run"
    capsys.readouterr()
    assert main(run_argv(seq, out, tmp_path / "cache")) == 0
    assert "is complete" in capsys.readouterr().err
    assert json.loads((out / "metrics.json").read_text())["frames"] == 120


def test_an_interrupt_before_the_output_is_in_place_writes_nothing(seq: Path, tmp_path: Path, capsys,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(slam.pipeline, "solve", interrupted)
    monkeypatch.setattr(slam.io.outputs, "completed_outputs", [])
    out = tmp_path / "run"
    assert main(run_argv(seq, out, tmp_path / "cache")) == 130
    assert "nothing was written" in capsys.readouterr().err and not out.exists()


def test_check_output_follows_links(tmp_path: Path) -> None:
    from slam.core.errors import InputError

    data = tmp_path / "data"
    data.mkdir()
    (data / "a.txt").write_text("a\n")
    link = tmp_path / "link"
    link.symlink_to(data)
    with pytest.raises(InputError, match="is the input"):
        check_output(link, RUN, [data])
    with pytest.raises(InputError, match="not slamscope's output"):
        check_output(link, RUN)


def test_the_apps_export_and_session_save_refuse_a_foreign_file(short_sequence: Path, tmp_path: Path) -> None:
    from app.session import session_of, write_session
    from app.state import AppState
    from app.viewer.exporting import export_state_rerun
    from slam.core.errors import InputError

    state = AppState.open(short_sequence, cache_dir=tmp_path / "cache")
    foreign = tmp_path / "talk.rrd"
    foreign.write_bytes(b"RRF2 a recording of another application")
    with pytest.raises(InputError, match="not a slamscope rerun recording"):
        export_state_rerun(state, foreign, every=60)
    assert foreign.read_bytes() == b"RRF2 a recording of another application"
    notes = tmp_path / "notes.json"
    notes.write_text('{"mine": true}\n')
    with pytest.raises(InputError):
        write_session(session_of(state, str(short_sequence)), notes)
    assert notes.read_text() == '{"mine": true}\n'
    export_state_rerun(state, tmp_path / "ok.rrd", every=60)
    export_state_rerun(state, tmp_path / "ok.rrd", every=60)  # its own earlier recording


def test_a_terminated_run_leaves_no_half_built_folder(tmp_path: Path) -> None:
    """SIGTERM (a scheduler's kill, a closed terminal's hang-up cascade) while the output is being built:
    exit 143 with one line, the temporary folder removed, the user's folder untouched."""
    import os
    import signal
    import subprocess
    import sys

    from conftest import wait_until

    out = tmp_path / "seq"
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "simulate", "--world", "paper-room", "--frames", "3000",
                             "--out", str(out)], stderr=subprocess.PIPE, text=True, cwd=Path(__file__).parents[1])
    assert wait_until(lambda: any(p.name.startswith(".seq.partial") for p in tmp_path.iterdir()), timeout=60)
    os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1] == "slamscope: terminated; nothing was written"
    assert list(tmp_path.iterdir()) == []
