"""The built-in demo: a simulated paper-room sequence, made on first use and cached."""

from __future__ import annotations

from pathlib import Path

from slam.core.progress import TERMINAL, Progress
from slam.io.cache import default_cache_dir


def demo_sequence(frames: int = 900, seed: int = 7, trajectory: str = "loop", world: str = "paper-room",
                  preset: str | None = None, progress: Progress = TERMINAL) -> Path:
    """The cached demo sequence of these settings; `preset` (slam.presets) its simulation's error sources;
    `progress` hears the simulation's (slam.sim.simulate)."""
    from slam.sim.simulate import SimulationSettings, apply_simulation_preset, simulate

    name = f"{world}-{trajectory}-seed{seed}-{frames}" + (f"-{preset}" if preset else "")
    sequence = default_cache_dir() / "demo" / name
    if not (sequence / "simulation.json").exists():
        print(f"simulating the demo sequence into {sequence} (once; later runs reuse it)")
        settings = SimulationSettings(world=world, trajectory=trajectory, frames=int(frames), seed=int(seed))
        if preset:
            apply_simulation_preset(settings, preset)
        simulate(settings, sequence, progress)
    return sequence
