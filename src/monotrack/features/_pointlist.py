"""Textured point selection and the sliding point list (docs/method.md §3.1, paper section 6).

:func:`select_texture_points` picks well-spread, well-textured pixels inside a mask (the projected
body). :class:`PointList` keeps the tracked points and renews them so that they act as sliding
texture markers: after ``lifetime`` frames none of the initial points is left and, from then on,
every point lives exactly ``lifetime`` frames.
"""

from __future__ import annotations

import functools

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike

from monotrack.errors import InputError
from monotrack.features._validate import check_array, check_image, check_number, check_positive_int

__all__ = ["PointList", "RenewalReport", "TrackedPoint", "noise_response",
           "select_texture_points", "texture_quality_level"]


@functools.lru_cache(maxsize=16)
def noise_response(block_size: int = 5, sigma: float = 1.0) -> float:
    """The corner response that i.i.d. Gaussian image noise of ``sigma`` grey levels exceeds at
    1 % of its pixels (``cv2.cornerMinEigenVal`` of a float image, ``block_size``; computed on a
    seeded 400 x 400 draw: 1.13 per grey level² for ``block_size`` 5, i.e. 1.7e-5 on OpenCV's
    scale for 8-bit images; proportional to ``sigma²``).

    A corner weaker than this is not a feature of the surface: a frame's noise makes one as
    strong by chance, and a correlation window cannot follow it to the next frame.
    """
    rng = np.random.default_rng(0)
    noise = rng.normal(0.0, 1.0, (400, 400)).astype(np.float32)
    return float(np.percentile(cv2.cornerMinEigenVal(noise, int(block_size)), 99)) * sigma ** 2


def texture_quality_level(image: ArrayLike, mask: ArrayLike, quality: float,
                          block_size: int = 5, inset: int = 0, rank: int = 1,
                          min_distance: float = 1.0, noise_floor: float = 0.0) -> float:
    """``cv2.goodFeaturesToTrack``'s ``qualityLevel`` that puts its threshold at ``quality``
    times the ``rank``-th strongest corner response found at least ``inset`` pixels inside
    ``mask``.

    OpenCV's threshold is relative to the strongest response anywhere in the mask. Near the
    mask's border the structure tensor's window (``block_size`` plus the 3x3 Sobel) can reach
    past the body's outline: a corner of the *silhouette* against the background, far stronger
    than the body's texture, then sets the threshold for the whole body (measured on the
    synthetic cyclist in jeans: one shoe-tip corner at 0.037 against a denim texture whose
    90th percentile is 0.0012, leaving 39 candidates on the leg instead of hundreds). With
    ``inset`` the reference is the strongest response whose window lies inside the mask
    (square erosion, Chebyshev distance: the window is square): the threshold follows the
    texture, and candidates keep being taken from the whole mask as before.

    The inset does not help when the strong corner lies deeper inside the *rendered* mask: a
    shoe's outline where the estimate is a few pixels off, a pedal or a crank seen through the
    model's silhouette (measured on the cyclist in jeans, seed 0, frame 177: the strongest
    response 0.106, 6 px inside the mask, the 20th strongest corner 0.0022; 5 candidates
    instead of ~580, and the point list ran down to 6 points over 15 frames). With ``rank`` >
    1 the reference is the ``rank``-th strongest corner (local maxima at least
    ``min_distance`` apart, as ``goodFeaturesToTrack`` finds them): fewer than ``rank``
    isolated features of another kind cannot set the threshold for the body's texture. With
    fewer corners than ``rank`` inside, the weakest of them.

    Parameters
    ----------
    image : array-like, shape (H, W)
    mask : array-like of bool, shape (H, W)
        Where corners are looked for (goodFeaturesToTrack's mask).
    quality : float
        Threshold relative to the reference response, in (0, 1].
    block_size : int
        Structure-tensor window, pixels (as given to goodFeaturesToTrack).
    inset : int
        Take the reference at least this many pixels inside the mask; 0: OpenCV's own
        (``quality`` is returned).
    rank : int
        The reference is the ``rank``-th strongest corner there (1: the strongest).
    min_distance : float
        Minimum distance between the corners ranked, pixels (so that one feature's cluster of
        strong pixels counts once).
    noise_floor : float
        Grey levels: the threshold is never put below :func:`noise_response` of this much
        noise (0: no floor). On texture-poor skin in real video the rank-th corner can be 1000
        times weaker than the strongest, under the response of one grey level of noise
        (measured on the Sports2D walker: thresholds of 1e-7..1.5e-6 on the 8-bit scale
        against 1.7e-5 for one grey level; on the synthetic jeans 8e-5..1e-4, above it;
        docs/tracker.md, "Clothing"), and the candidates are then the video's flat,
        compressed skin.

    Returns
    -------
    float
        In [1e-6, 1]: ``quality`` when ``inset`` is 0, the mask holds no pixel that far inside,
        or the reference is the mask's strongest response anyway.
    """
    img = check_image(image)
    quality = check_number(quality, "quality", 1e-6, 1.0)
    inset = check_positive_int(inset, "inset", 0)
    rank = check_positive_int(rank, "rank", 1)
    min_distance = check_number(min_distance, "min_distance", 0.0)
    noise_floor = check_number(noise_floor, "noise_floor", 0.0)
    mk = np.asarray(mask).astype(bool)
    if mk.shape != img.shape:
        raise InputError(f"expected a mask with the image's shape {img.shape}, got {mk.shape}",
                         field="mask")
    if inset == 0 or not mk.any():
        return quality
    inner = cv2.erode(mk.astype(np.uint8), np.ones((2 * inset + 1, 2 * inset + 1), np.uint8),
                      borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)
    if not inner.any():
        return quality
    eig = cv2.cornerMinEigenVal(img, block_size)
    top = float(eig[mk].max())
    ref = float(eig[inner].max())
    if rank > 1 and ref > 0:
        corners = cv2.goodFeaturesToTrack(img, maxCorners=rank, qualityLevel=1e-6,
                                          minDistance=max(min_distance, 1.0),
                                          mask=inner.astype(np.uint8), blockSize=block_size)
        if corners is not None and len(corners):
            u, v = np.round(corners.reshape(-1, 2)[-1]).astype(int)  # strongest first
            ref = float(eig[v, u])
    if not (top > 0 and ref > 0):
        return quality
    floor = noise_response(block_size, noise_floor) if noise_floor > 0 else 0.0
    return float(np.clip(max(quality * ref, floor) / top, 1e-6, quality))


