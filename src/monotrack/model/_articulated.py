"""Articulated polyhedral model: parts, DOFs, forward kinematics and analytic Jacobians.

Forward kinematics follows docs/method.md §2: a point ``P_m`` of part j (rest pose, model frame) goes
to the camera frame as ``P_c = cam_T_model · M_1(a_1) ··· M_q(a_q) · P_m``, the DOFs taken along
the chain from the root part to part j (root → leaf, each joint's DOFs in the order listed), each
defined in the rest model frame: rotation ``M = T(C) · R(axis, a) · T(C)^-1``, translation
``M = T(a · axis)``.

Jacobians (docs/method.md §4): with respect to the root pose in gtsam.Pose3 local coordinates
``xi = (omega, v)`` and ``cam_T_model.retract(xi) = cam_T_model · Exp(xi)``::

    dP_c/domega = -R · [p_model]x,     dP_c/dv = R,

with R the rotation of cam_T_model and ``p_model = cam_T_model^-1 · P_c``; with respect to a DOF
whose axis and centre, moved by every transform before it on the chain, are ``axis_cam`` and
``center_cam``: rotation ``axis_cam × (P_c − center_cam)``, translation ``axis_cam``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType

import gtsam
import numpy as np
import trimesh
from numpy.typing import ArrayLike

from monotrack.transforms import as_matrix, rotation_about_axis, skew

__all__ = ["ArticulatedModel", "Dof", "Kinematics", "Landmark", "Part"]

DOF_TYPES = ("rotation", "translation")


@dataclass
class Part:
    """A rigid part: a triangle mesh in the common model frame (metres) and its parent's name.

    Attributes
    ----------
    name : str
    mesh : trimesh.Trimesh
        Vertices in the model frame at rest, metres.
    parent : str or None
        None for the root (reference) part.
    mesh_file : str or None
        The mesh path as written in the model file (relative to it), if loaded from one.
    """

    name: str
    mesh: trimesh.Trimesh
    parent: str | None = None
    mesh_file: str | None = None


@dataclass
class Dof:
    """One internal degree of freedom on the joint between ``part`` and its parent.

    Attributes
    ----------
    name : str
    type : {"rotation", "translation"}
    part : str
        The child part of the joint; the DOF moves it and all its descendants.
    axis : ndarray, shape (3,)
        Unit axis in the rest model frame.
    center : ndarray, shape (3,)
        A point of a rotation axis, metres, rest model frame (zeros for a translation).
    limits : tuple of float or None
        (lower, upper) in radians or metres.
    """

    name: str
    type: str
    part: str
    axis: np.ndarray
    center: np.ndarray = field(default_factory=lambda: np.zeros(3))
    limits: tuple[float, float] | None = None

    def transform(self, value: float) -> np.ndarray:
        """The DOF's 4x4 transform in the rest model frame for ``value`` (rad or m)."""
        T = np.eye(4)
        if self.type == "rotation":
            R = rotation_about_axis(self.axis, value)
            T[:3, :3] = R
            T[:3, 3] = self.center - R @ self.center
        else:
            T[:3, 3] = value * self.axis
        return T


@dataclass
class Landmark:
    """A named model point (e.g. a joint centre): ``point`` (3,) in the rest model frame on ``part``."""

    name: str
    part: str
    point: np.ndarray


@dataclass
class Kinematics:
    """Forward kinematics of one configuration, reused by every point of it.

    Attributes
    ----------
    cam_T_parts : ndarray, shape (n_parts, 4, 4)
        For each part, the transform of its rest model-frame points into the camera frame.
    model_T_parts : ndarray, shape (n_parts, 4, 4)
        The same without the root pose (``cam_T_model^-1 · cam_T_parts``).
    cam_T_model : ndarray, shape (4, 4)
    axes_cam : ndarray, shape (k, 3)
        Each DOF's axis in the camera frame, moved by the transforms before it on its chain.
    centers_cam : ndarray, shape (k, 3)
        Each DOF's centre likewise (rotations; unused for translations).
    """

    cam_T_parts: np.ndarray
    model_T_parts: np.ndarray
    cam_T_model: np.ndarray
    axes_cam: np.ndarray
    centers_cam: np.ndarray


