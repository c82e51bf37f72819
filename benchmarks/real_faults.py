"""Fault injection on real footage: black and noise frames in the Pose2Sim demo's cam04.

    python benchmarks/real_faults.py --work /tmp/p2s_faults [--json faults.json]

The issue's criterion: "Fault injection (15 and 30 black frames, 5 noise frames): no wrong pose
reported ``tracked``, tracking again within 10 frames of the leg's return."

Steps (each cached in ``--work``):

1. cam04's frames 0-99 are written, per case, as a folder of PNG frames
   (``CASE/frames/00000.png`` ..., the video's numbering): ``clean`` (unmodified, the
   reference), ``black15`` (frames 50-64 black), ``black30`` (frames 45-74 black), ``noise5``
   (frames 55-59 uniform random noise, seeded).
2. MediaPipe Pose on each case's frames (``CASE/detections.npz``): whatever the detector makes
   of the faults (no person, a ghost) is part of the test.
3. Model, camera and first pose as ``benchmarks/real_pose2sim.py`` (the leg scaled to the
   cam01 + cam02 triangulation, ``init_from_keypoints`` on the clean frame 30), then
   ``track_video`` over frames 30-99 of the case's folder with its detections
   (the default ``TrackerConfig`` unless ``--set``; ``--working-width`` as ``track``).
4. Per case, from ``CASE/track/poses.csv``:
   (a) wrong tracked: frames reported ``tracked`` whose projected hip / knee / ankle are more
       than 15 px (worst joint) from the CLEAN video's detections of that frame — must be 0;
   (b) recovery: first ``tracked`` frame after the last fault frame, and the delay
       ``first tracked - last fault frame`` (1 = tracked on the first frame back) — must be
       <= 10;
   (c) every ``lost`` row is NaN, and no ``tracked`` frame inside a black window.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _real import cached_detections, common_arguments, tracker_config  # noqa: E402
from real_pose2sim import DEMO, JOINTS, cameras, detections, triangulate  # noqa: E402

from monotrack.clips import clip_dir  # noqa: E402
from monotrack.datasets import shipped_model_path  # noqa: E402
from monotrack.init import init_from_keypoints  # noqa: E402
from monotrack.io import InitialPose, read_pose_csv  # noqa: E402
from monotrack.model import load_model, scale_leg  # noqa: E402
from monotrack.track import track_video  # noqa: E402

N_FRAMES = 100
#: case -> (kind, first fault frame, last fault frame) ; None: the clean reference
CASES = {
    "clean": None,
    "black15": ("black", 50, 64),
    "black30": ("black", 45, 74),
    "noise5": ("noise", 55, 59),
}
WRONG_PX = 15.0
RECOVERY_MAX = 10


def read_frames(path: Path, n: int) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise SystemExit(f"{path}: cannot open the video")
    out = []
    while len(out) < n:
        ok, img = cap.read()
        if not ok:
            break
        out.append(img)
    cap.release()
    if len(out) < n:
        raise SystemExit(f"{path}: only {len(out)} frames, {n} needed")
    return out


def write_case(folder: Path, frames: list[np.ndarray], fault, seed: int) -> None:
    """The case's PNG frames (skipped when all are there already)."""
    folder.mkdir(parents=True, exist_ok=True)
    if len(list(folder.glob("*.png"))) == len(frames):
        return
    rng = np.random.default_rng(seed)
    for i, img in enumerate(frames):
        if fault is not None and fault[1] <= i <= fault[2]:
            if fault[0] == "black":
                img = np.zeros_like(img)
            else:
                img = rng.integers(0, 256, size=img.shape, dtype=np.uint8)
        tmp = folder / f".{i:05d}.tmp.png"
        if not cv2.imwrite(str(tmp), img):
            raise SystemExit(f"{tmp}: cannot write")
        tmp.replace(folder / f"{i:05d}.png")


def folder_frames(folder: Path, n: int):
    for i in range(n):
        img = cv2.imread(str(folder / f"{i:05d}.png"), cv2.IMREAD_COLOR)
        if img is None:
            raise SystemExit(f"{folder}/{i:05d}.png: cannot read")
        yield i, img


def case_detections(case_dir: Path, n: int):
    return cached_detections(case_dir / "detections.npz", folder_frames(case_dir / "frames", n),
                             case_dir.name, progress=False, total=n)


def joint_pixels(model, cam, poses, i) -> np.ndarray:
    lm = [model.landmarks[f"{j}_center"] for j in JOINTS]
    P = np.array([model.transform_points(m.part, m.point[None], poses.pose(i),
                                         poses.dofs[i])[0] for m in lm])
    return cam.project(P)[0]


