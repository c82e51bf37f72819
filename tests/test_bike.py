"""The bicycle as a measurement (issue 16): crank and saddle factors (analytic Jacobians against
central differences on the manifold), the closed-form circle fit, the metric scale, the
sequence-static keys of a batch smoothing, the crank angle and cadence, bad input."""

from __future__ import annotations

import json
import math

import gtsam
import numpy as np
import pytest

from conftest import TOL
from monotrack.bike import (
    BOTTOM_BRACKET,
    CRANK_FRAME,
    CRANK_RADIUS,
    LEFT_PLANE,
    SADDLE,
    crank_factor,
    crank_residuals,
    fit_crank_circle,
    metric_scale,
    pedal_points_cam,
    saddle_factor,
)
from monotrack.datasets import data_dir
from monotrack.errors import InputError
from monotrack.model import load_model

X, Q = gtsam.symbol("x", 0), gtsam.symbol("q", 0)


@pytest.fixture(scope="module")
def body():
    return load_model(data_dir() / "models" / "lower_body")


def _pose(rng):
    return gtsam.Pose3(gtsam.Rot3.Expmap(np.array([1.5, 0.2, 0.3]) + rng.normal(0, 0.05, 3)),
                       np.array([-0.2, -0.4, 2.6]) + rng.normal(0, 0.02, 3))


def _dofs(model, rng):
    lo, hi = model.widened_limits()
    q = np.clip(np.zeros(model.n_dofs) + rng.normal(0, 0.1, model.n_dofs), lo, hi)
    q[model.dof_index("hip_flexion_r")] = 1.2
    q[model.dof_index("knee_flexion_r")] = 1.3
    return q


def _crank_values(pose, q, B, R, r, w):
    v = gtsam.Values()
    v.insert(X, pose)
    v.insert(Q, q)
    v.insert(BOTTOM_BRACKET, B)
    v.insert(CRANK_FRAME, R)
    v.insert(CRANK_RADIUS, np.array([r]))
    v.insert(LEFT_PLANE, np.array([w]))
    return v


def _numerical_jacobian(f, values: gtsam.Values, h=1e-6) -> np.ndarray:
    """Central differences on the manifold: each key retracted by ±h along each of its local
    coordinates (``Values.retract``), columns in the factor's key order."""
    zero = values.zeroVectors()
    cols = []
    for key in f.keys():
        for i in range(zero.at(key).size):
            e = []
            for s_ in (1.0, -1.0):
                vv = gtsam.VectorValues()
                for k2 in f.keys():
                    d = np.zeros(zero.at(k2).size)
                    if k2 == key:
                        d[i] = s_ * h
                    vv.insert(k2, d)
                e.append(f.unwhitenedError(values.retract(vv)))
            cols.append((e[0] - e[1]) / (2 * h))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("sides", [("right",), ("left",), ("right", "left")],
                         ids=["right", "left", "both"])
def test_crank_jacobians_match_central_differences_on_the_manifold(body, sides, rng):
    pose, q = _pose(rng), _dofs(body, rng)
    P = pedal_points_cam(body, [pose], q[None], sides[0])[0]
    # a crank frame and centre near the pedal, not at it: every residual non-zero
    R = gtsam.Rot3.Expmap(np.array([0.1, -0.2, 0.05]))
    B = P + np.array([0.05, 0.12, 0.03])
    f = crank_factor(body, X, Q, sides, sigma=0.004)
    keys = list(f.keys())
    values = _crank_values(pose, q, B, R, 0.17, 0.21)
    if len(sides) < 2:  # no left-plane key
        assert LEFT_PLANE not in keys
    e0 = f.unwhitenedError(values)
    assert e0.shape == (2 * len(sides) + (2 if len(sides) == 2 else 0),)
    assert np.all(np.abs(e0) > 1e-4)
    A, b = f.linearize(values).jacobian()
    Hn = _numerical_jacobian(f, values)
    np.testing.assert_allclose(A, Hn, rtol=0, atol=TOL["jacobian_abs"] * np.abs(Hn).max())
    np.testing.assert_allclose(-b, e0, rtol=0, atol=1e-9)


