"""monotrack.detect: the detector interface, FakeDetector, detections.npz, the CLI, and MediaPipe
Pose on a real clip (skipped without the extra or without the clip)."""

from __future__ import annotations

import os
import sys
import types
from pathlib import Path

import cv2
import numpy as np
import pytest

import monotrack.detect as detect
from monotrack.cli import main
from monotrack.detect import (
    LEG_KEYPOINTS,
    MEDIAPIPE_POSE_NAMES,
    FakeDetector,
    KeypointDetector,
    MediaPipePose,
    PersonDetection,
    detect_video,
    leg_keypoints,
    load_detections,
    save_detections,
)
from monotrack.errors import InputError

W, H = 64, 48
F, J = 6, len(MEDIAPIPE_POSE_NAMES)

#: The Pose2Sim demo clip inside the clip cache (env MONOTRACK_CLIPS).
CAM04 = Path("Pose2Sim") / "Demo_SinglePerson" / "videos" / "cam04.mp4"


def fake_arrays(seed=0, masks=True):
    """F frames of J keypoints inside a W x H image; frame 2 has no person, frame 4 misses two
    keypoints; masks are discs around the first keypoint."""
    rng = np.random.default_rng(seed)
    pixels = rng.uniform([0, 0], [W - 1, H - 1], size=(F, J, 2))
    conf = rng.uniform(0.1, 1.0, size=(F, J))
    pixels[2] = np.nan
    conf[2] = 0.0
    pixels[4, [3, 7]] = np.nan
    conf[4, [3, 7]] = 0.0
    m = None
    if masks:
        vv, uu = np.mgrid[0:H, 0:W]
        m = np.zeros((F, H, W), np.float32)
        for i in range(F):
            if i != 2:
                c = pixels[i, 0]
                m[i] = np.clip(1.0 - np.hypot(uu - c[0], vv - c[1]) / 15.0, 0, 1)
    return pixels, conf, m


def frames_of(n, w=W, h=H):
    return [(i, np.zeros((h, w, 3), np.uint8)) for i in range(n)]


def fake_track(masks=True):
    pixels, conf, m = fake_arrays(masks=masks)
    det = FakeDetector(pixels, conf, m, image_size=(W, H))
    return detect_video(frames_of(F), det, progress=False), (pixels, conf, m)


# --- the interface ------------------------------------------------------------------------


def test_leg_keypoints_mapping():
    assert dict(LEG_KEYPOINTS["right"]) == {
        "hip_center": "right_hip", "knee_center": "right_knee", "ankle_center": "right_ankle",
        "heel": "right_heel", "toe": "right_foot_index"}
    assert dict(LEG_KEYPOINTS["left"]) == {
        "hip_center": "left_hip", "knee_center": "left_knee", "ankle_center": "left_ankle",
        "heel": "left_heel", "toe": "left_foot_index"}
    assert set(LEG_KEYPOINTS) == {"left", "right"}
    for side in LEG_KEYPOINTS.values():
        assert set(side.values()) <= set(MEDIAPIPE_POSE_NAMES)
    with pytest.raises(TypeError):
        LEG_KEYPOINTS["right"]["toe"] = "x"  # read-only
    assert leg_keypoints("left") is LEG_KEYPOINTS["left"]
    with pytest.raises(InputError) as info:
        leg_keypoints("middle")
    assert info.value.field == "side"


def test_mediapipe_names():
    assert len(MEDIAPIPE_POSE_NAMES) == 33 == len(set(MEDIAPIPE_POSE_NAMES))
    assert MEDIAPIPE_POSE_NAMES[0] == "nose"
    assert MEDIAPIPE_POSE_NAMES[23:] == (
        "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
        "left_heel", "right_heel", "left_foot_index", "right_foot_index")


def test_person_detection_keypoint_box_and_mask_at():
    mask = np.zeros((4, 5), np.float32)
    mask[1, 2] = 1.0
    d = PersonDetection(("a", "b"), [[1.0, 1.0], [3.0, 2.5]], [0.9, 0.2], mask)
    p, c = d.keypoint("b")
    assert np.array_equal(p, [3.0, 2.5]) and c == pytest.approx(0.2)
    assert d.image_size == (5, 4)
    # keypoints u 1..3, v 1..2.5; mask pixel (2, 1) covers u 1.5..2.5, v 0.5..1.5
    assert np.array_equal(d.box, [1.0, 0.5, 3.0, 2.5])
    # bilinear: 1 at the pixel centre, 0.5 half way to the next, 0.25 at the corner
    vals = d.mask_at([[2, 1], [2.5, 1], [2.5, 1.5], [0, 0], [-0.6, 1], [np.nan, 1], [2, 3.6]])
    assert np.allclose(vals, [1, 0.5, 0.25, 0, 0, 0, 0])
    near = d.mask_at([[2.4, 1.4], [2.6, 1.0]], method="nearest")
    assert np.array_equal(near, [1.0, 0.0])
    assert d.mask_at([2, 1]) == 1.0
    with pytest.raises(InputError) as info:
        d.keypoint("c")
    assert info.value.field == "name"
    no_mask = PersonDetection(("a",), [[1, 1]], [1.0])
    with pytest.raises(InputError) as info:
        no_mask.mask_at([1, 1])
    assert info.value.field == "mask"


