"""Tracking with a rig of cameras (issue 19, first slice), and the joint batch over all views.

Two front ends (docs/rig.md says which and why), then the same joint batch:

- ``joint`` (the default, :class:`monotrack.track._rig_tracker.RigTracker`): one world-frame
  filter; each view matches around the shared prediction, all views solved in one graph per
  frame, every view's points born at the joint estimate;
- ``views``: every camera's video tracked by the monocular :class:`~monotrack.track.Tracker`
  (its own prediction, matching, statuses, re-initialisation), started from the same first
  pose carried into that camera's frame.

:func:`smooth_rig` then re-solves the sequence jointly and offline from the matches every view
stored (``matches/NNNNN.npz``): per rig frame ``k`` one root pose ``X(k) = world_T_model`` and
one DOF vector ``Q(k)``, each view's texture-point and limb factors (and keypoints, when tracked
with detections) evaluated at ``cam_T_world_i · world_T_model``
(:class:`monotrack.solve._rig.InCamera`), the constant-velocity motion factors and the operator's
prior, solved as one batch with its covariances; the texture points as landmark variables by
default. A view that measured nothing in a frame (occluded, lost, a dropped frame) adds no
factor there; the others go on.

Frames: rig frame ``k`` is camera ``i``'s video frame ``k + frame_offset_i``; all cameras
must share the rig's frame rate (different rates are refused).
"""

from __future__ import annotations

import json
import time as _time
from pathlib import Path

import numpy as np

from monotrack.camera import Camera, Rig
from monotrack.errors import InputError
from monotrack.io import InitialPose
from monotrack.io._outputs import FolderLock, output_dir, write_text
from monotrack.model import ArticulatedModel
from monotrack.track._tracker import TrackerConfig

__all__ = ["smooth_rig", "track_rig", "view_folder_names"]


def view_folder_names(rig: Rig) -> list[str]:
    """The per-view output folders of :func:`track_rig`: ``view<i>_<name>``."""
    return [f"view{i}_{c.name}" for i, c in enumerate(rig.cameras)]


def _rig_fps(rig: Rig, fps: float | None, where) -> float | None:
    """The one frame rate of the rig (given, the rig's, or its cameras'), or None if none says."""
    rates = {float(r) for r in [fps, rig.fps, *(c.fps for c in rig.cameras)] if r is not None}
    if len(rates) > 1:
        raise InputError(f"the cameras' frame rates differ ({sorted(rates)} frames/s): different "
                         "frame rates are not supported yet (docs/rig.md)", where, "fps")
    return rates.pop() if rates else None


