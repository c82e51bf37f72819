"""Smoothing with the texture points as landmark variables (offline, from stored matches).

Why: a texture point's model coordinates are taken, when the point is born, from the estimate of
that frame (the surface point under its pixel). A smoother that keeps them fixed conditions on
the filter's own errors: whatever offset the estimate had when the points were taken is written
into the "measurements", and no smoother can remove it (docs/motion.md, "Smoothing a tracked
sequence"). Here every texture point j is a variable: its rest-frame position on the surface of
its part, ``p_j = p0_j + B_j l_j``, where ``p0_j`` is where the filter put it, ``B_j`` (3x2) an
orthonormal basis of the surface's tangent plane there and ``l_j`` (2,) the unknown displacement
along the surface (metres; a tangent plane is the surface to ~d²/2R: 10 µm for d = 1.5 mm on a
5 cm radius). The images then say where the points are on the body as much as where the body is.

Factors (all the frame's observations in one factor per frame, as for filtering):

- each match of point j in frame k: the two interpretation-plane distances of ``p_j``, keys
  ``X(k), Q(k), L(j)``; the birth of point j in frame b adds the pixel it was taken at (the
  projection of ``p0_j`` at the filter's estimate of b: the template's centre, which the later
  matches are measured against);
- limbs: as in filtering (fixed model edges);
- the constant-velocity motion factors and the operator's prior on the first frame, as in
  filtering;
- a weak prior ``l_j ~ N(0, LANDMARK_SIGMA² I)`` so that a point seen once stays determined.

Noise: the per-residual metric sigmas are linearised at the filter's estimate of each frame (as
the filtering factors are at the prediction).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import gtsam
import numpy as np

from monotrack.camera import Camera
from monotrack.errors import InputError
from monotrack.model import ArticulatedModel
from monotrack.solve import EdgeMatch, PointMatch
from monotrack.solve._factors import FrameResiduals
from monotrack.solve.motion import Q, V, X, frame_keys, motion_factor
from monotrack.track._estimator import (
    FrameState,
    SequenceResult,
    _check_sequence_factors,
    _covariance_block,
    _gaussian_prior_factor,
    _isam2_params,
    _joint_covariance,
    _subset,
)

__all__ = ["LANDMARK_SIGMA", "L", "LandmarkFrameError", "SequenceVariables",
           "smooth_with_landmarks", "tangent_bases"]

#: Standard deviation of the weak prior on a landmark's displacement along the surface, metres.
LANDMARK_SIGMA = 0.02


def L(j: int) -> int:
    """Key of texture point (landmark) ``j``."""
    return gtsam.symbol("l", int(j))


def tangent_bases(normals: np.ndarray) -> np.ndarray:
    """Orthonormal bases of the planes orthogonal to ``normals``, shape (n, 3, 2).

    Parameters
    ----------
    normals : ndarray, shape (n, 3)
        Non-zero surface normals (need not be unit).
    """
    n = np.asarray(normals, float).reshape(-1, 3)
    norm = np.linalg.norm(n, axis=1)
    if np.any(~np.isfinite(norm)) or np.any(norm <= 0):
        raise InputError("expected finite non-zero surface normals", field="point_normal")
    n = n / norm[:, None]
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1, axis=1)[:, None]
    t2 = np.cross(n, t1)
    return np.stack([t1, t2], axis=2)


class LandmarkFrameError:
    """Whitened residuals of one frame with landmark variables, and their Jacobians.

    The ``gtsam.CustomFactor`` callback of :func:`landmark_frame_factor`; keys ``X(k)``,
    ``Q(k)`` (when the model has DOFs), then ``L(j)`` of each point observation's landmark.

    Parameters
    ----------
    model : ArticulatedModel
    camera : Camera
    point_parts : ndarray of int, shape (n,)
        Part of each point observation.
    p0 : ndarray, shape (n, 3)
        Each observation's landmark rest position at ``l = 0``, metres.
    bases : ndarray, shape (n, 3, 2)
        Each observation's landmark tangent basis.
    pixels : ndarray, shape (n, 2)
        Observed pixels.
    edge_matches : list of EdgeMatch
    sigma_px : float
    cam_T_model, dofs
        Where the noise is linearised.
    """

    def __init__(self, model: ArticulatedModel, camera: Camera, point_parts: np.ndarray,
                 p0: np.ndarray, bases: np.ndarray, pixels: np.ndarray,
                 edge_matches: list[EdgeMatch], sigma_px: float, cam_T_model: gtsam.Pose3,
                 dofs: np.ndarray):
        self.model = model
        self.k = model.n_dofs
        self.parts = np.asarray(point_parts, int)
        self.p0 = np.asarray(p0, float).reshape(-1, 3)
        self.bases = np.asarray(bases, float).reshape(-1, 3, 2)
        self.n_points = len(self.parts)
        T, q = cam_T_model.matrix(), np.asarray(dofs, float)
        if self.n_points:
            names = model.part_names
            pm = [PointMatch(names[p], x, u) for p, x, u in zip(self.parts, self.p0, pixels)]
            fr = FrameResiduals.from_matches(model, camera, pm, (), sigma_px)
            fr.linearize_noise(T, q)
            # whitened plane normals: residual row = (L N)_o · P_c
            self.LN = np.einsum("nab,nbj->naj", fr.whitening, fr.normals_cam)
        self.edges = None
        if edge_matches:
            self.edges = FrameResiduals.from_matches(model, camera, (), edge_matches, sigma_px)
            self.edges.linearize_noise(T, q)
        self.n_rows = 2 * self.n_points + (2 * len(edge_matches) if edge_matches else 0)

    def evaluate(self, T: np.ndarray, q: np.ndarray, uv: np.ndarray, jacobians: bool = False):
        """Whitened residuals (n_rows,) and, optionally, ``H_state`` (n_rows, 6 + k) and the
        landmark blocks (n, 2, 2) (rows ``2 o, 2 o + 1`` of point observation o)."""
        out, Hs, Hl = [], [], None
        if self.n_points:
            pm = self.p0 + np.einsum("nij,nj->ni", self.bases, uv)
            kin = self.model.kinematics_unchecked(T, q)
            P_c, J = self.model.points_cam_jacobian(kin, self.parts, pm)
            out.append(np.einsum("naj,nj->na", self.LN, P_c).reshape(-1))
            if jacobians:
                Hs.append(np.einsum("naj,njk->nak", self.LN, J).reshape(-1, 6 + self.k))
                R = kin.cam_T_parts[self.parts][:, :3, :3]
                Hl = np.einsum("naj,njk,nkl->nal", self.LN, R, self.bases)
        if self.edges is not None:
            if jacobians:
                e, He = self.edges.whitened_jacobian(T, q)
                Hs.append(He)
            else:
                e = self.edges.whitened(T, q)
            out.append(e)
        err = np.concatenate(out)
        if not jacobians:
            return err
        return err, np.vstack(Hs), Hl

    def __call__(self, this: gtsam.CustomFactor, values: gtsam.Values, H) -> np.ndarray:
        keys = this.keys()
        T = values.atPose3(keys[0]).matrix()
        i = 1
        if self.k:
            q = values.atVector(keys[1])
            i = 2
        else:
            q = np.zeros(0)
        uv = np.array([values.atVector(key) for key in keys[i:]]).reshape(-1, 2)
        if H is None:
            return self.evaluate(T, q, uv)
        err, Hs, Hl = self.evaluate(T, q, uv, True)
        H[0] = np.ascontiguousarray(Hs[:, :6])
        if self.k:
            H[1] = np.ascontiguousarray(Hs[:, 6:])
        for o in range(self.n_points):
            block = np.zeros((self.n_rows, 2))
            block[2 * o:2 * o + 2] = Hl[o]
            H[i + o] = block
        return err


def block_tridiagonal_marginals(diag: list[np.ndarray], upper: list[np.ndarray]) -> list[np.ndarray]:
    """Diagonal blocks of the inverse of a symmetric positive-definite block-tridiagonal matrix.

    Forward elimination ``D_1 = A_1``, ``D_i = A_i - C_{i-1}ᵀ D_{i-1}⁻¹ C_{i-1}``, then backward
    ``G_n = D_n⁻¹``, ``G_i = D_i⁻¹ + D_i⁻¹ C_i G_{i+1} C_iᵀ D_i⁻¹`` (the information form of
    the Rauch-Tung-Striebel recursion).

    Parameters
    ----------
    diag : list of ndarray, shapes (n_i, n_i)
        Diagonal blocks ``A_i``.
    upper : list of ndarray, shapes (n_i, n_{i+1})
        Super-diagonal blocks ``C_i`` (one fewer).

    Returns
    -------
    list of ndarray
        ``G_i``, the diagonal blocks of the inverse.
    """
    n = len(diag)
    D = [np.asarray(diag[0], float)]
    for i in range(1, n):
        C = upper[i - 1]
        D.append(diag[i] - C.T @ np.linalg.solve(D[i - 1], C))
    G = [None] * n
    G[n - 1] = np.linalg.inv(D[n - 1])
    for i in range(n - 2, -1, -1):
        Di_inv = np.linalg.inv(D[i])
        K = Di_inv @ upper[i]
        G[i] = Di_inv + K @ G[i + 1] @ K.T
    return [0.5 * (g + g.T) for g in G]


def frame_covariances(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
                      frames: list[int], n_dofs: int, landmark_keys: list[int],
                      sequence: list[tuple[int, int]] = (), with_pose: bool = True):
    """Joint covariance of each frame's state (X, [Q,] V) at the solution, landmarks marginalised.

    The Gauss-Newton information ``Λ = JᵀJ`` of the whitened linearised graph is assembled sparse
    (frame states in time order, then the landmarks), the landmarks are eliminated (each holds
    its own 2x2 block: no factor couples two landmarks), and what is left couples frames at most
    ``span`` frames apart (a landmark's lifetime): grouped ``span`` frames at a time it is block
    tridiagonal, whose diagonal blocks of the inverse :func:`block_tridiagonal_marginals` gives.
    Equal to ``gtsam.Marginals(graph, values)`` (tested) at a fraction of the cost: 600 joint
    marginals of GTSAM's Bayes tree take minutes once landmarks interleave the frames.

    With sequence variables ``(key, dim)`` (shared by all frames: a crank, a saddle) the
    frames' block ``A`` is bordered by them (``C``, ``D``): with ``Y = A⁻¹ C`` (a banded solve)
    the sequence's covariance is ``M = (D − Cᵀ Y)⁻¹`` and each frame's ``G_i + Y_i M Y_iᵀ``.

    ``with_pose=False``: vector-only states ``[Q (k), V (k)]`` (a
    :class:`~monotrack.track.SequenceEstimator` without pose).

    Returns
    -------
    ndarray, shape (n_frames, 12 + 2k, 12 + 2k)
        State order ``[X (6), Q (k), V (6 + k)]`` (``(2k, 2k)`` without pose). With
        ``sequence``: a tuple of it and the sequence variables' joint covariance (in their
        order, local coordinates).
    """
    from threadpoolctl import threadpool_limits

    # one BLAS thread: the blocks (~250 x 250) are big enough for OpenBLAS to split them, and a
    # split changes the last bits with the thread count (a dask worker has one): same bytes
    # in every process
    with threadpool_limits(limits=1, user_api="blas"):
        out = _frame_covariances(graph, values, frames, n_dofs, landmark_keys, list(sequence),
                                 with_pose)
    return out if sequence else out[0]


def _state_dims(k: int, with_pose: bool = True) -> list[int]:
    """The dims of a frame's keys in state order (:func:`monotrack.solve.motion.frame_keys`)."""
    n_rates = k + (6 if with_pose else 0)
    return ([6] if with_pose else []) + ([k] if k else []) + [n_rates]


