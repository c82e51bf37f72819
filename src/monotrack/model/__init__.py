"""Articulated polyhedral models: parts as meshes, joints as rotation / translation DOFs.

Owns the kinematic tree (:class:`ArticulatedModel`), forward kinematics and analytic Jacobians
(docs/method.md §2, §4), the model file format (:func:`load_model`, :func:`save_model`) and the
builders (a leg lofted from contour slices, articulated cylinders).
"""

from monotrack.model._articulated import ArticulatedModel, Dof, Kinematics, Landmark, Part
from monotrack.model._builders import (
    articulated_cylinders,
    contours_from_masks,
    leg_from_contours,
    load_contours,
    resample_contour,
    save_contours,
    synthetic_leg_contours,
)
from monotrack.model._io import load_model, save_model
from monotrack.model._scale import HEIGHT_RATIOS, leg_lengths, leg_lengths_from_height, scale_leg

__all__ = [
    "HEIGHT_RATIOS",
    "ArticulatedModel",
    "Dof",
    "Kinematics",
    "Landmark",
    "Part",
    "articulated_cylinders",
    "contours_from_masks",
    "leg_from_contours",
    "leg_lengths",
    "leg_lengths_from_height",
    "load_contours",
    "load_model",
    "resample_contour",
    "save_contours",
    "save_model",
    "scale_leg",
    "synthetic_leg_contours",
]
