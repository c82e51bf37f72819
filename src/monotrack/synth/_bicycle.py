"""A road bicycle as triangle meshes: frame, saddle, wheels with spokes, chainring, cranks, pedals.

World frame ``W`` of the cyclist scene (metres): origin at the bottom-bracket centre (the middle
of the crank axle), X forward, Y left (along the crank axis), Z up; the ground is the plane
``Z = -bb_height``. Every moving group is built in its own frame and posed by a rotation about
its axle (parallel to Y):

- ``frame`` (tubes, saddle, seatpost, stem and handlebar): static, built in ``W``;
- ``crankset`` (chainring, crank arms, axle, pedal axles): frame at the bottom bracket,
  ``W_T_crankset = [R_y(φ) | 0]`` for the crank angle φ (from top dead centre of the right crank,
  growing with time: the right pedal moves forward at the top). The right crank points along the
  crankset's +z, the left one along -z, so the two are opposed (π apart) by construction;
- ``pedal_r``, ``pedal_l``: frame at the pedal spindle centre, turned about Y by the pedal's
  pitch (the pedal follows the clipped-in foot);
- ``wheel_front``, ``wheel_rear``: frame at the axle, turned about Y by the wheel angle.

``R_y(θ)`` maps +z to ``(sin θ, 0, cos θ)``: a positive angle moves the top of a crank or wheel
forward.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import trimesh

__all__ = ["BICYCLE_ALBEDO", "BicycleGeometry", "bicycle_meshes", "rotation_y"]

#: Grey-level albedo (0-255) of each mesh of :func:`bicycle_meshes`.
BICYCLE_ALBEDO = {"frame": 150.0, "saddle": 45.0, "bar_tape": 40.0, "tyre": 38.0, "rim": 175.0,
                  "spokes": 165.0, "hub": 185.0, "chainring": 170.0, "cranks": 120.0,
                  "pedal": 50.0}


def rotation_y(theta: float) -> np.ndarray:
    """Rotation about +Y by ``theta`` (rad), shape (3, 3): +z goes to ``(sin θ, 0, cos θ)``."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@dataclass