def _columns(frames: list[int], k: int, landmark_keys: list[int],
             sequence: list[tuple[int, int]] = (), with_pose: bool = True
             ) -> tuple[dict, int, int]:
    """Column (offset, dim) of every key: frame states in time order, then the sequence
    variables ``(key, dim)`` (counted in the state: the landmarks are eliminated before them),
    then the landmarks."""
    dims = _state_dims(k, with_pose)
    d = sum(dims)
    col: dict[int, tuple[int, int]] = {}
    for i, f in enumerate(frames):
        off = i * d
        for key, dim in zip(frame_keys(f, k, with_pose), dims):
            col[key] = (off, dim)
            off += dim
    n_state = len(frames) * d
    for key, dim in sequence:
        col[key] = (n_state, dim)
        n_state += dim
    for j, key in enumerate(landmark_keys):
        col[key] = (n_state + 2 * j, 2)
    return col, n_state, n_state + 2 * len(landmark_keys)


def _normal_equations(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, col: dict,
                      n: int):
    """Gauss-Newton information ``Λ = JᵀJ`` (sparse, (n, n)) and ``η = Jᵀb`` of the whitened
    linearisation (``b = -e``: the step solves ``Λ δ = η``)."""
    from scipy import sparse

    rows, cols, vals = [], [], []
    eta = np.zeros(n)
    for i in range(graph.size()):
        if not graph.exists(i):
            continue
        lin = graph.at(i).linearize(values)
        A, b = lin.jacobian()
        idx = np.concatenate([np.arange(col[key][0], col[key][0] + col[key][1])
                              for key in lin.keys()])
        live = np.flatnonzero(np.any(A != 0.0, axis=0))  # landmark blocks are zero off their rows
        A, idx = A[:, live], idx[live]
        np.add.at(eta, idx, A.T @ b)
        H = A.T @ A
        rr, cc = np.meshgrid(idx, idx, indexing="ij")
        rows.append(rr.ravel())
        cols.append(cc.ravel())
        vals.append(H.ravel())
    Lam = sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                            shape=(n, n))
    return Lam, eta


