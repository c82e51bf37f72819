"""The crank's closed chain and the saddle as factors of a sequence's batch graph.

The bicycle is a measuring instrument one camera lacks (issue 16, docs/bike.md). In the tracking
frame — the camera frame, at whatever size the model has — each tracked foot's
``pedal_spindle`` landmark moves on a circle about the bottom bracket:

- sequence-static unknowns: the bottom bracket ``B`` (3,) (the centre of the right pedal's
  circle, camera frame, metres of the tracking frame), the crank frame ``cam_R_crank``
  (``gtsam.Rot3``; its z column is the crank axis), the radius ``r`` (1,) and, when both feet are
  on the pedals, the offset ``w`` (1,) of the left pedal's plane along the axis;
- per frame k, the spindle ``P = cam_T_model(k) · model_T_foot(Q(k)) · p_spindle`` of each side,
  in crank coordinates ``p = cam_R_crankᵀ (P − B)``.

Residuals (metres, whitened by one ``sigma``: how far the model's spindle landmark can be from
the real spindle — the foot's compliance on the pedal, the landmark's placement):

- per side: ``p_z − h`` (out of the plane; ``h = 0`` on the right, ``w`` on the left) and
  ``|p_xy| − r`` (off the circle);
- both sides: ``p_xy(right) + p_xy(left)`` (the two cranks opposed, 2 rows).

No scale variable enters: one camera cannot tell a body s times the model at ``s t`` from the
model at ``t``, so the image factors are left as they are, ``r`` comes out in the tracking
frame's units and the metric scale is ``s = L / r`` for the crank length ``L`` printed on the
crank (:func:`metric_scale`).

The saddle factor ties the root's origin (the pelvis's ``mid_hip``) to an unknown fixed point
``S`` (3,) of the camera frame with an isotropic sway ``sigma``.

Every Jacobian is analytic (the spindle's through the model's kinematics:
:meth:`monotrack.model.ArticulatedModel.points_cam_jacobian`), tested against central
differences on the manifold (tests/test_bike.py). Perturbations follow GTSAM: ``Pose3`` and
``Rot3`` on the right (``R Exp(ω)``), vectors additive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import gtsam
import numpy as np
from numpy.typing import ArrayLike

from monotrack.errors import InputError
from monotrack.model import ArticulatedModel

__all__ = [
    "BOTTOM_BRACKET",
    "CRANK_FRAME",
    "CRANK_RADIUS",
    "DEFAULT_PEDAL_SIGMA",
    "DEFAULT_SADDLE_SIGMA",
    "LEFT_PLANE",
    "SADDLE",
    "SIDES",
    "CrankCircle",
    "crank_factor",
    "crank_residuals",
    "fit_crank_circle",
    "hips_factor",
    "level_factor",
    "metric_scale",
    "midplane_factor",
    "pedal_points_cam",
    "saddle_factor",
]

#: Keys of the sequence-static unknowns (``gtsam.symbol('c', i)``): the bottom bracket (vector
#: of 3, camera frame), the crank frame (``Rot3`` ``cam_R_crank``), the radius (vector of 1),
#: the left pedal plane's offset along the axis (vector of 1), the saddle point (vector of 3).
BOTTOM_BRACKET = gtsam.symbol("c", 0)
CRANK_FRAME = gtsam.symbol("c", 1)
CRANK_RADIUS = gtsam.symbol("c", 2)
LEFT_PLANE = gtsam.symbol("c", 3)
SADDLE = gtsam.symbol("c", 4)

#: The sides a foot can pedal on, and their landmark suffixes.
SIDES = {"right": "_r", "left": "_l"}

#: Default standard deviation of the spindle landmark off its circle / plane, metres: the foot's
#: rocking and the shoe's compliance on the pedal, and where the model puts the spindle in the
#: shoe (a few millimetres on a clipped-in foot; docs/bike.md).
DEFAULT_PEDAL_SIGMA = 0.005

#: Default standard deviation of the pelvis's origin about its saddle point, metres (the
#: pelvis rocks and slides on the saddle by 1-2 cm at most on an ergometer; the synthetic
#: cyclist's sway is 3-6 mm).
DEFAULT_SADDLE_SIGMA = 0.015


def _positive(value, field: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"expected a positive number, got {value!r}", None, field) from None
    if not math.isfinite(v) or v <= 0:
        raise InputError(f"expected a positive number, got {value!r}", None, field)
    return v


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _check_sides(model: ArticulatedModel, sides: Sequence[str]
                 ) -> list[tuple[str, int, np.ndarray]]:
    """(side, foot part index, spindle point) per side, checking the model has the landmark."""
    sides = list(sides)
    if not sides or len(set(sides)) != len(sides) or any(s not in SIDES for s in sides):
        raise InputError(f"expected one or both of {list(SIDES)}, got {sides!r}", None, "sides")
    out = []
    for side in sorted(sides, key=list(SIDES).index):  # right first
        name = "pedal_spindle" + SIDES[side]
        lm = model.landmarks.get(name)
        if lm is None:
            raise InputError(f"the model has no {name!r} landmark (the crank needs a foot's "
                             f"pedal_spindle landmark; the model has "
                             f"{sorted(model.landmarks)})", None, "landmarks")
        out.append((side, model.part_index(lm.part), np.asarray(lm.point, float)))
    return out


def pedal_points_cam(model: ArticulatedModel, poses: Sequence, dofs: ArrayLike,
                     side: str) -> np.ndarray:
    """A side's ``pedal_spindle`` landmark in the camera frame per frame, shape (n, 3), metres.

    Parameters
    ----------
    model : ArticulatedModel
    poses : sequence of gtsam.Pose3 or (4, 4) arrays, length n
        ``cam_T_model`` per frame.
    dofs : array-like, shape (n, k)
    side : {"right", "left"}
    """
    (_, part, point), = _check_sides(model, [side])
    q = np.asarray(dofs, float).reshape(len(poses), model.n_dofs)
    out = np.empty((len(poses), 3))
    for i, pose in enumerate(poses):
        T = pose.matrix() if isinstance(pose, gtsam.Pose3) else np.asarray(pose, float)
        kin = model.kinematics_unchecked(T, q[i])
        out[i] = model.points_cam(kin, np.array([part]), point[None])[0]
    return out


class _CrankError:
    """CustomFactor callback of one frame's pedals (keys X, [Q], B, R, r, [w])."""

    def __init__(self, model: ArticulatedModel, sides, sigma: float, pose_key: int,
                 dofs_key: int | None, opposed: bool):
        self.model = model
        self.sides = [s for s, _, _ in sides]
        self.parts = np.array([p for _, p, _ in sides], int)
        self.points = np.array([pt for _, _, pt in sides], float).reshape(-1, 3)
        self.inv_sigma = 1.0 / sigma
        self.pose_key, self.dofs_key = pose_key, dofs_key
        # the left plane's offset is an unknown only beside the right side (alone, the left
        # pedal's circle centre is the bottom bracket)
        self.has_left = len(self.sides) == 2
        self.opposed = bool(opposed) and len(self.sides) == 2
        self.n_rows = 2 * len(self.sides) + (2 if self.opposed else 0)

    def residuals(self, T: np.ndarray, q: np.ndarray, B: np.ndarray, R: np.ndarray, r: float,
                  w: float, jacobians: bool):
        """Whitened residuals (n_rows,) and, if asked, their Jacobians with respect to
        (pose and DOFs (n_rows, 6 + k), B (n_rows, 3), R (n_rows, 3), r (n_rows, 1),
        w (n_rows, 1))."""
        kin = self.model.kinematics_unchecked(T, q)
        if jacobians:
            P, JP = self.model.points_cam_jacobian(kin, self.parts, self.points)
        else:
            P, JP = self.model.points_cam(kin, self.parts, self.points), None
        n = len(self.sides)
        d = 6 + self.model.n_dofs
        e = np.zeros(self.n_rows)
        Hx, HB, HR = (np.zeros((self.n_rows, d)), np.zeros((self.n_rows, 3)),
                      np.zeros((self.n_rows, 3)))
        Hr, Hw = np.zeros((self.n_rows, 1)), np.zeros((self.n_rows, 1))
        pc, dpc = [], []
        for i, side in enumerate(self.sides):
            p = R.T @ (P[i] - B)  # crank coordinates
            h = w if (side == "left" and self.has_left) else 0.0
            rho = math.hypot(p[0], p[1])
            e[2 * i] = p[2] - h
            e[2 * i + 1] = rho - r
            pc.append(p)
            if jacobians:
                # dp: wrt P (R^T), B (-R^T), R's right perturbation ([p]x)
                dp_dP, dp_dR = R.T, _skew(p)
                g = np.array([p[0], p[1], 0.0]) / rho if rho > 1e-12 else np.zeros(3)
                for row, grad in ((2 * i, np.array([0.0, 0.0, 1.0])), (2 * i + 1, g)):
                    Hx[row] = grad @ dp_dP @ JP[i]
                    HB[row] = -(grad @ dp_dP)
                    HR[row] = grad @ dp_dR
                Hr[2 * i + 1, 0] = -1.0
                if side == "left" and self.has_left:
                    Hw[2 * i, 0] = -1.0
                dpc.append((dp_dP @ JP[i], -dp_dP, dp_dR))
        if self.opposed:
            e[2 * n:] = pc[0][:2] + pc[1][:2]
            if jacobians:
                for dx, dB, dR in dpc:
                    Hx[2 * n:] += dx[:2]
                    HB[2 * n:] += dB[:2]
                    HR[2 * n:] += dR[:2]
        s = self.inv_sigma
        return e * s, (Hx * s, HB * s, HR * s, Hr * s, Hw * s) if jacobians else None

    def __call__(self, this: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
        keys = this.keys()
        i = 0
        T = values.atPose3(keys[i]).matrix()
        i += 1
        if self.dofs_key is not None:
            q = values.atVector(keys[i])
            i += 1
        else:
            q = np.zeros(0)
        B = values.atVector(keys[i])
        R = values.atRot3(keys[i + 1]).matrix()
        r = float(values.atVector(keys[i + 2])[0])
        w = float(values.atVector(keys[i + 3])[0]) if self.has_left else 0.0
        e, J = self.residuals(T, q, B, R, r, w, H is not None)
        if H is not None:
            Hx, HB, HR, Hr, Hw = J
            H[0] = Hx[:, :6]
            j = 1
            if self.dofs_key is not None:
                H[1] = Hx[:, 6:]
                j = 2
            H[j], H[j + 1], H[j + 2] = HB, HR, Hr
            if self.has_left:
                H[j + 3] = Hw
        return e


def crank_factor(model: ArticulatedModel, pose_key: int, dofs_key: int | None,
                 sides: Sequence[str] = ("right",), sigma: float = DEFAULT_PEDAL_SIGMA, *,
                 opposed: bool = True, bottom_bracket_key: int = BOTTOM_BRACKET,
                 crank_frame_key: int = CRANK_FRAME, radius_key: int = CRANK_RADIUS,
                 left_plane_key: int = LEFT_PLANE) -> gtsam.CustomFactor:
    """One frame's pedals on their crank circle(s), as one factor for any GTSAM graph.

    Rows (whitened by ``sigma``), per side in the order of ``sides``: out-of-plane distance,
    radius minus ``r``; then, with both sides and ``opposed``, the sum of the two pedals'
    in-plane coordinates (2 rows). Keys: ``pose_key`` (Pose3 ``cam_T_model``), ``dofs_key`` (if
    the model has DOFs), the bottom bracket (vector of 3), the crank frame (Rot3), the radius
    (vector of 1) and, with both sides, the left plane's offset (vector of 1). Rows are in the
    order right, left whatever the order of ``sides``.

    Parameters
    ----------
    model : ArticulatedModel
        With a ``pedal_spindle_r`` / ``_l`` landmark per side.
    pose_key, dofs_key : int
    sides : sequence of {"right", "left"}
        The feet on the pedals that the images measure.
    sigma : float
        Metres (see :data:`DEFAULT_PEDAL_SIGMA`).
    opposed : bool
        With both sides: the cranks at 180° (2 more rows).

    Returns
    -------
    gtsam.CustomFactor

    Raises
    ------
    InputError
        On a model without the landmark (field ``landmarks``), unknown sides or a bad sigma.
    """
    checked = _check_sides(model, sides)
    sigma = _positive(sigma, "pedal_sigma")
    dk = dofs_key if model.n_dofs else None
    err = _CrankError(model, checked, sigma, pose_key, dk, opposed)
    keys = [pose_key] + ([dk] if dk is not None else []) + [bottom_bracket_key, crank_frame_key,
                                                            radius_key]
    if err.has_left:
        keys.append(left_plane_key)
    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(err.n_rows), gtsam.KeyVector(keys),
                              err)


