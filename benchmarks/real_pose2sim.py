"""Real footage: the Pose2Sim demo's right leg tracked from cam04 alone, checked in cam01.

    python benchmarks/real_pose2sim.py --work /tmp/p2s [--start 30 --end 100]

Needs the ``detect`` extra (MediaPipe) and the network once (``pip download pose2sim==0.10.49``,
cached: monotrack.clips). Steps, each cached in ``--work``:

1. MediaPipe Pose on cam01, cam02 and cam04 (``detections_camNN.npz``).
2. The subject's thigh and shank: the right hip, knee and ankle triangulated from cam01 + cam02
   (cam02 runs 1.1 frames after cam01: its detections are interpolated), median lengths over the
   frames — the "tape measure" of a lab. The shipped leg is scaled to them.
3. cam04 alone: the first pose from the keypoints of ``--start``
   (:func:`monotrack.init.init_from_keypoints`), then ``track_video`` with the detections.
4. The issue's criteria: the fraction of frames ``tracked``; the tracking's speed over the
   detector's alone on the same frames, both measured in this run (decoding included; the
   tracking with its overlay unless ``--no-overlay``); on every tracked frame the largest
   distance between the projected hip / knee / ankle and the detector's in cam04; the tracked
   3D leg moved into the world frame and projected into **cam01** (a view the tracker never saw,
   at the frame ``OFFSET["cam04"]`` before), against cam01's detections of the knee and ankle
   (that checks depth). Printed as one table; ``--json`` writes the figures.
5. What that check can show at best, and the depth itself (docs/real_clips.md):
   - cam04's offset **estimated** from the data (the two-view joints reprojected into cam04,
     median error over offsets in 0.1-frame steps) beside the issue's 7.4;
   - the **floor** of the cam01 check: cam04's detected knee and ankle put at the two-view
     reference's depth (a perfect depth) and projected into cam01. The detector's own
     disagreement between views (and the calibration) bounds what any cam04-only result can
     reach; the cam01 criterion is read against it;
   - the **depth error** of the tracked hip / knee / ankle along cam04's optical axis against
     the two-view reference (cam01 + cam02 triangulated, the leg matched to cam04's right leg),
     mm, on every frame with a pose.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np


sys.path.insert(0, str(Path(__file__).resolve().parent))
from _real import cached_detections, common_arguments, tracker_config, video_frames  # noqa: E402
from monotrack.camera import adapt_to_video, load_qualisys
from monotrack.clips import clip_dir
from monotrack.detect import DetectionTrack, MediaPipePose, detect_video
from monotrack.init import init_from_keypoints
from monotrack.io import InitialPose, read_pose_csv
from monotrack.model import leg_lengths, load_model, save_model, scale_leg
from monotrack.datasets import shipped_model_path
from monotrack.track import track_video

DEMO = "Pose2Sim/Demo_SinglePerson"
#: frame offsets relative to cam01 (issue 14's figures; cam04's is re-estimated at run time:
#: :func:`estimate_offset`), and cam01/cam02's decode rescaling
OFFSET = {"cam01": 0.0, "cam02": 1.1, "cam04": 7.4}
ISSUE_OFFSET_CAM04 = 7.4
DECODE = {"cam01": ((0.9927, 0.9924), (0.0, 7.3)), "cam02": ((0.9927, 0.9924), (0.0, 7.3))}
JOINTS = ("hip", "knee", "ankle")


def detections(root: Path, cam: str, work: Path) -> DetectionTrack:
    return cached_detections(work / f"detections_{cam}.npz",
                             video_frames(root / DEMO / "videos" / f"{cam}.mp4"), cam,
                             progress=True)


def cameras(root: Path) -> dict:
    cams = load_qualisys(root / DEMO / "calibration" / "Calib.qca.txt")
    out = {}
    for name, (cam, cam_T_world) in cams.items():
        if name in DECODE:
            (sx, sy), (ox, oy) = DECODE[name]
            cam = adapt_to_video(cam, 1080, 1920, scale=(sx, sy), offset=(ox, oy))
        out[name] = (cam, cam_T_world)
    return out


def keypoints_at(track: DetectionTrack, names, frame: float, min_conf: float = 0.5):
    """Keypoints at a fractional frame (linear interpolation between the two neighbours), from
    the track's arrays (``track.detection`` would build each frame's full-size mask)."""
    f0 = int(np.floor(frame))
    a = frame - f0
    idx = [list(track.names).index(n) for n in names]
    out = []
    for f in ((f0,) if a == 0 else (f0, f0 + 1)):
        if not 0 <= f < len(track):
            return None
        i = track.position(f)
        px, conf = track.pixels[i, idx], track.confidence[i, idx]
        if np.isnan(px).any() or np.min(conf) < min_conf:
            return None
        out.append(np.asarray(px, float))
    return out[0] if a == 0 else (1 - a) * out[0] + a * out[1]


def triangulate(cams, tracks, frames01, max_px: float = 8.0) -> dict:
    """Right-leg joints in the world from cam01 + cam02; per-frame lengths.

    MediaPipe swaps the legs between views at times: for each joint, cam02's right or left
    keypoint is taken, whichever reprojects better; a frame counts only if all three joints
    reproject within ``max_px`` in both views (ghost matches of one leg's ankle with the other's
    lie near the epipolar line and are not all caught: the median is used).
    """
    (c1, T1), (c2, T2) = cams["cam01"], cams["cam02"]
    thigh, shank, reproj = [], [], []
    for f in frames01:
        k1 = keypoints_at(tracks["cam01"], [f"right_{j}" for j in JOINTS], f)
        k2r = keypoints_at(tracks["cam02"], [f"right_{j}" for j in JOINTS], f + OFFSET["cam02"])
        k2l = keypoints_at(tracks["cam02"], [f"left_{j}" for j in JOINTS], f + OFFSET["cam02"])
        if k1 is None or k2r is None or k2l is None:
            continue
        X, errs = [], []
        for j in range(3):
            best = None
            for k2 in (k2r, k2l):
                x = cv2.triangulatePoints(T1[:3], T2[:3], c1.normalized_from_pixels(k1[j:j + 1]).T,
                                          c2.normalized_from_pixels(k2[j:j + 1]).T)
                x = (x[:3] / x[3]).T
                e = max(float(np.linalg.norm(c.project(x @ T[:3, :3].T + T[:3, 3])[0][0] - k[j]))
                        for c, T, k in ((c1, T1, k1), (c2, T2, k2)))
                if best is None or e < best[0]:
                    best = (e, x[0])
            errs.append(best[0])
            X.append(best[1])
        reproj += errs
        if max(errs) > max_px:
            continue
        thigh.append(np.linalg.norm(X[1] - X[0]))
        shank.append(np.linalg.norm(X[2] - X[1]))
    return {"thigh": np.array(thigh), "shank": np.array(shank), "reproj_px": np.array(reproj)}


_SWAP = [3, 4, 5, 0, 1, 2]      # right (hip, knee, ankle) <-> left
_BOTH = [f"{s}_{j}" for s in ("right", "left") for j in JOINTS]


def two_view_legs(cams, tracks, f01: float, max_px: float = 15.0):
    """Both legs' hip / knee / ankle in the world, (6, 3), from cam01 + cam02 at cam01 frame
    ``f01`` (cam02 interpolated), cam02's legs swapped if that reprojects better; None when a
    view misses them or the median reprojection exceeds ``max_px``."""
    (c1, T1), (c2, T2) = cams["cam01"], cams["cam02"]
    k1 = keypoints_at(tracks["cam01"], _BOTH, f01)
    k2 = keypoints_at(tracks["cam02"], _BOTH, f01 + OFFSET["cam02"])
    if k1 is None or k2 is None:
        return None
    best = None
    for k2p in (k2, k2[_SWAP]):
        x = cv2.triangulatePoints(T1[:3], T2[:3], c1.normalized_from_pixels(k1).T,
                                  c2.normalized_from_pixels(k2p).T)
        Xw = (x[:3] / x[3]).T
        e = np.median([np.linalg.norm(c.project(Xw @ T[:3, :3].T + T[:3, 3])[0] - k, axis=1)
                       for c, T, k in ((c1, T1, k1), (c2, T2, k2p))])
        if best is None or e < best[0]:
            best = (e, Xw)
    return best[1] if best[0] <= max_px else None


def estimate_offset(cams, tracks, cam: str, frames01, offsets=np.arange(-10.0, 15.01, 0.1)):
    """``cam``'s frame offset from cam01: the one whose keypoints lie nearest the two-view
    legs reprojected into it (median over frames; the legs matched either way round)."""
    c, T = cams[cam]
    legs = {f: two_view_legs(cams, tracks, f) for f in frames01}
    legs = {f: c.project(X @ T[:3, :3].T + T[:3, 3])[0] for f, X in legs.items() if X is not None}
    err = np.full((len(offsets), len(legs)), np.nan)
    for i, o in enumerate(offsets):
        for j, (f, p) in enumerate(legs.items()):
            k = keypoints_at(tracks[cam], _BOTH, f + o)
            if k is not None:
                err[i, j] = min(np.linalg.norm(p - k, axis=1).mean(),
                                np.linalg.norm(p - k[_SWAP], axis=1).mean())
    common = np.isfinite(err).all(axis=0)       # the same frames at every offset
    if not common.any():
        raise SystemExit(f"{cam}: no frame has keypoints at every offset tried")
    med = np.median(err[:, common], axis=1)
    i = int(np.argmin(med))
    return float(offsets[i]), float(med[i])


def reference_in_cam04(cams, tracks, f04: int, offset: float):
    """The two-view right leg (hip, knee, ankle) in cam04's frame at cam04 frame ``f04``, (3, 3)
    metres: of the two triangulated legs, the one nearer cam04's detected right leg."""
    X = two_view_legs(cams, tracks, f04 - offset)
    d = tracks["cam04"].detection(f04)
    if X is None or d is None:
        return None
    c4, T4 = cams["cam04"]
    Xc = X @ T4[:3, :3].T + T4[:3, 3]
    k = d.pixels[[list(d.names).index(f"right_{j}") for j in JOINTS]]
    p = c4.project(Xc)[0]
    if np.linalg.norm(p[3:] - k, axis=1).mean() < np.linalg.norm(p[:3] - k, axis=1).mean():
        return Xc[3:]
    return Xc[:3]


