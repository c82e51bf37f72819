"""One trial, start to finish, as one task: track, smooth, energy, then ``done.json``.

``OUT/<trial>/`` holds ``track/`` (:func:`monotrack.track.track_video`, filter mode),
``smooth/`` (:func:`monotrack.track.smooth_tracked`; absent for mode ``none``), ``energy/``
(what ``monotrack energy`` writes, and its one-line report in ``energy.log``) and, last, either
``done.json`` (the trial's spec, its summary row, the monotrack version) or ``error.txt`` (the
error and its traceback). A trial is done exactly when ``done.json`` exists and holds the same
spec: a half-written folder has none and is redone.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
import traceback
from pathlib import Path

import numpy as np

__all__ = ["DONE_FORMAT", "describe_error", "is_done", "read_done", "run_trial"]

DONE_FORMAT = "monotrack-batch-trial/1"
_OUTPUTS = ("track", "smooth", "energy")


def describe_error(exc: BaseException) -> str:
    """One line: an InputError's own message (it names file and field), else ``Type: msg``."""
    from monotrack.errors import InputError

    if isinstance(exc, InputError):
        return str(exc)
    return f"{type(exc).__name__}: {exc}"


def read_done(trial_dir: str | Path) -> dict | None:
    """The content of ``trial_dir/done.json``, or None when absent or unreadable."""
    p = Path(trial_dir) / "done.json"
    try:
        data = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if not isinstance(data, dict) or data.get("format") != DONE_FORMAT:
        return None
    return data


def is_done(trial_dir: str | Path, spec: dict) -> dict | None:
    """The stored summary row when the trial was completed with this same spec, else None."""
    data = read_done(trial_dir)
    if data is None or data.get("spec") != json.loads(json.dumps(spec)):
        return None
    row = data.get("row")
    return row if isinstance(row, dict) else None


def _worker_name() -> str:
    try:
        from distributed import get_worker

        w = get_worker()
        return str(w.name if w.name is not None else w.address)
    except (ImportError, ValueError):
        return f"local:{os.getpid()}"


def _gravity(spec: dict) -> tuple[list[float], str]:
    from monotrack.biomech._energy import check_gravity, gravity_from_meta

    if spec.get("gravity") is not None:
        return check_gravity(spec["gravity"], "gravity").tolist(), "manifest"
    meta = Path(spec["video"]).parent / "meta.json"
    found = gravity_from_meta(meta)
    if found is not None:
        return found[0].tolist(), f"{meta} gravity_cam"
    return [0.0, 1.0, 0.0], "default (+y camera, down in the image)"


def _energy(poses: Path, spec: dict, gravity: list[float], out: Path):
    """The ``monotrack energy`` job (same files, same defaults), its one-line report to a log."""
    from monotrack.biomech import energy_report
    from monotrack.io import write_text

    energy = spec.get("energy", {})
    mass = spec["mass_kg"]
    report = energy_report(poses, spec["model"], out,
                           body_mass=None if mass is None else float(mass),
                           sex=spec["sex"], table=energy.get("table", "deleva"),
                           n_samples=int(energy.get("samples", 100)), gravity=gravity,
                           gravity_source="--gravity", model_label=str(spec["model"]))
    write_text(out / "energy.log", report.message + "\n")
    return report


def _mean(values) -> float | None:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else None


def _results_row(trial_dir: Path, model, energy) -> dict:
    """The trial's summary row from its tracked poses and its :class:`EnergyReport`."""
    from monotrack.io import read_pose_csv

    poses = read_pose_csv(trial_dir / "track" / "poses.csv", model.dof_names)
    status = np.asarray(poses.extra.get("status", np.full(len(poses), "tracked")), str)
    ok = status == "tracked"

    def over_tracked(name):
        return np.asarray(poses.extra[name], float)[ok] if name in poses.extra else []

    rms = over_tracked("rms_px")
    rms = rms[np.isfinite(rms)] if len(rms) else rms
    row = {"frames": len(poses), "tracked": int(ok.sum()),
           "predicted": int((status == "predicted").sum()), "lost": int((status == "lost").sum()),
           "rms_px_mean": _mean(rms), "rms_px_max": float(np.max(rms)) if len(rms) else None,
           "n_points_mean": _mean(over_tracked("n_points")),
           "n_limbs_mean": _mean(over_tracked("n_limbs"))}
    summary, work = energy.summary, energy.work_rows  # work.csv's numbers, as written
    row["cycles"] = len(work)
    row["cadence_rpm"] = summary.get("cadence_rpm_mean")
    for k in ("w_n", "w_w", "w_wb", "w_internal"):
        row[f"{k}_j"] = _mean([r[k] for r in work]) if work else None
    for k in ("p_n", "p_w", "p_wb", "p_internal"):
        row[f"{k}_w"] = _mean([r[k] for r in work]) if work else None
    whole = summary.get("whole_sequence") or {}
    row["w_wb_total_j"] = whole.get("w_wb")
    row["crank_rms_m"] = (summary.get("crank") or {}).get("rms_residual_m")
    return row


def _json_safe(row: dict) -> dict:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in row.items()}


#: the child process of a trial with a timeout: read the job from stdin, run it, print the row
_CHILD = ("import json, sys; job = json.loads(sys.stdin.read()); sys.path[:0] = job['sys_path']; "
          "from monotrack.batch._task import _child_main; _child_main(job)")
_ROW_MARK = "monotrack-batch-row: "


def _child_main(job: dict) -> None:
    """The trial in the child process (:func:`run_trial` with ``timeout``): its row on stdout."""
    row = run_trial(job["spec"], job["trial_dir"])
    sys.stdout.write("\n" + _ROW_MARK + json.dumps(_json_safe(row)) + "\n")
    sys.stdout.flush()


