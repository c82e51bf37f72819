"""Experiment (not a feature yet): re-register the limbs at the smoothed poses, smooth again.

The landmark smoother (``monotrack smooth``) leaves the root's axial rotation near the filter's
offset because the stored limbs were registered around the filter's predictions
(docs/motion.md). This script iterates: batch-smooth, re-register every frame's limbs from the
video at the smoothed pose (``Tracker.limb_matches``; limbs with an endpoint > 2 px from the
smoothed pose's projection dropped), write them into a copy of the tracked folder's matches,
batch-smooth again. Prints (knee flexion RMSE °, root rotation RMSE °, varus-valgus RMSE °,
mean NEES) per iteration.

Usage (a synthetic sequence folder, the folder ``monotrack track`` wrote from it, a scratch
folder, iterations)::

    python benchmarks/smoothing_relimb.py SEQ TRACKED /tmp/relimb 3
"""
import sys, shutil, json
from pathlib import Path
import numpy as np
from monotrack.io import read_pose_csv, open_video
from monotrack.model import load_model
from monotrack.camera import Camera
from monotrack.track import Tracker, TrackerConfig, smooth_tracked
from monotrack.evaluate import evaluate_poses
seq, trk, work = Path(sys.argv[1]), Path(sys.argv[2]), Path(sys.argv[3])
n_iter = int(sys.argv[4]) if len(sys.argv) > 4 else 2
model = load_model(seq / "model")
meta = json.loads((trk / "track.json").read_text())
cam = Camera(**meta["camera"])
tr = Tracker(model, cam, 60.0, TrackerConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in meta["config"].items()}))
truth = read_pose_csv(seq / "truth.csv", model.dof_names)
def ev(d):
    e = evaluate_poses(read_pose_csv(d / "poses.csv", model.dof_names), truth, [x.type for x in model.dofs], np.load(d / "covariance.npy"))
    return round(e["dofs"]["knee_flexion"]["rmse_deg"], 3), round(e["root_rotation_rmse_deg"], 3), round(e["dofs"]["knee_varus_valgus"]["rmse_deg"], 3), round(e["nees"]["mean"], 1)
if work.exists(): shutil.rmtree(work)
shutil.copytree(trk, work / "t0", ignore=shutil.ignore_patterns("smooth*", "sb*", "overlay.mp4"))
cur = work / "t0"
s = smooth_tracked(cur, model, "batch", progress=False, out=cur / "smooth")
print("iteration 0 (stored limbs):", ev(cur / "smooth"), flush=True)
video = next(p for p in seq.iterdir() if p.stem == "video")
for it in range(1, n_iter + 1):
    sm = read_pose_csv(cur / "smooth" / "poses.csv", model.dof_names)
    nxt = work / f"t{it}"
    shutil.copytree(cur, nxt, ignore=shutil.ignore_patterns("smooth*"))
    idx = {int(f): i for i, f in enumerate(sm.frame)}
    n_l = []
    for f, img in open_video(video):
        if f not in idx: continue
        i = idx[f]
        em = tr.limb_matches(img, sm.pose(i), sm.dofs[i])
        # gate: residual at the smoothed pose <= 2 px
        kin = model.kinematics(sm.pose(i), sm.dofs[i]); keep = []
        for e in em:
            pi = model.part_index(e.part)
            P = model.points_cam(kin, np.array([pi, pi]), np.array([e.end_model_a, e.end_model_b]))
            pix, _ = cam.project(P); a, b = np.asarray(e.pixel_a), np.asarray(e.pixel_b)
            d = b - a; nrm = np.array([-d[1], d[0]]) / np.linalg.norm(d)
            if np.all(np.abs((pix - a) @ nrm) <= 2.0): keep.append(e)
        n_l.append(len(keep))
        path = nxt / "matches" / f"{f:05d}.npz"
        dct = dict(np.load(path))
        dct["edge_part"] = np.array([model.part_index(e.part) for e in keep], dtype=np.int16)
        dct["edge_model"] = np.array([[e.end_model_a, e.end_model_b] for e in keep]).reshape(-1, 2, 3)
        dct["edge_pixel"] = np.array([[e.pixel_a, e.pixel_b] for e in keep]).reshape(-1, 2, 2)
        np.savez(path, **dct)
    smooth_tracked(nxt, model, "batch", progress=False, out=nxt / "smooth")
    print(f"iteration {it} (limbs re-registered at the smoothed poses, {np.mean(n_l):.1f}/frame):", ev(nxt / "smooth"), flush=True)
    cur = nxt
