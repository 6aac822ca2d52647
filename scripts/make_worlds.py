"""Writes the built-in worlds (slam/sim/worlds/*.json). Run: python scripts/make_worlds.py

The layouts are written out by hand here so that the JSON files are reproducible and reviewable.
"""

import json
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent.parent / "slam" / "sim" / "worlds"
N, S, E, W = -np.pi / 2, np.pi / 2, np.pi, 0.0  # yaw that faces into the room from that wall
MONITOR = {"label": "tvmonitor", "size": [0.55, 0.06, 0.35], "elevation": 0.55}
BOTTLE = {"label": "bottle", "size": [0.08, 0.08, 0.30]}


def rounded_loop(x: float, y: float) -> list[list[float]]:
    """Waypoints of a rectangle +-x, +-y with cut corners, counter-clockwise."""
    c = 0.8
    return [[x - c, -y], [x, -y + c], [x, y - c], [x - c, y], [-x + c, y], [-x, y - c], [-x, -y + c], [-x + c, -y]]


def paper_room() -> dict:
    objects = []

    def add(template: dict, x: float, y: float, yaw: float) -> None:
        objects.append({"id": len(objects) + 1, **template, "x": x, "y": y, "yaw": round(yaw, 4)})

    # 19 TV monitors: 12 along the walls, 7 on the central island.
    for x in (-4.5, -1.5, 1.5, 4.5):
        add(MONITOR, x, 4.6, N)
        add(MONITOR, x, -4.6, S)
    for y in (-2.0, 2.0):
        add(MONITOR, 6.1, y, E)
        add(MONITOR, -6.1, y, W)
    for x in (-2.4, 0.0, 2.4):
        add(MONITOR, x, 0.9, S)
    for x in (-1.2, 1.2):
        add(MONITOR, x, -0.9, N)
    add(MONITOR, 3.2, 0.0, W)
    add(MONITOR, -3.2, 0.0, E)
    # 18 bottles: 12 along the walls, 6 on the island (they hide and are hidden by monitors).
    for x in (-3.0, 0.0, 3.0):
        add(BOTTLE, x, 4.5, N)
        add(BOTTLE, x, -4.5, S)
    for y in (-3.5, 0.0, 3.5):
        add(BOTTLE, 6.0, y, E)
        add(BOTTLE, -6.0, y, W)
    for x, y in ((-1.2, 0.8), (1.2, 0.8), (-2.4, -0.8), (0.0, -0.8), (2.4, -0.8), (0.0, 0.0)):
        add(BOTTLE, x, y, 0.0)
    return {"name": "paper-room", "description": "The paper's 13 x 10 m room: 19 TV monitors and 18 bottles.",
            "bounds": [-6.5, -5.0, 6.5, 5.0], "wall_height": 2.5,
            "routes": {"loop": rounded_loop(4.3, 3.0)}, "objects": objects}


def office() -> dict:
    objects = []

    def add(label: str, size: list[float], x: float, y: float, yaw: float) -> None:
        objects.append({"id": len(objects) + 1, "label": label, "size": size, "x": x, "y": y, "yaw": round(yaw, 4)})

    chair, table = [0.45, 0.45, 0.9], [1.2, 0.7, 0.75]
    plant, person = [0.5, 0.5, 0.9], [0.45, 0.3, 1.72]
    for x in (-3.0, 0.0, 3.0):
        add("diningtable", table, x, 3.4, N)
        add("chair", chair, x - 0.3, 2.8, N)
        add("diningtable", table, x, -3.4, S)
        add("chair", chair, x + 0.3, -2.8, S)
    for y in (-1.5, 1.5):
        add("pottedplant", plant, 4.6, y, E)
        add("pottedplant", plant, -4.6, y, W)
    add("person", person, 4.5, 0.0, E)
    add("person", person, -4.5, 0.0, W)
    # The central island: a table with chairs, a plant and a person standing by it.
    add("diningtable", table, 0.0, 0.0, S)
    add("chair", chair, -0.9, 0.0, W)
    add("chair", chair, 0.9, 0.0, E)
    add("pottedplant", plant, -1.8, 0.3, 0.0)
    add("person", person, 1.8, -0.3, E)
    add("pottedplant", plant, 4.5, 3.4, E)
    add("pottedplant", plant, -4.5, -3.4, W)
    return {"name": "office", "description": "A 10 x 8 m office: tables, chairs, potted plants and standing persons.",
            "bounds": [-5.0, -4.0, 5.0, 4.0], "wall_height": 2.5,
            "routes": {"loop": rounded_loop(3.2, 1.5)}, "objects": objects}


if __name__ == "__main__":
    OUT.mkdir(parents=True, exist_ok=True)
    for world in (paper_room(), office()):
        (OUT / f"{world['name']}.json").write_text(json.dumps(world, indent=1) + "\n")
        print(world["name"], len(world["objects"]), "objects")
