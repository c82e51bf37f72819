"""The tracker with a person detector's keypoints and mask (synthetic truth, a replaying
detector): keypoint factors, honest status, lost frames as NaN, re-finding, first pose from
keypoints."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from monotrack import load_camera, load_model
from monotrack.detect import MEDIAPIPE_POSE_NAMES, PersonDetection
from monotrack.errors import InputError
from monotrack.init import init_from_keypoints
from monotrack.io import read_init, read_pose_csv
from monotrack.render import render
from monotrack.synth import SynthConfig, write_sequence
from monotrack.track import Tracker, TrackerConfig, track_video

JOINTS = {"hip_center": "right_hip", "knee_center": "right_knee", "ankle_center": "right_ankle"}


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    d = tmp_path_factory.mktemp("detclip")
    write_sequence(SynthConfig(frames=40, fps=60.0, seed=5, output="png"), d, overwrite=True)
    model = load_model(d / "model")
    camera = load_camera(d / "camera.json")
    truth = read_pose_csv(d / "truth.csv", model.dof_names)
    frames = [cv2.imread(str(d / "frames" / f"{k:05d}.png"), 0) for k in range(40)]
    return d, model, camera, truth, frames


def detection_at(model, camera, pose, dofs, *, shift=(0.0, 0.0), noise=0.0, rng=None,
                 with_mask=True, other_leg_offset=(60.0, 0.0)):
    """What a good detector would report: the landmarks' projections (+ noise, + shift), the
    other leg 60 px away, and the rendered silhouette as the person mask."""
    names = list(MEDIAPIPE_POSE_NAMES)
    pix = np.full((len(names), 2), np.nan)
    conf = np.zeros(len(names))
    for lm, kp in JOINTS.items():
        m = model.landmarks[lm]
        p = camera.project(model.transform_points(m.part, m.point[None], pose, dofs))[0][0]
        p = p + np.asarray(shift) + (rng.normal(0, noise, 2) if noise else 0.0)
        pix[names.index(kp)] = p
        conf[names.index(kp)] = 0.95
        pix[names.index(kp.replace("right", "left"))] = p + other_leg_offset
        conf[names.index(kp.replace("right", "left"))] = 0.9
    for extra in ("nose", "right_shoulder"):  # the person is taller than the leg
        pix[names.index(extra)] = pix[names.index("right_hip")] + [0.0, -250.0]
        conf[names.index(extra)] = 0.9
    mask = None
    if with_mask:
        r = render(model, camera, pose, dofs)
        mask = cv2.dilate(r.mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(np.float32)
    return PersonDetection(tuple(names), pix, conf, mask, image_size=(camera.width,
                                                                     camera.height))


def _truth_detections(model, camera, truth, **kw):
    rng = np.random.default_rng(7)
    return {int(f): detection_at(model, camera, truth.pose(i), truth.dofs[i], rng=rng, **kw)
            for i, f in enumerate(truth.frame)}


def test_detections_keep_the_tracking_accurate_and_agree(clip):
    d, model, camera, truth, frames = clip
    dets = _truth_detections(model, camera, truth, noise=2.0)
    init = read_init(d / "init.json", model.dof_names)
    tr = Tracker(model, camera, 60.0)
    res = tr.run(list(enumerate(frames)), init.cam_T_model, init.dofs,
                 detections=lambda k: dets[k])
    assert [r.status for r in res].count("tracked") == 40
    assert all(r.n_keypoints == 3 for r in res[1:])
    flex = np.array([r.state.dofs[0] for r in res]) - truth.dofs[:, 0]
    assert np.degrees(np.sqrt(np.mean(flex ** 2))) < 1.0


def test_wrong_keypoints_are_never_reported_tracked(clip):
    """A detector that jumps 80 px (the other person, a bike tube) on frames 15-19: those
    frames may be measured by the points and limbs alone, but never with those keypoints."""
    d, model, camera, truth, frames = clip
    dets = _truth_detections(model, camera, truth, noise=1.0)
    for f in range(15, 20):
        i = f
        dets[f] = detection_at(model, camera, truth.pose(i), truth.dofs[i], shift=(80.0, 40.0),
                               other_leg_offset=(200.0, 0.0))
    init = read_init(d / "init.json", model.dof_names)
    res = Tracker(model, camera, 60.0).run(list(enumerate(frames)), init.cam_T_model,
                                           init.dofs, detections=lambda k: dets[k])
    for r in res[15:20]:
        assert r.status != "tracked" or r.n_keypoints == 0, (r.frame, r.status)
        assert r.reason or r.status != "tracked"
    # after the detector recovers the leg is tracked again within a few frames
    assert all(r.status == "tracked" for r in res[24:])


def test_implausible_start_is_not_called_tracked(clip):
    """A knee of 10 rad (issue 18) is outside its limits: frame 0 is not confirmed, and no frame
    is tracked at such a pose."""
    d, model, camera, truth, frames = clip
    init = read_init(d / "init.json", model.dof_names)
    dofs = np.array(init.dofs, float)
    dofs[0] = 10.0
    res = Tracker(model, camera, 60.0).run(list(enumerate(frames[:6])), init.cam_T_model, dofs)
    lo, hi = np.asarray(model.dof_limits)[0]
    for r in res:
        if r.status == "tracked":
            assert lo - 0.1 <= r.state.dofs[0] <= hi + 0.1
    assert res[0].status != "tracked"


def test_blackout_gives_lost_nan_rows_and_tracking_resumes(clip, tmp_path):
    d, model, camera, truth, frames = clip
    dets = _truth_detections(model, camera, truth, noise=1.0)
    folder = tmp_path / "frames"
    folder.mkdir()
    for k, img in enumerate(frames):
        if 10 <= k < 24:       # 14 black frames, no detection
            img = np.zeros_like(img)
            dets[k] = None
        cv2.imwrite(str(folder / f"{k:05d}.png"), img)

    class Dets:
        def detection(self, k):
            return dets[k]

    init = read_init(d / "init.json", model.dof_names)
    out = tmp_path / "out"
    track_video(folder, model, camera, init, out, fps=60.0, progress=False, detections=Dets())
    est = read_pose_csv(out / "poses.csv", model.dof_names)
    status = list(est.extra["status"])
    assert status[:10] == ["tracked"] * 10
    assert all(s != "tracked" for s in status[10:24])
    lost = [i for i, s in enumerate(status) if s == "lost"]
    assert lost and all(np.isnan(est.dofs[i]).all() and np.isnan(est.tvec[i]).all()
                        for i in lost)
    assert all(np.isfinite(est.dofs[i]).all() for i, s in enumerate(status) if s != "lost")
    # the view is back at 24: tracked again within 10 frames, and right
    back = [i for i in range(24, 40) if status[i] == "tracked"]
    assert back and back[0] <= 33
    for i in back:
        assert abs(np.degrees(est.dofs[i][0] - truth.dofs[i][0])) < 3.0
    # the keypoints are stored with the matches
    z = np.load(out / "matches" / "00005.npz")
    assert list(z["keypoint_name"]) == list(JOINTS)
    log = (out / "tracking.log").read_text()
    assert "keypoints 3" in log


def test_first_pose_from_keypoints_alone(clip):
    """No clicks: the hip, knee and ankle and the model's lengths place the leg."""
    d, model, camera, truth, frames = clip
    for i in (0, 20):
        det = detection_at(model, camera, truth.pose(i), truth.dofs[i])
        ki = init_from_keypoints(model, camera, det)
        assert ki.rms_px < 2.0
        assert ki.problems == []
        flex_err = np.degrees(abs(ki.dofs[0] - truth.dofs[i][0]))
        z_err = abs(ki.cam_T_model.translation()[2] - truth.pose(i).translation()[2])
        # one view of three points: the depth is the length bound's (the truth's segments are
        # near the image plane here), the flexion follows
        assert z_err < 0.15 * truth.pose(i).translation()[2], z_err
        assert flex_err < 15.0, flex_err


