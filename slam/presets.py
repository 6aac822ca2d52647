"""Named bundles of settings (applied by slam.pipeline.apply_run_preset and
slam.sim.simulate.apply_simulation_preset). `paper` reproduces the error sources and SLAM set-up of Azzam et al.
(2021) rather than our own, better SLAM: the defaults stay ours.

Where each setting comes from (the paper's section on the simulated data and SLAM back-end):
* odometry: the standard odometry motion model (rot1, trans, rot2 with alpha1..alpha4) of the
  paper's Fig. 3, with a systematic part large enough to drift as its trajectories do (wheelbase
  error 10 %, wheel radius error 5 %; the paper gives no figures, these put the SLAM error in its
  Table III band of 0.17-0.71 m);
* measurements: the centroid of the visible part of an occluded object (our segmentation always
  does this) with sigmas set from the object's size (our ObservationSettings always do this);
  a detector that misses 30 % of visible objects and whose box edges jitter by 8 px, so that
  the visible parts, and with them the centroids, change from frame to frame;
* back-end: Gaussian noise as the paper assumes, so no robust kernel on the landmark factors, and
  odometry sigmas of about half the motion model's random part (a tenth of our defaults, which
  cover the systematic part as well): a back-end that believes its wheels and does not model the
  systematic drift. The paper gives no back-end sigmas; with these, 900-frame random drives in
  paper-room land at 0.165-0.275 m (seeds 1-4: 0.212, 0.165, 0.257, 0.275 m, odometry alone
  0.21-0.30 m) where our own back-end gets 0.07-0.12 m on the same frames.
"""

from __future__ import annotations

from slam.core.errors import InputError

PRESETS = ("paper",)

PAPER_ODOMETRY = {"wheelbase_error": 0.10, "wheel_radius_error": 0.05}
PAPER_DETECTOR = {"miss_rate": 0.3, "box_jitter": 8.0}
PAPER_BACKEND = {"robust": "none", "odom_sigma_xy": 0.0002, "odom_sigma_xy_per_m": 0.005, "odom_sigma_theta": 0.0002,
                 "odom_sigma_theta_per_rad": 0.005, "odom_sigma_theta_per_m": 0.003}


def check_preset(name: str) -> None:
    if name not in PRESETS:
        raise InputError(f"--preset {name!r}: unknown; expected one of {', '.join(PRESETS)}")
