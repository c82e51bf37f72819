"""Sequence estimation on the factor graph: filtering, fixed-lag smoothing and batch smoothing.

The tracker drives :class:`SequenceEstimator` frame by frame. It hands over, for each frame k,
the measurement factors on ``X(k)`` / ``Q(k)`` (made however it likes) and an initial guess; the
estimator adds the constant-velocity motion factor (:mod:`monotrack.solve.motion`) and returns

- ``predict(k)``: the prediction for frame k from frames < k (it centres the tracker's searches),
- ``estimate(k)``: the filtered estimate of frame k from frames <= k, right after ``add_frame(k)``,
- ``results()``: per-frame pose, DOFs, velocity, joint covariance and status, filtered
  (``mode="filter"``), lag-smoothed (``"fixed-lag"``) or smoothed over the whole sequence
  (``"batch"``).

Machinery (docs/motion.md says why):

- the filter is recursive marginalisation done in closed form on the graph: the motion factor
  linearised at the previous posterior gives the predicted Gaussian (``F P F^T + Sigma``); it
  becomes a ``gtsam.LinearContainerFactor`` prior on frame k's keys, the measurement factors are
  added and Levenberg-Marquardt + ``gtsam.Marginals`` over frame k's keys give the posterior;
  it runs in every mode since online predictions are needed in every mode;
- fixed-lag: ``gtsam.IncrementalFixedLagSmoother`` (iSAM2, default) or
  ``gtsam.BatchFixedLagSmoother`` (LM on the window), GTSAM's own marginalisation, frame indices
  as timestamps (one per frame for all its keys); joint covariances from iSAM2's Bayes tree, or
  ``gtsam.Marginals`` on the batch smoother's factors (it has no ``marginalCovariance``); a
  frame's result is its value when it leaves the window, ``x_{j | j + lag}``;
- batch: all the same factors in one graph, LM initialised with the filtered estimates, then
  ``gtsam.Marginals``; variables shared by every frame
  (:meth:`SequenceEstimator.add_sequence_factors`: the bicycle of :mod:`monotrack.bike`) join
  the graph, and the covariances are then the exact block inverse of the frames'
  block-tridiagonal information bordered by them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import gtsam
import numpy as np
from numpy.typing import ArrayLike

from monotrack.errors import InputError
from monotrack.solve.motion import (
    Q,
    V,
    X,
    frame_keys,
    motion_factor,
    process_noise_covariance,
    propagate_state,
    propagation_jacobian,
)
from monotrack.transforms import as_pose3

__all__ = [
    "DEFAULT_PRIOR_SIGMA",
    "MODES",
    "SMOOTHERS",
    "FrameState",
    "SequenceEstimator",
    "SequenceResult",
]

#: Estimation modes.
MODES = ("filter", "fixed-lag", "batch")

#: iSAM2 relinearisation threshold of the incremental fixed-lag back-end (on every component of
#: the local coordinates: rad, m, rad/s, m/s). The filter hands the smoother converged values,
#: so the window moves little; 0.05 keeps the same accuracy as 1e-3 on the leg benchmark
#: (docs/motion.md) at a third of the cost.
RELINEARIZE_THRESHOLD = 0.05

#: Fixed-lag back-ends: ``gtsam.IncrementalFixedLagSmoother`` (iSAM2) or ``gtsam.BatchFixedLagSmoother``.
SMOOTHERS = ("incremental", "batch")

#: Standard deviation (rad, m, rad/s, m/s) of the diffuse prior put on the first frame, centred on
#: its initial guess, when no ``prior`` is given.
DEFAULT_PRIOR_SIGMA = 10.0


class FrameState(NamedTuple):
    """One frame's state and its covariance.

    Attributes
    ----------
    pose : gtsam.Pose3 or None
        ``cam_T_model`` of the root part (None for a vector-only estimator).
    dofs : ndarray, shape (k,)
        Joint DOFs (rad or m).
    velocity : ndarray, shape (6 + k,) or (k,) without pose
        Root body twist (Pose3 local coordinates per second, rotation first) then DOF rates.
    covariance : ndarray, shape (d, d)
        Joint covariance in the order ``[pose (6), dofs (k), velocity (6 + k)]``, d = 12 + 2k
        (2k without pose), in the local coordinates at this state (Pose3: right perturbation).
    """

    pose: gtsam.Pose3 | None
    dofs: np.ndarray
    velocity: np.ndarray
    covariance: np.ndarray


@dataclass(frozen=True)
class SequenceResult:
    """Per-frame estimates of a sequence.

    Attributes
    ----------
    frames : ndarray of int, shape (m,)
    poses : list of gtsam.Pose3 or None, length m
    dofs : ndarray, shape (m, k)
    velocities : ndarray, shape (m, n)
    covariances : ndarray, shape (m, d, d)
        Order ``[pose, dofs, velocity]`` as in :class:`FrameState`.
    status : list of str, length m
        ``"measured"`` (the frame had measurement factors) or ``"predicted"`` (motion only).
    mode : str
        ``"filter"``, ``"fixed-lag"`` or ``"batch"``.
    """

    frames: np.ndarray
    poses: list
    dofs: np.ndarray
    velocities: np.ndarray
    covariances: np.ndarray
    status: list
    mode: str

    def state(self, i: int) -> FrameState:
        """The i-th frame (by position, not frame number) as a :class:`FrameState`."""
        return FrameState(self.poses[i], self.dofs[i], self.velocities[i], self.covariances[i])


def _isam2_params() -> gtsam.ISAM2Params:
    """iSAM2 settings of the fixed-lag smoothers: exact back-substitution (the default wildfire
    threshold 1e-3 leaves deltas unpropagated); check at every update, relinearise the variables
    whose delta exceeds RELINEARIZE_THRESHOLD."""
    isam = gtsam.ISAM2Params()
    isam.setOptimizationParams(gtsam.ISAM2GaussNewtonParams(0.0))
    isam.setRelinearizeThreshold(RELINEARIZE_THRESHOLD)
    isam.relinearizeSkip = 1
    return isam


def _gaussian_prior_factor(keys: list[int], dims: list[int], state: FrameState) -> gtsam.LinearContainerFactor:
    """A joint Gaussian on ``keys`` centred on ``state`` with ``state.covariance``.

    A whitened JacobianFactor ``R delta`` (``R^T R = P^-1``) in a LinearContainerFactor linearised
    at the state: its error at x is ``|R localCoordinates(state, x)|^2 / 2``.
    """
    cov = state.covariance
    L = np.linalg.cholesky(0.5 * (cov + cov.T))
    R = np.linalg.solve(L, np.eye(cov.shape[0]))  # lower triangular, R^T R = P^-1
    d = cov.shape[0]
    blocks = np.split(R, np.cumsum(dims)[:-1], axis=1)
    model = gtsam.noiseModel.Unit.Create(d)
    args = []
    for key, block in zip(keys, blocks):
        args += [key, block]
    jf = gtsam.JacobianFactor(*args, np.zeros(d), model)
    return gtsam.LinearContainerFactor(jf, _state_values(keys, state))


def _state_values(keys: list[int], state: FrameState) -> gtsam.Values:
    values = gtsam.Values()
    _insert_state(values, keys, state)
    return values


def _insert_state(values: gtsam.Values, keys: list[int], state: FrameState) -> None:
    i = 0
    if state.pose is not None:
        values.insert(keys[0], state.pose)
        i = 1
    if state.dofs.shape[0] > 0:
        values.insert(keys[i], np.asarray(state.dofs, dtype=float))
        i += 1
    if state.velocity is not None:  # (pose, DOFs) alone: a prior without the velocity
        values.insert(keys[i], np.asarray(state.velocity, dtype=float))


class SequenceEstimator:
    """Filter / fixed-lag / batch estimation of a body's root pose, DOFs and velocities.

    Parameters
    ----------
    n_dofs : int
        Number of joint DOFs k (>= 0; >= 1 when ``with_pose`` is False).
    dt : float
        Frame period (s); frame k is at time ``k * dt``.
    accel_sigma : float or array-like, shape (6 + k,) or (k,) without pose
        Square root of the white-noise acceleration spectral density per rate component
        (rad·s^-3/2, m·s^-3/2): the standard deviation of a rate's change over one second.
    mode : {"filter", "fixed-lag", "batch"}
    lag : int, optional
        Fixed-lag window, in frames (required for, and only for, ``"fixed-lag"``): a frame's
        result uses the frames up to ``lag`` frames after it.
    prior : FrameState, optional
        Gaussian prior on the first frame added (mean and covariance). Default: centred on the
        first frame's initial guess (velocity zero), standard deviation :data:`DEFAULT_PRIOR_SIGMA`.
    with_pose : bool
        False for a vector-only state (DOFs and their rates; linear toys).
    optimizer_params : gtsam.LevenbergMarquardtParams, optional
        For the per-frame update, the batch, and the ``"batch"`` fixed-lag back-end.
    smoother : {"incremental", "batch"}
        Fixed-lag back-end: ``gtsam.IncrementalFixedLagSmoother`` (iSAM2: relinearises only what
        moved; the default, fast) or ``gtsam.BatchFixedLagSmoother`` (LM over the whole window at
        every frame; slower, converges fully on nonlinear factors).

    Raises
    ------
    InputError
        On an unknown mode, a missing / unexpected lag, or malformed numbers.
    """

    def __init__(self, n_dofs: int, dt: float, accel_sigma: float | ArrayLike, mode: str = "filter",
                 lag: int | None = None, prior: FrameState | None = None, with_pose: bool = True,
                 optimizer_params: gtsam.LevenbergMarquardtParams | None = None,
                 smoother: str = "incremental"):
        if mode not in MODES:
            raise InputError(f"expected one of {', '.join(MODES)}, got {mode!r}", field="mode")
        if isinstance(n_dofs, bool) or not isinstance(n_dofs, (int, np.integer)) or n_dofs < (0 if with_pose else 1):
            raise InputError(f"expected an integer >= {0 if with_pose else 1}, got {n_dofs!r}", field="n_dofs")
        if mode == "fixed-lag":
            if lag is None or isinstance(lag, bool) or not isinstance(lag, (int, np.integer)) or lag < 0:
                raise InputError(f"expected an integer number of frames >= 0, got {lag!r}", field="lag")
        elif lag is not None:
            raise InputError(f"a lag is only used with mode 'fixed-lag', got mode {mode!r}", field="lag")
        if smoother not in SMOOTHERS:
            raise InputError(f"expected one of {', '.join(SMOOTHERS)}, got {smoother!r}", field="smoother")
        self.n_dofs = int(n_dofs)
        self.with_pose = bool(with_pose)
        self.n_rates = self.n_dofs + (6 if with_pose else 0)
        self.dim = (6 if with_pose else 0) + self.n_dofs + self.n_rates
        process_noise_covariance(dt, accel_sigma, self.n_rates)  # validates dt and accel_sigma
        self.dt = float(dt)
        self.accel_sigma = np.broadcast_to(np.asarray(accel_sigma, dtype=float), (self.n_rates,)).copy()
        self.mode = mode
        self.lag = None if lag is None else int(lag)
        self._dims = ([6] if with_pose else []) + ([self.n_dofs] if self.n_dofs else []) + [self.n_rates]
        self._prior = None if prior is None else self._check_state(prior, "prior", need_cov=True)
        if optimizer_params is None:
            optimizer_params = gtsam.LevenbergMarquardtParams()
            optimizer_params.setMaxIterations(50)
            optimizer_params.setRelativeErrorTol(1e-6)
            optimizer_params.setAbsoluteErrorTol(1e-9)
        self._lm_params = optimizer_params
        self._frames: list[int] = []
        self._filtered: dict[int, FrameState] = {}
        self._status: dict[int, str] = {}
        self._prediction: tuple[int, FrameState] | None = None
        self._smoothed: dict[int, FrameState] = {}
        self._finalized = False
        self._noise: dict[int, tuple[np.ndarray, gtsam.noiseModel.Base]] = {}
        self._sequence_keys: list[int] = []
        if mode == "batch":
            self._graph = gtsam.NonlinearFactorGraph()
            self._values = gtsam.Values()
        elif mode == "fixed-lag":
            if smoother == "batch":
                self._smoother = gtsam.BatchFixedLagSmoother(float(self.lag), self._lm_params)
            else:
                self._smoother = gtsam.IncrementalFixedLagSmoother(float(self.lag),
                                                                   _isam2_params())
            self.smoother = smoother
            self._window: list[int] = []

    # ----------------------------------------------------------------------------------- checks
    def keys(self, k: int) -> list[int]:
        """Keys of frame k in state order (``X(k)``, ``Q(k)`` if k_dofs > 0, ``V(k)``)."""
        return frame_keys(k, self.n_dofs, self.with_pose)

    def _check_state(self, state, field: str, need_cov: bool) -> FrameState:
        if not isinstance(state, tuple) or len(state) not in (2, 3, 4):
            raise InputError("expected a tuple (pose, dofs[, velocity[, covariance]])", field=field)
        pose = state[0]
        if self.with_pose:
            try:
                pose = as_pose3(pose)
            except (ValueError, TypeError) as exc:
                raise InputError(f"expected a gtsam.Pose3 or a 4x4 matrix: {exc}", field=f"{field}.pose") from None
        elif pose is not None:
            raise InputError("expected None for a vector-only estimator", field=f"{field}.pose")
        dofs = np.asarray(state[1], dtype=float).reshape(-1) if state[1] is not None else np.zeros(0)
        if dofs.shape != (self.n_dofs,) or not np.all(np.isfinite(dofs)):
            raise InputError(f"expected {self.n_dofs} finite values, got shape {dofs.shape}", field=f"{field}.dofs")
        vel = None
        if len(state) >= 3 and state[2] is not None:
            vel = np.asarray(state[2], dtype=float).reshape(-1)
            if vel.shape != (self.n_rates,) or not np.all(np.isfinite(vel)):
                raise InputError(f"expected {self.n_rates} finite values, got shape {vel.shape}",
                                 field=f"{field}.velocity")
        cov = None
        if len(state) == 4 and state[3] is not None:
            cov = np.asarray(state[3], dtype=float)
            if cov.shape != (self.dim, self.dim) or not np.all(np.isfinite(cov)):
                raise InputError(f"expected a finite ({self.dim}, {self.dim}) matrix, got shape {cov.shape}",
                                 field=f"{field}.covariance")
            if np.abs(cov - cov.T).max() > 1e-9 * max(1.0, np.abs(cov).max()) or np.linalg.eigvalsh(cov).min() <= 0:
                raise InputError("expected a symmetric positive-definite matrix", field=f"{field}.covariance")
        if need_cov and (vel is None or cov is None):
            raise InputError("expected (pose, dofs, velocity, covariance)", field=field)
        return FrameState(pose, dofs, vel, cov)

    def _check_factors(self, k: int, factors) -> list:
        if factors is None:
            return []
        if isinstance(factors, gtsam.NonlinearFactorGraph):
            factors = [factors.at(i) for i in range(factors.size()) if factors.exists(i)]
        allowed = set(self.keys(k))
        out = []
        for i, f in enumerate(factors):
            if not isinstance(f, gtsam.NonlinearFactor):
                raise InputError(f"expected a gtsam.NonlinearFactor, got {type(f).__name__}",
                                 field=f"measurement_factors[{i}]")
            bad = [gtsam.DefaultKeyFormatter(key) for key in f.keys() if key not in allowed]
            if bad:
                raise InputError(f"frame {k}: expected factors on this frame's keys only, got {', '.join(bad)}",
                                 field=f"measurement_factors[{i}]")
            out.append(f)
        return out

    # ------------------------------------------------------------------------------ prediction
    def _process_noise(self, steps: int) -> tuple[np.ndarray, gtsam.noiseModel.Base]:
        if steps not in self._noise:
            cov = process_noise_covariance(steps * self.dt, self.accel_sigma, self.n_rates)
            self._noise[steps] = (cov, gtsam.noiseModel.Gaussian.Covariance(cov))
        return self._noise[steps]

    def _propagate(self, state: FrameState, steps: int) -> FrameState:
        dt = steps * self.dt
        pose, dofs, vel = propagate_state(state.pose, state.dofs, state.velocity, dt)
        F = propagation_jacobian(state.pose, state.velocity, dt)
        cov = F @ state.covariance @ F.T + self._process_noise(steps)[0]
        return FrameState(pose, dofs, vel, 0.5 * (cov + cov.T))

    def predict(self, k: int) -> FrameState:
        """Prediction for frame k from the frames before it (filter posterior of the last frame
        pushed through the constant-velocity model; the prior for the first frame).

        Parameters
        ----------
        k : int
            A frame after the last one added.

        Returns
        -------
        FrameState
            Mean and covariance ``F P F^T + Sigma`` (the graph's motion factor eliminated at the
            previous posterior).
        """
        k = int(k)
        if self._prediction is not None and self._prediction[0] == k:
            return self._prediction[1]
        if not self._frames:
            if self._prior is None:
                raise InputError("no frame added and no prior given: nothing to predict from", field="k")
            pred = self._prior
        else:
            last = self._frames[-1]
            if k <= last:
                raise InputError(f"expected a frame after the last one added ({last}), got {k}", field="k")
            pred = self._propagate(self._filtered[last], k - last)
        self._prediction = (k, pred)
        return pred

    # ------------------------------------------------------------------------------ add a frame
    def add_frame(self, k: int, measurement_factors: Sequence | None = None, initial_guess=None) -> FrameState:
        """Add frame k: its measurement factors and initial guess; run the filter step.

        Parameters
        ----------
        k : int
            Frame index, greater than the previous one (gaps allowed: the motion factor then
            spans ``(k - k_prev) * dt``).
        measurement_factors : sequence of gtsam.NonlinearFactor or gtsam.NonlinearFactorGraph
            Factors on this frame's keys only (``X(k)``, ``Q(k)``, possibly ``V(k)``); empty or
            None for a frame without measurements (prediction only, status ``"predicted"``).
        initial_guess : tuple (pose, dofs[, velocity]), optional
            Where to start the frame's optimisation. Default: the prediction.

        Returns
        -------
        FrameState
            The filtered estimate of frame k (frames <= k).
        """
        return self.add_frame_first_accepted(k, [(measurement_factors, initial_guess)])[0]

    def add_frame_first_accepted(self, k: int, candidates: Sequence, accept=None
                                 ) -> tuple[FrameState, int | None]:
        """Add frame k with the first of several measurement sets whose estimate is accepted.

        Each candidate ``(factors, initial_guess)`` is solved as :meth:`add_frame` would (the
        prediction plus those factors); the first whose filtered estimate ``accept(state)``
        returns True for is kept. When none is accepted the frame is added without a
        measurement (the prediction, status ``"predicted"``).

        Parameters
        ----------
        k : int
        candidates : sequence of (factors, initial_guess)
            As :meth:`add_frame`'s arguments, in order of preference.
        accept : callable, optional
            ``accept(FrameState) -> bool``; None accepts every estimate.

        Returns
        -------
        state : FrameState
        index : int or None
            The accepted candidate, or None.
        """
        if self._finalized:
            raise InputError("the sequence is finalized: no frame can be added", field="k")
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
            raise InputError(f"expected an integer frame index, got {k!r}", field="k")
        k = int(k)
        if self._frames and k <= self._frames[-1]:
            raise InputError(f"expected frames in increasing order, got {k} after {self._frames[-1]}", field="k")
        checked = []
        for factors_in, guess_in in candidates:
            checked.append((self._check_factors(k, factors_in),
                            None if guess_in is None else self._check_state(tuple(guess_in), "initial_guess", False)))
        keys = self.keys(k)

        first = not self._frames
        if first and self._prior is None:
            guess = next((g for _, g in checked if g is not None), None)
            start = guess if guess is not None else FrameState(gtsam.Pose3() if self.with_pose else None,
                                                              np.zeros(self.n_dofs), None, None)
            vel = start.velocity if start.velocity is not None else np.zeros(self.n_rates)
            self._prior = FrameState(start.pose, start.dofs, vel, DEFAULT_PRIOR_SIGMA**2 * np.eye(self.dim))
        pred = self.predict(k)
        prior_factor = _gaussian_prior_factor(keys, self._dims, pred)

        post, status, factors, chosen = pred, "predicted", [], None
        for i, (cand, guess) in enumerate(checked):
            if not cand:
                continue
            graph = gtsam.NonlinearFactorGraph()
            graph.push_back(prior_factor)
            for f in cand:
                graph.push_back(f)
            init = FrameState(pred.pose if guess is None else guess.pose,
                              pred.dofs if guess is None else guess.dofs,
                              pred.velocity if guess is None or guess.velocity is None else guess.velocity, None)
            values = _state_values(keys, init)
            result = gtsam.LevenbergMarquardtOptimizer(graph, values, self._lm_params).optimize()
            cov = _joint_covariance(gtsam.Marginals(graph, result), keys, self._dims)
            state = self._read_state(result, k, cov)
            if accept is None or accept(state):
                post, status, factors, chosen = state, "measured", cand, i
                break

        if self.mode != "filter":  # the same factors go to the smoother / the batch graph
            new = gtsam.NonlinearFactorGraph()
            if first:
                new.push_back(prior_factor)  # the prior itself (pred is the prior at the first frame)
            else:
                last = self._frames[-1]
                new.push_back(motion_factor(last, k, self.n_dofs, (k - last) * self.dt, self.accel_sigma,
                                            self.with_pose, noise_model=self._process_noise(k - last)[1]))
            for f in factors:
                new.push_back(f)
            if self.mode == "batch":
                self._graph.push_back(new)
                _insert_state(self._values, keys, post)
            else:
                self._fixed_lag_update(k, new, post)

        self._frames.append(k)
        self._filtered[k] = post
        self._status[k] = status
        self._prediction = None
        return post, chosen

    def restore(self, k: int, state: FrameState, status: str = "measured") -> None:
        """Resume a filter from a saved posterior: frame k becomes the last frame added.

        Only for ``mode="filter"`` (the smoothing modes keep a graph that is not restored; a
        resumed sequence is smoothed afterwards from its stored matches). The next
        :meth:`predict` / :meth:`add_frame` continue exactly as if frames <= k had been added.
        """
        if self.mode != "filter":
            raise InputError("only a filter can be restored", field="mode")
        state = self._check_state(tuple(state), "state", need_cov=True)
        self._frames.append(int(k))
        self._filtered[int(k)] = state
        self._status[int(k)] = status
        self._prediction = None

    def _read_state(self, values: gtsam.Values, k: int, cov: np.ndarray) -> FrameState:
        pose = values.atPose3(X(k)) if self.with_pose else None
        dofs = values.atVector(Q(k)) if self.n_dofs else np.zeros(0)
        return FrameState(pose, np.asarray(dofs, dtype=float), np.asarray(values.atVector(V(k)), dtype=float), cov)

    # -------------------------------------------------------------------------------- fixed lag
    def _smoother_marginals(self) -> tuple[gtsam.Marginals, gtsam.Values]:
        # BatchFixedLagSmoother has no marginalCovariance, and IncrementalFixedLagSmoother's is per
        # key: Marginals on the smoother's factors (nulls left by removed factors skipped) at its
        # current estimate give the joint covariance of a frame.
        graph = gtsam.NonlinearFactorGraph()
        factors = self._smoother.getFactors()
        for i in range(factors.size()):
            if factors.exists(i):
                graph.push_back(factors.at(i))
        estimate = self._smoother.calculateEstimate()
        return gtsam.Marginals(graph, estimate), estimate

    def _record_window(self, frames: list[int]) -> None:
        if not frames:
            return
        if self.smoother == "incremental":
            # the iSAM2 Bayes tree already holds the window's linearisation: its joint marginals
            # cost no relinearisation of the (Python) measurement factors
            marginals, estimate = self._smoother.getISAM2(), self._smoother.calculateEstimate()
        else:
            marginals, estimate = self._smoother_marginals()
        for j in frames:
            cov = _joint_covariance(marginals, self.keys(j), self._dims)
            self._smoothed[j] = self._read_state(estimate, j, cov)

    def _fixed_lag_update(self, k: int, new: gtsam.NonlinearFactorGraph, post: FrameState) -> None:
        # Frames with timestamp < k - lag are marginalised by this update: record them first,
        # as x_{j | frames before k}. All three keys of a frame share its timestamp so that a
        # frame leaves the window whole (no key left behind without its factors).
        leaving = [j for j in self._window if j < k - self.lag]
        self._record_window(leaving)
        values = gtsam.Values()
        keys = self.keys(k)
        _insert_state(values, keys, post)
        stamps = {key: float(k) for key in keys}
        self._smoother.update(new, values, stamps)
        self._window = [j for j in self._window if j not in leaving] + [k]

    # ----------------------------------------------------------------------------------- output
    def estimate(self, k: int) -> FrameState:
        """Filtered estimate of frame k (frames <= k), available right after ``add_frame(k)``."""
        k = int(k)
        if k not in self._filtered:
            raise InputError(f"frame {k} was not added", field="k")
        return self._filtered[k]

    def status(self, k: int) -> str:
        """``"measured"`` or ``"predicted"`` (frame k had no measurement factor)."""
        self.estimate(k)
        return self._status[int(k)]

    def finalize(self) -> None:
        """End of the sequence: batch-optimise (``"batch"``) or flush the window (``"fixed-lag"``).

        Idempotent; no frame can be added afterwards.
        """
        if self._finalized:
            return
        self._finalized = True
        if not self._frames or self.mode == "filter":
            return
        if self.mode == "fixed-lag":
            self._record_window(self._window)
            return
        missing = sorted({key for i in range(self._graph.size()) if self._graph.exists(i)
                          for key in self._graph.at(i).keys() if not self._values.exists(key)})
        if missing:
            raise InputError("sequence factors on keys that are neither a frame's nor a "
                             "sequence variable: "
                             + ", ".join(gtsam.DefaultKeyFormatter(k) for k in missing),
                             field="sequence_factors")
        result = gtsam.LevenbergMarquardtOptimizer(self._graph, self._values, self._lm_params).optimize()
        self._result = result
        if self._sequence_keys:
            # variables shared by every frame: GTSAM's Cholesky of the whole graph meets them
            # last, after the frames' near-null directions (a lower body's unmeasured far leg)
            # have been eliminated, and calls the system indeterminate; the exact block
            # inverse (frames block-tridiagonal, then the few shared variables) does not
            from monotrack.track._landmarks import frame_covariances

            zero = result.zeroVectors()
            covs, self._sequence_cov = frame_covariances(
                self._graph, result, self._frames, self.n_dofs, [],
                [(key, zero.at(key).size) for key in self._sequence_keys], self.with_pose)
            for j, cov in zip(self._frames, covs):
                self._smoothed[j] = self._read_state(result, j, cov)
            return
        marginals = gtsam.Marginals(self._graph, result)
        for j in self._frames:
            cov = _joint_covariance(marginals, self.keys(j), self._dims)
            self._smoothed[j] = self._read_state(result, j, cov)

    # -------------------------------------------------------------------- sequence variables
    def add_sequence_factors(self, factors: Sequence, values: gtsam.Values | None = None) -> None:
        """Add sequence-level variables and factors to the batch graph (``mode="batch"`` only).

        Variables shared by all frames (a bottom bracket, a saddle point, a crank radius:
        :mod:`monotrack.bike`) enter the one batch graph beside the frames' keys: ``values``
        holds their initial guesses, ``factors`` may use them and any frame's keys (the keys
        of frames added later too: everything is checked at :meth:`finalize`). Call before
        :meth:`finalize`; after it, :meth:`sequence_values` and :meth:`sequence_covariance`
        give their estimates and joint covariance.

        Parameters
        ----------
        factors : sequence of gtsam.NonlinearFactor or gtsam.NonlinearFactorGraph
        values : gtsam.Values, optional
            Initial guesses of the new variables (none of them a frame's key).

        Raises
        ------
        InputError
            In a mode other than batch (field ``mode``), after :meth:`finalize`, on a factor
            that is not a ``gtsam.NonlinearFactor`` or a value whose key is already used.
        """
        if self.mode != "batch":
            raise InputError(f"sequence variables need mode 'batch' (one graph over the whole "
                             f"sequence), got {self.mode!r}", field="mode")
        if self._finalized:
            raise InputError("the sequence is finalized: no factor can be added",
                             field="sequence_factors")
        checked = _check_sequence_factors(factors)
        if values is not None:
            if not isinstance(values, gtsam.Values):
                raise InputError(f"expected a gtsam.Values, got {type(values).__name__}",
                                 field="sequence_values")
            for key in values.keys():
                if self._values.exists(key):
                    raise InputError(f"key {gtsam.DefaultKeyFormatter(key)} is already in the "
                                     "graph", field="sequence_values")
            self._values.insert(values)
            self._sequence_keys += list(values.keys())
        for f in checked:
            self._graph.push_back(f)

    def sequence_values(self) -> gtsam.Values:
        """The batch estimates of the sequence variables (:meth:`add_sequence_factors`);
        calls :meth:`finalize`."""
        self._need_sequence()
        return _subset(self._result, self._sequence_keys)

    def sequence_covariance(self, keys: Sequence[int]) -> np.ndarray:
        """Joint covariance of sequence variables, in the order of ``keys`` (each in its local
        coordinates at the estimate; Rot3: right perturbation); calls :meth:`finalize`."""
        self._need_sequence()
        keys = list(keys)
        unknown = [gtsam.DefaultKeyFormatter(k) for k in keys if k not in self._sequence_keys]
        if unknown:
            raise InputError(f"not a sequence variable: {', '.join(unknown)}", field="keys")
        return _covariance_block(self._sequence_cov, self._result, self._sequence_keys, keys)

    def _need_sequence(self) -> None:
        if self.mode != "batch":
            raise InputError(f"sequence variables need mode 'batch', got {self.mode!r}",
                             field="mode")
        self.finalize()
        if not self._sequence_keys:
            raise InputError("no sequence variable was added", field="sequence_values")

    def results(self) -> SequenceResult:
        """Per-frame results: filtered (``"filter"``) or smoothed (calls :meth:`finalize`)."""
        if self.mode == "filter":
            states = self._filtered
        else:
            self.finalize()
            states = self._smoothed
        frames = list(self._frames)
        m = len(frames)
        return SequenceResult(
            frames=np.asarray(frames, dtype=int),
            poses=[states[j].pose for j in frames],
            dofs=np.array([states[j].dofs for j in frames]).reshape(m, self.n_dofs),
            velocities=np.array([states[j].velocity for j in frames]).reshape(m, self.n_rates),
            covariances=np.array([states[j].covariance for j in frames]).reshape(m, self.dim, self.dim),
            status=[self._status[j] for j in frames],
            mode=self.mode,
        )


def _check_sequence_factors(factors) -> list:
    """The factors of :meth:`SequenceEstimator.add_sequence_factors` as a list, each checked."""
    if isinstance(factors, gtsam.NonlinearFactorGraph):
        factors = [factors.at(i) for i in range(factors.size()) if factors.exists(i)]
    checked = []
    for i, f in enumerate(factors):
        if not isinstance(f, gtsam.NonlinearFactor):
            raise InputError(f"expected a gtsam.NonlinearFactor, got {type(f).__name__}",
                             field=f"sequence_factors[{i}]")
        checked.append(f)
    return checked


def _covariance_block(cov: np.ndarray, values: gtsam.Values, all_keys: list[int],
                      keys: Sequence[int]) -> np.ndarray:
    """The rows and columns of ``keys`` (in that order) of ``cov``, the joint covariance of
    ``all_keys`` in their order, each key as wide as its local coordinates in ``values``."""
    zero = values.zeroVectors()
    offsets = np.cumsum([0] + [zero.at(k).size for k in all_keys])
    idx = np.concatenate([np.arange(offsets[all_keys.index(k)], offsets[all_keys.index(k) + 1])
                          for k in keys])
    return cov[np.ix_(idx, idx)].copy()


def _subset(values: gtsam.Values, keys: Sequence[int]) -> gtsam.Values:
    """The values of ``keys`` (a copy)."""
    wanted = set(keys)
    out = gtsam.Values(values)
    for key in list(out.keys()):
        if key not in wanted:
            out.erase(key)
    return out


def _joint_covariance(marginals: gtsam.Marginals | gtsam.ISAM2, keys: list[int], dims: list[int]) -> np.ndarray:
    """Joint covariance of ``keys`` in the given order (JointMarginal.fullMatrix sorts keys)."""
    joint = marginals.jointMarginalCovariance(keys)
    offsets = np.concatenate([[0], np.cumsum(dims)])
    cov = np.empty((offsets[-1], offsets[-1]))
    for a, ka in enumerate(keys):
        for b, kb in enumerate(keys):
            cov[offsets[a]:offsets[a + 1], offsets[b]:offsets[b + 1]] = joint.at(ka, kb)
    return 0.5 * (cov + cov.T)
