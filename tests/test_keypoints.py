"""Keypoint factors: analytic Jacobians against central differences on the manifold, recovery of
a pose from keypoints, the robust loss, the camera's projection Jacobian, bad input."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from conftest import CAMERA, CAMERA_DIST, TOL
from monotrack.camera import Camera
from monotrack.errors import InputError
from monotrack.solve import (
    KeypointMatch,
    keypoint_factors,
    keypoint_residuals_px,
    keypoint_sigma_px,
)
from monotrack.solve._scenario import leg_scenario_pose, perturb

X, Q, O = gtsam.symbol("x", 0), gtsam.symbol("q", 0), gtsam.symbol("o", 0)


def _matches(model, camera, pose, q, names=None, sigma=2.0, offset=None, rng=None, noise=0.0):
    """Keypoints at the exact projections of the model's landmarks (optionally offset, noisy)."""
    out = []
    for name, lm in model.landmarks.items():
        if names is not None and name not in names:
            continue
        p = np.asarray(lm.point, float) + (0 if offset is None else offset)
        pix, ok = camera.project(model.transform_points(lm.part, p[None], pose, q))
        assert ok[0]
        px = pix[0] + (rng.normal(0, noise, 2) if noise else 0)
        out.append(KeypointMatch(name, lm.part, np.asarray(lm.point, float), px, sigma))
    return out


def _values(pose, q, offset=None):
    v = gtsam.Values()
    v.insert(X, pose)
    v.insert(Q, q)
    if offset is not None:
        v.insert(O, offset)
    return v


def _factor_central_differences(f, pose, q, off=None, h=1e-6):
    """A factor's Jacobian by central differences on the manifold: the pose retracted by
    ``±h e_i``, the DOFs (then the offset vector, if any) moved by ``±h``."""
    n = 6 + len(q) + (0 if off is None else 3)
    cols = []
    for i in range(n):
        d = np.zeros(n)
        d[i] = h
        es = [f.unwhitenedError(_values(pose.retract(s_ * d[:6]), q + s_ * d[6:6 + len(q)],
                                        None if off is None else off + s_ * d[6 + len(q):]))
              for s_ in (1, -1)]
        cols.append((es[0] - es[1]) / (2 * h))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("camera", [CAMERA, CAMERA_DIST], ids=["pinhole", "distorted"])
def test_camera_projection_jacobian_matches_central_differences(camera, rng):
    P = np.column_stack([rng.uniform(-0.4, 0.4, (20, 2)), rng.uniform(1.5, 3.0, 20)])
    pix, valid, J = camera.project_jacobian(P)
    assert valid.all()
    np.testing.assert_allclose(pix, camera.project(P)[0], rtol=0, atol=1e-12)
    h = 1e-6
    for i in range(3):
        d = np.zeros(3)
        d[i] = h
        Jn = (camera.project(P + d)[0] - camera.project(P - d)[0]) / (2 * h)
        np.testing.assert_allclose(J[:, :, i], Jn, rtol=0, atol=TOL["jacobian_abs"] * 1e3)


def test_camera_projection_jacobian_is_zero_behind_the_camera():
    _, valid, J = CAMERA.project_jacobian([[0.0, 0.0, -1.0], [0.1, 0.0, 2.0]])
    assert valid.tolist() == [False, True]
    assert not J[0].any() and J[1].any()


