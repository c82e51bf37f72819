"""Detections of a whole video: :func:`detect_video`, and ``detections.npz`` (writer and reader).

``detections.npz`` (numpy ``savez_compressed``, read with ``allow_pickle=False``):

============== ============= ======== ==================================================
array          shape         dtype    meaning
============== ============= ======== ==================================================
``names``      (J,)          str      keypoint names, the detector's order
``frames``     (F,)          int64    frame indices, strictly increasing, >= 0
``pixels``     (F, J, 2)     float64  ``(u, v)`` full-image pixels; NaN where no keypoint
``confidence`` (F, J)        float64  in [0, 1]; 0 where the pixels are NaN
``masks``      (F, h, w)     uint8    person mask x 255 at ``mask_scale``; (0, 0, 0): none
``mask_scale`` ()            float64  stored / full size: h = round(H s), w = round(W s)
``image_size`` (2,)          int64    ``(W, H)`` of the video's frames
``detector``   ()            str      detector name, version and settings
============== ============= ======== ==================================================

A frame with no person has all its pixels NaN, confidences 0 and a zero mask.
"""

from __future__ import annotations

import os
import sys
import tempfile
import zipfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from monotrack.detect._base import KeypointDetector, PersonDetection, _check_names
from monotrack.errors import InputError

__all__ = ["DetectionTrack", "MASK_SIDE", "detect_video", "load_detections", "save_detections"]

#: Longest side (pixels) of the masks stored in detections.npz (never upsampled).
MASK_SIDE = 256

_FIELDS = ("names", "frames", "pixels", "confidence", "masks", "mask_scale", "image_size",
           "detector")


def mask_shape(image_size: tuple[int, int], scale: float) -> tuple[int, int]:
    """Stored mask shape ``(h, w)`` for an image ``(W, H)`` at ``scale``."""
    w, h = image_size
    return max(1, round(h * scale)), max(1, round(w * scale))


@dataclass(frozen=True, eq=False)
class DetectionTrack:
    """One person's keypoints (and mask) on the frames of a video.

    Parameters
    ----------
    names : tuple of str, (J,)
    frames : ndarray, (F,), int64
        Frame indices, strictly increasing.
    pixels : ndarray, (F, J, 2), float64
        Full-image pixels ``(u, v)``, origin at the centre of the top-left pixel; NaN where no
        keypoint (all of a frame's when no person).
    confidence : ndarray, (F, J), float64 in [0, 1]
        0 where the pixels are NaN.
    masks : ndarray, (F, h, w), uint8, or None
        Person masks x 255 at the reduced resolution ``mask_scale``; None without masks.
    mask_scale : float
        Stored mask size / image size (0 without masks).
    image_size : (int, int)
        ``(W, H)`` of the frames.
    detector : str
        The detector's name, version and settings.
    """

    names: tuple[str, ...]
    frames: np.ndarray
    pixels: np.ndarray
    confidence: np.ndarray
    masks: np.ndarray | None
    mask_scale: float
    image_size: tuple[int, int]
    detector: str

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def found(self) -> np.ndarray:
        """(F,) bool: a person was found on the frame."""
        return ~np.isnan(self.pixels).all(axis=(1, 2))

    def position(self, frame: int) -> int:
        """Row of frame index ``frame``; InputError (field ``frame``) when it is not stored."""
        i = int(np.searchsorted(self.frames, frame))
        if i >= len(self.frames) or self.frames[i] != frame:
            raise InputError(f"frame {frame} is not in the detections (frames "
                             f"{self.frames[0] if len(self.frames) else '-'}.."
                             f"{self.frames[-1] if len(self.frames) else '-'})", field="frame")
        return i

    def mask(self, frame: int) -> np.ndarray | None:
        """Frame ``frame``'s mask at full image size, (H, W) float32 in [0, 1] (cv2.resize,
        INTER_LINEAR); None without masks."""
        if self.masks is None:
            return None
        w, h = self.image_size
        m = self.masks[self.position(frame)].astype(np.float32) / np.float32(255.0)
        if m.shape != (h, w):
            m = cv2.resize(m, (w, h), interpolation=cv2.INTER_LINEAR)
        return np.clip(m, 0.0, 1.0)

    def detection(self, frame: int) -> PersonDetection | None:
        """Frame ``frame``'s detection (mask upsampled to the image size); None: no person.

        Raises
        ------
        InputError
            A frame index not in :attr:`frames`.
        """
        i = self.position(frame)
        if np.isnan(self.pixels[i]).all():
            return None
        return PersonDetection(self.names, self.pixels[i], self.confidence[i], self.mask(frame),
                               image_size=self.image_size)


