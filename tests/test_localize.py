"""monotrack.localize: accuracy, rigid models, a peer check against OpenCV, robustness, errors."""

from __future__ import annotations

import cv2
import gtsam
import numpy as np
import pytest
import trimesh
from conftest import CAMERA_DIST, TOL

from monotrack.camera import Camera
from monotrack.errors import InputError
from monotrack.model import ArticulatedModel, Part
from monotrack.solve import (
    FrameResiduals,
    PointMatch,
    UnderconstrainedError,
    dof_prior_factors,
    frame_factors,
    localize,
)
from monotrack.solve._localize import (
    DOFS_KEY,
    POSE_KEY,
    RANK_RTOL,
    _check_determined,
    _gauss_newton_step,
    _NormalPrior,
    _resolve_priors,
)
from monotrack.solve._observations import pack_matches
from monotrack.solve._reference import plain_lm
from monotrack.solve._scenario import (
    leg_scenario_pose,
    make_scenario,
    perturb,
    synthetic_matches,
)

# an ideal centred camera (fx = fy, principal point at the image centre), not conftest.CAMERA
CAMERA = Camera(640, 480, 800.0, 800.0, 320.0, 240.0)
TRUE_DOFS = np.array([0.8, 0.1, -0.05])


def pose_error(est: gtsam.Pose3, truth: gtsam.Pose3) -> tuple[float, float]:
    """(rotation angle rad, translation distance m)."""
    d = est.between(truth)
    return float(np.linalg.norm(gtsam.Rot3.Logmap(d.rotation()))), \
        float(np.linalg.norm(est.translation() - truth.translation()))


def leg_frame(model, camera, seed, sigma_px, n_points=60, n_edges=8):
    rng = np.random.default_rng(seed)
    sc = make_scenario(model, leg_scenario_pose(), TRUE_DOFS, n_points, n_edges, rng)
    pm, em = synthetic_matches(model, camera, sc, sigma_px, rng)
    return sc, pm, em, rng


@pytest.mark.parametrize("camera", [CAMERA, CAMERA_DIST], ids=["pinhole", "distorted"])
def test_noise_free_recovers_truth(leg_model, camera):
    sc, pm, em, rng = leg_frame(leg_model, camera, 0, 0.0)
    pose0, q0 = perturb(sc.cam_T_model, sc.dofs, rng, rot=0.05, trans=0.05, dof=0.1)
    loc = localize(leg_model, camera, pm, em, pose0, q0, sigma_px=1.0)
    rot, trans = pose_error(loc.cam_T_model, sc.cam_T_model)
    assert rot < TOL["solve_noise_free_abs"] and trans < TOL["solve_noise_free_abs"]
    np.testing.assert_allclose(loc.dofs, sc.dofs, atol=TOL["solve_noise_free_abs"])
    assert loc.converged
    assert loc.covariance.shape == (9, 9)
    assert loc.parameter_names[6:] == leg_model.dof_names
    assert np.abs(loc.point_residuals_px).max() < 1e-5
    assert np.abs(loc.edge_residuals_px).max() < 1e-5
    assert np.abs(loc.point_residuals_m).max() < 1e-8
    assert loc.cost < 1e-10


def test_edges_only_and_points_only(leg_model):
    sc, pm, em, rng = leg_frame(leg_model, CAMERA, 1, 0.0, n_points=30, n_edges=12)
    pose0, q0 = perturb(sc.cam_T_model, sc.dofs, rng, rot=0.02, trans=0.02, dof=0.05)
    loc = localize(leg_model, CAMERA, pm, (), pose0, q0)
    assert pose_error(loc.cam_T_model, sc.cam_T_model)[1] < 1e-8
    # edges alone: 12 edges x 2 = 24 constraints; the shank's axial rotation is seen only if
    # the model edges are not on its axis of symmetry, which random vertex pairs are not
    loc = localize(leg_model, CAMERA, (), em, pose0, q0)
    assert pose_error(loc.cam_T_model, sc.cam_T_model)[1] < 1e-6
    np.testing.assert_allclose(loc.dofs, sc.dofs, atol=1e-6)
    assert loc.point_residuals_m.shape == (0, 2) and loc.edge_residuals_m.shape == (12, 2)