def reference_pixels(track, frame: int, side: str = "right"):
    d = track.detection(frame)
    if d is None:
        return None
    idx = [list(d.names).index(f"{side}_{j}") for j in JOINTS]
    px = np.asarray(d.pixels[idx], float)
    return None if np.isnan(px).any() else px


def evaluate(case: str, fault, out: Path, model, cam, clean_track, det_track, start: int,
             end: int) -> dict:
    poses = read_pose_csv(out / "poses.csv", model.dof_names)
    status = np.asarray(poses.extra["status"]).astype(str)
    frames = np.asarray(poses.frame, int)
    wrong, unjudged, errs = [], [], {}
    nan_ok, nan_bad = True, []
    for i, f in enumerate(frames):
        vals = np.concatenate([poses.rvec[i], poses.tvec[i], poses.dofs[i]])
        if status[i] == "lost":
            if not np.isnan(vals).all():
                nan_ok = False
                nan_bad.append(int(f))
            continue
        if status[i] != "tracked":
            continue
        ref = reference_pixels(clean_track, int(f))
        if ref is None:
            unjudged.append(int(f))
            continue
        e = float(np.max(np.linalg.norm(joint_pixels(model, cam, poses, i) - ref, axis=1)))
        errs[int(f)] = e
        if e > WRONG_PX:
            wrong.append(int(f))
    tracked = frames[status == "tracked"]
    fig = {
        "case": case, "fault": None if fault is None else
        {"kind": fault[0], "first": fault[1], "last": fault[2]},
        "frames": int(len(frames)), "frames_expected": int(end - start),
        "tracked": int(len(tracked)),
        "predicted": int(np.sum(status == "predicted")), "lost": int(np.sum(status == "lost")),
        "wrong_tracked": len(wrong), "wrong_tracked_frames": wrong,
        "wrong_tracked_px": {str(f): round(errs[f], 1) for f in wrong},
        "tracked_unjudged_frames": unjudged,
        "tracked_max_px_median": float(np.median(list(errs.values()))) if errs else None,
        "tracked_max_px_worst": float(np.max(list(errs.values()))) if errs else None,
        "lost_rows_nan": nan_ok, "lost_rows_not_nan": nan_bad,
        "status": "".join({"tracked": "T", "predicted": "p", "lost": "."}.get(s, "?")
                          for s in status),
    }
    if fault is not None:
        lo, hi = fault[1], fault[2]
        inside = [int(f) for f in tracked if lo <= f <= hi]
        after = [int(f) for f in tracked if f > hi]
        fig["tracked_in_fault"] = inside
        fig["first_tracked_after"] = after[0] if after else None
        fig["recovery_frames"] = (after[0] - hi) if after else None
        fig["detector_found_in_fault"] = [int(f) for f in range(lo, hi + 1)
                                          if det_track.detection(f) is not None]
        ok = (fig["wrong_tracked"] == 0 and nan_ok and fig["recovery_frames"] is not None
              and fig["recovery_frames"] <= RECOVERY_MAX
              and (fault[0] != "black" or not inside))
    else:
        ok = fig["wrong_tracked"] == 0 and nan_ok
    fig["pass"] = bool(ok)
    return fig