def _stop(proc: subprocess.Popen) -> None:
    """Kill a trial's child process and whatever it started (its own process group)."""
    try:
        if os.name == "posix":
            os.killpg(proc.pid, signal.SIGKILL)
        else:  # pragma: no cover - Windows: the process alone
            proc.kill()
    except (ProcessLookupError, PermissionError):
        pass
    proc.communicate()


def _run_with_timeout(spec: dict, trial_dir: str, timeout: float) -> dict:
    """:func:`run_trial` in a child process killed after ``timeout`` seconds."""
    t0 = time.perf_counter()
    worker = _worker_name()
    job = {"spec": spec, "trial_dir": str(trial_dir), "sys_path": list(sys.path)}
    Path(trial_dir).mkdir(parents=True, exist_ok=True)
    proc = subprocess.Popen([sys.executable, "-c", _CHILD], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=trial_dir, start_new_session=os.name == "posix")
    try:
        out, err = proc.communicate(json.dumps(job), timeout=timeout)
    except subprocess.TimeoutExpired:
        _stop(proc)
        error = (f"timed out after {timeout:g} s (--trial-timeout): the trial was stopped; "
                 "its partial outputs are redone on the next run")
        row = {"status": "failed", "reused": False, "error": error, "worker": worker,
               "out": str(trial_dir), "seconds": time.perf_counter() - t0}
        with contextlib.suppress(OSError):
            Path(trial_dir).mkdir(parents=True, exist_ok=True)
            Path(trial_dir, "done.json").unlink(missing_ok=True)  # finished just too late
            Path(trial_dir, "error.txt").write_text(error + "\n")
        return row
    except BaseException:  # Ctrl-C, a cancelled task: the child goes too
        _stop(proc)
        raise
    for line in reversed(out.splitlines()):
        if line.startswith(_ROW_MARK):
            row = json.loads(line[len(_ROW_MARK):])
            row["worker"] = worker  # the dask worker (or this process), not the child
            return row
    tail = (err.strip().splitlines() or ["no output"])[-1]
    error = f"the trial's process exited with status {proc.returncode} ({tail})"
    with contextlib.suppress(OSError):
        Path(trial_dir, "error.txt").write_text(error + "\n\n" + err)
    return {"status": "failed", "reused": False, "error": error, "worker": worker,
            "out": str(trial_dir), "seconds": time.perf_counter() - t0}


def run_trial(spec: dict, trial_dir: str, timeout: float | None = None) -> dict:
    """Track, smooth and analyse one trial; never raises for a failing trial.

    Parameters
    ----------
    spec : dict
        :meth:`monotrack.batch.Trial.spec` plus ``energy`` (``table``, ``samples``): absolute
        paths, mass, sex, fps, mode, lag, start, end, gravity.
    trial_dir : str
        ``OUT/<trial>``; its earlier ``track/``, ``smooth/``, ``energy/``, ``done.json`` and
        ``error.txt`` are removed first.
    timeout : float, optional
        Seconds the trial may take (``--trial-timeout``). With a timeout the trial runs in a
        child process (the same Python, the same ``sys.path``), killed with whatever it
        started when the time is up: the row is then ``failed`` with ``timed out after …``.
        The child's start (importing monotrack, about 2 s) counts. None: no limit, in this
        process.

    Returns
    -------
    dict
        The trial's summary row (see :data:`monotrack.batch.SUMMARY_COLUMNS`): ``status``
        ``done`` with the figures, or ``failed`` with ``error`` (the traceback is in
        ``trial_dir/error.txt``).
    """
    if timeout is not None:
        return _run_with_timeout(spec, trial_dir, float(timeout))
    from monotrack import __version__, load_camera, load_model
    from monotrack.io import read_init, write_text
    from monotrack.track import smooth_tracked, track_video

    t0 = time.perf_counter()
    trial_dir = Path(trial_dir)
    trial_dir.mkdir(parents=True, exist_ok=True)
    for name in ("done.json", "error.txt"):
        (trial_dir / name).unlink(missing_ok=True)
    for name in _OUTPUTS:
        if (trial_dir / name).is_dir():
            shutil.rmtree(trial_dir / name)
    row = {"status": "failed", "reused": False, "error": None, "worker": _worker_name(),
           "out": str(trial_dir)}
    try:
        model = load_model(spec["model"])
        camera = load_camera(spec["camera"])
        init = read_init(spec["init"], model.dof_names)
        track_video(spec["video"], model, camera, init, trial_dir / "track", fps=spec["fps"],
                    start=spec["start"], end=spec["end"], mode="filter", progress=False)
        poses = trial_dir / "track" / "poses.csv"
        if spec["mode"] != "none":
            smooth_tracked(trial_dir / "track", model, spec["mode"], spec["lag"],
                           out=trial_dir / "smooth", progress=False)
            poses = trial_dir / "smooth" / "poses.csv"
        gravity, source = _gravity(spec)
        energy = _energy(poses, spec, gravity, trial_dir / "energy")
        row.update(_results_row(trial_dir, model, energy))
        row.update(status="done", gravity_source=source, seconds=time.perf_counter() - t0)
        row = _json_safe(row)
        done = {"format": DONE_FORMAT, "spec": spec, "row": row, "monotrack": __version__,
                "finished": datetime.datetime.now(datetime.timezone.utc).isoformat()}
        write_text(trial_dir / "done.json",  # last: marks the trial complete
                   json.dumps(done, indent=2, allow_nan=False) + "\n")
    except Exception as exc:  # a failing trial is reported, the batch goes on
        row.update(status="failed", error=describe_error(exc),
                   seconds=time.perf_counter() - t0)
        (trial_dir / "error.txt").write_text(
            f"{row['error']}\n\n" + "".join(traceback.format_exception(exc)))
    return row
