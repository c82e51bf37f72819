"""Images of the cyclist scene: the lower body and the bicycle in one Z-buffer.

The body model is rendered by :func:`monotrack.render.render` with the bicycle's meshes as
``extra_meshes`` (each posed by :meth:`CyclistScene.bike_poses`), so the nearest surface wins
per pixel: the near (right) leg in front of the frame, the far (left) leg behind it.
"""

from __future__ import annotations

import csv
import io
import itertools
from dataclasses import replace
from pathlib import Path

import numpy as np

from monotrack.camera import Camera
from monotrack.errors import InputError
from monotrack.model import body_lengths, body_segment_masses, build_lower_body
from monotrack.model._body import DELEVA_MALE_MASS_FRACTIONS
from monotrack.render import lambert_shading, render
from monotrack.synth._bicycle import BICYCLE_ALBEDO, bicycle_meshes
from monotrack.synth._cyclist import CadenceProfile, CyclistScene
from monotrack.synth._room import Room, RoomGeometry
from monotrack.synth._scenes import _look_at
from monotrack.synth._sequence import (
    AMBIENT,
    CYCLIST_CADENCE_RANGE,
    LIGHT_CAM,
    SynthConfig,
    Synthesizer,
)
from monotrack.synth._texture import SolidTexture
from monotrack.transforms import rotation_about_axis

__all__ = ["CyclistSynthesizer", "cyclist_camera"]

#: Clothing presets: per garment, the albedo range (grey levels at ±1.6σ of the noise), the
#: noise cells (m) and the texture seed's middle number (``[seed, k, part]``). ``tights`` is the
#: leg scene's texture; shoes are the same noise at low contrast (a plain dark shoe).
GARMENTS = {
    "tights": {"albedo_range": (25.0, 105.0), "cells_m": (0.032, 0.016, 0.008, 0.004), "key": 0},
    "shoes": {"albedo_range": (28.0, 48.0), "cells_m": (0.032, 0.016, 0.008, 0.004), "key": 0},
    # plain black lycra shorts: almost no texture
    "shorts": {"albedo_range": (20.0, 34.0), "cells_m": (0.032, 0.016, 0.008, 0.004), "key": 0},
    # bare skin: light, faint large-scale blotches
    "skin": {"albedo_range": (148.0, 162.0), "cells_m": (0.064, 0.032, 0.016, 0.008), "key": 5},
    # denim: mid-dark, faded over large areas plus a weave finer than a pixel at 2.5 m
    "denim": {"albedo_range": (55.0, 115.0), "cells_m": (0.096, 0.048, 0.004, 0.002), "key": 6},
}
#: Longest time between two rolling-shutter bands (s): a band is drawn at one time.
ROLLING_BAND_S = 0.0005
#: Varying lighting: (name, low, high) of each drawn ramp.
LIGHTING_RANGES = (("gain", 0.85, 1.15), ("azimuth_deg", -25.0, 25.0),
                   ("elevation_deg", -10.0, 10.0))


def _draw_ramps(seed, duration: float, lo: float, hi: float,
                segment_s: tuple[float, float] = (1.0, 4.0)) -> tuple[np.ndarray, np.ndarray]:
    """Knot times (from 0, one past ``duration``) and values ``U(lo, hi)``."""
    rng = np.random.default_rng(seed)
    times = [0.0]
    while times[-1] <= duration:
        times.append(times[-1] + rng.uniform(*segment_s))
    return np.array(times), rng.uniform(lo, hi, size=len(times))


def _eval_ramps(t: np.ndarray, kt: np.ndarray, kv: np.ndarray) -> np.ndarray:
    """Cosine ramps between knots (C1, within the knots' range), constant outside."""
    i = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, kt.size - 1)
    j = np.minimum(i + 1, kt.size - 1)
    h = np.where(j > i, kt[j] - kt[i], 1.0)
    tau = np.where(j > i, np.clip((t - kt[i]) / h, 0.0, 1.0), 0.0)
    return kv[i] + (kv[j] - kv[i]) * 0.5 * (1.0 - np.cos(np.pi * tau))


