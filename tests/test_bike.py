"""The bicycle as a measurement (issue 16): crank and saddle factors (analytic Jacobians against
central differences on the manifold), the closed-form circle fit, the metric scale, the
sequence-static keys of a batch smoothing, the crank angle and cadence, bad input."""

from __future__ import annotations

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