def test_pixel_residuals_match_projection(leg_model):
    sc, pm, em, rng = leg_frame(leg_model, CAMERA, 2, 1.0)
    loc = localize(leg_model, CAMERA, pm, em, *perturb(sc.cam_T_model, sc.dofs, rng))
    P = np.array([leg_model.transform_points(m.part, m.point_model[None], loc.cam_T_model,
                                             loc.dofs)[0]
                  for m in pm])
    px, _ = CAMERA.project(P)
    np.testing.assert_allclose(loc.point_residuals_px, px - [m.pixel for m in pm], atol=1e-9)
    # an edge's pixel residual is its metric residual scaled by f / z, to first order
    for j, m in enumerate(em):
        E = leg_model.transform_points(m.part, [m.end_model_a, m.end_model_b], loc.cam_T_model,
                                       loc.dofs)
        a, b = m.pixel_a, m.pixel_b
        d = b - a
        for i in range(2):
            e = CAMERA.project(E[i:i + 1])[0][0]
            want = (d[0] * (e - a)[1] - d[1] * (e - a)[0]) / np.linalg.norm(d)
            assert loc.edge_residuals_px[j, i] == pytest.approx(want, abs=1e-9)
        ratio = np.abs(loc.edge_residuals_px[j]) / np.abs(loc.edge_residuals_m[j]) * E[:, 2]
        assert np.all(np.abs(ratio / 800.0 - 1) < 0.2)


def test_same_minimum_as_the_papers_plain_lm(leg_model):
    sc, pm, em, rng = leg_frame(leg_model, CAMERA, 3, 1.0)
    pose0, q0 = perturb(sc.cam_T_model, sc.dofs, rng)
    loc = localize(leg_model, CAMERA, pm, em, pose0, q0, outer_rtol=1e-8, max_outer=20)
    res = FrameResiduals(leg_model, CAMERA, pack_matches(leg_model, pm, em), 1.0)
    assert loc.converged
    res.linearize_noise(loc.cam_T_model, loc.dofs)  # the noise localize converged with
    pose, q, _, cost = plain_lm(res, pose0, q0, rtol=1e-14)
    rot, trans = pose_error(pose, loc.cam_T_model)
    sd = np.sqrt(np.diag(loc.covariance))
    assert rot < 1e-4 * sd[:3].min() and trans < 1e-4 * sd[3:6].min()
    np.testing.assert_allclose(q, loc.dofs, atol=1e-4 * sd[6:].min())
    assert cost == pytest.approx(loc.cost, rel=1e-6)


def rigid_box_model():
    mesh = trimesh.creation.box(extents=[0.4, 0.3, 0.2])
    return ArticulatedModel("box", [Part("body", mesh)])


def test_rigid_model_has_six_unknowns():
    model = rigid_box_model()
    rng = np.random.default_rng(4)
    truth = gtsam.Pose3(gtsam.Rot3.Expmap([0.3, -0.4, 0.2]), np.array([0.1, -0.05, 1.5]))
    P = rng.uniform(-0.2, 0.2, (8, 3))
    px, _ = CAMERA.project(model.transform_points("body", P, truth))
    pm = [PointMatch("body", p, u) for p, u in zip(P, px)]
    loc = localize(model, CAMERA, pm, (), truth.retract(rng.normal(0, 0.05, 6)))
    assert loc.dofs.shape == (0,) and loc.covariance.shape == (6, 6)
    assert max(pose_error(loc.cam_T_model, truth)) < 1e-8
    assert loc.converged


