"""Pedalling scenes: exact poses of a two-link model driven by a crank, and their cameras.

World frame ``W`` (metres): origin at the centre of the right crank's pedal circle, X forward
(direction of travel), Y left (along the crank axis), Z up. The pedal spindle turns in the
plane Y = 0: ``pedal(φ) = r (sin φ, 0, cos φ)``, φ the crank angle from top dead centre, growing
with time (``φ = φ0 + 2π · cadence/60 · t``), so the pedal moves forward at the top.

Both scenes are the same two-link problem. A *pivot* landmark of the root part (hip centre,
upper pipe end) is placed on the bike; an *end* landmark of the child part (ankle centre, lower
pipe end) must reach a target (ankle above and behind the pedal; the pipe end on the pedal).
The bending DOF (knee flexion, hinge) is solved exactly so that the pivot–end distance matches,
every other DOF follows its own smooth law, and the root rotation takes the pivot→end vector onto
the target direction with the bending axis as close as possible to the crank axis, then turns
by a small twist about the pivot–end line (knee swinging in and out). Lengths come from the
model's landmarks, not constants.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.optimize import brentq

from monotrack.camera import Camera
from monotrack.model import ArticulatedModel
from monotrack.transforms import rotation_about_axis

__all__ = ["PedalScene", "SceneParams", "cycling_camera", "make_scene", "SCENES"]

SCENES = ("cycling-leg", "pvc-pipes")


@dataclass
class SceneParams:
    """Every number that defines a pedalling scene (all angles in degrees, lengths in metres).

    Attributes
    ----------
    crank_length : float
        Pedal-circle radius.
    cadence_rpm : float
        Crank revolutions per minute.
    crank_phase0_deg : float
        Crank angle at t = 0, from top dead centre.
    seat_angle_deg : float
        Angle above the horizontal of the line from the crank centre back up to the pivot.
    min_bend_deg : float
        The pivot height is set so that the bending angle (knee flexion) is this small at its
        most extended point of the turn.
    foot_length : float
        Distance from the pedal spindle to the end landmark (ankle centre); 0 for the pipes.
    foot_elevation_deg : float
        Elevation of the spindle→ankle vector above the backward horizontal, foot level.
    toe_down_mean_deg, toe_down_amp_deg, toe_down_peak_deg : float
        Ankle pattern: the foot's toe-down angle is ``mean + amp · cos(φ − peak)`` (it adds to
        the elevation above). Default: level foot at φ = 90° (downstroke), 20° toe-down at 270°.
    pivot_sway : tuple of float
        Amplitudes (X, Y, Z) of the pivot's smooth sway: ``X: a cos 2φ``, ``Y: a sin φ``,
        ``Z: a sin 2φ`` (hip rocking on the saddle).
    dof_amp_deg : dict of str to float
        Amplitude of each non-bending DOF, ``a · sin(φ + phase)``.
    dof_phase_deg : dict of str to float
    twist_amp_deg, twist_phase_deg : float
        Rotation of the root about the pivot→end line, ``a · sin(φ + phase)``.
    """

    crank_length: float = 0.17
    cadence_rpm: float = 60.0
    crank_phase0_deg: float = 0.0
    seat_angle_deg: float = 73.0
    min_bend_deg: float = 30.0
    foot_length: float = 0.115
    foot_elevation_deg: float = 38.0
    toe_down_mean_deg: float = 10.0
    toe_down_amp_deg: float = 10.0
    toe_down_peak_deg: float = 270.0
    pivot_sway: tuple[float, float, float] = (0.003, 0.006, 0.004)
    dof_amp_deg: dict = field(default_factory=dict)
    dof_phase_deg: dict = field(default_factory=dict)
    twist_amp_deg: float = 0.0
    twist_phase_deg: float = 30.0

    def to_dict(self) -> dict:
        d = asdict(self)
        d["pivot_sway"] = list(self.pivot_sway)
        return d


def _scene_defaults(scene: str, cadence_rpm: float) -> tuple[SceneParams, dict]:
    if scene == "cycling-leg":
        params = SceneParams(
            cadence_rpm=cadence_rpm,
            dof_amp_deg={"knee_internal_rotation": 4.0, "knee_varus_valgus": 2.5},
            dof_phase_deg={"knee_internal_rotation": -45.0, "knee_varus_valgus": 60.0},
            twist_amp_deg=2.0)
        names = {"pivot": "hip_center", "end": "ankle_center", "bend": "knee_flexion"}
    elif scene == "pvc-pipes":
        # the upper pipe's end is clamped to the bike (no sway), the lower end on the pedal
        params = SceneParams(cadence_rpm=cadence_rpm, foot_length=0.0, toe_down_mean_deg=0.0,
                             toe_down_amp_deg=0.0, pivot_sway=(0.0, 0.0, 0.0))
        names = {"pivot": "upper_end", "end": "lower_end", "bend": "hinge"}
    else:
        raise ValueError(f"unknown scene {scene!r}; expected one of {list(SCENES)}")
    return params, names


class PedalScene:
    """Exact poses of a two-link articulated model pedalling (see the module docstring).

    Parameters
    ----------
    model : ArticulatedModel
    params : SceneParams
    pivot, end : str
        Landmark names: ``pivot`` on the root part, ``end`` on a descendant.
    bend : str
        The DOF solved from the pivot–end distance (its axis is aligned with the crank axis).

    Raises
    ------
    ValueError
        If a landmark or DOF is missing, or the geometry cannot be reached.
    """

    def __init__(self, model: ArticulatedModel, params: SceneParams, pivot: str, end: str,
                 bend: str):
        for lm in (pivot, end):
            if lm not in model.landmarks:
                raise ValueError(f"model {model.name!r} has no landmark {lm!r} "
                                 f"(it has {sorted(model.landmarks)})")
        if model.landmarks[pivot].part != model.root:
            raise ValueError(f"landmark {pivot!r} must be on the root part {model.root!r}")
        self.model = model
        self.params = params
        self.pivot_name, self.end_name = pivot, end
        self.bend = model.dof_index(bend)
        self.pivot_model = model.landmarks[pivot].point.copy()
        self.end_part = model.part_index(model.landmarks[end].part)
        self.end_rest = model.landmarks[end].point.copy()
        for name in list(params.dof_amp_deg) + list(params.dof_phase_deg):
            model.dof_index(name)  # raises on unknown names
        lim = model.dof_limits[self.bend]
        self.bend_range = (max(lim[0], 0.0), min(lim[1], np.pi))
        kin0 = model.kinematics(np.eye(4), model.zero_dofs())
        self.bend_axis_model = kin0.axes_cam[self.bend].copy()
        self.pivot_world0 = self._place_pivot()

    # ------------------------------------------------------------------ laws of motion
    def crank_angle(self, t: np.ndarray) -> np.ndarray:
        p = self.params
        return np.deg2rad(p.crank_phase0_deg) + 2.0 * np.pi * p.cadence_rpm / 60.0 * t

    def pedal_world(self, t: np.ndarray) -> np.ndarray:
        """Pedal spindle centre, shape (n, 3)."""
        phi = self.crank_angle(np.asarray(t, float))
        r = self.params.crank_length
        return np.stack([r * np.sin(phi), np.zeros_like(phi), r * np.cos(phi)], axis=1)

    def end_target_world(self, t: np.ndarray) -> np.ndarray:
        """Where the end landmark must be (ankle centre / pipe end), shape (n, 3)."""
        p = self.params
        phi = self.crank_angle(np.asarray(t, float))
        elev = np.deg2rad(p.foot_elevation_deg + p.toe_down_mean_deg
                          + p.toe_down_amp_deg * np.cos(phi - np.deg2rad(p.toe_down_peak_deg)))
        foot = p.foot_length * np.stack([-np.cos(elev), np.zeros_like(elev), np.sin(elev)], 1)
        return self.pedal_world(t) + foot

    def _sway(self, phi: np.ndarray) -> np.ndarray:
        ax, ay, az = self.params.pivot_sway
        return np.stack([ax * np.cos(2 * phi), ay * np.sin(phi), az * np.sin(2 * phi)], axis=1)

    def pivot_world(self, t: np.ndarray) -> np.ndarray:
        """Pivot landmark (hip centre / upper pipe end), shape (n, 3)."""
        return self.pivot_world0 + self._sway(self.crank_angle(np.asarray(t, float)))

    def other_dofs(self, t: np.ndarray) -> np.ndarray:
        """DOF values with the bending DOF left at 0, shape (n, k)."""
        phi = self.crank_angle(np.asarray(t, float))
        q = np.zeros((phi.size, self.model.n_dofs))
        for name, amp in self.params.dof_amp_deg.items():
            ph = self.params.dof_phase_deg.get(name, 0.0)
            q[:, self.model.dof_index(name)] = np.deg2rad(amp) * np.sin(phi + np.deg2rad(ph))
        return q

    def twist(self, t: np.ndarray) -> np.ndarray:
        phi = self.crank_angle(np.asarray(t, float))
        p = self.params
        return np.deg2rad(p.twist_amp_deg) * np.sin(phi + np.deg2rad(p.twist_phase_deg))

    # ------------------------------------------------------------------ geometry
    def _end_model(self, q: np.ndarray) -> np.ndarray:
        G = self.model.kinematics(np.eye(4), q).model_T_parts[self.end_part]
        return G[:3, :3] @ self.end_rest + G[:3, 3]

    def _reach(self, q: np.ndarray) -> float:
        return float(np.linalg.norm(self._end_model(q) - self.pivot_model))

    def _place_pivot(self) -> np.ndarray:
        """Pivot at rest: on the seat line, high enough for the prescribed minimum bend."""
        p = self.params
        q = self.model.zero_dofs()
        q[self.bend] = np.deg2rad(p.min_bend_deg)
        reach = self._reach(q)  # pivot–end distance at the most extended point of the turn
        phi = np.linspace(0.0, 2 * np.pi, 721)[:-1]
        t = (phi - np.deg2rad(p.crank_phase0_deg)) / (2 * np.pi * p.cadence_rpm / 60.0)
        ends = self.end_target_world(t)
        ang = np.deg2rad(p.seat_angle_deg)
        seat = np.array([-np.cos(ang), 0.0, np.sin(ang)])
        sway = self._sway(phi)

        def excess(D: float) -> float:
            return np.linalg.norm(D * seat + sway - ends, axis=1).max() - reach

        hi = reach + 2 * p.crank_length + p.foot_length + 0.1
        if excess(0.0) >= 0 or excess(hi) <= 0:
            raise ValueError("the pedal circle cannot be reached with this model and scene")
        return brentq(excess, 0.0, hi, xtol=1e-12) * seat

    def _solve_bend(self, q: np.ndarray, distance: float) -> float:
        lo, hi = self.bend_range

        def f(a: float) -> float:
            qq = q.copy()
            qq[self.bend] = a
            return self._reach(qq) - distance

        flo, fhi = f(lo), f(hi)
        if not (flo >= 0 >= fhi):
            raise ValueError(f"pivot–end distance {distance:.4f} m is out of the model's reach "
                             f"for the bending DOF's range {self.bend_range}")
        return brentq(f, lo, hi, xtol=1e-14, rtol=1e-15)

    def poses(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World poses of the model at times ``t`` (seconds).

        Returns
        -------
        world_T_model : ndarray, shape (n, 4, 4)
            Root part pose (rest model frame → world).
        dofs : ndarray, shape (n, k)
            In ``model.dof_names`` order, radians / metres.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        H = self.pivot_world(t)
        A = self.end_target_world(t)
        q = self.other_dofs(t)
        psi = self.twist(t)
        Y = np.array([0.0, 1.0, 0.0])
        out = np.zeros((t.size, 4, 4))
        for i in range(t.size):
            w = A[i] - H[i]
            q[i, self.bend] = self._solve_bend(q[i], float(np.linalg.norm(w)))
            u = self._end_model(q[i]) - self.pivot_model
            e1 = u / np.linalg.norm(u)
            e2 = self.bend_axis_model - (self.bend_axis_model @ e1) * e1
            e2 /= np.linalg.norm(e2)
            f1 = w / np.linalg.norm(w)
            f2 = Y - (Y @ f1) * f1
            f2 /= np.linalg.norm(f2)
            E = np.stack([e1, e2, np.cross(e1, e2)], axis=1)
            Fm = np.stack([f1, f2, np.cross(f1, f2)], axis=1)
            R = rotation_about_axis(f1, psi[i]) @ Fm @ E.T
            out[i, :3, :3] = R
            out[i, :3, 3] = H[i] - R @ self.pivot_model
            out[i, 3, 3] = 1.0
        return out, q

    def landmarks_world(self, t: np.ndarray) -> dict[str, np.ndarray]:
        """Every model landmark in the world frame at times ``t``, each shape (n, 3)."""
        wTm, q = self.poses(t)
        out = {}
        for name, lm in self.model.landmarks.items():
            pts = [self.model.transform_points(lm.part, lm.point[None], wTm[i], q[i])[0]
                   for i in range(len(q))]
            out[name] = np.array(pts)
        return out


def make_scene(scene: str, model: ArticulatedModel, cadence_rpm: float = 60.0,
               params: SceneParams | None = None) -> PedalScene:
    """The named scene (``cycling-leg`` or ``pvc-pipes``) for a model, with default parameters."""
    defaults, names = _scene_defaults(scene, cadence_rpm)
    return PedalScene(model, params or defaults, **names)


#: Camera placements of the two-link scenes (:func:`cycling_camera`).
LEG_VIEWS = ("side", "oblique", "front", "otherside")


def _look_at(center: np.ndarray, target: np.ndarray) -> np.ndarray:
    """cam_T_world of a camera at ``center`` looking at ``target``, image up = world +Z."""
    z = target - center
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z])
    T[:3, 3] = -T[:3, :3] @ center
    return T


def cycling_camera(scene: PedalScene, view: str = "side", width: int = 640, height: int = 480,
                   distance: float = 2.0, focal_640: float = 900.0,
                   oblique_yaw_deg: float = 35.0, oblique_pitch_deg: float = 12.0
                   ) -> tuple[Camera, np.ndarray, dict]:
    """The scene's camera: on the right of the bike, ``distance`` from the leg's centre.

    The camera looks at the centre of the box spanned by the meshes over one crank turn.
    ``side``: optical axis along +Y (the crank axis), horizontal. ``oblique``: turned by
    ``oblique_yaw_deg`` about the vertical towards the front of the bike and raised by
    ``oblique_pitch_deg``. ``front``: in front of the bike (+X), looking back along -X;
    ``otherside``: on the left of the bike (+Y), looking along -Y (the second camera of a rig,
    docs/rig.md; nothing hides the leg in these one-leg scenes). Zero lens distortion;
    ``fx = fy = focal_640 · width / 640``.

    Returns
    -------
    camera : Camera
    cam_T_world : ndarray, shape (4, 4)
    info : dict
        The placement numbers (for meta.json).
    """
    if view not in LEG_VIEWS:
        raise ValueError(f"unknown view {view!r}; expected one of {', '.join(LEG_VIEWS)}")
    period = 60.0 / scene.params.cadence_rpm
    wTm, q = scene.poses(np.linspace(0.0, period, 37)[:-1])
    model = scene.model
    pts = np.concatenate([model.transform_points(name, model.parts[name].mesh.vertices, wTm[i],
                                                 q[i])
                          for i in range(len(q)) for name in model.part_names])
    target = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    yaw = np.deg2rad({"oblique": oblique_yaw_deg, "front": 90.0, "otherside": 180.0}.get(
        view, 0.0))
    pitch = np.deg2rad(oblique_pitch_deg) if view == "oblique" else 0.0
    # from the target towards the camera: -Y (right side), turned forward (+X) and up
    back = np.array([np.sin(yaw) * np.cos(pitch), -np.cos(yaw) * np.cos(pitch), np.sin(pitch)])
    center = target + distance * back
    f = focal_640 * width / 640.0
    camera = Camera(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0)
    info = {"view": view, "distance_m": distance, "target_world": target.tolist(),
            "center_world": center.tolist(), "yaw_deg": float(np.rad2deg(yaw)),
            "pitch_deg": float(np.rad2deg(pitch))}
    return camera, _look_at(center, target), info
