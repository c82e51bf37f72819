"""Automatic initialisation: the dark body on the white background, found from nothing.

Stages (docs/init.md):

1. **Silhouette** (:func:`silhouette`): Gaussian blur, Otsu threshold (dark on light), a
   closing to fill the texture's light spots, components smaller than a fraction of the
   largest dropped.
2. **Coarse multi-start** (:func:`coarse_hypotheses`): for every viewing direction of the
   model (which model direction points along the optical axis: a Fibonacci sphere) and every
   value of the DOF grid (:func:`~monotrack.init._search.dof_grid`), the model's projected hull
   mask is computed once at a nominal depth on the optical axis; the rotation about the optical
   axis that aligns its principal axis with the silhouette's (two choices, θ and θ + π), the
   depth that matches the areas and the translation that matches the centroids then follow in
   closed form. Each hypothesis is scored by the IoU of its hull mask with the silhouette at
   quarter resolution.
3. **Local search** (:func:`refine_hypothesis_iou`): the best distinct hypotheses climb the same
   IoU under small rotations and DOF changes (depth and position re-solved each time).
4. **Localisation on the limbs** (:func:`refine_on_limbs`): each survivor is registered on the
   image's dark/white steps (the tracker's limb registration, search window shrinking from wide
   to the tracker's own), solved by :func:`monotrack.localize` with a Cauchy loss and DOF
   priors, then scored by the IoU of the Z-buffer rendering with the silhouette. The best wins.
5. **Silhouette polish** (:func:`refine_on_silhouette`, for models of convex parts): every
   final is fitted to a sub-pixel coverage model of the sharp silhouette (Levenberg–Marquardt
   in coordinates whitened by the image Jacobian); the best soft IoU wins if the rendering's
   IoU is not lower. Limb lines leave a thin cylinder's depth and out-of-plane tilt nearly
   free (each point may slide along its viewing ray); the silhouette's widths and ends fix
   them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import gtsam
import numpy as np

from monotrack.camera import Camera
from monotrack.errors import InputError
from monotrack.init._search import (
    BoundaryBand,
    HullModel,
    Hypothesis,
    convex_coverage,
    dof_grid,
    fibonacci_directions,
    iou,
    mask_moments,
    rot_z,
    rotation_to_z,
    soft_iou,
)
from monotrack.model import ArticulatedModel
from monotrack.render import render
from monotrack.solve import UnderconstrainedError, localize

__all__ = ["AutoInitConfig", "InitResult", "auto_init", "coarse_hypotheses", "depth_mirror",
           "refine_hypothesis_iou", "refine_on_limbs", "refine_on_silhouette", "root_is_above",
           "silhouette"]


@dataclass
class AutoInitConfig:
    """Settings of :func:`auto_init`.

    Attributes
    ----------
    n_directions : int
        Viewing directions of the model tried (Fibonacci sphere).
    dof_step_deg : float
        Grid step of the wide rotation DOFs, degrees.
    mask_scale : int
        The coarse masks are drawn at 1 / mask_scale of the image resolution.
    n_local : int
        Distinct coarse hypotheses refined by the local IoU search.
    local_iterations : int
        Rounds of the local search (each halves the step when nothing improves).
    n_limb : int
        Hypotheses localised on the limbs.
    limb_search_px : tuple of float
        Limb search half-widths of the successive registration passes, pixels.
    sigma_px : float
        Noise of a limb line, pixels.
    min_area_px : int
        A silhouette smaller than this is no body: :class:`InputError`.
    seed : int
        Seed of the limb registration's RANSAC.
    root_above : bool
        Scene prior: the root part's origin (hip centre, upper pipe end) is above the rest of
        the chain in the image (smaller v than the other parts' centroid), as for a leg or a
        chain hung from a saddle seen by an upright camera. Hypotheses breaking it are dropped
        (unless none is left). It breaks the upper/lower swap of the pvc-pipes' identical
        cylinders, which no silhouette can.
    mirrors : bool
        Also localise each survivor's depth mirror (its reflection through the plane normal to
        the optical axis, made a rotation by the model's own mirror across the bend DOF's
        plane), which has nearly the same silhouette; the finals are then ranked on their
        limb residuals as well as on the IoU.
    final_search_px : tuple of float
        Limb search half-widths of the polishing passes of the winner, pixels (empty: none).
        The polished pose is kept only if its rendering's IoU with the silhouette is not
        lower (a localisation stopped short in an oblique view gains up to 0.03 of IoU and
        20 mm of root position; on the side view it mostly changes nothing).
    narrow_prior_fraction : float
        The DOFs outside the coarse grid (the knee's internal rotation and varus-valgus: what
        a silhouette barely sees, and which trade off against the flexion) get a prior at
        the middle of their limits with sigma this fraction of half their range (0.5: ±10°
        of varus-valgus, ±20° of internal rotation for the leg); the grid's DOFs keep sigma
        = half their range.
    silhouette_polish : bool or None
        Polish the finals on the silhouette (:func:`refine_on_silhouette`). None (default):
        when every part is convex (``HullModel.convex``: the projected hull is then the
        part's exact outline), e.g. the pvc-pipes; not for the lofted leg, whose hulls
        over-fill its outline. Every final of the limb stage (and the polished winner) is
        polished; the best soft IoU wins if the rendering's IoU with the (sharp) silhouette
        is not lower than the limb stage's winner's.
    silhouette_band_px : int
        Half-width of the band of silhouette-boundary pixels compared, pixels.
    silhouette_iterations : int
        Most Levenberg–Marquardt iterations of each polish.
    """

    n_directions: int = 300
    dof_step_deg: float = 10.0
    mask_scale: int = 4
    n_local: int = 8
    local_iterations: int = 30
    n_limb: int = 3
    limb_search_px: tuple = (16.0, 12.0, 8.0, 8.0, 6.0, 6.0)
    sigma_px: float = 1.0
    min_area_px: int = 200
    seed: int = 0
    root_above: bool = True
    mirrors: bool = True
    final_search_px: tuple = (12.0, 8.0, 8.0, 6.0, 6.0, 6.0)
    narrow_prior_fraction: float = 0.5
    silhouette_polish: bool | None = None
    silhouette_band_px: int = 3
    silhouette_iterations: int = 30

    def __post_init__(self) -> None:
        if self.silhouette_polish not in (None, True, False):
            raise InputError(f"silhouette_polish must be None (automatic), True or False, got "
                             f"{self.silhouette_polish!r}", None, "silhouette_polish")
        for name in ("silhouette_band_px", "silhouette_iterations"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise InputError(f"{name} must be a positive integer, got {v!r}", None, name)


@dataclass
class InitResult:
    """A first-frame pose found by :func:`auto_init` or :func:`manual_init`.

    Attributes
    ----------
    cam_T_model : gtsam.Pose3
    dofs : ndarray, shape (k,)
    iou : float
        IoU of the rendered model with the image's silhouette.
    rms_px : float
        RMS image residual of the final matches, pixels (for :func:`auto_init`: of the last
        limb localisation, before the silhouette polish).
    n_limbs, n_points : int
        Matches of the final localisation (idem).
    seconds : float
    candidates : list of Hypothesis
        The hypotheses localised last, best first (their score: IoU).
    """

    cam_T_model: gtsam.Pose3
    dofs: np.ndarray
    iou: float
    rms_px: float
    n_limbs: int
    n_points: int = 0
    seconds: float = 0.0
    candidates: list = field(default_factory=list, repr=False)


# --------------------------------------------------------------------------- silhouette
def silhouette(image: np.ndarray, min_fraction: float = 0.05, smooth: bool = True,
               max_hole_px: int = 25) -> np.ndarray:
    """The dark body on the light background, shape (H, W), bool.

    Parameters
    ----------
    image : ndarray, shape (H, W), uint8
    min_fraction : float
        Dark components smaller than this fraction of the largest are dropped.
    smooth : bool
        True: Gaussian blur (5×5, σ = 1 px) before the Otsu threshold and a 5×5 closing after
        it (fills the texture's light spots; the coarse stages). False: the Otsu threshold of
        the image itself, light holes of at most ``max_hole_px`` pixels filled: no blur or
        closing to fill the body's concave corners (at the pvc-pipes' hinge they add 16–43
        pixels), for the sub-pixel silhouette polish.
    max_hole_px : int
        With ``smooth=False``: enclosed light components up to this area count as body.
    """
    img = np.asarray(image)
    if img.ndim != 2 or img.dtype != np.uint8:
        raise InputError(f"expected a grey uint8 image (H, W), got {img.dtype} {img.shape}",
                         None, "image")
    if smooth:
        blur = cv2.GaussianBlur(img, (5, 5), 1.0)
        _, dark = cv2.threshold(blur, 0, 1, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
        dark = cv2.morphologyEx(dark, cv2.MORPH_CLOSE,
                                cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)))
    else:
        _, dark = cv2.threshold(img, 0, 1, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(1 - dark, connectivity=4)
        H, W = dark.shape
        x, y = stats[:, cv2.CC_STAT_LEFT], stats[:, cv2.CC_STAT_TOP]
        enclosed = ((x > 0) & (y > 0) & (x + stats[:, cv2.CC_STAT_WIDTH] < W)
                    & (y + stats[:, cv2.CC_STAT_HEIGHT] < H))
        holes = np.flatnonzero(enclosed & (stats[:, cv2.CC_STAT_AREA] <= max_hole_px))
        holes = holes[holes > 0]
        if len(holes):
            dark[np.isin(labels, holes)] = 1
    n, labels, stats, _ = cv2.connectedComponentsWithStats(dark, connectivity=8)
    if n <= 1:
        return np.zeros(img.shape, bool)
    areas = stats[1:, cv2.CC_STAT_AREA]
    keep = np.flatnonzero(areas >= min_fraction * areas.max()) + 1
    return np.isin(labels, keep)


def _small(mask: np.ndarray, hulls: HullModel) -> np.ndarray:
    W, H = hulls.size
    return cv2.resize(mask.astype(np.float32), (W, H), interpolation=cv2.INTER_AREA) > 0.5


# --------------------------------------------------------------------------- placement
def _place(hulls: HullModel, Y: np.ndarray, sil_stats, z0: float, iterations: int = 1):
    """Translation putting rotated, centred hull points ``Y`` (camera axes) on the silhouette.

    The depth matches the areas (area ∝ 1/z²), the position the centroids.

    Returns
    -------
    (t (3,), polygons) or (None, None)
    """
    A_s, c_s, _ = sil_stats
    cam = hulls.camera
    t = np.array([0.0, 0.0, z0])
    polys = None
    for _ in range(iterations + 1):
        polys = hulls.polygons(Y + t)
        if polys is None:
            return None, None
        if _ == iterations:
            break
        A, c, _ = hulls.stats(polys)
        if A <= 0:
            return None, None
        zn = t[2] * np.sqrt(A / A_s)
        if not (0.05 < zn < 1e3):
            return None, None
        ref = np.array([cam.fx * t[0] / t[2] + cam.cx, cam.fy * t[1] / t[2] + cam.cy])
        ref_new = c_s - (c - ref) * (t[2] / zn)
        t = np.array([(ref_new[0] - cam.cx) / cam.fx * zn, (ref_new[1] - cam.cy) / cam.fy * zn,
                      zn])
    return t, polys


def _pose(R: np.ndarray, t: np.ndarray, center: np.ndarray) -> np.ndarray:
    """cam_T_model with rotation R whose model point ``center`` lands at ``t``."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t - R @ center
    return T


def _nominal_depth(hulls: HullModel, sil_stats) -> float:
    ext = np.ptp(hulls.points, axis=0).max()
    # a body of length ext and width ~ext/5 covering the silhouette's area
    return float(hulls.camera.fx * np.sqrt(ext * ext / 5.0 / sil_stats[0]))


def coarse_hypotheses(model: ArticulatedModel, camera: Camera, sil: np.ndarray,
                      config: AutoInitConfig | None = None, hulls: HullModel | None = None
                      ) -> list[Hypothesis]:
    """Every (viewing direction, DOF grid value, principal-axis flip), scored by hull IoU.

    Returns
    -------
    list of Hypothesis
        Best first.
    """
    cfg = config or AutoInitConfig()
    hulls = hulls or HullModel(model, camera, cfg.mask_scale)
    sil_s = _small(sil, hulls)
    stats = mask_moments(sil)
    if stats[0] <= 0:
        raise InputError("no dark body found in the image", None, "image")
    z0 = _nominal_depth(hulls, stats)
    grid, _ = dof_grid(model, cfg.dof_step_deg)
    center = hulls.center_model
    I = np.eye(4)
    chains = [hulls.points_cam(I, q) - center for q in grid]
    out = []
    for d in fibonacci_directions(cfg.n_directions):
        R_d = rotation_to_z(d)
        for q, P in zip(grid, chains):
            X = P @ R_d.T
            polys = hulls.polygons(X + [0.0, 0.0, z0])
            if polys is None:
                continue
            A0, _, th0 = hulls.stats(polys)
            if A0 <= 0 or not np.isfinite(th0):
                continue
            for flip in (0.0, np.pi):
                # u right, v down: a rotation by psi about the optical axis turns the image by
                # psi in the same (u, v) sense as the moments' angle
                Rz = rot_z(stats[2] - th0 + flip)
                t, polys = _place(hulls, X @ Rz.T, stats, z0)
                if t is None:
                    continue
                score = iou(hulls.raster(polys), sil_s)
                out.append(Hypothesis(_pose(Rz @ R_d, t, center), q.copy(), score))
    out.sort(key=lambda h: -h.score)
    return out


def _distinct(hyps: list[Hypothesis], n: int, min_angle_deg: float = 20.0,
              min_dof_deg: float = 15.0) -> list[Hypothesis]:
    """The best ``n`` hypotheses at least ``min_angle_deg`` or ``min_dof_deg`` apart."""
    kept: list[Hypothesis] = []
    for h in hyps:
        R = h.cam_T_model[:3, :3]
        close = False
        for k in kept:
            dR = R.T @ k.cam_T_model[:3, :3]
            ang = np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1)))
            dq = np.degrees(np.abs(h.dofs - k.dofs).max()) if len(h.dofs) else 0.0
            if ang < min_angle_deg and dq < min_dof_deg:
                close = True
                break
        if not close:
            kept.append(h)
            if len(kept) >= n:
                break
    return kept


