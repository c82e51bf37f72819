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
``boxes``      (F, 4)        float64  optional: the person box ``(u0, v0, u1, v1)`` that chose
                                      each frame's crop (:func:`detect_video` with ``box``);
                                      NaN rows before the box's frame; absent without a box
``world``      (F, J, 3)     float64  optional: the detector's world landmarks, metres, origin
                                      between the hips, x right, y down, z away from the
                                      camera; a row all NaN or all finite, a frame all NaN
                                      without them; absent when the detector gave none
============== ============= ======== ==================================================

A frame with no person has all its pixels NaN, confidences 0, a zero mask and NaN world
landmarks. Files written before ``boxes`` or ``world`` existed load with ``boxes=None`` /
``world=None``.
"""

from __future__ import annotations

import sys
import zipfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from monotrack.detect._base import KeypointDetector, PersonDetection, _check_names
from monotrack.errors import InputError, check_readable_file

__all__ = ["BOX_MARGIN", "CROP_SIDE", "DetectionTrack", "MASK_SIDE", "box_crop", "detect_video",
           "load_detections", "save_detections"]

#: Longest side (pixels) of the masks stored in detections.npz (never upsampled).
MASK_SIDE = 256

#: Person box -> detector crop: each side grown by this fraction of the box's longer side.
BOX_MARGIN = 0.25
#: Weight of the new frame's keypoint box when the person box follows the detection (the rest is
#: the previous box): exponential smoothing of the four edges.
BOX_SMOOTHING = 0.5
#: A frame where the person is lost grows the box by this fraction of its longer side, each side.
BOX_WIDEN = 0.05
#: ... but a lost person's box grows to at most this many times the longer side of the last box
#: that followed the person (then it is kept as it is).
BOX_MAX_GROWTH = 2.0
#: Keypoints at or above this confidence make the box that follows the person ...
BOX_MIN_CONFIDENCE = 0.5
#: ... and fewer of them than this count as "lost" (the box is kept and widened).
BOX_MIN_KEYPOINTS = 4
#: Smallest crop side (pixels of the full image).
MIN_CROP = 32
#: Side (pixels) of the square image the detector is given with a box: the crop resized. A
#: constant size because MediaPipe's mask smoothing refuses an input whose size changes; 512
#: keeps a 1080p person near its own resolution (the landmark network sees 256 x 256).
CROP_SIDE = 512

_FIELDS = ("names", "frames", "pixels", "confidence", "masks", "mask_scale", "image_size",
           "detector")
#: Arrays a file may lack (older files): loaded as None.
_OPTIONAL = ("boxes", "world")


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
    boxes : ndarray, (F, 4), float64, or None
        The person box ``(u0, v0, u1, v1)`` (pixels of the full image, the rows of
        :func:`detect_video`'s ``box`` following the person) from which each frame's crop was
        made; a NaN row for a frame before the box's frame; None when the detector saw whole
        frames.
    world : ndarray, (F, J, 3), float64, metres, or None
        The detector's world landmarks per frame (:attr:`PersonDetection.world`: origin midway
        between the hips, ``x`` right, ``y`` down, ``z`` away from the camera); NaN rows where a
        keypoint has none, a frame all NaN when there is no person or the detector gave no
        world landmarks; None when it gave none on any frame.
    """

    names: tuple[str, ...]
    frames: np.ndarray
    pixels: np.ndarray
    confidence: np.ndarray
    masks: np.ndarray | None
    mask_scale: float
    image_size: tuple[int, int]
    detector: str
    boxes: np.ndarray | None = None
    world: np.ndarray | None = None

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
        """Frame ``frame``'s detection (mask upsampled to the image size, ``world`` the frame's
        world landmarks or None when it has none); None: no person.

        Raises
        ------
        InputError
            A frame index not in :attr:`frames`.
        """
        i = self.position(frame)
        if np.isnan(self.pixels[i]).all():
            return None
        world = None
        if self.world is not None and not np.isnan(self.world[i]).all():
            world = self.world[i]
        return PersonDetection(self.names, self.pixels[i], self.confidence[i], self.mask(frame),
                               image_size=self.image_size, world=world)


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


