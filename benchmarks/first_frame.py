"""First-frame registration (limbs under the operator prior) against the number of limb passes.

    python benchmarks/first_frame.py --work /tmp/first_frame --passes 1 2 3 8   # seeds 0-7

For each seed, frame 0 of the `monotrack synth` sequence (FFV1; the frame is the same whatever
the sequence length, so one frame is written) is registered by `Tracker.initialize` from the
true pose and from the operator's pose (init.json), with `TrackerConfig(init_iterations=n)`.
Prints each run's error about the thigh's long axis and of the three knee DOFs (degrees,
estimate minus truth), then their RMS over the seeds per start and number of passes. Of 1, 2, 3
and 8 passes, the default 8 is the best from the operator's pose on knee flexion and internal
rotation; the RMS error about the thigh's axis barely changes with it, though single seeds move
(docs/tracker.md, "The first frame").
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main() -> None:
    from monotrack import load_camera, load_model
    from monotrack.io import open_video, read_init, read_pose_csv
    from monotrack.synth import SynthConfig, write_sequence
    from monotrack.track import Tracker, TrackerConfig

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, default=Path("/tmp/monotrack_first_frame"))
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(8)))
    ap.add_argument("--passes", type=int, nargs="+", default=[1, 2, 3, 8])
    a = ap.parse_args()
    rows = []
    for seed in a.seeds:
        seq = a.work / f"seq{seed}"
        if not (seq / "truth.csv").exists():
            write_sequence(SynthConfig(frames=1, fps=60.0, seed=seed, output="ffv1"), seq,
                           overwrite=True)
        model = load_model(seq / "model")
        camera = load_camera(seq / "camera.json")
        truth = read_pose_csv(seq / "truth.csv", model.dof_names)
        init = read_init(seq / "init.json", model.dof_names)
        image = next(im for f, im in open_video(seq / "video.avi").frames() if f == 0)
        for start, (X0, q0) in (("truth", (truth.pose(0), truth.dofs[0])),
                                ("operator", (init.cam_T_model, init.dofs))):
            for n in a.passes:
                tracker = Tracker(model, camera, 60.0, TrackerConfig(init_iterations=n))
                st = tracker.initialize(0, image, X0, q0).state
                e = np.degrees([-st.pose.localCoordinates(truth.pose(0))[2],
                                *(st.dofs - truth.dofs[0])])
                rows.append((seed, start, n, e))
                print(f"seed {seed} from the {start:8s} passes {n}: thigh axis {e[0]:+.2f}  "
                      + "  ".join(f"{name} {v:+.2f}" for name, v in zip(model.dof_names, e[1:])),
                      flush=True)
    print(f"RMS over seeds {a.seeds} (degrees)")
    for start in ("truth", "operator"):
        for n in a.passes:
            E = np.array([e for _, s, m, e in rows if s == start and m == n])
            rms = np.sqrt((E ** 2).mean(axis=0))
            print(f"from the {start:8s} passes {n}: thigh axis {rms[0]:.2f}  "
                  + "  ".join(f"{name} {v:.2f}" for name, v in zip(model.dof_names, rms[1:])))


if __name__ == "__main__":
    main()
