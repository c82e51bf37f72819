"""The whole energy analysis of a pose sequence, with uncertainty from the pose covariances.

Uncertainty is propagated by sampling (seeded): each frame's pose is perturbed independently as
``cam_T_model · Exp(δ_pose)``, ``dofs + δ_dofs`` with ``δ ~ N(0, Σ_k)`` (``covariance.npy``:
Pose3 local coordinates at the estimate, rotation first, then DOFs), and the full pipeline
(filter, differentiate, energies, work over the nominal cycles) is re-run per sample. The
per-frame marginals ignore correlations between frames: for a smoother, whose errors are
strongly correlated in time, the spread of differentiated velocities is then an over-estimate
(conservative bands). When the velocities come from the smoother's columns, those are kept for
every sample (their covariance is not in ``covariance.npy``): the bands then reflect the pose
uncertainty only.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from monotrack.biomech._energy import (
    CrankCycles,
    Energies,
    SegmentStates,
    check_gravity,
    crank_cycles,
    mechanical_work,
    segment_energies,
    segment_states,
    work_per_cycle,
)
from monotrack.biomech._inertia import model_limbs
from monotrack.biomech._motion import ChainMotion, chain_motion
from monotrack.errors import InputError

__all__ = ["EnergyAnalysis", "analyse_energy", "energy_columns", "sample_poses"]

WORK_KEYS = ("w_n", "w_w", "w_wb", "w_internal", "p_n", "p_w", "p_wb", "p_internal")


@dataclass
class EnergyAnalysis:
    """Result of :func:`analyse_energy`.

    Attributes
    ----------
    motion : ChainMotion
    states : SegmentStates
    energies : Energies
    cycles : CrankCycles or None
        None when the model has no cycle landmark.
    work : list of dict
        Per complete cycle (see :func:`work_per_cycle`).
    whole : dict
        Work over the whole sequence (``w_*``) and the mean powers (``p_*``, W).
    columns : dict of str to ndarray, shape (n,)
        Per-frame energies, see :func:`energy_columns`.
    columns_sd : dict of str to ndarray, shape (n,) or None
        Sample standard deviations of ``columns``.
    work_sd : list of dict or None
        Sample standard deviations of the work rows' ``w_*`` and ``p_*``.
    n_samples : int
    """

    motion: ChainMotion
    states: SegmentStates
    energies: Energies
    cycles: CrankCycles | None
    work: list[dict]
    whole: dict
    columns: dict
    columns_sd: dict | None = None
    work_sd: list[dict] | None = None
    n_samples: int = 0


def energy_columns(energies: Energies) -> dict[str, np.ndarray]:
    """Per-frame energy columns (J): ``<part>_pe, <part>_ke_t, <part>_ke_r, <part>_e`` for each
    segment, then ``pe``, ``ke``, ``total``, ``ke_external``, ``ke_internal``."""
    cols: dict[str, np.ndarray] = {}
    for j, p in enumerate(energies.parts):
        cols[f"{p}_pe"] = energies.potential[:, j]
        cols[f"{p}_ke_t"] = energies.translational[:, j]
        cols[f"{p}_ke_r"] = energies.rotational[:, j]
        cols[f"{p}_e"] = energies.segment_total[:, j]
    cols["pe"] = energies.potential.sum(axis=1)
    cols["ke"] = energies.kinetic
    cols["total"] = energies.total
    cols["ke_external"] = energies.external
    cols["ke_internal"] = energies.internal
    return cols


def sample_poses(cam_T_model: np.ndarray, dofs: np.ndarray, covariance: np.ndarray,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """One draw of the poses from their per-frame Gaussian marginals.

    Parameters
    ----------
    cam_T_model : ndarray, shape (n, 4, 4)
    dofs : ndarray, shape (n, k)
    covariance : ndarray, shape (n, 6 + k, 6 + k)
        Pose3 local coordinates (rotation first), then DOFs.
    rng : numpy.random.Generator

    Returns
    -------
    cam_T_model : ndarray, shape (n, 4, 4)
    dofs : ndarray, shape (n, k)
    """
    n, d = covariance.shape[:2]
    w, V = np.linalg.eigh(0.5 * (covariance + np.transpose(covariance, (0, 2, 1))))
    L = V * np.sqrt(np.clip(w, 0.0, None))[:, None, :]
    delta = np.einsum("nij,nj->ni", L, rng.standard_normal((n, d)))
    T = np.array(cam_T_model, dtype=float)
    q = np.array(dofs, dtype=float) + delta[:, 6:]
    for i in range(n):
        if np.all(np.isfinite(T[i])):
            T[i] = T[i] @ gtsam.Pose3.Expmap(delta[i, :6]).matrix()
    return T, q


def _check_covariance(covariance, table) -> np.ndarray:
    """The covariances checked (NaN only for lost frames, :func:`monotrack.io.read_covariance`);
    the lost frames' set to zero (no perturbation: they have no pose)."""
    from monotrack.io._covariance import check_covariance

    C = check_covariance(covariance, table, field="covariance")
    n = len(C)
    ok = np.all(np.isfinite(C.reshape(n, -1)), axis=1)
    return np.where(ok[:, None, None], C, 0.0)


