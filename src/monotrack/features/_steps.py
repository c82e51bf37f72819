"""Registering limbs in the image: 1D step-edge correlation, profile tracking, RANSAC line fits.

docs/method.md §3.2 (paper 4.2). In the first frame each sample of a predicted limb segment is
registered along the segment's normal on an ideal step edge (dark tights on a white background).
In frame k the perpendicular intensity profile of each sample of the previous frame's segment is
correlated with profiles sliding along the normal of the predicted segment. Either way the kept
positions should be collinear; a line is fitted by RANSAC (Fischler & Bolles 1981) followed by a
total-least-squares refit on the inliers, and the matched segment is the predicted endpoints
projected onto that line.

All correlations are zero-mean normalised (ZNCC); profiles are sampled bilinearly with one
``cv2.remap`` call for all samples of a call.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import ArrayLike

from monotrack.errors import InputError
from monotrack.features._validate import check_array, check_image, check_number, check_positive_int

__all__ = [
    "EdgeRegistration",
    "LimbMatch",
    "LimbMatches",
    "fit_line_ransac",
    "register_limb",
    "register_limbs",
    "register_step_edge",
    "register_step_edges",
    "track_limb",
    "track_limbs",
]


def _profiles(img: np.ndarray, points: np.ndarray, normals: np.ndarray,
              offsets: np.ndarray) -> np.ndarray:
    """Bilinear samples ``img(points[i] + offsets[j] * normals[i])``, shape (n, len(offsets))."""
    mx = (points[:, 0, None] + offsets[None, :] * normals[:, 0, None]).astype(np.float32)
    my = (points[:, 1, None] + offsets[None, :] * normals[:, 1, None]).astype(np.float32)
    return cv2.remap(img, mx, my, interpolation=cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan).astype(np.float64)


def _zncc_sliding(signal: np.ndarray, template: np.ndarray) -> np.ndarray:
    """ZNCC of each template row with every window of the signal row, shape (n, L - l + 1).

    NaN where a window holds NaN (outside the image) or either side is flat.
    """
    w = sliding_window_view(signal, template.shape[1], axis=1)       # (n, K, l)
    wc = w - w.mean(axis=2, keepdims=True)
    tc = template - template.mean(axis=1, keepdims=True)
    num = np.einsum("nkl,nl->nk", wc, tc)
    den = np.sqrt(np.einsum("nkl,nkl->nk", wc, wc) * np.einsum("nl,nl->n", tc, tc)[:, None])
    with np.errstate(invalid="ignore", divide="ignore"):
        out = num / den
    out[~(den > 1e-9)] = np.nan
    return out


def _parabola_peak(scores: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Best index, sub-sample offset in [-0.5, 0.5] and best score of each row (NaN rows -> -1)."""
    s = np.where(np.isfinite(scores), scores, -np.inf)
    k = s.argmax(axis=1)
    rows = np.arange(s.shape[0])
    best = s[rows, k]
    K = s.shape[1]
    interior = (k > 0) & (k < K - 1)
    km, kp = np.clip(k - 1, 0, K - 1), np.clip(k + 1, 0, K - 1)
    ym, y0, yp = s[rows, km], best, s[rows, kp]
    with np.errstate(invalid="ignore", divide="ignore"):
        den = ym - 2 * y0 + yp
        off = np.where(interior & np.isfinite(den) & (den < 0), 0.5 * (ym - yp) / den, 0.0)
    off = np.clip(np.nan_to_num(off), -0.5, 0.5)
    best = np.where(np.isfinite(best), best, -1.0)
    return k, off, best


@dataclass(frozen=True)
class EdgeRegistration:
    """Result of :func:`register_step_edges` for n samples.

    Attributes
    ----------
    pixels : ndarray, shape (n, 2)
        Sub-pixel edge positions (u, v).
    offsets : ndarray, shape (n,)
        Signed distance from the input point along the normal, pixels.
    score : ndarray, shape (n,)
        ZNCC with the ideal step at the peak, in [-1, 1] (with polarity; its absolute value when
        ``dark_side == 0``).
    ok : ndarray of bool, shape (n,)
        Score at least ``min_score`` and the peak inside the search range (not on its ends).
    """

    pixels: np.ndarray
    offsets: np.ndarray
    score: np.ndarray
    ok: np.ndarray


