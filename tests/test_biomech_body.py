"""Energies of the lower body (issue 15): both legs' thighs, shanks and feet, a pinocchio twin of
the tree, de Leva's foot, one limb per leg for the internal work."""

from __future__ import annotations

import gtsam
import numpy as np
import pinocchio as pin
import pytest
from conftest import TOL

from monotrack.biomech import (
    DELEVA_1996,
    ChainMotion,
    analyse_energy,
    energy_report,
    mechanical_work,
    model_limbs,
    model_segments,
    segment_energies,
    segment_inertias,
    segment_states,
)
from monotrack.datasets import data_dir
from monotrack.errors import InputError
from monotrack.io import PoseTable
from monotrack.model import load_model


@pytest.fixture(scope="module")
def body():
    return load_model(data_dir() / "models" / "lower_body")


def pinocchio_tree(model, inertias):
    """The model in pinocchio, written from its parts and DOFs alone: a free-flyer root, then
    for each part its DOFs as revolute joints (in the model's order) at their centres, the
    part's body on the last one. Returns the model and each DOF's (idx_q, idx_v)."""
    pm = pin.Model()
    root = pm.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "root")
    joint_of = {model.root: (root, np.zeros(3))}
    index = {}

    def attach(part, jid, centre):
        if part in inertias:
            s = inertias[part]
            pm.appendBodyToJoint(jid, pin.Inertia(s.mass, s.com_model - centre, s.inertia_model),
                                 pin.SE3.Identity())

    attach(model.root, root, np.zeros(3))
    for part in model.part_names:
        if part == model.root:
            continue
        jid, centre = joint_of[model.parts[part].parent]
        for d in (d for d in model.dofs if d.part == part):
            assert d.type == "rotation"
            jid = pm.addJoint(jid, pin.JointModelRevoluteUnaligned(d.axis),
                              pin.SE3(np.eye(3), d.center - centre), d.name)
            centre = d.center
            index[d.name] = (pm.joints[jid].idx_q, pm.joints[jid].idx_v)
        joint_of[part] = (jid, centre)
        attach(part, jid, centre)
    return pm, index


def test_lower_body_energies_equal_pinocchios_tree(body, rng):
    tables = [segment_inertias(body, "deleva", body_mass=72.0, sex="male"),
              segment_inertias(body, "mesh")]  # the mesh table has the pelvis too
    assert list(tables[0]) == ["thigh_r", "shank_r", "foot_r", "thigh_l", "shank_l", "foot_l"]
    assert list(tables[1]) == body.part_names
    for trial in range(10):
        inertias = tables[trial % 2]
        pm, index = pinocchio_tree(body, inertias)
        data = pm.createData()
        X = gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3)), rng.normal(size=3) + [0, 0, 3])
        q = rng.uniform(-0.6, 0.6, body.n_dofs)
        twist = rng.normal(size=6)
        rates = rng.normal(size=body.n_dofs) * 3
        motion = ChainMotion(np.zeros(1), np.zeros(1, int), X.matrix()[None], q[None],
                             twist[None], rates[None], "test")
        st = segment_states(body, motion, inertias)
        g_cam = rng.normal(size=3)
        g_cam /= np.linalg.norm(g_cam)
        en = segment_energies(st, np.zeros(1), gravity_cam=g_cam, datum=0.0)
        q_pin = np.zeros(pm.nq)
        v_pin = np.zeros(pm.nv)
        q_pin[:7] = np.concatenate([X.translation(), pin.Quaternion(X.rotation().matrix()).coeffs()])
        v_pin[:6] = np.concatenate([twist[3:], twist[:3]])  # pinocchio: (linear, angular), local
        for j, d in enumerate(body.dofs):
            iq, iv = index[d.name]
            q_pin[iq], v_pin[iv] = q[j], rates[j]
        ke = pin.computeKineticEnergy(pm, data, q_pin, v_pin)
        assert en.kinetic[0] == pytest.approx(ke, rel=TOL["biomech_pinocchio_rel"])
        pm.gravity = pin.Motion(np.concatenate([9.81 * g_cam, np.zeros(3)]))
        pe = pin.computePotentialEnergy(pm, data, q_pin)
        assert en.potential.sum() == pytest.approx(pe, rel=TOL["biomech_pinocchio_rel"])