def track_rig(videos, rig: Rig, model: ArticulatedModel, init: InitialPose, out: str | Path, *,
              fps: float | None = None, start: int | None = None, end: int | None = None,
              config: TrackerConfig | None = None, progress: bool = True,
              detections: list | None = None, rig_path: str | Path | None = None,
              views_only: bool = False, front_end: str = "joint") -> dict:
    """Track one body seen by a rig of cameras; write the world poses to ``out``.

    Parameters
    ----------
    videos : sequence of str or Path
        One video (or frame folder) per camera, in the rig's order.
    rig : Rig
    model : ArticulatedModel
    init : InitialPose
        The first pose **as camera 0 sees it** (``cam_T_model`` of camera 0, the frame of a
        one-camera ``init.json``; ``init.frame`` in camera 0's numbering).
    out : str or Path
        Output folder: ``view<i>_<name>/`` (each view's monocular run, the files of
        ``monotrack track``), then ``poses.csv``, ``covariance.npy``,
        ``velocity_covariance.npy`` and ``track.json`` of the joint solve (poses in the world
        frame of ``rig.json``).
    fps : float, optional
        Frame rate (default: the rig's, else the videos').
    start, end : int, optional
        First rig frame tracked and the frame after the last (rig numbering: camera 0's minus
        its offset).
    config : TrackerConfig, optional
        The settings of every view's tracker.
    detections : list of DetectionTrack or None, optional
        Per camera, a detector's output on its video (or None).
    rig_path : str or Path, optional
        Recorded in ``track.json``.
    views_only : bool
        Track the views and stop (no joint solve).
    front_end : {"joint", "views"}
        ``joint`` (default): :class:`~monotrack.track._rig_tracker.RigTracker`, every view
        matched around the shared prediction and solved in one graph per frame (no detections
        yet), then the joint batch. ``views``: each view tracked by the monocular tracker
        (detections allowed), then the same joint batch.

    Returns
    -------
    dict
        ``views`` (each view's summary) and ``joint`` (:func:`smooth_rig`'s).

    Raises
    ------
    InputError
        A number of videos other than the rig's cameras (field ``--rig``), a camera size that
        is not its video's, frame rates that differ, and every error of ``monotrack track``.
    """
    from monotrack.track._run import track_video

    videos = [str(v) for v in videos]
    if len(videos) != len(rig):
        raise InputError(f"{len(videos)} videos for a rig of {len(rig)} cameras "
                         f"({', '.join(rig.names)}): give one video per camera, in the rig's "
                         "order", rig_path, "--rig")
    if detections is not None and len(detections) != len(rig):
        raise InputError(f"{len(detections)} detection files for {len(rig)} cameras", None,
                         "--detections")
    fps = _rig_fps(rig, fps, rig_path)
    out = output_dir(out)
    names = view_folder_names(rig)
    off0 = rig[0].frame_offset
    world_T_model = rig[0].world_T_model(init.cam_T_model)
    k0 = (init.frame - off0) if start is None else int(start)
    if front_end not in ("views", "joint"):
        raise InputError(f"expected views or joint, got {front_end!r}", None, "--front-end")
    if front_end == "joint":
        from monotrack.track._rig_tracker import track_rig_joint

        if detections is not None:
            raise InputError("the joint front end takes no detections yet", None,
                             "--detections")
        if fps is None:
            from monotrack.io import open_video

            fps = open_video(videos[0]).fps
        if not fps:
            raise InputError("the frame rate is unknown: give --fps or the rig's fps",
                             rig_path, "fps")
        summaries = track_rig_joint(videos, rig, model, init, out, fps=fps, start=start,
                                    end=end, config=config, progress=progress)
        if views_only:
            return {"views": summaries, "joint": None}
        joint = smooth_rig([out / n for n in names], rig, model, out=out, progress=progress,
                           rig_path=rig_path)
        return {"views": summaries, "joint": joint}
    summaries = []
    for i, (rc, video) in enumerate(zip(rig.cameras, videos)):
        init_i = InitialPose(k0 + rc.frame_offset, rc.cam_T_model(world_T_model),
                             np.asarray(init.dofs, float))
        summaries.append(track_video(
            video, model, rc.camera, init_i, out / names[i], fps=fps,
            start=k0 + rc.frame_offset, end=None if end is None else int(end) + rc.frame_offset,
            mode="filter", config=config, progress=progress, store_matches=True,
            detections=None if detections is None else detections[i]))
    if views_only:
        return {"views": summaries, "joint": None}
    joint = smooth_rig([out / n for n in names], rig, model, out=out, progress=progress,
                       rig_path=rig_path)
    return {"views": summaries, "joint": joint}


