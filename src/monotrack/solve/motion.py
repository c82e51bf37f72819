"""Constant-velocity (white-noise-acceleration) motion factor on the factor graph.

docs/method.md §7. Each frame k has a root pose ``X(k)`` (gtsam.Pose3, camera <- model), the joint
DOFs ``Q(k)`` (a vector of length k_dofs, absent when there are no DOFs) and a velocity ``V(k)``
(``6 + k_dofs`` rates: the root's body twist in Pose3 local coordinates, rotation first, per
second, then the DOF rates). One factor per step links frame a to frame b (``dt`` seconds later):

.. math::

    e = [\\mathrm{Log}((X_a \\mathrm{Exp}(\\xi_a\\, dt))^{-1} X_b);\\;
         Q_b - Q_a - \\dot q_a\\, dt;\\; V_b - V_a],\\qquad
    \\Sigma = \\begin{bmatrix} dt^3/3 & dt^2/2 \\\\ dt^2/2 & dt \\end{bmatrix} \\otimes
              \\mathrm{diag}(\\sigma_a^2)

with ``V_a = (xi_a, qdot_a)``: the textbook discrete process noise of a continuous white-noise
acceleration of spectral density ``sigma_a**2`` per component, correlated between the
"position" and the "rate" halves (this correlation is what makes the graph equal a Kalman filter).
A vector-only variant (no Pose3; state ``Q, V`` of equal length) serves the linear toys; its vector
part is computed by the same code.
"""

from __future__ import annotations

from collections.abc import Sequence

import gtsam
import numpy as np
from numpy.typing import ArrayLike

from monotrack.errors import InputError

__all__ = [
    "Q",
    "V",
    "X",
    "constant_velocity_error",
    "frame_keys",
    "motion_factor",
    "process_noise_covariance",
    "propagate_state",
    "propagation_jacobian",
]


def X(k: int) -> int:
    """Key of the root pose of frame ``k``: ``gtsam.symbol('x', k)``."""
    return gtsam.symbol("x", k)


def Q(k: int) -> int:
    """Key of the joint DOFs of frame ``k``: ``gtsam.symbol('q', k)``."""
    return gtsam.symbol("q", k)


def V(k: int) -> int:
    """Key of the velocity (twist rates then DOF rates) of frame ``k``: ``gtsam.symbol('v', k)``."""
    return gtsam.symbol("v", k)


def frame_keys(k: int, n_dofs: int, with_pose: bool = True) -> list[int]:
    """The keys of frame ``k`` in state order: ``[X(k)]`` if ``with_pose``, ``[Q(k)]`` if
    ``n_dofs > 0``, then ``V(k)``."""
    keys = []
    if with_pose:
        keys.append(X(k))
    if n_dofs > 0:
        keys.append(Q(k))
    keys.append(V(k))
    return keys


def _rate_sigmas(accel_sigma: float | ArrayLike, n: int) -> np.ndarray:
    sig = np.asarray(accel_sigma, dtype=float)
    if sig.ndim == 0:
        sig = np.full(n, float(sig))
    if sig.shape != (n,):
        raise InputError(f"expected a scalar or {n} values, got shape {sig.shape}", field="accel_sigma")
    if not np.all(np.isfinite(sig)) or np.any(sig <= 0):
        raise InputError("expected finite, strictly positive values", field="accel_sigma")
    return sig


def process_noise_covariance(dt: float, accel_sigma: float | ArrayLike, n: int) -> np.ndarray:
    """Covariance of the motion factor's error: ``[[dt³/3, dt²/2], [dt²/2, dt]] ⊗ diag(σ²)``.

    Parameters
    ----------
    dt : float
        Time step (s), > 0.
    accel_sigma : float or array-like, shape (n,)
        Square root of the white-noise acceleration spectral density per rate component
        (rad·s^-3/2 or m·s^-3/2): the standard deviation of a rate's change over one second.
    n : int
        Number of rate components (6 + k_dofs, or k_dofs for the vector-only variant).

    Returns
    -------
    cov : ndarray, shape (2n, 2n)
        In the error's order: the n "position" components, then the n rate components.
    """
    if not np.isfinite(dt) or dt <= 0:
        raise InputError(f"expected a finite time step > 0, got {dt}", field="dt")
    q = _rate_sigmas(accel_sigma, n) ** 2
    block = np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])
    return np.kron(block, np.diag(q))


