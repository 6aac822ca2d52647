"""The built-in demo: a simulated paper-room sequence, made on first use and cached."""

from __future__ import annotations

from pathlib import Path

from slam.pipeline import default_cache_dir


def demo_sequence(frames: int = 900, seed: int = 7, trajectory: str = "loop", world: str = "paper-room") -> Path:
    from slam.sim.simulate import SimulationSettings, simulate

    name = f"{world}-{trajectory}-seed{seed}-{frames}"
    sequence = default_cache_dir() / "demo" / name
    if not (sequence / "simulation.json").exists():
        print(f"simulating the demo sequence into {sequence} (once; later runs reuse it)")
        simulate(SimulationSettings(world=world, trajectory=trajectory, frames=int(frames), seed=int(seed)), sequence)
    return sequence
