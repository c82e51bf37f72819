"""Keypoint factors: model landmarks (joint centres) to detected pixels, robust, per-keypoint noise.

A 2D keypoint detector (:mod:`monotrack.detect`) reports where it sees a joint (a hip, a knee,
an ankle) with a confidence. The model has the matching landmarks (``model.landmarks``: points
fixed on a part). A :class:`KeypointMatch` ties one landmark to one detected pixel with its own
standard deviation; its residual is the reprojection error in pixels,

    ``e = (pixel(cam_T_part · (point_model + offset)) − pixel_detected) / sigma_px``,

two per keypoint, each keypoint its own ``gtsam.CustomFactor`` under a robust loss (a detector
is sometimes badly wrong: the other knee, a bicycle tube), so that the loss applies to one
keypoint's error at a time. Unlike the texture points and limbs (interpretation-plane distances
in metres, :mod:`._factors`), keypoints are few (3 to 5 per frame) and their noise is
pixels-sized, so the plain reprojection error is used.

``offset`` is the fixed difference between where a detector puts "the knee" and the model's
joint centre, in the part's rest frame: an optional per-subject unknown (a ``Point3``-sized
vector variable shared by all frames) rather than a constant, because detectors are trained on
people's skin surface and not on joint centres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import gtsam
import numpy as np
from numpy.typing import ArrayLike

from monotrack.camera import Camera
from monotrack.errors import InputError
from monotrack.model import ArticulatedModel

__all__ = ["KEYPOINT_LOSSES", "KeypointMatch", "keypoint_factors", "keypoint_residuals_px",
           "keypoint_sigma_px"]

#: Robust losses of the keypoint factors, and their default thresholds (whitened units).
KEYPOINT_LOSSES = {"huber": (gtsam.noiseModel.mEstimator.Huber, 2.4477),
                   "cauchy": (gtsam.noiseModel.mEstimator.Cauchy, 2.4477),
                   "tukey": (gtsam.noiseModel.mEstimator.Tukey, 4.685)}
#: Error (whitened units) of a keypoint whose landmark is behind the camera: a constant that
#: the robust loss caps; its Jacobian is zero, so it pushes nowhere but counts as disagreement.
BEHIND_CAMERA_ERROR = 1e3


@dataclass(frozen=True)
class KeypointMatch:
    """A model landmark matched to a detected keypoint.

    Attributes
    ----------
    name : str
        The landmark's name (``model.landmarks``), e.g. ``"knee_center"``.
    part : str
        The part the landmark is fixed on.
    point_model : ndarray, shape (3,)
        Rest model-frame coordinates of the landmark, metres.
    pixel : ndarray, shape (2,)
        The detected keypoint (u, v), pixels (distorted, as in the image).
    sigma_px : float
        Its standard deviation per image coordinate, pixels.
    """

    name: str
    part: str
    point_model: np.ndarray
    pixel: np.ndarray
    sigma_px: float


def keypoint_sigma_px(confidence: ArrayLike, sigma_px: float, min_confidence: float
                      ) -> np.ndarray:
    """Standard deviation of detected keypoints from the detector's confidence, pixels.

    ``sigma_px / c`` for a confidence ``c`` at or above ``min_confidence``, ``inf`` (not used)
    below: a confident detection keeps the base sigma, a hesitant one counts less.

    Parameters
    ----------
    confidence : array-like, shape (n,)
        In [0, 1].
    sigma_px : float
        The standard deviation of a fully confident keypoint, pixels.
    min_confidence : float

    Returns
    -------
    sigma : ndarray, shape (n,)
    """
    c = np.asarray(confidence, dtype=float)
    with np.errstate(divide="ignore"):
        return np.where(np.isfinite(c) & (c >= min_confidence) & (c > 0),
                        sigma_px / np.maximum(c, 1e-9), np.inf)


def _check(model: ArticulatedModel, matches: Sequence[KeypointMatch]) -> list[KeypointMatch]:
    out = list(matches)
    for i, m in enumerate(out):
        where = f"keypoint_matches[{i}]"
        if not isinstance(m, KeypointMatch):
            raise InputError(f"expected a KeypointMatch, got {type(m).__name__}", None, where)
        if not isinstance(m.part, str) or m.part not in model.parts:
            raise InputError(f"unknown part {m.part!r}; the model has {model.part_names}",
                             None, where + ".part")
        for name, n in (("point_model", 3), ("pixel", 2)):
            v = np.asarray(getattr(m, name), dtype=float)
            if v.shape != (n,) or not np.all(np.isfinite(v)):
                raise InputError(f"expected {n} finite numbers, got {getattr(m, name)!r}", None,
                                 f"{where}.{name}")
        if not (isinstance(m.sigma_px, (int, float)) and math.isfinite(m.sigma_px)
                and m.sigma_px > 0):
            raise InputError(f"expected a positive number of pixels, got {m.sigma_px!r}", None,
                             where + ".sigma_px")
    return out


class _KeypointError:
    """The CustomFactor callback of one keypoint (pose, DOFs and optionally its offset)."""

    def __init__(self, model: ArticulatedModel, camera: Camera, match: KeypointMatch,
                 pose_key: int, dofs_key: int | None, offset_key: int | None):
        self.model = model
        self.camera = camera
        self.part = np.array([model.part_index(match.part)])
        self.point = np.asarray(match.point_model, float).reshape(1, 3)
        self.pixel = np.asarray(match.pixel, float)
        self.inv_sigma = 1.0 / float(match.sigma_px)
        self.pose_key, self.dofs_key, self.offset_key = pose_key, dofs_key, offset_key
        self.k = model.n_dofs

    def __call__(self, this: gtsam.CustomFactor, values: gtsam.Values,
                 jacobians: list | None) -> np.ndarray:
        pose = values.atPose3(self.pose_key)
        q = values.atVector(self.dofs_key) if self.dofs_key is not None else np.zeros(0)
        P = self.point
        if self.offset_key is not None:
            P = P + values.atVector(self.offset_key).reshape(1, 3)
        kin = self.model.kinematics(pose, q)
        P_c, J_c = self.model.points_cam_jacobian(kin, self.part, P)
        pix, valid, J_pix = self.camera.project_jacobian(P_c)
        if not valid[0]:
            if jacobians is not None:
                jacobians[0] = np.zeros((2, 6))
                i = 1
                if self.dofs_key is not None:
                    jacobians[i] = np.zeros((2, self.k))
                    i += 1
                if self.offset_key is not None:
                    jacobians[i] = np.zeros((2, 3))
            return np.full(2, BEHIND_CAMERA_ERROR)
        e = (pix[0] - self.pixel) * self.inv_sigma
        if jacobians is not None:
            H = J_pix[0] @ J_c[0] * self.inv_sigma          # (2, 6 + k)
            jacobians[0] = H[:, :6]
            i = 1
            if self.dofs_key is not None:
                jacobians[i] = H[:, 6:]
                i += 1
            if self.offset_key is not None:
                R_part = kin.cam_T_parts[self.part[0], :3, :3]
                jacobians[i] = J_pix[0] @ R_part * self.inv_sigma
        return e


def keypoint_factors(model: ArticulatedModel, camera: Camera,
                     matches: Sequence[KeypointMatch],
                     pose_key: int = gtsam.symbol("x", 0),
                     dofs_key: int | None = gtsam.symbol("q", 0), *,
                     loss: str | None = "huber", threshold: float | None = None,
                     offset_keys: dict[str, int] | None = None
                     ) -> list[gtsam.NonlinearFactor]:
    """One robust reprojection factor per keypoint, for any GTSAM graph.

    Parameters
    ----------
    model : ArticulatedModel
    camera : Camera
    matches : sequence of KeypointMatch
    pose_key : int
        Key of the root pose (gtsam.Pose3 ``cam_T_model``).
    dofs_key : int or None
        Key of the DOF vector; ignored when the model has no DOFs.
    loss : {"huber", "cauchy", "tukey"} or None
        Robust loss on each keypoint's whitened 2-vector (None: Gaussian).
    threshold : float, optional
        The loss's threshold in standard deviations (default :data:`KEYPOINT_LOSSES`).
    offset_keys : dict, optional
        ``{landmark name: key}`` of per-subject offset variables (vectors of 3, metres, in the
        part's rest frame) added to the landmark before projection; landmarks not listed have
        none.

    Returns
    -------
    factors : list of gtsam.CustomFactor
        In the order of ``matches``.

    Raises
    ------
    InputError
        On a malformed match, an unknown loss or a bad threshold.
    """
    checked = _check(model, matches)
    if loss is not None and loss not in KEYPOINT_LOSSES:
        raise InputError(f"expected one of {sorted(KEYPOINT_LOSSES)} or None, got {loss!r}",
                         None, "loss")
    if threshold is not None and not (isinstance(threshold, (int, float))
                                      and math.isfinite(threshold) and threshold > 0):
        raise InputError(f"expected a positive number, got {threshold!r}", None, "threshold")
    dk = dofs_key if model.n_dofs else None
    out = []
    for m in checked:
        ok = (offset_keys or {}).get(m.name)
        keys = [pose_key] + ([dk] if dk is not None else []) + ([ok] if ok is not None else [])
        noise: gtsam.noiseModel.Base = gtsam.noiseModel.Unit.Create(2)
        if loss is not None:
            est, default = KEYPOINT_LOSSES[loss]
            noise = gtsam.noiseModel.Robust.Create(
                est.Create(default if threshold is None else float(threshold)), noise)
        out.append(gtsam.CustomFactor(noise, keys,
                                      _KeypointError(model, camera, m, pose_key, dk, ok)))
    return out


def keypoint_residuals_px(model: ArticulatedModel, camera: Camera,
                          matches: Sequence[KeypointMatch], cam_T_model: gtsam.Pose3 | ArrayLike,
                          dofs: ArrayLike | None = None) -> np.ndarray:
    """Reprojection errors of the keypoints at a pose, pixels, shape (n, 2) (NaN behind the camera).
    """
    checked = _check(model, matches)
    if not checked:
        return np.zeros((0, 2))
    parts = np.array([model.part_index(m.part) for m in checked])
    P = np.array([m.point_model for m in checked], float)
    pix, _ = camera.project(model.transform_points(parts, P, cam_T_model, dofs))
    return pix - np.array([m.pixel for m in checked], float)
