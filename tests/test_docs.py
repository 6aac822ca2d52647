"""The README and docs/ tell the truth about the command line: every `slamscope` command their command
blocks name exists, and every flag it is given there is one that command has (issue 18 §5); the
README stays a newcomer's page."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

from app.commands import COMMANDS

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"^```[a-z]*\n(.*?)^```", re.S | re.M)
INVOCATION = re.compile(r"(?:^|[\s/(`])slamscope\s+([a-z][a-z-]*)(.*)")
FLAG = re.compile(r"(?<![\w-])(--[a-z][a-z0-9-]*)")


def _flags_by_command() -> dict[str, set[str]]:
    parser = argparse.ArgumentParser(prog="slamscope")
    sub = parser.add_subparsers(dest="command")
    for command in COMMANDS:
        command.add_parser(sub)
    return {name: {s for action in p._actions for s in action.option_strings} for name, p in sub.choices.items()}


def _invocations(text: str) -> list[tuple[str, str]]:
    """(command, the rest of its line with its continuation lines) for each slamscope line of each block."""
    out = []
    for block in BLOCK.findall(text):
        joined = re.sub(r"\\\n", " ", block)  # a command continued over lines
        for line in joined.splitlines():
            code = line.split(" # ")[0]
            for m in INVOCATION.finditer(code):
                out.append((m.group(1), m.group(2)))
    return out


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_command_blocks_name_only_commands_and_flags_the_cli_has(page: Path) -> None:
    known = _flags_by_command()
    wrong = []
    for command, rest in _invocations(page.read_text()):
        if command not in known:
            wrong.append(f"slamscope {command}: no such command")
            continue
        # `slamscope dataset | experiment | search`: a list of commands, not one with flags.
        for flag in FLAG.findall(rest.split("|")[0] if "|" in rest and "[" not in rest else rest):
            if flag not in known[command]:
                wrong.append(f"slamscope {command} {flag}: no such flag")
    assert not wrong, f"{page.name}: " + "; ".join(wrong)


def test_the_check_finds_a_flag_the_cli_does_not_have() -> None:
    text = "```sh\nslamscope run SEQ --out R \\\n    --assoc-threshold 1 --frames-per-second 3\n```\n"
    known = _flags_by_command()
    found = [f for c, rest in _invocations(text) for f in FLAG.findall(rest) if f not in known[c]]
    assert found == ["--frames-per-second"]


def test_the_readme_is_a_newcomers_page() -> None:
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 210
    assert "bash scripts/demo" in readme and "bash scripts/test" in readme
    for page in ("app.md", "pipeline.md", "real-data.md", "error-reduction.md", "benchmarks.md", "formats.md"):
        assert f"docs/{page}" in readme, page
        assert (ROOT / "docs" / page).is_file(), page


@pytest.mark.parametrize("regime", ["regime-turn-skid-72", "regime-slip-patches-72"])
def test_the_readmes_regime_margins_are_the_results_files(regime: str) -> None:
    """Issue 19 §5: the headline's figures for the two error regimes are the paired margins (mean and
    interval, mm, one decimal) that `experiment` wrote into model/results."""
    import csv

    rows = {r["network"]: r for r in csv.DictReader((ROOT / "model" / "results" / regime / "paired.csv").open())}
    row = rows["Stacked LSTM (stream, on the calibration) + odometry"]  # the headline's network
    lo, hi = (float(x) for x in row["95 % interval (mm)"].strip("[]").split(","))
    quoted = f"{float(row['mean (mm)']):+.1f} mm [{lo:+.1f}, {hi:+.1f}]"
    readme = re.sub(r"\s+", " ", (ROOT / "README.md").read_text())
    assert quoted in readme, quoted


def test_the_readmes_self_calibration_figures_are_the_tables() -> None:
    """Issue 19 §5: the headline's self-calibration figures (the range of its ratios to SLAM where the
    wheels are off, and the correct wheels' means) are model/results/self-calibration's per-robot rows."""
    import csv

    lines = (ROOT / "model" / "results" / "self-calibration" / "table.csv").read_text().split("\n\n")
    summary = list(csv.DictReader(lines[1].strip().splitlines()))
    ratios = {r["robot"]: float(r["self-calibrated SLAM / SLAM"]) for r in summary}
    correct = next(r for r in summary if r["robot"].startswith("no wheel error"))
    off = [v for k, v in ratios.items() if k != correct["robot"]]
    quoted = (f"{min(off):.2f}-{max(off):.2f} x where the wheels are off",
              f"({float(correct['SLAM (m)']):.3f} -> {float(correct['self-calibrated SLAM (m)']):.3f} m")
    rows = list(csv.DictReader(lines[0].strip().splitlines()))
    kept = sum(r["applied"].startswith("no") for r in rows if r["robot"] == correct["robot"])
    worse = sum(float(r["self-calibrated SLAM"]) > float(r["SLAM"]) for r in rows)
    readme = re.sub(r"\s+", " ", (ROOT / "README.md").read_text())
    for q in (*quoted, f"as they are on {kept} of {correct['trajectories']}", f"worse than SLAM on {worse} of the {len(rows)}"):
        assert q in readme, q
    # The reference at +5 %/+2 %: the wheels' true calibration's ratio beside self-calibration's, and where it is above 0.5 x.
    small = next(r for r in summary if r["robot"] == "+5 %/+2 %")
    true = [float(r["SLAM with the true wheel calibration"]) / float(r["SLAM"]) for r in rows if r["robot"] == small["robot"]]
    quoted = (f"to {float(small['SLAM with the true wheel calibration / SLAM']):.2f} x SLAM (self-calibration: "
              f"{float(small['self-calibrated SLAM / SLAM']):.2f} x) and is itself above 0.5 x on {sum(v > 0.5 for v in true)} "
              "of them")
    assert quoted in readme, quoted
    # The 1,800-frame drives: on how many it is worse, and where the wheels are off, above 0.5 x and the worst ratio.
    lines = (ROOT / "model" / "results" / "self-calibration-1800" / "table.csv").read_text().split("\n\n")
    rows = list(csv.DictReader(lines[0].strip().splitlines()))
    worse = sum(float(r["self-calibrated SLAM"]) > float(r["SLAM"]) for r in rows)
    off = [float(r["self-calibrated SLAM"]) / float(r["SLAM"]) for r in rows if r["robot"] != correct["robot"]]
    above = [v for v in off if v > 0.5]
    words = {0: "none", 1: "1"}
    assert f"worse than SLAM on {words.get(worse, worse)} of {len(rows)} new ones" in readme
    assert f"error on {len(above)} of the {len(off)} with miscalibrated wheels (the largest {max(off):.2f} x" in readme


def test_the_readmes_surface_offset_figures_are_the_tables() -> None:
    """The headline's word on the surface offsets: the held-out table against its --no-surface ablation on the
    same drives (scripts/self_calibration_compare.py's figures): the paired ATE margin over the miscalibrated
    drives and the random drives' mean distance scale error, without and with them."""
    import csv

    from model.paired import paired_margin

    def rows(name: str) -> list[dict]:
        text = (ROOT / "model" / "results" / name / "table.csv").read_text().split("\n\n")[0]
        return list(csv.DictReader(text.strip().splitlines()))

    with_, without = rows("self-calibration"), rows("self-calibration-no-surface")
    assert [r["trajectory"] for r in with_] == [r["trajectory"] for r in without]
    off = [i for i, r in enumerate(with_) if not r["robot"].startswith("no wheel error")]
    m = paired_margin([float(with_[i]["self-calibrated SLAM"]) for i in off],
                      [float(without[i]["self-calibrated SLAM"]) for i in off])
    lo, hi = m["ci95_m"]

    def bias(table: list[dict]) -> float:
        return 100 * sum(float(table[i]["distance scale"]) - float(table[i]["true distance scale"]) for i in off
                         if "-random-" in table[i]["trajectory"]) / sum("-random-" in table[i]["trajectory"] for i in off)

    readme = re.sub(r"\s+", " ", (ROOT / "README.md").read_text())
    for quoted in (f"({bias(without):+.2f} % -> {bias(with_):+.2f} % at 900 frames",
                   f"({1000 * m['mean_m']:+.1f} mm [{1000 * lo:+.1f}, {1000 * hi:+.1f}] per drive at 900 frames)"):
        assert quoted in readme, quoted


def test_the_readmes_turn_skid_figures_are_the_results_files() -> None:
    """Issue 19 §4: the headline's figures for the shipped turn-skid model are what `score` wrote on the 24
    new drives (the network's and its calibration's mean ATE, the paired margin and its interval, mm, one
    decimal) and what scripts/score_side_by_side.py wrote of self-calibration beside it."""
    import csv

    folder = ROOT / "model" / "results" / "paper-room-turn-skid"
    readme = re.sub(r"\s+", " ", (ROOT / "README.md").read_text())
    row = next(csv.DictReader((folder / "heldout" / "paired.csv").open()))
    lo, hi = (float(x) for x in row["95 % interval (mm)"].strip("[]").split(","))
    quoted = f"({float(row['mean (mm)']):+.1f} mm [{lo:+.1f}, {hi:+.1f}] per drive, better on {row['better on']})"
    assert quoted in readme, quoted
    mean = next(r for r in csv.DictReader((folder / "heldout" / "scores.csv").open()) if r["trajectory"] == "mean")
    network, calibration = (float(mean[f"paper-room-turn-skid{k}"]) for k in (" (gain 1)", ": calibration of its inputs"))
    assert f"{network:.3f} against {calibration:.3f} m" in readme
    side = (folder / "side-by-side.md").read_text()
    self_calibrated = re.search(r"\| B:SLAM input \| ([0-9.]+) \|", side).group(1)
    margin = re.search(r"\| A:paper-room-turn-skid \(gain 1\) \| B:SLAM input \| 24 \| ([-0-9.]+) \| \[([^,]+), ([^\]]+)\]",
                       side)
    m, lo, hi = (float(x) for x in margin.groups())
    assert f"({self_calibrated} m; {m:+.1f} mm [{lo:+.1f}, {hi:+.1f}]: nothing measurable" in readme
