"""A vectorised Z-buffer rasteriser for articulated meshes (numpy only, CPU).

Every triangle facing the camera is projected with :meth:`Camera.project` (lens distortion
included at the vertices; edges are straight in the image), and every pixel centre inside its
projection becomes a candidate ``(face, pixel)`` pair. The candidates of all faces are made at
once from per-row spans of each face's bounding box (the row's crossing of the triangle's edges,
one pixel margin; ``np.repeat`` over rows, then over span lengths), tested with the three edge
functions, given the exact depth of the pixel's viewing ray on the face's plane, and the nearest
candidate of each pixel wins (a true Z-buffer, no depth sorting heuristics). The winner's
surface point is the ray–plane intersection, expressed in the part's rest model frame: texture
looked up there is perspective-correct by construction. Extra rigid meshes (scenery) can share
the Z-buffer (:func:`render`'s ``extra_meshes``).
"""

from __future__ import annotations

from collections.abc import Sequence

import gtsam
import numpy as np
import trimesh
from numpy.typing import ArrayLike

from monotrack.camera import Camera
from monotrack.model import ArticulatedModel, Kinematics

__all__ = [
    "Rendering",
    "front_faces",
    "lambert_shading",
    "render",
    "surface_barycentrics",
    "visible_faces",
    "visible_points",
    "zbuffer",
]

_RAY_CACHE: dict[tuple, np.ndarray] = {}


def _ray_grid(camera: Camera) -> np.ndarray:
    """Undistorted normalised rays ``(x, y, 1)`` of every pixel centre, shape (H*W, 3)."""
    key = (camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy,
           tuple(float(d) for d in camera.dist))
    rays = _RAY_CACHE.get(key)
    if rays is None:
        v, u = np.mgrid[0:camera.height, 0:camera.width]
        pix = np.stack([u.ravel(), v.ravel()], axis=1).astype(float)
        xy = camera.normalized_from_pixels(pix)
        rays = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1)
        rays.setflags(write=False)
        if len(_RAY_CACHE) > 8:
            _RAY_CACHE.clear()
        _RAY_CACHE[key] = rays
    return rays


class Rendering:
    """Per-pixel maps of one rendered configuration.

    The full-image maps are built on first access from the per-covered-pixel arrays
    (:meth:`flat`), which are what inner loops should use.

    Attributes
    ----------
    depth : ndarray of float32, shape (H, W)
        Camera-frame z of the visible surface, metres; ``inf`` where no part covers the pixel.
    part_id : ndarray of int16, shape (H, W)
        Index of the visible part (``model.part_names`` order), -1 where empty.
    face_id : ndarray of int32, shape (H, W)
        Index of the visible face in that part's ``mesh.faces``, -1 where empty.
    points_model : ndarray of float64, shape (H, W, 3)
        The visible surface point in its part's *rest* model frame (metres): the pixel's viewing
        ray intersected with the face's plane. NaN where empty.
    mask : ndarray of bool, shape (H, W)
        Covered pixels.
    image : ndarray of float32, shape (H, W), or None
        The shader's output, if a shader was given.
    pixels : ndarray of int64, shape (m,)
        Linear indices (``v * W + u``) of the covered pixels, in increasing order; the flat
        arrays follow this order.
    cam_T_parts : ndarray, shape (n_parts + n_extra, 4, 4)
        The kinematics used (rest model frame of each part → camera), then the pose of each
        extra mesh (:func:`render`'s ``extra_meshes``).
    extra_meshes : tuple of trimesh.Trimesh
        The extra meshes drawn in the same Z-buffer; extra mesh ``j`` has ``part_id``
        ``n_parts + j`` and its ``points_model`` are in the mesh's own frame. Empty by default.
    """

    def __init__(self, shape: tuple[int, int], pixels: np.ndarray, cam_T_parts: np.ndarray,
                 flat: dict, extra_meshes: tuple = ()):
        self.shape = (int(shape[0]), int(shape[1]))
        self.pixels = pixels
        self.cam_T_parts = cam_T_parts
        self.extra_meshes = tuple(extra_meshes)
        self.image: np.ndarray | None = None
        self._flat = flat
        self._maps: dict[str, np.ndarray] = {}

    def _map(self, name: str, fill, dtype) -> np.ndarray:
        m = self._maps.get(name)
        if m is None:
            v = self._flat[name]
            m = np.full((self.shape[0] * self.shape[1],) + v.shape[1:], fill, dtype=dtype)
            m[self.pixels] = v
            m = m.reshape(self.shape + v.shape[1:])
            self._maps[name] = m
        return m

    @property
    def depth(self) -> np.ndarray:
        return self._map("depth", np.inf, np.float32)

    @property
    def part_id(self) -> np.ndarray:
        return self._map("part_id", -1, np.int16)

    @property
    def face_id(self) -> np.ndarray:
        return self._map("face_id", -1, np.int32)

    @property
    def points_model(self) -> np.ndarray:
        return self._map("points_model", np.nan, np.float64)

    @property
    def mask(self) -> np.ndarray:
        m = np.zeros(self.shape[0] * self.shape[1], dtype=bool)
        m[self.pixels] = True
        return m.reshape(self.shape)

    def flat(self, name: str) -> np.ndarray:
        """A per-pixel map restricted to the covered pixels, in ``pixels`` order.

        ``name`` is one of ``depth``, ``part_id``, ``face_id``, ``points_model``, ``points_cam``
        (camera-frame surface points, shape (m, 3)).
        """
        return self._flat[name]


