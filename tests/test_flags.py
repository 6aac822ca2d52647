"""Flag values that used to be accepted without a word (or crashed) are refused by the real parser
with one line naming the flag and the range expected, exit code 2, before any work starts."""

from __future__ import annotations

import pytest

from app.cli import main

CASES = [
    (["run", "SEQ", "--out", "R", "--assoc-threshold", "-1"], "--assoc-threshold", "above 0"),
    (["run", "SEQ", "--out", "R", "--assoc-threshold", "nan"], "--assoc-threshold", "found nan"),
    (["run", "SEQ", "--out", "R", "--assoc-threshold", "inf"], "--assoc-threshold", "found inf"),
    (["run", "SEQ", "--out", "R", "--miss-rate", "2"], "--miss-rate", "probability in [0, 1]"),
    (["run", "SEQ", "--out", "R", "--cluster-tolerance", "-0.5"], "--cluster-tolerance", "above 0"),
    (["run", "SEQ", "--out", "R", "--confidence", "nan"], "--confidence", "probability"),
    (["run", "SEQ", "--out", "R", "--box-jitter", "-3"], "--box-jitter", "at least 0"),
    (["run", "SEQ", "--out", "R", "--label-confusion", "1.5"], "--label-confusion", "probability"),
    (["run", "SEQ", "--out", "R", "--yolo-size", "0"], "--yolo-size", "from 32 to 4096"),
    (["run", "SEQ", "--out", "R", "--self-calibrate", "--calibration-sigma", "0"], "--calibration-sigma", "above 0"),
    (["run", "SEQ", "--out", "R", "--self-calibrate", "--calibration-significance", "1"], "--calibration-significance",
     "a probability in [0, 1)"),
    (["run", "SEQ", "--out", "R", "--self-calibrate", "--calibration-tolerance", "-0.01"], "--calibration-tolerance",
     "a scale error in [0, 0.5]"),
    (["evaluate", "GT", "EST", "--rpe-delta", "0"], "--rpe-delta", "at least 1"),
    (["evaluate", "GT", "EST", "--rpe-delta", "-2"], "--rpe-delta", "at least 1"),
    (["evaluate", "GT", "EST", "--t-max-diff", "-0.1"], "--t-max-diff", "at least 0"),
    (["dataset", "--frames", "-5", "--out", "D"], "--frames", "at least 2"),
    (["dataset", "--count", "0", "--out", "D"], "--count", "at least 1"),
    (["simulate", "--seed", "-1", "--out", "S"], "--seed", "at least 0"),
    (["simulate", "--wheelbase-error", "3", "--out", "S"], "--wheelbase-error", "[-0.5, 0.5]"),
    (["export-map", "RUN", "--out", "M", "--voxel", "0"], "--voxel", "above 0"),
    (["experiment", "D", "--out", "E", "--minutes", "-1"], "--minutes", "above 0"),
    (["app", "--port", "70000"], "--port", "0 to 65535"),
]


@pytest.mark.parametrize(("argv", "flag", "expected"), CASES, ids=[" ".join(c[0][-2:]) for c in CASES])
def test_bad_flag_values_are_refused_by_name(argv: list[str], flag: str, expected: str, capsys) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and flag in err[0] and expected in err[0], err


def test_score_refuses_an_empty_model(capsys) -> None:
    assert main(["score", "D", "--model", "=", "--out", "O"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--model '='" in err[0] and "NAME=CKPT" in err[0], err
