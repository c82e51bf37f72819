"""Files in and out: pose tables (``truth.csv`` / ``poses.csv``), their covariances, ``init.json``,
videos and frame folders, checkpoints (data only), and safe output writing (folder locks, atomic
files).

Every reader validates at the boundary and raises :class:`monotrack.InputError` naming the file
and the field (column, key, frame) for anything malformed.
"""

from monotrack.io._covariance import read_covariance
from monotrack.io._outputs import FolderLock, atomic_path, atomic_write, output_dir, output_file, save_npy, write_text
from monotrack.io._poses import (
    STATUSES,
    InitialPose,
    PoseTable,
    read_init,
    read_pose_csv,
    write_init,
    write_pose_csv,
)
from monotrack.io._state import load_state, save_state
from monotrack.io._video import VideoReader, open_video

__all__ = [
    "STATUSES",
    "FolderLock",
    "InitialPose",
    "PoseTable",
    "VideoReader",
    "atomic_path",
    "atomic_write",
    "load_state",
    "open_video",
    "output_dir",
    "output_file",
    "read_covariance",
    "read_init",
    "read_pose_csv",
    "save_npy",
    "save_state",
    "write_init",
    "write_pose_csv",
    "write_text",
]
