"""The shared records and conventions every stage uses: frames and sequences (`Frame`, `Sequence`),
the camera, the per-frame record (`FrameRecord`: detections, clusters, observations, associations),
landmarks, the front-end's result and a solution, trajectories, planar geometry, the one input
error and the one progress type. Imports nothing else of slamscope's."""

from slam.core.camera import Camera
from slam.core.errors import InputError, warn
from slam.core.progress import SILENT, TERMINAL, Progress
from slam.core.sequence import DEPTH_SCALE, Frame, Sequence
from slam.core.trajectory import TumTrajectory, planar_tum
from slam.core.types import Association, Cluster, Detection, FrameRecord, FrontEnd, Landmark, Observation, Repair, Solution

__all__ = ["DEPTH_SCALE", "SILENT", "TERMINAL", "Association", "Camera", "Cluster", "Detection", "Frame", "FrameRecord",
           "FrontEnd", "InputError", "Landmark", "Observation", "Progress", "Repair", "Sequence", "Solution",
           "TumTrajectory", "planar_tum", "warn"]
