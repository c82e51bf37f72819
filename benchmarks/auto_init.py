"""Success rate and time of the automatic initialisation over the frames of synthetic sequences.

Each tested frame is taken as a starting frame: ``auto_init`` sees that frame alone and its
result is compared with ``truth.csv``. Success: the bending DOF (knee flexion / hinge) within
2° and the root origin (hip centre / upper pipe end) within 10 mm of the truth.

The pvc-pipes model has an exact symmetry that no image can break: the half-turn of the root
pipe about its own axis with the hinge negated (two identical cylinders). Its pose is compared up
to that symmetry (``--symmetric``, on by default for the pipes): the estimate is replaced by its
symmetric image when the hinge signs differ. The root origin does not move under it.

Usage (writes the sequences it needs with ``monotrack synth --frames 600 --fps 60 --format png``
when the folders are missing)::

    python benchmarks/auto_init.py --work /tmp/auto_init --only ref --step 5
    python benchmarks/auto_init.py --work /tmp/auto_init --only oblique pipes --step 20 --seed 1

Sequences (600 frames at 60 fps, ten crank turns, PNG): ``ref`` (the reference: cycling-leg,
side), ``oblique`` (cycling-leg, oblique view), ``pipes`` (pvc-pipes, side) and
``pipes-oblique`` (pvc-pipes, oblique). A sequence lives in ``WORK/NAME`` for seed 0 and
``WORK/NAME-sSEED`` otherwise.

The synthetic motion repeats every crank turn (60 frames at 60 rpm and 60 fps; the seed changes
the texture and the noise, not the motion): a step dividing 60 tests few distinct poses (``--step
20`` or ``40``: 3). The summary counts the distinct poses tested; a step coprime with 60 (``--step
19``: 32 frames, 32 poses) tests one pose per frame.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

SEQUENCES = {
    "ref": [],
    "oblique": ["--view", "oblique"],
    "pipes": ["--scene", "pvc-pipes"],
    "pipes-oblique": ["--scene", "pvc-pipes", "--view", "oblique"],
}
SYMMETRIC = {"pipes", "pipes-oblique"}
BEND_TOL_DEG = 2.0
POSITION_TOL_M = 0.010


def ensure(work: Path, name: str, seed: int = 0) -> Path:
    out = work / (name if seed == 0 else f"{name}-s{seed}")
    if not (out / "truth.csv").is_file():
        subprocess.run([sys.executable, "-m", "monotrack", "synth", "--out", str(out),
                        "--frames", "600", "--fps", "60", "--seed", str(seed), "--format", "png",
                        "--quiet", "--overwrite", *SEQUENCES[name]], check=True)
    return out


def half_turn(cam_T_model, dofs, bend: int):
    """The pipes' exact symmetry: the root turned by π about its axis (model z), hinge negated."""
    import gtsam

    T = cam_T_model.matrix() @ np.diag([-1.0, -1.0, 1.0, 1.0])
    q = np.array(dofs, float)
    q[bend] = -q[bend]
    return gtsam.Pose3(T), q


def landmark_points(model, cam_T_model, dofs):
    names = list(model.landmarks)
    kin = model.kinematics(cam_T_model, dofs)
    part = np.array([model.part_index(model.landmarks[n].part) for n in names])
    P = np.array([model.landmarks[n].point for n in names])
    return names, model.points_cam(kin, part, P)