def crank_residuals(model: ArticulatedModel, cam_T_model, dofs: ArrayLike,
                    bottom_bracket: ArrayLike, cam_R_crank: ArrayLike, radius: float,
                    left_plane: float = 0.0, sides: Sequence[str] = ("right",),
                    opposed: bool = True) -> np.ndarray:
    """The unwhitened residuals of :func:`crank_factor` at one frame, metres, shape (rows,)."""
    checked = _check_sides(model, sides)
    err = _CrankError(model, checked, 1.0, 0, 0 if model.n_dofs else None, opposed)
    T = cam_T_model.matrix() if isinstance(cam_T_model, gtsam.Pose3) else np.asarray(cam_T_model)
    R = cam_R_crank.matrix() if isinstance(cam_R_crank, gtsam.Rot3) else np.asarray(cam_R_crank)
    return err.residuals(T, model.check_dofs(dofs), np.asarray(bottom_bracket, float), R,
                         float(radius), float(left_plane), False)[0]


class _SaddleError:
    def __init__(self, sigma: float):
        self.inv_sigma = 1.0 / sigma

    def __call__(self, this: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
        keys = this.keys()
        pose = values.atPose3(keys[0])
        S = values.atVector(keys[1])
        R = pose.rotation().matrix()
        e = (np.asarray(pose.translation(), float) - S) * self.inv_sigma
        if H is not None:
            # translation of T Exp(ω, v) moves by R v: d/d(ω, v) = [0, R]
            H[0] = np.hstack([np.zeros((3, 3)), R]) * self.inv_sigma
            H[1] = -np.eye(3) * self.inv_sigma
        return e


def saddle_factor(model: ArticulatedModel, pose_key: int, sigma: float = DEFAULT_SADDLE_SIGMA,
                  saddle_key: int = SADDLE) -> gtsam.CustomFactor:
    """The pelvis's origin near a fixed saddle point: ``(t(cam_T_model) − S) / sigma`` (3 rows).

    Parameters
    ----------
    model : ArticulatedModel
        Whose root part is the pelvis (the origin of its model frame is the pelvis's, the
        lower body's ``mid_hip``).
    pose_key : int
        Pose3 ``cam_T_model``.
    sigma : float
        Sway, metres (:data:`DEFAULT_SADDLE_SIGMA`).
    saddle_key : int
        Vector of 3: the saddle point, camera frame.

    Raises
    ------
    InputError
        On a model whose root is not ``pelvis`` (field ``root``) or a bad sigma.
    """
    if model.root != "pelvis":
        raise InputError(f"the saddle factor needs a model whose root part is the pelvis, "
                         f"this one's is {model.root!r}", None, "root")
    sigma = _positive(sigma, "saddle_sigma")
    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(3),
                              gtsam.KeyVector([pose_key, saddle_key]), _SaddleError(sigma))


