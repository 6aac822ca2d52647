"""`slamscope simulate`: its parser and what it runs."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.argtypes import COUNT, SYSTEMATIC_ERROR, ZERO_OR_MORE
from app.commands.common import add_error_sources, error_sources, override
from slam.presets import PRESETS


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="write a simulated TUM-format RGB-D sequence")
    p.add_argument("--world", default="paper-room", help="built-in world name, a world .json, or 'around' "
                   "(objects placed around the trajectory)")
    p.add_argument("--trajectory", default="loop", help="loop or random")
    p.add_argument("--trajectory-from", metavar="FILE", help="a TUM ground truth to drive along instead")
    p.add_argument("--frames", type=COUNT, default=900, help="frames at 30 Hz (with --trajectory-from: at most)")
    p.add_argument("--seed", type=ZERO_OR_MORE, default=0)
    p.add_argument("--wheel-radius-error", type=SYSTEMATIC_ERROR, help="systematic odometry error (fraction)")
    p.add_argument("--wheelbase-error", type=SYSTEMATIC_ERROR, help="systematic odometry error (fraction)")
    p.add_argument("--preset", choices=PRESETS, help="paper: the paper's odometry error (wheelbase 10 %%, wheel radius "
                   "5 %%); flags given with it override its values")
    add_error_sources(p)
    p.add_argument("--out", required=True, type=Path)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from slam.sim.simulate import SimulationSettings, apply_simulation_preset, simulate

    settings = SimulationSettings(world=args.world, trajectory=args.trajectory, trajectory_from=args.trajectory_from,
                                  frames=args.frames, seed=args.seed)
    if args.preset:
        apply_simulation_preset(settings, args.preset)
    override(settings, args, {"wheel_radius_error": "odometry_noise.wheel_radius_error",
                              "wheelbase_error": "odometry_noise.wheelbase_error"})
    for key, value in error_sources(args).items():
        setattr(settings.odometry_noise, key, value)
    out = simulate(settings, args.out)
    print(f"wrote {out}")
    return 0