def _check_box(box, size: tuple[int, int], field: str = "box") -> np.ndarray:
    """A person box ``(u0, v0, u1, v1)`` as (4,) float, clipped to the image; InputError for a
    malformed box or one outside the image."""
    b = np.array(box, dtype=float).reshape(-1)
    if b.shape != (4,) or not np.isfinite(b).all():
        raise InputError(f"expected 4 finite numbers (u0, v0, u1, v1), got {box!r}", field=field)
    if b[2] <= b[0] or b[3] <= b[1]:
        raise InputError(f"expected u0 < u1 and v0 < v1, got {tuple(b)}", field=field)
    w, h = size
    out = np.array([max(b[0], -0.5), max(b[1], -0.5), min(b[2], w - 0.5), min(b[3], h - 0.5)])
    if out[2] <= out[0] or out[3] <= out[1]:
        raise InputError(f"the box {tuple(b)} lies outside the {w}x{h} image", field=field)
    return out


def _grow(box: np.ndarray, fraction: float, size: tuple[int, int] | None) -> np.ndarray:
    """The box with each side moved out by ``fraction`` of its longer side, clipped to the
    image ``[-0.5, W - 0.5] x [-0.5, H - 0.5]`` when its size ``(W, H)`` is given."""
    d = fraction * max(box[2] - box[0], box[3] - box[1])
    out = np.array([box[0] - d, box[1] - d, box[2] + d, box[3] + d])
    if size is not None:
        w, h = size
        out = np.array([max(out[0], -0.5), max(out[1], -0.5),
                        min(out[2], w - 0.5), min(out[3], h - 0.5)])
    return out


def box_crop(box, margin: float = BOX_MARGIN) -> tuple[int, int, int]:
    """The square region of the image the detector sees for a person box.

    Parameters
    ----------
    box : array_like, (4,), float
        ``(u0, v0, u1, v1)`` pixels of the full image (origin at the centre of the top-left
        pixel: pixel ``(i, j)`` covers ``[i - 0.5, i + 0.5] x [j - 0.5, j + 0.5]``).
    margin : float
        Each side of the box grown by this fraction of its longer side (a thin, side-on person
        keeps room for a swinging arm or a step).

    Returns
    -------
    (c0, r0, side) : int
        The square of pixel columns ``c0 .. c0 + side - 1`` and rows ``r0 .. r0 + side - 1``
        centred on the box, ``side`` the grown box's longer side rounded up (at least
        :data:`MIN_CROP`). It may reach outside the image: those pixels are given to the
        detector black.
    """
    g = _grow(np.asarray(box, float), margin, None)
    side = max(MIN_CROP, int(np.ceil(max(g[2] - g[0], g[3] - g[1]))))
    # the square spans u in [c0 - 0.5, c0 + side - 0.5]: its centre is c0 + side / 2 - 0.5
    c0 = int(np.floor(0.5 * (g[0] + g[2]) + 0.5 - 0.5 * side + 0.5))
    r0 = int(np.floor(0.5 * (g[1] + g[3]) + 0.5 - 0.5 * side + 0.5))
    return c0, r0, side


def _crop_map(crop: tuple[int, int, int], out_side: int) -> np.ndarray:
    """(2, 3) affine map full-image pixel -> detector-input pixel of a crop resized to
    ``out_side`` (edges onto edges, as cv2.resize: ``u' = (u - c0 + 0.5) k - 0.5``,
    ``k = out_side / side``)."""
    c0, r0, side = crop
    k = out_side / side
    return np.array([[k, 0.0, (0.5 - c0) * k - 0.5], [0.0, k, (0.5 - r0) * k - 0.5]])


