"""The crank and the saddle in a batch smoothing; what they give: scale, crank angle, cadence.

:func:`add_bike_factors` puts the sequence-static unknowns (bottom bracket, crank frame,
radius, left plane, saddle point) and their factors into a batch
:class:`~monotrack.track.SequenceEstimator`, started from the closed-form circle fit of the
frames' initial pedal points; :func:`bike_solution` reads them back with their covariances and
the metric scale ``s = L / r``; :func:`crank_angles` and :func:`cadence_rpm` turn the smoothed
pedal points into the crank angle from top dead centre and the cadence;
:func:`write_bike_outputs` writes ``bike.json``, ``crank.csv``, ``poses_metric.csv`` and the
model scaled by ``s`` (docs/bike.md).
"""

from __future__ import annotations

import copy
import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import gtsam
import numpy as np
from numpy.typing import ArrayLike

from monotrack.bike._crank import (
    BOTTOM_BRACKET,
    CRANK_FRAME,
    CRANK_RADIUS,
    DEFAULT_PEDAL_SIGMA,
    DEFAULT_SADDLE_SIGMA,
    LEFT_PLANE,
    SADDLE,
    SIDES,
    _check_sides,
    crank_factor,
    fit_crank_circle,
    hips_factor,
    level_factor,
    metric_scale,
    midplane_factor,
    pedal_points_cam,
    saddle_factor,
)
from monotrack.errors import InputError
from monotrack.model import ArticulatedModel

__all__ = ["DEFAULT_CADENCE_WINDOW_S", "DEFAULT_CRANK_LENGTH", "DEFAULT_CRANK_LENGTH_SIGMA",
           "BikeSolution", "CrankConfig", "add_bike_factors", "bike_solution", "cadence_rpm",
           "crank_angles", "scale_model", "write_bike_outputs"]

#: Default crank length (m): the commonest road crank (170 / 172.5 / 175 mm are printed on it).
DEFAULT_CRANK_LENGTH = 0.1725
#: Default uncertainty of the crank length when the user gives none (m): a 170-175 mm crank
#: taken for 172.5 mm is off by at most 2.5 mm.
DEFAULT_CRANK_LENGTH_SIGMA = 0.0025
#: The gauge prior on the crank frame's turn about its own axis (rad), and the sigma of its
#: two other rotations in that prior (rad: no information).
GAUGE_SIGMA = 0.1
GAUGE_FREE = 1e4
#: Window of the local quadratic fit whose slope is the cadence (s); None: one crank turn
#: centred on each frame (:func:`cadence_rpm`).
DEFAULT_CADENCE_WINDOW_S = None


def _pos(value, field_name: str, zero_ok: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"expected a number, got {value!r}", None, field_name) from None
    if not math.isfinite(v) or v < 0 or (v == 0 and not zero_ok):
        raise InputError(f"expected a {'non-negative' if zero_ok else 'positive'} number, got "
                         f"{value!r}", None, field_name)
    return v


