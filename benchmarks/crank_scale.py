"""The bicycle as a measurement (issue 16): metric scale, depth, crank angle and cadence.

    python benchmarks/crank_scale.py                               # tights big small, 10 s
    python benchmarks/crank_scale.py big --seconds 3 --work /tmp/crank_bench
    python benchmarks/crank_scale.py --work /tmp/crank_bench --reuse sequences --seed 1
    python benchmarks/crank_scale.py --work /tmp/crank_bench --reuse smoothed  # evaluate only

Each row synthesises a `monotrack synth --scene cyclist` sequence with cyclist_accuracy.py's
settings for that preset (640x480, side view, 60 fps; `big` / `small`: the subject's lengths
±6 % while the tracking model stays the shipped one), tracks it (filter, matches stored), then
smooths it twice from the stored matches in batch with fixed texture points: without the
bicycle ("before") and with it (`smooth_tracked(..., crank=CrankConfig(0.1725))`: the crank
length 172.5 mm, the synthetic bike's; "after"). Figures, against the truth (truth.csv,
crank.csv, meta.json's subject lengths):

- depth: the pelvis's translation z (median |error| and RMS, mm), before = the tracking frame
  taken as metric (what a user of the plain output gets), after = times the scale s;
- lengths: the model's thigh / shank / foot / pelvis width / pelvis height (times s after) vs
  the subject's, worst |error| in %;
- scale: s = L / r vs the subject's true scale factor (%), with the sigma bike.json reports;
- crank angle RMSE (deg) of crank.csv vs the truth's right crank from top dead centre;
  cadence RMS and worst |error| (rpm) over every frame, the cadence computed from crank.csv's
  angle column by `monotrack.bike._smooth.cadence_rpm` (what `smooth` writes in crank.csv;
  recomputed so that a folder smoothed before a change of that estimator counts alike);
- the near leg's axial rotations' RMSE (deg): hip rotation (thigh axial), knee internal
  rotation, knee varus-valgus, before / after.

Prints a Markdown table; --json writes every figure.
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

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cyclist_accuracy import ROWS, _made  # noqa: E402  (the same presets and reuse rule)

from monotrack import load_camera, load_model  # noqa: E402
from monotrack.bike._smooth import CrankConfig, cadence_rpm  # noqa: E402
from monotrack.evaluate import evaluate_poses  # noqa: E402
from monotrack.io import read_init, read_pose_csv  # noqa: E402
from monotrack.model import body_lengths  # noqa: E402
from monotrack.synth import SynthConfig, write_sequence  # noqa: E402
from monotrack.track import smooth_tracked, track_video  # noqa: E402

AXIAL = ("hip_rotation_r", "knee_internal_rotation_r", "knee_varus_valgus_r")
PRESETS = ("tights", "big", "small")
CRANK_LENGTH = 0.1725


def _tracked(out: Path, frames: int) -> bool:
    try:
        run = json.loads((out / "track.json").read_text())
    except (OSError, ValueError):
        return False
    return bool(run.get("done")) and run.get("summary", {}).get("frames") == frames \
        and (out / "matches").is_dir()


def run_row(key: str, seconds: float, work: Path, reuse: str, seed: int) -> dict:
    label, kw = ROWS[key]
    kw = {**kw, "seed": seed} if seed else dict(kw)
    frames = int(round(seconds * 60.0))
    cfg = SynthConfig(scene="cyclist", frames=frames, fps=60.0, output="png", **kw)
    seq = work / f"{key}_s{seed}"
    out = work / f"{key}_s{seed}_out"
    t0 = time.perf_counter()
    if not (reuse in ("sequences", "all", "smoothed") and _made(seq, frames, kw)):
        write_sequence(cfg, seq, overwrite=True, progress=False)
    model = load_model(seq / "model")
    if not (reuse in ("all", "smoothed") and _tracked(out, frames)):
        shutil.rmtree(out, ignore_errors=True)
        track_video(seq / "frames", model, load_camera(seq / "camera.json"),
                    read_init(seq / "init.json", model.dof_names), out, fps=cfg.fps,
                    progress=False, store_matches=True)
    t1 = time.perf_counter()
    smoothed = reuse == "smoothed" and (out / "batch_crank" / "bike.json").is_file() \
        and (out / "batch_plain" / "poses.csv").is_file()
    if not smoothed:
        smooth_tracked(out, model, "batch", out=out / "batch_plain", progress=False,
                       landmarks=False)
    t2 = time.perf_counter()
    if not smoothed:
        smooth_tracked(out, model, "batch", out=out / "batch_crank", progress=False,
                       landmarks=False, crank=CrankConfig(crank_length=CRANK_LENGTH))
    t3 = time.perf_counter()
    meta = json.loads((seq / "meta.json").read_text())
    subject = meta["scene"]["subject"]
    true_scale = float(subject.get("scale") or 1.0)
    truth = read_pose_csv(seq / "truth.csv", model.dof_names)
    bike = json.loads((out / "batch_crank" / "bike.json").read_text())
    s = float(bike["scale"])
    types = [d.type for d in model.dofs]
    res = {"row": key, "label": label, "seed": seed, "frames": frames, "true_scale": true_scale,
           "scale": s, "scale_sigma": float(bike["scale_sigma"]),
           "scale_error_pct": 100.0 * (s / true_scale - 1.0),
           "sides": bike["sides"], "seconds": {"synth_track": t1 - t0, "batch": t2 - t1,
                                               "batch_crank": t3 - t2}}
    # the model's right-side segments against the subject's (meta.json; the model's when the
    # subject is the model)
    lengths = {n.removesuffix("_r"): v for n, v in body_lengths(model).items()
               if not n.endswith("_l")}
    true_len = subject.get("subject_lengths_m") or lengths
    for name, folder, scale in (("filter", None, 1.0), ("before", "batch_plain", 1.0),
                                ("after", "batch_crank", s)):
        est = read_pose_csv(out / (folder or "") / "poses.csv", model.dof_names)
        _, i_e, i_t = np.intersect1d(est.frame, truth.frame, return_indices=True)
        dz = 1000.0 * (scale * est.tvec[i_e, 2] - truth.tvec[i_t, 2])
        ev = evaluate_poses(est, truth, types)
        res[name] = {
            "depth_median_abs_mm": float(np.median(np.abs(dz))),
            "depth_rms_mm": float(np.sqrt(np.mean(dz ** 2))),
            "length_worst_pct": float(max(abs(100.0 * (scale * lengths[n] / true_len[n] - 1.0))
                                          for n in true_len)),
            "axial_rmse_deg": {n: ev["dofs"][n]["rmse_deg"] for n in AXIAL},
            "knee_flexion_rmse_deg": ev["dofs"]["knee_flexion_r"]["rmse_deg"],
        }
    crank_est = np.genfromtxt(out / "batch_crank" / "crank.csv", delimiter=",", names=True)
    crank_true = np.genfromtxt(seq / "crank.csv", delimiter=",", names=True)
    f_e = crank_est["frame"].astype(int)
    d_ang = np.radians(crank_est["crank_angle_deg"]) - crank_true["crank_angle"][f_e]
    d_ang = np.degrees(np.angle(np.exp(1j * d_ang)))
    rpm = cadence_rpm(np.radians(crank_est["crank_angle_deg"]), 1.0 / 60.0)
    d_rpm = rpm - crank_true["cadence_rpm"][f_e]
    res["crank_angle_rmse_deg"] = float(np.sqrt(np.mean(d_ang ** 2)))
    res["crank_angle_mean_deg"] = float(np.mean(d_ang))
    res["cadence_rms_rpm"] = float(np.sqrt(np.mean(d_rpm ** 2)))
    res["cadence_worst_rpm"] = float(np.max(np.abs(d_rpm)))
    res["cadence_range_rpm"] = [float(crank_true["cadence_rpm"].min()),
                                float(crank_true["cadence_rpm"].max())]
    return res


def table(rows: list[dict]) -> str:
    head = ["sequence", "scale s (true)", "scale error", "depth median / RMS (mm) before → after",
            "lengths worst (%) before → after", "crank angle RMSE (deg)",
            "cadence RMS / worst (rpm)", "hip rot / knee int rot / var-val RMSE (deg) "
                                         "before → after", "knee flex (deg) before → after"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        b, a = r["before"], r["after"]
        ax = " / ".join(f"{b['axial_rmse_deg'][n]:.2f}→{a['axial_rmse_deg'][n]:.2f}"
                        for n in AXIAL)
        out.append("| " + " | ".join([
            f"{r['label']}, seed {r['seed']}, {r['frames'] / 60:.0f} s",
            f"{r['scale']:.4f} ± {r['scale_sigma']:.4f} ({r['true_scale']:.2f})",
            f"{r['scale_error_pct']:+.2f} %",
            f"{b['depth_median_abs_mm']:.0f} / {b['depth_rms_mm']:.0f} → "
            f"{a['depth_median_abs_mm']:.0f} / {a['depth_rms_mm']:.0f}",
            f"{b['length_worst_pct']:.1f} → {a['length_worst_pct']:.1f}",
            f"{r['crank_angle_rmse_deg']:.2f}",
            f"{r['cadence_rms_rpm']:.2f} / {r['cadence_worst_rpm']:.2f}", ax,
            f"{b['knee_flexion_rmse_deg']:.2f} → {a['knee_flexion_rmse_deg']:.2f}"]) + " |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rows", nargs="*", choices=[[], *PRESETS], default=[],
                    help=f"rows (default {', '.join(PRESETS)})")
    ap.add_argument("--seconds", type=float, default=10.0, help="length of each sequence (10)")
    ap.add_argument("--seed", type=int, default=0, help="the synthesis seed (0)")
    ap.add_argument("--work", help="keep the sequences and tracks here (default: a temporary "
                                   "folder)")
    ap.add_argument("--json", help="write every figure to this file")
    ap.add_argument("--reuse", choices=["no", "sequences", "all", "smoothed"], default="no",
                    help="reuse finished sequences (tracked again), sequences and tracks "
                         "(smoothed again), or everything (evaluated only)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.work) if args.work else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        rows = []
        for k in args.rows or PRESETS:
            rows.append(run_row(k, args.seconds, work, args.reuse, args.seed))
            print(f"{k}: done {rows[-1]['seconds']}", file=sys.stderr)
        print(table(rows))
        if args.json:
            Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