def _crop_image(image: np.ndarray, crop: tuple[int, int, int], out_side: int) -> np.ndarray:
    """The crop's pixels resized to ``out_side`` x ``out_side`` (INTER_LINEAR; black outside
    the image)."""
    return cv2.warpAffine(image, _crop_map(crop, out_side), (out_side, out_side),
                          flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def _longer(box: np.ndarray) -> float:
    return float(max(box[2] - box[0], box[3] - box[1]))


def _follow(box: np.ndarray, det: PersonDetection | None, size: tuple[int, int],
            smoothing: float, widen: float, limit: float) -> tuple[np.ndarray, bool]:
    """The next frame's person box, and whether it followed the detection.

    The box of ``det``'s confident keypoints smoothed with the current one; when the person is
    lost (no detection, too few confident keypoints), the current box widened by ``widen`` of
    its longer side each way, as long as that side stays within ``limit`` pixels.
    """
    if det is not None:
        ok = np.isfinite(det.pixels[:, 0]) & (det.confidence >= BOX_MIN_CONFIDENCE)
        if ok.sum() >= BOX_MIN_KEYPOINTS:
            p = det.pixels[ok]
            w, h = size
            new = np.array([p[:, 0].min(), p[:, 1].min(), p[:, 0].max(), p[:, 1].max()])
            new[[0, 2]] = np.clip(new[[0, 2]], -0.5, w - 0.5)
            new[[1, 3]] = np.clip(new[[1, 3]], -0.5, h - 0.5)
            out = smoothing * new + (1.0 - smoothing) * box
            if out[2] > out[0] and out[3] > out[1]:
                return out, True
    grown = _grow(box, widen, size)
    return (grown if _longer(grown) <= limit else box), False


def _uncrop(det: PersonDetection, crop: tuple[int, int, int], out_side: int,
            size: tuple[int, int], index) -> PersonDetection:
    """A detection made on a resized crop, in full-image pixels; its mask resampled into the
    image (INTER_LINEAR; 0 outside the crop); its world landmarks (person-centred metres) as
    they are."""
    c0, r0, side = crop
    s = side / out_side
    pixels = (det.pixels + 0.5) * s - 0.5 + (c0, r0)
    w, h = size
    mask = None
    if det.mask is not None:
        if det.mask.shape != (out_side, out_side):
            raise InputError(f"frame {index}: mask of shape {det.mask.shape}, the detector's "
                             f"input {(out_side, out_side)}", field="mask")
        mask = np.zeros((h, w), np.float32)
        x0, y0 = max(c0, 0), max(r0, 0)
        x1, y1 = min(c0 + side, w), min(r0 + side, h)
        if x1 > x0 and y1 > y0:
            m = _crop_map(crop, out_side)
            m[:, 2] += m[:, :2] @ (x0, y0)  # dst pixel (0, 0) is the image's (x0, y0)
            mask[y0:y1, x0:x1] = cv2.warpAffine(
                np.ascontiguousarray(det.mask, np.float32), m, (x1 - x0, y1 - y0),
                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
        mask = np.clip(mask, 0.0, 1.0)
    return PersonDetection(det.names, pixels, det.confidence, mask, image_size=(w, h),
                           world=det.world)


def detect_video(frames: Iterable[tuple[int, np.ndarray]], detector: KeypointDetector, *,
                 progress: bool = True, total: int | None = None,
                 mask_side: int = MASK_SIDE, box=None, box_frame: int | None = None,
                 box_margin: float = BOX_MARGIN, box_smoothing: float = BOX_SMOOTHING,
                 box_widen: float = BOX_WIDEN, crop_side: int = CROP_SIDE) -> DetectionTrack:
    """Run a detector on every frame of a video, optionally on the person in a box.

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
    box : array_like, (4,), float, optional
        ``(u0, v0, u1, v1)`` full-image pixels around the person to follow, on frame
        ``box_frame`` (a detector such as MediaPipe Pose follows one person, not always the one
        wanted). Each frame the detector sees only :func:`box_crop` of the box (the square
        around the box grown by ``box_margin`` of its longer side each way, black beyond the
        image) resized to ``crop_side`` x ``crop_side``; its keypoints and mask come back in
        full-image pixels and size. The box then follows the detection: the
        box of its keypoints with confidence >= :data:`BOX_MIN_CONFIDENCE`, smoothed
        (``box_smoothing`` x new + (1 - ``box_smoothing``) x old, edge by edge); on a frame
        where the person is lost (no detection, fewer than :data:`BOX_MIN_KEYPOINTS` confident
        keypoints) the box is kept and grown by ``box_widen`` of its longer side each way, up to
        :data:`BOX_MAX_GROWTH` (2) times the longer side of the last box that followed the
        person. Clipped to the image. The boxes are returned (:attr:`DetectionTrack.boxes`).
    box_frame : int, optional
        The frame index at which ``box`` is given (default: the first frame). Frames before it
        are not shown to the detector and are stored as "no person" (NaN box row).
    box_margin, box_smoothing, box_widen : float
        See ``box``; defaults :data:`BOX_MARGIN` (0.25), :data:`BOX_SMOOTHING` (0.5),
        :data:`BOX_WIDEN` (0.05).
    crop_side : int
        Side of the detector's input with ``box`` (default :data:`CROP_SIDE`, 512 px).

    Returns
    -------
    DetectionTrack
        Masks stored when the detector returned at least one; a frame whose detection has no
        mask then stores a zero mask. World landmarks (``world``, (F, J, 3)) stored when the
        detector returned them at least once; NaN on the other frames. With ``box``: ``boxes``
        (F, 4), and the detector string ends with ``"; person box (u0, v0, u1, v1) at frame K,
        margin m"``.

    Raises
    ------
    InputError
        No frames, frames of different sizes, non-increasing indices, a detection whose names
        or size differ from the detector's / the image's (the crop's with ``box``), a malformed
        box or one outside the image (``box``), ``box_frame`` not among the frames, a margin,
        smoothing or widening out of range.
    """
    names = _check_names(detector.names, "detector.names")
    if box is None and box_frame is not None:
        raise InputError("box_frame is only used with a box", field="box_frame")
    if box is not None:
        for name, v, lo, hi in (("box_margin", box_margin, 0.0, 5.0),
                                ("box_smoothing", box_smoothing, 1e-6, 1.0),
                                ("box_widen", box_widen, 0.0, 1.0)):
            if not (isinstance(v, (int, float)) and lo <= v <= hi):
                raise InputError(f"expected a number in [{lo:g}, {hi:g}], got {v!r}", field=name)
        if int(crop_side) != crop_side or crop_side < 16:
            raise InputError(f"expected at least 16 pixels, got {crop_side!r}", field="crop_side")
        crop_side = int(crop_side)
    if total is None and hasattr(frames, "__len__"):
        total = len(frames)
    detector.reset()
    idx, pix, conf, masks, boxes, world = [], [], [], [], [], []
    size = None
    scale = None
    any_mask = False
    current = None  # the person box of this frame (with ``box``), None before ``box_frame``
    started = box is None
    for index, image in _progress(frames, total, progress):
        image = np.asarray(image)
        hw = image.shape[:2]
        if size is None:
            size = (hw[1], hw[0])
            scale = min(1.0, mask_side / max(size))
            mshape = mask_shape(size, scale)
            if box is not None:
                given = _check_box(box, size)
                if box_frame is None:
                    box_frame = int(index)
                elif int(box_frame) < int(index):
                    raise InputError(f"frame {box_frame} is before the first frame ({index})",
                                     field="box_frame")
        elif (hw[1], hw[0]) != size:
            raise InputError(f"frame {index} is {hw[1]}x{hw[0]} px, the first was "
                             f"{size[0]}x{size[1]}", field="frames")
        if idx and index <= idx[-1]:
            raise InputError(f"frame indices must increase: {index} after {idx[-1]}",
                             field="frames")
        idx.append(int(index))
        if not started and int(index) >= int(box_frame):
            if int(index) != int(box_frame):
                raise InputError(f"frame {box_frame} is not among the frames (next: {index})",
                                 field="box_frame")
            started, current = True, given
            ref_side = _longer(given)
        if not started:
            det = None
        elif current is None:
            det = detector(image)
        else:
            crop = box_crop(current, box_margin)
            det = detector(_crop_image(image, crop, crop_side))
            if det is not None:
                det = _uncrop(det, crop, crop_side, size, index)
        if box is not None:
            boxes.append(np.full(4, np.nan) if current is None else current)
            if current is not None:
                current, followed = _follow(current, det, size, float(box_smoothing),
                                            float(box_widen), BOX_MAX_GROWTH * ref_side)
                if followed:
                    ref_side = _longer(current)
        if det is None:
            pix.append(np.full((len(names), 2), np.nan))
            conf.append(np.zeros(len(names)))
            masks.append(None)
            world.append(None)
            continue
        if tuple(det.names) != names:
            raise InputError("the detection's keypoint names differ from the detector's",
                             field="detector.names")
        pix.append(det.pixels)
        world.append(det.world)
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
    if not started:
        raise InputError(f"frame {box_frame} is not among the frames (last: {idx[-1]})",
                         field="box_frame")
    stored = None
    if any_mask:
        stored = np.stack([np.zeros(mshape, np.uint8) if m is None else m for m in masks])
    stored_world = None
    if any(w is not None for w in world):
        nan = np.full((len(names), 3), np.nan)
        stored_world = np.array([nan if w is None else w for w in world], np.float64)
    description = str(getattr(detector, "description", None) or type(detector).__name__)
    if box is not None:
        description += (f"; person box ({', '.join(f'{x:g}' for x in given)}) at frame "
                        f"{box_frame}, margin {box_margin:g}")
    return DetectionTrack(names, np.array(idx, np.int64), np.array(pix, np.float64),
                          np.array(conf, np.float64), stored, float(scale) if any_mask else 0.0,
                          size, description,
                          None if box is None else np.array(boxes, np.float64), stored_world)


def save_detections(path: str | Path, track: DetectionTrack) -> Path:
    """Write ``detections.npz`` atomically (:func:`monotrack.io.atomic_write`).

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
    if track.boxes is not None:
        arrays["boxes"] = np.asarray(track.boxes, np.float64)
    if track.world is not None:
        arrays["world"] = np.asarray(track.world, np.float64)
    _validate(arrays, path)
    from monotrack.io import atomic_write

    with atomic_write(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    return path


def load_detections(path: str | Path) -> DetectionTrack:
    """Read and validate ``detections.npz``.

    Raises
    ------
    InputError
        Unreadable or not an npz file, a missing field, a wrong dtype or shape, NaN or out of
        range values, inconsistent NaNs / confidences, a ``boxes`` or ``world`` of the wrong
        shape or with infinite or partly NaN rows — naming the file and the field.
    """
    path = check_readable_file(path, "detections file")
    try:
        with np.load(path, allow_pickle=False) as z:
            files = set(z.files)
            missing = [f for f in _FIELDS if f not in files]
            if missing:
                raise InputError("missing array (expected " + ", ".join(_FIELDS) + ")", path,
                                 missing[0])
            arrays = {}
            for f in _FIELDS + tuple(o for o in _OPTIONAL if o in files):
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

    def float_rows(name, arr, shape, axes, together):
        """A float array of ``shape``, no inf, each last-axis row all NaN or all finite."""
        if arr.dtype.kind != "f" or arr.shape != shape:
            fail(name, f"expected float {shape} ({axes}), got {arr.dtype} {arr.shape}")
        if np.isinf(arr).any():
            fail(name, "infinite values")
        nan = np.isnan(arr)
        if (nan.any(axis=-1) != nan.all(axis=-1)).any():
            fail(name, together)
        return nan

    pixels = a["pixels"]
    nan = float_rows("pixels", pixels, (f, j, 2), "frames, names, uv",
                     "u and v must be NaN together")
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
    boxes = a.get("boxes")
    if boxes is not None:
        nan_rows = float_rows("boxes", boxes, (f, 4), "frames, u0 v0 u1 v1",
                              "a row must be all NaN or all finite").any(axis=1)
        ok = boxes[~nan_rows]
        if (ok[:, 2] < ok[:, 0]).any() or (ok[:, 3] < ok[:, 1]).any():
            fail("boxes", "expected u0 <= u1 and v0 <= v1")
        boxes = boxes.astype(np.float64)
    world = a.get("world")
    if world is not None:
        float_rows("world", world, (f, j, 3), "frames, names, xyz",
                   "a keypoint's (x, y, z) must be all NaN or all finite")
        world = world.astype(np.float64)
    return DetectionTrack(names, frames.astype(np.int64), pixels.astype(np.float64),
                          conf.astype(np.float64), masks, scale, size, str(det), boxes, world)