def cam01_error(cams, tracks, P_cam04: np.ndarray, f04: float, offset: float):
    """Largest distance in cam01 between a cam04-frame knee and ankle ``P_cam04[1:]`` and cam01's
    detected knee and ankle (the nearer of its two legs: MediaPipe labels them inconsistently
    between views), pixels; None when cam01 misses them."""
    (c1, T1), T4 = cams["cam01"], cams["cam04"][1]
    w_T_c4 = np.linalg.inv(T4)
    Pw = P_cam04 @ w_T_c4[:3, :3].T + w_T_c4[:3, 3]
    p01 = c1.project(Pw[1:] @ T1[:3, :3].T + T1[:3, 3])[0]
    e = []
    for side in ("right", "left"):
        k01 = keypoints_at(tracks["cam01"], [f"{side}_knee", f"{side}_ankle"], f04 - offset)
        if k01 is not None:
            e.append(float(np.max(np.linalg.norm(p01 - k01, axis=1))))
    return min(e) if e else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    common_arguments(ap, "/tmp/monotrack_pose2sim", 30, 100)
    ap.add_argument("--no-overlay", action="store_true",
                    help="no overlay video (its drawing and encoding are not counted then)")
    args = ap.parse_args(argv)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    root = clip_dir("pose2sim")
    cams = cameras(root)
    tracks = {c: detections(root, c, work) for c in ("cam01", "cam02", "cam04")}

    # 2. the tape measure: two calibrated views
    tri = triangulate(cams, tracks, range(20, 99))
    L = {"thigh": float(np.median(tri["thigh"])), "shank": float(np.median(tri["shank"]))}
    print(f"subject from cam01 + cam02 ({len(tri['thigh'])} frames): thigh {L['thigh']:.3f} m "
          f"(SD {tri['thigh'].std():.3f}), shank {L['shank']:.3f} m (SD {tri['shank'].std():.3f}); "
          f"reprojection median {np.median(tri['reproj_px']):.1f} px")
    base = load_model(shipped_model_path("leg"))
    print(f"shipped leg: thigh {leg_lengths(base)['thigh']:.3f} m, shank "
          f"{leg_lengths(base)['shank']:.3f} m")
    model = scale_leg(base, thigh=L["thigh"], shank=L["shank"])
    save_model(model, work / "model" / "model.json")

    # 3. cam04 alone
    cam04, T04 = cams["cam04"]
    det0 = tracks["cam04"].detection(args.start)
    ki = init_from_keypoints(model, cam04, det0, side="right", config=tracker_config(args.set))
    print(f"init at frame {args.start}: keypoint RMS {ki.rms_px:.1f} px, depth bound "
          f"{ki.depth_bound_m:.2f} m, hip at {ki.cam_T_model.translation()[2]:.2f} m, knee "
          f"{np.degrees(ki.dofs[0]):.0f} deg; problems: {ki.problems or 'none'}")
    init = InitialPose(args.start, ki.cam_T_model, ki.dofs)
    out = work / "track_cam04"
    t0 = time.perf_counter()

    config = tracker_config(args.set)
    summary = track_video(root / DEMO / "videos" / "cam04.mp4", model, cam04, init, out,
                          start=args.start, end=args.end, detections=tracks["cam04"],
                          config=config, working_width=args.working_width,
                          progress=True, overlay=None if args.no_overlay else work / "overlay_cam04.mp4")
    seconds = time.perf_counter() - t0

    # the detector alone on the same frames, in this run (decoding included, as in tracking)
    t1 = time.perf_counter()
    with MediaPipePose(model_complexity=1, segmentation=True) as det:
        detect_video(((i, img) for i, img in video_frames(root / DEMO / "videos" / "cam04.mp4")
                      if args.start <= i < args.end), det, progress=False)
    detector_fps = (args.end - args.start) / (time.perf_counter() - t1)

    # 4. the criteria
    poses = read_pose_csv(out / "poses.csv", model.dof_names)
    status = np.asarray(poses.extra["status"])
    lm = [model.landmarks[f"{j}_center"] for j in JOINTS]
    err04, err01 = [], []
    # the issue's cam04 offset (7.4) reprojects the two-view legs 35 px from cam04's keypoints,
    # the estimated one ~23 px: the estimate is used (docs/real_clips.md)
    est_offset, est_px = estimate_offset(cams, tracks, "cam04", range(10, 90))
    OFFSET["cam04"] = est_offset
    dz, floor = [], []
    for i, f in enumerate(poses.frame):
        ref = reference_in_cam04(cams, tracks, int(f), OFFSET["cam04"])
        k04 = keypoints_at(tracks["cam04"], [f"right_{j}" for j in JOINTS], float(f))
        if ref is not None and k04 is not None:  # a perfect depth: the floor of the cam01 check
            k = k04
            rays = np.c_[cam04.normalized_from_pixels(k), np.ones(3)]
            e = cam01_error(cams, tracks, rays * ref[:, 2:3], float(f), OFFSET["cam04"])
            if e is not None:
                floor.append(e)
        if not np.all(np.isfinite(poses.dofs[i])) or not np.isfinite(poses.tvec[i]).all():
            continue
        P = np.array([model.transform_points(m.part, m.point[None], poses.pose(i),
                                             poses.dofs[i])[0] for m in lm])
        if ref is not None:
            dz.append(1000.0 * (P[:, 2] - ref[:, 2]))
        if status[i] != "tracked":
            continue
        if k04 is not None:   # confident keypoints only (keypoints_at's 0.5)
            err04.append(float(np.max(np.linalg.norm(cam04.project(P)[0] - k04, axis=1))))
        e = cam01_error(cams, tracks, P, float(f), OFFSET["cam04"])
        if e is not None:
            err01.append(e)
    n = len(status)
    err04, err01, floor = np.array(err04), np.array(err01), np.array(floor)
    dz = np.array(dz).reshape(-1, 3)
    fig = {
        "frames": int(n), "tracked": int(np.sum(status == "tracked")),
        "tracked_fraction": float(np.mean(status == "tracked")),
        "cam04_max_px_median": float(np.median(err04)) if err04.size else None,
        "cam04_within_15px": float(np.mean(err04 <= 15)) if err04.size else 0.0,
        "cam01_median_px": float(np.median(err01)) if err01.size else None,
        "cam01_within_25px": float(np.mean(err01 <= 25)) if err01.size else 0.0,
        "cam01_frames": int(err01.size),
        "cam01_px": [round(float(v), 1) for v in err01],
        "cam01_floor_median_px": float(np.median(floor)) if floor.size else None,
        "cam01_floor_within_25px": float(np.mean(floor <= 25)) if floor.size else 0.0,
        "cam04_offset_issue": ISSUE_OFFSET_CAM04, "cam04_offset_estimated": est_offset,
        "cam04_offset_estimated_median_px": est_px,
        "depth_error_frames": int(len(dz)),
        "depth_error_median_abs_mm": {j: float(np.median(np.abs(dz[:, i]))) if len(dz) else None
                                      for i, j in enumerate(JOINTS)},
        "depth_error_median_mm": {j: float(np.median(dz[:, i])) if len(dz) else None
                                  for i, j in enumerate(JOINTS)},
        "track_frames_per_second": summary["frames_per_second"], "seconds": seconds,
        "detector_frames_per_second": detector_fps,
        "track_over_detector_speed": summary["frames_per_second"] / detector_fps,
        "subject_lengths_m": L,
    }
    print(json.dumps(fig, indent=2))
    print(f"criteria: tracked >= 95 %: {fig['tracked_fraction'] >= 0.95}; every tracked frame "
          f"within 15 px in cam04: {fig['cam04_within_15px'] == 1.0}; cam01 within 25 px on "
          f">= 90 % of frames: {fig['cam01_within_25px'] * fig['tracked_fraction'] >= 0.9} "
          f"(floor with a perfect depth: {100 * fig['cam01_floor_within_25px']:.0f} % of frames "
          f"within 25 px, median {fig['cam01_floor_median_px']:.0f} px); depth error (tracked - "
          "two-view reference, median mm) hip / knee / ankle: "
          + " / ".join(f"{v:+.0f}" for v in fig["depth_error_median_mm"].values())
          + f"; cam04 offset estimated and used {est_offset:+.1f} frames ({est_px:.0f} px; the "
          f"issue's {ISSUE_OFFSET_CAM04:+.1f}); speed: tracking {fig['track_frames_per_second']:.1f}"
          f" frames/s, the detector alone {detector_fps:.1f} in this run (ratio "
          f"{fig['track_over_detector_speed']:.2f}; target >= 1)")
    if args.json:
        Path(args.json).write_text(json.dumps(fig, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
