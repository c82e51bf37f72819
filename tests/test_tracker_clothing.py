"""The lower body on a bicycle in low-texture clothing (docs/tracker.md, "Clothing").

Texture candidates are thresholded against the body's own texture, not against a silhouette
corner; a frame is ``tracked`` only if its own matches observe the near knee even without any one
of them.
"""

from __future__ import annotations

import cv2
import gtsam
import numpy as np
import pytest
from conftest import TOL

from monotrack import load_camera, load_model
from monotrack.features import noise_response, select_texture_points, texture_quality_level
from monotrack.io import read_init, read_pose_csv
from monotrack.render import render
from monotrack.solve import frame_factors
from monotrack.synth import SynthConfig, write_sequence
from monotrack.track import Tracker

N_FRAMES = 40


@pytest.fixture(scope="module")
def jeans(tmp_path_factory):
    d = tmp_path_factory.mktemp("jeans")
    write_sequence(SynthConfig(scene="cyclist", clothing="jeans", frames=N_FRAMES, fps=60.0,
                               seed=0, width=320, height=240, output="png"), d, overwrite=True)
    return d


def test_quality_level_follows_the_texture_not_a_silhouette_corner():
    rng = np.random.default_rng(0)
    img = np.full((120, 160), 235.0)
    body = np.zeros(img.shape, np.uint8)
    cv2.fillPoly(body, [np.array([[20, 60], [80, 10], [140, 60], [80, 110]])], 1)
    # faint texture on a dark body with slanted outlines against a light background
    tex = cv2.GaussianBlur(rng.normal(0, 6, img.shape), (0, 0), 1.5)
    img[body > 0] = 60 + tex[body > 0]
    # the tracker's texture mask: the body eroded by a 3 px disc; along a slanted outline
    # the 5x5 structure tensor (plus its Sobel) still reaches the background
    mask = cv2.erode(body, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))).astype(bool)
    assert texture_quality_level(img, mask, 0.05, 5, 0) == 0.05
    assert texture_quality_level(img, mask, 0.05, 5, 4) < 0.05
    n_old = len(select_texture_points(img, mask, 1000, 3.0, np.random.default_rng(1)))
    n_new = len(select_texture_points(img, mask, 1000, 3.0, np.random.default_rng(1),
                                      reference_inset=4))
    assert n_new > 10 * max(n_old, 1)
    # with no outline in the window's reach the reference is the mask's strongest response
    inner = cv2.erode(body, np.ones((25, 25), np.uint8)).astype(bool)
    assert texture_quality_level(img, inner, 0.05, 5, 4) == pytest.approx(0.05, rel=1e-6)


def test_quality_level_is_not_set_by_a_few_strong_features_inside_the_body():
    """A shoe outline a few pixels inside the rendered mask, or a pedal seen through it, is
    deeper than any inset: on jeans (seed 0, frame 177) it left 5 candidates and the point list
    ran down to 6 points. The reference is the rank-th strongest corner instead."""
    rng = np.random.default_rng(0)
    img = np.full((120, 160), 235.0)
    body = np.zeros(img.shape, np.uint8)
    cv2.rectangle(body, (10, 10), (150, 110), 1, -1)
    tex = cv2.GaussianBlur(rng.normal(0, 6, img.shape), (0, 0), 1.5)
    img[body > 0] = 60 + tex[body > 0]
    for u, v in ((40, 40), (80, 60), (120, 80), (60, 90), (100, 30)):  # far from the outline
        img[v:v + 4, u:u + 4] = 250.0
    mask = cv2.erode(body, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))).astype(bool)
    assert texture_quality_level(img, mask, 0.05, 5, 4) == pytest.approx(0.05, rel=1e-6)
    q = texture_quality_level(img, mask, 0.05, 5, 4, rank=20, min_distance=10.0)
    assert q < 0.01
    n_old = len(select_texture_points(img, mask, 60, 10.0, np.random.default_rng(1),
                                      reference_inset=4))
    n_new = len(select_texture_points(img, mask, 60, 10.0, np.random.default_rng(1),
                                      reference_inset=4, reference_rank=20))
    assert n_old <= 10 and n_new == 60


