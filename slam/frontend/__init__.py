"""The front-end: a detector (`Detector`: the simulated YOLO, YOLOv3-tiny, an ONNX export) boxes the
objects, a segmenter (`Segmenter`: kd-tree Euclidean clustering of the box's depth) finds each
object's cluster, and its centroid becomes a range-bearing observation; `run_frontend` does it for
every frame, cached per sequence and settings. Visual odometry stands in where there is no wheel
odometry."""

from slam.core.lazy import lazy_exports

_EXPORTS = {"Detector": "detect", "SimulatedDetector": "detect", "SimulatedDetectorSettings": "detect",
            "YoloDetector": "yolo", "YoloSettings": "yolo", "run_frontend": "frontend",
            "EuclideanClusterSegmenter": "segment", "ObservationSettings": "segment",
            "SegmentationSettings": "segment", "Segmenter": "segment", "RgbdOdometry": "visual_odometry"}
__all__ = sorted(_EXPORTS)
__getattr__ = lazy_exports(__name__, _EXPORTS)
