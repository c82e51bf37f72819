"""Forward kinematics and analytic Jacobians of the articulated model."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from conftest import TOL, random_tree_model
from monotrack.transforms import rotation_about_axis


def random_pose(rng) -> gtsam.Pose3:
    return gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(0, 1.0, 3)),
                       np.array([0.0, 0.0, 2.0]) + rng.normal(0, 0.3, 3))


def independent_fk(model, part, P, pose, q):
    """Textbook composition of docs/method.md §2, written separately from the library's loop."""
    names = model.chain(part)
    M = np.eye(4)
    for name in names:
        d = model.dofs[model.dof_index(name)]
        a = q[model.dof_index(name)]
        if d.type == "rotation":
            Tc = np.eye(4); Tc[:3, 3] = d.center
            R = np.eye(4); R[:3, :3] = rotation_about_axis(d.axis, a)
            M = M @ (Tc @ R @ np.linalg.inv(Tc))
        else:
            Tt = np.eye(4); Tt[:3, 3] = a * d.axis
            M = M @ Tt
    H = np.c_[P, np.ones(len(P))]
    return (pose.matrix() @ M @ H.T).T[:, :3]


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("chain", [False, True])
def test_fk_matches_independent_composition(seed, chain):
    rng = np.random.default_rng(seed)
    model = random_tree_model(rng, n_parts=6, dofs_per_joint=3, chain=chain)
    pose = random_pose(rng)
    q = rng.normal(0, 1.0, model.n_dofs)
    for part in model.part_names:
        P = rng.normal(0, 0.3, (7, 3))
        got = model.transform_points(part, P, pose, q)
        np.testing.assert_allclose(got, independent_fk(model, part, P, pose, q),
                                   atol=TOL["fk_abs"])


def test_fk_accepts_matrix_and_pose3_and_part_indices(rng):
    model = random_tree_model(rng)
    pose = random_pose(rng)
    q = rng.normal(size=model.n_dofs)
    P = rng.normal(size=(10, 3))
    idx = rng.integers(0, len(model.part_names), 10)
    a = model.transform_points(idx, P, pose, q)
    b = model.transform_points(idx, P, pose.matrix(), q)
    np.testing.assert_allclose(a, b, atol=1e-14)
    for i in range(10):
        np.testing.assert_allclose(
            a[i], model.transform_points(model.part_names[idx[i]], P[i:i + 1], pose, q)[0],
            atol=1e-14)


def test_zero_dofs_is_rigid(rng):
    model = random_tree_model(rng)
    pose = random_pose(rng)
    P = rng.normal(size=(5, 3))
    for part in model.part_names:
        got = model.transform_points(part, P, pose, model.zero_dofs())
        np.testing.assert_allclose(got, P @ pose.rotation().matrix().T + pose.translation(),
                                   atol=1e-14)


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
@pytest.mark.parametrize("chain", [False, True])
def test_jacobian_matches_central_differences_on_the_manifold(seed, chain):
    rng = np.random.default_rng(100 + seed)
    model = random_tree_model(rng, n_parts=6, dofs_per_joint=3, chain=chain)
    pose = random_pose(rng)
    q = rng.normal(0, 1.0, model.n_dofs)
    idx = rng.integers(0, len(model.part_names), 20)
    idx[0] = len(model.part_names) - 1  # the deepest part of a chain
    P = rng.normal(0, 0.3, (20, 3))
    P_c, J = model.transform_points_jacobian(idx, P, pose, q)
    np.testing.assert_allclose(P_c, model.transform_points(idx, P, pose, q), atol=1e-14)
    h = 1e-6
    J_num = np.zeros_like(J)
    for c in range(6):
        xi = np.zeros(6); xi[c] = h
        plus = model.transform_points(idx, P, pose.retract(xi), q)
        minus = model.transform_points(idx, P, pose.retract(-xi), q)
        J_num[:, :, c] = (plus - minus) / (2 * h)
    for s in range(model.n_dofs):
        dq = np.zeros(model.n_dofs); dq[s] = h
        plus = model.transform_points(idx, P, pose, q + dq)
        minus = model.transform_points(idx, P, pose, q - dq)
        J_num[:, :, 6 + s] = (plus - minus) / (2 * h)
    np.testing.assert_allclose(J, J_num, atol=TOL["jacobian_abs"])
    # DOFs not on a point's chain have zero columns
    for i in range(20):
        chain_names = set(model.chain(model.part_names[idx[i]]))
        for s, name in enumerate(model.dof_names):
            if name not in chain_names:
                assert np.all(J[i, :, 6 + s] == 0.0)


def test_wrong_dof_shape_is_a_clear_error(rng):
    model = random_tree_model(rng)
    with pytest.raises(ValueError, match=r"Expected dofs with shape \(8,\)"):
        model.transform_points("p1", np.zeros((1, 3)), gtsam.Pose3(), np.zeros(3))
    with pytest.raises(ValueError, match="unknown part 'nope'"):
        model.transform_points("nope", np.zeros((1, 3)), gtsam.Pose3(), model.zero_dofs())
    with pytest.raises(ValueError, match=r"shape \(4, 4\)"):
        model.transform_points("p1", np.zeros((1, 3)), np.eye(3), model.zero_dofs())
