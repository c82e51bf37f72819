"""Tracking with a rig (issue 19): `monotrack synth --rig`, `monotrack track V0 V1 --rig` with
a camera that drops out, `monotrack smooth-rig`, and the command's bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from monotrack import load_model
from monotrack.camera import load_rig
from monotrack.cli import main
from monotrack.io import read_pose_csv

FRAMES = 14
#: frames of camera 1 replaced by its empty background (the leg gone: occlusion, a dropped
#: frame)
DROPPED = (6, 7, 8)


@pytest.fixture(scope="module")
def rig_seq(tmp_path_factory):
    out = tmp_path_factory.mktemp("rigseq") / "seq"
    assert main(["synth", "--scene", "cycling-leg", "--rig", "side+front", "--frames",
                 str(FRAMES), "--format", "png", "--out", str(out), "--quiet"]) == 0
    return out


def test_synth_rig_writes_views_rig_and_world_truth(rig_seq):
    rig = load_rig(rig_seq / "rig.json")
    assert rig.names == ["side", "front"] and rig.fps == 60.0
    model = load_model(rig_seq / "cam0" / "model")
    world = read_pose_csv(rig_seq / "truth_world.csv", model.dof_names)
    for i, rc in enumerate(rig.cameras):
        truth = read_pose_csv(rig_seq / f"cam{i}" / "truth.csv", model.dof_names)
        assert len(truth) == FRAMES
        # each camera's truth is cam_T_world · world_T_model (to the files' printed digits)
        for f in (0, FRAMES - 1):
            np.testing.assert_allclose(rc.cam_T_model(world.pose(f)).matrix(),
                                       truth.pose(f).matrix(), atol=1e-8)
            np.testing.assert_array_equal(truth.dofs[f], world.dofs[f])
    # the two cameras look at the leg from directions 90 degrees apart
    axes = [rc.cam_T_world[2, :3] for rc in rig.cameras]
    assert abs(float(np.dot(*axes))) < 1e-9
    assert (rig_seq / "init.json").read_text() == (rig_seq / "cam0" / "init.json").read_text()


def _background(frames: Path):
    import cv2

    image = cv2.imread(str(frames / "00000.png"), cv2.IMREAD_GRAYSCALE)
    image[:] = np.median(image)  # the plain background, no leg
    return image


@pytest.fixture(scope="module")
def blanked_seq(rig_seq, tmp_path_factory):
    """The rig sequence with camera 1's frames DROPPED replaced by the empty background."""
    import cv2

    seq = tmp_path_factory.mktemp("blanked") / "seq"
    shutil.copytree(rig_seq, seq)
    frames1 = seq / "cam1" / "frames"
    background = _background(frames1)
    for f in DROPPED:
        cv2.imwrite(str(frames1 / f"{f:05d}.png"), background)
    return seq


def _track(seq, frames1, rig_json, out, front_end) -> None:
    assert main(["track", str(seq / "cam0" / "frames"), str(frames1), "--rig", str(rig_json),
                 "--model", str(seq / "cam0" / "model"), "--init", str(seq / "init.json"),
                 "--out", str(out), "--front-end", front_end, "--quiet"]) == 0


@pytest.fixture(scope="module")
def joint_run(blanked_seq, tmp_path_factory):
    out = tmp_path_factory.mktemp("joint") / "track"
    _track(blanked_seq, blanked_seq / "cam1" / "frames", blanked_seq / "rig.json", out, "joint")
    return out


@pytest.mark.parametrize("front_end", ["views", "joint"])
def test_track_with_a_rig_and_a_camera_that_drops_out(blanked_seq, joint_run, tmp_path, capsys,
                                                      front_end):
    """Camera 1 loses the leg for three frames; camera 0 carries them, every frame of the joint
    solve is tracked, in the world frame, close to the truth (both front ends)."""
    seq = blanked_seq
    if front_end == "joint":
        out = joint_run
    else:
        out = tmp_path / "track"
        _track(seq, seq / "cam1" / "frames", seq / "rig.json", out, front_end)
    model = load_model(seq / "cam0" / "model")
    view1 = read_pose_csv(out / "view1_front" / "poses.csv", model.dof_names)
    st1 = dict(zip(view1.frame.tolist(), view1.extra["status"]))
    assert all(st1[f] != "tracked" for f in DROPPED)
    meta = json.loads((out / "track.json").read_text())
    assert meta["frame"].startswith("world")
    assert meta["texture_points"] == "landmarks"  # the default joint solve
    used = meta["frames_used_per_view"]
    assert used["side"] == FRAMES and used["front"] <= FRAMES - len(DROPPED)
    joint = read_pose_csv(out / "poses.csv", model.dof_names)
    assert list(joint.frame) == list(range(FRAMES))
    assert set(joint.extra["status"]) == {"tracked"}
    truth = read_pose_csv(seq / "truth_world.csv", model.dof_names)
    flex = model.dof_names.index("knee_flexion")
    for i in range(FRAMES):
        # the tracker's targets (README): translation 5 mm, knee flexion 1 deg
        assert np.abs(joint.tvec[i] - truth.tvec[i]).max() < 0.005
        assert abs(np.degrees(joint.dofs[i, flex] - truth.dofs[i, flex])) < 1.0
    cov = np.load(out / "covariance.npy")
    assert cov.shape == (FRAMES, 6 + model.n_dofs, 6 + model.n_dofs)
    assert np.all(np.isfinite(cov))
    # smooth-rig on the view folders gives the same poses as track --rig's joint solve
    capsys.readouterr()
    assert main(["smooth-rig", str(out / "view0_side"), str(out / "view1_front"), "--rig",
                 str(seq / "rig.json"), "--model", str(seq / "cam0" / "model"), "--out",
                 str(tmp_path / "again"), "--quiet"]) == 0
    assert (tmp_path / "again" / "poses.csv").read_bytes() == (out / "poses.csv").read_bytes()


