"""Interpretation-plane residuals, their noise model and the GTSAM frame factor."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from conftest import CAMERA, CAMERA_DIST, TOL, random_tree_model
from monotrack.errors import InputError
from monotrack.solve import EdgeMatch, FrameResiduals, PointMatch, frame_factors
from monotrack.solve._observations import pack_matches
from monotrack.solve._scenario import (
    leg_scenario_pose,
    make_scenario,
    perturb,
    synthetic_matches,
)

X, Q = gtsam.symbol("x", 0), gtsam.symbol("q", 0)


def leg_problem(model, camera, seed, n_points=20, n_edges=6, sigma_px=1.0):
    rng = np.random.default_rng(seed)
    sc = make_scenario(model, leg_scenario_pose(), np.array([0.7, 0.1, -0.05]), n_points, n_edges,
                       rng)
    pm, em = synthetic_matches(model, camera, sc, sigma_px, rng)
    return sc, pm, em, rng


def numeric_jacobian(f, pose, q, h=1e-6):
    """Central differences on the manifold: pose.retract(±h e_i), q ± h e_i."""
    n = 6 + len(q)
    cols = []
    for i in range(n):
        d = np.zeros(n)
        d[i] = h
        plus = f(pose.retract(d[:6]).matrix(), q + d[6:])
        minus = f(pose.retract(-d[:6]).matrix(), q - d[6:])
        cols.append((plus - minus) / (2 * h))
    return np.stack(cols, axis=-1)


def assert_rel(a, b, rel):
    scale = max(np.abs(b).max(), 1e-300)
    assert np.abs(a - b).max() <= rel * scale, np.abs(a - b).max() / scale


@pytest.mark.parametrize("camera", [CAMERA, CAMERA_DIST], ids=["pinhole", "distorted"])
@pytest.mark.parametrize("seed", [0, 1])
def test_whitened_jacobian_matches_central_differences(leg_model, camera, seed):
    sc, pm, em, rng = leg_problem(leg_model, camera, seed)
    res = FrameResiduals(leg_model, camera, pack_matches(leg_model, pm, em), 1.0)
    pose, q = perturb(sc.cam_T_model, sc.dofs, rng, rot=0.1, trans=0.05, dof=0.2)
    res.linearize_noise(pose, q)
    e, H = res.whitened_jacobian(pose.matrix(), q)
    np.testing.assert_allclose(e, res.whitened(pose.matrix(), q), rtol=0, atol=1e-12)
    Hn = numeric_jacobian(res.whitened, pose, q)
    assert_rel(H, Hn, TOL["solve_jacobian_rel"])


@pytest.mark.parametrize("n_parts", [3, 5], ids=["all-parts-columns", "per-part-blocks"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_path_equals_model_reference_path(seed, n_parts):
    """The factor's own kinematics and Jacobian agree with model.points_cam_jacobian on random
    trees with rotation and translation DOFs (both layouts of the row data: up to 4 parts one
    product over every part's columns, more parts one block of rows per observed part)."""
    rng = np.random.default_rng(seed)
    model = random_tree_model(rng, n_parts=n_parts, dofs_per_joint=2)
    pose = gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(0, 0.3, 3)), np.array([0.0, 0.0, 3.0]))
    q = rng.normal(0, 0.5, model.n_dofs)
    pm, em = [], []
    for i in range(15):
        part = model.part_names[i % n_parts]
        P = rng.normal(0, 0.3, 3)
        px, _ = CAMERA.project(model.transform_points(part, P[None], pose, q))
        pm.append(PointMatch(part, P, px[0] + rng.normal(0, 2, 2)))
    for i in range(5):
        part = model.part_names[i % n_parts]
        E = rng.normal(0, 0.3, (2, 3))
        px, _ = CAMERA.project(model.transform_points(part, E, pose, q))
        em.append(EdgeMatch(part, E[0], E[1], px[0] + rng.normal(0, 2, 2), px[1]))
    res = FrameResiduals(model, CAMERA, pack_matches(model, pm, em), 0.7)
    res.linearize_noise(pose, q)
    T = pose.matrix()
    e, H = res.whitened_jacobian(T, q)
    r, Hr = res.residuals_jacobian(T, q)  # through model.points_cam_jacobian
    L = res.whitening
    assert_rel(e, np.einsum("oab,ob->oa", L, r).reshape(-1), TOL["solve_same_rel"])
    assert_rel(H, (L @ Hr).reshape(H.shape), TOL["solve_same_rel"])
    np.testing.assert_allclose(res.residuals(T, q), r, rtol=0, atol=1e-14)
    assert_rel(H, numeric_jacobian(res.whitened, pose, q), TOL["solve_jacobian_rel"])


