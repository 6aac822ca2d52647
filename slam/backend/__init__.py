"""The back-end: data association (`Associator`: same label, nearest landmark within a threshold, else
a new one; or Mahalanobis gating) and the factor graph (`Backend`: gtsam iSAM2 frame by frame, or a
batch solve from a given trajectory), driven by the one loop `associate_and_solve`. `solve` is what
`slamscope run` writes."""

from slam.backend.associate import AssociationSettings, Associator, LandmarkMap, NearestNeighbourAssociator
from slam.backend.base import Backend, BackendResult
from slam.backend.batch import BatchBackend
from slam.backend.factors import BackendSettings
from slam.backend.isam2 import ISAM2Backend
from slam.backend.solve import associate_and_solve, resolve, solve

__all__ = ["AssociationSettings", "Associator", "Backend", "BackendResult", "BackendSettings", "BatchBackend",
           "ISAM2Backend", "LandmarkMap", "NearestNeighbourAssociator", "associate_and_solve", "resolve", "solve"]
