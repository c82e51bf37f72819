"""Tracking a video end to end: reading, the tracker, and everything written to OUT.

``OUT/`` holds

- ``poses.csv``: the truth.csv columns (``frame,time,rx..tz,<dofs>``) then ``status``
  (tracked | predicted | lost), ``n_points``, ``n_limbs`` (matches used), ``rms_px`` (RMS image
  residual of those matches), then the velocities ``v_wx, v_wy, v_wz`` (root angular velocity,
  rad/s, model frame), ``v_vx, v_vy, v_vz`` (root linear velocity, m/s, model frame: the Pose3
  local coordinates' rates) and ``v_<dof>`` (DOF rates). In filter mode each row is written and
  flushed as soon as its frame is done; in fixed-lag / batch mode the filtered rows stream to
  ``poses_filter.csv`` and ``poses.csv`` is written when the smoother is done.
- ``covariance.npy``: frames × (6+k) × (6+k), the pose covariances in the coordinates of
  :func:`monotrack.localize` (Pose3 local coordinates, rotation first, then the DOFs);
  ``velocity_covariance.npy``: frames × (6+k) × (6+k) for the velocities.
- ``matches/NNNNN.npz``: each frame's matches, so that ``monotrack smooth`` re-solves the sequence
  without matching again.
- ``tracking.log``: settings, per-frame counts and timings, warnings.
- the overlay video when asked.
"""

from __future__ import annotations

import json
import os
import sys
import time as _time
from dataclasses import asdict
from pathlib import Path

import cv2
import numpy as np

from monotrack.camera import Camera
from monotrack.errors import InputError
from monotrack.io import open_video
from monotrack.io._outputs import (
    FolderLock,
    output_dir,
    output_file,
    save_npy,
    write_text,
)
from monotrack.model import ArticulatedModel
from monotrack.solve import EdgeMatch, PointMatch
from monotrack.track._tracker import FrameResult, Tracker, TrackerConfig
from monotrack.transforms import rvec_tvec_from_pose3

__all__ = ["draw_overlay", "load_matches", "pose_header", "pose_row", "save_matches",
           "smooth_tracked", "track_video"]


def pose_header(model: ArticulatedModel) -> list[str]:
    """Column names of ``poses.csv``."""
    return (["frame", "time", "rx", "ry", "rz", "tx", "ty", "tz", *model.dof_names, "status",
             "n_points", "n_limbs", "rms_px", "v_wx", "v_wy", "v_wz", "v_vx", "v_vy", "v_vz"]
            + [f"v_{n}" for n in model.dof_names])


def pose_row(frame: int, time: float, pose, dofs, velocity, status: str, n_points: int,
             n_limbs: int, rms_px: float) -> list[str]:
    """One ``poses.csv`` row; a ``lost`` frame's pose, DOFs and velocities are NaN (the
    tracker has no estimate of it, only an extrapolation, which is not written)."""
    rvec, tvec = rvec_tvec_from_pose3(pose)
    if status == "lost":
        rvec, tvec = np.full(3, np.nan), np.full(3, np.nan)
        dofs, velocity = np.full(len(dofs), np.nan), np.full(len(velocity), np.nan)
    f = "%.9g"
    return ([str(int(frame)), f % time] + [f % v for v in rvec] + [f % v for v in tvec]
            + [f % v for v in dofs] + [status, str(int(n_points)), str(int(n_limbs)),
                                       "nan" if not np.isfinite(rms_px) else "%.4f" % rms_px]
            + [f % v for v in velocity])


def save_matches(path: Path, model: ArticulatedModel, points: list[PointMatch],
                 edges: list[EdgeMatch], point_tracks: list | None = None,
                 keypoints: list | None = None) -> None:
    """One frame's matches as an ``.npz`` (part indices, model points, pixels).

    Limbs with their own sigma (registered on a person mask: ``EdgeMatch.sigma_px``) add
    ``edge_sigma`` (pixels, NaN where the run's ``sigma_px`` applies).

    With ``point_tracks`` (one ``(id, born, normal_model)`` per point match, as in
    :attr:`FrameResult.point_tracks`) also ``point_id``, ``point_born`` and ``point_normal``: which
    texture point each match is, the frame it was taken in and its surface normal (for the
    landmark smoother). With ``keypoints`` (:class:`monotrack.solve.KeypointMatch`) also
    ``keypoint_name``, ``keypoint_part``, ``keypoint_model``, ``keypoint_pixel`` and
    ``keypoint_sigma`` (pixels), and ``keypoint_world`` (metres, NaN rows for none) when any has
    the detector's 3D estimate.
    """
    extra = {}
    if any(m.sigma_px is not None for m in edges):
        extra["edge_sigma"] = np.array([np.nan if m.sigma_px is None else m.sigma_px
                                        for m in edges], float)
    if keypoints:
        extra.update(keypoint_name=np.array([m.name for m in keypoints], dtype=str),
                     keypoint_part=np.array([model.part_index(m.part) for m in keypoints],
                                            dtype=np.int16),
                     keypoint_model=np.array([m.point_model for m in keypoints], float),
                     keypoint_pixel=np.array([m.pixel for m in keypoints], float),
                     keypoint_sigma=np.array([m.sigma_px for m in keypoints], float))
        if any(m.world is not None for m in keypoints):
            extra["keypoint_world"] = np.array([np.full(3, np.nan) if m.world is None
                                                else m.world for m in keypoints], float)
    if point_tracks is not None:
        if len(point_tracks) != len(points):
            raise ValueError(f"{len(point_tracks)} point tracks for {len(points)} point matches")
        extra.update(point_id=np.array([t[0] for t in point_tracks], dtype=np.int64),
                     point_born=np.array([t[1] for t in point_tracks], dtype=np.int64),
                     point_normal=np.array([t[2] for t in point_tracks], float).reshape(-1, 3))
    np.savez(path, **extra,
             point_part=np.array([model.part_index(m.part) for m in points], dtype=np.int16),
             point_model=np.array([m.point_model for m in points]).reshape(-1, 3),
             point_pixel=np.array([m.pixel for m in points]).reshape(-1, 2),
             edge_part=np.array([model.part_index(m.part) for m in edges], dtype=np.int16),
             edge_model=np.array([[m.end_model_a, m.end_model_b] for m in edges]).reshape(-1, 2, 3),
             edge_pixel=np.array([[m.pixel_a, m.pixel_b] for m in edges]).reshape(-1, 2, 2))