@pytest.mark.parametrize("camera", [CAMERA, CAMERA_DIST], ids=["pinhole", "distorted"])
@pytest.mark.parametrize("with_offset", [False, True])
@pytest.mark.parametrize("loss", [None, "huber", "cauchy", "tukey"])
def test_keypoint_jacobians_match_central_differences_on_the_manifold(leg_model, camera,
                                                                      with_offset, loss, rng):
    """Also with the robust losses, on residuals both inside and beyond their thresholds."""
    truth_pose, truth_q = leg_scenario_pose(), np.array([0.7, 0.1, -0.05])
    ms = _matches(leg_model, camera, truth_pose, truth_q, rng=rng, noise=3.0)
    pose, q = perturb(truth_pose, truth_q, rng, rot=0.05, trans=0.03, dof=0.1)
    off = np.array([0.01, -0.02, 0.015]) if with_offset else None
    keys = {m.name: O for m in ms[:3]} if with_offset else None
    (f,) = keypoint_factors(leg_model, camera, ms, X, Q, loss=loss, offset_keys=keys)
    values = _values(pose, q, off)
    e0 = f.unwhitenedError(values)
    assert e0.shape == (2 * len(ms),)
    if loss is not None:  # some keypoints beyond the threshold, some inside
        r = np.linalg.norm(keypoint_residuals_px(leg_model, camera, ms, pose, q), axis=1) / 2.0
        assert (r > 2.5).any()
    A, b = f.linearize(values).jacobian()
    Hn = _factor_central_differences(f, pose, q, off)
    np.testing.assert_allclose(A, Hn, rtol=0, atol=TOL["jacobian_abs"] * np.abs(Hn).max())
    np.testing.assert_allclose(-b, e0, rtol=0, atol=1e-9)


def test_robust_error_is_the_loss_keypoint_by_keypoint(leg_model):
    """0.5 |e'|² of each keypoint equals GTSAM's own mEstimator loss of its whitened norm."""
    pose, q = leg_scenario_pose(), np.array([0.5, 0.0, 0.0])
    ms = _matches(leg_model, CAMERA, pose, q, sigma=2.0)
    shifts = np.array([[0.5, 0.2], [6.0, -3.0], [40.0, 10.0], [-1.0, 0.0], [0.0, 9.0]])
    ms = [KeypointMatch(m.name, m.part, m.point_model, m.pixel + shifts[i % 5], m.sigma_px)
          for i, m in enumerate(ms)]
    from monotrack.solve import KEYPOINT_LOSSES

    for loss, (est, k) in KEYPOINT_LOSSES.items():
        (f,) = keypoint_factors(leg_model, CAMERA, ms, X, Q, loss=loss)
        e = f.unwhitenedError(_values(pose, q)).reshape(-1, 2)
        r = np.linalg.norm(keypoint_residuals_px(leg_model, CAMERA, ms, pose, q), axis=1) / 2.0
        m = est.Create(k)
        np.testing.assert_allclose(0.5 * np.sum(e ** 2, axis=1), [m.loss(x) for x in r],
                                   rtol=1e-9, atol=1e-12)


def test_keypoint_error_is_the_reprojection_error_over_sigma(leg_model):
    pose, q = leg_scenario_pose(), np.array([0.5, 0.0, 0.0])
    ms = _matches(leg_model, CAMERA, pose, q, sigma=4.0)
    shifted = [KeypointMatch(m.name, m.part, m.point_model, m.pixel + [8.0, -4.0], m.sigma_px)
               for m in ms]
    (f,) = keypoint_factors(leg_model, CAMERA, shifted, X, Q, loss=None)
    np.testing.assert_allclose(f.unwhitenedError(_values(pose, q)).reshape(-1, 2),
                               np.tile([-2.0, 1.0], (len(ms), 1)), atol=1e-9)
    r = keypoint_residuals_px(leg_model, CAMERA, shifted, pose, q)
    np.testing.assert_allclose(r, np.tile([-8.0, 4.0], (len(ms), 1)), atol=1e-9)


def _solve(model, camera, matches, pose0, q0, prior_sigma=None, offset_keys=None):
    graph = gtsam.NonlinearFactorGraph()
    for f in keypoint_factors(model, camera, matches, X, Q, offset_keys=offset_keys):
        graph.push_back(f)
    if prior_sigma is not None:
        graph.push_back(gtsam.PriorFactorVector(Q, q0, gtsam.noiseModel.Isotropic.Sigma(
            len(q0), prior_sigma)))
    v = _values(pose0, q0)
    return gtsam.LevenbergMarquardtOptimizer(graph, v).optimize()


def _landmark_model(leg_model, n=12, seed=3):
    """The leg with many extra landmarks on its surface (enough keypoints to fix 9 unknowns)."""
    from monotrack.model import ArticulatedModel, Landmark

    rng = np.random.default_rng(seed)
    lms = dict(leg_model.landmarks)
    for i in range(n):
        part = leg_model.part_names[i % 2]
        V = np.asarray(leg_model.parts[part].mesh.vertices)
        lms[f"s{i}"] = Landmark(f"s{i}", part, V[rng.integers(len(V))])
    return ArticulatedModel(leg_model.name, list(leg_model.parts.values()), leg_model.dofs,
                            list(lms.values()))