@pytest.mark.parametrize("kwargs, field", [
    (dict(pixels=[[1, 1]]), "pixels"),
    (dict(pixels=[[1, np.nan], [1, 1]]), "pixels"),
    (dict(confidence=[0.5, 1.5]), "confidence"),
    (dict(confidence=[0.5, np.nan]), "confidence"),
    (dict(mask=np.full((3, 3), 2.0)), "mask"),
    (dict(names=("a", "a")), "names"),
])
def test_person_detection_validation(kwargs, field):
    args = dict(names=("a", "b"), pixels=[[1, 1], [2, 2]], confidence=[0.5, 0.5], mask=None)
    args.update(kwargs)
    with pytest.raises(InputError) as info:
        PersonDetection(**args)
    assert info.value.field == field


def test_person_detection_world():
    names, pixels, conf = ("a", "b", "c"), [[1, 1], [2, 2], [np.nan, np.nan]], [0.5, 0.5, 0.0]
    assert PersonDetection(names, pixels, conf).world is None  # the default
    world = [[0.1, -0.2, 0.05], [-0.1, 0.3, -0.02], [np.nan, np.nan, np.nan]]
    d = PersonDetection(names, pixels, conf, None, None, None, world)  # last positional field
    assert d.world.dtype == np.float64 and d.world.shape == (3, 3)
    assert np.array_equal(d.world, world, equal_nan=True)
    partly = [[0.1, -0.2, np.nan], [-0.1, 0.3, -0.02], [0, 0, 0]]
    for bad, message in [([[0, 0, 0], [0, 0, 0]], r"expected shape \(3, 3\)"),
                         (np.zeros((3, 2)), r"expected shape \(3, 3\)"),
                         ([[0, 0, np.inf], [0, 0, 0], [0, 0, 0]], "infinite"),
                         (partly, r"partly NaN"),
                         ([["x", "y", "z"]] * 3, "array of numbers")]:
        with pytest.raises(InputError, match=message) as info:
            PersonDetection(names, pixels, conf, world=bad)
        assert info.value.field == "world"


def test_fake_detector_replays_in_order():
    pixels, conf, m = fake_arrays()
    det = FakeDetector(pixels, conf, m)
    assert isinstance(det, KeypointDetector)
    assert det.names == MEDIAPIPE_POSE_NAMES and det.image_size == (W, H)
    got = [det(img) for _, img in frames_of(F)]
    assert got[2] is None
    assert np.array_equal(got[3].pixels, pixels[3])
    assert det.detect(3).confidence[5] == conf[3, 5]
    with pytest.raises(InputError):
        det(np.zeros((H, W, 3), np.uint8))  # past the end
    det.rewind()
    assert np.array_equal(det(None).pixels, pixels[0])
    with pytest.raises(InputError) as info:
        det(np.zeros((H + 1, W, 3), np.uint8))
    assert info.value.field == "image"
    with pytest.raises(InputError) as info:
        FakeDetector(pixels, conf[:, :-1])
    assert info.value.field == "confidence"
    with pytest.raises(InputError) as info:
        FakeDetector(pixels[:, :5], conf[:, :5])  # 5 keypoints need names
    assert info.value.field == "names"


# --- detections.npz -------------------------------------------------------------------------


def test_round_trip_is_exact(tmp_path):
    track, (pixels, conf, masks) = fake_track()
    assert track.found.tolist() == [True, True, False, True, True, True]
    assert np.array_equal(track.pixels, pixels, equal_nan=True)
    assert track.mask_scale == 1.0 and track.masks.shape == (F, H, W)  # small: full size
    path = save_detections(tmp_path / "detections.npz", track)
    back = load_detections(path)
    assert back.names == track.names and back.detector == "fake"
    assert back.image_size == (W, H) and back.mask_scale == track.mask_scale
    for name in ("frames", "pixels", "confidence", "masks"):
        a, b = getattr(track, name), getattr(back, name)
        assert a.dtype == b.dtype and a.shape == b.shape
        assert a.tobytes() == b.tobytes(), name  # byte-exact, NaNs included
    assert np.isnan(back.pixels[2]).all() and (back.confidence[2] == 0).all()
    assert np.isnan(back.pixels[4, [3, 7]]).all() and (back.confidence[4, [3, 7]] == 0).all()
    assert back.detection(2) is None
    d = back.detection(3)
    assert np.array_equal(d.pixels, pixels[3]) and d.mask.shape == (H, W)
    assert np.abs(d.mask - masks[3]).max() <= 0.5 / 255 + 1e-6  # 8-bit quantisation
    with pytest.raises(InputError) as info:
        back.detection(99)
    assert info.value.field == "frame"
    # writing again gives the same file content
    save_detections(tmp_path / "again.npz", back)
    again = load_detections(tmp_path / "again.npz")
    assert again.pixels.tobytes() == back.pixels.tobytes()
    assert not list(tmp_path.glob(".*.tmp"))  # no temporary file left