def test_noise_response_scales_with_the_noise_and_matches_a_fresh_draw():
    a, b = noise_response(5, 1.0), noise_response(5, 3.0)
    assert b == pytest.approx(9.0 * a, rel=1e-9)
    noise = np.random.default_rng(7).normal(0.0, 2.0, (300, 300)).astype(np.float32)
    frac = np.mean(cv2.cornerMinEigenVal(noise, 5) > noise_response(5, 2.0))
    assert 0.005 < frac < 0.02  # the 1 % tail, on another draw


def test_the_lowered_threshold_stays_above_the_noise():
    """Skin in a compressed video: a few real features on a nearly flat surface. The rank-th
    corner is then far under what one grey level of noise makes, and without a floor the
    candidates are the flat skin's (the real walker: docs/tracker.md, "Clothing")."""
    rng = np.random.default_rng(0)
    img = np.full((120, 160), 235.0)
    body = np.zeros(img.shape, np.uint8)
    cv2.rectangle(body, (10, 10), (150, 110), 1, -1)
    img[body > 0] = 120 + rng.normal(0, 0.3, img.shape)[body > 0]  # under a grey level
    for u, v in ((40, 40), (80, 60), (120, 80)):
        img[v:v + 5, u:u + 5] = 200.0
    mask = cv2.erode(body, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))).astype(bool)
    top = float(cv2.cornerMinEigenVal(img.astype(np.float32), 5)[mask].max())
    q0 = texture_quality_level(img, mask, 0.05, 5, 4, rank=20, min_distance=10.0)
    q1 = texture_quality_level(img, mask, 0.05, 5, 4, rank=20, min_distance=10.0,
                               noise_floor=1.0)
    assert q0 * top < noise_response(5, 1.0) <= q1 * top + 1e-9
    kw = dict(reference_inset=4, reference_rank=20)
    n0 = len(select_texture_points(img, mask, 60, 10.0, np.random.default_rng(1), **kw))
    n1 = len(select_texture_points(img, mask, 60, 10.0, np.random.default_rng(1), **kw,
                                   reference_noise_floor=1.0))
    assert n0 == 60 and n1 <= 12
    # a texture well above a grey level's noise is not floored
    img2 = np.full((120, 160), 235.0)
    img2[body > 0] = 60 + cv2.GaussianBlur(rng.normal(0, 12, img.shape), (0, 0), 0.7)[body > 0]
    for u, v in ((40, 40), (80, 60), (120, 80)):
        img2[v:v + 4, u:u + 4] = 250.0
    assert texture_quality_level(img2, mask, 0.05, 5, 4, rank=20, min_distance=10.0,
                                 noise_floor=1.0) == texture_quality_level(
        img2, mask, 0.05, 5, 4, rank=20, min_distance=10.0)


def test_jeans_are_tracked_on_the_near_leg(jeans):
    """Before the candidates' threshold followed the texture, the denim kept a handful of
    points and the near knee drifted 60 deg off by frame 39, reported tracked."""
    model = load_model(jeans / "model")
    camera = load_camera(jeans / "camera.json")
    init = read_init(jeans / "init.json", model.dof_names)
    truth = read_pose_csv(jeans / "truth.csv", model.dof_names)
    frames = [(k, cv2.imread(str(jeans / "frames" / f"{k:05d}.png"), 0))
              for k in range(N_FRAMES)]
    results = Tracker(model, camera, 60.0).run(frames, init.cam_T_model, init.dofs)
    tracked = np.array([r.status == "tracked" for r in results])
    # a frame whose shank shows two matches at 320x240 is honestly not tracked
    assert tracked.sum() >= 0.9 * N_FRAMES
    # texture points kept on the denim (before: median 3 matched per frame)
    assert np.median([r.n_points for r in results[1:]]) >= 6
    est = np.array([r.state.dofs for r in results])
    err = np.degrees(est - truth.dofs[:N_FRAMES])[tracked]
    knee, hip = model.dof_index("knee_flexion_r"), model.dof_index("hip_flexion_r")
    assert np.abs(err[:, knee]).max() < TOL["cyclist_tracked_knee_max_deg"]
    rmse = np.sqrt(np.mean(err ** 2, axis=0))
    assert rmse[knee] < TOL["cyclist_knee_flexion_deg"]
    assert rmse[hip] < TOL["cyclist_hip_flexion_deg"]