@dataclass(frozen=True)
class CrankConfig:
    """What the bicycle adds to a batch smoothing.

    Attributes
    ----------
    crank_length : float
        Metres (printed on the crank; ``--crank-length`` takes millimetres).
    crank_length_sigma : float
        Its uncertainty, metres.
    pedal_sigma : float
        The spindle landmark off its circle / plane, metres (:data:`DEFAULT_PEDAL_SIGMA`).
    saddle : bool
        Add the saddle factor (models whose root is the pelvis).
    saddle_sigma : float
        The pelvis's sway about its saddle point, metres.
    sides : "auto" or tuple of {"right", "left"}
        The feet on the pedals that the images measure. ``"auto"``: every side whose foot part
        has point or limb matches on at least half the frames.
    up : tuple of float
        Camera-frame "up" whose projection on the crank plane is top dead centre (default
        ``(0, -1, 0)``: the image's up, a level camera).
    cadence_window_s : float or None
        None (default): the cadence over one crank turn centred on each frame; a number: the
        window of a local quadratic fit of the unwrapped angle, seconds (:func:`cadence_rpm`).
    pedal_offset : float or None
        The bike's mid-plane to the right pedal's centre, metres, when the user measured it
        (:func:`~monotrack.bike.midplane_factor`: the saddle in the mid-plane; needs the
        saddle). None: not used.
    pedal_offset_sigma : float
        Its uncertainty, metres (tracking frame).
    level_sigma : float or None
        The crank axis horizontal (perpendicular to ``up``) within this many radians
        (:func:`~monotrack.bike.level_factor`); None: not used.
    hips_sigma : float or None
        The hips' line along the crank axis within this many radians, every frame
        (:func:`~monotrack.bike.hips_factor`: the pelvis square on the saddle); None: not used.
    """

    crank_length: float = DEFAULT_CRANK_LENGTH
    crank_length_sigma: float = DEFAULT_CRANK_LENGTH_SIGMA
    pedal_sigma: float = DEFAULT_PEDAL_SIGMA
    saddle: bool = True
    saddle_sigma: float = DEFAULT_SADDLE_SIGMA
    sides: str | tuple = "auto"
    up: tuple = (0.0, -1.0, 0.0)
    cadence_window_s: float | None = DEFAULT_CADENCE_WINDOW_S
    pedal_offset: float | None = None
    pedal_offset_sigma: float = 0.01
    level_sigma: float | None = None
    hips_sigma: float | None = None

    def validate(self) -> CrankConfig:
        """Check every field (InputError naming it); returns self."""
        _pos(self.crank_length, "crank_length")
        _pos(self.crank_length_sigma, "crank_length_sigma", zero_ok=True)
        _pos(self.pedal_sigma, "pedal_sigma")
        _pos(self.saddle_sigma, "saddle_sigma")
        if self.cadence_window_s is not None:
            _pos(self.cadence_window_s, "cadence_window_s")
        if self.level_sigma is not None:
            _pos(self.level_sigma, "level_sigma")
        if self.hips_sigma is not None:
            _pos(self.hips_sigma, "hips_sigma")

        if self.pedal_offset is not None:
            _pos(self.pedal_offset, "pedal_offset")
            _pos(self.pedal_offset_sigma, "pedal_offset_sigma")
            if not self.saddle:
                raise InputError("the pedal offset places the saddle in the bike's mid-plane: "
                                 "it needs the saddle", None, "pedal_offset")
        if self.sides != "auto" and (not isinstance(self.sides, (tuple, list)) or not self.sides
                                     or any(s not in SIDES for s in self.sides)):
            raise InputError(f"expected 'auto' or sides among {list(SIDES)}, got "
                             f"{self.sides!r}", None, "sides")
        up = np.asarray(self.up, float)
        if up.shape != (3,) or not np.all(np.isfinite(up)) or np.linalg.norm(up) < 1e-9:
            raise InputError(f"expected a non-zero 3-vector, got {self.up!r}", None, "up")
        return self


def measured_sides(model: ArticulatedModel, matches_per_frame: list) -> tuple[str, ...]:
    """The sides whose foot part (the part of its ``pedal_spindle``) has point or limb matches
    on at least half of the frames; ``matches_per_frame``: per frame, (points, edges)."""
    out = []
    n = max(1, len(matches_per_frame))
    for side, sfx in SIDES.items():
        lm = model.landmarks.get("pedal_spindle" + sfx)
        if lm is None:
            continue
        seen = sum(1 for pts, edges in matches_per_frame
                   if any(m.part == lm.part for m in pts) or any(e.part == lm.part for e in edges))
        if seen >= 0.5 * n:
            out.append(side)
    return tuple(out)