def select_texture_points(image: ArrayLike, mask: ArrayLike | None, n: int, min_distance: float,
                          rng: np.random.Generator, *, quality: float = 0.05, block_size: int = 5,
                          margin: int = 0, exclude: ArrayLike | None = None,
                          reference_inset: int = 0, reference_rank: int = 1,
                          reference_noise_floor: float = 0.0) -> np.ndarray:
    """Well-spread textured pixels inside a mask.

    Candidates are the local maxima of the minimum eigenvalue of the structure tensor
    (``cv2.goodFeaturesToTrack``, Shi-Tomasi) above ``quality`` times the strongest, at least one
    pixel apart. They are then visited in a random order (``rng``) and kept when farther than
    ``min_distance`` from every kept point and every ``exclude`` point (dart throwing, a
    Poisson-disk sample of the textured pixels), until ``n`` are kept. Randomising the order rather
    than taking the strongest first spreads the points over the whole mask instead of clustering
    them on the most contrasted texture.

    Parameters
    ----------
    image : array-like, shape (H, W)
        Grey-level image.
    mask : array-like of bool, shape (H, W), or None
        Where points may be taken (None: the whole image).
    n : int
        Number of points wanted; fewer are returned when the mask holds fewer candidates.
    min_distance : float
        Minimum distance between two returned points (and to ``exclude``), pixels.
    rng : numpy.random.Generator
        Source of the random visiting order.
    quality : float
        Candidate threshold relative to the strongest corner response, in (0, 1].
    block_size : int
        Structure-tensor window size, pixels.
    margin : int
        Erode the mask by this many pixels first (e.g. the patch half size, so that patches lie
        inside the body).
    exclude : array-like, shape (k, 2), optional
        Existing points (u, v) to keep away from.
    reference_inset : int
        When OpenCV's rule leaves fewer than ``2 n`` candidates, take the strongest response
        that ``quality`` is relative to at least this many pixels inside the (eroded) mask
        instead (:func:`texture_quality_level`): the outline, not the texture, was starving the
        selection. 0: never.
    reference_noise_floor : float
        With ``reference_inset``: never below the response of this much noise, grey levels
        (:func:`texture_quality_level`'s ``noise_floor``; 0: no floor).
    reference_rank : int
        With ``reference_inset``: the reference is the ``reference_rank``-th strongest corner
        there (at least ``min_distance`` apart), not the strongest (a few strong features of
        another kind inside the mask, :func:`texture_quality_level`).

    Returns
    -------
    pixels : ndarray, shape (p, 2), p <= n
        Integer-valued pixel positions (u, v), float64.
    """
    img = check_image(image)
    n = check_positive_int(n, "n", 0)
    min_distance = check_number(min_distance, "min_distance", 0.0)
    quality = check_number(quality, "quality", 1e-6, 1.0)
    block_size = check_positive_int(block_size, "block_size", 2)
    margin = check_positive_int(margin, "margin", 0)
    if not isinstance(rng, np.random.Generator):
        raise InputError(f"expected a numpy.random.Generator, got {type(rng).__name__}", field="rng")
    if mask is None:
        m8 = np.full(img.shape, 255, np.uint8)
    else:
        mk = np.asarray(mask)
        if mk.shape != img.shape:
            raise InputError(f"expected a mask with the image's shape {img.shape}, got {mk.shape}",
                             field="mask")
        m8 = np.where(mk.astype(bool), 255, 0).astype(np.uint8)
    if margin > 0:
        m8 = cv2.erode(m8, np.ones((2 * margin + 1, 2 * margin + 1), np.uint8),
                       borderType=cv2.BORDER_CONSTANT, borderValue=0)
    ex = np.zeros((0, 2)) if exclude is None else check_array(exclude, (-1, 2), "exclude")
    if n == 0 or not m8.any():
        return np.zeros((0, 2))
    corners = cv2.goodFeaturesToTrack(img, maxCorners=0, qualityLevel=quality, minDistance=1,
                                      mask=m8, blockSize=block_size)
    if reference_inset and (corners is None or len(corners) < 2 * n):
        q = texture_quality_level(img, m8 > 0, quality, block_size, reference_inset,
                                  reference_rank, min_distance, reference_noise_floor)
        if q < quality:
            corners = cv2.goodFeaturesToTrack(img, maxCorners=0, qualityLevel=q, minDistance=1,
                                              mask=m8, blockSize=block_size)
    if corners is None:
        return np.zeros((0, 2))
    cand = corners.reshape(-1, 2).astype(float)
    order = rng.permutation(cand.shape[0])
    kept: list[np.ndarray] = []
    d2 = min_distance ** 2
    taken = ex.copy()
    for i in order:
        p = cand[i]
        if taken.shape[0] and np.min(np.sum((taken - p) ** 2, axis=1)) < d2:
            continue
        kept.append(p)
        taken = np.vstack([taken, p])
        if len(kept) == n:
            break
    return np.array(kept).reshape(-1, 2)