def test_masks_reduced_and_upsampled(tmp_path):
    w, h = 640, 360
    pix = np.array([[[100.0, 100.0], [300.0, 200.0]]] * 2)
    masks = np.zeros((2, h, w), np.float32)
    masks[:, 100:300, 200:500] = 1.0
    det = FakeDetector(pix, np.ones((2, 2)), masks, names=("a", "b"))
    track = detect_video(frames_of(2, w, h), det, progress=False)
    assert track.mask_scale == pytest.approx(256 / 640)
    assert track.masks.shape == (2, 144, 256)
    back = load_detections(save_detections(tmp_path / "d.npz", track))
    d = back.detection(1)
    assert d.mask.shape == (h, w) and d.mask.dtype == np.float32
    assert d.mask_at([350, 200]) == pytest.approx(1.0)
    assert d.mask_at([100, 50]) == 0.0
    assert np.allclose(d.box, [100, 99.5, 500, 299.5], atol=3)


def test_without_masks(tmp_path):
    track, _ = fake_track(masks=False)
    assert track.masks is None and track.mask_scale == 0.0
    back = load_detections(save_detections(tmp_path / "d.npz", track))
    assert back.masks is None and back.detection(0).mask is None


def fake_world(seed=1):
    """World landmarks for :func:`fake_arrays`'s frames: metres around the hips' midpoint;
    frame 2 (no person) all NaN, frame 4's keypoints 3 and 7 NaN, frame 5 without any."""
    world = np.random.default_rng(seed).uniform(-0.9, 0.9, size=(F, J, 3))
    world[2] = np.nan
    world[4, [3, 7]] = np.nan
    world[5] = np.nan
    return world


def test_world_round_trip(tmp_path):
    pixels, conf, m = fake_arrays()
    world = fake_world()
    det = FakeDetector(pixels, conf, m, image_size=(W, H), world=world)
    assert det.detect(5).world is None and det.detect(4).world.shape == (J, 3)
    track = detect_video(frames_of(F), det, progress=False)
    assert track.world.dtype == np.float64 and track.world.shape == (F, J, 3)
    assert np.array_equal(track.world, world, equal_nan=True)
    path = save_detections(tmp_path / "detections.npz", track)
    with np.load(path) as z:
        assert "world" in z.files
    back = load_detections(path)
    assert back.world.dtype == np.float64 and back.world.tobytes() == track.world.tobytes()
    d = back.detection(3)
    assert np.array_equal(d.world, world[3])
    d4 = back.detection(4)
    assert np.isnan(d4.world[[3, 7]]).all() and np.array_equal(d4.world[0], world[4, 0])
    assert back.detection(2) is None  # no person
    assert back.detection(5).world is None  # a person without world landmarks
    # a detector without world landmarks: no array, in memory and in the file
    plain, _ = fake_track()
    assert plain.world is None
    path = save_detections(tmp_path / "plain.npz", plain)
    with np.load(path) as z:
        assert "world" not in z.files
    assert load_detections(path).world is None and load_detections(path).detection(0).world is None


def _write_modified(tmp_path, **changes):
    track, _ = fake_track()
    good = save_detections(tmp_path / "good.npz", track)
    with np.load(good) as z:
        arrays = {k: z[k] for k in z.files}
    for k, v in changes.items():
        if v is None:
            del arrays[k]
        else:
            arrays[k] = v
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    return path, arrays


@pytest.mark.parametrize("field", ["names", "frames", "pixels", "confidence", "masks",
                                   "mask_scale", "image_size", "detector"])
def test_missing_field(tmp_path, field):
    path, _ = _write_modified(tmp_path, **{field: None})
    with pytest.raises(InputError) as info:
        load_detections(path)
    assert info.value.field == field and info.value.file == str(path)


def _bad(name):
    """Modifications of a good file, each wrong in field ``name``."""
    pixels, conf, _ = fake_arrays()
    nan_conf = conf.copy()
    nan_conf[0, 0] = np.nan
    half_nan = pixels.copy()
    half_nan[0, 0, 0] = np.nan
    return {
        "pixels_shape": dict(pixels=pixels[:, :-1]),
        "pixels_half_nan": dict(pixels=half_nan),
        "pixels_inf": dict(pixels=np.where(np.isnan(pixels), np.nan, np.inf)),
        "pixels_int": dict(pixels=np.zeros((F, J, 2), np.int64)),
        "confidence_nan": dict(confidence=np.where(nan_conf == 0, 0, nan_conf)),
        "confidence_range": dict(confidence=conf * 2),
        "confidence_where_nan": dict(confidence=np.full((F, J), 0.5)),
        "confidence_shape": dict(confidence=conf[:-1]),
        "frames_order": dict(frames=np.array([0, 1, 3, 2, 4, 5])),
        "frames_float": dict(frames=np.arange(F, dtype=float)),
        "names_dup": dict(names=np.array(["nose"] * J)),
        "names_int": dict(names=np.arange(J)),
        "masks_shape": dict(masks=np.zeros((F, H, W + 1), np.uint8)),
        "masks_dtype": dict(masks=np.zeros((F, H, W), np.float32)),
        "mask_scale_range": dict(mask_scale=np.array(2.0)),
        "image_size_negative": dict(image_size=np.array([-W, H])),
        "image_size_shape": dict(image_size=np.array([W, H, 3])),
        "detector_not_str": dict(detector=np.array(3)),
        "names_object": dict(names=np.array(list(MEDIAPIPE_POSE_NAMES), dtype=object)),
    }[name]


