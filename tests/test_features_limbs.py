"""Limbs: occluding-contour edges, occlusion, merging; step-edge registration, tracking, RANSAC."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest
import trimesh
from conftest import TOL
from scipy.spatial import ConvexHull
from scipy.special import erf

from monotrack.camera import Camera
from monotrack.errors import InputError
from monotrack.features import (
    EdgeAdjacency,
    fit_line_ransac,
    limb_edges,
    limb_segments,
    register_limb,
    register_limbs,
    register_step_edge,
    register_step_edges,
    segment_normals,
    track_limb,
    track_limbs,
    visible_edges,
)
from monotrack.transforms import rotation_about_axis

CAM = Camera(640, 480, 600.0, 600.0, 320.0, 240.0)


def sphere(center, radius=0.3, subdivisions=3) -> trimesh.Trimesh:
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    m.apply_translation(center)
    return m


def tilted_cylinder() -> trimesh.Trimesh:
    m = trimesh.creation.cylinder(radius=0.1, height=0.6, sections=32)
    T = np.eye(4)
    T[:3, :3] = rotation_about_axis(np.array([1.0, 0.0, 0.0]), 0.5) @ \
        rotation_about_axis(np.array([0.0, 1.0, 0.0]), np.pi / 2 - 0.4)
    T[:3, 3] = [0.05, 0.02, 1.6]
    m.apply_transform(T)
    return m


def successor_map(edges: np.ndarray) -> dict[int, int]:
    nxt: dict[int, int] = {}
    for a, b in edges:
        assert int(a) not in nxt, "a vertex starts two limb edges"
        nxt[int(a)] = int(b)
    return nxt


def hull_distance(points: np.ndarray, hull_pts: np.ndarray) -> np.ndarray:
    """Distance of each point to the boundary of the convex polygon ``hull_pts`` (ordered)."""
    a, b = hull_pts, np.roll(hull_pts, -1, axis=0)
    d = b - a
    t = np.clip(np.einsum("pij,ij->pi", points[:, None] - a[None], d) / np.sum(d * d, axis=1), 0, 1)
    closest = a[None] + t[..., None] * d[None]
    return np.linalg.norm(points[:, None] - closest, axis=2).min(axis=1)


# ----------------------------------------------------------------------------- limb edges
@pytest.mark.parametrize("make", [lambda: sphere([0.05, -0.03, 2.0]), tilted_cylinder],
                         ids=["sphere", "cylinder"])
def test_limbs_of_a_convex_mesh_are_its_projected_outline(make):
    mesh = make()
    adj = EdgeAdjacency.from_mesh(mesh)
    V = np.asarray(mesh.vertices)
    edges = limb_edges(V, mesh.faces, adj)
    pix, valid = CAM.project(V)
    assert valid.all()
    # one closed loop, consistently oriented
    nxt = successor_map(edges)
    assert set(nxt) == set(nxt.values())
    v, steps = int(edges[0, 0]), 0
    while True:
        v, steps = nxt[v], steps + 1
        if v == edges[0, 0]:
            break
    assert steps == len(edges)
    # exactly the vertices on the boundary of the projected convex mesh
    hull = ConvexHull(pix)
    hp = pix[hull.vertices]
    on_boundary = hull_distance(pix, hp) < 1e-6
    limb_vertices = np.zeros(len(V), bool)
    limb_vertices[edges.ravel()] = True
    np.testing.assert_array_equal(limb_vertices, on_boundary)
    # the body is on the side of (d_v, -d_u)
    mid = 0.5 * (pix[edges[:, 0]] + pix[edges[:, 1]])
    nb = segment_normals(pix[edges[:, 0]], pix[edges[:, 1]])
    assert np.all(np.einsum("ij,ij->i", pix.mean(axis=0) - mid, nb) > 0)
    # and in the rasterised projection: inside 1.5 px along the normal, outside 1.5 px against it
    mask = np.zeros((CAM.height, CAM.width), np.uint8)
    for f in mesh.faces:
        cv2.fillConvexPoly(mask, np.rint(pix[f] * 16).astype(np.int32), 1, shift=4)
    long = np.linalg.norm(pix[edges[:, 1]] - pix[edges[:, 0]], axis=1) > 4
    ins = np.rint(mid[long] + 1.5 * nb[long]).astype(int)
    out = np.rint(mid[long] - 1.5 * nb[long]).astype(int)
    assert mask[ins[:, 1], ins[:, 0]].all() and not mask[out[:, 1], out[:, 0]].any()


def test_limb_edges_front_back_is_exact_for_a_sphere():
    mesh = sphere([0.0, 0.0, 1.5], subdivisions=2)
    V = np.asarray(mesh.vertices)
    edges = limb_edges(V, mesh.faces)                      # adjacency built on the fly
    # independent: an edge is a limb iff the optical centre is above exactly one of its two
    # faces' planes (outward normals of a convex mesh seen from outside)
    above = np.einsum("ij,ij->i", mesh.face_normals, -mesh.triangles_center) > 0
    pairs = mesh.face_adjacency
    expect = {tuple(sorted(e)) for e, p in zip(mesh.face_adjacency_edges, pairs)
              if above[p[0]] != above[p[1]]}
    assert {tuple(sorted(e)) for e in edges.tolist()} == expect
    # the silhouette of an icosphere seen from 1.5 m has a sensible size: a ring of ~sqrt(F) edges
    assert 12 <= len(edges) <= 4 * np.sqrt(len(mesh.faces))


def test_limb_edges_bad_input():
    mesh = sphere([0.0, 0.0, 2.0], subdivisions=1)
    adj = EdgeAdjacency.from_mesh(mesh)
    with pytest.raises(InputError, match="vertices_cam"):
        limb_edges(np.zeros((5, 2)), mesh.faces, adj)
    with pytest.raises(InputError, match="adjacency"):
        limb_edges(mesh.vertices, mesh.faces[:-1], adj)
    with pytest.raises(InputError, match="faces"):
        EdgeAdjacency.from_faces(np.zeros((4, 3)))


# ----------------------------------------------------------------------------- occlusion
def sphere_depth(centers, radii, shape=(480, 640)) -> np.ndarray:
    """Camera-z depth map of analytic spheres (inf where no sphere)."""
    v, u = np.mgrid[0:shape[0], 0:shape[1]].astype(float)
    ray = np.stack([(u - CAM.cx) / CAM.fx, (v - CAM.cy) / CAM.fy, np.ones_like(u)], axis=-1)
    depth = np.full(shape, np.inf)
    for c, r in zip(centers, radii):
        c = np.asarray(c, float)
        a = np.sum(ray * ray, axis=-1)
        b = -2 * ray @ c
        disc = b * b - 4 * a * (c @ c - r * r)
        t = (-b - np.sqrt(np.where(disc >= 0, disc, np.nan))) / (2 * a)
        depth = np.fmin(depth, np.where(disc >= 0, t, np.inf))     # z = t since ray z = 1
    return depth


def test_own_surface_does_not_hide_limbs():
    mesh = sphere([0.05, -0.03, 2.0], subdivisions=4)
    V = np.asarray(mesh.vertices)
    edges = limb_edges(V, mesh.faces)
    depth = sphere_depth([[0.05, -0.03, 2.0]], [0.3])
    assert visible_edges(V, edges, depth, CAM.project, tolerance=0.01).all()


def test_occluder_hides_limbs_behind_it():
    back_c, front_c = np.array([0.0, 0.0, 2.0]), np.array([0.25, 0.05, 1.2])
    back = sphere(back_c, 0.3, subdivisions=4)
    V = np.asarray(back.vertices)
    edges = limb_edges(V, back.faces)
    depth = sphere_depth([back_c, front_c], [0.3, 0.15])
    vis = visible_edges(V, edges, depth, CAM.project, tolerance=0.01)
    # ground truth per edge midpoint: is its pixel well inside the front sphere's disc?
    pix, _ = CAM.project(0.5 * (V[edges[:, 0]] + V[edges[:, 1]]))
    fpix, _ = CAM.project(front_c[None])
    r_px = CAM.fx * 0.15 / np.sqrt(front_c @ front_c - 0.15 ** 2)   # tangent cone, ~ disc radius
    dist = np.linalg.norm(pix - fpix, axis=1)
    inside, outside = dist < 0.97 * r_px - 3, dist > 1.03 * r_px + 3
    assert inside.sum() >= 5 and outside.sum() >= 20              # both cases occur
    assert not vis[inside].any() and vis[outside].all()
    # the front sphere itself is entirely visible
    front = sphere(front_c, 0.15, subdivisions=3)
    Vf = np.asarray(front.vertices)
    assert visible_edges(Vf, limb_edges(Vf, front.faces), depth, CAM.project).all()


def test_visible_edges_with_a_depth_callable():
    mesh = sphere([0.0, 0.0, 2.0], subdivisions=3)
    V = np.asarray(mesh.vertices)
    edges = limb_edges(V, mesh.faces)

    def wall(points_cam):          # a wall at z = 1 m covering x < 0
        return np.where(points_cam[:, 0] / points_cam[:, 2] < 0, 1.0, np.inf)

    vis = visible_edges(V, edges, wall, n_samples=1)
    mid = 0.5 * (V[edges[:, 0]] + V[edges[:, 1]])
    np.testing.assert_array_equal(vis, mid[:, 0] >= 0)
    with pytest.raises(InputError, match="project"):
        visible_edges(V, edges, np.ones((10, 10)))


# ----------------------------------------------------------------------------- merging
def check_segments(seg, pixels, segment_length, max_deviation, chain):
    """Segments tile the chain consecutively, are short enough and nearly straight."""
    starts = {int(v): k for k, v in enumerate(seg.vertex_a)}
    pos, k = 0, starts[chain[0]]
    while True:
        j = pos + int(seg.n_edges[k])
        assert chain[j] == seg.vertex_b[k]
        p = pixels[chain[pos:j + 1]]
        length = np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1))
        assert length <= segment_length + 1e-9 or j == pos + 1
        d = p[-1] - p[0]
        dev = np.abs(d[0] * (p[:, 1] - p[0, 1]) - d[1] * (p[:, 0] - p[0, 0])) / np.hypot(*d)
        assert dev.max() <= max_deviation + 1e-9
        pos = j
        if pos == len(chain) - 1:
            break
        k = starts[int(seg.vertex_b[k])]


def test_limb_segments_on_an_L_shaped_chain():
    top = np.column_stack([np.arange(100.0, 161.0), np.full(61, 100.0)])
    side = np.column_stack([np.full(50, 160.0), np.arange(101.0, 151.0)])
    pixels = np.vstack([top, side])
    chain = list(range(len(pixels)))
    edges = np.column_stack([chain[:-1], chain[1:]])
    seg = limb_segments(edges, pixels, segment_length=30.0, max_deviation=1.0)
    check_segments(seg, pixels, 30.0, 1.0, chain)
    assert 60 in seg.vertex_b and 60 in seg.vertex_a             # the corner ends segments
    assert len(seg) == 4 and seg.n_edges.sum() == len(edges)     # 30 + 30 | 30 + 20


def test_limb_segments_on_a_circle_and_on_a_mesh():
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    pixels = np.column_stack([300 + 100 * np.cos(t), 200 + 100 * np.sin(t)])
    chain = list(range(400))
    edges = np.column_stack([chain, np.roll(chain, -1)])
    seg = limb_segments(edges, pixels, segment_length=40.0, max_deviation=1.0)
    check_segments(seg, pixels, 40.0, 1.0, chain + [0])
    # sagitta L^2 / 8R <= 1 px limits chords to ~28 px: about 2 pi 100 / 28 segments
    assert 20 <= len(seg) <= 26
    mesh = sphere([0.0, 0.0, 1.0], subdivisions=4)
    V = np.asarray(mesh.vertices)
    edges = limb_edges(V, mesh.faces)
    pix, _ = CAM.project(V)
    seg = limb_segments(edges, pix, 30.0, 1.0, min_length=0.0)
    assert seg.n_edges.sum() == len(edges) and len(seg) < len(edges) / 2
    np.testing.assert_allclose(seg.pixels_a, pix[seg.vertex_a])


# ----------------------------------------------------------------------------- images
def render(polygons, shape=(240, 320), dark=40.0, bright=220.0, blur=1.0, noise=3.0,
           rng=None) -> np.ndarray:
    """Union of convex polygons (dark) on white, blurred by a Gaussian of ``blur`` px, noisy.

    Analytic, so the edge positions are exact: intensity ``bright - (bright - dark) Phi(-sd / blur)``
    of the signed distance ``sd`` to the union (max over each polygon's half-planes, min over
    polygons; exact away from corners, where the tests sample).
    """
    h, w = shape
    v, u = np.mgrid[0:h, 0:w].astype(float)
    sd = np.full(shape, np.inf)
    for poly in polygons:
        poly = np.asarray(poly, float)
        area = np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
        d_poly = np.full(shape, -np.inf)
        for a, b in zip(poly, np.roll(poly, -1, axis=0)):
            e = (b - a) / np.linalg.norm(b - a)
            out = np.sign(area) * np.array([e[1], -e[0]])      # outward normal
            d_poly = np.maximum(d_poly, (u - a[0]) * out[0] + (v - a[1]) * out[1])
        sd = np.minimum(sd, d_poly)
    img = bright - (bright - dark) * 0.5 * (1 + erf(-sd / (np.sqrt(2) * blur)))
    if noise:
        img = img + (rng if rng is not None else np.random.default_rng(0)).normal(0, noise, img.shape)
    return img.astype(np.float32)


def rectangle(center, length, width, angle):
    c, s = np.cos(angle), np.sin(angle)
    ax, ay = np.array([c, s]) * length / 2, np.array([-s, c]) * width / 2
    center = np.asarray(center, float)
    return np.array([center - ax - ay, center + ax - ay, center + ax + ay, center - ax + ay])


def line_distance(points, a, b):
    d = (b - a) / np.linalg.norm(b - a)
    return np.abs((points[..., 0] - a[0]) * d[1] - (points[..., 1] - a[1]) * d[0])


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_register_step_edge_subpixel(seed):
    rng = np.random.default_rng(seed)
    angle = rng.uniform(0, np.pi)
    rect = rectangle([160 + rng.uniform(-1, 1), 120 + rng.uniform(-1, 1)], 400, 100, angle)
    img = render([rect], rng=rng, blur=1.2, noise=3.0)
    a, b = rect[0], rect[1]                                      # an edge, body on (d_v, -d_u)?
    nb = segment_normals(a[None], b[None])[0]
    body = rect.mean(axis=0)
    dark = 1 if (body - a) @ nb > 0 else -1
    t = rng.uniform(0.4, 0.6, 12)
    pts = a + t[:, None] * (b - a) + rng.uniform(-4, 4, (12, 1)) * nb
    r = register_step_edges(img, pts, np.broadcast_to(nb, (12, 2)), 8.0, dark_side=dark)
    assert r.ok.all()
    assert line_distance(r.pixels, a, b).max() < TOL["features_edge_px"]
    # single-point form agrees; wrong polarity finds no good edge
    px, score, ok = register_step_edge(img, pts[0], nb, 8.0, dark_side=dark)
    np.testing.assert_allclose(px, r.pixels[0])
    assert ok and score > 0.9
    assert not register_step_edges(img, pts, np.broadcast_to(nb, (12, 2)), 8.0,
                                   dark_side=-dark).ok.any()
    either = register_step_edges(img, pts, np.broadcast_to(nb, (12, 2)), 8.0, dark_side=0)
    np.testing.assert_allclose(either.pixels, r.pixels)


def test_register_step_edges_bad_input():
    img = np.zeros((20, 20))
    with pytest.raises(InputError, match="dark_side"):
        register_step_edges(img, np.zeros((1, 2)), np.ones((1, 2)), 3.0, dark_side=2)
    with pytest.raises(InputError, match="normals"):
        register_step_edges(img, np.zeros((1, 2)), np.zeros((1, 2)), 3.0)
    with pytest.raises(InputError, match="normals"):
        register_step_edges(img, np.zeros((2, 2)), np.ones((1, 2)), 3.0)


def _limb_scene(rng, bump=False):
    rect0 = rectangle([150, 120], 220, 70, np.deg2rad(20))
    rect1 = rectangle([153.5, 117.8], 220, 70, np.deg2rad(22.0))
    # the middle 30 % of the top edge, run right to left so that the body is on +(d_v, -d_u)
    a0, b0 = rect0[0] + 0.65 * (rect0[1] - rect0[0]), rect0[0] + 0.35 * (rect0[1] - rect0[0])
    a1, b1 = rect1[0] + 0.65 * (rect1[1] - rect1[0]), rect1[0] + 0.35 * (rect1[1] - rect1[0])
    assert (rect1.mean(axis=0) - a1) @ segment_normals(a1[None], b1[None])[0] > 0
    polys1 = [rect1]
    if bump:
        # a dark bump 4 px out of the edge over samples 1-3 of 10 (30 % of them)
        d = (b1 - a1) / np.linalg.norm(b1 - a1)
        out = -segment_normals(a1[None], b1[None])[0]            # away from the body
        p, q = a1 + 0.08 * (b1 - a1), a1 + 0.38 * (b1 - a1)
        polys1.append(np.array([p - 2 * out, q - 2 * out, q + 4 * out, p + 4 * out]))
        assert np.isclose(d @ out, 0)
    img0 = render([rect0], rng=rng)
    img1 = render(polys1, rng=rng)
    return img0, img1, np.array([a0, b0]), np.array([a1, b1])


def test_track_limb_recovers_moved_edge():
    rng = np.random.default_rng(4)
    img0, img1, seg0, seg1 = _limb_scene(rng)
    # predicted segment: 2.5 px off along the normal and turned by 1.5 degrees
    nb = segment_normals(seg1[:1], seg1[1:])[0]
    R = cv2.getRotationMatrix2D((0, 0), 1.5, 1.0)[:, :2]
    mid = seg1.mean(axis=0)
    pred = mid + (seg1 - mid) @ R.T + 2.5 * nb
    res = track_limb(img0, img1, seg0, pred, np.random.default_rng(0), n_samples=10)
    assert res.ok and res.inlier_fraction >= 0.9
    assert line_distance(res.segment, seg1[0], seg1[1]).max() < TOL["features_edge_px"]
    # the matched endpoints are the predicted ones projected onto the line
    along = (res.segment - pred) @ (seg1[1] - seg1[0]) / np.linalg.norm(seg1[1] - seg1[0])
    assert np.abs(along).max() < 0.2


def test_track_limb_ransac_rejects_distractor_samples():
    rng = np.random.default_rng(5)
    img0, img1, seg0, seg1 = _limb_scene(rng, bump=True)
    nb = segment_normals(seg1[:1], seg1[1:])[0]
    pred = seg1 + 2.0 * nb
    res = track_limb(img0, img1, seg0, pred, np.random.default_rng(0), n_samples=10)
    off = line_distance(res.points, seg1[0], seg1[1])
    outliers = np.isfinite(off) & (off > 2.0)
    assert outliers.sum() >= 3                                   # the bump does create outliers
    assert not res.inliers[outliers].any()
    assert res.ok and line_distance(res.segment, seg1[0], seg1[1]).max() < TOL["features_edge_px"]
    # plain least squares over the same samples would be pulled off the edge
    usable = np.isfinite(res.points[:, 0])
    X = res.points[usable]
    c = X.mean(axis=0)
    u = np.linalg.svd(X - c)[2][0]
    ls_seg = c + ((pred - c) @ u)[:, None] * u
    assert line_distance(ls_seg, seg1[0], seg1[1]).max() > 0.5


def test_register_limb_on_first_frame():
    rng = np.random.default_rng(6)
    _, img1, _, seg1 = _limb_scene(rng)
    nb = segment_normals(seg1[:1], seg1[1:])[0]
    R = cv2.getRotationMatrix2D((0, 0), -2.0, 1.0)[:, :2]
    mid = seg1.mean(axis=0)
    pred = mid + (seg1 - mid) @ R.T - 3.0 * nb
    # seg1 runs along the rectangle's first edge, whose body side is +nb: dark_side = +1
    res = register_limb(img1, pred, np.random.default_rng(0), dark_side=1)
    assert res.ok and res.inlier_fraction == 1.0
    assert line_distance(res.segment, seg1[0], seg1[1]).max() < TOL["features_edge_px"]
    assert not register_limb(img1, pred, np.random.default_rng(0), dark_side=-1).ok
    with pytest.raises(InputError, match="seg.*_pred.*distinct"):
        register_limb(img1, np.zeros((2, 2)), np.random.default_rng(0))


def test_batched_forms_agree_with_single_segments():
    rng = np.random.default_rng(8)
    img0, img1, seg0, seg1 = _limb_scene(rng)
    nb = segment_normals(seg1[:1], seg1[1:])[0]
    d = seg1[1] - seg1[0]
    # three pieces of the same edge plus one predicted over flat background (must fail)
    prev = np.stack([seg0, seg0 + 0.3 * (seg0[1] - seg0[0]), seg0 - 0.3 * (seg0[1] - seg0[0]),
                     seg0 - 40 * nb])
    pred = np.stack([seg1 + 1.5 * nb, seg1 + 0.3 * d - nb, seg1 - 0.3 * d + 2 * nb, seg1 - 40 * nb])
    batch = track_limbs(img0, img1, prev, pred, np.random.default_rng(0))
    assert len(batch) == 4 and list(batch.ok) == [True, True, True, False]
    for k in range(4):
        single = track_limb(img0, img1, prev[k], pred[k], np.random.default_rng(0))
        np.testing.assert_array_equal(single.segment, batch[k].segment)
        np.testing.assert_array_equal(single.inliers, batch.inliers[k])
    first = register_limbs(img1, pred, np.random.default_rng(0))
    assert list(first.ok) == [True, True, True, False]
    for k in range(3):
        assert line_distance(first.segments[k], seg1[0], seg1[1]).max() < TOL["features_edge_px"]
    with pytest.raises(InputError, match="segs_pred"):
        track_limbs(img0, img1, prev, pred[:2], np.random.default_rng(0))


def test_fit_line_ransac(rng):
    t = rng.uniform(-50, 50, 60)
    d = np.array([np.cos(0.3), np.sin(0.3)])
    pts = np.array([10.0, 20.0]) + t[:, None] * d + rng.normal(0, 0.1, (60, 1)) * [-d[1], d[0]]
    bad = rng.choice(60, 24, replace=False)                    # 40 % outliers
    pts[bad] = rng.uniform(-50, 50, (24, 2))
    c, u, inl = fit_line_ransac(pts, 0.5, np.random.default_rng(1), iterations=200)
    assert abs(abs(u @ d) - 1) < 1e-4
    assert line_distance(np.array([c]), np.array([10.0, 20.0]), np.array([10.0, 20.0]) + d)[0] < 0.05
    truth = np.ones(60, bool)
    truth[bad] = False
    assert np.all(inl[truth]) and inl[~truth].sum() <= 2       # random points may fall on it
    c2, u2, inl2 = fit_line_ransac(pts, 0.5, np.random.default_rng(1), iterations=200)
    np.testing.assert_array_equal(inl, inl2)
    with pytest.raises(InputError, match="points"):
        fit_line_ransac(pts[:1], 0.5, rng)


# ----------------------------------------------------------------------------- curved outlines
def _disc_outline(center=(160.0, 120.0), radius=60.0, n=720):
    """A dark disc's outline as a clockwise (in the image) polyline, so that the segment normal
    ``(d_v, -d_u)`` of its chords points into the disc (the body side of limb edges)."""
    t = -np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([center[0] + radius * np.cos(t), center[1] + radius * np.sin(t)])


def test_outline_offsets_are_the_arc_sagitta():
    R, pix = 60.0, _disc_outline()
    chain = np.arange(len(pix))
    edges = np.column_stack([chain, np.roll(chain, -1)])
    seg = limb_segments(edges, pix, segment_length=30.0, max_deviation=1.0)
    off = seg.outline_offsets(10)
    assert off.shape == (len(seg), 10) and len(seg.outlines) == len(seg)
    w = (np.arange(10) + 0.5) / 10
    for s in range(len(seg)):
        half = np.linalg.norm(seg.pixels_b[s] - seg.pixels_a[s]) / 2
        x = (w * 2 - 1) * half
        expected = -(np.sqrt(R ** 2 - x ** 2) - np.sqrt(R ** 2 - half ** 2))   # outward: < 0
        np.testing.assert_allclose(off[s], expected, atol=0.01)
    assert off.min() < -0.5                                     # the chords do sag by ~1 px
    # a straight chain has none
    line = np.column_stack([np.arange(100.0, 161.0), np.full(61, 100.0)])
    e = np.column_stack([np.arange(60), np.arange(1, 61)])
    np.testing.assert_array_equal(limb_segments(e, line, 30.0, 1.0).outline_offsets(10), 0.0)
    # a run folding back along its chord is not a function of the chord's abscissa: zeros
    fold = np.array([[0.0, 0.0], [6.0, -1.0], [4.0, -1.5], [10.0, 0.0]])
    segf = limb_segments(np.array([[0, 1], [1, 2], [2, 3]]), fold, 30.0, 2.0)
    assert len(segf) == 1
    np.testing.assert_array_equal(segf.outline_offsets(10), 0.0)
    # segments built without their outlines cannot give offsets
    bare = dataclasses.replace(seg, outlines=())
    with pytest.raises(InputError, match="outlines"):
        bare.outline_offsets(10)
    with pytest.raises(InputError, match="n_samples"):
        seg.outline_offsets(1)


@pytest.mark.parametrize("seed", [0, 1])
def test_register_limbs_with_outline_offsets_estimates_the_chord(seed):
    rng = np.random.default_rng(seed)
    center = np.array([160.0, 120.0]) + rng.uniform(-2, 2, 2)
    pix = _disc_outline(center)
    img = render([pix], blur=1.0, noise=3.0, rng=rng)
    chain = np.arange(len(pix))
    seg = limb_segments(np.column_stack([chain, np.roll(chain, -1)]), pix, 30.0, 1.0)
    pred = np.stack([seg.pixels_a, seg.pixels_b], axis=1)

    def end_offsets(m):
        """Signed distance (into the disc) from the fitted line to the chord's two ends."""
        a, b = m.segments[:, 0], m.segments[:, 1]
        n = segment_normals(a, b)
        return np.stack([np.einsum("ij,ij->i", pred[:, k] - a, n) for k in (0, 1)], axis=1)

    plain = register_limbs(img, pred, np.random.default_rng(0), dark_side=1)
    fixed = register_limbs(img, pred, np.random.default_rng(0), dark_side=1,
                           outline_offsets=seg.outline_offsets(10))
    assert plain.ok.all() and fixed.ok.all()
    # without the offsets the line is the arc's least-squares line, outside the chord by about
    # two thirds of the sagitta; with them it is the chord
    sagitta = -seg.outline_offsets(10).min(axis=1)
    assert np.median(end_offsets(plain)) > 0.5 * np.median(sagitta)
    assert np.abs(np.median(end_offsets(fixed))) < 0.05
    assert np.abs(end_offsets(fixed)).max() < TOL["features_edge_px"]
    # the reported points are where the edge is (on the circle), not moved by the offsets
    r = np.linalg.norm(fixed.points - center, axis=2)
    assert np.nanmax(np.abs(r - 60.0)) < TOL["features_edge_px"]
    with pytest.raises(InputError, match="outline_offsets"):
        register_limbs(img, pred, np.random.default_rng(0), outline_offsets=np.zeros((1, 10)))