def test_crank_residuals_are_zero_on_the_circle_and_measure_the_offsets(body, rng):
    pose, q = _pose(rng), _dofs(body, rng)
    P = pedal_points_cam(body, [pose], q[None], "right")[0]
    R = gtsam.Rot3.Expmap(np.array([0.3, 0.1, -0.2])).matrix()
    # a centre 0.17 m from P in the crank plane: on the circle, in the plane
    B = P - R @ np.array([0.17 * math.cos(0.7), 0.17 * math.sin(0.7), 0.0])
    np.testing.assert_allclose(crank_residuals(body, pose, q, B, R, 0.17), [0, 0], atol=1e-12)
    # moved along the axis by 1 cm and out by 2 cm: the rows say so
    e = crank_residuals(body, pose, q, B - 0.01 * R[:, 2], R, 0.15)
    np.testing.assert_allclose(e, [0.01, 0.02], atol=1e-12)


def test_saddle_jacobians_match_central_differences_on_the_manifold(body, rng):
    pose = _pose(rng)
    f = saddle_factor(body, X, sigma=0.015)
    v = gtsam.Values()
    v.insert(X, pose)
    v.insert(SADDLE, np.asarray(pose.translation()) + np.array([0.01, -0.02, 0.03]))
    e0 = f.unwhitenedError(v)
    np.testing.assert_allclose(e0 * 0.015, [-0.01, 0.02, -0.03], atol=1e-12)  # whitened
    A, _ = f.linearize(v).jacobian()
    Hn = _numerical_jacobian(f, v)
    np.testing.assert_allclose(A, Hn, rtol=0, atol=TOL["jacobian_abs"] * np.abs(Hn).max())


def test_saddle_needs_a_pelvis_root(leg_model):
    with pytest.raises(InputError, match="pelvis") as exc:
        saddle_factor(leg_model, X)
    assert exc.value.field == "root"


def test_crank_needs_the_pedal_spindle_landmark(leg_model):
    with pytest.raises(InputError, match="pedal_spindle_r") as exc:
        crank_factor(leg_model, X, Q)
    assert exc.value.field == "landmarks"


@pytest.mark.parametrize("bad", [0.0, -0.003, float("nan"), "x"])
def test_crank_sigma_must_be_positive(body, bad):
    with pytest.raises(InputError) as exc:
        crank_factor(body, X, Q, sigma=bad)
    assert exc.value.field == "pedal_sigma"


# ------------------------------------------------------------------------------ the fit
def _circle(rng, n, B, R, r, z=0.0, phase=0.0, noise=0.0):
    a = phase + np.sort(rng.uniform(0, 2 * np.pi, n))
    local = np.column_stack([r * np.cos(a), r * np.sin(a), np.full(n, z)])
    return B + local @ R.T + rng.normal(0, noise, (n, 3)), a


@pytest.mark.parametrize("noise", [0.0, 0.002])
def test_circle_fit_recovers_an_exact_and_a_noisy_circle(rng, noise):
    R = gtsam.Rot3.Expmap(np.array([0.2, -0.3, 0.1])).matrix()
    B = np.array([0.05, 0.38, 2.4])
    P, _ = _circle(rng, 400, B, R, 0.1725, noise=noise)
    fit = fit_crank_circle(P)
    tol = 1e-9 if noise == 0 else 4 * noise / math.sqrt(400) * 3
    assert abs(fit.radius - 0.1725) < max(tol, 1e-9)
    np.testing.assert_allclose(fit.bottom_bracket, B, atol=max(tol, 1e-9))
    axis = R[:, 2] * np.sign(R[2, 2])
    assert np.degrees(np.arccos(min(1.0, abs(fit.axis @ axis)))) < (1e-6 if noise == 0 else 0.5)
    assert fit.axis[2] > 0
    np.testing.assert_allclose(fit.cam_R_crank.T @ fit.cam_R_crank, np.eye(3), atol=1e-12)
    assert fit.rms < (1e-9 if noise == 0 else 2 * noise)