def add_bike_factors(estimator, model: ArticulatedModel, frames: list[int], poses: list,
                     dofs: ArrayLike, config: CrankConfig, sides: tuple[str, ...]) -> dict:
    """Add the crank (and saddle) unknowns and factors to a batch estimator.

    Parameters
    ----------
    estimator : SequenceEstimator
        ``mode="batch"``, before ``finalize``.
    model : ArticulatedModel
    frames : list of int
        The frames to tie to the bicycle (their keys ``X(k)``, ``Q(k)``).
    poses, dofs
        The frames' initial ``cam_T_model`` and DOFs (n,) / (n, k): the circle fit's points.
    config : CrankConfig
    sides : tuple of str
        The feet on the pedals (:func:`measured_sides`).

    Returns
    -------
    dict
        The initial fit (bottom bracket, axis, radius, rms, left plane, saddle), for the log.

    Raises
    ------
    InputError
        A model without ``pedal_spindle`` landmarks (field ``landmarks``), no side, the saddle
        on a model whose root is not the pelvis (field ``root``), a degenerate fit.
    """
    from monotrack.solve.motion import Q, X

    config.validate()
    if not sides:
        raise InputError("no foot is measured on a pedal (no side's foot part has matches on "
                         "half the frames): nothing ties the body to the crank", None, "sides")
    _check_sides(model, sides)
    dofs = np.asarray(dofs, float).reshape(len(frames), model.n_dofs)
    pts = {s: pedal_points_cam(model, poses, dofs, s) for s in sides}
    fit = fit_crank_circle(pts, up=config.up)
    values = gtsam.Values()
    values.insert(BOTTOM_BRACKET, np.asarray(fit.bottom_bracket, float))
    values.insert(CRANK_FRAME, gtsam.Rot3(fit.cam_R_crank))
    values.insert(CRANK_RADIUS, np.array([fit.radius]))
    if len(sides) == 2:
        values.insert(LEFT_PLANE, np.array([fit.left_plane]))
    factors = [crank_factor(model, X(f), Q(f), sides, config.pedal_sigma) for f in frames]
    # the crank frame turned about its own axis changes no residual: a gauge, fixed by a prior
    # on that one rotation (the two others' sigmas are 1 km-like: no information)
    factors.append(gtsam.PriorFactorRot3(CRANK_FRAME, gtsam.Rot3(fit.cam_R_crank),
                                         gtsam.noiseModel.Diagonal.Sigmas(
                                             np.array([GAUGE_FREE, GAUGE_FREE, GAUGE_SIGMA]))))
    if config.level_sigma is not None:
        factors.append(level_factor(config.up, config.level_sigma))
    if config.hips_sigma is not None:
        factors += [hips_factor(model, X(f), config.hips_sigma) for f in frames]

    info = {"fit_bottom_bracket": fit.bottom_bracket.tolist(), "fit_axis": fit.axis.tolist(),
            "fit_radius": fit.radius, "fit_rms": fit.rms, "fit_left_plane": fit.left_plane}
    if config.saddle:
        origins = np.array([np.asarray(gtsam.Pose3(p.matrix() if isinstance(p, gtsam.Pose3)
                                                   else np.asarray(p)).translation())
                            for p in poses])
        S0 = np.median(origins, axis=0)
        factors += [saddle_factor(model, X(f), config.saddle_sigma) for f in frames]
        values.insert(SADDLE, S0)
        info["fit_saddle"] = S0.tolist()
        if config.pedal_offset is not None:
            factors.append(midplane_factor(config.pedal_offset, config.crank_length,
                                           config.pedal_offset_sigma))
    estimator.add_sequence_factors(factors, values)
    return info


@dataclass
class BikeSolution:
    """The bicycle's unknowns after the batch, in the tracking frame unless said.

    Attributes
    ----------
    bottom_bracket : ndarray, shape (3,)
        Camera frame, tracking-frame metres.
    cam_R_crank : ndarray, shape (3, 3)
        Columns x, y, z; z the crank axis.
    radius, radius_sigma : float
        The crank circle's radius and its marginal standard deviation, tracking-frame metres.
    left_plane : float or None
        The left pedal plane's offset along the axis (both sides only).
    saddle : ndarray, shape (3,), or None
    scale, scale_sigma : float
        ``s = L / r`` and its standard deviation.
    covariance : dict of str to list
        Joint covariance of the unknowns in the order of ``covariance_order`` (local coordinates:
        vectors additive, the crank frame's rotation on the right).
    covariance_order : list of (str, int)
        Name and dimension of each block.
    sides : tuple of str
    """

    bottom_bracket: np.ndarray
    cam_R_crank: np.ndarray
    radius: float
    radius_sigma: float
    left_plane: float | None
    saddle: np.ndarray | None
    scale: float
    scale_sigma: float
    covariance: np.ndarray
    covariance_order: list = field(default_factory=list)
    sides: tuple = ()


