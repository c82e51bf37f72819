"""Limbs of a mesh: occluding-contour edges, their occlusion test, and merging into image segments.

docs/method.md §3.2 (paper 4.2). A limb is a mesh edge shared by a front-facing and a back-facing face
as seen from the optical centre. The edge -> faces adjacency of a mesh is computed once
(:class:`EdgeAdjacency`, from trimesh's ``face_adjacency`` / ``face_adjacency_edges``) so that
finding the limbs at a pose is one vectorised pass over the faces.

Orientation convention: every returned limb edge (a, b) follows the winding of its front-facing
face. With outward-facing (counter-clockwise) faces and OpenCV's camera frame, the projected body
then lies on the side of the image normal ``(d_v, -d_u)`` of the projected direction
``d = pixel_b - pixel_a`` (see :func:`segment_normals`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import trimesh
from numpy.typing import ArrayLike

from monotrack.errors import InputError
from monotrack.features._validate import check_array, check_number, check_positive_int

__all__ = [
    "EdgeAdjacency",
    "LimbSegments",
    "limb_edges",
    "limb_segments",
    "segment_normals",
    "visible_edges",
]


@dataclass(frozen=True)
class EdgeAdjacency:
    """Interior edges of a triangle mesh with the two faces that share each.

    Attributes
    ----------
    faces : ndarray of int, shape (F, 3)
    face_pairs : ndarray of int, shape (P, 2)
        The two faces on either side of each interior edge (trimesh ``face_adjacency``).
    edges : ndarray of int, shape (P, 2)
        The shared edge's vertex indices (trimesh ``face_adjacency_edges``).
    forward : ndarray of bool, shape (P,)
        Whether ``edges[p, 0] -> edges[p, 1]`` follows the winding of ``face_pairs[p, 0]``.
    """

    faces: np.ndarray
    face_pairs: np.ndarray
    edges: np.ndarray
    forward: np.ndarray

    @classmethod
    def from_mesh(cls, mesh: trimesh.Trimesh) -> "EdgeAdjacency":
        """Adjacency of a trimesh mesh (computed once per mesh; vertices may move afterwards)."""
        if not isinstance(mesh, trimesh.Trimesh):
            raise InputError(f"expected a trimesh.Trimesh, got {type(mesh).__name__}", field="mesh")
        faces = np.asarray(mesh.faces, dtype=np.int64)
        pairs = np.asarray(mesh.face_adjacency, dtype=np.int64).reshape(-1, 2)
        edges = np.asarray(mesh.face_adjacency_edges, dtype=np.int64).reshape(-1, 2)
        f0 = faces[pairs[:, 0]]
        a, b = edges[:, 0:1], edges[:, 1:2]
        forward = np.any((f0 == a) & (np.roll(f0, -1, axis=1) == b), axis=1)
        return cls(faces, pairs, edges, forward)

    @classmethod
    def from_faces(cls, faces: ArrayLike, n_vertices: int | None = None) -> "EdgeAdjacency":
        """Adjacency from a face array alone (builds a throw-away trimesh, no processing)."""
        f = np.asarray(faces)
        if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
            raise InputError(f"expected integer faces with shape (F, 3), got {f.dtype} {f.shape}",
                             field="faces")
        nv = int(f.max()) + 1 if n_vertices is None else int(n_vertices)
        mesh = trimesh.Trimesh(np.zeros((nv, 3)), f, process=False, validate=False)
        return cls.from_mesh(mesh)


def _facing(vertices_cam: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """True for faces whose (outward) normal points towards the optical centre."""
    # per coordinate (1D gathers), with the cross product written out as np.cross computes it
    x, y, z = vertices_cam[:, 0], vertices_cam[:, 1], vertices_cam[:, 2]
    i0, i1, i2 = faces[:, 0], faces[:, 1], faces[:, 2]
    x0, y0, z0 = x[i0], y[i0], z[i0]
    ax, ay, az = x[i1] - x0, y[i1] - y0, z[i1] - z0
    bx, by, bz = x[i2] - x0, y[i2] - y0, z[i2] - z0
    normal = np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=1)
    return np.einsum("ij,ij->i", normal, np.stack([x0, y0, z0], axis=1)) < 0.0


def limb_edges(vertices_cam: ArrayLike, faces: ArrayLike,
               adjacency: EdgeAdjacency | None = None) -> np.ndarray:
    """Occluding-contour edges: shared by a front-facing and a back-facing face.

    A face is front-facing when its normal (right-hand rule on its winding; outward for a
    well-oriented closed mesh) points towards the optical centre, ``n . v0 < 0``; an edge-on face
    counts as back-facing. Boundary edges of an open mesh are not returned.

    Parameters
    ----------
    vertices_cam : array-like, shape (V, 3)
        Mesh vertices in the camera frame, metres.
    faces : array-like of int, shape (F, 3)
    adjacency : EdgeAdjacency, optional
        Precomputed for these faces (recommended per frame: the adjacency does not depend on the
        pose). Built from ``faces`` when omitted.

    Returns
    -------
    edges : ndarray of int, shape (E, 2)
        Vertex index pairs, each oriented along its front face's winding (module docstring).
    """
    V = check_array(vertices_cam, (-1, 3), "vertices_cam")
    if adjacency is None:
        adjacency = EdgeAdjacency.from_faces(faces, V.shape[0])
    elif adjacency.faces.shape != np.shape(faces):
        raise InputError("adjacency was built for different faces", field="adjacency")
    front = _facing(V, adjacency.faces)
    f0 = front[adjacency.face_pairs[:, 0]]
    f1 = front[adjacency.face_pairs[:, 1]]
    limb = f0 != f1
    e = adjacency.edges[limb]
    # keep (a, b) when it follows the front face's winding: face 0 front and forward, or face 1
    # front and not forward (face 1 runs the edge the other way in a consistent mesh)
    keep = f0[limb] == adjacency.forward[limb]
    return np.where(keep[:, None], e, e[:, ::-1])


_NEIGHBOURS = np.array([(du, dv) for dv in (-1, 0, 1) for du in (-1, 0, 1)], dtype=np.int64)


def visible_edges(vertices_cam: ArrayLike, edges: ArrayLike,
                  depth: np.ndarray | Callable[[np.ndarray], np.ndarray],
                  project: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None,
                  tolerance: float = 0.01, n_samples: int = 3, min_visible: float = 0.5) -> np.ndarray:
    """Which edges are not hidden behind a depth map (Z-buffer test).

    Each edge is sampled at ``n_samples`` interior points ``(i + 1/2) / n_samples``. A sample is
    visible when its depth z is not behind the depth map by more than ``tolerance``. From an
    (H, W) array the depth is read as the largest value in the 3x3 pixels around the sample's
    projection: a limb lies on its own silhouette, where the neighbouring pixels are either its own
    surface (about as deep) or what lies behind it, so only an occluder covering the whole
    neighbourhood hides it. Non-finite or non-positive depths mean "nothing there".

    Parameters
    ----------
    vertices_cam : array-like, shape (V, 3)
        Vertices in the camera frame, metres.
    edges : array-like of int, shape (E, 2)
    depth : ndarray, shape (H, W), or callable
        Camera-z depth map of the rendered scene (metres), or ``depth(points_cam (n, 3)) -> (n,)``,
        the depth of the visible surface along each point's ray.
    project : callable, optional
        ``project(points_cam) -> (pixels (n, 2), valid (n,))``, e.g. ``Camera.project``; required
        with an array depth map.
    tolerance : float
        Metres.
    n_samples : int
        Samples per edge.
    min_visible : float
        Fraction of visible samples needed to keep an edge.

    Returns
    -------
    visible : ndarray of bool, shape (E,)
    """
    V = check_array(vertices_cam, (-1, 3), "vertices_cam")
    E = np.asarray(edges)
    if E.ndim != 2 or E.shape[1] != 2:
        raise InputError(f"expected edges with shape (E, 2), got {E.shape}", field="edges")
    tolerance = check_number(tolerance, "tolerance", 0.0)
    k = check_positive_int(n_samples, "n_samples", 1)
    min_visible = check_number(min_visible, "min_visible", 0.0, 1.0)
    if E.shape[0] == 0:
        return np.zeros(0, bool)
    w = (np.arange(k) + 0.5) / k
    pts = V[E[:, 0], None, :] * (1 - w[None, :, None]) + V[E[:, 1], None, :] * w[None, :, None]
    pts = pts.reshape(-1, 3)
    if callable(depth):
        d = np.asarray(depth(pts), dtype=float).reshape(-1)
        if d.shape[0] != pts.shape[0]:
            raise InputError(f"depth callable returned {d.shape[0]} values for {pts.shape[0]} points",
                             field="depth")
    else:
        dm = np.asarray(depth)
        if dm.dtype.kind not in "fiub":
            dm = np.asarray(dm, dtype=float)
        if dm.ndim != 2:
            raise InputError(f"expected a depth map with shape (H, W), got {dm.shape}", field="depth")
        if project is None:
            raise InputError("a projection function is needed with a depth map", field="project")
        # only the 3x3 neighbourhoods of the inside samples are read (and cleaned), not the map
        pix, valid = project(pts)
        pix = np.asarray(pix, dtype=float)
        valid = np.asarray(valid, dtype=bool) & np.all(np.isfinite(pix), axis=1)
        h, wd = dm.shape
        d = np.full(pts.shape[0], np.inf)
        iu = np.rint(np.where(valid, pix[:, 0], -10)).astype(np.int64)
        iv = np.rint(np.where(valid, pix[:, 1], -10)).astype(np.int64)
        inside = valid & (iu >= 0) & (iu < wd) & (iv >= 0) & (iv < h)
        if inside.any():
            iu, iv = iu[inside], iv[inside]
            cols = np.minimum(np.maximum(iu[None, :] + _NEIGHBOURS[:, 0, None], 0), wd - 1)
            rows = np.minimum(np.maximum(iv[None, :] + _NEIGHBOURS[:, 1, None], 0), h - 1)
            near = dm[rows, cols].astype(float)                            # (9, n_inside)
            near = np.where(np.isfinite(near) & (near > 0), near, np.inf)
            d[inside] = near.max(axis=0)
    d = np.where(np.isfinite(d) & (d > 0), d, np.inf)
    vis = pts[:, 2] <= d + tolerance
    return vis.reshape(-1, k).mean(axis=1) >= min_visible - 1e-12


def segment_normals(pixels_a: ArrayLike, pixels_b: ArrayLike) -> np.ndarray:
    """Unit image normals ``(d_v, -d_u) / |d|`` of segments ``d = b - a``.

    For limbs oriented by :func:`limb_edges` this normal points into the projected body.

    Parameters
    ----------
    pixels_a, pixels_b : array-like, shape (n, 2)

    Returns
    -------
    normals : ndarray, shape (n, 2)
    """
    a = np.asarray(pixels_a, dtype=float)
    b = np.asarray(pixels_b, dtype=float)
    d = b - a
    n = np.stack([d[..., 1], -d[..., 0]], axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return n / np.linalg.norm(n, axis=-1, keepdims=True)


@dataclass(frozen=True)
class LimbSegments:
    """Chains of limb edges merged into image segments.

    Attributes
    ----------
    vertex_a, vertex_b : ndarray of int, shape (S,)
        Mesh vertices at the segment's ends (their model-frame points are the 3D ends the pose
        solver constrains to the matched segment's interpretation plane).
    pixels_a, pixels_b : ndarray, shape (S, 2)
        Their projections, pixels.
    n_edges : ndarray of int, shape (S,)
        Number of limb edges merged in each segment.
    outlines : tuple of ndarray, each shape (n_edges[s] + 1, 2)
        The projected outline (the chain's polyline, pixels) each segment is the chord of.
    """

    vertex_a: np.ndarray
    vertex_b: np.ndarray
    pixels_a: np.ndarray
    pixels_b: np.ndarray
    n_edges: np.ndarray
    outlines: tuple[np.ndarray, ...] = ()

    def __len__(self) -> int:
        return int(self.vertex_a.shape[0])

    def outline_offsets(self, n_samples: int) -> np.ndarray:
        """Offsets of each outline from its chord at the chord's limb-registration samples.

        A convex outline bulges out of its chords (up to ``max_deviation``). The image edge is
        registered at ``n_samples`` points of the chord (at ``(i + 1/2) / n`` of its length, along
        the normal ``(d_v, -d_u)`` of :func:`segment_normals`), and a line fitted through them lies
        on the *outline*'s least-squares line, outside the chord by about two thirds of the bulge
        (the outline's own least-squares offsets at the chord's ends are 0.034 px on the thigh
        and 0.080 px on the shank of the leg model in the reference view; the registered lines
        are 0.04-0.05 and 0.07-0.09 px outside, measured at the true pose). Subtracting these
        offsets from the registered positions (``register_limbs(..., outline_offsets=...)``)
        makes the fitted line an estimate of the chord itself, which is what the pose solver
        constrains (its two model vertices).

        Parameters
        ----------
        n_samples : int
            Registration samples per segment (``>= 2``, as :func:`register_limbs`).

        Returns
        -------
        ndarray, shape (S, n_samples)
            Signed offsets along the segment's normal ``(d_v, -d_u)`` (positive into the body),
            pixels; linear interpolation of the outline's vertices by their projection on the
            chord. A run whose vertices do not advance monotonically along its chord (a fold)
            gets zeros: it cannot be read as a function of the chord's abscissa.
        """
        n = check_positive_int(n_samples, "n_samples", 2)
        if len(self.outlines) != len(self):
            raise InputError(f"expected one outline per segment ({len(self)}), got "
                             f"{len(self.outlines)}: build the segments with limb_segments",
                             field="outlines")
        w = (np.arange(n) + 0.5) / n
        out = np.zeros((len(self), n))
        for s, poly in enumerate(self.outlines):
            if poly.shape[0] <= 2:
                continue
            d = poly[-1] - poly[0]
            length = float(np.hypot(d[0], d[1]))
            if length <= 0:
                continue
            t = d / length
            rel = poly - poly[0]
            along = rel @ t
            if np.any(np.diff(along) < 0):
                continue
            out[s] = np.interp(w * length, along, rel @ np.array([t[1], -t[0]]))
        return out


def _chains(edges: np.ndarray) -> list[list[int]]:
    """Split oriented edges into maximal vertex chains (open paths first, then cycles)."""
    starts, ends = edges[:, 0].tolist(), edges[:, 1].tolist()
    first_out: dict[int, int] = {}
    n_out: dict[int, int] = {}
    n_in: dict[int, int] = {}
    for i, (a, b) in enumerate(zip(starts, ends)):
        if a in n_out:
            n_out[a] += 1
        else:
            n_out[a] = 1
            first_out[a] = i
        n_in[b] = n_in.get(b, 0) + 1
    # vertices a chain continues through: one incoming and one outgoing edge
    simple = {v for v, c in n_out.items() if c == 1 and n_in.get(v, 0) == 1}
    used = [False] * len(starts)
    chains = []
    for start_pass in (True, False):
        for i in range(len(starts)):
            if used[i] or (start_pass and starts[i] in simple):
                continue
            chain = [starts[i], ends[i]]
            used[i] = True
            v = chain[-1]
            while v in simple:
                j = first_out[v]
                if used[j]:
                    break
                used[j] = True
                v = ends[j]
                chain.append(v)
            chains.append(chain)
    return chains


def _cut_chain(p: np.ndarray, segment_length: float, max_deviation: float,
               min_length: float) -> list[tuple[int, int]]:
    """Greedy cut of one chain's polyline ``p`` (m, 2) into runs (i, j), i < j (chain positions).

    Scalar Python arithmetic, the same IEEE operations in the same order as the vectorised form
    it replaces; the hypotenuses come from ``np.hypot`` (``math.hypot`` rounds differently),
    evaluated once for all the point pairs close enough along the chain to be needed.
    """
    m = p.shape[0]
    step = np.linalg.norm(np.diff(p, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(step)])
    # pairs (i, i + k) that can be a run's chord: polyline length at most segment_length (with a
    # margin; a pair outside the band falls back to a scalar np.hypot below)
    reach = np.searchsorted(cum, cum + segment_length * (1 + 1e-9) + 1e-9, side="right")
    band = int(min(max(int((reach - np.arange(m)).max()) + 1, 2), m, 256))
    idx = np.minimum(np.arange(m)[:, None] + np.arange(band)[None, :], m - 1)
    diff = p[idx] - p[:, None, :]                                     # (m, band, 2)
    hyp = np.hypot(diff[..., 0], diff[..., 1]).tolist()
    pu, pv = p[:, 0].tolist(), p[:, 1].tolist()
    cl = cum.tolist()

    def hypot(i: int, j: int) -> float:
        k = j - i
        if k < band:
            return hyp[i][k]
        return float(np.hypot(p[j, 0] - p[i, 0], p[j, 1] - p[i, 1]))

    runs = []
    i, last = 0, m - 1
    while i < last:
        j = i + 1
        ax, ay, ci = pu[i], pv[i], cl[i]
        while j < last and cl[j + 1] - ci <= segment_length:
            dx, dy = pu[j + 1] - ax, pv[j + 1] - ay
            den = max(hypot(i, j + 1), 1e-12)
            for q in range(i + 1, j + 1):
                if abs(dx * (pv[q] - ay) - dy * (pu[q] - ax)) / den > max_deviation:
                    break
            else:
                j += 1
                continue
            break
        if hypot(i, j) >= min_length:
            runs.append((i, j))
        i = j
    return runs


def limb_segments(edges: ArrayLike, pixels: ArrayLike, segment_length: float = 30.0,
                  max_deviation: float = 1.0, min_length: float = 0.0) -> LimbSegments:
    """Merge chains of short, nearly collinear limb edges into longer image segments.

    The oriented edges are linked into chains (a vertex with one incoming and one outgoing limb
    edge continues a chain). Each chain's projected polyline is cut greedily from its start into
    the longest runs whose polyline length is at most ``segment_length`` and whose inner vertices
    lie within ``max_deviation`` of the run's chord; a single edge longer than ``segment_length``
    is kept as it is.

    Parameters
    ----------
    edges : array-like of int, shape (E, 2)
        Oriented limb edges (:func:`limb_edges`, possibly filtered by :func:`visible_edges`).
    pixels : array-like, shape (V, 2)
        Projections of all the mesh's vertices, pixels (only the limb vertices are read).
    segment_length : float
        Longest merged segment, pixels. 30 px by default: long enough for a 1D profile
        registration at ~10 samples 3 px apart and for a well-conditioned line fit, short enough
        that a curved outline (a calf) stays within ``max_deviation`` of its chords.
    max_deviation : float
        Pixels.
    min_length : float
        Drop merged segments shorter than this, pixels.

    Returns
    -------
    LimbSegments
    """
    E = np.asarray(edges)
    if E.ndim != 2 or E.shape[1] != 2 or (E.size and not np.issubdtype(E.dtype, np.integer)):
        raise InputError(f"expected integer edges with shape (E, 2), got {E.dtype} {E.shape}",
                         field="edges")
    px = check_array(pixels, (-1, 2), "pixels", finite=False)
    segment_length = check_number(segment_length, "segment_length", 0.0)
    max_deviation = check_number(max_deviation, "max_deviation", 0.0)
    min_length = check_number(min_length, "min_length", 0.0)
    va, vb, ne, outlines = [], [], [], []
    for chain in _chains(E):
        p = px[chain]
        if not np.all(np.isfinite(p)):
            continue
        for i, j in _cut_chain(p, segment_length, max_deviation, min_length):
            va.append(chain[i])
            vb.append(chain[j])
            ne.append(j - i)
            outlines.append(p[i:j + 1])
    va_a = np.array(va, dtype=np.int64)
    vb_a = np.array(vb, dtype=np.int64)
    return LimbSegments(va_a, vb_a, px[va_a].reshape(-1, 2), px[vb_a].reshape(-1, 2),
                        np.array(ne, dtype=np.int64), tuple(outlines))
