"""The knocked camera of tests/test_faults.py over seeds, phases and lengths (issue 18).

    python benchmarks/knocked_camera.py --work /tmp/knock [--set watch_view=false]

For each synthetic seed (3, 5, 8; the replayed detector's noise drawn with seed + 100), the
camera is knocked 20 px right / 10 px down from frame 12, 16, 20, 24 or 28 for 1, 2, 5 or 15
frames and then returns (the fault tests' injection and bounds, ``tests/test_faults.py``). A
case passes when no frame is ``tracked`` outside the per-frame bounds and the leg is tracked
again within 10 frames of the view's return. Prints one line per case and the count
(docs/tracker.md, "A knocked camera"). About 10 minutes on one core.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import test_faults as tf  # noqa: E402
from _real import tracker_config  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default="/tmp/knocked_camera")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="a TrackerConfig field (repeatable), e.g. watch_view=false")
    args = ap.parse_args()
    config = tracker_config(args.set)
    passed = total = 0
    for seed in (3, 5, 8):
        clip = tf._make_clip(Path(args.work) / f"seed{seed}", seed, detector_seed=seed + 100)
        truth = clip[3]
        for start in (12, 16, 20, 24, 28):
            for n in (1, 2, 5, 15):
                imgs, ds = tf._inject("shifted", n, start, clip)
                res, _ = tf._run(imgs, ds, clip, config)
                wrong = tf._wrong(res, truth)
                back = start + n
                again = [r.frame for r in res[back:] if r.status == "tracked"]
                inside = sum(r.status == "tracked" for r in res[start:back])
                ok = not wrong and bool(again) and again[0] - back < 10
                passed += ok
                total += 1
                print(f"seed {seed} start {start} n {n}: tracked while knocked {inside}, "
                      f"tracked outside the bounds {len(wrong)} {wrong[:2]}, tracked again "
                      f"{'+' + str(again[0] - back) if again else 'never'}: "
                      f"{'pass' if ok else 'FAIL'}", flush=True)
    print(f"{passed} of {total} cases pass")


if __name__ == "__main__":
    main()
