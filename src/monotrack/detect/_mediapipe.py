"""MediaPipe Pose (BlazePose, the legacy ``mediapipe.solutions.pose`` API) as a
:class:`~monotrack.detect.KeypointDetector`: 33 keypoints, their 3D world landmarks (metres,
origin between the hips: :attr:`~monotrack.detect.PersonDetection.world`) and a person mask per
frame.

An optional extra (``pip install 'monotrack[detect]'``, mediapipe 0.10.14): its wheel ships the
pose detector, the ``full`` landmark model (``model_complexity=1``) and the segmentation head.
Nothing is downloaded at run time: a model the installed wheel lacks is refused.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import cv2
import numpy as np

from monotrack.detect._base import MEDIAPIPE_POSE_NAMES, PersonDetection
from monotrack.errors import InputError

__all__ = ["MediaPipePose"]

EXTRA_MESSAGE = "the keypoint detector needs the optional extra: pip install 'monotrack[detect]'"

#: landmark model file per ``model_complexity`` (inside the mediapipe package)
_LANDMARK_MODELS = {0: "pose_landmark_lite.tflite", 1: "pose_landmark_full.tflite",
                    2: "pose_landmark_heavy.tflite"}


def _import_mediapipe():
    """The mediapipe module, or InputError (one line) saying how to install it."""
    # MediaPipe's C++ side logs to stderr through glog/absl; keep only its errors
    os.environ.setdefault("GLOG_minloglevel", "2")
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    try:
        import mediapipe
    except ImportError:
        raise InputError(EXTRA_MESSAGE, field="detector") from None
    return mediapipe


class MediaPipePose:
    """MediaPipe Pose on BGR (or grey) frames: one person's 33 keypoints, world landmarks and
    mask.

    Parameters
    ----------
    model_complexity : {0, 1, 2}
        Landmark model: lite, full, heavy. mediapipe 0.10.14's wheel ships only ``1`` (full);
        the others would be downloaded by mediapipe, which this class refuses to let happen.
    segmentation : bool
        Also return the person mask (slightly slower, see docs/detect.md).
    min_detection_confidence, min_tracking_confidence : float in [0, 1]
        MediaPipe's thresholds: to accept a person found by the detector, and to keep tracking
        it from the previous frame's landmarks (below it the detector runs again).
    static_image_mode : bool
        Run the person detector on every frame (independent images) instead of tracking.
    working_width : int, optional
        Downscale frames wider than this (keeping the aspect ratio) before detection, for
        speed; keypoints and mask are returned in full-image pixels all the same.

    Attributes
    ----------
    names : tuple of str, (33,)
        :data:`MEDIAPIPE_POSE_NAMES`.
    description : str
        ``"mediapipe-pose <version> model_complexity=<c> segmentation=<0|1> ..."``.

    Raises
    ------
    InputError
        mediapipe not installed (``field="detector"``), a mediapipe without the legacy
        ``solutions`` API or without the model files, or an invalid parameter (named).

    Notes
    -----
    Pixels: MediaPipe's normalised ``x`` is measured from the left *edge* of the image in
    image widths, so ``u = x W - 0.5`` (and ``v = y H - 0.5``) in monotrack's convention, whose
    origin is the centre of the top-left pixel. World landmarks: MediaPipe's
    ``pose_world_landmarks`` as they are (``z`` grows away from the camera: on the Pose2Sim
    cam04 clip, frames 70-90, the right knee's ``z`` exceeds the right hip's by 0.10-0.17 m, the
    knee being the farther). Use as a context manager, or call :meth:`close`, to free the graph.
    """

    names = MEDIAPIPE_POSE_NAMES

    def __init__(self, model_complexity: int = 1, segmentation: bool = True,
                 min_detection_confidence: float = 0.5, min_tracking_confidence: float = 0.5,
                 static_image_mode: bool = False, working_width: int | None = None):
        if model_complexity not in _LANDMARK_MODELS:
            raise InputError(f"expected 0, 1 or 2, got {model_complexity!r}",
                             field="model_complexity")
        for name, v in (("min_detection_confidence", min_detection_confidence),
                        ("min_tracking_confidence", min_tracking_confidence)):
            if not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
                raise InputError(f"expected a number in [0, 1], got {v!r}", field=name)
        if working_width is not None and (int(working_width) != working_width
                                          or working_width < 32):
            raise InputError(f"expected a width of at least 32 pixels, got {working_width!r}",
                             field="working_width")
        mp = _import_mediapipe()
        version = getattr(mp, "__version__", "unknown")
        solutions = getattr(mp, "solutions", None)
        pose_mod = getattr(solutions, "pose", None) if solutions is not None else None
        if pose_mod is None or not hasattr(pose_mod, "Pose"):
            raise InputError(f"mediapipe {version} has no legacy solutions.pose API; install "
                             "mediapipe==0.10.14 (pip install 'monotrack[detect]')",
                             field="detector")
        root = Path(mp.__file__).resolve().parent / "modules"
        needed = [root / "pose_detection" / "pose_detection.tflite",
                  root / "pose_landmark" / _LANDMARK_MODELS[model_complexity]]
        missing = [p.name for p in needed if not p.is_file()]
        if missing:
            shipped = [c for c, f in _LANDMARK_MODELS.items()
                       if (root / "pose_landmark" / f).is_file()]
            use = (f"use model_complexity {' or '.join(map(str, shipped))}" if shipped
                   else "reinstall mediapipe==0.10.14")
            raise InputError(f"mediapipe {version} ships no {', '.join(missing)} and nothing is "
                             f"downloaded: {use}", field="model_complexity")
        names = tuple(lm.name.lower() for lm in pose_mod.PoseLandmark)
        if names != MEDIAPIPE_POSE_NAMES:  # pragma: no cover - a different mediapipe
            raise InputError(f"mediapipe {version} has other pose landmarks than the 33 "
                             "expected", field="detector")
        self.model_complexity = int(model_complexity)
        self.segmentation = bool(segmentation)
        self.static_image_mode = bool(static_image_mode)
        self.working_width = None if working_width is None else int(working_width)
        self.version = version
        self.description = (f"mediapipe-pose {version} model_complexity={self.model_complexity} "
                            f"segmentation={int(self.segmentation)} static_image_mode="
                            f"{int(self.static_image_mode)} min_detection_confidence="
                            f"{min_detection_confidence:g} min_tracking_confidence="
                            f"{min_tracking_confidence:g} working_width={self.working_width}")
        self._pose = pose_mod.Pose(static_image_mode=self.static_image_mode,
                                   model_complexity=self.model_complexity,
                                   smooth_landmarks=True,
                                   enable_segmentation=self.segmentation,
                                   smooth_segmentation=True,
                                   min_detection_confidence=float(min_detection_confidence),
                                   min_tracking_confidence=float(min_tracking_confidence))

    def __call__(self, image: np.ndarray) -> PersonDetection | None:
        """Detect the person in the next frame.

        Parameters
        ----------
        image : ndarray, (H, W, 3) uint8 BGR or (H, W) uint8 grey

        Returns
        -------
        PersonDetection or None
            Pixels of the full image, confidence = MediaPipe's visibility, mask (H, W) float32
            when ``segmentation``, ``world`` (33, 3) metres = MediaPipe's
            ``pose_world_landmarks`` (origin midway between the hips, ``x`` right, ``y`` down,
            ``z`` away from the camera; None when MediaPipe gives none); None when no person
            is found.
        """
        if self._pose is None:
            raise InputError("the detector is closed", field="detector")
        img = np.asarray(image)
        if img.dtype != np.uint8 or not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 3)):
            raise InputError(f"expected an (H, W, 3) BGR or (H, W) grey uint8 image, got "
                             f"{img.dtype} {img.shape}", field="image")
        h, w = img.shape[:2]
        if self.working_width is not None and w > self.working_width:
            s = self.working_width / w
            # INTER_LINEAR: INTER_AREA costs 16 ms on a 1080p frame at a non-integer ratio, and
            # the network resamples its 256 x 256 crop anyway
            img = cv2.resize(img, (self.working_width, max(1, round(h * s))),
                             interpolation=cv2.INTER_LINEAR)
        rgb = cv2.cvtColor(img, cv2.COLOR_GRAY2RGB if img.ndim == 2 else cv2.COLOR_BGR2RGB)
        with warnings.catch_warnings():
            # protobuf's deprecation notice, raised by mediapipe on every call
            warnings.filterwarnings("ignore", message=".*GetPrototype", category=UserWarning)
            res = self._pose.process(rgb)
        if res.pose_landmarks is None:
            return None
        lm = res.pose_landmarks.landmark
        xy = np.array([[p.x, p.y] for p in lm], float)
        # normalised coordinates are fractions of the (any-size) image from its outer edges;
        # cv2.resize maps edges onto edges, so the full size converts them directly
        pixels = xy * (w, h) - 0.5
        conf = np.clip(np.array([p.visibility for p in lm], float), 0.0, 1.0)
        mask = None
        if self.segmentation and res.segmentation_mask is not None:
            mask = np.asarray(res.segmentation_mask, dtype=np.float32)
            if mask.shape != (h, w):
                mask = cv2.resize(mask, (w, h), interpolation=cv2.INTER_LINEAR)
            mask = np.clip(mask, 0.0, 1.0)
        world = None
        if res.pose_world_landmarks is not None:
            # metres, person-centred: independent of the image size and of working_width
            world = np.array([[p.x, p.y, p.z] for p in res.pose_world_landmarks.landmark], float)
            if world.shape != (len(self.names), 3):  # pragma: no cover - a different mediapipe
                world = None
        return PersonDetection(self.names, pixels, conf, mask, image_size=(w, h), world=world)

    def reset(self) -> None:
        """Forget the tracked person (after a cut): the next frame runs the person detector."""
        if self._pose is not None:
            self._pose.reset()

    def close(self) -> None:
        """Free the MediaPipe graph; the detector cannot be used afterwards."""
        if self._pose is not None:
            self._pose.close()
            self._pose = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass
