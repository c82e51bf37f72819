"""Fault injection (issue 18): blackouts, noise, frozen and shifted frames, a long occluder.

No frame may be ``tracked`` at a pose outside the per-frame error bounds below, and the leg must
be tracked again within 10 frames of the view's return (the first-frame initialisation succeeds
on every frame of this clip). The detector is a replay of the truth (1 px noise) that sees
nothing on a black, noise or occluded frame, the frozen image's person on a frozen frame, and
the shifted person on a shifted frame.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from monotrack import load_camera, load_model
from monotrack.detect import PersonDetection
from monotrack.io import read_init, read_pose_csv
from monotrack.synth import SynthConfig, write_sequence
from monotrack.track import Tracker

from test_tracker_detections import detection_at

#: Per-frame bounds of a ``tracked`` frame against the truth: three times the RMSE bounds of
#: the tracker tests (test_tracker.BOUNDS: knee 1 deg, x/y 5 mm, z 20 mm).
FRAME_BOUNDS = {"knee_deg": 3.0, "xy_mm": 15.0, "z_mm": 60.0}
AFTER = 12  # frames tracked after the view returns
FRAMES = 28 + 60 + AFTER  # faults start at frame 12, 20 or 28 (three phases of the pedalling)


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    d = tmp_path_factory.mktemp("faults")
    write_sequence(SynthConfig(frames=FRAMES, fps=60.0, seed=5, output="png"), d, overwrite=True)
    model = load_model(d / "model")
    camera = load_camera(d / "camera.json")
    truth = read_pose_csv(d / "truth.csv", model.dof_names)
    frames = [cv2.imread(str(d / "frames" / f"{k:05d}.png"), 0) for k in range(FRAMES)]
    rng = np.random.default_rng(7)
    dets = [detection_at(model, camera, truth.pose(k), truth.dofs[k], rng=rng, noise=1.0)
            for k in range(FRAMES)]
    return d, model, camera, truth, frames, dets


def _inject(kind: str, n: int, start: int, clip):
    """The frames and detections with the fault on frames start .. start+n-1."""
    d, model, camera, truth, frames, dets = clip
    imgs, ds = list(frames), list(dets)
    rng = np.random.default_rng(1)
    shift = np.float32([[1, 0, 20], [0, 1, 10]])
    for k in range(start, start + n):
        if kind == "black":
            imgs[k], ds[k] = np.zeros_like(frames[k]), None
        elif kind == "noise":
            imgs[k], ds[k] = rng.integers(0, 256, frames[k].shape).astype(np.uint8), None
        elif kind == "frozen":
            imgs[k], ds[k] = frames[start - 1], dets[start - 1]
        elif kind == "shifted":  # the camera knocked 20 px right, 10 px down
            h, w = frames[k].shape
            imgs[k] = cv2.warpAffine(frames[k], shift, (w, h), borderMode=cv2.BORDER_REPLICATE)
            det = dets[k]
            ds[k] = PersonDetection(det.names, det.pixels + [20.0, 10.0], det.confidence,
                                    cv2.warpAffine(det.mask, shift, (w, h)),
                                    image_size=det.image_size)
        elif kind == "occluder":  # a 150 px grey board over the knee
            m = model.landmarks["knee_center"]
            u, v = camera.project(model.transform_points(m.part, m.point[None], truth.pose(k),
                                                         truth.dofs[k]))[0][0].astype(int)
            img = frames[k].copy()
            img[max(v - 75, 0):v + 75, max(u - 75, 0):u + 75] = 90
            imgs[k], ds[k] = img, None
    return imgs[:start + n + AFTER], ds[:start + n + AFTER]


def _errors(r, truth):
    k = r.frame
    t, tt = r.state.pose.translation(), truth.pose(k).translation()
    return (abs(np.degrees(r.state.dofs[0] - truth.dofs[k][0])),
            1000 * np.abs(t[:2] - tt[:2]).max(), 1000 * abs(t[2] - tt[2]))


def _check(kind: str, n: int, start: int, clip):
    d, model, camera, truth, frames, dets = clip
    imgs, ds = _inject(kind, n, start, clip)
    init = read_init(d / "init.json", model.dof_names)
    res = Tracker(model, camera, 60.0).run(list(enumerate(imgs)), init.cam_T_model, init.dofs,
                                           detections=lambda k: ds[k])
    wrong = []
    for r in res:
        knee, xy, z = _errors(r, truth)
        if r.status == "tracked" and (knee > FRAME_BOUNDS["knee_deg"]
                                      or xy > FRAME_BOUNDS["xy_mm"] or z > FRAME_BOUNDS["z_mm"]):
            wrong.append((r.frame, round(knee, 1), round(xy), round(z)))
    assert not wrong, (f"{kind} {n} from {start}: tracked outside the bounds (frame, knee deg, "
                       f"xy mm, z mm): {wrong[:5]}")
    back = start + n
    again = [r.frame for r in res[back:] if r.status == "tracked"]
    assert again and again[0] - back < 10, f"{kind} {n}: not tracked again within 10 frames"
    if kind in ("black", "noise", "frozen") and n > 1:
        assert all(r.status != "tracked" for r in res[start:back])
    assert all(r.reason for r in res if r.status != "tracked")
    return res


@pytest.mark.slow
@pytest.mark.parametrize("kind,n,start", [
    ("black", 1, 12), ("black", 8, 12), ("black", 15, 12), ("black", 30, 12), ("black", 30, 20),
    ("black", 60, 12), ("noise", 5, 12), ("frozen", 10, 12), ("occluder", 30, 12),
    # the view returning at other phases of the pedalling (issue 18: from frame 20 the
    # re-initialisation used to settle 45-60 mm / 3-5 deg and 120-135 mm off in depth and
    # report it tracked; docs/tracker.md, "Re-initialisation")
    ("black", 15, 20), ("black", 60, 20), ("black", 15, 28), ("black", 60, 28)])
def test_fault_never_tracked_wrong_and_recovered(clip, kind, n, start):
    _check(kind, n, start, clip)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="known (issue 18 open): a 20 px camera shift for 5 frames "
                   "is followed as a body move (x/y 43-56 mm off, tracked; on seed 8 the frame-to-"
                   "frame tracking then drifts to -147 mm in depth): the points, limbs and "
                   "keypoints all move with the image, the motion model's gate (12 sigmas) lets "
                   "the jump through after one refused frame, and nothing in one view tells a "
                   "moved camera from a moved body without a model of the background. Measured "
                   "on seeds 3, 5 and 8 alike.")
@pytest.mark.parametrize("kind,n,start", [("shifted", 5, 12)])
def test_fault_known_failures(clip, kind, n, start):
    _check(kind, n, start, clip)


def test_a_repeated_frame_is_not_a_measurement(clip):
    """A duplicated frame (the camera froze, a variable-rate video) is predicted, never
    tracked at the previous pose; with skip_repeated_frames off it is measured again."""
    from monotrack.track import TrackerConfig

    d, model, camera, truth, frames, dets = clip
    init = read_init(d / "init.json", model.dof_names)
    seq = [(k, frames[min(k, 3)]) for k in range(5)]  # frames 4 repeats 3
    res = Tracker(model, camera, 60.0).run(seq, init.cam_T_model, init.dofs)
    assert [r.status for r in res] == ["tracked"] * 4 + ["predicted"]
    assert "repeats the previous one" in res[4].reason
    res = Tracker(model, camera, 60.0, TrackerConfig(skip_repeated_frames=False)).run(
        seq, init.cam_T_model, init.dofs)
    assert res[4].status == "tracked"
