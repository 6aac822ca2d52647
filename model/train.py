"""Training (Adam, mean absolute error, early stopping on the validation set), checkpoints with
their metadata, and correcting a trajectory with a trained model."""

from __future__ import annotations

import copy
import json
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

from model.networks import build, parameter_count
from model.windows import Normaliser, decode_outputs, encode_inputs, encode_targets, window_indices
from slam.errors import InputError


@dataclass
class TrainSettings:
    architecture: str = "stacked"
    encoding: str = "absolute"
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
    # training (0: the network never helped there, so the SLAM poses are kept as they are).
    gain: float = 1.0


def device() -> torch.device:
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def windows_of(pairs, settings: TrainSettings, stride: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    xs, ys = [], []
    for p in pairs:
        ends = window_indices(len(p.slam), settings.window, stride or settings.stride)
        if len(ends) == 0:
            continue
        xs.append(encode_inputs(p.slam, settings.window, settings.encoding, ends))
        ys.append(encode_targets(p.slam, p.ground_truth, settings.window, settings.encoding, ends))
    if not xs:
        raise InputError(f"no trajectory is longer than the window ({settings.window} poses)")
    return np.concatenate(xs), np.concatenate(ys)


@dataclass
class Trained:
    model: nn.Module
    settings: TrainSettings
    normaliser: Normaliser
    history: list[dict]
    metadata: dict


def train(train_pairs, val_pairs, settings: TrainSettings, progress: bool = True) -> Trained:
    from tqdm import tqdm

    torch.manual_seed(settings.seed)
    rng = np.random.default_rng(settings.seed)
    x_train, y_train = windows_of(train_pairs, settings)
    x_val, y_val = windows_of(val_pairs, settings, stride=max(1, settings.stride))
    dev = device()
    if settings.init:
        model, init, norm, _ = load_checkpoint(settings.init)
        if (init.architecture, init.window, init.encoding) != (settings.architecture, settings.window, settings.encoding):
            raise InputError(f"{settings.init}: a {init.architecture} network of window {init.window} ({init.encoding}) cannot "
                             f"be fine-tuned as a {settings.architecture} of window {settings.window} ({settings.encoding})")
        model = model.to(dev)
    else:
        norm = Normaliser.fit(x_train, y_train, settings.encoding)
        model = build(settings.architecture, settings.window, **settings.overrides).to(dev)
    to = lambda a: torch.as_tensor(norm.forward(a), dtype=torch.float32, device=dev)  # noqa: E731
    xt, yt, xv, yv = to(x_train), to(y_train), to(x_val), to(y_val)
    optimiser = torch.optim.Adam(model.parameters(), lr=settings.learning_rate)
    loss_fn = nn.L1Loss()
    best, best_state, since, history = np.inf, None, 0, []
    start = time.monotonic()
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
        if val < best:
            best, since = val, 0
            best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        else:
            since += 1
        if since >= settings.patience:
            break
        if settings.max_minutes and time.monotonic() - start > 60 * settings.max_minutes:
            break
    bar.close()
    model.load_state_dict(best_state)
    model = model.cpu()
    gain, by_gain = fit_gain(model, settings, norm, val_pairs)
    meta = {"architecture": settings.architecture, "parameters": parameter_count(model), "epochs_run": len(history),
            "best_val_mae": best, "train_windows": len(xt), "val_windows": len(xv), "device": str(dev),
            "seconds": round(time.monotonic() - start, 1), "gain": gain, "val_mean_ate_by_gain": by_gain}
    return Trained(model, replace(settings, gain=gain), norm, history, meta)


GAINS = tuple(round(g, 2) for g in np.linspace(0.0, 1.0, 11))


def blend(slam: np.ndarray, fixed: np.ndarray, gain: float) -> np.ndarray:
    """SLAM poses moved `gain` of the way to the network's poses (theta along the short way round)."""
    from slam.geometry import wrap_angle

    out = slam + gain * (fixed - slam)
    out[:, 2] = wrap_angle(slam[:, 2] + gain * wrap_angle(fixed[:, 2] - slam[:, 2]))
    return out


def mean_ate(est: np.ndarray, gt: np.ndarray, start: int) -> float:
    """Mean ATE (no alignment: SLAM and ground truth share the world frame) from pose `start` on."""
    return float(np.linalg.norm(est[start:, :2] - gt[start:, :2], axis=1).mean())


def fit_gain(model: nn.Module, settings: TrainSettings, norm: Normaliser, val_pairs) -> tuple[float, dict[str, float]]:
    """The share of the correction with the lowest mean ATE on the validation trajectories."""
    start = settings.window - 1
    raw = [(p, correct(model, replace(settings, gain=1.0), norm, p.slam)) for p in val_pairs if len(p.slam) >= settings.window]
    if not raw:
        return 1.0, {}
    scores = {}
    for g in GAINS:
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
            bf16: bool = False) -> np.ndarray:
    """Corrected poses: every pose with `window - 1` poses before it; the first ones stay as they were.

    `bf16` runs the network in bfloat16 (about 1.6 x faster on CPUs with AMX/AVX-512 bf16; outputs
    within ~2e-3 of float32 in the normalised range, i.e. millimetres for the relative encoding)."""
    if len(slam) < settings.window:
        raise InputError(f"the trajectory has {len(slam)} poses, fewer than the model's window of {settings.window}")
    model.eval()
    dtype = torch.bfloat16 if bf16 else torch.float32
    net = copy.deepcopy(model).to(dtype) if bf16 else model
    ends = window_indices(len(slam), settings.window)
    x = torch.as_tensor(norm.forward(encode_inputs(slam, settings.window, settings.encoding, ends)), dtype=dtype)
    out = np.concatenate([net(x[k:k + batch]).float().numpy() for k in range(0, len(x), batch)])
    corrected = slam.copy()
    corrected[ends] = decode_outputs(slam, norm.inverse(out.astype(np.float64)), settings.window, settings.encoding, ends)
    return corrected if settings.gain == 1.0 else blend(slam, corrected, settings.gain)


