"""The lower-body model: stacks, tree, meshes, lengths, mirror symmetry, DOF signs, masses against
de Leva, Jacobians, file round trip, the CLI (docs/models.md, "The lower-body model")."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import TOL
from test_model_kinematics import independent_fk, random_pose

from monotrack.cli import main
from monotrack.detect._base import LEG_KEYPOINTS
from monotrack.errors import InputError
from monotrack.model import (
    BODY_LENGTH_RATIOS,
    body_lengths,
    body_lengths_from_height,
    body_segment_masses,
    build_lower_body,
    load_contours,
    load_model,
    reference_mass,
    save_contours,
    save_model,
    side_landmarks,
    synthetic_body_leg_contours,
    synthetic_foot_contours,
    synthetic_pelvis_contours,
)
from monotrack.model._body import (
    ANKLE_LIMITS,
    DELEVA_MALE_MASS_FRACTIONS,
    HIP_LIMITS,
)
from monotrack.model._builders import KNEE_LIMITS

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data"
STACK_FILES = {"pelvis": DATA / "contours" / "pelvis" / "contours.json",
               "leg": DATA / "contours" / "body_leg" / "contours.json",
               "foot": DATA / "contours" / "foot" / "contours.json"}
SHIPPED = DATA / "models" / "lower_body"
S = np.array([1.0, -1.0, 1.0])  # the mirror across the pelvis's sagittal plane y = 0
SEGMENTS = ("thigh", "shank", "foot")
#: de Leva 1996 male mass fractions against the meshes x Dempster densities: each segment within
#: 30 % (measured +8.7 % pelvis, -11.4 % thigh, +28.3 % shank, -6.8 % foot; the same for every
#: subject, since the girth rule keeps each segment's share of the body mass)
MASS_REL = 0.30


@pytest.fixture(scope="module")
def stacks():
    return {k: load_contours(p) for k, p in STACK_FILES.items()}


@pytest.fixture(scope="module")
def body(stacks):
    return build_lower_body(1.78, 72.0, stacks=stacks)


def check_closed(mesh) -> None:
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    assert mesh.volume > 0  # outward normals


def world(model, name, q=None, pose=None):
    lm = model.landmarks[name]
    return model.transform_points(lm.part, lm.point[None], np.eye(4) if pose is None else pose,
                                  q)[0]


def setq(model, **values) -> np.ndarray:
    q = model.zero_dofs()
    for name, v in values.items():
        q[model.dof_index(name)] = v
    return q


# ---------------------------------------------------------------------------- stacks
def test_shipped_stacks_are_reproducible(stacks):
    fresh = {"pelvis": synthetic_pelvis_contours(), "leg": synthetic_body_leg_contours(),
             "foot": synthetic_foot_contours()}
    for key, stack in stacks.items():
        new = fresh[key]
        assert stack["part"] == new["part"] == key
        assert stack["loft_axes"] == new["loft_axes"]
        assert len(stack["slices"]) == len(new["slices"])
        for (z0, c0), (z1, c1) in zip(stack["slices"], new["slices"]):
            assert z0 == pytest.approx(z1, abs=1e-6)
            np.testing.assert_allclose(c0, c1, atol=1e-6)
        assert set(stack["landmarks"]) == set(new["landmarks"])
        for name, p in stack["landmarks"].items():
            np.testing.assert_allclose(p, new["landmarks"][name], atol=1e-6)


def test_body_contours_cli_writes_the_shipped_files(tmp_path, capsys):
    assert main(["model", "body-contours", str(tmp_path)]) == 0
    assert capsys.readouterr().out.count("wrote") == 3
    for path in STACK_FILES.values():
        assert (tmp_path / path.parent.name / "contours.json").read_bytes() == path.read_bytes()


def test_body_leg_stack_extends_the_shipped_leg(stacks):
    leg = load_contours(DATA / "contours" / "leg")
    body_leg = stacks["leg"]
    assert body_leg["knee_z"] == leg["knee_z"] and body_leg["ankle_z"] == leg["ankle_z"]
    by_z = {round(z, 6): c for z, c in body_leg["slices"]}
    for z, c in leg["slices"]:  # every slice of the shipped leg, unchanged
        np.testing.assert_array_equal(by_z[round(z, 6)], c)
    zs = [z for z, _ in body_leg["slices"]]
    assert len(zs) == 43 and zs[0] == 0.0 and zs[-1] == pytest.approx(leg["ankle_z"])

    def perimeter(c):
        return np.sum(np.linalg.norm(np.diff(np.vstack([c, c[:1]]), axis=0), axis=1))

    # below the lowest girth level (0.85 of the leg) the girth is held at 0.24 m
    assert perimeter(body_leg["slices"][-1][1]) == pytest.approx(0.24, rel=2e-3)


def test_stack_landmarks_and_sizes(stacks):
    pel, foot = stacks["pelvis"]["landmarks"], stacks["foot"]["landmarks"]
    H = 1.75  # the stacks' subject
    assert np.linalg.norm(pel["hip_center_r"] - pel["hip_center_l"]) == pytest.approx(
        BODY_LENGTH_RATIOS["pelvis_width"] * H, abs=1e-6)
    assert pel["pelvis_top"][2] == pytest.approx(145.7 / 1741 * H, abs=1e-6)
    assert np.linalg.norm(foot["toe"] - foot["heel"]) == pytest.approx(258.1 / 1741 * H,
                                                                        abs=1e-6)
    assert foot["sole_under_ball"][2] == pytest.approx(-0.039 * H, abs=1e-6)
    assert foot["first_metatarsal_head"][1] > 0 > foot["fifth_metatarsal_head"][1]  # medial +y
    # the foot's slices run along x (its loft axes): heel behind the ankle, toe in front
    xs = [z for z, _ in stacks["foot"]["slices"]]
    assert max(xs) == pytest.approx(foot["toe"][0], abs=1e-6)
    assert min(xs) == pytest.approx(foot["heel"][0], abs=1e-6)


def test_contour_file_of_another_part_round_trips_and_names_fields(tmp_path):
    foot = synthetic_foot_contours()
    path = save_contours(tmp_path / "f", foot["slices"], part="foot",
                         loft_axes=foot["loft_axes"], landmarks=foot["landmarks"],
                         metadata={"kind": "test"})
    back = load_contours(path)
    assert back["part"] == "foot" and back["loft_axes"] == ["+y", "+z", "+x"]
    assert back["knee_z"] is None and back["ankle_z"] is None
    np.testing.assert_allclose(back["landmarks"]["toe"], foot["landmarks"]["toe"], atol=1e-6)
    data = json.loads(path.read_text())
    for change, field in ((lambda d: d.update(part="arm"), "part"),
                          (lambda d: d.update(loft_axes=["+y", "+x", "+z"]), "loft_axes"),
                          (lambda d: d.update(loft_axes=["+q", "+x", "+z"]), "loft_axes"),
                          (lambda d: d["landmarks"].update(toe=[0, "x", 0]), "landmarks.toe"),
                          (lambda d: d.update(landmarks=[1]), "landmarks")):
        bad = json.loads(json.dumps(data))
        change(bad)
        p = tmp_path / "bad.json"
        p.write_text(json.dumps(bad))
        with pytest.raises(InputError, match=rf"bad\.json: {field}: "):
            load_contours(p)
    with pytest.raises(InputError, match="knee_z: a leg's stack needs"):
        save_contours(tmp_path / "leg", foot["slices"])


# ---------------------------------------------------------------------------- the tree
def test_kinematic_tree(body):
    assert body.root == "pelvis"
    assert body.part_names == ["pelvis", "thigh_r", "shank_r", "foot_r", "thigh_l", "shank_l",
                               "foot_l"]
    for sfx in ("_r", "_l"):
        assert body.parts["thigh" + sfx].parent == "pelvis"
        assert body.parts["shank" + sfx].parent == "thigh" + sfx
        assert body.parts["foot" + sfx].parent == "shank" + sfx
        hip = [f"hip_{d}{sfx}" for d in ("flexion", "adduction", "rotation")]
        knee = [f"knee_{d}{sfx}" for d in ("flexion", "internal_rotation", "varus_valgus")]
        ankle = [f"ankle_{d}{sfx}" for d in ("flexion", "inversion")]
        assert body.chain("thigh" + sfx) == hip
        assert body.chain("shank" + sfx) == hip + knee
        assert body.chain("foot" + sfx) == hip + knee + ankle  # 8 DOFs per leg
    assert body.n_dofs == 16 and body.n_params == 22
    assert body.chain("pelvis") == []
    for d in body.dofs:
        assert d.type == "rotation"
        base = d.name[:-2]
        limits = {**HIP_LIMITS, **KNEE_LIMITS, **ANKLE_LIMITS}[base]
        assert d.limits == pytest.approx(limits)
    # joint centres: the DOFs turn about the landmarks of their joint
    for sfx in ("_r", "_l"):
        for joint, part in (("hip", "thigh"), ("knee", "shank"), ("ankle", "foot")):
            centre = body.landmarks[f"{joint}_center{sfx}"].point
            for d in body.dofs:
                if d.part == part + sfx:
                    np.testing.assert_allclose(d.center, centre, atol=1e-15)


def test_meshes_are_closed_and_outward(body):
    for part in body.parts.values():
        check_closed(part.mesh)
    n_tri = sum(len(p.mesh.faces) for p in body.parts.values())
    assert 8000 < n_tri < 15000


def test_load_model_round_trip(tmp_path, body, rng):
    save_model(body, tmp_path / "b")
    back = load_model(tmp_path / "b")
    assert back.part_names == body.part_names and back.dof_names == body.dof_names
    assert [p.parent for p in back.parts.values()] == [p.parent for p in body.parts.values()]
    for a, b in zip(back.dofs, body.dofs):
        assert (a.part, a.type, a.limits) == (b.part, b.type, b.limits)
        np.testing.assert_allclose(a.axis, b.axis, atol=1e-15)
        np.testing.assert_allclose(a.center, b.center, atol=1e-15)
    assert list(back.landmarks) == list(body.landmarks)
    for name in body.part_names:
        np.testing.assert_array_equal(back.parts[name].mesh.faces, body.parts[name].mesh.faces)
        np.testing.assert_allclose(back.parts[name].mesh.vertices,
                                   body.parts[name].mesh.vertices, atol=TOL["model_ply_abs"])
        check_closed(back.parts[name].mesh)
    pose = random_pose(rng)
    q = rng.uniform(-0.3, 0.3, body.n_dofs)
    for name in body.part_names:
        P = np.asarray(body.parts[name].mesh.vertices)[::50]
        np.testing.assert_allclose(back.transform_points(name, P, pose, q),
                                   body.transform_points(name, P, pose, q), atol=1e-12)


def test_shipped_model_is_the_build_of_its_command(tmp_path, capsys):
    out = tmp_path / "lb"
    assert main(["model", "build-body", "--height", "1.75", "--mass", "75", "--contours",
                 str(DATA / "contours"), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "7 parts, 16 DOFs" in printed and "de Leva" in printed
    assert {f.name for f in SHIPPED.iterdir()} == {f.name for f in out.iterdir()}
    for f in SHIPPED.iterdir():
        assert (out / f.name).read_bytes() == f.read_bytes(), f.name
    assert main(["model", "info", str(SHIPPED)]) == 0
    info = capsys.readouterr().out
    assert "7 parts, 16 DOFs (22 pose parameters" in info and "root pelvis" in info
    assert info.count(" yes ") == 7  # every part watertight


def test_default_stacks_are_the_shipped_data(monkeypatch, stacks):
    monkeypatch.setenv("MONOTRACK_DATA", str(DATA))
    a = build_lower_body(1.75, 75.0)
    b = build_lower_body(1.75, 75.0, stacks=stacks)
    for name in a.part_names:
        np.testing.assert_array_equal(a.parts[name].mesh.vertices, b.parts[name].mesh.vertices)
    assert reference_mass() == pytest.approx(reference_mass(stacks), rel=1e-15)


# ---------------------------------------------------------------------------- lengths, girth
@pytest.mark.parametrize("height, mass, lengths", [
    (1.78, 72.0, None),
    (1.62, 55.0, None),
    (1.90, 95.0, {"thigh": 0.47, "shank": 0.44, "foot": 0.28, "pelvis_width": 0.19,
                  "pelvis_height": 0.16}),
    (1.75, 75.0, {"shank": 0.41}),
])
def test_segment_lengths_between_landmarks_are_the_requested_ones(stacks, rng, height, mass,
                                                                   lengths):
    model = build_lower_body(height, mass, lengths, stacks=stacks)
    want = body_lengths_from_height(height)
    want.update(lengths or {})
    got = body_lengths(model)
    for key in ("pelvis_width", "pelvis_height"):
        assert got[key] == pytest.approx(want[key], abs=1e-12)
    for sfx in ("_r", "_l"):
        for seg in SEGMENTS:
            assert got[seg + sfx] == pytest.approx(want[seg], abs=1e-12)
    # and so they stay in any pose (rigid parts)
    q = rng.uniform(-0.4, 0.4, model.n_dofs)
    pose = random_pose(rng)
    for sfx in ("_r", "_l"):
        for seg, (a, b) in (("thigh", ("hip_center", "knee_center")),
                            ("shank", ("knee_center", "ankle_center")),
                            ("foot", ("heel", "toe"))):
            d = world(model, b + sfx, q, pose) - world(model, a + sfx, q, pose)
            assert np.linalg.norm(d) == pytest.approx(want[seg], abs=1e-12)


def test_lengths_from_height_are_de_levas_ratios():
    L = body_lengths_from_height(1.741)  # de Leva's male sample's mean stature
    assert L["thigh"] == pytest.approx(0.4222) and L["shank"] == pytest.approx(0.4403)
    assert L["foot"] == pytest.approx(0.2581) and L["pelvis_height"] == pytest.approx(0.1457)
    assert L["pelvis_width"] == pytest.approx(0.096 * 1.741)


def test_girth_rule_keeps_each_segment_a_share_of_body_mass(stacks):
    a = build_lower_body(1.75, 75.0, stacks=stacks)
    b = build_lower_body(1.75, 90.0, {"thigh": 0.46}, stacks=stacks)
    va = {n: p.mesh.volume for n, p in a.parts.items()}
    vb = {n: p.mesh.volume for n, p in b.parts.items()}
    for name in a.part_names:  # every volume scales with the body mass
        assert vb[name] / va[name] == pytest.approx(90.0 / 75.0, rel=1e-9)
    # the longer thigh is thinner for its mass: cross-sections scale by sqrt((M/M0) / s)
    s = 0.46 / body_lengths(a)["thigh_r"]
    g = np.sqrt((90.0 / 75.0) / s)
    ya = np.ptp(np.asarray(a.parts["thigh_r"].mesh.vertices)[:, 1])
    yb = np.ptp(np.asarray(b.parts["thigh_r"].mesh.vertices)[:, 1])
    assert yb / ya == pytest.approx(g, rel=1e-9)


@pytest.mark.parametrize("height, mass", [(1.78, 72.0), (1.60, 52.0), (1.95, 100.0)])
def test_masses_are_plausible_against_de_leva(stacks, height, mass):
    model = build_lower_body(height, mass, stacks=stacks)
    masses = body_segment_masses(model)
    for part, m in masses.items():
        kind = part[:-2] if part[-2:] in ("_r", "_l") else part
        ref = DELEVA_MALE_MASS_FRACTIONS[kind] * mass
        assert abs(m / ref - 1) < MASS_REL, (part, m, ref)
    # the total is de Leva's lower body by construction of the reference mass
    f = DELEVA_MALE_MASS_FRACTIONS
    total = mass * (f["pelvis"] + 2 * (f["thigh"] + f["shank"] + f["foot"]))
    assert sum(masses.values()) == pytest.approx(total, rel=1e-9)
    assert masses["thigh_r"] == pytest.approx(masses["thigh_l"], rel=1e-12)
    # centres of mass along the segments: de Leva 40.95 % (thigh, from the hip), 43.95 % (shank,
    # from the knee), 44.15 % (foot, from the heel); measured 41.4, 41.4, 41.5 %
    lm = {n: x.point for n, x in model.landmarks.items()}
    for part, a, b, ref in (("thigh_r", "hip_center_r", "knee_center_r", 0.4095),
                            ("shank_l", "knee_center_l", "ankle_center_l", 0.4395),
                            ("foot_r", "heel_r", "toe_r", 0.4415)):
        ab = lm[b] - lm[a]
        frac = (model.parts[part].mesh.center_mass - lm[a]) @ ab / (ab @ ab)
        assert frac == pytest.approx(ref, abs=0.04), part


def test_reference_mass_is_a_plausible_adult(stacks):
    assert 65.0 < reference_mass(stacks) < 90.0  # the stacks' 1.75 m man (78.3 kg measured)


# ---------------------------------------------------------------------------- mirror, signs
def test_left_side_mirrors_the_right(body, rng):
    lms = body.landmarks
    for name, lm in lms.items():
        if name.endswith("_r"):
            np.testing.assert_allclose(lms[name[:-2] + "_l"].point, lm.point * S, atol=1e-15)
    pel = np.asarray(body.parts["pelvis"].mesh.vertices)
    np.testing.assert_allclose(np.sort(pel * S, axis=0), np.sort(pel, axis=0), atol=1e-12)
    # the same DOF values on both sides: the left leg is the right leg's mirror image in any pose
    for _ in range(5):
        q_side = rng.uniform(-0.6, 0.6, 8)
        q = np.concatenate([q_side, q_side])
        for seg in SEGMENTS:
            P = np.asarray(body.parts[seg + "_r"].mesh.vertices)[::37]
            right = body.transform_points(seg + "_r", P, np.eye(4), q)
            left = body.transform_points(seg + "_l", P * S, np.eye(4), q)
            np.testing.assert_allclose(left, right * S, atol=1e-12)
            # and the left mesh is the reflected right mesh
            np.testing.assert_allclose(np.asarray(body.parts[seg + "_l"].mesh.vertices),
                                       np.asarray(body.parts[seg + "_r"].mesh.vertices) * S,
                                       atol=1e-15)


@pytest.mark.parametrize("sfx, medial", [("_r", +1.0), ("_l", -1.0)])
def test_dof_signs_are_anatomical_on_both_sides(body, sfx, medial):
    def moved(name, **values):
        q = setq(body, **{k + sfx: v for k, v in values.items()})
        return world(body, name + sfx, q) - world(body, name + sfx)

    assert moved("knee_center", hip_flexion=0.5)[0] > 0.1      # flexion: the knee forward
    assert moved("knee_center", hip_flexion=-0.2)[0] < -0.05   # extension: backward
    assert medial * moved("knee_center", hip_adduction=0.3)[1] > 0.05   # adduction: medially
    # internal rotation of the hip: the front of the knee (the patella side) turns medially
    q = setq(body, **{"hip_rotation" + sfx: 0.4})
    front = body.landmarks["knee_center" + sfx].point + [0.05, 0, 0]
    d = (body.transform_points("thigh" + sfx, front[None], np.eye(4), q)[0] - front)
    assert medial * d[1] > 0.01
    assert moved("ankle_center", knee_flexion=0.5)[0] < -0.1   # knee flexion: ankle backward
    assert medial * moved("ankle_center", knee_varus_valgus=0.2)[1] > 0.05  # varus: medially
    q = setq(body, **{"knee_internal_rotation" + sfx: 0.3})
    toe = body.landmarks["toe" + sfx]
    d = body.transform_points(toe.part, toe.point[None], np.eye(4), q)[0] - toe.point
    assert medial * d[1] > 0.03                                # the foot turns in
    assert moved("toe", ankle_flexion=0.3)[2] > 0.04           # dorsiflexion: toe up
    assert moved("toe", ankle_flexion=-0.5)[2] < -0.05         # plantarflexion: toe down
    # inversion: the medial border (first metatarsal head) rises, the lateral one drops
    assert moved("first_metatarsal_head", ankle_inversion=0.3)[2] > 0.01
    assert moved("fifth_metatarsal_head", ankle_inversion=0.3)[2] < -0.005


def test_feet_and_pedal_spindle(body):
    for sfx in ("_r", "_l"):
        lm = {n: body.landmarks[n + sfx].point for n in
              ("ankle_center", "heel", "toe", "first_metatarsal_head", "fifth_metatarsal_head",
               "pedal_spindle")}
        assert lm["heel"][0] < lm["ankle_center"][0] < lm["fifth_metatarsal_head"][0] < \
            lm["first_metatarsal_head"][0] < lm["toe"][0]
        foot = np.asarray(body.parts["foot" + sfx].mesh.vertices)
        sole = foot[:, 2].min()
        assert lm["pedal_spindle"][2] == pytest.approx(sole - 0.02, abs=1e-9)
        assert lm["fifth_metatarsal_head"][0] < lm["pedal_spindle"][0] < \
            lm["first_metatarsal_head"][0]
        assert lm["pedal_spindle"][1] == pytest.approx(lm["ankle_center"][1], abs=1e-12)
        # the ankle centre is 0.039 of the stacks' stature above the sole, scaled by the girth
        assert 0.05 < lm["ankle_center"][2] - sole < 0.09


def test_side_landmarks_give_each_side_its_detector_keypoints(body, leg_model):
    for side in ("right", "left"):
        names = side_landmarks(body, side)
        sfx = "_r" if side == "right" else "_l"
        kmap = {names[lm]: kp for lm, kp in LEG_KEYPOINTS[side].items() if lm in names}
        assert kmap == {f"hip_center{sfx}": f"{side}_hip", f"knee_center{sfx}": f"{side}_knee",
                        f"ankle_center{sfx}": f"{side}_ankle", f"heel{sfx}": f"{side}_heel",
                        f"toe{sfx}": f"{side}_foot_index"}
        assert names["mid_hip"] == "mid_hip"  # side-free names stay
        # a single leg stands for either side: its names map to themselves
        assert side_landmarks(leg_model, side)["knee_center"] == "knee_center"
    from monotrack.track._modalities import default_keypoint_map
    assert default_keypoint_map(leg_model, "left") == {
        "hip_center": "left_hip", "knee_center": "left_knee", "ankle_center": "left_ankle"}
    # the lower body's landmarks keep their own side, whichever side is asked for
    both = {names[lm]: kp for side in ("right", "left")
            for names in [side_landmarks(body, side)]
            for lm, kp in LEG_KEYPOINTS[side].items() if lm in names}
    assert len(both) == 10
    assert default_keypoint_map(body, "left") == default_keypoint_map(body, "right") == both
    from monotrack.camera import Camera
    from monotrack.track import Tracker, TrackerConfig

    cam = Camera(800.0, 800.0, 320.0, 240.0, 640, 480)
    import gtsam

    tr = Tracker(body, cam, 60.0, TrackerConfig())
    # the required knee and the measured parts are the near leg's (here the left: the model's
    # +y, its left, points at the camera); the far leg is held
    left_near = gtsam.Pose3(gtsam.Rot3(np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])),
                            np.array([0.0, 0.0, 3.0]))
    tr._choose_near_leg(left_near, np.zeros(body.n_dofs))
    assert [body.dof_names[i] for i in tr._required] == ["knee_flexion_l"]
    assert [body.part_names[i] for i in tr._measured] == ["pelvis", "thigh_l", "shank_l",
                                                         "foot_l"]
    assert [body.dof_names[i] for i in tr._unmeasured_dofs] == [
        n for n in body.dof_names if n.endswith("_r")]
    assert tr.limbs.parts == {0, 4, 5, 6}
    all_parts = Tracker(body, cam, 60.0, TrackerConfig(measured_parts="all"))
    all_parts._choose_near_leg(left_near, np.zeros(body.n_dofs))
    assert len(all_parts._measured) == 7 and all_parts.limbs.parts is None
    with pytest.raises(InputError, match="unknown part 'arm'"):
        Tracker(body, cam, 60.0, TrackerConfig(measured_parts=("pelvis", "arm")))
    with pytest.raises(InputError, match="side"):
        side_landmarks(body, "middle")


# ---------------------------------------------------------------------------- kinematics
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fk_matches_independent_composition(body, seed):
    rng = np.random.default_rng(seed)
    pose = random_pose(rng)
    q = rng.uniform(-1.0, 1.0, body.n_dofs)
    for part in body.part_names:
        P = np.asarray(body.parts[part].mesh.vertices)[::97]
        np.testing.assert_allclose(body.transform_points(part, P, pose, q),
                                   independent_fk(body, part, P, pose, q), atol=TOL["fk_abs"])


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_jacobian_matches_central_differences(body, seed):
    rng = np.random.default_rng(200 + seed)
    pose = random_pose(rng)
    q = rng.uniform(-0.8, 0.8, body.n_dofs)
    idx = np.repeat(np.arange(len(body.part_names)), 4)
    P = np.concatenate([np.asarray(body.parts[n].mesh.vertices)[rng.integers(0, 300, 4)]
                        for n in body.part_names])
    P_c, J = body.transform_points_jacobian(idx, P, pose, q)
    np.testing.assert_allclose(P_c, body.transform_points(idx, P, pose, q), atol=1e-14)
    h = 1e-6
    J_num = np.zeros_like(J)
    for c in range(6):
        xi = np.zeros(6)
        xi[c] = h
        J_num[:, :, c] = (body.transform_points(idx, P, pose.retract(xi), q)
                          - body.transform_points(idx, P, pose.retract(-xi), q)) / (2 * h)
    for s in range(body.n_dofs):
        dq = np.zeros(body.n_dofs)
        dq[s] = h
        J_num[:, :, 6 + s] = (body.transform_points(idx, P, pose, q + dq)
                              - body.transform_points(idx, P, pose, q - dq)) / (2 * h)
    np.testing.assert_allclose(J, J_num, atol=TOL["jacobian_abs"])
    # a leg's DOFs do not move the pelvis or the other leg
    for i, part in enumerate(idx):
        chain = set(body.chain(body.part_names[part]))
        for s, name in enumerate(body.dof_names):
            if name not in chain:
                assert np.all(J[i, :, 6 + s] == 0.0)
    assert np.all(J[idx == 0, :, 6:] == 0.0)


# ---------------------------------------------------------------------------- errors, CLI
@pytest.mark.parametrize("kwargs, field", [
    (dict(height_m=0.0), "height"), (dict(height_m=3.0), "height"),
    (dict(mass_kg=float("nan")), "mass"), (dict(mass_kg=5.0), "mass"),
    (dict(lengths={"thigh": -0.4}), "thigh"), (dict(lengths={"arm": 0.3}), "lengths"),
    (dict(lengths={"pelvis_width": "x"}), "pelvis_width"),
    (dict(spindle_drop=-0.01), "spindle_drop"), (dict(n_points=4), "n_points"),
    (dict(n_points=32.5), "n_points"), (dict(stacks={"foot": 3}), "stacks.foot"),
])
def test_bad_arguments_name_the_field(stacks, kwargs, field):
    args = dict(height_m=1.78, mass_kg=72.0, stacks=stacks)
    if "stacks" in kwargs:
        kwargs = {**kwargs, "stacks": {**stacks, **kwargs["stacks"]}}
    args.update(kwargs)
    with pytest.raises(InputError, match=rf"^{field}: "):
        build_lower_body(**args)


def test_a_stack_of_the_wrong_part_is_refused(stacks):
    with pytest.raises(InputError, match=r"foot/contours\.json: part: expected a pelvis stack"):
        build_lower_body(1.78, 72.0, stacks={**stacks, "pelvis": STACK_FILES["foot"]})


def test_build_body_cli_lengths_and_errors(tmp_path, capsys):
    out = tmp_path / "b"
    assert main(["model", "build-body", "--height", "1.80", "--mass", "80", "--thigh", "0.45",
                 "--pelvis-width", "0.18", "--contours", str(DATA / "contours"),
                 "--out", str(out)]) == 0
    assert "thigh 0.450" in capsys.readouterr().out
    L = body_lengths(load_model(out))
    assert L["thigh_l"] == pytest.approx(0.45, abs=1e-7)
    assert L["pelvis_width"] == pytest.approx(0.18, abs=1e-7)
    assert L["shank_r"] == pytest.approx(440.3 / 1741 * 1.80, abs=1e-7)
    for argv, flag in ((["--height", "0"], "--height"), (["--thigh", "-1"], "--thigh"),
                       (["--points", "3"], "--points"), (["--spindle-drop", "1"],
                                                         "--spindle-drop")):
        base = {"--height": "1.8", "--mass": "80"}
        base.update(dict(zip(argv[::2], argv[1::2])))
        args = ["model", "build-body", "--contours", str(DATA / "contours"), "--out",
                str(tmp_path / "x")] + [x for kv in base.items() for x in kv]
        assert main(args) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"monotrack: error: {flag}: "), err