def _part_arrays(meshes, cam_T_parts: np.ndarray, cull: bool):
    """Camera-frame vertices and front faces of every mesh, concatenated."""
    verts, faces, part_of, local, normals = [], [], [], [], []
    offset = 0
    for i, mesh in enumerate(meshes):
        G = cam_T_parts[i]
        R, t = G[:3, :3], G[:3, 3]
        V = np.asarray(mesh.vertices, dtype=float) @ R.T + t
        F = np.asarray(mesh.faces, dtype=np.int64)
        N = np.asarray(mesh.face_normals, dtype=float) @ R.T
        keep = np.arange(len(F))
        if cull:
            # front-facing: the outward normal points towards the optical centre
            keep = np.flatnonzero(np.einsum("ij,ij->i", N, V[F[:, 0]]) < 0.0)
        verts.append(V)
        faces.append(F[keep] + offset)
        normals.append(N[keep])
        part_of.append(np.full(len(keep), i, dtype=np.int16))
        local.append(keep.astype(np.int32))
        offset += len(V)
    return (np.concatenate(verts), np.concatenate(faces), np.concatenate(normals),
            np.concatenate(part_of), np.concatenate(local))


def render(model: ArticulatedModel, camera: Camera, cam_T_model: gtsam.Pose3 | ArrayLike,
           dofs: ArrayLike | None = None, shader=None, cull_back_faces: bool = True,
           kinematics: Kinematics | None = None,
           extra_meshes: Sequence[tuple[trimesh.Trimesh, ArrayLike]] | None = None,
           rows: tuple[int, int] | None = None) -> Rendering:
    """Rasterise an articulated model with a Z-buffer.

    Parameters
    ----------
    model : ArticulatedModel
    camera : Camera
        Its size sets the image size; lens distortion is applied to the vertices.
    cam_T_model : gtsam.Pose3 or array-like, shape (4, 4)
        Pose of the root part (rest model frame → camera frame).
    dofs : array-like, shape (k,), optional
        In ``model.dof_names`` order (rad / m); zeros by default.
    shader : callable, optional
        ``shader(rendering) -> ndarray (H, W)``; its result is stored in ``rendering.image``.
        See :func:`lambert_shading` for a building block.
    cull_back_faces : bool
        Skip faces whose outward normal points away from the camera (needs consistently wound
        meshes, which trimesh's ``fix_normals`` provides). They can never be the nearest
        surface of a closed mesh, so this is a speed-up only.
    kinematics : Kinematics, optional
        Precomputed ``model.kinematics(cam_T_model, dofs)`` (then ``cam_T_model`` and ``dofs``
        are ignored).
    extra_meshes : sequence of (trimesh.Trimesh, array-like of shape (4, 4)), optional
        More rigid meshes drawn in the same Z-buffer, each with its ``cam_T_mesh`` (mesh frame →
        camera): scenery such as a bicycle. Extra mesh ``j`` gets ``part_id`` ``n_parts + j``
        (``len(model.part_names) + j``); :func:`lambert_shading` and
        :func:`surface_barycentrics` handle them. None (default): the model alone.
    rows : (int, int), optional
        Rasterise only the image rows ``v0 <= v < v1`` (the others stay empty): a band of a
        rolling-shutter image. The band's pixels are exactly those of the full render.

    Returns
    -------
    Rendering

    Notes
    -----
    A pixel is covered when its centre lies inside (or on an edge of) a projected triangle.
    Faces with a vertex at or behind the optical centre are skipped (no near-plane clipping),
    which is harmless for a body metres away from the camera.
    """
    kin = kinematics if kinematics is not None else model.kinematics(cam_T_model, dofs)
    W, H = camera.width, camera.height
    rays = _ray_grid(camera)
    meshes = [model.parts[name].mesh for name in model.part_names]
    cam_T_parts = kin.cam_T_parts
    extras: tuple = ()
    if extra_meshes:
        extras = tuple(m for m, _ in extra_meshes)
        poses = []
        for j, (_, T) in enumerate(extra_meshes):
            T = np.asarray(T, dtype=float)
            if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                raise ValueError(f"Expected extra_meshes[{j}]'s cam_T_mesh with shape (4, 4), "
                                 f"finite, got shape {T.shape}")
            poses.append(T)
        meshes += list(extras)
        cam_T_parts = np.concatenate([cam_T_parts, np.stack(poses)])
    V, F, N, part_of, local = _part_arrays(meshes, cam_T_parts, cull_back_faces)
    pix2d, valid = camera.project(V)
    ok = valid[F].all(axis=1)
    F, N, part_of, local = F[ok], N[ok], part_of[ok], local[ok]
    P = pix2d[F]  # (f, 3, 2)
    zv = V[F][:, :, 2]
    zmin, zmax = zv.min(axis=1), zv.max(axis=1)
    x0 = np.maximum(np.ceil(P[:, :, 0].min(axis=1)), 0).astype(np.int64)
    x1 = np.minimum(np.floor(P[:, :, 0].max(axis=1)), W - 1).astype(np.int64)
    v_lo, v_hi = 0, H - 1
    if rows is not None:
        v_lo, v_hi = max(int(rows[0]), 0), min(int(rows[1]), H) - 1
    y0 = np.maximum(np.ceil(P[:, :, 1].min(axis=1)), v_lo).astype(np.int64)
    y1 = np.minimum(np.floor(P[:, :, 1].max(axis=1)), v_hi).astype(np.int64)
    bw = np.maximum(x1 - x0 + 1, 0)
    bh = np.maximum(y1 - y0 + 1, 0)
    area2 = ((P[:, 1, 0] - P[:, 0, 0]) * (P[:, 2, 1] - P[:, 0, 1])
             - (P[:, 1, 1] - P[:, 0, 1]) * (P[:, 2, 0] - P[:, 0, 0]))
    # edge functions e_j(x, y) = A_j x + B_j y + C_j, signed so that the inside is e_j >= 0
    sgn = np.sign(area2)
    a_idx, b_idx = np.array([0, 1, 2]), np.array([1, 2, 0])
    Pa, Pb = P[:, a_idx], P[:, b_idx]  # (f, 3, 2)
    eA = -(Pb[:, :, 1] - Pa[:, :, 1]) * sgn[:, None]
    eB = (Pb[:, :, 0] - Pa[:, :, 0]) * sgn[:, None]
    eC = -(eA * Pa[:, :, 0] + eB * Pa[:, :, 1])
    rows = np.where(np.abs(area2) > 1e-12, bh * (bw > 0), 0)
    keep = np.flatnonzero(rows)
    if keep.size:
        # scanline spans: one entry per (face, image row) of the face's bounding box ...
        rows = rows[keep]
        rf = np.repeat(keep, rows)
        ry = (y0[rf] + np.arange(rf.size) - np.repeat(np.cumsum(rows) - rows, rows)).astype(float)
        # ... whose x-range is where the row crosses the triangle's edges (one pixel margin;
        # the edge functions below decide exactly)
        ya, yb = Pa[rf, :, 1], Pb[rf, :, 1]
        xa, xb = Pa[rf, :, 0], Pb[rf, :, 0]
        y = ry[:, None]
        crosses = (np.minimum(ya, yb) <= y) & (y <= np.maximum(ya, yb))
        with np.errstate(divide="ignore", invalid="ignore"):
            tpar = np.where(yb != ya, (y - ya) / (yb - ya), 0.0)
        xi = xa + np.clip(tpar, 0.0, 1.0) * (xb - xa)
        xl = np.where(crosses, np.minimum(xi, np.where(yb == ya, np.minimum(xa, xb), xi)), np.inf)
        xr = np.where(crosses, np.maximum(xi, np.where(yb == ya, np.maximum(xa, xb), xi)), -np.inf)
        xs = np.maximum(np.ceil(xl.min(axis=1)) - 1, x0[rf])
        xe = np.minimum(np.floor(xr.max(axis=1)) + 1, x1[rf])
        span = np.where(np.isfinite(xs) & np.isfinite(xe), np.maximum(xe - xs + 1, 0), 0)
        span = span.astype(np.int64)
        fidx = np.repeat(rf, span)
        px = (np.repeat(xs, span) + np.arange(fidx.size)
              - np.repeat(np.cumsum(span) - span, span)).astype(np.int64)
        py = np.repeat(ry, span).astype(np.int64)
        fx = px.astype(float)
        fy = py.astype(float)
        inside = ((eA[fidx, 0] * fx + eB[fidx, 0] * fy + eC[fidx, 0] >= 0.0)
                  & (eA[fidx, 1] * fx + eB[fidx, 1] * fy + eC[fidx, 1] >= 0.0)
                  & (eA[fidx, 2] * fx + eB[fidx, 2] * fy + eC[fidx, 2] >= 0.0))
        fidx, pix = fidx[inside], (py * W + px)[inside]
        # exact depth: the pixel's ray (x, y, 1) meets the face plane n . X = d at z = d / (n . r)
        n = N[fidx]
        d = np.einsum("ij,ij->i", N, V[F[:, 0]])[fidx]
        denom = np.einsum("ij,ij->i", n, rays[pix])
        with np.errstate(divide="ignore", invalid="ignore"):
            z = d / denom
        z = np.clip(np.nan_to_num(z, nan=np.inf, posinf=np.inf, neginf=np.inf),
                    zmin[fidx], zmax[fidx])
        # nearest candidate per pixel (a Z-buffer); exact ties (a pixel centre on an edge shared
        # by two faces) go to the later candidate, deterministically
        zbuf = np.full(H * W, np.inf)
        np.minimum.at(zbuf, pix, z)
        cand = np.flatnonzero(z <= zbuf[pix])
        best = np.full(H * W, -1, dtype=np.int64)
        np.maximum.at(best, pix[cand], cand)
        pix_w = np.flatnonzero(best >= 0)
        win = best[pix_w]
        f_w, z_w = fidx[win], z[win]
        pts_cam = rays[pix_w] * z_w[:, None]
        G = cam_T_parts[part_of[f_w]]
        pm = np.einsum("nji,nj->ni", G[:, :3, :3], pts_cam - G[:, :3, 3])
        flat = {"depth": z_w.astype(np.float32), "part_id": part_of[f_w], "face_id": local[f_w],
                "points_model": pm, "points_cam": pts_cam}
    else:
        pix_w = np.zeros(0, dtype=np.int64)
        flat = {"depth": np.zeros(0, np.float32), "part_id": np.zeros(0, np.int16),
                "face_id": np.zeros(0, np.int32), "points_model": np.zeros((0, 3)),
                "points_cam": np.zeros((0, 3))}
    rendering = Rendering((H, W), pix_w, cam_T_parts.copy(), flat, extras)
    if shader is not None:
        rendering.image = np.asarray(shader(rendering), dtype=np.float32).reshape(H, W)
    return rendering


