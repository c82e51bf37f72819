"""Calibrated perspective camera: projection, back-projection, interpretation planes, calibration.

Owns the pinhole + OpenCV distortion model (:class:`Camera`), the ``camera.json`` format
(:func:`load_camera`, :func:`save_camera`) and chessboard calibration.
"""

from monotrack.camera._calibrate import (
    CalibrationResult,
    calibrate_chessboard,
    chessboard_points,
    find_chessboard_corners,
)
from monotrack.camera._pinhole import Camera, load_camera, save_camera
from monotrack.camera._qualisys import adapt_to_video, load_qualisys

__all__ = [
    "CalibrationResult",
    "Camera",
    "adapt_to_video",
    "calibrate_chessboard",
    "chessboard_points",
    "find_chessboard_corners",
    "load_camera",
    "load_qualisys",
    "save_camera",
]
