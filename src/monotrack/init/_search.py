"""Pose hypotheses for initialisation: orientations, DOF grids, fast projected-hull masks.

A hypothesis is a root rotation, DOF values and a translation. The coarse stages score
thousands of them, so a part's projection is approximated by the filled convex hull of its
projected 3D convex-hull vertices (exact for convex parts, a slight over-fill for the lofted
leg), drawn at a reduced resolution with ``cv2.fillConvexPoly``.

The silhouette polish needs the opposite: an IoU that varies smoothly with the pose, without
the pixel quantisation of a rasterised mask. :func:`convex_coverage` gives each pixel near the
silhouette's boundary (:class:`BoundaryBand`) the fraction of it a convex polygon covers,
approximated by ``clip(0.5 + d, 0, 1)`` with ``d`` the signed distance (pixels, positive
inside) of the pixel centre to the polygon's boundary: exact for an axis-aligned straight edge,
unbiased (a pixel centre on the edge counts one half) and continuous in the vertices.
:func:`soft_iou` compares it with the binary silhouette.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from monotrack.camera import Camera
from monotrack.model import ArticulatedModel

__all__ = ["BoundaryBand", "HullModel", "Hypothesis", "convex_coverage", "dof_grid",
           "fibonacci_directions", "rotation_to_z", "rot_z", "mask_moments", "soft_iou"]


@dataclass
class Hypothesis:
    """A candidate pose.

    Attributes
    ----------
    cam_T_model : ndarray, shape (4, 4)
    dofs : ndarray, shape (k,)
    score : float
        Higher is better (IoU, or minus a reprojection error).
    rms_px : float
        Robust RMS of the limb residuals after localisation on the limbs (NaN before), pixels.
    """

    cam_T_model: np.ndarray
    dofs: np.ndarray
    score: float = -np.inf
    rms_px: float = np.nan


def fibonacci_directions(n: int) -> np.ndarray:
    """``n`` nearly uniform unit vectors on the sphere, shape (n, 3)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def rotation_to_z(d: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``d`` to +z, shape (3, 3)."""
    d = np.asarray(d, float) / np.linalg.norm(d)
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(d, z)
    s, c = np.linalg.norm(v), float(d @ z)
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = v / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * K + (1 - c) * K @ K


def rot_z(psi: float) -> np.ndarray:
    """Rotation by ``psi`` (rad) about the camera's optical axis, shape (3, 3)."""
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def dof_grid(model: ArticulatedModel, step_deg: float = 10.0, wide_rad: float = np.pi / 2,
             max_values: int = 40) -> tuple[np.ndarray, list[int]]:
    """DOF values to try: a grid over the wide rotation DOFs, the others at mid-range.

    A rotation DOF whose limits span more than ``wide_rad`` (or has no limits) is sampled every
    ``step_deg`` within its limits (over ±180° without limits, at most ``max_values`` values);
    every other DOF stays at the middle of its limits (0 without limits).

    Returns
    -------
    grid : ndarray, shape (n, k)
    wide : list of int
        Indices of the sampled DOFs.
    """
    k = model.n_dofs
    mid = np.zeros(k)
    axes = []
    wide = []
    for i, (d, lim) in enumerate(zip(model.dofs, model.dof_limits)):
        lo, hi = float(lim[0]), float(lim[1])
        finite = np.isfinite(lo) and np.isfinite(hi)
        if finite:
            mid[i] = 0.5 * (lo + hi)
        if d.type == "rotation" and (not finite or hi - lo > wide_rad):
            if not finite:
                lo, hi = -np.pi, np.pi
            n = int(min(max_values, max(2, np.ceil((hi - lo) / np.radians(step_deg)) + 1)))
            axes.append(np.linspace(lo, hi, n))
            wide.append(i)
    if not axes:
        return mid[None, :], wide
    mesh = np.meshgrid(*axes, indexing="ij")
    grid = np.repeat(mid[None, :], mesh[0].size, axis=0)
    for j, i in enumerate(wide):
        grid[:, i] = mesh[j].ravel()
    return grid, wide


def mask_moments(mask: np.ndarray) -> tuple[float, np.ndarray, float]:
    """(area in pixels, centroid (u, v), principal-axis angle in rad) of a binary mask."""
    m = cv2.moments(mask.astype(np.uint8), binaryImage=True)
    area = m["m00"]
    if area <= 0:
        return 0.0, np.array([np.nan, np.nan]), np.nan
    c = np.array([m["m10"] / area, m["m01"] / area])
    theta = 0.5 * np.arctan2(2.0 * m["mu11"], m["mu20"] - m["mu02"])
    return float(area), c, float(theta)


class HullModel:
    """Each part's 3D convex-hull vertices, for fast approximate masks of many poses.

    Parameters
    ----------
    model : ArticulatedModel
    camera : Camera
        The full-size camera; masks are drawn at ``1 / scale`` of its resolution.
    scale : int
        Down-sampling factor of the masks.
    max_points : int
        Hull vertices kept per part (farthest-point sampling).
    convex_tolerance : float
        A part counts as convex (``convex``) when its volume is at least ``1 − tolerance``
        of its convex hull's (and its mesh is watertight): then its projected hull polygon is
        its exact silhouette.

    Attributes
    ----------
    points : ndarray, shape (n, 3)
        The kept hull vertices, rest model frame (each part's own coordinates), metres.
    part : ndarray, shape (n,), int
        The part of each point.
    convex : ndarray, shape (n_parts,), bool
        Which parts are convex (see ``convex_tolerance``).
    center_model : ndarray, shape (3,)
        Mean of all mesh vertices, rest model frame, metres.
    """

    def __init__(self, model: ArticulatedModel, camera: Camera, scale: int = 4,
                 max_points: int = 64, convex_tolerance: float = 0.01):
        self.model = model
        self.camera = camera
        self.scale = int(scale)
        self.size = (int(np.ceil(camera.width / scale)), int(np.ceil(camera.height / scale)))
        pts, part = [], []
        for i, name in enumerate(model.part_names):
            mesh = model.parts[name].mesh
            try:
                V = np.asarray(mesh.convex_hull.vertices, float)
            except Exception:  # degenerate mesh: fall back on all its vertices
                V = np.asarray(mesh.vertices, float)
            if len(V) > max_points:  # farthest-point subsample: keeps the extremes
                V = _farthest_points(V, max_points)
            pts.append(V)
            part.append(np.full(len(V), i))
        self.convex = np.array([_is_convex(model.parts[n].mesh, convex_tolerance)
                                for n in model.part_names])
        self.points = np.concatenate(pts)
        self.part = np.concatenate(part)
        self.splits = np.cumsum([len(p) for p in pts])[:-1]
        self.center_model = np.asarray(
            np.concatenate([np.asarray(model.parts[n].mesh.vertices, float)
                            for n in model.part_names]).mean(axis=0))

    def points_cam(self, cam_T_model: np.ndarray, dofs: np.ndarray) -> np.ndarray:
        """Hull vertices in the camera frame, shape (n, 3)."""
        kin = self.model.kinematics(cam_T_model, dofs)
        return self.model.points_cam(kin, self.part, self.points)

    def polygons(self, points_cam: np.ndarray) -> list[np.ndarray] | None:
        """Each part's projected hull polygon (full-resolution pixels, float32, (m, 1, 2)).

        Pinhole projection without distortion (coarse stages only). None if a point is
        behind the camera or absurdly far outside the image.
        """
        z = points_cam[:, 2]
        if not (z > 1e-3).all():
            return None
        c = self.camera
        uv = np.empty((len(z), 2), np.float32)
        uv[:, 0] = c.fx * points_cam[:, 0] / z + c.cx
        uv[:, 1] = c.fy * points_cam[:, 1] / z + c.cy
        if (np.abs(uv) > 8 * max(c.width, c.height)).any():
            return None
        return [cv2.convexHull(chunk) for chunk in np.split(uv, self.splits)]

    @staticmethod
    def stats(polygons: list[np.ndarray]) -> tuple[float, np.ndarray, float]:
        """(area, centroid (u, v), principal-axis angle) of the polygons' union, approximately.

        Sums the polygons' moments (an overlap counts twice): pixels, full resolution.
        """
        m00 = m10 = m01 = m20 = m11 = m02 = 0.0
        for p in polygons:
            m = cv2.moments(p)
            m00 += m["m00"]
            m10 += m["m10"]
            m01 += m["m01"]
            m20 += m["m20"]
            m11 += m["m11"]
            m02 += m["m02"]
        if m00 <= 0:
            return 0.0, np.array([np.nan, np.nan]), np.nan
        cu, cv = m10 / m00, m01 / m00
        mu20, mu11, mu02 = m20 / m00 - cu * cu, m11 / m00 - cu * cv, m02 / m00 - cv * cv
        return float(m00), np.array([cu, cv]), float(0.5 * np.arctan2(2 * mu11, mu20 - mu02))

    def raster(self, polygons: list[np.ndarray]) -> np.ndarray:
        """The polygons filled at the reduced resolution, shape (H / scale, W / scale), uint8."""
        W, H = self.size
        mask = np.zeros((H, W), np.uint8)
        s = self.scale
        for p in polygons:
            q = np.round(((p + 0.5) / s - 0.5) * 16).astype(np.int32)
            cv2.fillConvexPoly(mask, q, 1, cv2.LINE_8, shift=4)
        return mask

    def mask(self, cam_T_model: np.ndarray, dofs: np.ndarray) -> np.ndarray | None:
        polys = self.polygons(self.points_cam(cam_T_model, dofs))
        return None if polys is None else self.raster(polys)


def _is_convex(mesh, tolerance: float) -> bool:
    try:
        if not mesh.is_watertight:
            return False
        hull = float(mesh.convex_hull.volume)
        return hull > 0 and abs(float(mesh.volume)) >= (1.0 - tolerance) * hull
    except Exception:  # a degenerate mesh: no convexity claimed
        return False


class BoundaryBand:
    """The pixels of a mask within ``half_px`` of its boundary, for :func:`soft_iou`.

    Pixels farther inside count as covered and those farther outside as empty, whatever the
    pose: the band must hold the model's boundary (true after the limb localisation, a few
    pixels off at most), which keeps an evaluation to a few thousand pixels.

    Parameters
    ----------
    mask : ndarray, shape (H, W), bool
    half_px : int
        Half-width of the band, pixels.

    Attributes
    ----------
    points : ndarray, shape (n, 2)
        Pixel centres (u, v) of the band, pixels.
    inside : ndarray, shape (n,)
        1.0 where the mask is set, else 0.0.
    n_interior : int
        Mask pixels inside the band's inner edge.
    """

    def __init__(self, mask: np.ndarray, half_px: int = 3):
        m = np.asarray(mask).astype(np.uint8)
        k = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * int(half_px) + 1,) * 2)
        band = (cv2.dilate(m, k) > 0) & ~(cv2.erode(m, k, borderType=cv2.BORDER_REPLICATE) > 0)
        self.n_interior = int(np.count_nonzero(m.astype(bool) & ~band))
        v, u = np.nonzero(band)
        self.points = np.stack([u, v], axis=1).astype(float)
        self.inside = m[v, u].astype(float)


