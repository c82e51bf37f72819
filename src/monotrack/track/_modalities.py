"""Measurement modalities that come from a person detector: keypoints and the person mask.

Each modality owns its matching, its factors, its settings and its part of the verdict on a
frame (M3T's modalities, ViSP's features): the :class:`Tracker` asks each for its
observations at the frame, puts their factors in one graph, and calls a frame ``tracked`` only
when every modality agrees with the estimate.

- :class:`KeypointModality`: the detector's hip / knee / ankle (heel, toe) tied to the model's
  landmarks (:class:`monotrack.solve.KeypointMatch`), with a standard deviation per keypoint
  from the detector's confidence and the person's size in the image, under a robust loss. It
  also *anchors* a frame: the prediction corrected by the keypoints alone centres the searches
  of the texture points and limbs, so that a fast or re-found leg is searched where it is.
- :class:`SilhouetteModality`: the person mask. Limb edges are kept only where they lie on the
  mask's boundary (the image edges of skin, shorts or jeans can have either polarity against a
  cluttered room), texture points are taken only inside the mask, and the rendered leg must lie
  inside the mask for a frame to count.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from monotrack.camera import Camera
from monotrack.errors import InputError
from monotrack.features import (
    EdgeAdjacency,
    limb_edges,
    limb_segments,
    register_limbs,
    visible_edges,
)
from monotrack.model import ArticulatedModel
from monotrack.render import render
from monotrack.solve import (
    EdgeMatch,
    KeypointMatch,
    SegmentTilt,
    keypoint_factors,
    keypoint_residuals_px,
    keypoint_sigma_px,
    tilt_from_world,
)

__all__ = ["KeypointModality", "LimbModality", "SilhouetteModality", "default_keypoint_map",
           "keypoint_tilts", "pedal_contact_vertices"]

#: the segments whose tilt a detector's 3D keypoints give (consecutive landmarks of a leg;
#: a lower body's both legs, their landmarks suffixed ``_r`` / ``_l``)
_LEG_CHAIN = (("hip_center", "knee_center"), ("knee_center", "ankle_center"),
              ("ankle_center", "toe"), ("heel", "toe"))
_CHAIN = _LEG_CHAIN + tuple((a + sfx, b + sfx) for sfx in ("_r", "_l") for a, b in _LEG_CHAIN)


def keypoint_tilts(matches: list[KeypointMatch], sigma: float) -> list[SegmentTilt]:
    """The tilts towards / away from the camera of the leg's segments whose two ends were
    matched with a detector's 3D estimate (``KeypointMatch.world``), each with ``sigma``."""
    by = {m.name: m for m in matches if m.world is not None}
    out = []
    for a, b in _CHAIN:
        if a in by and b in by:
            t = tilt_from_world(by[a].world, by[b].world)
            if np.isfinite(t):
                ma, mb = by[a], by[b]
                out.append(SegmentTilt(a, ma.part, ma.point_model, b, mb.part, mb.point_model,
                                       float(np.clip(t, -1.0, 1.0)), float(sigma)))
    return out

#: model landmark -> detector keypoint, per side (MediaPipe's names; see monotrack.detect)
_LEG = {side: {"hip_center": f"{side}_hip", "knee_center": f"{side}_knee",
               "ankle_center": f"{side}_ankle", "heel": f"{side}_heel",
               "toe": f"{side}_foot_index"} for side in ("left", "right")}


def _swap_sides(keypoint_map: dict[str, str]) -> dict[str, str]:
    """The same landmarks on the other side's keypoints (``right_knee`` -> ``left_knee``)."""
    out = {}
    for lm, kp in keypoint_map.items():
        if kp.startswith("right_"):
            out[lm] = "left_" + kp[len("right_"):]
        elif kp.startswith("left_"):
            out[lm] = "right_" + kp[len("left_"):]
        else:
            return {}
    return out


def _distance(a: np.ndarray, b: np.ndarray) -> float:
    """Median distance between corresponding finite rows (inf when none)."""
    d = np.linalg.norm(a - b, axis=1)
    d = d[np.isfinite(d)]
    return float(np.median(d)) if d.size else np.inf