def propagate_state(pose: gtsam.Pose3 | None, dofs: np.ndarray, velocity: np.ndarray,
                    dt: float) -> tuple[gtsam.Pose3 | None, np.ndarray, np.ndarray]:
    """Constant-velocity prediction ``dt`` seconds ahead (the motion factor's zero-error point).

    Parameters
    ----------
    pose : gtsam.Pose3 or None
        ``cam_T_model`` (None for the vector-only variant).
    dofs : ndarray, shape (k,)
    velocity : ndarray, shape (6 + k,) or (k,) without pose
    dt : float
        Seconds.

    Returns
    -------
    pose, dofs, velocity
        ``pose · Exp(xi dt)``, ``dofs + qdot dt``, ``velocity`` unchanged.
    """
    p = 0 if pose is None else 6
    pose_next = None if pose is None else pose.compose(gtsam.Pose3.Expmap(velocity[:6] * dt))
    return pose_next, dofs + velocity[p:] * dt, velocity.copy()


def constant_velocity_error(dt: float, pose_a: gtsam.Pose3 | None, dofs_a: np.ndarray,
                            vel_a: np.ndarray, pose_b: gtsam.Pose3 | None, dofs_b: np.ndarray,
                            vel_b: np.ndarray, jacobians: bool = False):
    """Error of the constant-velocity factor from frame a to frame b, optionally its Jacobians.

    Parameters
    ----------
    dt : float
        Time from a to b (s).
    pose_a, pose_b : gtsam.Pose3 or None
        Root poses (both None for the vector-only variant).
    dofs_a, dofs_b : ndarray, shape (k,)
    vel_a, vel_b : ndarray, shape (n,)
        n = 6 + k with a pose, k without.
    jacobians : bool
        Also return the Jacobians.

    Returns
    -------
    error : ndarray, shape (2n,)
        ``[Log((X_a Exp(xi_a dt))^-1 X_b); Q_b - Q_a - qdot_a dt; V_b - V_a]``.
    H : list of ndarray, only if ``jacobians``
        ``[H_Xa (2n, 6), H_Qa (2n, k), H_Va (2n, n), H_Xb, H_Qb, H_Vb]`` with respect to the
        manifold local coordinates of each argument (Pose3: right perturbation, rotation first);
        the pose entries are None without a pose.
    """
    n = vel_a.shape[0]
    p = 0 if pose_a is None else 6
    k = n - p
    err = np.empty(2 * n)
    err[p:n] = dofs_b - dofs_a - vel_a[p:] * dt
    err[n:] = vel_b - vel_a
    if p:
        a = vel_a[:6] * dt
        pred = pose_a.compose(gtsam.Pose3.Expmap(a))
        delta = pred.between(pose_b)  # D = (X_a Exp(a))^-1 X_b
        e_x = gtsam.Pose3.Logmap(delta)
        err[:6] = e_x
    if not jacobians:
        return err
    H_qa = np.zeros((2 * n, k))
    H_qb = np.zeros((2 * n, k))
    H_va = np.zeros((2 * n, n))
    H_vb = np.zeros((2 * n, n))
    idx = np.arange(k)
    H_qa[p + idx, idx] = -1.0
    H_qb[p + idx, idx] = 1.0
    H_va[p + idx, p + idx] = -dt
    H_va[n + np.arange(n), np.arange(n)] = -1.0
    H_vb[n + np.arange(n), np.arange(n)] = 1.0
    H_xa = H_xb = None
    if p:
        jr_inv = gtsam.Pose3.LogmapDerivative(e_x)
        H_xa = np.zeros((2 * n, 6))
        H_xb = np.zeros((2 * n, 6))
        # X_a Exp(d) gives D' = Exp(-Ad(Exp(a)^-1) d) D  ->  de = -Jr^-1 Ad(X_b^-1 X_a) d
        H_xa[:6] = -jr_inv @ pose_b.between(pose_a).AdjointMap()
        H_xb[:6] = jr_inv
        # Exp(a + dt dxi) = Exp(a) Exp(Jr(a) dt dxi)  ->  de = -Jr^-1 Ad(D^-1) Jr(a) dt dxi
        H_va[:6, :6] = -(jr_inv @ delta.inverse().AdjointMap() @ gtsam.Pose3.ExpmapDerivative(a)) * dt
    return err, [H_xa, H_qa, H_va, H_xb, H_qb, H_vb]


