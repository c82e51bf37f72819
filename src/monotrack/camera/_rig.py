"""A rig of calibrated cameras sharing one world frame, and its ``rig.json`` file.

Frames (docs/rig.md): each camera ``i`` has its own OpenCV camera frame (x right, y down,
z forward); ``cam_T_world`` maps world coordinates (metres) to that frame,
``X_cam = R X_world + t``. The body's root pose is ``world_T_model``; camera ``i`` sees it
as ``cam_T_model = cam_T_world_i · world_T_model``.

Time: the rig's frame ``k`` is frame ``k + frame_offset_i`` of camera ``i``'s video (whole
frames, given; estimating them is not done yet). All cameras must run at the rig's frame rate
in this version (``fps`` per camera is recorded and checked).
"""

from __future__ import annotations

import json
import math
import numbers
import re
from dataclasses import dataclass
from pathlib import Path

import gtsam
import numpy as np
from numpy.typing import ArrayLike

from monotrack.camera._pinhole import Camera, _validate_dict
from monotrack.errors import InputError, read_json

__all__ = ["Rig", "RigCamera", "load_rig", "save_rig"]

#: Largest ``|R^T R - I|`` (element-wise) and ``|det R - 1|`` accepted for a rotation in
#: rig.json: a rotation written with 9 significant digits is good to ~1e-9; 1e-6 leaves room
#: for a matrix printed with 7 digits, and refuses a scale, a shear or a reflection.
ROTATION_TOL = 1e-6
#: Largest camera distance from the world origin, metres (a translation in millimetres by
#: mistake is refused; a lab is tens of metres).
MAX_TRANSLATION_M = 1000.0
_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


def _check_rotation(R: np.ndarray, file, field: str) -> None:
    err = np.abs(R.T @ R - np.eye(3)).max()
    det = float(np.linalg.det(R))
    if err > ROTATION_TOL or abs(det - 1.0) > ROTATION_TOL:
        raise InputError(f"expected a rotation matrix (R^T R = I, det R = +1 to {ROTATION_TOL:g}),"
                         f" got |R^T R - I| = {err:.3g}, det = {det:.6g}", file, field)


def _check_pose(value, file, field: str) -> np.ndarray:
    """A 4x4 rigid transform (a list of 4 rows) or {"R": 3x3, "t": 3}, checked."""
    if isinstance(value, dict):
        if set(value) != {"R", "t"}:
            raise InputError(f"expected a 4x4 matrix or {{\"R\": 3x3, \"t\": 3}}, got keys "
                             f"{sorted(value)}", file, field)
        R = _matrix(value["R"], (3, 3), file, f"{field}.R")
        t = _matrix(value["t"], (3,), file, f"{field}.t")
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
    else:
        T = _matrix(value, (4, 4), file, field)
        if np.abs(T[3] - (0.0, 0.0, 0.0, 1.0)).max() > 0:
            raise InputError(f"expected the last row [0, 0, 0, 1], got {T[3].tolist()}", file,
                             field)
    _check_rotation(T[:3, :3], file, field)
    if np.linalg.norm(T[:3, 3]) > MAX_TRANSLATION_M:
        raise InputError(f"expected a camera within {MAX_TRANSLATION_M:g} m of the world origin "
                         f"(metres, not millimetres), got |t| = {np.linalg.norm(T[:3, 3]):.4g}",
                         file, field)
    return T


def _matrix(value, shape: tuple, file, field: str) -> np.ndarray:
    try:
        a = np.array(value, dtype=object)
    except ValueError:  # ragged
        raise InputError(f"expected a {'x'.join(map(str, shape))} array of numbers", file,
                         field) from None
    if a.shape != shape:
        raise InputError(f"expected a {'x'.join(map(str, shape))} array of numbers, got shape "
                         f"{a.shape}", file, field)
    for idx, v in np.ndenumerate(a):
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real):
            raise InputError(f"expected a number, got {v!r}", file,
                             field + "".join(f"[{i}]" for i in idx))
        if not math.isfinite(float(v)):
            raise InputError(f"expected a finite number, got {v!r}", file,
                             field + "".join(f"[{i}]" for i in idx))
    return a.astype(float)


def _check_fps(fps) -> float | None:
    """A positive finite frame rate as a float, or None."""
    if fps is None:
        return None
    if isinstance(fps, bool) or not isinstance(fps, numbers.Real) or not (
            math.isfinite(float(fps)) and fps > 0):
        raise InputError(f"expected a positive frame rate, got {fps!r}", None, "fps")
    return float(fps)


