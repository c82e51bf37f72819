"""Image formation and the sequence writer behind ``monotrack synth``.

Image formation, per frame: Z-buffer render (:func:`monotrack.render.render`, optionally at
``supersample``× resolution then box-averaged, i.e. pixel-area integration), albedo from a solid
texture of each part's rest model-frame surface point, Lambertian shading with smooth normals
(a light near the camera), a white background, optional motion blur (the mean of
``blur_samples`` renders spread over the exposure), Gaussian sensor noise, rounding to 8 bits.
The truth is the pose at the middle of the exposure.
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from monotrack.camera import Camera, save_camera
from monotrack.datasets import shipped_model_path
from monotrack.errors import InputError
from monotrack.model import ArticulatedModel, load_model
from monotrack.render import lambert_shading, render
from monotrack.synth._scenes import LEG_VIEWS, SCENES, PedalScene, cycling_camera, make_scene
from monotrack.synth._texture import SolidTexture
from monotrack.transforms import rvec_tvec_from_pose3

__all__ = ["SynthConfig", "Synthesizer", "default_model_path", "write_sequence", "OUTPUTS",
           "SYNTH_SCENES", "CLOTHING", "CAMERA_PRESETS", "BACKGROUNDS", "camera_preset_fields",
           "make_synthesizer"]

OUTPUTS = ("mp4", "png", "ffv1")
#: Every scene of ``monotrack synth``: the two-link ones (:data:`SCENES`) and ``cyclist``.
SYNTH_SCENES = (*SCENES, "cyclist")
#: Clothing presets of the cyclist scene.
CLOTHING = ("tights", "shorts", "jeans")
#: The cyclist scene's default cadence range (rpm).
CYCLIST_CADENCE_RANGE = (50.0, 110.0)
_MODEL_DIRS = {"cycling-leg": "leg", "pvc-pipes": "pvc_pipes", "cyclist": "lower_body"}
#: Config fields of the cyclist scene only: left out of meta.json when None (so the other
#: scenes' meta.json stay byte-identical to those written before the fields existed).
_CYCLIST_FIELDS = ("clothing", "cadence_range", "subject_variation", "subject_scale",
                   "camera_preset",
                   "focal_640", "background", "lighting", "rolling_shutter_s")
#: Backgrounds of the cyclist scene: the leg scene's light gradient, or a textured room.
BACKGROUNDS = ("plain", "room")
#: Lighting of the cyclist scene: constant, or slow drawn changes (exposure and light direction).
LIGHTING = ("constant", "varying")

#: Phone-like camera presets of the cyclist scene (hand-chosen, typical of a phone's main
#: camera: 26 mm-equivalent lens, 69° horizontal field of view, ``fx = 0.722 · width``;
#: exposure as a fraction of the frame period with motion blur; noise from the gain a short
#: exposure needs indoors; a rolling shutter's top-to-bottom readout time).
CAMERA_PRESETS = {
    "1080p30": {"width": 1920, "height": 1080, "fps": 30.0, "focal_640": 462.0, "blur": True,
                "shutter": 0.5, "noise_sigma": 2.5, "rolling_shutter_s": 0.025},
    "720p60": {"width": 1280, "height": 720, "fps": 60.0, "focal_640": 462.0, "blur": True,
               "shutter": 0.5, "noise_sigma": 3.0, "rolling_shutter_s": 0.012},
    "1080p240": {"width": 1920, "height": 1080, "fps": 240.0, "focal_640": 462.0, "blur": True,
                 "shutter": 0.9, "noise_sigma": 5.0, "rolling_shutter_s": 0.0035},
}


def camera_preset_fields(name: str) -> dict:
    """The :class:`SynthConfig` fields a camera preset sets (``camera_preset`` included).

    Raises
    ------
    InputError
        An unknown preset name.
    """
    if name not in CAMERA_PRESETS:
        raise InputError(f"expected one of {list(CAMERA_PRESETS)}, got {name!r}", None,
                         "camera_preset")
    return {"camera_preset": name, **CAMERA_PRESETS[name]}
LIGHT_CAM = (-0.3, -0.5, -1.0)  # towards the light, camera frame: above-left of the camera
AMBIENT = 0.45


@dataclass
class SynthConfig:
    """Every setting of a synthetic sequence (the CLI options; all saved in meta.json).

    Attributes
    ----------
    scene : {"cycling-leg", "pvc-pipes", "cyclist"}
    frames : int
    fps : float
    seed : int
        Seeds the texture, the sensor noise and the init perturbation; the motion is fixed.
    width, height : int
        Pixels.
    cadence_rpm : float
        The two-link scenes' constant cadence (the cyclist's is ``cadence_range``).
    view : {"side", "oblique", "front", "otherside"}
        Where the camera is (:func:`~monotrack.synth.cycling_camera`; the cyclist: side or
        oblique).
    noise_sigma : float
        Standard deviation of the additive Gaussian sensor noise, grey levels.
    blur : bool
        Motion blur: each frame is the mean of ``blur_samples`` renders over the exposure.
    blur_samples : int
    shutter : float
        Exposure time as a fraction of the frame period (used with ``blur``).
    supersample : int
        Render at this many times the resolution and average (anti-aliased edges).
    output : {"mp4", "png", "ffv1"}
        ``video.mp4`` (MPEG-4 part 2, lossy), ``frames/%05d.png`` (lossless) or ``video.avi``
        (FFV1, lossless).
    init_rotation_deg, init_translation_m, init_dof_deg : float
        The size of the perturbation of the frame-0 truth written to ``init.json``: a rotation
        of exactly this angle about a random axis (applied in the model frame), a translation of
        exactly this length in a random direction (camera frame), and each DOF moved by exactly
        this much (degrees for rotation DOFs; translation DOFs by ``init_translation_m``) with a
        random sign.
    model_path : str or None
        model.json or its folder; None for the scene's shipped model.
    occluder_start : int or None
        First frame of an occluder: a textured grey vertical bar sweeping across the body
        during frames ``[occluder_start, occluder_start + occluder_frames)``, drawn over the
        image (the truth is unchanged). None (default): no occluder, and meta.json has no
        occluder fields (byte-identical to sequences made before the option existed).
    occluder_frames : int
    occluder_width_px : float
        Width of the bar, pixels.
    clothing : {"tights", "shorts", "jeans"} or None
        Cyclist scene only (None there means ``"tights"``): the look of the body.
    cadence_range : tuple of float or None
        Cyclist scene only (None there means (50, 110)): the cadence's knots are drawn
        uniformly in this range (rpm), from ``seed``.
    subject_variation : float or None
        Cyclist scene only: the drawn subject differs from the tracking model — each segment
        length (thigh, shank, foot, pelvis width and height) and the body mass times
        ``1 + v · U(-1, 1)`` (from ``[seed, 7]``); the frames show that subject, ``model/`` is
        the tracking model. None: the subject is the model.
    subject_scale : float or None
        Cyclist scene only, instead of ``subject_variation``: every one of those lengths
        times this factor (0.7–1.3), the mass times its cube (a subject 6 % bigger: 1.06).
    camera_preset : str or None
        Cyclist scene only: the name of the :data:`CAMERA_PRESETS` entry the size, fps, focal
        length, blur, shutter and noise were taken from (:func:`camera_preset_fields`;
        recorded, not applied here).
    focal_640 : float or None
        Cyclist scene only: ``fx = fy = focal_640 · width / 640`` (None: 900, the leg scene's).
    background : {"plain", "room"} or None
        Cyclist scene only (None there means ``"plain"``): the leg scene's light gradient, or a
        textured room (wooden floor, painted wall with a door and a poster).
    lighting : {"constant", "varying"} or None
        Cyclist scene only (None there means ``"constant"``): ``varying`` changes the exposure
        (a gain on the whole image, 0.85-1.15) and turns the light (azimuth ±25°, elevation
        ±10°) along smooth ramps drawn from ``[seed, 9]``.
    rolling_shutter_s : float or None
        Cyclist scene only: the rows are read from top to bottom over this many seconds (at
        most the frame period); row ``v`` is seen at ``t + r ((v + 0.5) / H - 0.5)``, so the
        middle row at the frame's time (the truth's). None or 0: a global shutter.
    """

    scene: str = "cycling-leg"
    frames: int = 600
    fps: float = 60.0
    seed: int = 0
    width: int = 640
    height: int = 480
    cadence_rpm: float = 60.0
    view: str = "side"
    noise_sigma: float = 2.0
    blur: bool = False
    blur_samples: int = 5
    shutter: float = 0.5
    supersample: int = 1
    output: str = "mp4"
    init_rotation_deg: float = 2.0
    init_translation_m: float = 0.01
    init_dof_deg: float = 3.0
    model_path: str | None = None
    occluder_start: int | None = None
    occluder_frames: int = 15
    occluder_width_px: float = 40.0
    clothing: str | None = None
    cadence_range: tuple[float, float] | None = None
    subject_variation: float | None = None
    subject_scale: float | None = None
    camera_preset: str | None = None
    focal_640: float | None = None
    background: str | None = None
    lighting: str | None = None
    rolling_shutter_s: float | None = None

    def validate(self) -> "SynthConfig":
        """Check every field; raises :class:`InputError` naming the field."""
        def positive_int(name):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise InputError(f"expected a positive whole number, got {v!r}", None, name)

        def number(name, lo=None, lo_open=False, hi=None):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
                raise InputError(f"expected a finite number, got {v!r}", None, name)
            if lo is not None and (v <= lo if lo_open else v < lo):
                raise InputError(f"expected a number {'>' if lo_open else '>='} {lo}, got {v!r}",
                                 None, name)
            if hi is not None and v > hi:
                raise InputError(f"expected a number <= {hi}, got {v!r}", None, name)

        if self.scene not in SYNTH_SCENES:
            raise InputError(f"expected one of {list(SYNTH_SCENES)}, got {self.scene!r}", None,
                             "scene")
        views = ("side", "oblique") if self.scene == "cyclist" else LEG_VIEWS
        if self.view not in views:
            raise InputError(f"expected one of {', '.join(views)} for scene {self.scene!r}, "
                             f"got {self.view!r}", None, "view")
        if self.output not in OUTPUTS:
            raise InputError(f"expected one of {list(OUTPUTS)}, got {self.output!r}", None,
                             "output")
        for name in ("frames", "width", "height", "blur_samples", "supersample"):
            positive_int(name)
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) \
                or self.seed < 0:
            raise InputError(f"expected a non-negative whole number, got {self.seed!r}", None,
                             "seed")
        number("fps", 0.0, lo_open=True)
        number("cadence_rpm", 0.0, lo_open=True)
        number("noise_sigma", 0.0)
        number("shutter", 0.0, lo_open=True, hi=1.0)
        number("init_rotation_deg", 0.0)
        number("init_translation_m", 0.0)
        number("init_dof_deg", 0.0)
        if self.occluder_start is not None:
            v = self.occluder_start
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise InputError(f"expected a frame number >= 0, got {v!r}", None,
                                 "occluder_start")
            positive_int("occluder_frames")
            number("occluder_width_px", 0.0, lo_open=True)
        for name in _CYCLIST_FIELDS:
            if getattr(self, name) is not None and self.scene != "cyclist":
                raise InputError(f"only the cyclist scene has {name!r}, not {self.scene!r}",
                                 None, name)
        if self.clothing is not None and self.clothing not in CLOTHING:
            raise InputError(f"expected one of {list(CLOTHING)}, got {self.clothing!r}", None,
                             "clothing")
        if self.cadence_range is not None:
            r = self.cadence_range
            ok = (isinstance(r, (tuple, list)) and len(r) == 2
                  and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                          and np.isfinite(v) for v in r))
            if not ok or not (0 < r[0] <= r[1] <= 300):
                raise InputError(f"expected (low, high) rpm with 0 < low <= high <= 300, got "
                                 f"{r!r}", None, "cadence_range")
        if self.subject_variation is not None:
            number("subject_variation", 0.0, hi=0.3)
        if self.subject_scale is not None:
            number("subject_scale", 0.7, hi=1.3)
            if self.subject_variation:
                raise InputError("give subject_variation or subject_scale, not both", None,
                                 "subject_scale")
        if self.camera_preset is not None and self.camera_preset not in CAMERA_PRESETS:
            raise InputError(f"expected one of {list(CAMERA_PRESETS)}, got "
                             f"{self.camera_preset!r}", None, "camera_preset")
        if self.focal_640 is not None:
            number("focal_640", 0.0, lo_open=True)
        if self.background is not None and self.background not in BACKGROUNDS:
            raise InputError(f"expected one of {list(BACKGROUNDS)}, got {self.background!r}",
                             None, "background")
        if self.lighting is not None and self.lighting not in LIGHTING:
            raise InputError(f"expected one of {list(LIGHTING)}, got {self.lighting!r}", None,
                             "lighting")
        if self.rolling_shutter_s is not None:
            number("rolling_shutter_s", 0.0, hi=1.0 / self.fps)
        return self

    def meta_dict(self) -> dict:
        """The config as saved in meta.json (no occluder fields when there is none)."""
        d = asdict(self)
        if self.occluder_start is None:
            for name in ("occluder_start", "occluder_frames", "occluder_width_px"):
                del d[name]
        for name in _CYCLIST_FIELDS:
            if d[name] is None:
                del d[name]
            elif name == "cadence_range":
                d[name] = [float(v) for v in d[name]]
        return d


def default_model_path(scene: str) -> Path:
    """The shipped model folder of a scene: ``models/leg`` or ``models/pvc_pipes``.

    Found by :func:`monotrack.datasets.shipped_model_path` (``MONOTRACK_DATA``, else the
    installed data); an :class:`InputError` when it is missing.
    """
    return shipped_model_path(_MODEL_DIRS[scene]).parent


class Synthesizer:
    """Draws the frames of one configuration; the pieces behind :func:`write_sequence`.

    Parameters
    ----------
    config : SynthConfig
    model : ArticulatedModel, optional
        Default: loaded from ``config.model_path`` or the scene's shipped model.

    Attributes
    ----------
    model, scene (PedalScene), camera (Camera), cam_T_world (4, 4), camera_info (dict)
    """

    def __new__(cls, config: SynthConfig, model: ArticulatedModel | None = None):
        # Synthesizer(config) of the cyclist scene is a CyclistSynthesizer
        if cls is Synthesizer and getattr(config, "scene", None) == "cyclist":
            from monotrack.synth._cyclist_render import CyclistSynthesizer
            return super().__new__(CyclistSynthesizer)
        return super().__new__(cls)

    def __init__(self, config: SynthConfig, model: ArticulatedModel | None = None):
        config = self._resolve(config.validate())
        self.config = config
        if model is None:
            path = Path(config.model_path) if config.model_path else default_model_path(
                config.scene)
            if not (path.is_file() or (path / "model.json").is_file()):
                raise InputError("model not found (pass --model PATH)", path)
            model = load_model(path)
            self.model_path = path if path.is_dir() else path.parent
        else:
            self.model_path = None
        self.model = model
        try:
            self.scene = self._make_scene()
        except ValueError as exc:
            raise InputError(f"the model does not fit scene {config.scene!r}: {exc}",
                             self.model_path, None) from None
        self.camera, self.cam_T_world, self.camera_info = self._make_camera()
        s = config.supersample
        c = self.camera
        self.render_camera = c if s == 1 else Camera(
            c.width * s, c.height * s, c.fx * s, c.fy * s, (c.cx + 0.5) * s - 0.5,
            (c.cy + 0.5) * s - 0.5, c.dist)
        self.textures = self._make_textures()
        rows = np.arange(config.height, dtype=float)[:, None]
        self.background = np.broadcast_to(240.0 - 10.0 * rows / config.height,
                                          (config.height, config.width)).astype(np.float32)
        self.occluder = self._occluder_path() if config.occluder_start is not None else None

    # ------------------------------------------------------------------ scene hooks
    @staticmethod
    def _resolve(config: SynthConfig) -> SynthConfig:
        """The config with the scene's defaults filled in (none for the two-link scenes)."""
        return config

    def _make_scene(self) -> PedalScene:
        return make_scene(self.config.scene, self.model, self.config.cadence_rpm)

    def _make_camera(self) -> tuple[Camera, np.ndarray, dict]:
        cfg = self.config
        return cycling_camera(self.scene, cfg.view, cfg.width, cfg.height)

    def _make_textures(self) -> list[SolidTexture]:
        """One solid texture per part, seeded ``[seed, 0, part index]``."""
        textures = []
        for i, name in enumerate(self.model.part_names):
            V = np.asarray(self.model.parts[name].mesh.vertices, dtype=float)
            textures.append(SolidTexture([self.config.seed, 0, i]).bake(V.min(0) - 1e-3,
                                                                        V.max(0) + 1e-3))
        return textures

    def scene_meta(self) -> dict:
        """meta.json's ``scene``."""
        sc = self.scene
        names = self.model.dof_names
        return {"params": sc.params.to_dict(), "pivot_landmark": sc.pivot_name,
                "end_landmark": sc.end_name, "bend_dof": names[sc.bend],
                "pivot_world_rest": sc.pivot_world0.tolist(),
                "world_frame": "origin at the pedal-circle centre, X forward, Y left "
                               "(crank axis), Z up; pedal(phi) = r (sin phi, 0, cos phi)"}

    def image_meta(self) -> dict:
        """meta.json's ``image``."""
        cfg = self.config
        return {"background": "240 (top) to 230 (bottom) grey levels",
                "texture": {"kind": "value-noise octaves of rest model coordinates",
                            "cells_m": list(self.textures[0].cells),
                            "weights": list(self.textures[0].weights),
                            "albedo_range": [self.textures[0].low, self.textures[0].high],
                            "seeds": [[cfg.seed, 0, i] for i in range(len(self.textures))]},
                "shading": {"model": "Lambertian, smooth normals", "light_cam": list(LIGHT_CAM),
                            "ambient": AMBIENT},
                "noise": {"kind": "additive Gaussian", "sigma": cfg.noise_sigma,
                          "seed": "[seed, 1, frame]"}}

    def write_extra_outputs(self, out: Path, times: np.ndarray) -> None:
        """Scene-specific files beside truth.csv (none for the two-link scenes)."""

    def _radiance_at(self, t: float, cam_T_model: np.ndarray, dofs: np.ndarray) -> np.ndarray:
        return self.radiance(cam_T_model, dofs)

    # ------------------------------------------------------------------ occluder
    def _occluder_path(self) -> dict:
        """The bar's sweep: from left of the body's landmarks to right of them."""
        cfg = self.config
        a, n, w = cfg.occluder_start, cfg.occluder_frames, float(cfg.occluder_width_px)
        ks = np.arange(a, a + n)
        T, Q = self.truth(ks / float(cfg.fps))
        names = list(self.model.landmarks)
        part = np.array([self.model.part_index(self.model.landmarks[m].part) for m in names])
        P = np.array([self.model.landmarks[m].point for m in names])
        us = []
        for j in range(n):
            kin = self.model.kinematics(T[j], Q[j])
            pix, ok = self.camera.project(self.model.points_cam(kin, part, P))
            us.append(pix[ok, 0])
        u = np.concatenate(us) if us else np.zeros(0)
        lo, hi = (float(u.min()), float(u.max())) if u.size else (0.0, float(cfg.width))
        rng = np.random.default_rng([cfg.seed, 3])
        # a fixed texture on the bar (it moves with the bar): grey 110 +- 25, 4-pixel cells
        cells = rng.uniform(85.0, 135.0, size=(cfg.height // 4 + 2, int(w) // 4 + 3))
        return {"first_frame": int(a), "frames": int(n), "width_px": w,
                "center_u_start": lo - w, "center_u_end": hi + w, "cells": cells}

    def _draw_occluder(self, k: int, img: np.ndarray) -> np.ndarray:
        occ = self.occluder
        j = k - occ["first_frame"]
        if not (0 <= j < occ["frames"]):
            return img
        w = occ["width_px"]
        uc = occ["center_u_start"] + (occ["center_u_end"] - occ["center_u_start"]) * \
            (j + 0.5) / occ["frames"]
        left = uc - 0.5 * w
        cols = np.arange(img.shape[1], dtype=float)
        # pixel-area coverage of [left, left + w) by each pixel [c - 0.5, c + 0.5)
        cover = np.clip(np.minimum(cols + 0.5, left + w) - np.maximum(cols - 0.5, left), 0, 1)
        if not cover.any():
            return img
        cells = occ["cells"]
        x = np.clip(((cols - left) // 4).astype(int) + 1, 0, cells.shape[1] - 1)
        y = np.arange(img.shape[0]) // 4
        grey = cells[y[:, None], x[None, :]].astype(np.float32)
        c = cover.astype(np.float32)[None, :]
        return img * (1.0 - c) + grey * c

    # ------------------------------------------------------------------ truth
    def frame_times(self) -> np.ndarray:
        return np.arange(self.config.frames) / float(self.config.fps)

    def truth(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """cam_T_model (n, 4, 4) and DOFs (n, k) at times ``times`` (seconds)."""
        world_T_model, dofs = self.scene.poses(times)
        return self.cam_T_world @ world_T_model, dofs

    # ------------------------------------------------------------------ images
    def radiance(self, cam_T_model: np.ndarray, dofs: np.ndarray) -> np.ndarray:
        """Noise-free float image (grey levels) of one configuration, shape (H, W)."""
        r = render(self.model, self.render_camera, cam_T_model, dofs)
        s = self.config.supersample
        H, W = self.config.height, self.config.width
        img = np.repeat(np.repeat(self.background, s, 0), s, 1) if s > 1 else \
            self.background.copy()
        if r.pixels.size:
            pid = r.flat("part_id")
            pts = r.flat("points_model")
            albedo = np.empty(pid.size)
            for i, tex in enumerate(self.textures):
                sel = pid == i
                if sel.any():
                    albedo[sel] = tex(pts[sel])
            shade = lambert_shading(self.model, r, LIGHT_CAM, AMBIENT)
            img.reshape(-1)[r.pixels] = albedo * shade
        if s > 1:
            img = img.reshape(H, s, W, s).mean(axis=(1, 3))
        return img

    def frame(self, k: int, cam_T_model: np.ndarray | None = None,
              dofs: np.ndarray | None = None) -> np.ndarray:
        """The 8-bit frame ``k``, shape (H, W), uint8."""
        cfg = self.config
        t = k / float(cfg.fps)
        if cfg.blur and cfg.blur_samples > 1:
            n = cfg.blur_samples
            times = t + cfg.shutter / cfg.fps * ((np.arange(n) + 0.5) / n - 0.5)
            T, Q = self.truth(times)
            img = sum(self._radiance_at(times[j], T[j], Q[j]) for j in range(n)) / n
        else:
            if cam_T_model is None:
                T, Q = self.truth(np.array([t]))
                cam_T_model, dofs = T[0], Q[0]
            img = self._radiance_at(t, cam_T_model, dofs)
        if self.occluder is not None:
            img = self._draw_occluder(k, img)
        if cfg.noise_sigma > 0:
            rng = np.random.default_rng([cfg.seed, 1, k])
            img = img + cfg.noise_sigma * rng.standard_normal(img.shape, dtype=np.float32)
        return np.clip(np.rint(img), 0, 255).astype(np.uint8)

    # ------------------------------------------------------------------ init
    def init_pose(self, cam_T_model: np.ndarray, dofs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The frame-0 truth perturbed by the configured amounts (seeded)."""
        cfg = self.config
        rng = np.random.default_rng([cfg.seed, 2])
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        signs = rng.choice([-1.0, 1.0], size=len(dofs))
        T = cam_T_model.copy()
        T[:3, :3] = cam_T_model[:3, :3] @ cv2.Rodrigues(np.deg2rad(cfg.init_rotation_deg) * axis)[0]
        T[:3, 3] = cam_T_model[:3, 3] + cfg.init_translation_m * direction
        step = np.array([np.deg2rad(cfg.init_dof_deg) if d.type == "rotation"
                         else cfg.init_translation_m for d in self.model.dofs])
        return T, dofs + signs * step


def _pose_fields(cam_T_model: np.ndarray) -> list[float]:
    rvec, tvec = rvec_tvec_from_pose3(cam_T_model)
    return [float(x) for x in rvec] + [float(x) for x in tvec]


def _fmt(x: float) -> str:
    return repr(float(x))


class _FrameSink:
    def __init__(self, out: Path, cfg: SynthConfig):
        self.cfg, self.out = cfg, out
        self.writer = None
        if cfg.output == "png":
            (out / "frames").mkdir()
            self.name = "frames/%05d.png"
        else:
            self.name = "video.mp4" if cfg.output == "mp4" else "video.avi"
            fourcc = cv2.VideoWriter_fourcc(*("mp4v" if cfg.output == "mp4" else "FFV1"))
            self.writer = cv2.VideoWriter(str(out / self.name), cv2.CAP_FFMPEG, fourcc,
                                          float(cfg.fps), (cfg.width, cfg.height), True)
            if not self.writer.isOpened():
                raise InputError(f"OpenCV cannot write {cfg.output} video here", out / self.name)

    def write(self, k: int, img: np.ndarray) -> None:
        if self.writer is None:
            cv2.imwrite(str(self.out / (self.name % k)), img)
        else:
            self.writer.write(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))

    def close(self) -> None:
        if self.writer is not None:
            self.writer.release()


_WORKER: dict = {}


def _worker_frame(args) -> np.ndarray:
    k, T, q = args
    return _WORKER["synth"].frame(k, T, q)


def _frames(synth: "Synthesizer", cam_T_models, dofs, workers: int):
    """The frames in order, drawn by ``workers`` processes (fork) when more than one."""
    jobs = ((k, cam_T_models[k], dofs[k]) for k in range(synth.config.frames))
    if workers <= 1 or synth.config.frames < 8:
        for job in jobs:
            yield _worker_frame_local(synth, job)
        return
    import multiprocessing as mp

    _WORKER["synth"] = synth  # inherited by the forked workers
    try:
        with mp.get_context("fork").Pool(workers) as pool:
            yield from pool.imap(_worker_frame, jobs, chunksize=4)
    finally:
        _WORKER.clear()


def _worker_frame_local(synth, job) -> np.ndarray:
    k, T, q = job
    return synth.frame(k, T, q)


def make_synthesizer(config: SynthConfig,
                     model: ArticulatedModel | None = None) -> Synthesizer:
    """The :class:`Synthesizer` of the configuration's scene (the cyclist's is
    :class:`~monotrack.synth.CyclistSynthesizer`; ``Synthesizer(config)`` does the same)."""
    return Synthesizer(config, model)


def write_sequence(config: SynthConfig, out_dir: str | Path, overwrite: bool = False,
                   progress: bool = False, model: ArticulatedModel | None = None,
                   workers: int | None = None) -> dict:
    """Write a synthetic sequence with its exact truth to ``out_dir``.

    Files: ``video.mp4`` / ``frames/%05d.png`` / ``video.avi``, ``camera.json``, ``model/``
    (model.json + meshes), ``truth.csv``, ``init.json``, ``meta.json``; see docs/synth.md.

    Parameters
    ----------
    config : SynthConfig
    out_dir : str or Path
        Created if needed; must be empty unless ``overwrite``.
    overwrite : bool
        Replace the outputs of an earlier run in ``out_dir``.
    progress : bool
        Show a progress bar on stderr.
    model : ArticulatedModel, optional
        Use this model instead of loading one (then ``model/`` is written with save_model).
    workers : int, optional
        Processes drawing frames (default: up to 2, the CPU count). The bytes do not depend
        on it: every frame has its own noise seed.

    Returns
    -------
    dict
        The content of meta.json.
    """
    from monotrack.io._outputs import LOCK_NAME

    synth = make_synthesizer(config, model)
    cfg = synth.config
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError("exists and is not a folder", out)
    if out.is_dir() and any(p.name != LOCK_NAME for p in out.iterdir()):  # its lock aside
        if not overwrite:
            raise InputError("folder is not empty (use --overwrite to replace its outputs)", out)
        for name in ("frames", "model"):
            if (out / name).is_dir():
                shutil.rmtree(out / name)
        for name in ("video.mp4", "video.avi", "camera.json", "truth.csv", "init.json",
                     "meta.json", "crank.csv"):
            (out / name).unlink(missing_ok=True)
    out.mkdir(parents=True, exist_ok=True)

    times = synth.frame_times()
    cam_T_models, dofs = synth.truth(times)

    # model copy: byte-exact when loaded from files
    (out / "model").mkdir()
    if synth.model_path is not None:
        shutil.copyfile(synth.model_path / "model.json", out / "model" / "model.json")
        for part in synth.model.parts.values():
            dst = out / "model" / part.mesh_file
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(synth.model_path / part.mesh_file, dst)
    else:
        from monotrack.model import save_model
        save_model(synth.model, out / "model")
    save_camera(synth.camera, out / "camera.json")

    names = synth.model.dof_names
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["frame", "time", "rx", "ry", "rz", "tx", "ty", "tz", *names])
    for k in range(cfg.frames):
        w.writerow([k, _fmt(times[k]), *map(_fmt, _pose_fields(cam_T_models[k])),
                    *map(_fmt, dofs[k])])
    (out / "truth.csv").write_text(buf.getvalue())
    synth.write_extra_outputs(out, times)

    T0, q0 = synth.init_pose(cam_T_models[0], dofs[0])
    f0 = _pose_fields(T0)
    init = {"frame": 0, **dict(zip(("rx", "ry", "rz", "tx", "ty", "tz"), f0)),
            "dofs": {n: float(v) for n, v in zip(names, q0)},
            "perturbation": {"rotation_deg": cfg.init_rotation_deg,
                             "translation_m": cfg.init_translation_m,
                             "dof_deg": cfg.init_dof_deg,
                             "note": "frame-0 truth perturbed by exactly these amounts in "
                                     "seeded random directions"}}
    (out / "init.json").write_text(json.dumps(init, indent=2) + "\n")

    if workers is None:
        workers = min(2, os.cpu_count() or 1)
    sink = _FrameSink(out, cfg)
    try:
        iterator = _frames(synth, cam_T_models, dofs, workers)
        if progress:
            from tqdm import tqdm
            iterator = tqdm(iterator, total=cfg.frames, desc="synth", unit="frame")
        for k, img in enumerate(iterator):
            sink.write(k, img)
    finally:
        sink.close()

    from monotrack import __version__
    meta = {
        "format": "monotrack-synth/1",
        "config": cfg.meta_dict(),
        "frames_file": sink.name,
        "codec": {"mp4": "mp4v (MPEG-4 part 2, lossy)", "png": "PNG (lossless)",
                  "ffv1": "FFV1 (lossless)"}[cfg.output],
        "truth_time": "middle of the exposure",
        "model": {"name": synth.model.name, "source": None if synth.model_path is None
                  else str(synth.model_path), "parts": synth.model.part_names,
                  "dofs": names},
        "scene": synth.scene_meta(),
        "camera": {**synth.camera_info, "cam_T_world": synth.cam_T_world.tolist()},
        # gravity (world -Z) in camera coordinates, read by `monotrack energy`
        "gravity_cam": (synth.cam_T_world[:3, :3] @ np.array([0.0, 0.0, -1.0])).tolist(),
        "image": synth.image_meta(),
        **({} if synth.occluder is None else {"occluder": {
            "shape": "vertical bar, full image height, textured grey (85-135, 4 px cells)",
            "frames": [synth.occluder["first_frame"],
                       synth.occluder["first_frame"] + synth.occluder["frames"]],
            "width_px": synth.occluder["width_px"],
            "center_u_px": [synth.occluder["center_u_start"], synth.occluder["center_u_end"]],
            "motion": "centre moves linearly, at (j + 0.5) / frames of the way in frame a + j",
            "note": "drawn over the body; truth.csv is unchanged"}}),
        "software": {"monotrack": __version__, "opencv": cv2.__version__,
                     "numpy": np.__version__},
    }
    (out / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    return meta
