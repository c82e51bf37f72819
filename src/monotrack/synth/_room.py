"""A textured room behind the cyclist: a wooden floor and a painted back wall with a door and a
poster, as flat meshes in the world frame ``W`` (bottom bracket at the origin, X forward, Y left,
Z up) and solid textures of their world points.

The camera is on the right (-Y) of the bike, so the back wall is the plane ``Y = wall_y`` on the
left; the floor is the ground ``Z = -bb_height``, from in front of the camera to the wall.
Every albedo is a deterministic function of the world point and the seed (``[seed, 8, k]``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import trimesh

from monotrack.synth._texture import SolidTexture, _lattice_values

__all__ = ["Room", "RoomGeometry"]


@dataclass
class RoomGeometry:
    """The room's numbers (metres, grey levels).

    Attributes
    ----------
    wall_y : float
        The back wall's plane.
    half_length : float
        The floor and the wall extend this far forwards and backwards.
    height : float
        Wall height above the floor.
    plank_width : float
        Floor planks run along X.
    door : tuple of float
        ``(x0, x1, top)`` of the door in the wall (bottom on the floor).
    poster : tuple of float
        ``(x0, x1, z0, z1)`` of a poster on the wall (z above the floor).
    """

    wall_y: float = 2.2
    half_length: float = 6.0
    height: float = 2.8
    plank_width: float = 0.14
    door: tuple[float, float, float] = (1.1, 2.0, 2.05)
    poster: tuple[float, float, float, float] = (-1.9, -1.1, 1.05, 1.85)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["door"], d["poster"] = list(self.door), list(self.poster)
        return d


def _quad(corners: np.ndarray) -> trimesh.Trimesh:
    """Two triangles over four corners in order (counter-clockwise seen from the front)."""
    return trimesh.Trimesh(np.asarray(corners, float), np.array([[0, 1, 2], [0, 2, 3]]),
                           process=False)


class Room:
    """The room's meshes and albedo.

    Parameters
    ----------
    geometry : RoomGeometry
    ground_z : float
        The floor's height in ``W`` (``-bb_height``).
    near_y : float
        The floor starts here (in front of the camera: the rasteriser skips faces with a vertex
        behind the camera).
    seed : int
    """

    def __init__(self, geometry: RoomGeometry, ground_z: float, near_y: float, seed: int):
        g = geometry
        self.geometry, self.ground_z, self.near_y = g, float(ground_z), float(near_y)
        L, z0, z1, y1 = g.half_length, float(ground_z), float(ground_z) + g.height, g.wall_y
        # floor faces up, wall faces -Y (towards the camera)
        self.meshes = [("floor", _quad([[-L, near_y, z0], [L, near_y, z0], [L, y1, z0],
                                        [-L, y1, z0]])),
                       ("wall", _quad([[-L, y1, z0], [L, y1, z0], [L, y1, z1], [-L, y1, z1]]))]
        self.seed = seed
        self._grain = SolidTexture([seed, 8, 0], cells=(0.08, 0.02, 0.006), weights=(1, .6, .4),
                                   low=-1.0, high=1.0)
        self._paint = SolidTexture([seed, 8, 1], cells=(0.5, 0.12, 0.03), weights=(1, .5, .3),
                                   low=-1.0, high=1.0)
        self._print = SolidTexture([seed, 8, 2], cells=(0.06, 0.02, 0.008), low=40.0,
                                   high=200.0)
        e = 1e-3  # precomputed lattice boxes (same values, faster)
        self._grain.bake(np.array([-0.12 * L - e, near_y - e, z0 - e]),
                         np.array([0.12 * L + e, y1 + e, z0 + e]))
        self._paint.bake(np.array([-L - e, y1 - e, z0 - e]), np.array([L + e, y1 + e, z1 + e]))
        px0, px1, pz0, pz1 = g.poster
        self._print.bake(np.array([px0 - e, y1 - e, z0 + pz0 - e]),
                         np.array([px1 + e, y1 + e, z0 + pz1 + e]))
        self._key = np.random.SeedSequence([seed, 8, 3]).generate_state(1, dtype=np.uint64)[0]

    def albedo(self, name: str, points_world: np.ndarray) -> np.ndarray:
        """Grey-level albedo of world points on the floor or the wall, shape (n,)."""
        P = np.asarray(points_world, float).reshape(-1, 3)
        g = self.geometry
        if name == "floor":
            plank = np.floor(P[:, 1] / g.plank_width).astype(np.int64)
            # plank ends staggered: each plank is cut every 1.2 m at its own offset
            offset = _lattice_values(np.stack([plank, plank * 0, plank * 0 + 1], 1),
                                     self._key) * 1.2
            piece = np.floor((P[:, 0] + offset) / 1.2).astype(np.int64)
            tone = _lattice_values(np.stack([plank, piece, plank * 0], 1), self._key)
            # grain: noise stretched along the plank (X)
            grain = self._grain(P * np.array([0.12, 1.0, 1.0]))
            out = 115.0 + 45.0 * tone + 12.0 * grain
            v = P[:, 1] / g.plank_width - plank
            u = (P[:, 0] + offset) / 1.2 - piece
            seam = (np.minimum(v, 1 - v) * g.plank_width < 0.0015) | \
                (np.minimum(u, 1 - u) * 1.2 < 0.002)
            return np.where(seam, 60.0, out)
        z = P[:, 2] - self.ground_z
        x = P[:, 0]
        out = 205.0 + 5.0 * self._paint(P)
        out = np.where(z < 0.1, 225.0, out)  # skirting board
        x0, x1, top = g.door
        in_frame = (x > x0 - 0.06) & (x < x1 + 0.06) & (z < top + 0.06)
        in_door = (x > x0) & (x < x1) & (z < top)
        out = np.where(in_frame, 175.0, out)
        out = np.where(in_door, 150.0 + 8.0 * self._paint(P * 3.0), out)
        out = np.where(in_door & (np.abs(x - (x1 - 0.08)) < 0.03) & (np.abs(z - 1.0) < 0.015),
                       90.0, out)  # the handle
        px0, px1, pz0, pz1 = g.poster
        in_poster = (x > px0) & (x < px1) & (z > pz0) & (z < pz1)
        if in_poster.any():
            out[in_poster] = self._print(P[in_poster])
        return out

    def to_dict(self) -> dict:
        return {**self.geometry.to_dict(), "ground_z": self.ground_z, "floor_near_y": self.near_y,
                "floor": "planks along X: tone per piece (hash), grain noise, dark seams",
                "wall": "paint 205 ± 5, skirting 225, a door (150, frame 175), a textured "
                        "poster (40-200)", "seed": "[seed, 8, k]"}
