"""The same synthetic motion seen by two or more cameras: a rig sequence with its truth.

``write_rig_sequence(config, ["side", "front"], out)`` renders the configuration once per
camera placement with the existing renderer (:func:`~monotrack.synth.write_sequence`, the
config's ``view`` replaced), each into ``out/cam<i>/`` — a complete one-camera sequence folder
(frames, ``camera.json``, ``truth.csv`` in that camera's frame, ``init.json``, ``meta.json``) —
and writes beside them:

- ``rig.json``: the cameras (named by their view), their intrinsics and ``cam_T_world``, the
  world being the scene's (origin at the pedal-circle centre, X forward, Y left, Z up: the
  ``world_frame`` of meta.json), every ``frame_offset`` 0 (the cameras are synchronous);
- ``truth_world.csv``: the truth as ``world_T_model`` (the columns of ``truth.csv``);
- ``init.json``: camera 0's ``init.json`` (the perturbed first pose, in camera 0's frame: the
  frame the rig tracker takes its first pose in);
- ``rig_meta.json``: the views and what differs between the folders.

Every folder uses the config's seed: the body's texture is the same in every view (one body),
and so is the sensor noise's pixel pattern (its seed is ``[seed, 1, frame]``); the images
differ, so the noise falls on other features in each view.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
from pathlib import Path

import numpy as np

from monotrack.camera import Rig, RigCamera, load_camera, save_rig
from monotrack.errors import InputError
from monotrack.synth._scenes import LEG_VIEWS
from monotrack.synth._sequence import SynthConfig, _fmt, _pose_fields, make_synthesizer, \
    write_sequence

__all__ = ["parse_rig_views", "write_rig_sequence"]


def parse_rig_views(text: str) -> list[str]:
    """``"side+front"`` -> ``["side", "front"]``: two or more distinct views of
    :data:`~monotrack.synth._scenes.LEG_VIEWS`.

    Raises
    ------
    InputError
        (field ``--rig``) An unknown view, a repeated one, fewer than two.
    """
    views = [v.strip() for v in str(text).split("+")]
    for v in views:
        if v not in LEG_VIEWS:
            raise InputError(f"expected views joined by '+' among {', '.join(LEG_VIEWS)} (such "
                             f"as side+front), got {v!r}", None, "--rig")
    if len(views) < 2:
        raise InputError(f"expected two or more views such as side+front, got {text!r}", None,
                         "--rig")
    if len(set(views)) != len(views):
        raise InputError(f"a view is repeated in {text!r}", None, "--rig")
    return views


def write_rig_sequence(config: SynthConfig, views: list[str], out_dir: str | Path,
                       overwrite: bool = False, progress: bool = False) -> dict:
    """Render ``config`` from each of ``views`` into ``out_dir/cam<i>/``, with ``rig.json``,
    ``truth_world.csv``, ``init.json`` and ``rig_meta.json`` (module docstring).

    Parameters
    ----------
    config : SynthConfig
        A two-link scene (``cycling-leg`` or ``pvc-pipes``); its ``view`` is replaced.
    views : list of str
        Two or more of ``side``, ``oblique``, ``front``, ``otherside``.
    out_dir : str or Path
    overwrite : bool
        Replace an earlier run's outputs.
    progress : bool

    Returns
    -------
    dict
        The content of ``rig_meta.json``.
    """
    if config.scene == "cyclist":
        raise InputError("the rig sequences are rendered for the two-link scenes (cycling-leg, "
                         "pvc-pipes) in this version", None, "--scene")
    views = parse_rig_views("+".join(views))
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError("exists and is not a folder", out)
    from monotrack.io._outputs import LOCK_NAME

    mine = {"rig.json", "truth_world.csv", "init.json", "rig_meta.json"} | {
        f"cam{i}" for i in range(8)}
    present = [p for p in out.iterdir() if p.name != LOCK_NAME] if out.is_dir() else []
    if any(p.name not in mine for p in present):
        raise InputError("folder holds other files than a rig sequence's", out)
    if present and not overwrite:
        raise InputError("folder is not empty (use --overwrite to replace its outputs)", out)
    out.mkdir(parents=True, exist_ok=True)
    cams, metas = [], []
    for i, view in enumerate(views):
        cfg = dataclasses.replace(config, view=view)
        sub = out / f"cam{i}"
        meta = write_sequence(cfg, sub, overwrite=overwrite, progress=progress)
        metas.append(meta)
        cams.append(RigCamera(view, load_camera(sub / "camera.json"),
                              np.array(meta["camera"]["cam_T_world"], float), 0, cfg.fps))
    scene_world = metas[0]["scene"]["world_frame"]
    save_rig(Rig(tuple(cams), float(config.fps), f"the synthetic scene's world: {scene_world}"),
             out / "rig.json")
    synth = make_synthesizer(dataclasses.replace(config, view=views[0]))
    times = synth.frame_times()
    world_T_model, dofs = synth.scene.poses(times)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["frame", "time", "rx", "ry", "rz", "tx", "ty", "tz", *synth.model.dof_names])
    for k in range(len(times)):
        w.writerow([k, _fmt(times[k]), *map(_fmt, _pose_fields(world_T_model[k])),
                    *map(_fmt, dofs[k])])
    (out / "truth_world.csv").write_text(buf.getvalue())
    (out / "init.json").write_text((out / "cam0" / "init.json").read_text())
    rig_meta = {"format": "monotrack-synth-rig/1", "views": views,
                "folders": [f"cam{i}" for i in range(len(views))],
                "world_frame": scene_world,
                "truth_world": "truth_world.csv: world_T_model of the root part (rx, ry, rz "
                               "rotation vector, tx, ty, tz metres) and the DOFs",
                "init": "init.json: camera 0's (cam0/init.json), in camera 0's frame",
                "noise": "every folder uses the config's seed: same texture (one body), same "
                         "noise pattern per pixel",
                "config": metas[0]["config"]}
    (out / "rig_meta.json").write_text(json.dumps(rig_meta, indent=2) + "\n")
    return rig_meta