class _MidplaneError:
    def __init__(self, offset: float, crank_length: float, sigma: float):
        self.ratio = offset / crank_length
        self.inv_sigma = 1.0 / sigma

    def __call__(self, this: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
        keys = this.keys()
        S, B = values.atVector(keys[0]), values.atVector(keys[1])
        R = values.atRot3(keys[2]).matrix()
        r = float(values.atVector(keys[3])[0])
        v = S - B
        a = R[:, 2]
        e = np.array([(a @ v - self.ratio * r) * self.inv_sigma])
        if H is not None:
            H[0] = a[None] * self.inv_sigma
            H[1] = -a[None] * self.inv_sigma
            # a(R Exp(w)) = a + R (w x e_z): d(a.v)/dw = e_z x (R^T v)
            H[2] = np.cross([0.0, 0.0, 1.0], R.T @ v)[None] * self.inv_sigma
            H[3] = np.array([[-self.ratio * self.inv_sigma]])
        return e


def midplane_factor(pedal_offset: float, crank_length: float, sigma: float,
                    saddle_key: int = SADDLE, bottom_bracket_key: int = BOTTOM_BRACKET,
                    crank_frame_key: int = CRANK_FRAME, radius_key: int = CRANK_RADIUS
                    ) -> gtsam.CustomFactor:
    """The saddle in the bicycle's mid-plane, ``pedal_offset`` behind the right pedal's plane.

    One row: ``(a · (S − B) − (d / L) r) / sigma`` with ``a`` the crank axis (pointing away
    from the camera, which sees the right side), ``d`` the distance from the bike's mid-plane
    to the right pedal's centre, ``L`` the crank length: both metric, their ratio is the
    tracking frame's (``d / L = d_tracking / r``), so no scale enters. ``sigma`` is in metres
    of the tracking frame. A measurement the user gives (a ruler from the top tube's centre
    line to the pedal's centre): the bike's, not the body's.

    Raises
    ------
    InputError
        On a non-positive offset, crank length or sigma.
    """
    d = _positive(pedal_offset, "pedal_offset")
    L = _positive(crank_length, "crank_length")
    sig = _positive(sigma, "pedal_offset_sigma")
    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(1),
                              gtsam.KeyVector([saddle_key, bottom_bracket_key, crank_frame_key,
                                               radius_key]), _MidplaneError(d, L, sig))