def test_circle_fit_of_two_opposed_pedals_in_parallel_planes(rng):
    R = gtsam.Rot3.Expmap(np.array([1.4, 0.1, 0.2])).matrix()
    B = np.array([0.0, 0.3, 2.5])
    right, a = _circle(rng, 200, B, R, 0.17, noise=0.001)
    left = B + np.column_stack([0.17 * np.cos(a + np.pi), 0.17 * np.sin(a + np.pi),
                                np.full(a.size, 0.2)]) @ R.T + rng.normal(0, 0.001, (a.size, 3))
    fit = fit_crank_circle({"right": right, "left": left})
    assert abs(fit.radius - 0.17) < 5e-4
    np.testing.assert_allclose(fit.bottom_bracket, B, atol=2e-3)
    # the plane offset along the fitted axis (its sign follows the axis's)
    assert abs(abs(fit.left_plane) - 0.2) < 1e-3


def test_circle_fit_refuses_a_line_and_too_few_points():
    with pytest.raises(InputError) as exc:
        fit_crank_circle(np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 1.0], [0.2, 0.0, 1.0],
                                   [0.3, 0.0, 1.0], [0.4, 0.0, 1.0]]))
    assert exc.value.field == "points"
    with pytest.raises(InputError):
        fit_crank_circle(np.zeros((3, 3)))


def test_metric_scale_and_its_sigma():
    s, ss = metric_scale(0.16, 0.0016, 0.1725, 0.0025)
    assert s == pytest.approx(0.1725 / 0.16)
    assert ss == pytest.approx(s * math.hypot(0.0025 / 0.1725, 0.01))
    with pytest.raises(InputError) as exc:
        metric_scale(0.16, 0.001, -0.003, 0.0025)
    assert exc.value.field == "crank_length"


# ------------------------------------------------------------------ the batch with the bicycle
#: cam_T_world of the synthetic side view (optical axis along the crank axis +Y, image up +Z)
SIDE_CAM_T_WORLD = np.array([[1.0, 0.0, 0.0, 0.06], [0.0, 0.0, -1.0, 0.42],
                             [0.0, 1.0, 0.0, 2.6], [0.0, 0.0, 0.0, 1.0]])


def _pedalling(body, scale: float):
    """40 frames (60 fps, 84 rpm rising: 0.9 turn) of the lower body times ``scale`` (the subject)
    pedalling the synthetic bike (crank 172.5 mm): its ``cam_T_model`` (camera frame, metres),
    DOFs, crank angle, cadence and the crank length."""
    from monotrack.bike._smooth import scale_model
    from monotrack.synth._cyclist import CadenceProfile, CyclistScene

    subject = body if scale == 1.0 else scale_model(body, scale)
    scene = CyclistScene(subject, CadenceProfile((0.0, 3.0), (84.0, 96.0), 10.0))
    t = np.arange(40) / 60.0
    wTm, q = scene.poses(t)
    cTm = np.array([SIDE_CAM_T_WORLD @ T for T in wTm])
    return cTm, q, scene.crank_angle(t), scene.cadence.rpm(t), scene.bike.crank_length


@pytest.fixture(scope="module")
def pedalling(body):
    return _pedalling(body, 1.0)


@pytest.fixture(scope="module")
def pedalling_big(body):
    return _pedalling(body, 1.06)


