"""Single-image localisation (paper section 5) on a GTSAM factor graph.

:func:`localize` builds one frame's graph (the interpretation-plane factor of
:func:`frame_factors`, optional DOF priors), optimises it with GTSAM's Levenberg-Marquardt, and
returns the pose, the DOFs, their covariance (``gtsam.Marginals``) and per-observation residuals.

Outer loop (at most ``max_outer`` passes): after the LM solve the residual covariances, which
depend on where the model points are (depth, position along an edge), are re-linearised at the
solution, and with a robust loss the per-observation weights are recomputed (iteratively
reweighted least squares, IRLS: ``w_o = rho'(|e_o|) / |e_o|`` on the whitened 2-vector ``e_o``
of observation o, GTSAM's ``noiseModel.mEstimator`` weights, vectorised). Then the Gauss-Newton
step of the re-weighted problem is computed (in NumPy from the factor's analytic Jacobian and the
prior rows: what ``graph.linearize(values).optimize()`` gives, without GTSAM's per-call
overhead; GTSAM linearises once more at the solution for ``Marginals``); the loop stops when the step is negligible
(``δᵀ Σ⁻¹ δ < CONVERGED_STEP2``) and the noise / weights changed by less than ``outer_rtol``.
Otherwise the step is taken if it is within a standard deviation and lowers the cost (one
Gauss-Newton iteration, much cheaper than a new LM run), else LM runs again. Since that test,
not LM's, decides convergence, the first LM pass stops at a loose relative decrease
(``LM_FIRST_RTOL``: it only has to reach the Gauss-Newton basin; this saves LM's last,
confirming iteration); later passes, and a single pass (``max_outer=1``), use ``LM_RTOL``.
IRLS rather than ``noiseModel.Robust`` because the latter applies the loss to the norm of a
whole factor's error, and one factor holds the whole frame.
"""

from __future__ import annotations

import functools
import math
import weakref
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import gtsam
import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg.lapack import dpotrf as _dpotrf
from scipy.linalg.lapack import dpotrs as _dpotrs
from scipy.linalg.lapack import dtrtri as _dtrtri

from monotrack.camera import Camera
from monotrack.errors import InputError
from monotrack.model import ArticulatedModel
from monotrack.solve._factors import FrameResiduals, _check_sigma, make_frame_factor
from monotrack.solve._observations import EdgeMatch, PointMatch, pack_matches
from monotrack.solve._parameterization import (
    paper_parameters,
    paper_parameters_jacobian,
    rvec_tvec_jacobian,
)
from monotrack.transforms import as_pose3

__all__ = ["Localization", "UnderconstrainedError", "dof_prior_factors", "localize"]

POSE_KEY = gtsam.symbol("x", 0)
DOFS_KEY = gtsam.symbol("q", 0)
#: Rank test at the start: singular values of the column-normalised whitened Jacobian below
#: this fraction of the largest count as zero.
RANK_RTOL = 1e-7
#: ``converged`` requires the Gauss-Newton step left at the solution to satisfy
#: ``δᵀ Σ⁻¹ δ < CONVERGED_STEP2`` (about 3 % of a standard deviation).
CONVERGED_STEP2 = 1e-3
#: With a robust loss, ``converged`` also requires at least this fraction of the observations
#: to keep a weight of 1/2 or more: when most of the data disagree with the solution, the fit
#: is past an M-estimator's breakdown (a coherent group of outliers, the other leg's edges, has
#: pulled it) and its covariance, computed from the weighted few, is not to be believed.
MIN_INLIER_FRACTION = 0.5
POSE_PARAMETER_NAMES = ("rot_x", "rot_y", "rot_z", "trans_x", "trans_y", "trans_z")

#: Default robust thresholds, in units of the whitened norm of an observation's 2 residuals.
#: Huber / Cauchy: sqrt of the 95 % quantile of chi-square(2); Tukey: the usual 4.685.
ROBUST_THRESHOLDS = {"huber": 2.4477, "cauchy": 2.4477, "tukey": 4.685}
_M_ESTIMATORS = {"huber": gtsam.noiseModel.mEstimator.Huber,
                 "cauchy": gtsam.noiseModel.mEstimator.Cauchy,
                 "tukey": gtsam.noiseModel.mEstimator.Tukey}
