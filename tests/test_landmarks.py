"""The landmark smoother's frame factor (texture points as variables on the surface)."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from conftest import CAMERA, CAMERA_DIST, TOL
from monotrack.errors import InputError
from monotrack.solve import FrameResiduals
from monotrack.solve._scenario import leg_scenario_pose, make_scenario, synthetic_matches
from monotrack.track._landmarks import (
    L,
    LandmarkFrameError,
    landmark_frame_factor,
    tangent_bases,
)


def problem(model, camera, seed, n_points=12, n_edges=5):
    rng = np.random.default_rng(seed)
    sc = make_scenario(model, leg_scenario_pose(), np.array([0.7, 0.1, -0.05]), n_points,
                       n_edges, rng)
    pm, em = synthetic_matches(model, camera, sc, 0.5, rng)
    parts = np.array([model.part_index(m.part) for m in pm])
    normals = rng.normal(size=(len(pm), 3))  # any tangent planes will do for the algebra
    err = LandmarkFrameError(model, camera, parts, sc.points_model, tangent_bases(normals),
                             np.array([m.pixel for m in pm]), em, 0.5, sc.cam_T_model, sc.dofs)
    return sc, pm, em, err, rng


def test_tangent_bases_are_orthonormal_and_orthogonal_to_the_normals():
    rng = np.random.default_rng(0)
    n = rng.normal(size=(50, 3))
    n[0] = (1, 0, 0)
    n[1] = (0, 0, 3)
    B = tangent_bases(n)
    assert B.shape == (50, 3, 2)
    np.testing.assert_allclose(np.swapaxes(B, 1, 2) @ B, np.broadcast_to(np.eye(2), (50, 2, 2)),
                               atol=1e-12)
    np.testing.assert_allclose(np.einsum("nj,nja->na", n, B), 0, atol=1e-12)
    with pytest.raises(InputError, match="non-zero"):
        tangent_bases(np.zeros((1, 3)))


@pytest.mark.parametrize("camera", [CAMERA, CAMERA_DIST], ids=["pinhole", "distorted"])
def test_at_zero_displacement_the_residuals_are_the_filtering_ones(leg_model, camera):
    """Twin: with l = 0 the factor is the fixed-point interpretation-plane factor."""
    sc, pm, em, err, _ = problem(leg_model, camera, 1)
    fr = FrameResiduals.from_matches(leg_model, camera, pm, em, 0.5)
    T, q = sc.cam_T_model.matrix(), sc.dofs
    fr.linearize_noise(T, q)
    e_ref, H_ref = fr.whitened_jacobian(T, q)
    e, H, _ = err.evaluate(T, q, np.zeros((len(pm), 2)), jacobians=True)
    scale = np.abs(H_ref).max()
    assert np.abs(e - e_ref).max() <= TOL["solve_same_rel"] * max(1.0, np.abs(e_ref).max())
    assert np.abs(H - H_ref).max() <= TOL["solve_same_rel"] * scale


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_jacobians_match_central_differences_on_the_manifold(leg_model, seed):
    sc, pm, em, err, rng = problem(leg_model, CAMERA_DIST, seed)
    pose = sc.cam_T_model.retract(rng.normal(0, 0.01, 6))
    q = sc.dofs + rng.normal(0, 0.02, 3)
    uv = rng.normal(0, 0.003, (len(pm), 2))
    _, H, Hl = err.evaluate(pose.matrix(), q, uv, jacobians=True)
    h = 1e-6
    cols = []
    for i in range(9):
        d = np.zeros(9)
        d[i] = h
        plus = err.evaluate(pose.retract(d[:6]).matrix(), q + d[6:], uv)
        minus = err.evaluate(pose.retract(-d[:6]).matrix(), q - d[6:], uv)
        cols.append((plus - minus) / (2 * h))
    H_num = np.stack(cols, axis=1)
    assert np.abs(H - H_num).max() <= TOL["solve_jacobian_rel"] * np.abs(H_num).max()
    # landmark blocks: only its own two rows move
    for o in range(len(pm)):
        for a in range(2):
            d = np.zeros_like(uv)
            d[o, a] = h
            col = (err.evaluate(pose.matrix(), q, uv + d)
                   - err.evaluate(pose.matrix(), q, uv - d)) / (2 * h)
            expect = np.zeros_like(col)
            expect[2 * o:2 * o + 2] = Hl[o, :, a]
            assert np.abs(col - expect).max() <= TOL["solve_jacobian_rel"] * np.abs(H_num).max()


def test_custom_factor_blocks_follow_the_keys(leg_model):
    """Through GTSAM: linearize() gives the analytic blocks under the right keys."""
    sc, pm, em, err, rng = problem(leg_model, CAMERA, 3, n_points=4, n_edges=2)
    ids = [7, 3, 11, 5]
    f = landmark_frame_factor(err, 12, ids)
    X, Q = gtsam.symbol("x", 12), gtsam.symbol("q", 12)
    values = gtsam.Values()
    values.insert(X, sc.cam_T_model)
    values.insert(Q, sc.dofs)
    uv = rng.normal(0, 0.002, (4, 2))
    for j, u in zip(ids, uv):
        values.insert(L(j), u)
    lin = f.linearize(values)
    A, b = lin.jacobian()
    e, H, Hl = err.evaluate(sc.cam_T_model.matrix(), sc.dofs, uv, jacobians=True)
    np.testing.assert_allclose(-b, e, atol=1e-12)
    np.testing.assert_allclose(A[:, :9], H, atol=1e-9)
    for o in range(4):
        blk = A[:, 9 + 2 * o:11 + 2 * o]
        np.testing.assert_allclose(blk[2 * o:2 * o + 2], Hl[o], atol=1e-9)
        assert np.count_nonzero(np.delete(blk, [2 * o, 2 * o + 1], axis=0)) == 0
    assert list(f.keys()) == [X, Q] + [L(j) for j in ids]


def test_block_tridiagonal_marginals_equal_the_dense_inverse():
    from monotrack.track._landmarks import block_tridiagonal_marginals

    rng = np.random.default_rng(4)
    sizes = [3, 5, 2, 4, 3]
    n = sum(sizes)
    off = np.concatenate([[0], np.cumsum(sizes)])
    M = np.zeros((n, n))
    for i in range(len(sizes)):  # random block-tridiagonal SPD matrix
        for j in (i, i + 1):
            if j < len(sizes):
                M[off[i]:off[i + 1], off[j]:off[j + 1]] = rng.normal(size=(sizes[i], sizes[j]))
    M = np.triu(M) + np.triu(M, 1).T
    M = M @ M.T + n * np.eye(n)  # still block-pentadiagonal: use blocks of two
    M = np.where(np.abs(np.subtract.outer(np.repeat(np.arange(5), sizes),
                                          np.repeat(np.arange(5), sizes))) <= 1, M, 0.0)
    M += n * np.eye(n)
    inv = np.linalg.inv(M)
    diag = [M[off[i]:off[i + 1], off[i]:off[i + 1]] for i in range(5)]
    upper = [M[off[i]:off[i + 1], off[i + 1]:off[i + 2]] for i in range(4)]
    G = block_tridiagonal_marginals(diag, upper)
    for i in range(5):
        ref = inv[off[i]:off[i + 1], off[i]:off[i + 1]]
        assert np.abs(G[i] - ref).max() <= TOL["solve_same_rel"] * np.abs(ref).max()


def small_sequence(leg_model, seed=5, n_frames=8):
    """A landmark smoothing graph: 8 frames, 10 landmarks each seen by a few frames, limbs,
    motion factors, priors; values perturbed from the truth."""
    from monotrack.solve.motion import Q as Qk, V, X as Xk, motion_factor

    rng = np.random.default_rng(seed)
    k = leg_model.n_dofs
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    sc, pm, em, _, _ = problem(leg_model, CAMERA, 6, n_points=10, n_edges=4)
    lm_ids = list(range(len(pm)))
    for f in range(n_frames):
        pose = sc.cam_T_model.retract(rng.normal(0, 0.01, 6))
        q = sc.dofs + rng.normal(0, 0.02, 3)
        values.insert(Xk(f), pose)
        values.insert(Qk(f), q)
        values.insert(V(f), rng.normal(0, 0.1, 6 + k))
        if f:
            graph.add(motion_factor(f - 1, f, k, 1 / 60, np.full(6 + k, 1.0)))
        # each frame sees a sliding subset of the landmarks (coupling frames 4 apart too)
        sel = [o for o in lm_ids if o % 4 in (f % 4, (f + 1) % 4)]
        err = LandmarkFrameError(leg_model, CAMERA,
                                 np.array([leg_model.part_index(pm[o].part) for o in sel]),
                                 sc.points_model[sel], tangent_bases(rng.normal(size=(len(sel), 3))),
                                 np.array([pm[o].pixel for o in sel]), em, 0.5, pose, q)
        graph.add(landmark_frame_factor(err, f, sel))
    for j in lm_ids:
        values.insert(L(j), rng.normal(0, 0.001, 2))
        graph.add(gtsam.PriorFactorVector(L(j), np.zeros(2), gtsam.noiseModel.Isotropic.Sigma(2, 0.02)))
    graph.add(gtsam.PriorFactorPose3(Xk(0), sc.cam_T_model, gtsam.noiseModel.Isotropic.Sigma(6, 0.05)))
    graph.add(gtsam.PriorFactorVector(V(0), np.zeros(6 + k), gtsam.noiseModel.Isotropic.Sigma(6 + k, 1.0)))
    graph.add(gtsam.PriorFactorVector(Qk(0), sc.dofs, gtsam.noiseModel.Isotropic.Sigma(k, 0.1)))
    return graph, values, list(range(n_frames)), k, [L(j) for j in lm_ids]


def test_frame_covariances_equal_gtsam_marginals(leg_model):
    """Twin: the banded Schur-complement covariances vs gtsam.Marginals on a small sequence."""
    from monotrack.solve.motion import Q as Qk, V, X as Xk
    from monotrack.track._estimator import _joint_covariance
    from monotrack.track._landmarks import frame_covariances

    graph, values, frames, k, lm_keys = small_sequence(leg_model)
    covs = frame_covariances(graph, values, frames, k, lm_keys)
    marg = gtsam.Marginals(graph, values)
    for f in frames:
        ref = _joint_covariance(marg, [Xk(f), Qk(f), V(f)], [6, k, 6 + k])
        assert np.abs(covs[f] - ref).max() <= 1e-8 * np.abs(ref).max()


@pytest.mark.parametrize("seed", [5, 6])
def test_schur_levenberg_marquardt_reaches_gtsams_optimum(leg_model, seed):
    """Twin: our Schur-complement LM and gtsam.LevenbergMarquardtOptimizer, same start."""
    from monotrack.solve.motion import Q as Qk, X as Xk
    from monotrack.track._landmarks import frame_covariances, schur_levenberg_marquardt

    graph, values, frames, k, lm_keys = small_sequence(leg_model, seed)
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-10)
    params.setAbsoluteErrorTol(1e-12)
    params.setMaxIterations(100)
    ref = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    ours, info = schur_levenberg_marquardt(graph, values, frames, k, lm_keys, rtol=1e-10,
                                           atol=1e-12, max_iterations=100)
    assert info["error_start"] > 2 * info["error_end"]  # it did move
    assert abs(graph.error(ours) - graph.error(ref)) <= 1e-8 * graph.error(ref)
    sd = np.sqrt(np.array([np.diag(c) for c in frame_covariances(graph, ref, frames, k, lm_keys)]))
    for f in frames:
        e = np.concatenate([ref.atPose3(Xk(f)).localCoordinates(ours.atPose3(Xk(f))),
                            ours.atVector(Qk(f)) - ref.atVector(Qk(f))])
        assert np.all(np.abs(e) <= 1e-4 * sd[f, :9])