def _noisy_batch(body, cTm, q, scale, rng, crank: bool, saddle: bool = False,
                 pedal_sigma: float = 0.005):
    """A batch estimator of the frames of a subject ``scale`` times the model, in the tracking
    frame (what the images give the model: the subject's world / scale, so the model at the
    translations / scale with the same DOFs), each frame measured by noisy priors on its pose
    and DOFs."""
    from monotrack.bike._smooth import CrankConfig, add_bike_factors
    from monotrack.solve.motion import Q as Qk
    from monotrack.solve.motion import X as Xk
    from monotrack.track import SequenceEstimator

    k = body.n_dofs
    est = SequenceEstimator(k, 1 / 60.0, np.r_[np.full(3, 20.0), np.full(3, 2.0), np.full(k, 30.0)],
                            mode="batch")
    pose_noise = gtsam.noiseModel.Diagonal.Sigmas(np.r_[np.full(3, 0.003), np.full(3, 0.004)])
    dof_noise = gtsam.noiseModel.Isotropic.Sigma(k, 0.004)
    truth, guesses = [], []
    for f in range(len(q)):
        T = cTm[f].copy()
        T[:3, 3] /= scale
        pose = gtsam.Pose3(T)
        truth.append(pose)
        meas = pose.retract(np.r_[rng.normal(0, 0.003, 3), rng.normal(0, 0.004, 3)])
        qm = q[f] + rng.normal(0, 0.004, k)
        factors = [gtsam.PriorFactorPose3(Xk(f), meas, pose_noise),
                   gtsam.PriorFactorVector(Qk(f), qm, dof_noise)]
        est.add_frame(f, factors, initial_guess=(meas, qm))
        guesses.append((meas, qm))
    cfg = CrankConfig(crank_length=0.1725, saddle=saddle, pedal_sigma=pedal_sigma)
    if crank:
        add_bike_factors(est, body, list(range(len(q))), [g[0] for g in guesses],
                         [g[1] for g in guesses], cfg, ("right",))
    return est, truth, cfg


def test_batch_with_the_crank_recovers_the_scale_of_a_bigger_subject(body, pedalling_big, rng):
    """A subject 6 % bigger than the model seen as the model 6 % nearer: the crank circle's
    radius in the tracking frame is L / 1.06, and s = L / r recovers 1.06 (its sigma honest)."""
    from monotrack.bike._smooth import bike_solution

    cTm, q, _, _, L = pedalling_big
    assert L == pytest.approx(0.1725)
    est, truth, cfg = _noisy_batch(body, cTm, q, 1.06, rng, crank=True, saddle=True)
    est.finalize()
    sol = bike_solution(est, cfg, ("right",))
    assert sol.radius == pytest.approx(0.1725 / 1.06, abs=3 * sol.radius_sigma + 2e-4)
    assert sol.scale == pytest.approx(1.06, abs=3 * sol.scale_sigma)
    assert sol.scale_sigma < 0.03   # the crank length's own 2.5 mm: 1.4 %
    # the bottom bracket: the world origin, in the tracking frame
    B_true = SIDE_CAM_T_WORLD[:3, 3] / 1.06 + SIDE_CAM_T_WORLD[:3, :3] @ [0, -0.105, 0] / 1.06
    np.testing.assert_allclose(sol.bottom_bracket, B_true, atol=0.004)
    assert abs(sol.cam_R_crank[:, 2] @ [0.0, 0.0, 1.0]) > math.cos(math.radians(1.0))