class _LevelError:
    def __init__(self, up: np.ndarray, sigma: float):
        self.up = up / np.linalg.norm(up)
        self.inv_sigma = 1.0 / sigma

    def __call__(self, this: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
        R = values.atRot3(this.keys()[0]).matrix()
        e = np.array([R[:, 2] @ self.up * self.inv_sigma])
        if H is not None:
            H[0] = np.cross([0.0, 0.0, 1.0], R.T @ self.up)[None] * self.inv_sigma
        return e


def level_factor(up: ArrayLike, sigma: float, crank_frame_key: int = CRANK_FRAME
                 ) -> gtsam.CustomFactor:
    """The crank axis horizontal: ``a · up / sigma`` (one row; ``sigma`` in radians, small
    angles: the axis's tilt out of the horizontal). An upright bicycle (a trainer, an
    ergometer) has a horizontal bottom-bracket axis; ``up`` is the camera-frame up the crank
    angle uses (top dead centre), so this adds no assumption the crank angle does not make.

    Raises
    ------
    InputError
        A zero or non-finite ``up`` (field ``up``), a bad sigma (``level_sigma``).
    """
    u = np.asarray(up, float)
    if u.shape != (3,) or not np.all(np.isfinite(u)) or np.linalg.norm(u) < 1e-9:
        raise InputError(f"expected a non-zero 3-vector, got {up!r}", None, "up")
    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(1),
                              gtsam.KeyVector([crank_frame_key]),
                              _LevelError(u, _positive(sigma, "level_sigma")))