#: The lengths the drawn subject's differ in (build_lower_body's ``lengths`` keys).
SUBJECT_LENGTHS = ("thigh", "shank", "foot", "pelvis_width", "pelvis_height")
#: The hem of the shorts: this fraction of the way from the hip centre down to the knee centre.
SHORTS_HEM = 0.65
#: Which garment covers which part in each preset (feet: shoes; the thighs in ``shorts``: shorts
#: above the hem, skin below).
CLOTHING_PARTS = {
    "tights": {"pelvis": "tights", "thigh": "tights", "shank": "tights"},
    "shorts": {"pelvis": "shorts", "thigh": "shorts|skin", "shank": "skin"},
    "jeans": {"pelvis": "denim", "thigh": "denim", "shank": "denim"},
}
#: The duration the cadence profile is drawn for beyond the last frame (s): the profile's knots
#: then cover every blur sample.
_CADENCE_MARGIN_S = 1.0


def cyclist_camera(scene: CyclistScene, view: str = "side", width: int = 640, height: int = 480,
                   focal_640: float = 900.0, margin: float = 0.06,
                   oblique_yaw_deg: float = 35.0, oblique_pitch_deg: float = 12.0
                   ) -> tuple[Camera, np.ndarray, dict]:
    """A camera on the right of the bike that frames the whole lower body over a crank turn.

    It looks at the centre of the box the body's meshes sweep in one turn (crank angles 0-350°
    in 10° steps), from as far as needed for every swept vertex to project at least ``margin``
    of the image size inside the border. ``side``: optical axis along +Y, horizontal;
    ``oblique``: turned ``oblique_yaw_deg`` towards the front and raised ``oblique_pitch_deg``.
    Zero distortion, ``fx = fy = focal_640 · width / 640``, principal point at the centre.

    Returns
    -------
    camera : Camera
    cam_T_world : ndarray, shape (4, 4)
    info : dict
        The placement numbers (for meta.json).
    """
    if view not in ("side", "oblique"):
        raise ValueError(f"unknown view {view!r}; expected 'side' or 'oblique'")
    model = scene.model
    wTm, q = scene.poses_at(np.radians(np.arange(0.0, 360.0, 10.0)))
    pts = np.concatenate([model.transform_points(name, model.parts[name].mesh.vertices, wTm[i],
                                                 q[i])
                          for i in range(len(q)) for name in model.part_names])
    target = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    yaw = np.radians(oblique_yaw_deg) if view == "oblique" else 0.0
    pitch = np.radians(oblique_pitch_deg) if view == "oblique" else 0.0
    back = np.array([np.sin(yaw) * np.cos(pitch), -np.cos(yaw) * np.cos(pitch), np.sin(pitch)])
    f = focal_640 * width / 640.0
    # rotation of a camera looking along -back; distance: every point inside the margins
    R = _look_at(target + back, target)[:3, :3]
    P = (pts - target) @ R.T  # camera axes, origin at the target
    half_w, half_h = (0.5 - margin) * width, (0.5 - margin) * height
    distance = float(np.max(np.maximum(f * np.abs(P[:, 0]) / half_w,
                                       f * np.abs(P[:, 1]) / half_h) - P[:, 2]))
    center = target + distance * back
    camera = Camera(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0)
    info = {"view": view, "distance_m": distance, "target_world": target.tolist(),
            "center_world": center.tolist(), "yaw_deg": float(np.degrees(yaw)),
            "pitch_deg": float(np.degrees(pitch)), "margin": margin,
            "framing": "the lower body's meshes over one crank turn"}
    return camera, _look_at(center, target), info