def test_the_crank_makes_the_pedal_path_a_circle(body, pedalling, rng):
    """The same noisy frames with and without the crank: the smoothed spindle is off the true
    circle (out of its plane, off its radius) less than half as much with it. (Per frame the
    priors put it ~4 mm off; a 1 mm crank sigma should take that to ~1 mm, a quarter.)"""
    cTm, q, _, _, L = pedalling
    B = SIDE_CAM_T_WORLD[:3, 3] + SIDE_CAM_T_WORLD[:3, :3] @ [0.0, -0.105, 0.0]
    # crank frame: x world up (Z), y forwards (X), z the axis (Y)
    R = SIDE_CAM_T_WORLD[:3, :3] @ np.array([[0, 1, 0], [0, 0, 1], [1, 0, 0]], float)
    np.testing.assert_allclose(
        [crank_residuals(body, cTm[f], q[f], B, R, L) for f in range(len(q))], 0, atol=1e-9)
    errs = {}
    for crank in (False, True):
        est, _, _ = _noisy_batch(body, cTm, q, 1.0, np.random.default_rng(7), crank=crank,
                                 pedal_sigma=0.001)
        res = est.results()
        e = np.array([crank_residuals(body, res.poses[f], res.dofs[f], B, R, L)
                      for f in range(len(q))])
        errs[crank] = float(np.sqrt(np.mean(e ** 2)))
    assert errs[True] < 0.5 * errs[False]


def test_sequence_covariances_equal_gtsams_marginals(body, pedalling, rng):
    """The block-inverse covariances of the frames and the shared unknowns are GTSAM's own
    Marginals on a graph where GTSAM's elimination works (every DOF measured)."""
    from monotrack.solve.motion import frame_keys
    from monotrack.track._estimator import _joint_covariance
    from monotrack.track._landmarks import frame_covariances

    cTm, q, _, _, _ = pedalling
    est, _, _ = _noisy_batch(body, cTm[:12], q[:12], 1.0, rng, crank=True)
    est.finalize()
    marg = gtsam.Marginals(est._graph, est._result)
    keys = est._sequence_keys
    dims = [est._result.zeroVectors().at(k_).size for k_ in keys]
    np.testing.assert_allclose(est.sequence_covariance(keys), _joint_covariance(marg, keys, dims),
                               rtol=1e-6, atol=1e-12)
    covs, _ = frame_covariances(est._graph, est._result, est._frames, body.n_dofs, [],
                                list(zip(keys, dims)))
    for f in (0, 5, 11):
        ref = _joint_covariance(marg, frame_keys(f, body.n_dofs), est._dims)
        np.testing.assert_allclose(covs[f], ref, rtol=1e-6, atol=1e-10 * np.abs(ref).max())
        np.testing.assert_allclose(est.results().covariances[f], ref, rtol=1e-6,
                                   atol=1e-10 * np.abs(ref).max())


def test_sequence_factors_need_the_batch_mode(body):
    from monotrack.track import SequenceEstimator

    est = SequenceEstimator(2, 0.1, 1.0, mode="filter")
    with pytest.raises(InputError) as exc:
        est.add_sequence_factors([], gtsam.Values())
    assert exc.value.field == "mode"
    est = SequenceEstimator(2, 0.1, 1.0, mode="batch")
    with pytest.raises(InputError) as exc:
        est.add_sequence_factors(["not a factor"])
    assert exc.value.field == "sequence_factors[0]"


# ----------------------------------------------------------------- crank angle and cadence
def test_crank_angle_from_top_dead_centre_and_cadence(body, pedalling):
    """On the exact pedalling: the right crank's angle from the camera's up (a level side view)
    is the scene's own, and the cadence of its local fit is the scene's within 0.1 rpm (a
    fifth of the issue's 0.5 rpm) on a cosine ramp."""
    from monotrack.bike._smooth import cadence_rpm, crank_angles

    cTm, q, phi_true, rpm_true, _ = pedalling
    P = pedal_points_cam(body, list(cTm), q, "right")
    B = SIDE_CAM_T_WORLD[:3, 3] + SIDE_CAM_T_WORLD[:3, :3] @ [0.0, -0.105, 0.0]
    for axis in ([0.0, 0.0, 1.0], [0.0, 0.0, -1.0]):   # either sign of the axis
        phi, forward = crank_angles(P, B, axis)
        d = np.angle(np.exp(1j * (phi - phi_true)))
        assert np.abs(d).max() < 1e-9
        np.testing.assert_allclose(forward, [1.0, 0.0, 0.0], atol=1e-12)  # world X, forwards
    # the left pedal gives the right crank's angle too
    P_l = pedal_points_cam(body, list(cTm), q, "left")
    phi_l, _ = crank_angles(P_l, B + SIDE_CAM_T_WORLD[:3, :3] @ [0, 0.21, 0], [0, 0, 1],
                            side="left")
    assert np.abs(np.angle(np.exp(1j * (phi_l - phi_true)))).max() < 1e-9
    rpm = cadence_rpm(phi, 1 / 60.0, 0.25)
    assert np.abs(rpm - rpm_true).max() < 0.1


