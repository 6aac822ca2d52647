"""The block render that `slamscope dataset` uses by default (a ray per 3 x 3 pixels): its images
are the full render's at the blocks' centres, and the observations it leads to keep the full
render's error: the occlusion error that the correction models learn."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import slamscope

from slam.core.camera import SIMULATED
from slam.pipeline import RunSettings, frontend_for
from slam.sim.render import FAST_RENDER_STEP, DepthNoise, Renderer
from slam.sim.simulate import SimulatedSequence, SimulationSettings
from slam.sim.world import load_world

NO_NOISE = DepthNoise(axial_a=0.0, axial_b=0.0, lateral_px=0.0, min_range=0.0, max_range=np.inf)


def test_block_render_is_the_full_render_at_the_block_centres() -> None:
    world, pose, k = load_world("paper-room"), np.array([-3.0, -3.0, 0.3]), FAST_RENDER_STEP
    full = Renderer(world, SIMULATED, NO_NOISE)
    fast = Renderer(world, SIMULATED, NO_NOISE, step=k)
    rgb, depth, instances = full.render(pose, np.random.default_rng(0))
    rgb_k, depth_k, instances_k = fast.render(pose, np.random.default_rng(0))
    assert rgb_k.shape == rgb.shape and depth_k.shape == depth.shape and instances_k.shape == instances.shape
    assert depth_k.dtype == np.float32 and instances_k.dtype == np.uint16
    # With k = 3 every block's centre is a pixel (the cut last column's is its one pixel, 639).
    v, u = np.meshgrid(np.arange(1, SIMULATED.height, k), np.minimum(np.arange(1, SIMULATED.width + 1, k),
                                                                     SIMULATED.width - 1), indexing="ij")
    assert np.array_equal(instances_k[v, u], instances[v, u])
    assert np.allclose(depth_k[v, u], depth[v, u], atol=1e-5)
    assert np.array_equal(rgb_k[v, u], rgb[v, u])
    # Every pixel of a block reads its centre.
    assert np.array_equal(instances_k[:, 3:6], np.repeat(instances_k[:, 4:5], 3, axis=1))
    assert len(np.unique(instances_k)) >= 3  # the view holds objects, not just walls


def test_block_render_noise_is_seeded_and_kinect_like() -> None:
    world, pose = load_world("paper-room"), np.array([-3.0, -3.0, 0.3])
    fast = Renderer(world, SIMULATED, step=FAST_RENDER_STEP)
    exact = Renderer(world, SIMULATED, NO_NOISE, step=FAST_RENDER_STEP).render(pose, np.random.default_rng(0))[1]
    _, a, ids_a = fast.render(pose, np.random.default_rng([4, 1, 0]), colour=False, depth_scale=5000.0)
    _, b, ids_b = fast.render(pose, np.random.default_rng([4, 1, 0]), colour=False, depth_scale=5000.0)
    _, c, _ = fast.render(pose, np.random.default_rng([4, 1, 1]), colour=False, depth_scale=5000.0)
    assert np.array_equal(a, b) and np.array_equal(ids_a, ids_b) and not np.array_equal(a, c)
    assert np.allclose(a * 5000.0, np.rint(a * 5000.0), atol=1e-3)  # as a 16-bit PNG holds it
    n = DepthNoise()
    both = (a > 0) & (exact > 0)
    sigma = n.axial_a + n.axial_b * (exact[both] - n.axial_z0) ** 2
    err = (a - exact)[both] / sigma
    # The axial noise: a Gaussian's median |z| is 0.674; a few readings cross an edge (lateral).
    assert abs(np.median(err)) < 0.05 and 0.6 < np.median(np.abs(err)) < 0.75
    assert 0 < np.mean(np.abs(err) > 20) < 0.02
    assert ((a == 0) | ((a >= n.min_range) & (a <= n.max_range))).all()  # the Kinect's range


def _errors(frames: int, seed: int) -> dict[int, dict[str, np.ndarray]]:
    """Observation errors of the full and the block render on a loop and a random trajectory,
    measured against the same truth (the full render's sequence)."""
    out: dict[int, list[dict[str, np.ndarray]]] = {1: [], FAST_RENDER_STEP: []}
    for kind in ("loop", "random"):
        settings = SimulationSettings(world="paper-room", trajectory=kind, frames=frames, seed=seed)
        truth = SimulatedSequence(settings)
        for step in out:
            sequence = truth if step == 1 else SimulatedSequence(settings, step)
            run_settings = RunSettings()
            run_settings.detector.seed = seed
            frontend = frontend_for(sequence, run_settings, cache_dir=None)
            out[step].append(truth.observation_errors(frontend.records))
    return {step: {key: np.concatenate([e[key] for e in errs]) for key in errs[0]} for step, errs in out.items()}


def test_block_render_keeps_the_observation_error() -> None:
    errors = _errors(frames=80, seed=1)
    full, fast = errors[1], errors[FAST_RENDER_STEP]
    print()
    for key in ("to_visible", "to_centre"):
        for name, e in (("full", full), ("fast", fast)):
            x = e[key]
            print(f"{key:10s} {name}: {len(x)} observations, mean {100 * x.mean():.2f} cm, "
                  f"median {100 * np.median(x):.2f} cm, p90 {100 * np.percentile(x, 90):.2f} cm")
        # The tolerance: 10 % or 1 cm, whichever is larger, on the mean and the 90th percentile.
        for stat in (np.mean, lambda x: np.percentile(x, 90)):
            a, b = stat(full[key]), stat(fast[key])
            assert abs(a - b) <= max(0.1 * a, 0.01), (key, a, b)
    assert len(fast["frame"]) == pytest.approx(len(full["frame"]), rel=0.05)
    # The same observation (frame, object) moves by a pixel at most (a block's reading is
    # back-projected through the pixel the segmenter samples): millimetres.
    where = {(f, i): p for f, i, p in zip(full["frame"], full["instance"], full["point"], strict=True)}
    moved = np.array([np.linalg.norm(where[(f, i)] - p) for f, i, p in
                      zip(fast["frame"], fast["instance"], fast["point"], strict=True) if (f, i) in where])
    assert len(moved) > 0.9 * len(full["frame"]) and np.median(moved) < 0.01


def _dataset(tmp_path: Path, name: str, *flags: str) -> tuple[dict, dict[str, dict[str, np.ndarray]]]:
    out = tmp_path / name
    result = slamscope("dataset", "--count", "2", "--frames", "12", "--seed", "3", "--out", str(out), *flags)
    assert result.returncode == 0, result.stderr
    meta = json.loads((out / "dataset.json").read_text())
    arrays = {}
    for t in meta["trajectories"]:
        with np.load(out / f"{t['name']}.npz") as z:
            arrays[t["name"]] = {k: z[k] for k in z.files}
    return meta, arrays


def test_dataset_renders_fast_by_default_and_records_it(tmp_path: Path) -> None:
    meta, fast = _dataset(tmp_path, "fast")
    assert meta["render_step"] == FAST_RENDER_STEP
    assert all(t["params"]["render_step"] == FAST_RENDER_STEP for t in meta["trajectories"])
    assert [t["params"]["simulation"]["seed"] for t in meta["trajectories"]] == [3, 4]
    meta_full, full = _dataset(tmp_path, "full", "--full-render")
    assert meta_full["render_step"] == 1 and all(t["params"]["render_step"] == 1 for t in meta_full["trajectories"])
    assert fast.keys() == full.keys()
    for name in fast:  # the same trajectories and ground truth; the estimates differ a little
        assert np.array_equal(fast[name]["ground_truth"], full[name]["ground_truth"])
        assert np.abs(fast[name]["slam"][:, :2] - full[name]["slam"][:, :2]).max() < 0.05


def test_dataset_on_a_ray_cluster_gives_the_same_pairs(tmp_path: Path) -> None:
    # "local" starts a Ray of this machine's own: the path a cluster's address takes, tasks and all.
    meta_pool, pool = _dataset(tmp_path, "pool")
    meta_ray, ray = _dataset(tmp_path, "ray", "--address", "local")
    assert meta_ray == meta_pool
    assert pool.keys() == ray.keys()
    for name in pool:
        for key in pool[name]:
            assert np.array_equal(pool[name][key], ray[name][key])
