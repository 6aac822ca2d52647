"""Trained models shipped with slamscope: each `NAME.pt` (a state dict) with `NAME.json` beside it
(window, normalisation, training data and seeds, validation and test ATE). They are made by
`scripts/train_shipped.sh` (paper-room, pioneer) and `scripts/train_turn_skid.sh` (paper-room-turn-skid).
model.robot.model_for picks one for a robot."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from slam.core.errors import InputError


def shipped_models() -> list[str]:
    folder = resources.files("model.shipped")
    return sorted(p.name[:-3] for p in folder.iterdir() if p.name.endswith(".pt"))


def model_path(name_or_path: str | Path) -> Path:
    """A checkpoint by a shipped model's name (e.g. "paper-room") or by its path (a name with a suffix
    or a folder in it): the one lookup that `correct`, `export-map` and the app share."""
    text = str(name_or_path)
    if Path(text).suffix or "/" in text:
        return Path(text)
    return shipped_model(text)


def shipped_model(name: str) -> Path:
    path = Path(str(resources.files("model.shipped") / f"{name}.pt"))
    if not path.exists():
        found = ", ".join(shipped_models()) or "none yet"
        raise InputError(f"no shipped model {name!r} (shipped: {found}); pass --model CKPT")
    return path