def test_keypoints_alone_recover_the_pose(leg_model, rng):
    model = _landmark_model(leg_model)
    truth_pose, truth_q = leg_scenario_pose(), np.array([0.9, 0.05, -0.03])
    ms = _matches(model, CAMERA, truth_pose, truth_q)
    pose0, q0 = perturb(truth_pose, truth_q, rng, rot=0.05, trans=0.03, dof=0.1)
    r = _solve(model, CAMERA, ms, pose0, q0)
    assert np.abs(r.atPose3(X).localCoordinates(truth_pose)).max() < TOL["solve_noise_free_abs"]
    assert np.abs(r.atVector(Q) - truth_q).max() < TOL["solve_noise_free_abs"]


def test_robust_loss_ignores_one_wrong_keypoint(leg_model, rng):
    model = _landmark_model(leg_model)
    truth_pose, truth_q = leg_scenario_pose(), np.array([0.9, 0.05, -0.03])
    ms = _matches(model, CAMERA, truth_pose, truth_q, sigma=2.0)
    bad = ms[2]
    ms[2] = KeypointMatch(bad.name, bad.part, bad.point_model, bad.pixel + [120.0, 60.0],
                          bad.sigma_px)
    pose0, q0 = perturb(truth_pose, truth_q, rng, rot=0.02, trans=0.01, dof=0.05)

    def err(loss):
        graph = gtsam.NonlinearFactorGraph()
        for f in keypoint_factors(model, CAMERA, ms, X, Q, loss=loss):
            graph.push_back(f)
        r = gtsam.LevenbergMarquardtOptimizer(graph, _values(pose0, q0)).optimize()
        return np.linalg.norm(r.atPose3(X).translation() - truth_pose.translation())

    assert err("cauchy") < 0.2 * err(None)
    assert err("cauchy") < 0.01


def test_offset_variable_absorbs_a_detector_bias(leg_model, rng):
    """A constant landmark offset seen in many poses is estimated as the shared unknown."""
    model = _landmark_model(leg_model)
    off = np.array([0.0, 0.0, 0.03])      # the detector's "knee" 3 cm above the joint centre
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    for k in range(6):
        pose = leg_scenario_pose()
        q = np.array([0.3 + 0.25 * k, 0.0, 0.0])
        ms = _matches(model, CAMERA, pose, q)
        ms = [m for m in ms if m.name != "knee_center"] + _matches(
            model, CAMERA, pose, q, names={"knee_center"}, offset=off)
        xk, qk = gtsam.symbol("x", k), gtsam.symbol("q", k)
        for f in keypoint_factors(model, CAMERA, ms, xk, qk, loss=None,
                                  offset_keys={"knee_center": O}):
            graph.push_back(f)
        p0, q0 = perturb(pose, q, rng, rot=0.01, trans=0.01, dof=0.02)
        values.insert(xk, p0)
        values.insert(qk, q0)
    values.insert(O, np.zeros(3))
    r = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()
    np.testing.assert_allclose(r.atVector(O), off, atol=1e-6)


def test_landmark_behind_the_camera_gives_a_capped_error(leg_model):
    pose = gtsam.Pose3(gtsam.Rot3(), np.array([0.0, 0.0, -0.3]))  # hip behind the camera
    m = KeypointMatch("hip_center", "thigh", np.zeros(3), np.array([320.0, 240.0]), 2.0)
    (f,) = keypoint_factors(leg_model, CAMERA, [m], X, Q, loss=None)
    e = f.unwhitenedError(_values(pose, np.zeros(3)))
    assert np.all(np.isfinite(e)) and np.all(e >= 100)
    (f,) = keypoint_factors(leg_model, CAMERA, [m], X, Q)  # robust: capped, still large
    e = f.unwhitenedError(_values(pose, np.zeros(3)))
    assert np.all(np.isfinite(e)) and np.all(e >= 10)
    assert np.isnan(keypoint_residuals_px(leg_model, CAMERA, [m], pose, np.zeros(3))).all()


