"""Tracking the whole cyclist (issue 15): the lower body on its near leg, on a bicycle.

A short `cyclist` sequence (tights, 640x480, seed 3: not a benchmark seed) tracked from its
perturbed init.json with the default settings; benchmarks/cyclist_accuracy.py measures the
long sequences and the other presets; tests/test_tracker_ankle.py the near ankle (within its
3 deg on tights and jeans seed 0 over 10 s, not on tights seed 1 nor in the oblique view:
README). At 320x240 the same seed settles 4 deg off in knee flexion with the hip
adducted 12 deg (the near leg is ~100 px tall): the targets are for phone-sized frames.
"""

from __future__ import annotations

import numpy as np
import pytest

from monotrack import load_camera, load_model
from monotrack.evaluate import evaluate_poses
from monotrack.io import read_init, read_pose_csv
from monotrack.synth import SynthConfig, write_sequence
from monotrack.track import track_video

#: The issue's targets for the near leg (RMSE, degrees; the ankle's 3 deg: the benchmark).
TARGETS = {"knee_flexion_r": 1.0, "hip_flexion_r": 2.0}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("cyclist")
    cfg = SynthConfig(scene="cyclist", frames=40, fps=60.0, seed=3, output="png")
    write_sequence(cfg, d / "seq", overwrite=True, progress=False)
    model = load_model(d / "seq" / "model")
    init = read_init(d / "seq" / "init.json", model.dof_names)
    summary = track_video(d / "seq" / "frames", model, load_camera(d / "seq" / "camera.json"),
                          init, d / "trk", fps=60.0, progress=False, store_matches=False)
    truth = read_pose_csv(d / "seq" / "truth.csv", model.dof_names)
    est = read_pose_csv(d / "trk" / "poses.csv", model.dof_names)
    ev = evaluate_poses(est, truth, [x.type for x in model.dofs])
    return d, model, summary, est, ev


def test_the_near_leg_is_tracked_within_the_targets(run):
    d, model, summary, est, ev = run
    assert summary["status"]["tracked"] >= 36  # of 40
    for name in ("knee_flexion_r", "hip_flexion_r"):
        assert ev["dofs"][name]["rmse_deg"] <= TARGETS[name], name
    assert ev["root_rotation_rmse_deg"] < 3.0
    t = ev["translation_rmse_mm"]
    assert max(t["x"], t["y"]) < 5.0 and t["z"] < 20.0
    log = (d / "trk" / "tracking.log").read_text()
    assert "near leg r: knee_flexion_r required for tracked" in log


def test_the_far_leg_is_not_measured_and_says_so(run):
    """The far leg is held; its reported covariance is what its limits allow (uniform over
    them, uncorrelated), not the hold's 2 degrees."""
    d, model, *_ = run
    cov = np.load(d / "trk" / "covariance.npy")
    lo, hi = model.widened_limits(0.0)
    for name in ("hip_flexion_l", "knee_flexion_l", "ankle_inversion_l"):
        j = 6 + model.dof_index(name)
        want = (hi[j - 6] - lo[j - 6]) ** 2 / 12.0
        np.testing.assert_allclose(cov[1:, j, j], want, rtol=1e-12)
        off = np.delete(cov[1:, j, :], j, axis=1)
        assert np.all(off == 0.0)
    # the near leg's are the filter's own: small and correlated
    j = 6 + model.dof_index("knee_flexion_r")
    assert np.all(np.sqrt(cov[1:, j, j]) < np.radians(5.0))
    assert np.any(cov[1:, j, 6 + model.dof_index("hip_flexion_r")] != 0.0)
