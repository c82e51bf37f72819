"""The joint front end of a rig: every view matched around the shared prediction, one graph.

:class:`RigTracker` holds one :class:`~monotrack.track.Tracker` per camera for its front end
only (its texture-point list, its limb modality, its gating and quality checks, its renewal of
points) and one world-frame :class:`~monotrack.track.SequenceEstimator`. Per rig frame ``k``:

1. the estimator predicts ``world_T_model`` and the DOFs;
2. each view carries the prediction into its frame (``cam_T_world_i · world_T_model``), matches
   its texture points and limbs around it, gates them (robust localisation in that view) and
   judges them (:meth:`Tracker._quality`); a view that has no image for the frame (dropped) or
   whose matches do not pass adds nothing;
3. all passing views' factors (on ``X(k)`` through their ``cam_T_world``) are solved together
   with the motion prior: one filtered world estimate;
4. each view renders that estimate in its frame and renews its points there: a view's new
   points are born at the joint estimate, not at a pose of its own.

The first frame: each view registers its limbs from the operator's pose (its monocular
:meth:`Tracker.initialize`); their limbs are then solved jointly under the operator's prior,
and every view takes its first points at that joint pose.

What this front end does not do yet (docs/rig.md): keypoints (detections), the
re-initialisation after a loss, the displaced-view watch, the lower body's near-leg logic and
held DOFs; the per-frame status is ``tracked`` when at least one view measured the frame,
``predicted`` otherwise (the monocular tracker's extra checks on what a frame measures are not
applied).
"""

from __future__ import annotations

import dataclasses
import json
import time as _time
from pathlib import Path

import numpy as np

from monotrack.camera import Rig
from monotrack.errors import InputError
from monotrack.io import InitialPose, open_video
from monotrack.io._outputs import output_dir, save_npy, write_text
from monotrack.model import ArticulatedModel
from monotrack.track._estimator import FrameState, SequenceEstimator
from monotrack.track._tracker import Tracker, TrackerConfig

__all__ = ["RigTracker", "track_rig_joint"]


@dataclasses.dataclass
class ViewFrame:
    """What one view contributed to a rig frame."""

    measured: bool
    point_matches: list
    edge_matches: list
    point_tracks: list
    n_points_tried: int = 0
    n_limbs_tried: int = 0


