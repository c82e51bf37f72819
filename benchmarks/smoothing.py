"""Filtering vs fixed-lag vs batch smoothing on the reference sequence and its seeds (issue 6).

For each seed: ``monotrack synth`` (600 frames, the defaults: the reference sequence for seed 0),
``monotrack track`` (filter), then ``monotrack smooth`` in four ways from the same stored matches:
fixed-lag (lag 10) and batch, each with the texture points as landmark variables (the default)
and with their model coordinates fixed where the filter put them (``--no-landmarks``). Prints the
RMSE of knee flexion and root rotation, their reduction against filtering, the velocity RMSE of
the knee flexion rate, the mean NEES (expected 9) and the seconds of each smoothing run (measured
in this run, with the load average).

Usage::

    python benchmarks/smoothing.py --work /tmp/smoothing --seeds 0 1 2
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


def run(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "monotrack", *args], check=True,
                   stdout=subprocess.DEVNULL)


def evaluate(poses_dir: Path, seq: Path) -> dict:
    from monotrack.evaluate import evaluate_poses
    from monotrack.io import read_pose_csv
    from monotrack.model import load_model

    model = load_model(seq / "model")
    truth = read_pose_csv(seq / "truth.csv", model.dof_names)
    est = read_pose_csv(poses_dir / "poses.csv", model.dof_names)
    cov = np.load(poses_dir / "covariance.npy")
    return evaluate_poses(est, truth, [d.type for d in model.dofs], cov)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/monotrack_smoothing"))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--lag", type=int, default=10)
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    rows = []
    for seed in args.seeds:
        seq = args.work / f"seq{seed}"
        trk = args.work / f"track{seed}"
        if not (seq / "truth.csv").is_file():
            run("synth", "--out", str(seq), "--seed", str(seed), "--quiet", "--overwrite")
        video = next(p for p in seq.iterdir() if p.stem == "video")
        if not (trk / "poses.csv").is_file() or not (trk / "track.json").is_file():
            run("track", str(video), "--model", str(seq / "model"), "--camera",
                str(seq / "camera.json"), "--init", str(seq / "init.json"), "--out", str(trk),
                "--quiet")
        results = {"filter": (evaluate(trk, seq), float("nan"))}
        for mode in ("fixed-lag", "batch"):
            for lm in (True, False):
                name = f"{mode}{'' if lm else ' (fixed points)'}"
                out = trk / f"smooth_{mode}_{'landmarks' if lm else 'fixed'}"
                extra = ["--lag", str(args.lag)] if mode == "fixed-lag" else []
                t0 = time.perf_counter()
                run("smooth", str(trk), "--model", str(seq / "model"), "--mode", mode,
                    "--out", str(out), "--quiet", *extra, *([] if lm else ["--no-landmarks"]))
                results[name] = (evaluate(out, seq), time.perf_counter() - t0)
        base = results["filter"][0]
        for name, (ev, secs) in results.items():
            fl = ev["dofs"]["knee_flexion"]["rmse_deg"]
            rr = ev["root_rotation_rmse_deg"]
            vel = ev.get("velocity_rmse", {}).get("knee_flexion_deg_s", float("nan"))
            rows.append((seed, name, fl, 1 - fl / base["dofs"]["knee_flexion"]["rmse_deg"], rr,
                         1 - rr / base["root_rotation_rmse_deg"], vel,
                         ev.get("nees", {}).get("mean", float("nan")), secs))
    print(f"load average {os.getloadavg()[0]:.2f} (1 min), {os.cpu_count()} CPUs; lag {args.lag}")
    print(f"{'seed':>4} {'estimate':28s} {'flexion':>8} {'reduc.':>7} {'root rot':>8} {'reduc.':>7}"
          f" {'flex rate':>9} {'NEES':>7} {'seconds':>7}")
    for seed, name, fl, rf, rr, rrr, vel, nees, secs in rows:
        print(f"{seed:>4} {name:28s} {fl:8.3f} {rf:7.1%} {rr:8.3f} {rrr:7.1%} {vel:9.2f}"
              f" {nees:7.1f} {secs:7.1f}")
    print("RMSE in degrees, flexion rate RMSE in deg/s; reduction against filtering. Targets "
          "(issue 6): fixed-lag >= 25 %, batch >= 35 % on both; batch <= 30 s.")


if __name__ == "__main__":
    main()
