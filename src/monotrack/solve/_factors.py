"""Interpretation-plane residuals of one frame, their noise, and the GTSAM factor holding them.

Residuals (docs/method.md §4): ``d = N · P_c`` (metres), the signed distance of a camera-frame model
point to an interpretation plane; two per observation (see :mod:`._observations`).

Noise, exact to first order: the pixels are the noisy quantities (isotropic, ``sigma_px`` per
coordinate, independent between observations). The plane normals are functions of the pixels,
so the two residuals of an observation have the covariance ``W_o = sigma_px² · A_o A_oᵀ`` with
``A_o = d(d_o)/d(pixels_o)`` (2 × 2 for a point, 2 × 4 for an edge) evaluated at the current
model points: through ``dN = (I − N Nᵀ) dn / ‖n‖`` for the unnormalised normal ``n`` of the
plane, and the undistortion Jacobian for a distorted camera. A point's two residuals are
uncorrelated without distortion (``sigma ≈ sigma_px · z / (f · sqrt(1 + y²))``, metres that grow
with depth); an edge's two residuals share the segment and are correlated.

Whitening is done inside the factor: its error is ``L_o d_o`` with ``L_oᵀ L_o = W_o⁻¹`` (times
``sqrt(weight_o)`` for iteratively reweighted least squares), on a ``noiseModel.Unit``. The
``W_o`` are linearised at one configuration (given, or the values of the factor's first
evaluation) and kept fixed while GTSAM optimises; :func:`monotrack.localize` refreshes them at the
solution.

Evaluation (the inner loop, few NumPy calls on small arrays): every residual is linear in the
3x4 camera-frame transform ``M_p`` of its part, ``d = N · (M_p x) = F_row · vec(M_p)`` with ``x``
the homogeneous rest point, and its derivative along a parameter's camera-frame twist
``dP = w × (P − o) + u`` is ``N · (([w]x M_p + (u − w × o) e_4ᵀ) x)``. So with the whitening folded
into the fixed row data ``F`` (once per noise linearisation), the whitened residuals and the
whole Jacobian are one matrix product ``F @ G`` with a small ``G`` (12 per part × 1 + 6 + k) built
from the forward kinematics.
"""

from __future__ import annotations

import math
import weakref
from typing import Sequence

import gtsam
import numpy as np
from numpy.typing import ArrayLike

from monotrack.camera import Camera
from monotrack.errors import InputError
from monotrack.model import ArticulatedModel
from monotrack.solve._observations import (
    EdgeMatch,
    PackedMatches,
    PointMatch,
    pack_matches,
)
from monotrack.transforms import as_matrix, as_pose3, skew

__all__ = ["FrameResiduals", "frame_factors"]

_EYE3 = np.eye(3)
_ZERO_ONE = np.arange(2)[None, :]
#: the constant rows of d(pb x pa)/d(xa, ya, xb, yb) (see FrameResiduals)
_ARANGE = np.arange(8)
_EDGE_K = np.array([[0.0, -1.0, 0.0, 1.0], [1.0, 0.0, -1.0, 0.0]])
#: ``(w @ _SKEW_BASIS).reshape(3, 3) == skew(w)``
_SKEW_BASIS = np.zeros((3, 9))
_SKEW_BASIS[[1, 2, 0], [2, 3, 7]] = 1.0
_SKEW_BASIS[[2, 0, 1], [1, 5, 6]] = -1.0


