"""Joint angles in the Grood & Suntay (1983) joint coordinate system (ISB convention).

Grood E.S., Suntay W.J. (1983) A joint coordinate system for the clinical description of
three-dimensional motions: application to the knee. J Biomech Eng 105:136-144.

Segment (anatomical) frames: the rest model frame carried by each part, i.e. the rotation of
``kin.cam_T_parts[i]``. The leg model's frame is x anterior, y to the subject's left, z up
(proximal) for both segments at rest, so the thigh's medio-lateral axis is y and the shank's
long axis is z (docs/method.md, docs/models.md). A left-leg model must use the same global
convention (x anterior, y left, z up): the signs below then mirror by ``side``.

With ``R = R_prox^T R_dist`` (the distal frame in the proximal frame), the joint coordinate
system is the Cardan sequence ``R = R_y(α) · R_x(β) · R_z(γ)``:

* e1 = y of the proximal segment (femur, medio-lateral): flexion-extension α;
* e3 = z of the distal segment (tibia, long axis): axial rotation γ;
* e2 = the floating axis, perpendicular to e1 and e3 (``Ry(α)·x``): ab/adduction β.

Clinical signs (positive values):

=====================  ===========================  ===========================
angle                  right side                   left side
=====================  ===========================  ===========================
flexion                +α (distal end moves back)   +α
adduction (varus)      +β (distal end moves left,   −β (distal end moves right,
                       i.e. medially)               i.e. medially)
internal rotation      +γ (anterior turns left,     −γ (anterior turns right,
                       i.e. medially)               i.e. medially)
=====================  ===========================  ===========================

For the leg model, a pure ``knee_flexion`` / ``knee_varus_valgus`` / ``knee_internal_rotation``
motion of a right leg gives exactly that DOF as flexion / adduction / internal rotation. For a
combined motion the G&S angles differ from the DOFs, because the model's chain applies them in
the order flexion, internal rotation, varus (Y-Z-X) while G&S is Y-X-Z.
"""

from __future__ import annotations

import numpy as np

from monotrack.errors import InputError

__all__ = ["ANGLE_NAMES", "grood_suntay_angles", "joint_angles"]

#: Column order of the returned angles.
ANGLE_NAMES = ("flexion", "adduction", "internal_rotation")


def _check_side(side: str) -> float:
    if side not in ("right", "left"):
        raise InputError(f"expected 'right' or 'left', got {side!r}", None, "side")
    return 1.0 if side == "right" else -1.0


def grood_suntay_angles(R_proximal: np.ndarray, R_distal: np.ndarray,
                        side: str = "right") -> np.ndarray:
    """Flexion, adduction (varus) and internal rotation from two segment frames.

    Parameters
    ----------
    R_proximal, R_distal : array-like, shape (n, 3, 3) or (3, 3)
        Rotations of the segments' anatomical frames (columns x anterior, y left, z up) into a
        common frame.
    side : {"right", "left"}

    Returns
    -------
    angles : ndarray, shape (n, 3) or (3,)
        Radians, columns :data:`ANGLE_NAMES`. Adduction lies in [-pi/2, pi/2].
    """
    sign = _check_side(side)
    Rp = np.asarray(R_proximal, dtype=float)
    Rd = np.asarray(R_distal, dtype=float)
    single = Rp.ndim == 2
    Rp = Rp.reshape(-1, 3, 3)
    Rd = Rd.reshape(-1, 3, 3)
    R = np.einsum("nji,njk->nik", Rp, Rd)
    # R = Ry(a) Rx(b) Rz(c): R[1, 2] = -sin b, R[0, 2] / R[2, 2] = tan a, R[1, 0] / R[1, 1] = tan c
    alpha = np.arctan2(R[:, 0, 2], R[:, 2, 2])
    beta = np.arcsin(np.clip(-R[:, 1, 2], -1.0, 1.0))
    gamma = np.arctan2(R[:, 1, 0], R[:, 1, 1])
    out = np.column_stack([alpha, sign * beta, sign * gamma])
    return out[0] if single else out


def joint_angles(model, cam_T_model: np.ndarray, dofs: np.ndarray, *, side: str = "right",
                 proximal: str = "thigh", distal: str = "shank") -> np.ndarray:
    """Grood & Suntay angles of the joint between two parts, at every frame.

    Parameters
    ----------
    model : ArticulatedModel
    cam_T_model : ndarray, shape (n, 4, 4)
    dofs : ndarray, shape (n, k)
    side : {"right", "left"}
    proximal, distal : str
        Part names (default the knee: thigh, shank).

    Returns
    -------
    angles : ndarray, shape (n, 3)
        Radians: flexion, adduction (varus), internal rotation. NaN rows for lost frames.
    """
    _check_side(side)
    ip, idist = model.part_index(proximal), model.part_index(distal)
    T = np.asarray(cam_T_model, dtype=float)
    q = np.asarray(dofs, dtype=float)
    n = len(T)
    Rp = np.full((n, 3, 3), np.nan)
    Rd = np.full((n, 3, 3), np.nan)
    for i in range(n):
        if not (np.all(np.isfinite(T[i])) and np.all(np.isfinite(q[i]))):
            continue
        kin = model.kinematics(T[i], q[i])
        Rp[i] = kin.cam_T_parts[ip, :3, :3]
        Rd[i] = kin.cam_T_parts[idist, :3, :3]
    ok = np.all(np.isfinite(Rp.reshape(n, -1)), axis=1)
    out = np.full((n, 3), np.nan)
    if ok.any():
        out[ok] = grood_suntay_angles(Rp[ok], Rd[ok], side)
    return out