def test_residuals_are_plane_distances_with_camera_normals(leg_model):
    sc, pm, em, rng = leg_problem(leg_model, CAMERA_DIST, 3)
    res = FrameResiduals(leg_model, CAMERA_DIST, pack_matches(leg_model, pm, em), 1.0)
    n_p = len(pm)
    Np = CAMERA_DIST.point_plane_normals([m.pixel for m in pm])
    Ne = CAMERA_DIST.segment_plane_normals([m.pixel_a for m in em], [m.pixel_b for m in em])
    np.testing.assert_allclose(res.normals_cam[:n_p], Np, atol=1e-14)
    np.testing.assert_allclose(res.normals_cam[n_p:, 0], Ne, atol=1e-14)
    np.testing.assert_allclose(res.normals_cam[n_p:, 1], Ne, atol=1e-14)
    pose, q = sc.cam_T_model, sc.dofs
    r = res.residuals(pose.matrix(), q)
    P = leg_model.transform_points([leg_model.part_index(m.part) for m in pm],
                                   [m.point_model for m in pm], pose, q)
    np.testing.assert_allclose(r[:n_p], np.einsum("nbj,nj->nb", Np, P), atol=1e-14)
    for j, m in enumerate(em):
        E = leg_model.transform_points(m.part, [m.end_model_a, m.end_model_b], pose, q)
        np.testing.assert_allclose(r[n_p + j], E @ Ne[j], atol=1e-14)


def test_noise_free_residuals_vanish_at_truth(leg_model):
    sc, pm, em, _ = leg_problem(leg_model, CAMERA_DIST, 4, sigma_px=0.0)
    res = FrameResiduals(leg_model, CAMERA_DIST, pack_matches(leg_model, pm, em), 1.0)
    assert np.abs(res.residuals(sc.cam_T_model.matrix(), sc.dofs)).max() < 1e-12


@pytest.mark.parametrize("camera", [CAMERA, CAMERA_DIST], ids=["pinhole", "distorted"])
def test_residual_pixel_jacobian_matches_central_differences(leg_model, camera):
    """d(residual)/d(pixel) through the camera's own normal functions, numerically."""
    sc, pm, em, rng = leg_problem(leg_model, camera, 5)
    res = FrameResiduals(leg_model, camera, pack_matches(leg_model, pm, em), 1.0)
    pose, q = perturb(sc.cam_T_model, sc.dofs, rng)
    P = res.points_cam(pose.matrix(), q)
    n_p = len(pm)
    A = res.residual_pixel_jacobians(res._rows_cam(pose.matrix(), q)[0])
    h = 1e-4
    for i, m in enumerate(pm):
        for c in range(2):
            d = np.zeros(2)
            d[c] = h
            rp = camera.point_plane_normals((m.pixel + d)[None])[0] @ P[i]
            rm = camera.point_plane_normals((m.pixel - d)[None])[0] @ P[i]
            np.testing.assert_allclose(A[i, :, c], (rp - rm) / (2 * h), rtol=1e-6, atol=1e-12)
        np.testing.assert_array_equal(A[i, :, 2:], 0.0)
    for j, m in enumerate(em):
        E = P[n_p + 2 * j:n_p + 2 * j + 2]
        pix = np.concatenate([m.pixel_a, m.pixel_b])
        for c in range(4):
            d = np.zeros(4)
            d[c] = h
            Np = camera.segment_plane_normals((pix + d)[None, :2], (pix + d)[None, 2:])[0]
            Nm = camera.segment_plane_normals((pix - d)[None, :2], (pix - d)[None, 2:])[0]
            np.testing.assert_allclose(A[n_p + j, :, c], (E @ Np - E @ Nm) / (2 * h), rtol=1e-6,
                                       atol=1e-12)


