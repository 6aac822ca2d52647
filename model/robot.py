"""Which robot a model learned, and whether a run's robot is that one.

A correction learns one robot's errors: the shipped paper-room model is mostly a calibration of the
paper preset's miscalibrated wheels, and applied to a robot with other wheels it adds its errors
(model/results/self-calibration: forced onto four other robots, 0.97-8.1 x SLAM on the mean, worse
than SLAM on 30 of their 32 drives). So a model's JSON
records the robot it was made from ("robot":
`model_robot`), each run's own record (a simulated sequence's simulation.json, a run folder's
settings.json, a dataset's parameters) gives the run's robot (`simulation_robot`), and
`robot_check` compares the two: where they differ the model is refused, in one line naming what
differs (unless forced); where the run's robot is unknown (a real recording), one line says that the
model is a calibration of a simulated robot."""

from __future__ import annotations

from dataclasses import asdict, fields
from pathlib import Path

import numpy as np

from slam.core.camera import SIMULATED
from slam.core.errors import InputError
from slam.eval.metrics import position_errors
from slam.io.formats import read_json
from slam.sim.odometry import OdometryNoise

# The odometry's parameters as OdometryNoise has them (a record without one of them, an older one,
# has that parameter's default: the error sources added since are off by default).
ODOMETRY_KEYS = ("wheelbase_error", "wheel_radius_error", *(f.name for f in fields(OdometryNoise)
                                                             if f.name not in ("wheelbase_error", "wheel_radius_error")))
CAMERA_KEYS = ("width", "height", "fx", "fy", "cx", "cy")
# How the robot's parameters are said in a line: percentages for the systematic errors.
PERCENT = {"wheelbase_error": "wheelbase error", "wheel_radius_error": "wheel radius error"}
FORCE_HINT = "pass --force to apply it anyway"


def simulation_robot(simulation: dict, preset: str | None, camera: dict | None = None,
                     self_calibrated: bool = False) -> dict:
    """The robot of one simulated run: its world, the back-end preset it ran at (slam.presets: the
    SLAM error regime) and whether its SLAM self-calibrated the wheels, its wheel odometry's parameters
    and its camera (`camera`, else the simulation's own record of it, else the simulator's camera,
    which `slamscope dataset` renders with)."""
    recorded = _odometry(simulation.get("odometry_noise") or {})
    odometry = OdometryNoise(**{k: recorded[k] for k in ODOMETRY_KEYS}).as_dict()  # the error sources that are on
    camera = camera or simulation.get("camera") or SIMULATED.as_dict()
    return {"source": "simulated", "worlds": [simulation.get("world")], "preset": preset,
            "self_calibrated": bool(self_calibrated),
            "odometry": [{"source": "wheel", **{k: odometry[k] for k in ODOMETRY_KEYS if k in odometry}}],
            "camera": {k: camera[k] for k in CAMERA_KEYS}}


def pair_robot(pair) -> dict | None:
    """A dataset pair's robot (model.dataset.TrajectoryPair: its params), None for another system's
    real output (`slamscope dataset --tum`: no simulation recorded)."""
    simulation = pair.params.get("simulation")
    if not isinstance(simulation, dict):
        return None
    return simulation_robot(simulation, simulation.get("preset"),
                            self_calibrated=bool((pair.params.get("backend") or {}).get("self_calibrate", False)))


def model_robot(pairs) -> dict:
    """What a model made from these training pairs records of its robot: the worlds, preset, every
    distinct odometry and the camera of the pairs, and the range of SLAM's mean ATE it saw; a
    model of real data (no simulation recorded) says its robot is unknown."""
    robots = [pair_robot(p) for p in pairs]
    slam_errors = [float(position_errors(p.slam[:, :2], p.ground_truth[:, :2]).mean()) for p in pairs]
    seen = {"min": round(min(slam_errors), 4), "median": round(float(np.median(slam_errors)), 4),
            "max": round(max(slam_errors), 4)} if slam_errors else None
    if not robots or any(r is None for r in robots):
        return {"source": "recorded", "slam_error_m": seen}
    odometries = []
    for r in robots:
        if r["odometry"][0] not in odometries:
            odometries.append(r["odometry"][0])
    presets = {r["preset"] for r in robots}
    calibrated = {r["self_calibrated"] for r in robots}
    return {"source": "simulated", "worlds": sorted({r["worlds"][0] for r in robots}),
            "preset": presets.pop() if len(presets) == 1 else sorted(presets, key=str),
            "self_calibrated": calibrated.pop() if len(calibrated) == 1 else sorted(calibrated),
            "odometry": odometries, "camera": robots[0]["camera"], "slam_error_m": seen}


