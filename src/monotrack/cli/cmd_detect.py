"""``monotrack detect VIDEO --out detections.npz [--box u0,v0,u1,v1 [--box-frame K]]
[--overlay OUT.png --frame K]``.

2D keypoints and a person mask on every frame with MediaPipe Pose (the optional extra
``monotrack[detect]``); writes detections.npz (docs/detect.md). ``--box`` chooses the person:
the detector sees a crop around the box, which follows the person from frame to frame.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from monotrack.errors import InputError


def register(sub) -> None:
    p = sub.add_parser(
        "detect", help="2D person keypoints and mask on every frame (MediaPipe Pose)",
        description="Run MediaPipe Pose (pip install 'monotrack[detect]') on every frame of a "
                    "video: 33 keypoints with their visibility and a person mask, written to "
                    "detections.npz (docs/detect.md). --overlay draws one frame's keypoints "
                    "and mask outline into an image, to look at.")
    p.add_argument("video", help="video file, or a folder of numbered frames")
    p.add_argument("--out", required=True, metavar="DETECTIONS_NPZ", help="file to write")
    p.add_argument("--model-complexity", type=int, choices=(0, 1, 2), default=1,
                   help="MediaPipe landmark model: 0 lite, 1 full, 2 heavy (default 1, the only "
                        "one mediapipe 0.10.14 ships; nothing is downloaded)")
    p.add_argument("--no-mask", action="store_true", help="no person segmentation (faster)")
    p.add_argument("--working-width", type=int, metavar="N",
                   help="downscale frames wider than N pixels before detecting (faster; "
                        "results stay in full-image pixels)")
    p.add_argument("--static", action="store_true",
                   help="detect the person afresh on every frame instead of tracking it")
    p.add_argument("--start", type=int, default=0, help="first frame (default 0)")
    p.add_argument("--end", type=int, help="stop before this frame")
    p.add_argument("--box", metavar="U0,V0,U1,V1",
                   help="pixels of a box around the person to detect, on --box-frame: the "
                        "detector sees only a crop around it (25 %% margin), and the box "
                        "follows the person; stored per frame in detections.npz (boxes)")
    p.add_argument("--box-frame", type=int, metavar="K",
                   help="frame of --box (default --start); earlier frames are stored as no "
                        "person")
    p.add_argument("--overlay", metavar="OUT_PNG",
                   help="draw the keypoints and the mask outline of --frame into this image")
    p.add_argument("--frame", type=int, metavar="K",
                   help="frame of the overlay (default: the first frame read, --start)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def colour_frames(path: str | Path, start: int = 0,
                  end: int | None = None) -> tuple[Iterator[tuple[int, np.ndarray]], int]:
    """``(index, BGR uint8 (H, W, 3))`` frames of a video file or frame folder, and their
    expected count (-1 when unknown).

    :class:`monotrack.io.VideoReader` validates the path and gives the grey frames; colour is
    read here with OpenCV in the same order.

    Raises
    ------
    InputError
        A missing or unreadable video / folder (from the reader), a bad ``start`` / ``end``.
    """
    import cv2

    from monotrack.io import open_video

    if start < 0:
        raise InputError(f"expected a frame >= 0, got {start}", field="--start")
    if end is not None and end <= start:
        raise InputError(f"expected a frame after --start ({start}), got {end}", field="--end")
    reader = open_video(path)  # InputError for a missing / unopenable video or empty folder
    if reader._files is not None:
        count = sum(1 for i in reader._index if i >= start and (end is None or i < end))
    else:
        n = reader.n_frames
        count = -1 if n < 0 else max(0, (n if end is None else min(n, end)) - start)

    def folder():
        # the reader's file order and frame numbers (gaps kept), read in colour
        for file, i in zip(reader._files, reader._index, strict=True):
            if i < start or (end is not None and i >= end):
                continue
            img = cv2.imread(str(file), cv2.IMREAD_COLOR)
            if img is None:
                raise InputError(f"cannot decode frame {i} ({file.name})", reader.path)
            yield i, img

    def video():
        cap = cv2.VideoCapture(str(reader.path))
        try:
            i = 0
            while end is None or i < end:
                ok, img = cap.read()
                if not ok or img is None:
                    return
                if i >= start:
                    yield i, (cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img)
                i += 1
        finally:
            cap.release()

    return (folder() if reader._files is not None else video()), count


def parse_box(text: str, field: str = "--box") -> tuple[float, float, float, float]:
    """``"u0,v0,u1,v1"`` -> 4 floats with u0 < u1, v0 < v1; InputError naming ``field``."""
    parts = [p.strip() for p in str(text).split(",")]
    try:
        box = tuple(float(p) for p in parts)
    except ValueError:
        box = ()
    if len(box) != 4 or not np.isfinite(box).all():
        raise InputError(f"expected 4 numbers u0,v0,u1,v1 (pixels), got {text!r}", field=field)
    if box[2] <= box[0] or box[3] <= box[1]:
        raise InputError(f"expected u0 < u1 and v0 < v1, got {text!r}", field=field)
    return box


def draw_overlay(image: np.ndarray, detection, box=None) -> np.ndarray:
    """The frame (BGR) with the mask outline (green), the keypoints (a disc each, red to
    yellow with the confidence), the legs' keypoints labelled and, when given, the person box
    ``(u0, v0, u1, v1)`` (blue) and the detector's crop around it (thin blue)."""
    import cv2

    from monotrack.detect import LEG_KEYPOINTS, box_crop

    out = image.copy()
    if out.ndim == 2:
        out = cv2.cvtColor(out, cv2.COLOR_GRAY2BGR)
    scale = max(1, round(max(out.shape[:2]) / 640))
    if box is not None and np.isfinite(box).all():
        b = np.round(box).astype(int)
        cv2.rectangle(out, (b[0], b[1]), (b[2], b[3]), (255, 0, 0), 2 * scale)
        c0, r0, side = box_crop(box)
        cv2.rectangle(out, (c0, r0), (c0 + side - 1, r0 + side - 1), (255, 0, 0), 1)
    if detection is None:
        cv2.putText(out, "no person", (20, 50), cv2.FONT_HERSHEY_SIMPLEX, 1.2, (0, 0, 255), 2,
                    cv2.LINE_AA)
        return out
    if detection.mask is not None:
        binary = (detection.mask > 0.5).astype(np.uint8)
        contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(out, contours, -1, (0, 255, 0), scale, cv2.LINE_AA)
    legs = {name for side in LEG_KEYPOINTS.values() for name in side.values()}
    for name, (u, v), c in zip(detection.names, detection.pixels, detection.confidence,
                               strict=True):
        if not np.isfinite(u):
            continue
        centre = (int(round(u)), int(round(v)))
        cv2.circle(out, centre, 3 * scale, (0, int(255 * c), 255), -1, cv2.LINE_AA)
        if name in legs:
            cv2.putText(out, f"{name} {c:.2f}", (centre[0] + 4 * scale, centre[1]),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.4 * scale, (255, 255, 255), scale,
                        cv2.LINE_AA)
    return out


