"""Two cameras against one on the synthetic leg (issue 19): axial rotations and depth.

    python benchmarks/multiview.py --work /tmp/mv --rigs side+front side+otherside \
        --seeds 0 1 --seconds 3

For each rig and seed: `monotrack synth --scene cycling-leg --rig R` (lossless FFV1, 60 fps),
then `monotrack track cam0 cam1 --rig rig.json` (the default joint front end: both views
matched around the shared prediction, one graph per frame; its filter, and the joint batch of
all views' stored matches with the texture points as landmarks: docs/rig.md), the same with
`--front-end views` (each view tracked by the monocular tracker, then the joint batch; also
with the texture points fixed, `smooth-rig --no-landmarks`), and for the same camera 0
alone its monocular filter (the view folder) and the monocular batch smoother (`monotrack
smooth`, texture points as landmarks). Every estimate is compared with the truth **in camera
0's frame** (the rig's world poses carried there with rig.json's cam_T_world): RMSE of the knee
DOFs, of the root rotation and of its part about the thigh's long axis (root frame z), of the
root translation (x, y, depth z, mm), and the mean NEES of the 9-dimensional pose (Pose3 local
coordinates + 3 DOFs; expected 9, 95 % interval of one frame [2.70, 19.02]) with the fraction
of frames inside that interval. With `--drop-camera1 A:B` camera 1's frames A to B − 1 are
replaced by its empty background (occlusion, a failed camera) and both front ends track that
(`python benchmarks/multiview.py --work /tmp/mv --rigs side+front --seeds 0 --drop-camera1
60:90`). "seconds": the whole `track --rig` (both views' tracking and
the joint batch), `monotrack smooth`, and the fixed-points joint batch. One table, measured in
one run.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from monotrack import load_model
from monotrack.camera import load_rig
from monotrack.evaluate import evaluate_poses
from monotrack.io import read_pose_csv
from monotrack.io._poses import PoseTable
from monotrack.track import smooth_rig
from monotrack.track._rig import view_folder_names

PY = [sys.executable, "-m", "monotrack"]
NEES_95 = (2.700, 19.023)  # chi-square, 9 degrees of freedom


def _run(args: list[str]) -> None:
    subprocess.run(PY + args, check=True, stdout=subprocess.DEVNULL)


def _in_camera(table: PoseTable, cam_T_world: np.ndarray) -> PoseTable:
    import gtsam

    T = gtsam.Pose3(cam_T_world)
    poses = []
    for i in range(len(table)):
        ok = np.isfinite(table.rvec[i]).all() and np.isfinite(table.tvec[i]).all()
        poses.append(T.compose(table.pose(i)) if ok else None)
    from monotrack.transforms import rvec_tvec_from_pose3

    rv = np.full((len(table), 3), np.nan)
    tv = np.full((len(table), 3), np.nan)
    for i, p in enumerate(poses):
        if p is not None:
            rv[i], tv[i] = rvec_tvec_from_pose3(p)
    return PoseTable(table.frame, table.time, rv, tv, table.dofs, table.dof_names, table.extra)


def _figures(poses: PoseTable, truth: PoseTable, cov: np.ndarray, model) -> dict:
    ev = evaluate_poses(poses, truth, [d.type for d in model.dofs], cov)
    common, ip, it = np.intersect1d(poses.frame, truth.frame, return_indices=True)
    axis, nees = [], []
    k = model.n_dofs
    for a, b in zip(ip, it):
        if not np.isfinite(poses.tvec[a]).all():
            continue
        e_pose = -poses.pose(a).localCoordinates(truth.pose(b))
        axis.append(np.degrees(e_pose[2]))
        e = np.concatenate([e_pose, poses.dofs[a] - truth.dofs[b]])
        c = cov[a, :6 + k, :6 + k]
        nees.append(float(e @ np.linalg.solve(c, e)))
    nees = np.array(nees)
    d = ev["dofs"]
    tr = ev["translation_rmse_mm"]
    return {"flex": d["knee_flexion"]["rmse_deg"], "ir": d["knee_internal_rotation"]["rmse_deg"],
            "vv": d["knee_varus_valgus"]["rmse_deg"], "root": ev["root_rotation_rmse_deg"],
            "axis": float(np.sqrt(np.mean(np.square(axis)))),
            "axis_mean": float(np.mean(axis)),
            "x": tr["x"], "y": tr["y"], "z": tr["z"],
            "nees": float(np.mean(nees)),
            "inside": float(np.mean((nees >= NEES_95[0]) & (nees <= NEES_95[1]))),
            "tracked": ev["status_counts"].get("tracked", 0), "n": ev["frames_compared"]}


def run_one(work: Path, rig_views: str, seed: int, frames: int) -> list[tuple[str, dict, float]]:
    seq = work / f"{rig_views}_s{seed}"
    out = work / f"{rig_views}_s{seed}_track"
    if not (seq / "rig.json").exists():
        _run(["synth", "--scene", "cycling-leg", "--rig", rig_views, "--frames", str(frames),
              "--seed", str(seed), "--format", "ffv1", "--out", str(seq), "--quiet"])
    rig = load_rig(seq / "rig.json")
    model = load_model(seq / "cam0" / "model")
    t0 = time.perf_counter()
    _run(["track", *[str(seq / f"cam{i}" / "video.avi") for i in range(len(rig))],
          "--rig", str(seq / "rig.json"), "--model", str(seq / "cam0" / "model"),
          "--init", str(seq / "init.json"), "--out", str(out), "--front-end", "views",
          "--quiet"])
    t_rig = time.perf_counter() - t0
    t0 = time.perf_counter()
    view0 = out / "view0_side"
    _run(["smooth", str(view0), "--model", str(seq / "cam0" / "model"), "--out",
          str(out / "mono_batch"), "--quiet"])
    t_smooth = time.perf_counter() - t0
    truth = read_pose_csv(seq / "cam0" / "truth.csv", model.dof_names)
    rows = []
    mono = read_pose_csv(view0 / "poses.csv", model.dof_names)
    rows.append(("camera 0 alone, filter", _figures(mono, truth, np.load(view0 / "covariance.npy"),
                                                    model), float("nan")))
    mb = read_pose_csv(out / "mono_batch" / "poses.csv", model.dof_names)
    rows.append(("camera 0 alone, batch (landmarks)",
                 _figures(mb, truth, np.load(out / "mono_batch" / "covariance.npy"), model),
                 t_smooth))
    other = out / f"view1_{rig[1].name}"
    truth1 = read_pose_csv(seq / "cam1" / "truth.csv", model.dof_names)
    o = read_pose_csv(other / "poses.csv", model.dof_names)
    rows.append((f"camera 1 ({rig[1].name}) alone, filter, in its own frame",
                 _figures(o, truth1, np.load(other / "covariance.npy"), model), float("nan")))
    joint = read_pose_csv(out / "poses.csv", model.dof_names)
    rows.append(("rig, views front end, then the joint batch (landmarks)", _figures(
        _in_camera(joint, rig[0].cam_T_world), truth, np.load(out / "covariance.npy"), model),
        t_rig))
    t0 = time.perf_counter()
    fixed = out / "joint_fixed_points"
    smooth_rig([out / n for n in view_folder_names(rig)], rig, model, fixed, progress=False,
               landmarks=False)
    t_fixed = time.perf_counter() - t0
    jf = read_pose_csv(fixed / "poses.csv", model.dof_names)
    rows.append(("rig, views front end, joint batch with the texture points fixed",
                 _figures(_in_camera(jf, rig[0].cam_T_world), truth,
                          np.load(fixed / "covariance.npy"), model), t_fixed))
    # the joint front end: both views matched around the shared prediction, one graph a frame
    outj = work / f"{rig_views}_s{seed}_joint"
    t0 = time.perf_counter()
    _run(["track", *[str(seq / f"cam{i}" / "video.avi") for i in range(len(rig))],
          "--rig", str(seq / "rig.json"), "--model", str(seq / "cam0" / "model"),
          "--init", str(seq / "init.json"), "--out", str(outj), "--quiet"])
    t_joint = time.perf_counter() - t0
    jv = outj / "view0_side"  # the joint filter, carried into camera 0's frame
    rows.append(("rig, joint front end (the default): its filter",
                 _figures(read_pose_csv(jv / "poses.csv", model.dof_names), truth,
                          np.load(jv / "covariance.npy"), model), float("nan")))
    jj = read_pose_csv(outj / "poses.csv", model.dof_names)
    rows.append(("rig, joint front end, then the joint batch (landmarks): the default",
                 _figures(_in_camera(jj, rig[0].cam_T_world), truth,
                          np.load(outj / "covariance.npy"), model), t_joint))
    return rows


def run_dropout(work: Path, rig_views: str, seed: int, frames: int, drop: tuple[int, int]
                ) -> list[tuple[str, dict, float]]:
    """Camera 1's frames ``drop[0] <= f < drop[1]`` replaced by its empty background (the leg
    gone: an occlusion or a failed camera); both front ends on it."""
    import cv2

    from monotrack.io import open_video

    seq = work / f"{rig_views}_s{seed}"
    if not (seq / "rig.json").exists():
        _run(["synth", "--scene", "cycling-leg", "--rig", rig_views, "--frames", str(frames),
              "--seed", str(seq.name.split("_s")[-1]), "--format", "ffv1", "--out", str(seq),
              "--quiet"])
    rig = load_rig(seq / "rig.json")
    model = load_model(seq / "cam0" / "model")
    truth = read_pose_csv(seq / "cam0" / "truth.csv", model.dof_names)
    blanked = work / f"{rig_views}_s{seed}_cam1_dropped_{drop[0]}_{drop[1]}"
    if not blanked.exists():
        blanked.mkdir()
        for f, img in open_video(seq / "cam1" / "video.avi").frames():
            if drop[0] <= f < drop[1]:
                img = np.full_like(img, int(np.median(img)))
            cv2.imwrite(str(blanked / f"{f:05d}.png"), img)
    rows = []
    for fe in ("views", "joint"):
        out = work / f"{rig_views}_s{seed}_drop_{fe}"
        t0 = time.perf_counter()
        _run(["track", str(seq / "cam0" / "video.avi"), str(blanked), "--rig",
              str(seq / "rig.json"), "--model", str(seq / "cam0" / "model"), "--init",
              str(seq / "init.json"), "--out", str(out), "--front-end", fe, "--quiet"])
        sec = time.perf_counter() - t0
        v1 = read_pose_csv(out / f"view1_{rig[1].name}" / "poses.csv", model.dof_names)
        st = dict(zip(v1.frame.tolist(), v1.extra["status"]))
        after = [f for f in range(drop[1], frames) if st.get(f) == "tracked"]
        back = after[0] - drop[1] if after else None
        j = read_pose_csv(out / "poses.csv", model.dof_names)
        f = _figures(_in_camera(j, rig[0].cam_T_world), truth, np.load(out / "covariance.npy"),
                     model)
        n1 = sum(s == "tracked" for s in st.values())
        rows.append((f"--front-end {fe}; camera 1 tracked {n1}/{len(st)} frames, again "
                     + ("never" if back is None else f"{back} frames after its return"), f, sec))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", required=True, type=Path)
    ap.add_argument("--rigs", nargs="+", default=["side+front", "side+otherside"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--drop-camera1", metavar="A:B", default=None,
                    help="instead: camera 1's frames A <= f < B blanked (its empty background), "
                         "both front ends")
    args = ap.parse_args()
    frames = int(round(args.seconds * 60))
    drop = None if args.drop_camera1 is None else tuple(int(x) for x in
                                                         args.drop_camera1.split(":"))
    print(f"{frames} frames at 60 fps per camera; errors in camera 0's frame (camera 1's own "
          "row: in its frame); RMSE\n")
    print("| rig | seed | estimate | tracked | knee flexion (°) | knee int. rot. (°) | "
          "varus-valgus (°) | root rotation (°) | thigh axial (°; mean) | "
          "x / y / depth z (mm) | NEES (9): mean, % in 95 % | seconds |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in args.rigs:
        for s in args.seeds:
            rows = (run_one(args.work, r, s, frames) if drop is None
                    else run_dropout(args.work, r, s, frames, drop))
            for name, f, sec in rows:
                print(f"| {r} | {s} | {name} | {f['tracked']}/{f['n']} | {f['flex']:.3f} | "
                      f"{f['ir']:.2f} | {f['vv']:.2f} | {f['root']:.2f} | {f['axis']:.2f} "
                      f"({f['axis_mean']:+.2f}) | {f['x']:.2f} / {f['y']:.2f} / {f['z']:.2f} | "
                      f"{f['nees']:.1f}, {100 * f['inside']:.0f} % | "
                      + ("–" if sec != sec else f"{sec:.0f}") + " |", flush=True)


if __name__ == "__main__":
    main()
