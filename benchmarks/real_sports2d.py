"""Real footage: the walker of the Sports2D demo, her left leg tracked from one uncalibrated view.

    python benchmarks/real_sports2d.py --work /tmp/s2d [--start 60 --end 185]

Needs the ``detect`` extra (MediaPipe) and the network once (``pip download sports2d==0.8.34``,
cached: monotrack.clips). The clip: 1768 x 994, 30 frames/s, 230 frames; a woman walks across
the lawn from right to left (in view from frame ~45 to ~195) while a man moves about on a roof
(MediaPipe alone follows him: docs/detect.md). Steps, each cached in ``--work``:

1. MediaPipe Pose with a person box on the walker at frame 55 (``detect_video(box=...)``; the
   box follows her), ``detections.npz``.
2. A nominal camera. **No calibration for 3D ships with the clip**: ``Calib_demo.toml`` is
   Sports2D's own output made from its assumed camera-to-person distance (``perspective_value
   = 10`` m in ``Config_demo.toml``; ``adjusted = false``, ``error = 0``), not a measurement.
   Here: ``fx = fy = W / (2 tan(FOV / 2))`` with a horizontal FOV of 65 deg (a phone's main
   camera, 24-28 mm equivalent, sees 65-74 deg over a 16:9 frame's width; 1768 px is not a
   native video width, so the frame is probably a crop or a resize of 1920: 61-74 deg; 65 is
   inside both), ``cx, cy`` at the image centre, no distortion. ``--fov`` changes it.
3. The shipped leg scaled to a 1.65 m subject (``leg_lengths_from_height(1.65)``: the
   ``first_person_height`` of Sports2D's config for this demo; ``--height``).
4. The left leg (``--side``): she walks towards the image's left, so her left side faces the
   camera (forward = -u, up = -v: left = up x forward = -z, towards the camera); MediaPipe
   agrees (median visibility of the left knee 0.99, the right 0.81). The first pose from the
   keypoints of ``--start``, then ``track_video`` with the detections and
   ``TrackerConfig(side=--side)`` (``--set`` for others).
5. The issue's criteria, printed as one table (``--json`` writes the figures):
   (a) the fraction of frames ``tracked`` (target >= 90 %);
   (b) on every tracked frame, the fraction of the rendered leg's pixels
       (``render(...).mask``) where the detector's mask is >= 0.5 (none may be off the
       person: the minimum, and how many frames are below 0.7, the tracker's own
       ``min_mask_inside``);
   (c) knee flexion: the detector's 2D knee angle, 180 deg minus the image angle at the knee
       between knee->hip and knee->ankle, against the tracked ``knee_flexion`` (deg). Compared
       on the tracked frames: the maxima over the sequence, the medians, the RMS difference,
       and the per-stride peaks (the detector angle's local maxima at least 15 frames apart
       and above its median; for each, the tracked maximum within +-5 frames; target: each
       within 10 deg). The same 2D angle of the tracked leg's projected hip / knee / ankle is
       printed beside it (what the image constrains; the 3D flexion is what is compared).
   Also counted: the tracked frames whose projected leg lies nearer the detector's *other* leg
   than the chosen one (the worst of hip / knee / ankle), and the knee differences against
   whichever detector leg the tracked leg lies on.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


sys.path.insert(0, str(Path(__file__).resolve().parent))
from _real import cached_detections, common_arguments, tracker_config, video_frames  # noqa: E402
from monotrack.camera import Camera
from monotrack.clips import clip_dir
from monotrack.datasets import shipped_model_path
from monotrack.detect import DetectionTrack
from monotrack.init import init_from_keypoints
from monotrack.io import InitialPose, read_pose_csv
from monotrack.model import leg_lengths, leg_lengths_from_height, load_model, save_model, \
    scale_leg
from monotrack.render import render
from monotrack.track import track_video

VIDEO = "Sports2D/Demo/demo.mp4"
#: The walker on frame 55, measured by eye on the frame written with a 50 px grid (hair to feet;
#: tests/test_detect.py, WALKER_BOX_55).
BOX_FRAME = 55
WALKER_BOX = (1370.0, 530.0, 1515.0, 950.0)
JOINTS = ("hip", "knee", "ankle")


def detections(video: Path, work: Path) -> DetectionTrack:
    return cached_detections(work / "detections.npz", video_frames(video),
                             "with the box", lambda t: int(np.sum(t.frames >= BOX_FRAME)),
                             progress=True, box=WALKER_BOX, box_frame=BOX_FRAME)


def nominal_camera(width: int, height: int, fov_deg: float) -> Camera:
    """Pinhole camera of horizontal field of view ``fov_deg``, square pixels, centred."""
    f = width / (2.0 * np.tan(np.radians(fov_deg) / 2.0))
    return Camera(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0)


def knee_angle_2d(hip, knee, ankle) -> float:
    """180 deg minus the image angle at the knee between knee->hip and knee->ankle (deg)."""
    a, b = np.asarray(hip) - knee, np.asarray(ankle) - knee
    c = np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(180.0 - np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def peaks(x: np.ndarray, distance: int, floor: float) -> list[int]:
    """Indices of local maxima of ``x`` above ``floor``, at least ``distance`` apart (the higher
    kept), NaNs ignored."""
    cand = [i for i in range(len(x)) if np.isfinite(x[i]) and x[i] > floor
            and x[i] >= np.nanmax(x[max(0, i - distance):i + distance + 1])]
    out: list[int] = []
    for i in cand:
        if not out or i - out[-1] >= distance:
            out.append(i)
        elif x[i] > x[out[-1]]:
            out[-1] = i
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    common_arguments(ap, "/tmp/monotrack_sports2d", 60, 185)
    ap.add_argument("--side", choices=("left", "right"), default="left")
    ap.add_argument("--fov", type=float, default=65.0, help="horizontal field of view (deg)")
    ap.add_argument("--height", type=float, default=1.65, help="the subject's height (m)")
    args = ap.parse_args(argv)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    video = clip_dir("sports2d") / VIDEO
    track = detections(video, work)
    width, height = track.image_size
    camera = nominal_camera(width, height, args.fov)
    print(f"nominal camera: {width}x{height}, FOV {args.fov:g} deg -> fx = fy = {camera.fx:.1f} "
          f"px, centre ({camera.cx:.1f}, {camera.cy:.1f}), no distortion")

    base = load_model(shipped_model_path("leg"))
    L = leg_lengths_from_height(args.height)
    model = scale_leg(base, thigh=L["thigh"], shank=L["shank"])
    save_model(model, work / "model" / "model.json")
    print(f"leg scaled to a {args.height:g} m subject: thigh {L['thigh']:.3f} m, shank "
          f"{L['shank']:.3f} m (shipped {leg_lengths(base)['thigh']:.3f} / "
          f"{leg_lengths(base)['shank']:.3f} m)")

    det0 = track.detection(args.start)
    ki = init_from_keypoints(model, camera, det0, side=args.side,
                             config=tracker_config(args.set))
    print(f"init at frame {args.start} ({args.side} leg): keypoint RMS {ki.rms_px:.1f} px, depth "
          f"bound {ki.depth_bound_m:.2f} m, hip at {ki.cam_T_model.translation()[2]:.2f} m, knee "
          f"{np.degrees(ki.dofs[0]):.0f} deg; problems: {ki.problems or 'none'}")
    init = InitialPose(args.start, ki.cam_T_model, ki.dofs)

    config = tracker_config(args.set, side=args.side)
    out = work / "track"
    t0 = time.perf_counter()
    summary = track_video(video, model, camera, init, out, start=args.start, end=args.end,
                          detections=track, config=config, progress=True,
                          overlay=work / "overlay.mp4", working_width=args.working_width)
    seconds = time.perf_counter() - t0

    # the criteria
    poses = read_pose_csv(out / "poses.csv", model.dof_names)
    status = np.asarray(poses.extra["status"])
    tracked = status == "tracked"
    lm = [model.landmarks[f"{j}_center"] for j in JOINTS]
    knee_dof = model.dof_names.index("knee_flexion")
    names = list(track.names)
    kidx = [names.index(f"{args.side}_{j}") for j in JOINTS]
    other = "right" if args.side == "left" else "left"
    oidx = [names.index(f"{other}_{j}") for j in JOINTS]
    inside, det_knee, trk_knee, proj_knee, matched_knee = [], [], [], [], []
    err_side, err_other = [], []
    for i, f in enumerate(poses.frame):
        d = track.detection(int(f))
        k2d = np.nan
        if d is not None and np.all(d.confidence[kidx] > 0):
            k2d = knee_angle_2d(*d.pixels[kidx])
        det_knee.append(k2d)
        if not tracked[i]:
            for lst in (trk_knee, proj_knee, inside, matched_knee, err_side, err_other):
                lst.append(np.nan)
            continue
        pose, dofs = poses.pose(i), poses.dofs[i]
        trk_knee.append(float(np.degrees(dofs[knee_dof])))
        P = np.array([model.transform_points(m.part, m.point[None], pose, dofs)[0] for m in lm])
        p2 = camera.project(P)[0]
        proj_knee.append(knee_angle_2d(*p2))
        # which of the detector's legs the tracked leg lies on (the tracker resolves
        # MediaPipe's left/right swaps against its prediction): the worst joint's distance
        es = float(np.max(np.linalg.norm(p2 - d.pixels[kidx], axis=1))) if d else np.nan
        eo = float(np.max(np.linalg.norm(p2 - d.pixels[oidx], axis=1))) if d else np.nan
        err_side.append(es)
        err_other.append(eo)
        matched_knee.append(knee_angle_2d(*d.pixels[kidx if es <= eo else oidx]) if d
                            else np.nan)
        leg = render(model, camera, pose, dofs).mask
        if d is None or d.mask is None or not leg.any():
            inside.append(0.0)
        else:
            inside.append(float(np.mean(d.mask[leg] >= 0.5)))
    det_knee, trk_knee = np.array(det_knee), np.array(trk_knee)
    matched_knee = np.array(matched_knee)
    err_side, err_other = np.array(err_side), np.array(err_other)
    on_other = tracked & (err_other < err_side)
    proj_knee, inside = np.array(proj_knee), np.array(inside)
    both = tracked & np.isfinite(det_knee)
    stride_peaks = []
    dk = np.where(both, det_knee, np.nan)
    for p in peaks(dk, 15, float(np.nanmedian(dk)) if both.any() else 0.0):
        win = slice(max(0, p - 5), p + 6)
        if np.isfinite(trk_knee[win]).any():
            stride_peaks.append({"frame": int(poses.frame[p]), "detector_deg": float(dk[p]),
                                 "tracked_deg": float(np.nanmax(trk_knee[win]))})
    n = len(status)
    ins = inside[tracked]
    fig = {
        "frames": int(n), "tracked": int(tracked.sum()),
        "tracked_fraction": float(tracked.mean()),
        "status_counts": {s: int(np.sum(status == s)) for s in np.unique(status)},
        "mask_inside_min": float(ins.min()) if ins.size else None,
        "mask_inside_median": float(np.median(ins)) if ins.size else None,
        "mask_inside_below_0.7": int(np.sum(ins < 0.7)),
        "mask_inside_below_0.5": int(np.sum(ins < 0.5)),
        "knee_frames_compared": int(both.sum()),
        "knee_detector_max_deg": float(np.nanmax(det_knee[both])) if both.any() else None,
        "knee_tracked_max_deg": float(np.nanmax(trk_knee[both])) if both.any() else None,
        "knee_detector_median_deg": float(np.median(det_knee[both])) if both.any() else None,
        "knee_tracked_median_deg": float(np.median(trk_knee[both])) if both.any() else None,
        "knee_rms_diff_deg": (float(np.sqrt(np.mean((trk_knee[both] - det_knee[both]) ** 2)))
                              if both.any() else None),
        "knee_projected_2d_rms_diff_deg": (
            float(np.sqrt(np.mean((proj_knee[both] - det_knee[both]) ** 2)))
            if both.any() else None),
        "knee_stride_peaks": stride_peaks,
        "tracked_on_the_other_leg": int(on_other.sum()),
        "tracked_within_15px_of_side": int(np.sum(tracked & (err_side <= 15))),
        "tracked_within_15px_of_other": int(np.sum(tracked & (err_other <= 15))),
        "knee_rms_diff_vs_matched_leg_deg": (
            float(np.sqrt(np.mean((trk_knee[tracked] - matched_knee[tracked]) ** 2)))
            if tracked.any() else None),
        "knee_projected_2d_rms_diff_vs_matched_leg_deg": (
            float(np.sqrt(np.mean((proj_knee[tracked] - matched_knee[tracked]) ** 2)))
            if tracked.any() else None),
        "track_frames_per_second": summary["frames_per_second"], "seconds": seconds,
        "camera_fov_deg": args.fov, "camera_f_px": float(camera.fx),
        "subject_height_m": args.height, "side": args.side,
        "init_problems": list(ki.problems) if ki.problems else [],
    }
    print(json.dumps(fig, indent=2))
    peaks_ok = bool(stride_peaks) and all(abs(p["tracked_deg"] - p["detector_deg"]) <= 10
                                          for p in stride_peaks)
    print(f"criteria: (a) tracked >= 90 %: {fig['tracked_fraction'] >= 0.9} "
          f"({100 * fig['tracked_fraction']:.0f} %); (b) no tracked frame off the mask (every "
          f"one >= 0.5 inside): {fig['mask_inside_below_0.5'] == 0} (min "
          f"{fig['mask_inside_min']}, {fig['mask_inside_below_0.7']} below 0.7); (c) knee "
          f"peaks within 10 deg of the detector's: {peaks_ok} ({len(stride_peaks)} peaks)")
    if args.json:
        Path(args.json).write_text(json.dumps(fig, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
