"""Manual initialisation from clicked landmarks, and the check overlay.

The clicked landmarks are point matches (2 residuals each). Three landmarks give 6 residuals
for 6 + k unknowns (9 for the leg), so the limbs of the frame (registered on the dark/white
steps, as the tracker does) and soft DOF priors (middle of the limits, half-width sigma) join
them. The starting pose comes from a multi-start like :func:`~monotrack.init.auto_init`'s: for
every viewing direction and DOF grid value, the in-plane rotation, scale and position that best
fit the projected landmarks to the clicks are solved in closed form (2D similarity,
Umeyama 1991); the best few, ranked by that fit and the silhouette overlap, are localised on
clicks + limbs and the one with the best IoU and consistent clicks wins.
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from monotrack.camera import Camera
from monotrack.errors import InputError
from monotrack.init._auto import (
    InitResult,
    _distinct,
    _small,
    refine_on_limbs,
    render_iou,
    silhouette,
)
from monotrack.init._clicks import Clicks
from monotrack.init._search import (
    HullModel,
    Hypothesis,
    dof_grid,
    fibonacci_directions,
    iou,
    rotation_to_z,
)
from monotrack.model import ArticulatedModel

__all__ = ["init_overlay", "manual_init"]

#: Fewer clicked model points than this cannot start the pose search.
MIN_CLICKS = 3


def _similarity_2d(src: np.ndarray, dst: np.ndarray):
    """Least-squares ``dst ≈ s R src + t`` (2D, Umeyama 1991): (s, R (2, 2), t (2,), rms)."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    var = (a * a).sum() / len(src)
    if var <= 0:
        return None
    C = b.T @ a / len(src)
    U, S, Vt = np.linalg.svd(C)
    D = np.diag([1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / var)
    t = mu_d - s * R @ mu_s
    rms = float(np.sqrt(((s * a @ R.T - b) ** 2).sum(1).mean()))
    return s, R, t, rms


def _click_rms(model, camera, pose, q, part, P, pix) -> float:
    kin = model.kinematics(pose, q)
    proj, _ = camera.project(model.points_cam(kin, part, P))
    return float(np.sqrt(np.mean(np.sum((proj - pix) ** 2, axis=1))))


def manual_init(model: ArticulatedModel, camera: Camera, image: np.ndarray, clicks: Clicks,
                sigma_px: float = 2.0, n_directions: int = 300, n_limb: int = 3,
                seed: int = 0) -> InitResult:
    """The first frame's pose from clicked landmarks (plus the frame's limbs and DOF priors).

    Parameters
    ----------
    model : ArticulatedModel
    camera : Camera
    image : ndarray, shape (H, W), uint8
    clicks : Clicks
        At least 3 landmarks / model points, on at least as many parts as matter (click the
        hip, knee and ankle centres of the leg; the pipes' ends and hinge).
    sigma_px : float
        Accuracy of a click, pixels.
    n_directions, n_limb : int
        Viewing directions of the start search; hypotheses localised.
    seed : int

    Returns
    -------
    InitResult
        ``rms_px``: RMS reprojection error of the clicks at the solution.

    Raises
    ------
    InputError
        Too few clicks, wrong image.
    """
    t0 = time.perf_counter()
    img = np.asarray(image)
    if img.ndim != 2 or img.dtype != np.uint8 or img.shape != (camera.height, camera.width):
        raise InputError(f"expected a grey uint8 image of {camera.width}x{camera.height}, got "
                         f"{img.dtype} {img.shape}", None, "image")
    matches = clicks.point_matches(model)
    if len(matches) < MIN_CLICKS:
        raise InputError(f"{len(matches)} clicked model points; at least {MIN_CLICKS} are needed "
                         "(e.g. hip_center, knee_center, ankle_center)", None, "landmarks")
    for m in matches:
        if m.part not in model.parts:
            raise InputError(f"unknown part {m.part!r}", None, "model_points")
    part = np.array([model.part_index(m.part) for m in matches])
    P = np.array([m.point_model for m in matches])
    pix = np.array([m.pixel for m in matches])
    hulls = HullModel(model, camera, 4)
    sil = silhouette(img)
    sil_s = _small(sil, hulls)
    center = hulls.center_model
    # start search: closed-form similarity per (direction, DOF value), weak perspective
    grid, _ = dof_grid(model)
    z0 = 2.0
    hyps = []
    I = np.eye(4)
    for q in grid:
        kin = model.kinematics(I, q)
        X_q = model.points_cam(kin, part, P) - center
        H_q = hulls.points_cam(I, q) - center
        for d in fibonacci_directions(n_directions):
            R_d = rotation_to_z(d)
            X = X_q @ R_d.T
            src = camera.fx * X[:, :2] / z0
            sim = _similarity_2d(src, pix)
            if sim is None:
                continue
            s, R2, t2, rms = sim
            Rz = np.eye(3)
            Rz[:2, :2] = R2
            z = z0 / s
            c = np.array([(t2[0] - camera.cx) / camera.fx * z,
                          (t2[1] - camera.cy) / camera.fy * z, z])
            T = np.eye(4)
            T[:3, :3] = Rz @ R_d
            T[:3, 3] = c - T[:3, :3] @ center
            hyps.append((rms, T, q.copy(), H_q))
    hyps.sort(key=lambda h: h[0])
    scored = []
    for rms, T, q, H_q in hyps[:60]:
        polys = hulls.polygons(H_q @ T[:3, :3].T + (T[:3, :3] @ center + T[:3, 3]))
        ov = iou(hulls.raster(polys), sil_s) if polys is not None else 0.0
        scored.append(Hypothesis(T, q, ov - rms / (10.0 * sigma_px)))
    scored.sort(key=lambda h: -h.score)
    finals = []
    from monotrack.track import LimbModality, TrackerConfig

    limbs = LimbModality(model, camera, TrackerConfig(seed=seed).validate(),
                         np.random.default_rng(seed))
    for h in _distinct(scored, n_limb, 10.0, 8.0):
        pose, q, loc, em = refine_on_limbs(model, camera, img, h.cam_T_model, h.dofs,
                                           sigma_px=1.0, point_matches=matches, seed=seed,
                                           limbs=limbs)
        if loc is None:
            continue
        # the clicks chose the basin; the limbs alone (with the DOF priors) are more precise
        # than a few clicks: polish on them, and keep it if the clicks still agree
        pose2, q2, loc2, em2 = refine_on_limbs(model, camera, img, pose, q,
                                               search_px=(6.0, 6.0, 6.0), sigma_px=1.0,
                                               seed=seed, limbs=limbs)
        if loc2 is not None:
            r2 = _click_rms(model, camera, pose2, q2, part, P, pix)
            if r2 <= max(3.0 * sigma_px, 1.5 * _click_rms(model, camera, pose, q, part, P, pix)):
                pose, q, loc, em = pose2, q2, loc2, em2
        click_rms = _click_rms(model, camera, pose, q, part, P, pix)
        ov = render_iou(model, camera, sil, pose, q)
        finals.append((ov - click_rms / (10.0 * sigma_px), ov, click_rms, pose, q, loc, em))
    if not finals:
        raise InputError("the clicks and the image's limbs do not determine a pose; check the "
                         "landmark names and positions", None, "landmarks")
    finals.sort(key=lambda f: -f[0])
    _, ov, click_rms, pose, q, loc, em = finals[0]
    return InitResult(pose, np.asarray(q, float), float(ov), click_rms, len(em), len(matches),
                      time.perf_counter() - t0,
                      [Hypothesis(f[3].matrix(), f[4], f[1]) for f in finals])


def init_overlay(image: np.ndarray, model: ArticulatedModel, camera: Camera, cam_T_model,
                 dofs, clicks: Clicks | None = None) -> np.ndarray:
    """The model drawn on the frame at a pose, with the clicks (red) and landmarks (green).

    Returns
    -------
    ndarray, shape (H, W, 3), uint8 (BGR)
    """
    from monotrack.track import draw_overlay

    out = draw_overlay(np.asarray(image), model, camera, cam_T_model, dofs)
    names = list(model.landmarks)
    if names:
        kin = model.kinematics(cam_T_model, dofs)
        part = np.array([model.part_index(model.landmarks[n].part) for n in names])
        Pm = np.array([model.landmarks[n].point for n in names])
        pix, valid = camera.project(model.points_cam(kin, part, Pm))
        for p, ok in zip(pix, valid):
            if ok:
                cv2.drawMarker(out, (int(round(p[0])), int(round(p[1]))), (0, 200, 0),
                               cv2.MARKER_CROSS, 10, 1, cv2.LINE_AA)
    if clicks is not None:
        for p in list(clicks.landmarks.values()) + [mp[2] for mp in clicks.model_points]:
            cv2.circle(out, (int(round(p[0])), int(round(p[1]))), 4, (0, 0, 255), 1, cv2.LINE_AA)
        for p in clicks.points:
            cv2.circle(out, (int(round(p[0])), int(round(p[1]))), 2, (255, 0, 255), -1)
    return out