def test_a_tracker_without_landmarks_ignores_detections(clip):
    d, model, camera, truth, frames = clip
    from monotrack.model import ArticulatedModel

    bare = ArticulatedModel(model.name, list(model.parts.values()), model.dofs, [])
    tr = Tracker(bare, camera, 60.0, TrackerConfig())
    assert tr.keypoints is None


def test_working_resolution_gives_the_same_metric_poses(clip, tmp_path):
    """Half-size frames with the half-size camera: the poses stay metric (close to the
    full-resolution run's), the detections follow, and track.json keeps both cameras."""
    import json

    d, model, camera, truth, frames = clip
    dets = _truth_detections(model, camera, truth, noise=1.0)

    class Dets:
        def detection(self, k):
            return dets[k]

    init = read_init(d / "init.json", model.dof_names)
    out = tmp_path / "half"
    s = track_video(d / "frames", model, camera, init, out, fps=60.0, end=20, progress=False,
                    detections=Dets(), working_width=320)
    assert s["status"]["tracked"] == 20
    est = read_pose_csv(out / "poses.csv", model.dof_names)
    flex = np.degrees(est.dofs[:, 0] - truth.dofs[:20, 0])
    assert np.sqrt(np.mean(flex ** 2)) < 1.5
    z = np.array([est.tvec[i][2] - truth.tvec[i][2] for i in range(20)])
    assert np.abs(z).max() < 0.03
    meta = json.loads((out / "track.json").read_text())
    assert meta["camera"]["width"] == 320 and meta["camera_full"]["width"] == 640
    assert meta["camera"]["fx"] == pytest.approx(camera.fx / 2)
    z = np.load(out / "matches" / "00005.npz")
    assert np.all(z["keypoint_pixel"] < 330)  # working-resolution pixels
    with pytest.raises(Exception, match="working width"):
        track_video(d / "frames", model, camera, init, out, fps=60.0, end=20, progress=False,
                    detections=Dets(), resume=True)
    with pytest.raises(Exception, match="no detections|other detections"):
        track_video(d / "frames", model, camera, init, out, fps=60.0, end=20, progress=False,
                    resume=True, working_width=320)
    meta = json.loads((out / "track.json").read_text())
    assert "detections" in meta