class ArticulatedModel:
    """A kinematic tree of rigid mesh parts with rotation / translation DOFs.

    Parameters
    ----------
    name : str
    parts : list of Part
        Exactly one with ``parent=None`` (the root, the reference part of the pose).
    dofs : list of Dof
        In the order of the DOF vector.
    landmarks : list of Landmark, optional

    Raises
    ------
    ValueError
        On an inconsistent tree (see :func:`monotrack.model.load_model` for the file-level
        checks, which name the file and field).
    """

    def __init__(self, name: str, parts: list[Part], dofs: list[Dof] | None = None,
                 landmarks: list[Landmark] | None = None):
        self.name = name
        self._parts = list(parts)
        self.dofs = list(dofs or [])
        self.landmarks = {lm.name: lm for lm in (landmarks or [])}
        self.parts = {p.name: p for p in self._parts}
        if len(self.parts) != len(self._parts):
            raise ValueError("part names must be unique")
        if len({d.name for d in self.dofs}) != len(self.dofs):
            raise ValueError("DOF names must be unique")
        roots = [p.name for p in self._parts if p.parent is None]
        if len(roots) != 1:
            raise ValueError(f"expected exactly one root part (parent null), got {roots}")
        self.root = roots[0]
        for p in self._parts:
            if p.parent is not None and p.parent not in self.parts:
                raise ValueError(f"part {p.name!r} has unknown parent {p.parent!r}")
        for d in self.dofs:
            if d.part not in self.parts:
                raise ValueError(f"DOF {d.name!r} is on unknown part {d.part!r}")
            if d.part == self.root:
                raise ValueError(f"DOF {d.name!r} is on the root part: the root pose is extrinsic")
            if d.type not in DOF_TYPES:
                raise ValueError(f"DOF {d.name!r} has unknown type {d.type!r}")
            d.axis = np.asarray(d.axis, dtype=float)
            d.center = np.asarray(d.center, dtype=float)
        for lm in self.landmarks.values():
            if lm.part not in self.parts:
                raise ValueError(f"landmark {lm.name!r} is on unknown part {lm.part!r}")
            lm.point = np.asarray(lm.point, dtype=float)
        self._index = {p.name: i for i, p in enumerate(self._parts)}
        # Topological order (parents first); detects cycles.
        order: list[int] = []
        state = {}

        def visit(name: str, stack: tuple[str, ...]) -> None:
            if state.get(name) == 2:
                return
            if name in stack:
                raise ValueError(f"the part tree has a cycle: {' -> '.join(stack + (name,))}")
            parent = self.parts[name].parent
            if parent is not None:
                visit(parent, stack + (name,))
            state[name] = 2
            order.append(self._index[name])

        for p in self._parts:
            visit(p.name, ())
        self._topo = order
        self._parent_index = np.array(
            [-1 if p.parent is None else self._index[p.parent] for p in self._parts])
        dof_idx = {d.name: i for i, d in enumerate(self.dofs)}
        self._joint_dofs = [[dof_idx[d.name] for d in self.dofs if d.part == p.name]
                            for p in self._parts]
        # chain of DOF indices from the root to each part (root -> leaf order)
        self._chains: list[list[int]] = [[] for _ in self._parts]
        for i in self._topo:
            par = self._parent_index[i]
            self._chains[i] = ([] if par < 0 else self._chains[par]) + self._joint_dofs[i]
        # dependency mask: does DOF s move part i
        k = len(self.dofs)
        self._moves = np.zeros((len(self._parts), k), dtype=bool)
        for i, chain in enumerate(self._chains):
            self._moves[i, chain] = True
        self._is_rotation = np.array([d.type == "rotation" for d in self.dofs], dtype=bool)

    # ------------------------------------------------------------------ structure
    @property
    def part_names(self) -> list[str]:
        """Part names in file order."""
        return [p.name for p in self._parts]

    @property
    def dof_names(self) -> list[str]:
        """DOF names in the order of the DOF vector."""
        return [d.name for d in self.dofs]

    @property
    def n_dofs(self) -> int:
        return len(self.dofs)

    @property
    def n_params(self) -> int:
        """6 + k: the root pose's local coordinates, then the DOFs."""
        return 6 + len(self.dofs)

    # ------------------------------------------------------------------ the kinematic tree
    # (read-only views, for solvers that unroll the kinematics: monotrack.solve)
    @property
    def part_indices(self) -> MappingProxyType:
        """``{part name: index}`` in :attr:`part_names` order (read-only)."""
        return MappingProxyType(self._index)

    @property
    def topological_order(self) -> tuple[int, ...]:
        """Part indices, every parent before its children (the root first)."""
        return tuple(self._topo)

    @property
    def parent_indices(self) -> np.ndarray:
        """Each part's parent index, -1 for the root, shape (n_parts,) (a read-only copy)."""
        a = np.array(self._parent_index, dtype=int)
        a.setflags(write=False)
        return a

    @property
    def part_dofs(self) -> tuple[tuple[int, ...], ...]:
        """Per part, the indices of the DOFs of its joint to its parent, in order."""
        return tuple(tuple(int(j) for j in js) for js in self._joint_dofs)

    @property
    def dof_moves(self) -> np.ndarray:
        """``[part, dof]`` True when the DOF moves the part (its own joint's or an
        ancestor's), bool (n_parts, k) (a read-only copy)."""
        a = self._moves.copy()
        a.setflags(write=False)
        return a

    def part_index(self, name: str) -> int:
        try:
            return self._index[name]
        except KeyError:
            raise ValueError(f"unknown part {name!r}; the model has {self.part_names}") from None

    def dof_index(self, name: str) -> int:
        for i, d in enumerate(self.dofs):
            if d.name == name:
                return i
        raise ValueError(f"unknown DOF {name!r}; the model has {self.dof_names}")

    def chain(self, part: str) -> list[str]:
        """Names of the DOFs that move ``part``, root → leaf."""
        return [self.dofs[i].name for i in self._chains[self.part_index(part)]]

    @property
    def dof_limits(self) -> np.ndarray:
        """Limits, shape (k, 2); ±inf where a DOF has none."""
        lim = np.full((len(self.dofs), 2), [-np.inf, np.inf])
        for i, d in enumerate(self.dofs):
            if d.limits is not None:
                lim[i] = d.limits
        return lim

    def widened_limits(self, margin_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) limits, each shape (k,), widened by ``margin_deg`` degrees for a
        rotation and ``margin_deg / 100`` metres for a translation (±inf where none)."""
        lim = self.dof_limits
        margin = np.array([np.radians(margin_deg) if d.type == "rotation" else margin_deg / 100.0
                           for d in self.dofs])
        return lim[:, 0] - margin, lim[:, 1] + margin

    def format_dof(self, i: int, value: float) -> str:
        """A DOF value for a person: degrees for a rotation, millimetres for a translation."""
        if self.dofs[i].type == "rotation":
            return f"{np.degrees(value):.1f} deg"
        return f"{1000 * value:.1f} mm"

    def limit_violations(self, dofs: ArrayLike, margin_deg: float = 0.0) -> list[str]:
        """One message per DOF outside its limits (widened as :meth:`widened_limits`)."""
        q = np.asarray(dofs, float).reshape(-1)
        lo, hi = self.widened_limits(margin_deg)
        return [f"{self.dof_names[i]} = {self.format_dof(i, q[i])} is outside its limits"
                for i in np.flatnonzero((q < lo) | (q > hi))]

    def zero_dofs(self) -> np.ndarray:
        return np.zeros(len(self.dofs))

    def __repr__(self) -> str:
        return (f"ArticulatedModel({self.name!r}, parts={self.part_names}, "
                f"dofs={self.dof_names})")

    # ------------------------------------------------------------------ kinematics
    def check_dofs(self, dofs: ArrayLike | None) -> np.ndarray:
        """A DOF vector as floats, shape (k,) in :attr:`dof_names` order (zeros for None).

        Raises
        ------
        ValueError
            On another shape.
        """
        if dofs is None:
            return np.zeros(len(self.dofs))
        q = np.asarray(dofs, dtype=float).reshape(-1)
        if q.shape != (len(self.dofs),):
            raise ValueError(f"Expected dofs with shape ({len(self.dofs)},) in the order "
                             f"{self.dof_names}, got shape {np.shape(dofs)}")
        return q

    _check_dofs = check_dofs

    def kinematics(self, cam_T_model: gtsam.Pose3 | ArrayLike,
                   dofs: ArrayLike | None = None) -> Kinematics:
        """Forward kinematics of a configuration.

        Parameters
        ----------
        cam_T_model : gtsam.Pose3 or array-like, shape (4, 4)
            Pose of the root part (model frame → camera frame).
        dofs : array-like, shape (k,)
            In ``dof_names`` order; radians / metres.
        """
        T = as_matrix(cam_T_model)
        return self._kinematics(T, self._check_dofs(dofs))

    def kinematics_unchecked(self, T: np.ndarray, q: np.ndarray) -> Kinematics:
        """:meth:`kinematics` without validation, for inner loops: ``T`` a float (4, 4)
        ``cam_T_model`` matrix, ``q`` float (k,) (:meth:`check_dofs`)."""
        return self._kinematics(T, q)

    def _kinematics(self, T: np.ndarray, q: np.ndarray) -> Kinematics:
        n = len(self._parts)
        k = len(self.dofs)
        model_T = np.empty((n, 4, 4))
        axes = np.zeros((k, 3))
        centers = np.zeros((k, 3))
        for i in self._topo:
            par = self._parent_index[i]
            G = np.eye(4) if par < 0 else model_T[par].copy()
            for s in self._joint_dofs[i]:
                d = self.dofs[s]
                axes[s] = G[:3, :3] @ d.axis
                centers[s] = G[:3, :3] @ d.center + G[:3, 3]
                G = G @ d.transform(q[s])
            model_T[i] = G
        cam_T = T @ model_T
        R, t = T[:3, :3], T[:3, 3]
        return Kinematics(cam_T, model_T, T, axes @ R.T, centers @ R.T + t)

    def _resolve_parts(self, part, n: int) -> np.ndarray:
        if isinstance(part, str):
            return np.full(n, self.part_index(part), dtype=int)
        idx = np.asarray(part)
        if idx.ndim == 0:
            return np.full(n, int(idx), dtype=int)
        if idx.shape != (n,):
            raise ValueError(f"Expected one part index per point, shape ({n},), got {idx.shape}")
        return idx.astype(int)

    def transform_points(self, part: str | ArrayLike, points_model: ArrayLike,
                         cam_T_model: gtsam.Pose3 | ArrayLike,
                         dofs: ArrayLike | None = None) -> np.ndarray:
        """Camera-frame positions of model points.

        Parameters
        ----------
        part : str or array-like of int, shape (n,)
            The part of all points, or a part index (``part_names`` order) per point.
        points_model : array-like, shape (n, 3)
            Rest model-frame coordinates, metres.
        cam_T_model : gtsam.Pose3 or array-like, shape (4, 4)
        dofs : array-like, shape (k,)

        Returns
        -------
        points_cam : ndarray, shape (n, 3)
        """
        P = np.asarray(points_model, dtype=float).reshape(-1, 3)
        kin = self.kinematics(cam_T_model, dofs)
        return self.points_cam(kin, self._resolve_parts(part, P.shape[0]), P)

    @staticmethod
    def points_cam(kin: Kinematics, part_idx: np.ndarray, points_model: np.ndarray) -> np.ndarray:
        """Inner-loop form of :meth:`transform_points` (no checks): shape (n, 3)."""
        G = kin.cam_T_parts[part_idx]
        return np.einsum("nij,nj->ni", G[:, :3, :3], points_model) + G[:, :3, 3]

    def transform_points_jacobian(self, part: str | ArrayLike, points_model: ArrayLike,
                                  cam_T_model: gtsam.Pose3 | ArrayLike,
                                  dofs: ArrayLike | None = None
                                  ) -> tuple[np.ndarray, np.ndarray]:
        """Camera-frame points and their Jacobian with respect to (root pose, DOFs).

        Parameters
        ----------
        part, points_model, cam_T_model, dofs
            As in :meth:`transform_points`.

        Returns
        -------
        points_cam : ndarray, shape (n, 3)
        J : ndarray, shape (n, 3, 6 + k)
            Columns 0–5: gtsam.Pose3 local coordinates of cam_T_model (rotation, then
            translation; ``retract`` convention); columns 6…: the DOFs in ``dof_names`` order.
        """
        P = np.asarray(points_model, dtype=float).reshape(-1, 3)
        kin = self.kinematics(cam_T_model, dofs)
        return self.points_cam_jacobian(kin, self._resolve_parts(part, P.shape[0]), P)

    def points_cam_jacobian(self, kin: Kinematics, part_idx: np.ndarray,
                            points_model: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Inner-loop form of :meth:`transform_points_jacobian` (no checks)."""
        n = points_model.shape[0]
        k = len(self.dofs)
        Gm = kin.model_T_parts[part_idx]
        p_model = np.einsum("nij,nj->ni", Gm[:, :3, :3], points_model) + Gm[:, :3, 3]
        R = kin.cam_T_model[:3, :3]
        t = kin.cam_T_model[:3, 3]
        P_c = p_model @ R.T + t
        J = np.zeros((n, 3, 6 + k))
        # d/domega of R (Exp(omega) p) = -R [p]x
        J[:, :, 0:3] = -np.einsum("ij,njk->nik", R, skew(p_model))
        J[:, :, 3:6] = R
        if k:
            moves = self._moves[part_idx]  # (n, k)
            rot = self._is_rotation
            cols = np.empty((n, 3, k))
            # rotation columns: axis x (P - C)
            diff = P_c[:, None, :] - kin.centers_cam[None, :, :]  # (n, k, 3)
            cr = np.cross(np.broadcast_to(kin.axes_cam, diff.shape), diff)  # (n, k, 3)
            tr = np.broadcast_to(kin.axes_cam, diff.shape)
            colv = np.where(rot[None, :, None], cr, tr) * moves[:, :, None]
            cols[:] = colv.transpose(0, 2, 1)
            J[:, :, 6:] = cols
        return P_c, J
