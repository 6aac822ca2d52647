"""`slamscope search`: a real Ray Tune grid search on a tiny dataset, and its clean input errors."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest
from conftest import assert_clean_error, circle_pairs, slamscope


def _dataset(folder: Path, count: int = 5) -> Path:
    """Short synthetic trajectories written the way model/dataset.py writes them."""
    folder.mkdir(parents=True)
    pairs = circle_pairs(0, count)
    for p in pairs:
        p.save(folder)
    (folder / "dataset.json").write_text(json.dumps({"generator": "test", "trajectories": [{"name": p.name, "params": {}}
                                                                                            for p in pairs]}))
    return folder


def test_search_ranks_a_tiny_grid_with_ray_tune(tmp_path: Path) -> None:
    data, out = _dataset(tmp_path / "ds"), tmp_path / "search"
    r = slamscope("search", str(data), "--out", str(out), "--grid", "tiny", "--epochs", "2", "--patience", "2",
                  "--stride", "3", "--cpus-per-trial", "1", "--quiet")
    assert r.returncode == 0, r.stderr[-3000:]
    with open(out / "search.csv") as f:
        rows = list(csv.DictReader(f))
    assert [row["rank"] for row in rows] == ["1", "2"]
    assert {row["kind"] for row in rows} == {"vanilla", "stacked2"}
    ates = [float(row["val_mean_ate"]) for row in rows]
    assert ates == sorted(ates) and all(math.isfinite(a) and a > 0 for a in ates)
    for row in rows:
        assert math.isfinite(float(row["slam_val_mean_ate"])) and int(row["params"]) > 0 and int(row["epochs"]) == 2
    results = json.loads((out / "search.json").read_text())
    assert results["configurations"] == 2 and not results["failed"] and len(results["split"]["validation"]) == 1
    assert "| 1 | " in (out / "search.md").read_text() and "| 2 | " in r.stdout  # the ranked table is printed
    assert any((out / "ray-trials").iterdir())  # Ray Tune's own trial folders, under --out


@pytest.mark.parametrize("extra,needles", [
    (["--kinds", "vanilla,lstm9"], ["--kinds", "unknown lstm9", "stacked2"]),
    (["--activations", "softmax"], ["--activations", "unknown softmax"]),
    (["--windows", "10,400"], ["--windows", "400 longer than the shortest trajectory", "300 poses"]),
])
def test_bad_search_arguments_give_one_line(tmp_path: Path, extra: list[str], needles: list[str]) -> None:
    data = _dataset(tmp_path / "ds", count=3)
    assert_clean_error(slamscope("search", str(data), "--out", str(tmp_path / "out"), "--grid", "tiny", *extra), *needles)
    assert not (tmp_path / "out").exists()


def test_search_of_a_missing_dataset(tmp_path: Path) -> None:
    assert_clean_error(slamscope("search", str(tmp_path / "none"), "--out", str(tmp_path / "out")), "dataset.json", "not found")