def default_keypoint_map(model: ArticulatedModel, side: str) -> dict[str, str]:
    """The detector keypoints of the model's landmarks for one side (``left`` / ``right``).

    Only the landmarks the model has are kept (a leg without a foot has no heel or toe). A lower
    body's landmarks carry their own side (``knee_center_r`` -> ``right_knee``,
    ``knee_center_l`` -> ``left_knee``), whatever ``side``.
    """
    if side not in _LEG:
        raise InputError(f"expected left or right, got {side!r}", None, "side")
    out = {lm: kp for lm, kp in _LEG[side].items() if lm in model.landmarks}
    for s, sfx in (("right", "_r"), ("left", "_l")):
        out.update({lm + sfx: kp for lm, kp in _LEG[s].items() if lm + sfx in model.landmarks})
    return out


@dataclass(frozen=True)
class KeypointSettings:
    """Settings of :class:`KeypointModality` (copied from :class:`TrackerConfig`)."""

    sigma_rel: float
    min_sigma_px: float
    min_confidence: float
    loss: str
    agree_sigmas: float
    min_keypoints: int
    #: standard deviation of a segment's tilt from the detector's 3D keypoints (None: unused)
    tilt_sigma: float | None = None

    @classmethod
    def from_config(cls, config, **changes) -> KeypointSettings:
        """The keypoint fields of a :class:`TrackerConfig` (``changes`` replace some)."""
        c = config
        kw = dict(sigma_rel=c.keypoint_sigma_rel, min_sigma_px=c.keypoint_min_sigma_px,
                  min_confidence=c.keypoint_min_confidence, loss=c.keypoint_loss,
                  agree_sigmas=c.keypoint_agree_sigmas, min_keypoints=c.min_keypoints,
                  tilt_sigma=c.keypoint_tilt_sigma if c.keypoint_tilts else None)
        return cls(**{**kw, **changes})