def test_peer_check_against_opencv_solvepnp():
    """Issue 4: rigid model, points only: localize's median pose error is within 10 % of
    cv2.solvePnP(SOLVEPNP_ITERATIVE) on the same noisy data."""
    model = rigid_box_model()
    rng = np.random.default_rng(5)
    sigma = 1.0
    errs = {"localize": [], "opencv": []}
    K = CAMERA.K
    for _ in range(150):
        truth = gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(0, 0.5, 3)),
                            np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), 1.8]))
        P = rng.uniform(-0.2, 0.2, (20, 3))
        px, _ = CAMERA.project(model.transform_points("body", P, truth))
        px = px + rng.normal(0, sigma, px.shape)
        pm = [PointMatch("body", p, u) for p, u in zip(P, px)]
        start = truth.retract(np.concatenate([rng.normal(0, 0.05, 3), rng.normal(0, 0.05, 3)]))
        loc = localize(model, CAMERA, pm, (), start, sigma_px=sigma)
        errs["localize"].append(pose_error(loc.cam_T_model, truth))
        ok, rvec, tvec = cv2.solvePnP(P, px, K, np.zeros(5), flags=cv2.SOLVEPNP_ITERATIVE)
        assert ok
        est = gtsam.Pose3(gtsam.Rot3.Expmap(rvec.ravel()), tvec.ravel())
        errs["opencv"].append(pose_error(est, truth))
    med = {k: np.median(np.array(v), axis=0) for k, v in errs.items()}
    ratio = med["localize"] / med["opencv"]
    print(f"median (rot rad, trans m): localize {med['localize']}, opencv {med['opencv']}")
    assert np.all(np.abs(ratio - 1.0) <= TOL["solve_peer_rel"]), (med, ratio)


