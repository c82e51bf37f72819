"""The tracker: points and limbs matched frame to frame, localised on the factor graph.

One frame k (docs/method.md §3, §6, §7):

1. **Predict** ``(X_k, Q_k)`` with the constant-velocity model (:class:`SequenceEstimator`).
2. **Points**: every tracked surface point (a model point, its reference patch, the pose of the
   frame it was taken in) is projected at the prediction; its reference patch is warped by the
   predicted local affine map (rotation, scale, foreshortening: :func:`local_affine`) and found
   by ZNCC in a window around the projection (:func:`match_points`). Visibility comes from the
   Z-buffer of the previous estimate plus a facing test at the prediction.
3. **Limbs**: occluding-contour edges of the meshes at the prediction (front/back face pairs,
   :func:`limb_edges`), hidden ones removed with the Z-buffer, merged into ~30 px segments;
   each is registered on the dark/white step by sampled perpendicular profiles and a RANSAC line
   fit (:func:`register_limb`).
4. **Gate**: a robust (Cauchy IRLS) localisation from the prediction weighs every match; matches
   it down-weights below :attr:`TrackerConfig.inlier_weight` are dropped.
5. **Update**: the inlier matches become one interpretation-plane factor on ``X(k), Q(k)``
   (:func:`frame_factors`); the estimator adds the motion factor and solves.
6. **Upkeep**: the scene is rendered at the estimate (Z-buffer, surface points); the LIFO point
   list (:class:`PointList`) pops the points whose turn has come and replaces each by a textured
   pixel drawn at random near it, back-projected onto the model through the rendering.

Frame 0 is first registered on its limbs alone, starting from the operator's pose (init.json),
before any point is taken: a point's model coordinates come from back-projection at the current
estimate, so an error there would be frozen into the points.
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable, Iterable
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field

import cv2
import gtsam
import numpy as np
from numpy.typing import ArrayLike

from monotrack.camera import Camera
from monotrack.errors import InputError
from monotrack.features import (
    PointList,
    extract_patches,
    local_affine,
    match_points,
    select_texture_points,
    texture_quality_level,
)
from monotrack.model import ArticulatedModel
from monotrack.render import render
from monotrack.solve import (
    EdgeMatch,
    PointMatch,
    dof_limit_factors,
    frame_factors,
    localize,
)
from monotrack.solve._localize import _prior_factor
from monotrack.solve.motion import Q, X
from monotrack.track._estimator import (
    FrameState,
    SequenceEstimator,
    _gaussian_prior_factor,
)
from monotrack.track._modalities import (
    KeypointModality,
    KeypointSettings,
    LimbModality,
    SilhouetteModality,
    default_keypoint_map,
)
from monotrack.track._viewwatch import ViewWatch

__all__ = ["FrameResult", "Tracker", "TrackerConfig", "TrackedSurfacePoint"]

#: A limb's squared residual in :meth:`Tracker._limb_fit` is truncated at this many sigmas
#: (and a limb not found costs as much): the usual gate of an outlier.
_FIT_TRUNCATION = 3.0
#: A re-initialisation keeps another start than its first only if that start's limbs fit better
#: by at least this (mean squared residual per limb looked for, in the limbs' sigmas). Measured
#: on the synthetic sequences: a start that settled in the wrong depth minimum costs 2.4-4.6,
#: the right minimum 0.05-1.6, and starts within the right one differ by up to 0.9.
_FIT_MARGIN = 1.0


@dataclass
class TrackerConfig:
    """Settings of :class:`Tracker` (defaults are the ones every README figure uses).

    Attributes
    ----------
    n_points : int
        Tracked texture points.
    patch_half : int
        Reference patch half size n (patch (2n+1)², pixels).
    min_patch_half : int
        On thin parts the patch shrinks to stay inside the body, down to this half size.
    search_half : int
        ZNCC search half size t around the predicted projection, pixels.
    min_score : float
        Lowest accepted ZNCC peak.
    lifetime : int
        LIFO renewal: every point is replaced after this many frames (the paper's n = 10).
    min_point_distance : float
        Spread of the points, pixels.
    renew_radius : float
        New points are drawn within this distance of the point they replace, pixels.
    point_margin_px : int
        Points are taken at least this far inside the body's silhouette, pixels (their patches
        may overlap the background: its edge moves with the body too).
    texture_reference_inset : int
        Texture candidates (Shi-Tomasi) must reach 5 % of the strongest corner response in
        the body's mask (OpenCV's rule); when that leaves fewer than ``2 n_points``, 5 % of the
        strongest found at least this many pixels inside it instead (0: never). Nearer its
        border the 5x5 structure tensor reaches the outline: a silhouette corner set the
        threshold for the whole body and left denim with a few dozen candidates
        (docs/tracker.md, "Clothing"). 4: the window's reach (3) plus one pixel.
    texture_reference_rank : int
        With ``texture_reference_inset``: the reference is the strongest response that this
        many corners (``min_point_distance`` apart) inside reach, not the single strongest: a
        shoe outline a few pixels inside the rendered mask, or a pedal seen through it, set the
        threshold on jeans (5 candidates instead of ~580) and the point list ran down to 6
        points while the knee slid 44 deg off (docs/tracker.md, "Clothing"). 1: the strongest.
    texture_noise_floor : float
        With ``texture_reference_inset``: the lowered threshold never goes below the corner
        response that this much i.i.d. image noise reaches at 1 % of pixels, grey levels
        (:func:`monotrack.features.noise_response`; 0: no floor). On the real walker's bare
        skin the 20th corner was 10-100 times under one grey level's, and candidates there
        cost 8-29 deg of knee RMS on two seeds of four (docs/tracker.md, "Clothing").
    limb_segment_px : float
        Length of the merged limb segments, pixels.
    limb_min_px : float
        Shorter merged limb segments are not used, pixels.
    limb_max_deviation_px : float
        A merged limb segment stays within this distance of the mesh's contour polyline,
        pixels (the chord of a convex outline lies inside it: 1 px biased the limbs by a third
        of a pixel, docs/tracker.md).
    limb_outline_correction : bool
        Fit each limb's image line to the registered edge positions moved back by the predicted
        outline's offsets from its chord (:meth:`LimbSegments.outline_offsets`), so that the line
        estimates the chord the solver constrains. Without it the line lies on the curved
        outline's least-squares line, outside the chord by 0.04 px (thigh) to 0.09 px (shank)
        at the true pose (median; with it, <= 0.02 px), which makes the parts look nearer: the
        smoother's depth error is 2.2-3.1 mm without and 0.6-1.3 mm with it. Off by default:
        the offsets are taken at the prediction, and with them the rotations about the
        segments' axes, which the limbs barely see, drift further on most seeds
        (docs/tracker.md, "Limb outline correction").
    limb_search_half : float
        Step-edge search either side of a predicted limb, pixels.
    pedal_contact_radius_m : float
        A part with a ``pedal_spindle`` landmark (a lower body's foot) has no limbs within
        this distance of the spindle's axis, metres (0: all its limbs): the sole rests on a
        pedal there, whose dark body is the step the sole's limbs would register on
        (:func:`monotrack.track._modalities.pedal_contact_vertices`). 0.06: a road pedal's
        body reaches ~4.5 cm either side of its spindle along the foot, the sole is 2 cm
        above the spindle, plus a step template's reach (4 px, ~1 cm at 400 px/m).
    end_min_matches : int
        With :attr:`hold_unseen_ends`, an *end part* (a measured part with DOFs of its own
        that move no other measured part and are not required: a lower body's near foot) is
        *seen* in a frame only if at least this many of its points and limbs are inliers ...
    end_min_match_fraction : float
        ... and at least this fraction of those looked for (most of its outline shows).
    hold_unseen_ends : bool
        An end part a frame does not see has its matches dropped and its DOFs held at their
        last value (2 deg), reported as not measured (:meth:`Tracker._reported`); the first
        frame's registration decides it once, at its first pass, and leaves the part out of
        every pass (its DOFs at the operator's prior). At the top of the stroke the near foot,
        in front of the far leg and the rear tyre, keeps one or two of its 4-9 limbs, often on
        the tyre's edge: on tights seed 2 (240 frames) the ankle swung 10-36 deg off with a
        reported sigma of 1-4 deg; held, its RMSE is 1.6 deg instead of 4.2 (jeans seed 1:
        the foot on one limb at the first frame went 11 deg off and left the root 14 deg off;
        held, 1.6 deg). Requiring 2 inliers instead of 1 held the foot on 17 of 40 frames at
        320x240 and, through the prediction's knee-ankle correlation, pulled the near knee to
        1.07 deg RMSE (jeans seed 0; 0.87 with 1) (docs/tracker.md, "A lower body on a
        bicycle").
    limb_samples : int
        Perpendicular profiles per limb segment.
    sigma_px : float
        Standard deviation of a matched point or limb line, pixels.
    accel_sigma : tuple of float
        White-noise acceleration of (root rotation rad, root translation m, DOFs rad) in
        units per s^1.5: the constant-velocity model's process noise.
    robust : str or None
        Robust loss of the gating localisation.
    inlier_weight : float
        Matches whose final IRLS weight falls below this are dropped.
    init_iterations : int
        Limb registration passes on the first frame.
    init_sigma : tuple of float
        How well the operator's pose (init.json) is known: standard deviations of the root
        rotation (degrees, each axis), root translation (metres, each axis) and the DOFs
        (degrees). The first frame combines this prior with its limbs.
    init_velocity_sigma : tuple of float
        Prior standard deviations of the first frame's velocity: root rotation rate (rad/s),
        translation rate (m/s), DOF rates (rad/s); the velocity starts at zero.
    start_search_half : int
        ZNCC search half size on the frame after the first, while the velocity is unknown.
    min_observations : int
        Fewer inlier matches than this and the frame is not measured (status ``predicted``).
    min_inlier_fraction : float
        A frame is measured only if at least this fraction of its matches survive the gating,
    min_match_fraction : float
        ... if its inlier matches are at least this fraction of the points and limbs it
        looked for (an occluded body finds few),
    max_rms_px : float
        ... and if their RMS image residual at the gated pose is at most this, pixels.
    lost_after : int
        Consecutive frames without a measurement after which the status is ``lost``.
    reinit_after : int
        After this many unmeasured frames the tracker re-registers on the limbs near the last
        good pose (the first-frame procedure with :attr:`reinit_sigma`) and takes new points.
    reinit_sigma : tuple of float
        Prior standard deviations of a re-initialisation around the last good pose (degrees,
        metres, degrees): what the limbs see well (position, in-plane angle, flexion) follows
        them whatever the prior; what they barely see (rotations about the long axes) stays
        near its last good value instead of swinging.
    reinit_search_factor : float
        The limb search of a re-initialisation is this many times the usual one (the body
        moved while it was not measured).
    reinit_keeps_uncertainty : bool
        A re-initialisation from keypoints starts with the prediction's position uncertainty
        (at least ``reinit_sigma``'s) instead of ``reinit_sigma`` alone (2 cm): honest, since
        the keypoints re-place the leg in the image but not its depth. Off by default for
        now: measured, it takes the Sports2D walker from 46 % to 14 % of frames ``tracked``
        and the Pose2Sim fault recoveries from 1-2 to 11-25 frames, i.e. most frames tracked
        after a re-initialisation owe that status to the 2 cm prior (docs/tracker.md, "Known
        optimism").
    reinit_rotation_sigma : float
        The keypoint anchor of a re-initialisation (the last good pose moved onto the detected
        keypoints) holds the root's rotation to the last good one within that state's
        covariance plus this, degrees (each axis); its position and DOFs are as uncertain as
        the prediction makes them (the DOFs' limits bound them). The keypoints set the
        rotations they see (a thigh's image direction, to about a degree) whatever this is;
        the ones they do not see (the root's tilt towards the camera, its rotation about its
        long axis) stay near their last good values. Before, the prediction's rotation
        covariance was used (plus 30 deg): a constant-velocity model's, hundreds of degrees
        after a second unseen, which let those rotations drift 10-15 deg, and the limbs then
        settled 120 mm too near (docs/tracker.md, "Re-initialisation").
    reinit_tilt : float
        A re-initialisation also registers from its start tilted by plus and minus this about
        the root's out-of-plane axis (perpendicular to its long axis and to the line of sight),
        degrees, and keeps another start's result only if its limbs fit clearly better
        (:meth:`Tracker._limb_fit`); two results far apart that fit alike make the frame
        unmeasured. From a start tilted the wrong way the limbs settle in a second minimum, the
        leg tilted ~15 deg and 100-140 mm too near. 0: one start.
    side : {"right", "left"}
        Which leg of a detected person the model is (picks the detector's keypoints).
    keypoint_sigma_rel : float
        Standard deviation of a fully confident keypoint as a fraction of the person's size in
        the image (the diagonal of the detected keypoints' box); divided by the confidence.
        0.5 %: MediaPipe's right hip, knee and ankle triangulated from two calibrated views of
        the Pose2Sim demo reproject within 3-3.5 px median (5 px RMS) of its detections, on a
        person about 1500 px tall (docs/real_clips.md).
    keypoint_min_sigma_px : float
        ... and at least this, pixels.
    keypoint_min_confidence : float
        Keypoints less confident than this are not used.
    keypoint_loss : {"huber", "cauchy", "tukey"}
        Robust loss of each keypoint (Huber keeps pulling from far: a re-found leg is followed).
    keypoint_agree_sigmas : float
        A frame is ``tracked`` only if every used keypoint lies within this many of its
        standard deviations of the projected landmark.
    min_keypoints : int
        Fewer confident keypoints than this and the detection is not used.
    keypoint_tilts : bool
        When the detector also estimates the keypoints in 3D (MediaPipe's world landmarks),
        each leg segment's tilt towards or away from the camera becomes a factor
        (:class:`monotrack.solve.SegmentTilt`): what one view cannot see — a segment and its
        front/back mirror twin project alike — and, with the segment lengths, the depth.
    keypoint_tilt_sigma : float
        Its standard deviation (the sine of the segment's angle out of the image plane).
        MediaPipe against two calibrated views of the Pose2Sim demo: RMS 0.23 thigh, 0.19
        shank (``benchmarks/tilt_noise.py``). On the Sports2D walker (a side view) 0.25 and 0.4 over-trusted it (the knee
        hyperextended, 20 % of frames tracked), 0.6 did not and was better than no tilts on
        both clips: 0.6 (docs/tracker.md, "Real video").
    limb_polarity : {"auto", "dark-body", "any"}
        Edge polarity of the limbs: ``dark-body`` (dark tights on a light background, the
        paper's setting), ``any``, or ``auto`` (``any`` when a person mask is given).
    mask_band_px : float
        With a person mask, limb edges count only within this distance of its boundary, pixels.
    limb_source : {"auto", "image", "mask"}
        Where the limbs are registered: on the image's steps (the paper), on the person mask's
        boundary (a learned segmentation sees skin on skin-coloured clutter, where the image
        has no step; its boundary is a clean step at the mask's resolution), or ``auto``:
        on the image, and on the mask for the limbs the image does not show (with a mask).
        The limbs give the depth: their width in the image against the model's girth, so the
        mask's limbs help only where the mask's outline is the modelled leg's (tights); with
        shorts or a leg merged with the body they pull the model too near. Default ``image``:
        ``auto`` and ``mask`` measured worse on both real clips (docs/tracker.md, "Real
        video").
    mask_sigma_px : float
        Standard deviation of a limb registered on the person mask, pixels (the mask's
        boundary is coarser than an image step: MediaPipe's is computed at 256 x 256).
    min_mask_inside : float
        With a person mask, a frame is ``tracked`` only if this fraction of the rendered model
        lies on the mask.
    dof_limit_margin_deg : float
        A frame is ``tracked`` only if every DOF is within its limits widened by this, degrees
        (metres / 100 for translations).
    max_innovation : float
        A frame is ``tracked`` only if its estimate lies within this Mahalanobis distance of the
        prediction (pose and DOFs, under the prediction's covariance): a pose jump the motion
        model does not allow is not believed.
    max_position_sigma_m : float
        ... and if its root position is known to this standard deviation (each axis), metres:
        the information, not only the residual, decides (three keypoints alone fix no depth).
    max_dof_sigma_deg : float
        ... and the DOFs of :attr:`required_dofs` to this standard deviation, degrees
        (metres / 100).
    required_dofs : tuple of str
        The DOFs a frame must measure to be ``tracked`` (default the knee's flexion: what three
        keypoints see; its internal rotation and varus-valgus are weakly observed from one
        view and only reported); a lower body's default is the near leg's knee flexion
        (``knee_flexion_r`` or ``_l``, chosen at the first frame). A model without any of them
        requires all its DOFs.
    measured_parts : "auto", "all" or tuple of str
        The parts whose texture points and limbs are matched. ``"auto"``: every part, except
        for a lower body (parts suffixed ``_r`` / ``_l``), the pelvis and the leg nearer the
        camera at the first frame: the far leg, behind the near one and the bicycle, is an
        occluder in the Z-buffer, its DOFs held at their last value inside their limits and
        reported as not measured (docs/tracker.md, "A lower body").
    watch_view : bool
        Tell a knocked camera from a moving body (:class:`monotrack.track._viewwatch.ViewWatch`,
        with a detector's keypoints): a frame where every keypoint's apparent acceleration is
        beyond :attr:`view_jump_accel` (plus :attr:`view_jump_sigmas` of noise) displaced the
        view; until it returns, or for :attr:`view_jump_persist_s`, no frame is a measurement
        (status ``predicted`` / ``lost``, the reason in the log). The same test runs on the
        parts' origins at each frame's own measurement (points and limbs), which sees knocks
        of a few pixels, with or without a detector, and (without keypoints) on the wider
        probe of a frame that measured nothing (:attr:`view_probe_px`; docs/tracker.md, "A
        knocked camera").
    view_jump_accel : float
        The largest apparent acceleration of the least-accelerating keypoint a body makes,
        m/s² (at the body's depth): 30, about 3 g — the hip, whose acceleration is the
        pelvis's, stays below that even in running; a 20 px knock at 2 m and 60 fps is ~300.
    view_jump_sigmas : float
        ... plus this many sigmas of the detector's frame-to-frame jitter (estimated from the
        keypoints' own recent second differences; until there are enough, the keypoints'
        sigmas), propagated through the second difference.
    view_jump_persist_s : float
        A view displaced for this long (seconds) is a camera that moved for good: the tracker
        re-acquires in it (its poses are then in the moved camera's frame).
    view_probe_px : float
        Without keypoints, a frame whose searches measure nothing is searched again, this many
        pixels each way around the prediction (points and limbs), for the view watch of the
        parts alone: a knocked camera moves the body out of the usual 8 px windows at the
        frame it happens. The probe's pose is never a measurement; it counts only when every
        part jumped by one image vector beyond a body's bound (or the view is displaced),
        and only when a step of this size could be seen over the frames since the parts were
        last measured. 0: no probe (docs/tracker.md, "A knocked camera").
    skip_repeated_frames : bool
        A frame whose pixels equal the previous frame's (a frozen camera, a duplicated frame
        of a variable-frame-rate video) measures nothing: it is ``predicted`` (the body moved,
        the image did not), never ``tracked`` at the previous pose.
    seed : int
        Seed of every random choice (point draws, RANSAC).
    """

    n_points: int = 60
    patch_half: int = 7
    min_patch_half: int = 3
    search_half: int = 8
    min_score: float = 0.8
    lifetime: int = 10
    min_point_distance: float = 10.0
    renew_radius: float = 20.0
    point_margin_px: int = 3
    texture_reference_inset: int = 4
    texture_reference_rank: int = 20
    texture_noise_floor: float = 1.0
    limb_segment_px: float = 30.0
    limb_min_px: float = 10.0
    limb_max_deviation_px: float = 0.25
    limb_outline_correction: bool = False
    limb_search_half: float = 8.0
    pedal_contact_radius_m: float = 0.06
    end_min_matches: int = 1
    end_min_match_fraction: float = 0.5
    hold_unseen_ends: bool = True
    limb_samples: int = 10
    sigma_px: float = 0.5
    accel_sigma: tuple[float, float, float] = (10.0, 1.0, 30.0)
    robust: str | None = "cauchy"
    inlier_weight: float = 0.3
    init_iterations: int = 8
    init_sigma: tuple[float, float, float] = (3.0, 0.02, 5.0)
    init_velocity_sigma: tuple[float, float, float] = (3.0, 0.5, 10.0)
    start_search_half: int = 16
    min_observations: int = 6
    min_inlier_fraction: float = 0.4
    min_match_fraction: float = 0.25
    max_rms_px: float = 2.0
    lost_after: int = 10
    reinit_after: int = 3
    reinit_sigma: tuple[float, float, float] = (3.0, 0.02, 5.0)
    reinit_search_factor: float = 3.0
    reinit_keeps_uncertainty: bool = False
    reinit_rotation_sigma: float = 30.0
    reinit_tilt: float = 30.0
    side: str = "right"
    keypoint_sigma_rel: float = 0.005
    keypoint_min_sigma_px: float = 2.0
    keypoint_min_confidence: float = 0.5
    keypoint_loss: str = "huber"
    keypoint_agree_sigmas: float = 3.0
    min_keypoints: int = 2
    keypoint_tilts: bool = True
    keypoint_tilt_sigma: float = 0.6
    limb_polarity: str = "auto"
    mask_band_px: float = 12.0
    limb_source: str = "image"
    mask_sigma_px: float = 2.0
    min_mask_inside: float = 0.7
    dof_limit_margin_deg: float = 5.0
    max_innovation: float = 12.0
    max_position_sigma_m: float = 0.05
    max_dof_sigma_deg: float = 20.0
    required_dofs: tuple[str, ...] = ("knee_flexion",)
    measured_parts: str | tuple[str, ...] = "auto"
    watch_view: bool = True
    view_jump_accel: float = 30.0
    view_jump_sigmas: float = 2.5
    view_jump_persist_s: float = 0.5
    view_probe_px: float = 32.0
    skip_repeated_frames: bool = True
    seed: int = 0

    def validate(self) -> TrackerConfig:
        for name in ("n_points", "patch_half", "min_patch_half", "search_half", "lifetime",
                     "limb_samples", "init_iterations", "min_observations", "lost_after",
                     "reinit_after"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise InputError(f"expected a positive integer, got {v!r}", field=name)
        for name in ("min_point_distance", "renew_radius", "limb_segment_px", "limb_search_half",
                     "sigma_px", "reinit_search_factor", "keypoint_sigma_rel",
                     "keypoint_min_sigma_px", "keypoint_agree_sigmas", "mask_band_px", "mask_sigma_px",
                     "keypoint_tilt_sigma", "reinit_rotation_sigma",
                     "max_innovation", "max_position_sigma_m", "max_dof_sigma_deg",
                     "view_jump_accel", "view_jump_sigmas", "view_jump_persist_s"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
                raise InputError(f"expected a positive number, got {v!r}", field=name)
        v = self.texture_reference_inset
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise InputError(f"expected a whole number >= 0, got {v!r}",
                             field="texture_reference_inset")
        v = self.texture_reference_rank
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise InputError(f"expected a positive integer, got {v!r}",
                             field="texture_reference_rank")
        v = self.texture_noise_floor
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) \
                or v < 0:
            raise InputError(f"expected a number >= 0, got {v!r}", field="texture_noise_floor")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) \
                or self.seed < 0:
            raise InputError(f"expected a whole number >= 0, got {self.seed!r}", field="seed")
        if isinstance(self.min_keypoints, bool) or not isinstance(
                self.min_keypoints, (int, np.integer)) or self.min_keypoints < 1:
            raise InputError(f"expected a positive integer, got {self.min_keypoints!r}",
                             field="min_keypoints")
        for name in ("keypoint_min_confidence", "min_mask_inside"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0 <= v <= 1):
                raise InputError(f"expected a number in [0, 1], got {v!r}", field=name)
        if isinstance(self.reinit_tilt, bool) or not isinstance(self.reinit_tilt, (int, float)) \
                or not (np.isfinite(self.reinit_tilt) and 0 <= self.reinit_tilt < 90):
            raise InputError(f"expected a number of degrees in [0, 90), got {self.reinit_tilt!r}",
                             field="reinit_tilt")
        v = self.end_min_matches
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise InputError(f"expected a whole number >= 0, got {v!r}", field="end_min_matches")
        v = self.end_min_match_fraction
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0 <= v <= 1):
            raise InputError(f"expected a number in [0, 1], got {v!r}",
                             field="end_min_match_fraction")
        v = self.pedal_contact_radius_m
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (np.isfinite(v)
                                                                         and v >= 0):
            raise InputError(f"expected a number of metres >= 0, got {v!r}",
                             field="pedal_contact_radius_m")
        for name in ("dof_limit_margin_deg", "view_probe_px"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (
                    np.isfinite(v) and v >= 0):
                raise InputError(f"expected a number >= 0, got {v!r}", field=name)
        mp = self.measured_parts
        if not (mp in ("auto", "all") or (isinstance(mp, (tuple, list)) and mp
                                           and all(isinstance(n, str) for n in mp))):
            raise InputError(f"expected 'auto', 'all' or a tuple of part names, got {mp!r}",
                             field="measured_parts")
        if not (isinstance(self.required_dofs, (tuple, list))
                and all(isinstance(n, str) for n in self.required_dofs)):
            raise InputError(f"expected a tuple of DOF names, got {self.required_dofs!r}",
                             field="required_dofs")
        for name, allowed in (("side", ("right", "left")),
                              ("keypoint_loss", ("huber", "cauchy", "tukey")),
                              ("limb_polarity", ("auto", "dark-body", "any")),
                              ("limb_source", ("auto", "image", "mask"))):
            if getattr(self, name) not in allowed:
                raise InputError(f"expected one of {', '.join(allowed)}, got "
                                 f"{getattr(self, name)!r}", field=name)
        for name in ("limb_outline_correction", "keypoint_tilts", "reinit_keeps_uncertainty",
                     "watch_view", "hold_unseen_ends"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise InputError(f"expected True or False, got {getattr(self, name)!r}",
                                 field=name)
        for name in ("accel_sigma", "init_sigma", "init_velocity_sigma", "reinit_sigma"):
            v = getattr(self, name)
            if len(v) != 3 or not all(np.isfinite(a) and a > 0 for a in v):
                raise InputError(f"expected three positive numbers, got {v!r}", field=name)
        return self

    def accel_sigmas(self, n_dofs: int) -> np.ndarray:
        """Per-rate white-noise acceleration sigmas, shape (6 + n_dofs,): root rotation (3),
        root translation (3), then the DOFs (rad·s^-3/2, m·s^-3/2)."""
        a = self.accel_sigma
        return np.concatenate([np.full(3, a[0]), np.full(3, a[1]), np.full(n_dofs, a[2])])

    def operator_prior(self, cam_T_model: gtsam.Pose3, dofs: ArrayLike,
                       sigma: tuple[float, float, float] | None = None) -> FrameState:
        """The operator's pose as a Gaussian on the first frame's state.

        Mean ``(cam_T_model, dofs)``, zero velocity; covariance diagonal from ``init_sigma``
        (degrees, metres, degrees per DOF; or ``sigma``) and ``init_velocity_sigma``.
        """
        q = np.asarray(dofs, float).reshape(-1)
        k = len(q)
        sig = self.init_sigma if sigma is None else sigma
        v = self.init_velocity_sigma
        sd = np.concatenate([np.full(3, np.radians(sig[0])), np.full(3, sig[1]),
                             np.full(k, np.radians(sig[2])), np.full(3, v[0]), np.full(3, v[1]),
                             np.full(k, v[2])])
        return FrameState(cam_T_model, q, np.zeros(6 + k), np.diag(sd ** 2))


@dataclass
class TrackedSurfacePoint:
    """A texture point glued to the model.

    Attributes
    ----------
    part : int
        Part index (``model.part_names`` order).
    point_model : ndarray, shape (3,)
        Rest model-frame coordinates, metres.
    normal_model : ndarray, shape (3,)
        Outward surface normal there (rest model frame).
    patch : ndarray, shape (2n+1, 2n+1), float32
        Reference texture, from the frame the point was taken in.
    ref_cam_T_part : ndarray, shape (4, 4)
        The part's transform in that frame (for the predicted warp).
    born : int
        That frame.
    """

    part: int
    point_model: np.ndarray
    normal_model: np.ndarray
    patch: np.ndarray
    ref_cam_T_part: np.ndarray
    born: int


def _image_digest(image: np.ndarray) -> str:
    """A digest of a frame's pixels (shape and bytes): equal digests, the same frame."""
    import hashlib

    a = np.ascontiguousarray(image)
    return hashlib.blake2b(str((a.shape, a.dtype.str)).encode() + a.tobytes(),
                           digest_size=16).hexdigest()


def _point_data(p: TrackedSurfacePoint) -> dict:
    """A tracked point as plain data (for checkpoints)."""
    return {"part": int(p.part), "point_model": np.asarray(p.point_model, float),
            "normal_model": np.asarray(p.normal_model, float),
            "patch": np.asarray(p.patch), "ref_cam_T_part": np.asarray(p.ref_cam_T_part, float),
            "born": int(p.born)}


def _point_from_data(d) -> TrackedSurfacePoint:
    if isinstance(d, TrackedSurfacePoint):
        return d
    return TrackedSurfacePoint(int(d["part"]), np.asarray(d["point_model"], float),
                               np.asarray(d["normal_model"], float), np.asarray(d["patch"]),
                               np.asarray(d["ref_cam_T_part"], float), int(d["born"]))


@dataclass
class _Observed:
    """A point of the measured leg given to a view watch (as a keypoint would be)."""

    name: str
    pixel: np.ndarray
    sigma_px: float


@dataclass
class _Pending:
    """A point chosen during a renewal, made (patch, back-projection) with the others after."""

    pixel: np.ndarray


@dataclass
class FrameResult:
    """What the tracker made of one frame."""

    frame: int
    state: FrameState
    status: str                      # tracked | predicted | lost
    n_points: int                    # point matches used
    n_limbs: int                     # limb matches used
    n_points_tried: int
    n_limbs_tried: int
    rms_px: float                    # RMS image residual of the used matches, pixels
    point_matches: list = field(default_factory=list, repr=False)
    edge_matches: list = field(default_factory=list, repr=False)
    seconds: float = 0.0
    #: per point match: (point id, frame it was taken in, rest-frame surface normal (3,)), the
    #: identity the landmark smoother needs (:mod:`monotrack.track._landmarks`)
    point_tracks: list = field(default_factory=list, repr=False)
    #: detected keypoints used (monotrack.solve.KeypointMatch), and why a frame is not tracked
    keypoint_matches: list = field(default_factory=list, repr=False)
    reason: str = ""

    @property
    def n_keypoints(self) -> int:
        return len(self.keypoint_matches)


class Tracker:
    """Frame-by-frame tracker of an articulated model in one camera.

    Parameters
    ----------
    model : ArticulatedModel
    camera : Camera
    fps : float
        Frame rate of the sequence, frames per second.
    config : TrackerConfig, optional
    mode : {"filter", "fixed-lag", "batch"}
        Estimation mode of the sequence (see :class:`SequenceEstimator`); the matching always
        uses the filter's prediction.
    lag : int, optional
        Fixed-lag window in frames.
    keypoint_map : dict, optional
        ``{model landmark: detector keypoint name}`` for detections given to :meth:`step`
        (default: the hip, knee, ankle (heel, toe) of :attr:`TrackerConfig.side` that the model
        has landmarks for; none for a model without them).
    """

    def __init__(self, model: ArticulatedModel, camera: Camera, fps: float,
                 config: TrackerConfig | None = None, mode: str = "filter",
                 lag: int | None = None, keypoint_map: dict[str, str] | None = None):
        if not (isinstance(fps, (int, float)) and np.isfinite(fps) and fps > 0):
            raise InputError(f"expected a positive frame rate, got {fps!r}", field="fps")
        self.model = model
        self.camera = camera
        self.fps = float(fps)
        self.config = (config or TrackerConfig()).validate()
        c = self.config
        k = model.n_dofs
        accel = c.accel_sigmas(k)
        self._accel = accel
        self.estimator = SequenceEstimator(k, 1.0 / self.fps, accel, mode=mode, lag=lag)
        self.rng = np.random.default_rng(c.seed)
        self._face_normals = [np.asarray(model.parts[n].mesh.face_normals, float)
                              for n in model.part_names]
        self.points: PointList | None = None
        self._last_rendering = None
        self._last_good = -1
        self._last_good_state: FrameState | None = None
        self._first_frame: int | None = None
        self.log: list[str] = []
        self._person_mask: np.ndarray | None = None
        self._rendered: tuple | None = None
        self._previous_image: str | None = None  # digest of the last frame's pixels
        self._ambiguous: str | None = None  # why initialize()'s registrations disagree
        # the displaced view, seen by the detected keypoints and by the parts' origins at each
        # frame's own measurement (points and limbs: tenths of a pixel where the keypoints
        # jitter by one)
        self.view = ViewWatch(c.view_jump_accel, c.view_jump_sigmas,
                              max(1, int(round(c.view_jump_persist_s * self.fps))), 1.0 / self.fps,
                              channels={"keypoints": (3, "every keypoint"),
                                        "parts": (min(3, len(model.part_names)),
                                                  "every part of the measured leg")})
        self._view_seen: int | None = None  # the last frame the view watch took
        # while the view is displaced: the body's pose in it where the parts were last found
        # (pose, dofs; without keypoints the searches look there, not at the prediction)
        self._probe_at: tuple[gtsam.Pose3, np.ndarray] | None = None
        self._points_looked_for: dict[int, int] = {}  # per part, points searched this frame
        kmap = default_keypoint_map(model, c.side) if keypoint_map is None else keypoint_map
        self.keypoints = (KeypointModality(model, camera, kmap, KeypointSettings.from_config(c))
                          if kmap else None)
        self.silhouette = SilhouetteModality(c.mask_band_px, c.min_mask_inside)
        self.limbs = LimbModality(model, camera, c, self.rng, self.silhouette)
        self._limits = model.widened_limits(c.dof_limit_margin_deg) if model.n_dofs else None
        # the root part's centroid and long (principal) axis, rest model frame: its tilt
        # towards the camera is what keypoints do not see (re-initialisation hypotheses)
        root_v = self._vertices_of(model, model.root)
        self._root_centroid = root_v.mean(axis=0)
        self._root_axis = np.linalg.svd(root_v - self._root_centroid, full_matrices=False)[2][0]
        names = c.required_dofs
        self._near_leg_default = (names == TrackerConfig().required_dofs
                                  and "knee_flexion" not in model.dof_names
                                  and {"knee_flexion_r", "knee_flexion_l"} <= set(model.dof_names)
                                  and {"hip_center_r", "hip_center_l"} <= set(model.landmarks))
        if self._near_leg_default:
            # a lower body: the knee of the leg nearer the camera (chosen at initialize())
            names = ("knee_flexion_r",)
        req = [model.dof_index(n) for n in names if n in model.dof_names]
        if c.required_dofs != TrackerConfig().required_dofs and len(req) < len(c.required_dofs):
            unknown = [n for n in c.required_dofs if n not in model.dof_names]
            raise InputError(f"unknown DOF {unknown[0]!r}; the model has {model.dof_names}",
                             field="required_dofs")
        # the default (knee flexion) on a model without it: all its DOFs are required
        self._required = np.array(req if req else range(model.n_dofs), dtype=int)
        mp = c.measured_parts
        if isinstance(mp, (tuple, list)):
            unknown = [n for n in mp if n not in model.part_names]
            if unknown:
                raise InputError(f"unknown part {unknown[0]!r}; the model has "
                                 f"{model.part_names}", field="measured_parts")
            self._measured = [model.part_index(n) for n in mp]
        else:
            self._measured = list(range(len(model.part_names)))
        self._set_held()

    def _set_held(self) -> None:
        """When some parts are not measured (a lower body's far leg), the DOFs that move no
        measured part are held at their last value, and every DOF a frame need not measure is
        held inside its limits by one-sided priors (:func:`~monotrack.solve.dof_limit_factors`;
        :meth:`_held_factors`). A model measured whole is left as it was: on the leg, the
        one-sided priors changed the reference sequence's varus-valgus RMSE from 1.17 to
        1.31 deg (they shape the solver's path even where the optimum is inside the limits)."""
        m = self.model
        req = {m.dof_names[i] for i in self._required}
        req_idx = {int(i) for i in self._required}
        moving = {name for i in self._measured for name in m.chain(m.part_names[i])}
        self._unmeasured_dofs = np.array([j for j, n in enumerate(m.dof_names)
                                          if n not in moving], dtype=int)
        self._held_names = ([n for n in m.dof_names if n not in req]
                            if len(self._unmeasured_dofs) else [])
        self.limbs.parts = None if len(self._measured) == len(m.part_names) else set(
            self._measured)
        # the end parts (TrackerConfig.end_min_matches): (part, its own DOFs)
        moves = m.dof_moves
        self._ends = []
        for p in self._measured:
            own = np.array(m.part_dofs[p], dtype=int)
            if (len(own) and not set(own.tolist()) & req_idx
                    and not any(moves[q, own].any() for q in self._measured if q != p)):
                self._ends.append((p, own))

    def _reported(self, state: FrameState, held=()) -> FrameState:
        """The state as reported: the DOFs that move no measured part (a lower body's far leg),
        and ``held``, those of an end part not seen in this frame (:meth:`_unseen_ends`),
        carry the covariance of what is known of them — uniform over their limits (velocity:
        the range in half a second), uncorrelated — not the hold that kept them still."""
        idx = np.union1d(self._unmeasured_dofs, np.asarray(held, dtype=int)).astype(int)
        if not len(idx) or state.covariance is None:
            return state
        k = self.model.n_dofs
        d = 6 + k
        cov = np.array(state.covariance, float, copy=True)
        lo, hi = self.model.widened_limits(0.0)
        width = np.where(np.isfinite(hi - lo), hi - lo, np.pi)[idx]
        for j, var in ((6 + idx, width ** 2 / 12.0), (d + 6 + idx, (width / 0.5) ** 2 / 12.0)):
            if j.max() >= cov.shape[0]:
                continue
            cov[j, :] = 0.0
            cov[:, j] = 0.0
            cov[j, j] = var
        return state._replace(covariance=cov)

    def _held_factors(self, frame: int) -> list:
        out = []
        if self._held_names:
            out += dof_limit_factors(self.model, Q(frame), self._held_names)
        if len(self._unmeasured_dofs) and self._last_good_state is not None:
            idx = self._unmeasured_dofs
            held = self._last_good_state.dofs[idx]
            out.append(_prior_factor(Q(frame), self.model.n_dofs, idx, held,
                                     np.full(len(idx), np.radians(2.0))))
        return out

    def _unseen_ends(self, point_matches, edge_matches, looked_for: dict[int, int],
                     points_looked_for: dict[int, int] | None = None) -> list[int]:
        """The end parts (a lower body's near foot) this frame's inlier matches do not show:
        fewer than :attr:`TrackerConfig.end_min_matches` of their points and limbs, or less
        than :attr:`TrackerConfig.end_min_match_fraction` of those looked for."""
        if not self._ends:
            return []
        c = self.config
        pts = self._points_looked_for if points_looked_for is None else points_looked_for
        found: dict[int, int] = {}
        for e in list(point_matches) + list(edge_matches):
            i = self.model.part_index(e.part)
            found[i] = found.get(i, 0) + 1
        out = []
        for p, _ in self._ends:
            n = looked_for.get(p, 0) + pts.get(p, 0)
            f = found.get(p, 0)
            if not (n and f >= c.end_min_matches and f >= c.end_min_match_fraction * n):
                out.append(p)
        return out

    def _end_dofs(self, parts: list[int]) -> np.ndarray:
        """The own DOFs of end parts, sorted."""
        own = [d for p, d in self._ends if p in parts]
        return np.sort(np.concatenate(own)) if own else np.zeros(0, dtype=int)

    def _choose_near_leg(self, pose: gtsam.Pose3, dofs: np.ndarray) -> None:
        """A lower body's required knee: the leg whose hip is nearer the camera."""
        if not self._near_leg_default:
            return
        depth = {}
        for sfx in ("_r", "_l"):
            lm = self.model.landmarks[f"hip_center{sfx}"]
            depth[sfx] = float(self.model.transform_points(lm.part, lm.point[None], pose,
                                                           dofs)[0, 2])
        near = min(depth, key=depth.get)
        self._required = np.array([self.model.dof_index(f"knee_flexion{near}")], dtype=int)
        if self.config.measured_parts == "auto":
            self._measured = [i for i, n in enumerate(self.model.part_names)
                              if not n.endswith(("_r", "_l")) or n.endswith(near)]
        self._set_held()
        self.log.append(f"near leg {near[1:]}: knee_flexion{near} required for tracked "
                        f"(hip depths {depth['_r']:.3f} / {depth['_l']:.3f} m)")

    # ------------------------------------------------------------------------ geometry helpers
    def limb_matches(self, image: np.ndarray, cam_T_model, dofs,
                     search_half: float | None = None,
                     mask: np.ndarray | None = None) -> list[EdgeMatch]:
        """Limbs of the model at a pose: :meth:`LimbModality.at_pose`."""
        return self.limbs.at_pose(image, cam_T_model, dofs, search_half, mask)

    def _project_points(self, kin, pts: list[TrackedSurfacePoint]):
        part = np.array([p.part for p in pts], dtype=int)
        P = np.array([p.point_model for p in pts])
        G = kin.cam_T_parts[part]
        P_c = np.einsum("nij,nj->ni", G[:, :3, :3], P) + G[:, :3, 3]
        N_c = np.einsum("nij,nj->ni", G[:, :3, :3], np.array([p.normal_model for p in pts]))
        pix, valid = self.camera.project(P_c)
        facing = np.einsum("ij,ij->i", N_c, P_c) < -0.1 * np.linalg.norm(P_c, axis=1) * \
            np.linalg.norm(N_c, axis=1)
        return P_c, pix, valid & facing, G

    def _visible_in(self, rendering, P_c: np.ndarray, pix: np.ndarray, part: np.ndarray):
        """Z-buffer test of points against a rendering (same part owns the pixel, near depth)."""
        H, W = rendering.shape
        uv = np.round(np.nan_to_num(pix, nan=-1.0)).astype(int)
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < W) & (uv[:, 1] >= 0) & (uv[:, 1] < H)
        ok = np.zeros(len(P_c), dtype=bool)
        u, v = uv[inside, 0], uv[inside, 1]
        z = rendering.depth[v, u]
        ok[inside] = (P_c[inside, 2] <= z + 0.01) & (rendering.part_id[v, u] == part[inside])
        return ok

    def _point_matches(self, image: np.ndarray, kin, search_half: int
                       ) -> tuple[list[PointMatch], int, list]:
        """Matches of the visible points, the number tried, and each match's track identity
        ``(point id, born, normal_model)`` (a list parallel to the matches)."""
        c = self.config
        pts: list[TrackedSurfacePoint] = self.points.data if self.points else []
        self._points_looked_for = {}
        if not pts:
            return [], 0, []
        pids = self.points.ids
        P_c, pix, visible, G = self._project_points(kin, pts)
        part = np.array([p.part for p in pts], dtype=int)
        if self._last_rendering is not None:
            # occlusion as seen at the previous estimate, where its Z-buffer is (the point
            # may have moved by tens of pixels since, out of its old silhouette)
            G0 = self._last_rendering.cam_T_parts[part]
            P0 = np.einsum("nij,nj->ni", G0[:, :3, :3], np.array([p.point_model for p in pts])) \
                + G0[:, :3, 3]
            pix0, _ = self.camera.project(P0)
            visible &= self._visible_in(self._last_rendering, P0, pix0, part)
        idx = np.flatnonzero(visible)
        self._points_looked_for = {int(p): int(n) for p, n in
                                   zip(*np.unique(part[idx], return_counts=True))}
        if idx.size == 0:
            return [], 0, []
        A = local_affine(np.array([pts[i].point_model for i in idx]),
                         np.array([pts[i].normal_model for i in idx]),
                         np.array([pts[i].ref_cam_T_part for i in idx]), G[idx],
                         self.camera.fx, self.camera.fy)
        good = np.all(np.isfinite(A.reshape(len(idx), -1)), axis=1)
        idx, A = idx[good], A[good]
        if idx.size == 0:
            return [], 0, []
        halves = np.array([pts[i].patch.shape[0] // 2 for i in idx])
        out, tracks = [], []
        for h in np.unique(halves):  # one batched search per patch size
            sel = np.flatnonzero(halves == h)
            res = match_points(image, np.stack([pts[idx[j]].patch for j in sel]),
                               pix[idx[sel]], A[sel], search_half, min_score=c.min_score)
            for m, j in enumerate(sel):
                if res.ok[m]:
                    p = pts[idx[j]]
                    out.append(PointMatch(self.model.part_names[p.part], p.point_model,
                                          res.pixels[m]))
                    tracks.append((pids[idx[j]], p.born, p.normal_model))
        return out, int(idx.size), tracks

    # ------------------------------------------------------------------------ point upkeep
    def _new_points_at(self, image: np.ndarray, rendering, pixels: np.ndarray, frame: int,
                       keep_all: bool = False) -> list:
        """Surface points under integer ``pixels`` of ``rendering`` (the estimate of ``frame``).

        Pixels off the body are dropped, or give None with ``keep_all`` (one entry per pixel).
        """
        c = self.config
        if len(pixels) == 0:
            return []
        uv = np.round(pixels).astype(int)
        H, W = rendering.shape
        uv = np.clip(uv, 0, [W - 1, H - 1])
        pid = rendering.part_id[uv[:, 1], uv[:, 0]]
        fid = rendering.face_id[uv[:, 1], uv[:, 0]]
        pm = rendering.points_model[uv[:, 1], uv[:, 0]]
        keep = (pid >= 0) & np.all(np.isfinite(pm), axis=1)
        if not keep.any():
            return [None] * len(uv) if keep_all else []
        slots = np.flatnonzero(keep)
        uv, pid, fid, pm = uv[keep], pid[keep], fid[keep], pm[keep]
        # patch size: as large as configured but inside the body where the body is thin (a
        # patch straddling a thin part's two edges correlates all along it: ambiguous)
        dist = getattr(rendering, "_inside_distance", None)
        if dist is None:
            dist = cv2.distanceTransform(rendering.mask.astype(np.uint8), cv2.DIST_L2, 3)
            rendering._inside_distance = dist
        # two sizes only (one batched search each): full, or the smallest where the body is thin
        halves = np.where(dist[uv[:, 1], uv[:, 0]] - 1 >= c.patch_half, c.patch_half,
                          c.min_patch_half)
        patches = extract_patches(image, uv.astype(float), None, c.patch_half)
        out = []
        for j in range(len(uv)):
            p = int(pid[j])
            cut = c.patch_half - halves[j]
            patch = patches[j][cut:patches.shape[1] - cut, cut:patches.shape[2] - cut]
            out.append(TrackedSurfacePoint(p, pm[j].copy(), self._face_normals[p][fid[j]].copy(),
                                           np.ascontiguousarray(patch),
                                           rendering.cam_T_parts[p].copy(), frame))
        if keep_all:
            full: list = [None] * len(keep)
            for j, slot in enumerate(slots):
                full[slot] = out[j]
            return full
        return out

    def _edge_sigmas(self, edge_matches) -> np.ndarray:
        """Each limb match's pixel sigma (its own, else the config's), shape (n,)."""
        c = self.config.sigma_px
        return np.array([c if m.sigma_px is None else m.sigma_px for m in edge_matches], float)

    def _texture_mask(self, rendering) -> np.ndarray:
        m = rendering.mask
        if len(self._measured) < len(self.model.part_names):
            m = m & np.isin(rendering.part_id, self._measured)
        m = m.astype(np.uint8)
        r = self.config.point_margin_px
        out = cv2.erode(m, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
                        ).astype(bool)
        if self._person_mask is not None:  # texture is taken on the person only
            out &= SilhouetteModality.binary(self._person_mask)
        return out

    def _select(self, image, rendering, n: int, exclude=None) -> np.ndarray:
        """``n`` well-spread textured pixels on the body (away from ``exclude``)."""
        return select_texture_points(image, self._texture_mask(rendering), n,
                                     self.config.min_point_distance, self.rng, exclude=exclude,
                                     reference_inset=self.config.texture_reference_inset,
                                     reference_rank=self.config.texture_reference_rank,
                                     reference_noise_floor=self.config.texture_noise_floor)

    def _renew(self, frame: int, image: np.ndarray, rendering) -> None:
        """LIFO renewal of the point list at the estimate of ``frame`` (docs/method.md §3.1)."""
        c = self.config
        kin_parts = rendering.cam_T_parts
        # textured candidates of this frame, computed once (Shi-Tomasi, strongest first)
        mask = self._texture_mask(rendering)
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        cand = np.zeros((0, 2))
        if rows.size:  # search the body's bounding box only
            r0, r1 = max(rows[0] - 4, 0), rows[-1] + 5
            c0, c1 = max(cols[0] - 4, 0), cols[-1] + 5
            corners = cv2.goodFeaturesToTrack(image[r0:r1, c0:c1], 4000, 0.05, 3.0,
                                              mask=mask[r0:r1, c0:c1].astype(np.uint8),
                                              blockSize=5)
            if c.texture_reference_inset and (corners is None
                                              or len(corners) < 2 * c.n_points):
                # a silhouette corner set the threshold: take it from the texture inside
                quality = texture_quality_level(image[r0:r1, c0:c1], mask[r0:r1, c0:c1], 0.05,
                                                5, c.texture_reference_inset,
                                                c.texture_reference_rank, c.min_point_distance,
                                                c.texture_noise_floor)
                if quality < 0.05:
                    corners = cv2.goodFeaturesToTrack(
                        image[r0:r1, c0:c1], 4000, quality, 3.0,
                        mask=mask[r0:r1, c0:c1].astype(np.uint8), blockSize=5)
            if corners is not None:
                cand = corners.reshape(-1, 2).round() + [c0, r0]
        used = np.zeros(len(cand), dtype=bool)

        payloads = self.points.data
        if payloads:
            part = np.array([p.part for p in payloads], dtype=int)
            P = np.array([p.point_model for p in payloads]).reshape(-1, 3)
            G = kin_parts[part]
            P_c = np.einsum("nij,nj->ni", G[:, :3, :3], P) + G[:, :3, 3]
            current, valid = self.camera.project(P_c)
            visible = valid & self._visible_in(rendering, P_c, current, part)
        else:
            current, visible = np.zeros((0, 2)), np.zeros(0, bool)
        where = {id(p): i for i, p in enumerate(payloads)}
        seen = current[np.isfinite(current).all(1)]
        if len(cand) and len(seen):
            d2 = ((cand[:, None, :] - seen[None]) ** 2).sum(-1).min(axis=1)
            used |= d2 < c.min_point_distance ** 2

        def take(near, rng):
            """A random unused candidate within renew_radius of ``near`` (or anywhere)."""
            free = np.flatnonzero(~used)
            if near is not None and free.size:
                free = free[((cand[free] - near) ** 2).sum(1) <= c.renew_radius ** 2]
            if free.size == 0:
                return None
            j = int(free[rng.integers(free.size)])
            used[((cand - cand[j]) ** 2).sum(1) < c.min_point_distance ** 2] = True
            return cand[j]

        def is_visible(items):
            return visible[[where[id(p)] for p in items]] if items else np.zeros(0, bool)

        def propose(payload, rng):
            i = where.get(id(payload))
            if i is None or not visible[i]:
                return None
            got = take(current[i], rng)
            return None if got is None else _Pending(got)

        self.points.renew(frame, is_visible, propose, self.rng)
        missing = c.n_points - len(self.points)
        topup = [g for g in (take(None, self.rng) for _ in range(max(missing, 0)))
                 if g is not None]
        # the new points' patches and back-projections, all at once
        pending = [p for p in self.points.points if isinstance(p.data, _Pending)]
        pixels = np.array([p.data.pixel for p in pending] + topup).reshape(-1, 2)
        made = self._new_points_at(image, rendering, pixels, frame, keep_all=True)
        for p, new in zip(pending, made[:len(pending)]):
            p.data = new
        self.points.remove([p.id for p in pending if p.data is None])
        extra = [m for m in made[len(pending):] if m is not None]
        if extra:  # points lost at the body's border or to occlusion: topped up anywhere
            self.points.add(extra)

    # ------------------------------------------------------------------------ solving
    def _gate(self, point_matches, edge_matches, pred: FrameState):
        """Robust localisation from the prediction: which matches are inliers.

        Returns the inlier point and edge matches, the localisation (None when not run), and
        the indices of the kept point matches (for lists parallel to them).
        """
        c = self.config
        n_obs = len(point_matches) + len(edge_matches)
        kept = np.arange(len(point_matches))
        if c.robust is None or n_obs < c.min_observations:
            return point_matches, edge_matches, None, kept
        try:
            loc = localize(self.model, self.camera, point_matches, edge_matches,
                           cam_T_model0=pred.pose, dofs0=pred.dofs, sigma_px=c.sigma_px,
                           robust=c.robust, priors="limits", max_iterations=30)
        except InputError:  # underconstrained, or a degenerate match at this pose
            return point_matches, edge_matches, None, kept
        inlier = loc.weights >= c.inlier_weight
        npt = len(point_matches)
        kept = np.flatnonzero(inlier[:npt])
        pm = [point_matches[i] for i in kept]
        em = [m for m, ok in zip(edge_matches, inlier[npt:]) if ok]
        return pm, em, loc, kept

    def _rms_px(self, state: FrameState, point_matches, edge_matches) -> float:
        if not point_matches and not edge_matches:
            return float("nan")
        kin = self.model.kinematics(state.pose, state.dofs)
        r2 = []
        if point_matches:
            part = np.array([self.model.part_index(m.part) for m in point_matches])
            P = np.array([m.point_model for m in point_matches])
            pix, _ = self.camera.project(self.model.points_cam(kin, part, P))
            r2.append(np.sum((pix - np.array([m.pixel for m in point_matches])) ** 2, axis=1))
        if edge_matches:
            part = np.array([self.model.part_index(m.part) for m in edge_matches])
            Pa = self.model.points_cam(kin, part, np.array([m.end_model_a for m in edge_matches]))
            Pb = self.model.points_cam(kin, part, np.array([m.end_model_b for m in edge_matches]))
            a = np.array([m.pixel_a for m in edge_matches])
            b = np.array([m.pixel_b for m in edge_matches])
            d = b - a
            nrm = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.linalg.norm(d, axis=1, keepdims=True)
            for P in (Pa, Pb):
                pix, _ = self.camera.project(P)
                r2.append(np.einsum("ij,ij->i", pix - a, nrm) ** 2)
        return float(np.sqrt(np.mean(np.concatenate(r2))))

    # ------------------------------------------------------------------------ frames
    def _register_limbs(self, frame: int, image: np.ndarray, prior: FrameState, kp_factors,
                        mask, search_factor: float):
        """The first-frame registration: :attr:`TrackerConfig.init_iterations` passes of limb
        registration at the current estimate and LM under ``prior`` (and the keypoints).

        Returns the registered pose, DOFs, the limb matches of the last pass and the number
        of limbs looked for.
        """
        c = self.config
        k = self.model.n_dofs
        prior_pose = gtsam.PriorFactorPose3(
            X(frame), prior.pose, gtsam.noiseModel.Gaussian.Covariance(prior.covariance[:6, :6]))
        prior_dofs = (gtsam.PriorFactorVector(
            Q(frame), prior.dofs,
            gtsam.noiseModel.Gaussian.Covariance(prior.covariance[6:6 + k, 6:6 + k]))
            if k else None)
        pose, q = prior.pose, np.asarray(prior.dofs, float)
        edge_matches: list[EdgeMatch] = []
        tried = 0
        for it in range(c.init_iterations):
            kin = self.model.kinematics(pose, q)
            rendering = render(self.model, self.camera, pose, q, kinematics=kin)
            widen = search_factor if it < 2 else 1.0
            found, tried = self.limbs.matches(image, kin, rendering.depth, widen, mask)
            _, found, _, _ = self._gate((), found, FrameState(pose, q, None, None))
            if it == 0:
                # an end part (the near foot) its first pass does not show is left out of
                # every pass, its DOFs at the prior: its few limbs are checked by little
                # (TrackerConfig.hold_unseen_ends). Decided once, at the start pose: deciding
                # per pass changes the objective between passes (the knee's varus 6 deg off)
                unseen = {self.model.part_names[p]
                          for p in self._unseen_ends((), found, self.limbs.looked_for, {})
                          } if c.hold_unseen_ends else set()
            if unseen:
                found = [e for e in found if e.part not in unseen]
            if not found and not kp_factors:
                break
            try:
                limb_factors = frame_factors(self.model, self.camera, (), found, X(frame),
                                             Q(frame), c.sigma_px,
                                             cam_T_model=pose, dofs=q)
            except InputError:  # a degenerate limb at this pose: keep the last registration
                break
            edge_matches = found
            graph = gtsam.NonlinearFactorGraph()
            graph.push_back(prior_pose)
            if prior_dofs is not None:
                graph.push_back(prior_dofs)
            for f in limb_factors + list(kp_factors):
                graph.push_back(f)
            values = gtsam.Values()
            values.insert(X(frame), pose)
            if k:
                values.insert(Q(frame), q)
            result = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()
            new_pose = result.atPose3(X(frame))
            new_q = result.atVector(Q(frame)) if k else q
            step = (np.linalg.norm(new_pose.localCoordinates(pose))
                    + np.linalg.norm(new_q - q))
            pose, q = new_pose, new_q
            if step < 1e-5:
                break
        return pose, q, edge_matches, tried

    @contextmanager
    def _drawing_from(self, rng: np.random.Generator | None):
        """The limbs' RANSAC draws from ``rng`` inside the block (None: the tracker's own)."""
        if rng is None:
            yield
            return
        own = self.limbs.rng
        self.limbs.rng = rng
        try:
            yield
        finally:
            self.limbs.rng = own

    def _choose_start(self, tries) -> tuple[int, str | None]:
        """Which registration of :meth:`initialize` to keep, and why it is ambiguous (or None).

        The first start (the caller's) is kept unless another fits its limbs better by at
        least :data:`_FIT_MARGIN` (mean squared residual per limb looked for, in the limbs'
        sigmas: a difference the limbs' own noise does not make). It is ambiguous when a
        registration whose position or required DOFs are more than 3 prior sigmas from the kept
        one's fits within that margin too: two different answers the limbs cannot tell apart.
        Only registrations with at least :attr:`TrackerConfig.min_observations` limbs within
        the truncation count (without them the first start is kept, as with one start).
        """
        if len(tries) == 1:
            return 0, None
        cost = [t[0][0] for t in tries]
        # only registrations whose limbs fit say anything (keypoints alone do not see the
        # tilt: their result is the start's, and the first start's is the one to keep)
        measured = [t[0][1] >= self.config.min_observations for t in tries]
        best = 0
        for i in range(1, len(tries)):
            if measured[i] and cost[i] <= cost[best] - _FIT_MARGIN:
                best = i
        if not measured[best]:
            return best, None
        _, prior, pose, q, _, _ = tries[best]
        sd_t = np.sqrt(np.diag(prior.covariance)[3:6].max())
        sd_q = np.sqrt(np.diag(prior.covariance)[6 + self._required])
        for i, (_, _, pose_i, q_i, _, _) in enumerate(tries):
            if i == best or not measured[i] or not cost[i] < cost[best] + _FIT_MARGIN:
                continue
            dt = np.asarray(pose_i.translation()) - np.asarray(pose.translation())
            z = np.concatenate([dt / sd_t, (q_i - q)[self._required] / sd_q])
            m = float(np.linalg.norm(z))
            if m > 3.0:
                return best, (f"registrations from two starts end {1000 * np.linalg.norm(dt):.0f}"
                              f" mm apart ({m:.1f} sigmas) and fit the limbs alike")
        return best, None

    def _limb_fit(self, image: np.ndarray, pose: gtsam.Pose3, q: np.ndarray, mask
                  ) -> tuple[float, int, int]:
        """How well the limbs at a pose lie on the image's steps: ``(cost, fitting, looked for)``.

        The limbs are registered afresh at the pose (the usual search); the cost is the mean,
        over the limbs looked for, of each one's squared residual in its sigmas (the mean of
        its two ends'), truncated at :data:`_FIT_TRUNCATION` ² — which a limb not found costs.
        Comparable between poses of one frame: a registration that settled in a wrong minimum
        leaves limbs off their edges. ``fitting`` counts the limbs found within the truncation.
        """
        kin = self.model.kinematics(pose, q)
        depth = render(self.model, self.camera, pose, q, kinematics=kin).depth
        found, tried = self.limbs.matches(image, kin, depth, 1.0, mask)
        cap = _FIT_TRUNCATION ** 2
        if tried == 0:
            return np.inf, 0, 0
        if not found:
            return cap, 0, tried
        part = np.array([self.model.part_index(m.part) for m in found])
        a = np.array([m.pixel_a for m in found])
        b = np.array([m.pixel_b for m in found])
        d = b - a
        nrm = np.stack([-d[:, 1], d[:, 0]], axis=1) / np.linalg.norm(d, axis=1, keepdims=True)
        r2 = np.zeros(len(found))
        for ends in ([m.end_model_a for m in found], [m.end_model_b for m in found]):
            pix, _ = self.camera.project(self.model.points_cam(kin, part, np.array(ends)))
            r2 += np.nan_to_num(np.einsum("ij,ij->i", pix - a, nrm) ** 2, nan=np.inf) / 2
        r2 /= self._edge_sigmas(found) ** 2
        return float((np.minimum(r2, cap).sum() + cap * (tried - len(found))) / tried), \
            int(np.count_nonzero(r2 < cap)), tried

    def initialize(self, frame: int, image: np.ndarray, cam_T_model: gtsam.Pose3,
                   dofs: np.ndarray, pixels: np.ndarray | None = None,
                   sigma: tuple[float, float, float] | None = None,
                   search_factor: float = 1.0, detection=None,
                   alternatives=()) -> FrameResult:
        """Register the first frame on its limbs from the operator's pose, then take points.

        The operator's pose is a prior (standard deviations :attr:`TrackerConfig.init_sigma`):
        the limbs correct what they observe well (the silhouette's position, scale, in-plane
        angle, knee flexion) and leave the rest (rotations about the segments' long axes, which
        a silhouette barely shows) near the operator's values, instead of letting small limb
        biases swing them. With a ``detection`` its keypoints join the limbs and its mask
        selects the limb edges and the texture points.

        The frame is ``tracked`` only if it was measured (enough limbs, or keypoints) and the
        result is plausible (DOFs inside their limits, keypoints and mask agreeing); otherwise
        it is ``predicted``: the operator's pose, not confirmed by the image.

        Parameters
        ----------
        frame : int
        image : ndarray, shape (H, W), uint8
        cam_T_model : gtsam.Pose3
            The operator's pose (init.json).
        dofs : ndarray, shape (k,)
        pixels : ndarray, shape (m, 2), optional
            Operator-picked image points on the body; their model points are found by
            back-projection at the registered pose. Otherwise points are chosen automatically.
        sigma : tuple of float, optional
            The prior's standard deviations (default :attr:`TrackerConfig.init_sigma`).
        detection : monotrack.detect.PersonDetection, optional
            The person detector's output on this frame.
        alternatives : sequence of (gtsam.Pose3, ndarray)
            Other starts (a re-initialisation's tilted hypotheses): the registration runs from
            each, under the same prior widths centred on it, and the start whose result fits
            its limbs best (:meth:`_limb_fit`, registered afresh at each result) is kept.
        """
        t0 = _time.perf_counter()
        c = self.config
        self._choose_near_leg(cam_T_model, np.asarray(dofs, float))
        self._previous_image = _image_digest(image)
        mask = self._use_detection(detection)
        kp = self.keypoints.matches(detection) if self.keypoints is not None else []
        kp_factors = self.keypoints.factors(kp, X(frame), Q(frame)) if kp else []
        if self._view_seen != frame:  # the sequence's first frame (a re-initialisation's was)
            self._watch_view(frame, kp, cam_T_model)
        starts = [(cam_T_model, np.asarray(dofs, float))] + [
            (p, np.asarray(q, float)) for p, q in alternatives]
        tries = []
        # the other starts and the fits draw their RANSAC samples from their own generator: a
        # run whose first start is kept is the run with that start alone
        side = np.random.default_rng([c.seed, frame]) if len(starts) > 1 else None

        def register(i, start, widen):
            prior = self.config.operator_prior(start[0], start[1], sigma)
            with self._drawing_from(side if i else None):
                pose, q, edge_matches, tried = self._register_limbs(
                    frame, image, prior, kp_factors, mask, widen)
            if kp and edge_matches and not self.keypoints.agree(kp, pose, q):
                # the limbs pulled the model off the keypoints (clutter): keypoints and prior only
                self.log.append(f"frame {frame}: limbs disagree with the keypoints; not used")
                edge_matches = []
                pose, q = self._anchor(frame, prior, kp, start=start, factors=kp_factors)
            with self._drawing_from(side):
                fit = self._limb_fit(image, pose, q, mask) if side is not None else (0.0, 0, 0)
            return fit, prior, pose, q, edge_matches, tried

        for i, start in enumerate(starts):
            tries.append(register(i, start, search_factor))
        for i in range(1, len(tries)):
            # another start that may be kept, or may make the frame ambiguous: registered once
            # more from where it ended, under the prior centred there (its first registration
            # is held by a prior centred on a start tilted far off, partway back only)
            fit = tries[i][0]
            if fit[1] >= c.min_observations and fit[0] < tries[0][0][0] + _FIT_MARGIN:
                tries[i] = register(i, (tries[i][2], tries[i][3]), 1.0)
        best, ambiguous = self._choose_start(tries)
        self._ambiguous = ambiguous
        if len(tries) > 1:
            self.log.append(f"frame {frame}: registered from {len(tries)} starts; kept start "
                            f"{best} (limb fit " + ", ".join(f"{t[0][0]:.2f}" for t in tries)
                            + " per limb looked for, lower is better)"
                            + (f"; ambiguous: {ambiguous}" if ambiguous else ""))
        _, prior, pose, q, edge_matches, tried = tries[best]
        self.estimator = SequenceEstimator(
            self.model.n_dofs, 1.0 / self.fps, self._accel, mode=self.estimator.mode,
            lag=self.estimator.lag, prior=prior)
        rendering = render(self.model, self.camera, pose, q)
        if pixels is not None and len(pixels):
            pts = self._new_points_at(image, rendering, np.asarray(pixels, float), frame)
            if len(pts) < len(pixels):
                self.log.append(f"frame {frame}: {len(pixels) - len(pts)} of the picked pixels "
                                "are not on the model at the registered pose; ignored")
        else:
            pts = self._new_points_at(image, rendering, self._select(image, rendering,
                                                                     c.n_points), frame)
        # a re-initialisation continues the point ids (one id, one surface point per sequence)
        self.points = PointList(pts, lifetime=c.lifetime, start_frame=frame,
                                first_id=0 if self.points is None else self.points._next_id)
        self._last_rendering = rendering
        # frame 0's measurement: its limbs and keypoints, combined with the operator's prior
        try:
            factors = frame_factors(self.model, self.camera, (), edge_matches, X(frame),
                                    Q(frame), c.sigma_px,
                                    cam_T_model=pose, dofs=q)
        except InputError:
            factors, edge_matches = [], []
        measured = len(edge_matches) >= c.min_observations or bool(kp)
        factors = factors + kp_factors
        verdict: list[str] = []
        state, chosen = self.estimator.add_frame_first_accepted(
            frame, [(factors, (pose, q))] if measured else [],
            lambda st: self._plausible(st, kp, mask, None, verdict))
        if chosen is not None and not self._informed(state, verdict):
            chosen_weak = True
        else:
            chosen_weak = False
        status = "tracked" if chosen is not None and not chosen_weak else "predicted"
        self._first_frame = frame
        self._last_good = frame if chosen is not None else frame - 1
        self._last_good_state = state
        if chosen is None:
            self._last_rendering = render(self.model, self.camera, state.pose, state.dofs)
        self.log.append(f"frame {frame}: registered on {len(edge_matches)} limbs of {tried}"
                        + (f" and {len(kp)} keypoints" if kp else "")
                        + f"; {len(pts)} texture points"
                        + ("" if status == "tracked" else
                           "; not confirmed: " + (verdict[-1] if verdict else "too few matches")))
        return FrameResult(frame, self._reported(state), status, 0, len(edge_matches), 0, tried,
                           self._rms_px(state, (), edge_matches), [], edge_matches,
                           _time.perf_counter() - t0, [], kp if chosen is not None else [],
                           "" if status == "tracked" else (verdict[-1] if verdict else
                                                           "too few matches"))

    # ------------------------------------------------------------------------ verdicts
    def _use_detection(self, detection) -> np.ndarray | None:
        """Remember this frame's person mask (None without one)."""
        mask = None if detection is None else getattr(detection, "mask", None)
        self._person_mask = mask
        self.limbs.forget_mask()
        return mask

    def _informed(self, state: FrameState, why: list[str]) -> bool:
        """Whether a measured estimate knows the root position and the required DOFs well
        enough to be called ``tracked`` (posterior sigmas; the reason goes to ``why``)."""
        c = self.config
        if state.covariance is not None:
            sd = np.sqrt(np.maximum(np.diag(state.covariance), 0.0))
            # translation sigmas of the root in the camera frame (local coordinates rotate)
            R = state.pose.rotation().matrix()
            st = np.sqrt(np.maximum(np.diag(R @ state.covariance[3:6, 3:6] @ R.T), 0.0))
            if st.max() > c.max_position_sigma_m:
                why.append(f"its position is known to {1000 * st.max():.0f} mm only")
                return False
            lim = np.array([np.radians(c.max_dof_sigma_deg) if dd.type == "rotation"
                            else c.max_dof_sigma_deg / 100.0 for dd in self.model.dofs])
            bad = [i for i in self._required if sd[6 + i] > lim[i]]
            if bad:
                i = int(bad[0])
                why.append(f"{self.model.dof_names[i]} is known to "
                           f"{self.model.format_dof(i, sd[6 + i])} only")
                return False
        return True

    def _segments_seen(self, point_matches, edge_matches, looked_for: dict[int, int],
                       why: list[str]) -> bool:
        """Whether each segment a required DOF turns (its joint's child: the shank for the
        knee) was seen: at least :attr:`TrackerConfig.min_match_fraction` of its points and
        limbs looked for kept as inliers (and some looked for), the frame's own rule applied
        per segment. On bare skin in front of the bicycle's grey tubes the shank's limbs fail
        while the thigh's and the foot's hold the frame's total up, and the knee then follows
        the foot through two unknown ankle DOFs (docs/tracker.md, "Clothing")."""
        m = self.model
        parts = {p for p, dofs in enumerate(m.part_dofs) if set(dofs) & set(self._required)}
        found: dict[int, int] = {}
        for e in list(point_matches) + list(edge_matches):
            i = m.part_index(e.part)
            found[i] = found.get(i, 0) + 1
        for p in sorted(parts):
            n = looked_for.get(p, 0) + self._points_looked_for.get(p, 0)
            if not n:
                why.append(f"nothing of {m.part_names[p]} in view")
                return False
            if found.get(p, 0) < self.config.min_match_fraction * n:
                why.append(f"{found.get(p, 0)} of the {n} points and limbs of "
                           f"{m.part_names[p]} found")
                return False
        return True

    def _measures_required(self, frame: int, matches, others, state: FrameState,
                           why: list[str], n_points: int | None = None) -> bool:
        """Whether this frame's own matches observe the required DOFs, even without any one of
        them.

        The posterior sigmas :meth:`_informed` reads include the motion model and the one-sided
        limit priors: a frame whose matches miss the segment a required DOF moves (a shank with
        no limb left on skin in front of the bicycle) still inherits a few degrees from the
        prediction, and a DOF pinned at its limit looks known to the limit prior's sigma; a pose
        drifting 60 deg off was reported ``tracked`` (docs/tracker.md, "Clothing"). Here the
        measurement factors alone (``matches``: the frame factor of the texture points and
        limbs; ``others``: the keypoints; no motion model, no hold), with the DOF limits as uniform priors (variance width² / 12: what is known
        without a measurement) and a flat prior on the root pose (1 rad, 1 m), give each
        required DOF's sigma; and again with each point or limb left out in turn (a match that
        alone carries a DOF cannot be checked by the others: one wrong limb would be the
        answer). Above :attr:`TrackerConfig.max_dof_sigma_deg` the frame is not ``tracked``.

        With ``n_points`` (the texture point matches that come first in ``matches[0]``, 2 rows
        each) and a tracker that uses texture points, each required DOF must also be measured
        without the limbs. A limb is a segment's outline: to first order it does not change
        when the segment turns about its own long axis, so a knee measured by its limbs alone
        is measured only conditionally on its internal rotation and varus, which the outline
        lets trade with the flexion. On jeans (seed 0, 640x480) with the point list run down
        to 9..1 matches, the internal rotation slid 4 -> 44 deg off over frames 187-192 at a
        linear sigma of 1-3 deg; at frame 192 (1 point, 18 limbs) the flexion was 12 deg off,
        reported tracked, and the points born on that pose kept it off for 400 frames
        (docs/tracker.md, "Clothing"). Without the limbs its flexion sigma was 46 deg.
        """
        c = self.config
        k = self.model.n_dofs
        factors = list(matches) + list(others)
        if not k or not len(self._required) or not factors:
            return True
        lo, hi = self.model.widened_limits(0.0)
        width = np.where(np.isfinite(hi - lo), hi - lo, np.pi)
        values = gtsam.Values()
        values.insert(X(frame), state.pose)
        values.insert(Q(frame), np.asarray(state.dofs, float))
        order = gtsam.Ordering()
        order.push_back(X(frame))
        order.push_back(Q(frame))
        d = 6 + k
        H = np.diag(np.concatenate([np.ones(6), 12.0 / width ** 2]))
        rows = None  # the frame factor's whitened rows, 2 per point or limb
        try:
            for f in factors:
                g = gtsam.GaussianFactorGraph()
                g.push_back(f.linearize(values))
                A = g.jacobian(order)[0][:, :d]
                if A.shape[1] < d:  # a factor on the pose only
                    A = np.pad(A, ((0, 0), (0, d - A.shape[1])))
                H = H + A.T @ A
                if matches and f is matches[0]:
                    rows = A
        except RuntimeError:
            why.append("its matches do not determine the required DOFs")
            return False
        lim = np.array([np.radians(c.max_dof_sigma_deg) if dd.type == "rotation"
                        else c.max_dof_sigma_deg / 100.0 for dd in self.model.dofs])
        req = 6 + self._required
        worst = np.sqrt(np.maximum(np.diag(np.linalg.inv(H))[req], 0.0))
        left_out = None
        if rows is not None and rows.shape[0] >= 4:
            for j in range(0, rows.shape[0] - 1, 2):
                a = rows[j:j + 2]
                try:
                    sd = np.sqrt(np.maximum(np.diag(np.linalg.inv(H - a.T @ a))[req], 0.0))
                except np.linalg.LinAlgError:
                    sd = np.full(len(req), np.inf)
                if np.any(sd > worst):
                    worst, left_out = np.maximum(worst, sd), j // 2
        bad = [n for n, i in enumerate(self._required) if not worst[n] <= lim[i]]
        if bad:
            i = int(self._required[bad[0]])
            why.append(f"its matches measure {self.model.dof_names[i]} to "
                       f"{self.model.format_dof(i, worst[bad[0]])} only"
                       + ("" if left_out is None else " without one of them"))
            return False
        if n_points is not None and rows is not None and c.n_points > 0 \
                and rows.shape[0] >= 2 * int(n_points):
            pts = rows[:2 * int(n_points)]
            req_i = self._required
            try:
                sd = np.sqrt(np.maximum(np.diag(np.linalg.inv(
                    H - rows.T @ rows + pts.T @ pts))[6 + req_i], 0.0))
            except np.linalg.LinAlgError:
                sd = np.full(len(req_i), np.inf)
            bad = [n for n, i in enumerate(req_i) if not sd[n] <= lim[i]]
            if bad:
                i = int(req_i[bad[0]])
                why.append(f"its texture points measure {self.model.dof_names[i]} to "
                           f"{self.model.format_dof(i, sd[bad[0]])} only (a limb does not "
                           "see its segment turn about its axis)")
                return False
        return True

    def _plausible(self, state: FrameState, kp, mask, pred: FrameState | None,
                   why: list[str]) -> bool:
        """Whether an estimate may enter the filter: DOFs inside their (widened) limits,
        within :attr:`TrackerConfig.max_innovation` of the prediction, keypoints within their
        sigmas, and the rendered model on the person mask. A refusal's reason goes to ``why``.
        """
        c = self.config
        bad = self.model.limit_violations(state.dofs, c.dof_limit_margin_deg)
        if bad:
            why.append(bad[0])
            return False
        if pred is not None and pred.covariance is not None:
            d = 6 + self.model.n_dofs
            delta = np.concatenate([pred.pose.localCoordinates(state.pose),
                                    state.dofs - pred.dofs])
            P = pred.covariance[:d, :d]
            try:
                m2 = float(delta @ np.linalg.solve(P, delta))
            except np.linalg.LinAlgError:
                m2 = np.inf
            if not m2 <= c.max_innovation ** 2:
                why.append(f"a pose change of {np.sqrt(m2):.1f} sigmas from the prediction")
                return False
        if kp and not self.keypoints.agree(kp, state.pose, state.dofs):
            e = self.keypoints.normalized_errors(kp, state.pose, state.dofs)
            why.append(f"keypoint {kp[int(np.argmax(e))].name} {e.max():.1f} sigmas off")
            return False
        if mask is not None:
            r = render(self.model, self.camera, state.pose, state.dofs)
            self._rendered = (state, r)  # step() reuses it when this state is kept
            if not self.silhouette.agree(r.mask, mask):
                f = self.silhouette.inside_fraction(r.mask, mask)
                why.append(f"only {100 * f:.0f} % of the model on the person mask")
                return False
        return True

    def _render_state(self, state: FrameState):
        """The rendering of a state (the one :meth:`_plausible` made of it, if any)."""
        cached = self._rendered
        self._rendered = None
        if cached is not None and cached[0] is state:
            return cached[1]
        return render(self.model, self.camera, state.pose, state.dofs)

    def _anchor(self, frame: int, pred: FrameState, kp, start=None, factors=None
                ) -> tuple[gtsam.Pose3, np.ndarray]:
        """The prediction corrected by the keypoints alone (the centre of this frame's searches).

        Solves the prediction's Gaussian on (pose, DOFs) with the keypoint factors and the DOF
        limits as soft priors; returns the prediction itself if that fails.
        """
        from monotrack.solve import dof_prior_factors

        k = self.model.n_dofs
        d = 6 + k
        graph = gtsam.NonlinearFactorGraph()
        try:
            graph.push_back(_gaussian_prior_factor(
                [X(frame)] + ([Q(frame)] if k else []), [6] + ([k] if k else []),
                FrameState(pred.pose, pred.dofs, None, pred.covariance[:d, :d])))
        except np.linalg.LinAlgError:  # a covariance that is not positive definite
            return pred.pose, pred.dofs
        for f in (self.keypoints.factors(kp, X(frame), Q(frame)) if factors is None
                  else factors):
            graph.push_back(f)
        if k:
            for f in dof_prior_factors(self.model, Q(frame), "limits"):
                graph.push_back(f)
        values = gtsam.Values()
        p0, q0 = (pred.pose, pred.dofs) if start is None else start
        values.insert(X(frame), p0)
        if k:
            values.insert(Q(frame), np.asarray(q0, float))
        try:
            r = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()
        except RuntimeError:
            return pred.pose, pred.dofs
        return r.atPose3(X(frame)), (r.atVector(Q(frame)) if k else np.zeros(0))

    def step(self, frame: int, image: np.ndarray, detection=None) -> FrameResult:
        """Track one frame (after :meth:`initialize`).

        Parameters
        ----------
        frame : int
        image : ndarray, shape (H, W), uint8
        detection : monotrack.detect.PersonDetection, optional
            The person detector's output on this frame: its keypoints become factors (and
            centre the searches), its mask selects limb edges and texture points.
        """
        if self.points is None:
            raise InputError("initialize() the tracker on the first frame before step()",
                             field="frame")
        t0 = _time.perf_counter()
        c = self.config
        pred = self.estimator.predict(frame)
        digest = _image_digest(image)
        repeated = digest == self._previous_image
        self._previous_image = digest
        if repeated and c.skip_repeated_frames:
            return self._unmeasured(frame, t0, "the frame repeats the previous one (a frozen "
                                               "or duplicated frame): not a measurement")
        mask = self._use_detection(detection)
        kp = self.keypoints.matches(detection) if self.keypoints is not None else []
        self._watch_view(frame, kp, pred.pose)
        centre = pred
        if kp and not self.view.displaced:  # no re-initialisation on a displaced view
            if frame - self._last_good >= c.reinit_after:
                r = self._reinitialize(frame, image, t0, detection, kp)
                if r is not None:
                    return r
                if self._ambiguous:
                    # two different poses fit alike: this frame measures nothing (the next
                    # one tries again), rather than a guess reported as tracked
                    reason = f"the re-initialisation is ambiguous: {self._ambiguous}"
                    self._ambiguous = None
                    return self._unmeasured(frame, t0, reason)
        kp_factors = self.keypoints.factors(kp, X(frame), Q(frame)) if kp else []
        if kp:
            a_pose, a_dofs = self._anchor(frame, pred, kp, factors=kp_factors)
            centre = FrameState(a_pose, a_dofs, pred.velocity, pred.covariance)
        around_displaced = not kp and self.view.displaced and self._probe_at is not None
        if around_displaced:
            # the body in the displaced view, where it was last found: the prediction drifts
            # while nothing is measured, and a search around it can fit the displaced image
            # at a wrong pose (a false return); the view's return is a step back from there
            centre = FrameState(*self._probe_at, pred.velocity, pred.covariance)
        kin = self.model.kinematics(centre.pose, centre.dofs)
        depth = self._last_rendering.depth if self._last_rendering is not None else None
        # wide search while the velocity is not known yet, or after an unmeasured frame
        early = frame - self._first_frame <= 1 or self._last_good < frame - 1
        pm, n_pt_tried, tracks = self._point_matches(
            image, kin, c.start_search_half if early else c.search_half)
        em, n_limb_tried = self.limbs.matches(image, kin, depth, 2.0 if early else 1.0, mask)
        looked_for = dict(self.limbs.looked_for)
        n_found = len(pm) + len(em)
        edge_sigmas = self._edge_sigmas(em)   # of every limb found (the gate keeps inliers)
        pm, em, loc, kept = self._gate(pm, em, centre)
        tracks = [tracks[i] for i in kept]
        quality_ok = self._quality(pm, em, loc, n_found, n_pt_tried + n_limb_tried, edge_sigmas)
        if quality_ok and kp and loc is not None and not self.keypoints.agree(
                kp, loc.cam_T_model, loc.dofs):
            self.log.append(f"frame {frame}: points and limbs disagree with the keypoints; "
                            "not used")
            quality_ok = False
        watched, probe, was_displaced = (loc if quality_ok else None), False, self.view.displaced
        if not quality_ok and not kp:
            # no measurement and no keypoints: the body may be out of the windows because the
            # view jumped; a wider search, for the parts' view watch only
            watched = self._probe_view(frame, image, depth, mask, pred)
            probe = watched is not None
        displaced = self._watch_parts(frame, watched, pred.pose, probe)
        if not displaced:
            self._probe_at = None
        elif watched is not None:  # the body in the displaced view: where the next frame looks
            self._probe_at = (watched.cam_T_model, np.asarray(watched.dofs, float))
        # the view came back (or moved for good), seen on matches searched around the body in
        # the displaced view or on a probe: they are no measurement (searched a whole step
        # away, at the windows' edge: a 15 px return was measured 8-16 deg off in the knee),
        # but the body was found there, and a re-acquisition starts from it (the prediction
        # has drifted while nothing was measured)
        back_at = None
        if (probe or around_displaced) and was_displaced and not displaced:
            quality_ok = False
            if watched is not None:
                back_at = FrameState(watched.cam_T_model, np.asarray(watched.dofs, float),
                                     np.zeros_like(pred.velocity), pred.covariance)
        if displaced:
            # matched all the same, so that the parts see the view return
            return self._unmeasured(frame, t0, self.view.reason(frame, self._px_per_m(pred.pose)))
        factors = []
        end_held = np.zeros(0, dtype=int)
        if quality_ok:
            unseen = self._unseen_ends(pm, em, looked_for) if c.hold_unseen_ends else []
            if unseen:
                # an end part (the near foot) the frame does not show: its few matches are
                # not checked by anything; its DOFs are held and reported as not measured
                names = {self.model.part_names[p] for p in unseen}
                keep_pt = [i for i, m in enumerate(pm) if m.part not in names]
                pm, tracks = [pm[i] for i in keep_pt], [tracks[i] for i in keep_pt]
                em = [m for m in em if m.part not in names]
                end_held = self._end_dofs(unseen)
                self.log.append(f"frame {frame}: {', '.join(sorted(names))} not seen: "
                                f"{', '.join(self.model.dof_names[j] for j in end_held)} held, "
                                "reported not measured")
        if quality_ok:
            try:
                factors = frame_factors(self.model, self.camera, pm, em, X(frame), Q(frame),
                                        c.sigma_px, cam_T_model=centre.pose, dofs=centre.dofs)
            except InputError as exc:  # a degenerate match at the prediction
                self.log.append(f"frame {frame}: not measured ({exc})")
                quality_ok = False
        candidates = []
        held = self._held_factors(frame)
        if len(end_held) and self._last_good_state is not None:
            last = self._last_good_state.dofs[end_held]
            held.append(_prior_factor(Q(frame), self.model.n_dofs, end_held, last,
                                      np.full(len(end_held), np.radians(2.0))))
        if quality_ok:
            guess = (loc.cam_T_model, loc.dofs) if loc is not None else (centre.pose,
                                                                         centre.dofs)
            if len(end_held) and self._last_good_state is not None:
                q0 = np.array(guess[1], float, copy=True)
                q0[end_held] = self._last_good_state.dofs[end_held]
                guess = (guess[0], q0)
            candidates.append((factors + kp_factors + held, guess))
            meas_factors = [(factors, kp_factors, len(pm))]
        else:
            meas_factors = []
        if kp_factors:
            candidates.append((kp_factors + held, (centre.pose, centre.dofs)))
            meas_factors.append(((), kp_factors, None))
        verdict: list[str] = []
        state, chosen = self.estimator.add_frame_first_accepted(
            frame, candidates, lambda st: self._plausible(st, kp, mask, pred, verdict))
        by_matches = chosen is not None and quality_ok and chosen == 0
        if chosen is not None and not by_matches:
            pm, em, tracks = [], [], []  # keypoints alone measured the frame
        if chosen is not None:
            # measured: the filter keeps it; tracked only if it knows enough (else predicted,
            # with the reason)
            status = ("tracked" if self._informed(state, verdict)
                      and self._measures_required(frame, *meas_factors[chosen][:2], state,
                                                  verdict, meas_factors[chosen][2])
                      and (not by_matches or self._segments_seen(pm, em, looked_for, verdict))
                      else "predicted")
            self._last_good = frame
            self._last_good_state = state
            if status != "tracked":
                self.log.append(f"frame {frame}: measured, not tracked: {verdict[-1]}")
        else:
            if (frame - self._last_good >= c.reinit_after or back_at is not None) and not kp:
                r = self._reinitialize(frame, image, t0, detection, kp, start=back_at)
                if r is not None:
                    return r
                if self._ambiguous:
                    verdict.append(f"the re-initialisation is ambiguous: {self._ambiguous}")
                    self._ambiguous = None
            status = "lost" if frame - self._last_good >= c.lost_after else "predicted"
            pm, em, tracks = [], [], []
            if verdict:
                self.log.append(f"frame {frame}: not tracked: {verdict[-1]}")
        rendering = self._render_state(state)
        self._last_rendering = rendering
        if chosen is not None:
            self._renew(frame, image, rendering)
        else:
            self.points.frame = frame  # keep the renewal schedule's clock
        if chosen is None:  # the prediction: nothing was held
            end_held = np.zeros(0, dtype=int)
        return FrameResult(frame, self._reported(state, end_held), status, len(pm), len(em),
                           n_pt_tried, n_limb_tried,
                           self._rms_px(state, pm, em), pm, em, _time.perf_counter() - t0,
                           tracks, kp if chosen is not None else [],
                           "" if status == "tracked" else (verdict[-1] if verdict else
                                                           "too few consistent matches"))

    def _px_per_m(self, pose: gtsam.Pose3) -> float:
        """Pixels per metre at the root's depth (``fx / Z``; NaN behind the camera)."""
        z = float(np.asarray(pose.translation())[2])
        return self.camera.fx / z if z > 0 else float("nan")

    def _watch_view(self, frame: int, kp, pose: gtsam.Pose3) -> bool:
        """Give this frame's keypoints to the view watch (:attr:`TrackerConfig.watch_view`);
        log what happened to the view; whether the view is displaced (not a measurement)."""
        self._view_seen = frame
        if not self.config.watch_view:
            return False
        return self._view_event(frame, self.view.observe(frame, kp, self._px_per_m(pose),
                                                         "keypoints"))

    def _view_event(self, frame: int, event: str | None) -> bool:
        """Log a view watch's event; whether the view is displaced."""
        j = self.view.last_jump
        who = j.get("what", "") if j else ""
        if event == "jumped":
            o = j["offset"]
            self.log.append(
                f"frame {frame}: the view jumped by ({o[0]:+.1f}, {o[1]:+.1f}) px: {who}'s "
                f"apparent acceleration ({', '.join(f'{a:.1f}' for a in j['accel'])}"
                f" px/frame²) beyond a body's ({', '.join(f'{b:.1f}' for b in j['bound'])}: "
                f"{self.config.view_jump_accel:g} m/s² at {j['mm_per_px']:.2f} mm/px plus "
                f"{self.config.view_jump_sigmas:g} sigmas); a knocked camera, not a body move"
                + (f" (found by a search {self.config.view_probe_px:g} px wide, the usual one "
                   "having found nothing; every part jumped by one image vector)"
                   if j.get("probe") else ""))
        elif event == "returned":
            self.log.append(f"frame {frame}: the view returned (a jump of "
                            f"({j['offset'][0]:+.1f}, {j['offset'][1]:+.1f}) px back, seen by "
                            f"{who})")
        elif event == "not a step":
            self.log.append(f"frame {frame}: the jump of frame {j['frame']} goes on as a change of "
                            f"{who}'s velocity, not a step of the view: not a knocked camera")
        elif event == "moved":
            o = j["offset"]
            self.log.append(
                f"frame {frame}: the view has stayed displaced by ({o[0]:+.0f}, {o[1]:+.0f}) px "
                f"since frame {j['frame']}: taken as a camera that moved for good; the tracker "
                "re-acquires in the new view (poses from here on are in the moved camera's "
                "frame, not the calibrated one's)")
        return self.view.displaced

    def _quality(self, pm, em, loc, n_found: int, n_tried: int, edge_sigmas) -> bool:
        """Whether a frame's gated matches measure it (compare ViSP's projection-error test):
        enough matches, most of them consistent with one pose, enough of what was looked for,
        and a small image residual at that pose (``loc``)."""
        c = self.config
        n_obs = len(pm) + len(em)
        ok = (n_obs >= c.min_observations and n_obs >= c.min_inlier_fraction * max(n_found, 1)
              and n_obs >= c.min_match_fraction * max(n_tried, 1))
        if ok and loc is not None:
            npt = len(loc.point_residuals_m)
            keep = loc.weights >= c.inlier_weight
            r2 = np.concatenate([np.sum(loc.point_residuals_px ** 2, axis=1)[keep[:npt]],
                                 np.sum(loc.edge_residuals_px ** 2, axis=1)[keep[npt:]] / 2
                                 * (c.sigma_px / edge_sigmas[keep[npt:]]) ** 2])
            ok = bool(np.sqrt(np.mean(r2)) <= c.max_rms_px)
        return ok

    def _probe_view(self, frame: int, image: np.ndarray, depth, mask, pred: FrameState):
        """The gated localisation of a search :attr:`TrackerConfig.view_probe_px` wide (points
        and limbs) around the prediction ``pred`` — while the view is displaced, around the
        body's pose in it where the parts were last found — when it passes the frame's quality test; None
        when there is no probe to make (watch off, no such step visible to the parts' test)
        or it finds nothing. Only for the view watch: it draws no random number and leaves
        the frame's bookkeeping (what was looked for) as it was."""
        c = self.config
        if not (c.watch_view and c.view_probe_px > 0 and self.view.reaches(
                frame, c.view_probe_px, self._px_per_m(pred.pose), "parts")):
            return None
        centre = pred
        if self.view.displaced and self._probe_at is not None:
            centre = FrameState(*self._probe_at, pred.velocity, pred.covariance)
        kin = self.model.kinematics(centre.pose, centre.dofs)
        rng_state = self.rng.bit_generator.state
        looked = (self._points_looked_for, self.limbs.looked_for)
        try:
            pm, n_pt, _ = self._point_matches(image, kin, int(round(c.view_probe_px)))
            em, n_limb = self.limbs.matches(image, kin, depth,
                                            c.view_probe_px / c.limb_search_half, mask)
            n_found = len(pm) + len(em)
            edge_sigmas = self._edge_sigmas(em)
            pm, em, loc, _ = self._gate(pm, em, centre)
            ok = loc is not None and self._quality(pm, em, loc, n_found, n_pt + n_limb,
                                                   edge_sigmas)
        finally:
            self.rng.bit_generator.state = rng_state
            self._points_looked_for, self.limbs.looked_for = looked
        return loc if ok else None

    def _watch_parts(self, frame: int, loc, pose: gtsam.Pose3, probe: bool = False) -> bool:
        """Give the view watch of the parts this frame's measured pose (the gated
        localisation ``loc``, or None; ``probe``: of :meth:`_probe_view`, not a measurement);
        log what happened; whether the view is displaced."""
        if not self.config.watch_view:
            return False
        obs = []
        if loc is not None:
            kin = self.model.kinematics(loc.cam_T_model, loc.dofs)
            pix, ok = self.camera.project(np.asarray(kin.cam_T_parts)[:, :3, 3])
            # the measured parts only: a lower body's far leg is held, not seen
            obs = [_Observed(self.model.part_names[i], pix[i], self.config.sigma_px)
                   for i in self._measured if ok[i]]
        return self._view_event(frame, self.view.observe(frame, obs, self._px_per_m(pose),
                                                         "parts", probe=probe))

    def _unmeasured(self, frame: int, t0: float, reason: str) -> FrameResult:
        """A frame that measures nothing: the prediction, ``predicted`` or ``lost``."""
        c = self.config
        self._use_detection(None)
        state, _ = self.estimator.add_frame_first_accepted(frame, [], lambda st: False)
        status = "lost" if frame - self._last_good >= c.lost_after else "predicted"
        self._last_rendering = self._render_state(state)
        self.points.frame = frame  # keep the renewal schedule's clock
        self.log.append(f"frame {frame}: not tracked: {reason}")
        return FrameResult(frame, self._reported(state), status, 0, 0, 0, 0, float("nan"), [], [],
                           _time.perf_counter() - t0, [], [], reason)

    def _reinitialize(self, frame: int, image: np.ndarray, t0: float, detection=None,
                      kp=(), start: FrameState | None = None) -> FrameResult | None:
        """Re-register after a loss; None when it does not hold.

        The first-frame procedure (limbs under a prior, then new points) runs from the last
        tracked state with the wider :attr:`TrackerConfig.reinit_sigma` — or, when keypoints
        are detected, from the last good pose moved onto them (the leg is re-found where the
        detector sees it), and from that start tilted by ±:attr:`TrackerConfig.reinit_tilt`
        (the start whose limbs fit clearly best is kept); it is accepted when the frame comes
        out ``tracked`` with enough limbs (or agreeing keypoints) and an RMS residual under
        :attr:`TrackerConfig.max_rms_px`, and not when two starts end far apart with limbs that
        fit alike (``self._ambiguous`` says why); else the previous filter and points are kept.
        ``start``: from there instead of the last tracked state (the pose a view's return was
        found at, :meth:`_probe_view`).
        """
        good = self._last_good_state if start is None else start
        if good is None:
            return None
        saved = (self.estimator, self.points, self._last_rendering, self._first_frame,
                 self._last_good, self._last_good_state)
        n_log = len(self.log)

        def restore():
            (self.estimator, self.points, self._last_rendering, self._first_frame,
             self._last_good, self._last_good_state) = saved
            del self.log[n_log:]  # the failed attempt's lines

        self._ambiguous = None
        try:
            r = self._reinitialize_from(frame, image, t0, detection, kp, good, saved[4],
                                        "near the last good pose" if start is None else
                                        "where the body was found on the view's return")
        except BaseException:
            restore()
            raise
        if r is None:
            restore()
            if self._ambiguous:
                self.log.append(f"frame {frame}: the re-initialisation is ambiguous: "
                                f"{self._ambiguous}")
        return r

    @staticmethod
    def _vertices_of(model: ArticulatedModel, part: str) -> np.ndarray:
        return np.asarray(model.parts[part].mesh.vertices, float)

    def _reacquire_prior(self, frame: int, good: FrameState) -> FrameState:
        """The prior of a re-initialisation's keypoint anchor: the last good pose and DOFs.

        Covariance: the root's rotation as the last good state knew it plus
        :attr:`TrackerConfig.reinit_rotation_sigma` (each axis); its translation and the DOFs
        as the prediction knows them (what the motion allows: the keypoints re-place the leg
        and the DOFs' limits bound the knee). Not the prediction's rotation covariance: a
        constant-velocity model's uncertainty grows without bound (rotation sigmas of hundreds
        of degrees after a second unseen), which leaves the rotations the keypoints do not
        see to the solver's path.
        """
        pred = self.estimator.predict(frame)
        d = 6 + self.model.n_dofs
        P = np.zeros((d, d))
        P[:3, :3] = (good.covariance[:3, :3] if good.covariance is not None else 0.0) \
            + np.radians(self.config.reinit_rotation_sigma) ** 2 * np.eye(3)
        P[3:, 3:] = pred.covariance[3:d, 3:d]
        dofs0 = np.asarray(good.dofs, float)
        if self._limits is not None:
            dofs0 = np.clip(dofs0, *self._limits)
        return FrameState(good.pose, dofs0, None, P)

    def _tilted(self, pose: gtsam.Pose3, degrees: float) -> gtsam.Pose3:
        """``pose`` with the root tilted by ``degrees`` about its out-of-plane axis (through
        the root part's centroid, perpendicular to its long axis and to the line of sight):
        the rotation keypoints and a silhouette see least."""
        R = pose.rotation().matrix()
        t = np.asarray(pose.translation(), float)
        centre = R @ self._root_centroid + t
        axis = np.cross(R @ self._root_axis, centre)
        n = np.linalg.norm(axis)
        if not n > 0:
            return pose
        Ra = gtsam.Rot3.AxisAngle(gtsam.Point3(*(axis / n)), np.radians(degrees)).matrix()
        return gtsam.Pose3(gtsam.Rot3(Ra @ R), gtsam.Point3(*(Ra @ (t - centre) + centre)))

    def _reinitialize_from(self, frame, image, t0, detection, kp, good, last_good,
                           where="near the last good pose"):
        """:meth:`_reinitialize`'s attempt; None when it does not hold (the caller restores)."""
        c = self.config
        tilts = (0.0, c.reinit_tilt, -c.reinit_tilt) if c.reinit_tilt > 0 else (0.0,)
        starts = [(self._tilted(good.pose, a) if a else good.pose, good.dofs) for a in tilts]
        if kp:
            # each start moved onto the keypoints (the leg is re-found where the detector sees
            # it), its rotation held near the start's (what the keypoints do not see)
            anchored = []
            for pose0, _ in starts:
                prior = self._reacquire_prior(frame, FrameState(pose0, good.dofs, good.velocity,
                                                                good.covariance))
                anchored.append(self._anchor(frame, prior, kp))
            P = prior.covariance
            starts = anchored
        (start_pose, start_dofs), others = starts[0], starts[1:]
        sigma = c.reinit_sigma
        if kp and c.reinit_keeps_uncertainty:
            # the keypoints re-place the leg, but its position is not known better than the
            # prediction knew it (else a re-initialised frame looks known to reinit_sigma)
            pos = float(np.sqrt(max(np.linalg.eigvalsh(P[3:6, 3:6]).max(), 0.0)))
            sigma = (sigma[0], max(sigma[1], pos), sigma[2])
        r = self.initialize(frame, image, start_pose, start_dofs, sigma=sigma,
                            search_factor=c.reinit_search_factor, detection=detection,
                            alternatives=others)
        if self._ambiguous:
            return None
        limbs_ok = (r.n_limbs >= c.min_observations and r.rms_px <= c.max_rms_px
                    and r.n_limbs >= 2 * c.min_match_fraction * max(r.n_limbs_tried, 1))
        # accepted when its limbs hold, or when its keypoints measured it (then it may still
        # be only `predicted`: measured, but not knowing its depth well enough)
        if (r.status == "tracked" and limbs_ok) or r.n_keypoints:
            r.seconds = _time.perf_counter() - t0
            self.log.append(f"frame {frame}: lost since frame {last_good + 1}; re-initialised on "
                            f"{r.n_limbs} limbs" + (f" and {r.n_keypoints} keypoints"
                                                    if r.n_keypoints else "")
                            + " " + where)
            return r
        return None

    def run(self, frames: Iterable[tuple[int, np.ndarray]], cam_T_model: gtsam.Pose3,
            dofs: np.ndarray, pixels: np.ndarray | None = None,
            on_frame: Callable[[FrameResult], None] | None = None,
            detections=None) -> list[FrameResult]:
        """Track a whole sequence of ``(index, image)`` from the operator's first-frame pose.

        ``detections``, optional: a callable ``detections(index) -> PersonDetection or None``
        (e.g. :meth:`monotrack.detect.DetectionTrack.detection`).
        """
        results = []
        for i, (k, image) in enumerate(frames):
            det = detections(k) if detections is not None else None
            r = (self.initialize(k, image, cam_T_model, dofs, pixels, detection=det) if i == 0
                 else self.step(k, image, det))
            results.append(r)
            if on_frame is not None:
                on_frame(r)
        return results

    def config_dict(self) -> dict:
        return asdict(self.config)

    # ------------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        """Everything needed to continue from the last frame exactly, as plain data (dicts,
        lists, tuples, numbers, strings, numpy arrays: :func:`monotrack.io.save_state`).

        Holds the filter's last posterior, the point list (payloads, ids, renewal schedule),
        the random generator's state and the bookkeeping; the Z-buffer is rebuilt on load
        (rendering is deterministic).
        """
        est = self.estimator
        if est.mode != "filter":
            raise InputError("checkpoints are for the filter (smoothing runs afterwards)",
                             field="mode")
        last = est._frames[-1]
        st = est._filtered[last]
        pl = self.points
        return {"frame": last, "pose": st.pose.matrix(), "dofs": st.dofs,
                "velocity": st.velocity, "covariance": st.covariance,
                "status": est._status[last],
                "points": [(p.id, _point_data(p.data), p.born, p.expires) for p in pl.points],
                "points_next_id": pl._next_id, "points_frame": pl.frame,
                "lifetime": pl.lifetime, "rng": self.rng.bit_generator.state,
                "last_good": self._last_good, "first_frame": self._first_frame,
                "last_good_state": None if self._last_good_state is None else (
                    self._last_good_state.pose.matrix(), self._last_good_state.dofs,
                    self._last_good_state.velocity, self._last_good_state.covariance),
                "config": asdict(self.config), "dof_names": self.model.dof_names,
                "keypoints": None if self.keypoints is None else self.keypoints.state(),
                "previous_image": self._previous_image,
                "required": [self.model.dof_names[i] for i in self._required],
                "measured": [self.model.part_names[i] for i in self._measured],
                "view": self.view.state(),
                "probe_at": None if self._probe_at is None else (
                    self._probe_at[0].matrix(), self._probe_at[1])}

    def load_state_dict(self, d: dict) -> None:
        """Continue from :meth:`state_dict` (the same model, camera and config)."""
        from monotrack.features._pointlist import TrackedPoint

        if d["dof_names"] != self.model.dof_names:
            raise InputError("the checkpoint is of another model", field="dof_names")
        saved = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d["config"].items()}
        # settings added since the checkpoint was written had their defaults then
        saved = {**asdict(TrackerConfig()), **saved}
        if saved != asdict(self.config):
            raise InputError("the checkpoint was written with other tracker settings; resume "
                             "with the same options", field="config")
        pose = gtsam.Pose3(d["pose"])
        state = FrameState(pose, np.asarray(d["dofs"]), np.asarray(d["velocity"]),
                           np.asarray(d["covariance"]))
        self.estimator.restore(d["frame"], state, d["status"])
        pl = PointList([], lifetime=d["lifetime"], start_frame=d["points_frame"])
        pl._stack = [TrackedPoint(i, _point_from_data(data), born, exp)
                     for i, data, born, exp in d["points"]]
        pl._next_id = d["points_next_id"]
        self.points = pl
        self.rng.bit_generator.state = d["rng"]
        self._last_good = d["last_good"]
        self._first_frame = d["first_frame"]
        g = d["last_good_state"]
        self._last_good_state = None if g is None else FrameState(gtsam.Pose3(g[0]), *g[1:])
        self._last_rendering = render(self.model, self.camera, pose, state.dofs)
        if self.keypoints is not None:
            self.keypoints.load_state(d.get("keypoints"))
        self._previous_image = d.get("previous_image")
        if d.get("required"):  # a lower body's near knee, chosen at the first frame
            self._required = np.array([self.model.dof_index(n) for n in d["required"]],
                                      dtype=int)
            self._measured = [self.model.part_index(n) for n in d.get("measured", [])] or \
                self._measured
            self._set_held()
        self.view.load_state(d.get("view"))
        p = d.get("probe_at")
        self._probe_at = None if p is None else (gtsam.Pose3(np.asarray(p[0], float)),
                                                 np.asarray(p[1], float))
        self._view_seen = int(d["frame"])