#: LM relative error tolerances: the first pass (see localize), later passes.
LM_FIRST_RTOL = 1e-1
LM_RTOL = 1e-5


def _huber_weights(e: np.ndarray, k: float) -> np.ndarray:
    return k / np.maximum(e, k)


def _cauchy_weights(e: np.ndarray, k: float) -> np.ndarray:
    return k * k / (k * k + e * e)


def _tukey_weights(e: np.ndarray, k: float) -> np.ndarray:
    return np.where(e <= k, (1.0 - (e / k) ** 2) ** 2, 0.0)


#: ``w(|e|, threshold)``, vectorised ``gtsam.noiseModel.mEstimator.<loss>.weight`` (tested equal).
_WEIGHTS = {"huber": _huber_weights, "cauchy": _cauchy_weights, "tukey": _tukey_weights}


@functools.lru_cache(maxsize=16)
def _lm_params(max_iterations: int, rtol: float, has_dofs: bool = True
               ) -> gtsam.LevenbergMarquardtParams:
    """LM parameters (cached: never modified; the optimiser copies them).

    Sequential Cholesky on the fixed ordering (pose, DOFs): the graph has one or two variables,
    so GTSAM's multifrontal machinery and COLAMD ordering are pure overhead there.
    """
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(int(max_iterations))
    params.setRelativeErrorTol(rtol)
    params.setAbsoluteErrorTol(1e-12)
    params.setLinearSolverType("SEQUENTIAL_CHOLESKY")
    ordering = gtsam.Ordering()
    ordering.push_back(POSE_KEY)
    if has_dofs:
        ordering.push_back(DOFS_KEY)
    params.setOrdering(ordering)
    return params


def _values(pose: gtsam.Pose3, q: np.ndarray) -> gtsam.Values:
    values = gtsam.Values()
    values.insert(POSE_KEY, pose)
    if len(q):
        values.insert(DOFS_KEY, q)
    return values


class UnderconstrainedError(InputError):
    """The observations (and priors) do not determine all 6 + k unknowns."""