def test_sigma_from_confidence():
    s = keypoint_sigma_px([1.0, 0.5, 0.2, np.nan, 0.0], 3.0, 0.3)
    np.testing.assert_allclose(s[:2], [3.0, 6.0])
    assert np.isinf(s[2:]).all()


@pytest.mark.parametrize("change, field", [
    (dict(part="foot"), r"keypoint_matches\[0\]\.part"),
    (dict(pixel=np.array([np.nan, 1.0])), r"keypoint_matches\[0\]\.pixel"),
    (dict(point_model=np.zeros(2)), r"keypoint_matches\[0\]\.point_model"),
    (dict(sigma_px=0.0), r"keypoint_matches\[0\]\.sigma_px"),
    (dict(sigma_px=float("inf")), r"keypoint_matches\[0\]\.sigma_px"),
])
def test_bad_keypoints_name_the_field(leg_model, change, field):
    base = dict(name="knee_center", part="shank", point_model=np.zeros(3),
                pixel=np.array([1.0, 2.0]), sigma_px=2.0)
    with pytest.raises(InputError, match=field):
        keypoint_factors(leg_model, CAMERA, [KeypointMatch(**{**base, **change})])


def test_bad_loss_and_threshold(leg_model):
    m = KeypointMatch("knee_center", "shank", np.zeros(3), np.array([1.0, 2.0]), 2.0)
    with pytest.raises(InputError, match="loss"):
        keypoint_factors(leg_model, CAMERA, [m], loss="l1")
    with pytest.raises(InputError, match="threshold"):
        keypoint_factors(leg_model, CAMERA, [m], threshold=-1.0)


# ------------------------------------------------------------------------------ segment tilts
def _tilts(model, pose, q, sigma=0.25, shift=0.0):
    """The exact tilts of hip->knee and knee->ankle at a pose (+ shift), computed by hand."""
    from monotrack.solve import SegmentTilt

    out = []
    for a, b in (("hip_center", "knee_center"), ("knee_center", "ankle_center")):
        la, lb = model.landmarks[a], model.landmarks[b]
        A = model.transform_points(la.part, np.asarray(la.point, float)[None], pose, q)[0]
        B = model.transform_points(lb.part, np.asarray(lb.point, float)[None], pose, q)[0]
        d = B - A
        t = float(d[2] / np.linalg.norm(d))
        out.append(SegmentTilt(a, la.part, np.asarray(la.point, float), b, lb.part,
                               np.asarray(lb.point, float), float(np.clip(t + shift, -1, 1)),
                               sigma))
    return out


@pytest.mark.parametrize("loss", [None, "huber", "cauchy", "tukey"])
def test_tilt_jacobians_match_central_differences_on_the_manifold(leg_model, loss, rng):
    """Residuals inside and beyond the loss thresholds (targets shifted by 0.05 and 0.9)."""
    from monotrack.solve import segment_tilt_factors, segment_tilts

    truth_pose, truth_q = leg_scenario_pose(), np.array([0.7, 0.1, -0.05])
    tilts = _tilts(leg_model, truth_pose, truth_q, sigma=0.1)
    np.testing.assert_allclose(segment_tilts(leg_model, tilts, truth_pose, truth_q),
                               [t.tilt for t in tilts], atol=1e-12)
    tilts = [type(t)(**{**t.__dict__, "tilt": float(np.clip(t.tilt + s, -1, 1))})
             for t, s in zip(tilts, (0.05, -0.9))]
    pose, q = perturb(truth_pose, truth_q, rng, rot=0.05, trans=0.03, dof=0.1)
    (f,) = segment_tilt_factors(leg_model, tilts, X, Q, loss=loss)
    values = _values(pose, q)
    e0 = f.unwhitenedError(values)
    assert e0.shape == (2,)
    if loss is not None:
        assert np.abs(e0).max() > 1.0 and np.abs(e0).min() < 2.0
    A, b = f.linearize(values).jacobian()
    Hn = _factor_central_differences(f, pose, q)
    np.testing.assert_allclose(A, Hn, rtol=0, atol=TOL["jacobian_abs"] * np.abs(Hn).max())
    np.testing.assert_allclose(-b, e0, rtol=0, atol=1e-9)
    if loss is not None:  # 0.5 e'² is GTSAM's own loss of the whitened tilt error
        from monotrack.solve import KEYPOINT_LOSSES

        est, k = KEYPOINT_LOSSES[loss]
        r = np.abs(segment_tilts(leg_model, tilts, pose, q) - [t.tilt for t in tilts]) / 0.1
        np.testing.assert_allclose(0.5 * e0 ** 2, [est.Create(k).loss(x) for x in r],
                                   rtol=1e-9, atol=1e-12)


