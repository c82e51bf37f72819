"""The bicycle as a measurement (issue 16): the crank's closed chain, the saddle, metric scale.

Factors tying a tracked cyclist to the bicycle (:mod:`._crank`): each tracked foot's
``pedal_spindle`` landmark on a circle about a fixed bottom bracket, the pelvis near a fixed
saddle point; the closed-form plane + circle fit that starts them; the metric scale
``s = L / r`` from the crank length. :func:`crank_smooth` adds them to a batch smoothing of a
tracked folder and writes ``bike.json``, the metric poses and model, the crank angle and the
cadence (docs/bike.md).
"""

from monotrack.bike._crank import (
    BOTTOM_BRACKET,
    CRANK_FRAME,
    CRANK_RADIUS,
    DEFAULT_PEDAL_SIGMA,
    DEFAULT_SADDLE_SIGMA,
    LEFT_PLANE,
    SADDLE,
    SIDES,
    CrankCircle,
    crank_factor,
    crank_residuals,
    fit_crank_circle,
    hips_factor,
    level_factor,
    metric_scale,
    midplane_factor,
    pedal_points_cam,
    saddle_factor,
)

__all__ = [
    "BOTTOM_BRACKET",
    "CRANK_FRAME",
    "CRANK_RADIUS",
    "DEFAULT_PEDAL_SIGMA",
    "DEFAULT_SADDLE_SIGMA",
    "LEFT_PLANE",
    "SADDLE",
    "SIDES",
    "CrankCircle",
    "crank_factor",
    "crank_residuals",
    "fit_crank_circle",
    "hips_factor",
    "level_factor",
    "metric_scale",
    "midplane_factor",
    "pedal_points_cam",
    "saddle_factor",
]
