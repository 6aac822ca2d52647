"""The stream form: the recurrent layers run once along each trajectory (increments encoding),
carrying their state, so every motion from the second pose on is corrected from every motion before
it. Its inputs and targets, its training (truncated back-propagation in chunks; early stopping on the
validation mean ATE) and its correction of a trajectory."""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import torch
from torch import nn

from model.calibration import calibrate, fit_calibration
from model.checkpoint import load_checkpoint
from model.gain import blend, mean_ate
from model.losses import DriftLoss, training_loss
from model.networks import build, zero_output_layer
from model.settings import TrainSettings
from model.windows import Normaliser, context_track, input_width, integrate, motion_corrections, motions
from slam.core.errors import InputError

STREAM_BATCH = 8  # trajectories side by side per update; with `chunk` steps each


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


def _raw(pairs, longest: int, settings: TrainSettings) -> tuple[torch.Tensor, torch.Tensor]:
    """(P, T, 3) base motions and ground-truth poses, padded (zeros) to `longest`."""
    motion = np.zeros((len(pairs), longest, 3), np.float32)
    truth = np.zeros((len(pairs), longest, 3), np.float32)
    for i, p in enumerate(pairs):
        motion[i, :len(p.slam)] = base_motions(p.slam, settings, p.context)
        truth[i, :len(p.slam)] = p.ground_truth
        truth[i, len(p.slam):] = p.ground_truth[-1]
    return torch.as_tensor(motion), torch.as_tensor(truth)


def _network(train_pairs, settings: TrainSettings) -> tuple[nn.Module, Normaliser, TrainSettings]:
    """A new zero-initialised network and its normaliser (on a calibration base, fitted on the training
    pairs), or (settings.init) a stream checkpoint's to fine-tune, with its base; and the settings."""
    if settings.init:
        loaded = load_checkpoint(settings.init)
        if (loaded.settings.form, loaded.settings.architecture, loaded.settings.context) != ("stream", settings.architecture,
                                                                                          settings.context):
            raise InputError(f"{settings.init}: a {loaded.settings.architecture} network ({loaded.settings.form} form) "
                             f"cannot be fine-tuned as a {settings.architecture} in the stream form")
        return loaded.model, loaded.normaliser, replace(settings, base=loaded.settings.base,
                                                        calibration=loaded.settings.calibration)
    if settings.base == "calibration":
        settings = replace(settings, calibration=fit_calibration(train_pairs, settings.context).tolist())
    inputs, targets = zip(*(stream_arrays(p, settings) for p in train_pairs), strict=True)
    norm = Normaliser.fit(np.concatenate(inputs)[:, None], np.concatenate(targets), "increments")
    model = build(settings.architecture, settings.window, input_width(settings.context), **settings.overrides)
    zero_output_layer(model)
    return model, norm, settings


class StreamTraining:
    """The stream form as model.training's loop runs it: each batch of trajectories runs from its first
    pose to its last in chunks of `settings.chunk` steps, the state carried from one chunk to the next
    (its gradient is not: truncated back-propagation) and Adam stepping after each chunk."""

    score_name = "val_mean_ate"

    def __init__(self, train_pairs, val_pairs, settings: TrainSettings, dev: torch.device) -> None:
        train_pairs = [p for p in train_pairs if len(p.slam) >= 2]
        if not train_pairs or not val_pairs:
            raise InputError("the stream form needs training and validation trajectories of 2 poses or more")
        self.model, self.normaliser, self.settings = _network(train_pairs, settings)
        # The stream form trains on the CPU whatever `dev` offers, as it always has: its batches are a few
        # trajectories stepped chunk by chunk, and each epoch's validation corrects trajectory by trajectory.
        self.device = torch.device("cpu")
        self.val_pairs = val_pairs
        self.xt, self.yt, self.mt = _padded(train_pairs, self.normaliser, self.settings)
        self.raw_motion, self.truth = _raw(train_pairs, self.xt.shape[1], self.settings)
        self.drift = DriftLoss(self.normaliser)
        self.weighted = training_loss("increments", self.normaliser, self.device)  # the "motion" loss
        self.optimiser = torch.optim.Adam(self.model.parameters(), lr=self.settings.learning_rate)
        self.summary = {"train_steps": int(self.mt.sum())}
        self.correct = correct_stream

    def epoch(self, rng: np.random.Generator) -> dict[str, float]:
        total, steps = 0.0, 0
        order = rng.permutation(len(self.xt))
        for b in range(0, len(order), STREAM_BATCH):
            idx = torch.as_tensor(order[b:b + STREAM_BATCH])
            for loss, real in self._chunks(idx):
                total += loss * real
                steps += real
        return {f"train_{self.settings.loss}": total / steps}

    def _chunks(self, idx: torch.Tensor):
        """Train on the batch `idx` chunk by chunk, yielding each chunk's loss and its count of real motions."""
        chunk, state = self.settings.chunk, None
        for c in range(0, self.xt.shape[1], chunk):
            m = self.mt[idx, c:c + chunk]
            if not m.any():
                break
            self.optimiser.zero_grad()
            span = slice(c, c + chunk)
            out, state = self.model.stream(self.xt[idx, span], state)
            state = [(h.detach(), cell.detach()) for h, cell in state]
            if self.settings.loss == "drift":
                loss = self.drift(out, self.raw_motion[idx, span], self.truth[idx, span], self.truth[idx, max(c - 1, 0)], m)
            else:
                loss = self.weighted(out, self.yt[idx, span], m)
            loss.backward()
            self.optimiser.step()
            yield loss.item(), int(m.sum())

    def validate(self) -> tuple[float, dict[str, float]]:
        # Early stopping on the validation trajectories' mean ATE, the score itself: the motions' L1 is
        # dominated by their random part, in which the systematic part the correction removes is a
        # change too small to stop on.
        whole = replace(self.settings, gain=1.0)
        val_ate = float(np.mean([mean_ate(correct_stream(self.model, whole, self.normaliser, p.slam, context=p.context),
                                          p.ground_truth, self.settings.window - 1) for p in self.val_pairs]))
        return val_ate, {"val_mae": self._motion_loss(), "val_mean_ate": val_ate}

    @torch.no_grad()
    def _motion_loss(self) -> float:
        """The weighted L1 of the validation motions' corrections (the "motion" loss), for the history."""
        self.model.eval()
        total, steps = 0.0, 0
        for p in self.val_pairs:
            x, y, m = _padded([p], self.normaliser, self.settings)
            out, _ = self.model.stream(x)
            total += float(self.weighted(out, y, m)) * int(m.sum())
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
