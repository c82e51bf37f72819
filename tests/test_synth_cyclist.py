"""The cyclist scene: bicycle geometry and the exact pedalling kinematics of the lower body."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from conftest import TOL
from monotrack.model import load_model
from monotrack.synth import BicycleGeometry, CadenceProfile, CyclistParams, CyclistScene
from monotrack.synth._cyclist import _euler3, _two_axis
from monotrack.transforms import rotation_about_axis

BODY = Path(__file__).resolve().parents[1] / "data" / "models" / "lower_body"
LEG = Path(__file__).resolve().parents[1] / "data" / "models" / "leg"
FPS = 30.0
KIN = TOL["synth_kinematics_abs"]
EXACT = TOL["synth_exact_abs"]


@pytest.fixture(scope="module")
def body():
    return load_model(BODY)


@pytest.fixture(scope="module")
def scene(body):
    return CyclistScene(body, CadenceProfile.draw([7, 4], 20.0))


@pytest.fixture(scope="module")
def sequence(scene):
    """20 s at 30 fps: times, poses, DOFs and every landmark in the world frame."""
    t = np.arange(int(20 * FPS)) / FPS
    T, q = scene.poses(t)
    m = scene.model
    names = list(m.landmarks)
    part = np.array([m.part_index(m.landmarks[n].part) for n in names])
    pts = np.array([m.landmarks[n].point for n in names])
    world = np.array([m.points_cam(m.kinematics(T[i], q[i]), part, pts) for i in range(len(t))])
    return t, T, q, {n: world[:, j] for j, n in enumerate(names)}


def test_pedal_spindles_on_their_crank_circles(scene, sequence):
    t, _, _, lms = sequence
    g = scene.bike
    phi = scene.crank_angle(t)
    for sfx, y, a in (("_r", -g.pedal_y, phi), ("_l", g.pedal_y, phi + np.pi)):
        P = lms["pedal_spindle" + sfx]
        np.testing.assert_allclose(P[:, 1], y, atol=KIN)
        np.testing.assert_allclose(np.hypot(P[:, 0], P[:, 2]), g.crank_length, atol=KIN)
        # at the crank's angle from top dead centre, forwards at the top
        np.testing.assert_allclose(P[:, 0], g.crank_length * np.sin(a), atol=KIN)
        np.testing.assert_allclose(P[:, 2], g.crank_length * np.cos(a), atol=KIN)


def test_cranks_are_opposed(sequence):
    _, _, _, lms = sequence
    R, L = lms["pedal_spindle_r"], lms["pedal_spindle_l"]
    np.testing.assert_allclose(L[:, [0, 2]], -R[:, [0, 2]], atol=KIN)
    assert np.ptp(R[:, 0]) > 0.3  # the cranks do turn


def test_pelvis_sways_about_its_rest_point_above_the_saddle(scene, sequence):
    _, T, _, lms = sequence
    p = scene.params
    d = lms["mid_hip"] - scene.mid_hip_world0
    assert np.all(np.abs(d) <= np.array(p.pelvis_sway) + EXACT)
    assert np.all(np.ptp(d, axis=0) > np.array(p.pelvis_sway))  # it sways on every axis
    saddle = np.array(scene.bike.saddle_top)
    np.testing.assert_allclose(scene.mid_hip_world0 - saddle,
                               [-p.saddle_offset_x, 0.0, p.saddle_drop], atol=EXACT)
    # orientation: the tilt about Y plus rocking bounded by the amplitudes
    tilt = np.degrees(np.arctan2(T[:, 0, 2], T[:, 2, 2]))
    bound = p.pelvis_pitch_deg + p.pelvis_roll_deg + p.pelvis_yaw_deg
    assert np.all(np.abs(tilt - p.pelvis_tilt_deg) <= bound)
    # the seat line passes through the bottom bracket
    seat = scene.bike.seat_direction
    np.testing.assert_allclose(np.cross(scene.mid_hip_world0, seat), 0.0, atol=EXACT)


def test_ankle_on_its_toe_down_law_and_knee_solves_the_distance(scene, sequence):
    t, _, q, lms = sequence
    phi = scene.crank_angle(t)
    for side, sfx in (("right", "_r"), ("left", "_l")):
        np.testing.assert_allclose(lms["ankle_center" + sfx],
                                   scene.ankle_target_at(phi, side), atol=KIN)
    # the saddle rule: knee flexion is the chosen minimum at the most extended point
    kf = q[:, scene.model.dof_index("knee_flexion_r")]
    assert abs(np.degrees(kf.min()) - scene.params.min_knee_flexion_deg) < 0.5
    assert np.degrees(kf.max()) > 100.0


def test_dofs_within_limits_over_a_whole_sequence(scene, sequence):
    _, _, q, _ = sequence
    m = scene.model
    assert m.limit_violations(q.min(axis=0)) == []
    assert m.limit_violations(q.max(axis=0)) == []
    # every DOF moves (nothing is frozen at 0)
    assert np.all(np.ptp(q, axis=0) > np.radians(1.0))


def test_left_leg_mirrors_the_right_half_a_turn_later(body):
    params = CyclistParams(pelvis_sway=(0.003, 0.0, 0.004), pelvis_roll_deg=0.0,
                           pelvis_yaw_deg=0.0)
    sc = CyclistScene(body, CadenceProfile((0.0,), (60.0,)), params)
    phi = np.radians(np.arange(0.0, 360.0, 15.0))
    _, q_now = sc.poses_at(phi)
    _, q_half = sc.poses_at(phi + np.pi)
    names = body.dof_names
    for n in names:
        if n.endswith("_r"):
            # the pelvis's X/Z sway and pitch repeat every half turn, so the two legs are
            # mirror images half a turn apart
            np.testing.assert_allclose(q_half[:, names.index(n[:-2] + "_l")],
                                       q_now[:, names.index(n)], atol=KIN)


def test_cadence_within_bounds_and_not_periodic():
    prof = CadenceProfile.draw([3, 4], 60.0, rpm_range=(50.0, 110.0))
    t = np.linspace(0.0, 60.0, 60001)
    rpm = prof.rpm(t)
    assert rpm.min() >= 50.0 and rpm.max() <= 110.0
    assert np.ptp(rpm) > 20.0
    # the crank angle is the integral of the cadence (central differences)
    phi = prof.crank_angle(t)
    dphi = np.gradient(phi, t)[1:-1]
    np.testing.assert_allclose(dphi, 2 * np.pi / 60.0 * rpm[1:-1],
                               rtol=TOL["synth_cadence_diff_rel"])
    # crank turns do not repeat: their durations spread
    turns = np.interp(2 * np.pi * np.arange(1, int(phi[-1] / (2 * np.pi))), phi, t)
    periods = np.diff(turns)
    assert periods.std() > 0.05 and periods.max() - periods.min() > 0.2
    # continuous and smooth at the knots
    for k in prof.knot_times[1:-1]:
        e = 1e-7
        assert abs(prof.rpm(k + e) - prof.rpm(k - e)) < 1e-4
        assert abs(prof.crank_angle(k + e) - prof.crank_angle(k - e)) < 1e-5


def test_constant_cadence_is_linear():
    prof = CadenceProfile((0.0,), (90.0,), phase0_deg=30.0)
    t = np.linspace(-1.0, 5.0, 13)
    np.testing.assert_allclose(prof.crank_angle(t), math.radians(30.0) + 3 * np.pi * t,
                               atol=EXACT)


def test_cadence_is_seeded():
    a = CadenceProfile.draw([1, 4], 30.0)
    assert a == CadenceProfile.draw([1, 4], 30.0)
    assert a != CadenceProfile.draw([2, 4], 30.0)


def test_scene_is_deterministic(body, scene):
    other = CyclistScene(body, CadenceProfile.draw([7, 4], 20.0))
    t = np.array([0.0, 1.3, 7.7])
    for x, y in zip(scene.poses(t), other.poses(t)):
        np.testing.assert_array_equal(x, y)


def test_bike_poses_follow_crank_and_feet(scene, sequence):
    t, T, q, lms = sequence
    sel = slice(0, 60, 7)
    poses = scene.bike_poses(t[sel], T[sel], q[sel])
    g = scene.bike
    for key, sfx, side in (("pedal_r", "_r", "right"), ("pedal_l", "_l", "left")):
        np.testing.assert_allclose(poses[key][:, :3, 3], lms["pedal_spindle" + sfx][sel],
                                   atol=KIN)
        # the crankset frame carries the pedal centre
        crank = poses["crankset"]
        P = np.einsum("nij,j->ni", crank[:, :3, :3], g.pedal_spindle_crankset(side))
        np.testing.assert_allclose(P, lms["pedal_spindle" + sfx][sel], atol=KIN)
    np.testing.assert_allclose(poses["wheel_rear"][:, :3, 3], g.rear_axle[None].repeat(9, 0))
    np.testing.assert_array_equal(poses["frame"], np.tile(np.eye(4), (9, 1, 1)))


def test_bicycle_geometry_is_consistent():
    from monotrack.synth import bicycle_meshes

    g = BicycleGeometry()
    # both wheels touch the same ground plane
    assert g.rear_axle[2] == pytest.approx(g.front_axle[2])
    assert g.rear_axle[2] + g.bb_height == pytest.approx(g.wheel_radius)
    assert np.linalg.norm(g.rear_axle) == pytest.approx(g.chainstay)
    assert 0.95 < g.front_axle[0] - g.rear_axle[0] < 1.05  # a road bike's wheelbase
    meshes = bicycle_meshes(g)
    for group in meshes.values():
        for _, mesh in group:
            assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    V = np.asarray(meshes["wheel_rear"][0][1].vertices)
    assert np.hypot(V[:, 0], V[:, 2]).max() == pytest.approx(g.wheel_radius,
                                                             abs=TOL["synth_bike_mesh_abs"])


def test_euler_and_two_axis_solves_are_exact():
    rng = np.random.default_rng(5)
    for axes in (np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], float),
                 np.array([[0, -1, 0], [-1, 0, 0], [0, 0, -1]], float)):
        for _ in range(20):
            th = rng.uniform(-1.2, 1.2, 3)
            R = (rotation_about_axis(axes[0], th[0]) @ rotation_about_axis(axes[1], th[1])
                 @ rotation_about_axis(axes[2], th[2]))
            np.testing.assert_allclose(_euler3(axes, R), th, atol=EXACT)
            s = rng.normal(size=3)
            s /= np.linalg.norm(s)
            v = rotation_about_axis(axes[0], th[0]) @ rotation_about_axis(axes[1], th[1]) @ s
            t1, t2 = _two_axis(axes[0], axes[1], s, v)
            got = rotation_about_axis(axes[0], t1) @ rotation_about_axis(axes[1], t2) @ s
            np.testing.assert_allclose(got, v, atol=EXACT)


def test_rejects_a_model_without_the_lower_body():
    leg = load_model(LEG)
    with pytest.raises(ValueError, match="mid_hip"):
        CyclistScene(leg, CadenceProfile((0.0,), (60.0,)))


def test_rejects_bad_cadence_knots():
    with pytest.raises(ValueError, match="increasing"):
        CadenceProfile((0.0, 0.0), (60.0, 70.0))
    with pytest.raises(ValueError, match="same length"):
        CadenceProfile((0.0, 1.0), (60.0,))
    with pytest.raises(ValueError, match="low <= high"):
        CadenceProfile.draw(0, 10.0, rpm_range=(100.0, 50.0))


# ---------------------------------------------------------------------------- rendering
SIZE = (320, 240)
N_FRAMES = 5
RIGHT = ("thigh_r", "shank_r", "foot_r")
LEFT = ("thigh_l", "shank_l", "foot_l")


def _fill(camera, meshes_and_poses, sub: int = 5) -> np.ndarray:
    """Silhouette of posed meshes drawn by OpenCV on a finer grid (independent of render)."""
    import cv2

    H, W = camera.height, camera.width
    fine = np.zeros((H * sub, W * sub), np.uint8)
    for mesh, T in meshes_and_poses:
        V = np.asarray(mesh.vertices, float) @ T[:3, :3].T + T[:3, 3]
        px, valid = camera.project(V)
        assert valid.all()
        px_fine = (px + 0.5) * sub - 0.5
        for tri in np.round(px_fine[np.asarray(mesh.faces)] * 16).astype(np.int32):
            cv2.fillConvexPoly(fine, tri, 1, lineType=cv2.LINE_8, shift=4)
    c = sub // 2
    return fine[c::sub, c::sub].astype(bool)


@pytest.fixture(scope="module")
def cyclist_seq(tmp_path_factory):
    from monotrack.synth import SynthConfig, write_sequence

    out = tmp_path_factory.mktemp("cyclist")
    cfg = SynthConfig(scene="cyclist", frames=N_FRAMES, fps=60.0, seed=3, width=SIZE[0],
                      height=SIZE[1], noise_sigma=0.0, output="png")
    meta = write_sequence(cfg, out, workers=1)
    return out, cfg, meta


def test_cyclist_truth_round_trips(cyclist_seq):
    import csv

    from monotrack.camera import load_camera
    from monotrack.synth import make_synthesizer
    from monotrack.transforms import pose3_from_rvec_tvec

    out, cfg, meta = cyclist_seq
    with open(out / "truth.csv") as f:
        rows = list(csv.reader(f))
    model = load_model(out / "model")
    assert rows[0] == ["frame", "time", "rx", "ry", "rz", "tx", "ty", "tz", *model.dof_names]
    assert len(model.dof_names) == 16 and len(rows) == N_FRAMES + 1
    synth = make_synthesizer(cfg)
    times = np.array([float(r[1]) for r in rows[1:]])
    T, Q = synth.truth(times)
    cam = load_camera(out / "camera.json")
    assert (cam.width, cam.height) == SIZE
    cam_T_world = np.array(meta["camera"]["cam_T_world"])
    world_T_cam = np.linalg.inv(cam_T_world)
    L = meta["scene"]["bicycle"]["crank_length"]
    for k, r in enumerate(rows[1:]):
        vals = [float(x) for x in r[2:]]
        P = pose3_from_rvec_tvec(vals[:3], vals[3:6]).matrix()
        np.testing.assert_allclose(P, T[k], atol=EXACT)
        np.testing.assert_array_equal(np.array(vals[6:]), Q[k])
        # the written files alone put both pedal spindles on their crank circles
        for sfx in ("_r", "_l"):
            lm = model.landmarks["pedal_spindle" + sfx]
            p = world_T_cam[:3, :3] @ model.transform_points(lm.part, lm.point[None], P,
                                                             vals[6:])[0] + world_T_cam[:3, 3]
            assert np.hypot(p[0], p[2]) == pytest.approx(L, abs=KIN)


def test_meta_records_bike_and_cadence(cyclist_seq):
    import csv

    out, _, meta = cyclist_seq
    sc = meta["scene"]
    assert sc["bicycle"]["crank_length"] == 0.1725
    assert sc["bicycle"]["saddle_top"][2] > 0.5
    assert meta["config"]["clothing"] == "tights"
    assert meta["config"]["cadence_range"] == [50.0, 110.0]
    prof = CadenceProfile(tuple(sc["cadence"]["knot_times_s"]), tuple(sc["cadence"]["knot_rpm"]),
                          sc["cadence"]["phase0_deg"])
    assert all(50.0 <= c <= 110.0 for c in prof.knot_rpm)
    with open(out / "crank.csv") as f:
        rows = list(csv.reader(f))[1:]
    t = np.array([float(r[1]) for r in rows])
    np.testing.assert_array_equal(prof.crank_angle(t), [float(r[2]) for r in rows])
    np.testing.assert_array_equal(prof.rpm(t), [float(r[3]) for r in rows])
    assert {m["group"] for m in sc["meshes"]} == {"frame", "crankset", "pedal_r", "pedal_l",
                                                  "wheel_front", "wheel_rear"}


def test_near_leg_occludes_the_frame_and_the_far_leg_is_partly_hidden(cyclist_seq):
    import cv2

    from monotrack.render import render
    from monotrack.synth import make_synthesizer

    _, cfg, _ = cyclist_seq
    synth = make_synthesizer(cfg)
    model = synth.model
    cam = synth.render_camera
    times = synth.frame_times()
    T, Q = synth.truth(times)
    n = len(model.part_names)
    tube = [j for j, (g, m, _, _) in enumerate(synth.bike_meshes) if m == "frame"]
    right = [model.part_index(p) for p in RIGHT]
    left = [model.part_index(p) for p in LEFT]
    overlap_won, overlap_all, far_seen, far_all, far_by_bike = 0, 0, 0, 0, 0
    for k in range(N_FRAMES):
        extras = synth.extra_meshes(times[k], T[k], Q[k])
        kin = model.kinematics(T[k], Q[k])
        r = render(model, cam, T[k], Q[k], extra_meshes=extras)
        pid = r.part_id
        near = _fill(cam, [(model.parts[p].mesh, kin.cam_T_parts[model.part_index(p)])
                           for p in RIGHT])
        far = _fill(cam, [(model.parts[p].mesh, kin.cam_T_parts[model.part_index(p)])
                          for p in LEFT])
        frame = _fill(cam, [extras[j] for j in tube])
        # away from silhouette edges (where the two rasterisers may round differently)
        core = cv2.erode((near & frame).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        overlap_all += int(core.sum())
        overlap_won += int(np.isin(pid[core], right).sum())
        core_far = cv2.erode(far.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        far_all += int(core_far.sum())
        far_seen += int(np.isin(pid[core_far], left).sum())
        far_by_bike += int((pid[core_far] >= n).sum())
    assert overlap_all > 100  # the near leg does cross the frame's tubes
    assert overlap_won / overlap_all > 0.99
    assert far_all > 500
    assert 0.05 < far_by_bike / far_all and 0.2 < far_seen / far_all < 0.95


def test_frames_show_bike_and_body(cyclist_seq):
    import cv2

    out, _, _ = cyclist_seq
    img = cv2.imread(str(out / "frames" / "00000.png"), cv2.IMREAD_GRAYSCALE)
    assert img.shape == (SIZE[1], SIZE[0])
    # dark tights, mid-grey frame and light background are all there
    assert (img < 60).mean() > 0.02 and ((img > 100) & (img < 200)).mean() > 0.02
    assert (img > 225).mean() > 0.3


@pytest.mark.parametrize("args,match", [
    (["--scene", "cycling-leg", "--clothing", "tights"], "--clothing"),
    (["--scene", "cyclist", "--cadence-range", "90:50"], "--cadence-range"),
    (["--scene", "cyclist", "--cadence-range", "fast"], "--cadence-range"),
])
def test_cli_rejects_bad_cyclist_options(tmp_path, capsys, args, match):
    from monotrack.cli import main

    code = main(["synth", "--frames", "2", "--out", str(tmp_path / "o"), "--quiet", *args])
    assert code == 2
    assert match in capsys.readouterr().err


def _preset_stats(clothing):
    """Image values and albedo (texture) over the near shank and thigh at frame 0."""
    from monotrack.synth import SynthConfig, make_synthesizer

    synth = make_synthesizer(SynthConfig(scene="cyclist", frames=2, fps=60.0, seed=1,
                                         width=SIZE[0], height=SIZE[1], noise_sigma=0.0,
                                         clothing=clothing))
    T, Q = synth.truth(np.array([0.0]))
    img, r = synth.radiance_at(0.0, T[0], Q[0])
    pid = r.flat("part_id")
    pts = r.flat("points_model")
    vals = img.reshape(-1)[r.pixels]
    m = synth.model
    i_shank, i_thigh = m.part_index("shank_r"), m.part_index("thigh_r")
    shank = pid == i_shank
    thigh = pid == i_thigh
    return (synth, vals[shank], synth.albedo(i_shank, pts[shank]), vals[thigh], pts[thigh],
            synth.hems[i_thigh])


def test_clothing_presets_look_as_documented():
    _, tights, tights_albedo, _, _, hem = _preset_stats("tights")
    assert hem is None and np.median(tights) < 90 and tights_albedo.std() > 10
    synth, skin, skin_albedo, thigh, pts, hem = _preset_stats("shorts")
    hip = synth.model.landmarks["hip_center_r"].point[2]
    knee = synth.model.landmarks["knee_center_r"].point[2]
    assert hem == pytest.approx(hip + 0.65 * (knee - hip))
    # bare skin below the hem: light, with little texture; black shorts above it
    assert np.median(skin) > 100 and skin_albedo.std() < 0.25 * tights_albedo.std()
    above = pts[:, 2] >= hem
    assert above.any() and (~above).any()
    assert np.median(thigh[above]) < 40 < np.median(thigh[~above])
    _, denim, _, _, _, _ = _preset_stats("jeans")
    assert np.median(tights) < np.median(denim) < np.median(skin)


def test_subject_differs_from_the_tracking_model_by_the_drawn_amount(body):
    from monotrack.model import body_lengths
    from monotrack.synth import SynthConfig, make_synthesizer

    cfg = SynthConfig(scene="cyclist", frames=3, fps=60.0, seed=2, width=SIZE[0],
                      height=SIZE[1], subject_variation=0.06)
    synth = make_synthesizer(cfg)
    info = synth.scene_meta()["subject"]
    assert synth.subject is not synth.model and synth.scene.model is synth.subject
    f = info["length_factors"]
    assert all(0.94 <= v <= 1.06 for v in f.values()) and 0.94 <= info["mass_factor"] <= 1.06
    assert max(abs(v - 1.0) for v in f.values()) > 0.01  # drawn, not all ~1
    got = body_lengths(synth.subject)
    model = body_lengths(body)
    for k in ("thigh", "shank", "foot"):
        assert got[k + "_r"] == pytest.approx(model[k + "_r"] * f[k], abs=TOL["synth_lengths_abs"])
    assert got["pelvis_width"] == pytest.approx(model["pelvis_width"] * f["pelvis_width"],
                                                abs=TOL["synth_lengths_abs"])
    # the truth puts the subject's feet on the pedals, not the tracking model's
    T, Q = synth.truth(np.array([0.0, 0.05]))
    world_T_cam = np.linalg.inv(synth.cam_T_world)
    L = synth.scene.bike.crank_length
    for m, on_circle in ((synth.subject, True), (body, False)):
        lm = m.landmarks["pedal_spindle_r"]
        for k in range(2):
            p = world_T_cam[:3, :3] @ m.transform_points(lm.part, lm.point[None], T[k],
                                                         Q[k])[0] + world_T_cam[:3, 3]
            off = abs(np.hypot(p[0], p[2]) - L) + abs(p[1] + synth.scene.bike.pedal_y)
            assert (off < KIN) == on_circle
    same = make_synthesizer(SynthConfig(scene="cyclist", frames=3, fps=60.0, seed=2,
                                        width=SIZE[0], height=SIZE[1]))
    assert same.subject is same.model and same.scene_meta()["subject"]["variation"] == 0.0
    with pytest.raises(ValueError, match="subject_variation"):
        SynthConfig(scene="cyclist", subject_variation=0.5).validate()
    with pytest.raises(ValueError, match="subject_variation"):
        SynthConfig(scene="cycling-leg", subject_variation=0.05).validate()
    # a subject 6 % bigger in every length (the README's scale row), mass as a volume
    big = make_synthesizer(SynthConfig(scene="cyclist", frames=3, fps=60.0, seed=2,
                                       width=SIZE[0], height=SIZE[1], subject_scale=1.06))
    info = big.scene_meta()["subject"]
    assert set(info["length_factors"].values()) == {1.06} and info["scale"] == 1.06
    assert info["mass_factor"] == pytest.approx(1.06 ** 3)
    got = body_lengths(big.subject)
    for k in ("thigh", "shank", "foot"):
        assert got[k + "_r"] == pytest.approx(model[k + "_r"] * 1.06,
                                              abs=TOL["synth_lengths_abs"])
    for bad in ({"subject_scale": 1.5}, {"subject_scale": 1.06, "subject_variation": 0.06}):
        with pytest.raises(ValueError, match="subject_scale"):
            SynthConfig(scene="cyclist", **bad).validate()
    with pytest.raises(ValueError, match="subject_scale"):
        SynthConfig(scene="cycling-leg", subject_scale=1.06).validate()


def test_camera_preset_fills_the_options_not_given(tmp_path):
    import json

    from monotrack.camera import load_camera
    from monotrack.cli import main

    out = tmp_path / "p"
    code = main(["synth", "--scene", "cyclist", "--camera-preset", "1080p240", "--size",
                 "160x90", "--frames", "1", "--blur-samples", "2", "--format", "png",
                 "--out", str(out), "--quiet"])
    assert code == 0
    cfg = json.loads((out / "meta.json").read_text())["config"]
    assert (cfg["width"], cfg["height"]) == (160, 90)  # given: wins over the preset
    assert cfg["fps"] == 240.0 and cfg["blur"] is True and cfg["shutter"] == 0.9
    assert cfg["noise_sigma"] == 5.0 and cfg["camera_preset"] == "1080p240"
    cam = load_camera(out / "camera.json")
    assert cam.fx == pytest.approx(462.0 * 160 / 640)
    # about the 69 degree field of view of a phone's main camera
    assert math.degrees(2 * math.atan(0.5 * cam.width / cam.fx)) == pytest.approx(69.4, abs=0.1)


def test_cli_rejects_a_camera_preset_outside_the_cyclist(tmp_path, capsys):
    from monotrack.cli import main

    code = main(["synth", "--camera-preset", "720p60", "--frames", "1", "--out",
                 str(tmp_path / "o"), "--quiet"])
    assert code == 2
    assert "--camera-preset" in capsys.readouterr().err


def test_room_background_is_behind_the_body_and_textured():
    from monotrack.synth import SynthConfig, make_synthesizer

    imgs, rends = {}, {}
    for bg in ("plain", "room"):
        synth = make_synthesizer(SynthConfig(scene="cyclist", frames=2, fps=60.0, seed=4,
                                             width=SIZE[0], height=SIZE[1], noise_sigma=0.0,
                                             background=bg))
        T, Q = synth.truth(np.array([0.0]))
        imgs[bg], rends[bg] = synth.radiance_at(0.0, T[0], Q[0])
    n_body = len(synth.model.part_names)
    n_bike = len(synth.bike_meshes)
    plain, room = rends["plain"], rends["room"]
    # the room fills the side view, and is drawn only where neither body nor bike is
    assert room.mask.all() and not plain.mask.all()
    np.testing.assert_array_equal(room.part_id[plain.mask], plain.part_id[plain.mask])
    np.testing.assert_array_equal(imgs["room"][plain.mask], imgs["plain"][plain.mask])
    floor = room.part_id == n_body + n_bike
    wall = room.part_id == n_body + n_bike + 1
    assert floor.any() and wall.any()
    rows_floor = np.flatnonzero(floor.any(axis=1))
    rows_wall = np.flatnonzero(wall.any(axis=1))
    assert rows_floor.min() > rows_wall.min()  # the floor below the horizon
    # the floor's points lie on the ground plane, the wall's on its plane (world frame)
    pts = room.points_model
    np.testing.assert_allclose(pts[floor][:, 2], -synth.scene.bike.bb_height, atol=KIN)
    np.testing.assert_allclose(pts[wall][:, 1], synth.room.geometry.wall_y, atol=KIN)
    # textured: planks with seams on the floor, a poster on the wall
    floor_albedo = synth.room.albedo("floor", pts[floor])
    wall_albedo = synth.room.albedo("wall", pts[wall])
    assert floor_albedo.std() > 8 and (floor_albedo == 60.0).mean() > 0.005
    assert wall_albedo.std() > 5


def test_cyclist_bytes_do_not_depend_on_run_or_workers(tmp_path):
    from monotrack.synth import SynthConfig, write_sequence

    cfg = SynthConfig(scene="cyclist", frames=8, fps=60.0, seed=6, width=96, height=72,
                      output="png", view="oblique", clothing="shorts", background="room",
                      subject_variation=0.05, lighting="varying")
    a, b = tmp_path / "a", tmp_path / "b"
    write_sequence(cfg, a, workers=1)
    write_sequence(cfg, b, workers=2)
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file()
                   and p.name != ".monotrack.lock")
    assert len(files) > 15
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f


@pytest.mark.parametrize("kw,match", [
    ({"crank_length": -0.17}, "crank_length"), ({"wheel_radius": float("nan")}, "wheel_radius"),
    ({"saddle_top": (0.0, 0.0)}, "saddle_top"), ({"pedal_y": 0.08}, "outboard"),
])
def test_bicycle_geometry_rejects_bad_numbers(kw, match):
    with pytest.raises(ValueError, match=match):
        BicycleGeometry(**kw)


def test_varying_lighting_changes_exposure_and_light_smoothly():
    from monotrack.synth import SynthConfig, make_synthesizer

    kw = {"scene": "cyclist", "frames": 600, "fps": 60.0, "seed": 8, "width": 160,
          "height": 120, "noise_sigma": 0.0}
    var = make_synthesizer(SynthConfig(**kw, lighting="varying"))
    const = make_synthesizer(SynthConfig(**kw))
    t = np.linspace(0.0, 10.0, 1001)
    gains = np.array([var.light_at(x)[1] for x in t])
    lights = np.array([var.light_at(x)[0] for x in t])
    assert gains.min() >= 0.85 and gains.max() <= 1.15 and np.ptp(gains) > 0.05
    np.testing.assert_allclose(np.linalg.norm(lights, axis=1),
                               np.linalg.norm(const.light_at(0.0)[0]), rtol=EXACT)
    turn = np.degrees(np.arccos(np.clip(lights @ lights[0] / np.sum(lights[0] ** 2), -1, 1)))
    assert turn.max() > 3.0 and np.abs(np.diff(gains)).max() < 0.01  # smooth over 10 ms
    # the gain is the exposure: the background scales with it, the constant scene does not
    T, Q = var.truth(np.array([0.0]))
    k = int(np.argmax(np.abs(gains - 1.0)))
    a = var.radiance_at(t[k], T[0], Q[0])[0]
    b = const.radiance_at(t[k], T[0], Q[0])[0]
    empty = ~const.radiance_at(t[k], T[0], Q[0])[1].mask
    np.testing.assert_allclose(a[empty], gains[k] * b[empty], rtol=TOL["synth_float32_rel"])
    assert const.light_at(3.0)[1] == 1.0


def test_rolling_shutter_draws_each_band_at_its_rows_time():
    from monotrack.synth import SynthConfig, make_synthesizer

    kw = {"scene": "cyclist", "frames": 2, "fps": 60.0, "seed": 1, "width": 160, "height": 120,
          "noise_sigma": 0.0}
    rs = make_synthesizer(SynthConfig(**kw, rolling_shutter_s=0.012))
    gs = make_synthesizer(SynthConfig(**kw))
    edges = rs.rolling_bands()
    assert len(edges) - 1 == 24 and edges[0] == 0 and edges[-1] == 120
    t = 0.1
    T, Q = rs.truth(np.array([t]))
    img = rs._radiance_at(t, T[0], Q[0])
    for b in (0, 11, 23):
        v0, v1 = edges[b], edges[b + 1]
        tb = t + 0.012 * (0.5 * (v0 + v1) / 120 - 0.5)
        Tb, Qb = gs.truth(np.array([tb]))
        np.testing.assert_array_equal(img[v0:v1], gs._radiance_at(tb, Tb[0], Qb[0])[v0:v1])
    # the image is not a global-shutter one: the moving legs and cranks are skewed
    assert np.abs(img - gs._radiance_at(t, T[0], Q[0])).max() > 20
    zero = make_synthesizer(SynthConfig(**kw, rolling_shutter_s=0.0))
    np.testing.assert_array_equal(zero._radiance_at(t, T[0], Q[0]),
                                  gs._radiance_at(t, T[0], Q[0]))
    with pytest.raises(ValueError, match="rolling_shutter_s"):
        SynthConfig(**kw, rolling_shutter_s=0.02).validate()  # longer than a frame


def test_synthesizer_of_the_cyclist_scene_is_the_cyclists():
    from monotrack.synth import CyclistSynthesizer, SynthConfig, Synthesizer

    cfg = SynthConfig(scene="cyclist", frames=1, width=64, height=48)
    assert type(Synthesizer(cfg)) is CyclistSynthesizer
    assert type(Synthesizer(SynthConfig(frames=1, width=64, height=48))) is Synthesizer
