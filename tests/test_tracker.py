"""The tracker end to end on short synthetic sequences with exact truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from monotrack import load_camera, load_model
from monotrack.cli import main
from monotrack.errors import InputError
from monotrack.evaluate import evaluate_poses
from monotrack.features import segment_normals
from monotrack.io import read_init, read_pose_csv
from monotrack.synth import SynthConfig, write_sequence
from monotrack.track import Tracker, TrackerConfig, load_matches, smooth_tracked, track_video

#: Accuracy bounds on a 40-frame clip (the README quotes the 600-frame figures).
BOUNDS = {"knee_flexion_deg": 1.0, "translation_xy_mm": 5.0, "translation_z_mm": 20.0,
          "root_rotation_deg": 2.5}


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    d = tmp_path_factory.mktemp("clip")
    write_sequence(SynthConfig(frames=40, fps=60.0, seed=3, output="png"), d, overwrite=True)
    return d


def _evaluate(out, clip):
    model = load_model(clip / "model")
    truth = read_pose_csv(clip / "truth.csv", model.dof_names)
    est = read_pose_csv(out / "poses.csv", model.dof_names)
    return evaluate_poses(est, truth, [d.type for d in model.dofs], np.load(out / "covariance.npy"))


def test_track_video_follows_the_truth(clip, tmp_path):
    model = load_model(clip / "model")
    camera = load_camera(clip / "camera.json")
    init = read_init(clip / "init.json", model.dof_names)
    summary = track_video(clip / "frames", model, camera, init, tmp_path, fps=60.0,
                          progress=False)
    assert summary["frames"] == 40 and summary["status"]["tracked"] == 40
    ev = _evaluate(tmp_path, clip)
    assert ev["frames_tracked"] == 40
    assert ev["dofs"]["knee_flexion"]["rmse_deg"] < BOUNDS["knee_flexion_deg"]
    t = ev["translation_rmse_mm"]
    assert t["x"] < BOUNDS["translation_xy_mm"] and t["y"] < BOUNDS["translation_xy_mm"]
    assert t["z"] < BOUNDS["translation_z_mm"]
    assert ev["root_rotation_rmse_deg"] < BOUNDS["root_rotation_deg"]
    # outputs: columns, covariances, stored matches
    header = (tmp_path / "poses.csv").read_text().splitlines()[0].split(",")
    assert header[:11] == ["frame", "time", "rx", "ry", "rz", "tx", "ty", "tz", *model.dof_names]
    assert {"status", "n_points", "n_limbs", "v_wx", "v_knee_flexion"} <= set(header)
    cov = np.load(tmp_path / "covariance.npy")
    assert cov.shape == (40, 9, 9)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    pts, edges = load_matches(tmp_path / "matches" / "00020.npz", model)
    assert len(pts) > 20 and len(edges) > 5
    assert "frame 39: tracked" in (tmp_path / "tracking.log").read_text()


def test_tracking_is_deterministic(clip):
    model = load_model(clip / "model")
    camera = load_camera(clip / "camera.json")
    init = read_init(clip / "init.json", model.dof_names)
    import cv2

    frames = [(k, cv2.imread(str(clip / "frames" / f"{k:05d}.png"), 0)) for k in range(8)]
    a = Tracker(model, camera, 60.0).run(frames, init.cam_T_model, init.dofs)
    b = Tracker(model, camera, 60.0).run(frames, init.cam_T_model, init.dofs)
    for ra, rb in zip(a, b):
        assert ra.state.pose.equals(rb.state.pose, 0.0)
        np.testing.assert_array_equal(ra.state.dofs, rb.state.dofs)


def test_points_are_renewed_lifo_and_kept_near_their_count(clip):
    model = load_model(clip / "model")
    camera = load_camera(clip / "camera.json")
    init = read_init(clip / "init.json", model.dof_names)
    import cv2

    frames = [(k, cv2.imread(str(clip / "frames" / f"{k:05d}.png"), 0)) for k in range(12)]
    tr = Tracker(model, camera, 60.0, TrackerConfig(lifetime=10))
    tr.run(frames[:1], init.cam_T_model, init.dofs)
    initial = set(tr.points.ids)
    for k, img in frames[1:11]:
        tr.step(k, img)
    assert not initial & set(tr.points.ids), "initial points remain after `lifetime` frames"
    assert len(tr.points) >= 0.9 * tr.config.n_points


def test_cli_track_evaluate_and_errors(clip, tmp_path, capsys):
    out = tmp_path / "out"
    args = ["track", str(clip / "frames"), "--fps", "60", "--model", str(clip / "model"),
            "--camera", str(clip / "camera.json"), "--init", str(clip / "init.json"),
            "--out", str(out), "--end", "15", "--quiet", "--overlay", str(out / "ov.mp4")]
    assert main(args) == 0
    std = capsys.readouterr()
    assert "tracked 15 frames" in std.out
    assert (out / "ov.mp4").stat().st_size > 1000
    # the report at the end of track (15 frames: no whole crank cycle), its video from --overlay
    from monotrack.report import H264_HINT, h264_available, video_info

    assert f"wrote {out}/report.html (no crank cycle)" in std.out
    page = (out / "report.html").read_text()
    assert "fig-status" in page and "15 frames" in page
    if h264_available():
        assert 'src="report_overlay.mp4"' in page
        assert video_info(out / "report_overlay.mp4")["frames"] == 15
    else:
        assert H264_HINT in std.err and not (out / "report_overlay.mp4").exists()
    (out / "report.html").unlink()  # `report` finds the model in track.json's inputs
    assert main(["report", str(out), "--no-video", "--quiet"]) == 0
    assert "fig-status" in (out / "report.html").read_text()
    assert main(["evaluate", str(out), str(clip), "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert ev["frames_tracked"] == 15
    # a camera of the wrong size, a frame folder without --fps, an init behind the camera
    cam = json.loads((clip / "camera.json").read_text())
    (tmp_path / "cam.json").write_text(json.dumps({**cam, "width": 320}))
    bad = [a if a != str(clip / "camera.json") else str(tmp_path / "cam.json") for a in args]
    assert main(bad) == 2
    assert "the camera is 320x480 but the video's frames are 640x480" in capsys.readouterr().err
    nofps = [a for a in args if a not in ("--fps", "60")]
    assert main(nofps) == 2
    assert "give --fps" in capsys.readouterr().err
    init = json.loads((clip / "init.json").read_text())
    (tmp_path / "init.json").write_text(json.dumps({**init, "tz": -2.0}))
    bad = [a if a != str(clip / "init.json") else str(tmp_path / "init.json") for a in args]
    assert main(bad) == 2
    assert "init.json: tz: the model origin is at or behind the camera" in capsys.readouterr().err


def test_smooth_from_stored_matches(clip, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["track", str(clip / "frames"), "--fps", "60", "--model", str(clip / "model"),
                 "--camera", str(clip / "camera.json"), "--init", str(clip / "init.json"),
                 "--out", str(out), "--quiet"]) == 0
    filt = _evaluate(out, clip)
    fcov = np.load(out / "covariance.npy")
    for mode in ("batch", "fixed-lag"):
        # default: the texture points are landmark variables
        assert main(["smooth", str(out), "--model", str(clip / "model"), "--mode", mode,
                     "--quiet"]) == 0
        sm = out / f"smooth_{mode}"
        ev = _evaluate(sm, clip)
        assert ev["frames_tracked"] == 40
        # re-estimating where the points sit on the body removes the filter's offsets carried
        # by them: knee flexion clearly better (measured 0.54x on this clip, 0.58-0.73x on the
        # 600-frame seeds 0-2, benchmarks/smoothing.py), and the covariances calibrated (the
        # filter's, which take the points' coordinates as exact, give a NEES ~ 120 here)
        assert ev["dofs"]["knee_flexion"]["rmse_deg"] <= 0.85 * filt["dofs"]["knee_flexion"]["rmse_deg"]
        assert filt["nees"]["mean"] > 30
        assert 3.0 <= ev["nees"]["mean"] <= 20.0, ev["nees"]
        cov = np.load(sm / "covariance.npy")
        assert cov.shape == (40, 9, 9) and np.all(np.linalg.eigvalsh(cov) > 0)
        vcov = np.load(sm / "velocity_covariance.npy")
        assert vcov.shape == (40, 9, 9)
        # fixed points: the filter's own factors re-solved
        fixed = tmp_path / f"fixed_{mode}"
        assert main(["smooth", str(out), "--model", str(clip / "model"), "--mode", mode,
                     "--no-landmarks", "--out", str(fixed), "--quiet"]) == 0
        ev = _evaluate(fixed, clip)
        # smoothing uses frames after k too: it must not be worse than filtering
        for name in ("knee_flexion", "knee_varus_valgus"):
            assert ev["dofs"][name]["rmse_deg"] <= 1.05 * filt["dofs"][name]["rmse_deg"]
        # smoothed covariances are no larger than filtered ones (more data)
        cov = np.load(fixed / "covariance.npy")
        assert np.all(np.trace(cov, axis1=1, axis2=2) <= np.trace(fcov, axis1=1, axis2=2) * 1.001)
    capsys.readouterr()
    assert main(["smooth", str(tmp_path), "--model", str(clip / "model")]) == 2
    assert "no track.json" in capsys.readouterr().err


def test_smoothing_matches_without_point_identities(clip, tmp_path, capsys):
    """Matches stored before the point ids: fixed points by default, landmarks refused."""
    model = load_model(clip / "model")
    camera = load_camera(clip / "camera.json")
    init = read_init(clip / "init.json", model.dof_names)
    out = tmp_path / "out"
    track_video(clip / "frames", model, camera, init, out, fps=60.0, end=12, progress=False)
    for f in sorted((out / "matches").iterdir()):
        d = dict(np.load(f))
        assert {"point_id", "point_born", "point_normal"} <= set(d)
        for key in ("point_id", "point_born", "point_normal"):
            d.pop(key)
        np.savez(f, **d)
    s = smooth_tracked(out, model, "batch", progress=False)
    assert s["landmarks"] is False and s["frames"] == 12
    with pytest.raises(InputError, match="point identities"):
        smooth_tracked(out, model, "batch", progress=False, landmarks=True)
    capsys.readouterr()
    assert main(["smooth", str(out), "--model", str(clip / "model"), "--quiet"]) == 0
    assert "fixed points" in capsys.readouterr().out


def test_track_in_batch_mode_writes_smoothed_and_filtered(clip, tmp_path):
    model = load_model(clip / "model")
    camera = load_camera(clip / "camera.json")
    init = read_init(clip / "init.json", model.dof_names)
    track_video(clip / "frames", model, camera, init, tmp_path, fps=60.0, end=20, mode="batch",
                progress=False)
    assert (tmp_path / "poses_filter.csv").exists() and (tmp_path / "poses.csv").exists()
    assert len(read_pose_csv(tmp_path / "poses.csv", model.dof_names)) == 20


def test_killed_run_resumes_to_the_same_result(clip, tmp_path):
    """`track` writes each frame as it goes; --resume after a kill gives the uninterrupted result."""
    import signal
    import subprocess
    import sys
    import time

    base = [sys.executable, "-m", "monotrack", "track", str(clip / "frames"), "--fps", "60",
            "--model", str(clip / "model"), "--camera", str(clip / "camera.json"),
            "--init", str(clip / "init.json"), "--quiet"]
    full, cut = tmp_path / "full", tmp_path / "cut"
    subprocess.run(base + ["--out", str(full)], check=True, capture_output=True)
    proc = subprocess.Popen(base + ["--out", str(cut)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            p = cut / "poses.csv.partial"
            if p.exists() and len(p.read_text().splitlines()) > 15:
                break
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    rows = len((cut / "poses.csv.partial").read_text().splitlines()) - 1
    assert 15 <= rows < 40, "the run was not interrupted mid-way"
    assert (cut / "checkpoint.npz").exists()
    assert not (cut / "poses.csv").exists()  # an unfinished run has no result to be read
    evaluate = subprocess.run([sys.executable, "-m", "monotrack", "smooth", str(cut),
                               "--model", str(clip / "model")], capture_output=True, text=True)
    assert evaluate.returncode == 2 and "has not finished" in evaluate.stderr
    done = subprocess.run(base + ["--out", str(cut), "--resume"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert (cut / "poses.csv").read_bytes() == (full / "poses.csv").read_bytes()
    np.testing.assert_array_equal(np.load(cut / "covariance.npy"), np.load(full / "covariance.npy"))
    assert not (cut / "checkpoint.npz").exists()
    again = subprocess.run(base + ["--out", str(cut), "--resume"], capture_output=True, text=True)
    assert again.returncode == 2 and "nothing to resume" in again.stderr


def test_gross_outliers_in_point_matches_are_rejected(clip, tmp_path, monkeypatch):
    """20 % of the point matches replaced by gross outliers: the accuracy bounds still hold."""
    from monotrack.solve import PointMatch

    rng = np.random.default_rng(7)
    original = Tracker._point_matches
    corrupted = []

    def with_outliers(self, image, kin, search_half):
        pm, tried, tracks = original(self, image, kin, search_half)
        out = []
        for m in pm:
            if rng.random() < 0.2:
                angle = rng.uniform(0, 2 * np.pi)
                shift = rng.uniform(15.0, 40.0) * np.array([np.cos(angle), np.sin(angle)])
                m = PointMatch(m.part, m.point_model, m.pixel + shift)
                corrupted.append(1)
            out.append(m)
        return out, tried, tracks

    monkeypatch.setattr(Tracker, "_point_matches", with_outliers)
    model = load_model(clip / "model")
    camera = load_camera(clip / "camera.json")
    init = read_init(clip / "init.json", model.dof_names)
    summary = track_video(clip / "frames", model, camera, init, tmp_path, fps=60.0,
                          progress=False)
    assert len(corrupted) > 300  # about 20 % of ~55 matches x 39 frames
    assert summary["status"]["tracked"] == 40
    ev = _evaluate(tmp_path, clip)
    assert ev["dofs"]["knee_flexion"]["rmse_deg"] < BOUNDS["knee_flexion_deg"]
    t = ev["translation_rmse_mm"]
    assert t["x"] < BOUNDS["translation_xy_mm"] and t["y"] < BOUNDS["translation_xy_mm"]
    assert ev["root_rotation_rmse_deg"] < BOUNDS["root_rotation_deg"]


def test_occluder_is_detected_and_the_track_recovered(tmp_path):
    """A 300 px bar sweeps over the leg for 15 frames: the hidden frames are not reported as
    tracked with garbage, and within 10 frames of the leg reappearing it is tracked again."""
    seq = tmp_path / "occluded"
    write_sequence(SynthConfig(frames=60, fps=60.0, seed=0, output="png", occluder_start=20,
                               occluder_frames=15, occluder_width_px=300.0), seq, overwrite=True)
    meta = json.loads((seq / "meta.json").read_text())
    first, stop = meta["occluder"]["frames"]
    model = load_model(seq / "model")
    camera = load_camera(seq / "camera.json")
    init = read_init(seq / "init.json", model.dof_names)
    out = tmp_path / "out"
    track_video(seq / "frames", model, camera, init, out, fps=60.0, progress=False)
    est = read_pose_csv(out / "poses.csv", model.dof_names)
    truth = read_pose_csv(seq / "truth.csv", model.dof_names)
    status = list(est.extra["status"])
    assert any(s != "tracked" for s in status[first:stop]), "the occlusion went unnoticed"
    flex = np.degrees(np.abs(est.dofs[:, 0] - truth.dofs[:, 0]))
    tracked = np.array([s == "tracked" for s in status])
    assert flex[tracked].max() < 2.0, "a frame was reported tracked with a wrong pose"
    # the leg is fully visible again at the latest when the bar has gone: recovered within 10
    assert all(s == "tracked" for s in status[stop + 10:])
    after = slice(stop + 10, None)
    assert flex[after].max() < 1.0
    t_err = 1000 * np.abs(est.tvec[after] - truth.tvec[after])
    assert t_err[:, :2].max() < 5.0


def test_truncated_video_tracks_the_decodable_frames_and_says_so(clip, tmp_path, capsys):
    import cv2

    w = cv2.VideoWriter(str(tmp_path / "v.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 60,
                        (640, 480), False)
    for k in range(40):
        w.write(cv2.imread(str(clip / "frames" / f"{k:05d}.png"), 0))
    w.release()
    data = (tmp_path / "v.avi").read_bytes()
    (tmp_path / "cut.avi").write_bytes(data[: len(data) // 2])
    out = tmp_path / "out"
    assert main(["track", str(tmp_path / "cut.avi"), "--model", str(clip / "model"),
                 "--camera", str(clip / "camera.json"), "--init", str(clip / "init.json"),
                 "--out", str(out), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "cut.avi" in err and "truncated" in err
    rows = len((out / "poses.csv").read_text().splitlines()) - 1
    assert 5 < rows < 40
    assert "truncated" in (out / "tracking.log").read_text()


@pytest.mark.parametrize("mode", ["batch", "fixed-lag"])
def test_landmark_smoothing_bridges_frames_without_matches(clip, tmp_path, mode):
    """Frames whose matches were all lost stay solvable through the motion factors."""
    model = load_model(clip / "model")
    camera = load_camera(clip / "camera.json")
    init = read_init(clip / "init.json", model.dof_names)
    out = tmp_path / "out"
    track_video(clip / "frames", model, camera, init, out, fps=60.0, end=20, progress=False)
    gap = (9, 10, 11)
    for f in gap:  # empty the frame's matches (as a frame that lost them all)
        path = out / "matches" / f"{f:05d}.npz"
        d = dict(np.load(path))
        np.savez(path, **{k: v[:0] for k, v in d.items()})
    s = smooth_tracked(out, model, mode, progress=False)
    assert s["landmarks"] is True and s["frames"] == 20
    sm = read_pose_csv(Path(s["out"]) / "poses.csv", model.dof_names)
    cov = np.load(Path(s["out"]) / "covariance.npy")
    assert np.all(np.isfinite(sm.dofs)) and np.all(np.linalg.eigvalsh(cov) > 0)
    # the gap is bridged: its frames are the least certain, and still near the truth
    tr = np.trace(cov, axis1=1, axis2=2)
    assert tr[list(gap)].min() > np.delete(tr, list(gap)).max()
    truth = read_pose_csv(clip / "truth.csv", model.dof_names)
    flex = model.dof_names.index("knee_flexion")
    err = np.degrees(np.abs(sm.dofs[list(gap), flex] - truth.dofs[list(gap), flex]))
    assert err.max() < BOUNDS["knee_flexion_deg"]


def _endpoint_offsets(model, camera, matches, cam_T_model, dofs):
    """Signed distance (px, positive on the body side of the line) of each limb's two model
    endpoints, projected at a pose, to its image line; per part."""
    kin = model.kinematics(cam_T_model, dofs)
    if not matches:
        return {}
    parts = np.repeat([model.part_index(e.part) for e in matches], 2)
    ends = np.array([p for e in matches for p in (e.end_model_a, e.end_model_b)])
    px = camera.project(model.points_cam(kin, parts, ends))[0].reshape(-1, 2, 2)
    a = np.array([e.pixel_a for e in matches])
    n = segment_normals(a, np.array([e.pixel_b for e in matches]))
    dist = np.einsum("sek,sk->se", px - a[:, None], n)                # (S, 2)
    out: dict[str, list] = {}
    for e, d in zip(matches, dist):
        out.setdefault(e.part, []).extend(d)
    return {k: np.array(v) for k, v in out.items()}


def test_limb_outline_correction_puts_the_lines_on_the_chords(clip, tmp_path):
    """At the true pose, the limbs' lines without the correction lie outside their chords (the
    convex outline's bulge, measured 0.04-0.09 px at 600 frames); with it, on them."""
    import cv2

    model = load_model(clip / "model")
    camera = load_camera(clip / "camera.json")
    truth = read_pose_csv(clip / "truth.csv", model.dof_names)
    medians = {}
    for corr in (False, True):
        tr = Tracker(model, camera, 60.0, TrackerConfig(limb_outline_correction=corr))
        offs: dict[str, list] = {}
        for f in range(0, 40, 2):
            img = cv2.imread(str(clip / "frames" / f"{f:05d}.png"), cv2.IMREAD_GRAYSCALE)
            m = tr.limb_matches(img, truth.pose(f), truth.dofs[f])
            for k, v in _endpoint_offsets(model, camera, m, truth.pose(f), truth.dofs[f]).items():
                offs.setdefault(k, []).extend(v)
        medians[corr] = {k: float(np.median(v)) for k, v in offs.items()}
    assert medians[False]["shank"] > 0.05 and medians[False]["thigh"] > 0.02
    for part in ("thigh", "shank"):              # most of the bulge removed
        assert abs(medians[True][part]) < medians[False][part] / 3
    with pytest.raises(InputError, match="limb_outline_correction"):
        TrackerConfig(limb_outline_correction="yes").validate()
    # the command line's switch reaches the tracker and is recorded
    args = ["track", str(clip / "frames"), "--fps", "60", "--model", str(clip / "model"),
            "--camera", str(clip / "camera.json"), "--init", str(clip / "init.json"),
            "--end", "3", "--quiet"]
    for flag, want in (([], False), (["--limb-outline-correction"], True)):
        out = tmp_path / f"out{want}"
        assert main(args + ["--out", str(out)] + flag) == 0
        meta = json.loads((out / "track.json").read_text())
        assert meta["config"]["limb_outline_correction"] is want


def test_checkpoint_without_a_newer_setting_resumes_with_its_default(clip):
    """A checkpoint written before a setting existed (here limb_outline_correction) had that
    setting's default; it loads into a default tracker and is refused by a non-default one."""
    import cv2

    model = load_model(clip / "model")
    camera = load_camera(clip / "camera.json")
    init = read_init(clip / "init.json", model.dof_names)
    img = cv2.imread(str(clip / "frames" / "00000.png"), cv2.IMREAD_GRAYSCALE)
    tr = Tracker(model, camera, 60.0)
    tr.initialize(0, img, init.cam_T_model, init.dofs)
    d = tr.state_dict()
    del d["config"]["limb_outline_correction"]
    Tracker(model, camera, 60.0).load_state_dict(d)
    other = Tracker(model, camera, 60.0, TrackerConfig(limb_outline_correction=True))
    with pytest.raises(InputError, match="other tracker settings"):
        other.load_state_dict(d)