def run_sequence(seq: Path, step: int, start: int, limit: int | None,
                 symmetric: bool = False) -> dict:
    from monotrack import load_camera, load_model
    from monotrack.init import auto_init
    from monotrack.io import open_video, read_pose_csv

    model = load_model(seq / "model")
    camera = load_camera(seq / "camera.json")
    truth = read_pose_csv(seq / "truth.csv", model.dof_names)
    meta = json.loads((seq / "meta.json").read_text())
    bend = model.dof_index(meta["scene"]["bend_dof"])
    rows = []
    poses = []
    frames_file = meta["frames_file"]
    video = open_video(seq / "frames" if frames_file.startswith("frames/") else seq / frames_file)
    for k, image in video.frames(start, None):
        if (k - start) % step:
            continue
        if limit is not None and len(rows) >= limit:
            break
        t0 = time.perf_counter()
        r = auto_init(model, camera, image)
        sec = time.perf_counter() - t0
        T = truth.pose(k)
        poses.append(np.concatenate([T.matrix()[:3].ravel(), truth.dofs[k]]))
        if symmetric and np.sign(r.dofs[bend]) != np.sign(truth.dofs[k, bend]):
            r.cam_T_model, r.dofs = half_turn(r.cam_T_model, r.dofs, bend)
        bend_err = float(np.degrees(r.dofs[bend] - truth.dofs[k, bend]))
        pos_err = float(np.linalg.norm(r.cam_T_model.translation() - T.translation()))
        names, P_est = landmark_points(model, r.cam_T_model, r.dofs)
        _, P_true = landmark_points(model, T, truth.dofs[k])
        lm_err = np.linalg.norm(P_est - P_true, axis=1)
        ok = abs(bend_err) <= BEND_TOL_DEG and pos_err <= POSITION_TOL_M
        rows.append({"frame": k, "ok": bool(ok), "bend_err_deg": bend_err,
                     "root_err_mm": 1000 * pos_err, "iou": r.iou, "seconds": sec,
                     "landmark_err_mm": dict(zip(names, (1000 * lm_err).round(2).tolist()))})
        print(f"{seq.name} frame {k:4d}: {'ok  ' if ok else 'FAIL'} bend {bend_err:+6.2f} deg, "
              f"root {1000 * pos_err:5.1f} mm, IoU {r.iou:.3f}, {sec:.2f} s", flush=True)
    ok = np.array([r["ok"] for r in rows])
    secs = np.array([r["seconds"] for r in rows])
    bend_abs = np.abs([r["bend_err_deg"] for r in rows])
    root = np.array([r["root_err_mm"] for r in rows])
    distinct = len(np.unique(np.round(np.array(poses), 6), axis=0)) if poses else 0
    summary = {"sequence": seq.name, "frames_tested": len(rows), "step": step,
               "distinct_poses": distinct,
               "success_rate": float(ok.mean()), "failures": [r["frame"] for r in rows
                                                              if not r["ok"]],
               "bend_err_deg_median": float(np.median(bend_abs)),
               "bend_err_deg_p95": float(np.percentile(bend_abs, 95)),
               "root_err_mm_median": float(np.median(root)),
               "root_err_mm_p95": float(np.percentile(root, 95)),
               "seconds_median": float(np.median(secs)), "seconds_max": float(secs.max())}
    return {"summary": summary, "rows": rows}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default="/tmp/auto_init", help="folder of the sequences")
    ap.add_argument("--only", nargs="*", choices=list(SEQUENCES), help="sequences to test")
    ap.add_argument("--step", type=int, default=5, help="test every STEP-th frame")
    ap.add_argument("--start", type=int, default=0)
    ap.add_argument("--limit", type=int, help="at most this many frames per sequence")
    ap.add_argument("--seed", type=int, default=0, help="seed of the synthetic sequences")
    ap.add_argument("--symmetric", choices=["auto", "yes", "no"], default="auto",
                    help="compare up to the pipes' half-turn symmetry (auto: the pipes only)")
    ap.add_argument("--json", help="write the results here")
    args = ap.parse_args(argv)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    results = {}
    for name in args.only or list(SEQUENCES):
        seq = ensure(work, name, args.seed)
        sym = name in SYMMETRIC if args.symmetric == "auto" else args.symmetric == "yes"
        results[name] = run_sequence(seq, args.step, args.start, args.limit, sym)
    for name, r in results.items():
        s = r["summary"]
        print(f"{name}: {100 * s['success_rate']:.1f} % of {s['frames_tested']} frames "
              f"({s['distinct_poses']} distinct poses); "
              f"|bend err| median {s['bend_err_deg_median']:.2f} deg (p95 "
              f"{s['bend_err_deg_p95']:.2f}); root err median {s['root_err_mm_median']:.1f} mm "
              f"(p95 {s['root_err_mm_p95']:.1f}); {s['seconds_median']:.2f} s per init "
              f"(max {s['seconds_max']:.2f}); failures {s['failures']}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