def _check_dark_side(dark_side) -> int:
    if dark_side not in (-1, 0, 1) or isinstance(dark_side, bool):
        raise InputError(f"expected -1, 0 or +1, got {dark_side!r}", field="dark_side")
    return int(dark_side)


def register_step_edges(image: ArrayLike, points: ArrayLike, normals: ArrayLike, search_half: float,
                        *, template_half: float = 4.0, dark_side: int = 1, step: float = 0.5,
                        min_score: float = 0.7, min_contrast: float = 10.0) -> EdgeRegistration:
    """Register points on a step edge by 1D correlation with an ideal step along their normals.

    The profile ``image(p + s * normal)`` is sampled every ``step`` pixels; a window of half
    length ``template_half`` slides over offsets ``s`` in [-search_half, search_half] and is
    correlated (ZNCC) with the ideal step (-1 on the dark side, +1 on the bright side, 0 at the
    centre). The best offset is refined by a parabola through its neighbours. For a symmetric
    blurred step the correlation is symmetric about the edge, so the peak is unbiased; sampling at
    half a pixel keeps the parabola's own bias small.

    Parameters
    ----------
    image : array-like, shape (H, W)
    points : array-like, shape (n, 2)
        Points near the edge (u, v), pixels.
    normals : array-like, shape (n, 2)
        Search directions (normalised here).
    search_half : float
        Search range either side of the point along the normal, pixels.
    template_half : float
        Half length of the ideal step, pixels.
    dark_side : {+1, -1, 0}
        Side of the normal where the dark region lies (+1: towards ``+normal``); 0 for either
        polarity.
    step : float
        Profile sampling step, pixels.
    min_score : float
        Acceptance threshold on the score.
    min_contrast : float
        Acceptance threshold on the step height at the peak (mean of the bright half minus mean
        of the dark half, image intensity units): ZNCC alone is scale-free, so pure noise in a
        flat region can correlate well with a step.

    Returns
    -------
    EdgeRegistration
    """
    img = check_image(image)
    P = check_array(points, (-1, 2), "points")
    N = check_array(normals, (P.shape[0], 2), "normals")
    search_half = check_number(search_half, "search_half", 0.0)
    template_half = check_number(template_half, "template_half", 0.0)
    step = check_number(step, "step", 1e-3)
    dark_side = _check_dark_side(dark_side)
    min_score = check_number(min_score, "min_score", -1.0, 1.0)
    min_contrast = check_number(min_contrast, "min_contrast", 0.0)
    norm = np.linalg.norm(N, axis=1, keepdims=True)
    if np.any(norm == 0):
        raise InputError("expected non-zero normals", field="normals")
    N = N / norm
    ks = int(round(search_half / step))
    kt = max(1, int(round(template_half / step)))
    if P.shape[0] == 0:
        z = np.zeros(0)
        return EdgeRegistration(np.zeros((0, 2)), z, z, np.zeros(0, bool))
    offsets = np.arange(-(ks + kt), ks + kt + 1) * step
    prof = _profiles(img, P, N, offsets)
    tmpl = np.sign(np.arange(-kt, kt + 1)).astype(float)             # dark (-) on the - side
    tmpl = -tmpl if dark_side == 1 else tmpl
    scores = _zncc_sliding(prof, np.broadcast_to(tmpl, (P.shape[0], tmpl.size)))
    if dark_side == 0:
        scores = np.abs(scores)
    k, off, best = _parabola_peak(scores)
    s = (k - ks + off) * step
    win = sliding_window_view(prof, tmpl.size, axis=1)[np.arange(P.shape[0]), k]   # (n, 2kt+1)
    with np.errstate(invalid="ignore"):
        contrast = np.abs(win[:, kt + 1:].mean(axis=1) - win[:, :kt].mean(axis=1))
    ok = (best >= min_score) & (k > 0) & (k < scores.shape[1] - 1) & (contrast >= min_contrast)
    return EdgeRegistration(P + s[:, None] * N, s, best, ok)