def _read_view(folder: Path, model: ArticulatedModel, rc, index: int) -> dict:
    """A view's track.json, filter table and stored matches (rig numbering of frames)."""
    from monotrack.io import read_pose_csv
    from monotrack.track._run import load_frame_keypoints, load_frame_matches

    meta_path = folder / "track.json"
    try:
        meta = json.loads(meta_path.read_text())
    except OSError:
        raise InputError("not a tracked folder (no track.json)", folder) from None
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON ({exc.msg})", meta_path) from None
    if not isinstance(meta, dict) or meta.get("filter_done") is not True:
        raise InputError("the tracking run here has not finished", meta_path, "filter_done")
    if meta.get("model_dofs") != model.dof_names:
        raise InputError(f"tracked with DOFs {meta.get('model_dofs')}, the model has "
                         f"{model.dof_names}", meta_path, "model_dofs")
    camera = Camera(**meta["camera"])
    if camera != rc.camera:
        raise InputError(f"tracked with another camera than the rig's camera {index} "
                         f"({rc.name!r}): {camera.to_dict()}", meta_path, "camera")
    matches_dir = folder / "matches"
    if not matches_dir.is_dir():
        raise InputError("no stored matches (tracked with --no-matches?)", matches_dir)
    filt = read_pose_csv(folder / ("poses.csv" if meta["mode"] == "filter"
                                   else "poses_filter.csv"), model.dof_names)
    status = filt.extra.get("status")
    vcols = [c for c in filt.extra if c.startswith("v_")]
    frames = {}
    for i, f in enumerate(filt.frame):
        f = int(f)
        path = matches_dir / f"{f:05d}.npz"
        pts, edges, tracks = load_frame_matches(path, model)
        kps = load_frame_keypoints(path, model)
        pose = filt.pose(i) if np.all(np.isfinite(filt.tvec[i])) and np.all(
            np.isfinite(filt.rvec[i])) and np.all(np.isfinite(filt.dofs[i])) else None
        frames[f - rc.frame_offset] = {
            "status": str(status[i]) if status is not None else "tracked",
            "points": pts, "edges": edges, "keypoints": kps, "tracks": tracks,
            "view_frame": f, "cam_T_model": pose,
            "velocity": np.array([filt.extra[c][i] for c in vcols], float)
            if len(vcols) == 6 + model.n_dofs else np.zeros(6 + model.n_dofs),
            "world_T_model": None if pose is None else rc.world_T_model(pose),
            "dofs": None if pose is None else np.asarray(filt.dofs[i], float)}
    config = TrackerConfig(**{k: tuple(v) if isinstance(v, list) else v
                              for k, v in meta["config"].items()}).validate()
    return {"meta": meta, "frames": frames, "config": config, "fps": float(meta["fps"])}


#: Which of a view's frames give their stored matches to the joint solve: the frames its own
#: tracker reported ``tracked`` (a frame it measured but did not trust, ``predicted``, is left
#: out: its matches were taken around a pose it doubted).
USE_STATUSES = ("tracked",)