def test_scaled_camera_projects_to_scaled_pixels():
    from monotrack.camera import Camera

    cam = Camera(640, 480, 800.0, 780.0, 322.0, 238.0, np.array([-0.2, 0.05, 1e-3, -2e-3, 0.01]))
    half = cam.scaled(0.5)
    P = np.array([[0.1, -0.05, 2.0], [-0.3, 0.2, 3.0]])
    np.testing.assert_allclose(half.project(P)[0], (cam.project(P)[0] + 0.5) * 0.5 - 0.5,
                               atol=1e-9)
    assert (half.width, half.height) == (320, 240)


def _relabel(det):
    """The same detection with the left and right labels exchanged."""
    names = list(det.names)
    pix, conf = det.pixels.copy(), det.confidence.copy()
    for i, n in enumerate(names):
        if n.startswith("right_"):
            j = names.index("left_" + n[len("right_"):])
            pix[[i, j]] = pix[[j, i]]
            conf[[i, j]] = conf[[j, i]]
    return PersonDetection(det.names, pix, conf, det.mask, image_size=det.image_size)


def test_a_detector_relabelling_the_legs_is_followed(clip):
    """From frame 20 the detector calls the tracked leg 'left': the modality sees both legs'
    keypoints jump to the other's places and swaps; the leg stays tracked and accurate."""
    d, model, camera, truth, frames = clip
    dets = _truth_detections(model, camera, truth, noise=1.0)
    for f in range(20, 40):
        dets[f] = _relabel(dets[f])
    init = read_init(d / "init.json", model.dof_names)
    tr = Tracker(model, camera, 60.0)
    res = tr.run(list(enumerate(frames)), init.cam_T_model, init.dofs,
                 detections=lambda k: dets[k])
    assert all(r.status == "tracked" and r.n_keypoints == 3 for r in res[20:])
    flex = np.degrees([r.state.dofs[0] - truth.dofs[r.frame][0] for r in res[20:]])
    assert np.sqrt(np.mean(flex ** 2)) < 1.0
    assert tr.keypoints.state()["swapped"] is True