@dataclass
class Localization:
    """The result of :func:`localize`.

    Attributes
    ----------
    cam_T_model : gtsam.Pose3
        Pose of the root part (model frame → camera frame).
    dofs : ndarray, shape (k,)
        In ``dof_names`` order, radians / metres.
    covariance : ndarray, shape (6 + k, 6 + k)
        In gtsam.Pose3 local coordinates at ``cam_T_model`` (rotation then translation, right
        perturbation), then the DOFs. First order, from the pixel noise only.
    iterations : int
        Levenberg-Marquardt iterations plus Gauss-Newton refinement steps, over all passes.
    cost : float
        ``0.5 Σ w_o |e_o|²`` over the whitened residuals (plus priors) at the solution.
    converged : bool
        True when the Gauss-Newton step left at the solution (with the noise re-linearised
        there) is small against the uncertainty, ``δᵀ covariance⁻¹ δ < CONVERGED_STEP2``
        (1e-3, about 3 % of a standard deviation), no pass hit the iteration cap, and — with a
        robust loss — at least :data:`MIN_INLIER_FRACTION` of the observations kept a weight
        of 1/2 or more (:attr:`inlier_fraction`).
    point_residuals_m, edge_residuals_m : ndarray, shape (n_points, 2), (n_edges, 2)
        Signed distances to the interpretation planes, metres (point: horizontal then vertical
        line's plane; edge: end a then end b).
    point_residuals_px : ndarray, shape (n_points, 2)
        (property, computed on first access) Reprojection error ``project(P_c) − pixel``
        (u, v), pixels.
    edge_residuals_px : ndarray, shape (n_edges, 2)
        (property) Signed distance of each projected model endpoint to the image line, in
        undistorted pixels, positive where ``cross(b − a, e − a) > 0``.
    weights : ndarray, shape (n_points + n_edges,)
        The final IRLS weights (ones without a robust loss).
    outer_iterations : int
    dof_names : list of str
    inlier_fraction : float
        Fraction of the observations whose final weight is 1/2 or more (1 without a robust
        loss).
    """

    cam_T_model: gtsam.Pose3
    dofs: np.ndarray
    covariance: np.ndarray
    iterations: int
    cost: float
    converged: bool
    point_residuals_m: np.ndarray
    edge_residuals_m: np.ndarray
    weights: np.ndarray
    outer_iterations: int = 1
    dof_names: list[str] = field(default_factory=list)
    inlier_fraction: float = 1.0
    _pixel_data: tuple | None = field(default=None, repr=False, compare=False)
    _pixel_cache: tuple | None = field(default=None, repr=False, compare=False)

    def _pixels(self) -> tuple[np.ndarray, np.ndarray]:
        if self._pixel_cache is None:
            camera, res, T, q = self._pixel_data
            self._pixel_cache = _pixel_residuals(camera, res, res.points_cam(T, q))
        return self._pixel_cache

    @property
    def point_residuals_px(self) -> np.ndarray:
        """Reprojection error ``project(P_c) − pixel`` (u, v) per point match, (n_points, 2)."""
        return self._pixels()[0]

    @property
    def edge_residuals_px(self) -> np.ndarray:
        """Signed distance of each projected model endpoint to the image line, (n_edges, 2)."""
        return self._pixels()[1]

    @property
    def parameter_names(self) -> list[str]:
        """Names of the covariance's rows: the 6 pose coordinates, then the DOFs."""
        return list(POSE_PARAMETER_NAMES) + list(self.dof_names)

    def paper_parameters(self) -> np.ndarray:
        """The paper's ``(alpha, beta, gamma, u, v, w, a…)``, shape (6 + k,).

        ``R = Rz(gamma) Ry(beta) Rx(alpha)``; see :mod:`monotrack.solve._parameterization`.
        """
        return paper_parameters(self.cam_T_model, self.dofs)

    def covariance_paper(self) -> np.ndarray:
        """The covariance of :meth:`paper_parameters`, shape (6 + k, 6 + k)."""
        J = paper_parameters_jacobian(self.cam_T_model, len(self.dofs))
        return J @ self.covariance @ J.T

    def covariance_rvec_tvec(self) -> np.ndarray:
        """The covariance of (OpenCV rotation vector, translation, DOFs), shape (6 + k, 6 + k)."""
        J = rvec_tvec_jacobian(self.cam_T_model, len(self.dofs))
        return J @ self.covariance @ J.T


