"""``monotrack synth``: write a synthetic pedalling sequence with its exact truth."""

from __future__ import annotations

import re
import sys

from monotrack.errors import InputError


def _size(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX×]\s*(\d+)\s*", text)
    if not m or int(m.group(1)) < 1 or int(m.group(2)) < 1:
        raise InputError(f"expected WIDTHxHEIGHT such as 640x480, got {text!r}", None, "--size")
    return int(m.group(1)), int(m.group(2))


#: SynthConfig fields whose option is spelt otherwise (the others: their ``dest``)
FIELD_FLAGS = {"noise_sigma": "--noise", "cadence_rpm": "--cadence", "output": "--format",
               "init_translation_m": "--init-translation", "occluder_start": "--occluder",
               "occluder_width_px": "--occluder-width", "width": "--size", "height": "--size",
               "model_path": "--model", "cadence_range": "--cadence-range",
               "camera_preset": "--camera-preset", "focal_640": "--camera-preset",
               "rolling_shutter_s": "--camera-preset"}


def _rpm_range(text: str) -> tuple[float, float]:
    m = re.fullmatch(r"\s*([0-9.]+)\s*[:,]\s*([0-9.]+)\s*", text)
    try:
        lo, hi = float(m.group(1)), float(m.group(2))
    except (AttributeError, ValueError):
        raise InputError(f"expected LOW:HIGH in rpm such as 50:110, got {text!r}", None,
                         "--cadence-range") from None
    return lo, hi


