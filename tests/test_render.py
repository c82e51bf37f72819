"""The Z-buffer rasteriser: maps, exact depth and surface points, occlusion, visibility."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh

from conftest import TOL
from monotrack.camera import Camera
from monotrack.model import ArticulatedModel, Part, load_model
from monotrack.render import (
    front_faces,
    lambert_shading,
    render,
    surface_barycentrics,
    visible_faces,
    visible_points,
    zbuffer,
)

LEG = Path(__file__).resolve().parents[1] / "data" / "models" / "leg"
CAM = Camera(320, 240, 450.0, 450.0, 159.5, 119.5)


def _side_pose(tz: float = 2.0) -> np.ndarray:
    """Model x -> camera x, model z (up) -> camera -y, model y -> camera z; hip above centre."""
    T = np.eye(4)
    T[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]
    T[:3, 3] = [0.0, -0.45, tz]
    return T


@pytest.fixture(scope="module")
def leg() -> ArticulatedModel:
    return load_model(LEG)


def _random_pose(rng) -> tuple[np.ndarray, np.ndarray]:
    T = _side_pose(rng.uniform(1.7, 2.3))
    R, _ = cv2.Rodrigues(rng.normal(0, 0.3, 3))
    T[:3, :3] = T[:3, :3] @ R
    T[:3, 3] += rng.normal(0, 0.05, 3)
    q = np.array([rng.uniform(0.2, 1.9), rng.uniform(-0.1, 0.1), rng.uniform(-0.05, 0.05)])
    return T, q


def fillpoly_mask(model, camera, cam_T_model, dofs, sub: int = 9) -> np.ndarray:
    """Silhouette from OpenCV, independently of the renderer.

    Every projected triangle is drawn with ``cv2.fillConvexPoly`` on a ``sub``× finer grid
    (odd ``sub``: pixel (u, v)'s centre is fine pixel (sub·u + sub//2, sub·v + sub//2)), and
    each pixel takes the value at its centre.
    """
    H, W = camera.height, camera.width
    fine = np.zeros((H * sub, W * sub), np.uint8)
    for name in model.part_names:
        mesh = model.parts[name].mesh
        V = model.transform_points(name, mesh.vertices, cam_T_model, dofs)
        px, valid = camera.project(V)
        assert valid.all()
        px_fine = (px + 0.5) * sub - 0.5
        for tri in np.round(px_fine[np.asarray(mesh.faces)] * 16).astype(np.int32):
            cv2.fillConvexPoly(fine, tri, 1, lineType=cv2.LINE_8, shift=4)
    c = sub // 2
    return fine[c::sub, c::sub].astype(bool)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / (a | b).sum())


def test_maps_shapes_and_consistency(leg):
    r = render(leg, CAM, _side_pose(), [0.8, 0.05, 0.02])
    assert r.depth.shape == (240, 320) and r.depth.dtype == np.float32
    assert r.part_id.dtype == np.int16 and r.face_id.dtype == np.int32
    assert r.points_model.shape == (240, 320, 3)
    m = r.mask
    assert 1000 < m.sum() < m.size
    assert np.array_equal(m, np.isfinite(r.depth))
    assert np.array_equal(m, r.part_id >= 0) and np.array_equal(m, r.face_id >= 0)
    assert np.isnan(r.points_model[~m]).all() and np.isfinite(r.points_model[m]).all()
    assert set(np.unique(r.part_id[m])) == {0, 1}
    for i, name in enumerate(leg.part_names):
        assert r.face_id[r.part_id == i].max() < len(leg.parts[name].mesh.faces)
    assert np.array_equal(np.flatnonzero(m.ravel()), r.pixels)


def test_surface_points_reproject_onto_pixel_centres(leg):
    T, q = _side_pose(), np.array([1.2, -0.05, 0.03])
    r = render(leg, CAM, T, q)
    kin = leg.kinematics(T, q)
    P = leg.points_cam(kin, r.flat("part_id").astype(int), r.flat("points_model"))
    px, valid = CAM.project(P)
    assert valid.all()
    uv = np.stack([r.pixels % CAM.width, r.pixels // CAM.width], axis=1)
    assert np.abs(px - uv).max() < TOL["render_point_px"]
    assert np.abs(P[:, 2] - r.flat("depth")).max() < 1e-5  # float32 depth map
    assert np.abs(P - r.flat("points_cam")).max() < TOL["render_depth_abs"]
    # the point lies on its face: barycentric weights sum to 1 and are inside [0, 1]
    b = surface_barycentrics(leg, r)
    assert np.abs(b.sum(axis=1) - 1).max() < 1e-9
    assert b.min() > -1e-3 and b.max() < 1 + 1e-3


def test_surface_points_with_lens_distortion(leg):
    cam = Camera(320, 240, 450.0, 450.0, 161.0, 118.0, np.array([-0.2, 0.05, 0.001, -0.001, 0]))
    T, q = _side_pose(), np.array([0.5, 0.0, 0.0])
    r = render(leg, cam, T, q)
    P = leg.points_cam(leg.kinematics(T, q), r.flat("part_id").astype(int),
                       r.flat("points_model"))
    px, _ = cam.project(P)
    uv = np.stack([r.pixels % cam.width, r.pixels // cam.width], axis=1)
    assert np.abs(px - uv).max() < TOL["render_point_px_distorted"]


def _slab(center, size) -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=size)
    box.apply_translation(center)
    return box


def test_flat_face_depth_and_coverage_are_exact():
    # a thin box whose front face is the plane z = 1.9 (camera frame = model frame)
    model = ArticulatedModel("slab", [Part("slab", _slab([0.013, -0.021, 2.0], [0.4, 0.3, 0.2]))])
    cam = Camera(200, 160, 300.0, 300.0, 99.5, 79.5)
    r = render(model, cam, np.eye(4))
    assert np.abs(r.flat("depth") - 1.9).max() < 1e-6
    # analytic coverage: pixel centres inside the projected front rectangle
    u_lo, u_hi = 300 * (0.013 - 0.2) / 1.9 + 99.5, 300 * (0.013 + 0.2) / 1.9 + 99.5
    v_lo, v_hi = 300 * (-0.021 - 0.15) / 1.9 + 79.5, 300 * (-0.021 + 0.15) / 1.9 + 79.5
    v, u = np.mgrid[0:160, 0:200]
    expected = (u >= u_lo) & (u <= u_hi) & (v >= v_lo) & (v <= v_hi)
    assert np.array_equal(r.mask, expected)


def test_nearer_part_occludes_farther():
    near = _slab([0.0, 0.0, 1.5], [0.2, 0.2, 0.05])
    far = _slab([0.05, 0.0, 2.5], [0.6, 0.6, 0.05])
    model = ArticulatedModel("two", [Part("far", far), Part("near", near, "far")])
    cam = Camera(200, 160, 300.0, 300.0, 99.5, 79.5)
    r = render(model, cam, np.eye(4))
    centre = r.part_id[75:85, 95:105]
    assert (centre == 1).all()
    assert (r.depth[75:85, 95:105] == np.float32(1.475)).all()
    assert (r.part_id[50:60, 125:135] == 0).all()  # only the far slab there
    assert np.abs(r.depth[50:60, 125:135] - 2.475).max() < 1e-6
    # without back-face culling the result is the same (closed meshes)
    r2 = render(model, cam, np.eye(4), cull_back_faces=False)
    assert np.array_equal(r.face_id, r2.face_id) and np.array_equal(r.depth, r2.depth)


def test_silhouette_matches_independent_fillpoly(leg):
    rng = np.random.default_rng(7)
    for _ in range(5):
        T, q = _random_pose(rng)
        r = render(leg, CAM, T, q)
        assert iou(r.mask, fillpoly_mask(leg, CAM, T, q)) >= TOL["render_silhouette_iou"]


def test_culling_changes_nothing_on_closed_meshes(leg):
    T, q = _random_pose(np.random.default_rng(3))
    a = render(leg, CAM, T, q)
    b = render(leg, CAM, T, q, cull_back_faces=False)
    assert np.array_equal(a.part_id, b.part_id)
    assert np.array_equal(a.face_id, b.face_id)
    assert np.array_equal(a.depth, b.depth)


def test_deterministic(leg):
    T, q = _random_pose(np.random.default_rng(4))
    a, b = render(leg, CAM, T, q), render(leg, CAM, T, q)
    assert np.array_equal(a.face_id, b.face_id) and np.array_equal(a.depth, b.depth)


def test_visibility_helpers(leg):
    T, q = _side_pose(), np.array([0.9, 0.0, 0.0])
    r = render(leg, CAM, T, q)
    assert np.array_equal(zbuffer(leg, CAM, T, q), r.depth)
    P = r.flat("points_cam")
    assert visible_points(r, CAM, P).all()
    behind = P * (1.0 + 0.05 / P[:, 2:3])  # 5 cm further along each ray
    assert not visible_points(r, CAM, behind).any()
    vis = visible_faces(leg, r)
    front = front_faces(leg, T, q)
    for name in leg.part_names:
        assert vis[name].size > 0
        assert front[name][vis[name]].all()  # what is seen faces the camera
        assert (~front[name]).sum() > 0.3 * front[name].size


def test_empty_when_behind_camera(leg):
    r = render(leg, CAM, _side_pose(tz=-2.0), None)
    assert r.pixels.size == 0 and not r.mask.any() and np.isinf(r.depth).all()


def test_shading_range_and_shader(leg):
    T, q = _side_pose(), np.array([0.9, 0.0, 0.0])
    r = render(leg, CAM, T, q)
    s = lambert_shading(leg, r, ambient=0.3)
    assert s.min() >= 0.3 - 1e-12 and s.max() <= 1.0 + 1e-12 and s.std() > 0.05

    def shader(rend):
        img = np.ones(rend.shape)
        img.reshape(-1)[rend.pixels] = lambert_shading(leg, rend)
        return img

    r2 = render(leg, CAM, T, q, shader=shader)
    assert r2.image.shape == (240, 320) and r2.image.dtype == np.float32
    assert (r2.image[~r2.mask] == 1).all()


def test_bad_dofs_raise(leg):
    with pytest.raises(ValueError, match="dofs with shape"):
        render(leg, CAM, _side_pose(), [0.1, 0.2])
    with pytest.raises(ValueError, match="shape"):
        render(leg, CAM, np.eye(3), None)


def test_extra_meshes_share_the_zbuffer(leg):
    T = _side_pose()
    q = [0.8, 0.05, 0.02]
    alone = render(leg, CAM, T, q)
    none = render(leg, CAM, T, q, extra_meshes=[])
    np.testing.assert_array_equal(alone.pixels, none.pixels)
    np.testing.assert_array_equal(alone.flat("depth"), none.flat("depth"))
    z = alone.flat("depth")
    box = trimesh.creation.box(extents=(0.5, 0.04, 0.01))  # wider than the leg
    mid = alone.flat("points_cam")[len(z) // 2]
    n = len(leg.part_names)
    for dz, in_front in ((-0.2, True), (0.3, False)):
        pose = np.eye(4)
        pose[:3, 3] = mid + [0.0, 0.0, dz]
        r = render(leg, CAM, T, q, extra_meshes=[(box, pose)])
        assert r.cam_T_parts.shape == (n + 1, 4, 4)
        u, v = CAM.project(mid[None])[0][0].round().astype(int)
        assert (r.part_id[v, u] == n) == in_front
        covered = r.part_id == n
        assert covered.any()
        # the box's surface points are in its own frame, on its faces
        pm = r.points_model[covered]
        assert np.all(np.abs(pm) <= np.array([0.25, 0.02, 0.005]) + 1e-9)
        shade = lambert_shading(leg, r)
        assert shade.shape == r.pixels.shape and np.all((shade >= 0) & (shade <= 1))
    with pytest.raises(ValueError, match=r"extra_meshes\[0\]"):
        render(leg, CAM, T, q, extra_meshes=[(box, np.eye(3))])


def test_rows_render_exactly_the_band(leg):
    T = _side_pose()
    q = [0.8, 0.05, 0.02]
    full = render(leg, CAM, T, q)
    v = np.flatnonzero(full.mask.any(axis=1))
    v0, v1 = int(v[len(v) // 3]), int(v[2 * len(v) // 3])
    band = render(leg, CAM, T, q, rows=(v0, v1))
    inside = np.zeros(CAM.height, bool)
    inside[v0:v1] = True
    assert band.mask[inside].any() and not band.mask[~inside].any()
    np.testing.assert_array_equal(band.depth[inside], full.depth[inside])
    np.testing.assert_array_equal(band.face_id[inside], full.face_id[inside])