def test_frame_offsets(blanked_seq, joint_run, tmp_path):
    """Camera 1's video starting two frames earlier (two extra frames before the first, its
    frames renumbered), with ``frame_offset: 2`` in rig.json: the same joint result to the
    byte, its view folder in its own numbering."""
    import cv2

    shifted = tmp_path / "cam1_frames"
    shifted.mkdir()
    background = _background(blanked_seq / "cam1" / "frames")
    for f in (0, 1):
        cv2.imwrite(str(shifted / f"{f:05d}.png"), background)
    for f in range(FRAMES):
        shutil.copyfile(blanked_seq / "cam1" / "frames" / f"{f:05d}.png",
                        shifted / f"{f + 2:05d}.png")
    d = json.loads((blanked_seq / "rig.json").read_text())
    d["cameras"][1]["frame_offset"] = 2
    (tmp_path / "rig.json").write_text(json.dumps(d))
    out = tmp_path / "track"
    _track(blanked_seq, shifted, tmp_path / "rig.json", out, "joint")
    assert (out / "poses.csv").read_bytes() == (joint_run / "poses.csv").read_bytes()
    model = load_model(blanked_seq / "cam0" / "model")
    view1 = read_pose_csv(out / "view1_front" / "poses.csv", model.dof_names)
    assert list(view1.frame) == list(range(2, FRAMES + 2))
    assert (out / "view1_front" / "matches" / f"{FRAMES + 1:05d}.npz").is_file()


def test_track_rig_bad_input(rig_seq, joint_run, tmp_path, capsys):
    base = ["--model", str(rig_seq / "cam0" / "model"), "--init", str(rig_seq / "init.json"),
            "--out", str(tmp_path / "o"), "--quiet"]
    v0, v1 = str(rig_seq / "cam0" / "frames"), str(rig_seq / "cam1" / "frames")
    rig = str(rig_seq / "rig.json")
    # three videos for a rig of two cameras
    assert main(["track", v0, v1, v0, "--rig", rig, *base]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert rig in err and "cameras" in err and "3 videos for a rig of 2 cameras" in err
    # one video for two cameras
    assert main(["track", v0, "--rig", rig, *base]) == 2
    assert "1 videos for a rig of 2 cameras" in capsys.readouterr().err
    # two videos without a rig
    assert main(["track", v0, v1, "--camera", str(rig_seq / "cam0" / "camera.json"),
                 *base]) == 2
    assert "--rig" in capsys.readouterr().err
    # smooth-rig: a folder count other than the rig's; a rig whose camera is not the one a
    # folder was tracked with (naming that folder's track.json and the field)
    views = [str(joint_run / "view0_side"), str(joint_run / "view1_front")]
    assert main(["smooth-rig", views[0], "--rig", rig, "--model",
                 str(rig_seq / "cam0" / "model"), "--out", str(tmp_path / "o2")]) == 2
    assert "1 tracked folders for a rig of 2 cameras" in capsys.readouterr().err
    d = json.loads((rig_seq / "rig.json").read_text())
    d["cameras"][1]["fx"] = 901.0
    (tmp_path / "rig2.json").write_text(json.dumps(d))
    assert main(["smooth-rig", *views, "--rig", str(tmp_path / "rig2.json"), "--model",
                 str(rig_seq / "cam0" / "model"), "--out", str(tmp_path / "o3")]) == 2
    err = capsys.readouterr().err
    assert str(joint_run / "view1_front" / "track.json") in err and "camera:" in err
    # a bad rig.json: one line naming the file and field
    d = json.loads((rig_seq / "rig.json").read_text())
    d["cameras"][1]["cam_T_world"][0][0] = 2.0
    (tmp_path / "bad.json").write_text(json.dumps(d))
    assert main(["track", v0, v1, "--rig", str(tmp_path / "bad.json"), *base]) == 2
    err = capsys.readouterr().err
    assert "bad.json" in err and "cameras[1].cam_T_world" in err
    # cameras at different frame rates, and options a rig run does not take yet
    d = json.loads((rig_seq / "rig.json").read_text())
    d["cameras"][1]["fps"] = 30.0
    (tmp_path / "rates.json").write_text(json.dumps(d))
    assert main(["track", v0, v1, "--rig", str(tmp_path / "rates.json"), *base]) == 2
    assert "frame rates differ" in capsys.readouterr().err
    assert main(["track", v0, v1, "--rig", rig, "--overlay", str(tmp_path / "o.mp4"),
                 *base]) == 2
    assert "--overlay" in capsys.readouterr().err
    assert main(["track", v0, "--front-end", "joint", "--camera",
                 str(rig_seq / "cam0" / "camera.json"), *base]) == 2
    assert "--front-end: only with --rig" in capsys.readouterr().err
    # synth: an unknown or repeated view
    assert main(["synth", "--rig", "side+top", "--out", str(tmp_path / "s"), "--quiet"]) == 2
    assert "--rig" in capsys.readouterr().err
    assert main(["synth", "--rig", "side+side", "--out", str(tmp_path / "s"), "--quiet"]) == 2
    assert "repeated" in capsys.readouterr().err