class BicycleGeometry:
    """Every number of the bicycle, metres and degrees (all saved in meta.json).

    Attributes
    ----------
    crank_length : float
        Bottom-bracket axis to pedal spindle axis.
    pedal_y : float
        Lateral distance of each pedal's centre (where the foot's ``pedal_spindle`` landmark
        sits) from the bike's mid-plane: the stance width is twice this.
    crank_y : float
        Lateral distance of each crank arm's mid-plane from the bike's mid-plane.
    chainring_radius, chainring_y : float
        The chainring (on the right, at ``y = -chainring_y``).
    gear_ratio : float
        Wheel turns per crank turn (50/17 teeth); the wheels roll as if the bike moved.
    wheel_radius : float
        Tyre outer radius (700x25C: 0.336).
    tyre_width : float
    spokes_front, spokes_rear : int
    bb_drop : float
        Height of the wheel axles above the bottom bracket.
    chainstay : float
        Bottom bracket to rear axle.
    seat_angle_deg : float
        Angle of the seat tube above the horizontal (the seat line passes through the bottom
        bracket, backwards).
    seat_tube_length : float
        Bottom bracket to the top of the seat tube along the seat line.
    stack, reach : float
        Top of the head tube above / in front of the bottom bracket.
    head_angle_deg : float
    head_tube_length : float
    fork_rake : float
        Offset of the front axle in front of the steering axis.
    saddle_top : tuple of float
        The top of the saddle, middle of its seating area, in ``W``.
    saddle_length, saddle_width : float
    stem_length, bar_width : float
    """

    crank_length: float = 0.1725
    pedal_y: float = 0.105
    crank_y: float = 0.069
    chainring_radius: float = 0.101
    chainring_y: float = 0.045
    gear_ratio: float = 50.0 / 17.0
    wheel_radius: float = 0.336
    tyre_width: float = 0.025
    spokes_front: int = 20
    spokes_rear: int = 24
    bb_drop: float = 0.07
    chainstay: float = 0.41
    seat_angle_deg: float = 73.0
    seat_tube_length: float = 0.52
    stack: float = 0.56
    reach: float = 0.385
    head_angle_deg: float = 73.0
    head_tube_length: float = 0.15
    fork_rake: float = 0.045
    saddle_top: tuple[float, float, float] = (-0.21, 0.0, 0.69)
    saddle_length: float = 0.27
    saddle_width: float = 0.14
    stem_length: float = 0.10
    bar_width: float = 0.42

    def __post_init__(self):
        for name, value in asdict(self).items():
            values = value if isinstance(value, (tuple, list)) else (value,)
            if not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                       and math.isfinite(v) for v in values):
                raise ValueError(f"BicycleGeometry.{name}: expected finite numbers, got "
                                 f"{value!r}")
            if name != "saddle_top" and values[0] <= 0:
                raise ValueError(f"BicycleGeometry.{name}: expected a positive number, got "
                                 f"{value!r}")
        if len(self.saddle_top) != 3:
            raise ValueError(f"BicycleGeometry.saddle_top: expected (x, y, z), got "
                             f"{self.saddle_top!r}")
        if not self.crank_y < self.pedal_y - 0.03:  # the pedal axle has a length
            raise ValueError(f"BicycleGeometry: the pedal centres (pedal_y {self.pedal_y}) must "
                             f"be outboard of the crank arms (crank_y {self.crank_y})")
        if not (self.bb_drop < self.chainstay and self.chainring_radius < self.crank_length):
            raise ValueError("BicycleGeometry: expected bb_drop < chainstay and "
                             "chainring_radius < crank_length")

    # ------------------------------------------------------------------ derived points
    @property
    def bb_height(self) -> float:
        """Bottom bracket above the ground (the wheels touch the plane ``Z = -bb_height``)."""
        return self.wheel_radius - self.bb_drop

    @property
    def seat_direction(self) -> np.ndarray:
        """Unit vector up the seat line (backwards and up), shape (3,)."""
        a = math.radians(self.seat_angle_deg)
        return np.array([-math.cos(a), 0.0, math.sin(a)])

    @property
    def rear_axle(self) -> np.ndarray:
        return np.array([-math.sqrt(self.chainstay ** 2 - self.bb_drop ** 2), 0.0, self.bb_drop])

    @property
    def head_tube_top(self) -> np.ndarray:
        return np.array([self.reach, 0.0, self.stack])

    @property
    def steer_down(self) -> np.ndarray:
        """Unit vector down the steering axis (forwards and down), shape (3,)."""
        a = math.radians(self.head_angle_deg)
        return np.array([math.cos(a), 0.0, -math.sin(a)])

    @property
    def head_tube_bottom(self) -> np.ndarray:
        return self.head_tube_top + self.head_tube_length * self.steer_down

    @property
    def front_axle(self) -> np.ndarray:
        d = self.steer_down
        forward = np.array([-d[2], 0.0, d[0]])  # perpendicular to the axis, forwards
        # down the steering axis, then the rake, to the axles' height
        s = (self.stack + self.fork_rake * forward[2] - self.bb_drop) / -d[2]
        return self.head_tube_top + s * d + self.fork_rake * forward

    @property
    def seat_tube_top(self) -> np.ndarray:
        return self.seat_tube_length * self.seat_direction

    def pedal_spindle_crankset(self, side: str) -> np.ndarray:
        """The pedal centre in the crankset frame, shape (3,): right +z, left -z."""
        if side == "right":
            return np.array([0.0, -self.pedal_y, self.crank_length])
        return np.array([0.0, self.pedal_y, -self.crank_length])

    def to_dict(self) -> dict:
        d = asdict(self)
        d["saddle_top"] = [float(x) for x in self.saddle_top]
        d.update({"bb_height": self.bb_height, "rear_axle": self.rear_axle.tolist(),
                  "front_axle": self.front_axle.tolist(),
                  "wheelbase": float(self.front_axle[0] - self.rear_axle[0]),
                  "head_tube_top": self.head_tube_top.tolist(),
                  "seat_tube_top": self.seat_tube_top.tolist()})
        return d


