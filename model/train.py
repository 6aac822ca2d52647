"""Training (Adam, mean absolute error, early stopping on the validation set), checkpoints with
their metadata, and correcting a trajectory with a trained model."""

from __future__ import annotations

import copy
import json
import time
import warnings
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

from model.networks import ACTIVATIONS, ARCHITECTURES, build, parameter_count, zero_output_layer
from model.windows import (
    CONTEXT_WIDTHS,
    CORRECTION_ENCODINGS,
    ENCODINGS,
    HIGH,
    LOW,
    Normaliser,
    calibrate,
    check_context,
    context_track,
    decode_outputs,
    encode_inputs,
    encode_targets,
    fit_calibration,
    input_width,
    integrate,
    motion_corrections,
    motions,
    window_indices,
)
from slam.core.checks import is_int, is_number, quoted
from slam.core.errors import InputError
from slam.core.geometry import wrap_angle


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


def device() -> torch.device:
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def windows_of(pairs, settings: TrainSettings, stride: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = [], []
    for p in pairs:
        ends = window_indices(len(p.slam), settings.window, stride or settings.stride)
        if len(ends) == 0:
            continue
        extra = context_track(len(p.slam), p.context, settings.context)
        xs.append(encode_inputs(p.slam, settings.window, settings.encoding, ends, extra))
        ys.append(encode_targets(p.slam, p.ground_truth, settings.window, settings.encoding, ends))
    if not xs:
        raise InputError(f"no trajectory is longer than the window ({settings.window} poses)")
    return np.concatenate(xs), np.concatenate(ys)


@dataclass
class Trained:
    """A network with everything needed to use it: what `train` returns and `load_checkpoint` reads."""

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

    def correct(self, slam: np.ndarray, gain: float | None = None, bf16: bool = False,
                context: dict | None = None) -> np.ndarray:
        """`slam` corrected (see `correct`), with the model's fitted gain unless `gain` is given;
        `context`: the run's (model.dataset.CONTEXT), for a model that reads some."""
        settings = self.settings if gain is None else replace(self.settings, gain=gain)
        if bf16 and settings.encoding == "increments":
            raise InputError("bfloat16 is for models that correct each pose on its own: this one integrates its corrected "
                             "motions, so bfloat16's rounding adds up to centimetres within a few hundred poses; run it in "
                             "float32 (drop --bf16)")
        return correct(self.model, settings, self.normaliser, slam, bf16=bf16, context=context)


FORMS = ("windows", "stream")
STREAM_ARCHITECTURES = ("stacked", "vanilla")  # causal recurrent networks


BASES = ("slam", "calibration")


def check_form(settings: TrainSettings) -> None:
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


class EarlyStopping:
    """Keeps the best model's weights by a validation score (lower is better) and says when to stop:
    `patience` epochs without a better one, or the wall-clock budget spent."""

    def __init__(self, settings: TrainSettings, start: float) -> None:
        self.patience, self.minutes, self.start = settings.patience, settings.max_minutes, start
        self.best, self.best_state, self.since = np.inf, None, 0

    def done(self, score: float, model: nn.Module) -> bool:
        if score < self.best:
            self.best, self.since = score, 0
            self.best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        else:
            self.since += 1
        over = bool(self.minutes) and time.monotonic() - self.start > 60 * self.minutes
        return self.since >= self.patience or over


def train(train_pairs, val_pairs, settings: TrainSettings, progress: bool = True) -> Trained:
    from tqdm import tqdm

    check_form(settings)
    if settings.form == "stream":
        return train_stream(train_pairs, val_pairs, settings, progress)
    torch.manual_seed(settings.seed)
    rng = np.random.default_rng(settings.seed)
    x_train, y_train = windows_of(train_pairs, settings)
    x_val, y_val = windows_of(val_pairs, settings, stride=max(1, settings.stride))
    dev = device()
    if settings.init:
        loaded = load_checkpoint(settings.init)
        model, init, norm = loaded.model, loaded.settings, loaded.normaliser
        if (init.architecture, init.window, init.encoding, init.context) != (settings.architecture, settings.window,
                                                                            settings.encoding, settings.context):
            raise InputError(f"{settings.init}: a {init.architecture} network of window {init.window} ({init.encoding}) cannot "
                             f"be fine-tuned as a {settings.architecture} of window {settings.window} ({settings.encoding})")
        model = model.to(dev)
    else:
        norm = Normaliser.fit(x_train, y_train, settings.encoding)
        model = build(settings.architecture, settings.window, input_width(settings.context), **settings.overrides)
        if settings.encoding in CORRECTION_ENCODINGS:
            zero_output_layer(model)  # starts as the identity: no correction
        model = model.to(dev)
    as_tensor = lambda a: torch.as_tensor(a, dtype=torch.float32, device=dev)  # noqa: E731
    xt, xv = as_tensor(norm.forward(x_train)), as_tensor(norm.forward(x_val))
    yt, yv = as_tensor(norm.forward_target(y_train)), as_tensor(norm.forward_target(y_val))
    optimiser = torch.optim.Adam(model.parameters(), lr=settings.learning_rate)
    loss_fn = training_loss(settings.encoding, norm, dev)
    history: list[dict] = []
    start = time.monotonic()
    stopping = EarlyStopping(settings, start)
    bar = tqdm(range(settings.epochs), desc=f"train {settings.architecture}", unit="epoch", disable=not progress)
    for epoch in bar:
        model.train()
        order = torch.as_tensor(rng.permutation(len(xt)), device=dev)
        total = 0.0
        for k in range(0, len(order), settings.batch):
            idx = order[k:k + settings.batch]
            optimiser.zero_grad()
            loss = loss_fn(model(xt[idx]), yt[idx])
            loss.backward()
            optimiser.step()
            total += loss.item() * len(idx)
        val = evaluate_loss(model, xv, yv, loss_fn)
        history.append({"epoch": epoch + 1, "train_mae": total / len(xt), "val_mae": val})
        bar.set_postfix(train=f"{total / len(xt):.4f}", val=f"{val:.4f}")
        if stopping.done(val, model):
            break
    bar.close()
    model.load_state_dict(stopping.best_state)
    model = model.cpu()
    gain, by_gain = fit_gain(model, settings, norm, val_pairs)
    meta = {"architecture": settings.architecture, "parameters": parameter_count(model), "epochs_run": len(history),
            "best_val_mae": stopping.best, "train_windows": len(xt), "val_windows": len(xv), "device": str(dev),
            "seconds": round(time.monotonic() - start, 1), "gain": gain, "val_mean_ate_by_gain": by_gain}
    return Trained(model, replace(settings, gain=gain), norm, history, meta)


# Metres per radian of heading error in the loss. ATE scores x and y only, so a pose's own heading
# weighs little; a motion's heading error turns every later step of the drive, so there it weighs
# about as much as the distance still to drive (a few metres in a room).
THETA_LEVER = {"residual": 0.1, "increments": 3.0}


class WeightedL1(nn.Module):
    """Mean absolute error with a weight per output: the correction encodings' loss in metres (x, y) and
    THETA_LEVER metres per radian (theta), whatever the normaliser's ranges."""

    def __init__(self, weights: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("weights", weights)

    def forward(self, prediction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return ((prediction - target).abs() * self.weights).mean()


def training_loss(encoding: str, norm: Normaliser, dev: torch.device) -> nn.Module:
    """The paper's mean absolute error on the normalised outputs, or (a correction encoding) one in metres."""
    if encoding not in CORRECTION_ENCODINGS:
        return nn.L1Loss()
    # The mean of |dx|, |dy| (m) and THETA_LEVER |dtheta| (m per rad), whatever the normaliser's ranges.
    weights = norm.target_units() * np.array([1.0, 1.0, THETA_LEVER[encoding]])
    return WeightedL1(torch.as_tensor(weights, dtype=torch.float32, device=dev))


GAINS = tuple(round(g, 2) for g in np.linspace(0.0, 1.0, 11))


def blend(slam: np.ndarray, fixed: np.ndarray, gain: float) -> np.ndarray:
    """SLAM poses moved `gain` of the way to the network's poses (theta along the short way round)."""

    out = slam + gain * (fixed - slam)
    out[:, 2] = wrap_angle(slam[:, 2] + gain * wrap_angle(fixed[:, 2] - slam[:, 2]))
    return out


def mean_ate(est: np.ndarray, gt: np.ndarray, start: int) -> float:
    """Mean ATE (no alignment: SLAM and ground truth share the world frame) from pose `start` on."""
    from slam.eval.metrics import position_errors

    return float(position_errors(est[start:, :2], gt[start:, :2]).mean())


def fit_gain(model: nn.Module, settings: TrainSettings, norm: Normaliser, val_pairs) -> tuple[float, dict[str, float]]:
    """The share of the correction with the lowest mean ATE on the validation trajectories."""
    start = settings.window - 1
    raw = [(p, correct(model, replace(settings, gain=1.0), norm, p.slam, context=p.context)) for p in val_pairs
           if len(p.slam) >= settings.window]
    if not raw:
        return 1.0, {}
    scores = {}
    for g in GAINS:
        if settings.base == "calibration":  # the gain scales the network's share, on top of the calibration
            fixed = [(p, correct(model, replace(settings, gain=g), norm, p.slam, context=p.context)) for p, _ in raw]
            scores[str(g)] = float(np.mean([mean_ate(f, p.ground_truth, start) for p, f in fixed]))
        else:
            scores[str(g)] = float(np.mean([mean_ate(blend(p.slam, f, g), p.ground_truth, start) for p, f in raw]))
    best = min(GAINS, key=lambda g: scores[str(g)])
    return float(best), scores


@torch.no_grad()
def evaluate_loss(model: nn.Module, x: torch.Tensor, y: torch.Tensor, loss_fn: nn.Module, batch: int = 2000) -> float:
    model.eval()
    total = sum(float(loss_fn(model(x[k:k + batch]), y[k:k + batch])) * len(x[k:k + batch]) for k in range(0, len(x), batch))
    return total / max(1, len(x))


@torch.no_grad()
def correct(model: nn.Module, settings: TrainSettings, norm: Normaliser, slam: np.ndarray, batch: int = 4096,
            bf16: bool = False, context: dict | None = None) -> np.ndarray:
    """Corrected poses: every pose with `window - 1` poses before it; the first ones stay as they were.
    `context`: the run's (model.dataset.CONTEXT), which a model with context inputs reads.

    `bf16` runs the network in bfloat16 (about 1.6 x faster on CPUs with AMX/AVX-512 bf16; outputs
    within ~2e-3 of float32 in the normalised range, i.e. millimetres for the relative encoding)."""
    if settings.form == "stream":
        return correct_stream(model, settings, norm, slam, bf16, context)
    if len(slam) < settings.window:
        raise InputError(f"the trajectory has {len(slam)} poses, fewer than the model's window of {settings.window}")
    model.eval()
    dtype = torch.bfloat16 if bf16 else torch.float32
    net = copy.deepcopy(model).to(dtype) if bf16 else model
    ends = window_indices(len(slam), settings.window)
    extra = context_track(len(slam), context, settings.context)
    x = torch.as_tensor(norm.forward(encode_inputs(slam, settings.window, settings.encoding, ends, extra)), dtype=dtype)
    out = np.concatenate([net(x[k:k + batch]).float().numpy() for k in range(0, len(x), batch)])
    corrected = slam.copy()
    corrected[ends] = decode_outputs(slam, norm.inverse_target(out.astype(np.float64)), settings.window, settings.encoding,
                                     ends)
    return corrected if settings.gain == 1.0 else blend(slam, corrected, settings.gain)


def save_checkpoint(trained: Trained, path: Path, extra: dict | None = None) -> None:
    """A state dict (loaded with weights_only=True) and a JSON of everything needed to use it."""
    from slam.io.outputs import atomic_write_text

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.partial")
    torch.save(trained.model.state_dict(), tmp)
    tmp.replace(path)
    meta = {"settings": asdict(trained.settings), "normaliser": trained.normaliser.as_dict(), **trained.metadata,
            "history": trained.history, **(extra or {})}
    atomic_write_text(path.with_suffix(".json"), json.dumps(meta, indent=1) + "\n")


def load_checkpoint(path: str | Path) -> Trained:
    """A checkpoint (`path`, a state dict) and its metadata (the .json beside it); anything wrong with
    either is one InputError naming the file."""
    from slam.io.formats import read_json

    path = Path(path)
    meta_path = path.with_suffix(".json")
    if not path.is_file():
        raise InputError(f"{path}: checkpoint not found")
    if not meta_path.is_file():
        raise InputError(f"{meta_path}: the checkpoint's metadata (window, normalisation) is missing")
    meta = read_json(meta_path)
    settings, norm = _checkpoint_metadata(meta, meta_path)
    try:
        model = build(settings.architecture, settings.window, input_width(settings.context), **settings.overrides)
    except (TypeError, ValueError, KeyError, RuntimeError) as e:
        raise InputError(f"{meta_path}: its \"settings\" do not make a {settings.architecture} network "
                         f"({_first_line(e)})") from None
    # torch warns before some of its errors (e.g. on a TorchScript archive): kept back, so that a refused
    # checkpoint gives one line, and shown as usual when the checkpoint loads.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as e:  # a file that is not a torch checkpoint, or a damaged one
            raise InputError(f"{path}: not a readable checkpoint ({type(e).__name__}: {_first_line(e)}); expected a "
                             "state dict saved by slamscope") from None
    for w in caught:
        warnings.warn(w.message, w.category, stacklevel=2)
    try:
        model.load_state_dict(state)
    except (RuntimeError, TypeError, AttributeError, KeyError, ValueError) as e:
        arch = settings.architecture
        raise InputError(f"{path}: does not fit a {arch} network of window {settings.window} ({_first_line(e)})") from None
    return Trained(model, settings, norm, meta.get("history", []), meta)


def _first_line(e: BaseException) -> str:
    """The first sentence of a library's message (torch's run to paragraphs)."""
    text = str(e).strip()
    return text.splitlines()[0].split(". ")[0][:160] if text else type(e).__name__


# Generous bounds on a checkpoint's sizes (the paper's search tops out at 512 units and windows of 90):
# a damaged file must not make a network that exhausts memory.
MAX_WINDOW, MAX_UNITS, MAX_LAYERS, MAX_HEAD = 1000, 2048, 8, 8


# What each network override (model.networks.RecurrentRegressor's arguments) may be: a test and its words.
OVERRIDES = {
    "units": (lambda v: is_int(v) and 1 <= v <= MAX_UNITS, f"an integer 1-{MAX_UNITS}"),
    "layers": (lambda v: is_int(v) and 1 <= v <= MAX_LAYERS, f"an integer 1-{MAX_LAYERS}"),
    "head": (lambda v: isinstance(v, list | tuple) and len(v) <= MAX_HEAD and all(is_int(w) and 1 <= w <= MAX_UNITS for w in v),
             f"a list of at most {MAX_HEAD} integers 1-{MAX_UNITS}"),
    "dropout": (lambda v: is_number(v) and 0.0 <= v < 1.0, "a number in [0, 1)"),
    "bidirectional": (lambda v: isinstance(v, bool), "true or false"),
    "activation": (lambda v: v in ACTIVATIONS, f"one of {', '.join(ACTIVATIONS)}"),
}


def _checkpoint_metadata(meta: object, where: Path) -> tuple[TrainSettings, Normaliser]:
    """The TrainSettings and Normaliser of a checkpoint's metadata, every value that using it reads checked."""

    def bad(key: str, expected: str, found: object) -> InputError:
        return InputError(f"{where}: {key} must be {expected}, found {quoted(found)}")

    if not isinstance(meta, dict) or not isinstance(meta.get("settings"), dict):
        raise InputError(f"{where}: no \"settings\" object; expected the checkpoint's metadata as save_checkpoint "
                         "writes it (settings, normaliser)")
    s = meta["settings"]
    defaults = TrainSettings()
    context = s.get("context", [])
    known = isinstance(context, list) and all(c in CONTEXT_WIDTHS for c in context)
    calibration_rows = 1 + (input_width(context) if known else 3)  # the motion (and context) channels and a constant
    checks = {
        "architecture": (lambda v: v in ARCHITECTURES, f"one of {', '.join(ARCHITECTURES)}"),
        "window": (lambda v: is_int(v) and 1 <= v <= MAX_WINDOW, f"an integer 1-{MAX_WINDOW}"),
        "encoding": (lambda v: v in ENCODINGS, f"one of {', '.join(ENCODINGS)}"),
        "form": (lambda v: v in FORMS, f"one of {', '.join(FORMS)}"),
        "loss": (lambda v: v in LOSSES, f"one of {', '.join(LOSSES)}"),
        "base": (lambda v: v in BASES, f"one of {', '.join(BASES)}"),
        "calibration": (lambda v: v is None or (isinstance(v, list) and len(v) == calibration_rows and all(
            isinstance(r, list) and len(r) == 3 and all(is_number(x) for x in r) for r in v)),
            f"null or {calibration_rows} rows of 3 numbers"),
        "chunk": (lambda v: is_int(v) and v >= 1, "a whole number of steps, 1 or more"),
        "gain": (lambda v: is_number(v) and 0.0 <= v <= 1.0, "a number 0-1"),
        "overrides": (lambda v: isinstance(v, dict), "an object"),
        "context": (lambda v: isinstance(v, list) and all(c in CONTEXT_WIDTHS for c in v),
                    f"a list of some of {', '.join(CONTEXT_WIDTHS)}"),
    }
    for key, (ok, expected) in checks.items():
        if not ok(s.get(key, getattr(defaults, key))):
            raise bad(f"settings.{key}", expected, s[key])
    for key, value in s.get("overrides", {}).items():
        if key not in OVERRIDES:
            raise bad("settings.overrides", f"some of {', '.join(OVERRIDES)}", key)
        ok, expected = OVERRIDES[key]
        if not ok(value):
            raise bad(f"settings.overrides.{key}", expected, value)
    settings = TrainSettings(**{k: v for k, v in s.items() if k in TrainSettings.__dataclass_fields__})
    try:
        check_form(settings)
    except InputError as e:
        raise InputError(f"{where}: {e}") from None
    norm = meta.get("normaliser")
    width = input_width(settings.context)
    limits = [norm.get(k) if isinstance(norm, dict) else None for k in ("lo", "hi")]
    if not all(isinstance(v, list) and len(v) == width and all(is_number(x) for x in v) for v in limits):
        raise bad("normaliser", f'an object {{"lo": [{width} numbers], "hi": [{width} numbers]}}', norm)
    if not all(hi > lo for lo, hi in zip(*limits, strict=True)):
        raise bad("normaliser", "hi above lo in each input channel", norm)
    targets = [norm.get(k) for k in ("target_lo", "target_hi")]
    if targets != [None, None]:
        if not all(isinstance(v, list) and len(v) == 3 and all(is_number(x) for x in v) for v in targets):
            raise bad("normaliser", 'target_lo and target_hi as [3 numbers] each', norm)
        if not all(hi > lo for lo, hi in zip(*targets, strict=True)):
            raise bad("normaliser", "target_hi above target_lo in each of x, y and theta", norm)
    return settings, Normaliser.from_dict(norm)


def base_motions(slam: np.ndarray, settings: TrainSettings, context: dict | None = None) -> np.ndarray:
    """The motions the stream form's correction is added to (see TrainSettings.base)."""
    slam_motion = motions(slam)
    if settings.calibration is None:
        return slam_motion
    extra = context_track(len(slam), context, settings.context)
    return calibrate(slam_motion, np.asarray(settings.calibration), extra)


def stream_inputs(slam: np.ndarray, settings: TrainSettings, context: dict | None) -> np.ndarray:
    """The stream form's inputs along a trajectory: SLAM's per-frame motions, then the context channels."""
    extra = context_track(len(slam), context, settings.context)
    return motions(slam) if extra is None else np.concatenate([motions(slam), extra], axis=1)


def stream_arrays(pair, settings: TrainSettings) -> tuple[np.ndarray, np.ndarray]:
    """The stream form's inputs (stream_inputs) and targets (the corrections of the base motions) along a pair."""
    return stream_inputs(pair.slam, settings, pair.context), motion_corrections(
        base_motions(pair.slam, settings, pair.context), pair.ground_truth)


def _padded(pairs, norm: Normaliser, settings: TrainSettings) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(P, T, C) normalised inputs and (P, T, 3) targets, padded to the longest pair, and the (P, T) mask
    of real motions (row 0 of each pair made none)."""
    longest = max(len(p.slam) for p in pairs)
    x = np.full((len(pairs), longest, input_width(settings.context)), 0.5, np.float32)
    y = np.full((len(pairs), longest, 3), 0.5, np.float32)
    mask = np.zeros((len(pairs), longest), bool)
    for i, p in enumerate(pairs):
        inputs, targets = stream_arrays(p, settings)
        x[i, :len(p.slam)] = norm.forward(inputs)
        y[i, :len(p.slam)] = norm.forward_target(targets)
        mask[i, 1:len(p.slam)] = True
    return torch.as_tensor(x), torch.as_tensor(y), torch.as_tensor(mask)


def _masked_l1(prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    return ((prediction - target).abs() * weights)[mask].mean()


LOSSES = ("drift", "motion")


class DriftLoss(nn.Module):
    """The mean ATE of a chunk as the correction makes it: the SLAM motions plus the (denormalised)
    corrections, integrated from the true pose before the chunk; plus THETA_LEVER metres per radian of
    heading error. A bias in the correction grows along the chunk, while the motions' random part
    averages out, so the systematic error is what this loss sees."""

    def __init__(self, norm: Normaliser) -> None:
        super().__init__()
        lo, hi = (torch.as_tensor(v, dtype=torch.float32) for v in (norm.target_lo, norm.target_hi))
        self.register_buffer("scale", (hi - lo) / (HIGH - LOW))
        self.register_buffer("offset", lo - LOW * (hi - lo) / (HIGH - LOW))
        self.lever = THETA_LEVER["increments"]

    def forward(self, out: torch.Tensor, motion: torch.Tensor, truth: torch.Tensor, before: torch.Tensor,
                mask: torch.Tensor) -> torch.Tensor:
        m = motion + out * self.scale + self.offset
        heading = before[:, None, 2] + torch.cumsum(m[..., 2], dim=1)
        previous = torch.cat([before[:, None, 2], heading[:, :-1]], dim=1)
        c, s = torch.cos(previous), torch.sin(previous)
        steps = torch.stack([c * m[..., 0] - s * m[..., 1], s * m[..., 0] + c * m[..., 1]], dim=-1)
        position = before[:, None, :2] + torch.cumsum(steps, dim=1)
        error = torch.linalg.vector_norm(position - truth[..., :2], dim=-1)
        turn = heading - truth[..., 2]
        error = error + self.lever * torch.atan2(torch.sin(turn), torch.cos(turn)).abs()
        return error[mask].mean()


def _raw(pairs, longest: int, settings: TrainSettings) -> tuple[torch.Tensor, torch.Tensor]:
    """(P, T, 3) base motions and ground-truth poses, padded (zeros) to `longest`."""
    motion = np.zeros((len(pairs), longest, 3), np.float32)
    truth = np.zeros((len(pairs), longest, 3), np.float32)
    for i, p in enumerate(pairs):
        motion[i, :len(p.slam)] = base_motions(p.slam, settings, p.context)
        truth[i, :len(p.slam)] = p.ground_truth
        truth[i, len(p.slam):] = p.ground_truth[-1]
    return torch.as_tensor(motion), torch.as_tensor(truth)


STREAM_BATCH = 8  # trajectories side by side per update; with `chunk` steps each


def train_stream(train_pairs, val_pairs, settings: TrainSettings, progress: bool = True) -> Trained:
    """The stream form: each batch of trajectories runs from its first pose to its last in chunks of
    `settings.chunk` steps, the state carried from one chunk to the next (its gradient is not: truncated
    back-propagation) and Adam stepping after each chunk; early stopping on the validation mean ATE."""
    from tqdm import tqdm

    torch.manual_seed(settings.seed)
    rng = np.random.default_rng(settings.seed)
    train_pairs = [p for p in train_pairs if len(p.slam) >= 2]
    if not train_pairs or not val_pairs:
        raise InputError("the stream form needs training and validation trajectories of 2 poses or more")
    if settings.init:
        loaded = load_checkpoint(settings.init)
        if (loaded.settings.form, loaded.settings.architecture, loaded.settings.context) != ("stream", settings.architecture,
                                                                                          settings.context):
            raise InputError(f"{settings.init}: a {loaded.settings.architecture} network ({loaded.settings.form} form) "
                             f"cannot be fine-tuned as a {settings.architecture} in the stream form")
        model, norm = loaded.model, loaded.normaliser
        settings = replace(settings, base=loaded.settings.base, calibration=loaded.settings.calibration)
    else:
        if settings.base == "calibration":
            settings = replace(settings, calibration=fit_calibration(train_pairs, settings.context).tolist())
        inputs, targets = zip(*(stream_arrays(p, settings) for p in train_pairs), strict=True)
        norm = Normaliser.fit(np.concatenate(inputs)[:, None], np.concatenate(targets), "increments")
        model = build(settings.architecture, settings.window, input_width(settings.context), **settings.overrides)
        zero_output_layer(model)
    xt, yt, mt = _padded(train_pairs, norm, settings)
    raw_motion, truth = _raw(train_pairs, xt.shape[1], settings)
    drift = DriftLoss(norm)
    weights = torch.as_tensor(norm.target_units() * np.array([1.0, 1.0, THETA_LEVER["increments"]]), dtype=torch.float32)
    optimiser = torch.optim.Adam(model.parameters(), lr=settings.learning_rate)
    history: list[dict] = []
    start = time.monotonic()
    stopping = EarlyStopping(settings, start)
    bar = tqdm(range(settings.epochs), desc=f"train {settings.architecture} (stream)", unit="epoch", disable=not progress)
    for epoch in bar:
        model.train()
        total, steps = 0.0, 0
        order = rng.permutation(len(xt))
        for b in range(0, len(order), STREAM_BATCH):
            idx = torch.as_tensor(order[b:b + STREAM_BATCH])
            state = None
            for c in range(0, xt.shape[1], settings.chunk):
                m = mt[idx, c:c + settings.chunk]
                if not m.any():
                    break
                optimiser.zero_grad()
                span = slice(c, c + settings.chunk)
                out, state = model.stream(xt[idx, span], state)
                state = [(h.detach(), cell.detach()) for h, cell in state]
                if settings.loss == "drift":
                    loss = drift(out, raw_motion[idx, span], truth[idx, span], truth[idx, max(c - 1, 0)], m)
                else:
                    loss = _masked_l1(out, yt[idx, span], m, weights)
                loss.backward()
                optimiser.step()
                total += loss.item() * int(m.sum())
                steps += int(m.sum())
        # Early stopping on the validation trajectories' mean ATE, the score itself: the motions' L1 is
        # dominated by their random part, in which the systematic part the correction removes is a
        # change too small to stop on.
        val_ate = float(np.mean([mean_ate(correct_stream(model, replace(settings, gain=1.0), norm, p.slam, context=p.context),
                                          p.ground_truth, settings.window - 1) for p in val_pairs]))
        history.append({"epoch": epoch + 1, f"train_{settings.loss}": total / steps,
                        "val_mae": _stream_loss(model, val_pairs, norm, weights, settings),
                        "val_mean_ate": val_ate})
        bar.set_postfix(train=f"{total / steps:.5f}", val_ate=f"{val_ate:.4f}")
        if stopping.done(val_ate, model):
            break
    bar.close()
    model.load_state_dict(stopping.best_state)
    gain, by_gain = fit_gain(model, settings, norm, val_pairs)
    meta = {"architecture": settings.architecture, "form": "stream", "parameters": parameter_count(model),
            "epochs_run": len(history), "best_val_mean_ate": stopping.best, "train_steps": int(mt.sum()), "device": "cpu",
            "seconds": round(time.monotonic() - start, 1), "gain": gain, "val_mean_ate_by_gain": by_gain}
    return Trained(model, replace(settings, gain=gain), norm, history, meta)


@torch.no_grad()
def _stream_loss(model: nn.Module, pairs, norm: Normaliser, weights: torch.Tensor, settings: TrainSettings) -> float:
    model.eval()
    total, steps = 0.0, 0
    for p in pairs:
        x, y, m = _padded([p], norm, settings)
        out, _ = model.stream(x)
        total += float(_masked_l1(out, y, m, weights)) * int(m.sum())
        steps += int(m.sum())
    return total / max(1, steps)


@torch.no_grad()
def correct_stream(model: nn.Module, settings: TrainSettings, norm: Normaliser, slam: np.ndarray,
                   bf16: bool = False, context: dict | None = None) -> np.ndarray:
    """The stream form's correction: one pass along the trajectory, every motion from the second pose
    on corrected and the poses integrated from the first."""
    model.eval()
    dtype = torch.bfloat16 if bf16 else torch.float32
    net = copy.deepcopy(model).to(dtype) if bf16 else model
    x = torch.as_tensor(norm.forward(stream_inputs(slam, settings, context))[None], dtype=dtype)
    out = net.stream(x)[0][0].float().numpy().astype(np.float64)
    motion = base_motions(slam, settings, context)
    if settings.base == "calibration":  # the gain is the network's share on top of the calibration
        motion[1:] += settings.gain * norm.inverse_target(out[1:])
        return integrate(slam[0], motion)
    motion[1:] += norm.inverse_target(out[1:])
    corrected = integrate(slam[0], motion)
    return corrected if settings.gain == 1.0 else blend(slam, corrected, settings.gain)