def _progress(iterable, total, enabled):
    if not enabled:
        return iterable
    from tqdm import tqdm

    return tqdm(iterable, total=total, unit="frame", desc="detect", file=sys.stderr,
                dynamic_ncols=True)


def _shrink_mask(mask: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    h, w = shape
    m = mask if mask.shape == shape else cv2.resize(mask, (w, h), interpolation=cv2.INTER_AREA)
    return np.clip(np.rint(m * 255.0), 0, 255).astype(np.uint8)


def detect_video(frames: Iterable[tuple[int, np.ndarray]], detector: KeypointDetector, *,
                 progress: bool = True, total: int | None = None,
                 mask_side: int = MASK_SIDE) -> DetectionTrack:
    """Run a detector on every frame of a video.

    Parameters
    ----------
    frames : iterable of (int, ndarray)
        ``(frame index, image)``, indices strictly increasing; images (H, W, 3) uint8 BGR (or
        (H, W) grey, for detectors that take it), all of one size.
    detector : KeypointDetector
        Called once per frame, in order; :meth:`~KeypointDetector.reset` first.
    progress : bool
        A tqdm progress bar on stderr.
    total : int, optional
        Frame count for the bar (default ``len(frames)`` when it has one).
    mask_side : int
        Longest side of the stored masks (default :data:`MASK_SIDE`; smaller images are kept
        at full size).

    Returns
    -------
    DetectionTrack
        Masks stored when the detector returned at least one; a frame whose detection has no
        mask then stores a zero mask.

    Raises
    ------
    InputError
        No frames, frames of different sizes, non-increasing indices, or a detection whose names
        or size differ from the detector's / the image's.
    """
    names = _check_names(detector.names, "detector.names")
    if total is None and hasattr(frames, "__len__"):
        total = len(frames)
    detector.reset()
    idx, pix, conf, masks = [], [], [], []
    size = None
    scale = None
    any_mask = False
    for index, image in _progress(frames, total, progress):
        image = np.asarray(image)
        hw = image.shape[:2]
        if size is None:
            size = (hw[1], hw[0])
            scale = min(1.0, mask_side / max(size))
            mshape = mask_shape(size, scale)
        elif (hw[1], hw[0]) != size:
            raise InputError(f"frame {index} is {hw[1]}x{hw[0]} px, the first was "
                             f"{size[0]}x{size[1]}", field="frames")
        if idx and index <= idx[-1]:
            raise InputError(f"frame indices must increase: {index} after {idx[-1]}",
                             field="frames")
        det = detector(image)
        idx.append(int(index))
        if det is None:
            pix.append(np.full((len(names), 2), np.nan))
            conf.append(np.zeros(len(names)))
            masks.append(None)
            continue
        if tuple(det.names) != names:
            raise InputError("the detection's keypoint names differ from the detector's",
                             field="detector.names")
        pix.append(det.pixels)
        conf.append(np.where(np.isnan(det.pixels[:, 0]), 0.0, det.confidence))
        if det.mask is not None:
            if det.mask.shape != hw:
                raise InputError(f"frame {index}: mask of shape {det.mask.shape}, image "
                                 f"{hw}", field="mask")
            any_mask = True
            masks.append(_shrink_mask(det.mask, mshape))
        else:
            masks.append(None)
    if size is None:
        raise InputError("no frames to detect in", field="frames")
    stored = None
    if any_mask:
        stored = np.stack([np.zeros(mshape, np.uint8) if m is None else m for m in masks])
    return DetectionTrack(names, np.array(idx, np.int64), np.array(pix, np.float64),
                          np.array(conf, np.float64), stored, float(scale) if any_mask else 0.0,
                          size, str(getattr(detector, "description", None)
                                    or type(detector).__name__))


def save_detections(path: str | Path, track: DetectionTrack) -> Path:
    """Write ``detections.npz`` atomically (a temporary file beside it, then ``os.replace``).

    Parameters
    ----------
    path : str or Path
        The file to write (any name; ``.npz`` is not appended).
    track : DetectionTrack

    Returns
    -------
    Path

    Raises
    ------
    InputError
        The folder does not exist, or the track is inconsistent (checked as on reading).
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise InputError("the folder to write into does not exist", path)
    arrays = {
        "names": np.array(track.names, dtype=str),
        "frames": np.asarray(track.frames, np.int64),
        "pixels": np.asarray(track.pixels, np.float64),
        "confidence": np.asarray(track.confidence, np.float64),
        "masks": (np.zeros((0, 0, 0), np.uint8) if track.masks is None
                  else np.asarray(track.masks, np.uint8)),
        "mask_scale": np.array(float(track.mask_scale)),
        "image_size": np.array(track.image_size, np.int64),
        "detector": np.array(str(track.detector)),
    }
    _validate(arrays, path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path


def load_detections(path: str | Path) -> DetectionTrack:
    """Read and validate ``detections.npz``.

    Raises
    ------
    InputError
        Unreadable or not an npz file, a missing field, a wrong dtype or shape, NaN or out of
        range values, inconsistent NaNs / confidences — naming the file and the field.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            files = set(z.files)
            missing = [f for f in _FIELDS if f not in files]
            if missing:
                raise InputError("missing array (expected " + ", ".join(_FIELDS) + ")", path,
                                 missing[0])
            arrays = {}
            for f in _FIELDS:
                try:
                    arrays[f] = z[f]
                except ValueError:  # an object array (pickled)
                    raise InputError("object arrays are not accepted; expected a plain array",
                                     path, f) from None
    except InputError:
        raise
    except FileNotFoundError:
        raise InputError("no such detections file", path) from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise InputError(f"not a readable .npz file ({exc})", path) from None
    return _validate(arrays, path)


def _validate(a: dict, path: Path) -> DetectionTrack:
    """Every field of detections.npz checked; the track, or InputError naming the field."""
    def fail(field, msg):
        raise InputError(msg, path, field)

    names = a["names"]
    if names.dtype.kind != "U" or names.ndim != 1:
        fail("names", f"expected a 1-D string array, got {names.dtype} {names.shape}")
    try:
        names = _check_names([str(n) for n in names])
    except InputError as exc:
        fail(exc.field, exc.reason)
    j = len(names)
    frames = a["frames"]
    if frames.dtype.kind not in "iu" or frames.ndim != 1:
        fail("frames", f"expected a 1-D integer array, got {frames.dtype} {frames.shape}")
    f = len(frames)
    if f and (frames.min() < 0 or (np.diff(frames) <= 0).any()):
        fail("frames", "expected strictly increasing indices >= 0")
    pixels = a["pixels"]
    if pixels.dtype.kind != "f" or pixels.shape != (f, j, 2):
        fail("pixels", f"expected float ({f}, {j}, 2) (frames, names, uv), got {pixels.dtype} "
                       f"{pixels.shape}")
    if np.isinf(pixels).any():
        fail("pixels", "infinite values")
    nan = np.isnan(pixels)
    if (nan[..., 0] != nan[..., 1]).any():
        fail("pixels", "u and v must be NaN together")
    conf = a["confidence"]
    if conf.dtype.kind != "f" or conf.shape != (f, j):
        fail("confidence", f"expected float ({f}, {j}), got {conf.dtype} {conf.shape}")
    if not np.isfinite(conf).all():
        fail("confidence", "NaN or infinite values")
    if (conf < 0).any() or (conf > 1).any():
        fail("confidence", "expected values in [0, 1]")
    if (conf[nan[..., 0]] != 0).any():
        fail("confidence", "expected 0 where the pixels are NaN")
    size = a["image_size"]
    if size.dtype.kind not in "iu" or size.shape != (2,) or (size <= 0).any():
        fail("image_size", f"expected 2 positive integers (W, H), got {size.dtype} {size}")
    size = (int(size[0]), int(size[1]))
    scale = a["mask_scale"]
    if scale.dtype.kind != "f" or scale.shape != () or not np.isfinite(scale):
        fail("mask_scale", f"expected a finite float scalar, got {scale.dtype} {scale.shape}")
    scale = float(scale)
    masks = a["masks"]
    if masks.dtype != np.uint8 or masks.ndim != 3:
        fail("masks", f"expected a uint8 (F, h, w) array, got {masks.dtype} {masks.shape}")
    if masks.shape == (0, 0, 0):
        if scale != 0.0:
            fail("mask_scale", f"expected 0 without masks, got {scale}")
        masks = None
    else:
        if not 0.0 < scale <= 1.0:
            fail("mask_scale", f"expected a scale in (0, 1], got {scale}")
        expected = (f, *mask_shape(size, scale))
        if masks.shape != expected:
            fail("masks", f"expected shape {expected} (frames and image_size x mask_scale), "
                          f"got {masks.shape}")
    det = a["detector"]
    if det.dtype.kind != "U" or det.shape != ():
        fail("detector", f"expected a string scalar, got {det.dtype} {det.shape}")
    return DetectionTrack(names, frames.astype(np.int64), pixels.astype(np.float64),
                          conf.astype(np.float64), masks, scale, size, str(det))
