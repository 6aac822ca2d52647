"""Detector, segmentation and observation on rendered frames (real open3d ray casting and clustering)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from slam.core.errors import InputError
from slam.core.types import Cluster, Detection
from slam.frontend.detect import SimulatedDetector, SimulatedDetectorSettings
from slam.frontend.segment import (
    AT_THE_EDGE,
    EuclideanClusterSegmenter,
    ObservationSettings,
    SegmentationSettings,
    Unclustered,
    observe,
)
from slam.io.sources import open_sequence


def _objects(seq) -> dict[int, dict]:
    return {int(o["id"]): o for o in seq.world["objects"]}


def test_simulated_detector_boxes_cover_the_visible_part(short_sequence: Path) -> None:
    seq = open_sequence(short_sequence)
    labels = {k: o["label"] for k, o in _objects(seq).items()}
    exact = SimulatedDetector(labels, SimulatedDetectorSettings(miss_rate=0, box_jitter=0, false_positive_rate=0,
                                                                label_confusion=0))
    found = 0
    for i in range(0, len(seq), 10):
        frame = seq.frame(i)
        instances = frame.instances()
        for d in exact.detect(frame):
            rows, cols = np.nonzero(instances == d.instance)
            assert d.box == (cols.min(), rows.min(), cols.max() + 1, rows.max() + 1)
            assert d.label == labels[d.instance]
            found += 1
    assert found > 10


def test_detector_is_seeded_per_frame_and_its_noise_acts(short_sequence: Path) -> None:
    seq = open_sequence(short_sequence)
    labels = {k: o["label"] for k, o in _objects(seq).items()}
    noisy = SimulatedDetectorSettings(miss_rate=0.5, box_jitter=8, false_positive_rate=3.0)
    a = SimulatedDetector(labels, noisy).detect(seq.frame(40))
    b = SimulatedDetector(labels, noisy).detect(seq.frame(40))
    assert [d.as_dict() for d in a] == [d.as_dict() for d in b]
    false = sum(d.instance == -1 for i in range(0, 60, 5) for d in SimulatedDetector(labels, noisy).detect(seq.frame(i)))
    assert false > 10
    never = SimulatedDetectorSettings(miss_rate=1.0, false_positive_rate=0.0)
    assert SimulatedDetector(labels, never).detect(seq.frame(40)) == []


def test_cluster_centroid_lies_on_the_object(short_sequence: Path) -> None:
    seq = open_sequence(short_sequence)
    objects = _objects(seq)
    labels = {k: o["label"] for k, o in objects.items()}
    detector = SimulatedDetector(labels, SimulatedDetectorSettings(miss_rate=0, box_jitter=0, false_positive_rate=0,
                                                                   label_confusion=0))
    segmenter = EuclideanClusterSegmenter(seq.camera)
    errors = {"bottle": [], "tvmonitor": []}
    for i in range(0, len(seq), 4):
        frame = seq.frame(i)
        depth, gt = frame.depth(), seq.ground_truth[i]
        for d in detector.detect(frame):
            cluster = segmenter.segment(depth, d)
            if not isinstance(cluster, Cluster):
                continue
            obs = observe(cluster, 0, d.label, ObservationSettings())
            o = objects[d.instance]
            errors[d.label].append(np.hypot(*(obs.point_in(gt) - [o["x"], o["y"]])))
            assert obs.sigma_range > 0 and obs.sigma_bearing > 0
    # A bottle's visible surface is its near half: centroid within a few cm of its axis.
    assert len(errors["bottle"]) > 5 and np.median(errors["bottle"]) < 0.06
    assert len(errors["tvmonitor"]) > 5 and np.median(errors["tvmonitor"]) < 0.15


def test_no_observation_where_the_box_has_no_depth() -> None:
    from slam.core.camera import SIMULATED

    segmenter = EuclideanClusterSegmenter(SIMULATED, SegmentationSettings())
    depth = np.zeros((480, 640), np.float32)
    assert isinstance(segmenter.segment(depth, Detection((200, 200, 300, 300), "bottle", 0.9)), Unclustered)
    depth[150:350, 150:350] = 2.0  # a flat patch 2 m ahead, well inside the box's centre
    cluster = segmenter.segment(depth, Detection((200, 200, 300, 300), "bottle", 0.9))
    assert isinstance(cluster, Cluster) and cluster.centroid[0] == pytest.approx(2.1, abs=1e-3)  # 0.1 m mount offset
    # Cut by the image's edge: skipped.
    assert segmenter.segment(depth, Detection((0, 200, 300, 300), "bottle", 0.9)) == AT_THE_EDGE


def test_nearest_cluster_that_spans_the_box_wins() -> None:
    from slam.core.camera import SIMULATED

    segmenter = EuclideanClusterSegmenter(SIMULATED)
    depth = np.full((480, 640), 4.0, np.float32)  # a wall behind
    depth[200:300, 200:300] = 2.0  # the object, filling its box
    depth[200:300, 240:250] = 1.0  # a thin pole in front of it
    cluster = segmenter.segment(depth, Detection((200, 200, 300, 300), "tvmonitor", 0.9))
    assert isinstance(cluster, Cluster) and cluster.centroid[0] == pytest.approx(2.1, abs=0.02)


def test_detector_refuses_a_sequence_without_instances(tmp_path: Path, short_sequence: Path) -> None:
    import shutil

    copy = tmp_path / "no-instances"
    shutil.copytree(short_sequence, copy)
    shutil.rmtree(copy / "instances")
    seq = open_sequence(copy)
    with pytest.raises(InputError, match="instance ids"):
        SimulatedDetector({1: "bottle"}).detect(seq.frame(0))


def test_the_visible_parts_are_counted_as_a_sort_would_count_them() -> None:
    """`visible` counts ids by OpenCV's histogram (not np.unique's sort) and keeps the last image's answer:
    against np.unique on an image with ids up to 16 bits' top, one at the pixel limit and one below it,
    and an id the world does not know; a changed copy gets its own answer."""
    rng = np.random.default_rng(3)
    image = np.zeros((48, 64), np.uint16)
    image[5:20, 3:13] = 7  # 150 pixels: at min_pixels
    image[30:44, 40:50] = 65535  # 140: below it
    image[2:40, 50:60] = 11
    image[25:30, 0:40] = 12  # not in the world
    image[rng.integers(44, 48, 40), rng.integers(0, 64, 40)] = 11  # scattered pixels below the rest widen its box
    labels = {7: "bottle", 11: "tvmonitor", 65535: "bottle"}
    detector = SimulatedDetector(labels, SimulatedDetectorSettings(min_pixels=150))

    def by_sort(img: np.ndarray) -> list[tuple[int, int, tuple[int, int, int, int]]]:
        ids, counts = np.unique(img, return_counts=True)
        out = []
        for obj, count in zip(ids.tolist(), counts.tolist(), strict=True):
            if obj != 0 and count >= 150 and obj in labels:
                rows, cols = np.nonzero(img == obj)
                out.append((obj, count, (int(cols.min()), int(rows.min()), int(cols.max()) + 1, int(rows.max()) + 1)))
        return out

    found = [(p.id, p.pixels, p.box) for p in detector.visible(image)]
    assert found == by_sort(image) and [f[0] for f in found] == [7, 11]
    assert detector.visible(image) == detector.visible(image)  # the kept answer, as a list of its own
    detector.visible(image).clear()
    assert [(p.id, p.pixels, p.box) for p in detector.visible(image)] == found
    changed = image.copy()
    changed[30:44, 38:50] = 65535  # now 168 pixels
    assert [(p.id, p.pixels, p.box) for p in detector.visible(changed)] == by_sort(changed)
    assert 65535 in [p.id for p in detector.visible(changed)]
    import pickle

    assert pickle.loads(pickle.dumps(detector))._last_visible is None  # a worker gets the detector, not the image
