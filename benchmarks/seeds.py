"""Filtering and batch smoothing on many seeds of the reference sequence: does what holds on the
README's seeds hold on others?

    python benchmarks/seeds.py --work /tmp/seeds --seeds 0 1 2 3 4 5 6 7 --jobs 2
    python benchmarks/seeds.py --work /tmp/seeds --seeds 0 1 2 3 4 5 6 7 --jobs 2 \\
        --limb-outline-correction

Each seed is a 600-frame `monotrack synth` sequence (defaults, FFV1 lossless video: the seed
changes the texture, the sensor noise and the direction of the operator's initial error, whose
size is fixed: 2° rotation, 1 cm translation, 3° per knee DOF). It is tracked with the default
TrackerConfig (or with ``limb_outline_correction=True``) and smoothed in batch with the texture
points as landmarks. Prints a Markdown table: the initial error's rotation about the thigh's long
axis and its knee internal-rotation / varus-valgus errors, then the RMSE of knee flexion, internal
rotation, varus-valgus and root rotation for the filter and the batch, their mean errors about the
thigh's axis, the translation RMSE, the mean NEES of the 9-dimensional pose (expected 9), and
whether the tracker targets (flexion <= 1°, internal rotation and
varus-valgus <= 3°, root rotation <= 1°, translation <= 5 mm in x and y and <= 20 mm in depth,
every frame tracked) hold. Sequences and tracks are kept in ``--work`` and reused when they were
made with the same synth and tracker settings.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path

import numpy as np

#: The tracker issue's targets: degrees, then millimetres; and every frame tracked.
TARGETS = {"knee_flexion": 1.0, "knee_internal_rotation": 3.0, "knee_varus_valgus": 3.0,
           "root": 1.0, "x_mm": 5.0, "y_mm": 5.0, "z_mm": 20.0}
FRAMES = 600


def _axis_error_deg(est_pose, true_pose) -> float:
    """Rotation (deg) of the estimate relative to the truth about the root (thigh) frame's z
    axis, the thigh's long axis in the leg model."""
    return float(np.degrees(-est_pose.localCoordinates(true_pose)[2]))


def run_seed(seed: int, work: Path, correction: bool) -> dict:
    from monotrack import load_camera, load_model
    from monotrack.evaluate import evaluate_poses
    from monotrack.io import read_init, read_pose_csv
    from monotrack.synth import SynthConfig, write_sequence
    from monotrack.track import TrackerConfig, smooth_tracked, track_video

    seq = work / f"seq{seed}"
    cfg = SynthConfig(frames=FRAMES, fps=60.0, seed=seed, output="ffv1")
    meta = seq / "meta.json"
    if not meta.exists() or json.loads(meta.read_text())["config"] != cfg.meta_dict():
        write_sequence(cfg, seq, overwrite=True)
    model = load_model(seq / "model")
    camera = load_camera(seq / "camera.json")
    init = read_init(seq / "init.json", model.dof_names)
    truth = read_pose_csv(seq / "truth.csv", model.dof_names)
    out = work / f"track{seed}{'_corr' if correction else ''}"
    config = TrackerConfig(limb_outline_correction=correction)
    done = out / "smooth_batch" / "poses.csv"
    if not done.exists() or json.loads((out / "track.json").read_text())["config"] != \
            json.loads(json.dumps(asdict(config))):
        track_video(seq / "video.avi", model, camera, init, out, fps=60.0, progress=False,
                    config=config)
        smooth_tracked(out, model, "batch", progress=False)
    i_ir = model.dof_names.index("knee_internal_rotation")
    i_vv = model.dof_names.index("knee_varus_valgus")
    f0 = int(init.frame)
    row = {"seed": seed,
           "init": (_axis_error_deg(init.cam_T_model, truth.pose(f0)),
                    float(np.degrees(init.dofs[i_ir] - truth.dofs[f0][i_ir])),
                    float(np.degrees(init.dofs[i_vv] - truth.dofs[f0][i_vv])))}
    for label, d in (("filter", out), ("batch", out / "smooth_batch")):
        est = read_pose_csv(d / "poses.csv", model.dof_names)
        ev = evaluate_poses(est, truth, [x.type for x in model.dofs],
                            np.load(d / "covariance.npy"))
        row_of = {int(f): i for i, f in enumerate(truth.frame)}
        axis = np.mean([_axis_error_deg(est.pose(k), truth.pose(row_of[int(f)]))
                        for k, f in enumerate(est.frame)])
        t = ev["translation_rmse_mm"]
        row[label] = {**{n: ev["dofs"][n]["rmse_deg"] for n in model.dof_names},
                      "root": ev["root_rotation_rmse_deg"], "axis_mean": float(axis),
                      "x_mm": t["x"], "y_mm": t["y"], "z_mm": t["z"],
                      "tracked": ev["frames_tracked"], "nees": ev["nees"]["mean"]}
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/monotrack_seeds"))
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(8)))
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--limb-outline-correction", action="store_true")
    a = ap.parse_args()
    a.work.mkdir(parents=True, exist_ok=True)
    load0 = os.getloadavg()[0]
    with ProcessPoolExecutor(max_workers=max(1, a.jobs)) as ex:
        rows = list(ex.map(run_seed, a.seeds, [a.work] * len(a.seeds),
                           [a.limb_outline_correction] * len(a.seeds)))
    load1 = os.getloadavg()[0]
    print(f"FFV1, {FRAMES} frames per seed; limb_outline_correction={a.limb_outline_correction}; "
          f"load {load0:.1f} -> {load1:.1f} (1-min average at start and end); RMSE in degrees, "
          "translation RMSE in mm")
    print("| seed | init: thigh axis / IR / VV | estimate | flexion | IR | VV | root | "
          "thigh-axis mean | x / y / z mm | tracked | NEES (9) | targets |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        for label in ("filter", "batch"):
            e = r[label]
            missed = [n for n, t in TARGETS.items() if not e[n] <= t]
            if e["tracked"] != FRAMES:
                missed.append("frames")
            init = " / ".join(f"{v:+.2f}" for v in r["init"]) if label == "filter" else ""
            print(f"| {r['seed'] if label == 'filter' else ''} | {init} | {label} | "
                  f"{e['knee_flexion']:.3f} | {e['knee_internal_rotation']:.2f} | "
                  f"{e['knee_varus_valgus']:.2f} | {e['root']:.2f} | {e['axis_mean']:+.2f} | "
                  f"{e['x_mm']:.2f} / {e['y_mm']:.2f} / {e['z_mm']:.2f} | {e['tracked']} | "
                  f"{e['nees']:.1f} | "
                  f"{'met' if not missed else 'not met: ' + ', '.join(missed)} |")
    name = f"seeds{'_corr' if a.limb_outline_correction else ''}.json"
    with open(a.work / name, "w") as fh:
        json.dump(rows, fh, indent=1)
    sys.stdout.flush()


if __name__ == "__main__":
    main()
