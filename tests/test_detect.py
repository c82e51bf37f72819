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
