"""Factors of a camera of a rig: any frame factor evaluated at ``cam_T_world · world_T_model``.

With the body's root pose as the variable ``X = world_T_model`` and a fixed ``cam_T_world`` per
camera, the pose a camera sees is ``cam_T_model = cam_T_world · world_T_model``. GTSAM
perturbs a Pose3 on the right, ``world_T_model · Exp(xi)``, so the composed pose moves by the
same ``Exp(xi)`` on the right: ``cam_T_world · world_T_model · Exp(xi) = cam_T_model ·
Exp(xi)``. A factor's Jacobian with respect to ``xi`` is therefore the same as the monocular
factor's with respect to its own ``cam_T_model`` (``tests/test_rig.py`` checks it against
central differences on the manifold); only the value read from the graph changes. That is all
:class:`InCamera` does.
"""

from __future__ import annotations

from typing import Callable

import gtsam

__all__ = ["InCamera"]


class InCamera:
    """Wrap a CustomFactor callback written for ``cam_T_model`` so that it reads ``world_T_model``.

    Parameters
    ----------
    error : callable
        ``error(this, values, jacobians) -> ndarray``, a ``gtsam.CustomFactor`` callback that
        reads its root pose (a gtsam.Pose3, camera frame) at ``pose_key`` and its other keys
        as vectors.
    cam_T_world : gtsam.Pose3
        The camera's fixed extrinsics (world to camera, metres).
    pose_key : int
        Key of the root pose, now ``world_T_model``.

    Notes
    -----
    The callback sees a small ``gtsam.Values`` holding only the factor's keys, the pose
    replaced by ``cam_T_world · world_T_model``; its Jacobians are passed through unchanged
    (right perturbation: see the module docstring).
    """

    def __init__(self, error: Callable, cam_T_world: gtsam.Pose3, pose_key: int):
        self.error = error
        self.cam_T_world = cam_T_world
        self.pose_key = pose_key

    def __call__(self, this: gtsam.CustomFactor, values: gtsam.Values,
                 jacobians: list | None):
        local = gtsam.Values()
        for key in this.keys():
            if key == self.pose_key:
                local.insert(key, self.cam_T_world.compose(values.atPose3(key)))
            else:
                local.insert(key, values.atVector(key))
        return self.error(this, local, jacobians)
