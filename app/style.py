"""Colours, once for the page and the exports: a colour per object label, per trajectory, per
association decision and per mark in the room. The page's legend (app.viewer.panels.legend) names
every one of them."""

from __future__ import annotations

import zlib

import numpy as np

# tab10: a label has the same colour in the page, a rerun recording and a map export; clusters of one
# frame cycle through it too.
PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
           (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]
PALETTE_ARRAY = np.array(PALETTE, dtype=np.uint8)

# Each trajectory's colour (the run folder's names); "pinned" is the A/B view's B, a violet nothing else uses.
TRAJECTORY_COLOURS = {"odometry": (230, 80, 60), "estimate": (40, 120, 230), "online": (140, 180, 250),
                      "groundtruth": (40, 180, 80), "corrected": (200, 60, 200), "pinned": (120, 80, 255)}

# A detection's box and ray by what association did with it (OBSERVED: observed, not associated); WRONG
# (cyan): a decision the simulator's truth says was a merge or a split.
MATCHED, NEW, UNCLUSTERED, OBSERVED, WRONG = (40, 200, 80), (255, 150, 0), (230, 30, 30), (160, 160, 160), (0, 200, 230)

# Marks in the room: the clusters' centroids, the camera, the landmarks' 2-sigma ellipses, the true
# objects of a simulated world, the selected landmark (its observations and its true object), and
# the current frame in the ATE plot.
CENTROID, CAMERA, ELLIPSE, TRUE_OBJECT = (255, 0, 255), (240, 120, 0), (90, 0, 160), (20, 20, 20)
SELECTED, NOW = (255, 200, 0), (255, 120, 0)


def label_colour(label: str) -> tuple[int, int, int]:
    return PALETTE[zlib.crc32(label.encode()) % len(PALETTE)]


def hex_colour(rgb: tuple[int, int, int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*rgb)
