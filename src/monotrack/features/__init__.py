"""Image features matched to the model: textured points and limbs (docs/method.md §3, paper 4).

Owns the point side (affine-warped reference patches, ZNCC search with sub-pixel peaks and
rejection of weak / ambiguous / border peaks, the predicted local warp of a surface point,
textured point selection and the sliding LIFO point list) and the limb side (occluding-contour
edges of a mesh, their occlusion test against a depth map, merging into image segments, 1D
step-edge registration, profile tracking between frames, RANSAC line fits). Everything takes and
returns plain numpy arrays; nothing here depends on the renderer or the pose solver.
"""

from monotrack.features._limbs import (
    EdgeAdjacency,
    LimbSegments,
    limb_edges,
    limb_segments,
    segment_normals,
    visible_edges,
)
from monotrack.features._pointlist import (
    PointList,
    RenewalReport,
    TrackedPoint,
    noise_response,
    select_texture_points,
    texture_quality_level,
)
from monotrack.features._points import (
    PointMatches,
    affine_from_rotation,
    affine_rotation,
    extract_patch,
    extract_patches,
    local_affine,
    match_points,
)
from monotrack.features._steps import (
    EdgeRegistration,
    LimbMatch,
    LimbMatches,
    fit_line_ransac,
    register_limb,
    register_limbs,
    register_step_edge,
    register_step_edges,
    track_limb,
    track_limbs,
)

__all__ = [
    "EdgeAdjacency",
    "EdgeRegistration",
    "LimbMatch",
    "LimbMatches",
    "LimbSegments",
    "PointList",
    "PointMatches",
    "RenewalReport",
    "TrackedPoint",
    "affine_from_rotation",
    "affine_rotation",
    "extract_patch",
    "extract_patches",
    "fit_line_ransac",
    "limb_edges",
    "limb_segments",
    "local_affine",
    "match_points",
    "register_limb",
    "register_limbs",
    "register_step_edge",
    "register_step_edges",
    "segment_normals",
    "noise_response",
    "select_texture_points",
    "texture_quality_level",
    "track_limb",
    "track_limbs",
    "visible_edges",
]