def smooth_rig(tracked, rig: Rig, model: ArticulatedModel, out: str | Path, *,
               progress: bool = True, rig_path: str | Path | None = None,
               use_statuses: tuple = USE_STATUSES, points: bool = True,
               landmarks: bool | None = None) -> dict:
    """Solve one world pose per frame from the stored matches of every view of a rig (batch).

    Parameters
    ----------
    tracked : sequence of str or Path
        Each camera's folder of ``monotrack track`` (with ``track.json`` and ``matches/``), in
        the rig's order.
    rig : Rig
    model : ArticulatedModel
    out : str or Path
        Where ``poses.csv`` (``world_T_model`` of the root: rx, ry, rz, tx, ty, tz in the
        rig's world frame), ``covariance.npy`` (Pose3 local coordinates, model frame: the same
        as a single camera's), ``velocity_covariance.npy`` and ``track.json`` go.
    use_statuses : tuple of str
        The view frames whose matches are used (default :data:`USE_STATUSES`).
    points : bool
        Use the texture points (False: the limbs and keypoints alone).
    landmarks : bool, optional
        The texture points as landmark variables on the surface (each view's points its own
        variables; :mod:`monotrack.track._landmarks`), solved by the Schur-complement LM; not
        with keypoints. False: fixed at the model coordinates each view's filter gave them.
        Default: landmarks when every stored point has its identity and no view has
        keypoints (measured better on every figure of ``benchmarks/multiview.py``: docs/rig.md).

    Returns
    -------
    dict
        Frames, seconds, per-view frames used, the folder written.

    Raises
    ------
    InputError
        A number of folders other than the rig's cameras, a folder not tracked (or not
        finished, or with another model or camera than the rig's), frame rates that differ.
    """
    from monotrack.solve import frame_factors, keypoint_factors
    from monotrack.solve.motion import Q, X
    from monotrack.track._estimator import SequenceEstimator
    from monotrack.track._modalities import keypoint_tilts
    from monotrack.track._run import _Progress, _write_results
    from monotrack.transforms import pose3_from_rvec_tvec

    tracked = [Path(t) for t in tracked]
    if len(tracked) != len(rig):
        raise InputError(f"{len(tracked)} tracked folders for a rig of {len(rig)} cameras "
                         f"({', '.join(rig.names)})", rig_path, "--rig")
    views = [_read_view(t, model, rc, i) for i, (t, rc) in enumerate(zip(tracked, rig.cameras))]
    fps = _rig_fps(rig, None, rig_path)
    for t, v in zip(tracked, views):
        if fps is not None and abs(v["fps"] - fps) > 1e-9 * fps:
            raise InputError(f"tracked at {v['fps']} frames/s, the rig is at {fps}",
                             t / "track.json", "fps")
        fps = v["fps"] if fps is None else fps
    config = views[0]["config"]
    init = views[0]["meta"]["init"]
    prior = config.operator_prior(
        rig[0].world_T_model(pose3_from_rvec_tvec(init["rvec"], init["tvec"])),
        np.asarray(init["dofs"], float))
    accel = config.accel_sigmas(model.n_dofs)
    frames = sorted(set().union(*(v["frames"] for v in views)))
    has_kp = any(fr["keypoints"] for v in views for fr in v["frames"].values())
    has_ids = all(fr["tracks"] is not None for v in views for fr in v["frames"].values()
                  if fr["points"])
    if landmarks is None:
        landmarks = points and has_ids and not has_kp
    if landmarks:
        if has_kp:
            raise InputError("the landmark smoother does not take keypoints yet", tracked[0],
                             "keypoint_name")
        if not has_ids:
            raise InputError("the stored matches have no point identities (point_id)",
                             tracked[0], "point_id")
    est = SequenceEstimator(model.n_dofs, 1.0 / fps, accel, mode="batch", prior=prior)
    dest = output_dir(out, "--out")
    rows, used = {}, [0] * len(views)
    lm_frames: list = []
    info: dict = {}
    guess = (prior.pose, np.asarray(prior.dofs, float))
    bar = _Progress(len(frames), progress)
    t0 = _time.perf_counter()
    with FolderLock(dest, "smooth-rig"):
        try:
            for k in frames:
                # start from the first view that tracked this frame (else any estimate, else
                # the last start)
                cands = [v["frames"][k] for v in views if k in v["frames"]
                         and v["frames"][k]["world_T_model"] is not None]
                best = next((c for c in cands if c["status"] == "tracked"),
                            cands[0] if cands else None)
                if best is not None:
                    guess = (best["world_T_model"], best["dofs"])
                factors, n_pts, n_edges = [], 0, 0
                statuses = []
                for i, (v, rc) in enumerate(zip(views, rig.cameras)):
                    fr = v["frames"].get(k)
                    if fr is None:
                        continue
                    statuses.append(fr["status"])
                    if fr["status"] not in use_statuses:
                        continue
                    cTm = rc.cam_T_model(guess[0])
                    f_i = []
                    pts = fr["points"] if points else []
                    if landmarks:  # the factors are made by _solve_with_landmarks
                        if len(pts) + len(fr["edges"]):
                            used[i] += 1
                            n_pts += len(pts)
                            n_edges += len(fr["edges"])
                            factors.append(None)
                        continue
                    if len(pts) + len(fr["edges"]):
                        f_i += frame_factors(model, rc.camera, pts, fr["edges"], X(k),
                                             Q(k), v["config"].sigma_px, cam_T_model=cTm,
                                             dofs=guess[1], cam_T_world=rc.cam_T_world)
                    if fr["keypoints"]:
                        c = v["config"]
                        tilts = (keypoint_tilts(fr["keypoints"], c.keypoint_tilt_sigma)
                                 if c.keypoint_tilts else [])
                        f_i += keypoint_factors(model, rc.camera, fr["keypoints"], X(k), Q(k),
                                                loss=c.keypoint_loss, tilts=tilts,
                                                cam_T_world=rc.cam_T_world)
                    if f_i:
                        used[i] += 1
                        n_pts += len(pts)
                        n_edges += len(fr["edges"])
                        factors += f_i
                if landmarks:
                    lm_frames.append((k, best, guess))
                else:
                    est.add_frame(k, factors, initial_guess=guess)
                status = ("tracked" if "tracked" in statuses and factors else
                          "lost" if statuses and all(s == "lost" for s in statuses) else
                          "predicted")
                rows[k] = (status, n_pts, n_edges, float("nan"))
                bar.update()
            if landmarks:
                res, info = _solve_with_landmarks(model, rig, views, lm_frames, prior, 1.0 / fps,
                                                  accel, use_statuses)
            else:
                est.finalize()
                res = est.results()
        finally:
            bar.close()
        _write_results(dest, model, res, fps, rows)
        seconds = _time.perf_counter() - t0
        counts = {s: sum(r[0] == s for r in rows.values()) for s in ("tracked", "predicted",
                                                                       "lost")}
        meta = {"format": "monotrack-rig-track/1",
                "frame": "world: poses.csv holds world_T_model of the root part in the world "
                         "frame of rig.json (rx, ry, rz: rotation vector; tx, ty, tz: metres); "
                         "covariance.npy in Pose3 local coordinates (model frame)",
                "architecture": "each view tracked by the monocular tracker (view folders), "
                                "then one batch over all views' stored matches (docs/rig.md)",
                "rig": rig.to_dict(), "rig_path": None if rig_path is None else str(rig_path),
                "views": [str(t) for t in tracked], "use_statuses": list(use_statuses),
                "texture_points": ("landmarks" if landmarks else "fixed") if points else "none",
                **({"landmarks": info} if landmarks else {}),
                "frames_used_per_view": dict(zip(rig.names, used)), "fps": fps,
                "model_dofs": model.dof_names, "status": counts, "seconds": seconds,
                "done": True}
        write_text(dest / "track.json", json.dumps(meta, indent=2) + "\n")
    return {"frames": len(res.frames), "seconds": seconds, "out": str(dest), "status": counts,
            "frames_used_per_view": dict(zip(rig.names, used)), "landmarks": bool(landmarks)}