def test_midplane_jacobians_match_central_differences_on_the_manifold(rng):
    from monotrack.bike import midplane_factor

    f = midplane_factor(0.105, 0.1725, 0.01)
    v = gtsam.Values()
    v.insert(SADDLE, np.array([-0.2, -0.4, 2.5]))
    v.insert(BOTTOM_BRACKET, np.array([0.05, 0.38, 2.3]))
    R = gtsam.Rot3.Expmap(np.array([0.05, -0.04, 0.3]))
    v.insert(CRANK_FRAME, R)
    v.insert(CRANK_RADIUS, np.array([0.16]))
    e0 = f.unwhitenedError(v)
    a = R.matrix()[:, 2]
    expected = (a @ (np.array([-0.2, -0.4, 2.5]) - [0.05, 0.38, 2.3]) - 0.105 / 0.1725 * 0.16)
    np.testing.assert_allclose(e0 * 0.01, [expected], atol=1e-12)
    A, _ = f.linearize(v).jacobian()
    Hn = _numerical_jacobian(f, v)
    np.testing.assert_allclose(A, Hn, rtol=0, atol=TOL["jacobian_abs"] * np.abs(Hn).max())


def test_scaled_model_is_the_model_times_s(body, rng):
    """The calibrated model: every point of the scaled model at (R, s t) is s times the
    model's at (R, t), at the same DOFs; its segment lengths are s times the model's."""
    from monotrack.bike._smooth import scale_model
    from monotrack.model import body_lengths

    big = scale_model(body, 1.06)
    pose, q = _pose(rng), _dofs(body, rng)
    T = pose.matrix().copy()
    T[:3, 3] *= 1.06
    for name in ("foot_r", "shank_l", "pelvis"):
        V = body.parts[name].mesh.vertices[:50]
        np.testing.assert_allclose(big.transform_points(name, 1.06 * V, T, q),
                                   1.06 * body.transform_points(name, V, pose, q), atol=1e-12)
    np.testing.assert_allclose(pedal_points_cam(big, [T], q[None], "right"),
                               1.06 * pedal_points_cam(body, [pose], q[None], "right"),
                               atol=1e-12)
    for k, v in body_lengths(body).items():
        assert body_lengths(big)[k] == pytest.approx(1.06 * v, rel=1e-12)
    assert body.landmarks["pedal_spindle_r"].point is not big.landmarks["pedal_spindle_r"].point