@dataclass(frozen=True, eq=False)
class RigCamera:
    """One camera of a :class:`Rig`.

    Attributes
    ----------
    name : str
        Unique in the rig (letters, digits, ``_ . -``; 1 to 64 characters).
    camera : Camera
        Intrinsics and distortion.
    cam_T_world : ndarray, shape (4, 4)
        World (metres) to this camera's frame; read-only.
    frame_offset : int
        This camera's video frame ``k + frame_offset`` is the rig's frame ``k``.
    fps : float or None
        The camera's frame rate, frames/s (None: the rig's).
    """

    name: str
    camera: Camera
    cam_T_world: np.ndarray
    frame_offset: int = 0
    fps: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            raise InputError(f"expected a name of 1-64 letters, digits, '_', '.' or '-', got "
                             f"{self.name!r}", None, "name")
        if not isinstance(self.camera, Camera):
            raise InputError(f"expected a Camera, got {type(self.camera).__name__}", None,
                             "camera")
        T = _check_pose(np.asarray(self.cam_T_world, float).tolist(), None, "cam_T_world")
        T.setflags(write=False)
        object.__setattr__(self, "cam_T_world", T)
        off = self.frame_offset
        if isinstance(off, (bool, np.bool_)) or not isinstance(off, (int, np.integer)):
            raise InputError(f"expected a whole number of frames, got {off!r}", None,
                             "frame_offset")
        object.__setattr__(self, "frame_offset", int(off))
        object.__setattr__(self, "fps", _check_fps(self.fps))

    @property
    def cam_T_world_pose(self) -> gtsam.Pose3:
        """``cam_T_world`` as a gtsam.Pose3."""
        return gtsam.Pose3(np.array(self.cam_T_world))

    @property
    def center_world(self) -> np.ndarray:
        """The optical centre in the world frame, metres, shape (3,)."""
        R, t = self.cam_T_world[:3, :3], self.cam_T_world[:3, 3]
        return -R.T @ t

    def cam_T_model(self, world_T_model: gtsam.Pose3 | ArrayLike) -> gtsam.Pose3:
        """The body's root pose seen by this camera, ``cam_T_world · world_T_model``."""
        from monotrack.transforms import as_pose3

        return self.cam_T_world_pose.compose(as_pose3(world_T_model))

    def world_T_model(self, cam_T_model: gtsam.Pose3 | ArrayLike) -> gtsam.Pose3:
        """The inverse: ``world_T_cam · cam_T_model``."""
        from monotrack.transforms import as_pose3

        return self.cam_T_world_pose.inverse().compose(as_pose3(cam_T_model))

    def to_dict(self) -> dict:
        d = {"name": self.name, **self.camera.to_dict(),
             "cam_T_world": [[float(x) for x in row] for row in self.cam_T_world],
             "frame_offset": self.frame_offset}
        if self.fps is not None:
            d["fps"] = self.fps
        return d


@dataclass(frozen=True, eq=False)
class Rig:
    """N calibrated cameras in one world frame (``rig.json``).

    Parameters
    ----------
    cameras : sequence of RigCamera
        At least one; names unique. Camera 0 is the reference of the offsets (its own offset
        need not be 0).
    fps : float or None
        The rig's frame rate, frames/s (None: the videos'). A camera with another ``fps``
        is refused by the trackers of this version (different frame rates are not handled).
    world : str
        A free description of the world frame (recorded, not interpreted).
    """

    cameras: tuple
    fps: float | None = None
    world: str = ""

    def __post_init__(self) -> None:
        cams = tuple(self.cameras)
        if not cams:
            raise InputError("expected at least one camera", None, "cameras")
        seen = set()
        for i, c in enumerate(cams):
            if not isinstance(c, RigCamera):
                raise InputError(f"expected a RigCamera, got {type(c).__name__}", None,
                                 f"cameras[{i}]")
            if c.name in seen:
                raise InputError(f"duplicate camera name {c.name!r}", None,
                                 f"cameras[{i}].name")
            seen.add(c.name)
        object.__setattr__(self, "cameras", cams)
        object.__setattr__(self, "fps", _check_fps(self.fps))

    def __len__(self) -> int:
        return len(self.cameras)

    def __getitem__(self, i: int) -> RigCamera:
        return self.cameras[i]

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.cameras]

    def to_dict(self) -> dict:
        d = {"format": "monotrack-rig/1", "world": self.world,
             "cameras": [c.to_dict() for c in self.cameras]}
        if self.fps is not None:
            d["fps"] = self.fps
        return d