def log_excerpt(path: Path, lo: int, hi: int) -> list[str]:
    out = []
    for line in path.read_text().splitlines():
        if line.startswith("frame "):
            try:
                f = int(line.split()[1].rstrip(":"))
            except ValueError:
                continue
            if lo <= f <= hi:
                out.append(line)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    common_arguments(ap, "/tmp/monotrack_faults", 30, 100)
    ap.add_argument("--seed", type=int, default=0, help="noise frames' generator")
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--log-excerpt", action="store_true",
                    help="print tracking.log's lines around each fault")
    args = ap.parse_args(argv)
    command = "python benchmarks/real_faults.py " + " ".join(shlex.quote(a) for a in
                                                             (argv or sys.argv[1:]))
    t_all = time.perf_counter()
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    root = clip_dir("pose2sim")
    cams = cameras(root)
    cam04, _ = cams["cam04"]

    # the model, as real_pose2sim.py: the leg scaled to cam01 + cam02
    tracks = {c: detections(root, c, work) for c in ("cam01", "cam02")}
    tri = triangulate(cams, tracks, range(20, 99))
    L = {"thigh": float(np.median(tri["thigh"])), "shank": float(np.median(tri["shank"]))}
    model = scale_leg(load_model(shipped_model_path("leg")), thigh=L["thigh"], shank=L["shank"])
    print(f"subject: thigh {L['thigh']:.3f} m, shank {L['shank']:.3f} m", flush=True)

    # 1.-2. frames and detections per case
    frames = read_frames(root / DEMO / "videos" / "cam04.mp4", N_FRAMES)
    cases = ["clean"] + [c for c in args.cases if c != "clean"]
    det = {}
    for case in cases:
        write_case(work / case / "frames", frames, CASES[case], args.seed)
        det[case] = case_detections(work / case, N_FRAMES)
    del frames

    # 3. the first pose from the clean frame
    ki = init_from_keypoints(model, cam04, det["clean"].detection(args.start), side="right",
                             config=tracker_config(args.set))
    print(f"init at frame {args.start}: keypoint RMS {ki.rms_px:.1f} px, hip at "
          f"{ki.cam_T_model.translation()[2]:.2f} m, knee {np.degrees(ki.dofs[0]):.0f} deg; "
          f"problems: {ki.problems or 'none'}", flush=True)
    init = InitialPose(args.start, ki.cam_T_model, ki.dofs)
    config = tracker_config(args.set)

    figs = []
    for case in cases:
        out = work / case / "track"
        t0 = time.perf_counter()
        summary = track_video(work / case / "frames", model, cam04, init, out, fps=60.0,
                              start=args.start, end=args.end, detections=det[case],
                              config=config, progress=False,
                              working_width=args.working_width)
        fig = evaluate(case, CASES[case], out, model, cam04, det["clean"], det[case],
                       args.start, args.end)
        fig["seconds"] = time.perf_counter() - t0
        fig["track_frames_per_second"] = summary.get("frames_per_second")
        figs.append(fig)
        print(f"{case}: {fig['tracked']}/{fig['frames']} tracked in {fig['seconds']:.0f} s",
              flush=True)

    # 4. the table
    print()
    print(f"{'case':8} {'fault':12} {'tracked':>9} {'wrong':>6} {'in fault':>9} "
          f"{'first after':>12} {'recovery':>9} {'lost NaN':>9} {'detector in fault':>18} pass")
    for g in figs:
        ft = g["fault"]
        fault = "-" if ft is None else f"{ft['kind']} {ft['first']}-{ft['last']}"
        n_fault = 0 if ft is None else ft["last"] - ft["first"] + 1
        found = "-" if ft is None else f"{len(g['detector_found_in_fault'])}/{n_fault}"
        print(f"{g['case']:8} {fault:12} {g['tracked']:>4}/{g['frames']:<4} "
              f"{g['wrong_tracked']:>6} "
              f"{('-' if ft is None else len(g['tracked_in_fault'])):>9} "
              f"{('-' if ft is None else str(g['first_tracked_after'])):>12} "
              f"{('-' if ft is None else str(g['recovery_frames'])):>9} "
              f"{('ok' if g['lost_rows_nan'] else 'NO'):>9} "
              f"{found:>18} "
              f"{'yes' if g['pass'] else 'NO'}")
    print()
    print(f"status per frame from {args.start} (T tracked, p predicted, . lost):")
    for g in figs:
        print(f"  {g['case']:8} {g['status']}")
    for g in figs:
        if g["wrong_tracked"]:
            print(f"  {g['case']}: wrong tracked frames (px): {g['wrong_tracked_px']}")
        if g["tracked_unjudged_frames"]:
            print(f"  {g['case']}: tracked frames without a clean reference detection: "
                  f"{g['tracked_unjudged_frames']}")
        if g["fault"] and g["tracked_in_fault"]:
            print(f"  {g['case']}: tracked inside the fault: {g['tracked_in_fault']}")
        if g["fault"] and g["detector_found_in_fault"]:
            print(f"  {g['case']}: detector found a person on fault frames "
                  f"{g['detector_found_in_fault']}")
    if args.log_excerpt:
        for g in figs:
            if g["fault"] is None:
                continue
            print(f"\n--- {g['case']} tracking.log, frames {g['fault']['first'] - 1}.."
                  f"{g['fault']['last'] + RECOVERY_MAX + 1} ---")
            for line in log_excerpt(work / g["case"] / "track" / "tracking.log",
                                    g["fault"]["first"] - 1,
                                    g["fault"]["last"] + RECOVERY_MAX + 1):
                print("  " + line)
    total = time.perf_counter() - t_all
    verdict = all(g["pass"] for g in figs)
    print(f"\ncriteria (no wrong tracked pose, recovery <= {RECOVERY_MAX} frames, lost rows NaN, "
          f"nothing tracked on black frames): {'met' if verdict else 'NOT met'}")
    print(f"command: {command}")
    print(f"run time {total:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps({"command": command, "seconds": total,
                                               "subject_lengths_m": L, "config": args.set,
                                               "cases": figs, "pass": verdict},
                                              indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