class KeypointModality:
    """Detected keypoints as robust reprojection factors on the model's landmarks.

    Parameters
    ----------
    model : ArticulatedModel
    camera : Camera
    keypoint_map : dict
        ``{model landmark name: detector keypoint name}``.
    settings : KeypointSettings
    """

    def __init__(self, model: ArticulatedModel, camera: Camera, keypoint_map: dict[str, str],
                 settings: KeypointSettings):
        missing = [lm for lm in keypoint_map if lm not in model.landmarks]
        if missing:
            raise InputError(f"the model has no landmark {missing[0]!r} (it has "
                             f"{sorted(model.landmarks)})", None, "keypoint_map")
        if not keypoint_map:
            raise InputError("no landmark of the model is matched to a keypoint", None,
                             "keypoint_map")
        self.model = model
        self.camera = camera
        self.keypoint_map = dict(keypoint_map)
        self.settings = settings
        self._swapped = False            # the detector's sides are exchanged
        self._prev: tuple | None = None  # the previous detection's (own side, other side) pixels

    @staticmethod
    def person_size_px(detection) -> float:
        """The person's size in the image: the diagonal of its finite keypoints' box, pixels."""
        P = np.asarray(detection.pixels, float)
        P = P[np.isfinite(P).all(axis=1)]
        return float(np.linalg.norm(P.max(axis=0) - P.min(axis=0))) if len(P) >= 2 else 0.0

    def sigma_px(self, detection) -> float:
        """The base standard deviation of this detection's keypoints: a fraction of the
        person's size in the image, at least ``min_sigma_px``."""
        return max(self.settings.min_sigma_px,
                   self.settings.sigma_rel * self.person_size_px(detection))

    def matches(self, detection) -> list[KeypointMatch]:
        """The detection's confident keypoints as matches (none without a detection).

        Detectors exchange a person's left and right labels at times (seen from the side the
        two legs look alike). A relabelling shows in the detector's own output as both legs'
        keypoints jumping to where the other leg's were in the previous detection; when that
        is clearly so (the crossed assignment costs less than half the straight one) the sides
        are swapped from then on. The prediction is not used for this: when the legs cross,
        the nearer leg is as likely the wrong one (measured on the Sports2D walker).
        """
        if detection is None:
            return []
        other = _swap_sides(self.keypoint_map)
        if other:
            cur = (self._pixels(detection, self.keypoint_map), self._pixels(detection, other))
            if self._swapped:
                cur = (cur[1], cur[0])
            if self._prev is not None:
                same = _distance(cur[0], self._prev[0]) + _distance(cur[1], self._prev[1])
                crossed = _distance(cur[0], self._prev[1]) + _distance(cur[1], self._prev[0])
                if np.isfinite(crossed) and crossed < 0.5 * same:
                    self._swapped = not self._swapped
                    cur = (cur[1], cur[0])
            self._prev = cur
        return self._matches(detection, other if (other and self._swapped)
                             else self.keypoint_map)

    @staticmethod
    def _pixels(detection, keypoint_map: dict[str, str]) -> np.ndarray:
        names = list(detection.names)
        out = np.full((len(keypoint_map), 2), np.nan)
        for i, kp in enumerate(keypoint_map.values()):
            if kp in names:
                out[i] = detection.pixels[names.index(kp)]
        return out

    def state(self) -> dict:
        """The left/right bookkeeping, for checkpoints (plain lists)."""
        return {"swapped": bool(self._swapped),
                "prev": None if self._prev is None else [p.tolist() for p in self._prev]}

    def load_state(self, d: dict | None) -> None:
        d = d or {}
        self._swapped = bool(d.get("swapped", False))
        prev = d.get("prev")
        self._prev = None if prev is None else tuple(np.asarray(p, float) for p in prev)

    def _matches(self, detection, keypoint_map: dict[str, str]) -> list[KeypointMatch]:
        s = self.settings
        base = self.sigma_px(detection)
        names = list(detection.names)
        world = getattr(detection, "world", None) if s.tilt_sigma is not None else None
        out = []
        for lm_name, kp_name in keypoint_map.items():
            if kp_name not in names:
                continue
            j = names.index(kp_name)
            px = np.asarray(detection.pixels[j], float)
            sigma = float(keypoint_sigma_px([detection.confidence[j]], base,
                                            s.min_confidence)[0])
            if not (np.isfinite(px).all() and np.isfinite(sigma)):
                continue
            lm = self.model.landmarks[lm_name]
            w = None if world is None else np.asarray(world[j], float)
            out.append(KeypointMatch(lm_name, lm.part, np.asarray(lm.point, float), px, sigma,
                                     w if w is not None and np.isfinite(w).all() else None))
        return out if len(out) >= s.min_keypoints else []

    def factors(self, matches: list[KeypointMatch], pose_key: int, dofs_key: int) -> list:
        """The keypoints' reprojection factor, and the segment-tilt factor of those with the
        detector's 3D estimate (:func:`keypoint_tilts`)."""
        tilts = (keypoint_tilts(matches, self.settings.tilt_sigma)
                 if self.settings.tilt_sigma is not None else [])
        return keypoint_factors(self.model, self.camera, matches, pose_key, dofs_key,
                                loss=self.settings.loss, tilts=tilts)

    def normalized_errors(self, matches: list[KeypointMatch], cam_T_model, dofs) -> np.ndarray:
        """Each keypoint's reprojection error over its sigma at a pose, shape (n,) (inf behind
        the camera)."""
        if not matches:
            return np.zeros(0)
        r = keypoint_residuals_px(self.model, self.camera, matches, cam_T_model, dofs)
        e = np.linalg.norm(r, axis=1) / np.array([m.sigma_px for m in matches])
        return np.where(np.isfinite(e), e, np.inf)

    def agree(self, matches: list[KeypointMatch], cam_T_model, dofs) -> bool:
        """Whether every keypoint lies within ``agree_sigmas`` of its projected landmark."""
        if not matches:
            return True
        return bool(np.all(self.normalized_errors(matches, cam_T_model, dofs)
                           <= self.settings.agree_sigmas))


