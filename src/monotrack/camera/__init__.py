"""Calibrated perspective camera: projection, back-projection, interpretation planes, calibration.

Owns the pinhole + OpenCV distortion model (:class:`Camera`), the ``camera.json`` format
(:func:`load_camera`, :func:`save_camera`), chessboard calibration, and rigs of cameras in
one world frame (:class:`Rig`, ``rig.json``: :func:`load_rig`, :func:`save_rig`).
"""

from monotrack.camera._calibrate import (
    CalibrationResult,
    calibrate_chessboard,
    chessboard_points,
    find_chessboard_corners,
)
from monotrack.camera._pinhole import Camera, load_camera, save_camera
from monotrack.camera._qualisys import adapt_to_video, load_qualisys
from monotrack.camera._rig import Rig, RigCamera, load_rig, save_rig

__all__ = [
    "CalibrationResult",
    "Camera",
    "Rig",
    "RigCamera",
    "adapt_to_video",
    "calibrate_chessboard",
    "chessboard_points",
    "find_chessboard_corners",
    "load_camera",
    "load_qualisys",
    "load_rig",
    "save_camera",
    "save_rig",
]