def bike_solution(estimator, config: CrankConfig, sides: tuple[str, ...]) -> BikeSolution:
    """Read the bicycle's unknowns, their joint covariance and the metric scale after the batch."""
    values = estimator.sequence_values()
    order = [("bottom_bracket", BOTTOM_BRACKET, 3), ("crank_frame", CRANK_FRAME, 3),
             ("radius", CRANK_RADIUS, 1)]
    if len(sides) == 2:
        order.append(("left_plane", LEFT_PLANE, 1))
    if config.saddle:
        order.append(("saddle", SADDLE, 3))
    cov = estimator.sequence_covariance([k for _, k, _ in order])
    r = float(values.atVector(CRANK_RADIUS)[0])
    i_r = sum(d for name, _, d in order[:2])
    r_sigma = float(math.sqrt(cov[i_r, i_r]))
    s, s_sigma = metric_scale(r, r_sigma, config.crank_length, config.crank_length_sigma)
    return BikeSolution(
        bottom_bracket=np.asarray(values.atVector(BOTTOM_BRACKET), float),
        cam_R_crank=values.atRot3(CRANK_FRAME).matrix(), radius=r, radius_sigma=r_sigma,
        left_plane=float(values.atVector(LEFT_PLANE)[0]) if len(sides) == 2 else None,
        saddle=np.asarray(values.atVector(SADDLE), float) if config.saddle else None,
        scale=s, scale_sigma=s_sigma, covariance=cov,
        covariance_order=[(name, d) for name, _, d in order], sides=tuple(sides))