def _floats(a, path, field: str) -> np.ndarray:
    """A stored array as float64, or InputError naming the file and field."""
    try:
        return np.asarray(a, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"expected numbers, got {np.asarray(a).dtype}", path, field) from None


def load_frame_keypoints(path: Path, model: ArticulatedModel) -> list:
    """The keypoint matches :func:`save_matches` stored (empty when there are none)."""
    from monotrack.solve import KeypointMatch

    try:
        d = np.load(path)
        if "keypoint_name" not in d:
            return []
        names = model.part_names
        n_kp = len(d["keypoint_name"])
        world = (_floats(d["keypoint_world"], path, "keypoint_world")
                 if "keypoint_world" in d.files else np.full((n_kp, 3), np.nan))
        if world.shape != (n_kp, 3):
            raise InputError(f"expected shape ({n_kp}, 3), got {world.shape}", path,
                             "keypoint_world")
        if np.isinf(world).any():
            raise InputError("expected finite values or NaN, got an infinite one", path,
                             "keypoint_world")
        out = [KeypointMatch(str(n), names[int(p)], np.asarray(m, float), np.asarray(px, float),
                             float(sg), w if np.isfinite(w).all() else None)
               for n, p, m, px, sg, w in zip(d["keypoint_name"], d["keypoint_part"],
                                             d["keypoint_model"], d["keypoint_pixel"],
                                             d["keypoint_sigma"], world)]
    except InputError:
        raise
    except (OSError, KeyError, ValueError, IndexError, TypeError) as exc:
        raise InputError(f"cannot read stored keypoints ({exc})", path) from None
    return out


def load_matches(path: Path, model: ArticulatedModel) -> tuple[list[PointMatch], list[EdgeMatch]]:
    """Read what :func:`save_matches` wrote."""
    pts, edges, _ = load_frame_matches(path, model)
    return pts, edges


def load_frame_matches(path: Path, model: ArticulatedModel
                       ) -> tuple[list[PointMatch], list[EdgeMatch],
                                  tuple[np.ndarray, np.ndarray, np.ndarray] | None]:
    """:func:`load_matches` plus the point tracks ``(point_id (n,), point_born (n,),
    point_normal (n, 3))``, or None when the file has none (written before they were stored, or
    by another tool); one read of the file."""
    try:
        d = np.load(path)
        names = model.part_names
        pts = [PointMatch(names[p], m, px) for p, m, px in
               zip(d["point_part"], d["point_model"], d["point_pixel"])]
        es = (_floats(d["edge_sigma"], path, "edge_sigma") if "edge_sigma" in d.files
              else np.full(len(d["edge_part"]), np.nan))
        if es.shape != (len(d["edge_part"]),):
            raise InputError(f"expected one sigma per limb ({len(d['edge_part'])}), got shape "
                             f"{es.shape}", path, "edge_sigma")
        bad = ~np.isnan(es) & ~(np.isfinite(es) & (es > 0))
        if bad.any():
            raise InputError(f"expected positive finite sigmas (pixels) or NaN, got "
                             f"{es[bad][0]!r}", path, "edge_sigma")
        edges = [EdgeMatch(names[p], m[0], m[1], px[0], px[1],
                           None if not np.isfinite(s) else float(s)) for p, m, px, s in
                 zip(d["edge_part"], d["edge_model"], d["edge_pixel"], es)]
        tracks = None
        if "point_id" in d:
            tracks = (np.asarray(d["point_id"], np.int64), np.asarray(d["point_born"], np.int64),
                      np.asarray(d["point_normal"], float))
    except InputError:
        raise
    except (OSError, KeyError, ValueError, IndexError, TypeError) as exc:
        raise InputError(f"cannot read stored matches ({exc})", path) from None
    if tracks is not None:
        n = len(pts)
        ids, born, normals = tracks
        if ids.shape != (n,) or born.shape != (n,) or normals.shape != (n, 3) \
                or not np.all(np.isfinite(normals)):
            raise InputError(f"expected {n} point ids, birth frames and finite normals",
                             path, "point_id")
    return pts, edges, tracks


def _mesh_edges(model: ArticulatedModel) -> list[np.ndarray]:
    return [np.asarray(model.parts[n].mesh.edges_unique) for n in model.part_names]


def draw_overlay(image: np.ndarray, model: ArticulatedModel, camera: Camera, pose, dofs,
                 result: FrameResult | None = None, mesh_edges=None) -> np.ndarray:
    """The projected model on a frame, like the paper's figures 6–7.

    Mesh edges in blue (thin), occluding contours (limbs) in yellow, matched points as green
    dots and matched limb lines in magenta; status and counts in the corner.

    Returns
    -------
    ndarray, shape (H, W, 3), uint8 (BGR)
    """
    out = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
    if pose is None:
        return out
    kin = model.kinematics(pose, dofs)
    mesh_edges = mesh_edges if mesh_edges is not None else _mesh_edges(model)
    from monotrack.features import limb_edges  # local: only the overlay needs it here

    wire = out.copy()
    limbs = []
    for i, name in enumerate(model.part_names):
        G = kin.cam_T_parts[i]
        mesh = model.parts[name].mesh
        V = np.asarray(mesh.vertices) @ G[:3, :3].T + G[:3, 3]
        pix, valid = camera.project(V)
        if not valid.all():
            continue
        P = np.round(pix * 4).astype(np.int32)  # 2 bits of sub-pixel precision
        faces = np.asarray(mesh.faces)
        N = np.cross(V[faces[:, 1]] - V[faces[:, 0]], V[faces[:, 2]] - V[faces[:, 0]])
        front = np.einsum("ij,ij->i", N, V[faces[:, 0]]) < 0
        E = mesh_edges[i]
        on_front = np.zeros(len(V), bool)
        on_front[faces[front].ravel()] = True
        E = E[on_front[E].all(axis=1)]
        cv2.polylines(wire, [np.stack([P[a], P[b]]) for a, b in E], False, (200, 120, 40), 1,
                      cv2.LINE_AA, shift=2)
        limbs += [np.stack([P[a], P[b]]) for a, b in limb_edges(V, faces)]
    out = cv2.addWeighted(wire, 0.35, out, 0.65, 0)
    cv2.polylines(out, limbs, False, (0, 220, 255), 1, cv2.LINE_AA, shift=2)
    if result is not None:
        for m in result.point_matches:
            cv2.circle(out, tuple(int(round(x * 4)) for x in m.pixel), 8, (60, 200, 60), -1,
                       cv2.LINE_AA, shift=2)
        for m in result.edge_matches:
            cv2.line(out, tuple(int(round(x * 4)) for x in m.pixel_a),
                     tuple(int(round(x * 4)) for x in m.pixel_b), (200, 60, 200), 1,
                     cv2.LINE_AA, shift=2)
        cv2.putText(out, f"frame {result.frame}  {result.status}  points {result.n_points}  "
                    f"limbs {result.n_limbs}", (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    (30, 30, 30), 1, cv2.LINE_AA)
    return out


class _Progress:
    """A tqdm progress bar with frames/s, or nothing."""

    def __init__(self, total, enabled: bool):
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total if total and total > 0 else None, unit="frame",
                            desc="tracking", file=sys.stderr, dynamic_ncols=True)

    def update(self, result: FrameResult | None = None) -> None:
        if self.bar is not None:
            if result is not None:
                self.bar.set_postfix_str(f"{result.status}, {result.n_points} pts, "
                                         f"{result.n_limbs} limbs", refresh=False)
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


