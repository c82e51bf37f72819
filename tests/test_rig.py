"""Camera rigs (issue 19): rig.json I/O and validation, per-camera factors on world_T_model
(Jacobians against central differences on the manifold), and an axial rotation that two views
recover and one view cannot."""

from __future__ import annotations

import json

import gtsam
import numpy as np
import pytest
import trimesh

from conftest import CAMERA, CAMERA_DIST, TOL
from monotrack.camera import Rig, RigCamera, load_rig, save_rig
from monotrack.errors import InputError
from monotrack.model import ArticulatedModel, Dof, Part
from monotrack.solve import EdgeMatch, KeypointMatch, frame_factors, keypoint_factors
from monotrack.solve._scenario import make_scenario, synthetic_matches
from test_factors import numeric_jacobian

X, Q = gtsam.symbol("x", 0), gtsam.symbol("q", 0)


def look_at(center, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """cam_T_world of a camera at ``center`` looking at ``target`` (OpenCV axes, y down)."""
    z = np.asarray(target, float) - np.asarray(center, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R @ np.asarray(center, float)
    return T


#: a side camera (optical axis along world +Y) and a front camera (along world -X), 2 m from
#: the world origin, world Z up
SIDE = look_at((0.0, -2.0, 0.0), (0.0, 0.0, 0.0))
FRONT = look_at((2.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def two_camera_rig() -> Rig:
    return Rig((RigCamera("side", CAMERA, SIDE), RigCamera("front", CAMERA_DIST, FRONT, 3)),
               fps=60.0, world="test world, Z up")


# ------------------------------------------------------------------------------ rig.json
def test_rig_round_trip(tmp_path):
    rig = two_camera_rig()
    save_rig(rig, tmp_path / "rig.json")
    back = load_rig(tmp_path / "rig.json")
    assert back.names == ["side", "front"]
    assert back.fps == 60.0 and back.world == "test world, Z up"
    assert back[1].frame_offset == 3 and back[0].frame_offset == 0
    assert back[1].camera == CAMERA_DIST
    np.testing.assert_array_equal(back[0].cam_T_world, SIDE)
    # the optical centre and the composition
    np.testing.assert_allclose(back[0].center_world, [0.0, -2.0, 0.0], atol=1e-12)
    wTm = gtsam.Pose3(gtsam.Rot3.Expmap([0.1, -0.2, 0.3]), [0.05, 0.02, -0.1])
    cTm = back[1].cam_T_model(wTm)
    np.testing.assert_allclose(cTm.matrix(), FRONT @ wTm.matrix(), atol=1e-12)
    np.testing.assert_allclose(back[1].world_T_model(cTm).matrix(), wTm.matrix(), atol=1e-12)


def test_rig_accepts_r_t_form(tmp_path):
    d = two_camera_rig().to_dict()
    T = np.array(d["cameras"][0]["cam_T_world"])
    d["cameras"][0]["cam_T_world"] = {"R": T[:3, :3].tolist(), "t": T[:3, 3].tolist()}
    (tmp_path / "rig.json").write_text(json.dumps(d))
    np.testing.assert_array_equal(load_rig(tmp_path / "rig.json")[0].cam_T_world, SIDE)


def _bad(tmp_path, edit):
    d = two_camera_rig().to_dict()
    edit(d)
    p = tmp_path / "rig.json"
    p.write_text(json.dumps(d))
    with pytest.raises(InputError) as e:
        load_rig(p)
    assert str(p) in str(e.value)
    return e.value


def test_rig_bad_input_names_file_and_field(tmp_path):
    e = _bad(tmp_path, lambda d: d.pop("cameras"))
    assert e.field == "cameras" and "missing" in e.reason
    e = _bad(tmp_path, lambda d: d.update(cameras=[]))
    assert e.field == "cameras"
    e = _bad(tmp_path, lambda d: d["cameras"][1].pop("cam_T_world"))
    assert e.field == "cameras[1].cam_T_world" and "missing" in e.reason
    e = _bad(tmp_path, lambda d: d["cameras"][1].pop("fx"))
    assert e.field == "cameras[1].fx"
    e = _bad(tmp_path, lambda d: d["cameras"][1].update(name="side"))
    assert e.field == "cameras[1].name" and "duplicate" in e.reason

    def scaled(d):  # a scale is not a rotation
        T = np.array(d["cameras"][0]["cam_T_world"])
        T[:3, :3] *= 1.01
        d["cameras"][0]["cam_T_world"] = T.tolist()
    e = _bad(tmp_path, scaled)
    assert e.field == "cameras[0].cam_T_world" and "rotation" in e.reason

    def reflected(d):
        T = np.array(d["cameras"][0]["cam_T_world"])
        T[0, :3] *= -1.0
        d["cameras"][0]["cam_T_world"] = T.tolist()
    e = _bad(tmp_path, reflected)
    assert "det" in e.reason

    def millimetres(d):
        T = np.array(d["cameras"][0]["cam_T_world"])
        T[:3, 3] *= 1000.0
        d["cameras"][0]["cam_T_world"] = T.tolist()
    e = _bad(tmp_path, millimetres)
    assert "millimetres" in e.reason
    e = _bad(tmp_path, lambda d: d["cameras"][0].update(frame_offset=1.5))
    assert e.field == "cameras[0].frame_offset"
    e = _bad(tmp_path, lambda d: d["cameras"][0].update(fps=-2))
    assert e.field == "cameras[0].fps"
    e = _bad(tmp_path, lambda d: d["cameras"][0].update(color="red"))
    assert e.field == "cameras[0].color"


def test_rig_nan_is_refused(tmp_path):
    d = two_camera_rig().to_dict()
    p = tmp_path / "rig.json"
    d["cameras"][1]["cam_T_world"][0][3] = float("nan")
    text = json.dumps(d)  # Python writes NaN, as many tools do
    assert "NaN" in text
    p.write_text(text)
    with pytest.raises(InputError) as e:
        load_rig(p)
    assert str(p) in str(e.value) and "cameras[1].cam_T_world" in str(e.value)


def test_rig_in_code_checks():
    with pytest.raises(InputError, match="duplicate"):
        Rig((RigCamera("a", CAMERA, SIDE), RigCamera("a", CAMERA, FRONT)))
    with pytest.raises(InputError, match="rotation"):
        RigCamera("a", CAMERA, np.diag([1.0, 1.0, 2.0, 1.0]))
    with pytest.raises(InputError, match="at least one"):
        Rig(())


# ------------------------------------------------------------------------------ factors
def _numeric_jacobian(factor, pose, q):
    """test_factors' central differences on the manifold of the factor's unwhitened error."""
    def err(T, qq):
        v = gtsam.Values()
        v.insert(X, gtsam.Pose3(T))
        v.insert(Q, qq)
        return factor.unwhitenedError(v)
    return numeric_jacobian(err, pose, q)


def _factor_error_and_jacobian(factor, pose, q):
    values = gtsam.Values()
    values.insert(X, pose)
    values.insert(Q, q)
    lin = factor.linearize(values)
    A, b = lin.jacobian()
    return -b, A


@pytest.mark.parametrize("camera_name", ["side", "front"])
def test_frame_factor_of_a_rig_camera(leg_model, camera_name):
    """The factor on world_T_model equals the monocular factor at cam_T_world · world_T_model
    (error and Jacobian), and its Jacobian matches central differences on the manifold."""
    rig = two_camera_rig()
    rc = rig[rig.names.index(camera_name)]
    rng = np.random.default_rng(7)
    wTm = gtsam.Pose3(gtsam.Rot3.Expmap([0.2, -0.1, 0.4]), [0.03, -0.02, 0.35])
    q = np.array([0.7, 0.1, -0.05])
    cTm = rc.cam_T_model(wTm)
    sc = make_scenario(leg_model, cTm, q, 12, 4, rng)
    pm, em = synthetic_matches(leg_model, rc.camera, sc, 0.5, rng)
    rig_f = frame_factors(leg_model, rc.camera, pm, em, X, Q, 0.5, cam_T_model=cTm, dofs=q,
                          cam_T_world=rc.cam_T_world)[0]
    mono_f = frame_factors(leg_model, rc.camera, pm, em, X, Q, 0.5, cam_T_model=cTm, dofs=q)[0]
    e_rig, H_rig = _factor_error_and_jacobian(rig_f, wTm, q)
    e_mono, H_mono = _factor_error_and_jacobian(mono_f, cTm, q)
    np.testing.assert_allclose(e_rig, e_mono, rtol=TOL["solve_same_rel"], atol=1e-12)
    scale = np.abs(H_mono).max()
    np.testing.assert_allclose(H_rig, H_mono, atol=TOL["solve_same_rel"] * scale)

    num = _numeric_jacobian(rig_f, wTm, q)
    np.testing.assert_allclose(H_rig, num, atol=TOL["solve_jacobian_rel"] * scale)
    # the wrong composition (world_T_model · cam_T_world, or the inverse extrinsics) is not it
    wrong = frame_factors(leg_model, rc.camera, pm, em, X, Q, 0.5, cam_T_model=cTm, dofs=q,
                          cam_T_world=np.linalg.inv(rc.cam_T_world))[0]
    assert np.abs(_factor_error_and_jacobian(wrong, wTm, q)[0] - e_rig).max() > 1.0


def test_keypoint_factor_of_a_rig_camera(leg_model):
    rig = two_camera_rig()
    rc = rig[1]  # the distorted one
    wTm = gtsam.Pose3(gtsam.Rot3.Expmap([0.2, -0.1, 0.4]), [0.03, -0.02, 0.35])
    q = np.array([0.7, 0.1, -0.05])
    cTm = rc.cam_T_model(wTm)
    rng = np.random.default_rng(3)
    matches = []
    for name, lm in leg_model.landmarks.items():
        P = leg_model.transform_points(lm.part, lm.point[None], cTm, q)
        px, ok = rc.camera.project(P)
        assert ok[0]
        matches.append(KeypointMatch(name, lm.part, lm.point, px[0] + rng.normal(0, 3.0, 2),
                                     2.0))
    rig_f = keypoint_factors(leg_model, rc.camera, matches, X, Q, loss="huber",
                             cam_T_world=rc.cam_T_world)[0]
    mono_f = keypoint_factors(leg_model, rc.camera, matches, X, Q, loss="huber")[0]
    e_rig, H_rig = _factor_error_and_jacobian(rig_f, wTm, q)
    e_mono, H_mono = _factor_error_and_jacobian(mono_f, cTm, q)
    np.testing.assert_allclose(e_rig, e_mono, rtol=TOL["solve_same_rel"], atol=1e-12)

    num = _numeric_jacobian(rig_f, wTm, q)
    scale = np.abs(H_rig).max()
    np.testing.assert_allclose(H_rig, num, atol=TOL["solve_jacobian_rel"] * scale)
    np.testing.assert_allclose(H_rig, H_mono, atol=TOL["solve_same_rel"] * scale)


# ------------------------------------------------------------------------------ observability
RADIUS = 0.05


def bent_leg_model() -> ArticulatedModel:
    """Two cylinders (radius 5 cm, 40 cm): a thigh along model -Z from the origin and a shank
    hinged at the knee (0, 0, -0.4) about model Y: a leg reduced to what its silhouette is."""
    thigh = trimesh.creation.cylinder(radius=RADIUS, height=0.4, sections=48)
    thigh.apply_translation([0.0, 0.0, -0.2])
    shank = thigh.copy()
    shank.apply_translation([0.0, 0.0, -0.4])
    return ArticulatedModel("bent", [Part("thigh", thigh, None), Part("shank", shank, "thigh")],
                            [Dof("knee", "rotation", "shank", np.array([0.0, 1.0, 0.0]),
                                 np.array([0.0, 0.0, -0.4]))])


#: the knee's flexion (rad): the shank swings in the model XZ plane, the side camera's image
#: plane at the world pose identity
FLEXION = 0.9


def _limbs(model, rc: RigCamera, wTm: gtsam.Pose3, q, rng, sigma) -> list[EdgeMatch]:
    """The two limbs (outline generators) of each cylinder as this camera sees them: the lines
    offset by ±radius from the axis across the viewing direction, as EdgeMatches (rest-frame
    model ends, image ends at the exact projections plus noise)."""
    kin = model.kinematics(wTm, q)  # world-frame part transforms
    out = []
    for i, name in enumerate(model.part_names):
        T = kin.cam_T_parts[i]
        top = np.array([0.0, 0.0, -0.4 * i - 0.02])
        bottom = np.array([0.0, 0.0, -0.4 * i - 0.38])
        a_w, b_w = T[:3, :3] @ top + T[:3, 3], T[:3, :3] @ bottom + T[:3, 3]
        axis = (b_w - a_w) / np.linalg.norm(b_w - a_w)
        view = 0.5 * (a_w + b_w) - rc.center_world
        across = np.cross(axis, view)
        across /= np.linalg.norm(across)
        for s in (-1.0, 1.0):
            ends_w = np.array([a_w, b_w]) + s * RADIUS * across
            ends_rest = (ends_w - T[:3, 3]) @ T[:3, :3]
            cam = (rc.cam_T_world[:3, :3] @ ends_w.T).T + rc.cam_T_world[:3, 3]
            px, ok = rc.camera.project(cam)
            assert ok.all()
            px = px + rng.normal(0.0, sigma, (2, 2))
            out.append(EdgeMatch(name, ends_rest[0], ends_rest[1], px[0], px[1]))
    return out


def _solve(model, views, start, q0, sigma):
    graph = gtsam.NonlinearFactorGraph()
    for rc, edges in views:
        for f in frame_factors(model, rc.camera, (), edges, X, Q, sigma,
                               cam_T_world=rc.cam_T_world):
            graph.push_back(f)
    values = gtsam.Values()
    values.insert(X, start)
    values.insert(Q, np.array(q0, float))
    result = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()
    cov = gtsam.Marginals(graph, result).jointMarginalCovariance([X, Q]).fullMatrix()
    return result.atPose3(X), result.atVector(Q), cov, graph


def _axial(truth: gtsam.Pose3, est: gtsam.Pose3) -> float:
    """The estimate's rotation error about the thigh's own axis (model Z), rad."""
    return float(gtsam.Rot3.Logmap(truth.rotation().between(est.rotation()))[2])


def test_two_views_recover_the_axial_rotation_one_view_cannot():
    """A bent leg of two cylinders seen by its limbs only (a silhouette). Turned about the
    thigh's own axis, the shank swings across the side camera's optical axis: the side view sees
    that turn only through perspective (the near-gauge of docs/motion.md) while the front view
    sees it across its image. The side view alone leaves the axial rotation over ten times less
    certain than both views (11.8 against 0.32 deg here); both views recover a 3 deg axial
    error exactly from noise-free limbs; the extrinsics applied the wrong way round do not fit
    the same truth."""
    model = bent_leg_model()
    rig = two_camera_rig()
    truth, q = gtsam.Pose3(), np.array([FLEXION])
    rng = np.random.default_rng(0)
    views = [(rc, _limbs(model, rc, truth, q, rng, 0.0)) for rc in (rig[0], rig[1])]
    start = truth.compose(gtsam.Pose3(gtsam.Rot3.Rz(np.radians(3.0)), [0.004, -0.003, 0.002]))
    two, q_two, cov_two, _ = _solve(model, views, start, q + 0.03, 0.5)
    _, _, cov_one, _ = _solve(model, views[:1], start, q + 0.03, 0.5)
    # joint covariance [X (rotation first, model frame), Q]: index 2 is the thigh's axis
    sd_two, sd_one = np.sqrt(cov_two[2, 2]), np.sqrt(cov_one[2, 2])
    assert sd_one > 10.0 * sd_two, (sd_one, sd_two)
    assert abs(_axial(truth, two)) < TOL["solve_noise_free_abs"]
    assert np.abs(two.translation() - truth.translation()).max() < TOL["solve_noise_free_abs"]
    assert abs(q_two[0] - FLEXION) < TOL["solve_noise_free_abs"]
    # the extrinsics inverted: the graph at the truth does not fit (the composition matters)
    bad = gtsam.NonlinearFactorGraph()
    for rc, edges in views:
        for f in frame_factors(model, rc.camera, (), edges, X, Q, 0.5,
                               cam_T_model=rc.cam_T_model(truth), dofs=q,
                               cam_T_world=np.linalg.inv(rc.cam_T_world)):
            bad.push_back(f)
    v = gtsam.Values()
    v.insert(X, truth)
    v.insert(Q, q)
    assert bad.error(v) > 1e3


def test_two_views_recover_the_axial_rotation_with_noise():
    """The same with 0.5 px noise over 20 seeded draws: both views' axial errors stay within
    4 of their reported sigmas and are several times smaller than the side view's alone."""
    model = bent_leg_model()
    rig = two_camera_rig()
    truth, q = gtsam.Pose3(), np.array([FLEXION])
    e_one, e_two, z_two = [], [], []
    for seed in range(20):
        rng = np.random.default_rng(seed)
        views = [(rc, _limbs(model, rc, truth, q, rng, 0.5)) for rc in (rig[0], rig[1])]
        start = truth.compose(gtsam.Pose3(gtsam.Rot3.Rz(np.radians(3.0)), [0.0, 0.0, 0.0]))
        two, _, cov_two, _ = _solve(model, views, start, q, 0.5)
        one, _, _, _ = _solve(model, views[:1], start, q, 0.5)
        e_two.append(_axial(truth, two))
        z_two.append(e_two[-1] / np.sqrt(cov_two[2, 2]))
        e_one.append(_axial(truth, one))
    assert np.max(np.abs(z_two)) < 4.0, z_two
    rms_one, rms_two = np.sqrt(np.mean(np.square(e_one))), np.sqrt(np.mean(np.square(e_two)))
    assert rms_one > 3.0 * rms_two, (np.degrees(rms_one), np.degrees(rms_two))
