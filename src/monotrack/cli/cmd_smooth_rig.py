"""``monotrack smooth-rig T0 T1 ... --rig rig.json --model M --out OUT``: one world pose per
frame from the stored matches of every camera of a rig; and ``monotrack track V0 V1 ... --rig``
(docs/rig.md)."""

from __future__ import annotations

from monotrack.errors import InputError


def register(sub) -> None:
    p = sub.add_parser(
        "smooth-rig", help="solve one world pose per frame from several cameras' tracked folders",
        description="Re-solve, as one batch, the stored matches of each camera of a rig "
                    "(folders of `monotrack track`, one per camera in the rig's order): one "
                    "world_T_model and DOF vector per frame, poses.csv in the rig's world "
                    "frame (docs/rig.md).")
    p.add_argument("tracked", nargs="+", help="tracked folders, one per camera of the rig")
    p.add_argument("--rig", required=True, metavar="RIG_JSON", help="rig.json")
    p.add_argument("--model", required=True, help="model.json or its folder")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--no-landmarks", action="store_true",
                   help="keep the texture points at the model coordinates each view's filter "
                        "gave them (default: landmark variables, docs/rig.md)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _print(joint: dict) -> None:
    s = joint["status"]
    used = ", ".join(f"{n} {c}" for n, c in joint["frames_used_per_view"].items())
    how = "texture points as landmarks" if joint.get("landmarks") else "texture points fixed"
    print(f"solved {joint['frames']} frames from all views ({s['tracked']} tracked, "
          f"{s['predicted']} predicted, {s['lost']} lost; frames measured per view: {used}; {how}) "
          f"in {joint['seconds']:.1f} s; wrote {joint['out']}/poses.csv (world frame)")


def run(args) -> int:
    from monotrack import load_model
    from monotrack.camera import load_rig
    from monotrack.track import smooth_rig

    rig = load_rig(args.rig)
    if len(args.tracked) != len(rig):
        raise InputError(f"{len(args.tracked)} tracked folders for a rig of {len(rig)} cameras "
                         f"({', '.join(rig.names)})", args.rig, "cameras")
    model = load_model(args.model)
    _print(smooth_rig(args.tracked, rig, model, args.out, progress=not args.quiet,
                      rig_path=args.rig, landmarks=False if args.no_landmarks else None))
    return 0


def run_track_rig(args) -> int:
    """``monotrack track V0 V1 ... --rig rig.json --model M --init I --out OUT``."""
    from monotrack import load_model
    from monotrack.camera import load_rig
    from monotrack.cli.cmd_track import tracker_config
    from monotrack.io import output_dir, read_init
    from monotrack.track import track_rig

    for flag in ("config", "detections", "overlay", "working_width", "resume", "lag"):
        if getattr(args, flag, None):
            raise InputError("not with --rig in this version (docs/rig.md, what is left)", None,
                             f"--{flag.replace('_', '-')}")
    if args.mode not in (None, "batch"):
        raise InputError("with --rig the joint solve is a batch over the sequence (each view "
                         "is tracked by its filter)", None, "--mode")
    for key in ("model", "init", "out"):
        if not getattr(args, key, None):
            raise InputError(f"required: give --{key}", None, f"--{key}")
    rig = load_rig(args.rig)
    videos = args.video or []
    if len(videos) != len(rig):
        raise InputError(f"{len(videos)} videos for a rig of {len(rig)} cameras "
                         f"({', '.join(rig.names)}): give one video per camera, in the rig's "
                         "order", args.rig, "cameras")
    if args.camera:
        raise InputError("the cameras are the rig's: not with --rig", None, "--camera")
    output_dir(args.out, "--out", create=False)
    config = tracker_config(args, {}, None)
    model = load_model(args.model)
    init = read_init(args.init, model.dof_names)
    summary = track_rig(videos, rig, model, init, args.out, fps=args.fps, start=args.start,
                        end=args.end, config=config, progress=not args.quiet,
                        rig_path=args.rig, front_end=args.front_end or "joint")
    for name, s in zip(rig.names, summary["views"]):
        st = s["status"]
        print(f"view {name}: {s['frames']} frames ({st['tracked']} tracked, "
              f"{st['predicted']} predicted, {st['lost']} lost) at "
              f"{s['frames_per_second']:.1f} frames/s")
    _print(summary["joint"])
    return 0