#: Frames between two checkpoints of a tracking run (the rows are flushed at every frame).
CHECKPOINT_EVERY = 10


def _truncate_rows(path: Path, last_frame: int) -> int:
    """Keep the header and the rows of frames <= last_frame of a poses file; returns rows kept."""
    lines = path.read_text().splitlines(keepends=True) if path.exists() else []
    if not lines:
        return 0
    keep = [lines[0]]
    for line in lines[1:]:
        try:
            f = int(line.split(",", 1)[0])
        except ValueError:
            break
        if f > last_frame or not line.endswith("\n"):
            break
        keep.append(line)
    write_text(path, "".join(keep))
    return len(keep) - 1


def track_video(video: str | Path, model: ArticulatedModel, camera: Camera, init, out: str | Path,
                *, fps: float | None = None, start: int | None = None, end: int | None = None,
                mode: str = "filter", lag: int | None = None,
                config: TrackerConfig | None = None, overlay: str | Path | None = None,
                progress: bool = True, store_matches: bool = True,
                resume: bool = False, detections=None,
                working_width: int | None = None, inputs: dict | None = None) -> dict:
    """Track a video from its initial pose and write OUT (see the module docstring).

    Parameters
    ----------
    video : str or Path
        A video file or a folder of frames.
    model : ArticulatedModel
    camera : Camera
    init : monotrack.io.InitialPose
        The operator's pose of the first frame tracked (``init.frame``, unless ``start``).
    out : str or Path
        Output folder (created).
    fps : float, optional
        Frame rate; default: the video's. Required for a frame folder.
    start, end : int, optional
        First frame tracked (default ``init.frame``) and the frame after the last.
    mode : {"filter", "fixed-lag", "batch"}
        The frames are always tracked by the filter (frame k from frames <= k: that is what
        centres the searches); ``fixed-lag`` and ``batch`` then re-solve the sequence from the
        stored matches (:func:`smooth_tracked`), the filter's rows staying in
        ``poses_filter.csv``.
    lag : int, optional
        Fixed-lag window (frames), fixed-lag mode only (default 10).
    config : TrackerConfig, optional
    overlay : str or Path, optional
        Write an overlay video there (``.mp4`` or ``.avi``); not with ``resume``.
    progress : bool
        Show a progress bar on stderr.
    store_matches : bool
        Write ``matches/`` (needed by ``monotrack smooth``; forced on in the smoothing modes).
    resume : bool
        Continue an interrupted run in ``out`` from its last checkpoint (written after every
        frame); the result is the same as an uninterrupted run's.
    detections : monotrack.detect.DetectionTrack, optional
        A person detector's keypoints and masks per frame (``monotrack detect``): keypoint
        factors, mask-selected limbs and texture points, and the agreement checks of
        ``tracked`` (docs/tracker.md, "Real video").
    working_width : int, optional
        Track on frames resized to this width (a wider video is shrunk, with the camera and
        the detections; the poses are metric and unchanged): an HD video is tracked at about
        the resolution the tracker's pixel settings were made for, several times faster.
        ``track.json``'s ``camera`` is then the working camera (the stored matches are in its
        pixels) and ``camera_full`` the given one.
    inputs : dict, optional
        The paths the model, camera, initial pose and detections were read from (recorded in
        ``track.json``'s ``inputs`` with the video's, so that ``monotrack track --config
        track.json`` runs the same job again).

    Returns
    -------
    dict
        A summary (frames, status counts, frames/s, files written).

    Raises
    ------
    InputError
        For an unreadable video, a camera whose size differs from the video's, a start frame
        past the end, a missing or non-positive / non-finite frame rate, a resume without a
        checkpoint.
    """
    if fps is not None and (isinstance(fps, bool)
                            or not isinstance(fps, (int, float, np.integer, np.floating))
                            or not (np.isfinite(fps) and fps > 0)):
        raise InputError(f"expected a positive frame rate, got {fps!r}", None, "fps")
    if overlay:
        if Path(overlay).suffix.lower() not in (".mp4", ".avi"):
            raise InputError("expected an .mp4 or .avi file name for the overlay video", overlay,
                             "--overlay")
        overlay = output_file(overlay, "--overlay")
    out = output_dir(out)
    with FolderLock(out, "track") as lock:
        if lock.took_over:
            print(f"monotrack: warning: {out}: a killed run's lock (process "
                  f"{lock.took_over.get('pid', '?')}) taken over", file=sys.stderr)
        return _track_video(video, model, camera, init, out, fps, start, end, mode, lag,
                            config, overlay, progress, store_matches, resume, detections,
                            working_width, inputs)


