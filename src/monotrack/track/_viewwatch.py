"""A knocked camera told from a moving body: the keypoints' apparent acceleration.

The tracker feeds one watch (one displacement of the view) from two channels: the detected
keypoints (each frame, before anything is matched) and the origins of the model's parts at the
frame's own measurement (the gated localisation of points and limbs: a few tenths of a pixel,
against the keypoints' pixel of jitter; it sees smaller knocks, as long as the points and limbs
are found at the knocked frame, i.e. within their search windows). Either may see a jump, and
either its return.

A camera knocked for a few frames moves the whole image: every detected keypoint jumps by the
same image vector at once, and back when the view returns. A body cannot do that: between
frames its keypoints' image positions change with bounded accelerations, and at least one of a
leg's keypoints (the hip: the pelvis accelerates by less than about 3 g even in running) moves
plausibly. On a flat background the image shows nothing else of the camera's motion, so this is
the evidence the tracker has (docs/tracker.md, "A knocked camera").

The test, per frame c with the keypoints of the two previous frames a < b that had them (the
same names, at least :data:`MIN_KEYPOINTS`): each keypoint's apparent acceleration

    A = 2 [(z_c - z_b) / (c - b) - (z_b - z_a) / (b - a)] / (c - a)      (pixels / frame²)

(the second difference for consecutive frames) of the positions ``z`` corrected by the view's
current displacement. The view **jumped** when every keypoint's ``|A|`` exceeds what the body
allows, ``accel_px + sigmas * sigma_A``: ``accel_px`` the largest plausible acceleration
(m/s²) times the frame period squared at the body's depth (pixels per metre ``fx / Z``),
``sigma_A`` the detector's frame-to-frame jitter propagated through the difference
(``sqrt(6) sigma`` for consecutive frames). The jitter is estimated from the keypoints' own
second differences over the last :data:`JITTER_SAMPLES` (their median, a Rayleigh scale: the
body's real accelerations in them make it larger, never smaller); until there are
:data:`MIN_JITTER_SAMPLES` of them, each keypoint's sigma is used. Not that sigma afterwards:
it is a keypoint's absolute error (the detector's bias about the joint, which changes slowly
and cancels in the difference, and its jitter), two to three times the jitter on the
synthetic detector. The jump's size (the median keypoint's step) is added to the view's
displacement. The next test confirms it: a step leaves the corrected positions still, a change
of velocity (an impact: the keypoints go on moving away as much again) does not, and is
forgotten. While the view is displaced the frames are not measurements. It **returns** when
a later step is nearer minus the displacement than zero; a displacement held for ``persist``
frames is a camera that moved for good: forgotten, and the tracker re-acquires in the new view.

A **probe** (``observe(..., probe=True)``) is a frame that is no measurement, searched wider
only to look at the view (without a detector, the parts are the only channel, and a knock
beyond the search windows leaves its frame with no measurement at all). Its points count when
they show a jump that is one rigid step — every point's acceleration the same image vector
within the body's bound: a wide search may lock onto something else, a knocked view moves
everything alike — or a return, or while the view is displaced; otherwise the watch is left
exactly as it was. :meth:`ViewWatch.reaches` says whether a step of the probe's size could be
seen at all over the frames since the channel's last two.
"""

from __future__ import annotations

import numpy as np

#: Fewer common keypoints than this in three frames and the test is not made.
MIN_KEYPOINTS = 3
#: The detector's jitter is estimated from this many recent second differences (keypoints x
#: frames) ...
JITTER_SAMPLES = 90
#: ... once there are this many (before: the keypoints' sigmas).
MIN_JITTER_SAMPLES = 15
#: Its smallest value, pixels (a noise-free detector still quantises).
MIN_JITTER_PX = 0.3


class _Channel:
    """One kind of observed point (keypoints, the measured parts): its last two frames and
    its jitter samples."""

    def __init__(self, min_points: int, what: str):
        self.min_points, self.what = int(min_points), what
        self.history: list[tuple[int, dict]] = []  # last two frames: {name: (pixel, sigma)}
        self.jitter: list[float] = []  # recent |A| / ||w||: position jitter samples, pixels

    def jitter_px(self) -> float:
        """The frame-to-frame jitter per image coordinate, pixels (the recent samples' median
        over the Rayleigh median's sqrt(2 ln 2))."""
        return max(MIN_JITTER_PX, float(np.median(self.jitter)) / np.sqrt(2 * np.log(2)))


