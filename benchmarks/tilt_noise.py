"""How well a detector's 3D keypoints give the leg segments' tilts: MediaPipe against two views.

    python benchmarks/tilt_noise.py --work /tmp/p2s

The tilt of a segment (hip->knee, knee->ankle) is ``d_z / |d|`` in a camera's frame
(:class:`monotrack.solve.SegmentTilt`). On the Pose2Sim demo, both legs are triangulated from
cam01 + cam02 (``benchmarks/real_pose2sim.py``'s reference, its cached detections in
``--work``) and moved into each view's camera frame; MediaPipe's world landmarks of the same
leg in that view (the leg matched by its image position) give the detector's tilt. Printed per
view and over all: the bias and RMS of the detector's tilt, for three conventions of what its
z axis is (the optical axis, the viewing ray of each segment's midpoint, the ray to the hips),
and per segment (thigh, shank) with the optical axis. The tracker's ``keypoint_tilt_sigma``
is read against these figures (docs/tracker.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import real_pose2sim as rp  # noqa: E402
from monotrack.clips import clip_dir  # noqa: E402

OFFSETS = {"cam01": 0.0, "cam02": 1.1}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--work", default="/tmp/monotrack_pose2sim")
    args = ap.parse_args(argv)
    work = Path(args.work)
    root = clip_dir("pose2sim")
    cams = rp.cameras(root)
    tracks = {c: rp.detections(root, c, work) for c in ("cam01", "cam02", "cam04")}
    off = dict(OFFSETS, cam04=rp.estimate_offset(cams, tracks, "cam04", range(10, 90))[0])
    names = list(tracks["cam04"].names)
    J = {s: [names.index(f"{s}_{j}") for j in rp.JOINTS] for s in ("right", "left")}
    total = {k: [] for k in ("axis", "ray_mid", "ray_hips")}
    per_segment = {"thigh": [], "shank": []}
    for cam in ("cam01", "cam02", "cam04"):
        c, T = cams[cam]
        tr = tracks[cam]
        rows = {k: [] for k in total}
        for f01 in range(10, 90):
            X = rp.two_view_legs(cams, tracks, f01)
            fc = int(round(f01 + off[cam]))
            if X is None or not 0 <= fc < len(tr) or tr.world is None:
                continue
            i = tr.position(fc)
            W, px = tr.world[i], tr.pixels[i]
            if np.isnan(W).any():
                continue
            Xc = X @ T[:3, :3].T + T[:3, 3]
            p = c.project(Xc)[0]
            hips = (Xc[0] + Xc[3]) / 2
            for leg in (slice(0, 3), slice(3, 6)):
                dist = {s: np.linalg.norm(p[leg] - px[J[s]], axis=1).mean() for s in J}
                side = min(dist, key=dist.get)
                if dist[side] > 40:
                    continue
                P, Wl = Xc[leg], W[J[side]]
                for (a, b), seg in (((0, 1), "thigh"), ((1, 2), "shank")):
                    u = (P[b] - P[a]) / np.linalg.norm(P[b] - P[a])
                    wd = Wl[b] - Wl[a]
                    t_det = wd[2] / np.linalg.norm(wd)
                    m = (P[a] + P[b]) / 2
                    rows["axis"].append(t_det - u[2])
                    rows["ray_mid"].append(t_det - u @ (m / np.linalg.norm(m)))
                    rows["ray_hips"].append(t_det - u @ (hips / np.linalg.norm(hips)))
                    per_segment[seg].append(t_det - u[2])
        for k, e in rows.items():
            e = np.array(e)
            print(f"{cam} ({off[cam]:+.1f} frames) {k:9s} n {len(e):4d}  bias {e.mean():+.3f}  "
                  f"RMS {np.sqrt(np.mean(e ** 2)):.3f}")
            total[k] += list(e)
    for k, e in total.items():
        e = np.array(e)
        print(f"all views         {k:9s} n {len(e):4d}  bias {e.mean():+.3f}  "
              f"RMS {np.sqrt(np.mean(e ** 2)):.3f}")
    for seg, e in per_segment.items():
        e = np.array(e)
        print(f"all views, {seg} (optical axis): bias {e.mean():+.3f}  RMS "
              f"{np.sqrt(np.mean(e ** 2)):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
