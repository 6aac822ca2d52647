"""Trained models shipped with slamscope: each `NAME.pt` (a state dict) with `NAME.json` beside it
(window, normalisation, training data and seeds, validation and test ATE). They are made by
`scripts/train_shipped.sh`."""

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


def model_for(robot: dict | None) -> str | None:
    """The shipped model made for exactly this robot (model.robot: its world, back-end preset, wheel
    odometry and camera; `robot` from model.robot.sequence_robot), if any. A correction learns one
    robot's errors (the paper-room model, made at --preset paper, is mostly its wheels'
    miscalibration), and on another robot it adds them: on the default demo, made without the
    preset, it takes iSAM2's 0.040 m to 0.288 m. So a model is picked for a sequence only where the
    robot is the one it learned, in a world it learned it in."""
    import json

    from model.robot import same_robot

    for name in shipped_models():
        try:
            meta = json.loads(shipped_model(name).with_suffix(".json").read_text())
        except (OSError, ValueError):
            continue
        if same_robot(meta, robot):
            return name
    return None