class SilhouetteModality:
    """The person mask: where limbs may be, where texture points may be taken, and a check.

    Parameters
    ----------
    band_px : float
        Limb edges count only within this distance of the mask's boundary, pixels.
    min_inside : float
        A frame counts only if at least this fraction of the rendered model lies on the mask.
    """

    def __init__(self, band_px: float, min_inside: float):
        self.band_px = float(band_px)
        self.min_inside = float(min_inside)

    @staticmethod
    def binary(mask: np.ndarray) -> np.ndarray:
        return np.asarray(mask) >= 0.5

    def boundary_band(self, mask: np.ndarray) -> np.ndarray:
        """Pixels within ``band_px`` of the mask's boundary, bool (H, W)."""
        m = self.binary(mask).astype(np.uint8)
        inside = cv2.distanceTransform(m, cv2.DIST_L2, 3)
        outside = cv2.distanceTransform(1 - m, cv2.DIST_L2, 3)
        return np.minimum(np.where(m > 0, inside, outside), 1e9) <= self.band_px

    def inside_fraction(self, rendered_mask: np.ndarray, mask: np.ndarray) -> float:
        """Fraction of the rendered model's pixels that lie on the person mask (0 when the
        model renders to nothing: off the image)."""
        r = np.asarray(rendered_mask, bool)
        n = int(r.sum())
        if n == 0:
            return 0.0
        return float(np.count_nonzero(r & self.binary(mask))) / n

    def agree(self, rendered_mask: np.ndarray, mask: np.ndarray | None) -> bool:
        return mask is None or self.inside_fraction(rendered_mask, mask) >= self.min_inside


def pedal_contact_vertices(model: ArticulatedModel, part: str,
                           radius_m: float) -> np.ndarray | None:
    """The vertices of a foot near the pedal it stands on, whose outline is not the body's.

    A part that carries a ``pedal_spindle`` landmark (``pedal_spindle``, ``pedal_spindle_r``
    ...: the lower body's feet, docs/models.md) rests on a pedal there. The pedal's body lies
    under the sole around the spindle and is as dark as a shoe, so the image's step where the
    sole's outline is predicted is the pedal's underside (or a mix of sole, gap and pedal), not
    the foot's: a limb registered there rotates the foot by the pedal's thickness over the
    sole's length. Measured on the cyclist scene (docs/tracker.md, "A lower body on a
    bicycle"): those limbs held the near ankle 8 deg plantarflexed for up to 20 frames at a
    time. Where the pedal really is (the crank circle) is not used: only that the foot stands
    on one at its own landmark.

    Parameters
    ----------
    model : ArticulatedModel
    part : str
    radius_m : float
        Vertices within this distance of the spindle's axis (the line through the landmark
        along the part's rest-frame y, the flexion axis), metres; 0: none.

    Returns
    -------
    ndarray of bool, shape (V,), or None
        Per vertex of the part's mesh, whether it lies in the contact region; None when the
        part carries no such landmark or ``radius_m`` is 0.
    """
    if not radius_m > 0:
        return None
    spindles = [lm.point for name, lm in model.landmarks.items()
                if lm.part == part and name.startswith("pedal_spindle")]
    if not spindles:
        return None
    V = np.asarray(model.parts[part].mesh.vertices, float)
    # distance from the spindle's axis: the part frame's y (the lower body's flexion axes,
    # docs/models.md; a clipped-in foot's spindle runs along it), i.e. in the x-z plane
    d = np.min([np.linalg.norm((V - np.asarray(p, float))[:, [0, 2]], axis=1)
                for p in spindles], axis=0)
    return d <= radius_m


