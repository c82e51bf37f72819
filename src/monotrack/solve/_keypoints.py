"""Keypoint factors: model landmarks (joint centres) to detected pixels, robust, per-keypoint noise.

A 2D keypoint detector (:mod:`monotrack.detect`) reports where it sees a joint (a hip, a knee,
an ankle) with a confidence. The model has the matching landmarks (``model.landmarks``: points
fixed on a part). A :class:`KeypointMatch` ties one landmark to one detected pixel with its own
standard deviation; its residual is the reprojection error in pixels,

    ``e = (pixel(cam_T_part · (point_model + offset)) − pixel_detected) / sigma_px``,

two per keypoint, under a robust loss applied to one keypoint's error at a time (a detector is
sometimes badly wrong: the other knee, a bicycle tube), all keypoints of a frame in one
``gtsam.CustomFactor``. Unlike the texture points and limbs (interpretation-plane distances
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

__all__ = ["KEYPOINT_LOSSES", "KeypointMatch", "SegmentTilt", "keypoint_factors",
           "keypoint_residuals_px", "keypoint_sigma_px", "segment_tilt_factors", "segment_tilts",
           "tilt_from_world"]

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
    world : ndarray, shape (3,), or None
        The detector's own 3D estimate of the keypoint, metres, camera-aligned axes (z away from
        the camera), any origin (MediaPipe: between the hips); None without one. Only
        differences along segments are used (:class:`SegmentTilt`).
    """

    name: str
    part: str
    point_model: np.ndarray
    pixel: np.ndarray
    sigma_px: float
    world: np.ndarray | None = None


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


def _loss_threshold(loss: str | None, threshold: float | None) -> float:
    """The robust loss's threshold (its default when None; 0 without a loss), checking both."""
    if loss is not None and loss not in KEYPOINT_LOSSES:
        raise InputError(f"expected one of {sorted(KEYPOINT_LOSSES)} or None, got {loss!r}",
                         None, "loss")
    if threshold is not None and not (isinstance(threshold, (int, float))
                                      and math.isfinite(threshold) and threshold > 0):
        raise InputError(f"expected a positive number, got {threshold!r}", None, "threshold")
    if loss is None:
        return float(threshold) if threshold is not None else 0.0
    return float(KEYPOINT_LOSSES[loss][1] if threshold is None else threshold)


