"""2D person keypoints and segmentation from a detector, for initialising and constraining the
tracker (docs/detect.md).

Owns the detector interface (:class:`KeypointDetector`, :class:`PersonDetection`: one person's
named keypoints in full-image pixels, their confidences, a mask), the map from the leg model's
landmarks to detector keypoints (:data:`LEG_KEYPOINTS`), MediaPipe Pose as the default detector
(:class:`MediaPipePose`, the optional extra ``monotrack[detect]``), a replaying
:class:`FakeDetector`, and a whole video's detections (:func:`detect_video`, optionally of the
person in a box that follows them, :func:`box_crop`) with their file, ``detections.npz``
(:func:`save_detections`, :func:`load_detections`).
"""

from monotrack.detect._base import (
    LEG_KEYPOINTS,
    MEDIAPIPE_POSE_NAMES,
    FakeDetector,
    KeypointDetector,
    PersonDetection,
    leg_keypoints,
)
from monotrack.detect._mediapipe import MediaPipePose
from monotrack.detect._store import (
    BOX_MARGIN,
    MASK_SIDE,
    DetectionTrack,
    box_crop,
    detect_video,
    load_detections,
    save_detections,
)

__all__ = [
    "BOX_MARGIN",
    "DetectionTrack",
    "FakeDetector",
    "KeypointDetector",
    "LEG_KEYPOINTS",
    "MASK_SIDE",
    "MEDIAPIPE_POSE_NAMES",
    "MediaPipePose",
    "PersonDetection",
    "box_crop",
    "detect_video",
    "leg_keypoints",
    "load_detections",
    "save_detections",
]