def test_point_sigmas_follow_depth_over_focal(leg_model):
    """Without distortion a point's residual sigma is sigma_px · z / (f · sqrt(1 + y²)) at a
    pose where the point lies on its planes (docs/method.md §4), and the two are uncorrelated."""
    sc, pm, em, _ = leg_problem(leg_model, CAMERA, 6, sigma_px=0.0)
    sigma = 1.5
    res = FrameResiduals(leg_model, CAMERA, pack_matches(leg_model, pm, []), sigma)
    W = res.residual_covariances(sc.cam_T_model, sc.dofs)
    P = res.points_cam(sc.cam_T_model.matrix(), sc.dofs)
    x, y = P[:, 0] / P[:, 2], P[:, 1] / P[:, 2]
    np.testing.assert_allclose(np.sqrt(W[:, 0, 0]),
                               sigma * P[:, 2] / (CAMERA.fy * np.sqrt(1 + y * y)), rtol=1e-10)
    np.testing.assert_allclose(np.sqrt(W[:, 1, 1]),
                               sigma * P[:, 2] / (CAMERA.fx * np.sqrt(1 + x * x)), rtol=1e-10)
    np.testing.assert_allclose(W[:, 0, 1], 0.0, atol=1e-20)


def test_whitening_inverts_the_residual_covariance(leg_model):
    sc, pm, em, _ = leg_problem(leg_model, CAMERA_DIST, 7)
    res = FrameResiduals(leg_model, CAMERA_DIST, pack_matches(leg_model, pm, em), 0.8)
    res.linearize_noise(sc.cam_T_model, sc.dofs)
    W = res.residual_covariances(sc.cam_T_model, sc.dofs)
    L = res.whitening
    np.testing.assert_allclose(L @ W @ np.swapaxes(L, 1, 2), np.broadcast_to(np.eye(2), W.shape),
                               atol=1e-10)
    assert np.all(L[:, 0, 1] == 0.0)