def analyse_energy(table, model, inertias: dict, *, gravity_cam=(0.0, 1.0, 0.0),
                   velocity: str = "auto", cutoff_hz: float | None = 8.0,
                   reference: str = "segments", body_mass: float | None = None,
                   cycle_landmark: str | None = "auto",
                   limbs: list[list[str]] | str | None = "auto",
                   covariance: np.ndarray | None = None, n_samples: int = 100,
                   seed: int = 0) -> EnergyAnalysis:
    """Energies per frame, work per crank cycle and, with covariances, their spread.

    Parameters
    ----------
    table : monotrack.io.PoseTable
    model : ArticulatedModel
    inertias : dict of str to SegmentInertia
    gravity_cam : array-like, shape (3,)
        Gravity direction in the camera frame.
    velocity : {"auto", "graph", "differentiate"}
    cutoff_hz : float or None
        Butterworth cutoff when differentiating.
    reference : {"segments", "body"}
        Centre of mass for König's split (see :func:`segment_energies`).
    body_mass : float, optional
    cycle_landmark : str or None
        Landmark whose circular path defines the crank cycles; ``"auto"``: the leg's
        ``ankle_center``, else a lower body's right pedal spindle (``pedal_spindle_r``: a true
        circle), else ``ankle_center_r``. None or absent from the model: no cycles.
    limbs : list of list of str, "auto" or None
        Groups of segments that exchange internal energy (:func:`mechanical_work`);
        ``"auto"``: one per leg of a lower body (:func:`~monotrack.biomech.model_limbs`), one
        for the single leg; None: all segments one group.
    covariance : ndarray, shape (n, 6 + k, 6 + k), optional
        One matrix per row of ``table``; non-finite only for lost frames (no pose), which are
        not perturbed.
    n_samples : int
    seed : int

    Returns
    -------
    EnergyAnalysis

    Raises
    ------
    InputError
        Field ``covariance`` (frame named) for a wrong shape or a non-finite covariance of a
        frame that has a pose; the option fields (``cutoff``, ``samples`` …) for bad options.
    """
    gravity_cam = check_gravity(gravity_cam)
    if len(table) < 2:
        raise InputError(f"{len(table)} frame(s): energies and work need a sequence (at least "
                         "2 frames; crank cycles at least 5)", None, "frame")
    motion = chain_motion(table, model, velocity=velocity, cutoff_hz=cutoff_hz)
    states = segment_states(model, motion, inertias)
    energies = segment_energies(states, motion.time, gravity_cam=gravity_cam,
                                reference=reference, body_mass=body_mass)
    if isinstance(limbs, str) and limbs == "auto":
        limbs = model_limbs(model, inertias)
    if isinstance(cycle_landmark, str) and cycle_landmark == "auto":
        cycle_landmark = next((n for n in ("ankle_center", "pedal_spindle_r", "ankle_center_r")
                               if n in model.landmarks), None)
    cycles = None
    if cycle_landmark is not None and cycle_landmark in model.landmarks:
        lm = model.landmarks[cycle_landmark]
        idx = np.array([model.part_index(lm.part)])
        path = np.stack([model.points_cam(model.kinematics(motion.cam_T_model[i],
                                                           motion.dofs[i]), idx,
                                          lm.point[None, :])[0] for i in range(len(motion))])
        cycles = crank_cycles(path, gravity_cam)
    work = work_per_cycle(energies, cycles, limbs) if cycles is not None else []
    whole = mechanical_work(energies, limbs=limbs)
    duration = float(motion.time[-1] - motion.time[0])
    whole.update({"p" + k[1:]: v / duration for k, v in list(whole.items())})
    whole["duration"] = duration
    result = EnergyAnalysis(motion, states, energies, cycles, work, whole,
                            energy_columns(energies))
    if covariance is None or int(n_samples) == 0:
        return result
    if int(n_samples) < 2:
        raise InputError(f"need at least 2 samples for a spread, got {n_samples!r}", None,
                         "samples")
    C = _check_covariance(covariance, table)
    rng = np.random.default_rng(seed)
    T0 = np.stack([table.pose(i).matrix() if np.all(np.isfinite(table.rvec[i])) and
                   np.all(np.isfinite(table.tvec[i])) else np.full((4, 4), np.nan)
                   for i in range(len(table))])
    col_samples = {k: [] for k in result.columns}
    work_samples = []
    for _ in range(int(n_samples)):
        Ts, qs = sample_poses(T0, table.dofs, C, rng)
        m_s = chain_motion(table, model, velocity=velocity, cutoff_hz=cutoff_hz,
                           cam_T_model=Ts, dofs=qs)
        st = segment_states(model, m_s, inertias)
        en = segment_energies(st, m_s.time, gravity_cam=gravity_cam, datum=energies.datum,
                              reference=reference, body_mass=body_mass)
        for k, v in energy_columns(en).items():
            col_samples[k].append(v)
        rows = work_per_cycle(en, cycles, limbs) if cycles is not None else []
        work_samples.append([[r[k] for k in WORK_KEYS] for r in rows])
    result.columns_sd = {k: np.std(np.stack(v), axis=0, ddof=1) for k, v in col_samples.items()}
    if result.work:
        W = np.array(work_samples)  # (S, c, 8)
        sd = np.std(W, axis=0, ddof=1)
        result.work_sd = [dict(zip(WORK_KEYS, row)) for row in sd]
    else:
        result.work_sd = []
    result.n_samples = int(n_samples)
    return result
