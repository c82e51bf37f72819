"""Image observations matched to the model: points and edges (docs/method.md §3, §4).

Each observation gives two residuals (docs/method.md §4): a :class:`PointMatch` the distances of its
model point to the interpretation planes of the horizontal and the vertical image line through
its pixel; an :class:`EdgeMatch` the distances of both endpoints of its model edge to the
interpretation plane of its image segment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from monotrack.errors import InputError
from monotrack.model import ArticulatedModel

__all__ = ["EdgeMatch", "PointMatch"]


@dataclass(frozen=True)
class PointMatch:
    """A model point matched to an image point.

    Attributes
    ----------
    part : str
        The model part the point belongs to.
    point_model : ndarray, shape (3,)
        Rest model-frame coordinates, metres.
    pixel : ndarray, shape (2,)
        The matched image point (u, v), pixels (distorted, as in the image).
    """

    part: str
    point_model: np.ndarray
    pixel: np.ndarray


@dataclass(frozen=True)
class EdgeMatch:
    """A model edge (or limb) matched to an image segment.

    Only the image line matters: ``pixel_a`` and ``pixel_b`` are any two distinct points of the
    image segment, and need not be the projections of the model endpoints.

    Attributes
    ----------
    part : str
    end_model_a, end_model_b : ndarray, shape (3,)
        The model edge's endpoints, rest model frame, metres.
    pixel_a, pixel_b : ndarray, shape (2,)
        Two distinct points of the image segment (u, v), pixels.
    sigma_px : float or None
        Standard deviation of this segment's pixel coordinates, pixels; None (the default):
        the solver's ``sigma_px``. A limb registered on a coarse person mask is less precise
        than one registered on an image step: each observation carries its own noise.
    """

    part: str
    end_model_a: np.ndarray
    end_model_b: np.ndarray
    pixel_a: np.ndarray
    pixel_b: np.ndarray
    sigma_px: float | None = None


@dataclass
class PackedMatches:
    """Observations as arrays (points first, then edges); internal.

    Attributes
    ----------
    point_parts : ndarray of int, shape (n_p,)
    points_model : ndarray, shape (n_p, 3)
    point_pixels : ndarray, shape (n_p, 2)
    edge_parts : ndarray of int, shape (n_e,)
    edges_model : ndarray, shape (n_e, 2, 3)
    edge_pixels : ndarray, shape (n_e, 2, 2)
        ``[:, 0]`` pixel_a, ``[:, 1]`` pixel_b.
    edge_sigmas : ndarray, shape (n_e,), or None
        Each edge's own pixel sigma, NaN where the solver's applies (None: all NaN).
    """

    point_parts: np.ndarray
    points_model: np.ndarray
    point_pixels: np.ndarray
    edge_parts: np.ndarray
    edges_model: np.ndarray
    edge_pixels: np.ndarray
    edge_sigmas: np.ndarray | None = None

    def observation_sigmas(self, sigma_px: float) -> np.ndarray:
        """The pixel sigma of every observation (points first), shape (n_obs,)."""
        out = np.full(self.n_observations, float(sigma_px))
        if self.edge_sigmas is not None and self.n_edges:
            es = self.edge_sigmas
            out[self.n_points:] = np.where(np.isnan(es), sigma_px, es)
        return out

    @property
    def n_points(self) -> int:
        return int(self.point_parts.shape[0])

    @property
    def n_edges(self) -> int:
        return int(self.edge_parts.shape[0])

    @property
    def n_observations(self) -> int:
        return self.n_points + self.n_edges


def _vector(value, n: int, field: str) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"expected {n} numbers, got {value!r}", None, field) from None
    if v.shape != (n,):
        raise InputError(f"expected shape ({n},), got shape {v.shape}", None, field)
    if not np.all(np.isfinite(v)):
        raise InputError(f"expected finite numbers, got {v.tolist()}", None, field)
    return v


def _part(model: ArticulatedModel, part, field: str) -> int:
    if not isinstance(part, str) or part not in model.parts:
        raise InputError(f"unknown part {part!r}; the model has {model.part_names}", None, field)
    return model.part_index(part)


def _stack(items, get, shape: tuple) -> np.ndarray | None:
    """Stack one field of all observations fast; None if anything is off (slow path names it)."""
    if not items:
        return np.zeros((0,) + shape)
    try:
        a = np.array([get(m) for m in items], dtype=float)
    except (TypeError, ValueError, AttributeError):
        return None
    # a non-finite sum sends anything non-finite (or huge) to the checking slow path
    if a.shape != (len(items),) + shape or not math.isfinite(a.sum()):
        return None
    return a


def _point_model(m):
    return m.point_model


def _pixel(m):
    return m.pixel


def _edge_model(m):
    return (m.end_model_a, m.end_model_b)


def _edge_pixels(m):
    return (m.pixel_a, m.pixel_b)


def _edge_sigmas(edges: list) -> np.ndarray | None:
    """Each edge's own sigma (NaN: the solver's), None when no edge has one; raises naming
    the first bad one."""
    if not any(getattr(m, "sigma_px", None) is not None for m in edges):
        return None
    out = np.full(len(edges), np.nan)
    for i, m in enumerate(edges):
        v = m.sigma_px
        if v is None:
            continue
        try:
            v = float(v)
        except (TypeError, ValueError):
            v = float("nan")
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"expected a positive number of pixels or None, got {m.sigma_px!r}",
                             None, f"edge_matches[{i}].sigma_px")
        out[i] = v
    return out


def pack_matches(model: ArticulatedModel, point_matches: Sequence[PointMatch],
                 edge_matches: Sequence[EdgeMatch]) -> PackedMatches:
    """Validate observations and stack them into arrays.

    Raises
    ------
    InputError
        Naming the observation and field (``point_matches[3].pixel``) for an unknown part, a
        wrong shape, a non-finite number or an edge whose two pixels coincide.
    """
    pts = list(point_matches)
    edges = list(edge_matches)
    index = model.part_indices
    try:
        point_parts = np.array([index[m.part] for m in pts if isinstance(m, PointMatch)],
                               dtype=int)
        edge_parts = np.array([index[m.part] for m in edges
                               if isinstance(m, EdgeMatch)], dtype=int)
        fast = len(point_parts) == len(pts) and len(edge_parts) == len(edges)
    except (KeyError, TypeError):
        fast = False
    if fast:
        fields = [_stack(pts, _point_model, (3,)), _stack(pts, _pixel, (2,)),
                  _stack(edges, _edge_model, (2, 3)), _stack(edges, _edge_pixels, (2, 2))]
        fast = all(f is not None for f in fields)
    if fast:
        pm, px, E, EP = fields
        d = EP[:, 1] - EP[:, 0]
        if len(edges) and np.einsum("ij,ij->i", d, d).min() < 1e-18:
            fast = False
    if not fast:
        return _pack_slow(model, pts, edges)
    return PackedMatches(point_parts, pm, px, edge_parts, E, EP, _edge_sigmas(edges))


def _pack_slow(model: ArticulatedModel, pts: list, edges: list) -> PackedMatches:
    """Observation-by-observation validation, raising on the first bad field."""
    n_p, n_e = len(pts), len(edges)
    point_parts = np.empty(n_p, dtype=int)
    points_model = np.empty((n_p, 3))
    point_pixels = np.empty((n_p, 2))
    for i, m in enumerate(pts):
        where = f"point_matches[{i}]"
        if not isinstance(m, PointMatch):
            raise InputError(f"expected a PointMatch, got {type(m).__name__}", None, where)
        point_parts[i] = _part(model, m.part, where + ".part")
        points_model[i] = _vector(m.point_model, 3, where + ".point_model")
        point_pixels[i] = _vector(m.pixel, 2, where + ".pixel")
    edge_parts = np.empty(n_e, dtype=int)
    edges_model = np.empty((n_e, 2, 3))
    edge_pixels = np.empty((n_e, 2, 2))
    for i, m in enumerate(edges):
        where = f"edge_matches[{i}]"
        if not isinstance(m, EdgeMatch):
            raise InputError(f"expected an EdgeMatch, got {type(m).__name__}", None, where)
        edge_parts[i] = _part(model, m.part, where + ".part")
        edges_model[i, 0] = _vector(m.end_model_a, 3, where + ".end_model_a")
        edges_model[i, 1] = _vector(m.end_model_b, 3, where + ".end_model_b")
        edge_pixels[i, 0] = _vector(m.pixel_a, 2, where + ".pixel_a")
        edge_pixels[i, 1] = _vector(m.pixel_b, 2, where + ".pixel_b")
        if np.linalg.norm(edge_pixels[i, 1] - edge_pixels[i, 0]) < 1e-9:
            raise InputError("pixel_a and pixel_b coincide: an image segment needs two distinct "
                             "points", None, where)
    return PackedMatches(point_parts, points_model, point_pixels, edge_parts, edges_model,
                         edge_pixels, _edge_sigmas(edges))
