"""The knocked camera of tests/test_faults.py over seeds, phases and lengths (issue 18).

    python benchmarks/knocked_camera.py --work /tmp/knock [--set watch_view=false]
        [--no-detector] [--size PX ...] [--seed S ...] [--start F ...] [--length N ...]

For each synthetic seed (default 3, 5, 8; the replayed detector's noise drawn with seed + 100),
the camera is knocked 20 px right / 10 px down (``--size``: knocks of that many pixels in the
same 2:1 direction) from frame 12, 16, 20, 24 or 28 for 1, 2, 5 or 15 frames and then returns
(the fault tests' injection and bounds, ``tests/test_faults.py``). ``--no-detector`` tracks
without any detection (only the parts' view watch runs). A case passes when no frame is
``tracked`` outside the per-frame bounds and the leg is tracked again within 10 frames of the
view's return. Prints one line per case and the count (docs/tracker.md, "A knocked camera").
About 10 minutes for the 60 default cases on one core.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import test_faults as tf  # noqa: E402
from _real import tracker_config  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default="/tmp/knocked_camera")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="a TrackerConfig field (repeatable), e.g. watch_view=false")
    ap.add_argument("--no-detector", action="store_true",
                    help="track without detections (the tracker's own matches alone)")
    ap.add_argument("--size", action="append", type=float, default=[], metavar="PX",
                    help="knock size in pixels, 2:1 right / down (repeatable; default 22.4: "
                         "20 px right, 10 px down)")
    ap.add_argument("--seed", action="append", type=int, default=[])
    ap.add_argument("--start", action="append", type=int, default=[])
    ap.add_argument("--length", action="append", type=int, default=[])
    args = ap.parse_args()
    config = tracker_config(args.set)
    direction = np.array([2.0, 1.0]) / np.sqrt(5.0)
    shifts = [tuple(s * direction) for s in args.size] or [(20.0, 10.0)]
    passed = total = 0
    for seed in args.seed or (3, 5, 8):
        clip = tf._make_clip(Path(args.work) / f"seed{seed}", seed, detector_seed=seed + 100)
        truth = clip[3]
        for shift in shifts:
            for start in args.start or (12, 16, 20, 24, 28):
                for n in args.length or (1, 2, 5, 15):
                    imgs, ds = tf._inject("shifted", n, start, clip, shift)
                    res, _ = tf._run(imgs, ds, clip, config, detector=not args.no_detector)
                    wrong = tf._wrong(res, truth)
                    back = start + n
                    again = [r.frame for r in res[back:] if r.status == "tracked"]
                    inside = sum(r.status == "tracked" for r in res[start:back])
                    ok = not wrong and bool(again) and again[0] - back < 10
                    passed += ok
                    total += 1
                    print(f"seed {seed} knock ({shift[0]:.1f}, {shift[1]:.1f}) px start {start} "
                          f"n {n}: tracked while knocked {inside}, tracked outside the bounds "
                          f"{len(wrong)} {wrong[:2]}, tracked again "
                          f"{'+' + str(again[0] - back) if again else 'never'}: "
                          f"{'pass' if ok else 'FAIL'}", flush=True)
    print(f"{passed} of {total} cases pass")


if __name__ == "__main__":
    main()
