"""Trained models shipped with slamscope: each `NAME.pt` (a state dict) with `NAME.json` beside it
(window, normalisation, training data and seeds, validation and test ATE). They are made by
`scripts/train_shipped.sh`."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from slam.errors import InputError


def shipped_models() -> list[str]:
    folder = resources.files("model.shipped")
    return sorted(p.name[:-3] for p in folder.iterdir() if p.name.endswith(".pt"))


def shipped_model(name: str) -> Path:
    path = Path(str(resources.files("model.shipped") / f"{name}.pt"))
    if not path.exists():
        found = ", ".join(shipped_models()) or "none yet"
        raise InputError(f"no shipped model {name!r} (shipped: {found}); pass --model CKPT")
    return path
