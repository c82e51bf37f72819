"""``monotrack smooth OUT [--mode fixed-lag|batch]``: re-solve a tracked sequence offline."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("smooth", help="re-solve a tracked sequence from its stored matches",
                       description="Fixed-lag or full-batch smoothing of a sequence tracked by "
                                   "`monotrack track`, from the matches it stored (no "
                                   "re-matching). Writes OUT/smooth_<mode>/poses.csv, "
                                   "covariance.npy, velocity_covariance.npy; with "
                                   "--crank-length also bike.json, crank.csv, "
                                   "poses_metric.csv and model_metric/ (docs/bike.md).")
    p.add_argument("tracked", help="the folder `monotrack track` wrote")
    p.add_argument("--model", required=True, help="the model it was tracked with")
    p.add_argument("--mode", choices=["fixed-lag", "batch"], default="batch")
    p.add_argument("--lag", type=int, help="fixed-lag window, frames (default 10)")
    p.add_argument("--out", help="output folder (default: TRACKED/smooth_<mode>)")
    p.add_argument("--no-landmarks", action="store_true",
                   help="keep the texture points' model coordinates where the filter put them "
                        "(default: re-estimate them as landmarks on the surface, docs/motion.md)")
    bike = p.add_argument_group("the bicycle (issue 16, docs/bike.md; --mode batch)")
    bike.add_argument("--crank-length", type=float, metavar="MM",
                      help="crank length printed on the crank, mm (e.g. 172.5): tie the "
                           "measured feet's pedal spindles to a crank circle (and the pelvis to "
                           "the saddle); writes bike.json, crank.csv, poses_metric.csv, "
                           "model_metric/ (metric scale = crank length / tracked radius)")
    bike.add_argument("--crank-sigma", type=float, default=2.5, metavar="MM",
                      help="uncertainty of the crank length, mm (default 2.5)")
    bike.add_argument("--pedal-sigma", type=float, default=5.0, metavar="MM",
                      help="the spindle landmark off its circle / plane, mm (default 5)")
    bike.add_argument("--no-saddle", action="store_true",
                      help="no saddle factor (the pelvis near a fixed point)")
    bike.add_argument("--saddle-sigma", type=float, default=15.0, metavar="MM",
                      help="the pelvis's sway about the saddle point, mm (default 15)")
    bike.add_argument("--up", type=float, nargs=3, default=(0.0, -1.0, 0.0),
                      metavar=("X", "Y", "Z"),
                      help="camera-frame up, whose projection on the crank plane is top dead "
                           "centre (default 0 -1 0: a level camera's image up)")
    bike.add_argument("--pedal-offset", type=float, metavar="MM",
                      help="measured distance from the bike's mid-plane to the right pedal's "
                           "centre, mm: the saddle in the mid-plane (default: not used; no "
                           "effect on the one sequence measured, docs/bike.md)")
    bike.add_argument("--pedal-offset-sigma", type=float, default=10.0, metavar="MM",
                      help="its uncertainty, mm (default 10)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    from monotrack.errors import InputError
    from monotrack.model import load_model
    from monotrack.track import smooth_tracked

    if args.lag is not None and (args.mode != "fixed-lag" or args.lag < 1):
        raise InputError("expected a positive --lag with --mode fixed-lag", None, "--lag")
    model = load_model(args.model)
    crank = None
    if args.crank_length is not None:
        crank = _crank_config(args, model)
    s = smooth_tracked(args.tracked, model, args.mode, args.lag, args.out,
                       progress=not args.quiet,
                       landmarks=False if args.no_landmarks else None,
                       crank=crank)
    print(f"smoothed {s['frames']} frames ({s['mode']}"
          + (f", lag {s['lag']}" if s["lag"] else "")
          + (f", {s['n_landmarks']} landmark points" if s["landmarks"] else ", fixed points")
          + f") in {s['seconds']:.1f} s -> {s['out']}/poses.csv")
    if "bike" in s:
        b = s["bike"]
        print(f"crank ({', '.join(b['sides'])}): radius {1000 * b['radius']:.1f} mm in the "
              f"tracking frame, metric scale {b['scale']:.4f} +- {b['scale_sigma']:.4f} -> "
              f"{s['out']}/bike.json, crank.csv, poses_metric.csv, model_metric/")
    return 0


def _crank_config(args, model):
    """The CrankConfig of the --crank-* options (mm to m), checking each and the model."""
    import math

    from monotrack.bike import SIDES
    from monotrack.bike._smooth import CrankConfig
    from monotrack.errors import InputError

    for name in ("crank_length", "crank_sigma", "pedal_sigma", "saddle_sigma", "pedal_offset",
                 "pedal_offset_sigma"):
        v = getattr(args, name)
        if v is None:
            continue
        flag = "--" + name.replace("_", "-")
        if not math.isfinite(v) or v < 0 or (v == 0 and name != "crank_sigma"):
            raise InputError(f"expected a positive number of millimetres, got {v!r}", None, flag)
    if not any("pedal_spindle" + sfx in model.landmarks for sfx in SIDES.values()):
        raise InputError("the model has no pedal_spindle_r / pedal_spindle_l landmark: the "
                         "crank needs the foot's pedal spindle", args.model, "landmarks")
    if not args.no_saddle and model.root != "pelvis":
        raise InputError(f"the saddle factor needs a model whose root part is the pelvis "
                         f"(this one's is {model.root!r}): use --no-saddle", args.model, "root")
    return CrankConfig(crank_length=args.crank_length / 1000.0,
                       crank_length_sigma=args.crank_sigma / 1000.0,
                       pedal_sigma=args.pedal_sigma / 1000.0, saddle=not args.no_saddle,
                       saddle_sigma=args.saddle_sigma / 1000.0, up=tuple(args.up),
                       pedal_offset=None if args.pedal_offset is None
                       else args.pedal_offset / 1000.0,
                       pedal_offset_sigma=args.pedal_offset_sigma / 1000.0).validate()