class LimbModality:
    """The model's occluding contours (limbs) registered on the image's steps (docs/method.md
    §3.2), or on a person mask's boundary.

    At a pose, each part's contour edges (hidden ones removed with the Z-buffer) are merged
    into ~30 px segments and registered all at once by step-edge correlation and a RANSAC line
    per segment (:func:`monotrack.features.register_limbs`). With a person mask the edges may
    have either polarity and count only near the mask's boundary (``limb_polarity``), and the
    limbs the image does not show can be registered on the mask itself (``limb_source``), each
    carrying the mask's sigma (``EdgeMatch.sigma_px``).

    Parameters
    ----------
    model : ArticulatedModel
    camera : Camera
    config : monotrack.track.TrackerConfig
        The ``limb_*``, ``mask_*`` and ``sigma_px`` settings.
    rng : numpy.random.Generator
        RANSAC's draws (the tracker's, so that a run is reproducible from its seed).
    silhouette : SilhouetteModality, optional
        The mask's boundary band (default from the config).
    """

    def __init__(self, model: ArticulatedModel, camera: Camera, config, rng: np.random.Generator,
                 silhouette: SilhouetteModality | None = None):
        self.model = model
        self.camera = camera
        self.config = config
        self.rng = rng
        self.silhouette = silhouette or SilhouetteModality(config.mask_band_px,
                                                           config.min_mask_inside)
        self._adjacency = [EdgeAdjacency.from_mesh(model.parts[n].mesh) for n in model.part_names]
        self._vertices = [np.asarray(model.parts[n].mesh.vertices, float)
                          for n in model.part_names]
        self._band_cache: tuple | None = None
        self._mask_image_cache: tuple | None = None
        #: per part index, the vertices whose limb edges are not used (a foot's sole on its
        #: pedal: :func:`pedal_contact_vertices`)
        self._contact = {i: v for i, n in enumerate(model.part_names)
                         if (v := pedal_contact_vertices(model, n,
                                                         config.pedal_contact_radius_m)) is not None}
        #: indices of the parts whose limbs are matched (None: all; the others occlude only)
        self.parts: set[int] | None = None
        #: per part index, how many limb segments the last :meth:`matches` looked for
        self.looked_for: dict[int, int] = {}

    def matches(self, image: np.ndarray, kin, depth: np.ndarray | None,
                widen: float = 1.0, mask: np.ndarray | None = None
                ) -> tuple[list[EdgeMatch], int]:
        """Limb segments at ``kin`` registered on the image's steps (all at once); with a person
        ``mask``, edges of either polarity (``limb_polarity``) near its boundary only, or on the
        mask itself (``limb_source``): those carry ``mask_sigma_px`` (EdgeMatch.sigma_px)."""
        c = self.config
        H, W = image.shape
        if mask is not None and np.shape(mask) != (H, W):
            raise InputError(f"expected a person mask of the image's shape {(H, W)}, got "
                             f"{np.shape(mask)}", field="mask")
        segs_all, owner, ends, offsets = [], [], [], []
        for i, name in enumerate(self.model.part_names):
            if self.parts is not None and i not in self.parts:
                continue  # an occluder only (TrackerConfig.measured_parts)
            G = kin.cam_T_parts[i]
            V_cam = self._vertices[i] @ G[:3, :3].T + G[:3, 3]
            adj = self._adjacency[i]
            edges = limb_edges(V_cam, adj.faces, adj)
            if len(edges) and i in self._contact:
                edges = edges[~self._contact[i][edges].any(axis=1)]
            if len(edges) == 0:
                continue
            if depth is not None:
                edges = edges[visible_edges(V_cam, edges, depth, self.camera.project,
                                            tolerance=0.01)]
            pix, valid = self.camera.project(V_cam)
            if len(edges) and not valid.all():
                edges = edges[valid[edges].all(axis=1)]
            if len(edges) == 0:
                continue
            segs = limb_segments(edges, np.nan_to_num(pix, nan=-1e6),
                                 segment_length=c.limb_segment_px, min_length=c.limb_min_px,
                                 max_deviation=c.limb_max_deviation_px)
            seg = np.stack([segs.pixels_a, segs.pixels_b], axis=1)        # (S, 2, 2)
            inside = ((seg.min(axis=(1, 2)) >= 2) & (seg[:, :, 0].max(axis=1) <= W - 3)
                      & (seg[:, :, 1].max(axis=1) <= H - 3))
            segs_all.append(seg[inside])
            owner += [i] * int(inside.sum())
            ends += list(zip(segs.vertex_a[inside], segs.vertex_b[inside]))
            if c.limb_outline_correction:
                offsets.append(segs.outline_offsets(c.limb_samples)[inside])
        self.looked_for = {i: owner.count(i) for i in set(owner)}
        if not owner:
            return [], 0
        polarity = c.limb_polarity
        if polarity == "auto":
            polarity = "dark-body" if mask is None else "any"
        segs = np.concatenate(segs_all)
        offs = np.concatenate(offsets) if offsets else None
        kw = dict(n_samples=c.limb_samples, search_half=widen * c.limb_search_half)
        source = c.limb_source if mask is not None else "image"
        if source != "mask":
            m = register_limbs(image, segs, self.rng, dark_side=1 if polarity == "dark-body"
                               else 0, outline_offsets=offs,
                               edge_mask=None if mask is None else self._band(mask), **kw)
            ok, ends_px = m.ok.copy(), m.segments.copy()
        else:
            ok, ends_px = np.zeros(len(segs), bool), np.zeros((len(segs), 2, 2))
        sigmas = np.full(len(segs), float(c.sigma_px))
        if source != "image" and not ok.all():
            # the person is the bright side of the mask image: a "light body"
            todo = np.flatnonzero(~ok)
            mm = register_limbs(self._mask_image(mask), segs[todo], self.rng, dark_side=-1,
                                outline_offsets=None if offs is None else offs[todo], **kw)
            ok[todo] = mm.ok
            ends_px[todo] = mm.segments
            sigmas[todo] = c.mask_sigma_px
        out = [EdgeMatch(self.model.part_names[i], self._vertices[i][a], self._vertices[i][b],
                         ends_px[s, 0], ends_px[s, 1],
                         None if sigmas[s] == c.sigma_px else float(sigmas[s]))
               for s, (i, (a, b)) in enumerate(zip(owner, ends)) if ok[s]]
        return out, len(owner)

    def at_pose(self, image: np.ndarray, cam_T_model, dofs,
                search_half: float | None = None,
                mask: np.ndarray | None = None) -> list[EdgeMatch]:
        """Limbs of the model at a pose, registered on the image's steps (and the person mask).

        Parameters
        ----------
        image : ndarray, shape (H, W), uint8
        cam_T_model : gtsam.Pose3 or array-like, shape (4, 4)
        dofs : array-like, shape (k,)
        search_half : float, optional
            Search either side of each predicted limb, pixels (default the config's).
        mask : ndarray, shape (H, W), float in [0, 1], optional
            A person mask (:attr:`monotrack.detect.PersonDetection.mask`): limbs as the
            config's ``limb_polarity`` / ``limb_source`` say.

        Returns
        -------
        list of EdgeMatch
            One per merged limb segment whose registration succeeded (hidden limbs removed
            with a Z-buffer at that pose); those registered on the mask carry its sigma.
        """
        kin = self.model.kinematics(cam_T_model, dofs)
        depth = render(self.model, self.camera, cam_T_model, dofs, kinematics=kin).depth
        widen = 1.0 if search_half is None else search_half / self.config.limb_search_half
        return self.matches(image, kin, depth, widen, mask)[0]

    def forget_mask(self) -> None:
        """Drop the cached band and mask image (a new frame: its mask may reuse a buffer)."""
        self._band_cache = None
        self._mask_image_cache = None

    def _band(self, mask: np.ndarray) -> np.ndarray:
        """The person mask's boundary band (computed once per mask)."""
        if self._band_cache is None or self._band_cache[0] is not mask:
            self._band_cache = (mask, self.silhouette.boundary_band(mask))
        return self._band_cache[1]

    def _mask_image(self, mask: np.ndarray) -> np.ndarray:
        """The person mask as a grey image (0 background, 255 person; computed once per mask)."""
        if self._mask_image_cache is None or self._mask_image_cache[0] is not mask:
            img = np.clip(np.asarray(mask, np.float32) * 255.0 + 0.5, 0, 255).astype(np.uint8)
            self._mask_image_cache = (mask, img)
        return self._mask_image_cache[1]