# ---------------------------------------------------------------------- priors
_LIMIT_PRIORS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _resolve_priors(model: ArticulatedModel, priors) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(indices, means, sigmas) of the DOF priors."""
    if priors is None:
        return np.zeros(0, int), np.zeros(0), np.zeros(0)
    if isinstance(priors, str) and priors == "limits":
        # per model (models are not modified after construction); the tracker's every frame
        cached = _LIMIT_PRIORS.get(model)
        if cached is None:
            cached = _LIMIT_PRIORS[model] = _resolve_priors_uncached(model, priors)
        return cached
    return _resolve_priors_uncached(model, priors)


def _resolve_priors_uncached(model: ArticulatedModel, priors
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    limits = model.dof_limits
    if isinstance(priors, str):
        if priors != "limits":
            raise InputError(f"expected None, 'limits' or a mapping of DOF names, got {priors!r}",
                             None, "priors")
        priors = {name: "limits" for name, lim in zip(model.dof_names, limits)
                  if np.all(np.isfinite(lim))}
    if not isinstance(priors, Mapping):
        raise InputError(f"expected None, 'limits' or a mapping of DOF names, got {priors!r}",
                         None, "priors")
    idx, means, sigmas = [], [], []
    for name, spec in priors.items():
        if name not in model.dof_names:
            raise InputError(f"unknown DOF {name!r}; the model has {model.dof_names}", None,
                             f"priors[{name!r}]")
        i = model.dof_index(name)
        if isinstance(spec, str) and spec == "limits":
            lo, hi = limits[i]
            if not (np.isfinite(lo) and np.isfinite(hi)):
                raise InputError("this DOF has no limits", None, f"priors[{name!r}]")
            mean, sigma = 0.5 * (lo + hi), 0.5 * (hi - lo)
        else:
            try:
                mean, sigma = (float(x) for x in spec)
            except (TypeError, ValueError):
                raise InputError(f"expected 'limits' or (mean, sigma), got {spec!r}", None,
                                 f"priors[{name!r}]") from None
        if not (np.isfinite(mean) and np.isfinite(sigma) and sigma > 0):
            raise InputError(f"expected a finite mean and a positive sigma, got {spec!r}", None,
                             f"priors[{name!r}]")
        idx.append(i)
        means.append(mean)
        sigmas.append(sigma)
    return np.array(idx, int), np.array(means), np.array(sigmas)


class _DofPriorError:
    def __init__(self, key: int, k: int, idx: np.ndarray, means: np.ndarray, sigmas: np.ndarray):
        self.key = key
        self.idx = idx
        self.means = means
        self.inv_sigmas = 1.0 / sigmas
        self.H = np.zeros((len(idx), k))
        self.H[np.arange(len(idx)), idx] = self.inv_sigmas

    def __call__(self, this, values, jacobians):
        q = values.atVector(self.key)
        if jacobians is not None:
            jacobians[0] = self.H
        return (q[self.idx] - self.means) * self.inv_sigmas


class _DofLimitError:
    def __init__(self, key: int, k: int, idx: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                 sigma: float):
        self.key, self.k, self.idx = key, k, idx
        self.lower, self.upper, self.inv = lower, upper, 1.0 / sigma

    def __call__(self, this, values, jacobians):
        q = values.atVector(self.key)[self.idx]
        below, above = q < self.lower, q > self.upper
        e = (np.where(below, q - self.lower, 0.0) + np.where(above, q - self.upper, 0.0)) * self.inv
        if jacobians is not None:
            H = np.zeros((len(self.idx), self.k))
            on = below | above
            H[np.flatnonzero(on), self.idx[on]] = self.inv
            jacobians[0] = H
        return e


def dof_limit_factors(model: ArticulatedModel, dofs_key: int, names=None,
                      sigma: float = np.radians(1.0)) -> list[gtsam.NonlinearFactor]:
    """One-sided priors holding DOFs inside their limits, as one factor on ``dofs_key``.

    Zero (no information) inside the limits; outside, the excess over the limit divided by
    ``sigma``. It keeps a DOF the images do not see (a leg behind the other) in its range
    without pulling a measured one towards the middle of it, as :func:`dof_prior_factors`'s
    ``"limits"`` does.

    Parameters
    ----------
    model : ArticulatedModel
    dofs_key : int
    names : iterable of str, optional
        The DOFs (default every DOF with finite limits; those without are skipped).
    sigma : float
        Radians (metres for a translation DOF).

    Returns
    -------
    factors : list of gtsam.NonlinearFactor
        Empty when no DOF has finite limits.
    """
    if not (np.isfinite(sigma) and sigma > 0):
        raise InputError(f"expected a positive sigma, got {sigma!r}", None, "sigma")
    names = model.dof_names if names is None else list(names)
    idx = np.array([model.dof_index(n) for n in names
                    if np.all(np.isfinite(model.dof_limits[model.dof_index(n)]))], dtype=int)
    if len(idx) == 0:
        return []
    lim = np.asarray(model.dof_limits, float)[idx]
    return [gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(len(idx)), [dofs_key],
                               _DofLimitError(dofs_key, model.n_dofs, idx, lim[:, 0], lim[:, 1],
                                              float(sigma)))]


def dof_prior_factors(model: ArticulatedModel, dofs_key: int,
                      priors: str | Mapping | None) -> list[gtsam.NonlinearFactor]:
    """Gaussian priors on some DOFs, as one factor on ``dofs_key``.

    Parameters
    ----------
    model : ArticulatedModel
    dofs_key : int
    priors : None, "limits" or mapping
        ``"limits"``: every DOF with finite limits gets mean = the middle of its range and
        sigma = half its width (a soft bound). A mapping ``{dof_name: (mean, sigma) or
        "limits"}`` chooses per DOF.

    Returns
    -------
    factors : list of gtsam.NonlinearFactor
        Empty when there is no prior.
    """
    idx, means, sigmas = _resolve_priors(model, priors)
    if len(idx) == 0:
        return []
    return [_prior_factor(dofs_key, model.n_dofs, idx, means, sigmas)]


def _prior_factor(key: int, k: int, idx: np.ndarray, means: np.ndarray,
                  sigmas: np.ndarray) -> gtsam.CustomFactor:
    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(len(idx)), [key],
                              _DofPriorError(key, k, idx, means, sigmas))


class _NormalPrior:
    """The DOF priors' terms of the Gauss-Newton system (the prior factor's rows, unit noise):
    ``e_p = (q[idx] − means) / sigmas``, ``H_p = diag(1 / sigmas)`` on columns ``6 + idx``."""

    def __init__(self, k: int, idx: np.ndarray, means: np.ndarray, sigmas: np.ndarray):
        self.cols = 6 + idx
        self.means = means
        self.inv_sigmas = 1.0 / sigmas
        self.inv_sigmas2 = self.inv_sigmas ** 2
        self.active = k > 0 and len(idx) > 0

    def cost(self, q: np.ndarray) -> float:
        """``0.5 |e_p|²``."""
        if not self.active:
            return 0.0
        ep = (q[self.cols - 6] - self.means) * self.inv_sigmas
        return 0.5 * float(ep @ ep)

    def add_hessian(self, A: np.ndarray) -> np.ndarray:
        """``A + H_pᵀ H_p`` (in place; the names of a mapping are unique)."""
        if self.active:
            A[self.cols, self.cols] += self.inv_sigmas2
        return A

    def add_gradient(self, g: np.ndarray, q: np.ndarray) -> np.ndarray:
        """``g + H_pᵀ e_p`` (in place)."""
        if self.active:
            g[self.cols] += (q[self.cols - 6] - self.means) * self.inv_sigmas2
        return g


def _gauss_newton_step(e: np.ndarray, H: np.ndarray, prior: _NormalPrior, q: np.ndarray
                       ) -> tuple[np.ndarray, float, float]:
    """The Gauss-Newton step of the whitened factors plus the priors, from their Jacobian.

    What ``graph.linearize(values).optimize()`` gives (tests/test_localize.py checks), without
    GTSAM's per-call machinery: Cholesky of ``HᵀH`` (+ priors).

    Returns
    -------
    step : ndarray, shape (6 + k,)
        ``δ = −(HᵀH)⁻¹ Hᵀe`` in the pose's local coordinates, then the DOFs.
    step2 : float
        ``δᵀ HᵀH δ``: twice the predicted decrease, ``δᵀ Σ⁻¹ δ`` with Σ the covariance.
    cost : float
        ``0.5 |e|²`` + the priors' ``0.5 |e_p|²`` (= ``graph.error``).

    Raises
    ------
    UnderconstrainedError
        When ``HᵀH`` is not positive definite (GTSAM's IndeterminantLinearSystem).
    """
    chol, info = _dpotrf(prior.add_hessian(H.T @ H), lower=1, clean=0)
    if info != 0:
        raise UnderconstrainedError(
            "the linear system became indeterminate at the solution: the observations "
            "do not determine all unknowns there (e.g. IRLS gave most matches a zero "
            "weight); add matches or priors", None, "point_matches/edge_matches")
    g = prior.add_gradient(e @ H, q)
    step = _dpotrs(chol, g, lower=1)[0]
    np.negative(step, out=step)
    return step, -float(g @ step), 0.5 * float(e @ e) + prior.cost(q)


# ---------------------------------------------------------------------- checks
def _check_determined(names: list[str], A: np.ndarray, n_obs: int, n_priors: int) -> None:
    """Raise UnderconstrainedError unless the normal matrix ``A = HᵀH`` (n, n) has full rank.

    Rank test on the column-normalised ``A_n`` (unit diagonal): full rank when its smallest
    eigenvalue is at least ``RANK_RTOL²`` times its largest. A Cholesky factor ``C`` of ``A_n``
    bounds that cheaply and conservatively: ``λ_min ≥ 1 / |C⁻¹|_F²`` and ``λ_max ≤ trace = n``;
    only when the bound does not settle it are the eigenvalues computed.
    """
    n = A.shape[1]
    m = 2 * n_obs + n_priors
    if m < n:
        raise UnderconstrainedError(
            f"{n_obs} observations and {n_priors} priors give {m} constraints for {n} unknowns "
            f"({', '.join(names)}); add matches or priors (priors='limits')", None,
            "point_matches/edge_matches")
    scale2 = A.diagonal()
    if not (scale2 > 0).all():
        free = [names[i] for i in np.flatnonzero(~(scale2 > 0))]
        raise UnderconstrainedError(
            f"no observation constrains {', '.join(free)}; add matches on the parts they move or "
            f"priors on them", None, "point_matches/edge_matches")
    inv_scale = 1.0 / np.sqrt(scale2)
    An = A * inv_scale * inv_scale[:, None]
    chol, info = _dpotrf(An, lower=1, clean=1)
    if info == 0:
        chol_inv, info = _dtrtri(chol, lower=1)
        if info == 0 and float(np.einsum("ij,ij->", chol_inv, chol_inv)) * n * RANK_RTOL ** 2 <= 1:
            return
    ev, V = np.linalg.eigh(An)
    if ev[0] < RANK_RTOL ** 2 * ev[-1]:
        v = V[:, 0]
        involved = [names[i] for i in np.flatnonzero(np.abs(v) > 0.3 * np.abs(v).max())]
        rank = int(np.sum(ev >= RANK_RTOL ** 2 * ev[-1]))
        raise UnderconstrainedError(
            f"the observations do not determine all {n} unknowns (rank {rank}): the "
            f"combination of {', '.join(involved)} is free; add matches or priors",
            None, "point_matches/edge_matches")


# ---------------------------------------------------------------------- localize
def localize(model: ArticulatedModel, camera: Camera,
             point_matches: Sequence[PointMatch] = (), edge_matches: Sequence[EdgeMatch] = (),
             cam_T_model0: gtsam.Pose3 | ArrayLike | None = None,
             dofs0: ArrayLike | None = None, sigma_px: float = 1.0,
             robust: str | None = None, priors: str | Mapping | None = None, *,
             robust_threshold: float | None = None, max_iterations: int = 100,
             max_outer: int | None = None, outer_rtol: float = 1e-2) -> Localization:
    """Pose and DOFs of a model from one image's matches (paper section 5).

    Minimises ``Σ_o w_o |L_o (N · P_c)_o|²`` over the root pose and the DOFs by GTSAM's
    Levenberg-Marquardt, starting at ``(cam_T_model0, dofs0)``.

    Parameters
    ----------
    model : ArticulatedModel
    camera : Camera
    point_matches : sequence of PointMatch
    edge_matches : sequence of EdgeMatch
    cam_T_model0 : gtsam.Pose3 or array-like, shape (4, 4)
        Starting pose (required).
    dofs0 : array-like, shape (k,), optional
        Starting DOFs, ``model.dof_names`` order; zeros by default.
    sigma_px : float
        Standard deviation of each pixel coordinate of the matches, pixels.
    robust : {None, "huber", "cauchy", "tukey"}
        Per-observation robust loss, by IRLS.
    priors : None, "limits" or mapping
        Gaussian DOF priors, see :func:`dof_prior_factors`.
    robust_threshold : float, optional
        The loss's threshold in units of an observation's whitened residual norm; defaults in
        ``ROBUST_THRESHOLDS``.
    max_iterations : int
        LM iteration cap per pass.
    max_outer : int, optional
        Cap on the outer passes (noise re-linearisation / IRLS); 10 without a robust loss, 30
        with.
    outer_rtol : float
        The outer loop stops when the whitening (relative to its largest entry) and the weights
        change by less than this. A change c leaves a step of about c standard deviations.

    Returns
    -------
    Localization

    Raises
    ------
    InputError
        On malformed arguments or observations (naming the field).
    UnderconstrainedError
        (an InputError) when the observations and priors do not determine the 6 + k unknowns.
    """
    if cam_T_model0 is None:
        raise InputError("a starting pose is required", None, "cam_T_model0")
    try:
        pose0 = as_pose3(cam_T_model0)
    except ValueError as exc:
        raise InputError(str(exc), None, "cam_T_model0") from None
    try:
        q0 = model.check_dofs(dofs0)
    except ValueError as exc:
        raise InputError(str(exc), None, "dofs0") from None
    if not np.isfinite(q0).all():
        raise InputError("expected finite DOFs", None, "dofs0")
    sigma_px = _check_sigma(sigma_px)
    if robust is not None and robust not in _M_ESTIMATORS:
        raise InputError(f"expected None, 'huber', 'cauchy' or 'tukey', got {robust!r}", None,
                         "robust")
    threshold = None
    if robust is not None:
        try:
            threshold = (ROBUST_THRESHOLDS[robust] if robust_threshold is None
                         else float(robust_threshold))
        except (TypeError, ValueError):
            threshold = float("nan")
        if not (np.isfinite(threshold) and threshold > 0):
            raise InputError(f"expected a positive threshold, got {robust_threshold!r}", None,
                             "robust_threshold")
    if max_outer is None:
        max_outer = 10 if robust is None else 30
    packed = pack_matches(model, point_matches, edge_matches)
    k = model.n_dofs
    names = list(POSE_PARAMETER_NAMES) + model.dof_names
    prior_idx, prior_means, prior_sigmas = _resolve_priors(model, priors)
    n_priors = len(prior_idx)
    if packed.n_observations == 0:
        raise UnderconstrainedError(f"no observations for {6 + k} unknowns", None,
                                    "point_matches/edge_matches")

    res = FrameResiduals(model, camera, packed, sigma_px)
    T0 = pose0.matrix()
    res._linearize_noise(T0, q0)
    prior = _NormalPrior(k, prior_idx, prior_means, prior_sigmas)
    _, H0 = res.whitened_jacobian(T0, q0)  # cached: LM's first linearisation reuses it
    _check_determined(names, prior.add_hessian(H0.T @ H0), packed.n_observations, n_priors)

    dkey = DOFS_KEY if k else None
    graph = gtsam.NonlinearFactorGraph()
    graph.add(make_frame_factor(res, POSE_KEY, dkey))  # res is updated in place below
    if k and n_priors:
        graph.add(_prior_factor(DOFS_KEY, k, prior_idx, prior_means, prior_sigmas))
    # the first LM pass only has to reach the Gauss-Newton basin of the problem with the noise
    # re-linearised at its end (the outer loop's test decides convergence): a loose relative
    # tolerance saves LM's last, confirming iteration; later passes (and a single pass,
    # max_outer=1) use the tight one
    params = _lm_params(int(max_iterations), LM_RTOL, bool(k))
    params_first = (_lm_params(int(max_iterations), LM_FIRST_RTOL, bool(k)) if max_outer > 1
                    else params)
    iterations = 0
    hit_cap = False
    outer = 0
    weight_fn = _WEIGHTS[robust] if robust is not None else None

    def lm_pass(pose: gtsam.Pose3, q: np.ndarray, params: gtsam.LevenbergMarquardtParams
                ) -> tuple[gtsam.Pose3, np.ndarray]:
        nonlocal iterations, hit_cap
        try:
            opt = gtsam.LevenbergMarquardtOptimizer(graph, _values(pose, q), params)
            values = opt.optimize()
        except RuntimeError as exc:
            if "ndetermin" in str(exc):
                raise UnderconstrainedError(
                    "the linear system became indeterminate during the solve: the observations "
                    "do not determine all unknowns near the solution; add matches or priors",
                    None, "point_matches/edge_matches") from None
            raise
        iterations += opt.iterations()
        hit_cap |= opt.iterations() >= max_iterations
        return values.atPose3(POSE_KEY), (values.atVector(DOFS_KEY) if k else q0)

    pose, q = lm_pass(pose0, q0, params_first)
    outer = 1
    while True:
        T = pose.matrix()
        # re-linearise the noise (and the IRLS weights) at the current solution
        old_L, old_w = res.whitening, res.weights
        L = res._whitening_at(T, q)
        change = np.abs(L - old_L).max() / np.abs(old_L).max()
        if weight_fn is not None:
            e_o = np.matmul(L, res._distances(T, q)[:, :, None])  # unweighted, (n_obs, 2, 1)
            w = weight_fn(np.sqrt(np.einsum("oai,oai->o", e_o, e_o)), threshold)
            change = max(change, np.abs(w - old_w).max())
            res.weights = w
        res.set_whitening(L)
        # the Gauss-Newton step left with the new noise, from the factors' own analytic
        # Jacobian (what graph.linearize would hand to GTSAM); its predicted decrease is
        # 0.5 δᵀ Σ⁻¹ δ (Σ the covariance at the solution)
        e, H = res.whitened_jacobian(T, q)
        step, step2, cost_here = _gauss_newton_step(e, H, prior, q)
        settled = step2 < CONVERGED_STEP2 and change <= outer_rtol
        if settled or outer >= max_outer:
            break
        outer += 1
        # near the minimum (step within a standard deviation) one Gauss-Newton step is enough
        # and much cheaper than another LM run; fall back to LM if it does not decrease
        if step2 < 1.0:
            pose_t = pose.retract(step[:6])
            q_t = q + step[6:]
            e_t = res.whitened(pose_t.matrix(), q_t)
            if 0.5 * float(e_t @ e_t) + prior.cost(q_t) < cost_here:
                pose, q = pose_t, q_t
                iterations += 1
                continue
        pose, q = lm_pass(pose, q, params)

    # covariance from GTSAM's linearisation of the graph at the solution (noise there)
    values = _values(pose, q)
    try:
        marginals = gtsam.Marginals(graph.linearize(values), values)
    except RuntimeError as exc:
        if "ndetermin" in str(exc):
            raise UnderconstrainedError(
                "the covariance is undefined at the solution: the observations do not determine "
                "all unknowns there; add matches or priors", None,
                "point_matches/edge_matches") from None
        raise
    if k:  # blocks in the order of the keys given (tests/test_covariance.py checks)
        cov = marginals.jointMarginalCovariance([POSE_KEY, DOFS_KEY]).fullMatrix()
    else:
        cov = marginals.marginalCovariance(POSE_KEY)
    cost = cost_here  # = graph.error(values), with the final noise
    inliers = float(np.mean(res.weights >= 0.5)) if res.weights.size else 1.0
    converged = bool(np.isfinite(cost) and settled and not hit_cap
                     and (robust is None or inliers >= MIN_INLIER_FRACTION))

    r = res._distances(T, q)
    n_p = packed.n_points
    return Localization(
        cam_T_model=pose, dofs=np.array(q, dtype=float), covariance=cov,
        iterations=int(iterations), cost=cost, converged=converged,
        point_residuals_m=r[:n_p], edge_residuals_m=r[n_p:], weights=res.weights.copy(),
        outer_iterations=outer, dof_names=model.dof_names, inlier_fraction=inliers,
        _pixel_data=(camera, res, T, q))


def _pixel_residuals(camera: Camera, res: FrameResiduals, points_cam: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(point reprojection errors (n_p, 2), edge endpoint-to-line distances (n_e, 2)), pixels.

    The image lines' ends are the undistorted pixels ``K (x, y, 1)`` of the normalised
    coordinates the residuals were built from (``Camera.undistort_pixels``, without undistorting
    again); without distortion the points are projected in place (``Camera.project``'s formula,
    which the general path keeps for distortion and for points it flags invalid).
    """
    packed = res.matches
    n_p, n_e = packed.n_points, packed.n_edges
    P = points_cam[:n_p]
    if not res.distorted and (P[:, 2] > 1e-9).all() and math.isfinite(P.sum()):
        pix = P[:, :2] / P[:, 2:3]
        pix *= (camera.fx, camera.fy)
        pix += (camera.cx, camera.cy)
    else:
        pix, _ = camera.project(P)
    point_px = pix - packed.point_pixels
    edge_px = np.zeros((n_e, 2))
    if n_e:
        E = points_cam[n_p:].reshape(-1, 2, 3)
        with np.errstate(divide="ignore", invalid="ignore"):
            e_px = E[..., :2] / E[..., 2:3]
        e_px *= (camera.fx, camera.fy)
        e_px += (camera.cx, camera.cy)
        ab = res.pixels_normalized[n_p:].reshape(2, n_e, 2) * (camera.fx, camera.fy)
        ab += (camera.cx, camera.cy)
        a, b = ab[0], ab[1]
        d = b - a
        rel = e_px - a[:, None, :]
        edge_px = (d[:, None, 0] * rel[..., 1] - d[:, None, 1] * rel[..., 0]) \
            / np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])[:, None]
    return point_px, edge_px
