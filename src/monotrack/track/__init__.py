"""Tracking: the frame-by-frame tracker and the sequence estimation it drives.

Owns :class:`Tracker` (points and limbs matched at the prediction, gated, solved on the factor
graph, LIFO point upkeep), :func:`track_video` (the ``monotrack track`` job and its output
files), and :class:`SequenceEstimator` (predictions, filtered estimates, fixed-lag and batch
smoothing with covariances, on the constant-velocity motion factor of
:mod:`monotrack.solve.motion`).
"""

from monotrack.track._estimator import (
    DEFAULT_PRIOR_SIGMA,
    MODES,
    SMOOTHERS,
    FrameState,
    SequenceEstimator,
    SequenceResult,
)
from monotrack.track._modalities import (
    KeypointModality,
    LimbModality,
    SilhouetteModality,
)
from monotrack.track._run import (
    draw_overlay,
    load_matches,
    save_matches,
    smooth_tracked,
    track_video,
)
from monotrack.track._rig import smooth_rig, track_rig
from monotrack.track._tracker import (
    FrameResult,
    TrackedSurfacePoint,
    Tracker,
    TrackerConfig,
)

__all__ = [
    "DEFAULT_PRIOR_SIGMA",
    "MODES",
    "SMOOTHERS",
    "FrameResult",
    "FrameState",
    "KeypointModality",
    "LimbModality",
    "SequenceEstimator",
    "SequenceResult",
    "SilhouetteModality",
    "TrackedSurfacePoint",
    "Tracker",
    "TrackerConfig",
    "draw_overlay",
    "load_matches",
    "save_matches",
    "smooth_rig",
    "smooth_tracked",
    "track_rig",
    "track_video",
]
