"""What a network adds over the calibration of the same inputs, stated plainly: on each trajectory the
difference of the two mean ATEs (network minus calibration: below zero, the network is better), its
mean, a seeded bootstrap 95 % interval of that mean, and on how many trajectories the network is
better. `experiment` and `score` report it for every network; the README's headline is its verdict."""

from __future__ import annotations

import numpy as np

RESAMPLES = 10_000
NOTHING = "the calibration does it; {network} adds nothing measurable here"


def paired_margin(network: list[float] | np.ndarray, calibration: list[float] | np.ndarray, seed: int = 0,
                  resamples: int = RESAMPLES, name: str = "the LSTM") -> dict:
    """The paired difference network - calibration over trajectories (metres): its mean, the bootstrap
    95 % interval of the mean (trajectories resampled with replacement, `seed`), the count where the
    network is better, and the verdict in words."""
    d = np.asarray(network, float) - np.asarray(calibration, float)
    if d.ndim != 1 or not len(d):
        raise ValueError("a paired margin needs one value per trajectory for both, at least one")
    rng = np.random.default_rng(seed)
    means = d[rng.integers(0, len(d), (resamples, len(d)))].mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    out = {"trajectories": len(d), "mean_m": float(d.mean()), "ci95_m": [float(lo), float(hi)],
           "better": int((d < 0).sum()), "seed": seed, "resamples": resamples}
    return {**out, "verdict": verdict(out, name)}


def verdict(margin: dict, network: str = "the LSTM") -> str:
    """The margin in one sentence: `network` better or worse beyond the interval, or nothing measurable."""
    lo, hi = margin["ci95_m"]
    if lo <= 0 <= hi:
        return NOTHING.format(network=network)
    n, better = margin["trajectories"], margin["better"]
    side = "better" if hi < 0 else "worse"
    return (f"{network} is {side} than the calibration of its inputs by {1000 * abs(margin['mean_m']):.1f} mm "
            f"(95 % interval {1000 * lo:+.1f} to {1000 * hi:+.1f} mm; better on {better} of {n})")


def margin_row(method: str, against: str, margin: dict) -> dict:
    """A table row of a margin, in millimetres."""
    lo, hi = margin["ci95_m"]
    return {"network": method, "minus": against, "trajectories": margin["trajectories"],
            "mean (mm)": round(1000 * margin["mean_m"], 2), "95 % interval (mm)": f"[{1000 * lo:+.2f}, {1000 * hi:+.2f}]",
            "better on": f"{margin['better']} of {margin['trajectories']}", "verdict": margin["verdict"]}


def same_inputs(method: str) -> str:
    """The --methods name of the calibration of a method's inputs: "calibration" for SLAM's motions
    alone, "calibration+odometry" for a method reading the odometry too."""
    _, *context = method.split("+")  # model.experiment.WITH: METHOD+CONTEXT+...
    return "+".join(["calibration", *context])


def experiment_margins(methods: list[str], names: dict[str, str], table3: list[dict], seed: int) -> tuple[dict, list[dict]]:
    """Every learned method's paired margin over the calibration of its inputs on the test trajectories
    of an experiment's Table III (one row per test trajectory; the rows must have both columns):
    results.json's "paired" and the table's rows."""
    found, rows = {}, []
    for m in methods:
        if m.startswith("calibration"):
            continue
        against = same_inputs(m)
        network = "the LSTM" if "LSTM" in names[m] else f"the {names[m]}"
        margin = paired_margin([r[names[m]] for r in table3], [r[names[against]] for r in table3], seed, name=network)
        found[names[m]] = {"minus": names[against], **margin}
        rows.append(margin_row(names[m], names[against], margin))
    return found, rows
