"""Training, one loop for both forms (model.windowed, model.stream): Adam on the form's loss, early
stopping on its validation score, the best epoch's weights kept, then the gain fitted on the
validation trajectories (model.gain) and the run's metadata recorded."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import torch
from torch import nn

from model.gain import fit_gain
from model.networks import parameter_count
from model.settings import Trained, TrainSettings, check_form
from model.stream import StreamTraining
from model.windowed import WindowedTraining
from slam.core.progress import TERMINAL, Progress


def device() -> torch.device:
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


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


def train(train_pairs, val_pairs, settings: TrainSettings, progress: Progress = TERMINAL) -> Trained:
    """A network trained on `train_pairs` in the settings' form, early-stopped and its gain fitted on
    `val_pairs`."""
    check_form(settings)
    torch.manual_seed(settings.seed)
    rng = np.random.default_rng(settings.seed)
    stream = settings.form == "stream"
    form = (StreamTraining if stream else WindowedTraining)(train_pairs, val_pairs, settings, device())
    history: list[dict] = []
    start = time.monotonic()
    stopping = EarlyStopping(settings, start)
    name = f"train {settings.architecture}" + (" (stream)" if stream else "")
    with progress.step(name, settings.epochs, unit="epoch") as advance:
        for epoch in range(settings.epochs):
            form.model.train()
            trained = form.epoch(rng)
            score, validation = form.validate()
            history.append({"epoch": epoch + 1, **trained, **validation})
            advance()
            if stopping.done(score, form.model):
                break
    model = form.model
    model.load_state_dict(stopping.best_state)
    model = model.cpu()
    settings = form.settings  # the stream form's, with the calibration it fitted
    gain, by_gain = fit_gain(model, settings, form.normaliser, val_pairs, form.correct)
    meta = {"architecture": settings.architecture, **({"form": "stream"} if stream else {}),
            "parameters": parameter_count(model), "epochs_run": len(history), f"best_{form.score_name}": stopping.best,
            **form.summary, "device": str(form.device), "seconds": round(time.monotonic() - start, 1), "gain": gain,
            "val_mean_ate_by_gain": by_gain}
    return Trained(model, replace(settings, gain=gain), form.normaliser, history, meta)