def _pixel_from_normalized_jacobian(camera: Camera, xy: np.ndarray) -> np.ndarray:
    """d(pixel)/d(undistorted normalised xy), shape (n, 2, 2): :meth:`Camera.distort_jacobian`."""
    return camera.distort_jacobian(xy)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (n, 3) arrays (np.cross is slow on small arrays)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _whitening_2x2(W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower-triangular ``L`` with ``L W Lᵀ = I`` for a stack of 2x2 covariances.

    Returns
    -------
    L : ndarray, shape (n, 2, 2)
    ok : ndarray of bool, shape (n,)
        False where W is not positive definite (L is then zero).
    """
    a, b, c = W[:, 0, 0], W[:, 0, 1], W[:, 1, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        c00 = np.sqrt(a)
        c10 = b / c00
        s = c - c10 * c10
        ok = (a > 0) & (s > 1e-12 * np.maximum(c, a))
        c11 = np.sqrt(np.where(ok, s, 1.0))
        L = np.zeros_like(W)
        L[:, 0, 0] = np.where(ok, 1.0 / c00, 0.0)
        L[:, 1, 1] = np.where(ok, 1.0 / c11, 0.0)
        L[:, 1, 0] = np.where(ok, -c10 / (c00 * c11), 0.0)
    return L, ok


class FrameResiduals:
    """The whitened interpretation-plane residuals of one frame, with analytic Jacobians.

    Observations are ordered points first, then edges; observation ``o`` owns residuals
    ``2 o`` and ``2 o + 1``. This is the numerical core of :func:`frame_factors`; it is public
    for solvers written outside GTSAM (benchmarks, reference implementations).

    Parameters
    ----------
    model : ArticulatedModel
    camera : Camera
    matches : PackedMatches
        From :func:`monotrack.solve._observations.pack_matches`; or build with
        :meth:`from_matches` from PointMatch / EdgeMatch lists.
    sigma_px : float
        Standard deviation of each pixel coordinate, pixels (an edge with its own
        ``EdgeMatch.sigma_px`` uses that instead).
    weights : array-like, shape (n_observations,), optional
        Non-negative per-observation weights (IRLS); ones by default.
    """

    def __init__(self, model: ArticulatedModel, camera: Camera, matches: PackedMatches,
                 sigma_px: float = 1.0, weights: ArrayLike | None = None):
        self.model = model
        self.camera = camera
        self.matches = matches
        self.sigma_px = float(sigma_px)
        n_p, n_e = matches.n_points, matches.n_edges
        n_obs = self.n_obs = n_p + n_e
        n_rows = 2 * n_obs
        self.n_params = model.n_params
        distorted = bool(np.asarray(camera.dist).any())  # camera.has_distortion, faster
        pixels = np.concatenate([matches.point_pixels, matches.edge_pixels[:, 0],
                                 matches.edge_pixels[:, 1]])
        if distorted:  # d xy / d pixel, (n, 2, 2)
            xy_all = camera.normalized_from_pixels(pixels)
            Dinv_all = np.linalg.inv(_pixel_from_normalized_jacobian(camera, xy_all))
        else:  # as Camera.normalized_from_pixels without distortion
            xy_all = (pixels - (camera.cx, camera.cy)) / (camera.fx, camera.fy)
        self.distorted = distorted
        #: undistorted normalised coordinates of the pixels: points, edge ends a, edge ends b
        self.pixels_normalized = xy_all
        # residual rows (o, b): normal (3,) and d normal / d pixels (3, 4); points use the
        # first 2 pixel coordinates
        self.normals_cam = normals = np.empty((n_obs, 2, 3))
        self.normal_pixel_jac = npj = np.zeros((n_obs, 2, 3, 4))
        if n_p:
            xy = xy_all[:n_p]
            x, y = xy[:, 0], xy[:, 1]
            inv = 1.0 / np.sqrt(1.0 + xy * xy)
            iv, ih = inv[:, 0], inv[:, 1]
            # as Camera.point_plane_normals: horizontal line n = (0, -1, y), vertical
            # (1, 0, -x), normalised
            normals[:n_p, 0, 0] = 0.0
            normals[:n_p, 0, 1] = -ih
            normals[:n_p, 0, 2] = y * ih
            normals[:n_p, 1, 0] = iv
            normals[:n_p, 1, 1] = 0.0
            normals[:n_p, 1, 2] = -x * iv
            # dN = (I - N Nᵀ) dn / |n|: dN_h/dy = (0, y, 1) ih³, dN_v/dx = -(x, 0, 1) iv³
            inv3 = inv ** 3
            if distorted:
                iv3, ih3 = inv3[:, 0], inv3[:, 1]
                dNh = np.stack([np.zeros(n_p), y * ih3, ih3], axis=1)
                dNv = np.stack([-x * iv3, np.zeros(n_p), -iv3], axis=1)
                Dinv = Dinv_all[:n_p]
                npj[:n_p, 0, :, :2] = dNh[:, :, None] * Dinv[:, None, 1, :]
                npj[:n_p, 1, :, :2] = dNv[:, :, None] * Dinv[:, None, 0, :]
            else:
                inv3 /= (-camera.fx, camera.fy)  # d x / d u = 1 / fx, d y / d v = 1 / fy
                iv3, ih3 = inv3[:, 0], inv3[:, 1]
                npj[:n_p, 0, 1, 1] = y * ih3
                npj[:n_p, 0, 2, 1] = ih3
                npj[:n_p, 1, 0, 0] = x * iv3
                npj[:n_p, 1, 2, 0] = iv3
        if n_e:
            xy_a, xy_b = xy_all[n_p:n_p + n_e], xy_all[n_p + n_e:]
            # n = pb x pa = (pb - pa) x pa (as Camera.segment_plane_normals), p = (x, y, 1):
            # (yb - ya, xa - xb, xb ya - yb xa)
            n = np.empty((n_e, 3))
            n[:, :2] = (xy_b - xy_a)[:, ::-1] * (1.0, -1.0)
            n[:, 2] = xy_b[:, 0] * xy_a[:, 1] - xy_b[:, 1] * xy_a[:, 0]
            norm = np.sqrt(np.einsum("ij,ij->i", n, n))
            N = n / norm[:, None]
            normals[n_p:] = N[:, None, :]
            P = (_EYE3 - N[:, :, None] * N[:, None, :]) / norm[:, None, None]
            # d(pb x pa)/d(xa, ya) = [pb]x[:, :2] ; d(pb x pa)/d(xb, yb) = -[pa]x[:, :2]
            K = np.empty((n_e, 3, 4))
            K[:, :2] = _EDGE_K
            K[:, 2, :2] = xy_b[:, ::-1] * (-1.0, 1.0)
            K[:, 2, 2:] = xy_a[:, ::-1] * (1.0, -1.0)
            S = P @ K  # d N / d (xa, ya, xb, yb)
            if distorted:
                S[:, :, :2] = S[:, :, :2] @ Dinv_all[n_p:n_p + n_e]
                S[:, :, 2:] = S[:, :, 2:] @ Dinv_all[n_p + n_e:]
            else:
                S *= (1.0 / camera.fx, 1.0 / camera.fy, 1.0 / camera.fx, 1.0 / camera.fy)
            npj[n_p:] = S[:, None]
        if weights is None:
            self.weights = np.ones(n_obs)
        else:
            w = np.asarray(weights, dtype=float).reshape(-1)
            if w.shape != (n_obs,) or not np.all(np.isfinite(w)) or np.any(w < 0):
                raise InputError(f"expected {n_obs} finite non-negative weights (one per "
                                 f"observation, points first), got shape {w.shape}", None,
                                 "weights")
            self.weights = w
        # the model point of each residual row, (n_obs, 2, 3)
        self.obs_part = np.concatenate([matches.point_parts, matches.edge_parts])
        rpm = self.row_points_model = np.empty((n_obs, 2, 3))
        rpm[:n_p] = matches.points_model[:, None, :]
        rpm[n_p:] = matches.edges_model
        self._npj_rows = npj.reshape(n_rows, 3, 4)
        #: pixel sigma of each observation (points first), pixels
        self.obs_sigmas = matches.observation_sigmas(self.sigma_px)
        self._npj_sigma = np.repeat(self.obs_sigmas, 2)[:, None, None] * self._npj_rows
        # Every output is linear in the 3x4 camera-frame transform M_p of each observed part:
        # a row's residual is d = N · (M_p x) = F_row · vec(M_p), F_row[(i, j)] = x_i N_j with x
        # the homogeneous rest point; its derivative along a camera-frame twist (w, u) is
        # N · (w × M_p x + u). So e and H are one matrix product of the fixed whitened row data
        # with a small per-configuration matrix G (see whitened_jacobian).
        k = model.n_dofs
        n_parts = len(model.part_names)
        # the columns: every part of a model of a few parts (dense), else the observed parts,
        # each in its own block of rows
        self._dense = n_parts <= 4
        if n_parts == 1:
            parts_seen = np.zeros(1, dtype=int)
            row_slot = np.zeros(n_rows, dtype=int)
        elif self._dense:
            parts_seen = _ARANGE[:n_parts]
            row_slot = np.repeat(self.obs_part, 2)
        else:
            row_part = np.repeat(self.obs_part, 2)
            parts_seen = np.flatnonzero(np.bincount(row_part, minlength=n_parts))
            slot = np.zeros(n_parts, dtype=int)
            slot[parts_seen] = np.arange(len(parts_seen))
            row_slot = slot[row_part]
        n_ps = len(parts_seen)
        self._parts_seen = parts_seen
        X = np.ones((n_rows, 4))
        X[:, :3] = rpm.reshape(n_rows, 3)
        if n_ps == 1:
            Xh = X
        else:  # homogeneous rest point in the columns of the row's part, zeros elsewhere
            Xh = np.zeros((n_rows, n_ps, 4))
            Xh[np.arange(n_rows), row_slot] = X
            Xh = Xh.reshape(n_rows, 4 * n_ps)
        self._Xh = Xh
        Nr = normals.reshape(n_rows, 3)
        if self._dense:
            self._blocks = [(None, parts_seen)]
            self._F_blocks = [(Xh[:, :, None] * Nr[:, None, :]).reshape(n_rows, 12 * n_ps)]
        else:
            self._blocks, self._F_blocks = [], []
            for j in range(n_ps):
                idx = np.flatnonzero(row_slot == j)
                self._blocks.append((idx, np.array([j])))
                self._F_blocks.append((X[idx, :, None] * Nr[idx, None, :]).reshape(-1, 12))
        self._kin = _fast_kinematics(model)
        self._gen_mask = self._kin.generator_mask(parts_seen)
        self._n_gen = 6 + k
        self.whitening = None  # (n_obs, 2, 2), set by linearize_noise / set_whitening
        self._cache_key = None
        self._cache = None
        self._jac_key = None
        self._jac = None

    @property
    def part_idx(self) -> np.ndarray:
        """Part index of each model point (points, then both ends of each edge)."""
        m = self.matches
        return np.concatenate([m.point_parts, np.repeat(m.edge_parts, 2)])

    @property
    def points_model(self) -> np.ndarray:
        """Rest model points, shape (n_points + 2 n_edges, 3)."""
        m = self.matches
        return np.concatenate([m.points_model, m.edges_model.reshape(-1, 3)]).reshape(-1, 3)

    @property
    def row_points(self) -> np.ndarray:
        """Index into :attr:`points_model` of each residual row's point, shape (n_obs, 2)."""
        n_p, n_e = self.matches.n_points, self.matches.n_edges
        rows = np.empty((n_p + n_e, 2), dtype=int)
        rows[:n_p] = np.arange(n_p)[:, None]
        rows[n_p:] = (n_p + 2 * np.arange(n_e))[:, None] + _ZERO_ONE
        return rows

    @classmethod
    def from_matches(cls, model: ArticulatedModel, camera: Camera,
                     point_matches: Sequence[PointMatch] = (),
                     edge_matches: Sequence[EdgeMatch] = (), sigma_px: float = 1.0,
                     weights: ArrayLike | None = None) -> "FrameResiduals":
        """Validate the matches (raising :class:`InputError`) and build the residuals."""
        return cls(model, camera, pack_matches(model, point_matches, edge_matches),
                   _check_sigma(sigma_px), weights)

    # ------------------------------------------------------------------ noise
    def residual_covariances(self, cam_T_model: gtsam.Pose3 | ArrayLike,
                             dofs: ArrayLike | None = None) -> np.ndarray:
        """First-order covariance of each observation's two residuals, shape (n_obs, 2, 2), m².

        ``W_o = sigma_px² A_o A_oᵀ``, ``A_o = d(residuals_o)/d(pixels_o)`` at the model points of
        the given configuration.
        """
        Prow = self._rows_cam(as_matrix(cam_T_model), self.model.check_dofs(dofs))[0]
        A = self.residual_pixel_jacobians(Prow)
        return (self.obs_sigmas ** 2)[:, None, None] * (A @ np.swapaxes(A, 1, 2))

    def residual_pixel_jacobians(self, rows_cam: np.ndarray) -> np.ndarray:
        """``d(residuals_o)/d(pixels_o)``, shape (n_obs, 2, 4), metres per pixel.

        Parameters
        ----------
        rows_cam : ndarray, shape (n_obs, 2, 3)
            The camera-frame model point of each residual.

        Pixel order: a point's (u, v) then two zero columns; an edge's (u_a, v_a, u_b, v_b).
        """
        return np.einsum("rj,rjk->rk", np.reshape(rows_cam, (-1, 3)),
                         self._npj_rows).reshape(self.n_obs, 2, 4)

    def linearize_noise(self, cam_T_model: gtsam.Pose3 | ArrayLike,
                        dofs: ArrayLike | None = None) -> None:
        """Fix the whitening at a configuration (the residual covariances there).

        Raises
        ------
        InputError
            If an observation's residual covariance is singular there (a model point at the
            optical centre, or an edge seen end-on), naming the observation.
        """
        self._linearize_noise(as_matrix(cam_T_model), self.model.check_dofs(dofs))

    def _linearize_noise(self, T: np.ndarray, q: np.ndarray) -> None:
        """:meth:`linearize_noise` without checks (inner loop)."""
        self.set_whitening(self._whitening_at(T, q))

    def _whitening_at(self, T: np.ndarray, q: np.ndarray) -> np.ndarray:
        """The whitening ``L`` (n_obs, 2, 2) of the residual covariances at a configuration."""
        rows = self._rows_cam(T, q)[0].reshape(-1, 3)
        A = np.einsum("rj,rjk->rk", rows, self._npj_sigma).reshape(self.n_obs, 2, 4)  # sigma A
        ac = np.einsum("oak,oak->oa", A, A)
        a, c = ac[:, 0], ac[:, 1]
        b = np.einsum("ok,ok->o", A[:, 0], A[:, 1])
        # W = [[a, b], [b, c]]: L = [[1/sqrt(a), 0], [-b/(a sqrt(s)), 1/sqrt(s)]], s = c - b²/a
        # (the checks of _whitening_2x2 on failure)
        if a.min() > 0.0:
            inv_a = 1.0 / a
            s = c - b * b * inv_a
            if (s > 1e-12 * np.maximum(c, a)).all():
                L = np.zeros((self.n_obs, 2, 2))
                L[:, 0, 0] = np.sqrt(inv_a)
                l11 = L[:, 1, 1] = 1.0 / np.sqrt(s)
                L[:, 1, 0] = -b * inv_a * l11
                return L
        L, ok = _whitening_2x2(A @ np.swapaxes(A, 1, 2))
        o = int(np.flatnonzero(~ok)[0])
        n_p = self.matches.n_points
        name = f"point_matches[{o}]" if o < n_p else f"edge_matches[{o - n_p}]"
        raise InputError("the residual covariance is singular at this pose (a model point "
                         "at the optical centre, or an edge seen end-on)", None, name)

    def set_whitening(self, L: ArrayLike) -> None:
        """Whiten with ``sqrt(weights) · L`` (L: shape (n_obs, 2, 2), ``L W Lᵀ = I``)."""
        self.whitening = np.asarray(L, dtype=float)
        WL = np.sqrt(self.weights)[:, None, None] * self.whitening
        self._WL = WL
        # whitened row data of each block: the 2x2 WL of an observation mixes its two rows
        self._Fw_blocks = []
        for (idx, _), Fb in zip(self._blocks, self._F_blocks):
            if idx is None:
                Fw = np.matmul(WL, Fb.reshape(self.n_obs, 2, -1))
            else:
                o = idx[0::2] // 2
                Fw = np.matmul(WL[o], Fb.reshape(len(o), 2, -1))
            self._Fw_blocks.append(Fw.reshape(-1, Fb.shape[1]))
        self._jac_key = None

    def set_weights(self, weights: ArrayLike) -> None:
        """Replace the per-observation weights (keeps the noise linearisation)."""
        self.weights = np.asarray(weights, dtype=float)
        if self.whitening is not None:
            self.set_whitening(self.whitening)

    # ------------------------------------------------------------------ evaluation
    def _state(self, T: np.ndarray, q: np.ndarray, key: tuple | None = None):
        """Kinematics, the transposed 3x4 transforms of the observed parts (n_ps, 12) and the
        transforms (n_ps, 3, 4) (cached for the last configuration)."""
        if key is None:
            key = (T.tobytes(), q.tobytes())
        if key == self._cache_key:
            return self._cache
        kin = self._kin(T, q)
        Tp = kin[0][self._parts_seen, :3, :]
        Mt = Tp.transpose(0, 2, 1).reshape(-1, 12)
        self._cache_key, self._cache = key, (kin, Mt, Tp)
        return self._cache

    def _apply(self, blocks: list, G: np.ndarray, rows_per: int) -> np.ndarray:
        """Stack ``block @ G[slots]`` over the row blocks, in row order (G: (n_ps, 12, ...))."""
        if self._dense:
            return blocks[0] @ G.reshape((-1,) + G.shape[2:])
        out = np.empty((2 * self.n_obs, rows_per) + G.shape[2:])
        for (idx, slots), Bk in zip(self._blocks, blocks):
            out[idx] = (Bk @ G[slots[0]]).reshape((len(idx), rows_per) + G.shape[2:])
        return out

    def _rows_cam(self, T: np.ndarray, q: np.ndarray):
        """Camera-frame point of each residual row (n_obs, 2, 3) and the kinematics."""
        kin, Mt, _ = self._state(T, q)
        rows = (self._Xh @ Mt.reshape(-1, 4, 3).reshape(-1, 3)).reshape(self.n_obs, 2, 3)
        return rows, kin

    def points_cam(self, T: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Camera-frame model points, shape (n_points + 2 n_edges, 3) (no checks)."""
        rows = self._rows_cam(T, q)[0]
        n_p = self.matches.n_points
        return np.concatenate([rows[:n_p, 0], rows[n_p:].reshape(-1, 3)])

    def residuals(self, T: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Unwhitened signed distances, shape (n_obs, 2), metres."""
        rows = self._rows_cam(T, q)[0]
        return np.einsum("obj,obj->ob", self.normals_cam, rows)

    def residuals_jacobian(self, T: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unwhitened distances (n_obs, 2) and their Jacobian (n_obs, 2, 6 + k).

        The reference path, through ``model.points_cam_jacobian`` (slower than the whitened one).
        """
        kin = self.model.kinematics_unchecked(T, q)
        P_c, J = self.model.points_cam_jacobian(kin, self.part_idx, self.points_model)
        r = np.einsum("obj,obj->ob", self.normals_cam, P_c[self.row_points])
        H = np.einsum("obj,objk->obk", self.normals_cam, J[self.row_points])
        return r, H

    def _distances(self, T: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Unwhitened signed distances, (n_obs, 2) (as :meth:`residuals`, inner loop)."""
        return self._apply(self._F_blocks, self._state(T, q)[1], 1).reshape(self.n_obs, 2)

    def whitened(self, T: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Whitened residual vector, shape (2 n_obs,)."""
        return self._apply(self._Fw_blocks, self._state(T, q)[1], 1).reshape(-1)

    def whitened_jacobian(self, T: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Whitened residuals (2 n_obs,) and Jacobian (2 n_obs, 6 + k).

        The arrays are cached for the last configuration: do not modify them in place.

        A parameter moves the camera-frame points along a camera-frame twist ``(w, u)``:
        ``dP = w × P + u``. Pose rotation ``omega_c``: ``w = R e_c``, ``u = t × w``; pose
        translation ``v_c``: ``w = 0``, ``u = R e_c``; a rotation DOF (axis ``a`` through ``c``,
        camera frame): ``w = a``, ``u = c × a``; a translation DOF: ``w = 0``, ``u = a`` (and 0
        for the parts its joint does not move). A row's derivative ``N · (w × P + u)`` is linear
        in ``[w]x M_p + u e_4ᵀ`` (M_p the part's 3x4 camera transform), so ``[e, H]`` is one
        product of the fixed whitened row data with a (12 n_parts, 7 + k) matrix.
        """
        key = (T.tobytes(), q.tobytes())
        if key == self._jac_key:
            return self._jac
        kin, Mt, Tp = self._state(T, q, key)
        n_gen = self._n_gen
        W, O, U = self._kin.generators(kin, T)
        S = (W @ _SKEW_BASIS).reshape(n_gen, 3, 3)  # [w]x
        Y = S @ Tp[:, None]  # [w]x M_p, (n_ps, n_gen, 3, 4)
        Y[:, :, :, 3] += U - (S @ O[:, :, None])[:, :, 0]  # + u - w x o
        Y *= self._gen_mask
        G = np.empty((len(Tp), 12, 1 + n_gen))
        G[:, :, 0] = Mt
        G[:, :, 1:] = Y.transpose(0, 3, 2, 1).reshape(len(Tp), 12, n_gen)
        out = self._apply(self._Fw_blocks, G, 1).reshape(2 * self.n_obs, 1 + n_gen)
        e = np.ascontiguousarray(out[:, 0])
        H = out[:, 1:]
        self._jac_key, self._jac = key, (e, H)
        return e, H


_KINEMATICS_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _fast_kinematics(model: ArticulatedModel) -> "_FastKinematics":
    """One :class:`_FastKinematics` per model (models are not modified after construction)."""
    kin = _KINEMATICS_CACHE.get(model)
    if kin is None:
        kin = _KINEMATICS_CACHE[model] = _FastKinematics(model)
    return kin


class _FastKinematics:
    """Camera-frame forward kinematics for the inner loop (no checks, few NumPy calls).

    ``kin(T, q)`` returns ``(cam_T_parts (n_parts, 4, 4), before (k, 4, 4))``, ``before[s]``
    the camera-frame transform just before DOF s's joint; :meth:`generators` gives the
    camera-frame twists of the 6 + k parameters. The same quantities as
    ``ArticulatedModel.kinematics``.
    """

    def __init__(self, model: ArticulatedModel):
        self.n_parts = len(model.part_names)
        k = self.k = model.n_dofs
        self.topo = list(model.topological_order)
        self.parent = [int(p) for p in model.parent_indices]
        self.joint = [list(js) for js in model.part_dofs]
        self.rot = np.array([d.type == "rotation" for d in model.dofs], dtype=bool)
        axis = np.array([d.axis for d in model.dofs], dtype=float).reshape(k, 3)
        center = np.array([d.center if d.type == "rotation" else np.zeros(3)
                           for d in model.dofs], dtype=float).reshape(k, 3)
        self.center = center
        self.trans_axis = axis * (~self.rot)[:, None]
        K = skew(axis) * self.rot[:, None, None]  # zero for translations
        K2 = K @ K
        # joint transform J_s = I + sin(q) Kh + (1 - cos(q)) K2h + q Th (Rodrigues about the
        # axis through the centre c: R c offset c - R_s c; translation q a): basis (k, 3, 16)
        basis = np.zeros((k, 3, 4, 4))
        basis[:, 0, :3, :3] = K
        basis[:, 0, :3, 3] = -(K @ center[:, :, None])[:, :, 0]
        basis[:, 1, :3, :3] = K2
        basis[:, 1, :3, 3] = -(K2 @ center[:, :, None])[:, :, 0]
        basis[:, 2, :3, 3] = axis * (~self.rot)[:, None]
        self.basis = basis.reshape(k, 3, 16)
        self.coef = np.empty((k, 1, 3))
        self.eye16 = np.eye(4).reshape(16)
        # (axis, 0) and (center, 1) columns, for the axes and centres in the camera frame
        self.V = np.zeros((k, 4, 2))
        self.V[:, :3, 0] = axis
        self.V[:, :3, 1] = center
        self.V[:, 3, 1] = 1.0
        self.sel = np.zeros((k, 2, 3))  # (axis, centre) -> (w, o, u)
        self.sel[:, 0, 0] = self.rot
        self.sel[:, 1, 1] = 1.0
        self.sel[:, 0, 2] = ~self.rot
        self.chain = [(i, self.parent[i], self.joint[i]) for i in self.topo]
        self.moves = model.dof_moves
        self._masks: dict = {}

    def __call__(self, T: np.ndarray, q: np.ndarray):
        Tp = np.empty((self.n_parts, 4, 4))
        before = np.empty((self.k, 4, 4))
        if self.k:
            coef = self.coef.copy()
            coef[:, 0, 0] = np.sin(q)
            coef[:, 0, 1] = 1.0 - np.cos(q)
            coef[:, 0, 2] = q
            J = (np.matmul(coef, self.basis) + self.eye16).reshape(-1, 4, 4)
        for i, par, joints in self.chain:
            G = T if par < 0 else Tp[par]
            for s in joints:
                before[s] = G
                G = G @ J[s]
            Tp[i] = G
        return Tp, before

    def generator_mask(self, parts: np.ndarray) -> np.ndarray:
        """(n, 6 + k, 1, 1): 1 where a parameter moves the part (pose: all; DOF s: the parts
        below its joint), cached per set of parts."""
        key = parts.tobytes()
        mask = self._masks.get(key)
        if mask is None:
            mask = np.ones((len(parts), 6 + self.k, 1, 1))
            if self.k:
                mask[:, 6:, 0, 0] = self.moves[parts]
            if len(self._masks) >= 256:  # bounded (many parts, many observed subsets)
                self._masks.clear()
            self._masks[key] = mask
        return mask

    def generators(self, kin, T: np.ndarray) -> np.ndarray:
        """The camera-frame twists ``dP = w × (P − o) + u`` of the 6 + k parameters.

        Returns ``(w, o, u)``, shape (3, 6 + k, 3): pose rotation ``omega_c``: ``w = R e_c``,
        ``o = t``; pose translation ``v_c``: ``u = R e_c``; a rotation DOF: ``w`` its axis,
        ``o`` its centre; a translation DOF: ``u`` its axis (zeros elsewhere).
        """
        WOU = np.zeros((3, 6 + self.k, 3))
        WOU[0, :3] = T[:3, :3].T
        WOU[1, :3] = T[:3, 3]
        WOU[2, 3:6] = T[:3, :3].T
        if self.k:  # (axis, centre) of each DOF in the camera frame, then to (w, o, u)
            WOU[:, 6:] = (kin[1][:, :3, :] @ self.V @ self.sel).transpose(2, 0, 1)
        return WOU


class _FrameFactorError:
    """The CustomFactor callback: reads the keys, lazily linearises the noise, fills Jacobians."""

    def __init__(self, residuals: FrameResiduals, pose_key: int, dofs_key: int | None):
        self.residuals = residuals
        self.pose_key = pose_key
        self.dofs_key = dofs_key
        self._empty = np.zeros(0)

    def __call__(self, this: gtsam.CustomFactor, values: gtsam.Values,
                 jacobians: list | None) -> np.ndarray:
        T = values.atPose3(self.pose_key).matrix()
        q = self._empty if self.dofs_key is None else values.atVector(self.dofs_key)
        res = self.residuals
        if res.whitening is None:
            res._linearize_noise(T, q)
        if jacobians is None:
            return res.whitened(T, q)
        e, H = res.whitened_jacobian(T, q)
        jacobians[0] = H[:, :6]
        if self.dofs_key is not None:
            jacobians[1] = H[:, 6:]
        return e


def make_frame_factor(residuals: FrameResiduals, pose_key: int,
                      dofs_key: int | None, cam_T_world: gtsam.Pose3 | None = None
                      ) -> gtsam.CustomFactor:
    """Wrap :class:`FrameResiduals` as one gtsam.CustomFactor (internal); with
    ``cam_T_world``, ``pose_key`` is ``world_T_model`` (:class:`monotrack.solve._rig.InCamera`)."""
    keys = [pose_key] if dofs_key is None else [pose_key, dofs_key]
    m = 2 * residuals.n_obs
    error = _FrameFactorError(residuals, pose_key, dofs_key)
    if cam_T_world is not None:
        from monotrack.solve._rig import InCamera

        error = InCamera(error, cam_T_world, pose_key)
    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(m), keys, error)


def frame_factors(model: ArticulatedModel, camera: Camera,
                  point_matches: Sequence[PointMatch] = (),
                  edge_matches: Sequence[EdgeMatch] = (),
                  pose_key: int = gtsam.symbol("x", 0),
                  dofs_key: int | None = gtsam.symbol("q", 0),
                  sigma_px: float = 1.0, weights: ArrayLike | None = None, *,
                  cam_T_model: gtsam.Pose3 | ArrayLike | None = None,
                  dofs: ArrayLike | None = None,
                  cam_T_world: gtsam.Pose3 | ArrayLike | None = None
                  ) -> list[gtsam.NonlinearFactor]:
    """The measurement factors of one frame, for use in any GTSAM graph.

    All residuals of the frame are held in one ``gtsam.CustomFactor`` (a Python callback costs
    tens of microseconds; one per observation would dominate the solve). Its error is the
    vector of whitened interpretation-plane distances ``L_o (N · P_c)`` (see the module
    docstring), 2 per observation, points first then edges, with a ``noiseModel.Unit``.

    Parameters
    ----------
    model : ArticulatedModel
    camera : Camera
    point_matches : sequence of PointMatch
    edge_matches : sequence of EdgeMatch
    pose_key : int
        Key of the root pose, a gtsam.Pose3 ``cam_T_model``.
    dofs_key : int or None
        Key of the DOF vector (``gtsam.Values.insert(key, ndarray (k,))``, ``model.dof_names``
        order). Ignored (no DOF variable) when the model has no DOFs.
    sigma_px : float
        Standard deviation of each pixel coordinate, pixels (> 0).
    weights : array-like, shape (n_points + n_edges,), optional
        Per-observation weights (IRLS), points first; ones by default.
    cam_T_model, dofs : optional
        The configuration at which the residual covariances (which grow with depth) are
        linearised. If omitted, they are linearised at the values of the factor's first
        evaluation (in an optimiser: the initial estimate) and then kept. ``cam_T_model`` is
        in this camera's frame also when ``cam_T_world`` is given.
    cam_T_world : gtsam.Pose3 or array-like (4, 4), optional
        A camera of a rig (:class:`monotrack.camera.Rig`): ``pose_key`` is then the body's
        ``world_T_model`` and the factor is evaluated at ``cam_T_world · world_T_model``
        (same Jacobians: docs/rig.md).

    Returns
    -------
    factors : list of gtsam.NonlinearFactor
        Empty if there are no observations.

    Raises
    ------
    InputError
        On malformed observations, ``sigma_px <= 0`` or bad weights.
    """
    sigma_px = _check_sigma(sigma_px)
    packed = pack_matches(model, point_matches, edge_matches)
    if packed.n_observations == 0:
        return []
    res = FrameResiduals(model, camera, packed, sigma_px, weights)
    if cam_T_model is not None:
        res.linearize_noise(cam_T_model, dofs)
    return [make_frame_factor(res, pose_key, dofs_key if model.n_dofs else None,
                              None if cam_T_world is None else as_pose3(cam_T_world))]


def _check_sigma(sigma_px) -> float:
    try:
        s = float(sigma_px)
    except (TypeError, ValueError):
        raise InputError(f"expected a positive number of pixels, got {sigma_px!r}", None,
                         "sigma_px") from None
    if not math.isfinite(s) or s <= 0:
        raise InputError(f"expected a positive number of pixels, got {sigma_px!r}", None,
                         "sigma_px")
    return s
