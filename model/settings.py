"""What a correction network is trained as (TrainSettings, its choices checked together by
check_form) and what training gives back (Trained: the network with everything needed to use it)."""

from __future__ import annotations

from dataclasses import dataclass, field

from torch import nn

from model.windows import CORRECTION_ENCODINGS, Normaliser, check_context
from slam.core.errors import InputError


@dataclass
class TrainSettings:
    architecture: str = "stacked"
    encoding: str = "increments"  # model.windows: the paper's "absolute" output is the reference variant
    # "windows": the paper's, a network per window of `window` poses from a zero state; "stream": the
    # same recurrent layers run once along each trajectory (increments encoding), carrying their state,
    # trained by back-propagation truncated to `chunk` steps: 1/window of the windows' work per epoch.
    form: str = "windows"
    chunk: int = 100
    # The stream form's loss: "drift" (the mean position error, plus heading at THETA_LEVER, of the poses
    # the corrected motions integrate to from the true pose at each chunk's start: the score, on the
    # chunk) or "motion" (the weighted L1 of each motion's correction, as the windowed forms).
    loss: str = "drift"
    # What the stream form's correction is added to: SLAM's motions ("slam"), or ("calibration") those
    # motions mapped by a least-squares affine calibration fitted on the training trajectories (kept
    # here as `calibration`, 4 x 3, or 4 + C x 3 over the `context` channels it reads too: the
    # calibration of the same inputs), so that the zero-initialised network starts at the calibration.
    base: str = "slam"
    calibration: list | None = None
    # The run's context each step reads beside SLAM's motion (model.windows.CONTEXT_WIDTHS: "odometry",
    # "observed", "marginal"); none is the paper's input.
    context: list = field(default_factory=list)
    window: int = 30
    stride: int = 1  # between the last poses of consecutive training windows
    epochs: int = 1000  # the paper's; early stopping ends it sooner
    batch: int = 100
    learning_rate: float = 1e-4
    patience: int = 20  # epochs without a better validation loss
    seed: int = 0
    max_minutes: float | None = None  # a wall-clock budget, for CPUs
    overrides: dict = field(default_factory=dict)  # network sizes (architecture search)
    init: str | None = None  # fine-tune from this checkpoint (keeps its normalisation)
    # Share of the network's correction that is applied, fitted on the validation trajectories after
    # training (0: the network never helped there, so the SLAM poses are kept as they are; on a
    # calibration base, the calibrated poses).
    gain: float = 1.0


FORMS = ("windows", "stream")
STREAM_ARCHITECTURES = ("stacked", "vanilla")  # causal recurrent networks
BASES = ("slam", "calibration")
LOSSES = ("drift", "motion")  # the stream form's (model.losses)


def check_form(settings: TrainSettings) -> None:
    """One InputError unless the form, encoding, architecture, base and context go together."""
    try:
        check_context(settings.context)
    except ValueError as e:
        raise InputError(str(e)) from None
    if settings.context and settings.encoding not in CORRECTION_ENCODINGS:
        raise InputError(f"context inputs are for the correction encodings ({', '.join(CORRECTION_ENCODINGS)}), "
                         f"not {settings.encoding}")
    if settings.base == "calibration" and settings.form != "stream":
        raise InputError("a calibration base is for the stream form only")
    if settings.form == "stream" and (settings.encoding != "increments" or settings.architecture not in STREAM_ARCHITECTURES):
        raise InputError(f"the stream form runs the {' or '.join(STREAM_ARCHITECTURES)} LSTM on the increments encoding, "
                         f"not the {settings.architecture} network on {settings.encoding}")


@dataclass
class Trained:
    """A network with everything needed to use it: what `model.training.train` returns and
    `model.checkpoint.load_checkpoint` reads; `model.correction.correct_poses` runs it."""

    model: nn.Module
    settings: TrainSettings
    normaliser: Normaliser
    history: list[dict]
    metadata: dict

    @property
    def first_corrected(self) -> int:
        """The first pose the model corrects: every one from the second on (stream form), or from the
        end of the first window."""
        return 1 if self.settings.form == "stream" else self.settings.window - 1

    def describe(self) -> str:
        s = self.settings
        reads = f", reading the run's {', '.join(s.context)}" if s.context else ""
        if s.form == "stream":
            return f"{s.architecture}, stream form" + (", on a motion calibration" if s.base == "calibration" else "") + reads
        return f"{s.architecture}, window {s.window}{reads}"
