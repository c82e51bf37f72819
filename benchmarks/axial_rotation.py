"""What a side view's limbs and texture points say about the rotations about the segments' axes.

The experiments behind docs/motion.md ("What the data can say about those rotations") and
docs/tracker.md ("Limb outline correction"), on a `monotrack synth` sequence SEQ (its video, model,
camera and truth):

    python benchmarks/axial_rotation.py residuals SEQ [--step 10]
        Limbs registered at the true pose, with and without the outline correction: median signed
        distance (px, + = the chord's ends inside the line, on the body side) of each part's
        chord ends from their image line, at the truth.
    python benchmarks/axial_rotation.py slope SEQ --dof thigh-axis|ir|vv [--step 10] [--correction]
        Limbs registered at the truth turned by delta = -2, -1, 0, 1, 2 degrees in one direction
        (about the thigh's long axis, or a knee DOF); a limbs-only Cauchy localisation started at
        the truth; mean estimate - truth of that direction (and the slope of a line through them).
    python benchmarks/axial_rotation.py points SEQ TRACKED [--step 5]
        Per frame, at the truth: a points-only fit of the stored point matches of TRACKED (a
        folder `monotrack track` wrote on SEQ) with every landmark put where the truth's ray
        through its birth pixel meets the mesh, and a limbs-only fit of the stored limbs; mean
        and standard deviation of the mean of the errors (deg, mm).
    python benchmarks/axial_rotation.py true-init SEQ OUT
        Tracks SEQ from its true first pose (the operator's error removed) into OUT and prints
        the mean error about the thigh's axis and of the knee's internal rotation and
        varus-valgus over frame ranges.

Angles are estimate minus truth, in degrees; the thigh's axis is the root frame's z axis.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import gtsam
import numpy as np

from monotrack import load_camera, load_model
from monotrack.features import segment_normals
from monotrack.io import open_video, read_init, read_pose_csv
from monotrack.solve import PointMatch, localize
from monotrack.track import Tracker, TrackerConfig, track_video
from monotrack.track._run import load_frame_matches

LABELS = ["rx", "ry", "thigh-axis", "tx", "ty", "tz"]
SCALE = np.array([57.29578] * 3 + [1000.0] * 3)


def _sequence(seq: Path):
    model = load_model(seq / "model")
    camera = load_camera(seq / "camera.json")
    truth = read_pose_csv(seq / "truth.csv", model.dof_names)
    meta = json.loads((seq / "meta.json").read_text())
    return model, camera, truth, open_video(seq / meta["frames_file"])


def _error(model, cam_T_model, dofs, truth, f) -> np.ndarray:
    """(6 + k,) estimate - truth: root (deg, deg, deg, mm, mm, mm) in the root frame, DOFs deg."""
    e = -cam_T_model.localCoordinates(truth.pose(f))
    return np.concatenate([e * SCALE, np.degrees(np.asarray(dofs) - truth.dofs[f])])


def _endpoint_offsets(model, camera, matches, cam_T_model, dofs) -> dict[str, list]:
    kin = model.kinematics(cam_T_model, dofs)
    if not matches:
        return {}
    parts = np.repeat([model.part_index(e.part) for e in matches], 2)
    ends = np.array([p for e in matches for p in (e.end_model_a, e.end_model_b)])
    px = camera.project(model.points_cam(kin, parts, ends))[0].reshape(-1, 2, 2)
    a = np.array([e.pixel_a for e in matches])
    n = segment_normals(a, np.array([e.pixel_b for e in matches]))
    dist = np.einsum("sek,sk->se", px - a[:, None], n)                # (S, 2)
    out: dict[str, list] = {}
    for e, d in zip(matches, dist):
        out.setdefault(e.part, []).extend(d)
    return out


def residuals(a) -> None:
    model, camera, truth, video = _sequence(a.seq)
    offs = {False: {}, True: {}}
    trackers = {c: Tracker(model, camera, 60.0, TrackerConfig(limb_outline_correction=c))
                for c in offs}
    for f, img in video.frames():
        if f % a.step:
            continue
        for c, tr in trackers.items():
            tr.rng = np.random.default_rng(f)
            m = tr.limb_matches(img, truth.pose(f), truth.dofs[f])
            for part, v in _endpoint_offsets(model, camera, m, truth.pose(f),
                                             truth.dofs[f]).items():
                offs[c].setdefault(part, []).extend(v)
    for c in offs:
        print(f"limb_outline_correction={c}: " + "  ".join(
            f"{p} median {np.median(v):+.4f} px (n {len(v)})" for p, v in offs[c].items()))


def slope(a) -> None:
    model, camera, truth, video = _sequence(a.seq)
    tr = Tracker(model, camera, 60.0, TrackerConfig(limb_outline_correction=a.correction))
    idx = {"thigh-axis": 2, "ir": 6 + model.dof_names.index("knee_internal_rotation"),
           "vv": 6 + model.dof_names.index("knee_varus_valgus")}[a.dof]
    deltas = [-2.0, -1.0, 0.0, 1.0, 2.0]
    est: dict[float, list] = {d: [] for d in deltas}
    for f, img in video.frames():
        if f % a.step:
            continue
        X, q = truth.pose(f), truth.dofs[f]
        for dl in deltas:
            Xp, qp = X, np.array(q, float)
            if idx == 2:
                Xp = X.compose(gtsam.Pose3(gtsam.Rot3.Rz(np.radians(dl)), np.zeros(3)))
            else:
                qp[idx - 6] += np.radians(dl)
            tr.rng = np.random.default_rng(f)
            edges = tr.limb_matches(img, Xp, qp)
            loc = localize(model, camera, edge_matches=edges, cam_T_model0=X, dofs0=q,
                           sigma_px=tr.config.sigma_px, robust="cauchy")
            est[dl].append(_error(model, loc.cam_T_model, loc.dofs, truth, f)[idx])
    means = [float(np.mean(est[d])) for d in deltas]
    for d, m in zip(deltas, means):
        print(f"{a.dof} registered at the truth {d:+.1f} deg: limbs-only estimate - truth "
              f"{m:+.2f} +- {np.std(est[d]) / np.sqrt(len(est[d])):.2f} deg "
              f"({len(est[d])} frames)")
    print(f"slope {np.polyfit(deltas, means, 1)[0]:.2f} (limb_outline_correction="
          f"{a.correction})")


def _ray_hit(tris: np.ndarray, origin: np.ndarray, direction: np.ndarray) -> float | None:
    """Nearest positive ray parameter of a ray against triangles (T, 3, 3) (Moller-Trumbore)."""
    v0, e1, e2 = tris[:, 0], tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    pv = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, pv)
    ok = np.abs(det) > 1e-15
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tv = origin - v0
    u = np.einsum("ij,ij->i", tv, pv) * inv
    qv = np.cross(tv, e1)
    v = (qv @ direction) * inv
    t = np.einsum("ij,ij->i", e2, qv) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
    return float(t[hit].min()) if hit.any() else None


def points(a) -> None:
    model, camera, truth, _ = _sequence(a.seq)
    meta = json.loads((a.tracked / "track.json").read_text())
    filt = read_pose_csv(a.tracked / "poses.csv", model.dof_names)
    names = model.part_names
    tris = [np.asarray(model.parts[n].mesh.triangles) for n in names]
    stored, births = {}, {}
    for f in (int(x) for x in filt.frame):
        pts, edges, tracks = load_frame_matches(a.tracked / "matches" / f"{f:05d}.npz", model)
        if tracks is None:
            raise SystemExit(f"{a.tracked}: matches without point identities (track again)")
        stored[f] = (pts, edges, tracks)
        for pm, j, b in zip(pts, tracks[0], tracks[1]):
            births.setdefault(int(j), (int(b), names.index(pm.part), pm.point_model))
    row_of = {int(f): i for i, f in enumerate(filt.frame)}
    true_p = {}
    for j, (b, i, p0) in births.items():  # the truth's ray through the birth pixel
        kf = model.kinematics(filt.pose(row_of[b]), filt.dofs[row_of[b]])
        px, ok = camera.project(model.points_cam(kf, np.array([i]), p0[None]))
        if not ok[0]:
            continue
        ray = camera.rays_from_pixels(px)[0]
        Gt = model.kinematics(truth.pose(b), truth.dofs[b]).cam_T_parts[i]
        origin, direction = -Gt[:3, :3].T @ Gt[:3, 3], Gt[:3, :3].T @ ray
        t = _ray_hit(tris[i], origin, direction)
        if t is not None:
            true_p[j] = origin + t * direction
    print(f"{len(births)} landmarks, {len(true_p)} placed on the true surface")
    errs = {"points only (landmarks at the truth)": [], "stored limbs only": []}
    sigma = float(meta["config"]["sigma_px"])
    for f in sorted(stored)[::a.step]:
        pts, edges, tracks = stored[f]
        P = [PointMatch(pm.part, true_p[int(j)], pm.pixel)
             for pm, j in zip(pts, tracks[0]) if int(j) in true_p]
        X, q = truth.pose(f), truth.dofs[f]
        for key, kw in (("points only (landmarks at the truth)", {"point_matches": P}),
                        ("stored limbs only", {"edge_matches": edges})):
            try:
                loc = localize(model, camera, cam_T_model0=X, dofs0=q, sigma_px=sigma,
                               robust="cauchy", **kw)
            except Exception:  # too few matches in this frame
                continue
            errs[key].append(_error(model, loc.cam_T_model, loc.dofs, truth, f))
    labels = LABELS + model.dof_names
    for key, E in errs.items():
        E = np.array(E)
        print(f"{key}, {len(E)} frames: mean +- sd of the mean (sd per frame)")
        print("   " + "  ".join(f"{lab} {m:+.3f} +- {s / np.sqrt(len(E)):.3f} ({s:.3f})"
                                for lab, m, s in zip(labels, E.mean(0), E.std(0))))


def true_init(a) -> None:
    model, camera, truth, _ = _sequence(a.seq)
    meta = json.loads((a.seq / "meta.json").read_text())
    init = read_init(a.seq / "init.json", model.dof_names)
    f0 = int(init.frame)
    init = dataclasses.replace(init, cam_T_model=truth.pose(f0), dofs=np.array(truth.dofs[f0]))
    track_video(a.seq / meta["frames_file"], model, camera, init, a.out, fps=60.0,
                progress=False, store_matches=False)
    est = read_pose_csv(a.out / "poses.csv", model.dof_names)
    E = np.array([_error(model, est.pose(k), est.dofs[k], truth, int(f))
                  for k, f in enumerate(est.frame)])
    cols = [2, 6 + model.dof_names.index("knee_internal_rotation"),
            6 + model.dof_names.index("knee_varus_valgus")]
    n = len(E)
    for lo, hi in [(0, 10)] + [(s, min(s + 100, n)) for s in range(100, n, 100)]:
        print(f"frames {lo}-{hi - 1}: thigh axis {E[lo:hi, cols[0]].mean():+.2f}  "
              f"internal rotation {E[lo:hi, cols[1]].mean():+.2f}  "
              f"varus-valgus {E[lo:hi, cols[2]].mean():+.2f} deg")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("residuals")
    p.add_argument("seq", type=Path)
    p.add_argument("--step", type=int, default=10)
    p.set_defaults(func=residuals)
    p = sub.add_parser("slope")
    p.add_argument("seq", type=Path)
    p.add_argument("--dof", choices=["thigh-axis", "ir", "vv"], default="thigh-axis")
    p.add_argument("--step", type=int, default=10)
    p.add_argument("--correction", action="store_true")
    p.set_defaults(func=slope)
    p = sub.add_parser("points")
    p.add_argument("seq", type=Path)
    p.add_argument("tracked", type=Path)
    p.add_argument("--step", type=int, default=5)
    p.set_defaults(func=points)
    p = sub.add_parser("true-init")
    p.add_argument("seq", type=Path)
    p.add_argument("out", type=Path)
    p.set_defaults(func=true_init)
    a = ap.parse_args()
    a.func(a)


if __name__ == "__main__":
    main()
