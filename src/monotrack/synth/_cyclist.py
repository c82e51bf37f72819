"""The cyclist scene's kinematics: a lower-body model pedalling a bicycle, exactly.

World frame ``W`` (metres, :mod:`monotrack.synth._bicycle`): origin at the bottom-bracket centre,
X forward, Y left (crank axis), Z up. The right crank's angle φ is counted from its top dead
centre and grows with time (the right pedal moves forward at the top); the left crank is at
φ + π. φ is the exact integral of a smooth, non-periodic cadence (:class:`CadenceProfile`).

Per frame (:meth:`CyclistScene.poses`):

1. **Pelvis** (the model's root): its ``mid_hip`` landmark at a rest point ``M0`` on the seat
   line plus a small sway ``(X a cos 2φ, Y a sin φ, Z a sin 2φ)``; its orientation the anterior
   tilt (about Y, top forwards) plus roll ``a sin φ``, yaw ``a cos φ`` and pitch ``a sin 2φ``.
   ``M0`` is placed on the seat line at the height that makes the knee flexion
   ``min_knee_flexion_deg`` at the most extended point of the turn (the bike fitter's rule);
   the saddle's top is ``saddle_drop`` below it.
2. **Pedals**: each pedal centre on its crank circle (radius ``crank_length``, plane
   ``y = ∓pedal_y``), the foot's ``pedal_spindle`` landmark on it.
3. **Ankle**: the foot's rest spindle→ankle vector turned toe-down about Y by
   ``toe_down_mean + toe_down_amp cos(φ_side − toe_down_peak)`` (the leg scene's pattern with
   other numbers, each leg on its own crank angle) gives the ankle centre.
4. **Knee**: internal rotation and varus-valgus follow ``a sin(φ_side + phase)``; the flexion is
   solved (Brent, 1e-14) so that the hip–ankle distance is met exactly (the leg scene's two-link
   solve, per leg).
5. **Hip**: the thigh's rotation takes the model's hip→ankle vector onto the world one with the
   knee's flexion axis as close as possible to Y, then turns it by a twist ``a sin(φ + phase)``
   about the hip–ankle line (mirrored on the left); the three hip DOFs are that rotation relative
   to the pelvis, decomposed exactly along the hip axes.
6. **Ankle DOFs**: flexion and inversion are solved in closed form so that the foot's spindle
   landmark lands exactly on the pedal (a unit vector onto a unit vector by two rotations).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

import numpy as np
from scipy.optimize import brentq

from monotrack.model import ArticulatedModel
from monotrack.synth._bicycle import BicycleGeometry, rotation_y
from monotrack.transforms import rotation_about_axis

__all__ = ["CadenceProfile", "CyclistParams", "CyclistScene"]

_SIDES = {"right": "_r", "left": "_l"}
_Y = np.array([0.0, 1.0, 0.0])


# ---------------------------------------------------------------------------- cadence
@dataclass(frozen=True)
class CadenceProfile:
    """A smooth, non-periodic cadence: cosine ramps between knots (C1, zero slope at the knots).

    ``rpm(t) = c_i + (c_{i+1} - c_i) (1 - cos πτ) / 2`` for ``t`` in ``[t_i, t_{i+1}]``,
    ``τ = (t - t_i) / (t_{i+1} - t_i)``; constant ``c_last`` after the last knot and ``c_0``
    before the first. Between two knots it is monotone, so it never leaves the knots' range.
    The crank angle is its exact integral.

    Attributes
    ----------
    knot_times : tuple of float
        Seconds, strictly increasing, the first 0.
    knot_rpm : tuple of float
        Revolutions per minute at the knots.
    phase0_deg : float
        Crank angle at t = 0 (right crank, from top dead centre).
    """

    knot_times: tuple[float, ...]
    knot_rpm: tuple[float, ...]
    phase0_deg: float = 0.0

    def __post_init__(self):
        t = np.asarray(self.knot_times, float)
        c = np.asarray(self.knot_rpm, float)
        if t.ndim != 1 or t.size < 1 or t.shape != c.shape:
            raise ValueError(f"Expected knot_times and knot_rpm of the same length >= 1, got "
                             f"{t.shape} and {c.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(c)) and np.all(c > 0)
                and np.all(np.diff(t) > 0)):
            raise ValueError("Expected increasing finite knot times and positive cadences")

    @classmethod
    def draw(cls, seed, duration: float, rpm_range: tuple[float, float] = (50.0, 110.0),
             segment_s: tuple[float, float] = (2.0, 6.0),
             phase0_deg: float = 0.0) -> CadenceProfile:
        """Knots every ``U(segment_s)`` seconds over ``[0, duration]`` (one past it), cadences
        ``U(rpm_range)``, from ``np.random.default_rng(seed)``."""
        lo, hi = (float(x) for x in rpm_range)
        a, b = (float(x) for x in segment_s)
        if not (0 < lo <= hi) or not (0 < a <= b):
            raise ValueError(f"Expected 0 < low <= high for rpm_range {rpm_range} and "
                             f"segment_s {segment_s}")
        rng = np.random.default_rng(seed)
        times = [0.0]
        while times[-1] <= duration:
            times.append(times[-1] + rng.uniform(a, b))
        rpm = rng.uniform(lo, hi, size=len(times))
        return cls(tuple(float(x) for x in times), tuple(float(x) for x in rpm),
                   float(phase0_deg))

    def _segments(self, t: np.ndarray):
        kt = np.asarray(self.knot_times, float)
        kc = np.asarray(self.knot_rpm, float)
        i = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, kt.size - 1)
        return kt, kc, i

    def rpm(self, t) -> np.ndarray:
        """Cadence at times ``t`` (s), revolutions per minute, shape of ``t``."""
        t = np.asarray(t, float)
        kt, kc, i = self._segments(t)
        if kt.size == 1:
            return np.full(t.shape, kc[0])
        j = np.minimum(i + 1, kt.size - 1)
        h = np.where(j > i, kt[j] - kt[i], 1.0)
        tau = np.clip((t - kt[i]) / h, 0.0, 1.0)
        tau = np.where(j > i, tau, 0.0)
        return kc[i] + (kc[j] - kc[i]) * 0.5 * (1.0 - np.cos(np.pi * tau))

    def crank_angle(self, t) -> np.ndarray:
        """Right crank angle at times ``t`` (s), radians: φ0 + 2π/60 ∫ rpm dt, shape of ``t``."""
        t = np.asarray(t, float)
        kt, kc, i = self._segments(t)
        # revolutions-minutes completed at each knot
        cum = np.concatenate([[0.0], np.cumsum(np.diff(kt) * 0.5 * (kc[:-1] + kc[1:]))])
        j = np.minimum(i + 1, kt.size - 1)
        last = j == i
        h = np.where(last, 1.0, kt[j] - kt[i])
        dt = t - kt[i]
        tau = np.where(last, 0.0, np.clip(dt / h, 0.0, 1.0))
        dc = kc[j] - kc[i]
        inside = h * (kc[i] * tau + 0.5 * dc * (tau - np.sin(np.pi * tau) / np.pi))
        # after the last knot (and before the first) the cadence is held constant
        integral = np.where(last, cum[i] + kc[i] * dt, cum[i] + inside)
        before = t < kt[0]
        integral = np.where(before, kc[0] * (t - kt[0]), integral)
        return math.radians(self.phase0_deg) + 2.0 * np.pi / 60.0 * integral

    def to_dict(self) -> dict:
        return {"law": "cosine ramps between knots (C1); constant outside them",
                "knot_times_s": list(self.knot_times), "knot_rpm": list(self.knot_rpm),
                "phase0_deg": self.phase0_deg}


# ---------------------------------------------------------------------------- parameters
@dataclass
class CyclistParams:
    """Every number of the cyclist's motion (angles in degrees, lengths in metres).

    Attributes
    ----------
    pelvis_tilt_deg : float
        Anterior tilt of the pelvis at rest (its top turned forwards about Y).
    pelvis_sway : tuple of float
        Amplitudes (X, Y, Z) of ``mid_hip``'s sway: ``X a cos 2φ``, ``Y a sin φ``, ``Z a sin 2φ``.
    pelvis_roll_deg, pelvis_yaw_deg, pelvis_pitch_deg : float
        Amplitudes of the pelvis's rocking: roll (about X) ``a sin φ``, yaw (about Z)
        ``a cos φ``, pitch (about Y) ``a sin 2φ``.
    min_knee_flexion_deg : float
        Knee flexion at the most extended point of the turn: sets the saddle height.
    saddle_drop, saddle_offset_x : float
        The saddle's top relative to the rest ``mid_hip``: this far below it, this far in front.
    toe_down_mean_deg, toe_down_amp_deg, toe_down_peak_deg : float
        The foot's toe-down angle ``mean + amp cos(φ_side − peak)`` relative to its rest
        orientation (the leg scene's pattern: level in the downstroke, 20° in the upstroke).
    knee_dof_deg : dict of str to (float, float)
        ``{side-free DOF name: (amplitude, phase)}``: ``a sin(φ_side + phase)``.
    twist_amp_deg, twist_phase_deg : float
        Rotation of the thigh about the hip–ankle line, ``a sin(φ_side + phase)`` (right;
        the left's is mirrored).
    """

    pelvis_tilt_deg: float = 20.0
    pelvis_sway: tuple[float, float, float] = (0.003, 0.006, 0.004)
    pelvis_roll_deg: float = 2.0
    pelvis_yaw_deg: float = 1.5
    pelvis_pitch_deg: float = 1.0
    min_knee_flexion_deg: float = 30.0
    saddle_drop: float = 0.075
    saddle_offset_x: float = -0.01
    toe_down_mean_deg: float = 22.0
    toe_down_amp_deg: float = 12.0
    toe_down_peak_deg: float = 320.0
    knee_dof_deg: dict = field(default_factory=lambda: {
        "knee_internal_rotation": (4.0, -45.0), "knee_varus_valgus": (2.5, 60.0)})
    twist_amp_deg: float = 2.0
    twist_phase_deg: float = 30.0

    def to_dict(self) -> dict:
        d = asdict(self)
        d["pelvis_sway"] = list(self.pelvis_sway)
        d["knee_dof_deg"] = {k: list(v) for k, v in self.knee_dof_deg.items()}
        return d


def _euler3(axes: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Angles (θ1, θ2, θ3) with ``R = R(a1, θ1) R(a2, θ2) R(a3, θ3)`` for orthonormal axes.

    ``B = [a1 a2 a3]`` is orthogonal; ``B^T R(a_i, θ) B = R(e_i, det(B) θ)``, which reduces the
    problem to the X-Y-Z (intrinsic) decomposition ``Rx(α) Ry(β) Rz(γ)``.
    """
    B = np.asarray(axes, float).T
    sign = float(np.sign(np.linalg.det(B)))
    M = B.T @ R @ B
    beta = math.asin(float(np.clip(M[0, 2], -1.0, 1.0)))
    alpha = math.atan2(-M[1, 2], M[2, 2])
    gamma = math.atan2(-M[0, 1], M[0, 0])
    return sign * np.array([alpha, beta, gamma])


def _two_axis(b1: np.ndarray, b2: np.ndarray, s: np.ndarray, v: np.ndarray) -> tuple[float, float]:
    """Angles (θ1, θ2) with ``R(b1, θ1) R(b2, θ2) s = v`` (unit vectors, b1 ⊥ b2).

    ``R(b1, ·)`` keeps the b1 component, so θ2 solves ``b1 · R(b2, θ2) s = b1 · v``
    (``A cos θ2 + B sin θ2 = c``; the root nearer 0), then θ1 is the signed angle about b1
    between the projections. Raises ValueError when v cannot be reached.
    """
    A = float(b1 @ s)
    Bc = float(b1 @ np.cross(b2, s))
    c = float(b1 @ v)
    rho = math.hypot(A, Bc)
    if rho < 1e-12 or abs(c) > rho * (1 + 1e-12):
        raise ValueError("the pedal cannot be reached by the ankle's two DOFs")
    base = math.atan2(Bc, A)
    d = math.acos(float(np.clip(c / rho, -1.0, 1.0)))
    cands = [(base + d + math.pi) % (2 * math.pi) - math.pi,
             (base - d + math.pi) % (2 * math.pi) - math.pi]
    t2 = min(cands, key=abs)
    x = rotation_about_axis(b2, t2) @ s
    xp = x - (x @ b1) * b1
    vp = v - (v @ b1) * b1
    t1 = math.atan2(float(b1 @ np.cross(xp, vp)), float(xp @ vp))
    return t1, t2


class _Leg:
    """Indices and rest geometry of one side's chain."""

    def __init__(self, model: ArticulatedModel, side: str):
        sfx = _SIDES[side]
        self.side = side

        def lm(name):
            full = name + sfx
            if full not in model.landmarks:
                raise ValueError(f"model {model.name!r} has no landmark {full!r} (a lower-body "
                                 "model from build_lower_body has it)")
            return model.landmarks[full]

        def dof(name):
            full = name + sfx
            if full not in model.dof_names:
                raise ValueError(f"model {model.name!r} has no DOF {full!r}")
            return model.dof_index(full)

        self.hip_rest = lm("hip_center").point.copy()
        self.ankle_rest = lm("ankle_center").point.copy()
        self.spindle_rest = lm("pedal_spindle").point.copy()
        self.foot_part = model.part_index(lm("pedal_spindle").part)
        self.thigh_part = model.part_index(lm("hip_center").part)
        self.hip = [dof(n) for n in ("hip_flexion", "hip_adduction", "hip_rotation")]
        self.knee = [dof(n) for n in ("knee_flexion", "knee_internal_rotation",
                                      "knee_varus_valgus")]
        self.ankle = [dof(n) for n in ("ankle_flexion", "ankle_inversion")]
        self.dofs = [model.dofs[i] for i in self.hip + self.knee + self.ankle]
        self.hip_axes = np.array([model.dofs[i].axis for i in self.hip])
        self.ankle_axes = np.array([model.dofs[i].axis for i in self.ankle])
        self.flex_axis = np.asarray(model.dofs[self.knee[0]].axis, float)
        lim = model.dof_limits[self.knee[0]]
        self.flex_range = (max(float(lim[0]), 0.0), min(float(lim[1]), math.pi))
        self.foot_vector = self.spindle_rest - self.ankle_rest  # rest model frame

    def knee_transform(self, q_knee: np.ndarray) -> np.ndarray:
        G = np.eye(4)
        for d, v in zip(self.dofs[3:6], q_knee):
            G = G @ d.transform(v)
        return G

    def hip_ankle(self, q_knee: np.ndarray) -> np.ndarray:
        """The hip→ankle vector in the rest model frame, hip DOFs at 0."""
        G = self.knee_transform(q_knee)
        return G[:3, :3] @ self.ankle_rest + G[:3, 3] - self.hip_rest


class CyclistScene:
    """Exact poses of a lower-body model pedalling a bicycle (see the module docstring).

    Parameters
    ----------
    model : ArticulatedModel
        A lower-body model (:func:`~monotrack.model.build_lower_body`): root with ``mid_hip``,
        per side ``hip_center``, ``ankle_center``, ``pedal_spindle`` and the hip / knee / ankle
        DOFs.
    cadence : CadenceProfile
    params : CyclistParams, optional
    bike : BicycleGeometry, optional
        Its ``saddle_top`` and ``seat_tube_length`` are replaced by the ones this body needs
        (:attr:`bike` holds the result).

    Raises
    ------
    ValueError
        A landmark or DOF is missing, the pedals cannot be reached, or the motion leaves the
        model's DOF limits.
    """

    def __init__(self, model: ArticulatedModel, cadence: CadenceProfile,
                 params: CyclistParams | None = None, bike: BicycleGeometry | None = None):
        self.model = model
        self.cadence = cadence
        self.params = params or CyclistParams()
        bike = bike or BicycleGeometry()
        if "mid_hip" not in model.landmarks or model.landmarks["mid_hip"].part != model.root:
            raise ValueError(f"model {model.name!r} needs a 'mid_hip' landmark on its root part")
        self.mid_hip_rest = model.landmarks["mid_hip"].point.copy()
        self.legs = {side: _Leg(model, side) for side in _SIDES}
        for name in self.params.knee_dof_deg:
            for sfx in _SIDES.values():
                model.dof_index(name + sfx)  # raises on unknown names
        self.bike = bike
        self.mid_hip_world0 = self._place_pelvis()
        saddle = self.mid_hip_world0 + np.array([self.params.saddle_offset_x, 0.0,
                                                 -self.params.saddle_drop])
        along = float((saddle - np.array([0.0, 0.0, 0.04])) @ bike.seat_direction)
        self.bike = replace(bike, saddle_top=tuple(float(x) for x in saddle),
                            seat_tube_length=float(max(0.35, along - 0.2)))
        self._check_limits()

    # ------------------------------------------------------------------ laws of motion
    def crank_angle(self, t) -> np.ndarray:
        """Right crank angle (rad) at times ``t`` (s); the left crank is at this + π."""
        return self.cadence.crank_angle(np.asarray(t, float))

    def _side_angle(self, phi: np.ndarray, side: str) -> np.ndarray:
        return phi if side == "right" else phi + np.pi

    def pedal_world_at(self, phi: np.ndarray, side: str) -> np.ndarray:
        """Pedal centre of one side for right-crank angles ``phi``, shape (n, 3), ``W``."""
        phi = np.atleast_1d(np.asarray(phi, float))
        g = self.bike
        y = -g.pedal_y if side == "right" else g.pedal_y
        a = self._side_angle(phi, side)
        L = g.crank_length
        return np.stack([L * np.sin(a), np.full_like(a, y), L * np.cos(a)], axis=1)

    def pedal_world(self, t, side: str) -> np.ndarray:
        """Pedal centre of one side at times ``t``, shape (n, 3)."""
        return self.pedal_world_at(self.crank_angle(np.atleast_1d(t)), side)

    def _toe_down(self, a: np.ndarray) -> np.ndarray:
        p = self.params
        return np.deg2rad(p.toe_down_mean_deg + p.toe_down_amp_deg
                          * np.cos(a - math.radians(p.toe_down_peak_deg)))

    def ankle_target_at(self, phi: np.ndarray, side: str) -> np.ndarray:
        """Where the ankle centre must be, shape (n, 3): pedal − R_y(toe-down) · rest vector."""
        leg = self.legs[side]
        P = self.pedal_world_at(phi, side)
        td = self._toe_down(self._side_angle(np.atleast_1d(phi), side))
        return np.array([P[i] - rotation_y(td[i]) @ leg.foot_vector for i in range(len(P))])

    def pelvis_offsets_at(self, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The pelvis's sway for right-crank angles ``phi``.

        Returns
        -------
        translation : ndarray, shape (n, 3)
            ``mid_hip`` minus its rest point, metres.
        rotation : ndarray, shape (n, 3, 3)
            ``world_R_pelvis`` (tilt and rocking).
        """
        phi = np.atleast_1d(np.asarray(phi, float))
        p = self.params
        ax, ay, az = p.pelvis_sway
        trans = np.stack([ax * np.cos(2 * phi), ay * np.sin(phi), az * np.sin(2 * phi)], axis=1)
        Rs = np.empty((phi.size, 3, 3))
        for i, f in enumerate(phi):
            roll = math.radians(p.pelvis_roll_deg) * math.sin(f)
            yaw = math.radians(p.pelvis_yaw_deg) * math.cos(f)
            pitch = math.radians(p.pelvis_tilt_deg + p.pelvis_pitch_deg * math.sin(2 * f))
            Rs[i] = (rotation_about_axis([0.0, 0.0, 1.0], yaw)
                     @ rotation_about_axis([1.0, 0.0, 0.0], roll) @ rotation_y(pitch))
        return trans, Rs

    def _twist(self, a: np.ndarray, side: str) -> np.ndarray:
        p = self.params
        s = 1.0 if side == "right" else -1.0
        return s * math.radians(p.twist_amp_deg) * np.sin(a + math.radians(p.twist_phase_deg))

    # ------------------------------------------------------------------ placement
    def _place_pelvis(self) -> np.ndarray:
        """Rest ``mid_hip`` on the seat line, high enough for the minimum knee flexion."""
        p = self.params
        phi = np.linspace(0.0, 2 * np.pi, 721)[:-1]
        trans, Rs = self.pelvis_offsets_at(phi)
        seat = self.bike.seat_direction
        parts = []
        for side, leg in self.legs.items():
            q = np.zeros(3)
            q[0] = math.radians(p.min_knee_flexion_deg)
            reach = float(np.linalg.norm(leg.hip_ankle(q)))
            hip_off = trans + np.einsum("nij,j->ni", Rs, leg.hip_rest - self.mid_hip_rest)
            parts.append((reach, hip_off, self.ankle_target_at(phi, side)))

        def excess(D: float) -> float:
            return max(np.linalg.norm(D * seat + off - A, axis=1).max() - reach
                       for reach, off, A in parts)

        hi = 3.0
        if excess(0.0) >= 0 or excess(hi) <= 0:
            raise ValueError("the pedal circle cannot be reached with this model and bicycle")
        return brentq(excess, 0.0, hi, xtol=1e-12) * seat

    def _check_limits(self) -> None:
        phi = np.linspace(0.0, 2 * np.pi, 73)[:-1]
        _, q = self.poses_at(phi)
        bad = self.model.limit_violations(q.min(axis=0)) + self.model.limit_violations(
            q.max(axis=0))
        if bad:
            raise ValueError(f"the pedalling motion leaves the model's DOF limits: {bad}")

    # ------------------------------------------------------------------ the solve
    def _solve_leg(self, leg: _Leg, R_pelvis: np.ndarray, H: np.ndarray, A: np.ndarray,
                   P: np.ndarray, a: float) -> np.ndarray:
        """The 8 DOFs of one leg (hip 3, knee 3, ankle 2) reaching ankle ``A``, pedal ``P``."""
        p = self.params
        q_knee = np.zeros(3)
        names = ("knee_flexion", "knee_internal_rotation", "knee_varus_valgus")
        for k, name in enumerate(names[1:], start=1):
            amp, ph = p.knee_dof_deg.get(name, (0.0, 0.0))
            q_knee[k] = math.radians(amp) * math.sin(a + math.radians(ph))
        w = A - H
        dist = float(np.linalg.norm(w))

        def f(x: float) -> float:
            qq = q_knee.copy()
            qq[0] = x
            return float(np.linalg.norm(leg.hip_ankle(qq))) - dist

        lo, hi = leg.flex_range
        if not f(lo) >= 0 >= f(hi):
            raise ValueError(f"hip–ankle distance {dist:.4f} m is out of the {leg.side} leg's "
                             f"reach for knee flexion in {leg.flex_range}")
        q_knee[0] = brentq(f, lo, hi, xtol=1e-14, rtol=1e-15)
        u = leg.hip_ankle(q_knee)
        e1 = u / np.linalg.norm(u)
        e2 = leg.flex_axis - (leg.flex_axis @ e1) * e1
        e2 /= np.linalg.norm(e2)
        f1 = w / dist
        f2 = _Y - (_Y @ f1) * f1
        f2 /= np.linalg.norm(f2)
        E = np.stack([e1, e2, np.cross(e1, e2)], axis=1)
        F = np.stack([f1, f2, np.cross(f1, f2)], axis=1)
        R_thigh = rotation_about_axis(f1, float(self._twist(np.array([a]), leg.side)[0])) \
            @ F @ E.T
        q_hip = _euler3(leg.hip_axes, R_pelvis.T @ R_thigh)
        R_shank = R_thigh @ leg.knee_transform(q_knee)[:3, :3]
        s = leg.foot_vector / np.linalg.norm(leg.foot_vector)
        v = R_shank.T @ (P - A)
        v /= np.linalg.norm(v)
        q_ankle = np.array(_two_axis(leg.ankle_axes[0], leg.ankle_axes[1], s, v))
        return np.concatenate([q_hip, q_knee, q_ankle])

    def poses_at(self, phi) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`poses` for right-crank angles ``phi`` (rad) instead of times."""
        phi = np.atleast_1d(np.asarray(phi, float))
        trans, Rs = self.pelvis_offsets_at(phi)
        M = self.mid_hip_world0 + trans
        out = np.zeros((phi.size, 4, 4))
        q = np.zeros((phi.size, self.model.n_dofs))
        targets = {side: (self.ankle_target_at(phi, side), self.pedal_world_at(phi, side))
                   for side in self.legs}
        for i in range(phi.size):
            out[i, :3, :3] = Rs[i]
            out[i, :3, 3] = M[i] - Rs[i] @ self.mid_hip_rest
            out[i, 3, 3] = 1.0
            for side, leg in self.legs.items():
                H = out[i, :3, :3] @ leg.hip_rest + out[i, :3, 3]
                A, P = targets[side][0][i], targets[side][1][i]
                a = float(self._side_angle(phi[i], side))
                q[i, leg.hip + leg.knee + leg.ankle] = self._solve_leg(leg, Rs[i], H, A, P, a)
        return out, q

    def poses(self, t) -> tuple[np.ndarray, np.ndarray]:
        """World poses of the body at times ``t`` (seconds).

        Returns
        -------
        world_T_model : ndarray, shape (n, 4, 4)
            The pelvis's pose (rest model frame → ``W``).
        dofs : ndarray, shape (n, 16)
            In ``model.dof_names`` order, radians.
        """
        return self.poses_at(self.crank_angle(np.atleast_1d(np.asarray(t, float))))

    def bike_poses(self, t, world_T_model: np.ndarray, dofs: np.ndarray) -> dict[str, np.ndarray]:
        """``W_T_group`` of each bicycle group (:func:`~monotrack.synth.bicycle_meshes`).

        The pedals follow the feet: turned about Y by the pitch of the foot's x axis.

        Returns
        -------
        dict of str to ndarray, shape (n, 4, 4)
        """
        t = np.atleast_1d(np.asarray(t, float))
        phi = self.crank_angle(t)
        g = self.bike
        n = t.size
        out = {k: np.tile(np.eye(4), (n, 1, 1)) for k in
               ("frame", "crankset", "pedal_r", "pedal_l", "wheel_front", "wheel_rear")}
        for i in range(n):
            out["crankset"][i, :3, :3] = rotation_y(float(phi[i]))
            for name, axle in (("wheel_front", g.front_axle), ("wheel_rear", g.rear_axle)):
                out[name][i, :3, :3] = rotation_y(float(g.gear_ratio * phi[i]))
                out[name][i, :3, 3] = axle
            kin = self.model.kinematics(world_T_model[i], dofs[i])
            for side, leg in self.legs.items():
                R = kin.cam_T_parts[leg.foot_part, :3, :3]
                fx = R[:, 0]
                key = "pedal_r" if side == "right" else "pedal_l"
                out[key][i, :3, :3] = rotation_y(math.atan2(-fx[2], fx[0]))
                out[key][i, :3, 3] = self.pedal_world_at(phi[i:i + 1], side)[0]
        return out

    def landmarks_world(self, t) -> dict[str, np.ndarray]:
        """Every model landmark in ``W`` at times ``t``, each shape (n, 3)."""
        wTm, q = self.poses(t)
        out = {}
        for name, lm in self.model.landmarks.items():
            out[name] = np.array([self.model.transform_points(lm.part, lm.point[None], wTm[i],
                                                              q[i])[0] for i in range(len(q))])
        return out

    def to_dict(self) -> dict:
        """The scene's numbers for meta.json."""
        return {"params": self.params.to_dict(), "bicycle": self.bike.to_dict(),
                "cadence": self.cadence.to_dict(),
                "mid_hip_world_rest": self.mid_hip_world0.tolist()}