def test_tilts_pick_the_mirror_twin_that_keypoints_cannot(leg_model):
    """Far away and zoomed in (a phone across a room is nearly affine), a segment and its
    front/back mirror twin project alike: from a start turned the other way the keypoints
    alone settle on a pose that fits them to a fraction of a pixel with a segment turned the
    wrong way; with the detector's tilts the same solve returns the truth."""
    from monotrack.solve import segment_tilt_factors, segment_tilts

    camera = Camera(1920, 1080, 6000.0, 6000.0, 960.0, 540.0)
    base = gtsam.Pose3(leg_scenario_pose().rotation(), np.array([0.05, -0.4, 12.0]))
    q = np.array([0.6, 0.0, 0.0])
    hip = leg_model.landmarks["hip_center"]
    H = leg_model.transform_points(hip.part, np.asarray(hip.point, float)[None], base, q)[0]

    def turned(angle):  # the whole leg turned about the camera's x axis through the hip
        R = gtsam.Rot3.Rx(angle)
        return gtsam.Pose3(R.compose(base.rotation()), R.rotate(base.translation() - H) + H)

    truth = turned(np.radians(30.0))
    ms = _matches(leg_model, camera, truth, q, sigma=2.0)
    tilts = _tilts(leg_model, truth, q, sigma=0.25)
    t_true = segment_tilts(leg_model, tilts, truth, q)
    assert (t_true > 0.3).all()
    kp = keypoint_factors(leg_model, camera, ms, X, Q)
    tf = segment_tilt_factors(leg_model, tilts, X, Q)
    prior = gtsam.PriorFactorVector(Q, q, gtsam.noiseModel.Isotropic.Sigma(3, 0.3))
    found = []
    for start in (turned(np.radians(-30.0)), base):   # two starts, as init_from_keypoints
        graph = gtsam.NonlinearFactorGraph()
        for f in kp + [prior]:
            graph.push_back(f)
        r = gtsam.LevenbergMarquardtOptimizer(graph, _values(start, q)).optimize()
        found.append(r)
        rms = np.sqrt(np.mean(keypoint_residuals_px(leg_model, camera, ms, r.atPose3(X),
                                                    r.atVector(Q)) ** 2))
        assert rms < 1.0                                # both fit the keypoints
    t = [segment_tilts(leg_model, tilts, r.atPose3(X), r.atVector(Q)) for r in found]
    assert (np.sign(t[0]) != np.sign(t_true)).any()     # the first is a twin
    np.testing.assert_allclose(t[1], t_true, atol=0.02)  # the second the truth
    kp_err = [kp[0].error(r) for r in found]
    tilt_err = [tf[0].error(r) for r in found]
    assert abs(kp_err[0] - kp_err[1]) < 0.5             # the keypoints cannot tell them apart
    assert tilt_err[0] > 5.0 > 0.01 > tilt_err[1]       # the tilts can


@pytest.mark.parametrize("change, field", [
    ({"tilt": 1.5}, "tilt"), ({"tilt": float("nan")}, "tilt"), ({"sigma": 0.0}, "sigma"),
    ({"part_b": "arm"}, "part_b"), ({"point_a": np.array([0.0, np.inf, 0.0])}, "point_a")])
def test_bad_tilts_name_the_field(leg_model, change, field):
    from monotrack.solve import segment_tilt_factors

    t = _tilts(leg_model, leg_scenario_pose(), np.zeros(3))[0]
    bad = type(t)(**{**t.__dict__, **change})
    with pytest.raises(InputError, match=rf"tilts\[0\]\.{field}"):
        segment_tilt_factors(leg_model, [bad], X, Q)


