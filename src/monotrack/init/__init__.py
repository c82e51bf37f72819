"""Initialisation: the first frame's pose, from clicked landmarks or from nothing.

Owns the clicks file (:func:`read_clicks`, :func:`write_clicks`), manual initialisation from
clicked model landmarks (:func:`manual_init`), automatic initialisation from the dark-on-white
silhouette (:func:`auto_init`: coarse multi-start, local IoU search, localisation on the
limbs, sub-pixel silhouette polish), and the check overlay (:func:`init_overlay`). See
docs/init.md.
"""

from monotrack.init._auto import (
    AutoInitConfig,
    InitResult,
    auto_init,
    coarse_hypotheses,
    refine_on_limbs,
    refine_on_silhouette,
    silhouette,
)
from monotrack.init._clicks import Clicks, read_clicks, write_clicks
from monotrack.init._keypoints import KeypointInit, init_from_keypoints
from monotrack.init._manual import init_overlay, manual_init

__all__ = [
    "AutoInitConfig",
    "Clicks",
    "InitResult",
    "KeypointInit",
    "auto_init",
    "coarse_hypotheses",
    "init_from_keypoints",
    "init_overlay",
    "manual_init",
    "read_clicks",
    "refine_on_limbs",
    "refine_on_silhouette",
    "silhouette",
    "write_clicks",
]