def test_legs_crossing_do_not_swap_the_sides(clip):
    """The other leg passing close by (as in walking) is no relabelling."""
    d, model, camera, truth, frames = clip
    rng = np.random.default_rng(3)
    dets = {int(f): detection_at(model, camera, truth.pose(i), truth.dofs[i], rng=rng,
                                 noise=1.0, other_leg_offset=(60.0 - 4.0 * i, 0.0))
            for i, f in enumerate(truth.frame)}   # the other leg sweeps across this one
    init = read_init(d / "init.json", model.dof_names)
    tr = Tracker(model, camera, 60.0)
    res = tr.run(list(enumerate(frames)), init.cam_T_model, init.dofs,
                 detections=lambda k: dets[k])
    assert tr.keypoints.state()["swapped"] is False
    assert [r.status for r in res].count("tracked") >= 38


def test_cli_model_scale_and_init_from_detections(clip, tmp_path):
    """`monotrack model scale` then `monotrack init --detections`: a pose from keypoints, the
    checks recorded; a detection that contradicts the model is refused unless --force."""
    import json

    from monotrack.cli import main
    from monotrack.detect import FakeDetector, detect_video, save_detections
    from monotrack.model import leg_lengths

    d, model, camera, truth, frames = clip
    assert main(["model", "scale", "--model", str(d / "model"), "--out", str(tmp_path / "m"),
                 "--segment-lengths", "0.45,0.41"]) == 0
    scaled = load_model(tmp_path / "m")
    assert leg_lengths(scaled)["thigh"] == pytest.approx(0.45)
    assert main(["model", "scale", "--model", str(d / "model"), "--out", str(tmp_path / "x"),
                 "--segment-lengths", "0.45"]) == 2
    dets = [detection_at(model, camera, truth.pose(i), truth.dofs[i]) for i in range(3)]
    fake = FakeDetector(np.stack([x.pixels for x in dets]), np.stack([x.confidence for x in dets]),
                        image_size=(camera.width, camera.height))
    track = detect_video(((i, np.zeros((camera.height, camera.width, 3), np.uint8))
                          for i in range(3)), fake, progress=False)
    save_detections(tmp_path / "det.npz", track)
    out = tmp_path / "init.json"
    assert main(["init", str(d / "frames"), "--model", str(d / "model"), "--camera",
                 str(d / "camera.json"), "--detections", str(tmp_path / "det.npz"), "--frame",
                 "1", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["frame"] == 1 and data["init"]["method"] == "keypoints"
    assert abs(data["dofs"]["knee_flexion"] - truth.dofs[1][0]) < np.radians(15)
    # without --frame: the first frame that shows the leg (no person on frame 0, a hesitant
    # knee on frame 1)
    conf = np.stack([x.confidence for x in dets])
    pix = np.stack([x.pixels for x in dets])
    pix[0] = np.nan
    conf[0] = 0.0
    conf[1, list(dets[0].names).index("right_knee")] = 0.2
    track = detect_video(((i, np.zeros((camera.height, camera.width, 3), np.uint8))
                          for i in range(3)), FakeDetector(pix, conf, image_size=(
                              camera.width, camera.height)), progress=False)
    save_detections(tmp_path / "late.npz", track)
    out3 = tmp_path / "init3.json"
    assert main(["init", str(d / "frames"), "--model", str(d / "model"), "--camera",
                 str(d / "camera.json"), "--detections", str(tmp_path / "late.npz"),
                 "--out", str(out3)]) == 0
    assert json.loads(out3.read_text())["frame"] == 2
    conf[:, list(dets[0].names).index("right_ankle")] = 0.1   # never the whole leg
    track = detect_video(((i, np.zeros((camera.height, camera.width, 3), np.uint8))
                          for i in range(3)), FakeDetector(pix, conf, image_size=(
                              camera.width, camera.height)), progress=False)
    save_detections(tmp_path / "never.npz", track)
    assert main(["init", str(d / "frames"), "--model", str(d / "model"), "--camera",
                 str(d / "camera.json"), "--detections", str(tmp_path / "never.npz"),
                 "--out", str(tmp_path / "init4.json")]) == 2
    # an ankle keypoint 200 px below the leg: three points alone are fitted by a leg at half
    # the distance; the person mask shows it is not the person's leg: refused, nothing
    # written; --force writes it with its problems
    bad = [detection_at(model, camera, truth.pose(i), truth.dofs[i]) for i in range(3)]
    px = np.stack([x.pixels for x in bad])
    names = list(bad[0].names)
    px[:, names.index("right_ankle")] += [0.0, 200.0]
    fake = FakeDetector(px, np.stack([x.confidence for x in bad]),
                        masks=np.stack([x.mask for x in bad]))
    track = detect_video(((i, np.zeros((camera.height, camera.width, 3), np.uint8))
                          for i in range(3)), fake, progress=False)
    save_detections(tmp_path / "bad.npz", track)
    out2 = tmp_path / "init2.json"
    args = ["init", str(d / "frames"), "--model", str(d / "model"), "--camera",
            str(d / "camera.json"), "--detections", str(tmp_path / "bad.npz"), "--frame", "1",
            "--out", str(out2)]
    assert main(args) == 2 and not out2.exists()
    assert main(args + ["--force"]) == 0 and "problems" in json.loads(out2.read_text())


@pytest.mark.parametrize("mode", ["batch", "fixed-lag"])
def test_smoothing_over_lost_nan_rows(clip, tmp_path, mode):
    """A run with lost (NaN) rows smooths from the last estimate before each gap, with the
    landmark smoother (no detections) and finite results everywhere."""
    from monotrack.track import smooth_tracked

    d, model, camera, truth, frames = clip
    folder = tmp_path / "frames"
    folder.mkdir()
    for k, img in enumerate(frames):
        cv2.imwrite(str(folder / f"{k:05d}.png"), np.zeros_like(img) if 10 <= k < 24 else img)
    init = read_init(d / "init.json", model.dof_names)
    out = tmp_path / "out"
    track_video(folder, model, camera, init, out, fps=60.0, progress=False)
    status = list(read_pose_csv(out / "poses.csv", model.dof_names).extra["status"])
    assert "lost" in status
    info = smooth_tracked(out, model, mode, out=tmp_path / "sm", progress=False)
    assert info["landmarks"]
    sm = read_pose_csv(tmp_path / "sm" / "poses.csv", model.dof_names)
    ok = [i for i, s in enumerate(status) if s != "lost"]
    assert np.all(np.isfinite(sm.dofs[ok]))
    flex = np.degrees(sm.dofs[ok, 0] - truth.dofs[ok, 0])
    assert np.sqrt(np.mean(flex[:10] ** 2)) < 1.0


def _line_distances_px(model, camera, pose, dofs, edges):
    """Distance of each matched segment's two pixels from the projected model edge, pixels."""
    out = []
    for m in edges:
        P = model.transform_points(m.part, np.array([m.end_model_a, m.end_model_b]), pose, dofs)
        a, b = camera.project(P)[0]
        n = np.array([-(b - a)[1], (b - a)[0]]) / np.linalg.norm(b - a)
        out += [abs(float(n @ (m.pixel_a - a))), abs(float(n @ (m.pixel_b - a)))]
    return np.array(out)


def test_limbs_on_the_person_mask_where_the_image_shows_none(clip):
    """Skin on a skin-coloured background has no step; the person mask has one. On a flat
    image the image limbs find nothing, the mask's limbs are found where the model's outline
    is, and carry the mask's sigma; on the textured frame the image's limbs come first."""
    d, model, camera, truth, frames = clip
    k = 12
    pose, dofs = truth.pose(k), truth.dofs[k]
    mask = render(model, camera, pose, dofs).mask.astype(np.float32)
    flat = np.full_like(frames[k], 128)
    tr = Tracker(model, camera, 60.0, TrackerConfig(limb_source="image"))
    assert tr.limb_matches(flat, pose, dofs, mask=mask) == []
    tr = Tracker(model, camera, 60.0, TrackerConfig(limb_source="auto", mask_sigma_px=2.5))
    on_mask = tr.limb_matches(flat, pose, dofs, mask=mask)
    assert len(on_mask) >= 6
    assert all(m.sigma_px == 2.5 for m in on_mask)
    assert np.median(_line_distances_px(model, camera, pose, dofs, on_mask)) < 1.0
    both = tr.limb_matches(frames[k], pose, dofs, mask=mask)
    assert sum(m.sigma_px is None for m in both) > len(both) / 2
    with pytest.raises(InputError, match="mask"):
        tr.limb_matches(flat, pose, dofs, mask=mask[:-1])


def test_limb_sigmas_survive_the_matches_file(clip, tmp_path):
    from dataclasses import replace

    from monotrack.track._run import load_frame_matches, save_matches

    d, model, camera, truth, frames = clip
    tr = Tracker(model, camera, 60.0)
    em = tr.limb_matches(frames[3], truth.pose(3), truth.dofs[3])
    em = [replace(m, sigma_px=2.0) if i % 2 else m for i, m in enumerate(em)]
    save_matches(tmp_path / "m.npz", model, [], em)
    _, back, _ = load_frame_matches(tmp_path / "m.npz", model)
    assert [m.sigma_px for m in back] == [m.sigma_px for m in em]
    with np.load(tmp_path / "m.npz") as z:
        bad = dict(z)
    for value in (-bad["edge_sigma"], np.full(len(em), np.inf), np.array(["a"] * len(em)),
                  bad["edge_sigma"][:-1]):
        np.savez(tmp_path / "bad.npz", **{**bad, "edge_sigma": value})
        with pytest.raises(InputError) as e:
            load_frame_matches(tmp_path / "bad.npz", model)
        assert e.value.field == "edge_sigma" and "bad.npz" in str(e.value)


def _with_world(model, det, pose, dofs, rng, noise_m):
    """The detection with a 3D estimate of its leg keypoints (truth + noise, camera-aligned
    axes as MediaPipe's world landmarks, any origin)."""
    names = list(det.names)
    W = np.full((len(names), 3), np.nan)
    for lm, kp in JOINTS.items():
        m = model.landmarks[lm]
        W[names.index(kp)] = (model.transform_points(m.part, m.point[None], pose, dofs)[0]
                              + rng.normal(0, noise_m, 3))
    return PersonDetection(det.names, det.pixels, det.confidence, det.mask,
                           image_size=det.image_size, world=W)


@pytest.mark.parametrize("seed", [7, 8])
def test_detector_3d_keypoints_keep_the_depth(clip, seed):
    """Keypoints alone (a flat image: no texture, no limbs) leave the depth free: a leg can
    come nearer and turn out of the image plane with the same projection. The detector's 3D
    keypoints (3 cm noise) give each segment's tilt towards the camera (SegmentTilt factors,
    their sigma that noise's): the depth then stays within 10 cm of the truth on every frame,
    and is better than without them."""
    d, model, camera, truth, frames = clip
    init = read_init(d / "init.json", model.dof_names)
    flat = [np.full_like(frames[0], 128)] * len(frames)
    zt = np.array([truth.pose(i).translation()[2] for i in range(len(frames))])
    err = {}
    for world in (False, True):
        rng = np.random.default_rng(seed)
        dets = {}
        for i, f in enumerate(truth.frame):
            det = detection_at(model, camera, truth.pose(i), truth.dofs[i], rng=rng, noise=2.0,
                               with_mask=False)
            dets[int(f)] = (_with_world(model, det, truth.pose(i), truth.dofs[i], rng, 0.03)
                            if world else det)
        # the tilt's sigma of this noise: sqrt(2) 3 cm over a ~0.4 m segment
        # (the flat frames are all alike: measured anyway, they are not a frozen video here)
        cfg = TrackerConfig(keypoint_tilt_sigma=0.1, skip_repeated_frames=False)
        res = Tracker(model, camera, 60.0, cfg).run(list(enumerate(flat)), init.cam_T_model,
                                                    init.dofs, detections=lambda k: dets[k])
        assert sum(r.n_keypoints == 3 for r in res) >= 0.8 * len(res)  # measured by them
        err[world] = np.abs(np.array([r.state.pose.translation()[2] for r in res]) - zt)
    assert err[True].max() < 0.10
    assert np.median(err[True]) < np.median(err[False])


def test_a_keypoint_reinitialisation_can_keep_its_uncertainty(clip):
    """After 14 frames without a detection the leg is re-found from keypoints; with
    ``reinit_keeps_uncertainty`` that frame's position is known no better than the prediction
    knew it, without it it carries ``reinit_sigma`` (2 cm)."""
    d, model, camera, truth, frames = clip
    dets = _truth_detections(model, camera, truth, noise=1.0, with_mask=False)
    flat = [np.full_like(frames[0], 128)] * len(frames)
    for k in range(10, 24):
        dets[k] = None
    init = read_init(d / "init.json", model.dof_names)
    sd = {}
    for keep in (False, True):
        tr = Tracker(model, camera, 60.0, TrackerConfig(reinit_keeps_uncertainty=keep,
                                                        skip_repeated_frames=False))
        res = tr.run(list(enumerate(flat)), init.cam_T_model, init.dofs,
                     detections=lambda k: dets[k])
        back = next(r for r in res[24:] if r.n_keypoints)
        R = back.state.pose.rotation().matrix()
        sd[keep] = float(np.sqrt(np.linalg.eigvalsh(
            R @ back.state.covariance[3:6, 3:6] @ R.T).max()))
    assert sd[False] < 0.025          # reinit_sigma (2 cm) and the keypoints
    assert sd[True] > 1.5 * sd[False]  # the prediction's, grown over the gap


def test_a_reinitialisation_tilted_the_wrong_way_is_not_kept(clip):
    """Issue 18. Keypoints do not see the thigh's tilt towards the camera; from a start tilted
    15 deg the wrong way (moved onto the keypoints, as a re-initialisation's anchor is) the
    first-frame registration settles on the limbs in a second minimum ~100 mm too near. The
    re-initialisation's starts tilted by +-reinit_tilt find the right one, and its limbs fit
    clearly better, so that is the one kept."""
    from monotrack.track._estimator import FrameState

    _, model, camera, truth, frames = clip
    k = 35
    det = detection_at(model, camera, truth.pose(k), truth.dofs[k],
                       rng=np.random.default_rng(0), noise=1.0)
    tr = Tracker(model, camera, 60.0)
    c = tr.config
    wide = np.diag(np.concatenate([np.full(3, np.radians(30.0)), np.full(3, 0.5),
                                   np.full(3, np.radians(60.0))]) ** 2)
    start = FrameState(tr._tilted(truth.pose(k), -15.0), truth.dofs[k], None, wide)
    pose0, dofs0 = tr._anchor(k, start, tr.keypoints.matches(det))
    z = truth.pose(k).translation()[2]
    depth = {}
    for tilts in ((), (c.reinit_tilt, -c.reinit_tilt)):
        tr = Tracker(model, camera, 60.0)
        r = tr.initialize(k, frames[k], pose0, dofs0, sigma=c.reinit_sigma,
                          search_factor=c.reinit_search_factor, detection=det,
                          alternatives=[(tr._tilted(pose0, a), dofs0) for a in tilts])
        depth[len(tilts)] = r.state.pose.translation()[2] - z
        assert r.status == "tracked"
    assert depth[0] < -0.06                       # the wrong minimum, alone
    assert abs(depth[2]) < 0.03                   # found from a tilted start