class RigTracker:
    """Frame-by-frame tracking of one body by all cameras of a rig (module docstring).

    Parameters
    ----------
    model : ArticulatedModel
    rig : Rig
    fps : float
    config : TrackerConfig, optional
        The settings of every view's front end and of the motion model.
    """

    def __init__(self, model: ArticulatedModel, rig: Rig, fps: float,
                 config: TrackerConfig | None = None):
        self.model = model
        self.rig = rig
        self.fps = float(fps)
        self.config = (config or TrackerConfig()).validate()
        self.views = [Tracker(model, rc.camera, fps, self.config) for rc in rig.cameras]
        self.estimator: SequenceEstimator | None = None
        self._first: int | None = None
        self._last_measured = -1

    def _in_view(self, i: int, state: FrameState) -> FrameState:
        return state._replace(pose=self.rig[i].cam_T_model(state.pose))

    def initialize(self, k: int, images: list, world_T_model, dofs) -> tuple[FrameState, list]:
        """Register the first rig frame ``k`` (``images[i]``: camera i's frame, or None)."""
        from monotrack.render import render
        from monotrack.solve import frame_factors
        from monotrack.solve.motion import Q, X
        from monotrack.features import PointList

        c = self.config
        dofs = np.asarray(dofs, float)
        factors, views = [], []
        for i, (view, rc, image) in enumerate(zip(self.views, self.rig.cameras, images)):
            if image is None:
                views.append(ViewFrame(False, [], [], []))
                continue
            r = view.initialize(k + rc.frame_offset, image, rc.cam_T_model(world_T_model), dofs)
            em = r.edge_matches
            if len(em) >= c.min_observations:
                factors += frame_factors(self.model, rc.camera, (), em, X(k), Q(k), c.sigma_px,
                                         cam_T_model=r.state.pose, dofs=r.state.dofs,
                                         cam_T_world=rc.cam_T_world)
            views.append(ViewFrame(bool(len(em) >= c.min_observations), [], em, [], 0,
                                   r.n_limbs_tried))
        prior = c.operator_prior(world_T_model, dofs)
        self.estimator = SequenceEstimator(self.model.n_dofs, 1.0 / self.fps,
                                           c.accel_sigmas(self.model.n_dofs), prior=prior)
        state = self.estimator.add_frame(k, factors, initial_guess=(world_T_model, dofs))
        # every view takes its first points at the joint pose
        for i, (view, rc, image) in enumerate(zip(self.views, self.rig.cameras, images)):
            if image is None:
                continue
            s = self._in_view(i, state)
            rendering = render(self.model, rc.camera, s.pose, s.dofs)
            pts = view._new_points_at(image, rendering, view._select(image, rendering,
                                                                     c.n_points),
                                      k + rc.frame_offset)
            view.points = PointList(pts, lifetime=c.lifetime, start_frame=k + rc.frame_offset)
            view._last_rendering = rendering
            view._last_good = k + rc.frame_offset
            view._last_good_state = s
        self._first = k
        self._last_measured = k if factors else k - 1
        return state, views

    def step(self, k: int, images: list) -> tuple[FrameState, list, bool]:
        """Track rig frame ``k``; returns the filtered world state, each view's contribution
        and whether any view measured the frame."""
        from monotrack.solve import frame_factors
        from monotrack.solve.motion import Q, X

        c = self.config
        pred = self.estimator.predict(k)
        early = k - self._first <= 1 or self._last_measured < k - 1
        factors, views = [], []
        for i, (view, rc, image) in enumerate(zip(self.views, self.rig.cameras, images)):
            if image is None:
                views.append(ViewFrame(False, [], [], []))
                continue
            centre = self._in_view(i, pred)
            kin = self.model.kinematics(centre.pose, centre.dofs)
            depth = view._last_rendering.depth if view._last_rendering is not None else None
            pm, n_pt, tracks = view._point_matches(
                image, kin, c.start_search_half if early else c.search_half)
            em, n_limb = view.limbs.matches(image, kin, depth, 2.0 if early else 1.0, None)
            n_found = len(pm) + len(em)
            edge_sigmas = view._edge_sigmas(em)
            pm, em, loc, kept = view._gate(pm, em, centre)
            tracks = [tracks[j] for j in kept]
            ok = view._quality(pm, em, loc, n_found, n_pt + n_limb, edge_sigmas)
            f_i = []
            if ok:
                try:
                    f_i = frame_factors(self.model, rc.camera, pm, em, X(k), Q(k), c.sigma_px,
                                        cam_T_model=centre.pose, dofs=centre.dofs,
                                        cam_T_world=rc.cam_T_world)
                except InputError:
                    ok = False
            if not ok:
                pm, em, tracks = [], [], []
            factors += f_i
            views.append(ViewFrame(bool(f_i), pm, em, tracks, n_pt, n_limb))
        state = self.estimator.add_frame(k, factors, initial_guess=(pred.pose, pred.dofs))
        measured = bool(factors)
        if measured:
            self._last_measured = k
        for i, (view, rc, image) in enumerate(zip(self.views, self.rig.cameras, images)):
            if image is None:
                continue
            s = self._in_view(i, state)
            rendering = view._render_state(s)
            view._last_rendering = rendering
            if measured:
                view._renew(k + rc.frame_offset, image, rendering)
            else:
                view.points.frame = k + rc.frame_offset
        return state, views, measured


def _lockstep(readers, starts, end_rig, k0):
    """Yield ``(k, [image or None per view])`` for rig frames from ``k0`` (view i's frame
    ``k + offset_i``), until every view has ended."""
    its = [r.frames(s) for r, s in zip(readers, starts)]
    heads = [next(it, None) for it in its]
    offs = [s - k0 for s in starts]
    k = k0
    while any(h is not None for h in heads) and (end_rig is None or k < end_rig):
        images = []
        for i in range(len(its)):
            want = k + offs[i]
            while heads[i] is not None and heads[i][0] < want:
                heads[i] = next(its[i], None)
            if heads[i] is not None and heads[i][0] == want:
                images.append(heads[i][1])
                heads[i] = next(its[i], None)
            else:
                images.append(None)
        yield k, images
        k += 1