MALFORMED = ["pixels_shape", "pixels_half_nan", "pixels_inf", "pixels_int", "confidence_nan",
             "confidence_range", "confidence_where_nan", "confidence_shape", "frames_order",
             "frames_float", "names_dup", "names_int", "masks_shape", "masks_dtype",
             "mask_scale_range", "image_size_negative", "image_size_shape", "detector_not_str",
             "names_object"]


@pytest.mark.parametrize("case", MALFORMED)
def test_malformed_field(tmp_path, case):
    path, arrays = _write_modified(tmp_path, **_bad(case))
    with pytest.raises(InputError) as info:
        load_detections(path)
    field = next(f for f in ("mask_scale", "image_size", "names", "frames", "pixels",
                             "confidence", "masks", "detector") if case.startswith(f))
    assert info.value.field == field, str(info.value)
    assert info.value.file == str(path)


def test_not_an_npz(tmp_path):
    path = tmp_path / "d.npz"
    path.write_text("hello")
    with pytest.raises(InputError) as info:
        load_detections(path)
    assert info.value.file == str(path)
    with pytest.raises(InputError, match="no such"):
        load_detections(tmp_path / "none.npz")
    track, _ = fake_track()
    with pytest.raises(InputError, match="does not exist"):
        save_detections(tmp_path / "nope" / "d.npz", track)


def test_detect_video_errors():
    pixels, conf, _ = fake_arrays(masks=False)
    with pytest.raises(InputError) as info:
        detect_video([], FakeDetector(pixels, conf), progress=False)
    assert info.value.field == "frames"
    frames = frames_of(3)
    frames[2] = (2, np.zeros((H, W + 2, 3), np.uint8))
    with pytest.raises(InputError, match="the first was"):
        detect_video(frames, FakeDetector(pixels, conf), progress=False)
    with pytest.raises(InputError, match="must increase"):
        detect_video([(1, frames[0][1]), (1, frames[0][1])], FakeDetector(pixels, conf),
                     progress=False)


# --- MediaPipe without the extra ------------------------------------------------------------


def test_missing_extra_is_one_line(monkeypatch):
    monkeypatch.setitem(sys.modules, "mediapipe", None)  # import mediapipe -> ImportError
    with pytest.raises(InputError) as info:
        MediaPipePose()
    assert str(info.value) == ("detector: the keypoint detector needs the optional extra: "
                               "pip install 'monotrack[detect]'")
    assert info.value.field == "detector" and "\n" not in str(info.value)


def test_mediapipe_without_solutions_api(monkeypatch):
    fake = types.ModuleType("mediapipe")
    fake.__version__ = "1.0.0"
    fake.__file__ = "/nonexistent/mediapipe/__init__.py"
    monkeypatch.setitem(sys.modules, "mediapipe", fake)
    with pytest.raises(InputError, match="1.0.0 has no legacy solutions.pose") as info:
        MediaPipePose()
    assert info.value.field == "detector"


@pytest.mark.parametrize("kwargs, field", [
    (dict(model_complexity=3), "model_complexity"),
    (dict(min_detection_confidence=2), "min_detection_confidence"),
    (dict(working_width=10), "working_width"),
])
def test_mediapipe_arguments(kwargs, field):
    with pytest.raises(InputError) as info:
        MediaPipePose(**kwargs)
    assert info.value.field == field


# --- the command ----------------------------------------------------------------------------


def _frame_folder(tmp_path, n=4):
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(n):
        img = np.full((H, W, 3), (10 * i, 100, 200), np.uint8)
        cv2.imwrite(str(folder / f"{i:05d}.png"), img)
    return folder


def test_cli_missing_extra(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "mediapipe", None)
    folder = _frame_folder(tmp_path)
    assert main(["detect", str(folder), "--out", str(tmp_path / "d.npz")]) == 2
    err = capsys.readouterr().err
    assert err == ("monotrack: error: detector: the keypoint detector needs the optional "
                   "extra: pip install 'monotrack[detect]'\n")