def register_step_edge(image: ArrayLike, p: ArrayLike, normal: ArrayLike, half_length: float,
                       dark_side: int = 1, **kwargs) -> tuple[np.ndarray, float, bool]:
    """Register one point on a step edge along its normal (see :func:`register_step_edges`).

    Parameters
    ----------
    image : array-like, shape (H, W)
    p : array-like, shape (2,)
        Point near the edge (u, v), pixels.
    normal : array-like, shape (2,)
    half_length : float
        Search range either side of ``p``, pixels.
    dark_side : {+1, -1, 0}
    **kwargs
        ``template_half``, ``step``, ``min_score``.

    Returns
    -------
    pixel : ndarray, shape (2,)
    score : float
    ok : bool
    """
    p = check_array(p, (2,), "p")
    normal = check_array(normal, (2,), "normal")
    r = register_step_edges(image, p[None], normal[None], half_length, dark_side=dark_side, **kwargs)
    return r.pixels[0], float(r.score[0]), bool(r.ok[0])


@functools.lru_cache(maxsize=32)
def _all_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """``np.triu_indices(n, 1)``, cached (read-only arrays)."""
    i, j = np.triu_indices(n, 1)
    i.flags.writeable = False
    j.flags.writeable = False
    return i, j


def _ransac_lines(X: np.ndarray, usable: np.ndarray, threshold: float, rng: np.random.Generator,
                  iterations: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """RANSAC + TLS line fits for S point sets at once.

    Parameters: X (S, n, 2), usable (S, n) bool. Returns centroids (S, 2), unit directions (S, 2),
    inliers (S, n) and found (S,) (at least two distinct usable points).
    """
    S, n = usable.shape
    if n * (n - 1) // 2 <= iterations:
        i, j = _all_pairs(n)
    else:
        i = rng.integers(0, n, iterations)
        j = (i + rng.integers(1, n, iterations)) % n                  # j != i
    Xs = np.where(usable[..., None], X, 0.0)
    d = Xs[:, j] - Xs[:, i]                                           # (S, H, 2)
    L = np.linalg.norm(d, axis=2)
    valid = usable[:, i] & usable[:, j] & (L > 1e-9)
    with np.errstate(invalid="ignore", divide="ignore"):
        nrm = np.stack([-d[..., 1], d[..., 0]], axis=2) / L[..., None]
    nrm = np.nan_to_num(nrm)
    # distance of every point to every hypothesis, (S, H, n); the two-term dot product is written
    # out (the same operations as the einsum over k it replaces, without the (S, H, n, 2) array)
    Xu, Xv = Xs[..., 0], Xs[..., 1]
    dist = np.abs((Xu[:, None, :] - Xu[:, i][:, :, None]) * nrm[..., 0, None]
                  + (Xv[:, None, :] - Xv[:, i][:, :, None]) * nrm[..., 1, None])
    inl = (dist <= threshold) & usable[:, None, :] & valid[..., None]
    count = inl.sum(axis=2)
    sse = np.where(inl, dist ** 2, 0.0).sum(axis=2)
    key = np.where(valid, count * (threshold ** 2 * n + 1.0) - sse, -np.inf)
    best = key.argmax(axis=1)
    found = np.isfinite(key[np.arange(S), best])
    inliers = inl[np.arange(S), best] & found[:, None]
    c, u = _tls_weighted(Xs, inliers)
    for _ in range(2):
        dist = np.abs((Xu - c[:, 0, None]) * -u[:, 1, None] + (Xv - c[:, 1, None]) * u[:, 0, None])
        new = (dist <= threshold) & usable & found[:, None]
        enough = new.sum(axis=1) >= 2
        inliers = np.where(enough[:, None], new, inliers)
        c, u = _tls_weighted(Xs, inliers)
    return c, u, inliers, found


def _tls_weighted(X: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroid and principal direction of each masked point set (closed-form 2x2 eigenvector)."""
    w = mask.astype(float)
    sw = np.maximum(w.sum(axis=1), 1.0)
    c = np.einsum("sn,snk->sk", w, X) / sw[:, None]
    Y = (X - c[:, None]) * w[..., None]
    cxx = np.einsum("sn,sn->s", Y[..., 0], Y[..., 0])
    cyy = np.einsum("sn,sn->s", Y[..., 1], Y[..., 1])
    cxy = np.einsum("sn,sn->s", Y[..., 0], Y[..., 1])
    theta = 0.5 * np.arctan2(2 * cxy, cxx - cyy)
    return c, np.stack([np.cos(theta), np.sin(theta)], axis=1)


def fit_line_ransac(points: ArrayLike, threshold: float, rng: np.random.Generator,
                    iterations: int = 100) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Robust 2D line fit: RANSAC on point pairs, then total least squares on the inliers.

    All hypotheses are scored at once; the one with most inliers (then the smallest inlier sum of
    squared distances) wins, its inliers are refitted by total least squares (principal axis),
    and twice the inliers are recomputed against the refit and refitted.

    Parameters
    ----------
    points : array-like, shape (n, 2), n >= 2
    threshold : float
        Inlier distance, pixels.
    rng : numpy.random.Generator
    iterations : int
        Number of random pairs (all pairs instead when there are fewer).

    Returns
    -------
    point : ndarray, shape (2,)
        A point of the line (the inliers' centroid).
    direction : ndarray, shape (2,)
        Unit direction.
    inliers : ndarray of bool, shape (n,)
    """
    X = check_array(points, (-1, 2), "points")
    threshold = check_number(threshold, "threshold", 0.0)
    iterations = check_positive_int(iterations, "iterations", 1)
    n = X.shape[0]
    if n < 2:
        raise InputError(f"expected at least 2 points, got {n}", field="points")
    c, u, inl, found = _ransac_lines(X[None], np.ones((1, n), bool), threshold, rng, iterations)
    if not found[0]:
        raise InputError("all points coincide", field="points")
    return c[0], u[0], inl[0]


@dataclass(frozen=True)
class LimbMatch:
    """A limb segment matched in the current image.

    Attributes
    ----------
    segment : ndarray, shape (2, 2)
        Matched endpoints (the predicted endpoints projected onto the fitted line), pixels; NaN
        when no line was found.
    ok : bool
        A line was found with at least ``min_inlier_fraction`` of the samples.
    inlier_fraction : float
        Inliers over samples.
    points : ndarray, shape (n, 2)
        Per-sample best positions (NaN where the sample was rejected).
    scores : ndarray, shape (n,)
        Per-sample correlation at the best position.
    inliers : ndarray of bool, shape (n,)
    """

    segment: np.ndarray
    ok: bool
    inlier_fraction: float
    points: np.ndarray
    scores: np.ndarray
    inliers: np.ndarray


@dataclass(frozen=True)
class LimbMatches:
    """:class:`LimbMatch` for S segments, stacked (``segments`` (S, 2, 2), ``ok`` (S,), ...)."""

    segments: np.ndarray
    ok: np.ndarray
    inlier_fraction: np.ndarray
    points: np.ndarray
    scores: np.ndarray
    inliers: np.ndarray

    def __len__(self) -> int:
        return int(self.ok.shape[0])

    def __getitem__(self, k: int) -> LimbMatch:
        return LimbMatch(self.segments[k], bool(self.ok[k]), float(self.inlier_fraction[k]),
                         self.points[k], self.scores[k], self.inliers[k])


def _sample_segments(segs: np.ndarray, n: int) -> np.ndarray:
    """(S, n, 2) samples at (i + 1/2) / n along each segment."""
    w = (np.arange(n) + 0.5) / n
    return segs[:, None, 0] * (1 - w[None, :, None]) + segs[:, None, 1] * w[None, :, None]


def _fit_segments(points: np.ndarray, usable: np.ndarray, segs_pred: np.ndarray,
                  rng: np.random.Generator, inlier_threshold: float, iterations: int,
                  min_inlier_fraction: float, scores: np.ndarray) -> LimbMatches:
    S, n = usable.shape
    c, u, inliers, found = _ransac_lines(points, usable, inlier_threshold, rng, iterations)
    frac = inliers.sum(axis=1) / n
    seg = c[:, None] + np.einsum("sek,sk->se", segs_pred - c[:, None], u)[..., None] * u[:, None]
    seg = np.where(found[:, None, None], seg, np.nan)
    pts = np.where(usable[..., None], points, np.nan)
    return LimbMatches(seg, found & (frac >= min_inlier_fraction), frac, pts, scores, inliers)


def _check_segments(segs, name: str) -> np.ndarray:
    s = np.asarray(segs, dtype=float)
    if s.shape == (2, 2):
        s = s[None]
    s = check_array(s, (-1, 2, 2), name)
    if np.any(np.linalg.norm(s[:, 1] - s[:, 0], axis=1) < 1e-6):
        raise InputError("expected two distinct endpoints", field=name)
    return s


def _normals(segs: np.ndarray) -> np.ndarray:
    d = segs[:, 1] - segs[:, 0]
    return np.stack([d[:, 1], -d[:, 0]], axis=1) / np.linalg.norm(d, axis=1, keepdims=True)


def track_limbs(image_prev: ArrayLike, image: ArrayLike, segs_prev: ArrayLike, segs_pred: ArrayLike,
                rng: np.random.Generator, *, n_samples: int = 10, profile_half_length: float = 6.0,
                search_half: float = 8.0, step: float = 0.5, min_score: float = 0.7,
                min_contrast_ratio: float = 0.5, inlier_threshold: float = 1.0,
                iterations: int = 100, min_inlier_fraction: float = 0.5) -> LimbMatches:
    """Track limb segments from the previous frame to the current one (paper 4.2).

    Each previous segment (P11 P12, in the previous image) and its prediction (P21 P22, in the
    current image) are sampled at ``n_samples`` points ``(i + 1/2) / n``. For sample i the previous
    image's profile of half length l across the previous segment is correlated (ZNCC) with profiles
    of the same length sliding across the predicted segment over ±``search_half``; the best position
    (parabola-refined) is kept when its score reaches ``min_score``. A RANSAC line through the kept
    positions gives the matched segment. All segments are processed in one vectorised pass.

    Parameters
    ----------
    image_prev, image : array-like, shape (H, W)
        Previous and current grey-level images.
    segs_prev, segs_pred : array-like, shape (S, 2, 2) or (2, 2)
        Endpoints (u, v) in the previous image and predicted in the current one, pixels; each pair
        should run in the same direction (their normals are made to agree).
    rng : numpy.random.Generator
        For RANSAC.
    n_samples : int
    profile_half_length : float
        l / 2, pixels.
    search_half : float
        Pixels either side of the predicted segment.
    step : float
        Profile sampling step, pixels.
    min_score : float
        Per-sample ZNCC threshold.
    min_contrast_ratio : float
        Per-sample threshold on the matched window's standard deviation relative to the previous
        profile's (ZNCC is scale-free: noise in a flat region must not match an edge profile).
    inlier_threshold : float
        RANSAC inlier distance, pixels.
    iterations : int
        RANSAC hypotheses (all sample pairs when there are fewer: 45 for 10 samples).
    min_inlier_fraction : float
        ``ok`` needs at least this fraction of the samples as inliers.

    Returns
    -------
    LimbMatches
    """
    img0 = check_image(image_prev, "image_prev")
    img1 = check_image(image, "image")
    s0 = _check_segments(segs_prev, "segs_prev")
    s1 = _check_segments(segs_pred, "segs_pred")
    if s0.shape != s1.shape:
        raise InputError(f"expected as many predicted as previous segments, got {s1.shape[0]} "
                         f"and {s0.shape[0]}", field="segs_pred")
    n = check_positive_int(n_samples, "n_samples", 2)
    lh = check_number(profile_half_length, "profile_half_length", 0.0)
    sh = check_number(search_half, "search_half", 0.0)
    step = check_number(step, "step", 1e-3)
    min_score = check_number(min_score, "min_score", -1.0, 1.0)
    min_contrast_ratio = check_number(min_contrast_ratio, "min_contrast_ratio", 0.0)
    inlier_threshold = check_number(inlier_threshold, "inlier_threshold", 0.0)
    iterations = check_positive_int(iterations, "iterations", 1)
    S = s0.shape[0]
    n0, n1 = _normals(s0), _normals(s1)
    n1 = np.where(np.sum(n0 * n1, axis=1, keepdims=True) < 0, -n1, n1)
    p0 = _sample_segments(s0, n).reshape(-1, 2)
    p1 = _sample_segments(s1, n).reshape(-1, 2)
    kl = max(1, int(round(lh / step)))
    ks = int(round(sh / step))
    tmpl = _profiles(img0, p0, np.repeat(n0, n, axis=0), np.arange(-kl, kl + 1) * step)
    sig = _profiles(img1, p1, np.repeat(n1, n, axis=0), np.arange(-(ks + kl), ks + kl + 1) * step)
    bad_t = ~np.all(np.isfinite(tmpl), axis=1)
    tmpl = np.nan_to_num(tmpl)
    scores = _zncc_sliding(sig, tmpl)
    k, off, best = _parabola_peak(scores)
    s = (k - ks + off) * step
    pts = p1 + s[:, None] * np.repeat(n1, n, axis=0)
    win = sliding_window_view(sig, tmpl.shape[1], axis=1)[np.arange(S * n), k]
    with np.errstate(invalid="ignore"):
        contrast = win.std(axis=1) >= min_contrast_ratio * tmpl.std(axis=1)
    usable = (best >= min_score) & (k > 0) & (k < scores.shape[1] - 1) & ~bad_t & contrast
    return _fit_segments(pts.reshape(S, n, 2), usable.reshape(S, n), s1, rng, inlier_threshold,
                         iterations, min_inlier_fraction, best.reshape(S, n))


def track_limb(image_prev: ArrayLike, image: ArrayLike, seg_prev: ArrayLike, seg_pred: ArrayLike,
               rng: np.random.Generator, **kwargs) -> LimbMatch:
    """Track one limb segment (see :func:`track_limbs` for the procedure and the keywords).

    Parameters
    ----------
    image_prev, image : array-like, shape (H, W)
    seg_prev, seg_pred : array-like, shape (2, 2)
        Endpoints in the previous image and predicted in the current one, pixels.
    rng : numpy.random.Generator
    **kwargs
        ``n_samples``, ``profile_half_length``, ``search_half``, ``step``, ``min_score``,
        ``min_contrast_ratio``, ``inlier_threshold``, ``iterations``, ``min_inlier_fraction``.

    Returns
    -------
    LimbMatch
    """
    s0 = check_array(seg_prev, (2, 2), "seg_prev")
    s1 = check_array(seg_pred, (2, 2), "seg_pred")
    return track_limbs(image_prev, image, s0[None], s1[None], rng, **kwargs)[0]


def register_limbs(image: ArrayLike, segs_pred: ArrayLike, rng: np.random.Generator, *,
                   n_samples: int = 10, search_half: float = 8.0, dark_side: int = 1,
                   template_half: float = 4.0, step: float = 0.5, min_score: float = 0.7,
                   min_contrast: float = 10.0, inlier_threshold: float = 1.0,
                   iterations: int = 100, min_inlier_fraction: float = 0.5,
                   outline_offsets: ArrayLike | None = None,
                   edge_mask: ArrayLike | None = None) -> LimbMatches:
    """Register predicted limb segments on the image's step edges (first frame, no previous image).

    Each of ``n_samples`` samples of a segment is registered by :func:`register_step_edges` along
    the segment's normal ``(d_v, -d_u)``; a RANSAC line through the accepted positions gives the
    matched segment.  With ``outline_offsets`` (the predicted outline's offsets from each chord
    at the samples, :meth:`LimbSegments.outline_offsets`) the positions are moved back by them
    before the fit, so that the line estimates the chord rather than the curved outline's
    least-squares line.

    Parameters
    ----------
    image : array-like, shape (H, W)
    segs_pred : array-like, shape (S, 2, 2) or (2, 2)
        Predicted endpoints, pixels.
    rng : numpy.random.Generator
    n_samples, search_half, dark_side, template_half, step, min_score, min_contrast
        See :func:`register_step_edges`; ``dark_side`` refers to the segment's normal, which points
        into the body for limbs oriented by :func:`limb_edges` (so +1 for a dark body).
    inlier_threshold, iterations, min_inlier_fraction
        See :func:`track_limbs`.
    outline_offsets : array-like, shape (S, n_samples), optional
        Signed offsets along each segment's normal (positive into the body), pixels.
    edge_mask : array-like of bool, shape (H, W), optional
        Where edges may be (e.g. a band around a person mask's boundary): registered positions
        outside it are rejected before the line fits.

    Returns
    -------
    LimbMatches
        ``points`` are the registered positions (where the edge is), before any offset.
    """
    s1 = _check_segments(segs_pred, "segs_pred")
    n = check_positive_int(n_samples, "n_samples", 2)
    inlier_threshold = check_number(inlier_threshold, "inlier_threshold", 0.0)
    iterations = check_positive_int(iterations, "iterations", 1)
    S = s1.shape[0]
    if outline_offsets is not None:
        outline_offsets = check_array(outline_offsets, (S, n), "outline_offsets")
    p = _sample_segments(s1, n).reshape(-1, 2)
    nrm = np.repeat(_normals(s1), n, axis=0)
    r = register_step_edges(image, p, nrm, search_half, template_half=template_half,
                            dark_side=dark_side, step=step, min_score=min_score,
                            min_contrast=min_contrast)
    found = r.pixels.reshape(S, n, 2)
    ok = r.ok
    if edge_mask is not None:
        em = np.asarray(edge_mask, bool)
        if em.shape != np.asarray(image).shape[:2]:
            raise InputError(f"expected an edge mask of the image's shape {np.asarray(image).shape[:2]}, "
                             f"got {em.shape}", field="edge_mask")
        uv = np.round(np.nan_to_num(r.pixels, nan=-1.0)).astype(int)
        inside = ((uv[:, 0] >= 0) & (uv[:, 0] < em.shape[1]) & (uv[:, 1] >= 0)
                  & (uv[:, 1] < em.shape[0]))
        on = np.zeros(len(uv), bool)
        on[inside] = em[uv[inside, 1], uv[inside, 0]]
        ok = ok & on
    fit_on = found
    if outline_offsets is not None:
        fit_on = found - outline_offsets[..., None] * nrm.reshape(S, n, 2)
    m = _fit_segments(fit_on, ok.reshape(S, n), s1, rng, inlier_threshold,
                      iterations, min_inlier_fraction, r.score.reshape(S, n))
    if outline_offsets is None:
        return m
    return dataclasses.replace(m, points=np.where(ok.reshape(S, n)[..., None], found, np.nan))


def register_limb(image: ArrayLike, seg_pred: ArrayLike, rng: np.random.Generator,
                  **kwargs) -> LimbMatch:
    """Register one predicted limb segment on the step edge (see :func:`register_limbs`).

    Parameters
    ----------
    image : array-like, shape (H, W)
    seg_pred : array-like, shape (2, 2)
    rng : numpy.random.Generator
    **kwargs
        The keywords of :func:`register_limbs`.

    Returns
    -------
    LimbMatch
    """
    s1 = check_array(seg_pred, (2, 2), "seg_pred")
    return register_limbs(image, s1[None], rng, **kwargs)[0]