class _HipsError:
    def __init__(self, lateral_model: np.ndarray, sigma: float):
        self.d = lateral_model / np.linalg.norm(lateral_model)
        self.inv_sigma = 1.0 / sigma

    def __call__(self, this: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
        keys = this.keys()
        Rp = values.atPose3(keys[0]).rotation().matrix()
        Rc = values.atRot3(keys[1]).matrix()
        lat = Rc.T @ Rp @ self.d          # the hips' line in crank coordinates
        e = lat[:2] * self.inv_sigma
        if H is not None:
            # pose: Rp Exp(w) d = Rp (d + w x d): d/dw = -Rc^T Rp [d]x; crank: [lat]x
            H[0] = np.hstack([(-Rc.T @ Rp @ _skew(self.d))[:2], np.zeros((2, 3))]) \
                * self.inv_sigma
            H[1] = _skew(lat)[:2] * self.inv_sigma
        return e


def hips_factor(model: ArticulatedModel, pose_key: int, sigma: float,
                crank_frame_key: int = CRANK_FRAME) -> gtsam.CustomFactor:
    """The hips' line along the crank axis: the pelvis square on the saddle (two rows).

    The line from ``hip_center_r`` to ``hip_center_l`` (rest model frame: the hip joint centres,
    which the hips' rotations do not move, so fixed to the root), in crank coordinates, has
    no component in the crank plane: rows ``l_x / sigma``, ``l_y / sigma`` (``sigma`` in
    radians, small angles: the pelvis's roll and yaw on the saddle).

    Raises
    ------
    InputError
        A model without the two hip centres (field ``landmarks``), a bad sigma
        (``hips_sigma``).
    """
    pts = []
    for name in ("hip_center_r", "hip_center_l"):
        lm = model.landmarks.get(name)
        if lm is None:
            raise InputError(f"the hips factor needs a {name!r} landmark", None, "landmarks")
        pts.append(np.asarray(lm.point, float))
    d = pts[1] - pts[0]
    if np.linalg.norm(d) < 1e-9:
        raise InputError("the two hip centres coincide", None, "landmarks")
    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(2),
                              gtsam.KeyVector([pose_key, crank_frame_key]),
                              _HipsError(d, _positive(sigma, "hips_sigma")))