def _video_fingerprint(video: str | Path) -> dict:
    """Size and content samples of a video file, or the names, sizes and first and last
    frames of a frame folder: enough to tell another video from the one a run started on."""
    import hashlib

    def sample(path: Path, h) -> None:
        size = path.stat().st_size
        with path.open("rb") as fh:
            for at in sorted({0, max(size // 2 - (1 << 19), 0), max(size - (1 << 20), 0)}):
                fh.seek(at)
                h.update(fh.read(1 << 20))

    p = Path(video)
    h = hashlib.sha256()
    try:
        if p.is_dir():
            files = sorted(f for f in p.iterdir() if f.is_file() and not f.name.startswith("."))
            for f in files:
                h.update(f"{f.name}:{f.stat().st_size};".encode())
            for f in files[:1] + files[-1:]:
                sample(f, h)
            return {"kind": "folder", "files": len(files), "sha256": h.hexdigest()}
        sample(p, h)
        return {"kind": "file", "bytes": p.stat().st_size, "sha256": h.hexdigest()}
    except OSError:
        return {"kind": "unreadable"}


def _model_fingerprint(model: ArticulatedModel) -> str:
    import hashlib

    h = hashlib.sha256()
    for name in model.part_names:
        part = model.parts[name]
        h.update(f"{name}<{part.parent};".encode())
        h.update(np.ascontiguousarray(part.mesh.vertices, float).tobytes())
        h.update(np.ascontiguousarray(part.mesh.faces, np.int64).tobytes())
    for d in model.dofs:
        h.update(f"{d.name}:{d.type}:{d.part}:{d.limits};".encode())
        h.update(np.asarray(d.axis, float).tobytes() + np.asarray(d.center, float).tobytes())
    for lm in model.landmarks.values():
        h.update(f"{lm.name}:{lm.part};".encode() + np.asarray(lm.point, float).tobytes())
    return h.hexdigest()


def run_fingerprint(video, model: ArticulatedModel, camera: Camera, init, fps: float,
                    mode: str, lag, config: TrackerConfig, detections_info,
                    working_width) -> dict:
    """What a tracking run depends on, for ``--resume`` to refuse another video, camera,
    model, start or settings (stored in ``track.json``'s ``fingerprint``).

    Returns
    -------
    dict
        ``video`` (sizes and content hashes), ``camera`` (its parameters), ``model`` (a hash
        of the meshes, DOFs and landmarks), ``init``, ``settings`` (fps, mode, lag, the
        tracker's configuration, working width) and ``detections``.
    """
    rvec, tvec = rvec_tvec_from_pose3(init.cam_T_model)
    return {"video": _video_fingerprint(video), "camera": camera.to_dict(),
            "model": _model_fingerprint(model),
            "init": {"frame": int(init.frame), "rvec": [float(v) for v in rvec],
                     "tvec": [float(v) for v in tvec],
                     "dofs": [float(v) for v in np.asarray(init.dofs, float)]},
            "settings": {"fps": float(fps), "mode": mode, "lag": lag,
                         "config": json.loads(json.dumps(asdict(config))),
                         "working_width": working_width},
            "detections": detections_info}


_FINGERPRINT_WORDS = {"settings": ("other settings", "the same options"),
                      "detections": ("other detections", "the same --detections"),
                      "video": ("another video", "the same video"),
                      "model": ("another model", "the same --model"),
                      "init": ("another initial pose", "the same --init"),
                      "camera": ("another camera", "the same --camera")}
_SETTING_FLAGS = {"working_width": ("working width", "--working-width"), "fps": ("fps", "--fps"),
                  "lag": ("lag", "--lag"), "mode": ("mode", "--mode")}


def _plain(v):
    return json.loads(json.dumps(v))


def _check_fingerprint(saved: dict, now: dict, where: Path) -> None:
    """Refuse a resume whose inputs differ from the interrupted run's (naming which)."""
    for key, (what, fix) in _FINGERPRINT_WORDS.items():
        if key not in saved or _plain(saved[key]) == _plain(now[key]):
            continue
        if key == "settings":
            a, b = saved[key] or {}, now[key]
            for name, (words, flag) in _SETTING_FLAGS.items():
                if a.get(name) != b.get(name):
                    raise InputError(f"the interrupted run was tracked with another {words} "
                                     f"({a.get(name)}); resume with the same {flag}", where,
                                     f"fingerprint.settings.{name}")
            diff = [k for k in b["config"] if (a.get("config") or {}).get(k) != b["config"][k]]
            what += f" ({', '.join(diff[:4])})" if diff else ""
        if key == "detections" and saved[key] is None:
            what = "no detections"
        raise InputError(f"the interrupted run was tracked with {what}; resume with {fix}, or "
                         "track again without --resume", where, f"fingerprint.{key}")


def _track_video(video, model, camera, init, out: Path, fps, start, end, mode, lag, config,
                 overlay, progress, store_matches, resume, detections, working_width,
                 inputs=None) -> dict:
    reader = open_video(video)
    if (reader.width, reader.height) != (camera.width, camera.height):
        raise InputError(f"the camera is {camera.width}x{camera.height} but the video's frames "
                         f"are {reader.width}x{reader.height}", video)
    detections_info = None
    if detections is not None:
        size = getattr(detections, "image_size", None)
        if size is not None and tuple(int(v) for v in size) != (reader.width, reader.height):
            raise InputError(f"the detections were made on {size[0]}x{size[1]} frames, the "
                             f"video's are {reader.width}x{reader.height}", None, "--detections")
        detections_info = {"frames": [int(f) for f in getattr(detections, "frames", [])][:1]
                           + [int(f) for f in getattr(detections, "frames", [])][-1:],
                           "detector": str(getattr(detections, "detector", ""))}
        detections = _CoveredDetections(detections)
    full_camera = camera
    scale = 1.0
    if working_width is not None:
        if isinstance(working_width, bool) or not isinstance(working_width, (int, np.integer)) \
                or working_width < 16:
            raise InputError(f"expected a width of at least 16 pixels, got {working_width!r}",
                             None, "--working-width")
        if working_width < camera.width:
            scale = working_width / camera.width
            camera = camera.scaled(scale)
            if detections is not None:
                detections = _ScaledDetections(detections, scale, (camera.width, camera.height))
    fps = fps or reader.fps
    if not fps:
        raise InputError("the frame rate is unknown (a frame folder has none): give --fps",
                         video)
    start = init.frame if start is None else int(start)
    if mode not in ("filter", "fixed-lag", "batch"):
        raise InputError(f"expected filter, fixed-lag or batch, got {mode!r}", None, "mode")
    if mode == "fixed-lag" and lag is None:
        lag = 10
    if mode != "filter":
        store_matches = True
    if resume and overlay:
        raise InputError("an overlay cannot be resumed; draw it in a separate run", None,
                         "--overlay")
    meta_path = out / "track.json"
    saved = None
    if resume:
        if (out / "checkpoint.pkl").exists():
            raise InputError("this run was checkpointed by an older monotrack as a pickle, "
                             "which is not read (a pickle can run code): track again without "
                             "--resume", out / "checkpoint.pkl")
        try:
            saved = json.loads(meta_path.read_text())
        except FileNotFoundError:
            raise InputError("nothing to resume (no track.json: run it without --resume)",
                             out) from None
        except (OSError, ValueError) as exc:
            raise InputError(f"unreadable ({exc})", meta_path) from None
        if not isinstance(saved, dict):
            raise InputError("expected a JSON object", meta_path)
        mode, lag = saved.get("mode", mode), saved.get("lag", lag)  # the interrupted run's
        if mode == "fixed-lag" and lag is None:
            lag = 10
    config = config or TrackerConfig()
    fingerprint = run_fingerprint(video, model, camera, init, fps, mode, lag, config,
                                  detections_info, camera.width if scale != 1.0 else None)
    if saved is not None:
        if "fingerprint" not in saved:
            raise InputError("written by an older monotrack without a fingerprint of its "
                             "inputs: track again without --resume", meta_path, "fingerprint")
        _check_fingerprint(saved["fingerprint"], fingerprint, meta_path)
    k = model.n_dofs
    d = 6 + k
    final = out / ("poses.csv" if mode == "filter" else "poses_filter.csv")
    stream = final.with_name(final.name + ".partial")
    ckpt = out / "checkpoint.npz"
    cov_bin = out / "covariance.partial"
    meta = {"video": str(Path(video).resolve()), "fps": fps, "mode": mode, "lag": lag,
            "model_dofs": model.dof_names, "camera": camera.to_dict(), "config": asdict(config),
            **({"camera_full": full_camera.to_dict(), "working_width": camera.width}
               if scale != 1.0 else {}),
            **({"detections": detections_info} if detections_info is not None else {}),
            "init": {"frame": start, **{k_: v for k_, v in fingerprint["init"].items()
                                        if k_ != "frame"}},
            "inputs": {"video": str(Path(video).resolve()), **(inputs or {}),
                       "start": start if start != init.frame else None, "end": end,
                       "no_matches": not store_matches or None},
            "fingerprint": fingerprint, "filter_done": False, "done": False}
    first_frame = start
    if saved is not None and saved.get("done"):
        ckpt.unlink(missing_ok=True)
        cov_bin.unlink(missing_ok=True)
        raise InputError("nothing to resume: the run finished (run it again without --resume "
                         "to redo it)", out)
    if saved is not None and saved.get("filter_done"):  # killed while smoothing
        ckpt.unlink(missing_ok=True)
        cov_bin.unlink(missing_ok=True)
        return _finish(out, model, mode, lag, saved, None)
    if resume:
        from monotrack.io import load_state

        try:
            state = load_state(ckpt)
        except FileNotFoundError:
            raise InputError("nothing to resume (no checkpoint.npz: the run stopped before its "
                             f"first checkpoint at frame {CHECKPOINT_EVERY}: run it again "
                             "without --resume)", out) from None
        if _plain(state.get("fingerprint")) != _plain(fingerprint):
            _check_fingerprint(state.get("fingerprint") or {}, fingerprint, ckpt)
        if not stream.exists() and final.exists():  # killed between renaming and marking
            os.replace(final, stream)
        tracker = Tracker(model, camera, fps, config)
        tracker.load_state_dict(state["tracker"])
        done = state["tracker"]["frame"]
        n_rows = _truncate_rows(stream, done)
        with cov_bin.open("r+b") as fh:
            fh.truncate(n_rows * 2 * d * d * 8)
        start = done + 1
        first_frame = state["first_frame"]
        meta = saved
    else:
        tracker = Tracker(model, camera, fps, config)
        for stale in (ckpt, final, out / "poses.csv", out / "covariance.npy",
                      out / "velocity_covariance.npy", out / "covariance_filter.npy"):
            stale.unlink(missing_ok=True)  # a finished run's results are not mixed with these
        write_text(meta_path, json.dumps(meta, indent=2) + "\n")
        write_text(stream, ",".join(pose_header(model)) + "\n")
        cov_bin.write_bytes(b"")
    log = (out / "tracking.log").open("a" if resume else "w", buffering=1)  # line by line
    if resume:
        log.write(f"resumed after frame {start - 1}\n")
    else:
        log.write(f"monotrack track: video {video}, {reader.width}x{reader.height}, {fps} "
                  f"frames/s, mode {mode}" + (f", lag {lag}" if lag is not None else "") + "\n")
        log.write("config " + json.dumps(asdict(config)) + "\n")
    matches_dir = out / "matches"
    if store_matches:
        matches_dir.mkdir(exist_ok=True)
    writer = None
    total = (min(end, reader.n_frames) if end is not None else reader.n_frames) - start \
        if reader.n_frames > 0 else None
    bar = _Progress(total, progress)
    n_done = 0
    mesh_edges = _mesh_edges(model) if overlay else None
    t0 = _time.perf_counter()
    with log, stream.open("a", buffering=1) as fh, cov_bin.open("ab") as cb:
        try:
            for idx, image in reader.frames(start, end):
                if scale != 1.0:
                    image = cv2.resize(image, (camera.width, camera.height),
                                       interpolation=cv2.INTER_AREA)
                det = detections.detection(idx) if detections is not None else None
                if idx == first_frame and not resume:
                    r = tracker.initialize(idx, image, init.cam_T_model, init.dofs, init.pixels,
                                           detection=det)
                else:
                    r = tracker.step(idx, image, det)
                n_done += 1
                s = r.state
                if store_matches:
                    save_matches(matches_dir / f"{idx:05d}.npz", model, r.point_matches,
                                 r.edge_matches, r.point_tracks, r.keypoint_matches)
                cb.write(np.ascontiguousarray(s.covariance[:d, :d]).tobytes())
                cb.write(np.ascontiguousarray(s.covariance[d:, d:]).tobytes())
                cb.flush()
                fh.write(",".join(pose_row(idx, idx / fps, s.pose, s.dofs, s.velocity, r.status,
                                           r.n_points, r.n_limbs, r.rms_px)) + "\n")
                fh.flush()
                # the checkpoint last, every CHECKPOINT_EVERY frames: a resumed run truncates
                # the rows after it and recomputes them (deterministically: the same bytes)
                if n_done % CHECKPOINT_EVERY == 0:
                    from monotrack.io import save_state

                    save_state(ckpt, {"tracker": tracker.state_dict(),
                                      "first_frame": first_frame, "fingerprint": fingerprint})
                log.write(f"frame {idx}: {r.status}, points {r.n_points}/{r.n_points_tried}, "
                          f"limbs {r.n_limbs}/{r.n_limbs_tried}, "
                          + (f"keypoints {r.n_keypoints}, " if detections is not None else "")
                          + f"rms {r.rms_px:.3f} px, {1000 * r.seconds:.1f} ms"
                          + (f" ({r.reason})" if r.reason else "") + "\n")
                for line in tracker.log:
                    log.write(line + "\n")
                tracker.log.clear()
                if overlay:
                    img = draw_overlay(image, model, camera, s.pose, s.dofs, r, mesh_edges)
                    if writer is None:
                        fourcc = "MJPG" if str(overlay).lower().endswith(".avi") else "mp4v"
                        writer = cv2.VideoWriter(str(overlay), cv2.VideoWriter_fourcc(*fourcc),
                                                 fps, (img.shape[1], img.shape[0]))
                        if not writer.isOpened():
                            raise InputError("cannot write the overlay video", overlay)
                    writer.write(img)
                bar.update(r)
        finally:
            bar.close()
            if writer is not None:
                writer.release()
            for e in reader.errors:
                log.write(f"video: {e}\n")
                print(f"monotrack: warning: {video}: {e}", file=sys.stderr)
        elapsed = _time.perf_counter() - t0
        if n_done == 0 and not resume:
            raise InputError(f"no frame to track from frame {start}", video)
        rows = [line.split(",") for line in stream.read_text().splitlines()[1:]]
        statuses = [r[8 + k] for r in rows]
        summary = {"frames": len(rows), "first": int(rows[0][0]), "last": int(rows[-1][0]),
                   "status": {st: statuses.count(st) for st in ("tracked", "predicted", "lost")},
                   "seconds": elapsed, "frames_per_second": n_done / elapsed if elapsed else 0.0,
                   "mode": mode, "lag": lag, "video_errors": list(reader.errors)}
        log.write("summary " + json.dumps(summary) + "\n")
    # the results in an order that a kill at any point leaves resumable: covariances, then
    # the rows under their final name, then track.json says so, then the checkpoint goes
    raw = np.frombuffer(cov_bin.read_bytes(), dtype=np.float64).reshape(-1, 2, d, d)
    save_npy(out / ("covariance.npy" if mode == "filter" else "covariance_filter.npy"), raw[:, 0])
    if mode == "filter":
        save_npy(out / "velocity_covariance.npy", raw[:, 1])
    os.replace(stream, final)
    meta = {**meta, "filter_done": True, "done": mode == "filter", "summary": summary}
    write_text(meta_path, json.dumps(meta, indent=2) + "\n")
    cov_bin.unlink()
    ckpt.unlink(missing_ok=True)
    return _finish(out, model, mode, lag, meta, summary)


def _finish(out: Path, model, mode: str, lag, meta: dict, summary: dict | None) -> dict:
    """The smoothing of a fixed-lag / batch run (after its filter), then track.json's ``done``."""
    if mode != "filter" and not meta.get("done"):
        smooth_tracked(out, model, mode, lag, out=out, progress=False, _locked=True)
        meta = {**meta, "done": True}
        write_text(out / "track.json", json.dumps(meta, indent=2) + "\n")
    from monotrack.biomech import (
        track_angles,  # angles.csv beside poses.csv: docs/report.md
    )

    track_angles(out, model)
    return summary if summary is not None else dict(meta.get("summary", {}))


class _CoveredDetections:
    """A detection track that answers None for frames it does not hold (a video longer than
    the detections is tracked without them there, not stopped)."""

    def __init__(self, track):
        self.track = track
        frames = getattr(track, "frames", None)
        self._frames = None if frames is None else {int(f) for f in frames}

    def detection(self, frame: int):
        if self._frames is not None and int(frame) not in self._frames:
            return None
        return self.track.detection(frame)


class _ScaledDetections:
    """A detection track seen at a working resolution (pixels and masks resized)."""

    def __init__(self, track, scale: float, size: tuple[int, int]):
        self.track, self.scale, self.size = track, float(scale), size

    def detection(self, frame: int):
        from monotrack.detect import PersonDetection

        d = self.track.detection(frame)
        if d is None:
            return None
        mask = None if d.mask is None else cv2.resize(
            np.asarray(d.mask, np.float32), self.size, interpolation=cv2.INTER_LINEAR)
        return PersonDetection(tuple(d.names), (np.asarray(d.pixels, float) + 0.5) * self.scale
                               - 0.5, np.asarray(d.confidence, float), mask,
                               image_size=self.size, world=d.world)  # metres: unscaled


def _initial_guesses(filt, prior) -> list[tuple]:
    """Per row of a filter's table, (pose, dofs) to start smoothing from: the row, or for a
    lost row (NaN) the last estimate before it (the operator's prior before any)."""
    guess = (prior.pose, np.asarray(prior.dofs, float))
    out = []
    for i in range(len(filt)):
        if np.all(np.isfinite(filt.dofs[i])) and np.all(np.isfinite(filt.rvec[i])) \
                and np.all(np.isfinite(filt.tvec[i])):
            guess = (filt.pose(i), np.asarray(filt.dofs[i], float))
        out.append(guess)
    return out


def _write_results(out: Path, model: ArticulatedModel, res, fps: float, rows: dict) -> None:
    """poses.csv + covariances of a SequenceResult; ``rows`` gives status/counts per frame."""
    from monotrack.io._outputs import atomic_write

    k = model.n_dofs
    # covariances first, the table last: a poses.csv is never newer than its covariances
    save_npy(out / "covariance.npy", res.covariances[:, :6 + k, :6 + k])
    save_npy(out / "velocity_covariance.npy", res.covariances[:, 6 + k:, 6 + k:])
    with atomic_write(out / "poses.csv", "w") as fh:
        fh.write(",".join(pose_header(model)) + "\n")
        for i, f in enumerate(res.frames):
            st, npt, nl, rms = rows[int(f)]
            fh.write(",".join(pose_row(f, f / fps, res.poses[i], res.dofs[i], res.velocities[i],
                                       st, npt, nl, rms)) + "\n")


def smooth_tracked(tracked: str | Path, model: ArticulatedModel, mode: str = "batch",
                   lag: int | None = None, out: str | Path | None = None,
                   progress: bool = True, landmarks: bool | None = None,
                   _locked: bool = False, crank=None) -> dict:
    """Re-solve a tracked sequence offline from its stored matches (no re-matching).

    The same measurements as the tracking run (the operator prior on the first frame, the
    frames' point and limb matches, the constant-velocity motion factors) are solved by the
    fixed-lag smoother or as one batch over the sequence. By default the texture points are
    landmark variables (their place on the surface re-estimated with the poses,
    :mod:`monotrack.track._landmarks`); ``landmarks=False`` keeps their model coordinates fixed
    where the filter put them (the filter's factors, re-solved).

    Parameters
    ----------
    tracked : str or Path
        A folder written by :func:`track_video` (with ``track.json`` and ``matches/``).
    model : ArticulatedModel
        The model it was tracked with.
    mode : {"fixed-lag", "batch"}
    lag : int, optional
        Fixed-lag window (default 10 frames).
    out : str or Path, optional
        Where to write ``poses.csv``, ``covariance.npy``, ``velocity_covariance.npy``; default
        ``tracked/smooth_<mode>/``.
    landmarks : bool, optional
        Texture points as landmark variables. Default: when the matches hold the points'
        identities (``point_id``: tracked by monotrack >= 0.2); True without them is an error.
    crank : monotrack.bike.CrankConfig, optional
        Tie the measured feet's pedal spindles to a crank circle and the pelvis to a saddle
        point, sequence-static unknowns of the batch graph (``mode="batch"``; fixed texture
        points unless ``landmarks=True``: the landmark smoother takes them too, slower and
        not better on the one sequence measured); also writes ``bike.json``, ``crank.csv``,
        ``poses_metric.csv`` and ``model_metric/`` (docs/bike.md).

    Returns
    -------
    dict
        Frames, seconds, the folder written, whether landmarks were used (and how many).
    """
    from monotrack.camera import Camera
    from monotrack.io import read_pose_csv
    from monotrack.transforms import pose3_from_rvec_tvec

    tracked = Path(tracked)
    if mode not in ("fixed-lag", "batch"):
        raise InputError(f"expected fixed-lag or batch, got {mode!r}", None, "--mode")
    meta_path = tracked / "track.json"
    try:
        meta = json.loads(meta_path.read_text())
    except OSError:
        raise InputError("not a tracked folder (no track.json: run monotrack track first)",
                         tracked) from None
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON ({exc.msg})", meta_path) from None
    if not isinstance(meta, dict):
        raise InputError("expected a JSON object", meta_path)
    if meta.get("filter_done") is False:
        raise InputError("the tracking run here has not finished (resume it with monotrack "
                         "track ... --resume)", tracked)
    if meta.get("model_dofs") != model.dof_names:
        raise InputError(f"tracked with DOFs {meta.get('model_dofs')}, the model has "
                         f"{model.dof_names}", meta_path, "model_dofs")
    matches_dir = tracked / "matches"
    if not matches_dir.is_dir():
        raise InputError("no stored matches (tracked with --no-matches?)", matches_dir)
    camera = Camera(**meta["camera"])
    config = TrackerConfig(**{k: tuple(v) if isinstance(v, list) else v
                              for k, v in meta["config"].items()})
    fps = float(meta["fps"])
    filt = read_pose_csv(tracked / ("poses.csv" if meta["mode"] == "filter"
                                    else "poses_filter.csv"), model.dof_names)
    if mode == "fixed-lag" and lag is None:
        lag = 10
    config.validate()
    init = meta["init"]
    prior = config.operator_prior(pose3_from_rvec_tvec(init["rvec"], init["tvec"]),
                                  np.asarray(init["dofs"], float))
    accel = config.accel_sigmas(model.n_dofs)
    status = filt.extra.get("status")
    rows = {}
    stored = []
    for i, f in enumerate(filt.frame):
        f = int(f)
        path = matches_dir / f"{f:05d}.npz"
        pts, edges, tracks = load_frame_matches(path, model)
        stored.append((f, pts, edges, tracks))
        st = str(status[i]) if status is not None else "tracked"
        rows[f] = (st, len(pts), len(edges),
                   float(filt.extra["rms_px"][i]) if "rms_px" in filt.extra else float("nan"))
    have_tracks = all(t is not None for _, pts, _, t in stored if pts)
    keypoints = {f: load_frame_keypoints(matches_dir / f"{f:05d}.npz", model)
                 for f, *_ in stored}
    has_keypoints = any(keypoints.values())
    if has_keypoints and landmarks:
        raise InputError("the landmark smoother does not take keypoints yet: smooth a run "
                         "tracked with detections with fixed points (--no-landmarks)",
                         matches_dir, "keypoint_name")
    if landmarks is None:
        landmarks = have_tracks and not has_keypoints
    elif landmarks and not have_tracks:
        raise InputError("the stored matches have no point identities (point_id): track again "
                         "with this version, or smooth without landmarks", matches_dir,
                         "point_id")
    if crank is not None:
        crank.validate()
        if mode != "batch":
            raise InputError(f"the crank's unknowns are shared by every frame: they need "
                             f"--mode batch, got {mode!r}", None, "--mode")
        if landmarks is None:  # measured with fixed points (docs/bike.md); True is allowed
            landmarks = False
    dest = Path(out) if out is not None else tracked / f"smooth_{mode}"
    dest = output_dir(dest, "--out")  # before the work
    if _locked:
        return _smooth(model, camera, config, fps, filt, stored, keypoints, prior, accel, mode,
                       lag, landmarks, progress, dest, rows, crank)
    with FolderLock(dest, "smooth"):
        return _smooth(model, camera, config, fps, filt, stored, keypoints, prior, accel, mode,
                       lag, landmarks, progress, dest, rows, crank)


def _smooth(model, camera, config, fps, filt, stored, keypoints, prior, accel, mode, lag,
            landmarks, progress, dest: Path, rows, crank=None) -> dict:
    from monotrack.solve import frame_factors
    from monotrack.solve.motion import Q, X
    from monotrack.track._estimator import SequenceEstimator

    bar = _Progress(len(filt), progress)
    t0 = _time.perf_counter()
    info = {}
    try:
        if landmarks:
            seq = None
            if crank is not None:  # the bicycle's unknowns, shared by every frame
                from monotrack.bike._smooth import add_bike_factors, measured_sides
                from monotrack.track._landmarks import SequenceVariables

                seq = SequenceVariables()
                sides = (measured_sides(model, [(p, e) for _, p, e, _ in stored])
                         if crank.sides == "auto" else tuple(crank.sides))
                guesses = _initial_guesses(filt, prior)
                info["bike_fit"] = add_bike_factors(
                    seq, model, [f for f, *_ in stored], [g[0] for g in guesses],
                    [g[1] for g in guesses], crank, sides)
            res, lm_info = _smooth_landmarks(model, camera, config, fps, filt, stored, prior,
                                             accel, mode, lag, bar.update, seq)
            info.update(lm_info)
            est = seq
        else:
            est = SequenceEstimator(model.n_dofs, 1.0 / fps, accel, mode=mode, lag=lag,
                                    prior=prior)
            from monotrack.solve import keypoint_factors
            from monotrack.track._modalities import keypoint_tilts

            guesses = _initial_guesses(filt, prior)
            for i, (f, pts, edges, _) in enumerate(stored):
                pose, dofs = guesses[i]  # a lost row (NaN): the last estimate before it
                factors = (frame_factors(model, camera, pts, edges, X(f), Q(f), config.sigma_px,
                                         cam_T_model=pose, dofs=dofs)
                           if len(pts) + len(edges) else [])
                if keypoints[f]:
                    tilts = (keypoint_tilts(keypoints[f], config.keypoint_tilt_sigma)
                             if config.keypoint_tilts else [])  # as the keypoint modality
                    factors = factors + keypoint_factors(model, camera, keypoints[f], X(f), Q(f),
                                                         loss=config.keypoint_loss, tilts=tilts)
                est.add_frame(f, factors, initial_guess=(pose, dofs))
                bar.update()
            if crank is not None:  # the bicycle's unknowns, shared by every frame
                from monotrack.bike._smooth import add_bike_factors, measured_sides

                sides = (measured_sides(model, [(p, e) for _, p, e, _ in stored])
                         if crank.sides == "auto" else tuple(crank.sides))
                info["bike_fit"] = add_bike_factors(
                    est, model, [f for f, *_ in stored], [g[0] for g in guesses],
                    [g[1] for g in guesses], crank, sides)
            est.finalize()
            res = est.results()
    finally:
        bar.close()
    _write_results(dest, model, res, fps, rows)
    if crank is not None:
        from monotrack.bike._smooth import bike_solution, write_bike_outputs

        info["bike"] = write_bike_outputs(dest, model, res, fps,
                                          bike_solution(est, crank, sides), crank,
                                          info.pop("bike_fit"))
    return {"frames": len(res.frames), "seconds": _time.perf_counter() - t0, "out": str(dest),
            "mode": mode, "lag": lag, "landmarks": bool(landmarks), **info}


def _smooth_landmarks(model, camera, config, fps, filt, stored, prior, accel, mode, lag,
                      progress, sequence=None):
    """:func:`smooth_tracked` with landmark texture points (see monotrack.track._landmarks)."""
    from monotrack.track._estimator import FrameState
    from monotrack.track._landmarks import _Frame, _Landmark, smooth_with_landmarks

    k = model.n_dofs
    vcols = [c for c in filt.extra if c.startswith("v_")]
    index = {int(f): i for i, f in enumerate(filt.frame)}
    guesses = _initial_guesses(filt, prior)
    lms: dict = {}
    frames = []
    for i, (f, pts, edges, tracks) in enumerate(stored):
        vel = (np.array([filt.extra[c][i] for c in vcols], float) if len(vcols) == 6 + k
               else np.zeros(6 + k))
        ids = np.zeros(0, np.int64) if tracks is None else tracks[0]
        for m, j, born, normal in zip(pts, ids, *(tracks[1:] if tracks else ((), ()))):
            j = int(j)
            if j not in lms:
                lms[j] = [model.part_index(m.part), np.asarray(m.point_model, float),
                          np.asarray(normal, float), int(born), None]
        frames.append(_Frame(f, FrameState(guesses[i][0], guesses[i][1],
                                           np.nan_to_num(vel), None), pts, ids, edges))
    # the pixel each point was born at: its projection at the estimate of that frame (the
    # centre of the template its later matches are measured against)
    for j, lm in lms.items():
        i = index.get(lm[3])
        if i is None or not np.all(np.isfinite(filt.dofs[i])):
            continue
        kin = model.kinematics(filt.pose(i), filt.dofs[i])
        P_c = model.points_cam(kin, np.array([lm[0]]), lm[1][None])
        pix, ok = camera.project(P_c)
        if bool(ok[0]) and np.all(np.isfinite(pix[0])):
            lm[4] = pix[0]
    return smooth_with_landmarks(model, camera, frames, prior, 1.0 / fps, accel,
                                 config.sigma_px, {j: _Landmark._make(v) for j, v in lms.items()},
                                 mode=mode, lag=lag, progress=progress, sequence=sequence)
