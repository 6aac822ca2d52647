"""What several commands' parsers share."""

from __future__ import annotations

import argparse

from app.argtypes import COUNT, NON_NEGATIVE, POSITIVE, SYSTEMATIC_ERROR
from model.windows import ENCODINGS

# The simulator's error sources beyond the constant calibration (slam.sim.odometry.OdometryNoise; off
# by default), as simulate and dataset take them: each flag's destination, an OdometryNoise field.
ERROR_SOURCES = ("radius_drift", "drift_distance", "slip_patches", "slip", "slip_radius", "turn_skid")


def add_encoding(p: argparse.ArgumentParser) -> None:
    """--encoding, as experiment and search take it."""
    p.add_argument("--encoding", choices=ENCODINGS, default="increments",
                   help="increments (default: a zero-initialised correction of the last motion, the poses integrated "
                   "from the first), residual (one of the last pose), relative, or absolute (the paper's output, the "
                   "reference); the stream methods always use increments")


def override(settings: object, args: argparse.Namespace, flags: dict[str, str | tuple[str, ...]]) -> None:
    """Each flag given (not None) sets the settings' attribute at its dotted path (or paths), after a
    preset: flags override single values of it."""
    for flag, paths in flags.items():
        value = getattr(args, flag)
        if value is None:
            continue
        for path in (paths,) if isinstance(paths, str) else paths:
            *parents, name = path.split(".")
            target = settings
            for parent in parents:
                target = getattr(target, parent)
            setattr(target, name, value)


def add_error_sources(p: argparse.ArgumentParser) -> None:
    """The flags of the simulator's stateful and non-linear error sources (ERROR_SOURCES)."""
    p.add_argument("--radius-drift", type=SYSTEMATIC_ERROR, help="the wheel radius error grows by this fraction over "
                   "the drive (1 - exp(-distance / --drift-distance)): a calibration that drifts (default 0, off)")
    p.add_argument("--drift-distance", type=POSITIVE, help="metres driven over which --radius-drift builds up (default 20)")
    p.add_argument("--slip-patches", type=COUNT, help="slippery floor patches on the drive, where the wheels spin "
                   "--slip more than the robot moves (default none)")
    p.add_argument("--slip", type=NON_NEGATIVE, help="how much more the wheels turn on a patch (default 0.3)")
    p.add_argument("--slip-radius", type=POSITIVE, help="a patch's radius, metres (default 0.6)")
    p.add_argument("--turn-skid", type=NON_NEGATIVE, help="turns over-counted in proportion to their rate: by this "
                   "share of themselves at 0.02 rad a frame (default 0, off)")


def error_sources(args: argparse.Namespace) -> dict[str, float]:
    """The error sources' flags given (ERROR_SOURCES), by OdometryNoise field."""
    return {k: getattr(args, k) for k in ERROR_SOURCES if getattr(args, k) is not None}
