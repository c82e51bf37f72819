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


def _make_clip(d, seed: int, detector_seed: int = 7):
    write_sequence(SynthConfig(frames=FRAMES, fps=60.0, seed=seed, output="png"), d,
                   overwrite=True)
    model = load_model(d / "model")
    camera = load_camera(d / "camera.json")
    truth = read_pose_csv(d / "truth.csv", model.dof_names)
    frames = [cv2.imread(str(d / "frames" / f"{k:05d}.png"), 0) for k in range(FRAMES)]
    rng = np.random.default_rng(detector_seed)
    dets = [detection_at(model, camera, truth.pose(k), truth.dofs[k], rng=rng, noise=1.0)
            for k in range(FRAMES)]
    return d, model, camera, truth, frames, dets


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    return _make_clip(tmp_path_factory.mktemp("faults"), 5)


@pytest.fixture(scope="module")
def clip8(tmp_path_factory):
    """Another texture, sensor noise and detector noise."""
    return _make_clip(tmp_path_factory.mktemp("faults8"), 8, detector_seed=8)


def _inject(kind: str, n: int, start: int, clip, shift_px=None):
    """The frames and detections with the fault on frames start .. start+n-1 (``shift_px``:
    a shifted frame's (dx, dy), default the kind's)."""
    d, model, camera, truth, frames, dets = clip
    imgs, ds = list(frames), list(dets)
    rng = np.random.default_rng(1)
    dx, dy = (8.0, 4.0) if kind == "nudged" else (20.0, 10.0)
    if shift_px is not None:
        dx, dy = map(float, shift_px)
    shift = np.float32([[1, 0, dx], [0, 1, dy]])
    for k in range(start, min(start + n, len(frames))):
        if kind == "black":
            imgs[k], ds[k] = np.zeros_like(frames[k]), None
        elif kind == "noise":
            imgs[k], ds[k] = rng.integers(0, 256, frames[k].shape).astype(np.uint8), None
        elif kind == "frozen":
            imgs[k], ds[k] = frames[start - 1], dets[start - 1]
        elif kind in ("shifted", "nudged"):  # the camera knocked 20 px right, 10 px down
            h, w = frames[k].shape                # (nudged: 8 px, 4 px)
            imgs[k] = cv2.warpAffine(frames[k], shift, (w, h), borderMode=cv2.BORDER_REPLICATE)
            det = dets[k]
            ds[k] = PersonDetection(det.names, det.pixels + [dx, dy], det.confidence,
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


def _run(imgs, ds, clip, config=None, detector=True):
    """Track the frames, with the detections ``ds`` (``detector=False``: none at all, the
    tracker's own matches alone)."""
    d, model, camera, truth, frames, dets = clip
    init = read_init(d / "init.json", model.dof_names)
    tracker = Tracker(model, camera, 60.0, config)
    res = tracker.run(list(enumerate(imgs)), init.cam_T_model, init.dofs,
                      detections=(lambda k: ds[k]) if detector else None)
    return res, tracker


#: (clip, detector, start) -> (the tracker's checkpoint file after frame start - 1, results)
_PREFIXES: dict = {}


def _run_from_clean_prefix(imgs, ds, clip, start: int, detector=True):
    """:func:`_run` with the default settings, for frames that equal the clip's before
    ``start``: those frames are tracked once per clip and the tracker resumes from its
    checkpoint (a resumed tracker continues exactly as the original:
    test_a_checkpoint_inside_a_knock_resumes_exactly, test_kill_resume.py)."""
    d, model, camera, truth, frames, dets = clip
    from monotrack.io import load_state, save_state

    key = (id(clip), detector, start)
    if key not in _PREFIXES:  # the checkpoint file, as a resumed run reads it
        res, tracker = _run(frames[:start], dets[:start], clip, detector=detector)
        path = save_state(d / f"prefix_{int(detector)}_{start}.npz", tracker.state_dict())
        _PREFIXES[key] = (path, res)
    path, prefix = _PREFIXES[key]
    tracker = Tracker(model, camera, 60.0)
    tracker.load_state_dict(load_state(path))
    res = list(prefix) + [tracker.step(k, imgs[k], ds[k] if detector else None)
                          for k in range(start, len(imgs))]
    return res, tracker


def _wrong(res, truth):
    """The frames tracked outside FRAME_BOUNDS: (frame, knee deg, xy mm, z mm)."""
    wrong = []
    for r in res:
        knee, xy, z = _errors(r, truth)
        if r.status == "tracked" and (knee > FRAME_BOUNDS["knee_deg"]
                                      or xy > FRAME_BOUNDS["xy_mm"] or z > FRAME_BOUNDS["z_mm"]):
            wrong.append((r.frame, round(knee, 1), round(xy), round(z)))
    return wrong


def _check(kind: str, n: int, start: int, clip, detector=True, shift_px=None):
    d, model, camera, truth, frames, dets = clip
    imgs, ds = _inject(kind, n, start, clip, shift_px)
    res, _ = _run_from_clean_prefix(imgs, ds, clip, start, detector=detector)
    wrong = _wrong(res, truth)
    assert not wrong, (f"{kind} {n} from {start}: tracked outside the bounds (frame, knee deg, "
                       f"xy mm, z mm): {wrong[:5]}")
    back = start + n
    again = [r.frame for r in res[back:] if r.status == "tracked"]
    assert again and again[0] - back < 10, f"{kind} {n}: not tracked again within 10 frames"
    if kind in ("black", "noise", "frozen", "shifted", "nudged") and n > 1:
        assert all(r.status != "tracked" for r in res[start:back])
    if kind in ("shifted", "nudged"):  # refused as a displaced view, not as a bad fit
        assert all("the view is displaced" in r.reason for r in res[start:back])
    assert all(r.reason for r in res if r.status != "tracked")
    return res


@pytest.mark.slow
@pytest.mark.parametrize("kind,n,start", [
    ("black", 1, 12), ("black", 8, 12), ("black", 15, 12), ("black", 30, 12), ("black", 30, 20),
    ("black", 60, 12), ("noise", 5, 12), ("frozen", 10, 12), ("occluder", 30, 12),
    # the view returning at other phases of the pedalling (issue 18: from frame 20 the
    # re-initialisation used to settle 45-60 mm / 3-5 deg and 120-135 mm off in depth and
    # report it tracked; docs/tracker.md, "Re-initialisation")
    ("black", 15, 20), ("black", 60, 20), ("black", 15, 28), ("black", 60, 28),
    # the camera knocked 20 px right, 10 px down for 5 frames and back (docs/tracker.md, "A
    # knocked camera": it used to be followed as a body move, 43-56 mm off and tracked)
    ("shifted", 5, 12), ("shifted", 5, 20), ("shifted", 5, 28),
    # 9 px: under the keypoints' jitter bound (10 px), seen by the measured leg's parts
    ("nudged", 5, 12), ("nudged", 5, 28)])
def test_fault_never_tracked_wrong_and_recovered(clip, kind, n, start):
    _check(kind, n, start, clip)


@pytest.mark.slow
@pytest.mark.parametrize("kind,n,start", [("shifted", 5, 12), ("shifted", 5, 28),
                                          ("nudged", 5, 20), ("black", 15, 20)])
def test_fault_other_seed(clip8, kind, n, start):
    """The knocked camera on another texture and another draw of the detector's noise."""
    _check(kind, n, start, clip8)


@pytest.mark.slow
@pytest.mark.parametrize("n,start,shift", [
    (5, 12, (20.0, 10.0)), (5, 28, (20.0, 10.0)), (5, 20, (8.9, 4.5)), (1, 12, (20.0, 10.0))])
def test_knock_without_a_detector(clip, n, start, shift):
    """Without any detection only the parts' watch sees the view: a knock beyond the usual
    8 px windows is seen by the wider probe of the frame they found nothing on (it used to
    be re-initialised on and tracked 43 mm off; 10 px: followed as a body move, 19 mm off)."""
    _check("shifted", n, start, clip, detector=False, shift_px=shift)


@pytest.mark.slow
def test_a_camera_moved_for_good_is_reacquired(clip):
    """A view displaced for longer than ``view_jump_persist_s`` (0.5 s) is taken as a camera
    that moved: not tracked until then, tracked again (in the moved view) right after, and
    the log says so."""
    d, model, camera, truth, frames, dets = clip
    start, persist = 12, 30
    imgs, ds = _inject("shifted", FRAMES, start, clip)
    res, tracker = _run(imgs[:start + persist + AFTER], ds[:start + persist + AFTER], clip)
    assert all(r.status != "tracked" for r in res[start:start + persist])
    assert all("the view is displaced" in r.reason for r in res[start:start + persist])
    again = [r.frame for r in res[start + persist:] if r.status == "tracked"]
    assert again and again[0] - (start + persist) < 10, [r.status for r in res]
    assert any(f"frame {start + persist}: the view has stayed displaced" in line
               and "moved for good" in line for line in tracker.log)
    assert not _wrong(res[:start], truth)


@pytest.mark.slow
@pytest.mark.parametrize("detector", [True, False])
def test_a_fast_plausible_motion_is_not_refused(clip, detector):
    """The whole image swaying as a body would (4 Hz, 18 px, peak apparent acceleration 2.5 g
    as a running hip's: under the 3 g of ``view_jump_accel``; 3.2 px of second difference a
    frame) is tracked exactly as without the view watch: never taken for a knock (with the
    detector, and without: the parts' watch alone)."""
    from monotrack.track import TrackerConfig

    d, model, camera, truth, frames, dets = clip
    z = float(truth.pose(0).translation()[2])
    amp_px = 25.0 / (2 * np.pi * 4.0) ** 2 * camera.fx / z  # 2.5 g at 4 Hz, in pixels
    imgs, ds = [], []
    n = 48
    for k in range(n):
        sx = amp_px * np.sin(2 * np.pi * 4.0 * k / 60.0)
        sy = 0.5 * amp_px * np.sin(2 * np.pi * 4.0 * k / 60.0 + 1.0)
        h, w = frames[k].shape
        m = np.float32([[1, 0, sx], [0, 1, sy]])
        imgs.append(cv2.warpAffine(frames[k], m, (w, h), borderMode=cv2.BORDER_REPLICATE))
        det = dets[k]
        ds.append(PersonDetection(det.names, det.pixels + [sx, sy], det.confidence,
                                  cv2.warpAffine(det.mask, m, (w, h)), image_size=det.image_size))
    res, tracker = _run(imgs, ds, clip, detector=detector)
    ref, _ = _run(imgs, ds, clip, TrackerConfig(watch_view=False), detector=detector)
    assert not any("the view" in line for line in tracker.log)
    assert [r.status for r in res] == [r.status for r in ref]
    assert all(np.allclose(r.state.pose.matrix(), q.state.pose.matrix()) for r, q in zip(res, ref))
    assert sum(r.status == "tracked" for r in res) >= 0.9 * n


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


@pytest.mark.parametrize("detector", [True, False])
def test_a_checkpoint_inside_a_knock_resumes_exactly(clip, tmp_path, detector):
    """The view watch's state (displacement, history, jitter; without a detector, where the
    body was last found in the displaced view) goes through the data-only checkpoint: a
    tracker resumed in the middle of a knock continues as the original."""
    from monotrack.io import load_state, save_state

    d, model, camera, truth, frames, dets = clip
    imgs, ds = _inject("shifted", 5, 12, clip)
    if not detector:
        ds = [None] * len(ds)
    init = read_init(d / "init.json", model.dof_names)
    a = Tracker(model, camera, 60.0)
    a.initialize(0, imgs[0], init.cam_T_model, init.dofs, detection=ds[0])
    for k in range(1, 14):
        a.step(k, imgs[k], ds[k])
    assert a.view.displaced and (detector or a._probe_at is not None)
    save_state(tmp_path / "c.npz", a.state_dict())
    b = Tracker(model, camera, 60.0)
    b.load_state_dict(load_state(tmp_path / "c.npz"))
    for k in range(14, 22):
        ra, rb = a.step(k, imgs[k], ds[k]), b.step(k, imgs[k], ds[k])
        assert (ra.status, ra.reason) == (rb.status, rb.reason)
        assert ra.state.pose.equals(rb.state.pose, 0.0)
        np.testing.assert_array_equal(ra.state.dofs, rb.state.dofs)
    assert ra.status == "tracked" and not b.view.displaced
