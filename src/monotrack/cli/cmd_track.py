"""``monotrack track VIDEO --model --camera --init --out``: track a video."""

from __future__ import annotations


from monotrack.errors import InputError


def register(sub) -> None:
    p = sub.add_parser("track", help="track an articulated model through a video",
                       description="Track a modelled articulated body through a video from its "
                                   "initial pose; writes poses.csv, covariance.npy, matches/, "
                                   "tracking.log (see the README's file formats).")
    p.add_argument("video", nargs="*",
                   help="video file, or a folder of numbered frames (or `video` in --config); "
                        "with --rig, one per camera in the rig's order")
    p.add_argument("--rig", metavar="RIG_JSON",
                   help="rig.json: two or more calibrated cameras, one VIDEO each; --init is "
                        "camera 0's first pose; poses.csv in the rig's world frame "
                        "(docs/rig.md)")
    p.add_argument("--front-end", choices=["views", "joint"], default=None,
                   help="with --rig: joint (every camera matched around the shared "
                        "prediction, one graph per frame, then the joint batch; the default) or "
                        "views (each camera tracked alone by the monocular tracker, then the "
                        "joint batch)")
    p.add_argument("--config", metavar="RUN_FILE",
                   help="a run file (TOML, or a previous run's track.json) giving any of the "
                        "options below and a [tracker] table of settings; the flags given on "
                        "the command line win (docs/tracker.md, \"Run files\")")
    p.add_argument("--model", help="model.json or its folder")
    p.add_argument("--camera", help="camera.json")
    p.add_argument("--init", help="init.json: the first frame's pose")
    p.add_argument("--out", help="output folder")
    p.add_argument("--start", type=int, help="first frame (default: init.json's frame)")
    p.add_argument("--end", type=int, help="stop before this frame")
    p.add_argument("--fps", type=float, help="frame rate (default: the video's)")
    p.add_argument("--mode", choices=["filter", "fixed-lag", "batch"],
                   help="filter (frames <= k; the default), fixed-lag smoothing, or a batch over "
                        "the sequence")
    p.add_argument("--lag", type=int, help="fixed-lag window in frames (default 10)")
    p.add_argument("--overlay", help="write the projected model on the frames to this video")
    p.add_argument("--points", type=int, help="texture points tracked (default 60)")
    p.add_argument("--lifetime", type=int, help="frames before a point is renewed (default 10)")
    p.add_argument("--sigma-px", type=float, help="matching noise, pixels (default 0.5)")
    p.add_argument("--seed", type=int, help="seed of the random choices (default 0)")
    p.add_argument("--limb-outline-correction", action="store_true", default=None,
                   help="fit each limb's line to the chord of its predicted outline (less depth "
                        "bias, more drift of the axial rotations; off by default, "
                        "docs/tracker.md)")
    p.add_argument("--detections",
                   help="detections.npz of `monotrack detect` on this video: keypoint factors, "
                        "person-mask limbs and agreement checks (real video; docs/tracker.md)")
    p.add_argument("--working-width", type=int,
                   help="track on frames resized to this width, pixels (an HD video: faster, "
                        "and the search windows fit; the poses stay metric)")
    p.add_argument("--side", choices=["right", "left"],
                   help="which leg of the detected person the model is (default right)")
    p.add_argument("--no-matches", action="store_true", default=None,
                   help="do not store matches/")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted run in --out from its last frame (same options)")
    p.add_argument("--no-report", action="store_true",
                   help="do not write OUT/report.html at the end (`monotrack report OUT` "
                        "writes it later; docs/report.md)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


#: Run-file keys: the command's options (paths relative to the run file's folder).
RUN_KEYS = {"video": "path", "model": "path", "camera": "path", "init": "path", "out": "path",
            "detections": "path", "overlay": "path", "start": int, "end": int, "fps": float,
            "mode": str, "lag": int, "working_width": int, "no_matches": bool}
#: Options that are tracker settings (flag dest -> TrackerConfig field).
SETTING_OPTIONS = (("points", "n_points"), ("lifetime", "lifetime"), ("sigma_px", "sigma_px"),
                   ("seed", "seed"), ("side", "side"),
                   ("limb_outline_correction", "limb_outline_correction"))


def read_run_file(path) -> tuple[dict, dict]:
    """A run file's options and tracker settings.

    A TOML file (``*.toml``) holds any of :data:`RUN_KEYS` at the top level and a ``[tracker]``
    table of :class:`~monotrack.track.TrackerConfig` fields; a previous run's ``track.json``
    gives its inputs (``inputs``), fps, mode, lag, working width and settings (``config``).
    Relative paths are resolved against the file's folder.

    Returns
    -------
    options : dict
        Of :data:`RUN_KEYS`.
    settings : dict
        TrackerConfig fields.

    Raises
    ------
    InputError
        Unreadable file, an unknown key, a value of the wrong type (naming the file and key).
    """
    import dataclasses
    import tomllib
    from pathlib import Path

    from monotrack.errors import check_readable_file, read_json
    from monotrack.track import TrackerConfig

    path = Path(path)
    if path.suffix.lower() == ".toml":
        check_readable_file(path, "run file")
        try:
            doc = tomllib.loads(path.read_bytes().decode("utf-8"))
        except OSError as exc:
            raise InputError(f"cannot read the run file ({exc.strerror or exc})", path) from None
        except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise InputError(f"not valid TOML ({exc})", path) from None
        settings = doc.pop("tracker", {})
        options = doc
    else:
        doc = read_json(path, "run file")
        if not isinstance(doc, dict):
            raise InputError("expected a JSON object", path)
        if "fingerprint" in doc or "model_dofs" in doc:  # a track.json: what can be given back
            options = {k: v for k, v in (doc.get("inputs") or {}).items() if v is not None}
            for k in ("fps", "mode", "lag", "working_width"):
                if doc.get(k) is not None:
                    options[k] = doc[k]
            settings = doc.get("config", {})
        else:
            settings = doc.pop("tracker", {})
            options = doc
    if not isinstance(settings, dict):
        raise InputError("expected a table of tracker settings", path, "tracker")
    for key, value in options.items():
        kind = RUN_KEYS.get(key)
        if kind is None:
            raise InputError(f"unknown key (expected one of {', '.join(RUN_KEYS)}, and a "
                             "[tracker] table)", path, key)
        if kind == "path":
            if not isinstance(value, str) or not value:
                raise InputError(f"expected a path, got {value!r}", path, key)
            options[key] = str((path.parent / value) if not Path(value).is_absolute() else value)
        elif kind is float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise InputError(f"expected a number, got {value!r}", path, key)
            options[key] = float(value)
        elif not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            raise InputError(f"expected {kind.__name__}, got {value!r}", path, key)
    fields = {f.name for f in dataclasses.fields(TrackerConfig)}
    for key in settings:
        if key not in fields:
            raise InputError("not a tracker setting (docs/tracker.md lists them)", path,
                             f"tracker.{key}")
    return options, dict(settings)


def tracker_config(args, settings: dict | None = None, source=None):
    """The TrackerConfig of the flags over a run file's settings."""
    from monotrack.track import TrackerConfig

    kw = {k: tuple(v) if isinstance(v, list) else v for k, v in (settings or {}).items()}
    for opt, field in SETTING_OPTIONS:
        v = getattr(args, opt, None)
        if v is not None:
            kw[field] = v
    try:
        return TrackerConfig(**kw).validate()
    except TypeError as exc:
        raise InputError(f"bad tracker settings ({exc})", source, "tracker") from None
    except InputError as exc:
        # a field of no option keeps its name (the CLI names the flag of an option's dest)
        opt = {field: opt for opt, field in SETTING_OPTIONS}.get(exc.field)
        if opt is not None and getattr(args, opt, None) is not None:
            raise InputError(exc.reason, None, f"--{opt.replace('_', '-')}") from None
        raise InputError(exc.reason, source, exc.field if source is None
                         else f"tracker.{exc.field}") from None


def _resolve(args) -> dict:
    """The options of the flags over those of --config (and the defaults)."""
    options, settings = ({}, {}) if not args.config else read_run_file(args.config)
    given = {}
    for key in RUN_KEYS:
        v = getattr(args, key, None)
        given[key] = v if v is not None else options.get(key)
    for key in ("video", "model", "camera", "init", "out"):
        if given[key] is None:
            flag = "VIDEO" if key == "video" else f"--{key}"
            raise InputError(f"required: give {flag}" + (f" (or `{key}` in {args.config})"
                                                         if args.config else ""), None, flag)
    given["mode"] = given["mode"] or "filter"
    given["no_matches"] = bool(given["no_matches"])
    given["settings"] = settings
    return given


def run(args) -> int:
    from pathlib import Path

    from monotrack import load_camera, load_model
    from monotrack.io import output_dir, read_init
    from monotrack.track import track_video

    if getattr(args, "rig", None):
        from monotrack.cli.cmd_smooth_rig import run_track_rig

        return run_track_rig(args)
    if getattr(args, "front_end", None):
        raise InputError("only with --rig", None, "--front-end")
    videos = args.video or []
    if len(videos) > 1:
        raise InputError(f"{len(videos)} videos given: several cameras need --rig rig.json",
                         None, "VIDEO")
    args.video = videos[0] if videos else None
    o = _resolve(args)
    output_dir(o["out"], "--out", create=False)  # before reading anything
    if o["lag"] is not None and o["mode"] != "fixed-lag":
        raise InputError("--lag is only used with --mode fixed-lag", None, "--lag")
    if o["lag"] is not None and o["lag"] < 1:
        raise InputError(f"expected a positive number of frames, got {o['lag']}", None, "--lag")
    config = tracker_config(args, o["settings"], args.config)
    model = load_model(o["model"])
    camera = load_camera(o["camera"])
    init = read_init(o["init"], model.dof_names)
    detections = None
    if o["detections"]:
        from monotrack.detect import load_detections

        detections = load_detections(o["detections"])
    inputs = {k: (str(Path(o[k]).resolve()) if o[k] else None)
              for k in ("model", "camera", "init", "detections", "overlay")}
    summary = track_video(o["video"], model, camera, init, o["out"], fps=o["fps"],
                          start=o["start"], end=o["end"], mode=o["mode"], lag=o["lag"],
                          config=config, overlay=o["overlay"],
                          progress=not args.quiet, store_matches=not o["no_matches"],
                          resume=args.resume, detections=detections,
                          working_width=o["working_width"], inputs=inputs)
    s = summary["status"]
    print(f"tracked {summary['frames']} frames ({s['tracked']} tracked, {s['predicted']} "
          f"predicted, {s['lost']} lost) at {summary['frames_per_second']:.1f} frames/s; "
          f"wrote {o['out']}/poses.csv")
    if not args.no_report:
        _report(o["out"], o["model"], o["overlay"], model)
    return 0


def _report(out, model_path, overlay, model) -> None:
    """``OUT/report.html`` of a finished track (docs/report.md): the knee angles per crank
    cycle, the bike-fit figures and the frame status; the H.264 overlay when ``--overlay`` was
    written. A model without a thigh and a shank has no such page (nothing is written)."""
    import sys
    from pathlib import Path

    from monotrack.io import FolderLock
    from monotrack.report import build_report

    if not {"thigh", "shank"} <= set(model.part_names):
        print("monotrack: no report.html: the model has no thigh and shank (the page is knee "
              "angles per crank cycle)", file=sys.stderr)
        return
    with FolderLock(out, "track"):
        rep = build_report(out, poses=Path(out) / "poses.csv", model=model_path,
                           overlay=overlay if overlay else False, make_video=bool(overlay))
    if rep.video is None:
        why = (rep.video_note if overlay else "no video in report.html: track with --overlay, or run "
               f"`monotrack report {out}`, which draws one on the video")
        print(f"monotrack: {why}", file=sys.stderr)
    cf = rep.cycles
    fit = cf.stats["flexion_bdc_deg"]
    figures = (f"{cf.n_used}/{len(cf.rows)} crank cycles, knee flexion at BDC "
               f"{fit['mean']:.1f} ± {fit['sd']:.2f} deg" if cf.n_used else "no crank cycle")
    print(f"wrote {rep.html} ({figures})")