class ViewWatch:
    """The view's displacement, followed frame by frame from one or more kinds of points.

    The displacement is one; each kind of point (``channel``: the detected keypoints, the
    parts at the frame's measurement) has its own history and jitter, and any of them may see
    the view jump, return, or stay.

    Parameters
    ----------
    accel : float
        The largest apparent acceleration of the least-accelerating point a body makes, m/s².
    sigmas : float
        Noise allowance, in the propagated jitter sigmas.
    persist : int
        A displacement held for this many frames is a camera that moved for good.
    dt : float
        Frame period, seconds.
    channels : dict, optional
        ``{name: (min_points, what)}``: fewer common points than ``min_points`` in three frames
        and that channel's test is not made; ``what`` names its points in the messages.
        Default: one channel, ``"keypoints"``.
    """

    def __init__(self, accel: float, sigmas: float, persist: int, dt: float,
                 channels: dict | None = None):
        self.accel, self.sigmas, self.persist, self.dt = float(accel), float(sigmas), \
            int(persist), float(dt)
        channels = channels or {"keypoints": (MIN_KEYPOINTS, "every keypoint")}
        self.channels = {k: _Channel(*v) for k, v in channels.items()}
        self.offset = np.zeros(2)
        self.onset: int | None = None   # frame the current displacement appeared
        self.seen_by: str | None = None  # the channel that saw it
        self.last_jump: dict | None = None  # the figures of the last event (for the log)
        self._unconfirmed: np.ndarray | None = None  # the onset's step, until the next test

    @property
    def displaced(self) -> bool:
        return self.onset is not None

    def observe(self, frame: int, points, px_per_m: float, channel: str = "keypoints",
                probe: bool = False) -> str | None:
        """Take frame ``frame``'s points of ``channel`` (objects with ``name``, ``pixel``,
        ``sigma_px``, e.g. ``KeypointMatch``; possibly none); return what happened to the
        view: ``None`` (nothing), ``"jumped"``, ``"returned"``, ``"not a step"`` (the frame
        after a jump shows the points' velocity changed, not their positions: a body's impact;
        the jump is forgotten), ``"moved"`` (held for ``persist`` frames: taken as the new
        view).

        ``probe``: the points come from a search made only to look at the view (a frame that
        is no measurement, searched wider): they count only if they show an event — a jump
        only if it is one rigid step, every point's acceleration the same vector within the
        body's bound — or while the view is displaced; otherwise the watch is left exactly as
        it was, as if the frame had shown nothing.
        """
        if probe:
            saved = self._snapshot()
            event = self._observe(frame, points, px_per_m, channel, probe=True)
            if event is None and not self.displaced:
                self._restore(saved)
            return event
        return self._observe(frame, points, px_per_m, channel)

    def reaches(self, frame: int, step_px: float, px_per_m: float, channel: str) -> bool:
        """Whether a step of the view of ``step_px`` at ``frame`` could be seen by ``channel``'s
        test: it has two frames of history, and over their gaps to ``frame`` (the divided
        difference's weights) such a step is an apparent acceleration beyond the body's
        ``accel`` (after a long gap a body may have moved that far: nothing to see)."""
        ch = self.channels[channel]
        if len(ch.history) < 2 or not (np.isfinite(px_per_m) and px_per_m > 0):
            return False
        (a, _), (b, _) = ch.history
        h1, h2 = b - a, frame - b
        return h2 > 0 and 2 * step_px / (h2 * (h1 + h2)) > self.accel * self.dt ** 2 * px_per_m

    def _snapshot(self):
        return (self.offset.copy(), self.onset, self.seen_by, self.last_jump,
                None if self._unconfirmed is None else self._unconfirmed.copy(),
                {k: (list(ch.history), list(ch.jitter)) for k, ch in self.channels.items()})

    def _restore(self, saved) -> None:
        (self.offset, self.onset, self.seen_by, self.last_jump, self._unconfirmed,
         channels) = saved
        for k, (history, jitter) in channels.items():
            self.channels[k].history, self.channels[k].jitter = history, jitter

    def _observe(self, frame: int, points, px_per_m: float, channel: str,
                 probe: bool = False) -> str | None:
        ch = self.channels[channel]

        def corrected():
            return {m.name: (np.asarray(m.pixel, float) - self.offset, float(m.sigma_px))
                    for m in points}

        now = corrected()
        event = None
        if self.displaced and frame - self.onset >= self.persist:
            self.last_jump = {"frame": self.onset, "offset": self.offset.copy()}
            self._forget(clear=True)
            now = corrected()
            event = "moved"
        elif len(ch.history) == 2:
            before = self.offset.copy()
            event = self._test(ch, frame, now, px_per_m, probe)
            if event is not None:
                self._shift_others(ch, frame, self.offset - before)
                now = corrected()
        if len(now) >= ch.min_points:
            ch.history = (ch.history + [(frame, now)])[-2:]
        return event

    def _test(self, ch: _Channel, c: int, zc: dict, px_per_m: float, probe: bool = False
              ) -> str | None:
        (a, za), (b, zb) = ch.history
        names = [n for n in zc if n in za and n in zb]
        if len(names) < ch.min_points or not (np.isfinite(px_per_m) and px_per_m > 0):
            return None
        h1, h2 = b - a, c - b
        wa, wb, wc = 2 / (h1 * (h1 + h2)), -2 / (h1 * h2), 2 / (h2 * (h1 + h2))
        A = np.array([wa * za[n][0] + wb * zb[n][0] + wc * zc[n][0] for n in names])
        wn = np.sqrt(wa ** 2 + wb ** 2 + wc ** 2)
        mag = np.linalg.norm(A, axis=1)
        sig = wn * (np.full(len(names), ch.jitter_px()) if len(ch.jitter) >= MIN_JITTER_SAMPLES
                    else np.array([zc[n][1] for n in names]))
        bound = self.accel * self.dt ** 2 * px_per_m + self.sigmas * sig
        step = np.median(A, axis=0) * h2 * (h1 + h2) / 2  # the step at c that explains A
        figures = {"frame": c, "accel": mag, "bound": bound, "mm_per_px": 1000 / px_per_m,
                   "what": ch.what, "probe": probe}
        if self.displaced and np.linalg.norm(step + self.offset) < np.linalg.norm(step):
            self.last_jump = {**figures, "offset": -self.offset.copy()}
            self._forget()
            return "returned"
        if self._unconfirmed is not None:
            first = self._unconfirmed
            self._unconfirmed = None
            if np.linalg.norm(step - first) < np.linalg.norm(step):
                # the corrected positions go on moving away as much again: the points'
                # velocity changed (a ramp, an impact), their positions did not step
                self.last_jump = {**figures, "frame": self.onset, "offset": first}
                self._forget(clear=True)
                return "not a step"
        if not np.all(mag > bound):
            ch.jitter = (ch.jitter + list(mag / wn))[-JITTER_SAMPLES:]
            return None
        if probe and not np.all(np.linalg.norm(A - np.median(A, axis=0), axis=1) <= bound):
            # a wide search may lock onto something else: a knocked view moves every point by
            # one image vector, and what is left is the body's own acceleration
            return None
        self.offset = self.offset + step
        if self.onset is None:
            self.onset, self.seen_by = c, ch.what
            self._unconfirmed = step.copy()
        self.last_jump = {**figures, "offset": step}
        if np.linalg.norm(self.offset) < np.min(bound):  # jumped back some other way
            self._forget()
            return "returned"
        return "jumped"

    def _shift_others(self, ch: _Channel, frame: int, delta: np.ndarray) -> None:
        """The displacement changed by ``delta`` at ``frame``: another channel's entry of
        this frame (stored corrected by the old displacement) is corrected by the new one."""
        if not np.any(delta):
            return
        for other in self.channels.values():
            if other is not ch and other.history and other.history[-1][0] == frame:
                f, z = other.history[-1]
                other.history[-1] = (f, {n: (p - delta, s) for n, (p, s) in z.items()})

    def jitter_px(self, channel: str = "keypoints") -> float:
        """The jitter of ``channel``'s points per image coordinate, pixels."""
        return self.channels[channel].jitter_px()

    def _forget(self, clear: bool = False) -> None:
        """No displacement any more; ``clear``: the channels' histories (corrected by a
        displacement that was not one, or of the view before it moved) are dropped."""
        self.offset = np.zeros(2)
        self.onset = self.seen_by = None
        self._unconfirmed = None
        if clear:
            for ch in self.channels.values():
                ch.history = []

    def reason(self, frame: int, px_per_m: float) -> str:
        """Why a frame of a displaced view is not measured."""
        o = self.offset
        mm = 1000 * np.linalg.norm(o) / px_per_m if px_per_m > 0 else float("nan")
        return (f"the view is displaced by ({o[0]:+.0f}, {o[1]:+.0f}) px since frame "
                f"{self.onset} ({self.seen_by} jumped at once, ~{mm:.0f} mm in "
                f"{1000 * self.dt:.0f} ms: more than a body's "
                f"{self.accel / 9.81:.0f} g; a knocked camera): not a measurement")

    # checkpoints ---------------------------------------------------------------------------
    def state(self) -> dict:
        return {"offset": self.offset.tolist(), "onset": self.onset, "seen_by": self.seen_by,
                "unconfirmed": None if self._unconfirmed is None else self._unconfirmed.tolist(),
                "channels": {k: {"jitter": list(map(float, ch.jitter)),
                                 "history": [(f, {n: (p.tolist(), s) for n, (p, s) in z.items()})
                                             for f, z in ch.history]}
                             for k, ch in self.channels.items()}}

    def load_state(self, d: dict | None) -> None:
        d = d or {}
        self.offset = np.asarray(d.get("offset", [0.0, 0.0]), float)
        self.onset = None if d.get("onset") is None else int(d["onset"])
        self.seen_by = d.get("seen_by")
        u = d.get("unconfirmed")
        self._unconfirmed = None if u is None else np.asarray(u, float)
        for k, ch in self.channels.items():
            c = dict(d.get("channels", {})).get(k, {})
            ch.jitter = [float(x) for x in c.get("jitter", [])]
            ch.history = [(int(f), {n: (np.asarray(p, float), float(s)) for n, (p, s) in
                                    dict(z).items()}) for f, z in c.get("history", [])]