def _landmark_blocks(Lam, n_state: int, m: int) -> np.ndarray:
    """The landmarks' 2x2 diagonal blocks of ``Λ``, shape (m, 2, 2)."""
    D = Lam[n_state:, n_state:].tocsr()
    idx = np.arange(m) * 2
    blocks = np.empty((m, 2, 2))
    blocks[:, 0, 0] = D[idx, idx].A1
    blocks[:, 0, 1] = D[idx, idx + 1].A1
    blocks[:, 1, 0] = D[idx + 1, idx].A1
    blocks[:, 1, 1] = D[idx + 1, idx + 1].A1
    return blocks


def _schur_complement(H, n_state: int, m: int):
    """``S = H_ff − H_fl D⁻¹ H_lf`` of a sparse ``H`` whose last ``2 m`` columns are ``m``
    landmarks (``D`` block-diagonal 2x2: no factor couples two landmarks); also ``H_fl`` and
    ``D⁻¹`` (sparse), None without landmarks."""
    from scipy import sparse

    Hff = H[:n_state, :n_state]
    if not m:
        return Hff, None, None
    B = H[:n_state, n_state:]
    Dinv = sparse.block_diag(list(np.linalg.inv(_landmark_blocks(H, n_state, m))),
                             format="csr")
    return Hff - B @ Dinv @ B.T, B, Dinv