@pytest.mark.parametrize("argv, field", [
    (["--crank-length", "-3"], "--crank-length"),
    (["--crank-length", "172.5", "--pedal-sigma", "0"], "--pedal-sigma"),
    (["--crank-length", "nan"], "--crank-length"),
])
def test_smooth_cli_refuses_bad_crank_options(tmp_path, capsys, argv, field):
    from monotrack.cli import main

    model = str(data_dir() / "models" / "lower_body")
    assert main(["smooth", str(tmp_path), "--model", model, "--mode", "batch", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"monotrack: error: {field}: expected a positive number")


def test_smooth_cli_refuses_a_model_without_pedal_spindles(tmp_path, capsys):
    from monotrack.cli import main

    model = data_dir() / "models" / "leg" / "model.json"
    assert main(["smooth", str(tmp_path), "--model", str(model), "--mode", "batch",
                 "--crank-length", "172.5"]) == 2
    err = capsys.readouterr().err
    assert f"{model}: landmarks: the model has no pedal_spindle_r" in err


def test_landmark_smoother_with_sequence_variables_is_gtsams(leg_model):
    """Twin: the landmark smoother's Schur LM with a variable shared by every frame (the
    border of its banded solve) reaches GTSAM's optimum, and its covariances (frames and the
    shared variable) are GTSAM's Marginals."""
    from test_landmarks import small_sequence

    from monotrack.solve.motion import Q as Qk
    from monotrack.solve.motion import V
    from monotrack.solve.motion import X as Xk
    from monotrack.track._estimator import _joint_covariance
    from monotrack.track._landmarks import frame_covariances, schur_levenberg_marquardt

    graph, values, frames, k, lm_keys = small_sequence(leg_model, 5)
    # a shared point near every frame's origin (as the saddle), 2 cm
    values.insert(SADDLE, np.asarray(values.atPose3(Xk(0)).translation()) + [0.01, 0.0, 0.02])
    for f in frames:
        graph.add(saddle_factor(_root_is_pelvis(leg_model), Xk(f), 0.02))
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-10)
    params.setAbsoluteErrorTol(1e-12)
    params.setMaxIterations(100)
    ref = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    ours, _ = schur_levenberg_marquardt(graph, values, frames, k, lm_keys, rtol=1e-10,
                                        atol=1e-12, max_iterations=100, sequence_keys=[SADDLE])
    assert abs(graph.error(ours) - graph.error(ref)) <= 1e-8 * graph.error(ref)
    covs, seq_cov = frame_covariances(graph, ref, frames, k, lm_keys, [(SADDLE, 3)])
    marg = gtsam.Marginals(graph, ref)
    ref_seq = marg.marginalCovariance(SADDLE)
    assert np.abs(seq_cov - ref_seq).max() <= 1e-8 * np.abs(ref_seq).max()
    for f in frames:
        r = _joint_covariance(marg, [Xk(f), Qk(f), V(f)], [6, k, 6 + k])
        assert np.abs(covs[f] - r).max() <= 1e-8 * np.abs(r).max()


def _root_is_pelvis(model):
    """A stand-in whose root is ``pelvis``: the saddle factor reads only the model's root name
    (the leg's root is its thigh; the factor itself is on the pose alone)."""
    class _M:
        root = "pelvis"
    return _M()