def propagation_jacobian(pose: gtsam.Pose3 | None, velocity: np.ndarray, dt: float) -> np.ndarray:
    """State transition matrix F of the constant-velocity model at (pose, velocity).

    ``delta_b = F delta_a + w`` in local coordinates (state order ``[X, Q, V]``), obtained by
    eliminating the linearised motion factor at its zero-error point: ``F = -H_b^-1 H_a``.

    Returns
    -------
    F : ndarray, shape (2n, 2n)
    """
    n = velocity.shape[0]
    p = 0 if pose is None else 6
    dofs = np.zeros(n - p)
    pose_b, dofs_b, vel_b = propagate_state(pose, dofs, velocity, dt)
    _, H = constant_velocity_error(dt, pose, dofs, velocity, pose_b, dofs_b, vel_b, jacobians=True)
    H_a = np.hstack([h for h in H[:3] if h is not None])
    H_b = np.hstack([h for h in H[3:] if h is not None])
    return -np.linalg.solve(H_b, H_a)


def motion_factor(key_a: int | Sequence[int], key_b: int | Sequence[int], n_dofs: int, dt: float,
                  accel_sigma: float | ArrayLike, with_pose: bool = True,
                  noise_model: gtsam.noiseModel.Base | None = None) -> gtsam.CustomFactor:
    """The constant-velocity factor between frame a and frame b (``dt`` seconds later).

    Parameters
    ----------
    key_a, key_b : int or sequence of int
        Frame indices (the keys are then :func:`frame_keys`), or explicit key lists in the
        order ``[X, Q, V]`` (``X`` only with a pose, ``Q`` only if ``n_dofs > 0``).
    n_dofs : int
        Number of joint DOFs k (>= 0; >= 1 without a pose).
    dt : float
        Seconds from a to b, > 0.
    accel_sigma : float or array-like, shape (n,)
        See :func:`process_noise_covariance`; n = 6 + k with a pose, k without.
    with_pose : bool
        False for the vector-only variant (linear toys).
    noise_model : gtsam.noiseModel.Base, optional
        The Gaussian of :func:`process_noise_covariance` for these ``dt`` and ``accel_sigma``,
        if the caller already built it (inner loops); not checked.

    Returns
    -------
    factor : gtsam.CustomFactor
        Error and analytic Jacobians of :func:`constant_velocity_error`, Gaussian noise model
        with the correlated covariance of :func:`process_noise_covariance`.
    """
    if n_dofs < 0 or (not with_pose and n_dofs < 1):
        raise InputError(f"expected n_dofs >= {0 if with_pose else 1}, got {n_dofs}", field="n_dofs")
    n = n_dofs + (6 if with_pose else 0)
    keys_a = frame_keys(key_a, n_dofs, with_pose) if np.isscalar(key_a) else list(key_a)
    keys_b = frame_keys(key_b, n_dofs, with_pose) if np.isscalar(key_b) else list(key_b)
    n_keys = len(frame_keys(0, n_dofs, with_pose))
    if len(keys_a) != n_keys or len(keys_b) != n_keys:
        raise InputError(f"expected {n_keys} keys per frame", field="keys")
    noise = noise_model
    if noise is None:
        noise = gtsam.noiseModel.Gaussian.Covariance(process_noise_covariance(dt, accel_sigma, n))
    dt = float(dt)
    has_q = n_dofs > 0
    empty = np.zeros(0)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
        keys = this.keys()
        i = 0
        states = []
        for _ in range(2):
            pose = None
            if with_pose:
                pose = values.atPose3(keys[i])
                i += 1
            dofs = empty
            if has_q:
                dofs = values.atVector(keys[i])
                i += 1
            states += [pose, dofs, values.atVector(keys[i])]
            i += 1
        if H is None:
            return constant_velocity_error(dt, *states)
        err, blocks = constant_velocity_error(dt, *states, jacobians=True)
        j = 0
        for side in (blocks[:3], blocks[3:]):
            h_x, h_q, h_v = side
            if with_pose:
                H[j] = h_x
                j += 1
            if has_q:
                H[j] = h_q
                j += 1
            H[j] = h_v
            j += 1
        return err

    return gtsam.CustomFactor(noise, keys_a + keys_b, error)