def zbuffer(model: ArticulatedModel, camera: Camera, cam_T_model: gtsam.Pose3 | ArrayLike,
            dofs: ArrayLike | None = None) -> np.ndarray:
    """The depth map alone: camera z in metres, ``inf`` where empty, shape (H, W), float32."""
    return render(model, camera, cam_T_model, dofs).depth


def visible_faces(model: ArticulatedModel, rendering: Rendering) -> dict[str, np.ndarray]:
    """Faces that own at least one pixel of a rendering.

    Returns
    -------
    dict of str to ndarray of int
        For each part name, the sorted indices of its visible faces.
    """
    pid = rendering.flat("part_id")
    fid = rendering.flat("face_id")
    return {name: np.unique(fid[pid == i]) for i, name in enumerate(model.part_names)}


def visible_points(rendering: Rendering, camera: Camera, points_cam: ArrayLike,
                   tolerance: float = 0.005) -> np.ndarray:
    """Which camera-frame points are seen, by a Z-buffer test.

    A point is visible when it projects inside the image and is not farther than the Z-buffer
    at its (nearest) pixel by more than ``tolerance``; a point over an empty pixel (just outside
    the silhouette) counts as visible.

    Parameters
    ----------
    rendering : Rendering
    camera : Camera
        The camera of the rendering.
    points_cam : array-like, shape (n, 3)
        Metres, camera frame (e.g. model surface points through ``model.points_cam``).
    tolerance : float
        Metres; absorbs the mesh's own discretisation.

    Returns
    -------
    visible : ndarray of bool, shape (n,)
    """
    P = np.asarray(points_cam, dtype=float).reshape(-1, 3)
    pix, valid = camera.project(P)
    H, W = rendering.shape
    out = np.zeros(P.shape[0], dtype=bool)
    uv = np.round(np.nan_to_num(pix, nan=-1.0)).astype(np.int64)
    inside = valid & (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
    z_buf = rendering.depth[uv[inside, 1], uv[inside, 0]]
    out[inside] = P[inside, 2] <= z_buf + tolerance
    return out


def front_faces(model: ArticulatedModel, cam_T_model: gtsam.Pose3 | ArrayLike,
                dofs: ArrayLike | None = None) -> dict[str, np.ndarray]:
    """Faces whose outward normal points towards the optical centre (before occlusion).

    An edge shared by a front face and a back face is a contour generator ("limb", docs/method.md
    §3.2) candidate; the Z-buffer then says which of them are seen.

    Returns
    -------
    dict of str to ndarray of bool
        Per part name, shape (n_faces,).
    """
    kin = model.kinematics(cam_T_model, dofs)
    out = {}
    for i, name in enumerate(model.part_names):
        mesh = model.parts[name].mesh
        G = kin.cam_T_parts[i]
        V = np.asarray(mesh.vertices, dtype=float) @ G[:3, :3].T + G[:3, 3]
        N = np.asarray(mesh.face_normals, dtype=float) @ G[:3, :3].T
        out[name] = np.einsum("ij,ij->i", N, V[np.asarray(mesh.faces)[:, 0]]) < 0.0
    return out


def _meshes(model: ArticulatedModel, rendering: Rendering) -> list:
    """The meshes behind a rendering's part ids: the model's parts, then its extra meshes."""
    return [model.parts[name].mesh for name in model.part_names] + list(rendering.extra_meshes)


def surface_barycentrics(model: ArticulatedModel, rendering: Rendering) -> np.ndarray:
    """Barycentric coordinates of each covered pixel's surface point in its face.

    Computed from the rest-frame surface point, so they are perspective-correct.

    Returns
    -------
    bary : ndarray, shape (m, 3)
        In ``rendering.pixels`` order; weights of the face's vertices 0, 1, 2.
    """
    pid = rendering.flat("part_id")
    fid = rendering.flat("face_id")
    pts = rendering.flat("points_model")
    bary = np.empty((pts.shape[0], 3))
    for i, mesh in enumerate(_meshes(model, rendering)):
        sel = np.flatnonzero(pid == i)
        if sel.size == 0:
            continue
        tri = np.asarray(mesh.vertices, dtype=float)[np.asarray(mesh.faces)[fid[sel]]]
        a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
        v0, v1, v2 = b - a, c - a, pts[sel] - a
        d00 = np.einsum("ij,ij->i", v0, v0)
        d01 = np.einsum("ij,ij->i", v0, v1)
        d11 = np.einsum("ij,ij->i", v1, v1)
        d20 = np.einsum("ij,ij->i", v2, v0)
        d21 = np.einsum("ij,ij->i", v2, v1)
        den = d00 * d11 - d01 * d01
        den = np.where(den == 0, 1.0, den)
        w1 = (d11 * d20 - d01 * d21) / den
        w2 = (d00 * d21 - d01 * d20) / den
        bary[sel] = np.stack([1.0 - w1 - w2, w1, w2], axis=1)
    return bary


def lambert_shading(model: ArticulatedModel, rendering: Rendering,
                    light_cam: ArrayLike = (0.0, 0.0, -1.0), ambient: float = 0.35,
                    smooth: bool = True) -> np.ndarray:
    """Lambertian shading factor of each covered pixel.

    Parameters
    ----------
    model : ArticulatedModel
    rendering : Rendering
    light_cam : array-like, shape (3,)
        Direction *towards* the light in the camera frame (default: a headlight at the camera).
    ambient : float
        Share of the light that does not depend on orientation, in [0, 1].
    smooth : bool
        Interpolate vertex normals (Phong-style normals) rather than using face normals.

    Returns
    -------
    shade : ndarray, shape (m,)
        ``ambient + (1 - ambient) * max(0, n . l)`` in ``rendering.pixels`` order, in [0, 1].
    """
    light = np.asarray(light_cam, dtype=float)
    light = light / np.linalg.norm(light)
    pid = rendering.flat("part_id")
    fid = rendering.flat("face_id")
    bary = surface_barycentrics(model, rendering) if smooth else None
    normals = np.zeros((pid.size, 3))
    for i, mesh in enumerate(_meshes(model, rendering)):
        sel = np.flatnonzero(pid == i)
        if sel.size == 0:
            continue
        if smooth:
            vn = np.asarray(mesh.vertex_normals, dtype=float)[np.asarray(mesh.faces)[fid[sel]]]
            n = np.einsum("nk,nkj->nj", bary[sel], vn)
        else:
            n = np.asarray(mesh.face_normals, dtype=float)[fid[sel]]
        normals[sel] = n @ rendering.cam_T_parts[i, :3, :3].T
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    return ambient + (1.0 - ambient) * np.clip(normals @ light, 0.0, 1.0)
