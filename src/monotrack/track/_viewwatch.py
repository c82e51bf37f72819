"""A knocked camera told from a moving body: the keypoints' apparent acceleration.

The tracker runs two watches of this kind: one on the detected keypoints (each frame, before
anything is matched), one on the origins of the model's parts at the frame's own measurement
(the gated localisation of points and limbs: a few tenths of a pixel, against the keypoints'
pixel of jitter; it sees smaller knocks, as long as the points and limbs are found at the
knocked frame, i.e. within their search windows).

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


class ViewWatch:
    """The view's displacement, followed from the keypoints frame by frame.

    Parameters
    ----------
    accel : float
        The largest apparent acceleration of the least-accelerating keypoint a body makes,
        m/s².
    sigmas : float
        Noise allowance, in the propagated keypoint sigmas.
    persist : int
        A displacement held for this many frames is a camera that moved for good.
    dt : float
        Frame period, seconds.
    min_points : int
        Fewer common points than this in three frames and the test is not made.
    what : str
        What the points are, for the messages.
    """

    def __init__(self, accel: float, sigmas: float, persist: int, dt: float,
                 min_points: int = MIN_KEYPOINTS, what: str = "every keypoint jumped at once"):
        self.accel, self.sigmas, self.persist, self.dt = float(accel), float(sigmas), \
            int(persist), float(dt)
        self.min_points, self.what = int(min_points), what
        self.offset = np.zeros(2)
        self.onset: int | None = None   # frame the current displacement appeared
        self._history: list[tuple[int, dict]] = []  # last two frames: {name: (pixel, sigma)}
        self.last_jump: dict | None = None  # the figures of the last jump found (for the log)
        self._jitter: list[float] = []  # recent |A| / ||w||: position jitter samples, pixels
        self._unconfirmed: np.ndarray | None = None  # the onset's step, until the next test

    @property
    def displaced(self) -> bool:
        return self.onset is not None

    def observe(self, frame: int, keypoints, px_per_m: float) -> str | None:
        """Take frame ``frame``'s keypoints (``KeypointMatch`` list, possibly empty);
        return what happened to the view: ``None`` (nothing), ``"jumped"``, ``"returned"``,
        ``"moved"`` (held for ``persist`` frames: taken as the new view)."""
        now = {m.name: (np.asarray(m.pixel, float) - self.offset, float(m.sigma_px))
               for m in keypoints}
        event = None
        if self.displaced and frame - self.onset >= self.persist:
            self.last_jump = {"frame": self.onset, "offset": self.offset.copy()}
            self._forget()
            now = {m.name: (np.asarray(m.pixel, float), float(m.sigma_px)) for m in keypoints}
            event = "moved"
        elif len(self._history) == 2:
            event = self._test(frame, now, px_per_m)
            if event is not None:
                now = {m.name: (np.asarray(m.pixel, float) - self.offset, float(m.sigma_px))
                       for m in keypoints}
        if len(now) >= self.min_points:
            self._history = (self._history + [(frame, now)])[-2:]
        return event

    def _test(self, c: int, zc: dict, px_per_m: float) -> str | None:
        (a, za), (b, zb) = self._history
        names = [n for n in zc if n in za and n in zb]
        if len(names) < self.min_points or not (np.isfinite(px_per_m) and px_per_m > 0):
            return None
        h1, h2 = b - a, c - b
        wa, wb, wc = 2 / (h1 * (h1 + h2)), -2 / (h1 * h2), 2 / (h2 * (h1 + h2))
        A = np.array([wa * za[n][0] + wb * zb[n][0] + wc * zc[n][0] for n in names])
        wn = np.sqrt(wa ** 2 + wb ** 2 + wc ** 2)
        mag = np.linalg.norm(A, axis=1)
        sig = wn * (np.full(len(names), self.jitter_px()) if len(self._jitter) >= MIN_JITTER_SAMPLES
                    else np.array([zc[n][1] for n in names]))
        bound = self.accel * self.dt ** 2 * px_per_m + self.sigmas * sig
        step = np.median(A, axis=0) * h2 * (h1 + h2) / 2  # the step at c that explains A
        if self.displaced and np.linalg.norm(step + self.offset) < np.linalg.norm(step):
            self.last_jump = {"frame": c, "offset": -self.offset.copy(),
                              "accel": np.linalg.norm(A, axis=1), "bound": bound}
            self._forget(keep_history=True)
            return "returned"
        if self._unconfirmed is not None:
            first = self._unconfirmed
            self._unconfirmed = None
            if np.linalg.norm(step - first) < np.linalg.norm(step):
                # the corrected positions go on moving away as much again: the keypoints'
                # velocity changed (a ramp, an impact), their positions did not step
                self.last_jump = {"frame": self.onset, "offset": first}
                self._forget()
                return "not a step"
        if not np.all(mag > bound):
            self._jitter = (self._jitter + list(mag / wn))[-JITTER_SAMPLES:]
        if np.all(mag > bound):
            self.offset = self.offset + step
            if self.onset is None:
                self.onset = c
                self._unconfirmed = step.copy()
            self.last_jump = {"frame": c, "offset": step, "mm_per_px": 1000 / px_per_m,
                              "accel": np.linalg.norm(A, axis=1), "bound": bound}
            if np.linalg.norm(self.offset) < np.min(bound):  # jumped back some other way
                self._forget(keep_history=True)
                return "returned"
            return "jumped"
        return None

    def jitter_px(self) -> float:
        """The detector's frame-to-frame jitter per image coordinate, pixels (the recent
        samples' median over the Rayleigh median's sqrt(2 ln 2))."""
        return max(MIN_JITTER_PX, float(np.median(self._jitter)) / np.sqrt(2 * np.log(2)))

    def _forget(self, keep_history: bool = False) -> None:
        self.offset = np.zeros(2)
        self.onset = None
        self._unconfirmed = None
        if not keep_history:
            self._history = []

    def reason(self, frame: int, px_per_m: float) -> str:
        """Why a frame of a displaced view is not measured."""
        o = self.offset
        mm = 1000 * np.linalg.norm(o) / px_per_m if px_per_m > 0 else float("nan")
        return (f"the view is displaced by ({o[0]:+.0f}, {o[1]:+.0f}) px since frame "
                f"{self.onset} ({self.what}, ~{mm:.0f} mm in "
                f"{1000 * self.dt:.0f} ms: more than a body's "
                f"{self.accel / 9.81:.0f} g; a knocked camera): not a measurement")

    # checkpoints ---------------------------------------------------------------------------
    def state(self) -> dict:
        return {"offset": self.offset.tolist(), "onset": self.onset,
                "jitter": list(map(float, self._jitter)),
                "unconfirmed": None if self._unconfirmed is None else self._unconfirmed.tolist(),
                "history": [(f, {n: (p.tolist(), s) for n, (p, s) in z.items()})
                            for f, z in self._history]}

    def load_state(self, d: dict | None) -> None:
        d = d or {}
        self.offset = np.asarray(d.get("offset", [0.0, 0.0]), float)
        self.onset = None if d.get("onset") is None else int(d["onset"])
        self._jitter = [float(x) for x in d.get("jitter", [])]
        u = d.get("unconfirmed")
        self._unconfirmed = None if u is None else np.asarray(u, float)
        self._history = [(int(f), {n: (np.asarray(p, float), float(s)) for n, (p, s) in
                                   dict(z).items()}) for f, z in d.get("history", [])]