def register(sub) -> None:
    from monotrack.synth import CAMERA_PRESETS, CLOTHING, OUTPUTS, SYNTH_SCENES

    p = sub.add_parser(
        "synth", help="render a synthetic pedalling sequence with exact ground truth",
        description="Render a synthetic pedalling sequence (cycling-leg, pvc-pipes: dark "
                    "textured tights on white, one leg, camera on the right of the bike; "
                    "cyclist: the lower body on a bicycle) and write video or PNG frames, "
                    "camera.json, model/, truth.csv, init.json and meta.json (cyclist: also "
                    "crank.csv) to DIR.")
    p.add_argument("--scene", choices=SYNTH_SCENES, default="cycling-leg",
                   help="cycling-leg, pvc-pipes (one two-link model) or cyclist (the "
                        "lower-body model on a bicycle; docs/synth.md)")
    p.add_argument("--frames", type=int, default=600, help="number of frames (default 600)")
    p.add_argument("--fps", type=float, default=None, help="frame rate (default 60)")
    p.add_argument("--seed", type=int, default=0,
                   help="seeds the texture, noise and init perturbation (default 0)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument("--size", default=None, metavar="WxH", help="image size (default 640x480)")
    p.add_argument("--cadence", type=float, default=60.0, metavar="RPM",
                   help="crank revolutions per minute (default 60; not the cyclist's, see "
                        "--cadence-range)")
    p.add_argument("--cadence-range", default=None, metavar="LOW:HIGH",
                   help="cyclist: the non-periodic cadence's ramps stay in this range, rpm "
                        "(default 50:110)")
    p.add_argument("--clothing", choices=CLOTHING, default=None,
                   help="cyclist: the body's look (default tights)")
    p.add_argument("--background", choices=("plain", "room"), default=None,
                   help="cyclist: the light gradient (default) or a textured room")
    p.add_argument("--lighting", choices=("constant", "varying"), default=None,
                   help="cyclist: constant light (default), or slow drawn changes of exposure "
                        "and light direction")
    p.add_argument("--camera-preset", choices=tuple(CAMERA_PRESETS), default=None,
                   help="cyclist: a phone-like camera (size, fps, 69 deg field of view, blur, "
                        "shutter, noise, rolling shutter); options given explicitly win")
    p.add_argument("--subject-variation", type=float, default=None, metavar="V",
                   help="cyclist: draw a subject whose segment lengths and mass differ from "
                        "the tracking model's by up to this fraction (e.g. 0.06; recorded in "
                        "meta.json)")
    p.add_argument("--subject-scale", type=float, default=None, metavar="S",
                   help="cyclist: draw a subject whose segment lengths are the tracking "
                        "model's times S (0.7-1.3; e.g. 1.06), its mass times S^3")
    p.add_argument("--view", choices=("side", "oblique", "front", "otherside"), default=None,
                   help="where the camera is (default side; front and otherside: the two-link "
                        "scenes only)")
    p.add_argument("--rig", default=None, metavar="VIEW+VIEW[+...]",
                   help="the same motion from two or more cameras (e.g. side+front, "
                        "side+otherside): DIR/cam0/, cam1/ ... and rig.json, truth_world.csv "
                        "(docs/rig.md); two-link scenes only, not with --view")
    p.add_argument("--noise", type=float, default=None, metavar="SIGMA",
                   help="Gaussian sensor noise, grey levels (default 2)")
    p.add_argument("--blur", action="store_true", default=None,
                   help="motion blur over the exposure")
    p.add_argument("--blur-samples", type=int, default=5, metavar="N",
                   help="renders averaged per blurred frame (default 5)")
    p.add_argument("--shutter", type=float, default=None,
                   help="exposure as a fraction of the frame period (default 0.5)")
    p.add_argument("--supersample", type=int, default=1, metavar="S",
                   help="render at S times the resolution and average: anti-aliased edges "
                        "(default 1)")
    p.add_argument("--format", choices=OUTPUTS, default="mp4", dest="output",
                   help="mp4: video.mp4 (lossy MPEG-4); png: frames/%%05d.png; "
                        "ffv1: video.avi (lossless)")
    p.add_argument("--png", action="store_const", const="png", dest="output",
                   help="same as --format png")
    p.add_argument("--model", default=None, metavar="PATH",
                   help="model.json or its folder (default: the scene's shipped model)")
    p.add_argument("--init-rotation-deg", type=float, default=2.0,
                   help="init.json: rotation error of the start pose (default 2 deg)")
    p.add_argument("--init-translation", type=float, default=0.01, metavar="M",
                   help="init.json: translation error of the start pose (default 0.01 m)")
    p.add_argument("--init-dof-deg", type=float, default=3.0,
                   help="init.json: error of each DOF of the start pose (default 3 deg)")
    p.add_argument("--occluder", type=int, default=None, metavar="A",
                   help="a textured grey bar sweeps across the body during frames [A, A+N) "
                        "(truth unchanged; recorded in meta.json)")
    p.add_argument("--occluder-frames", type=int, default=15, metavar="N",
                   help="frames the occluder is seen (default 15)")
    p.add_argument("--occluder-width", type=float, default=40.0, metavar="PX",
                   help="width of the occluding bar, pixels (default 40)")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier run in DIR")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_run, field_flags=FIELD_FLAGS)


def _run(args) -> int:
    from monotrack.cli import flag_for
    from monotrack.synth import SynthConfig, camera_preset_fields, write_sequence

    # the defaults, or the camera preset's values, for the options not given
    given = {"fps": args.fps, "noise_sigma": args.noise, "blur": args.blur,
             "shutter": args.shutter}
    preset = {}
    if args.camera_preset is not None:
        preset = camera_preset_fields(args.camera_preset)
    fill = {"fps": 60.0, "noise_sigma": 2.0, "blur": False, "shutter": 0.5}
    v = {k: given[k] if given[k] is not None else preset.get(k, fill[k]) for k in fill}
    if args.size is not None:
        width, height = _size(args.size)
    else:
        width, height = preset.get("width", 640), preset.get("height", 480)
    if args.rig is not None and args.view is not None:
        raise InputError("give either --view (one camera) or --rig (several)", None, "--view")
    cfg = SynthConfig(scene=args.scene, frames=args.frames, fps=v["fps"], seed=args.seed,
                      width=width, height=height, cadence_rpm=args.cadence,
                      view=args.view or "side",
                      noise_sigma=v["noise_sigma"], blur=v["blur"],
                      blur_samples=args.blur_samples, shutter=v["shutter"],
                      supersample=args.supersample, output=args.output,
                      camera_preset=args.camera_preset, focal_640=preset.get("focal_640"),
                      rolling_shutter_s=preset.get("rolling_shutter_s"),
                      init_rotation_deg=args.init_rotation_deg,
                      init_translation_m=args.init_translation, init_dof_deg=args.init_dof_deg,
                      model_path=args.model, occluder_start=args.occluder,
                      occluder_frames=args.occluder_frames,
                      occluder_width_px=args.occluder_width, clothing=args.clothing,
                      cadence_range=None if args.cadence_range is None
                      else _rpm_range(args.cadence_range),
                      subject_variation=args.subject_variation,
                      subject_scale=args.subject_scale, background=args.background,
                      lighting=args.lighting)
    try:
        cfg.validate()
    except InputError as exc:  # name the option rather than the config field
        opt = FIELD_FLAGS.get(exc.field) or flag_for(args, exc.field)
        raise InputError(exc.reason, None, opt or exc.field) from None
    if args.rig is not None:
        from monotrack.synth import parse_rig_views, write_rig_sequence

        views = parse_rig_views(args.rig)
        write_rig_sequence(cfg, views, args.out, overwrite=args.overwrite,
                           progress=not args.quiet and sys.stderr.isatty())
        if not args.quiet:
            print(f"wrote {cfg.frames} frames from each of {len(views)} cameras "
                  f"({', '.join(views)}) to {args.out}/cam0 ... cam{len(views) - 1}, with "
                  f"rig.json and truth_world.csv")
        return 0
    try:
        meta = write_sequence(cfg, args.out, overwrite=args.overwrite,
                              progress=not args.quiet and sys.stderr.isatty())
    except InputError as exc:  # the scene's camera for this image size is implausible
        if exc.file is None and exc.field in ("width", "height", "fx", "fy", "cx", "cy"):
            raise InputError(f"the scene's camera for {width}x{height} is implausible "
                             f"({exc.field}: {exc.reason})", None, "--size") from None
        raise
    if not args.quiet:
        print(f"wrote {cfg.frames} frames ({meta['frames_file']}) and truth to {args.out}")
    return 0
