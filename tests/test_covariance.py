"""Covariances: Marginals vs the paper's J+ W J+^T, conversions, and a Monte-Carlo NEES check."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from scipy.stats import chi2

from conftest import TOL
from monotrack.camera import Camera
from monotrack.solve import (
    FrameResiduals,
    euler_from_rotation,
    localize,
    paper_parameters,
    paper_parameters_jacobian,
    pose_from_paper_parameters,
    rotation_from_euler,
    rvec_tvec_jacobian,
)
from monotrack.solve._factors import make_frame_factor
from monotrack.solve._observations import pack_matches
from monotrack.solve._scenario import (
    leg_scenario_pose,
    make_scenario,
    perturb,
    synthetic_matches,
)
from monotrack.transforms import rvec_tvec_from_pose3

# an ideal centred camera (fx = fy, principal point at the image centre), not conftest.CAMERA
CAMERA = Camera(640, 480, 800.0, 800.0, 320.0, 240.0)
X, Q = gtsam.symbol("x", 0), gtsam.symbol("q", 0)


def leg_frame(model, seed, sigma_px=1.0, n_points=60, n_edges=8):
    rng = np.random.default_rng(seed)
    sc = make_scenario(model, leg_scenario_pose(), np.array([0.8, 0.1, -0.05]), n_points,
                       n_edges, rng)
    pm, em = synthetic_matches(model, CAMERA, sc, sigma_px, rng)
    return sc, pm, em, rng


def assert_cov_close(a, b, rel):
    """Compare covariances in correlation units (entries divided by sqrt(b_ii b_jj))."""
    d = np.sqrt(np.diag(b))
    err = np.abs(a - b) / np.outer(d, d)
    assert err.max() <= rel, err.max()


def block_diag_2x2(W):
    n = W.shape[0]
    out = np.zeros((2 * n, 2 * n))
    for o in range(n):
        out[2 * o:2 * o + 2, 2 * o:2 * o + 2] = W[o]
    return out


def test_marginals_equal_papers_pseudo_inverse_isotropic(leg_model):
    """The paper's S = J+ W J+^T with W = s² I (its unweighted criterion) equals Marginals."""
    sc, pm, em, rng = leg_frame(leg_model, 0)
    pose, q = perturb(sc.cam_T_model, sc.dofs, rng)
    res = FrameResiduals(leg_model, CAMERA, pack_matches(leg_model, pm, em), 1.0)
    s = 2.5e-3  # metres, one sigma for every plane distance
    res.set_whitening(np.broadcast_to(np.eye(2) / s, (res.n_obs, 2, 2)))
    graph = gtsam.NonlinearFactorGraph()
    graph.add(make_frame_factor(res, X, Q))
    values = gtsam.Values()
    values.insert(X, pose)
    values.insert(Q, q)
    jm = gtsam.Marginals(graph, values).jointMarginalCovariance([X, Q])
    S_gtsam = np.block([[jm.at(X, X), jm.at(X, Q)], [jm.at(Q, X), jm.at(Q, Q)]])
    _, H = res.residuals_jacobian(pose.matrix(), q)  # metres, via model.points_cam_jacobian
    J = H.reshape(-1, 9)
    Jp = np.linalg.pinv(J)
    S_paper = Jp @ (s ** 2 * np.eye(J.shape[0])) @ Jp.T
    assert_cov_close(S_gtsam, S_paper, TOL["solve_covariance_rel"])


def test_localize_covariance_equals_papers_formula_with_its_w(leg_model):
    """localize's covariance is J+ W J+^T with W the block-diagonal residual covariance at the
    solution and J+ the pseudo-inverse of the weighted problem, (Jᵀ W⁻¹ J)⁻¹ Jᵀ W⁻¹ (the
    estimator's own linear map from residuals to the correction)."""
    sc, pm, em, rng = leg_frame(leg_model, 1)
    loc = localize(leg_model, CAMERA, pm, em, *perturb(sc.cam_T_model, sc.dofs, rng), sigma_px=1.0)
    res = FrameResiduals(leg_model, CAMERA, pack_matches(leg_model, pm, em), 1.0)
    W = block_diag_2x2(res.residual_covariances(loc.cam_T_model, loc.dofs))
    _, H = res.residuals_jacobian(loc.cam_T_model.matrix(), loc.dofs)
    J = H.reshape(-1, 9)
    Wi = np.linalg.inv(W)
    Jp = np.linalg.solve(J.T @ Wi @ J, J.T @ Wi)
    assert_cov_close(loc.covariance, Jp @ W @ Jp.T, TOL["solve_covariance_rel"])
    # the same through the Moore-Penrose pseudo-inverse of the whitened Jacobian
    C = np.linalg.cholesky(W)
    Jw = np.linalg.solve(C, J)
    Jwp = np.linalg.pinv(Jw)
    assert_cov_close(loc.covariance, Jwp @ Jwp.T, TOL["solve_covariance_rel"])


