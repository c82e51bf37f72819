"""Single-image localisation (paper section 5): interpretation-plane factors, LM, covariances.

Owns the observations (:class:`PointMatch`, :class:`EdgeMatch`, :class:`KeypointMatch`), their
residuals and noise
(:class:`FrameResiduals`), the GTSAM factors of one frame (:func:`frame_factors`,
:func:`dof_prior_factors`), the solver (:func:`localize` → :class:`Localization`) and the
conversions of covariances to the paper's Euler parameters and to rotation vectors.
See docs/localize.md.
"""

from monotrack.solve._factors import FrameResiduals, frame_factors
from monotrack.solve._keypoints import (
    KEYPOINT_LOSSES,
    KeypointMatch,
    SegmentTilt,
    keypoint_factors,
    keypoint_residuals_px,
    keypoint_sigma_px,
    segment_tilt_factors,
    segment_tilts,
    tilt_from_world,
)
from monotrack.solve._localize import (
    Localization,
    UnderconstrainedError,
    dof_limit_factors,
    dof_prior_factors,
    localize,
)
from monotrack.solve._observations import EdgeMatch, PointMatch
from monotrack.solve._parameterization import (
    euler_from_rotation,
    paper_parameters,
    paper_parameters_jacobian,
    pose_from_paper_parameters,
    rotation_from_euler,
    rvec_tvec_jacobian,
)

__all__ = [
    "KEYPOINT_LOSSES",
    "EdgeMatch",
    "FrameResiduals",
    "KeypointMatch",
    "Localization",
    "PointMatch",
    "UnderconstrainedError",
    "dof_limit_factors",
    "dof_prior_factors",
    "euler_from_rotation",
    "frame_factors",
    "keypoint_factors",
    "keypoint_residuals_px",
    "keypoint_sigma_px",
    "SegmentTilt",
    "segment_tilt_factors",
    "segment_tilts",
    "tilt_from_world",
    "localize",
    "paper_parameters",
    "paper_parameters_jacobian",
    "pose_from_paper_parameters",
    "rotation_from_euler",
    "rvec_tvec_jacobian",
]