def _rho(loss: str, k: float, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A robust loss ``rho(r)`` and its derivative at the whitened norms ``r`` (GTSAM's
    mEstimator definitions: Huber, Cauchy, Tukey)."""
    if loss == "huber":
        inside = r <= k
        return (np.where(inside, 0.5 * r * r, k * (r - 0.5 * k)),
                np.where(inside, r, k))
    if loss == "cauchy":
        return 0.5 * k * k * np.log1p((r / k) ** 2), r / (1.0 + (r / k) ** 2)
    # tukey
    inside = r <= k
    t = 1.0 - (np.minimum(r, k) / k) ** 2
    return (np.where(inside, k * k / 6.0 * (1.0 - t ** 3), k * k / 6.0),
            np.where(inside, r * t * t, 0.0))


class _KeypointsError:
    """The CustomFactor callback of one frame's keypoints (pose, DOFs, optional offsets).

    Each keypoint's whitened 2-vector ``e`` is robustified on its own by the square-rooted loss
    (Triggs et al. 2000, "Bundle adjustment - a modern synthesis", sec. 4.3; Ceres' corrector):
    ``e' = sqrt(2 rho(|e|)) e / |e|``, so that ``|e'|² / 2 = rho(|e|)`` keypoint by keypoint, with
    the exact Jacobian ``a J + (b − a) u uᵀ J`` (``u = e / |e|``, ``a = sqrt(2 rho) / |e|``,
    ``b = rho'(|e|) / sqrt(2 rho)``). One factor and one forward kinematics per frame, not per
    keypoint (a Python callback costs tens of microseconds).
    """

    def __init__(self, model: ArticulatedModel, camera: Camera | None,
                 matches: list[KeypointMatch],
                 pose_key: int, dofs_key: int | None, offset_slots: list[int | None],
                 n_offsets: int, loss: str | None, threshold: float,
                 tilts: list | None = None):
        self.model = model
        self.camera = camera
        tilts = list(tilts or [])
        self.n_tilts = len(tilts)
        # the tilts' ends go through the same kinematics, after the keypoints' landmarks
        self.parts = np.array([model.part_index(m.part) for m in matches]
                              + [model.part_index(t.part_a) for t in tilts]
                              + [model.part_index(t.part_b) for t in tilts], int)
        self.all_points = np.array([m.point_model for m in matches]
                                   + [t.point_a for t in tilts] + [t.point_b for t in tilts],
                                   float).reshape(-1, 3)
        self.tilt_target = np.array([t.tilt for t in tilts], float)
        self.tilt_inv_sigma = 1.0 / np.array([t.sigma for t in tilts], float)
        self.pixels = np.array([m.pixel for m in matches], float).reshape(-1, 2)
        self.inv_sigma = 1.0 / np.array([m.sigma_px for m in matches], float)
        self.pose_key, self.dofs_key = pose_key, dofs_key
        self.slots = offset_slots            # per keypoint: index of its offset key, or None
        self.n_offsets = n_offsets
        self.loss, self.k = loss, threshold
        self.n = len(matches)

    def __call__(self, this: gtsam.CustomFactor, values: gtsam.Values,
                 jacobians: list | None) -> np.ndarray:
        pose = values.atPose3(self.pose_key)
        q = values.atVector(self.dofs_key) if self.dofs_key is not None else np.zeros(0)
        P = self.all_points
        keys = this.keys()
        first_offset = 1 + (self.dofs_key is not None)
        if self.n_offsets:
            P = P.copy()
            for i, slot in enumerate(self.slots):
                if slot is not None:
                    P[i] += values.atVector(keys[first_offset + slot])
        kin = self.model.kinematics_unchecked(pose.matrix(), q)
        n, m_t = self.n, self.n_tilts
        if jacobians is None:  # the error alone (LM's trial steps): no Jacobians computed
            P_all, J_all = self.model.points_cam(kin, self.parts, P), None
            P_c, J_c = P_all[:n], None
            if n:
                pix, valid = self.camera.project(P_c)
        else:
            P_all, J_all = self.model.points_cam_jacobian(kin, self.parts, P)
            P_c, J_c = P_all[:n], J_all[:n]
            if n:
                pix, valid, J_pix = self.camera.project_jacobian(P_c)
        if not n:   # tilts alone (segment_tilt_factors): no camera needed
            pix, valid, J_pix = np.zeros((0, 2)), np.zeros(0, bool), np.zeros((0, 2, 3))
        e = np.where(valid[:, None], (np.nan_to_num(pix) - self.pixels), BEHIND_CAMERA_ERROR)
        e = e * np.where(valid, self.inv_sigma, 1.0)[:, None]                  # (n, 2)
        if jacobians is not None:
            H = np.einsum("nij,njk->nik", J_pix, J_c) * self.inv_sigma[:, None, None]  # (n,2,d)
            H[~valid] = 0.0
            Ho = None
            if self.n_offsets:
                Ho = np.zeros((self.n, 2, 3 * self.n_offsets))
                for i, slot in enumerate(self.slots):
                    if slot is not None and valid[i]:
                        R_part = kin.cam_T_parts[self.parts[i], :3, :3]
                        Ho[i, :, 3 * slot:3 * slot + 3] = J_pix[i] @ R_part * self.inv_sigma[i]
        if self.loss is not None:
            r = np.linalg.norm(e, axis=1)
            rho, drho = _rho(self.loss, self.k, r)
            sq = np.sqrt(2.0 * rho)
            small = r < 1e-9
            safe_r = np.where(small, 1.0, r)
            a = np.where(small, 1.0, sq / safe_r)
            b = np.where(small | (sq < 1e-12), 1.0, drho / np.where(sq < 1e-12, 1.0, sq))
            u = e / safe_r[:, None]
            if jacobians is not None:
                def robust(Hx):
                    uH = np.einsum("ni,nik->nk", u, Hx)
                    return a[:, None, None] * Hx + (b - a)[:, None, None] * \
                        u[:, :, None] * uH[:, None, :]
                H = robust(H)
                if Ho is not None:
                    Ho = robust(Ho)
            e = a[:, None] * e
        e = e.reshape(-1)
        if jacobians is not None:
            H = H.reshape(2 * self.n, H.shape[-1])
            if Ho is not None:
                Ho = Ho.reshape(2 * self.n, Ho.shape[-1])
        if m_t:   # the segment tilts' rows (no offsets)
            A, B = P_all[n:n + m_t], P_all[n + m_t:]
            t, Ht = _tilts_from_points(A, None if J_all is None else J_all[n:n + m_t], B,
                                       None if J_all is None else J_all[n + m_t:],
                                       jacobians is not None)
            et = (t - self.tilt_target) * self.tilt_inv_sigma
            et, Ht = _robust_scalar(self.loss, self.k, et,
                                    None if Ht is None else Ht * self.tilt_inv_sigma[:, None])
            e = np.concatenate([e, et])
            if jacobians is not None:
                H = np.vstack([H, Ht])
                if Ho is not None:
                    Ho = np.vstack([Ho, np.zeros((m_t, Ho.shape[1]))])
        if jacobians is not None:
            jacobians[0] = H[:, :6]
            i = 1
            if self.dofs_key is not None:
                jacobians[i] = H[:, 6:]
                i += 1
            if Ho is not None:
                for s_ in range(self.n_offsets):
                    jacobians[i + s_] = Ho[:, 3 * s_:3 * s_ + 3]
        return e


def keypoint_factors(model: ArticulatedModel, camera: Camera | None,
                     matches: Sequence[KeypointMatch],
                     pose_key: int = gtsam.symbol("x", 0),
                     dofs_key: int | None = gtsam.symbol("q", 0), *,
                     loss: str | None = "huber", threshold: float | None = None,
                     offset_keys: dict[str, int] | None = None,
                     tilts: Sequence["SegmentTilt"] = (),
                     cam_T_world: gtsam.Pose3 | ArrayLike | None = None
                     ) -> list[gtsam.NonlinearFactor]:
    """The keypoints of one frame as one robust reprojection factor, for any GTSAM graph.

    Its error is, keypoint by keypoint, the whitened reprojection error ``e`` (pixels over the
    keypoint's sigma) robustified on its own (``|e'|²/2 = rho(|e|)``, see
    :class:`_KeypointsError`), 2 rows per keypoint in the order of ``matches``, on a
    ``noiseModel.Unit``.

    Parameters
    ----------
    model : ArticulatedModel
    camera : Camera or None
        None only without matches (tilts alone).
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
    tilts : sequence of SegmentTilt, optional
        Segment tilts from the detector's 3D keypoints, as rows after the keypoints' (the
        errors of :func:`segment_tilt_factors`, same loss), in the same factor: one forward
        kinematics serves both. They take no offsets.
    cam_T_world : gtsam.Pose3 or array-like (4, 4), optional
        A camera of a rig: ``pose_key`` is then the body's ``world_T_model`` and the factor is
        evaluated at ``cam_T_world · world_T_model`` (same Jacobians: docs/rig.md).

    Returns
    -------
    factors : list of gtsam.CustomFactor
        One factor (empty without keypoints and tilts).

    Raises
    ------
    InputError
        On a malformed match or tilt, an unknown loss or a bad threshold.
    """
    checked = _check(model, matches)
    tilts = _check_tilts(model, tilts)
    k = _loss_threshold(loss, threshold)
    if not checked and not tilts:
        return []
    dk = dofs_key if model.n_dofs else None
    offset_list: list[int] = []
    slots: list[int | None] = []
    for m in checked:
        ok = (offset_keys or {}).get(m.name)
        if ok is None:
            slots.append(None)
            continue
        if ok not in offset_list:
            offset_list.append(ok)
        slots.append(offset_list.index(ok))
    keys = [pose_key] + ([dk] if dk is not None else []) + offset_list
    err = _KeypointsError(model, camera, checked, pose_key, dk, slots, len(offset_list), loss,
                          k, tilts)
    if cam_T_world is not None:
        from monotrack.solve._rig import InCamera
        from monotrack.transforms import as_pose3

        err = InCamera(err, as_pose3(cam_T_world), pose_key)
    return [gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(2 * len(checked) + len(tilts)),
                               keys, err)]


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


# ------------------------------------------------------------------------------ segment tilts
@dataclass(frozen=True)
class SegmentTilt:
    """How far a segment between two landmarks turns towards or away from the camera.

    A 2D detector that also estimates each joint in 3D (MediaPipe's world landmarks) says
    which of a segment's ends is nearer the camera — what its image cannot say (a segment seen
    in one view has a front/back mirror twin; docs/real_clips.md). Only the scale-free part is
    used: the **tilt** ``t = d_z / |d|``, ``d`` the segment from landmark ``a`` to ``b`` in the
    camera frame (``t > 0``: ``b`` farther than ``a``; ``t`` is the sine of the segment's angle
    out of the image plane). The detector's 3D keypoints are taken in camera-aligned axes (z
    along the optical axis): against two calibrated views of the Pose2Sim demo (three views,
    both legs, 916 segments; ``benchmarks/tilt_noise.py``), MediaPipe's tilts fit this
    convention (bias −0.02, RMS 0.21) slightly better than the tilt along each segment's
    viewing ray (−0.04, 0.22) or along the ray to the hips (+0.05, 0.22).

    Attributes
    ----------
    name_a, name_b : str
        The landmarks' names (``model.landmarks``).
    part_a, part_b : str
    point_a, point_b : ndarray, shape (3,)
        Rest model-frame coordinates of the landmarks, metres.
    tilt : float
        The detector's tilt, in [-1, 1].
    sigma : float
        Its standard deviation (unitless; MediaPipe's RMS against two calibrated views of the
        Pose2Sim demo: 0.23 for the thigh, 0.19 for the shank, ``benchmarks/tilt_noise.py``).
    """

    name_a: str
    part_a: str
    point_a: np.ndarray
    name_b: str
    part_b: str
    point_b: np.ndarray
    tilt: float
    sigma: float


def _check_tilts(model: ArticulatedModel, tilts: Sequence[SegmentTilt]) -> list[SegmentTilt]:
    out = list(tilts)
    for i, t in enumerate(out):
        where = f"tilts[{i}]"
        if not isinstance(t, SegmentTilt):
            raise InputError(f"expected a SegmentTilt, got {type(t).__name__}", None, where)
        for part, pt, suffix in ((t.part_a, t.point_a, "a"), (t.part_b, t.point_b, "b")):
            if not isinstance(part, str) or part not in model.parts:
                raise InputError(f"unknown part {part!r}; the model has {model.part_names}",
                                 None, f"{where}.part_{suffix}")
            v = np.asarray(pt, dtype=float)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise InputError(f"expected 3 finite numbers, got {pt!r}", None,
                                 f"{where}.point_{suffix}")
        if not (isinstance(t.tilt, (int, float)) and math.isfinite(t.tilt)
                and -1.0 <= t.tilt <= 1.0):
            raise InputError(f"expected a number in [-1, 1], got {t.tilt!r}", None,
                             where + ".tilt")
        if not (isinstance(t.sigma, (int, float)) and math.isfinite(t.sigma) and t.sigma > 0):
            raise InputError(f"expected a positive number, got {t.sigma!r}", None,
                             where + ".sigma")
    return out


def _tilts_and_jacobian(model: ArticulatedModel, kin, parts_a, P_a, parts_b, P_b,
                        jacobian: bool):
    """Tilts (n,) of segments a -> b at ``kin`` and their Jacobian (n, 6 + k) (or None)."""
    A, Ja = model.points_cam_jacobian(kin, parts_a, P_a)
    B, Jb = model.points_cam_jacobian(kin, parts_b, P_b)
    return _tilts_from_points(A, Ja, B, Jb, jacobian)


def _tilts_from_points(A, Ja, B, Jb, jacobian: bool):
    """Tilts (n,) of segments with camera-frame ends ``A``, ``B`` (n, 3) of Jacobians ``Ja``,
    ``Jb`` (n, 3, d), and the tilts' Jacobian (n, d) (or None)."""
    d = B - A
    nd = np.linalg.norm(d, axis=1)
    nd_safe = np.where(nd > 1e-12, nd, 1.0)
    u = d / nd_safe[:, None]
    t = u[:, 2]
    if not jacobian:
        return t, None
    # dt = (e_z - t u) / |d| . dd,  dd = dB - dA
    g = -t[:, None] * u
    g[:, 2] += 1.0
    g /= nd_safe[:, None]
    return t, np.einsum("ni,nik->nk", g, Jb - Ja)


def _robust_scalar(loss: str | None, k: float, e: np.ndarray, H: np.ndarray | None):
    """Square-rooted robust loss on scalar whitened errors: ``e' = sign(e) sqrt(2 rho(|e|))``
    and its Jacobian ``rho'(|e|) / sqrt(2 rho) · H``."""
    if loss is None:
        return e, H
    r = np.abs(e)
    rho, drho = _rho(loss, k, r)
    sq = np.sqrt(2.0 * rho)
    small = r < 1e-9
    b = np.where(small | (sq < 1e-12), 1.0, drho / np.where(sq < 1e-12, 1.0, sq))
    return np.where(small, e, np.sign(e) * sq), (None if H is None else b[:, None] * H)


def segment_tilt_factors(model: ArticulatedModel, tilts: Sequence[SegmentTilt],
                         pose_key: int = gtsam.symbol("x", 0),
                         dofs_key: int | None = gtsam.symbol("q", 0), *,
                         loss: str | None = "huber", threshold: float | None = None
                         ) -> list[gtsam.NonlinearFactor]:
    """A frame's segment tilts (:class:`SegmentTilt`) as one robust factor, for any GTSAM graph.

    One row per tilt: ``(t(pose, dofs) − tilt) / sigma`` under the robust ``loss`` (as
    :func:`keypoint_factors`), on a ``noiseModel.Unit``.

    Returns
    -------
    factors : list of gtsam.CustomFactor
        One factor (empty without tilts).

    Raises
    ------
    InputError
        On a malformed tilt, an unknown loss or a bad threshold.
    """
    return keypoint_factors(model, None, (), pose_key, dofs_key, loss=loss,
                            threshold=threshold, tilts=tilts)


def segment_tilts(model: ArticulatedModel, tilts: Sequence[SegmentTilt],
                  cam_T_model: gtsam.Pose3 | ArrayLike, dofs: ArrayLike | None = None
                  ) -> np.ndarray:
    """The model's tilts of the given segments at a pose, shape (n,) (see :class:`SegmentTilt`)."""
    checked = _check_tilts(model, tilts)
    if not checked:
        return np.zeros(0)
    kin = model.kinematics(cam_T_model, dofs)
    return _tilts_and_jacobian(model, kin,
                               np.array([model.part_index(t.part_a) for t in checked]),
                               np.array([t.point_a for t in checked], float),
                               np.array([model.part_index(t.part_b) for t in checked]),
                               np.array([t.point_b for t in checked], float), False)[0]


def tilt_from_world(world_a: ArrayLike, world_b: ArrayLike) -> float:
    """The tilt of a segment from a detector's 3D estimates of its ends (camera-aligned axes,
    z away from the camera): ``(b − a)_z / |b − a|``; NaN when they coincide or are missing."""
    d = np.asarray(world_b, float) - np.asarray(world_a, float)
    n = float(np.linalg.norm(d))
    return float(d[2] / n) if np.isfinite(n) and n > 1e-9 else float("nan")
