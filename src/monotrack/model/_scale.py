"""A leg model scaled to a subject: segment lengths from a tape measure, girth by a factor.

One camera cannot tell a leg's size from its distance (a leg 6 % longer than the model is
placed 6 % too close, at the same image), so the model must be given the subject's size. A lab
measures the thigh (hip joint centre to knee joint centre) and the shank (knee to ankle joint
centre) with a tape, or reads them from the subject's height through anthropometric ratios
(:data:`HEIGHT_RATIOS`); :func:`scale_leg` stretches each segment of the shipped leg along its
axis to those lengths and its cross-sections by ``girth``.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import trimesh

from monotrack.errors import InputError
from monotrack.model._articulated import ArticulatedModel, Landmark, Part

__all__ = ["HEIGHT_RATIOS", "leg_lengths", "leg_lengths_from_height", "scale_leg"]

#: Segment lengths as fractions of body height (Winter 2009, "Biomechanics and Motor Control of
#: Human Movement", fig. 4.1 after Drillis & Contini: thigh 0.530 - 0.285 = 0.245 H, shank
#: 0.285 - 0.039 = 0.246 H).
HEIGHT_RATIOS = {"thigh": 0.245, "shank": 0.246}


def _positive(value, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"expected a positive number of metres, got {value!r}", None,
                         name) from None
    if not math.isfinite(v) or v <= 0:
        raise InputError(f"expected a positive number, got {value!r}", None, name)
    return v


def _axis_points(model: ArticulatedModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    for name in ("hip_center", "knee_center", "ankle_center"):
        if name not in model.landmarks:
            raise InputError(f"the model has no {name!r} landmark (a leg model needs hip_center, "
                             "knee_center and ankle_center)", None, "landmarks")
    return tuple(np.asarray(model.landmarks[n].point, float)
                 for n in ("hip_center", "knee_center", "ankle_center"))


def leg_lengths(model: ArticulatedModel) -> dict[str, float]:
    """The model's thigh and shank lengths (joint centre to joint centre), metres."""
    hip, knee, ankle = _axis_points(model)
    return {"thigh": float(np.linalg.norm(knee - hip)), "shank": float(np.linalg.norm(ankle - knee))}


def leg_lengths_from_height(height: float) -> dict[str, float]:
    """Thigh and shank lengths of a subject of ``height`` metres (:data:`HEIGHT_RATIOS`)."""
    h = _positive(height, "height")
    return {k: r * h for k, r in HEIGHT_RATIOS.items()}


def scale_leg(model: ArticulatedModel, thigh: float | None = None, shank: float | None = None,
              girth: float = 1.0) -> ArticulatedModel:
    """A copy of a thigh + shank model with the subject's segment lengths and girth.

    Each part is stretched along its segment's axis (hip → knee for the thigh, knee → ankle for
    the shank: the model's ``hip_center``, ``knee_center`` and ``ankle_center`` landmarks) about
    its proximal joint centre, its cross-sections scaled by ``girth`` about the axis; the shank
    is moved with the knee, and so are the DOFs' centres and the landmarks.

    Parameters
    ----------
    model : ArticulatedModel
        With parts ``thigh`` (the root) and ``shank``, and the three landmarks.
    thigh, shank : float, optional
        Lengths, metres (default: the model's).
    girth : float
        Scale of the cross-sections.

    Returns
    -------
    ArticulatedModel
    """
    hip, knee, ankle = _axis_points(model)
    if set(model.part_names) != {"thigh", "shank"}:
        raise InputError(f"expected a thigh + shank model, got parts {model.part_names}", None,
                         "parts")
    cur = leg_lengths(model)
    L = {"thigh": cur["thigh"] if thigh is None else _positive(thigh, "thigh"),
         "shank": cur["shank"] if shank is None else _positive(shank, "shank")}
    g = _positive(girth, "girth")
    new_knee = hip + (knee - hip) * L["thigh"] / cur["thigh"]

    def frame(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        u = (b - a) / np.linalg.norm(b - a)
        return np.outer(u, u)  # projector on the axis

    def mapper(origin, new_origin, axis_proj, s_len):
        def f(P):
            d = np.asarray(P, float) - origin
            along = d @ axis_proj
            return new_origin + s_len * along + g * (d - along)
        return f

    maps = {"thigh": mapper(hip, hip, frame(hip, knee), L["thigh"] / cur["thigh"]),
            "shank": mapper(knee, new_knee, frame(knee, ankle), L["shank"] / cur["shank"])}
    parts = []
    for p in model._parts:
        mesh = p.mesh.copy()
        mesh = trimesh.Trimesh(maps[p.name](mesh.vertices), mesh.faces, process=False)
        parts.append(Part(p.name, mesh, p.parent, None))
    dofs = []
    for d in model.dofs:
        nd = copy.copy(d)
        nd.axis = np.asarray(d.axis, float).copy()
        nd.center = maps[d.part](np.asarray(d.center, float)[None])[0] if d.type == "rotation" \
            else np.zeros(3)
        dofs.append(nd)
    lms = [Landmark(lm.name, lm.part, maps[lm.part](np.asarray(lm.point, float)[None])[0])
           for lm in model.landmarks.values()]
    return ArticulatedModel(model.name, parts, dofs, lms)