def test_weights_scale_each_observation(leg_model):
    sc, pm, em, rng = leg_problem(leg_model, CAMERA, 8)
    packed = pack_matches(leg_model, pm, em)
    w = rng.uniform(0, 2, packed.n_observations)
    w[3] = 0.0
    a = FrameResiduals(leg_model, CAMERA, packed, 1.0)
    b = FrameResiduals(leg_model, CAMERA, packed, 1.0, weights=w)
    pose, q = perturb(sc.cam_T_model, sc.dofs, rng)
    a.linearize_noise(pose, q)
    b.linearize_noise(pose, q)
    ea, Ha = a.whitened_jacobian(pose.matrix(), q)
    eb, Hb = b.whitened_jacobian(pose.matrix(), q)
    s = np.repeat(np.sqrt(w), 2)
    np.testing.assert_allclose(eb, s * ea, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(Hb, s[:, None] * Ha, rtol=1e-12, atol=1e-12)


def test_gtsam_factor_error_and_jacobians(leg_model):
    sc, pm, em, rng = leg_problem(leg_model, CAMERA, 9)
    pose, q = perturb(sc.cam_T_model, sc.dofs, rng)
    factors = frame_factors(leg_model, CAMERA, pm, em, X, Q, sigma_px=1.3, cam_T_model=pose, dofs=q)
    assert len(factors) == 1
    f = factors[0]
    assert list(f.keys()) == [X, Q]
    values = gtsam.Values()
    values.insert(X, pose)
    values.insert(Q, q)
    res = FrameResiduals(leg_model, CAMERA, pack_matches(leg_model, pm, em), 1.3)
    res.linearize_noise(pose, q)
    e, H = res.whitened_jacobian(pose.matrix(), q)
    np.testing.assert_allclose(f.unwhitenedError(values), e, atol=1e-12)
    np.testing.assert_allclose(f.error(values), 0.5 * e @ e, rtol=1e-12)
    A, b = f.linearize(values).jacobian()
    np.testing.assert_allclose(A, H, atol=1e-10)
    np.testing.assert_allclose(b, -e, atol=1e-12)


def test_factor_linearises_noise_at_first_evaluation(leg_model):
    sc, pm, em, rng = leg_problem(leg_model, CAMERA, 10)
    pose, q = perturb(sc.cam_T_model, sc.dofs, rng)
    lazy = frame_factors(leg_model, CAMERA, pm, em, X, Q)[0]
    values = gtsam.Values()
    values.insert(X, pose)
    values.insert(Q, q)
    first = lazy.unwhitenedError(values)
    eager = frame_factors(leg_model, CAMERA, pm, em, X, Q, cam_T_model=pose, dofs=q)[0]
    np.testing.assert_allclose(first, eager.unwhitenedError(values), atol=1e-12)
    moved = gtsam.Values()
    moved.insert(X, sc.cam_T_model)
    moved.insert(Q, sc.dofs)
    # the noise stays where it was first linearised
    np.testing.assert_allclose(lazy.unwhitenedError(moved), eager.unwhitenedError(moved),
                               atol=1e-12)


def test_rigid_model_factor_has_only_the_pose_key():
    rng = np.random.default_rng(11)
    model = random_tree_model(rng, n_parts=1)
    pose = gtsam.Pose3(gtsam.Rot3(), np.array([0.0, 0.0, 2.0]))
    P = rng.normal(0, 0.2, (6, 3))
    px, _ = CAMERA.project(model.transform_points("p0", P, pose))
    pm = [PointMatch("p0", p, u) for p, u in zip(P, px)]
    f = frame_factors(model, CAMERA, pm, (), X, None, cam_T_model=pose)[0]
    assert list(f.keys()) == [X]
    values = gtsam.Values()
    values.insert(X, pose)
    assert f.error(values) < 1e-20
    A, _ = f.linearize(values).jacobian()
    assert A.shape == (12, 6)


def test_no_observations_give_no_factor(leg_model):
    assert frame_factors(leg_model, CAMERA, (), (), X, Q) == []


@pytest.mark.parametrize("make, match", [
    (lambda: ([PointMatch("knee", np.zeros(3), np.zeros(2))], []), r"point_matches\[0\]\.part"),
    (lambda: ([PointMatch("thigh", np.zeros(2), np.zeros(2))], []),
     r"point_matches\[0\]\.point_model: expected shape \(3,\)"),
    (lambda: ([PointMatch("thigh", np.zeros(3), [np.nan, 1.0])], []),
     r"point_matches\[0\]\.pixel: expected finite"),
    (lambda: ([], [EdgeMatch("shank", np.zeros(3), np.ones(3), [5.0, 5.0], [5.0, 5.0])]),
     r"edge_matches\[0\]: pixel_a and pixel_b coincide"),
    (lambda: ([], [EdgeMatch("shank", np.zeros(3), np.ones(4), [5.0, 5.0], [6.0, 5.0])]),
     r"edge_matches\[0\]\.end_model_b"),
    (lambda: (["not a match"], []), r"point_matches\[0\]: expected a PointMatch"),
])
def test_bad_observations_name_the_field(leg_model, make, match):
    pm, em = make()
    with pytest.raises(InputError, match=match):
        frame_factors(leg_model, CAMERA, pm, em, X, Q)


@pytest.mark.parametrize("sigma", [0.0, -1.0, np.inf, "a"])
def test_bad_sigma(leg_model, sigma):
    pm = [PointMatch("thigh", np.zeros(3), np.zeros(2))]
    with pytest.raises(InputError, match="sigma_px"):
        frame_factors(leg_model, CAMERA, pm, (), X, Q, sigma_px=sigma)


def test_bad_weights(leg_model):
    pm = [PointMatch("thigh", np.zeros(3), np.zeros(2))] * 3
    with pytest.raises(InputError, match="weights"):
        frame_factors(leg_model, CAMERA, pm, (), X, Q, weights=[1.0, 1.0])
    with pytest.raises(InputError, match="weights"):
        frame_factors(leg_model, CAMERA, pm, (), X, Q, weights=[1.0, -1.0, 1.0])


def test_from_matches_validates_and_equals_the_packed_form(leg_model):
    sc, pm, em, _ = leg_problem(leg_model, CAMERA, 12)
    a = FrameResiduals.from_matches(leg_model, CAMERA, pm, em, 1.2)
    b = FrameResiduals(leg_model, CAMERA, pack_matches(leg_model, pm, em), 1.2)
    T = sc.cam_T_model.matrix()
    np.testing.assert_array_equal(a.residuals(T, sc.dofs), b.residuals(T, sc.dofs))
    with pytest.raises(InputError, match="sigma_px"):
        FrameResiduals.from_matches(leg_model, CAMERA, pm, em, -1.0)


def test_an_edge_with_its_own_sigma_is_whitened_by_it(leg_model):
    """Each observation carries its noise: an edge's ``sigma_px`` (a limb on a coarse person
    mask) whitens it as the solver's sigma would, an independent twin being the weights
    ``(sigma / sigma_e)²``; its residual covariance scales by ``sigma_e²``; the Jacobian stays
    the central differences' (distorted camera)."""
    from dataclasses import replace

    sc, pm, em, rng = leg_problem(leg_model, CAMERA_DIST, 12)
    sig = np.where(np.arange(len(em)) % 2 == 0, 3.0, np.nan)
    em_s = [replace(m, sigma_px=None if np.isnan(s) else float(s)) for m, s in zip(em, sig)]
    own = FrameResiduals.from_matches(leg_model, CAMERA_DIST, pm, em_s, 0.7)
    w = np.r_[np.ones(len(pm)), np.where(np.isnan(sig), 1.0, (0.7 / 3.0) ** 2)]
    twin = FrameResiduals.from_matches(leg_model, CAMERA_DIST, pm, em, 0.7, weights=w)
    pose, q = perturb(sc.cam_T_model, sc.dofs, rng)
    own.linearize_noise(pose, q)
    twin.linearize_noise(pose, q)
    e1, H1 = own.whitened_jacobian(pose.matrix(), q)
    e2, H2 = twin.whitened_jacobian(pose.matrix(), q)
    np.testing.assert_allclose(e1, e2, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(H1, H2, rtol=1e-10, atol=1e-12)
    assert_rel(H1, numeric_jacobian(own.whitened, pose, q), TOL["solve_jacobian_rel"])
    W1 = own.residual_covariances(pose, q)
    W0 = FrameResiduals.from_matches(leg_model, CAMERA_DIST, pm, em, 0.7).residual_covariances(
        pose, q)
    scale = np.r_[np.ones(len(pm)), np.where(np.isnan(sig), 1.0, (3.0 / 0.7) ** 2)]
    np.testing.assert_allclose(W1, scale[:, None, None] * W0, rtol=1e-12)
    # the GTSAM factor takes it too
    f_own = frame_factors(leg_model, CAMERA_DIST, pm, em_s, X, Q, 0.7, cam_T_model=pose,
                          dofs=q)[0]
    f_twin = frame_factors(leg_model, CAMERA_DIST, pm, em, X, Q, 0.7, w, cam_T_model=pose,
                           dofs=q)[0]
    v = gtsam.Values()
    v.insert(X, pose)
    v.insert(Q, q)
    assert f_own.error(v) == pytest.approx(f_twin.error(v), rel=1e-10)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), "two"])
def test_a_bad_edge_sigma_names_the_edge(leg_model, bad):
    from dataclasses import replace

    sc, pm, em, _ = leg_problem(leg_model, CAMERA, 13)
    em = list(em)
    em[2] = replace(em[2], sigma_px=bad)
    with pytest.raises(InputError, match=r"edge_matches\[2\]\.sigma_px"):
        pack_matches(leg_model, pm, em)
