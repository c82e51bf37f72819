"""``monotrack smooth OUT [--mode fixed-lag|batch]``: re-solve a tracked sequence offline."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("smooth", help="re-solve a tracked sequence from its stored matches",
                       description="Fixed-lag or full-batch smoothing of a sequence tracked by "
                                   "`monotrack track`, from the matches it stored (no "
                                   "re-matching). Writes OUT/smooth_<mode>/poses.csv, "
                                   "covariance.npy, velocity_covariance.npy.")
    p.add_argument("tracked", help="the folder `monotrack track` wrote")
    p.add_argument("--model", required=True, help="the model it was tracked with")
    p.add_argument("--mode", choices=["fixed-lag", "batch"], default="batch")
    p.add_argument("--lag", type=int, help="fixed-lag window, frames (default 10)")
    p.add_argument("--out", help="output folder (default: TRACKED/smooth_<mode>)")
    p.add_argument("--no-landmarks", action="store_true",
                   help="keep the texture points' model coordinates where the filter put them "
                        "(default: re-estimate them as landmarks on the surface, docs/motion.md)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    from monotrack.errors import InputError
    from monotrack.model import load_model
    from monotrack.track import smooth_tracked

    if args.lag is not None and (args.mode != "fixed-lag" or args.lag < 1):
        raise InputError("expected a positive --lag with --mode fixed-lag", None, "--lag")
    s = smooth_tracked(args.tracked, load_model(args.model), args.mode, args.lag, args.out,
                       progress=not args.quiet, landmarks=False if args.no_landmarks else None)
    print(f"smoothed {s['frames']} frames ({s['mode']}"
          + (f", lag {s['lag']}" if s["lag"] else "")
          + (f", {s['n_landmarks']} landmark points" if s["landmarks"] else ", fixed points")
          + f") in {s['seconds']:.1f} s -> {s['out']}/poses.csv")
    return 0