def refine_hypothesis_iou(model: ArticulatedModel, hulls: HullModel, sil_s: np.ndarray,
                          sil_stats, h: Hypothesis, iterations: int = 30,
                          step_deg: float = 8.0) -> Hypothesis:
    """Coordinate search on the hull IoU: small rotations (model axes) and DOF steps."""
    stats = sil_stats
    center = hulls.center_model
    lo = np.array([lim[0] for lim in model.dof_limits], float)
    hi = np.array([lim[1] for lim in model.dof_limits], float)
    best = h
    step = np.radians(step_deg)
    k = model.n_dofs
    for _ in range(iterations):
        improved = False
        for j in range(3 + k):
            for sign in (1.0, -1.0):
                R = best.cam_T_model[:3, :3]
                q = best.dofs.copy()
                if j < 3:
                    axis = np.zeros(3)
                    axis[j] = sign * step
                    R = R @ cv2.Rodrigues(axis)[0]
                else:
                    q[j - 3] = np.clip(q[j - 3] + sign * step, lo[j - 3], hi[j - 3])
                X = (hulls.points_cam(np.eye(4), q) - center) @ R.T
                z0 = float((best.cam_T_model[:3, :3] @ center + best.cam_T_model[:3, 3])[2])
                t, polys = _place(hulls, X, stats, z0)
                if t is None:
                    continue
                s = iou(hulls.raster(polys), sil_s)
                if s > best.score + 1e-9:
                    best = Hypothesis(_pose(R, t, center), q, s)
                    improved = True
        if not improved:
            step *= 0.5
            if step < np.radians(0.5):
                break
    return best