def run(args) -> int:
    import cv2

    from monotrack.detect import MediaPipePose, detect_video, save_detections

    if args.frame is not None and not args.overlay:
        raise InputError("--frame is only used with --overlay", field="--frame")
    box = None if args.box is None else parse_box(args.box)
    if args.box_frame is not None:
        if box is None:
            raise InputError("--box-frame is only used with --box", field="--box-frame")
        if args.box_frame < args.start or (args.end is not None and args.box_frame >= args.end):
            raise InputError(f"expected a frame in the range read (--start {args.start}"
                             f"{'' if args.end is None else f', --end {args.end}'}), got "
                             f"{args.box_frame}", field="--box-frame")
    if args.working_width is not None and args.working_width < 32:
        raise InputError(f"expected at least 32 pixels, got {args.working_width}",
                         field="--working-width")
    if args.frame is not None and (args.frame < args.start
                                   or (args.end is not None and args.frame >= args.end)):
        raise InputError(f"expected a frame in the range read (--start {args.start}"
                         f"{'' if args.end is None else f', --end {args.end}'}), got "
                         f"{args.frame}", field="--frame")
    out = Path(args.out)
    if not out.parent.is_dir():
        raise InputError("the folder to write into does not exist", out)
    if args.overlay and not Path(args.overlay).parent.is_dir():
        raise InputError("the folder to write into does not exist", args.overlay)
    frames, count = colour_frames(args.video, args.start, args.end)  # validates the video
    kept: dict[int, np.ndarray] = {}

    def keep(iterable):
        for i, img in iterable:
            if args.overlay and not kept and (args.frame is None or i == args.frame):
                kept[i] = img
            yield i, img

    try:
        detector = MediaPipePose(model_complexity=args.model_complexity,
                                 segmentation=not args.no_mask, static_image_mode=args.static,
                                 working_width=args.working_width)
    except InputError as exc:  # name the option, not the parameter
        if exc.field in ("model_complexity", "working_width"):
            raise InputError(exc.reason, field=f"--{exc.field.replace('_', '-')}") from None
        raise
    with detector:
        t0 = time.perf_counter()
        try:
            track = detect_video(keep(frames), detector, progress=not args.quiet,
                                 total=count if count > 0 else None, box=box,
                                 box_frame=args.box_frame)
        except InputError as exc:  # name the option, not the parameter
            if exc.field in ("box", "box_frame") and exc.file is None:
                raise InputError(exc.reason, field=f"--{exc.field.replace('_', '-')}") from None
            raise
        elapsed = time.perf_counter() - t0
    if count > 0 and len(track) < count:
        warnings.warn(f"{args.video}: decoding stopped after {len(track)} of the {count} frames "
                      "announced (truncated or corrupt video)", stacklevel=1)
    save_detections(out, track)
    found = int(track.found.sum())
    print(f"person found on {found} of {len(track)} frames at {len(track) / elapsed:.1f} "
          f"frames/s; wrote {out}")
    if args.overlay:
        if not kept:
            raise InputError(f"frame {args.frame} is not among the frames read "
                             f"({track.frames[0]}..{track.frames[-1]})", field="--frame")
        k, image = next(iter(kept.items()))
        kbox = None if track.boxes is None else track.boxes[track.position(k)]
        if not cv2.imwrite(str(args.overlay), draw_overlay(image, track.detection(k), kbox)):
            raise InputError("cannot write the image (unknown extension or unwritable)",
                             args.overlay)
        print(f"wrote {args.overlay} (frame {k})")
    return 0