def test_tilt_from_world():
    from monotrack.solve import tilt_from_world

    assert tilt_from_world([0, 0, 0], [0, 0.3, 0.4]) == pytest.approx(0.8)
    assert np.isnan(tilt_from_world([1, 1, 1], [1, 1, 1]))


@pytest.mark.parametrize("loss", [None, "huber", "tukey"])
@pytest.mark.parametrize("with_offset", [False, True])
def test_keypoints_and_tilts_in_one_factor_equal_the_two_factors(leg_model, loss, with_offset,
                                                                 rng):
    """The tracker puts a frame's tilts in its keypoint factor (one forward kinematics): the
    rows are the keypoint factor's then the tilt factor's, and the Jacobian is the central
    differences' on the manifold."""
    from monotrack.solve import segment_tilt_factors

    truth_pose, truth_q = leg_scenario_pose(), np.array([0.7, 0.1, -0.05])
    ms = _matches(leg_model, CAMERA_DIST, truth_pose, truth_q, rng=rng, noise=3.0)
    tilts = _tilts(leg_model, truth_pose, truth_q, sigma=0.1, shift=0.3)
    pose, q = perturb(truth_pose, truth_q, rng, rot=0.05, trans=0.03, dof=0.1)
    off = np.array([0.01, -0.02, 0.015]) if with_offset else None
    keys = {m.name: O for m in ms[:2]} if with_offset else None
    (both,) = keypoint_factors(leg_model, CAMERA_DIST, ms, X, Q, loss=loss, offset_keys=keys,
                               tilts=tilts)
    (kp,) = keypoint_factors(leg_model, CAMERA_DIST, ms, X, Q, loss=loss, offset_keys=keys)
    (tf,) = segment_tilt_factors(leg_model, tilts, X, Q, loss=loss)
    v = _values(pose, q, off)
    np.testing.assert_allclose(both.unwhitenedError(v),
                               np.r_[kp.unwhitenedError(v), tf.unwhitenedError(v)], atol=1e-12)
    A, b = both.linearize(v).jacobian()
    Hn = _factor_central_differences(both, pose, q, off)
    np.testing.assert_allclose(A, Hn, rtol=0, atol=TOL["jacobian_abs"] * np.abs(Hn).max())
    # tilts alone (no keypoint above its confidence) still make a factor
    (only,) = keypoint_factors(leg_model, CAMERA_DIST, [], X, Q, loss=loss, tilts=tilts)
    np.testing.assert_allclose(only.unwhitenedError(v), tf.unwhitenedError(v), atol=1e-12)


def test_the_tilt_is_measured_along_the_optical_axis(leg_model):
    """A segment's tilt is its component along the optical axis, in the camera frame, where
    the detector's 3D keypoints are taken (MediaPipe's world axes are the camera's): the same
    wherever the leg is in the image, equal to ``tilt_from_world`` of its camera-frame ends
    (also far off-axis, where the tilt along the viewing ray would differ)."""
    from monotrack.solve import segment_tilts, tilt_from_world

    q = np.array([0.6, 0.0, 0.0])
    base = leg_scenario_pose()
    for shift in ([0.0, 0.0, 0.0], [1.2, -0.6, 0.0]):   # centred, then far off-axis
        pose = gtsam.Pose3(base.rotation(), base.translation() + np.array(shift))
        tilts = _tilts(leg_model, pose, q)
        t = segment_tilts(leg_model, tilts, pose, q)
        for ti, tm in zip(tilts, t):
            A = leg_model.transform_points(ti.part_a, ti.point_a[None], pose, q)[0]
            B = leg_model.transform_points(ti.part_b, ti.point_b[None], pose, q)[0]
            assert tilt_from_world(A, B) == pytest.approx(tm, abs=1e-12)
            m = (A + B) / 2
            ray = float((B - A) @ m / (np.linalg.norm(B - A) * np.linalg.norm(m)))
        if shift[0]:
            assert abs(ray - t[-1]) > 0.05    # the viewing-ray tilt is another quantity there