def _root_index(model: ArticulatedModel) -> int:
    return next(i for i, n in enumerate(model.part_names) if model.parts[n].parent is None)


def root_is_above(model: ArticulatedModel, hulls: HullModel, h: Hypothesis) -> bool:
    """Whether the root's origin projects above (smaller v than) the other parts' centroid."""
    other = hulls.part != _root_index(model)
    if not other.any():
        return True
    T = h.cam_T_model
    P = hulls.points_cam(T, h.dofs)[other]
    o = T[:3, 3]
    if o[2] <= 0 or (P[:, 2] <= 0).any():
        return False
    return bool(o[1] / o[2] < np.mean(P[:, 1] / P[:, 2]))


def _with_prior(model, hulls, hyps: list[Hypothesis], on: bool) -> list[Hypothesis]:
    if not on:
        return hyps
    kept = [h for h in hyps if root_is_above(model, hulls, h)]
    return kept or hyps


def depth_mirror(model: ArticulatedModel, hulls: HullModel, h: Hypothesis) -> Hypothesis:
    """The hypothesis reflected through the fronto-parallel plane of its centre, as a rotation.

    A silhouette hardly tells a body from its reflection ``z → 2 z_c − z`` (exact under
    orthographic projection). The reflection is made a proper pose by the model's own mirror
    ``S`` across the plane normal to the bend DOF's axis (the widest rotation DOF: the
    sagittal plane of the leg, any plane through the pipes' axis): ``R' = M R S``,
    ``M = diag(1, 1, −1)``. A rotation DOF about an axis in that plane changes sign, one
    about its normal keeps its value (others are kept as they are).
    """
    grid, wide = dof_grid(model)
    rot = [i for i, d in enumerate(model.dofs) if d.type == "rotation"]
    if wide:
        n = np.asarray(model.dofs[wide[0]].axis, float)
    elif rot:
        n = np.asarray(model.dofs[rot[0]].axis, float)
    else:
        n = np.array([0.0, 1.0, 0.0])
    n = n / np.linalg.norm(n)
    S = np.eye(3) - 2.0 * np.outer(n, n)
    M = np.diag([1.0, 1.0, -1.0])
    T = h.cam_T_model
    R2 = M @ T[:3, :3] @ S
    cm = hulls.center_model - (hulls.center_model @ n) * n  # the centre, on the mirror plane
    c = T[:3, :3] @ cm + T[:3, 3]
    q = np.array(h.dofs, float)
    for i, d in enumerate(model.dofs):
        a = np.asarray(d.axis, float)
        a = a / np.linalg.norm(a)
        cos = float(a @ S @ a)
        if d.type == "rotation" and cos > 0.99:
            q[i] = -q[i]
        elif d.type != "rotation" and cos < -0.99:
            q[i] = -q[i]
    lim = np.asarray(model.dof_limits, float)
    q = np.clip(q, lim[:, 0], lim[:, 1])
    return Hypothesis(_pose(R2, c, cm), q, h.score)