def _frame(jeans, k=10):
    """The jeans sequence's model, camera, a tracker with its near leg chosen, frame ``k``'s
    truth pose and DOFs, and the limbs matched there."""
    model = load_model(jeans / "model")
    camera = load_camera(jeans / "camera.json")
    truth = read_pose_csv(jeans / "truth.csv", model.dof_names)
    tr = Tracker(model, camera, 60.0)
    pose, q = truth.pose(k), truth.dofs[k]
    tr._choose_near_leg(pose, q)
    img = cv2.imread(str(jeans / "frames" / f"{k:05d}.png"), 0)
    return model, camera, tr, pose, q, tr.limb_matches(img, pose, q)


def test_a_frame_that_misses_the_shank_does_not_measure_the_knee(jeans):
    k = 10
    model, camera, tr, pose, q, limbs = _frame(jeans, k)
    kin = model.kinematics(pose, q)
    r = render(model, camera, pose, q, kinematics=kin)
    tr._last_rendering = r
    state = tr.config.operator_prior(pose, q)

    def verdict(edges):
        why: list[str] = []
        f = frame_factors(model, camera, (), edges, gtsam.symbol("x", k), gtsam.symbol("q", k),
                          tr.config.sigma_px, cam_T_model=pose, dofs=q)
        return tr._measures_required(k, f, (), state, why), why

    assert verdict(limbs)[0]
    upper = [m for m in limbs if m.part in ("pelvis", "thigh_r")]
    ok, why = verdict(upper)
    assert not ok and "knee_flexion_r" in why[-1]
    # one shank limb alone carries the knee: left out, nothing measures it
    one = upper + [next(m for m in limbs if m.part == "shank_r")]
    ok, why = verdict(one)
    assert not ok and "without one of them" in why[-1]


def test_a_frame_left_to_its_limbs_does_not_measure_the_knee(jeans):
    """The limbs are a segment's outline, blind (to first order) to its turn about its own
    axis: a knee measured by its limbs alone is measured only conditionally on the internal
    rotation and varus the outline lets trade with the flexion (jeans, seed 0, 640x480: the
    rotation slid 44 deg off over six frames on 9..1 points, then the flexion 12 deg on 1
    point and 18 limbs, reported tracked). Such a frame is measured, not tracked."""
    from monotrack.solve import PointMatch

    k = 10
    model, camera, tr, pose, q, limbs = _frame(jeans, k)
    r = render(model, camera, pose, q)
    state = tr.config.operator_prior(pose, q)
    rng = np.random.default_rng(0)

    def points_on(part, n):
        v, u = np.nonzero(cv2.erode((r.part_id == model.part_index(part)).astype(np.uint8),
                                    np.ones((5, 5), np.uint8)))
        pick = rng.choice(len(u), n, replace=False)
        return [PointMatch(part, r.points_model[v[j], u[j]], np.array([u[j], v[j]], float))
                for j in pick]

    def verdict(points):
        why: list[str] = []
        f = frame_factors(model, camera, points, limbs, gtsam.symbol("x", k),
                          gtsam.symbol("q", k), tr.config.sigma_px, cam_T_model=pose, dofs=q)
        return tr._measures_required(k, f, (), state, why, len(points)), why

    textured = points_on("thigh_r", 15) + points_on("shank_r", 15) + points_on("foot_r", 5)
    assert verdict(textured)[0]
    # the limbs alone measure the flexion (the check without texture points passes) ...
    why: list[str] = []
    f = frame_factors(model, camera, (), limbs, gtsam.symbol("x", k), gtsam.symbol("q", k),
                      tr.config.sigma_px, cam_T_model=pose, dofs=q)
    assert tr._measures_required(k, f, (), state, why)
    # ... but not without them: not tracked, with or without points on the thigh
    for points in ([], points_on("thigh_r", 15)):
        ok, why = verdict(points)
        assert not ok and "texture points measure knee_flexion_r" in why[-1]
