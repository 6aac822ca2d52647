"""The built-in demo: a simulated paper-room sequence, made on first use and cached."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from slam.io.cache import default_cache_dir


def demo_sequence(frames: int = 900, seed: int = 7, trajectory: str = "loop", world: str = "paper-room",
                  preset: str | None = None, report: Callable[[str, float], None] | None = None) -> Path:
    """The cached demo sequence of these settings; `preset` (slam.presets) its simulation's error sources;
    `report` hears the simulation's progress (slam.sim.simulate)."""
    from slam.sim.simulate import SimulationSettings, simulate

    name = f"{world}-{trajectory}-seed{seed}-{frames}" + (f"-{preset}" if preset else "")
    sequence = default_cache_dir() / "demo" / name
    if not (sequence / "simulation.json").exists():
        print(f"simulating the demo sequence into {sequence} (once; later runs reuse it)")
        settings = SimulationSettings(world=world, trajectory=trajectory, frames=int(frames), seed=int(seed))
        if preset:
            from slam.presets import apply_simulation_preset

            apply_simulation_preset(settings, preset)
        simulate(settings, sequence, report=report)
    return sequence
