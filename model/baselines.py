"""The baselines beside the networks (the linear motion calibration is model.calibration's):

- the paper's epsilon-SVR (degree-5 polynomial kernel, scikit-learn), one regressor per output, on
  the flattened normalised window. Kernel SVR scales with the square of the samples or worse, so it
  trains on at most `max_samples` windows drawn with the seed, with libsvm's iterations bounded;
- the 1-NN lookup, the memorisation ceiling."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.multioutput import MultiOutputRegressor
from sklearn.neighbors import KDTree
from sklearn.svm import SVR

from model.settings import TrainSettings
from model.windowed import windows_of
from model.windows import Normaliser, context_track, decode_outputs, encode_inputs, window_indices
from slam.core.geometry import wrap_angle


@dataclass
class SvrModel:
    regressor: MultiOutputRegressor
    settings: TrainSettings
    normaliser: Normaliser


def train_svr(train_pairs, settings: TrainSettings, max_samples: int = 1500, epsilon: float = 0.01,
              max_iter: int = 200_000) -> SvrModel:
    x, y = windows_of(train_pairs, settings)
    norm = Normaliser.fit(x, y, settings.encoding)
    rng = np.random.default_rng(settings.seed)
    pick = rng.choice(len(x), size=min(max_samples, len(x)), replace=False)
    # A degree-5 polynomial kernel converges slowly; max_iter bounds libsvm's work (it warns when hit).
    reg = MultiOutputRegressor(SVR(kernel="poly", degree=5, epsilon=epsilon, C=1.0, gamma="scale", max_iter=max_iter,
                                   cache_size=1000))
    reg.fit(norm.forward(x[pick]).reshape(len(pick), -1), norm.forward_target(y[pick]))
    return SvrModel(reg, settings, norm)


def correct_svr(model: SvrModel, slam: np.ndarray, context: dict | None = None) -> np.ndarray:
    s = model.settings
    ends = window_indices(len(slam), s.window)
    extra = context_track(len(slam), context, s.context)
    x = model.normaliser.forward(encode_inputs(slam, s.window, s.encoding, ends, extra)).reshape(len(ends), -1)
    out = model.normaliser.inverse_target(model.regressor.predict(x))
    fixed = slam.copy()
    fixed[ends] = decode_outputs(slam, out, s.window, s.encoding, ends)
    return fixed


@dataclass
class NearestNeighbourModel:
    """The memorisation ceiling: each window gets the correction (ground truth - SLAM) of the
    training window whose last SLAM position is nearest. It knows nothing but where the robot was,
    so whatever it gains on a split shows how much that split rewards remembering training poses."""

    tree: KDTree
    corrections: np.ndarray  # (M, 3): ground truth - SLAM at each training window's last pose
    window: int


def train_nearest(train_pairs, window: int) -> NearestNeighbourModel:
    keys, corrections = [], []
    for p in train_pairs:
        ends = window_indices(len(p.slam), window)
        keys.append(p.slam[ends, :2])
        delta = p.ground_truth[ends] - p.slam[ends]
        delta[:, 2] = wrap_angle(delta[:, 2])
        corrections.append(delta)
    if not keys or not sum(len(k) for k in keys):
        raise ValueError(f"no training trajectory is longer than the window ({window} poses)")
    return NearestNeighbourModel(KDTree(np.concatenate(keys)), np.concatenate(corrections), window)


def correct_nearest(model: NearestNeighbourModel, slam: np.ndarray) -> np.ndarray:
    ends = window_indices(len(slam), model.window)
    fixed = slam.copy()
    if len(ends):
        nearest = model.tree.query(slam[ends, :2], k=1, return_distance=False)[:, 0]
        fixed[ends] = slam[ends] + model.corrections[nearest]
        fixed[ends, 2] = wrap_angle(fixed[ends, 2])
    return fixed
