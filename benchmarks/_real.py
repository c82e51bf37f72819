"""Helpers shared by the real-footage benchmarks (real_pose2sim, real_sports2d, real_faults)."""

from __future__ import annotations

import json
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