def _banded(A) -> np.ndarray:
    """The upper banded form of a symmetric sparse matrix (LAPACK's, for solveh_banded)."""
    coo = A.tocoo()
    up = coo.col >= coo.row
    r, c, v = coo.row[up], coo.col[up], coo.data[up]
    u = int((c - r).max()) if len(r) else 0
    ab = np.zeros((u + 1, A.shape[0]))
    np.add.at(ab, (u + r - c, c), v)
    return ab


def _frame_covariances(graph, values, frames, n_dofs, landmark_keys, sequence=(),
                       with_pose=True):
    from scipy.linalg import solveh_banded

    k = n_dofs
    d = sum(_state_dims(k, with_pose))
    col, n_state, n = _columns(frames, k, landmark_keys, sequence, with_pose)
    Lam, _ = _normal_equations(graph, values, col, n)
    S = _schur_complement(Lam, n_state, len(landmark_keys))[0].tocsr()
    n_f = len(frames) * d
    M = Y = None
    if sequence:   # the border: the sequence variables
        C = S[:n_f, n_f:].toarray()
        D = S[n_f:, n_f:].toarray()
        S = S[:n_f, :n_f].tocsr()
        Y = solveh_banded(_banded(S), C, check_finite=False)
        M = np.linalg.inv(D - C.T @ Y)
        M = 0.5 * (M + M.T)
    # coupling span in frames
    coo = S.tocoo()
    span = int(np.max(np.abs(coo.row // d - coo.col // d))) if coo.nnz else 0
    g = max(1, span)
    n_frames = len(frames)
    groups = [np.arange(a, min(a + g, n_frames)) for a in range(0, n_frames, g)]
    sl = [slice(grp[0] * d, (grp[-1] + 1) * d) for grp in groups]
    diag = [S[s, s].toarray() for s in sl]
    upper = [S[sl[i], sl[i + 1]].toarray() for i in range(len(sl) - 1)]
    G = block_tridiagonal_marginals(diag, upper)
    out = np.empty((n_frames, d, d))
    for grp, Gi in zip(groups, G):
        for a, f in enumerate(grp):
            out[f] = Gi[a * d:(a + 1) * d, a * d:(a + 1) * d]
            if M is not None:
                Yf = Y[f * d:(f + 1) * d]
                out[f] += Yf @ M @ Yf.T
                out[f] = 0.5 * (out[f] + out[f].T)
    return out, M


def _schur_solve(Lam, eta: np.ndarray, lam: float, n_state: int, m: int,
                 n_seq: int = 0) -> np.ndarray:
    """Solve ``(Λ + λ I) δ = η`` with the landmarks eliminated first (each owns a 2x2 block) and
    the frames' banded Schur complement solved by LAPACK's banded Cholesky; the last ``n_seq``
    state columns (sequence variables, coupled to every frame) as its border: ``A x + C y = b``,
    ``Cᵀ x + D y = c`` by ``Y = A⁻¹ C``, ``z = A⁻¹ b``, ``(D − Cᵀ Y) y = c − Cᵀ z``."""
    from scipy import sparse
    from scipy.linalg import solveh_banded

    H = (Lam + lam * sparse.identity(Lam.shape[0], format="csr")).tocsr()
    S, B, Dinv = _schur_complement(H, n_state, m)
    S = S.tocsr()
    rhs = eta[:n_state] - B @ (Dinv @ eta[n_state:]) if m else eta[:n_state]
    if n_seq:
        n_f = n_state - n_seq
        C = S[:n_f, n_f:].toarray()
        D = S[n_f:, n_f:].toarray()
        sol = solveh_banded(_banded(S[:n_f, :n_f]), np.column_stack([rhs[:n_f], C]),
                            check_finite=False)
        z, Y = sol[:, 0], sol[:, 1:]
        y = np.linalg.solve(D - C.T @ Y, rhs[n_f:] - C.T @ z)
        d_f = np.concatenate([z - Y @ y, y])
    else:
        d_f = solveh_banded(_banded(S), rhs, check_finite=False)
    if not m:
        return d_f
    d_l = Dinv @ (eta[n_state:] - B.T @ d_f)
    return np.concatenate([d_f, d_l])


def schur_levenberg_marquardt(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
                              frames: list[int], n_dofs: int, landmark_keys: list[int],
                              max_iterations: int = 50, rtol: float = 1e-6,
                              atol: float = 1e-9, sequence_keys: list[int] = ()
                              ) -> tuple[gtsam.Values, dict]:
    """Levenberg-Marquardt on a landmark smoothing graph, with a Schur-complement linear solver.

    The GTSAM factors are linearised by GTSAM (``factor.linearize``) and the step retracted by
    ``Values.retract``; only the linear solve is ours: the landmarks are eliminated in closed form
    (2x2 blocks) and the frames' banded Schur complement is solved directly — GTSAM's own
    elimination of this graph (COLAMD, multifrontal) takes ≈ 6 s per iteration for 600 frames.
    Damping ``λ I`` (GTSAM's default), Nielsen's update of λ; stops when the error decreases by
    less than ``max(atol, rtol · error)`` (GTSAM's relative / absolute tolerances). Tested against
    ``gtsam.LevenbergMarquardtOptimizer`` (same optimum).

    ``sequence_keys``: variables shared by every frame (a crank, a saddle), solved as the
    border of the frames' banded system (:func:`_schur_solve`).

    Returns
    -------
    gtsam.Values, dict
        The solution; ``iterations``, ``error_start``, ``error_end``.
    """
    from threadpoolctl import threadpool_limits

    zero = values.zeroVectors()
    sequence = [(key, zero.at(key).size) for key in sequence_keys]
    n_seq = sum(dim for _, dim in sequence)
    col, n_state, n = _columns(frames, n_dofs, landmark_keys, sequence)
    keys = sorted(col)
    err0 = err = graph.error(values)
    if not np.isfinite(err0):
        raise InputError("the smoothing graph's error is not finite at its starting values "
                         "(a NaN pose among the initial guesses)", field="values")
    lam, nu = 1e-5, 2.0  # GTSAM's lambdaInitial
    it = 0
    with threadpool_limits(limits=1, user_api="blas"):  # same bytes in every process
        while it < max_iterations:
            Lam, eta = _normal_equations(graph, values, col, n)
            accepted = False
            while lam < 1e10:
                delta = _schur_solve(Lam, eta, lam, n_state, (n - n_state) // 2, n_seq)
                vv = gtsam.VectorValues()
                for key in keys:
                    off, dim = col[key]
                    vv.insert(key, delta[off:off + dim])
                new = values.retract(vv)
                new_err = graph.error(new)
                predicted = 0.5 * float(delta @ (lam * delta + eta))
                rho = (err - new_err) / predicted if predicted > 0 else -1.0
                if rho > 0:
                    lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                    nu = 2.0
                    accepted = True
                    break
                lam *= nu
                nu *= 2.0
            it += 1
            if not accepted:
                break
            decrease = err - new_err
            values, err = new, new_err
            if decrease <= max(atol, rtol * err):
                break
    return values, {"iterations": it, "error_start": float(err0), "error_end": float(err)}


def landmark_frame_factor(error: LandmarkFrameError, frame: int, landmark_ids) -> gtsam.CustomFactor:
    """The CustomFactor of one frame (keys ``X, [Q,] L(id) ...``)."""
    keys = [X(frame)] + ([Q(frame)] if error.k else []) + [L(j) for j in landmark_ids]
    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(error.n_rows), gtsam.KeyVector(keys),
                              error)


class _Landmark(NamedTuple):
    """One texture point (landmark) of the smoothing: where and when the filter took it.

    Attributes
    ----------
    part : int
        Index of the part the point lies on (``model.part_index``).
    point_model : ndarray, shape (3,)
        Rest-frame position on the part's surface where the filter put it (``p0``), metres.
    normal_model : ndarray, shape (3,)
        Surface normal there, rest frame (need not be unit).
    born : int
        Frame the point was taken at.
    birth_pixel : ndarray, shape (2,), or None
        Its projection at the filter's estimate of frame ``born`` (the template's centre), px;
        None when unknown (then no birth observation is added).
    """

    part: int
    point_model: np.ndarray
    normal_model: np.ndarray
    born: int
    birth_pixel: np.ndarray | None


@dataclass
class _Frame:
    frame: int
    guess: FrameState              # the filter's estimate (pose, dofs, velocity)
    points: list[PointMatch]
    ids: np.ndarray                # landmark id per point match
    edges: list[EdgeMatch]


class SequenceVariables:
    """Sequence-level variables and factors for :func:`smooth_with_landmarks` (batch).

    The same calls as :class:`~monotrack.track.SequenceEstimator`'s: ``add_sequence_factors``
    before the smoothing, ``sequence_values`` / ``sequence_covariance`` after it (a crank, a
    saddle: :mod:`monotrack.bike`).
    """

    def __init__(self):
        self.factors: list = []
        self.values = gtsam.Values()
        self.keys: list[int] = []
        self._result: gtsam.Values | None = None
        self._cov: np.ndarray | None = None

    def add_sequence_factors(self, factors, values: gtsam.Values | None = None) -> None:
        """Factors (on these variables and any frame's keys) and the variables' initial values."""
        self.factors += _check_sequence_factors(factors)
        if values is not None:
            for key in values.keys():
                if self.values.exists(key):
                    raise InputError(f"key {gtsam.DefaultKeyFormatter(key)} is already a "
                                     "sequence variable", field="sequence_values")
            self.values.insert(values)
            self.keys += list(values.keys())

    def _solved(self, result: gtsam.Values, cov: np.ndarray) -> None:
        self._result, self._cov = result, cov

    def sequence_values(self) -> gtsam.Values:
        """The smoothed values of the sequence variables."""
        if self._result is None:
            raise InputError("the sequence was not smoothed yet", field="sequence_values")
        return _subset(self._result, self.keys)

    def sequence_covariance(self, keys) -> np.ndarray:
        """Joint covariance of sequence variables in the order of ``keys``."""
        if self._cov is None:
            raise InputError("the sequence was not smoothed yet", field="sequence_values")
        return _covariance_block(self._cov, self.values, self.keys, keys)


#: key offset of a landmark's variable after it was marginalised out of the fixed-lag window
_REBORN_STRIDE = 1 << 40


def smooth_with_landmarks(model: ArticulatedModel, camera: Camera, frames: list[_Frame],
                          prior: FrameState, dt: float, accel_sigma: np.ndarray,
                          sigma_px: float, landmarks: dict, mode: str = "batch",
                          lag: int | None = None, progress=None,
                          solver: str = "schur", sequence: SequenceVariables | None = None
                          ) -> tuple[SequenceResult, dict]:
    """Batch or fixed-lag smoothing of a tracked sequence with landmark texture points.

    Parameters
    ----------
    model, camera
    frames : list of _Frame
        In increasing frame order.
    prior : FrameState
        The operator's prior on the first frame.
    dt : float
        Frame period, s.
    accel_sigma : ndarray, shape (6 + k,)
    sigma_px : float
    landmarks : dict
        ``id -> _Landmark``, or a tuple in its field order
        ``(part, point_model (3,), normal_model (3,), born, birth_pixel (2,) or None)``.
    mode : {"batch", "fixed-lag"}
    lag : int, optional
        Fixed-lag window, frames.
    progress : callable, optional
        Called once per frame added.
    solver : {"schur", "gtsam"}
        Batch solver: :func:`schur_levenberg_marquardt` (default) or GTSAM's LM.
    sequence : SequenceVariables, optional
        Variables shared by every frame and their factors (batch, Schur solver only); their
        estimates and covariance are left in it.

    Returns
    -------
    SequenceResult, dict
        The smoothed states; statistics (landmarks, iterations, final error).
    """
    k = model.n_dofs
    dims = [6] + ([k] if k else []) + [6 + k]
    landmarks = {j: _Landmark._make(lm) for j, lm in landmarks.items()}
    ids = np.array(sorted(landmarks), dtype=np.int64)
    parts = np.array([landmarks[j].part for j in ids], int)
    p0 = np.array([landmarks[j].point_model for j in ids], float).reshape(-1, 3)
    bases = tangent_bases(np.array([landmarks[j].normal_model for j in ids], float).reshape(-1, 3))
    row = {int(j): r for r, j in enumerate(ids)}
    births: dict[int, list[int]] = {}
    for j in ids:
        if landmarks[j].birth_pixel is not None:
            births.setdefault(int(landmarks[j].born), []).append(int(j))
    lm_noise = gtsam.noiseModel.Isotropic.Sigma(2, LANDMARK_SIGMA)
    seen: set[int] = set()
    # fixed lag: a landmark unseen for longer than the lag has been marginalised out of the
    # smoother; seen again, it gets a new variable (its key moves on by _REBORN_STRIDE)
    last_seen: dict[int, int] = {}
    generation: dict[int, int] = {}

    def key_id(j: int) -> int:
        return j + generation.get(j, 0) * _REBORN_STRIDE

    def frame_graph(i: int, fr: _Frame, values: gtsam.Values) -> gtsam.NonlinearFactorGraph:
        g = gtsam.NonlinearFactorGraph()
        keys = frame_keys(fr.frame, k)
        if i == 0:
            g.push_back(_gaussian_prior_factor(keys, dims, prior))
        else:
            prev = frames[i - 1].frame
            g.push_back(motion_factor(prev, fr.frame, k, (fr.frame - prev) * dt, accel_sigma))
        values.insert(X(fr.frame), fr.guess.pose)
        if k:
            values.insert(Q(fr.frame), np.asarray(fr.guess.dofs, float))
        values.insert(V(fr.frame), np.asarray(fr.guess.velocity, float))
        obs_ids = [int(j) for j in fr.ids]
        pix = [m.pixel for m in fr.points]
        for j in births.get(fr.frame, []):  # the pixels points were born at
            obs_ids.append(j)
            pix.append(landmarks[j].birth_pixel)
        prev = frames[i - 1].frame if i else None
        for j in obs_ids:
            if (j in seen and mode == "fixed-lag" and prev is not None
                    and last_seen[j] < prev - lag):
                generation[j] = generation.get(j, 0) + 1
                seen.discard(j)
            if j not in seen:
                seen.add(j)
                values.insert(L(key_id(j)), np.zeros(2))
                g.push_back(gtsam.PriorFactorVector(L(key_id(j)), np.zeros(2), lm_noise))
            last_seen[j] = fr.frame
        keyed = [key_id(j) for j in obs_ids]
        if obs_ids or fr.edges:
            r = np.array([row[j] for j in obs_ids], int)
            err = LandmarkFrameError(model, camera, parts[r], p0[r], bases[r],
                                     np.array(pix, float).reshape(-1, 2), fr.edges, sigma_px,
                                     fr.guess.pose, fr.guess.dofs)
            g.push_back(landmark_frame_factor(err, fr.frame, keyed))
        return g, keyed

    def read(values, marginals, f, cov=None):
        keys = frame_keys(f, k)
        if cov is None:
            cov = _joint_covariance(marginals, keys, dims)
        return FrameState(values.atPose3(X(f)), np.asarray(values.atVector(Q(f)), float)
                          if k else np.zeros(0),
                          np.asarray(values.atVector(V(f)), float), cov)

    states: dict[int, FrameState] = {}
    stats = {"n_landmarks": int(len(ids))}
    if mode == "batch":
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        for i, fr in enumerate(frames):
            g, _ = frame_graph(i, fr, values)
            graph.push_back(g)
            if progress:
                progress()
        lm_keys = [L(key_id(int(j))) for j in ids]
        seq_keys: list[int] = []
        if sequence is not None:
            if solver != "schur":
                raise InputError("sequence variables need the schur solver", field="solver")
            for f in sequence.factors:
                graph.push_back(f)
            values.insert(sequence.values)
            seq_keys = list(sequence.keys)
        if solver == "schur":
            result, info = schur_levenberg_marquardt(graph, values, [fr.frame for fr in frames],
                                                     k, lm_keys, sequence_keys=seq_keys)
            stats.update(info)
        elif solver == "gtsam":
            # COLAMD (GTSAM's default); an explicit landmarks-first ordering was 15x slower
            params = gtsam.LevenbergMarquardtParams()  # the tolerances of the Schur LM
            params.setMaxIterations(50)
            params.setRelativeErrorTol(1e-6)
            params.setAbsoluteErrorTol(1e-9)
            opt = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
            result = opt.optimize()
            stats.update(iterations=int(opt.iterations()), error_start=float(graph.error(values)),
                         error_end=float(graph.error(result)))
        else:
            raise InputError(f"expected schur or gtsam, got {solver!r}", field="solver")
        zero = result.zeroVectors()
        covs = frame_covariances(graph, result, [fr.frame for fr in frames], k, lm_keys,
                                 [(key, zero.at(key).size) for key in seq_keys])
        if seq_keys:
            covs, seq_cov = covs
            sequence._solved(result, seq_cov)
        for fr, cov in zip(frames, covs):
            states[fr.frame] = read(result, None, fr.frame, cov)
    elif mode == "fixed-lag":
        if sequence is not None:
            raise InputError("sequence variables need mode 'batch'", field="mode")
        if lag is None or lag < 0:
            raise InputError(f"expected a lag >= 0, got {lag!r}", field="lag")
        smoother = gtsam.IncrementalFixedLagSmoother(float(lag), _isam2_params())
        window: list[int] = []
        for i, fr in enumerate(frames):
            leaving = [f for f in window if f < fr.frame - lag]
            if leaving:
                est = smoother.calculateEstimate()
                tree = smoother.getISAM2()
                for f in leaving:
                    states[f] = read(est, tree, f)
            values = gtsam.Values()
            g, obs_ids = frame_graph(i, fr, values)
            # a landmark's time is the last frame that saw it (re-stamped at each sighting): it
            # leaves the window with that frame
            stamps = {key: float(fr.frame) for key in frame_keys(fr.frame, k)}
            for j in obs_ids:
                stamps[L(j)] = float(fr.frame)
            smoother.update(g, values, stamps)
            window = [f for f in window if f not in leaving] + [fr.frame]
            if progress:
                progress()
        est = smoother.calculateEstimate()
        tree = smoother.getISAM2()
        for f in window:
            states[f] = read(est, tree, f)
    else:
        raise InputError(f"expected batch or fixed-lag, got {mode!r}", field="mode")
    fl = [fr.frame for fr in frames]
    m = len(fl)
    res = SequenceResult(
        frames=np.asarray(fl, dtype=int), poses=[states[f].pose for f in fl],
        dofs=np.array([states[f].dofs for f in fl]).reshape(m, k),
        velocities=np.array([states[f].velocity for f in fl]).reshape(m, 6 + k),
        covariances=np.array([states[f].covariance for f in fl]).reshape(m, 12 + 2 * k, 12 + 2 * k),
        status=["measured" if (fr.points or fr.edges) else "predicted" for fr in frames],
        mode=mode)
    return res, stats