class CyclistSynthesizer(Synthesizer):
    """The cyclist scene's frames: the lower-body model on a bicycle (docs/synth.md).

    Attributes
    ----------
    scene : CyclistScene
    bike_meshes : list of (str, str, trimesh.Trimesh, float)
        ``(group, material, mesh, albedo)`` of every bicycle mesh.
    """

    @staticmethod
    def _resolve(config: SynthConfig) -> SynthConfig:
        return replace(config, clothing=config.clothing or "tights",
                       background=config.background or "plain",
                       lighting=config.lighting or "constant",
                       cadence_range=tuple(float(v) for v in
                                           (config.cadence_range or CYCLIST_CADENCE_RANGE)))

    def _make_subject(self) -> None:
        """The rendered body: the tracking model, or one whose lengths and mass are drawn."""
        cfg = self.config
        self.subject_info = None
        self.subject = self.model
        if not cfg.subject_variation and cfg.subject_scale in (None, 1.0):
            return
        lengths = body_lengths(self.model)
        fraction = (DELEVA_MALE_MASS_FRACTIONS["pelvis"] + 2 * sum(
            DELEVA_MALE_MASS_FRACTIONS[k] for k in ("thigh", "shank", "foot")))
        mass = sum(body_segment_masses(self.model).values()) / fraction
        if cfg.subject_scale not in (None, 1.0):  # every length alike, the mass as a volume
            v = None
            factors = {k: float(cfg.subject_scale) for k in SUBJECT_LENGTHS}
            f_mass = float(cfg.subject_scale) ** 3
        else:
            rng = np.random.default_rng([cfg.seed, 7])
            v = float(cfg.subject_variation)
            factors = {k: float(1.0 + v * rng.uniform(-1.0, 1.0)) for k in SUBJECT_LENGTHS}
            f_mass = float(1.0 + v * rng.uniform(-1.0, 1.0))
        model_lengths = {k: lengths[k + "_r"] if k + "_r" in lengths else lengths[k]
                         for k in SUBJECT_LENGTHS}
        subject_lengths = {k: model_lengths[k] * factors[k] for k in SUBJECT_LENGTHS}
        try:
            self.subject = build_lower_body(1.75, mass * f_mass, subject_lengths,
                                            name="subject")
        except InputError as exc:
            raise InputError(f"cannot build the drawn subject: {exc.reason}", None,
                             "subject_variation") from None
        self.subject_info = {
            "variation": v, "scale": cfg.subject_scale,
            "seed": "[seed, 7]" if v is not None else None, "length_factors": factors,
            "mass_factor": f_mass, "model_lengths_m": model_lengths,
            "subject_lengths_m": subject_lengths, "model_mass_kg": mass,
            "subject_mass_kg": mass * f_mass,
            "builder": "monotrack.model.build_lower_body (shipped stacks, 48 points)",
            "note": "the frames show the subject; model/ is the tracking model; truth.csv is "
                    "the subject's pelvis pose and joint angles in the tracking model's "
                    "parametrisation (which cannot fit the subject exactly)"}

    def _make_scene(self) -> CyclistScene:
        cfg = self.config
        self._make_subject()
        duration = (cfg.frames - 1) / float(cfg.fps) + _CADENCE_MARGIN_S
        cadence = CadenceProfile.draw([cfg.seed, 4], duration, rpm_range=cfg.cadence_range)
        scene = CyclistScene(self.subject, cadence)
        self.lighting = None
        if cfg.lighting == "varying":
            self.lighting = {name: _draw_ramps([cfg.seed, 9, k], duration, lo, hi)
                             for k, (name, lo, hi) in enumerate(LIGHTING_RANGES)}
        self.bike_meshes = [(group, material, mesh, BICYCLE_ALBEDO[material])
                            for group, items in bicycle_meshes(scene.bike).items()
                            for material, mesh in items]
        return scene

    def _make_camera(self) -> tuple[Camera, np.ndarray, dict]:
        cfg = self.config
        camera, cam_T_world, info = cyclist_camera(
            self.scene, cfg.view, cfg.width, cfg.height,
            focal_640=900.0 if cfg.focal_640 is None else cfg.focal_640)
        info["preset"] = cfg.camera_preset
        if cfg.rolling_shutter_s:
            info["rolling_shutter"] = {
                "readout_s": cfg.rolling_shutter_s, "bands": len(self.rolling_bands()) - 1,
                "row_time": "t + readout ((v + 0.5) / H - 0.5), each band drawn at its middle "
                            "row's time; truth.csv at t (the middle row)"}
        self.room = None
        if cfg.background == "room":
            # the floor starts 0.3 m in front of the camera (faces behind it are not drawn)
            self.room = Room(RoomGeometry(), -self.scene.bike.bb_height,
                             float(info["center_world"][1]) + 0.3, cfg.seed)
        return camera, cam_T_world, info

    def _garments(self, name: str) -> list[str]:
        kind = name.split("_")[0]
        if kind == "foot":
            return ["shoes"]
        return CLOTHING_PARTS[self.config.clothing][kind].split("|")

    def _make_textures(self) -> list[SolidTexture]:
        """The first garment's texture of each part (more in :attr:`part_textures`)."""
        self.part_textures: list[dict[str, SolidTexture]] = []
        self.hems: list[float | None] = []
        body = self.subject
        for i, name in enumerate(body.part_names):
            V = np.asarray(body.parts[name].mesh.vertices, dtype=float)
            texs = {}
            for g in self._garments(name):
                spec = GARMENTS[g]
                low, high = spec["albedo_range"]
                texs[g] = SolidTexture([self.config.seed, spec["key"], i], cells=spec["cells_m"],
                                       low=low, high=high).bake(V.min(0) - 1e-3,
                                                                V.max(0) + 1e-3)
            self.part_textures.append(texs)
            hem = None
            if len(texs) > 1:  # a hem on this part: rest-frame height below which is skin
                sfx = name[len(name.split("_")[0]):]
                hip = body.landmarks["hip_center" + sfx].point[2]
                knee = body.landmarks["knee_center" + sfx].point[2]
                hem = float(hip + SHORTS_HEM * (knee - hip))
            self.hems.append(hem)
        return [next(iter(t.values())) for t in self.part_textures]

    def albedo(self, part: int, points_model: np.ndarray) -> np.ndarray:
        """Albedo (grey levels) of rest model-frame points of one body part, shape (n,)."""
        texs = self.part_textures[part]
        if self.hems[part] is None:
            return next(iter(texs.values()))(points_model)
        upper, lower = texs.values()
        above = points_model[:, 2] >= self.hems[part]
        out = np.empty(points_model.shape[0])
        if above.any():
            out[above] = upper(points_model[above])
        if (~above).any():
            out[~above] = lower(points_model[~above])
        return out

    # ------------------------------------------------------------------ images
    def extra_meshes(self, t: float, cam_T_model: np.ndarray,
                     dofs: np.ndarray) -> list[tuple]:
        """``(mesh, cam_T_mesh)`` of every bicycle mesh at time ``t`` for this body pose."""
        world_T_model = np.linalg.inv(self.cam_T_world) @ cam_T_model
        poses = self.scene.bike_poses(np.array([t]), world_T_model[None], dofs[None])
        out = [(mesh, self.cam_T_world @ poses[group][0])
               for group, _, mesh, _ in self.bike_meshes]
        if self.room is not None:
            out += [(mesh, self.cam_T_world) for _, mesh in self.room.meshes]
        return out

    def radiance_at(self, t: float, cam_T_model: np.ndarray, dofs: np.ndarray,
                    rows: tuple[int, int] | None = None):
        """Noise-free float image (H, W) and its rendering (at the render camera).

        ``rows``: only the image rows ``v0 <= v < v1`` are drawn (the others are background).
        """
        s = self.config.supersample
        r = render(self.subject, self.render_camera, cam_T_model, dofs,
                   extra_meshes=self.extra_meshes(t, cam_T_model, dofs),
                   rows=None if rows is None else (rows[0] * s, rows[1] * s))
        H, W = self.config.height, self.config.width
        img = np.repeat(np.repeat(self.background, s, 0), s, 1) if s > 1 else \
            self.background.copy()
        light, gain = self.light_at(t)
        if r.pixels.size:
            pid = r.flat("part_id")
            pts = r.flat("points_model")
            albedo = np.empty(pid.size)
            n_parts = len(self.model.part_names)
            for i in range(n_parts):
                sel = pid == i
                if sel.any():
                    albedo[sel] = self.albedo(i, pts[sel])
            for j, (_, _, _, value) in enumerate(self.bike_meshes):
                albedo[pid == n_parts + j] = value
            if self.room is not None:
                for j, (name, _) in enumerate(self.room.meshes):
                    sel = pid == n_parts + len(self.bike_meshes) + j
                    if sel.any():
                        albedo[sel] = self.room.albedo(name, pts[sel])
            shade = lambert_shading(self.subject, r, light, AMBIENT)
            img.reshape(-1)[r.pixels] = albedo * shade
        if gain != 1.0:
            img = img * np.float32(gain)
        if s > 1:
            img = img.reshape(H, s, W, s).mean(axis=(1, 3))
        return img, r

    def light_at(self, t: float) -> tuple[np.ndarray, float]:
        """Direction towards the light (camera frame, (3,)) and exposure gain at time ``t``."""
        if self.lighting is None:
            return np.asarray(LIGHT_CAM, float), 1.0
        v = {name: float(_eval_ramps(np.array([t]), *self.lighting[name])[0])
             for name, _, _ in LIGHTING_RANGES}
        light = (rotation_about_axis([0.0, 1.0, 0.0], np.radians(v["azimuth_deg"]))
                 @ rotation_about_axis([1.0, 0.0, 0.0], np.radians(v["elevation_deg"]))
                 @ np.asarray(LIGHT_CAM, float))
        return light, v["gain"]

    def rolling_bands(self) -> np.ndarray:
        """Row edges of the rolling shutter's bands, shape (K + 1,): each band is drawn at the
        time of its middle row, with at most :data:`ROLLING_BAND_S` between bands."""
        H = self.config.height
        r = self.config.rolling_shutter_s or 0.0
        k = int(min(H, max(1, np.ceil(r / ROLLING_BAND_S - 1e-9))))
        return np.round(np.linspace(0, H, k + 1)).astype(int)

    def _radiance_at(self, t: float, cam_T_model: np.ndarray, dofs: np.ndarray) -> np.ndarray:
        r = self.config.rolling_shutter_s
        if not r:
            return self.radiance_at(t, cam_T_model, dofs)[0]
        H = self.config.height
        img = np.empty((H, self.config.width), np.float32)
        edges = self.rolling_bands()
        for v0, v1 in itertools.pairwise(edges):
            tb = t + r * (0.5 * (v0 + v1) / H - 0.5)
            T, Q = self.truth(np.array([tb]))
            img[v0:v1] = self.radiance_at(tb, T[0], Q[0], rows=(v0, v1))[0][v0:v1]
        return img

    # ------------------------------------------------------------------ outputs
    def crank(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Right crank angle (rad, unwrapped) and cadence (rpm) at ``times``."""
        return self.scene.crank_angle(times), self.scene.cadence.rpm(times)

    def write_extra_outputs(self, out: Path, times: np.ndarray) -> None:
        """``crank.csv``: ``frame,time,crank_angle,cadence_rpm`` (right crank, rad from top
        dead centre, unwrapped; the left crank is at + π)."""
        phi, rpm = self.crank(times)
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["frame", "time", "crank_angle", "cadence_rpm"])
        for k in range(times.size):
            w.writerow([k, repr(float(times[k])), repr(float(phi[k])), repr(float(rpm[k]))])
        (out / "crank.csv").write_text(buf.getvalue())

    def scene_meta(self) -> dict:
        sc = self.scene
        return {**sc.to_dict(),
                "subject": self.subject_info or {"variation": 0.0,
                                                 "note": "the subject is the tracking model"},
                "crank_file": "crank.csv",
                "meshes": [{"group": g, "material": m, "faces": len(mesh.faces),
                            "albedo": a} for g, m, mesh, a in self.bike_meshes],
                "world_frame": "origin at the bottom-bracket centre, X forward, Y left "
                               "(crank axis), Z up; right pedal (L sin phi, -pedal_y, "
                               "L cos phi), left pedal at phi + pi; ground at Z = -bb_height"}

    def image_meta(self) -> dict:
        d = super().image_meta()
        d["clothing"] = {
            "preset": self.config.clothing,
            "parts": {name: self._garments(name) for name in self.model.part_names},
            "garments": {g: {"albedo_range": list(GARMENTS[g]["albedo_range"]),
                             "cells_m": list(GARMENTS[g]["cells_m"]),
                             "seed": f"[seed, {GARMENTS[g]['key']}, part]"}
                         for g in sorted({g for n in self.model.part_names
                                          for g in self._garments(n)})},
            "hem_rest_z": {n: h for n, h in zip(self.model.part_names, self.hems)
                           if h is not None},
            "note": "texture on the body's own surface: no cloth geometry (jeans are not loose)"}
        d["bicycle"] = {"albedo": dict(BICYCLE_ALBEDO), "texture": "none (uniform albedo)"}
        if self.lighting is not None:
            d["lighting"] = {
                "law": "cosine ramps between knots drawn every U(1, 4) s, values U(lo, hi); "
                       "gain multiplies the whole image, the light (LIGHT_CAM) is turned by "
                       "R_y(azimuth) R_x(elevation) in the camera frame",
                "seed": "[seed, 9, k]",
                **{name: {"range": [lo, hi], "knot_times_s": self.lighting[name][0].tolist(),
                          "knot_values": self.lighting[name][1].tolist()}
                   for name, lo, hi in LIGHTING_RANGES}}
        if self.room is not None:
            d["background"] = {"kind": "room", **self.room.to_dict(),
                               "beyond": "the plain gradient where the room does not reach"}
        return d
