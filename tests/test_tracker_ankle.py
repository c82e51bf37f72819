"""The near ankle of the lower body on a bicycle (issue 15; docs/tracker.md, "A lower body on a
bicycle").

The sole rests on its pedal, whose dark body is the step its limbs would register on: the foot
has no limbs near its ``pedal_spindle`` landmark. A foot its frame does not show (one limb, on
the rear tyre's edge) is not measured by it: its matches are dropped, its DOFs held and
reported as not measured (``hold_unseen_ends``). A short ``cyclist`` sequence
(tights, seed 0, 640x480) whose first 20 frames held the ankle 8-9 deg plantarflexed on the
pedal's underside before.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from conftest import LEG_PATH, TOL

from monotrack import load_camera, load_model
from monotrack.io import read_init, read_pose_csv
from monotrack.synth import SynthConfig, write_sequence
from monotrack.track import Tracker, TrackerConfig
from monotrack.track._modalities import pedal_contact_vertices

N_FRAMES = 24
BODY_PATH = LEG_PATH.parents[1] / "lower_body"


@pytest.fixture(scope="module")
def tights(tmp_path_factory):
    d = tmp_path_factory.mktemp("ankle")
    write_sequence(SynthConfig(scene="cyclist", frames=N_FRAMES, fps=60.0, seed=0,
                               output="png"), d, overwrite=True, progress=False)
    model = load_model(d / "model")
    return (d, model, load_camera(d / "camera.json"), read_init(d / "init.json", model.dof_names),
            read_pose_csv(d / "truth.csv", model.dof_names),
            [(k, cv2.imread(str(d / "frames" / f"{k:05d}.png"), 0)) for k in range(N_FRAMES)])


def test_the_sole_over_the_pedal_is_the_contact_region():
    model = load_model(BODY_PATH)
    V = np.asarray(model.parts["foot_r"].mesh.vertices, float)
    spindle = model.landmarks["pedal_spindle_r"].point
    inside = pedal_contact_vertices(model, "foot_r", 0.06)
    d = np.linalg.norm((V - spindle)[:, [0, 2]], axis=1)  # from the spindle's axis (y)
    assert inside.any() and not inside.all()
    assert np.all(d[inside] <= 0.06) and np.all(d[~inside] > 0.06)
    # the toe tip, the heel and the instep above the ankle's front are not in it
    for name in ("toe_r", "heel_r"):
        p = model.landmarks[name].point
        assert not inside[np.argmin(np.linalg.norm(V - p, axis=1))], name
    assert not inside[np.argmax(V[:, 2])]
    # only a part with a pedal_spindle landmark has one; 0 m: none
    assert pedal_contact_vertices(model, "shank_r", 0.06) is None
    assert pedal_contact_vertices(model, "foot_r", 0.0) is None
    leg = load_model(LEG_PATH)
    assert all(pedal_contact_vertices(leg, n, 0.06) is None for n in leg.part_names)
    with pytest.raises(Exception, match="metres"):
        TrackerConfig(pedal_contact_radius_m=-0.01).validate()


def test_no_foot_limb_is_registered_on_the_sole_over_the_pedal(tights):
    d, model, camera, init, truth, frames = tights
    k = 10
    pose, q = truth.pose(k), truth.dofs[k]
    inside = pedal_contact_vertices(model, "foot_r", 0.06)
    V = np.asarray(model.parts["foot_r"].mesh.vertices, float)

    def on_sole(matches):
        ends = [m for m in matches if m.part == "foot_r"]
        hit = [np.min(np.linalg.norm(V[inside] - p, axis=1)) < 1e-9
               for m in ends for p in (m.end_model_a, m.end_model_b)]
        return sum(hit), len(ends)

    for radius, want_sole in ((0.0, True), (0.06, False)):
        tr = Tracker(model, camera, 60.0, TrackerConfig(pedal_contact_radius_m=radius))
        tr._choose_near_leg(pose, q)
        n_sole, n_foot = on_sole(tr.limb_matches(frames[k][1], pose, q))
        assert n_foot > 0
        assert (n_sole > 0) == want_sole, radius


def test_the_near_ankle_is_not_held_on_the_pedal(tights):
    d, model, camera, init, truth, frames = tights
    ia, ik = model.dof_index("ankle_flexion_r"), model.dof_index("knee_flexion_r")
    before = TrackerConfig(pedal_contact_radius_m=0.0, hold_unseen_ends=False)
    rmse = {}
    for name, config in (("before", before), ("now", TrackerConfig())):
        results = Tracker(model, camera, 60.0, config).run(frames, init.cam_T_model, init.dofs)
        assert all(r.status == "tracked" for r in results)
        err = np.degrees(np.array([r.state.dofs for r in results]) - truth.dofs[:N_FRAMES])
        rmse[name] = np.sqrt(np.mean(err ** 2, axis=0))
    # before: the sole's limbs on the pedal's underside from frame 1, the ankle 8-9 deg off
    # (7.5 deg RMSE on the ankle's branch; 5.7 with the texture threshold of the clothing
    # changes): without the two changes the target is missed
    assert rmse["before"][ia] > 1.5 * TOL["cyclist_ankle_flexion_deg"]
    assert rmse["now"][ia] <= TOL["cyclist_ankle_flexion_deg"]
    assert rmse["now"][ik] <= TOL["cyclist_knee_flexion_deg"]


def test_a_foot_the_frame_does_not_show_is_held_and_reported_not_measured(tights):
    d, model, camera, init, truth, frames = tights
    tr = Tracker(model, camera, 60.0)
    results = tr.run(frames[:3], init.cam_T_model, init.dofs)
    ia = model.dof_index("ankle_flexion_r")
    # frame 3 with the foot's matches gone (all its limbs looked for, none found)
    k = 3
    held = tr._last_good_state.dofs[ia]
    real = tr.limbs.matches

    def no_foot(*a, **kw):
        em, n = real(*a, **kw)
        return [m for m in em if m.part != "foot_r"], n

    tr.limbs.matches = no_foot
    r = tr.step(k, frames[k][1])
    assert r.status == "tracked"
    assert not any(m.part == "foot_r" for m in r.edge_matches)
    assert any("foot_r not seen" in line for line in tr.log)
    assert abs(np.degrees(r.state.dofs[ia] - held)) < 2.0  # the hold, not the motion model
    lo, hi = model.widened_limits(0.0)
    j = 6 + ia
    np.testing.assert_allclose(r.state.covariance[j, j], (hi[ia] - lo[ia]) ** 2 / 12.0,
                               rtol=1e-12)
    assert np.all(np.delete(r.state.covariance[j], j) == 0.0)
    # the knee is measured as before: its own sigma, not the uniform one
    jk = 6 + model.dof_index("knee_flexion_r")
    assert np.sqrt(r.state.covariance[jk, jk]) < np.radians(5.0)
    assert len(results) == 3
