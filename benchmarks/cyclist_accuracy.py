"""Tracking the whole cyclist (issue 15): an accuracy table per clothing preset, in one run.

    python benchmarks/cyclist_accuracy.py                      # every row, 60 s at 60 fps each
    python benchmarks/cyclist_accuracy.py tights jeans --seconds 20
    python benchmarks/cyclist_accuracy.py --json out.json --work /tmp/cyc_bench
    python benchmarks/cyclist_accuracy.py --work /tmp/cyc_bench --reuse sequences  # re-track

Each row synthesises a `monotrack synth --scene cyclist` sequence (640x480 lossless frames,
side view unless said, seed 0 unless said), tracks it with the default TrackerConfig from its
perturbed init.json (filter mode) and compares it with the truth (`monotrack evaluate`'s
`evaluate_poses`: RMSE over every frame not lost) and gives the worst near-knee error on a
frame reported ``tracked``, and each near DOF's error over the sigma it reported (RMS on the
tracked frames: 1 when the covariance is honest). The tracker measures the near (right) leg and the pelvis; the far leg is an
occluder whose DOFs are held, so its errors are printed apart, as "not measured". A subject
row draws the cyclist with every segment length times a factor (`--subject-scale`) while the
tracking model stays the shipped one: the error that a wrong body size causes.

Prints a Markdown table (the README's) and, with --json, every figure.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from monotrack import load_camera, load_model
from monotrack.evaluate import evaluate_poses
from monotrack.io import read_init, read_pose_csv
from monotrack.synth import SynthConfig, write_sequence
from monotrack.track import track_video

ROWS = {
    "tights": ("tights", {}),
    "jeans": ("jeans", {"clothing": "jeans"}),
    "shorts": ("shorts", {"clothing": "shorts"}),
    "oblique": ("tights, oblique view", {"view": "oblique"}),
    "seed1": ("tights, seed 1", {"seed": 1}),
    "big": ("tights, subject +6 % (model unchanged)", {"subject_scale": 1.06}),
    "small": ("tights, subject -6 % (model unchanged)", {"subject_scale": 0.94}),
}
NEAR = ("hip_flexion_r", "hip_adduction_r", "hip_rotation_r", "knee_flexion_r",
        "knee_internal_rotation_r", "knee_varus_valgus_r", "ankle_flexion_r",
        "ankle_inversion_r")
FAR = ("hip_flexion_l", "knee_flexion_l", "ankle_flexion_l")


def _made(seq: Path, frames: int, kw: dict) -> bool:
    """Whether ``seq`` holds a finished sequence made with these settings."""
    try:
        made = json.loads((seq / "meta.json").read_text())["config"]
    except (OSError, ValueError, KeyError):
        return False
    return (made.get("frames") == frames and all(made.get(k) == v for k, v in kw.items())
            and (seq / "frames" / f"{frames - 1:05d}.png").is_file())


def _finished(out: Path, frames: int) -> dict | None:
    """The summary of a finished track of ``frames`` frames in ``out``, or None."""
    try:
        run = json.loads((out / "track.json").read_text())
    except (OSError, ValueError):
        return None
    if not (run.get("done") and run.get("summary", {}).get("frames") == frames):
        return None
    return run["summary"]


def run_row(key: str, seconds: float, work: Path, reuse: str = "no") -> dict:
    label, kw = ROWS[key]
    frames = int(round(seconds * 60.0))
    cfg = SynthConfig(scene="cyclist", frames=frames, fps=60.0, output="png", **kw)
    seq = work / key
    out = work / f"{key}_out"
    made = reuse in ("sequences", "all") and _made(seq, frames, kw)
    s = _finished(out, frames) if made and reuse == "all" else None
    synth_s = float("nan")
    if not made:
        t0 = time.perf_counter()
        write_sequence(cfg, seq, overwrite=True, progress=False)
        synth_s = time.perf_counter() - t0
    model = load_model(seq / "model")
    if s is None:
        shutil.rmtree(out, ignore_errors=True)  # a fresh track
        camera = load_camera(seq / "camera.json")
        init = read_init(seq / "init.json", model.dof_names)
        s = track_video(seq / "frames", model, camera, init, out, fps=cfg.fps, progress=False,
                        store_matches=False)
    truth = read_pose_csv(seq / "truth.csv", model.dof_names)
    est = read_pose_csv(out / "poses.csv", model.dof_names)
    ev = evaluate_poses(est, truth, [d.type for d in model.dofs])
    status = {k: int(np.sum(est.extra["status"] == k)) for k in ("tracked", "predicted", "lost")}
    # the worst near-knee error on a frame reported tracked: a wrong pose must not be tracked
    _, i_e, i_t = np.intersect1d(est.frame, truth.frame, return_indices=True)
    knee = model.dof_index("knee_flexion_r")
    on = est.extra["status"][i_e] == "tracked"
    err = np.degrees(np.abs(est.dofs[i_e[on], knee] - truth.dofs[i_t[on], knee]))
    worst = float(err.max()) if err.size else float("nan")
    # each near DOF's error over its reported sigma on the tracked frames (1: honest)
    cov = np.load(out / "covariance.npy")[i_e[on]]
    sd = np.sqrt(np.array([np.diag(c)[6:6 + model.n_dofs] for c in cov]).reshape(-1,
                                                                                 model.n_dofs))
    z = (est.dofs[i_e[on]] - truth.dofs[i_t[on]]) / sd
    z_rms = {n: float(np.sqrt(np.mean(z[:, model.dof_index(n)] ** 2))) if len(z) else
             float("nan") for n in NEAR}
    return {"row": key, "label": label, "frames": frames, "status": status,
            "dofs_rmse_deg": {n: ev["dofs"][n]["rmse_deg"] for n in model.dof_names},
            "knee_flexion_max_tracked_deg": worst, "normalised_error_rms": z_rms,
            "root_rotation_rmse_deg": ev["root_rotation_rmse_deg"],
            "root_translation_rmse_mm": ev["translation_rmse_mm"],
            "frames_per_second": s["frames_per_second"], "synth_seconds": synth_s}


def table(rows: list[dict]) -> str:
    head = ["sequence", "tracked / predicted / lost", "hip flex", "hip add", "hip rot",
            "knee flex", "knee flex worst tracked", "knee int rot", "knee var-val", "ankle flex", "ankle inv",
            "pelvis rot (deg)", "pelvis x / y / z (mm)",
            "far leg hip / knee / ankle flex (not measured)", "frames/s"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        st, d, t = r["status"], r["dofs_rmse_deg"], r["root_translation_rmse_mm"]
        cells = [r["label"], f"{st['tracked']} / {st['predicted']} / {st['lost']}"]
        cells += [f"{d[n]:.2f}" for n in NEAR[:4]]
        cells += [f"{r['knee_flexion_max_tracked_deg']:.1f}"]
        cells += [f"{d[n]:.2f}" for n in NEAR[4:]]
        cells += [f"{r['root_rotation_rmse_deg']:.2f}",
                  f"{t['x']:.1f} / {t['y']:.1f} / {t['z']:.1f}",
                  " / ".join(f"{d[n]:.0f}" for n in FAR), f"{r['frames_per_second']:.1f}"]
        out.append("| " + " | ".join(cells) + " |")
    out += ["", "Normalised errors on the tracked frames, RMS of error / reported sigma (1 when the "
            "covariance is honest):", "",
            "| sequence | " + " | ".join(n.removesuffix("_r") for n in NEAR) + " |",
            "|" + "---|" * (len(NEAR) + 1)]
    for r in rows:
        out.append(f"| {r['label']} | "
                   + " | ".join(f"{r['normalised_error_rms'][n]:.1f}" for n in NEAR) + " |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rows", nargs="*", choices=[[], *ROWS], default=[],
                    help=f"rows (default all: {', '.join(ROWS)})")
    ap.add_argument("--seconds", type=float, default=60.0, help="length of each sequence (60)")
    ap.add_argument("--work", help="keep the sequences and tracks here (default: a temporary "
                                   "folder)")
    ap.add_argument("--json", help="write every figure to this file")
    ap.add_argument("--reuse", choices=["no", "sequences", "all"], default="no",
                    help="what finished in --work with the same settings is used again: "
                         "nothing (default), the sequences (tracked again), or the sequences "
                         "and their tracks (only evaluated)")
    args = ap.parse_args(argv)
    keys = args.rows or list(ROWS)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.work) if args.work else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        rows = []
        for k in keys:
            rows.append(run_row(k, args.seconds, work, args.reuse))
            print(f"{k}: done ({rows[-1]['frames_per_second']:.1f} frames/s)", file=sys.stderr)
        print(table(rows))
        if args.json:
            Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