def test_level_and_hips_jacobians_match_central_differences_on_the_manifold(body, rng):
    from monotrack.bike import hips_factor, level_factor

    v = gtsam.Values()
    v.insert(X, _pose(rng))
    v.insert(CRANK_FRAME, gtsam.Rot3.Expmap(np.array([1.4, 0.2, -0.3])))
    for f in (level_factor([0.0, -1.0, 0.1], 0.02), hips_factor(body, X, 0.05)):
        e0 = f.unwhitenedError(v)
        assert np.all(np.abs(e0) > 1e-3)
        A, _ = f.linearize(v).jacobian()
        Hn = _numerical_jacobian(f, v)
        np.testing.assert_allclose(A, Hn, rtol=0, atol=TOL["jacobian_abs"] * np.abs(Hn).max())
    # the hips along the axis: zero rows
    pose = v.atPose3(X)
    d = body.landmarks["hip_center_l"].point - body.landmarks["hip_center_r"].point
    z = pose.rotation().matrix() @ d / np.linalg.norm(d)
    x = np.cross(z, [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    v.update(CRANK_FRAME, gtsam.Rot3(np.column_stack([x, np.cross(z, x), z])))
    np.testing.assert_allclose(hips_factor(body, X, 0.05).unwhitenedError(v), 0, atol=1e-12)


def test_one_turn_cadence_cancels_an_error_that_repeats_with_the_pedal():
    """A tracked angle whose error repeats with the crank's phase (1° at twice the crank
    frequency, 0.5° at once): more than half a turn from the ends, the one-turn cadence stays
    within 0.1 rpm of the truth on a 70 -> 80 rpm cosine ramp, a fixed 0.5 s window's does not
    (0.5 rpm off); without the error the one-turn cadence is within 0.1 rpm too (its bias on the
    ramp)."""
    from monotrack.bike._smooth import cadence_rpm
    from monotrack.synth._cyclist import CadenceProfile

    prof = CadenceProfile((0.0, 8.0), (70.0, 80.0))
    t = np.arange(480) / 60.0
    phi, rpm = prof.crank_angle(t), prof.rpm(t)
    err = np.radians(1.0) * np.sin(2 * phi + 0.3) + np.radians(0.5) * np.sin(phi - 1.0)
    one_turn = cadence_rpm(phi + err, 1 / 60.0)
    fixed = cadence_rpm(phi + err, 1 / 60.0, 0.5)
    inner = slice(30, -30)   # half a turn at 70 / 80 rpm: 26 / 23 frames
    assert np.abs(one_turn - rpm)[inner].max() < 0.1
    assert np.abs(fixed - rpm)[inner].max() > 0.5
    assert np.abs(cadence_rpm(phi, 1 / 60.0) - rpm)[inner].max() < 0.1
    with pytest.raises(InputError):
        cadence_rpm(phi[:20], 1 / 60.0)   # a third of a turn


def test_bike_outputs_metric_poses_model_and_crank(body, pedalling_big, rng, tmp_path):
    """bike.json, crank.csv, poses_metric.csv and model_metric/ of a batch with the crank: the
    metric model at the metric poses is the subject (its spindle on the 172.5 mm circle, its
    pelvis at the subject's translations), the crank angle is the scene's (priors of ~4 mm on
    the pedal per frame: within the issue's 2° RMSE)."""
    from monotrack.bike._smooth import bike_solution, write_bike_outputs
    from monotrack.io import read_pose_csv
    from monotrack.track._run import _write_results

    cTm, q, phi_true, _, L = pedalling_big
    est, _, cfg = _noisy_batch(body, cTm, q, 1.06, rng, crank=True, saddle=True)
    res = est.results()
    rows = {int(f): ("tracked", 10, 2, 0.5) for f in res.frames}
    _write_results(tmp_path, body, res, 60.0, rows)
    sol = bike_solution(est, cfg, ("right",))
    write_bike_outputs(tmp_path, body, res, 60.0, sol, cfg, {})
    meta = json.loads((tmp_path / "bike.json").read_text())
    assert meta["scale"] == pytest.approx(sol.scale) and meta["crank_length_m"] == 0.1725
    assert meta["cadence_method"] == "0.5 s quadratic"   # 0.9 turn: no whole turn
    plain = read_pose_csv(tmp_path / "poses.csv", body.dof_names)
    metric = read_pose_csv(tmp_path / "poses_metric.csv", body.dof_names)
    np.testing.assert_allclose(metric.tvec, sol.scale * plain.tvec, rtol=1e-12)
    np.testing.assert_allclose(metric.dofs, plain.dofs, rtol=0, atol=0)
    np.testing.assert_allclose(metric.tvec, cTm[:, :3, 3], atol=0.02)   # the subject's, 2 cm
    big = load_model(tmp_path / "model_metric")
    P = pedal_points_cam(big, [metric.pose(i) for i in range(len(metric))], metric.dofs,
                         "right")
    B = sol.scale * sol.bottom_bracket
    c = (P - B) @ sol.cam_R_crank
    assert np.abs(np.hypot(c[:, 0], c[:, 1]) - L).max() < 0.01
    crank = np.genfromtxt(tmp_path / "crank.csv", delimiter=",", names=True)
    d = np.angle(np.exp(1j * (np.radians(crank["crank_angle_deg"]) - phi_true)))
    assert np.degrees(np.sqrt(np.mean(d ** 2))) < 2.0   # the target (RMSE)
