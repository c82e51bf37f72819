"""``monotrack export POSES --model MODEL --format c3d|trc|mot|osim --out FILE``.

Landmark trajectories to C3D or TRC in millimetres, joint angles / OpenSim coordinates to .mot,
the tracked model itself to .osim; with ``--opensim-model`` names, signs and setup files for an
OpenSim model. See docs/biomech.md and docs/opensim.md.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np

from monotrack.errors import InputError

TARGETS = ("gait2392", "leg6dof9musc", "rajagopal", "monotrack")


def register(sub) -> None:
    p = sub.add_parser(
        "export", help="landmarks to C3D / TRC, angles to OpenSim .mot, the model to .osim",
        description="Export a pose sequence for motion-analysis software: landmark markers "
                    "(mm) to C3D or TRC, joint angles or an OpenSim model's coordinates to "
                    ".mot, the tracked model to .osim (docs/opensim.md).")
    p.add_argument("poses", help="poses.csv / truth.csv, or the folder holding it")
    p.add_argument("--model", required=True, help="model.json or its folder")
    p.add_argument("--format", required=True, choices=("c3d", "trc", "mot", "osim"))
    p.add_argument("--out", required=True, help="output file")
    p.add_argument("--opensim-model", choices=TARGETS,
                   help="write for this OpenSim model: its coordinate names, units and signs "
                        "(.mot), its marker names plus a marker set, scale and IK setups "
                        "(.trc); monotrack = the tracked model itself (a .osim is written)")
    p.add_argument("--marker-map", metavar="CSV",
                   help="rename markers: a CSV of 'landmark,marker' rows")
    p.add_argument("--frame", choices=("lab", "yup", "camera"), default="lab",
                   help="marker coordinates: lab = X forward, Y up, Z right from the pedalling "
                        "plane and gravity (default); yup = gravity-aligned, following the "
                        "camera; camera = the OpenCV camera frame")
    p.add_argument("--gravity", type=float, nargs=3, metavar=("GX", "GY", "GZ"),
                   help="gravity in camera coordinates (default meta.json's, else 0 1 0)")
    p.add_argument("--max-gap", type=int, default=10, metavar="N",
                   help="fill runs of at most N lost frames by cubic interpolation of the pose; "
                        "longer runs and lost frames at the ends are cut (default 10)")
    p.add_argument("--markers", nargs="+", help="landmarks to export (default *_center; "
                                                "with --opensim-model, every landmark)")
    p.add_argument("--no-hip", action="store_true",
                   help="with --opensim-model: write the knee only (no pelvis translations, no "
                        "hip angles relative to the assumed upright pelvis)")
    p.add_argument("--side", choices=("right", "left"), default="right",
                   help="side of the limb, for the angle signs (default right)")
    p.add_argument("--proximal", default="thigh", help="proximal part of the joint (thigh)")
    p.add_argument("--distal", default="shank", help="distal part of the joint (shank)")
    p.add_argument("--mass", type=float, help=".osim: body mass, kg (with --sex: de Leva)")
    p.add_argument("--sex", choices=("male", "female"), help=".osim: for the tables")
    p.add_argument("--table", choices=("deleva", "dempster", "mesh"),
                   help=".osim segment parameters (default deleva with --mass/--sex, else mesh)")
    p.set_defaults(func=run)


# --------------------------------------------------------------------------------------------
# Writing: every claimed file exists (monotrack.io.atomic_path: a temporary beside it, renamed)


class Outputs:
    """Files written by one command, each atomically; ``written`` lists them in order."""

    def __init__(self):
        self.written: list[Path] = []

    def text(self, path: Path, text: str) -> None:
        from monotrack.io import atomic_path

        with atomic_path(path) as tmp:
            tmp.write_text(text, encoding="utf-8")
        self.written.append(path)

    def call(self, path: Path, writer) -> None:
        from monotrack.io import atomic_path

        with atomic_path(path) as tmp:
            writer(tmp)
        self.written.append(path)

    def copy(self, path: Path, src: Path) -> None:
        from monotrack.io import atomic_path

        with atomic_path(path) as tmp:
            shutil.copyfile(src, tmp)
        self.written.append(path)


# --------------------------------------------------------------------------------------------


def _pose_matrices(table) -> np.ndarray:
    n = len(table)
    T = np.full((n, 4, 4), np.nan)
    for i in range(n):
        if np.all(np.isfinite(table.rvec[i])) and np.all(np.isfinite(table.tvec[i])):
            T[i] = table.pose(i).matrix()
    return T


def _inertias(model, args):
    from monotrack.biomech import segment_inertias

    table = args.table or ("deleva" if args.mass is not None and args.sex else "mesh")
    try:
        return segment_inertias(model, table, body_mass=args.mass, sex=args.sex), table
    except InputError as exc:
        raise InputError(exc.reason, args.model, exc.field) from None


def _landmarks(model, args) -> list[str]:
    if args.markers:
        return list(args.markers)
    if args.opensim_model in ("gait2392", "leg6dof9musc", "rajagopal"):
        from monotrack.biomech._inertia import LEG_SEGMENTS

        parts = {s.part for s in LEG_SEGMENTS}
        return [k for k, v in model.landmarks.items() if v.part in parts]
    if args.opensim_model == "monotrack":
        return list(model.landmarks)
    return [k for k in model.landmarks if k.endswith("_center")] or list(model.landmarks)


def _lab(model, T, dofs, gravity, args, offset):
    """The lab frame from the hip / knee / ankle trajectories of the kept rows."""
    from monotrack.biomech import joint_centers, lab_frame
    from monotrack.biomech._inertia import LEG_SEGMENTS

    centres = [s.proximal for s in LEG_SEGMENTS] + [LEG_SEGMENTS[-1].distal]
    names = [k for k in centres if k in model.landmarks] or \
        [k for k in model.landmarks if k.endswith("_center")] or list(model.landmarks)
    pts, _ = joint_centers(model, T, dofs, names)
    root = model.part_index(model.part_names[model.topological_order[0]])
    left = np.full((len(T), 3), np.nan)
    for i in range(len(T)):
        if np.all(np.isfinite(T[i])):
            left[i] = model.kinematics(T[i], dofs[i]).cam_T_parts[root, :3, 1]
    return lab_frame(pts, left, gravity, offset=offset)


def _write_osim(model, args, out: Path, outputs: Outputs, markers=None) -> str:
    from monotrack.biomech._opensim import subject_osim

    inertias, table = _inertias(model, args)
    outputs.text(out, subject_osim(model, inertias, markers, source=f"{Path(args.model)}"))
    return table


def run(args) -> int:
    from monotrack.biomech import (
        fill_gaps,
        joint_centers,
        write_c3d,
        write_mot,
        write_trc,
        yup_R_cam,
    )
    from monotrack.biomech._opensim import (
        OPENSIM_MODELS,
        read_marker_map,
        with_virtual_markers,
    )
    from monotrack.cli.cmd_energy import gravity_for, read_poses_arg

    from monotrack.io import output_file

    out = output_file(args.out, "--out")  # its folder created, writability probed
    notes: list[str] = []  # said on stderr once everything is written (an error stays one line)
    poses_path, model, table = read_poses_arg(args.poses, args.model)
    virtual = []
    if args.opensim_model == "monotrack" and not args.markers:
        model, virtual = with_virtual_markers(model)
        if virtual:
            notes.append(f"virtual markers {', '.join(virtual)} (5 cm off their segment's "
                         "landmarks) carry the rotations joint centres leave unseen")
    mapping = read_marker_map(args.marker_map) if args.marker_map else None
    target = args.opensim_model
    outputs = Outputs()
    if mapping:
        unknown = sorted(set(mapping) - set(model.landmarks))
        if unknown:
            raise InputError(f"landmarks {unknown} are not in the model (it has "
                             f"{sorted(model.landmarks)})", args.marker_map)
    if args.format == "osim":
        if target not in (None, "monotrack"):
            raise InputError("--format osim writes the tracked model itself; it takes no "
                             f"--opensim-model {target}", None, "--opensim-model")
        names = {k: (mapping or {}).get(k, k) for k in model.landmarks}
        table_src = _write_osim(model, args, out, outputs, names)
        print(f"{model.name}: {len(model.parts)} bodies, {len(model.dofs)} + 6 coordinates, "
              f"{len(names)} markers, segment parameters {table_src} -> {out}")
        return 0
    if target is not None and args.frame != "lab":
        raise InputError("--opensim-model needs --frame lab (X forward, Y up, Z right)", None,
                         "--frame")
    if target in OPENSIM_MODELS:
        OPENSIM_MODELS[target].check_side(args.side)
    n = len(table)
    if n < 2:
        raise InputError("need at least two frames", poses_path)
    try:
        rate = _rate_of(table.time)
    except InputError as exc:
        raise InputError(exc.reason, poses_path, "time") from None

    # lost frames: filled up to --max-gap, else cut (C3D keeps interior gaps as invalid points)
    gaps = fill_gaps(table, args.max_gap)
    rows = gaps.keep | (gaps.interior_cut if args.format == "c3d" else False)
    if gaps.filled or gaps.cut:
        what = [f"{gaps.filled} filled by cubic interpolation (gaps of at most "
                f"{args.max_gap} frames)"]
        if gaps.cut:
            inner = int(gaps.interior_cut.sum())
            if args.format == "c3d" and inner:
                what.append(f"{inner} in longer gaps written as invalid (missing) points")
                if gaps.cut - inner:
                    what.append(f"{gaps.cut - inner} at the ends cut")
            else:
                what.append(f"{gaps.cut} cut (rows left out)")
        notes.append(f"{poses_path}: {gaps.filled + gaps.cut} lost frames: {'; '.join(what)}")
    if not gaps.keep.any():
        raise InputError("no tracked frame to export", poses_path)
    tab = gaps.table.select(rows)
    T = _pose_matrices(tab)
    frame_numbers = np.nonzero(rows)[0] + 1

    side = args.side
    gravity, _ = gravity_for(poses_path, args.gravity)
    offset = np.zeros(3)
    if target in OPENSIM_MODELS:
        offset = OPENSIM_MODELS[target].hip_default_lab(side)
    lab = None
    if args.frame == "lab":
        lab = _lab(model, T, tab.dofs, gravity, args, offset)
        notes.append(f"lab frame: Z (right) from the {lab.normal_from} (tilted "
                     f"{lab.plane_tilt_deg:.1f} deg from vertical, points "
                     f"{1000 * lab.plane_rms_m:.0f} mm RMS off it), Y = -gravity, X = Y x Z "
                     "forward")
    try:
        if args.format == "mot":
            labels, values, header = _mot_values(model, T, tab, lab, args, target)
            outputs.call(out, lambda p: write_mot(p, tab.time, values, labels, in_degrees=True,
                                                  name=out.stem, header=header))
            if target == "monotrack":
                _monotrack_files(model, args, out, outputs, None, tab)
            _say(notes)
            units = "degrees; translations m" if target else "degrees"
            print(f"{len(tab)} frames, {', '.join(labels)} ({units}) -> {out}"
                  + "".join(f"\n  also {p}" for p in outputs.written[1:]))
            return 0
        landmarks = _landmarks(model, args)
        pts, landmarks = joint_centers(model, T, tab.dofs, landmarks)
        from monotrack.biomech._opensim import marker_names

        names = marker_names(landmarks, target if target != "monotrack" else None, side,
                             mapping)
        if lab is not None:
            pts = lab.points(pts)
        elif args.frame == "yup":
            pts = pts @ yup_R_cam(gravity).T
        if args.format == "trc":
            outputs.call(out, lambda p: write_trc(p, tab.time, pts, names, rate=rate,
                                                  frame_numbers=frame_numbers))
            if target in OPENSIM_MODELS:
                _generic_files(model, args, out, outputs, landmarks, names, tab, notes)
            elif target == "monotrack":
                _monotrack_files(model, args, out, outputs, dict(zip(landmarks, names)), tab)
        else:
            outputs.call(out, lambda p: write_c3d(p, tab.time, pts, names))
    except InputError as exc:
        if exc.file is not None or exc.field == "markers":  # markers: --markers (the CLI)
            raise
        raise InputError(exc.reason, poses_path if exc.field in ("time", "poses") else
                         args.model, exc.field) from None
    _say(notes)
    print(f"{len(tab)} frames, markers {', '.join(names)} (mm, {args.frame} frame) -> {out}"
          + "".join(f"\n  also {p}" for p in outputs.written[1:]))
    return 0


def _say(notes: list[str]) -> None:
    for n in notes:
        print(f"monotrack: {n}", file=sys.stderr)


def _rate_of(time) -> float:
    from monotrack.biomech._motion import sample_rate

    return sample_rate(time)


def _mot_values(model, T, tab, lab, args, target):
    from monotrack.biomech import joint_angles, joint_centers
    from monotrack.biomech._opensim import (
        OPENSIM_MODELS,
        model_coordinates,
        monotrack_coordinates,
    )

    for part in (args.proximal, args.distal):
        if part not in model.parts:
            raise InputError(f"unknown part {part!r}; the model has {model.part_names}",
                             args.model, "--proximal/--distal")
    ang = joint_angles(model, T, tab.dofs, side=args.side, proximal=args.proximal,
                       distal=args.distal)
    if target is None:
        joint = "knee" if (args.proximal, args.distal) == ("thigh", "shank") else \
            f"{args.proximal}_{args.distal}"
        suffix = "r" if args.side == "right" else "l"
        labels = [f"{joint}_flexion_{suffix}", f"{joint}_adduction_{suffix}",
                  f"{joint}_rotation_{suffix}"]
        return labels, np.degrees(ang), []
    ip = model.part_index(args.proximal)
    R_cam = np.full((len(T), 3, 3), np.nan)
    p_cam = np.full((len(T), 3), np.nan)
    for i in range(len(T)):
        kin = model.kinematics(T[i], tab.dofs[i])
        R_cam[i] = kin.cam_T_parts[ip, :3, :3]
        p_cam[i] = kin.cam_T_parts[ip, :3, 3]
    R_lab = lab.rotations(R_cam)
    if target == "monotrack":
        root = model.part_names[model.topological_order[0]]
        labels, values, _ = monotrack_coordinates(model, root, R_lab, lab.points(p_cam),
                                                  tab.dofs)
        return labels, values, ["monotrack=coordinates of the model written by --format osim "
                                "(root Z-X-Y in the lab frame, the model's DOFs)"]
    from monotrack.biomech._inertia import LEG_SEGMENTS

    hip_name = LEG_SEGMENTS[0].proximal
    if hip_name not in model.landmarks:
        raise InputError(f"--opensim-model needs landmark {hip_name!r}", args.model,
                         "landmarks")
    hip_cam, _ = joint_centers(model, T, tab.dofs, [hip_name])
    labels, values, _ = model_coordinates(target, R_lab, lab.points(hip_cam[:, 0]), ang[:, 0],
                                          args.side, hip=not args.no_hip)
    t = OPENSIM_MODELS[target]
    s = "r" if args.side == "right" else "l"
    header = [f"monotrack_model={t.file}",
              f"monotrack_knee=knee_angle_{s} = {'-' if t.knee_sign < 0 else '+'}knee flexion "
              "(Grood-Suntay); the knee's adduction and rotation are left out (one DOF in "
              "the model)"]
    if not args.no_hip:
        header.append("monotrack_hip=hip angles relative to an upright pelvis facing +X "
                      "(pelvis_tilt, pelvis_list, pelvis_rotation = 0, not measured); "
                      "pelvis translations place the model's hip on the tracked hip centre")
    header.append("monotrack_left_out=" + ",".join(t.pinned(args.side)) + " (not measured)")
    return labels, values, header


def _stem(out: Path) -> str:
    return out.stem


def _generic_files(model, args, out, outputs, landmarks, names, tab, notes) -> list[Path]:
    """Marker set, IK task set, scale and IK setups (and a copy of a shipped model)."""
    from monotrack.biomech._opensim import (
        OPENSIM_MODELS,
        generic_markers,
        ik_setup_xml,
        ik_tasks_xml,
        marker_set_xml,
        scale_setup_xml,
        shipped_osim_path,
    )

    t = OPENSIM_MODELS[args.opensim_model]
    key = t.key
    folder, stem = out.parent, _stem(out)
    placements = generic_markers(model, landmarks, names, key, args.side)
    from monotrack.biomech._inertia import LEG_SEGMENTS

    pair_lm = {"thigh": (LEG_SEGMENTS[0].proximal, LEG_SEGMENTS[0].distal),
               "shank": (LEG_SEGMENTS[1].proximal, LEG_SEGMENTS[1].distal)}
    by_lm = dict(zip(landmarks, names))
    pairs = {}
    for seg, (a, b) in pair_lm.items():
        if a not in by_lm or b not in by_lm:
            raise InputError(f"scaling {key} needs markers for {a!r} and {b!r}", None,
                             "--markers")
        pairs[seg] = (by_lm[a], by_lm[b])
    first = len(outputs.written)
    generic = t.file
    if t.shipped:
        outputs.copy(folder / generic, shipped_osim_path(t))
    else:
        notes.append(f"note: {t.file} is not shipped: put OpenSim's copy of it beside "
                     f"{out.name} before running the scale setup")
    mfile = f"{stem}_markers_{key}.xml"
    tfile = f"{stem}_ik_tasks_{key}.xml"
    scaled = f"{stem}_{key}_scaled.osim"
    times = (float(tab.time[0]), float(tab.time[-1]))
    note = (f"monotrack export for {t.title}; markers of the tracked model {model.name!r}. "
            f"Model credits: {t.credits}")
    outputs.text(folder / mfile, marker_set_xml(placements, note))
    outputs.text(folder / tfile, ik_tasks_xml(names, t.pinned(args.side), comment=note))
    outputs.text(folder / f"{stem}_scale_{key}.xml",
                 scale_setup_xml(f"{stem}_{key}", generic, mfile, out.name, times, scaled,
                                 args.side, pairs, args.mass, comment=note))
    outputs.text(folder / f"{stem}_ik_{key}.xml",
                 ik_setup_xml(f"{stem}_{key}", scaled, out.name, tfile, times,
                              f"{stem}_ik_{key}.mot", comment=note))
    return outputs.written[first:]


def _monotrack_files(model, args, out, outputs, markers, tab) -> list[Path]:
    """The tracked model as .osim, plus (for a .trc) its IK task set and setup."""
    from monotrack.biomech._opensim import ik_setup_xml, ik_tasks_xml

    folder, stem = out.parent, _stem(out)
    first = len(outputs.written)
    osim = f"{stem}_monotrack.osim"
    names = markers if markers is not None else {k: k for k in model.landmarks}
    _write_osim(model, args, folder / osim, outputs, names)
    if markers is not None:
        tfile = f"{stem}_ik_tasks_monotrack.xml"
        times = (float(tab.time[0]), float(tab.time[-1]))
        note = f"monotrack export: IK of the tracked model {model.name!r} on {out.name}"
        outputs.text(folder / tfile, ik_tasks_xml(list(markers.values()), comment=note))
        outputs.text(folder / f"{stem}_ik_monotrack.xml",
                     ik_setup_xml(f"{stem}_monotrack", osim, out.name, tfile, times,
                                  f"{stem}_ik_monotrack.mot", comment=note))
    return outputs.written[first:]