def track_rig_joint(videos, rig: Rig, model: ArticulatedModel, init: InitialPose,
                    out: str | Path, *, fps: float, start: int | None = None,
                    end: int | None = None, config: TrackerConfig | None = None,
                    progress: bool = True) -> list[dict]:
    """Run :class:`RigTracker` over the videos; write each view's folder in the format of
    ``monotrack track`` (``poses.csv``: the joint estimate carried into that camera's frame,
    ``matches/`` in that camera's frame numbering, ``track.json``) so that
    :func:`~monotrack.track.smooth_rig` re-solves them; returns per-view summaries."""
    from monotrack.track._rig import view_folder_names
    from monotrack.track._run import _Progress, pose_header, pose_row, save_matches
    from monotrack.transforms import rvec_tvec_from_pose3

    config = (config or TrackerConfig()).validate()
    out = Path(out)
    readers = [open_video(v) for v in videos]
    for v, r, rc in zip(videos, readers, rig.cameras):
        if (r.width, r.height) != (rc.camera.width, rc.camera.height):
            raise InputError(f"camera {rc.name!r} is {rc.camera.width}x{rc.camera.height} but "
                             f"the video's frames are {r.width}x{r.height}", v)
    names = view_folder_names(rig)
    dirs = [output_dir(out / n, "--out") for n in names]
    for d in dirs:
        (d / "matches").mkdir(exist_ok=True)
    world_T_model = rig[0].world_T_model(init.cam_T_model)
    k0 = (init.frame - rig[0].frame_offset) if start is None else int(start)
    tracker = RigTracker(model, rig, fps, config)
    rows = [[",".join(pose_header(model))] for _ in rig.cameras]
    covs = [[] for _ in rig.cameras]
    counts = [{"tracked": 0, "predicted": 0, "lost": 0} for _ in rig.cameras]
    bar = _Progress(None, progress)
    t0 = _time.perf_counter()
    n = 0
    try:
        for k, images in _lockstep(readers, [k0 + rc.frame_offset for rc in rig.cameras],
                                   end, k0):
            if n == 0:
                state, views = tracker.initialize(k, images, world_T_model, init.dofs)
                measured = any(v.measured for v in views)
            else:
                state, views, measured = tracker.step(k, images)
            n += 1
            for i, (rc, v) in enumerate(zip(rig.cameras, views)):
                if images[i] is None:
                    continue
                f = k + rc.frame_offset
                s = tracker._in_view(i, state)
                status = "tracked" if v.measured else "predicted"
                counts[i][status] += 1
                save_matches(dirs[i] / "matches" / f"{f:05d}.npz", model, v.point_matches,
                             v.edge_matches, v.point_tracks)
                rows[i].append(",".join(pose_row(f, f / fps, s.pose, s.dofs, s.velocity, status,
                                                 len(v.point_matches), len(v.edge_matches),
                                                 float("nan"))))
                covs[i].append(s.covariance[:6 + model.n_dofs, :6 + model.n_dofs])
            bar.update()
    finally:
        bar.close()
    seconds = _time.perf_counter() - t0
    summaries = []
    for i, (rc, d) in enumerate(zip(rig.cameras, dirs)):
        save_npy(d / "covariance.npy", np.array(covs[i]))
        write_text(d / "poses.csv", "\n".join(rows[i]) + "\n")
        init_i = rc.cam_T_model(world_T_model)
        rvec, tvec = rvec_tvec_from_pose3(init_i)
        meta = {"format": "monotrack-rig-view/1", "mode": "filter", "filter_done": True,
                "done": True, "joint_front_end": True, "rig_camera": rc.name,
                "model_dofs": model.dof_names, "camera": rc.camera.to_dict(), "fps": fps,
                "config": dataclasses.asdict(config),
                "init": {"frame": k0 + rc.frame_offset, "rvec": rvec.tolist(),
                         "tvec": tvec.tolist(), "dofs": np.asarray(init.dofs, float).tolist()},
                "note": "poses.csv: the rig's joint filtered estimate in this camera's frame; "
                        "status: whether this view measured the frame"}
        write_text(d / "track.json", json.dumps(meta, indent=2) + "\n")
        summaries.append({"frames": sum(counts[i].values()), "status": counts[i],
                          "seconds": seconds, "frames_per_second": n / seconds if seconds
                          else 0.0})
    return summaries