def save_checkpoint(trained: Trained, path: Path, extra: dict | None = None) -> None:
    """A state dict (loaded with weights_only=True) and a JSON of everything needed to use it."""
    from slam.fileio import atomic_write_text

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.partial")
    torch.save(trained.model.state_dict(), tmp)
    tmp.replace(path)
    meta = {"settings": asdict(trained.settings), "normaliser": trained.normaliser.as_dict(), **trained.metadata,
            "history": trained.history, **(extra or {})}
    atomic_write_text(path.with_suffix(".json"), json.dumps(meta, indent=1) + "\n")


def load_checkpoint(path: str | Path) -> tuple[nn.Module, TrainSettings, Normaliser, dict]:
    path = Path(path)
    meta_path = path.with_suffix(".json")
    if not path.exists():
        raise InputError(f"{path}: checkpoint not found")
    if not meta_path.exists():
        raise InputError(f"{meta_path}: the checkpoint's metadata (window, normalisation) is missing")
    meta = json.loads(meta_path.read_text())
    known = TrainSettings.__dataclass_fields__
    settings = TrainSettings(**{k: v for k, v in meta["settings"].items() if k in known})
    model = build(settings.architecture, settings.window, **settings.overrides)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        model.load_state_dict(state)
    except RuntimeError as e:
        first = str(e).strip().splitlines()[0]
        arch = settings.architecture
        raise InputError(f"{path}: does not fit a {arch} network of window {settings.window} ({first})") from None
    except Exception as e:  # a file that is not a torch checkpoint
        raise InputError(f"{path}: not a readable checkpoint ({type(e).__name__})") from None
    return model, settings, Normaliser.from_dict(meta["normaliser"]), meta