def convex_coverage(polygons: list[np.ndarray], points: np.ndarray) -> np.ndarray:
    """Fraction of each pixel covered by the union of convex polygons, approximately.

    ``clip(0.5 + d, 0, 1)`` with ``d`` the signed distance of the pixel centre to the polygon
    (pixels, positive inside; the least distance to an edge line, which is exact inside and
    near the edges), the maximum over the polygons. Exact for an axis-aligned edge, unbiased
    along any straight edge; outside a corner the edge lines are nearer than the corner, so a
    convex corner over-counts by at most 1/4 pixel.

    Parameters
    ----------
    polygons : list of ndarray, shape (m, 1, 2) or (m, 2)
        Convex polygons (either orientation), pixels.
    points : ndarray, shape (n, 2)
        Pixel centres (u, v), pixels.

    Returns
    -------
    ndarray, shape (n,), in [0, 1]
    """
    p = np.asarray(points, float)
    c = np.zeros(len(p))
    for poly in polygons:
        P = np.asarray(poly, float).reshape(-1, 2)
        if len(P) < 3:
            continue
        Q = np.roll(P, -1, axis=0)
        area2 = float(np.sum(P[:, 0] * Q[:, 1] - Q[:, 0] * P[:, 1]))
        if abs(area2) < 1e-9:
            continue
        lo, hi = P.min(axis=0) - 0.5, P.max(axis=0) + 0.5      # coverage 0 outside
        near = np.flatnonzero((p[:, 0] > lo[0]) & (p[:, 0] < hi[0]) & (p[:, 1] > lo[1])
                              & (p[:, 1] < hi[1]))
        if not len(near):
            continue
        E = Q - P
        n = np.stack([-E[:, 1], E[:, 0]], axis=1) * np.sign(area2)   # inward normals
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
        d = n @ p[near].T                                        # (edges, points)
        d -= np.sum(P * n, axis=1)[:, None]
        cov = np.clip(0.5 + d.min(axis=0), 0.0, 1.0)
        c[near] = np.maximum(c[near], cov)
    return c


def soft_iou(coverage: np.ndarray, band: BoundaryBand) -> float:
    """IoU of a fractional coverage of the band's pixels with the mask (interior counted in)."""
    inter = band.n_interior + float(np.minimum(coverage, band.inside).sum())
    union = band.n_interior + float(np.maximum(coverage, band.inside).sum())
    return inter / union if union > 0 else 0.0


def _farthest_points(V: np.ndarray, n: int) -> np.ndarray:
    """``n`` of the points ``V`` chosen greedily farthest from those already chosen."""
    chosen = [int(np.argmax(np.linalg.norm(V - V.mean(0), axis=1)))]
    d = np.linalg.norm(V - V[chosen[0]], axis=1)
    for _ in range(n - 1):
        j = int(np.argmax(d))
        chosen.append(j)
        d = np.minimum(d, np.linalg.norm(V - V[j], axis=1))
    return V[chosen]


def iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two binary masks of the same shape."""
    a = a.astype(bool)
    b = b.astype(bool)
    union = np.count_nonzero(a | b)
    return float(np.count_nonzero(a & b)) / union if union else 0.0
