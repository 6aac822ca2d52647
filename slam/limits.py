"""What each run setting may be: the one table that the command line's flags (app.argtypes.setting),
sessions (app.session) and run folders' settings.json (slam.pipeline.run_settings_from_dict) are all
checked against, so that a value refused in one is refused in the others. Every field of RunSettings
and of its stages has its rule here (tests/test_hostile.py checks that none is missing).

Light on purpose (no numpy, no stage): the command line reads it to parse its flags."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

from slam.core.checks import Range, is_int, quoted
from slam.core.errors import InputError

ALIGNMENTS = ("none", "se2", "se3")  # slam.eval.metrics.ALIGNMENTS (checked equal by the tests)
ROBUST_KERNELS = ("none", "huber", "cauchy")
GROUND_RULES = ("auto", "level", "fit")  # slam.frontend.segment.SegmentationSettings.ground's rules
PRESET_NAMES = ("paper",)  # slam.presets.PRESETS (checked equal by the tests)
# Frames re-stamped faster than this would be less than a millisecond apart: the run's files write
# stamps to the microsecond and match them within a millisecond (slam.io.runfolder.STAMP_MATCH).
MAX_RESTAMP_HZ = 1000.0

# Each value `slamscope sweep` and the page's sweep panel sweep (slam.sweep): its flag, where it lives in
# the run settings, its range, and whether a change re-runs the front-end (segmentation, the simulated
# detector) or only the back-end.
SWEEP_PARAMETERS = {
    "assoc-threshold": (("association", "threshold"), (1e-3, 20.0), False),
    "gate": (("association", "gate"), (0.1, 100.0), False),
    "odometry-scale": (("backend", "odometry_scale"), (1e-3, 1e3), False),
    "measurement-scale": (("backend", "measurement_scale"), (1e-3, 1e3), False),
    "min-confidence": (("association", "min_confidence"), (0.0, 1.0), False),
    "cluster-tolerance": (("segmentation", "cluster_tolerance"), (1e-3, 1.0), True),
    "miss-rate": (("detector", "miss_rate"), (0.0, 1.0), True),
    "box-jitter": (("detector", "box_jitter"), (0.0, 50.0), True),
}


@dataclass(frozen=True)
class Choice:
    values: tuple[str, ...]

    def holds(self, value: object) -> bool:
        return isinstance(value, str) and value in self.values

    @property
    def expected(self) -> str:
        return f"one of {', '.join(repr(v) for v in self.values)}"


@dataclass(frozen=True)
class Kind:
    """A value of a JSON type (bool, str, or an object of strings for "topics")."""

    type: type
    what: str

    def holds(self, value: object) -> bool:
        if self.type is dict:
            return isinstance(value, dict) and all(isinstance(k, str) and isinstance(v, str) for k, v in value.items())
        return isinstance(value, self.type)

    @property
    def expected(self) -> str:
        return self.what


@dataclass(frozen=True)
class Maybe:
    """null, or what `rule` allows."""

    rule: Range | Choice | Kind

    def holds(self, value: object) -> bool:
        return value is None or self.rule.holds(value)

    @property
    def expected(self) -> str:
        return f"null or {self.rule.expected}"


Rule = Range | Choice | Kind | Maybe

PROBABILITY = Range(0.0, 1.0, what="a probability in [0, 1]")
SHARE = Range(0.0, 1.0, what="a share in [0, 1]")
ABOVE_ZERO = Range(0.0, lo_open=True)
AT_LEAST_ZERO = Range(0.0)
# Sigmas (metres, radians) and their growth per metre or radian: above zero, and small enough that
# their squares and inverses stay finite numbers for the back-end.
SIGMA = Range(1e-9, 1e3, what="a sigma in [1e-09, 1000]")
GROWTH = Range(0.0, 1e3, what="a number in [0, 1000]")
SCALE = Range(1e-3, 1e3, what="a scale in [0.001, 1000]")
FLAG = Kind(bool, "true or false")
TEXT = Kind(str, "a string")

LIMITS: dict[str, Rule] = {
    "detector.miss_rate": PROBABILITY,
    "detector.box_jitter": Range(0.0, 1e3, what="a number of pixels at least 0 (at most 1000)"),
    "detector.false_positive_rate": Range(0.0, 100.0, what="a number of false boxes a frame at least 0 (at most 100)"),
    "detector.label_confusion": PROBABILITY,
    "detector.min_pixels": Range(0, whole=True),
    "detector.min_confidence": PROBABILITY,
    "detector.seed": Range(0, whole=True),
    "segmentation.stride": Range(1, 1000, whole=True),
    "segmentation.cluster_tolerance": Range(0.0, 100.0, lo_open=True, what="a distance above 0 (metres, at most 100)"),
    "segmentation.min_cluster_points": Range(1, whole=True),
    "segmentation.border_margin": Range(-1, whole=True, what="a whole number of pixels at least -1 (-1: keep every box)"),
    "segmentation.floor_height": Range(-100.0, 100.0),
    "segmentation.max_range": ABOVE_ZERO,
    "segmentation.min_box_iou": SHARE,
    "segmentation.min_fill": SHARE,
    "segmentation.min_central_valid": SHARE,
    "segmentation.ground": Choice(GROUND_RULES),
    "segmentation.ground_stride": Range(1, 1000, whole=True),
    "segmentation.ground_tilt": Range(0.0, 90.0, what="an angle in degrees in [0, 90]"),
    "segmentation.ground_shift": Range(0.0, 100.0, what="a distance in metres in [0, 100]"),
    "observation.sigma_range_base": SIGMA,
    "observation.sigma_range_per_size": GROWTH,
    "observation.sigma_lateral_base": SIGMA,
    "observation.sigma_lateral_per_size": GROWTH,
    "observation.min_range": AT_LEAST_ZERO,
    "observation.max_range": ABOVE_ZERO,
    "association.threshold": Range(0.0, 1e3, lo_open=True, what="a distance above 0 (metres, at most 1000)"),
    "association.min_confidence": PROBABILITY,
    "association.mahalanobis": FLAG,
    "association.gate": Range(0.0, 1e3, lo_open=True, what="a chi-square gate above 0 (at most 1000)"),
    "backend.odom_sigma_xy": SIGMA,
    "backend.odom_sigma_xy_per_m": GROWTH,
    "backend.odom_sigma_theta": SIGMA,
    "backend.odom_sigma_theta_per_rad": GROWTH,
    "backend.odom_sigma_theta_per_m": GROWTH,
    "backend.prior_sigma_xy": SIGMA,
    "backend.prior_sigma_theta": SIGMA,
    "backend.odometry_scale": SCALE,
    "backend.measurement_scale": SCALE,
    "backend.robust": Choice(ROBUST_KERNELS),
    "backend.huber_k": Range(1e-3, 1e3, what="a Huber threshold in [0.001, 1000]"),
    "backend.relinearize_threshold": Range(0.0, 1e3),
    "backend.relinearize_skip": Range(1, 10**6, whole=True),
    "backend.weak_sigma_xy": SIGMA,
    "backend.weak_sigma_theta": SIGMA,
    "backend.max_repairs": Range(0, whole=True),
    "backend.self_calibrate": FLAG,
    "backend.calibration_sigma": Range(0.0, 10.0, lo_open=True, what="a sigma above 0 (at most 10)"),
    "backend.calibration_kernel": Choice(ROBUST_KERNELS),
    "backend.calibration_significance": Range(0.0, 1.0, hi_open=True, what="a probability in [0, 1)"),
    "backend.calibration_tolerance": Range(0.0, 0.5, what="a scale error in [0, 0.5]"),
    "backend.calibration_surface": FLAG,
    "backend.calibration_surface_sigma": Range(0.0, 10.0, lo_open=True, what="a sigma above 0 metres (at most 10)"),
    "align": Maybe(Choice(ALIGNMENTS)),
    "detector_name": TEXT,
    "yolo.input_size": Range(32, 4096, whole=True, what="a size in pixels from 32 to 4096"),
    "yolo.confidence": PROBABILITY,
    "yolo.nms": PROBABILITY,
    "classes": Maybe(Kind(str, "a path")),
    "camera_file": Maybe(Kind(str, "a path")),
    "topics": Maybe(Kind(dict, "an object of roles and topic names")),
    "depth_scale": Maybe(Range(0.0, lo_open=True, what="a number of depth units per metre above 0 (e.g. 1000, 5000)")),
    "restamp": Maybe(Range(0.0, MAX_RESTAMP_HZ, lo_open=True,
                           what=f"a frame rate in Hz above 0 and at most {MAX_RESTAMP_HZ:g} (e.g. 30)")),
    "preset": Maybe(Choice(PRESET_NAMES)),
}
# Not a run setting, but checked the same way by its flag and its function (app.exports.map.export_map):
# open3d's voxel grid overflows below a millimetre, and a metre is coarser than any object a map shows.
VOXEL = Range(1e-3, 1.0, what="a voxel size above 0 (metres, from 0.001 to 1)")
GROUPS = {key.partition(".")[0] for key in LIMITS if "." in key}


def _values(settings: dict) -> Iterator[tuple[str, object]]:
    """The known values of a settings dict (RunSettings as asdict makes it), by dotted path; a group that
    is not an object is given whole (and refused)."""
    for key, value in settings.items():
        if key in GROUPS:
            if not isinstance(value, dict):
                yield key, value
                continue
            yield from ((f"{key}.{k}", v) for k, v in value.items() if f"{key}.{k}" in LIMITS)
        elif key in LIMITS:
            yield key, value


def check_settings(settings: object, bad: Callable[[str, str, object], InputError], prefix: str = "") -> None:
    """Every known value of `settings` (RunSettings as a dict) within its rule, else `bad(key, expected,
    found)` raised for the first that is not; keys a newer slamscope wrote are left alone."""
    if not isinstance(settings, dict):
        raise bad(prefix.rstrip(".") or "settings", "an object of run settings", settings)
    for key, value in _values(settings):
        if key in GROUPS:
            raise bad(f"{prefix}{key}", "an object", value)
        rule = LIMITS[key]
        if not rule.holds(value):
            raise bad(f"{prefix}{key}", rule.expected, value)
    observation = settings.get("observation")
    if isinstance(observation, dict) and {"min_range", "max_range"} <= observation.keys():
        low, high = observation["min_range"], observation["max_range"]
        if low >= high:  # no observation could pass (slam.frontend.segment.plausible_range)
            raise bad(f"{prefix}observation.min_range", f"below observation.max_range ({high!r})", low)


def settings_error(where: object) -> Callable[[str, str, object], InputError]:
    """The one-line error of a bad setting in the file `where`, naming the key."""
    def bad(key: str, expected: str, found: object) -> InputError:
        return InputError(f"{where}: \"{key}\" must be {expected}, found {quoted(found)}")

    return bad


def is_schema(value: object) -> bool:
    """A file's schema version: an integer from 1."""
    return is_int(value) and value >= 1  # type: ignore[operator]