def _solve_with_landmarks(model, rig, views, lm_frames, prior, dt, accel, use_statuses):
    """The joint batch with each view's texture points as landmark variables (rig frames in
    ``lm_frames``: (k, the view frame the start came from, (world pose, dofs)))."""
    import gtsam

    from monotrack.solve._rig import InCamera
    from monotrack.solve.motion import Q, V, X, frame_keys, motion_factor
    from monotrack.track._estimator import FrameState, SequenceResult, _gaussian_prior_factor
    from monotrack.track._landmarks import (
        LANDMARK_SIGMA,
        L,
        LandmarkFrameError,
        frame_covariances,
        schur_levenberg_marquardt,
        tangent_bases,
    )

    k = model.n_dofs
    dims = [6] + ([k] if k else []) + [6 + k]
    stride = 1 << 36  # landmark ids of view i: i * stride + the view's own id
    lms: dict[int, list] = {}
    for i, v in enumerate(views):
        for fr in v["frames"].values():
            if fr["status"] not in use_statuses or not fr["points"]:
                continue
            ids, born, normals = fr["tracks"]
            for m, j, b, n in zip(fr["points"], ids, born, normals):
                key = i * stride + int(j)
                if key not in lms:
                    lms[key] = [i, model.part_index(m.part), np.asarray(m.point_model, float),
                                np.asarray(n, float), int(b), None]
    # birth pixels: the projection of p0 at the view's own estimate of the birth frame
    for key, lm in lms.items():
        i = lm[0]
        rc = rig[i]
        born = lm[4] - rc.frame_offset
        fr = views[i]["frames"].get(born)
        if fr is None or fr["cam_T_model"] is None:
            continue
        kin = model.kinematics(fr["cam_T_model"], fr["dofs"])
        pix, ok = rc.camera.project(model.points_cam(kin, np.array([lm[1]]), lm[2][None]))
        if bool(ok[0]) and np.all(np.isfinite(pix[0])):
            lm[5] = pix[0]
    births: dict[tuple[int, int], list[int]] = {}
    for key, lm in lms.items():
        if lm[5] is not None:
            births.setdefault((lm[0], lm[4] - rig[lm[0]].frame_offset), []).append(key)
    lm_noise = gtsam.noiseModel.Isotropic.Sigma(2, LANDMARK_SIGMA)
    bases = {key: tangent_bases(lm[3][None])[0] for key, lm in lms.items()}
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    seen: set[int] = set()
    prev = None
    for idx, (f, best, (pose, dofs)) in enumerate(lm_frames):
        keys = frame_keys(f, k)
        vel = best["velocity"] if best is not None else np.zeros(6 + k)
        values.insert(X(f), pose)
        if k:
            values.insert(Q(f), np.asarray(dofs, float))
        values.insert(V(f), np.nan_to_num(np.asarray(vel, float)))
        if prev is None:
            graph.push_back(_gaussian_prior_factor(keys, dims, prior))
        else:
            graph.push_back(motion_factor(prev, f, k, (f - prev) * dt, accel))
        prev = f
        for i, (v, rc) in enumerate(zip(views, rig.cameras)):
            fr = v["frames"].get(f)
            obs, pix, parts, p0, B = [], [], [], [], []
            edges = []
            if fr is not None and fr["status"] in use_statuses:
                edges = fr["edges"]
                if fr["points"]:
                    for m, j in zip(fr["points"], fr["tracks"][0]):
                        obs.append(i * stride + int(j))
                        pix.append(np.asarray(m.pixel, float))
            for key in births.get((i, f), []):
                obs.append(key)
                pix.append(lms[key][5])
            if not obs and not edges:
                continue
            for key in obs:
                if key not in seen:
                    seen.add(key)
                    values.insert(L(key), np.zeros(2))
                    graph.push_back(gtsam.PriorFactorVector(L(key), np.zeros(2), lm_noise))
                parts.append(lms[key][1])
                p0.append(lms[key][2])
                B.append(bases[key])
            err = LandmarkFrameError(model, rc.camera, np.array(parts, int),
                                     np.array(p0, float).reshape(-1, 3),
                                     np.array(B, float).reshape(-1, 3, 2),
                                     np.array(pix, float).reshape(-1, 2), list(edges),
                                     v["config"].sigma_px, rc.cam_T_model(pose),
                                     np.asarray(dofs, float))
            fkeys = [X(f)] + ([Q(f)] if k else []) + [L(key) for key in obs]
            graph.push_back(gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(err.n_rows),
                                               gtsam.KeyVector(fkeys),
                                               InCamera(err, rc.cam_T_world_pose, X(f))))
    fl = [f for f, _, _ in lm_frames]
    lm_keys = [L(key) for key in sorted(seen)]
    result, info = schur_levenberg_marquardt(graph, values, fl, k, lm_keys)
    covs = frame_covariances(graph, result, fl, k, lm_keys)
    states = [FrameState(result.atPose3(X(f)), np.asarray(result.atVector(Q(f)), float)
                         if k else np.zeros(0), np.asarray(result.atVector(V(f)), float), c)
              for f, c in zip(fl, covs)]
    m = len(fl)
    res = SequenceResult(
        frames=np.asarray(fl, dtype=int), poses=[s_.pose for s_ in states],
        dofs=np.array([s_.dofs for s_ in states]).reshape(m, k),
        velocities=np.array([s_.velocity for s_ in states]).reshape(m, 6 + k),
        covariances=np.array([s_.covariance for s_ in states]).reshape(m, 12 + 2 * k,
                                                                          12 + 2 * k),
        status=["measured"] * m, mode="batch")
    return res, {"n_landmarks": len(seen), **{a: b for a, b in info.items()}}
