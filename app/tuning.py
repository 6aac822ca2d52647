"""The live values the page changes (a view of the run settings, each value's one home) and what one
change did."""

from __future__ import annotations

from dataclasses import dataclass, replace

from slam.core.checks import is_number, quoted
from slam.core.errors import InputError
from slam.pipeline import RunSettings


@dataclass
class Tuning:
    """Everything the user can change live: a view of the run settings, which are the one home of
    each value (`SETTING` says where; a session stores the settings only). The first group re-solves
    from the cached front-end; `FRONTEND` fields re-run segmentation (and the simulated detector),
    never YOLO."""

    threshold: float  # association distance, metres
    odometry_noise: float  # multiplies every odometry sigma
    measurement_noise: float  # multiplies every observation sigma
    min_confidence: float  # observations of boxes below it are left out
    cluster_tolerance: float  # metres
    miss_rate: float  # simulated detector
    box_jitter: float  # simulated detector, pixels
    gate: float  # chi-square gate of Mahalanobis association (runs with --mahalanobis)
    self_calibrate: bool = False  # the wheels' calibration solved with the graph (slam.backend.calibration)

    SETTING = {"threshold": ("association", "threshold"), "gate": ("association", "gate"),
               "self_calibrate": ("backend", "self_calibrate"),
               "odometry_noise": ("backend", "odometry_scale"), "measurement_noise": ("backend", "measurement_scale"),
               "min_confidence": ("association", "min_confidence"), "cluster_tolerance": ("segmentation", "cluster_tolerance"),
               "miss_rate": ("detector", "miss_rate"), "box_jitter": ("detector", "box_jitter")}

    FRONTEND = ("cluster_tolerance", "miss_rate", "box_jitter")
    # Each parameter's range: what the viewer's sliders offer, and so what a session may hold.
    RANGES = {"threshold": (0.05, 4.0), "gate": (1.0, 30.0), "odometry_noise": (0.1, 10.0), "measurement_noise": (0.1, 10.0),
              "min_confidence": (0.0, 1.0), "cluster_tolerance": (0.02, 0.3), "miss_rate": (0.0, 0.9),
              "box_jitter": (0.0, 20.0)}

    @classmethod
    def from_settings(cls, s: RunSettings) -> Tuning:
        values = {k: getattr(getattr(s, stage), name) for k, (stage, name) in cls.SETTING.items()}
        values = {k: v if isinstance(v, bool) else float(v) for k, v in values.items()}  # the toggle stays a bool
        # The confidence filter starts at the detector's own threshold (below it there is nothing to keep).
        detected = s.detector.min_confidence if s.detector_name in ("auto", "simulated") else s.yolo.confidence
        values["min_confidence"] = max(values["min_confidence"], detected)
        return cls(**values)

    def applied(self, base: RunSettings) -> RunSettings:
        """`base` with this tuning's values in their homes."""
        stages: dict[str, dict[str, float | bool]] = {}
        for k, (stage, name) in self.SETTING.items():
            stages.setdefault(stage, {})[name] = getattr(self, k)
        return replace(base, **{stage: replace(getattr(base, stage), **values) for stage, values in stages.items()})

    @classmethod
    def checked(cls, d: object, where: str) -> dict[str, float]:
        """The known parameters of `d` (a session's "tuning"), each a number within RANGES, else one
        InputError naming `where` and the key; keys of a newer slamscope are left out."""
        if not isinstance(d, dict):
            raise InputError(f"{where}: \"tuning\" must be an object of live parameters, found {quoted(d)}")
        out = {}
        for key, value in d.items():
            if key not in cls.RANGES:
                continue
            lo, hi = cls.RANGES[key]
            if not is_number(value) or not lo <= value <= hi:
                raise InputError(f"{where}: \"tuning\" \"{key}\" must be a number {lo}-{hi}, found {quoted(value)}")
            out[key] = float(value)
        return out


@dataclass
class Change:
    """What one live change did: the ATE and landmarks of the exact solution before it and of the solution
    after it, and how long that took from the change. After: the exact solution (`slamscope run`'s at
    the new settings), or the preview shown before it (`exact` False)."""

    ate_before: float | None
    ate_after: float | None
    seconds: float
    frontend_rerun: bool
    landmarks_before: int
    landmarks_after: int
    exact: bool = True
    calibration: dict | None = None  # with self-calibration: what it found (slam.backend.calibration_estimate)