_CAMERA_KEYS = {"name", "width", "height", "fx", "fy", "cx", "cy", "dist", "cam_T_world",
                "frame_offset", "fps"}


def load_rig(path: str | Path) -> Rig:
    """Read a ``rig.json`` file.

    Format::

        {"format": "monotrack-rig/1", "world": "free text", "fps": 60,
         "cameras": [{"name": "side", "width": 640, "height": 480, "fx": ..., "fy": ...,
                      "cx": ..., "cy": ..., "dist": [k1, k2, p1, p2, k3],
                      "cam_T_world": [[r, r, r, tx], [r, r, r, ty], [r, r, r, tz], [0, 0, 0, 1]],
                      "frame_offset": 0, "fps": 60}, ...]}

    ``cam_T_world`` may also be ``{"R": 3x3, "t": [tx, ty, tz]}`` (metres); ``dist``,
    ``frame_offset`` (default 0), ``fps`` and ``world`` are optional.

    Raises
    ------
    InputError
        Naming the file and the field (``cameras[1].cam_T_world``...): unreadable file, bad
        JSON, no ``cameras`` or an empty list, a missing or unknown field, a duplicate name,
        a NaN or non-number, a matrix that is not a rotation (tolerance
        :data:`ROTATION_TOL`), a translation beyond :data:`MAX_TRANSLATION_M`, a fractional
        frame offset, and every check of ``camera.json`` (:func:`~monotrack.load_camera`).
    """
    path = Path(path)
    data = read_json(path, "rig file")
    if not isinstance(data, dict):
        raise InputError("expected a JSON object with a \"cameras\" list", path)
    unknown = set(data) - {"format", "world", "fps", "cameras"}
    if unknown:
        raise InputError("unknown field (expected format, world, fps, cameras)", path,
                         sorted(unknown)[0])
    if data.get("format", "monotrack-rig/1") != "monotrack-rig/1":
        raise InputError(f"expected \"monotrack-rig/1\", got {data['format']!r}", path, "format")
    if "cameras" not in data:
        raise InputError("missing field", path, "cameras")
    cams = data["cameras"]
    if not isinstance(cams, list) or not cams:
        raise InputError("expected a non-empty list of cameras", path, "cameras")
    world = data.get("world", "")
    if not isinstance(world, str):
        raise InputError(f"expected a string, got {world!r}", path, "world")
    out, names = [], {}
    for i, c in enumerate(cams):
        where = f"cameras[{i}]"
        if not isinstance(c, dict):
            raise InputError("expected a JSON object", path, where)
        bad = set(c) - _CAMERA_KEYS
        if bad:
            raise InputError(f"unknown field (expected {', '.join(sorted(_CAMERA_KEYS))})", path,
                             f"{where}.{sorted(bad)[0]}")
        for key in ("name", "cam_T_world"):
            if key not in c:
                raise InputError("missing field", path, f"{where}.{key}")
        name = c["name"]
        if not isinstance(name, str) or not _NAME.match(name):
            raise InputError(f"expected a name of 1-64 letters, digits, '_', '.' or '-', got "
                             f"{name!r}", path, f"{where}.name")
        if name in names:
            raise InputError(f"duplicate camera name {name!r} (also cameras[{names[name]}])",
                             path, f"{where}.name")
        names[name] = i
        try:
            intr = _validate_dict({k: v for k, v in c.items() if k in
                                   ("width", "height", "fx", "fy", "cx", "cy", "dist")}, path)
        except InputError as exc:
            raise InputError(exc.reason, path, f"{where}.{exc.field}" if exc.field else where
                             ) from None
        T = _check_pose(c["cam_T_world"], path, f"{where}.cam_T_world")
        off = c.get("frame_offset", 0)
        if isinstance(off, bool) or not isinstance(off, int):
            raise InputError(f"expected a whole number of frames (sub-frame offsets are not "
                             f"supported yet), got {off!r}", path, f"{where}.frame_offset")
        fps = c.get("fps")
        try:
            out.append(RigCamera(name, Camera(**intr), T, off, fps))
        except InputError as exc:
            raise InputError(exc.reason, path, f"{where}.{exc.field}") from None
    try:
        return Rig(tuple(out), data.get("fps"), world)
    except InputError as exc:
        raise InputError(exc.reason, path, exc.field) from None


def save_rig(rig: Rig, path: str | Path) -> None:
    """Write a rig to ``rig.json`` (the inverse of :func:`load_rig`, to the float's digits)."""
    Path(path).write_text(json.dumps(rig.to_dict(), indent=2) + "\n")
