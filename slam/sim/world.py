"""Worlds: rooms with walls and labelled objects, as JSON, and their triangle meshes.

Labels are COCO names (as YOLO prints them) so a simulated and a real detector agree.
An object is its footprint centre (x, y), yaw, size [width, depth, height] and, for
monitors, the height of the screen's lower edge (`elevation`).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import open3d as o3d

from slam.core.checks import is_int, is_number, quoted
from slam.core.errors import InputError
from slam.io.formats import read_json

LABEL_COLOURS = {
    "tvmonitor": (40, 40, 48),
    "bottle": (40, 150, 60),
    "chair": (170, 90, 40),
    "diningtable": (150, 120, 80),
    "pottedplant": (60, 160, 70),
    "person": (200, 150, 130),
}
WALL_COLOUR = (200, 200, 190)
FLOOR_COLOUR = (150, 150, 160)


@dataclass
class WorldObject:
    id: int  # instance id, >= 1 (0 is walls and floor)
    label: str
    x: float
    y: float
    yaw: float
    size: tuple[float, float, float]
    elevation: float = 0.0

    @property
    def radius(self) -> float:
        """Radius of the footprint's bounding circle."""
        return 0.5 * float(np.hypot(self.size[0], self.size[1]))

    def as_dict(self) -> dict:
        d = {"id": self.id, "label": self.label, "x": round(self.x, 4), "y": round(self.y, 4),
             "yaw": round(self.yaw, 4), "size": [round(s, 4) for s in self.size]}
        if self.elevation:
            d["elevation"] = round(self.elevation, 4)
        return d


@dataclass
class World:
    name: str
    bounds: tuple[float, float, float, float]  # xmin, ymin, xmax, ymax (inner faces of the walls)
    objects: list[WorldObject]
    wall_height: float = 2.5
    routes: dict[str, list[list[float]]] | None = None  # named waypoint loops

    def as_dict(self) -> dict:
        return {"name": self.name, "bounds": list(self.bounds), "wall_height": self.wall_height,
                "routes": self.routes or {}, "objects": [o.as_dict() for o in self.objects]}

    def labels(self) -> dict[int, str]:
        return {o.id: o.label for o in self.objects}

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Distance from each (N,2) point to the nearest object footprint circle or wall."""
        xmin, ymin, xmax, ymax = self.bounds
        walls = np.minimum.reduce([points[:, 0] - xmin, xmax - points[:, 0], points[:, 1] - ymin, ymax - points[:, 1]])
        if not self.objects:
            return walls
        centres = np.array([[o.x, o.y] for o in self.objects])
        radii = np.array([o.radius for o in self.objects])
        d = np.linalg.norm(points[:, None, :] - centres[None], axis=2) - radii[None]
        return np.minimum(walls, d.min(axis=1))


def builtin_worlds() -> list[str]:
    folder = resources.files("slam.sim") / "worlds"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".json"))


MAX_INSTANCE_ID = 65535  # instance ids are written as 16-bit PNGs


def _numbers(v: object, n: int) -> bool:
    return isinstance(v, list) and len(v) == n and all(is_number(x) for x in v)


def world_from_dict(d: object, source: str) -> World:
    """A world from its JSON, every value checked first: a bad file is one line naming it (and the
    object), not an error deep inside open3d's mesh building or the renderer."""
    if not isinstance(d, dict) or any(k not in d for k in ("name", "bounds", "objects")):
        raise InputError(f"{source}: not a world file (expected a JSON object with name, bounds and objects)")
    if not isinstance(d["name"], str):
        raise InputError(f"{source}: \"name\" must be a string, found {quoted(d['name'])}")
    bounds = d["bounds"]
    if not _numbers(bounds, 4):
        raise InputError(f"{source}: \"bounds\" must be 4 numbers [xmin, ymin, xmax, ymax], found {quoted(bounds)}")
    if not (bounds[0] < bounds[2] and bounds[1] < bounds[3]):
        raise InputError(f"{source}: \"bounds\" {bounds} are inverted or empty; expected xmin < xmax and ymin < ymax")
    wall_height = d.get("wall_height", 2.5)
    if not is_number(wall_height) or wall_height <= 0:
        raise InputError(f"{source}: \"wall_height\" must be a positive number (metres), found {quoted(wall_height)}")
    routes = d.get("routes") or {}
    if not isinstance(routes, dict):
        raise InputError(f"{source}: \"routes\" must be an object of named waypoint lists, found {quoted(routes)}")
    for name, points in routes.items():
        if not isinstance(points, list) or len(points) < 2 or not all(_numbers(p, 2) for p in points):
            raise InputError(f"{source}: route {quoted(name)} must be a list of at least 2 [x, y] waypoints")
    if not isinstance(d["objects"], list):
        raise InputError(f"{source}: \"objects\" must be a list, found {quoted(d['objects'])}")
    objects = [_object_from_dict(o, k, source) for k, o in enumerate(d["objects"])]
    ids = [o.id for o in objects]
    if len(set(ids)) != len(ids):
        twice = next(i for i in ids if ids.count(i) > 1)
        raise InputError(f"{source}: object id {twice} is used twice; expected every object's id to be its own")
    return World(d["name"], tuple(float(b) for b in bounds), objects, float(wall_height), routes)


