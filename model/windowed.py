"""The windowed form (the paper's): a network reads each window of `window` poses from a zero state
and corrects the window's last pose. Its samples, its training (one epoch of shuffled batches, the
validation loss) and its correction of a trajectory."""

from __future__ import annotations

import copy

import numpy as np
import torch
from torch import nn

from model.checkpoint import load_checkpoint
from model.gain import blend
from model.losses import training_loss
from model.networks import build, zero_output_layer
from model.settings import TrainSettings
from model.windows import (
    CORRECTION_ENCODINGS,
    Normaliser,
    context_track,
    decode_outputs,
    encode_inputs,
    encode_targets,
    input_width,
    window_indices,
)
from slam.core.errors import InputError


def windows_of(pairs, settings: TrainSettings, stride: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The encoded windows (every `stride`-th, default the settings') of the pairs and their targets."""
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


def _network(settings: TrainSettings, x_train: np.ndarray, y_train: np.ndarray) -> tuple[nn.Module, Normaliser]:
    """A new network and normaliser for the training windows, or (settings.init) a checkpoint's to
    fine-tune, which must read and write the same windows."""
    if settings.init:
        loaded = load_checkpoint(settings.init)
        init = loaded.settings
        if (init.architecture, init.window, init.encoding, init.context) != (settings.architecture, settings.window,
                                                                            settings.encoding, settings.context):
            raise InputError(f"{settings.init}: a {init.architecture} network of window {init.window} ({init.encoding}) cannot "
                             f"be fine-tuned as a {settings.architecture} of window {settings.window} ({settings.encoding})")
        return loaded.model, loaded.normaliser
    norm = Normaliser.fit(x_train, y_train, settings.encoding)
    model = build(settings.architecture, settings.window, input_width(settings.context), **settings.overrides)
    if settings.encoding in CORRECTION_ENCODINGS:
        zero_output_layer(model)  # starts as the identity: no correction
    return model, norm


class WindowedTraining:
    """The windowed form as model.training's loop runs it: every window of the training pairs (every
    `stride`-th) a sample, shuffled into batches each epoch; early stopping on the validation loss."""

    score_name = "val_mae"

    def __init__(self, train_pairs, val_pairs, settings: TrainSettings, dev: torch.device) -> None:
        x_train, y_train = windows_of(train_pairs, settings)
        x_val, y_val = windows_of(val_pairs, settings, stride=max(1, settings.stride))
        model, norm = _network(settings, x_train, y_train)
        self.model, self.settings, self.normaliser, self.device = model.to(dev), settings, norm, dev
        as_tensor = lambda a: torch.as_tensor(a, dtype=torch.float32, device=dev)  # noqa: E731
        self.xt, self.xv = as_tensor(norm.forward(x_train)), as_tensor(norm.forward(x_val))
        self.yt, self.yv = as_tensor(norm.forward_target(y_train)), as_tensor(norm.forward_target(y_val))
        self.optimiser = torch.optim.Adam(self.model.parameters(), lr=settings.learning_rate)
        self.loss_fn = training_loss(settings.encoding, norm, dev)
        self.summary = {"train_windows": len(self.xt), "val_windows": len(self.xv)}
        self.correct = correct_windowed

    def epoch(self, rng: np.random.Generator) -> dict[str, float]:
        order = torch.as_tensor(rng.permutation(len(self.xt)), device=self.device)
        total = 0.0
        for k in range(0, len(order), self.settings.batch):
            idx = order[k:k + self.settings.batch]
            self.optimiser.zero_grad()
            loss = self.loss_fn(self.model(self.xt[idx]), self.yt[idx])
            loss.backward()
            self.optimiser.step()
            total += loss.item() * len(idx)
        return {"train_mae": total / len(self.xt)}

    def validate(self) -> tuple[float, dict[str, float]]:
        val = evaluate_loss(self.model, self.xv, self.yv, self.loss_fn)
        return val, {"val_mae": val}


@torch.no_grad()
def evaluate_loss(model: nn.Module, x: torch.Tensor, y: torch.Tensor, loss_fn: nn.Module, batch: int = 2000) -> float:
    model.eval()
    total = sum(float(loss_fn(model(x[k:k + batch]), y[k:k + batch])) * len(x[k:k + batch]) for k in range(0, len(x), batch))
    return total / max(1, len(x))


@torch.no_grad()
def correct_windowed(model: nn.Module, settings: TrainSettings, norm: Normaliser, slam: np.ndarray, batch: int = 4096,
                     bf16: bool = False, context: dict | None = None) -> np.ndarray:
    """Corrected poses: every pose with `window - 1` poses before it; the first ones stay as they were.
    `context`: the run's (model.dataset.CONTEXT), which a model with context inputs reads.

    `bf16` runs the network in bfloat16 (about 1.6 x faster on CPUs with AMX/AVX-512 bf16; outputs
    within ~2e-3 of float32 in the normalised range, i.e. millimetres for the relative encoding)."""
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