@pytest.mark.parametrize("robust", ["huber", "cauchy", "tukey"])
def test_irls_weights_equal_gtsams_m_estimators(robust):
    """The vectorised IRLS weights are gtsam.noiseModel.mEstimator.<loss>.weight."""
    from monotrack.solve._localize import _M_ESTIMATORS, _WEIGHTS
    rng = np.random.default_rng(13)
    for k in (0.5, 2.4477, 4.685):
        e = np.concatenate([rng.uniform(0, 3 * k, 200), [0.0, k, k * (1 - 1e-12), 10 * k]])
        m = _M_ESTIMATORS[robust].Create(k)
        np.testing.assert_allclose(_WEIGHTS[robust](e, k), [m.weight(float(x)) for x in e],
                                   rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("robust", ["huber", "cauchy", "tukey"])
def test_robust_losses_reject_outliers(leg_model, robust):
    sc, pm, em, rng = leg_frame(leg_model, CAMERA, 6, 1.0)
    bad = rng.choice(len(pm), 12, replace=False)
    angle = rng.uniform(0, 2 * np.pi, len(pm))
    offset = rng.uniform(20, 40, (len(pm), 1)) * np.column_stack([np.cos(angle), np.sin(angle)])
    pm = [PointMatch(m.part, m.point_model, m.pixel + (offset[i] if i in bad else 0))
          for i, m in enumerate(pm)]
    pose0, q0 = perturb(sc.cam_T_model, sc.dofs, rng, rot=0.02, trans=0.02, dof=0.05)
    plain = localize(leg_model, CAMERA, pm, em, pose0, q0)
    loc = localize(leg_model, CAMERA, pm, em, pose0, q0, robust=robust)
    err_plain = np.concatenate([plain.cam_T_model.localCoordinates(sc.cam_T_model),
                                sc.dofs - plain.dofs])
    err = np.concatenate([loc.cam_T_model.localCoordinates(sc.cam_T_model), sc.dofs - loc.dofs])
    # the robust estimate is within its own 3-sigma ellipsoid of the truth; the plain one is not
    assert err @ np.linalg.solve(loc.covariance, err) < 3.0 ** 2 * 9
    assert err_plain @ np.linalg.solve(plain.covariance, err_plain) > 3.0 ** 2 * 9
    assert np.all(loc.weights[bad] < 0.5)
    good = np.setdiff1d(np.arange(len(pm) + len(em)), bad)
    assert np.median(loc.weights[good]) > 0.75
    assert loc.outer_iterations > 1


def test_too_few_constraints_is_a_clear_error(leg_model):
    sc, pm, em, rng = leg_frame(leg_model, CAMERA, 7, 0.0)
    with pytest.raises(UnderconstrainedError, match=r"3 observations and 0 priors give 6 "
                                                    r"constraints for 9 unknowns"):
        localize(leg_model, CAMERA, pm[:3], (), sc.cam_T_model, sc.dofs)
    with pytest.raises(UnderconstrainedError, match="no observations"):
        localize(leg_model, CAMERA, (), (), sc.cam_T_model, sc.dofs)


def test_unobserved_dofs_are_named_and_priors_fix_them(leg_model):
    sc, pm, em, rng = leg_frame(leg_model, CAMERA, 8, 0.5)
    thigh = [m for m in pm if m.part == "thigh"]
    with pytest.raises(UnderconstrainedError, match="knee_flexion, knee_internal_rotation, "
                                                    "knee_varus_valgus"):
        localize(leg_model, CAMERA, thigh, (), sc.cam_T_model, sc.dofs)
    loc = localize(leg_model, CAMERA, thigh, (), sc.cam_T_model, sc.dofs, priors="limits")
    lo, hi = leg_model.dof_limits.T
    np.testing.assert_allclose(loc.dofs, 0.5 * (lo + hi), atol=1e-9)  # only the priors see them
    np.testing.assert_allclose(np.sqrt(np.diag(loc.covariance))[6:], 0.5 * (hi - lo), rtol=1e-9)
    loc = localize(leg_model, CAMERA, thigh, (), sc.cam_T_model, sc.dofs,
                   priors={"knee_flexion": (0.8, 0.1), "knee_internal_rotation": "limits",
                           "knee_varus_valgus": (0.0, 0.2)})
    np.testing.assert_allclose(loc.dofs, [0.8, 0.0, 0.0], atol=1e-9)


def test_degenerate_geometry_is_a_clear_error():
    """Collinear points: enough residuals, but the rotation about their line is free."""
    model = rigid_box_model()
    truth = gtsam.Pose3(gtsam.Rot3(), np.array([0.0, 0.0, 2.0]))
    P = np.array([[t, 0.3 * t + 0.05, 0.5 * t] for t in (-0.2, -0.1, 0.05, 0.1, 0.2)])
    px, _ = CAMERA.project(model.transform_points("body", P, truth))
    pm = [PointMatch("body", p, u) for p, u in zip(P, px)]
    with pytest.raises(UnderconstrainedError, match=r"do not determine all 6 unknowns \(rank 5\)"):
        localize(model, CAMERA, pm, (), truth)


@pytest.mark.parametrize("kwargs, match", [
    ({"cam_T_model0": None}, "cam_T_model0: a starting pose is required"),
    ({"cam_T_model0": np.eye(3)}, "cam_T_model0"),
    ({"dofs0": [0.0, 1.0]}, "dofs0"),
    ({"robust": "l1"}, "robust"),
    ({"robust": "huber", "robust_threshold": -1.0}, "robust_threshold"),
    ({"robust": "huber", "robust_threshold": "big"}, "robust_threshold"),
    ({"priors": {"hip": (0.0, 1.0)}}, r"priors\['hip'\]"),
    ({"priors": {"knee_flexion": (0.0, 0.0)}}, r"priors\['knee_flexion'\]"),
    ({"priors": "gaussian"}, "priors"),
    ({"sigma_px": 0.0}, "sigma_px"),
])
def test_bad_arguments(leg_model, kwargs, match):
    sc, pm, em, rng = leg_frame(leg_model, CAMERA, 9, 1.0, n_points=10, n_edges=2)
    args = {"cam_T_model0": sc.cam_T_model, "dofs0": sc.dofs}
    args.update(kwargs)
    with pytest.raises(InputError, match=match):
        localize(leg_model, CAMERA, pm, em, **args)


def test_localize_is_exported_at_top_level():
    import monotrack

    assert monotrack.localize is localize



@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("priors", [None, "limits", {"knee_flexion": (0.5, 0.2)}])
def test_outer_loops_gauss_newton_step_equals_gtsams(leg_model, seed, priors):
    """localize's outer loop takes the Gauss-Newton step from the factor's Jacobian in NumPy:
    it equals GTSAM's ``graph.linearize(values).optimize()``, the cost ``graph.error`` and the
    predicted decrease ``2 (lin.error(0) - lin.error(step))``, with weights and priors."""
    sc, pm, em, rng = leg_frame(leg_model, CAMERA_DIST, seed, 1.0)
    pose, q = perturb(sc.cam_T_model, sc.dofs, rng, rot=0.02, trans=0.02, dof=0.05)
    weights = rng.uniform(0.2, 1.0, len(pm) + len(em))
    graph = gtsam.NonlinearFactorGraph()
    for f in (frame_factors(leg_model, CAMERA_DIST, pm, em, POSE_KEY, DOFS_KEY, 1.0, weights,
                            cam_T_model=sc.cam_T_model, dofs=sc.dofs)
              + dof_prior_factors(leg_model, DOFS_KEY, priors)):
        graph.add(f)
    values = gtsam.Values()
    values.insert(POSE_KEY, pose)
    values.insert(DOFS_KEY, q)
    lin = graph.linearize(values)
    want = lin.optimize()
    want_step = np.concatenate([want.at(POSE_KEY), want.at(DOFS_KEY)])
    want_step2 = 2.0 * (lin.error(gtsam.VectorValues.Zero(want)) - lin.error(want))

    res = FrameResiduals(leg_model, CAMERA_DIST, pack_matches(leg_model, pm, em), 1.0, weights)
    res.linearize_noise(sc.cam_T_model, sc.dofs)  # as frame_factors(cam_T_model=, dofs=)
    e, H = res.whitened_jacobian(pose.matrix(), q)
    prior = _NormalPrior(leg_model.n_dofs, *_resolve_priors(leg_model, priors))
    step, step2, cost = _gauss_newton_step(e, H, prior, q)
    np.testing.assert_allclose(step, want_step, rtol=0,
                               atol=TOL["solve_same_rel"] * np.abs(want_step).max())
    assert cost == pytest.approx(graph.error(values), rel=TOL["solve_same_rel"])
    assert step2 == pytest.approx(want_step2, rel=1e-8)  # a difference of two GTSAM errors


@pytest.mark.parametrize("seed", range(4))
def test_rank_check_bound_agrees_with_eigenvalues(seed):
    """The Cholesky bound only short-cuts the eigenvalue test: _check_determined raises exactly
    when the column-normalised normal matrix has an eigenvalue ratio below RANK_RTOL²,
    including ratios just either side of it."""
    rng = np.random.default_rng(seed)
    names = [f"p{i}" for i in range(9)]
    for ratio in (1.0, 1e-4, 1e-6, 0.3e-7, 3e-7, 1e-8, 1e-12, 0.0):
        U, _ = np.linalg.qr(rng.normal(size=(40, 9)))
        V, _ = np.linalg.qr(rng.normal(size=(9, 9)))
        s = np.geomspace(1.0, max(ratio, 1e-300), 9) if ratio > 0 else np.r_[np.ones(8), 0.0]
        H = (U * s) @ V.T * rng.uniform(0.1, 10.0, 9)  # arbitrary column scales
        A = H.T @ H
        d = 1.0 / np.sqrt(np.diag(A))
        ev = np.linalg.eigvalsh(A * d * d[:, None])
        deficient = ev[0] < RANK_RTOL ** 2 * ev[-1]
        if deficient:
            with pytest.raises(UnderconstrainedError, match="do not determine all 9 unknowns"):
                _check_determined(names, A.copy(), 20, 0)
        else:
            _check_determined(names, A.copy(), 20, 0)


@pytest.mark.parametrize("seed", [6, 7, 8, 9])
def test_a_robust_fit_past_its_breakdown_is_not_converged(leg_model, seed):
    """Half the point matches shifted together by (25, -10) px (a coherent wrong structure,
    issue 18): whenever the robust fit lands outside its own 5-sigma ellipsoid of the truth,
    it says so (converged False: most observations down-weighted); 20 % of such outliers are
    rejected and the fit converges."""
    for frac in (0.2, 0.5):
        sc, pm, em, rng = leg_frame(leg_model, CAMERA, seed, 1.0)
        bad = rng.choice(len(pm), int(frac * len(pm)), replace=False)
        pm = [PointMatch(m.part, m.point_model, m.pixel + ([25.0, -10.0] if i in bad else 0.0))
              for i, m in enumerate(pm)]
        pose0, q0 = perturb(sc.cam_T_model, sc.dofs, rng, rot=0.02, trans=0.02, dof=0.05)
        loc = localize(leg_model, CAMERA, pm, em, pose0, q0, robust="cauchy")
        err = np.concatenate([loc.cam_T_model.localCoordinates(sc.cam_T_model),
                              sc.dofs - loc.dofs])
        wrong = float(err @ np.linalg.solve(loc.covariance, err)) > 5.0 ** 2 * 9
        if frac == 0.2:
            assert loc.converged and not wrong and loc.inlier_fraction > 0.7
        else:
            assert not (wrong and loc.converged), (seed, loc.inlier_fraction)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dof_limit_factor_jacobian_and_values(seed):
    """The one-sided limit prior: zero inside the limits, the excess / sigma outside, and its
    Jacobian equal to central differences (away from the kinks)."""
    from monotrack.datasets import data_dir
    from monotrack.model import load_model
    from monotrack.solve import dof_limit_factors
    from monotrack.solve.motion import Q

    body = load_model(data_dir() / "models" / "lower_body")
    rng = np.random.default_rng(seed)
    lo, hi = body.dof_limits.T
    names = body.dof_names[::2]
    (f,) = dof_limit_factors(body, Q(0), names, sigma=np.radians(2.0))
    q = rng.uniform(lo, hi)
    idx = [body.dof_index(n) for n in names]
    over, under = idx[0::3], idx[1::3]  # a third above, a third below, a third inside
    q[over] = hi[over] + rng.uniform(0.01, 0.3, len(over))
    q[under] = lo[under] - rng.uniform(0.01, 0.3, len(under))
    want = np.where(q[idx] < lo[idx], q[idx] - lo[idx], 0.0) + np.where(
        q[idx] > hi[idx], q[idx] - hi[idx], 0.0)
    v = gtsam.Values()
    v.insert(Q(0), q)
    e = f.unwhitenedError(v)
    np.testing.assert_allclose(e, want / np.radians(2.0), atol=1e-12)
    assert np.any(e != 0) and np.any(e == 0)  # some in, some out
    J = f.linearize(v).jacobian()[0]
    h = 1e-6
    num = np.zeros_like(J)
    for j in range(body.n_dofs):
        dq = np.zeros(body.n_dofs)
        dq[j] = h
        vp, vm = gtsam.Values(), gtsam.Values()
        vp.insert(Q(0), q + dq)
        vm.insert(Q(0), q - dq)
        num[:, j] = (f.unwhitenedError(vp) - f.unwhitenedError(vm)) / (2 * h)
    np.testing.assert_allclose(J, num, atol=1e-6)
    with pytest.raises(InputError, match="positive sigma"):
        dof_limit_factors(body, Q(0), names, sigma=0.0)