def test_rotation_from_euler_is_rz_ry_rx():
    rng = np.random.default_rng(2)
    for _ in range(20):
        a, b, g = rng.uniform(-3, 3), rng.uniform(-1.5, 1.5), rng.uniform(-3, 3)
        R = rotation_from_euler(a, b, g)
        np.testing.assert_allclose(R, gtsam.Rot3.Ypr(g, b, a).matrix(), atol=1e-14)
        np.testing.assert_allclose(R, (gtsam.Rot3.Rz(g) * gtsam.Rot3.Ry(b) * gtsam.Rot3.Rx(a))
                                   .matrix(), atol=1e-14)
        np.testing.assert_allclose(euler_from_rotation(R), [a, b, g], atol=1e-12)


def test_paper_parameters_round_trip():
    rng = np.random.default_rng(3)
    pose = gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(0, 1, 3)), rng.normal(0, 1, 3))
    q = rng.normal(0, 1, 3)
    p = paper_parameters(pose, q)
    pose2, q2 = pose_from_paper_parameters(p)
    np.testing.assert_allclose(pose2.matrix(), pose.matrix(), atol=1e-12)
    np.testing.assert_allclose(q2, q)


def numeric(f, pose, k, h=1e-6):
    cols = []
    for i in range(6 + k):
        d = np.zeros(6 + k)
        d[i] = h
        cols.append((f(pose.retract(d[:6]), d[6:]) - f(pose.retract(-d[:6]), -d[6:])) / (2 * h))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("seed", range(4))
def test_paper_parameters_jacobian_matches_central_differences(seed):
    rng = np.random.default_rng(10 + seed)
    pose = gtsam.Pose3(gtsam.Rot3.Ypr(*rng.uniform(-1.2, 1.2, 3)), rng.normal(0, 1, 3))
    q = rng.normal(0, 1, 2)
    J = paper_parameters_jacobian(pose, 2)
    Jn = numeric(lambda p, dq: paper_parameters(p, q + dq), pose, 2)
    np.testing.assert_allclose(J, Jn, atol=TOL["jacobian_abs"])


@pytest.mark.parametrize("seed", range(4))
def test_rvec_tvec_jacobian_matches_central_differences(seed):
    rng = np.random.default_rng(20 + seed)
    pose = gtsam.Pose3(gtsam.Rot3.Expmap(rng.uniform(-2, 2, 3)), rng.normal(0, 1, 3))
    q = rng.normal(0, 1, 3)

    def f(p, dq):
        r, t = rvec_tvec_from_pose3(p)
        return np.concatenate([r, t, q + dq])

    np.testing.assert_allclose(rvec_tvec_jacobian(pose, 3), numeric(f, pose, 3),
                               atol=TOL["jacobian_abs"])


def test_nees_is_calibrated_monte_carlo(leg_model):
    """Issue 4: 200 trials, known sigma_px, the leg, 60 points + 8 edges: the mean NEES of the
    error in the covariance's coordinates lies in its 95 % chi-square interval; likewise after
    conversion to the paper's (alpha, beta, gamma, u, v, w, a) and to (rvec, tvec, a)."""
    n_trials, sigma_px = 200, 1.0
    rng = np.random.default_rng(2024)
    sc = make_scenario(leg_model, leg_scenario_pose(), np.array([0.8, 0.1, -0.05]), 60, 8, rng)
    truth_paper = paper_parameters(sc.cam_T_model, sc.dofs)
    truth_rt = np.concatenate([*rvec_tvec_from_pose3(sc.cam_T_model), sc.dofs])
    nees = np.zeros((n_trials, 3))
    for i in range(n_trials):
        pm, em = synthetic_matches(leg_model, CAMERA, sc, sigma_px, rng)
        loc = localize(leg_model, CAMERA, pm, em,
                       *perturb(sc.cam_T_model, sc.dofs, rng, 0.03, 0.03), sigma_px=sigma_px)
        assert loc.converged
        e = np.concatenate([loc.cam_T_model.localCoordinates(sc.cam_T_model),
                            sc.dofs - loc.dofs])
        nees[i, 0] = e @ np.linalg.solve(loc.covariance, e)
        e = truth_paper - loc.paper_parameters()
        nees[i, 1] = e @ np.linalg.solve(loc.covariance_paper(), e)
        e = truth_rt - np.concatenate([*rvec_tvec_from_pose3(loc.cam_T_model), loc.dofs])
        nees[i, 2] = e @ np.linalg.solve(loc.covariance_rvec_tvec(), e)
    dof = 9
    lo, hi = chi2.ppf([0.025, 0.975], n_trials * dof) / n_trials
    mean = nees.mean(axis=0)
    print(f"mean NEES {mean} (95 % interval [{lo:.3f}, {hi:.3f}])")
    assert np.all((lo <= mean) & (mean <= hi)), (mean, lo, hi)