def test_cli_unreadable_video(tmp_path, capsys):
    bad = tmp_path / "clip.mp4"
    bad.write_bytes(b"not a video")
    assert main(["detect", str(bad), "--out", str(tmp_path / "d.npz")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(bad) in err


def test_cli_with_a_fake_detector(tmp_path, capsys, monkeypatch):
    folder = _frame_folder(tmp_path)
    pixels, conf, masks = fake_arrays()
    seen = []

    class Fake(FakeDetector):
        def __init__(self, **kwargs):
            seen.append(kwargs)
            super().__init__(pixels, conf, masks, description="fake-cli")

        def __call__(self, image):
            assert image.shape == (H, W, 3)  # colour frames
            return super().__call__(image)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            pass

    monkeypatch.setattr(detect, "MediaPipePose", Fake)
    out, png = tmp_path / "d.npz", tmp_path / "overlay.png"
    assert main(["detect", str(folder), "--out", str(out), "--working-width", "540",
                 "--no-mask", "--overlay", str(png), "--frame", "1", "--start", "1",
                 "--quiet"]) == 0
    assert seen[0]["working_width"] == 540 and seen[0]["segmentation"] is False
    track = load_detections(out)
    assert track.frames.tolist() == [1, 2, 3] and track.detector == "fake-cli"
    assert np.array_equal(track.pixels, pixels[:3], equal_nan=True)
    assert cv2.imread(str(png)).shape == (H, W, 3)
    assert "person found on 2 of 3 frames" in capsys.readouterr().out
    assert main(["detect", str(folder), "--out", str(out), "--frame", "1"]) == 2
    assert "--frame: " in capsys.readouterr().err


def test_cli_frame_outside_the_range(tmp_path, capsys):
    folder = _frame_folder(tmp_path)
    assert main(["detect", str(folder), "--out", str(tmp_path / "d.npz"), "--end", "3",
                 "--overlay", str(tmp_path / "o.png"), "--frame", "3"]) == 2
    assert "--frame: expected a frame in the range read" in capsys.readouterr().err


def test_colour_frames_of_a_folder(tmp_path):
    from monotrack.cli.cmd_detect import colour_frames

    folder = _frame_folder(tmp_path, n=5)
    (folder / "00002.png").unlink()  # a gap: frame numbers are kept
    frames, count = colour_frames(folder, 1, 4)
    got = list(frames)
    assert count == 2 and [i for i, _ in got] == [1, 3]
    assert got[1][1].shape == (H, W, 3) and tuple(got[1][1][0, 0]) == (30, 100, 200)


# --- MediaPipe on a real clip ---------------------------------------------------------------


@pytest.fixture(scope="module")
def cam04() -> Path:
    """The Pose2Sim single-person demo, camera 4 (1088 x 1920, a man raising his right leg),
    from the clip cache (env MONOTRACK_CLIPS, default ~/.cache/monotrack/clips); never
    downloaded here."""
    root = Path(os.environ.get("MONOTRACK_CLIPS", Path.home() / ".cache" / "monotrack" / "clips"))
    # the clip fetcher's layout (<cache>/pose2sim/...) or the wheel's files straight in <cache>
    for path in (root / "pose2sim" / CAM04, root / CAM04):
        if path.is_file():
            return path
    pytest.skip(f"real clip not found: {root / 'pose2sim' / CAM04} (set MONOTRACK_CLIPS to "
                "the clip cache)")


def test_mediapipe_on_cam04(cam04, tmp_path):
    pytest.importorskip("mediapipe")
    from monotrack.cli.cmd_detect import colour_frames

    frames, count = colour_frames(cam04, 0, 10)
    assert count == 10
    with MediaPipePose(working_width=540) as det:
        track = detect_video(frames, det, progress=False)
    assert track.image_size == (1088, 1920) and len(track) == 10
    assert track.found.all()
    track = load_detections(save_detections(tmp_path / "d.npz", track))
    for k in track.frames:
        d = track.detection(k)
        (hip, _), (knee, c_knee), (ankle, _) = (d.keypoint(LEG_KEYPOINTS["right"][n]) for n in
                                                ("hip_center", "knee_center", "ankle_center"))
        assert c_knee > 0.5
        assert hip[1] < knee[1] < ankle[1]  # standing: image v grows downwards
        assert d.mask_at(knee) > 0.5
        assert 0 <= d.box[0] < knee[0] < d.box[2] <= 1088
        # world landmarks: (33, 3) metres, finite, centred between the hips, y down
        assert d.world.shape == (33, 3) and np.isfinite(d.world).all()
        legs = [d.index(n) for side in ("left", "right") for n in LEG_KEYPOINTS[side].values()]
        assert np.isfinite(d.world[legs]).all()
        hips = d.world[[d.index("left_hip"), d.index("right_hip")]]
        assert np.linalg.norm(hips.mean(axis=0)) < 0.05
        w_hip, w_knee = (d.world[d.index(f"right_{n}")] for n in ("hip", "knee"))
        assert 0.2 < np.linalg.norm(w_knee - w_hip) < 0.6 and w_knee[1] > w_hip[1]
    assert track.world.shape == (10, 33, 3) and np.isfinite(track.world).all()


def test_mediapipe_world_z_grows_away_from_the_camera(cam04):
    """On cam04 frames 70-90 the raised right knee is ~0.25 m farther from the camera than the
    right hip: world z(knee) - z(hip) > 0 (measured +0.10..+0.17 m from frame 0 on)."""
    pytest.importorskip("mediapipe")
    from monotrack.cli.cmd_detect import colour_frames

    frames, _ = colour_frames(cam04, 70, 91)
    with MediaPipePose(segmentation=False, working_width=540) as det:
        track = detect_video(frames, det, progress=False)
    knee, hip = MEDIAPIPE_POSE_NAMES.index("right_knee"), MEDIAPIPE_POSE_NAMES.index("right_hip")
    dz = track.world[:, knee, 2] - track.world[:, hip, 2]
    assert np.isfinite(dz).all() and (dz > 0.03).all() and 0.05 < np.median(dz) < 0.3, dz


# --- the person chosen by a box -------------------------------------------------------------

BLOB_NAMES = ("top_left", "top_right", "bottom_left", "bottom_right", "centre")


class BlobDetector:
    """A detector that finds the bright pixels (> 128) of its input: their bounding box's
    corners and centre as keypoints (pixels of the input it was given), the bright pixels as
    mask. Records the shapes of the images it was given."""

    names = BLOB_NAMES
    description = "blob"

    def __init__(self, mask=True):
        self.shapes = []
        self.with_mask = mask

    def __call__(self, image):
        self.shapes.append(image.shape)
        grey = image if image.ndim == 2 else image.max(axis=2)
        on = grey > 128
        if not on.any():
            return None
        rows, cols = np.flatnonzero(on.any(axis=1)), np.flatnonzero(on.any(axis=0))
        u0, u1, v0, v1 = cols[0], cols[-1], rows[0], rows[-1]
        pixels = [[u0, v0], [u1, v0], [u0, v1], [u1, v1], [(u0 + u1) / 2, (v0 + v1) / 2]]
        return PersonDetection(self.names, pixels, np.ones(5),
                               on.astype(np.float32) if self.with_mask else None)

    def reset(self):
        pass


class FixedCropDetector:
    """Returns the same keypoints, in the coordinates of whatever image it is given, and a mask
    that is 1 on the input's top-left quarter; keeps the images."""

    names = ("a", "b", "c", "d")

    def __init__(self):
        self.images = []

    def __call__(self, image):
        self.images.append(image.copy())
        mask = np.zeros(image.shape[:2], np.float32)
        mask[:image.shape[0] // 2, :image.shape[1] // 2] = 1.0
        return PersonDetection(self.names, [[5, 7], [0, 0], [59, 59], [-3, 70]], np.ones(4),
                               mask)

    def reset(self):
        pass


def test_box_crop_is_the_square_around_the_grown_box():
    from monotrack.detect import box_crop

    # 40 x 40 box: each side grown by 0.25 x 40 = 10 -> (40, 10, 100, 70), a 60 px square
    # spanning u in [c0 - 0.5, c0 + 59.5]: centred on u = 70 within the half pixel that an
    # even side cannot split (ties go right / down)
    assert box_crop((50, 20, 90, 60)) == (41, 11, 60)
    # a tall box: the square's side is the grown height (100 + 2 x 25), centred on the box
    c0, r0, side = box_crop((0, 0, 20, 100), margin=0.25)
    assert side == 150 and r0 == -24 and c0 == -64  # reaches outside the image: padded black
    assert box_crop((5, 5, 6, 6))[2] == 32  # at least MIN_CROP


def test_box_crop_maps_keypoints_and_mask_back_to_the_image():
    rng = np.random.default_rng(3)
    image = rng.integers(0, 255, size=(100, 200, 3), dtype=np.uint8)
    box = (50, 20, 90, 60)  # crop columns 41..100, rows 11..70 (box_crop above)
    for side in (60, 120):  # detector input at the crop's size, and upsampled twice
        det = FixedCropDetector()
        track = detect_video([(0, image)], det, progress=False, box=box, crop_side=side,
                             mask_side=1000)
        assert det.images[0].shape == (side, side, 3)
        k = side / 60
        # input pixel p -> image pixel 41 + (p + 0.5) / k - 0.5 (edges onto edges)
        want = (np.array([[5, 7], [0, 0], [59, 59], [-3, 70]]) + 0.5) / k - 0.5 + (41, 11)
        assert np.allclose(track.pixels[0], want)
        if side == 60:
            assert np.array_equal(det.images[0], image[11:71, 41:101])  # the crop itself
            assert np.array_equal(want, [[46, 18], [41, 11], [100, 70], [38, 81]])
        # the mask: the crop's top-left quarter (columns 41..70, rows 11..40) in the image
        m = track.mask(0)
        assert m.shape == (100, 200)
        assert m[11:41, 41:71].min() > 0.99
        assert m[:, :41].max() == 0 and m[:11].max() == 0 and m[42:].max() == 0
        assert m[:, 72:].max() == 0
        assert np.array_equal(track.boxes, [box])
        assert track.detector.endswith("; person box (50, 20, 90, 60) at frame 0, margin 0.25")


def test_box_crop_pads_black_outside_the_image():
    image = np.full((100, 200, 3), 255, np.uint8)
    det = FixedCropDetector()
    detect_video([(0, image)], det, progress=False, box=(0, 0, 40, 40), crop_side=60)
    # grown box (-10, -10, 50, 50): crop columns / rows -9 .. 50, the first 9 outside the image
    img = det.images[0]
    assert img[:9].max() == 0 and img[:, :9].max() == 0 and img[9:, 9:].min() == 255


def test_world_kept_through_a_box_crop():
    image = np.zeros((100, 200, 3), np.uint8)

    class WorldDetector(FixedCropDetector):
        def __call__(self, image):
            d = super().__call__(image)
            return PersonDetection(d.names, d.pixels, d.confidence, d.mask,
                                   world=np.arange(12.0).reshape(4, 3) / 10)

    track = detect_video([(0, image), (1, image)], WorldDetector(), progress=False,
                         box=(50, 20, 90, 60), box_frame=1, crop_side=60)
    assert np.isnan(track.world[0]).all()  # before the box's frame: no person
    assert np.array_equal(track.world[1], np.arange(12.0).reshape(4, 3) / 10)  # metres as given


def _walk(n=16, lost=(7,)):
    """A 320 x 120 video: a 20 x 60 px bright "person" walking right 8 px a frame from u = 20
    (missing on the frames ``lost``), and a still bright "other person" at u 280..299."""
    frames, truth = [], []
    for i in range(n):
        img = np.zeros((120, 320, 3), np.uint8)
        u0 = 20 + 8 * i
        if i not in lost:
            img[30:90, u0:u0 + 20] = 255
        img[20:100, 280:300] = 200
        frames.append((i, img))
        truth.append((u0, 30, u0 + 19, 89))  # the bright pixels' centres
    return frames, np.array(truth, float)


def test_box_follows_the_person_and_ignores_the_other():
    frames, truth = _walk()
    # without a box the blob detector takes both "people"
    whole = detect_video(frames, BlobDetector(), progress=False)
    assert whole.pixels[0, 1, 0] == 299 and whole.boxes is None
    det = BlobDetector()
    track = detect_video(frames, det, progress=False, box=(15, 25, 45, 95), crop_side=64)
    assert all(s == (64, 64, 3) for s in det.shapes)
    for i in range(len(frames)):
        if i == 7:  # lost: no person, and the next box is this one widened by 5 % each way
            assert not track.found[i]
            b = track.boxes[7]
            d = 0.05 * max(b[2] - b[0], b[3] - b[1])
            assert np.allclose(track.boxes[8], b + (-d, -d, d, d))
            continue
        u0, v0, u1, v1 = truth[i]
        # the corners, through a crop resized to 64 px (about 1 px of interpolation)
        assert np.allclose(track.pixels[i, :4], [[u0, v0], [u1, v0], [u0, v1], [u1, v1]],
                           atol=1.5), i
        assert track.pixels[i, :, 0].max() < 280  # never the other person
        # the box follows: frame i's box is made from the detections up to frame i - 1, so at
        # 8 px a frame its centre lags the person's by 8 / box_smoothing = 16 px once settled
        if 2 <= i < 7 or i >= 10:
            centre = 0.5 * (track.boxes[i, 0] + track.boxes[i, 2])
            assert 0 < 0.5 * (u0 + u1) - centre < 18, i
    assert track.masks is not None and track.mask(3)[60, int(truth[3, 0]) + 10] > 0.9


def test_lost_box_grows_at_most_twice():
    frames, _ = _walk(n=30, lost=range(1, 30))
    track = detect_video(frames, BlobDetector(), progress=False, box=(15, 25, 45, 95),
                         crop_side=64)
    first = track.boxes[1]  # followed the person on frame 0
    sides = np.maximum(track.boxes[:, 2] - track.boxes[:, 0], track.boxes[:, 3] - track.boxes[:, 1])
    assert np.all(np.diff(sides[1:]) >= 0) and sides[-1] > sides[1]
    assert sides.max() <= 2 * max(first[2] - first[0], first[3] - first[1]) + 1e-9
    assert not track.found[1:].any()


def test_box_frame_and_box_errors(tmp_path):
    frames, _ = _walk(n=6)
    track = detect_video(frames, BlobDetector(), progress=False, box=(39, 25, 69, 95),
                         box_frame=3, crop_side=64)
    assert not track.found[:3].any() and track.found[3:].all()
    assert np.isnan(track.boxes[:3]).all() and np.array_equal(track.boxes[3], [39, 25, 69, 95])
    back = load_detections(save_detections(tmp_path / "d.npz", track))
    assert back.boxes.tobytes() == track.boxes.tobytes()
    for kwargs, field in [(dict(box=(10, 10, 5, 20)), "box"),
                          (dict(box=(1000, 0, 1100, 50)), "box"),
                          (dict(box=(1, 2, 3)), "box"),
                          (dict(box=(1, 2, np.nan, 4)), "box"),
                          (dict(box_frame=2), "box_frame"),
                          (dict(box=(10, 10, 50, 50), box_frame=9), "box_frame"),
                          (dict(box=(10, 10, 50, 50), box_margin=-1), "box_margin"),
                          (dict(box=(10, 10, 50, 50), crop_side=4), "crop_side")]:
        with pytest.raises(InputError) as info:
            detect_video(frames, BlobDetector(), progress=False, **kwargs)
        assert info.value.field == field, kwargs


def test_boxes_in_the_file_are_optional_and_validated(tmp_path):
    # a file written before boxes existed (the fake track has none) loads with boxes None
    path, arrays = _write_modified(tmp_path)
    assert "boxes" not in arrays and load_detections(path).boxes is None
    good = np.tile([1.0, 2.0, 30.0, 40.0], (F, 1))
    good[0] = np.nan
    path, _ = _write_modified(tmp_path, boxes=good)
    assert np.array_equal(load_detections(path).boxes, good, equal_nan=True)
    half = good.copy()
    half[1, 2] = np.nan
    flipped = good.copy()
    flipped[2, 2] = 0.0
    for bad in (good[:-1], np.ones((F, 4), np.int64), half, flipped,
                np.where(np.isnan(good), np.inf, good)):
        path, _ = _write_modified(tmp_path, boxes=bad)
        with pytest.raises(InputError) as info:
            load_detections(path)
        assert info.value.field == "boxes" and info.value.file == str(path)


def test_world_in_the_file_is_validated(tmp_path):
    good = fake_world()
    path, _ = _write_modified(tmp_path, world=good)
    assert np.array_equal(load_detections(path).world, good, equal_nan=True)
    partly = good.copy()
    partly[0, 0, 1] = np.nan
    for bad in (good[:, :-1], good[..., :2], np.zeros((F, J, 3), np.int64), partly,
                np.where(np.isnan(good), np.inf, good), np.full((F, J, 3), np.inf)):
        path, _ = _write_modified(tmp_path, world=bad)
        with pytest.raises(InputError) as info:
            load_detections(path)
        assert info.value.field == "world" and info.value.file == str(path), str(info.value)
        assert str(path) in str(info.value) and "world" in str(info.value)


def test_cli_box(tmp_path, capsys, monkeypatch):
    folder = tmp_path / "frames"
    folder.mkdir()
    frames, truth = _walk(n=5, lost=())
    for i, img in frames:
        cv2.imwrite(str(folder / f"{i:05d}.png"), img)

    class Blob(BlobDetector):
        def __init__(self, **kwargs):
            super().__init__()

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            pass

    monkeypatch.setattr(detect, "MediaPipePose", Blob)
    out, png = tmp_path / "d.npz", tmp_path / "o.png"
    assert main(["detect", str(folder), "--out", str(out), "--box", "23, 25, 53, 95",
                 "--box-frame", "1", "--overlay", str(png), "--frame", "2", "--quiet"]) == 0
    track = load_detections(out)
    assert track.found.tolist() == [False, True, True, True, True]
    assert np.array_equal(track.boxes[1], [23, 25, 53, 95])
    assert track.pixels[1:, :, 0].max() < 280  # the walker only
    overlay = cv2.imread(str(png))
    assert overlay.shape == (120, 320, 3)
    for argv, message in [(["--box", "1,2,3"], "--box: expected 4 numbers"),
                          (["--box", "5,2,3,8"], "--box: expected u0 < u1"),
                          (["--box-frame", "1"], "--box-frame: --box-frame is only used"),
                          (["--box", "1,2,30,40", "--box-frame", "9", "--end", "4"],
                           "--box-frame: expected a frame in the range read"),
                          (["--box", "1000,2,1030,40"], "--box: the box")]:
        assert main(["detect", str(folder), "--out", str(out), "--quiet", *argv]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err


# the walker's horizontal extent (u0, u1) on the Sports2D demo, measured by eye on frames written
# with cv2 with a 50 px grid drawn on them (head or hair to the farthest foot or hand); her hips
# are at v 720..750 on these frames, the roof man's at v 230..300
WALKER_U = {55: (1375, 1510), 60: (1270, 1505), 75: (1165, 1380), 84: (1090, 1310)}
#: the box given on frame 55: the walker from her hair (v 535) to her feet (v 945)
WALKER_BOX_55 = (1370, 530, 1515, 950)


def test_mediapipe_box_keeps_the_walker_on_sports2d():
    """Without a box MediaPipe starts on the man on the roof; with one on the walker at frame 55
    her hips stay inside her region over 30 frames while she crosses 300 px of the image."""
    pytest.importorskip("mediapipe")
    from monotrack.clips import require_clip
    from monotrack.cli.cmd_detect import colour_frames

    video = require_clip("sports2d") / "Sports2D" / "Demo" / "demo.mp4"
    frames = list(colour_frames(video, 55, 85)[0])
    assert len(frames) == 30 and frames[0][1].shape == (994, 1768, 3)
    with MediaPipePose() as det:
        whole = detect_video(frames[:3], det, progress=False)
    hips = whole.pixels[:, [MEDIAPIPE_POSE_NAMES.index("left_hip"),
                            MEDIAPIPE_POSE_NAMES.index("right_hip")]]
    assert np.nanmax(hips[..., 1]) < 400  # the roof
    with MediaPipePose() as det:
        track = detect_video(frames, det, progress=False, box=WALKER_BOX_55)
    assert track.found.all()
    keys = sorted(WALKER_U)
    for i, k in enumerate(track.frames):
        lo = np.interp(k, keys, [WALKER_U[f][0] for f in keys])
        hi = np.interp(k, keys, [WALKER_U[f][1] for f in keys])
        for name in ("left_hip", "right_hip"):
            (u, v), c = track.detection(k).keypoint(name)
            assert c > 0.5 and lo <= u <= hi and 650 <= v <= 820, (k, name, u, v)
    assert track.boxes.shape == (30, 4) and track.boxes[-1, 2] < WALKER_BOX_55[0]