def run_folder_robot(settings: dict, sequence: Path | None = None) -> tuple[dict | None, str]:
    """A run folder's robot from its settings.json (the sequence it names, or `sequence` where it
    has moved, and the preset it ran at) and, where it is unknown, why (its sequence is a real
    recording, or not there)."""
    where = sequence or settings.get("sequence")
    folder = Path(where) if where else None
    if folder is None or not folder.exists():
        return None, f"its sequence {where!r} is not there, so its robot is unknown"
    if not (folder / "simulation.json").is_file():
        return None, "it is a recording, whose robot is unknown"
    calibrated = bool((settings.get("backend") or {}).get("self_calibrate", False))
    return simulation_robot(read_json(folder / "simulation.json"), settings.get("preset"), self_calibrated=calibrated), ""


def differences(model: dict, run: dict) -> list[str]:
    """What differs between a model's robot and a run's, each as words ("wheelbase error +5 % here,
    +10 % in its training"); empty where the run's robot is one the model learned."""
    found = []
    if model.get("preset") != run.get("preset"):
        found.append(f"back-end preset {_preset(run.get('preset'))} here, {_preset(model.get('preset'))} in its training")
    # Its SLAM self-calibrated or not (run --self-calibrate): a correction learnt on the one is not the other's
    # (the turn-skid model on self-calibrated SLAM: 0.084 -> 1.221 m, model/results/paper-room-turn-skid). A record
    # from before this was recorded learnt plain SLAM: every model shipped then did.
    mine, theirs = bool(run.get("self_calibrated", False)), model.get("self_calibrated", False)
    if isinstance(theirs, bool) and mine != theirs:
        found.append(f"SLAM {_calibrated(mine)} here, {_calibrated(theirs)} in its training")
    known = [_odometry(o) for o in model.get("odometry") or []]
    mine = _odometry(run["odometry"][0])
    if known and not any(_same(o, mine, ODOMETRY_KEYS) for o in known):
        theirs = known[0]
        for key in ODOMETRY_KEYS:
            if not _close(theirs.get(key), mine.get(key)):
                found.append(f"{_name(key)} {_value(key, mine.get(key))} here, {_value(key, theirs.get(key))} in its training")
    camera = model.get("camera")
    if camera and not _same(camera, run["camera"], CAMERA_KEYS):
        found.append("another camera (" + ", ".join(f"{k} {run['camera'][k]} here, {camera[k]} in its training"
                                                   for k in CAMERA_KEYS if not _close(camera[k], run["camera"][k])) + ")")
    return found


def describe(robot: dict) -> str:
    """A model's robot in a few words: its worlds, preset, wheel errors and the error sources that are on."""
    if robot.get("source") != "simulated":
        return "a recorded system's"
    odometry = [_odometry(o) for o in robot.get("odometry") or [{}]]
    wheels = "; ".join(", ".join([*(f"{PERCENT[k]} {_value(k, o.get(k))}" for k in PERCENT),
                                  *(f"{_name(k)} {o[k]:g}" for k in OdometryNoise.SOURCES if o.get(k))])
                       for o in odometry)
    worlds = ", ".join(str(w) for w in robot.get("worlds", []))
    return f"{worlds} at back-end preset {_preset(robot.get('preset'))}, {wheels}"


def robot_check(name: str, meta: dict, run: dict | None, where: str, unknown: str, force: bool = False) -> str | None:
    """The one check before a model corrects a run: `meta` the model's JSON, `run` the run's robot
    (None: unknown, `unknown` says why), `where` names the run. A robot the model did not learn is
    one InputError naming what differs, unless `force`; otherwise robot_note's line, if any."""
    robot = meta.get("robot")
    if isinstance(robot, dict) and robot.get("source") == "simulated" and run is not None and not force:
        found = differences(robot, run)
        if found:
            raise InputError(f"{where}: {name} was made for another robot ({'; '.join(found)}); {_other_model(run)}"
                             f"{FORCE_HINT}")
    return robot_note(name, meta, run, where, unknown)


def _other_model(run: dict) -> str:
    """The words naming the shipped model made for the run's robot, if one is ("the shipped
    paper-room-turn-skid was made for it (--model paper-room-turn-skid); or "), else none."""
    other = model_for(run)
    return f"the shipped {other} was made for it (--model {other}); or " if other else ""