# ------------------------------------------------------------------------------ the fit
@dataclass(frozen=True)
class CrankCircle:
    """A crank circle in the camera frame.

    Attributes
    ----------
    bottom_bracket : ndarray, shape (3,)
        Centre of the (right, or only) pedal's circle, camera frame, metres.
    cam_R_crank : ndarray, shape (3, 3)
        Columns: the crank frame's x (``up`` projected on the plane, see
        :func:`fit_crank_circle`), y = z × x, z the crank axis (pointing away from the camera).
    radius : float
        Metres.
    left_plane : float
        The left pedal's plane offset along z from the right one's, metres (0 with one side).
    rms : float
        RMS of the residuals (out of plane, off the circle) at the fit, metres.
    """

    bottom_bracket: np.ndarray
    cam_R_crank: np.ndarray
    radius: float
    left_plane: float
    rms: float

    @property
    def axis(self) -> np.ndarray:
        """The crank axis (unit, camera frame), shape (3,)."""
        return self.cam_R_crank[:, 2].copy()


def _frame_from_axis(axis: np.ndarray, up: np.ndarray) -> np.ndarray:
    z = axis / np.linalg.norm(axis)
    x = up - (up @ z) * z
    if np.linalg.norm(x) < 1e-6:  # up along the axis: any in-plane direction
        x = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def fit_crank_circle(points: dict[str, ArrayLike] | ArrayLike, up: ArrayLike = (0.0, -1.0, 0.0)
                     ) -> CrankCircle:
    """Plane and circle through pedal points, in closed form (linear least squares).

    The axis is the normal of the best plane (the smallest singular vector of the points about
    each side's mean: with two sides the planes are parallel); the circle, in that plane, is
    Kåsa's algebraic fit ``u² + v² = a u + b v + c`` over the points of both sides (one centre
    and one radius; their planes apart). The axis is turned to point away from the camera
    (``z > 0``), the frame's x is ``up`` projected on the plane. With the left side alone the
    bottom bracket is the centre of the left pedal's circle.

    Parameters
    ----------
    points : dict {"right": (n, 3), "left": (m, 3)} or array-like, shape (n, 3)
        Camera-frame pedal points, metres; an array is the right side. NaN rows are skipped.
    up : array-like, shape (3,)
        Camera-frame "up" (default ``-y``: a level camera's image up).

    Returns
    -------
    CrankCircle

    Raises
    ------
    InputError
        Fewer than 5 finite points, or points on a line (field ``points``).
    """
    if not isinstance(points, dict):
        points = {"right": points}
    sides = {}
    for side, P in points.items():
        if side not in SIDES:
            raise InputError(f"expected sides {list(SIDES)}, got {side!r}", None, "points")
        P = np.asarray(P, float).reshape(-1, 3)
        sides[side] = P[np.all(np.isfinite(P), axis=1)]
    n_total = sum(len(P) for P in sides.values())
    if n_total < 5 or any(len(P) < 3 for P in sides.values()):
        raise InputError(f"expected at least 5 finite pedal points (3 per side), got "
                         f"{ {s: len(P) for s, P in sides.items()} }", None, "points")
    centred = np.vstack([P - P.mean(axis=0) for P in sides.values()])
    _, sv, Vt = np.linalg.svd(centred, full_matrices=False)
    if sv[1] < 1e-9 * max(sv[0], 1e-300):
        raise InputError("the pedal points lie on a line: no plane", None, "points")
    axis = Vt[2] if Vt[2][2] >= 0 else -Vt[2]
    Rc = _frame_from_axis(axis, np.asarray(up, float))
    # the origin of the plane coordinates: the right side's mean (its plane is z = 0)
    ref = "right" if "right" in sides else "left"
    o = sides[ref].mean(axis=0)
    coords = {side: (P - o) @ Rc for side, P in sides.items()}
    # both pedals turn about the same centre with the same radius (their planes apart)
    c = np.vstack(list(coords.values()))
    u, v = c[:, 0], c[:, 1]
    sol, *_ = np.linalg.lstsq(np.column_stack([u, v, np.ones_like(u)]), u * u + v * v,
                              rcond=None)
    cu, cv = sol[0] / 2.0, sol[1] / 2.0
    rad2 = sol[2] + cu * cu + cv * cv
    if not rad2 > 0:
        raise InputError("the pedal points do not lie on a circle", None, "points")
    radius = float(math.sqrt(rad2))
    B = o + Rc[:, 0] * cu + Rc[:, 1] * cv
    left = float(np.mean(coords["left"][:, 2])) if ("left" in coords and ref == "right") else 0.0
    res = []
    for side, P in sides.items():
        cc = (P - B) @ Rc
        res.append(cc[:, 2] - (left if side == "left" else 0.0))
        res.append(np.hypot(cc[:, 0], cc[:, 1]) - radius)
    rms = float(np.sqrt(np.mean(np.concatenate(res) ** 2)))
    return CrankCircle(B, Rc, radius, left, rms)


def metric_scale(radius: float, radius_sigma: float, crank_length: float,
                 crank_length_sigma: float) -> tuple[float, float]:
    """The tracking frame's metric scale ``s = L / r`` and its standard deviation.

    ``σ_s = s sqrt((σ_L / L)² + (σ_r / r)²)`` (first order; ``r`` and ``L`` independent).

    Parameters
    ----------
    radius, radius_sigma : float
        The crank circle's radius in the tracking frame and its marginal standard deviation.
    crank_length, crank_length_sigma : float
        The crank's length and its uncertainty, metres.

    Returns
    -------
    s, sigma_s : float
    """
    r = _positive(radius, "radius")
    L = _positive(crank_length, "crank_length")
    sr = float(radius_sigma)
    sL = float(crank_length_sigma)
    if not (math.isfinite(sr) and sr >= 0):
        raise InputError(f"expected a number >= 0, got {radius_sigma!r}", None, "radius_sigma")
    if not (math.isfinite(sL) and sL >= 0):
        raise InputError(f"expected a number >= 0, got {crank_length_sigma!r}", None,
                         "crank_length_sigma")
    s = L / r
    return s, s * math.sqrt((sL / L) ** 2 + (sr / r) ** 2)