def _object_from_dict(o: object, k: int, source: str) -> WorldObject:
    where = f"{source}: objects[{k}]"
    if not isinstance(o, dict) or any(key not in o for key in ("id", "label", "x", "y", "size")):
        raise InputError(f"{where}: expected an object with id, label, x, y and size (and yaw, elevation)")
    oid = o["id"]
    if not is_int(oid) or not 1 <= oid <= MAX_INSTANCE_ID:
        raise InputError(f"{where}: id must be an integer 1-{MAX_INSTANCE_ID} (0 is the walls and floor), found {quoted(oid)}")
    where = f"{source}: object {oid}"
    if not isinstance(o["label"], str) or o["label"] not in LABEL_COLOURS:
        raise InputError(f"{where} has unknown label {quoted(o['label'])}; expected one of {', '.join(LABEL_COLOURS)}")
    for key in ("x", "y", "yaw", "elevation"):
        if not is_number(o.get(key, 0.0)):
            raise InputError(f"{where}: {key} must be a number, found {quoted(o[key])}")
    size = o["size"]
    if not _numbers(size, 3) or min(size) <= 0:
        raise InputError(f"{where}: size must be 3 positive numbers [width, depth, height] (metres), found {quoted(size)}")
    if o.get("elevation", 0.0) < 0:
        raise InputError(f"{where}: elevation must be at least 0 (metres above the floor), found {quoted(o['elevation'])}")
    return WorldObject(oid, o["label"], float(o["x"]), float(o["y"]), float(o.get("yaw", 0.0)),
                       tuple(float(s) for s in size), float(o.get("elevation", 0.0)))


def load_world(name_or_path: str) -> World:
    """A built-in world by name (e.g. 'paper-room') or a world JSON file."""
    path = Path(name_or_path)
    if path.suffix == ".json" and path.exists():
        return world_from_dict(read_json(path), str(path))
    if name_or_path in builtin_worlds():
        ref = resources.files("slam.sim") / "worlds" / f"{name_or_path}.json"
        return world_from_dict(read_json(Path(str(ref))), name_or_path)
    raise InputError(
        f"unknown world {name_or_path!r}; expected one of {', '.join(builtin_worlds())}, 'around' or a world .json file"
    )


GENERATED_MIX = ("tvmonitor", "bottle", "chair", "diningtable", "pottedplant", "person")
TYPICAL_SIZE = {
    "tvmonitor": ((0.55, 0.06, 0.35), 0.55),
    "bottle": ((0.08, 0.08, 0.30), 0.0),
    "chair": ((0.45, 0.45, 0.9), 0.0),
    "diningtable": ((1.2, 0.7, 0.75), 0.0),
    "pottedplant": ((0.5, 0.5, 0.9), 0.0),
    "person": ((0.45, 0.3, 1.72), 0.0),
}


def generate_world_around(path_xy: np.ndarray, seed: int, count: int = 30, labels: tuple[str, ...] = GENERATED_MIX,
                          min_distance: float = 0.5, name: str = "around") -> World:
    """Objects at seeded positions at least `min_distance` from the path (footprint to path).

    The room is the path's bounding box plus 2 m; objects are drawn within 0.5-2.5 m of the
    path so that the camera sees them.
    """
    rng = np.random.default_rng(seed)
    lo, hi = path_xy.min(axis=0) - 2.0, path_xy.max(axis=0) + 2.0
    path = path_xy[:: max(1, len(path_xy) // 2000)]
    objects: list[WorldObject] = []
    tries = 0
    while len(objects) < count and tries < 20000:
        tries += 1
        label = labels[len(objects) % len(labels)]
        size, elevation = TYPICAL_SIZE[label]
        anchor = path[rng.integers(len(path))]
        angle, dist = rng.uniform(-np.pi, np.pi), rng.uniform(0.5, 2.5)
        xy = anchor + dist * np.array([np.cos(angle), np.sin(angle)])
        radius = 0.5 * float(np.hypot(size[0], size[1]))
        if np.any(xy - radius < lo + 0.1) or np.any(xy + radius > hi - 0.1):
            continue
        if np.min(np.linalg.norm(path - xy, axis=1)) - radius < min_distance:
            continue
        if any(np.hypot(o.x - xy[0], o.y - xy[1]) < o.radius + radius + 0.1 for o in objects):
            continue
        # Face the path, as a monitor on a desk faces the room.
        nearest = path[np.argmin(np.linalg.norm(path - xy, axis=1))]
        yaw = float(np.arctan2(nearest[1] - xy[1], nearest[0] - xy[0]))
        objects.append(WorldObject(len(objects) + 1, label, float(xy[0]), float(xy[1]), yaw, size, elevation))
    return World(name, (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])), objects)


