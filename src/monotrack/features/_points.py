"""Textured points: affine-warped patches, ZNCC search with sub-pixel peaks, predicted local warps.

docs/method.md §3.1 (paper 4.1). The reference texture of a point is a (2n+1)² grey-level patch taken
in the frame where the point was picked. In frame k the *search region* of the current image is
warped into the reference patch's frame through the predicted local affine map (the paper rotates
the window by the in-plane angle ``a``; the full 2x2 warp also carries scale and foreshortening),
so the template stays the undistorted reference patch and zero-mean NCC is evaluated at every
integer offset with ``cv2.matchTemplate(..., TM_CCOEFF_NORMED)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike

from monotrack.errors import InputError
from monotrack.features._validate import check_array, check_image, check_number, check_positive_int

__all__ = [
    "PointMatches",
    "affine_from_rotation",
    "affine_rotation",
    "extract_patch",
    "extract_patches",
    "local_affine",
    "match_points",
]

#: Why a point match was rejected (``PointMatches.reason``); ``"ok"`` when accepted.
REASONS = ("ok", "flat_reference", "outside_image", "border", "low_score", "ambiguous")


def _sample_affine(image32: np.ndarray, centers: np.ndarray, warps: np.ndarray, half: int,
                   border: int = cv2.BORDER_REPLICATE) -> np.ndarray:
    """Bilinear samples ``image(center + A @ d)`` for d on the (2h+1)² grid, stacked, (m, S, S)."""
    r = np.arange(-half, half + 1, dtype=np.float32)
    du, dv = r[None, None, :], r[None, :, None]                   # column = u, row = v
    m, s = centers.shape[0], 2 * half + 1
    c = centers.astype(np.float32)
    a = warps.astype(np.float32)
    map_x = (c[:, 0, None, None] + a[:, 0, 0, None, None] * du + a[:, 0, 1, None, None] * dv)
    map_y = (c[:, 1, None, None] + a[:, 1, 0, None, None] * du + a[:, 1, 1, None, None] * dv)
    map_x = map_x.reshape(m * s, s)
    map_y = map_y.reshape(m * s, s)
    out = cv2.remap(image32, map_x, map_y, interpolation=cv2.INTER_LINEAR, borderMode=border)
    return out.reshape(m, s, s)


def _check_warps(warps, m: int, name: str = "warps") -> np.ndarray:
    if warps is None:
        return np.broadcast_to(np.eye(2), (m, 2, 2)).copy()
    arr = np.asarray(warps, dtype=float)
    if arr.shape == (2, 2):
        arr = np.broadcast_to(arr, (m, 2, 2)).copy()
    return check_array(arr, (m, 2, 2), name)


def extract_patches(image: ArrayLike, centers: ArrayLike, warps: ArrayLike | None,
                    half_size: int) -> np.ndarray:
    """Sample (2n+1)² patches around sub-pixel centres through local affine maps.

    ``patch[k, i, j] = image(centers[k] + warps[k] @ (j - n, i - n))``, bilinear; outside the image
    the border pixel is replicated.

    Parameters
    ----------
    image : array-like, shape (H, W)
        Grey-level image (any numeric dtype).
    centers : array-like, shape (m, 2)
        Patch centres (u, v), pixels.
    warps : array-like, shape (m, 2, 2) or (2, 2), or None
        Maps a pixel offset in the patch to a pixel offset in ``image``; None for the identity.
    half_size : int
        n, the patch is (2n+1) x (2n+1).

    Returns
    -------
    patches : ndarray, shape (m, 2n+1, 2n+1), float32
    """
    img = check_image(image)
    c = check_array(centers, (-1, 2), "centers")
    n = check_positive_int(half_size, "half_size", 0)
    A = _check_warps(warps, c.shape[0])
    if c.shape[0] == 0:
        return np.zeros((0, 2 * n + 1, 2 * n + 1), np.float32)
    return _sample_affine(img, c, A, n)


def extract_patch(image: ArrayLike, center: ArrayLike, A: ArrayLike | None,
                  half_size: int) -> np.ndarray:
    """One (2n+1)² patch around a sub-pixel centre through a local affine map.

    See :func:`extract_patches`.

    Parameters
    ----------
    image : array-like, shape (H, W)
    center : array-like, shape (2,)
        (u, v), pixels.
    A : array-like, shape (2, 2), or None
        Pixel offsets of the reference patch -> pixel offsets in ``image``.
    half_size : int

    Returns
    -------
    patch : ndarray, shape (2n+1, 2n+1), float32
    """
    c = check_array(center, (2,), "center")
    warps = None if A is None else check_array(A, (2, 2), "A")[None]
    return extract_patches(image, c[None], warps, half_size)[0]


@dataclass(frozen=True)
class PointMatches:
    """Result of :func:`match_points` for m points.

    Attributes
    ----------
    pixels : ndarray, shape (m, 2)
        Matched sub-pixel positions (u, v) in the current image; NaN where nothing was found.
    score : ndarray, shape (m,)
        ZNCC at the peak (with ``refine_steps``, the best of the finest stencil), in [-1, 1]; NaN
        when not evaluated.
    second_score : ndarray, shape (m,)
        Best other local maximum outside the peak's neighbourhood (-1 when there is none).
    ok : ndarray of bool, shape (m,)
        Accepted matches.
    reason : ndarray of str, shape (m,)
        ``"ok"`` or why the match was rejected: ``"flat_reference"``, ``"outside_image"``,
        ``"border"`` (peak on the search-window border), ``"low_score"``, ``"ambiguous"``.
    """

    pixels: np.ndarray
    score: np.ndarray
    second_score: np.ndarray
    ok: np.ndarray
    reason: np.ndarray


def _subpixel_peaks(z: np.ndarray) -> np.ndarray:
    """Sub-pixel offsets (dx, dy) of peaks from 3x3 neighbourhoods ``z`` (m, 3, 3) (row = y).

    Newton step on the quadratic through the centre with central-difference gradient and Hessian
    (this interpolates the cross and uses the corners only for the mixed term; a least-squares
    quadratic over all nine values measured 1.5x larger errors on ZNCC peaks of smooth texture).
    Where the Hessian is not negative definite or the vertex leaves the neighbourhood: two 1D
    parabolas clipped to half a pixel.
    """
    gx = 0.5 * (z[:, 1, 2] - z[:, 1, 0])
    gy = 0.5 * (z[:, 2, 1] - z[:, 0, 1])
    hxx = z[:, 1, 2] - 2.0 * z[:, 1, 1] + z[:, 1, 0]
    hyy = z[:, 2, 1] - 2.0 * z[:, 1, 1] + z[:, 0, 1]
    hxy = 0.25 * (z[:, 2, 2] - z[:, 2, 0] - z[:, 0, 2] + z[:, 0, 0])
    det = hxx * hyy - hxy * hxy
    with np.errstate(divide="ignore", invalid="ignore"):
        dx = -(hyy * gx - hxy * gy) / det
        dy = -(hxx * gy - hxy * gx) / det
        good = (hxx < 0) & (det > 0) & (np.abs(dx) <= 1.0) & (np.abs(dy) <= 1.0)
        fx = np.where(hxx < 0, -gx / hxx, 0.0)
        fy = np.where(hyy < 0, -gy / hyy, 0.0)
    fx = np.clip(np.nan_to_num(fx), -0.5, 0.5)
    fy = np.clip(np.nan_to_num(fy), -0.5, 0.5)
    return np.stack([np.where(good, dx, fx), np.where(good, dy, fy)], axis=1)


_STENCIL = np.array([[dx, dy] for dy in (-1.0, 0.0, 1.0) for dx in (-1.0, 0.0, 1.0)])   # row-major 3x3


def _refine_offsets(img: np.ndarray, ref: np.ndarray, P: np.ndarray, A: np.ndarray, d: np.ndarray,
                    steps: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Refine offsets ``d`` (reference-patch pixels) on finer 3x3 stencils around the estimate.

    For each step h, ZNCC is evaluated directly (numpy) for windows centred at
    ``P + A (d + h s)``, s in {-1, 0, 1}^2, and ``d`` moves to the vertex of the quadratic through
    them. Re-centring the samples on the estimate makes them nearly symmetric about the true peak,
    which cancels most of the bias of a quadratic fitted to a non-quadratic peak on the integer
    grid (``benchmarks/features_speed.py --accuracy``: worst point of 30 over 16 runs on textures
    of 4-24 px wavelengths, 0.23 px without, 0.043 px with one 1/3 px stencil).
    Returns the refined offsets and the best ZNCC of the last stencil.
    """
    q, k = ref.shape[0], ref.shape[1]
    tc = ref.reshape(q, -1).astype(np.float64)
    tc -= tc.mean(axis=1, keepdims=True)
    tn = np.einsum("qi,qi->q", tc, tc)
    for h in steps:
        off = d[:, None, :] + h * _STENCIL[None]                      # (q, 9, 2)
        centers = P[:, None, :] + np.einsum("qij,qsj->qsi", A, off)
        w = _sample_affine(img, centers.reshape(-1, 2), np.repeat(A, 9, axis=0), k // 2)
        w = w.reshape(q, 9, -1).astype(np.float64)
        w -= w.mean(axis=2, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            z = np.einsum("qsi,qi->qs", w, tc) / np.sqrt(np.einsum("qsi,qsi->qs", w, w) * tn[:, None])
        z = np.nan_to_num(z, nan=-1.0).reshape(q, 3, 3)
        d = d + h * _subpixel_peaks(z)
    return d, z.reshape(q, 9).max(axis=1)


def match_points(image: ArrayLike, ref_patches: ArrayLike, predicted_pixels: ArrayLike,
                 warps: ArrayLike | None, search_half: int, *, min_score: float = 0.8,
                 ambiguity_ratio: float = 0.9, exclusion_radius: int = 3,
                 min_patch_std: float = 2.0,
                 refine_steps: tuple[float, ...] = (1.0 / 3.0,)) -> PointMatches:
    """Find reference patches near their predicted projections by warped ZNCC search.

    For point k the current image is sampled on the grid ``predicted[k] + warps[k] @ d``,
    ``d`` in [-(n+t), n+t]², i.e. the search region is warped into the reference patch's frame, and
    ZNCC (``cv2.TM_CCOEFF_NORMED``) is evaluated at the (2t+1)² integer offsets. The best offset is
    refined by a quadratic on its 3x3 neighbourhood (then on finer stencils, ``refine_steps``) and
    mapped back through the warp.

    Parameters
    ----------
    image : array-like, shape (H, W)
        Current grey-level image.
    ref_patches : array-like, shape (m, 2n+1, 2n+1)
        Reference textures, e.g. from :func:`extract_patches` in the reference frame.
    predicted_pixels : array-like, shape (m, 2)
        Predicted projections (u, v), pixels; rows with NaN are rejected as ``"outside_image"``.
    warps : array-like, shape (m, 2, 2) or (2, 2), or None
        Predicted local affine maps (reference patch offsets -> current image offsets), e.g. from
        :func:`local_affine`; None for the identity (no rotation, no scale).
    search_half : int
        t, the search window holds (2t+1)² candidate positions (in reference-patch pixels).
    min_score : float
        Reject peaks whose ZNCC is below this.
    ambiguity_ratio : float
        Reject when the best other local maximum, farther than ``exclusion_radius`` (Chebyshev,
        grid steps) from the peak, scores above ``ambiguity_ratio * score``.
    exclusion_radius : int
        Radius of the peak's own neighbourhood for the ambiguity test.
    min_patch_std : float
        Reject reference patches whose standard deviation (image intensity units) is below this;
        candidate windows below it are never peaks either.
    refine_steps : tuple of float
        Refine the sub-pixel peak on 3x3 stencils of these spacings (reference-patch pixels),
        re-centred on the estimate each time; each step costs 9 window evaluations per point.
        The default single third-of-a-pixel stencil cuts the errors about 3x (``(0.5, 0.25)``
        a little more, for twice the cost); ``()`` for the integer-grid quadratic only.

    Returns
    -------
    PointMatches
        Sub-pixel positions, scores, acceptance flags and reasons. A peak is rejected as
        ``"border"`` when its 3x3 neighbourhood is not entirely inside the evaluated window, so a
        point whose true position lies outside the window never yields an accepted border peak.
    """
    img = check_image(image)
    ref = np.asarray(ref_patches, dtype=np.float32)
    if ref.ndim != 3 or ref.shape[1] != ref.shape[2] or ref.shape[1] % 2 != 1:
        raise InputError(f"expected patches with shape (m, 2n+1, 2n+1), got shape {ref.shape}",
                         field="ref_patches")
    m, n = ref.shape[0], ref.shape[1] // 2
    pred = check_array(predicted_pixels, (m, 2), "predicted_pixels", finite=False)
    A = _check_warps(warps, m)
    t = check_positive_int(search_half, "search_half", 1)
    min_score = check_number(min_score, "min_score", -1.0, 1.0)
    ambiguity_ratio = check_number(ambiguity_ratio, "ambiguity_ratio", 0.0, 1.0)
    exclusion_radius = check_positive_int(exclusion_radius, "exclusion_radius", 1)
    min_patch_std = check_number(min_patch_std, "min_patch_std", 0.0)
    if not np.all(np.isfinite(ref)):
        raise InputError("expected finite values", field="ref_patches")

    pixels = np.full((m, 2), np.nan)
    score = np.full(m, np.nan)
    second = np.full(m, -1.0)
    reason = np.full(m, "ok", dtype=object)
    if m == 0:
        return PointMatches(pixels, score, second, np.zeros(0, bool), reason.astype(str))

    flat = ref.reshape(m, -1).std(axis=1) < min_patch_std
    finite = np.all(np.isfinite(pred), axis=1)
    reason[flat] = "flat_reference"
    reason[~finite & ~flat] = "outside_image"
    todo = np.flatnonzero(~flat & finite)
    if todo.size == 0:
        return PointMatches(pixels, score, second, np.zeros(m, bool), reason.astype(str))

    big = n + t
    S, T = 2 * big + 1, 2 * t + 1
    P, Aq = pred[todo], A[todo]
    regions = _sample_affine(img, P, Aq, big)                       # (q, S, S)

    # Windows whose footprint is not inside the image, or that are flat, cannot be peaks.
    h, w = img.shape
    off = np.arange(-t, t + 1, dtype=float)
    # The footprint of the window at offset s is P + A (s + [-n, n]^2); its extent along u and v
    # is that of the centre P + A s plus +-n (|A_0| + |A_1|) (the corners of an affine square).
    ext = n * (np.abs(Aq[:, :, 0]) + np.abs(Aq[:, :, 1]))            # (q, 2)
    cu = P[:, 0, None, None] + Aq[:, 0, 0, None, None] * off[None, None, :] \
        + Aq[:, 0, 1, None, None] * off[None, :, None]
    cv = P[:, 1, None, None] + Aq[:, 1, 0, None, None] * off[None, None, :] \
        + Aq[:, 1, 1, None, None] * off[None, :, None]
    eu, ev = ext[:, 0, None, None], ext[:, 1, None, None]
    inside = (cu - eu >= 0) & (cu + eu <= w - 1) & (cv - ev >= 0) & (cv + ev <= h - 1)
    # Window variances by box filters over the stacked regions (centred first for precision; the
    # windows read below never straddle two regions).
    rc = (regions - regions.mean(axis=(1, 2), keepdims=True)).reshape(-1, S)
    k = 2 * n + 1
    mean = cv2.blur(rc, (k, k), borderType=cv2.BORDER_REFLECT)
    mean2 = cv2.blur(rc * rc, (k, k), borderType=cv2.BORDER_REFLECT)
    var = (mean2 - mean * mean).reshape(-1, S, S)[:, n:n + T, n:n + T]
    usable = inside & (var >= min_patch_std ** 2)

    scores = np.empty((todo.size, T, T), np.float32)
    for j, i in enumerate(todo):
        scores[j] = cv2.matchTemplate(regions[j], ref[i], cv2.TM_CCOEFF_NORMED)
    scores = np.where(usable, np.clip(scores, -1.0, 1.0), -np.inf)

    flat_idx = scores.reshape(todo.size, -1).argmax(axis=1)
    pr, pc = np.divmod(flat_idx, T)
    best = scores.reshape(todo.size, -1)[np.arange(todo.size), flat_idx]
    none = ~np.isfinite(best)

    # Border: the peak's 3x3 neighbourhood must be evaluated (inside the grid and usable).
    padded = np.pad(np.isfinite(scores), ((0, 0), (1, 1), (1, 1)), constant_values=False)
    rows = pr[:, None, None] + np.arange(3)[None, :, None]
    cols = pc[:, None, None] + np.arange(3)[None, None, :]
    q_idx = np.arange(todo.size)[:, None, None]
    border = ~np.all(padded[q_idx, rows, cols], axis=(1, 2)) & ~none

    # Second-best local maximum outside the peak's neighbourhood.
    filled = np.where(np.isfinite(scores), scores, -2.0).astype(np.float32)
    # One dilation over the stacked maps, separated by rows of -2 so that they do not mix.
    sep = np.pad(filled, ((0, 0), (0, 1), (0, 0)), constant_values=-2.0)
    dil = cv2.dilate(sep.reshape(-1, T), np.ones((3, 3), np.uint8),
                     borderType=cv2.BORDER_CONSTANT, borderValue=-2.0)
    dil = dil.reshape(todo.size, T + 1, T)[:, :T]
    is_max = (filled >= dil) & np.isfinite(scores)
    rr, cc = np.meshgrid(np.arange(T), np.arange(T), indexing="ij")
    far = (np.maximum(np.abs(rr[None] - pr[:, None, None]), np.abs(cc[None] - pc[:, None, None]))
           > exclusion_radius)
    sec = np.where(is_max & far, filled, -1.0).reshape(todo.size, -1).max(axis=1)
    sec = np.maximum(sec, -1.0)

    # Sub-pixel refinement where the neighbourhood exists.
    z = np.pad(filled, ((0, 0), (1, 1), (1, 1)), constant_values=-2.0)[q_idx, rows, cols]
    sub = _subpixel_peaks(z.astype(np.float64))
    d = np.stack([pc - t, pr - t], axis=1).astype(float) + sub
    steps = tuple(check_number(h, "refine_steps", 1e-3, 1.0) for h in refine_steps)
    if steps:
        good = ~none & ~border
        if np.any(good):
            d[good], fine = _refine_offsets(img, ref[todo][good], P[good], Aq[good], d[good], steps)
            best[good] = np.maximum(best[good], fine)
    found = P + np.einsum("qij,qj->qi", Aq, d)

    score[todo] = np.where(none, np.nan, best)
    second[todo] = sec
    res = np.full(todo.size, "ok", dtype=object)
    res[best < min_score] = "low_score"
    res[border] = "border"
    res[sec > ambiguity_ratio * best] = "ambiguous"       # an equal peak elsewhere: say so
    res[none] = "outside_image"
    reason[todo] = res
    ok = reason == "ok"
    pixels[todo] = np.where(none[:, None], np.nan, found)
    return PointMatches(pixels, score, second, ok, reason.astype(str))


def _as_stack(value, m: int | None, shape: tuple, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape == shape:
        arr = arr[None]
    return check_array(arr, (-1,) + shape, name)


def local_affine(points_model: ArrayLike, normals_model: ArrayLike, ref_cam_T_part: ArrayLike,
                 cur_cam_T_part: ArrayLike, fx: float, fy: float) -> np.ndarray:
    """Predicted 2x2 warp of a surface point's neighbourhood from the reference to the current view.

    The surface near the point is its tangent plane ``P + a t1 + b t2``. With ``u_r(a, b)`` and
    ``u_c(a, b)`` its pinhole projections in the reference and current views,
    ``A = (du_c/d(a,b)) (du_r/d(a,b))^-1`` maps a small pixel offset around the reference projection
    to the offset around the current one (rotation, scale and foreshortening). The principal point
    does not enter (it only translates the image), so only fx, fy are needed; lens distortion is
    ignored (locally it is a further near-identity 2x2 factor).

    Parameters
    ----------
    points_model : array-like, shape (m, 3) or (3,)
        Surface points in the part's rest model frame, metres.
    normals_model : array-like, shape (m, 3) or (3,)
        Surface normals there (any length, not zero).
    ref_cam_T_part, cur_cam_T_part : array-like, shape (m, 4, 4) or (4, 4)
        Rest-model-frame -> camera transforms of each point's part in the reference and the current
        view (``Kinematics.cam_T_parts[part]``).
    fx, fy : float
        Focal lengths, pixels.

    Returns
    -------
    A : ndarray, shape (m, 2, 2)
        NaN where the tangent plane is seen edge-on in the reference view or a point is behind a
        camera.
    """
    P = _as_stack(points_model, None, (3,), "points_model")
    N = _as_stack(normals_model, None, (3,), "normals_model")
    Tr = _as_stack(ref_cam_T_part, None, (4, 4), "ref_cam_T_part")
    Tc = _as_stack(cur_cam_T_part, None, (4, 4), "cur_cam_T_part")
    fx = check_number(fx, "fx", 0.0)
    fy = check_number(fy, "fy", 0.0)
    m = max(P.shape[0], N.shape[0], Tr.shape[0], Tc.shape[0])
    try:
        P, N, Tr, Tc = (np.broadcast_to(x, (m,) + x.shape[1:]) for x in (P, N, Tr, Tc))
    except ValueError:
        raise InputError("points_model, normals_model and the transforms must have the same length "
                         "(or length 1)", field="points_model") from None
    norm = np.linalg.norm(N, axis=1, keepdims=True)
    if np.any(norm == 0):
        raise InputError("expected non-zero normals", field="normals_model")
    N = N / norm
    basis = _tangent_basis(N)                                          # (m, 3, 2)

    def proj_jac(T):
        X = np.einsum("mij,mj->mi", T[:, :3, :3], P) + T[:, :3, 3]
        D = np.einsum("mij,mjk->mik", T[:, :3, :3], basis)            # (m, 3, 2)
        z = X[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            Jp = np.zeros((m, 2, 3))
            Jp[:, 0, 0] = fx / z
            Jp[:, 0, 2] = -fx * X[:, 0] / z ** 2
            Jp[:, 1, 1] = fy / z
            Jp[:, 1, 2] = -fy * X[:, 1] / z ** 2
        J = Jp @ D
        J[z <= 0] = np.nan
        return J

    Jr, Jc = proj_jac(Tr), proj_jac(Tc)
    det = Jr[:, 0, 0] * Jr[:, 1, 1] - Jr[:, 0, 1] * Jr[:, 1, 0]
    scale = np.einsum("mij,mij->m", Jr, Jr)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.stack([np.stack([Jr[:, 1, 1], -Jr[:, 0, 1]], -1),
                        np.stack([-Jr[:, 1, 0], Jr[:, 0, 0]], -1)], -2) / det[:, None, None]
    inv[~(np.abs(det) > 1e-9 * scale)] = np.nan
    return Jc @ inv


def _tangent_basis(normals: np.ndarray) -> np.ndarray:
    """Two unit tangent vectors per unit normal, shape (m, 3, 2)."""
    helper = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(normals, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(normals, t1)
    return np.stack([t1, t2], axis=2)


def affine_rotation(A: ArrayLike) -> np.ndarray:
    """In-plane rotation angle of 2x2 warps (the paper's ``a``), radians.

    The angle of the similarity closest to A in the Frobenius sense,
    ``atan2(A10 - A01, A00 + A11)``; positive turns +u towards +v (clockwise on screen, since v
    points down).

    Parameters
    ----------
    A : array-like, shape (m, 2, 2) or (2, 2)

    Returns
    -------
    angle : ndarray, shape (m,) (or a float for one warp)
    """
    arr = np.asarray(A, dtype=float)
    if arr.shape[-2:] != (2, 2) or arr.ndim not in (2, 3):
        raise InputError(f"expected warps with shape (m, 2, 2) or (2, 2), got shape {arr.shape}",
                         field="A")
    ang = np.arctan2(arr[..., 1, 0] - arr[..., 0, 1], arr[..., 0, 0] + arr[..., 1, 1])
    return float(ang) if arr.ndim == 2 else ang


def affine_from_rotation(angle: ArrayLike, scale: ArrayLike = 1.0) -> np.ndarray:
    """Similarity warps ``scale * R(angle)`` (the paper's rotated correlation window).

    Parameters
    ----------
    angle : array-like, shape (m,) or scalar
        Radians, same sense as :func:`affine_rotation`.
    scale : array-like, shape (m,) or scalar

    Returns
    -------
    A : ndarray, shape (m, 2, 2) (or (2, 2) for scalars)
    """
    a = np.asarray(angle, dtype=float)
    s = np.asarray(scale, dtype=float)
    a, s = np.broadcast_arrays(a, s)
    c, si = np.cos(a) * s, np.sin(a) * s
    return np.stack([np.stack([c, -si], -1), np.stack([si, c], -1)], -2)
