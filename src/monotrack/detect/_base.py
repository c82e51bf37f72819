"""The detector interface: one person's 2D keypoints and segmentation mask in one image.

Pixel convention (as OpenCV and the rest of monotrack): ``(u, v)`` with the origin at the
*centre* of the top-left pixel, ``u`` to the right, ``v`` down; pixel ``(i, j)`` covers
``[i - 0.5, i + 0.5] x [j - 0.5, j + 0.5]``, the image ``[-0.5, W - 0.5] x [-0.5, H - 0.5]``.
"Left" and "right" are the *person's* sides (MediaPipe's convention), not the image's.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Protocol, runtime_checkable

import numpy as np

from monotrack.errors import InputError

__all__ = [
    "FakeDetector",
    "KeypointDetector",
    "LEG_KEYPOINTS",
    "MEDIAPIPE_POSE_NAMES",
    "PersonDetection",
    "leg_keypoints",
]

#: MediaPipe Pose's 33 landmarks in its order, snake_case (``PoseLandmark`` names, lower case).
MEDIAPIPE_POSE_NAMES: tuple[str, ...] = (
    "nose",
    "left_eye_inner", "left_eye", "left_eye_outer",
    "right_eye_inner", "right_eye", "right_eye_outer",
    "left_ear", "right_ear",
    "mouth_left", "mouth_right",
    "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow",
    "left_wrist", "right_wrist",
    "left_pinky", "right_pinky",
    "left_index", "right_index",
    "left_thumb", "right_thumb",
    "left_hip", "right_hip",
    "left_knee", "right_knee",
    "left_ankle", "right_ankle",
    "left_heel", "right_heel",
    "left_foot_index", "right_foot_index",
)


def leg_keypoints(side: str) -> Mapping[str, str]:
    """Model landmark name -> detector keypoint name for one leg (see :data:`LEG_KEYPOINTS`).

    Parameters
    ----------
    side : {"left", "right"}
        The person's side.

    Raises
    ------
    InputError
        Another side.
    """
    if side not in ("left", "right"):
        raise InputError(f"expected 'left' or 'right', got {side!r}", field="side")
    return LEG_KEYPOINTS[side]


#: For each side of the person, the model's landmark names (``hip_center``, ``knee_center``,
#: ``ankle_center``; ``heel`` and ``toe`` only for models with a foot) -> the detector's
#: keypoint names (MediaPipe Pose's; ``toe`` is its ``*_foot_index``). Read-only.
LEG_KEYPOINTS: Mapping[str, Mapping[str, str]] = MappingProxyType({
    side: MappingProxyType({
        "ankle_center": f"{side}_ankle",
        "heel": f"{side}_heel",
        "hip_center": f"{side}_hip",
        "knee_center": f"{side}_knee",
        "toe": f"{side}_foot_index",
    })
    for side in ("left", "right")
})


def _check_names(names, field_name: str = "names") -> tuple[str, ...]:
    names = tuple(names)
    if not names:
        raise InputError("expected at least one keypoint name", field=field_name)
    for i, n in enumerate(names):
        if not isinstance(n, str) or not n:
            raise InputError(f"expected a non-empty string, got {n!r}", field=f"{field_name}[{i}]")
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise InputError(f"duplicate keypoint names {dup}", field=field_name)
    return names


def _box(pixels: np.ndarray, mask: np.ndarray | None,
         image_size: tuple[int, int] | None) -> np.ndarray:
    """Bounding box (u0, v0, u1, v1) of the finite keypoints and of the mask > 0.5, clipped to
    the image when its size is known; NaN when there is neither."""
    us = [pixels[:, 0][np.isfinite(pixels[:, 0])]]
    vs = [pixels[:, 1][np.isfinite(pixels[:, 1])]]
    if mask is not None:
        rows = np.flatnonzero((mask > 0.5).any(axis=1))
        cols = np.flatnonzero((mask > 0.5).any(axis=0))
        if rows.size:
            # the covered pixels' outer edges
            us.append(np.array([cols[0] - 0.5, cols[-1] + 0.5]))
            vs.append(np.array([rows[0] - 0.5, rows[-1] + 0.5]))
    u = np.concatenate(us)
    v = np.concatenate(vs)
    if u.size == 0:
        return np.full(4, np.nan)
    box = np.array([u.min(), v.min(), u.max(), v.max()], float)
    if image_size is not None:
        w, h = image_size
        box[[0, 2]] = np.clip(box[[0, 2]], -0.5, w - 0.5)
        box[[1, 3]] = np.clip(box[[1, 3]], -0.5, h - 0.5)
    return box


@dataclass(frozen=True, eq=False)
class PersonDetection:
    """One person in one image: 2D keypoints, their confidences, a segmentation mask and the
    detector's 3D estimate of the keypoints (world landmarks).

    Parameters
    ----------
    names : tuple of str, (J,)
        Keypoint names, in the detector's order (for MediaPipe :data:`MEDIAPIPE_POSE_NAMES`).
    pixels : ndarray, (J, 2), float
        Keypoints ``(u, v)`` in pixels of the full image (origin at the centre of the top-left
        pixel). May lie outside the image (MediaPipe extrapolates hidden joints); NaN (both
        coordinates) for a keypoint the detector did not give, whose confidence is then 0.
    confidence : ndarray, (J,), float in [0, 1]
        How sure the detector is that the keypoint is there and visible (MediaPipe's
        ``visibility``).
    mask : ndarray, (H, W), float32 in [0, 1], or None
        The person's segmentation, probability per pixel of the full image; None when the
        detector does not segment.
    box : ndarray, (4,), float, optional
        ``(u0, v0, u1, v1)`` pixels: the bounding box of the finite keypoints and of the mask's
        pixels above 0.5, clipped to the image when ``image_size`` or a mask gives its size.
        Computed when not given.
    image_size : (int, int), optional
        ``(W, H)`` of the image (taken from the mask when there is one).
    world : ndarray, (J, 3), float64, metres, or None
        The detector's own 3D estimate of each keypoint relative to the person (MediaPipe's
        ``pose_world_landmarks``): origin midway between the hips, axes aligned with the
        camera's, ``x`` right, ``y`` down, ``z`` away from the camera (larger ``z`` is
        farther). A learned monocular estimate, not a measurement. A NaN row (all three) for a
        keypoint without one; None when the detector gives none.

    Raises
    ------
    InputError
        Inconsistent shapes, confidences outside [0, 1] or NaN, a mask outside [0, 1], world
        points that are infinite or partly NaN.
    """

    names: tuple[str, ...]
    pixels: np.ndarray
    confidence: np.ndarray
    mask: np.ndarray | None = None
    box: np.ndarray | None = None
    image_size: tuple[int, int] | None = field(default=None)
    world: np.ndarray | None = None

    def __post_init__(self):
        names = _check_names(self.names)
        j = len(names)
        pixels = np.array(self.pixels, dtype=float)
        if pixels.shape != (j, 2):
            raise InputError(f"expected shape ({j}, 2), got {pixels.shape}", field="pixels")
        if np.isinf(pixels).any() or (np.isnan(pixels[:, 0]) != np.isnan(pixels[:, 1])).any():
            raise InputError("expected finite (u, v) or NaN for both", field="pixels")
        conf = np.array(self.confidence, dtype=float)
        if conf.shape != (j,):
            raise InputError(f"expected shape ({j},), got {conf.shape}", field="confidence")
        if not np.isfinite(conf).all() or (conf < 0).any() or (conf > 1).any():
            raise InputError("expected values in [0, 1]", field="confidence")
        size = None if self.image_size is None else tuple(int(s) for s in self.image_size)
        mask = self.mask
        if mask is not None:
            mask = np.asarray(mask, dtype=np.float32)
            if mask.ndim != 2 or mask.size == 0:
                raise InputError(f"expected an (H, W) array, got shape {mask.shape}",
                                 field="mask")
            if size is not None and mask.shape != (size[1], size[0]):
                raise InputError(f"expected shape (H, W) = ({size[1]}, {size[0]}), got "
                                 f"{mask.shape}", field="mask")
            if not np.isfinite(mask).all() or mask.min() < 0 or mask.max() > 1:
                raise InputError("expected values in [0, 1]", field="mask")
            size = (mask.shape[1], mask.shape[0])
        box = _box(pixels, mask, size) if self.box is None else np.array(self.box, float)
        if box.shape != (4,):
            raise InputError(f"expected shape (4,), got {box.shape}", field="box")
        world = self.world
        if world is not None:
            try:
                world = np.array(world, dtype=np.float64)
            except (TypeError, ValueError):
                raise InputError(f"expected a ({j}, 3) array of numbers (metres)",
                                 field="world") from None
            if world.shape != (j, 3):
                raise InputError(f"expected shape ({j}, 3) (keypoints, xyz), got "
                                 f"{world.shape}", field="world")
            if np.isinf(world).any():
                raise InputError("expected finite (x, y, z) metres, got infinite values",
                                 field="world")
            nan = np.isnan(world)
            if (nan.any(axis=1) != nan.all(axis=1)).any():
                rows = np.flatnonzero(nan.any(axis=1) != nan.all(axis=1))
                raise InputError(f"expected each row all finite or all NaN; rows "
                                 f"{rows.tolist()} are partly NaN", field="world")
        for k, v in (("names", names), ("pixels", pixels), ("confidence", conf), ("mask", mask),
                     ("box", box), ("image_size", size), ("world", world)):
            object.__setattr__(self, k, v)

    def index(self, name: str) -> int:
        """Position of keypoint ``name`` in :attr:`names`; InputError naming ``name`` if absent."""
        try:
            return self.names.index(name)
        except ValueError:
            raise InputError(f"no keypoint {name!r}; the detector's are {', '.join(self.names)}",
                             field="name") from None

    def keypoint(self, name: str) -> tuple[np.ndarray, float]:
        """One keypoint: ``(pixel (2,) (u, v), confidence)``.

        Raises
        ------
        InputError
            A name the detector does not have (the field named is ``name``).
        """
        i = self.index(name)
        return self.pixels[i].copy(), float(self.confidence[i])

    def mask_at(self, pixels, method: str = "linear") -> np.ndarray:
        """The mask sampled at pixels.

        Parameters
        ----------
        pixels : array_like, (N, 2) or (2,)
            ``(u, v)`` pixels of the full image.
        method : {"linear", "nearest"}
            Bilinear interpolation between pixel centres (edge pixels extended to the image's
            border) or the value of the pixel containing the point.

        Returns
        -------
        ndarray, (N,) or scalar, float
            Mask values in [0, 1]; 0 outside the image ``[-0.5, W - 0.5] x [-0.5, H - 0.5]`` and
            at NaN pixels.

        Raises
        ------
        InputError
            No mask in this detection, a wrong shape or method.
        """
        if self.mask is None:
            raise InputError("this detection has no segmentation mask", field="mask")
        if method not in ("linear", "nearest"):
            raise InputError(f"expected 'linear' or 'nearest', got {method!r}", field="method")
        p = np.asarray(pixels, dtype=float)
        single = p.shape == (2,)
        p = p.reshape(-1, 2) if single else p
        if p.ndim != 2 or p.shape[1] != 2:
            raise InputError(f"expected shape (N, 2), got {np.shape(pixels)}", field="pixels")
        h, w = self.mask.shape
        u, v = p[:, 0], p[:, 1]
        with np.errstate(invalid="ignore"):
            inside = (u >= -0.5) & (u <= w - 0.5) & (v >= -0.5) & (v <= h - 0.5)
        out = np.zeros(len(p))
        ui, vi = u[inside], v[inside]
        m = self.mask
        if method == "nearest":
            c = np.clip(np.floor(ui + 0.5).astype(int), 0, w - 1)
            r = np.clip(np.floor(vi + 0.5).astype(int), 0, h - 1)
            out[inside] = m[r, c]
        else:
            uc = np.clip(ui, 0.0, w - 1.0)
            vc = np.clip(vi, 0.0, h - 1.0)
            c0 = np.minimum(np.floor(uc).astype(int), max(w - 2, 0))
            r0 = np.minimum(np.floor(vc).astype(int), max(h - 2, 0))
            c1 = np.minimum(c0 + 1, w - 1)
            r1 = np.minimum(r0 + 1, h - 1)
            a = uc - c0
            b = vc - r0
            out[inside] = ((1 - a) * (1 - b) * m[r0, c0] + a * (1 - b) * m[r0, c1]
                           + (1 - a) * b * m[r1, c0] + a * b * m[r1, c1])
        return float(out[0]) if single else out


@runtime_checkable
class KeypointDetector(Protocol):
    """What a 2D person detector implements (MediaPipe Pose is :class:`MediaPipePose`).

    Attributes
    ----------
    names : tuple of str
        The keypoint names, in the order of :attr:`PersonDetection.pixels`.

    An implementation may also have a ``description`` string (name, version, settings), stored
    in ``detections.npz``; the class name is stored otherwise.
    """

    names: tuple[str, ...]

    def __call__(self, image: np.ndarray) -> PersonDetection | None:
        """Detect the person in the next frame.

        Parameters
        ----------
        image : ndarray, (H, W, 3) uint8 BGR or (H, W) uint8 grey
            Consecutive calls are consecutive frames of a video (a detector may track).

        Returns
        -------
        PersonDetection or None
            None when no person is found.
        """
        ...

    def reset(self) -> None:
        """Forget the temporal state (after a cut, before another video)."""
        ...


class FakeDetector:
    """A detector replaying given arrays: for tests, and for keypoints from another tool.

    The i-th call returns frame i's detection (whatever the image), :meth:`detect` any frame.
    A frame whose keypoints are all NaN is "no person" (None).

    Parameters
    ----------
    pixels : array_like, (F, J, 2), float
        Keypoints ``(u, v)`` per frame, pixels of the full image; NaN where absent.
    confidence : array_like, (F, J), float in [0, 1]
        0 where the pixels are NaN.
    masks : array_like, (F, H, W), float in [0, 1], optional
        Segmentation masks at full image size.
    names : sequence of str, (J,), optional
        Keypoint names; default :data:`MEDIAPIPE_POSE_NAMES` (then J must be 33).
    image_size : (int, int), optional
        ``(W, H)``; taken from the masks when given. Checked against the images passed in.
    description : str, optional
        Stored as the detector's name in ``detections.npz`` (default ``"fake"``).
    world : array_like, (F, J, 3), float, metres, optional
        World landmarks per frame (see :attr:`PersonDetection.world`); a frame whose rows are
        all NaN gives ``world=None``.

    Raises
    ------
    InputError
        Inconsistent shapes or values (the field is named).
    """

    def __init__(self, pixels, confidence, masks=None, names=None, image_size=None,
                 description: str = "fake", world=None):
        pixels = np.array(pixels, dtype=float)
        if pixels.ndim != 3 or pixels.shape[2] != 2:
            raise InputError(f"expected shape (F, J, 2), got {pixels.shape}", field="pixels")
        f, j, _ = pixels.shape
        names = MEDIAPIPE_POSE_NAMES if names is None else tuple(names)
        if len(names) != j:
            raise InputError(f"expected {j} names (the pixels' J), got {len(names)}",
                             field="names")
        self.names = _check_names(names)
        conf = np.array(confidence, dtype=float)
        if conf.shape != (f, j):
            raise InputError(f"expected shape ({f}, {j}), got {conf.shape}", field="confidence")
        if masks is not None:
            masks = np.asarray(masks, dtype=np.float32)
            if masks.ndim != 3 or masks.shape[0] != f:
                raise InputError(f"expected shape ({f}, H, W), got {masks.shape}",
                                 field="masks")
            size = (masks.shape[2], masks.shape[1])
            if image_size is not None and tuple(image_size) != size:
                raise InputError(f"expected (W, H) = {size} (the masks'), got "
                                 f"{tuple(image_size)}", field="image_size")
            image_size = size
        self.image_size = None if image_size is None else tuple(int(s) for s in image_size)
        if world is not None:
            world = np.array(world, dtype=float)
            if world.shape != (f, j, 3):
                raise InputError(f"expected shape ({f}, {j}, 3), got {world.shape}",
                                 field="world")
        self.description = str(description)
        self._pixels, self._confidence, self._masks = pixels, conf, masks
        self._world = world
        self.n_frames = f
        self.position = 0
        # validate every frame now, not at the first call that reaches it
        self._detections = [self._make(i) for i in range(f)]

    def _make(self, i: int) -> PersonDetection | None:
        p = self._pixels[i]
        if np.isnan(p).all():
            return None
        world = None
        if self._world is not None and not np.isnan(self._world[i]).all():
            world = self._world[i]
        try:
            return PersonDetection(self.names, p, self._confidence[i],
                                   None if self._masks is None else self._masks[i],
                                   image_size=self.image_size, world=world)
        except InputError as exc:
            raise InputError(exc.reason, field=f"{exc.field}[{i}]") from None

    def detect(self, frame_index: int) -> PersonDetection | None:
        """Frame ``frame_index``'s detection (None: no person); InputError outside 0..F-1."""
        if not 0 <= int(frame_index) < self.n_frames:
            raise InputError(f"expected a frame in 0..{self.n_frames - 1}, got {frame_index}",
                             field="frame_index")
        return self._detections[int(frame_index)]

    def __call__(self, image: np.ndarray | None = None) -> PersonDetection | None:
        """The next frame's detection; ``image`` is only checked against ``image_size``."""
        if image is not None and self.image_size is not None:
            hw = tuple(np.shape(image)[:2])
            if hw != (self.image_size[1], self.image_size[0]):
                raise InputError(f"expected an image of {self.image_size[0]}x"
                                 f"{self.image_size[1]} px, got {hw[1]}x{hw[0]}", field="image")
        if self.position >= self.n_frames:
            raise InputError(f"called for frame {self.position} but holds {self.n_frames} frames",
                             field="frame_index")
        det = self._detections[self.position]
        self.position += 1
        return det

    def reset(self) -> None:
        """No temporal state to forget (the replay position is kept; see :meth:`rewind`)."""

    def rewind(self, position: int = 0) -> None:
        """Make the next call return frame ``position``."""
        self.position = int(position)