def crank_angles(points_cam: ArrayLike, bottom_bracket: ArrayLike, axis: ArrayLike,
                 up: ArrayLike = (0.0, -1.0, 0.0), side: str = "right"
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The right crank's angle from top dead centre per frame, radians, unwrapped.

    Top dead centre is ``up`` projected on the crank plane; the angle is counted about the axis
    in the sense that makes it grow over the sequence (riders pedal forwards: the sense is
    measured, not assumed from the camera's side). A left pedal's angle is moved by π.

    Parameters
    ----------
    points_cam : array-like, shape (n, 3)
        One side's pedal points, camera frame.
    bottom_bracket : array-like, shape (3,)
    axis : array-like, shape (3,)
        The crank axis (any sign).
    up : array-like, shape (3,)
    side : {"right", "left"}

    Returns
    -------
    angle : ndarray, shape (n,)
        Radians, unwrapped, the first in [0, 2π).
    forward : ndarray, shape (3,)
        The camera-frame direction of the pedal a quarter turn after top dead centre.
    """
    P = np.asarray(points_cam, float).reshape(-1, 3)
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    u = np.asarray(up, float)
    u = u - (u @ a) * a
    if np.linalg.norm(u) < 1e-9:
        raise InputError("'up' is along the crank axis: no top dead centre", None, "up")
    u /= np.linalg.norm(u)
    f = np.cross(a, u)
    d = P - np.asarray(bottom_bracket, float)
    phi = np.unwrap(np.arctan2(d @ f, d @ u))
    if len(phi) > 1 and phi[-1] < phi[0]:  # turning the other way about a: count it forwards
        f, phi = -f, -phi
    if side == "left":
        phi = phi + np.pi
    phi = phi - 2 * np.pi * math.floor(phi[0] / (2 * np.pi)) if len(phi) else phi
    return phi, f


def cadence_rpm(angle: ArrayLike, dt: float, window_s: float | None = None) -> np.ndarray:
    """Cadence from an unwrapped crank angle, rpm.

    Default (``window_s=None``): **the time of the crank turn centred on each frame**,
    ``rpm = 60 / (t(φ_k + π) − t(φ_k − π))``, the two times interpolated on the measured
    angle.
    A tracked angle's error repeats with the pedal's phase (the leg's pose repeats); if
    ``φ_measured = g(φ)`` with ``g(φ + 2π) = g(φ) + 2π``, the two times are exactly one true
    turn apart, so such an error cancels; what is left is the turn's mean cadence against the
    frame's (a ramp's curvature). Within half a turn of the ends there is no centred turn:
    there, the slope at the frame of a quadratic fit over the first / last turn (less of the
    error cancels). With ``window_s``: the slope of a fixed-window quadratic fit instead
    (Savitzky-Golay, ``window_s`` seconds, odd, at least 5 frames; the ends fitted on the first
    / last window).

    Parameters
    ----------
    angle : array-like, shape (n,)
        Radians, unwrapped, growing, frames ``dt`` apart.
    dt : float
        Seconds.
    window_s : float, optional

    Raises
    ------
    InputError
        Fewer than 5 frames, or (one-turn mode) less than one turn.
    """
    phi = np.asarray(angle, float)
    n = phi.size
    if n < 5:
        raise InputError(f"expected at least 5 frames for a cadence, got {n}", None, "frames")
    if window_s is not None:
        from scipy.signal import savgol_filter

        w = max(5, int(round(window_s / dt)) | 1)
        w = min(w, n if n % 2 else n - 1)
        return savgol_filter(phi, w, 2, deriv=1, delta=dt, mode="interp") * 60.0 / (2 * np.pi)
    mono = np.maximum.accumulate(phi)  # interpolation needs a non-decreasing angle
    t = np.arange(n) * dt
    if mono[-1] - mono[0] < 2 * np.pi:
        raise InputError("less than one crank turn: no one-turn cadence (give a window)",
                         None, "frames")
    lo = np.clip(mono - np.pi, mono[0], mono[-1] - 2 * np.pi)
    centred = lo == mono - np.pi
    # the time of the turn centred on each frame, interpolated on the measured angle
    turn = np.interp(lo + 2 * np.pi, mono, t) - np.interp(lo, mono, t)
    out = 60.0 / turn
    a = np.searchsorted(mono, lo, side="left")
    b = np.searchsorted(mono, lo + 2 * np.pi, side="right")
    for k in np.flatnonzero(~centred):   # the ends: a quadratic over the first / last turn
        i = slice(a[k], max(b[k], a[k] + 3))
        out[k] = np.polynomial.polynomial.polyfit(t[i] - t[k], phi[i], 2)[1] * 60.0 / (2 * np.pi)
    return out


def scale_model(model: ArticulatedModel, scale: float) -> ArticulatedModel:
    """A copy of ``model`` scaled by ``scale`` about its origin: meshes, DOF centres, landmarks
    (translation DOFs' values are then metres of the scaled model)."""
    s = _pos(scale, "scale")
    out = copy.deepcopy(model)
    for part in out.parts.values():
        part.mesh.apply_scale(s)
        part.mesh_file = None
    for d in out.dofs:
        d.center = np.asarray(d.center, float) * s
    for lm in out.landmarks.values():
        lm.point = np.asarray(lm.point, float) * s
    return ArticulatedModel(out.name, [out.parts[n] for n in out.part_names], out.dofs,
                            list(out.landmarks.values()))


def write_bike_outputs(dest: Path, model: ArticulatedModel, res, fps: float,
                       sol: BikeSolution, config: CrankConfig, info: dict) -> dict:
    """``bike.json``, ``crank.csv``, ``poses_metric.csv`` and ``model_metric/`` in ``dest``.

    - ``bike.json``: the unknowns in the tracking frame and in metres (``× s``), their
      covariance, the scale and its sigma, the crank length used, the settings;
    - ``crank.csv``: ``frame,time,crank_angle_deg,cadence_rpm`` (the right crank from top dead
      centre, unwrapped; the smoothed spindle of the first side in ``sides``);
    - ``poses_metric.csv``: ``poses.csv`` with the translations ``tx, ty, tz`` and the linear
      velocities ``v_vx, v_vy, v_vz`` times ``s`` (metres); rotations and DOFs unchanged;
    - ``model_metric/model.json``: the model scaled by ``s`` (it and ``poses_metric.csv`` go
      together, as the tracked model and ``poses.csv`` do).

    Returns
    -------
    dict
        The figures written (for the command's summary).
    """
    from monotrack.io._outputs import atomic_write, write_text
    from monotrack.model import save_model

    s = sol.scale
    side = sol.sides[0]
    pts = pedal_points_cam(model, res.poses, res.dofs, side)
    phi, forward = crank_angles(pts, sol.bottom_bracket, sol.cam_R_crank[:, 2], config.up, side)
    window = config.cadence_window_s
    if window is None and np.ptp(phi) < 2 * np.pi:  # less than a turn: a fixed window
        window = 0.5
    rpm = cadence_rpm(phi, 1.0 / fps, window)
    with atomic_write(dest / "crank.csv", "w") as fh:
        fh.write("frame,time,crank_angle_deg,cadence_rpm\n")
        for f, a, c in zip(res.frames, phi, rpm):
            fh.write(f"{int(f)},{int(f) / fps!r},{math.degrees(a)!r},{float(c)!r}\n")
    # poses_metric.csv: the rows of poses.csv with the translations scaled
    lines = (dest / "poses.csv").read_text().splitlines()
    header = lines[0].split(",")
    idx = [header.index(c) for c in ("tx", "ty", "tz", "v_vx", "v_vy", "v_vz")]
    with atomic_write(dest / "poses_metric.csv", "w") as fh:
        fh.write(lines[0] + "\n")
        for line in lines[1:]:
            cells = line.split(",")
            for i in idx:
                cells[i] = repr(float(cells[i]) * s)
            fh.write(",".join(cells) + "\n")
    save_model(scale_model(model, s), dest / "model_metric")
    resid = np.concatenate([
        [np.hypot(*((p - sol.bottom_bracket) @ sol.cam_R_crank)[:2]) - sol.radius
         for p in pedal_points_cam(model, res.poses, res.dofs, sd)] for sd in sol.sides])
    meta = {
        "note": "tracking frame = the camera frame at the tracked model's size (poses.csv); "
                "metric = x scale (poses_metric.csv, model_metric/)",
        "crank_length_m": config.crank_length, "crank_length_sigma_m": config.crank_length_sigma,
        "scale": s, "scale_sigma": sol.scale_sigma,
        "radius_tracking_m": sol.radius, "radius_sigma_tracking_m": sol.radius_sigma,
        "bottom_bracket_tracking_m": sol.bottom_bracket.tolist(),
        "bottom_bracket_m": (s * sol.bottom_bracket).tolist(),
        "crank_axis_cam": sol.cam_R_crank[:, 2].tolist(),
        "cam_R_crank": sol.cam_R_crank.tolist(),
        "left_plane_tracking_m": sol.left_plane,
        "saddle_tracking_m": None if sol.saddle is None else sol.saddle.tolist(),
        "saddle_m": None if sol.saddle is None else (s * sol.saddle).tolist(),
        "covariance_order": [list(x) for x in sol.covariance_order],
        "covariance_tracking": sol.covariance.tolist(),
        "sides": list(sol.sides), "up_cam": list(config.up),
        "forward_cam": forward.tolist(),
        "cadence_method": "one centred turn" if window is None else f"{window} s quadratic",
        "pedal_off_circle_rms_tracking_m": float(np.sqrt(np.mean(resid ** 2))),
        "settings": {k: (list(v) if isinstance(v, tuple) else v)
                     for k, v in asdict(config).items()},
        "initial_fit": info,
        "crank_file": "crank.csv", "metric_poses": "poses_metric.csv",
        "metric_model": "model_metric/model.json",
    }
    write_text(dest / "bike.json", json.dumps(meta, indent=2) + "\n")
    return {"scale": s, "scale_sigma": sol.scale_sigma, "radius": sol.radius,
            "sides": list(sol.sides)}