def _dof_priors(model: ArticulatedModel, narrow_fraction: float = 1.0) -> dict:
    """Soft DOF priors for localisation from a silhouette: mean the limits' middle.

    Sigma: half the range for the wide DOFs (those of the coarse grid: the bend), and
    ``narrow_fraction`` × half the range for the others (what a silhouette barely sees).
    """
    _, wide = dof_grid(model)
    pri = {}
    for i, (name, lim) in enumerate(zip(model.dof_names, model.dof_limits)):
        if np.all(np.isfinite(lim)) and lim[1] > lim[0]:
            f = 1.0 if i in wide else narrow_fraction
            pri[name] = (0.5 * (lim[0] + lim[1]), f * 0.5 * (lim[1] - lim[0]))
    return pri


def _robust_rms(loc, em) -> float:
    """RMS of the limb residuals weighted by the final robust weights, pixels (NaN if none)."""
    if loc is None or not len(em):
        return float("nan")
    r = np.asarray(loc.edge_residuals_px, float)
    w = np.asarray(loc.weights, float)[-len(r):]
    return float(np.sqrt(np.sum(w[:, None] * r * r) / max(2.0 * w.sum(), 1e-12)))


def _perturbed(T: np.ndarray, q: np.ndarray, x: np.ndarray, center_model: np.ndarray,
               lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pose turned by ``x[:3]`` (rad, camera axes) about the body's centre, moved by
    ``x[3:6]`` (m, camera axes), its DOFs moved by ``x[6:]`` (clipped to [lo, hi])."""
    c = T[:3, :3] @ center_model + T[:3, 3]
    Rd = cv2.Rodrigues(np.asarray(x[:3], float))[0]
    out = np.eye(4)
    out[:3, :3] = Rd @ T[:3, :3]
    out[:3, 3] = Rd @ (T[:3, 3] - c) + c + x[3:6]
    return out, np.clip(q + x[6:], lo, hi)


def _image_basis(hulls: HullModel, T: np.ndarray, q: np.ndarray, lo: np.ndarray,
                 hi: np.ndarray, floor: float = 1e-2, h: float = 1e-4) -> np.ndarray:
    """Whitening basis of the perturbations: ``x = B y`` moves the hull vertices' pixels by
    ``|y|`` pixels RMS along each column's direction (singular vectors of the image Jacobian;
    singular values floored at ``floor`` × the largest, e.g. for a cylinder's roll).

    Returns
    -------
    B : ndarray, shape (6 + k, 6 + k)
    """
    cam = hulls.camera
    n = 6 + len(q)
    cm = hulls.center_model

    def pix(x):
        P = hulls.points_cam(*_perturbed(T, q, x, cm, lo - 1.0, hi + 1.0))
        return np.concatenate([cam.fx * P[:, 0] / P[:, 2], cam.fy * P[:, 1] / P[:, 2]])

    J = np.empty((2 * len(hulls.points), n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = h
        J[:, j] = (pix(e) - pix(-e)) / (2 * h)
    _, S, Vt = np.linalg.svd(J / np.sqrt(len(hulls.points)), full_matrices=False)
    return Vt.T / np.maximum(S, floor * S[0])


def refine_on_silhouette(model: ArticulatedModel, camera: Camera, sil: np.ndarray,
                         cam_T_model, dofs, hulls: HullModel | None = None, band_px: int = 3,
                         max_iterations: int = 30, band: BoundaryBand | None = None
                         ) -> tuple[np.ndarray, np.ndarray, float, int]:
    """Polish a pose on the silhouette with a smooth, sub-pixel coverage model.

    The residuals are the projected part hulls' coverage of each pixel within ``band_px`` of
    the silhouette's boundary (:func:`~monotrack.init._search.convex_coverage`) minus the
    silhouette there (0 or 1). Unlike the IoU of a rasterised mask they change continuously
    with the pose, so the perspective cues that fix a thin cylinder's distance and
    out-of-plane tilt (its apparent width, ~0.1 pixel per cm at 2 m for a 40 mm pipe, and its
    ends) are seen. Levenberg–Marquardt on the pose perturbation (rotation about the body's
    centre, translation, DOFs) in coordinates whitened by the hull vertices' image Jacobian
    (:func:`_image_basis`, re-computed each iteration), so every direction, the weak
    depth/tilt ones included, moves the image comparably; the Jacobian by central differences
    of 0.1 pixel. Exact for convex parts only (the projected hull is then the part's outline;
    a part with more hull vertices than ``HullModel``'s ``max_points`` is subsampled and
    slightly under-filled).

    Parameters
    ----------
    model : ArticulatedModel
    camera : Camera
    sil : ndarray, shape (H, W), bool
        The silhouette; :func:`silhouette` with ``smooth=False`` (no blur or closing to fill
        the concave corners).
    cam_T_model : gtsam.Pose3 or array-like, shape (4, 4)
        Starting pose (rest model frame → camera frame).
    dofs : array-like, shape (k,)
        Starting DOFs (rad / m).
    hulls : HullModel, optional
    band_px : int
        Half-width of the compared band, pixels.
    max_iterations : int
        Most Levenberg–Marquardt iterations.
    band : BoundaryBand, optional
        The band of ``sil`` (computed if not given; pass it to polish several poses).

    Returns
    -------
    cam_T_model : ndarray, shape (4, 4)
    dofs : ndarray, shape (k,)
    score : float
        Soft IoU (:func:`~monotrack.init._search.soft_iou`) of the coverage with the
        silhouette at the result.
    n_evals : int
        Coverage evaluations.

    Raises
    ------
    InputError
        A silhouette not of the camera's size, a pose not 4×4, DOFs not of the model's
        count, or non-finite numbers.
    """
    sil = np.asarray(sil)
    if sil.shape != (camera.height, camera.width):
        raise InputError(f"the silhouette is {sil.shape}, the camera {camera.width}x"
                         f"{camera.height}", None, "sil")
    T = cam_T_model.matrix() if isinstance(cam_T_model, gtsam.Pose3) else \
        np.array(cam_T_model, float)
    q = np.array(dofs, float).reshape(-1)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise InputError("cam_T_model must be a finite 4x4 pose", None, "cam_T_model")
    if q.shape != (model.n_dofs,) or not np.isfinite(q).all():
        raise InputError(f"dofs must be {model.n_dofs} finite numbers, got {q.shape}", None,
                         "dofs")
    hulls = hulls or HullModel(model, camera)
    lim = np.asarray(model.dof_limits, float).reshape(-1, 2)
    lo, hi = lim[:, 0], lim[:, 1]
    band = band if band is not None else BoundaryBand(sil, band_px)
    cm = hulls.center_model
    n = 6 + len(q)
    h = 0.1  # finite-difference step, whitened units (pixels)

    def resid(y, T, q, B):
        P = hulls.points_cam(*_perturbed(T, q, B @ y, cm, lo, hi))
        if not (P[:, 2] > 1e-3).all():
            return None
        uv, ok = camera.project(P)  # with the lens distortion
        if not ok.all():
            return None
        polys = [cv2.convexHull(c) for c in np.split(uv.astype(np.float32), hulls.splits)]
        return convex_coverage(polys, band.points) - band.inside

    B = _image_basis(hulls, T, q, lo, hi)
    r = resid(np.zeros(n), T, q, B)
    n_evals = 1
    if r is None or not len(r):
        return T, q, 0.0, n_evals
    f = float(r @ r)
    lam = 1e-2
    for _ in range(int(max_iterations)):
        J = np.empty((len(r), n))
        for j in range(n):
            e = np.zeros(n)
            e[j] = h
            rp, rm = resid(e, T, q, B), resid(-e, T, q, B)
            if rp is None or rm is None:  # a perturbation leaves the camera's view
                J = None
                break
            J[:, j] = (rp - rm) / (2 * h)
        n_evals += 2 * n
        if J is None:
            break
        g, H = J.T @ r, J.T @ J
        step = None
        for _ in range(8):  # Levenberg–Marquardt damping
            dy = -np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-9), g)
            r2 = resid(dy, T, q, B)
            n_evals += 1
            if r2 is not None and float(r2 @ r2) < f:
                step = dy
                break
            lam *= 4.0
        if step is None:
            break
        T, q = _perturbed(T, q, B @ step, cm, lo, hi)
        r, f = r2, float(r2 @ r2)
        lam = max(lam / 3.0, 1e-6)
        if np.linalg.norm(step) < 1e-3:
            break
        B = _image_basis(hulls, T, q, lo, hi)
    return T, q, soft_iou(r + band.inside, band), n_evals


def render_iou(model: ArticulatedModel, camera: Camera, sil: np.ndarray, cam_T_model,
               dofs) -> float:
    """IoU of the Z-buffer rendering with the silhouette (full resolution)."""
    return iou(render(model, camera, cam_T_model, dofs).mask, sil)


def refine_on_limbs(model: ArticulatedModel, camera: Camera, image: np.ndarray,
                    cam_T_model, dofs, search_px=(16.0, 12.0, 8.0, 8.0, 6.0, 6.0),
                    sigma_px: float = 1.0, point_matches=(), priors=None, seed: int = 0,
                    limbs=None):
    """Iterated limb registration + robust localisation from a starting pose.

    Returns
    -------
    (cam_T_model gtsam.Pose3, dofs ndarray, Localization or None, edge matches list)
    """
    from monotrack.track import LimbModality, TrackerConfig

    limbs = limbs or LimbModality(model, camera, TrackerConfig(seed=seed).validate(),
                                  np.random.default_rng(seed))
    priors = _dof_priors(model) if priors is None else priors
    pose = cam_T_model if isinstance(cam_T_model, gtsam.Pose3) else gtsam.Pose3(
        np.asarray(cam_T_model, float))
    q = np.asarray(dofs, float)
    loc, em = None, []
    for sh in search_px:
        try:
            found = limbs.at_pose(image, pose, q, search_half=sh)
        except Exception:  # a pose far off the image: no limbs
            found = []
        if len(found) + len(point_matches) < 3:
            break
        try:
            new = localize(model, camera, point_matches, found, cam_T_model0=pose, dofs0=q,
                           sigma_px=sigma_px, robust="cauchy", priors=priors,
                           max_iterations=50)
        except (UnderconstrainedError, RuntimeError, InputError):
            # a hypothesis gone degenerate (a limb seen end-on): abandoned here
            break
        if not np.isfinite(new.cost) or new.cam_T_model.translation()[2] <= 0.05:
            break
        loc, em = new, found
        pose, q = new.cam_T_model, new.dofs
    return pose, q, loc, em


def auto_init(model: ArticulatedModel, camera: Camera, image: np.ndarray,
              config: AutoInitConfig | None = None) -> InitResult:
    """Find the model's pose in an image of a dark body on a white background, from nothing.

    Parameters
    ----------
    model : ArticulatedModel
    camera : Camera
    image : ndarray, shape (H, W), uint8
        A grey frame of the camera's size.
    config : AutoInitConfig, optional

    Returns
    -------
    InitResult

    Raises
    ------
    InputError
        Wrong image size or type, or no dark body in it.
    """
    t0 = time.perf_counter()
    cfg = config or AutoInitConfig()
    img = np.asarray(image)
    if img.ndim != 2 or img.dtype != np.uint8:
        raise InputError(f"expected a grey uint8 image (H, W), got {img.dtype} {img.shape}",
                         None, "image")
    if img.shape != (camera.height, camera.width):
        raise InputError(f"the image is {img.shape[1]}x{img.shape[0]}, the camera "
                         f"{camera.width}x{camera.height}", None, "image")
    sil = silhouette(img)
    if sil.sum() < cfg.min_area_px:
        raise InputError(f"no dark body found (silhouette of {int(sil.sum())} pixels; expected "
                         "a dark body on a light background)", None, "image")
    hulls = HullModel(model, camera, cfg.mask_scale)
    sil_s = _small(sil, hulls)
    hyps = coarse_hypotheses(model, camera, sil, cfg, hulls)
    hyps = _with_prior(model, hulls, hyps, cfg.root_above)
    if not hyps:
        raise InputError("no pose hypothesis fits the silhouette", None, "image")
    stats = mask_moments(sil)
    local = [refine_hypothesis_iou(model, hulls, sil_s, stats, h, cfg.local_iterations)
             for h in _distinct(hyps, cfg.n_local)]
    local = _with_prior(model, hulls, local, cfg.root_above)
    local.sort(key=lambda h: -h.score)
    starts = _distinct(local, cfg.n_limb, min_angle_deg=10.0, min_dof_deg=8.0)
    if cfg.mirrors:
        mirrored = [refine_hypothesis_iou(model, hulls, sil_s, stats,
                                          depth_mirror(model, hulls, h), cfg.local_iterations)
                    for h in starts]
        # a side view's mirror is the pose itself: keep the mirrors distinct from the starts
        starts = _distinct(starts + _with_prior(model, hulls, mirrored, cfg.root_above),
                           2 * len(starts), min_angle_deg=10.0, min_dof_deg=8.0)
    from monotrack.track import LimbModality, TrackerConfig

    limbs = LimbModality(model, camera, TrackerConfig(seed=cfg.seed).validate(),
                         np.random.default_rng(cfg.seed))
    priors = _dof_priors(model, cfg.narrow_prior_fraction)
    finals = []
    for h in starts:
        pose, q, loc, em = refine_on_limbs(model, camera, img, h.cam_T_model, h.dofs,
                                           cfg.limb_search_px, cfg.sigma_px, priors=priors,
                                           seed=cfg.seed, limbs=limbs)
        score = render_iou(model, camera, sil, pose, q)
        finals.append(Hypothesis(pose.matrix(), np.asarray(q, float), score,
                                 _robust_rms(loc, em)))
    finals.sort(key=lambda f: -f.score)
    best = finals[0]
    pose, q = gtsam.Pose3(best.cam_T_model), best.dofs
    loc, em = None, []
    if cfg.final_search_px:
        pose2, q2, loc2, em2 = refine_on_limbs(model, camera, img, pose, q, cfg.final_search_px,
                                               cfg.sigma_px, priors=priors, seed=cfg.seed,
                                               limbs=limbs)
        score2 = render_iou(model, camera, sil, pose2, q2) if loc2 is not None else -1.0
        if score2 >= best.score:  # kept only if the rendering fits the silhouette better
            pose, q, loc, em = pose2, q2, loc2, em2
    score = render_iou(model, camera, sil, pose, q)
    polish = cfg.silhouette_polish
    if polish is None:
        polish = bool(hulls.convex.all())
    if polish:
        sharp = silhouette(img, smooth=False)
        band = BoundaryBand(sharp, cfg.silhouette_band_px)
        polished = [refine_on_silhouette(model, camera, sharp, T, d, hulls,
                                         cfg.silhouette_band_px, cfg.silhouette_iterations,
                                         band)
                    for T, d in [(pose.matrix(), q)] + [(f.cam_T_model, f.dofs) for f in finals]]
        T3, q3, _, _ = max(polished, key=lambda p: p[2])
        # kept only if the rendering fits the (sharp) silhouette better than the limbs' winner
        if render_iou(model, camera, sharp, T3, q3) >= render_iou(model, camera, sharp, pose, q):
            pose, q = gtsam.Pose3(T3), q3
            score = render_iou(model, camera, sil, pose, q)
    rms = float(np.sqrt(np.mean(loc.edge_residuals_px ** 2))) if loc is not None and len(em) \
        else best.rms_px
    return InitResult(pose, np.asarray(q, float), float(score), rms, len(em), 0,
                      time.perf_counter() - t0, finals)