def test_de_levas_foot_from_heel_to_toe(body):
    seg = segment_inertias(body, "deleva", body_mass=80.0, sex="female")
    frac, com, r_sag, r_trans, r_long = DELEVA_1996["foot"]["female"]
    for side in ("_r", "_l"):
        heel, toe = body.landmarks[f"heel{side}"].point, body.landmarks[f"toe{side}"].point
        f = seg[f"foot{side}"]
        assert f.mass == pytest.approx(frac * 80.0)
        np.testing.assert_allclose(f.com_model, heel + com * (toe - heel), atol=1e-12)
        L = np.linalg.norm(toe - heel)
        axis = (toe - heel) / L  # the heel-toe axis carries the "longitudinal" radius
        assert axis @ f.inertia_model @ axis == pytest.approx(frac * 80.0 * (r_long * L) ** 2)
    assert [s.kind for s in model_segments(body)] == ["thigh", "shank", "foot"] * 2
    with pytest.raises(InputError, match="dempster table has no foot") as e:
        segment_inertias(body, "dempster", body_mass=80.0, sex="male")
    assert e.value.field == "table"


def test_one_limb_per_leg(body):
    assert model_limbs(body, ["thigh_r", "shank_r", "foot_r", "thigh_l", "shank_l"]) == [
        ["thigh_r", "shank_r", "foot_r"], ["thigh_l", "shank_l"]]
    assert model_limbs(body) == [["thigh_r", "shank_r", "foot_r"],
                                 ["thigh_l", "shank_l", "foot_l"], ["pelvis"]]
    leg = load_model(data_dir() / "models" / "leg")
    assert model_limbs(leg) is None


def _pedalling_body(body, n=241, fs=60.0, cadence_rpm=60.0):
    """Both legs pedalling half a turn apart (smooth laws of the crank angle), pelvis still."""
    t = np.arange(n) / fs
    phi = 2 * np.pi * cadence_rpm / 60.0 * t
    q = np.zeros((n, body.n_dofs))
    for side, lag in (("_r", 0.0), ("_l", np.pi)):
        p = phi + lag
        q[:, body.dof_index(f"hip_flexion{side}")] = np.radians(55 + 20 * np.cos(p))
        q[:, body.dof_index(f"knee_flexion{side}")] = np.radians(70 + 38 * np.cos(p - 0.4))
        q[:, body.dof_index(f"ankle_flexion{side}")] = np.radians(-5 + 10 * np.sin(p))
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]]).T @ \
        np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    T[:3, 3] = [0.0, -0.3, 2.5]
    poses = [T] * n
    return PoseTable.from_poses(np.arange(n), t, poses, q, body.dof_names)


def test_both_legs_internal_work_per_crank_cycle(body):
    table = _pedalling_body(body)
    inertias = segment_inertias(body, "deleva", body_mass=75.0, sex="male")
    res = analyse_energy(table, body, inertias, gravity_cam=(0, 1, 0), cutoff_hz=None)
    assert res.cycles is not None and len(res.work) == 3  # from the right pedal spindle
    assert all(r["cadence_rpm"] == pytest.approx(60.0, rel=0.02) for r in res.work)
    for k in ("foot_r_e", "foot_l_e", "thigh_l_ke_r"):
        assert k in res.columns
    # the legs do not exchange energy: per-leg limbs give at least the work of one group (not
    # much more here: half a turn apart, the legs' kinetic energies swing at twice the cadence
    # in phase)
    legs = model_limbs(body, inertias)
    assert legs == [["thigh_r", "shank_r", "foot_r"], ["thigh_l", "shank_l", "foot_l"]]
    en = res.energies
    per_leg = mechanical_work(en, limbs=legs)["w_internal"]
    one = mechanical_work(en, limbs=None)["w_internal"]
    assert res.whole["w_internal"] == pytest.approx(per_leg)
    assert per_leg >= one
    # and each leg's internal work is the single-leg sum of its own segments
    right = mechanical_work(en, limbs=[legs[0]])["w_internal"]
    left = mechanical_work(en, limbs=[legs[1]])["w_internal"]
    assert per_leg == pytest.approx(right + left)
    assert right == pytest.approx(left, rel=0.05)  # mirrored legs, mirrored motion


def test_energy_report_on_the_lower_body(body, tmp_path):
    table = _pedalling_body(body, n=130)
    rep = energy_report(table, body, tmp_path / "en", body_mass=75.0, sex="male",
                        gravity=(0, 1, 0), gravity_source="--gravity", cutoff_hz=None)
    assert set(rep.summary["segments"]) == {"thigh_r", "shank_r", "foot_r", "thigh_l",
                                            "shank_l", "foot_l"}
    header = (tmp_path / "en" / "energies.csv").read_text().splitlines()[0].split(",")
    assert "foot_l_ke_r" in header and "thigh_r_pe" in header
    assert rep.summary["cycles"] == 1
