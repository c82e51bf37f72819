"""Helpers shared by the real-footage benchmarks (real_pose2sim, real_sports2d, real_faults)."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2

from monotrack.track import TrackerConfig


def video_frames(path: Path):
    """``(index, BGR image)`` of every frame of a video (the detector wants colour)."""
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise SystemExit(f"{path}: cannot open the video")
    i = 0
    while True:
        ok, img = cap.read()
        if not ok:
            break
        yield i, img
        i += 1
    cap.release()


def tracker_config(settings: list[str], **base) -> TrackerConfig:
    """A validated TrackerConfig from ``base`` and ``FIELD=VALUE`` strings (``--set``; a tuple
    field takes a JSON list, e.g. ``accel_sigma=[10,0.2,30]``)."""
    kw = dict(base)
    defaults = TrackerConfig()
    for item in settings:
        key, _, value = item.partition("=")
        if not hasattr(defaults, key):
            raise SystemExit(f"--set: TrackerConfig has no field {key!r}")
        default = getattr(defaults, key)
        if isinstance(default, bool):
            if value.lower() not in ("true", "false", "1", "0"):
                raise SystemExit(f"--set {key}: expected true or false, got {value!r}")
            kw[key] = value.lower() in ("true", "1")
        else:
            kw[key] = (tuple(json.loads(value)) if isinstance(default, tuple)
                       else type(default)(value))
    return TrackerConfig(**kw).validate()


def common_arguments(ap: argparse.ArgumentParser, work: str, start: int, end: int) -> None:
    """The options every real-footage benchmark takes: ``--work``, ``--start``, ``--end``,
    ``--json``, ``--working-width`` and ``--set`` (:func:`tracker_config`)."""
    ap.add_argument("--work", default=work)
    ap.add_argument("--start", type=int, default=start)
    ap.add_argument("--end", type=int, default=end)
    ap.add_argument("--json", help="write the figures here")
    ap.add_argument("--working-width", type=int, help="track at this width (pixels)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="a TrackerConfig setting (repeatable), e.g. --set keypoint_tilt_sigma=0.6")


def cached_detections(out: Path, frames, label: str, count=None, **detect_kw):
    """MediaPipe Pose (the benchmarks' settings) on ``frames``, cached in ``out``.

    A cached file is used unless it was written before the detections carried their 3D
    keypoints (``world``); then it is redone. The detector's speed is printed over
    ``count(track)`` frames (default all), decoding included.
    """
    from monotrack.detect import MediaPipePose, detect_video, load_detections, save_detections

    if out.exists():
        cached = load_detections(out)
        if cached.world is not None:
            return cached
    t0 = time.perf_counter()
    with MediaPipePose(model_complexity=1, segmentation=True) as det:
        track = detect_video(frames, det, **detect_kw)
    n = len(track) if count is None else count(track)
    print(f"{label}: detector {n / (time.perf_counter() - t0):.1f} frames/s (decoding "
          "included)", flush=True)
    save_detections(out, track)
    return track