def robot_note(name: str, meta: dict, run: dict | None, where: str, unknown: str) -> str | None:
    """The line to say before a model corrects a run, if any: that the run's robot is another than the
    model learned (what differs), that the model is a calibration of a simulated robot where the run's
    robot is unknown (`unknown` says why), that the model records no robot (made before models
    recorded theirs), that the run's world is new to it, or, on its own robot, its caveat."""
    robot = meta.get("robot")
    if not isinstance(robot, dict):
        return f"note: {name} records no robot (made before models recorded theirs), so nothing checks that it fits {where}"
    if robot.get("source") != "simulated":
        return None if run is None else f"note: {name} was made from a recorded system's output, not this simulated robot's"
    if run is None:
        return (f"note: {name} is a calibration of a simulated robot ({describe(robot)}); {where}: {unknown}, so "
                "nothing says the model fits it")
    found = differences(robot, run)
    if found:
        return f"note: {name} was made for another robot than {where}'s ({'; '.join(found)}): it may add that robot's errors"
    new_world = [w for w in run["worlds"] if w not in robot.get("worlds", [])]
    if new_world:
        return (f"note: {name} learned this robot in {', '.join(robot.get('worlds', []))}; {where} is in "
                f"{', '.join(str(w) for w in new_world)}, a world it never saw")
    caveat = meta.get("caveat")  # what its own scores say of where it helps (scripts/ship_model.py --caveat)
    return f"note: {name}: {caveat}" if isinstance(caveat, str) and caveat else None


def sequence_robot(sequence, preset: str | None, self_calibrated: bool = False) -> dict | None:
    """The robot of a sequence the app opened (slam.core.sequence.Sequence) run at the back-end
    `preset`: a simulation's, from its settings (in memory) or its simulation.json; None for a
    recording (or a simulated one that kept no simulation.json)."""
    from slam.sim.simulate import SimulatedSequence

    if isinstance(sequence, SimulatedSequence):
        return simulation_robot(sequence.settings.as_dict(), preset, sequence.camera.as_dict(), self_calibrated)
    if sequence.path is not None and (sequence.path / "simulation.json").is_file():
        return simulation_robot(read_json(sequence.path / "simulation.json"), preset, self_calibrated=self_calibrated)
    return None


def same_robot(meta: dict, run: dict | None) -> bool:
    """Whether a model (its JSON) learned exactly the run's robot, in the run's world: the app's test
    before it picks a model by itself."""
    robot = meta.get("robot")
    if run is None or not isinstance(robot, dict) or robot.get("source") != "simulated":
        return False
    return not differences(robot, run) and all(w in robot.get("worlds", []) for w in run["worlds"])


def model_for(robot: dict | None) -> str | None:
    """The shipped model made for exactly this robot (model.robot: its world, back-end preset, wheel
    odometry and camera; `robot` from model.robot.sequence_robot), if any. A correction learns one
    robot's errors (the paper-room model, made at --preset paper, is mostly its wheels'
    miscalibration), and on another robot it adds them: on the default demo, made without the
    preset, it takes iSAM2's 0.040 m to 0.288 m. So a model is picked for a sequence only where the
    robot is the one it learned, in a world it learned it in."""
    import json

    from model.shipped import shipped_model, shipped_models

    for name in shipped_models():
        try:
            meta = json.loads(shipped_model(name).with_suffix(".json").read_text())
        except (OSError, ValueError):
            continue
        if same_robot(meta, robot):
            return name
    return None


def settings_robot(sequence, settings) -> dict | None:
    """The robot of a sequence opened at these run settings (slam.pipeline.RunSettings): sequence_robot
    at their back-end preset, self-calibrated or not."""
    return sequence_robot(sequence, settings.preset, settings.backend.self_calibrate)


def sequence_note(name: str, meta: dict, sequence, settings) -> str | None:
    """robot_note of a model (its JSON) on a sequence the app opened at these run settings."""
    return robot_note(name, meta, settings_robot(sequence, settings), "this sequence", "a recording, whose robot is unknown")


def _odometry(record: dict) -> dict:
    """An odometry record with every parameter: those it leaves out (an error source that is off, or
    one added since it was made) at OdometryNoise's defaults."""
    return {**asdict(OdometryNoise()), **record}


def _same(a: dict, b: dict, keys: tuple[str, ...]) -> bool:
    return all(_close(a.get(k), b.get(k)) for k in keys)


def _close(a: object, b: object) -> bool:
    if isinstance(a, int | float) and isinstance(b, int | float) and not isinstance(a, bool) and not isinstance(b, bool):
        return abs(float(a) - float(b)) <= 1e-9
    return a == b


def _name(key: str) -> str:
    return PERCENT.get(key, key.replace("_", " "))


def _value(key: str, value: object) -> str:
    if key in PERCENT and isinstance(value, int | float):
        return f"{100 * value:+g} %"
    return str(value)


def _calibrated(on: bool) -> str:
    return "self-calibrated (run --self-calibrate)" if on else "not self-calibrated"


def _preset(preset: object) -> str:
    return str(preset) if preset else "none (the defaults)"
