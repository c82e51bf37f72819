"""First pose from a person detector's keypoints: no clicks, depth from the segment lengths.

A detector gives the hip, knee and ankle in the image; the model (scaled to the subject,
:func:`monotrack.model.scale_leg`) gives the thigh and shank lengths. A segment of length L seen
``l`` pixels long is at most ``f L / l`` from the camera (foreshortening only shortens it);
the least foreshortened of the person's leg segments (both legs: the other one has the same
lengths) bounds the depth most tightly, and the start puts the hip there. Several rotations of
the leg about its own axis are then fitted to the keypoints (robust reprojection factors, the
knee's internal rotation and varus-valgus held near zero, the hip's depth held near the bound
with a 15 % standard deviation) and the best kept. The result is checked: its keypoint RMS,
its DOFs against their limits, and, with a person mask, the fraction of the rendered leg on it
(:class:`KeypointInit`); the caller refuses or warns, never writes silently.

What this cannot know: a single image of three points leaves the leg's depth to the length
prior and a front/back mirror ambiguity of each segment's tilt. A detector that estimates its
keypoints in 3D (MediaPipe's world landmarks) gives the tilts (:class:`monotrack.solve.SegmentTilt`,
with the tracker's ``keypoint_tilt_sigma``), which decide the mirror and, with the lengths, the
depth; without them the limbs of the first frame and the tracking that follows settle what
they can, and the rest shows in the covariances.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from monotrack.camera import Camera
from monotrack.errors import InputError
from monotrack.model import ArticulatedModel
from monotrack.render import render
from monotrack.solve import dof_prior_factors
from monotrack.solve.motion import Q, X

__all__ = ["KeypointInit", "init_from_keypoints"]

_SEGMENTS = (("hip", "knee", "thigh"), ("knee", "ankle", "shank"))


@dataclass
class KeypointInit:
    """A first pose fitted to keypoints, and what to think of it.

    Attributes
    ----------
    cam_T_model : gtsam.Pose3
    dofs : ndarray, shape (k,)
    rms_px : float
        RMS reprojection error of the keypoints used, pixels.
    depth_bound_m : float
        The depth bound from the segment lengths the start used (hip depth), metres.
    mask_inside : float or None
        Fraction of the rendered leg on the person mask (None without a mask).
    problems : list of str
        Why the pose should not be trusted (empty when it passed every check).
    """

    cam_T_model: gtsam.Pose3
    dofs: np.ndarray
    rms_px: float
    depth_bound_m: float
    mask_inside: float | None
    problems: list[str] = field(default_factory=list)


def _depth_bound(model: ArticulatedModel, camera: Camera, detection,
                 min_confidence: float) -> float:
    """``min L / l`` over the detected leg segments of both sides (l in normalised units)."""
    from monotrack.model import leg_lengths

    L = leg_lengths(model)
    names = list(detection.names)
    bounds = []
    for s in ("left", "right"):          # the other leg has the same lengths
        for a, b, seg in _SEGMENTS:
            na, nb = f"{s}_{a}", f"{s}_{b}"
            if na not in names or nb not in names:
                continue
            ia, ib = names.index(na), names.index(nb)
            if min(detection.confidence[ia], detection.confidence[ib]) < min_confidence:
                continue
            ray = camera.normalized_from_pixels(np.array([detection.pixels[ia],
                                                          detection.pixels[ib]]))
            l_norm = float(np.linalg.norm(ray[1] - ray[0]))  # normalised image length
            if l_norm > 1e-6:
                bounds.append(L[seg] / l_norm)
    if not bounds:
        raise InputError("the detection has no confident hip-knee or knee-ankle pair: cannot "
                         "bound the leg's depth", None, "detection")
    return float(min(bounds))


def init_from_keypoints(model: ArticulatedModel, camera: Camera, detection, *,
                        side: str = "right", n_rotations: int = 12,
                        max_rms_rel: float = 0.03, config=None) -> KeypointInit:
    """Fit the model's first pose to a detection's keypoints (no clicks).

    Parameters
    ----------
    model : ArticulatedModel
        A leg with ``hip_center``, ``knee_center``, ``ankle_center`` landmarks, scaled to the
        subject (the depth follows its lengths).
    camera : Camera
    detection : monotrack.detect.PersonDetection
    side : {"right", "left"}
    n_rotations : int
        Starts: rotations of the leg about its hip-knee axis.
    max_rms_rel : float
        A keypoint RMS above this fraction of the person's size is reported as a problem.
    config : monotrack.track.TrackerConfig, optional
        The keypoint settings (confidence threshold, sigmas, segment tilts from the
        detector's 3D keypoints) are the tracker's: the default config, or this one (its
        ``side`` is replaced by ``side``).

    Returns
    -------
    KeypointInit
    """
    from monotrack.track._modalities import KeypointModality, KeypointSettings, \
        default_keypoint_map
    from monotrack.track._tracker import TrackerConfig

    if detection is None:
        raise InputError("no person detected on this frame", None, "detection")
    from dataclasses import replace

    c = (TrackerConfig(side=side) if config is None else replace(config, side=side)).validate()
    kmod = KeypointModality(model, camera, default_keypoint_map(model, side),
                            KeypointSettings.from_config(c, loss="huber", min_keypoints=3))
    kp = kmod.matches(detection)
    names = {m.name for m in kp}
    if not {"hip_center", "knee_center", "ankle_center"} <= names:
        raise InputError(f"the detection lacks a confident {side} hip, knee and ankle", None,
                         "detection")
    z_bound = _depth_bound(model, camera, detection, c.keypoint_min_confidence)
    px = {m.name: m.pixel for m in kp}
    rays = {n: np.append(camera.normalized_from_pixels(px[n][None])[0], 1.0)
            for n in ("hip_center", "knee_center")}
    hip = rays["hip_center"] * z_bound
    knee_dir = rays["knee_center"] * z_bound - hip
    knee_dir /= np.linalg.norm(knee_dir)
    lm = model.landmarks
    down_model = np.asarray(lm["knee_center"].point) - np.asarray(lm["hip_center"].point)
    down_model /= np.linalg.norm(down_model)
    k = model.n_dofs
    q0 = np.zeros(k)
    if "knee_flexion" in model.dof_names:
        q0[model.dof_index("knee_flexion")] = 0.5
    graph = gtsam.NonlinearFactorGraph()
    for f in kmod.factors(kp, X(0), Q(0)):
        graph.push_back(f)
    priors = {n: "limits" for n, lim in zip(model.dof_names, model.dof_limits)
              if np.all(np.isfinite(lim))}
    for n in ("knee_internal_rotation", "knee_varus_valgus"):
        if n in model.dof_names:
            priors[n] = (0.0, np.radians(5.0))
    for f in dof_prior_factors(model, Q(0), priors):
        graph.push_back(f)
    hip_model = np.asarray(lm["hip_center"].point, float)

    class _Depth:
        def __call__(self, this, values, jacobians):
            pose = values.atPose3(X(0))
            P, J = model.transform_points_jacobian(lm["hip_center"].part, hip_model[None], pose,
                                                   values.atVector(Q(0)) if k else None)
            s = 0.15 * z_bound
            if jacobians is not None:
                jacobians[0] = J[0, 2:3, :6] / s
                if k:
                    jacobians[1] = J[0, 2:3, 6:] / s
            return np.array([(P[0, 2] - z_bound) / s])

    graph.push_back(gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(1),
                                       [X(0)] + ([Q(0)] if k else []), _Depth()))
    # the rotation taking the model's hip->knee direction onto the image's, then turned about it
    v = np.cross(down_model, knee_dir)
    s_ang = np.linalg.norm(v)
    c_ang = float(down_model @ knee_dir)
    R_align = (gtsam.Rot3.Expmap(v / s_ang * np.arctan2(s_ang, c_ang)) if s_ang > 1e-9
               else gtsam.Rot3())
    best = None
    for i in range(int(n_rotations)):
        R = gtsam.Rot3.Expmap(knee_dir * (2 * np.pi * i / n_rotations)).compose(R_align)
        t = hip - R.matrix() @ hip_model
        values = gtsam.Values()
        values.insert(X(0), gtsam.Pose3(R, t))
        if k:
            values.insert(Q(0), q0)
        try:
            res = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()
        except RuntimeError:
            continue
        err = graph.error(res)
        if best is None or err < best[0]:
            best = (err, res)
    if best is None:
        raise InputError("no start converged on the keypoints", None, "detection")
    res = best[1]
    pose = res.atPose3(X(0))
    q = res.atVector(Q(0)) if k else np.zeros(0)
    r = kmod.normalized_errors(kp, pose, q) * np.array([m.sigma_px for m in kp])
    rms = float(np.sqrt(np.mean(r ** 2)))
    problems = []
    size = kmod.person_size_px(detection)
    if not rms <= max_rms_rel * size:
        problems.append(f"the keypoints fit at {rms:.1f} px RMS (more than "
                        f"{100 * max_rms_rel:.0f} % of the person's {size:.0f} px)")
    problems += model.limit_violations(q)
    inside = None
    mask = getattr(detection, "mask", None)
    if mask is not None:
        from monotrack.track._modalities import SilhouetteModality

        rendering = render(model, camera, pose, q)
        inside = SilhouetteModality(c.mask_band_px, c.min_mask_inside).inside_fraction(
            rendering.mask, mask)
        if inside < c.min_mask_inside:
            problems.append(f"only {100 * inside:.0f} % of the leg lies on the person mask")
    return KeypointInit(pose, q, rms, z_bound, inside, problems)