# ---------------------------------------------------------------------------- mesh helpers
def _tube(a, b, radius: float, sections: int = 12) -> trimesh.Trimesh:
    """A closed cylinder from point ``a`` to point ``b`` (metres)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return trimesh.creation.cylinder(radius=radius, segment=np.stack([a, b]), sections=sections)


def _torus_y(center, major: float, minor: float, major_sections: int = 72,
             minor_sections: int = 8) -> trimesh.Trimesh:
    """A torus about an axis parallel to Y through ``center``."""
    m = trimesh.creation.torus(major_radius=major, minor_radius=minor,
                               major_sections=major_sections, minor_sections=minor_sections)
    T = np.eye(4)
    T[:3, :3] = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]  # z -> y
    T[:3, 3] = center
    m.apply_transform(T)
    return m


def _disc_y(center, r_in: float, r_out: float, thickness: float,
            sections: int = 64) -> trimesh.Trimesh:
    """A flat ring (annulus) about an axis parallel to Y through ``center``."""
    m = trimesh.creation.annulus(r_min=r_in, r_max=r_out, height=thickness, sections=sections)
    T = np.eye(4)
    T[:3, :3] = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]
    T[:3, 3] = center
    m.apply_transform(T)
    return m


def _box(center, extents, R=None) -> trimesh.Trimesh:
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = center
    return trimesh.creation.box(extents=extents, transform=T)


def _saddle(g: BicycleGeometry) -> trimesh.Trimesh:
    """A tapered, flattened ellipsoid: wide at the back, narrow at the nose; top at saddle_top."""
    m = trimesh.creation.icosphere(subdivisions=3)
    v = np.asarray(m.vertices, float).copy()
    half_len, half_w, half_h = 0.5 * g.saddle_length, 0.5 * g.saddle_width, 0.022
    x = v[:, 0]  # -1 (back) .. +1 (nose)
    taper = 1.0 - 0.72 * np.clip((x + 0.2) / 1.2, 0.0, 1.0) ** 0.8
    out = np.column_stack([x * half_len, v[:, 1] * half_w * taper, v[:, 2] * half_h])
    # the widest part (seating area) ~ 0.35 of the length behind the middle
    centre = np.asarray(g.saddle_top, float) + np.array([0.35 * half_len, 0.0, -half_h])
    return trimesh.Trimesh(out + centre, m.faces, process=False)


def _wheel(g: BicycleGeometry, n_spokes: int) -> dict[str, trimesh.Trimesh]:
    """A wheel in its own frame (origin at the axle, axle along Y)."""
    R, w = g.wheel_radius, g.tyre_width
    tyre = _torus_y((0, 0, 0), R - 0.5 * w, 0.5 * w)
    rim = _disc_y((0, 0, 0), R - w - 0.022, R - w + 0.002, 0.018, sections=72)
    hub = _tube((0, -0.05, 0), (0, 0.05, 0), 0.016)
    spokes = []
    r_rim = R - w - 0.02
    for k in range(n_spokes):
        a = 2 * math.pi * (k + 0.25 * (k % 2)) / n_spokes
        side = 0.035 if k % 2 else -0.035
        hub_pt = np.array([0.02 * math.sin(a), side, 0.02 * math.cos(a)])
        rim_pt = np.array([r_rim * math.sin(a), 0.0, r_rim * math.cos(a)])
        spokes.append(_tube(hub_pt, rim_pt, 0.0015, sections=5))
    return {"tyre": tyre, "rim": rim, "hub": hub, "spokes": trimesh.util.concatenate(spokes)}


def bicycle_meshes(g: BicycleGeometry) -> dict[str, list[tuple[str, trimesh.Trimesh]]]:
    """The bicycle's meshes by rigid group, each group in its own frame (module docstring).

    Returns
    -------
    dict
        ``{"frame": [(material, mesh), ...], "crankset": [...], "pedal_r": [...],
        "pedal_l": [...], "wheel_front": [...], "wheel_rear": [...]}``; materials are keys of
        :data:`BICYCLE_ALBEDO`. Every mesh is closed and outward-wound.
    """
    bb = np.zeros(3)
    rear, front = g.rear_axle, g.front_axle
    st_top = g.seat_tube_top
    ht_top, ht_bot = g.head_tube_top, g.head_tube_bottom
    tubes = [
        _tube(bb, st_top, 0.016),                                   # seat tube
        _tube(st_top - 0.01 * g.seat_direction, ht_top + 0.03 * g.steer_down, 0.015),  # top
        _tube(bb, ht_bot - 0.03 * g.steer_down, 0.021),            # down tube
        _tube(ht_top - 0.015 * g.steer_down, ht_bot + 0.01 * g.steer_down, 0.02),  # head tube
        _tube((0, -0.035, 0), (0, 0.035, 0), 0.021),               # bottom-bracket shell
    ]
    for y in (-1.0, 1.0):
        tubes.append(_tube((0.0, 0.028 * y, 0.0), rear + (0, 0.062 * y, 0), 0.009))  # chainstay
        tubes.append(_tube(st_top - 0.03 * g.seat_direction + (0, 0.012 * y, 0),
                           rear + (0, 0.062 * y, 0), 0.008))                          # seatstay
        tubes.append(_tube(ht_bot + (0, 0.028 * y, 0), front + (0, 0.05 * y, 0), 0.011))  # fork
    # seatpost: up the seat line to under the saddle
    saddle = np.asarray(g.saddle_top, float)
    d = g.seat_direction
    s_post = float(np.dot(saddle - np.array([0.0, 0.0, 0.04]), d))
    post_top = s_post * d
    tubes.append(_tube(st_top - 0.05 * d, post_top, 0.0135))
    tubes.append(_box(post_top + (0.0, 0.0, 0.012), (0.06, 0.03, 0.024)))  # clamp
    # steerer above the head tube, stem and handlebar
    stem_root = ht_top - 0.04 * g.steer_down
    stem_end = stem_root + g.stem_length * np.array([math.cos(math.radians(-6)), 0.0,
                                                     math.sin(math.radians(-6))])
    tubes.append(_tube(ht_top, stem_root + 0.01 * -g.steer_down, 0.0145))
    tubes.append(_tube(stem_root, stem_end, 0.016))
    bar = [_tube(stem_end + (0, -0.5 * g.bar_width, 0), stem_end + (0, 0.5 * g.bar_width, 0),
                 0.0125)]
    for y in (-1.0, 1.0):  # drops: down and back from each end of the bar
        top = stem_end + (0.0, 0.5 * g.bar_width * y, 0.0)
        hook = top + (0.08, 0.0, -0.05)
        bottom = top + (0.02, 0.0, -0.13)
        end = bottom + (-0.1, 0.0, 0.0)
        bar += [_tube(top, hook, 0.0125), _tube(hook, bottom, 0.0125),
                _tube(bottom, end, 0.0125)]
    frame = [("frame", trimesh.util.concatenate(tubes)), ("saddle", _saddle(g)),
             ("bar_tape", trimesh.util.concatenate(bar))]

    # crankset (its own frame: origin at the bottom bracket; right crank along +z)
    L = g.crank_length
    ring = _disc_y((0.0, -g.chainring_y, 0.0), g.chainring_radius - 0.018, g.chainring_radius,
                   0.004, sections=96)
    spider = [_box((0.0, -g.chainring_y + 0.003, 0.0), (0.016, 0.006, 2 * g.chainring_radius
                                                        - 0.03), rotation_y(a))
              for a in (0.2, 0.2 + 2 * math.pi / 5, 0.2 + 4 * math.pi / 5,
                        0.2 + 6 * math.pi / 5, 0.2 + 8 * math.pi / 5)]
    arms = [_box((0.0, -g.crank_y, 0.5 * L), (0.032, 0.013, L + 0.03)),
            _box((0.0, g.crank_y, -0.5 * L), (0.032, 0.013, L + 0.03)),
            _tube((0.0, -g.crank_y, 0.0), (0.0, g.crank_y, 0.0), 0.012)]
    axles = [_tube((0.0, -g.crank_y, L), (0.0, -g.pedal_y + 0.03, L), 0.0065),
             _tube((0.0, g.crank_y, -L), (0.0, g.pedal_y - 0.03, -L), 0.0065)]
    crankset = [("chainring", trimesh.util.concatenate([ring] + spider)),
                ("cranks", trimesh.util.concatenate(arms + axles))]
    # pedals: their own frame at the spindle centre (the body's top below the sole)
    pedal = _box((0.0, 0.0, 0.0), (0.09, 0.06, 0.018))
    out = {"frame": frame, "crankset": crankset, "pedal_r": [("pedal", pedal)],
           "pedal_l": [("pedal", pedal.copy())]}
    for name, n in (("wheel_front", g.spokes_front), ("wheel_rear", g.spokes_rear)):
        w = _wheel(g, n)
        out[name] = [(k, w[k]) for k in ("tyre", "rim", "hub", "spokes")]
    return out
