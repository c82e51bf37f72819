"""Initialisation (manual from clicks, automatic), the clicks file, the synth occluder."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from monotrack.errors import InputError
from monotrack.init import (AutoInitConfig, Clicks, auto_init, manual_init, read_clicks,
                            silhouette, write_clicks)
from monotrack.init._auto import depth_mirror, refine_on_silhouette, root_is_above
from monotrack.init._manual import _similarity_2d
from monotrack.init._search import (BoundaryBand, HullModel, Hypothesis, convex_coverage,
                                    dof_grid, fibonacci_directions, rotation_to_z, soft_iou)
from monotrack.io import read_init
from monotrack.render import render
from monotrack.synth import SynthConfig, Synthesizer, write_sequence

from conftest import TOL

TOL_INIT_BEND_DEG = TOL["init_bend_deg"]
TOL_INIT_ROOT_M = TOL["init_root_m"]


@pytest.fixture(scope="module")
def leg_frame():
    s = Synthesizer(SynthConfig(frames=30, fps=60.0, seed=0))
    T, Q = s.truth(np.array([20 / 60.0]))
    return s, T[0], Q[0], s.frame(20, T[0], Q[0])


def _landmark_points(model, T, q, names):
    kin = model.kinematics(T, q)
    part = np.array([model.part_index(model.landmarks[n].part) for n in names])
    return model.points_cam(kin, part, np.array([model.landmarks[n].point for n in names]))


def _landmark_pixels(model, camera, T, q, names):
    kin = model.kinematics(T, q)
    part = np.array([model.part_index(model.landmarks[n].part) for n in names])
    P = np.array([model.landmarks[n].point for n in names])
    return camera.project(model.points_cam(kin, part, P))[0]


def test_helpers():
    d = fibonacci_directions(50)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    rng = np.random.default_rng(0)
    for v in list(rng.normal(size=(5, 3))) + [np.array([0, 0, -1.0]), np.array([0, 0, 1.0])]:
        R = rotation_to_z(v)
        assert np.allclose(R @ (v / np.linalg.norm(v)), [0, 0, 1], atol=1e-12)
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1)
    src = rng.normal(size=(4, 2))
    a = 0.7
    R2 = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    s, R, t, rms = _similarity_2d(src, 2.5 * src @ R2.T + [3.0, -1.0])
    assert np.isclose(s, 2.5) and np.allclose(R, R2) and np.allclose(t, [3, -1]) and rms < 1e-9


def test_dof_grid_within_limits(leg_frame):
    model = leg_frame[0].model
    grid, wide = dof_grid(model)
    lim = model.dof_limits
    assert wide == [model.dof_index("knee_flexion")]
    assert (grid >= lim[:, 0] - 1e-12).all() and (grid <= lim[:, 1] + 1e-12).all()
    assert np.isclose(grid[:, wide[0]].min(), lim[wide[0], 0])


def test_silhouette_matches_the_rendered_body(leg_frame):
    s, T, q, img = leg_frame
    sil = silhouette(img)
    truth = render(s.model, s.camera, T, q).mask
    inter = np.count_nonzero(sil & truth)
    assert inter / np.count_nonzero(sil | truth) > 0.97


def test_sharp_silhouette_keeps_the_concave_corners():
    # an L-shaped dark body with a light 2 x 2 spot inside: the smoothed silhouette fills the
    # inner corner (blur + closing), the sharp one keeps it and fills only the enclosed spot
    img = np.full((80, 80), 235, np.uint8)
    img[10:60, 10:25] = 60
    img[45:60, 10:60] = 60
    img[30:32, 15:17] = 200
    body = img < 128
    body[30:32, 15:17] = True
    sharp = silhouette(img, smooth=False)
    assert np.array_equal(sharp, body)
    smooth = silhouette(img)
    assert (smooth & ~body).sum() > 0 and smooth[44, 25]  # the corner pixel filled


def test_auto_init_finds_the_leg(leg_frame):
    s, T, q, img = leg_frame
    r = auto_init(s.model, s.camera, img)
    bend = s.model.dof_index("knee_flexion")
    assert abs(np.degrees(r.dofs[bend] - q[bend])) < TOL_INIT_BEND_DEG
    assert np.linalg.norm(r.cam_T_model.translation() - T[:3, 3]) < TOL_INIT_ROOT_M
    assert r.iou > 0.98


@pytest.fixture(scope="module")
def pipes_frame():
    s = Synthesizer(SynthConfig(scene="pvc-pipes", frames=30, fps=60.0, seed=0))
    T, Q = s.truth(np.array([10 / 60.0]))
    return s, T[0], Q[0], s.frame(10, T[0], Q[0])


def test_depth_mirror_reflects_the_body(pipes_frame, leg_frame):
    for s, T_side, q, _ in (pipes_frame, leg_frame):
        hulls = HullModel(s.model, s.camera, 2)
        # in the side view the body's plane faces the camera: the mirror is (nearly) the pose
        # itself, dropped by auto_init as a duplicate (< 10 degrees)
        m = depth_mirror(s.model, hulls, Hypothesis(T_side, q))
        dR = m.cam_T_model[:3, :3].T @ T_side[:3, :3]
        assert np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))) < 10.0
        # turned by 35 degrees about the camera's vertical through the body's centre
        c = T_side[:3, :3] @ hulls.center_model + T_side[:3, 3]
        Ry = cv2.Rodrigues(np.array([0.0, np.radians(35.0), 0.0]))[0]
        T = np.eye(4)
        T[:3, :3] = Ry @ T_side[:3, :3]
        T[:3, 3] = c - T[:3, :3] @ hulls.center_model
        m = depth_mirror(s.model, hulls, Hypothesis(T, q))
        R = m.cam_T_model[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1)
        assert not np.allclose(R, T[:3, :3], atol=0.3)  # a different pose ...
        # ... whose landmarks (on the mirror plane) are the originals reflected through the
        # fronto-parallel plane of the centre (taken on the mirror plane)
        n = np.asarray(s.model.dofs[dof_grid(s.model)[1][0]].axis, float)  # the bend's axis
        cm = hulls.center_model - (hulls.center_model @ n) * n
        c = T[:3, :3] @ cm + T[:3, 3]
        names = [k for k, lm in s.model.landmarks.items() if abs(np.dot(lm.point, n)) < 1e-9]
        assert len(names) >= 3  # hip, knee, ankle centres; the pipes' ends and hinge
        X = _landmark_points(s.model, T, q, names)
        Xm = _landmark_points(s.model, m.cam_T_model, m.dofs, names)
        assert np.allclose(Xm[:, :2], X[:, :2], atol=1e-9)
        assert np.allclose(Xm[:, 2], 2 * c[2] - X[:, 2], atol=1e-9)
        back = depth_mirror(s.model, hulls, m)  # an involution
        assert np.allclose(back.cam_T_model, T, atol=1e-9) and np.allclose(back.dofs, q)


def test_root_above_prior(pipes_frame, leg_frame):
    for s, T, q, _ in (pipes_frame, leg_frame):
        hulls = HullModel(s.model, s.camera, 4)
        assert root_is_above(s.model, hulls, Hypothesis(T, q))
        # the same body upside down about its centre (the pipes swapped): rejected
        c = T[:3, :3] @ hulls.center_model + T[:3, 3]
        F = np.diag([1.0, -1.0, -1.0])  # half-turn about the camera's x axis
        U = np.eye(4)
        U[:3, :3] = F @ T[:3, :3]
        U[:3, 3] = c - F @ (T[:3, :3] @ hulls.center_model)
        assert not root_is_above(s.model, hulls, Hypothesis(U, q))


def _up_to_half_turn(T, dofs, q_true):
    """The pipes' exact symmetry: the root's half-turn about its axis with the hinge negated."""
    T = np.asarray(T.matrix() if hasattr(T, "matrix") else T, float)
    if np.sign(dofs[0]) != np.sign(q_true[0]):
        return T @ np.diag([-1.0, -1.0, 1.0, 1.0]), -np.asarray(dofs, float)
    return T, np.asarray(dofs, float)


@pytest.fixture(scope="module")
def pipes_frame_0(pipes_frame):
    s = pipes_frame[0]
    T, Q = s.truth(np.array([0.0]))
    return s, T[0], Q[0], s.frame(0, T[0], Q[0])


def test_auto_init_finds_the_pipes_up_to_their_symmetry(pipes_frame, pipes_frame_0):
    """Upper/lower told apart by the scene prior, the half-turn symmetry is exact, the depth
    fixed by the silhouette polish: the full 2 degrees / 10 mm success criterion.

    Both frames failed before the polish (root 10.4 mm and 50 mm off: the thin pipes' depth
    and out-of-plane tilt, which the limb lines leave nearly free; docs/init.md).
    """
    for s, T, q, img in (pipes_frame, pipes_frame_0):
        r = auto_init(s.model, s.camera, img)
        R, dofs = _up_to_half_turn(r.cam_T_model, r.dofs, q)
        assert abs(np.degrees(dofs[0] - q[0])) < TOL_INIT_BEND_DEG
        assert np.linalg.norm(R[:3, 3] - T[:3, 3]) < TOL_INIT_ROOT_M
        assert r.iou > 0.985


def test_silhouette_polish_fixes_the_pipes_depth(pipes_frame):
    """From the truth slid 30 mm along the root's viewing ray and tilted 4 degrees out of the
    image plane (the failures' error pattern: nearly the same limb lines), the polish on the
    sub-pixel silhouette IoU brings the root back within the 10 mm criterion."""
    s, T, q, img = pipes_frame
    sil = silhouette(img, smooth=False)
    o = T[:3, 3]
    Ry = cv2.Rodrigues(np.array([0.0, np.radians(4.0), 0.0]))[0]
    T0 = np.eye(4)
    T0[:3, :3] = Ry @ T[:3, :3]
    T0[:3, 3] = o - 0.030 * o / np.linalg.norm(o)
    hulls = HullModel(s.model, s.camera)
    assert np.linalg.norm(T0[:3, 3] - o) > 0.025
    T1, q1, score, n = refine_on_silhouette(s.model, s.camera, sil, T0, q, hulls)
    R, dofs = _up_to_half_turn(T1, q1, q)
    assert np.linalg.norm(R[:3, 3] - o) < TOL_INIT_ROOT_M
    assert abs(np.degrees(dofs[0] - q[0])) < TOL_INIT_BEND_DEG
    band = BoundaryBand(sil, 3)
    start = soft_iou(convex_coverage(hulls.polygons(hulls.points_cam(T0, q)), band.points), band)
    assert score > start and n > 1


def test_convex_coverage_is_unbiased_and_smooth():
    # a 20 x 12 pixel rectangle and a 12-gon of radius 9 px, shifted by sub-pixel steps: the
    # coverage sums to the area (a rasterised mask jumps by whole pixels) and moves smoothly;
    # exact along the edges, it over-counts by at most 1/4 pixel at each corner (outside a
    # corner the nearest edge line is nearer than the corner)
    v, u = np.mgrid[0:60, 0:60]
    pts = np.stack([u.ravel(), v.ravel()], axis=1).astype(float)
    a = np.linspace(0, 2 * np.pi, 12, endpoint=False) + 0.3
    gon = np.stack([9 * np.cos(a), 9 * np.sin(a)], axis=1)
    gon_area = 0.5 * 12 * 81 * np.sin(2 * np.pi / 12)
    rect = np.array([[0, 0], [20, 0], [20, 12], [0, 12]], float)
    sums = []
    for dx in np.linspace(0, 1, 11):
        off = np.array([10.2 + dx, 20.7 + 0.3 * dx])
        c_rect = convex_coverage([rect + off], pts)
        c_gon = convex_coverage([(gon + off + 20)[::-1]], pts)  # either orientation
        assert -1e-9 <= c_rect.sum() - 240.0 <= 4 * 0.25
        assert abs(c_gon.sum() - gon_area) < 0.01 * gon_area
        sums.append(c_gon.sum())
        assert ((c_rect >= 0) & (c_rect <= 1)).all()
    assert np.abs(np.diff(sums)).max() < 1.0
    # union: the maximum, not the sum
    both = convex_coverage([rect + 10, rect + 10], pts)
    assert np.allclose(both, convex_coverage([rect + 10], pts))
    mask = np.zeros((60, 60), bool)
    mask[20:30, 15:40] = True
    band = BoundaryBand(mask, 3)
    assert np.isclose(soft_iou(band.inside, band), 1.0) and band.n_interior == 4 * 19


def test_hull_convexity_gates_the_polish(pipes_frame, leg_frame):
    assert HullModel(pipes_frame[0].model, pipes_frame[0].camera).convex.all()
    leg = HullModel(leg_frame[0].model, leg_frame[0].camera)
    assert not leg.convex.all()  # the lofted thigh: its hull over-fills its outline
    with pytest.raises(InputError, match="silhouette_polish"):
        AutoInitConfig(silhouette_polish="yes")
    with pytest.raises(InputError, match="silhouette_iterations"):
        AutoInitConfig(silhouette_iterations=0)


def test_auto_init_rejects_an_empty_image(leg_frame):
    s = leg_frame[0]
    with pytest.raises(InputError, match="no dark body"):
        auto_init(s.model, s.camera, np.full((480, 640), 235, np.uint8))
    with pytest.raises(InputError, match="image"):
        auto_init(s.model, s.camera, np.zeros((10, 10), np.uint8))


def test_manual_init_from_three_noisy_clicks(leg_frame):
    s, T, q, img = leg_frame
    names = ["hip_center", "knee_center", "ankle_center"]
    pix = _landmark_pixels(s.model, s.camera, T, q, names)
    pix = pix + np.random.default_rng(1).normal(0, 2.0, pix.shape)
    r = manual_init(s.model, s.camera, img, Clicks(20, dict(zip(names, pix))))
    bend = s.model.dof_index("knee_flexion")
    assert abs(np.degrees(r.dofs[bend] - q[bend])) < TOL_INIT_BEND_DEG
    assert np.linalg.norm(r.cam_T_model.translation() - T[:3, 3]) < TOL_INIT_ROOT_M
    assert r.rms_px < 6.0


def test_manual_init_needs_three_clicks(leg_frame):
    s, T, q, img = leg_frame
    with pytest.raises(InputError, match="at least 3"):
        manual_init(s.model, s.camera, img, Clicks(0, {"knee_center": np.array([300., 200.])}))


def test_clicks_round_trip_and_errors(tmp_path, leg_frame):
    model = leg_frame[0].model
    c = Clicks(3, {"knee_center": np.array([1.5, 2.0])},
               [("shank", np.array([0.0, 0.01, -0.6]), np.array([5.0, 6.0]))],
               np.array([[7.0, 8.0]]))
    write_clicks(tmp_path / "c.json", c)
    back = read_clicks(tmp_path / "c.json", model)
    assert back.frame == 3 and np.allclose(back.landmarks["knee_center"], [1.5, 2.0])
    assert back.model_points[0][0] == "shank" and np.allclose(back.points, [[7, 8]])
    for doc, field in [({"landmarks": {"toe": [1, 2]}}, "landmarks.toe"),
                       ({"landmarks": {"knee_center": [1, "a"]}}, "landmarks.knee_center"),
                       ({"landmarks": {"knee_center": [1, float("nan")]}},
                        "landmarks.knee_center"),
                       ({"frame": -1}, "frame"), ({"points": [[1, 2, 3]]}, "points[0]"),
                       ({"model_points": [{"part": "arm", "point": [0, 0, 0], "pixel": [1, 2]}]},
                        "model_points[0].part"), ({"clicks": []}, "clicks")]:
        (tmp_path / "bad.json").write_text(json.dumps(doc))
        with pytest.raises(InputError, match=r"bad\.json: " + field.replace("[", r"\[")
                           .replace("]", r"\]")):
            read_clicks(tmp_path / "bad.json", model)


def test_cli_init_writes_init_and_overlay(tmp_path, leg_frame):
    s, _, _, _ = leg_frame
    seq = tmp_path / "seq"
    write_sequence(SynthConfig(frames=2, output="png", seed=0), seq, workers=1)
    truth = np.loadtxt(seq / "truth.csv", delimiter=",", skiprows=1)
    from monotrack.transforms import pose3_from_rvec_tvec

    T0 = pose3_from_rvec_tvec(truth[0, 2:5], truth[0, 5:8]).matrix()
    names = ["hip_center", "knee_center", "ankle_center"]
    pix = _landmark_pixels(s.model, s.camera, T0, truth[0, 8:], names)
    write_clicks(tmp_path / "clicks.json", Clicks(0, dict(zip(names, pix)),
                                                  points=np.array([[1.0, 2.0]])))
    base = [sys.executable, "-m", "monotrack", "init", str(seq / "frames"), "--model",
            str(seq / "model"), "--camera", str(seq / "camera.json")]
    r = subprocess.run(base + ["--landmarks", str(tmp_path / "clicks.json"), "--out",
                               str(tmp_path / "init.json"), "--overlay",
                               str(tmp_path / "check.png")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    init = read_init(tmp_path / "init.json", s.model.dof_names)
    assert np.linalg.norm(init.cam_T_model.translation() - T0[:3, 3]) < TOL_INIT_ROOT_M
    assert np.allclose(init.pixels, [[1.0, 2.0]])
    assert cv2.imread(str(tmp_path / "check.png")).shape == (480, 640, 3)
    (tmp_path / "bad.json").write_text('{"landmarks": {"elbow": [1, 2]}}')
    r = subprocess.run(base + ["--landmarks", str(tmp_path / "bad.json"), "--out",
                               str(tmp_path / "x.json")], capture_output=True, text=True)
    assert r.returncode == 2 and "bad.json: landmarks.elbow" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


# --------------------------------------------------------------------------- synth occluder
def test_occluder_changes_only_its_frames(tmp_path):
    kw = dict(frames=6, output="png", seed=0, width=320, height=240)
    m0 = write_sequence(SynthConfig(**kw), tmp_path / "a", workers=1)
    m1 = write_sequence(SynthConfig(**kw, occluder_start=2, occluder_frames=3), tmp_path / "b",
                        workers=1)
    assert "occluder" not in m0 and "occluder_start" not in m0["config"]
    assert m1["occluder"]["frames"] == [2, 5] and m1["config"]["occluder_start"] == 2
    assert (tmp_path / "a" / "truth.csv").read_bytes() == (tmp_path / "b" / "truth.csv"
                                                           ).read_bytes()
    for k in range(6):
        a = cv2.imread(str(tmp_path / "a" / "frames" / f"{k:05d}.png"), 0)
        b = cv2.imread(str(tmp_path / "b" / "frames" / f"{k:05d}.png"), 0)
        if 2 <= k < 5:
            cols = np.flatnonzero((a != b).any(axis=0))
            assert 30 <= cols.size <= 50  # the 40-pixel bar (+ partial edge columns)
            assert np.ptp(cols) == cols.size - 1  # one contiguous band
        else:
            assert np.array_equal(a, b)
    # the bar sweeps across the body: it covers body pixels in the middle frame
    s = Synthesizer(SynthConfig(**kw, occluder_start=2, occluder_frames=3))
    T, Q = s.truth(np.array([3 / 60.0]))
    body = render(s.model, s.camera, T[0], Q[0]).mask
    a = cv2.imread(str(tmp_path / "a" / "frames" / "00003.png"), 0)
    b = cv2.imread(str(tmp_path / "b" / "frames" / "00003.png"), 0)
    assert ((a != b) & body).sum() > 100


def test_occluder_validation():
    with pytest.raises(InputError, match="occluder_start"):
        SynthConfig(occluder_start=-1).validate()
    with pytest.raises(InputError, match="occluder_width_px"):
        SynthConfig(occluder_start=0, occluder_width_px=0.0).validate()
