"""Frames decoded ahead on other threads (slam.sources.frames_ahead): the same frames and the same
run outputs as without, and a damaged file named where its frame comes, never earlier."""

from __future__ import annotations

import filecmp
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from slam.core.errors import InputError
from slam.core.progress import SILENT
from slam.io.prefetch import PREFETCH_ENV, frames_ahead
from slam.io.sources import open_sequence
from slam.pipeline import RunSettings, run


def _listed(seq: Path, listing: str, frame: int) -> Path:
    """Frame `frame`'s file in rgb.txt or depth.txt (after their 2 comment lines)."""
    return seq / (seq / listing).read_text().splitlines()[2 + frame].split()[1]


def test_prefetched_frames_are_the_plain_frames(short_sequence: Path) -> None:
    seq = open_sequence(short_sequence)
    assert seq.concurrent_reads
    every = list(range(0, len(seq), 7))
    for frame in frames_ahead(seq, lambda _: ("depth", "instances"), every):
        plain = seq.frame(frame.index)
        assert frame.stamp == plain.stamp
        assert np.array_equal(frame.depth(), plain.depth()) and frame.depth().dtype == np.float32
        assert np.array_equal(frame.instances(), plain.instances())
        assert np.array_equal(frame.rgb(), plain.rgb())  # not asked for ahead: decoded lazily, as before


def test_a_damaged_file_is_named_at_its_own_frame(short_sequence: Path, tmp_path: Path) -> None:
    copy = tmp_path / "seq"
    shutil.copytree(short_sequence, copy)
    depth = _listed(copy, "depth.txt", 10)
    depth.write_bytes(depth.read_bytes()[: depth.stat().st_size // 2])
    _listed(copy, "rgb.txt", 14).unlink()
    seq = open_sequence(copy)
    used = []
    with pytest.raises(InputError, match=depth.name):
        for frame in frames_ahead(seq, lambda _: ("depth",)):
            frame.depth()
            used.append(frame.index)
    assert used == list(range(10))  # frames 0-9 came first, although frame 10 was decoded while they were used
    # A file that Sequence.frame itself checks (the colour PNG) is named at its frame too, not 8 frames early.
    used = []
    with pytest.raises(InputError, match="not found"):
        for frame in frames_ahead(seq, lambda _: ()):
            used.append(frame.index)
    assert used == list(range(14))


def test_run_outputs_are_the_same_without_prefetching(short_sequence: Path, tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    settings = RunSettings()
    settings.detector.box_jitter, settings.segmentation.cluster_tolerance = 5.0, 0.06  # not the cached defaults
    run(short_sequence, tmp_path / "ahead", settings, use_cache=False, progress=SILENT)
    monkeypatch.setenv(PREFETCH_ENV, "0")
    run(short_sequence, tmp_path / "plain", settings, use_cache=False, progress=SILENT)
    names = sorted(p.relative_to(tmp_path / "ahead") for p in (tmp_path / "ahead").rglob("*") if p.is_file())
    assert names == sorted(p.relative_to(tmp_path / "plain") for p in (tmp_path / "plain").rglob("*") if p.is_file())
    assert any(str(n).startswith("records") for n in names)
    for name in names:
        a, b = tmp_path / "ahead" / name, tmp_path / "plain" / name
        if name.name == "metrics.json":
            ma, mb = json.loads(a.read_text()), json.loads(b.read_text())
            assert ma.pop("timing").keys() == mb.pop("timing").keys()
            assert ma == mb
        else:
            assert filecmp.cmp(a, b, shallow=False), name