# --- meshes -----------------------------------------------------------------------------


def _box(w: float, d: float, h: float, x: float = 0.0, y: float = 0.0, z: float = 0.0) -> o3d.geometry.TriangleMesh:
    """An axis-aligned box centred on (x, y) with its bottom at z; w along x, d along y."""
    m = o3d.geometry.TriangleMesh.create_box(w, d, h)
    m.translate((x - w / 2, y - d / 2, z))
    return m


def _cylinder(r: float, h: float, z: float = 0.0) -> o3d.geometry.TriangleMesh:
    m = o3d.geometry.TriangleMesh.create_cylinder(radius=r, height=h, resolution=16)
    m.translate((0, 0, z + h / 2))
    return m


def _sphere(r: float, z: float) -> o3d.geometry.TriangleMesh:
    m = o3d.geometry.TriangleMesh.create_sphere(radius=r, resolution=10)
    m.translate((0, 0, z))
    return m


def object_mesh(o: WorldObject) -> o3d.geometry.TriangleMesh:
    """The object's mesh in the world (parts built in the object's frame, x along its width,
    y its depth, the front facing +y rotated by yaw - pi/2 so that yaw is where it faces)."""
    w, d, h = o.size
    parts: list[o3d.geometry.TriangleMesh] = []
    if o.label == "tvmonitor":
        parts += [_box(w, d, h, z=o.elevation), _box(0.05, 0.05, o.elevation, y=-0.02), _box(0.3, 0.2, 0.02, y=-0.02)]
    elif o.label == "bottle":
        r = w / 2
        parts += [_cylinder(r, 0.7 * h), _cylinder(0.4 * r, 0.3 * h, z=0.7 * h)]
    elif o.label == "chair":
        seat = 0.45
        parts += [_box(w, d, 0.05, z=seat)]
        parts += [_box(0.04, 0.04, seat, x=sx * (w / 2 - 0.03), y=sy * (d / 2 - 0.03)) for sx in (-1, 1) for sy in (-1, 1)]
        parts += [_box(w, 0.05, h - seat, y=-d / 2 + 0.025, z=seat)]
    elif o.label == "diningtable":
        parts += [_box(w, d, 0.04, z=h - 0.04)]
        parts += [_box(0.05, 0.05, h - 0.04, x=sx * (w / 2 - 0.05), y=sy * (d / 2 - 0.05)) for sx in (-1, 1) for sy in (-1, 1)]
    elif o.label == "pottedplant":
        parts += [_cylinder(0.3 * w, 0.35 * h), _sphere(0.5 * w, 0.35 * h + 0.4 * w)]
    elif o.label == "person":
        parts += [_cylinder(0.4 * w, 0.88 * h), _sphere(0.11, 0.88 * h + 0.1)]
    mesh = parts[0]
    for p in parts[1:]:
        mesh += p
    rot = mesh.get_rotation_matrix_from_xyz((0.0, 0.0, o.yaw - np.pi / 2))
    mesh.rotate(rot, center=(0, 0, 0))
    mesh.translate((o.x, o.y, 0.0))
    return mesh


def room_mesh(world: World) -> o3d.geometry.TriangleMesh:
    xmin, ymin, xmax, ymax = world.bounds
    t, h = 0.1, world.wall_height
    cx, cy, sx, sy = (xmin + xmax) / 2, (ymin + ymax) / 2, xmax - xmin, ymax - ymin
    mesh = _box(sx + 2 * t, sy + 2 * t, t, cx, cy, -t)  # floor, top face at z = 0
    mesh += _box(sx + 2 * t, t, h, cx, ymin - t / 2)
    mesh += _box(sx + 2 * t, t, h, cx, ymax + t / 2)
    mesh += _box(t, sy, h, xmin - t / 2, cy)
    mesh += _box(t, sy, h, xmax + t / 2, cy)
    return mesh
