"""The paper's epsilon-SVR baseline (degree-5 polynomial kernel, scikit-learn), one regressor per
output, on the flattened normalised window. Kernel SVR scales with the square of the samples or
worse, so it trains on at most `max_samples` windows drawn with the seed, with libsvm's iterations
bounded."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.multioutput import MultiOutputRegressor
from sklearn.svm import SVR

from model.train import TrainSettings, windows_of
from model.windows import Normaliser, decode_outputs, encode_inputs, window_indices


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
    reg.fit(norm.forward(x[pick]).reshape(len(pick), -1), norm.forward(y[pick]))
    return SvrModel(reg, settings, norm)


def correct_svr(model: SvrModel, slam: np.ndarray) -> np.ndarray:
    s = model.settings
    ends = window_indices(len(slam), s.window)
    x = model.normaliser.forward(encode_inputs(slam, s.window, s.encoding, ends)).reshape(len(ends), -1)
    out = model.normaliser.inverse(model.regressor.predict(x))
    fixed = slam.copy()
    fixed[ends] = decode_outputs(slam, out, s.window, s.encoding, ends)
    return fixed