@dataclass
class TrackedPoint:
    """One point of a :class:`PointList`.

    Attributes
    ----------
    id : int
        Unique within its list, increasing with creation.
    data : Any
        The caller's payload (model point, part, reference patch, reference pose, ...).
    born : int
        Frame index at which the point entered the list.
    expires : int
        Frame index at whose renewal the point is popped and replaced.
    """

    id: int
    data: Any
    born: int
    expires: int


@dataclass(frozen=True)
class RenewalReport:
    """What :meth:`PointList.renew` did, by point id."""

    dropped: list[int] = field(default_factory=list)   #: invisible points removed
    popped: list[int] = field(default_factory=list)    #: points removed by the schedule
    added: list[int] = field(default_factory=list)     #: new points


class PointList:
    """Tracked texture points with LIFO renewal: sliding texture markers (paper section 6).

    The points form a stack; the initial points are stacked in the order given, so the last one is
    on top. Every renewal (one per frame) pops the points whose turn has come, from the top, and
    replaces each by a new point drawn at random near it (the caller's ``propose``) to keep the
    spatial spread. The schedule is fixed when a point enters: the q-th initial point from the top
    of N expires at frame ``start + 1 + floor(q * lifetime / N)`` (so ``ceil(N / lifetime)`` or
    ``floor(N / lifetime)`` points per frame and none of the initial points is left after
    ``lifetime`` frames, as the paper requires), and a point added at frame f expires at
    ``f + lifetime``. The paper says "LIFO" and "all initial points gone after n frames", which a
    plain stack cannot do (it would keep popping the newest points); here new points are slid
    under the bottom of the stack, so the pop order is LIFO for the initial list and by age
    afterwards.

    Points that become invisible are dropped at the next renewal; with ``refill=True`` each is
    replaced by a point proposed near a random visible survivor (``rng``), keeping the list's size.

    Parameters
    ----------
    data : sequence
        Payloads of the initial points (in the order the operator picked them).
    lifetime : int
        n, the number of frames after which every initial point has been replaced (10 in the
        paper).
    start_frame : int
        Index of the frame the initial points come from.
    first_id : int
        The first point's id (a list that replaces another one in the same sequence continues
        its ids, so that an id names one surface point over the whole sequence).
    """

    def __init__(self, data: Sequence[Any], lifetime: int = 10, start_frame: int = 0,
                 first_id: int = 0):
        self.lifetime = check_positive_int(lifetime, "lifetime", 1)
        self.frame = int(start_frame)
        self._next_id = int(first_id)
        items = list(data)
        count = len(items)
        self._stack: list[TrackedPoint] = []          # index 0 = top
        for q, payload in enumerate(reversed(items)):
            expires = self.frame + 1 + (q * self.lifetime) // count
            self._stack.append(TrackedPoint(self._new_id(), payload, self.frame, expires))
        # ids follow the picking order: the first picked point gets id first_id
        for i, p in enumerate(reversed(self._stack)):
            p.id = int(first_id) + i

    def _new_id(self) -> int:
        i = self._next_id
        self._next_id += 1
        return i

    def __len__(self) -> int:
        return len(self._stack)

    @property
    def points(self) -> list[TrackedPoint]:
        """The points, top of the stack first."""
        return list(self._stack)

    @property
    def ids(self) -> list[int]:
        return [p.id for p in self._stack]

    @property
    def data(self) -> list[Any]:
        return [p.data for p in self._stack]

    def add(self, data: Sequence[Any]) -> list[int]:
        """Add points at the current frame (e.g. to top the list up after losses).

        They slide under the bottom of the stack; their expiry dates are staggered over the
        next ``lifetime`` frames like the initial points', so that a large top-up is not renewed
        all at once.

        Returns
        -------
        ids : list of int
        """
        items = list(data)
        ids = []
        for q, payload in enumerate(items):
            expires = self.frame + 1 + (q * self.lifetime) // len(items)
            p = TrackedPoint(self._new_id(), payload, self.frame, expires)
            self._stack.append(p)
            ids.append(p.id)
        return ids

    def remove(self, ids: Sequence[int]) -> None:
        """Remove points by id (e.g. replacements that could not be made)."""
        drop = set(ids)
        if drop:
            self._stack = [p for p in self._stack if p.id not in drop]

    def due(self, frame: int) -> list[TrackedPoint]:
        """Points that the renewal of ``frame`` will pop, top first."""
        return [p for p in self._stack if p.expires <= frame]

    def renew(self, frame: int, is_visible: Callable[[list[Any]], ArrayLike],
              propose: Callable[[Any, np.random.Generator], Any | None],
              rng: np.random.Generator, refill: bool = True) -> RenewalReport:
        """Renew the list after the pose of ``frame`` has been computed.

        Parameters
        ----------
        frame : int
            Index of the frame just localised; must increase from call to call.
        is_visible : callable
            ``is_visible(payloads) -> bool array (len(payloads),)``: which points are visible at
            this frame's pose (e.g. from the renderer's face-id map).
        propose : callable
            ``propose(payload, rng) -> payload or None``: a new point drawn at random near the
            given (visible) one, e.g. :func:`select_texture_points` in a disc around its current
            projection, back-projected onto the model; None when there is none.
        rng : numpy.random.Generator
            Passed to ``propose`` and used to choose where dropped points are refilled.
        refill : bool
            Replace dropped (invisible) points too, near random visible survivors.

        Returns
        -------
        RenewalReport
        """
        frame = int(frame)
        if frame <= self.frame:
            raise InputError(f"expected a frame index after {self.frame}, got {frame}", field="frame")
        self.frame = frame
        report = RenewalReport()
        if self._stack:
            vis = np.asarray(is_visible([p.data for p in self._stack]), dtype=bool)
            if vis.shape != (len(self._stack),):
                raise InputError(f"is_visible returned shape {vis.shape}, expected "
                                 f"({len(self._stack)},)", field="is_visible")
        else:
            vis = np.zeros(0, bool)
        survivors = [p for p, v in zip(self._stack, vis) if v]
        report.dropped.extend(p.id for p, v in zip(self._stack, vis) if not v)
        n_dropped = len(self._stack) - len(survivors)
        due = [p for p in survivors if p.expires <= frame]
        keep = [p for p in survivors if p.expires > frame]
        added: list[TrackedPoint] = []
        for p in due:                                   # top first: LIFO
            report.popped.append(p.id)
            new = propose(p.data, rng)
            if new is not None:
                added.append(TrackedPoint(self._new_id(), new, frame, frame + self.lifetime))
        if refill and n_dropped and survivors:
            for _ in range(n_dropped):
                near = survivors[int(rng.integers(len(survivors)))]
                new = propose(near.data, rng)
                if new is not None:
                    added.append(TrackedPoint(self._new_id(), new, frame, frame + self.lifetime))
        report.added.extend(p.id for p in added)
        self._stack = keep + added                       # new points slide under the bottom
        return report
