"""Kills at random points of ``track``, ``track --mode batch``, ``smooth`` and ``batch``: the
files on disk are never truncated, and resuming (or re-running) always gives the bytes of an
uninterrupted run (issue 18)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from monotrack.synth import SynthConfig, write_sequence

FRAMES = 20
KILLS = {"track": 3, "track-batch": 3, "smooth": 2, "batch": 2}  # 10 kill times in all
CMD = [sys.executable, "-m", "monotrack"]


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    d = tmp_path_factory.mktemp("kill_seq")
    write_sequence(SynthConfig(frames=FRAMES, fps=60.0, seed=11, output="png", width=320,
                               height=240, cadence_rpm=180.0), d, overwrite=True)
    (d / "manifest.csv").write_text(
        "trial,video,model,camera,init,mass_kg,sex,fps,mode\n"
        f"t1,{d}/frames,{d}/model,{d}/camera.json,{d}/init.json,70,male,60,batch\n")
    return d


def _argv(kind: str, seq: Path, out: Path, tracked: Path | None = None) -> list[str]:
    track = ["track", str(seq / "frames"), "--fps", "60", "--model", str(seq / "model"),
             "--camera", str(seq / "camera.json"), "--init", str(seq / "init.json"),
             "--quiet", "--no-report", "--out", str(out)]  # report.html: test_tracker
    if kind == "track":
        return track
    if kind == "track-batch":
        return track + ["--mode", "batch"]
    if kind == "smooth":
        return ["smooth", str(tracked), "--model", str(seq / "model"), "--mode", "batch",
                "--out", str(out), "--quiet"]
    return ["batch", str(seq / "manifest.csv"), "--out", str(out), "--workers", "0",
            "--samples", "5", "--quiet"]


#: What each command leaves when it is done (compared byte for byte with the uninterrupted run).
RESULTS = {"track": ["poses.csv", "covariance.npy", "velocity_covariance.npy"],
           "track-batch": ["poses_filter.csv", "covariance_filter.npy", "poses.csv",
                           "covariance.npy", "velocity_covariance.npy"],
           "smooth": ["poses.csv", "covariance.npy", "velocity_covariance.npy"],
           "batch": ["t1/track/poses.csv", "t1/track/covariance.npy", "t1/smooth/poses.csv",
                     "t1/smooth/covariance.npy", "t1/energy/energies.csv",
                     "t1/energy/work.csv"]}


def _check_not_truncated(out: Path, kind: str) -> None:
    """Every result file present after a kill is whole: it parses completely."""
    for name in RESULTS[kind]:
        p = out / name
        if not p.exists():
            continue
        if p.suffix == ".npy":
            a = np.load(p)
            assert a.ndim == 3 and a.shape[0] == FRAMES, (name, a.shape)
        elif p.suffix == ".csv":
            lines = p.read_text().splitlines()
            assert lines and p.read_text().endswith("\n"), name
            n = len(lines[0].split(","))
            assert all(len(line.split(",")) == n for line in lines), name
        else:
            import json

            json.loads(p.read_text())


def _main(argv) -> tuple[int, str]:
    """The CLI in this process (no start-up cost): exit status and stderr."""
    import contextlib
    import io

    from monotrack.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main([str(a) for a in argv])
    return code, err.getvalue()


def _run_to_completion(kind: str, seq: Path, out: Path, tracked: Path | None) -> None:
    """What a user does after a kill: resume a track run, re-run the others."""
    argv = _argv(kind, seq, out, tracked)
    if kind.startswith("track"):
        code, err = _main(argv + ["--resume"])
        if code == 2 and "nothing to resume (no " in err:  # killed before any checkpoint
            code, err = _main(argv)
        elif code == 2 and "the run finished" in err:
            return
    else:
        code, err = _main(argv)
    assert code == 0, (kind, err)


@pytest.mark.slow
def test_random_kills_always_resume_to_the_same_bytes(seq, tmp_path):
    rng = np.random.default_rng(2026)
    refs, seconds = {}, {}
    tracked = tmp_path / "ref_track"
    for kind in KILLS:
        out = tracked if kind == "track" else tmp_path / f"ref_{kind}"
        t0 = time.monotonic()
        r = subprocess.run(CMD + _argv(kind, seq, out, tracked), capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        seconds[kind] = time.monotonic() - t0
        refs[kind] = out
    cases = [(kind, j, float(rng.uniform(0.3, 1.0) * seconds[kind]))  # start-up included
             for kind, n in KILLS.items() for j in range(n)]

    def kill(case) -> bool:
        """Run and kill after ``after`` seconds. A run that ended first (the machine was less
        loaded than when the reference was timed) is made again and killed at the same
        fraction of its own duration, twice at most."""
        kind, j, after = case
        fraction = after / seconds[kind]
        out = tmp_path / f"{kind}_{j}"
        for _ in range(3):
            t0 = time.monotonic()
            proc = subprocess.Popen(CMD + _argv(kind, seq, out, tracked),
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                    start_new_session=True)
            try:
                proc.wait(timeout=after)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=30)
                return True
            shutil.rmtree(out, ignore_errors=True)
            after = fraction * (time.monotonic() - t0)
        return False

    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(2) as pool:  # two at a time: the machines have two cores
        killed = list(pool.map(kill, cases))
    for (kind, j, after), _ in zip(cases, killed):
        out = tmp_path / f"{kind}_{j}"
        if out.exists():
            _check_not_truncated(out, kind)
        _run_to_completion(kind, seq, out, tracked)
        assert not list(out.glob(".*.tmp")), "a killed run's temporaries were left"
        for name in RESULTS[kind]:
            assert (out / name).read_bytes() == (refs[kind] / name).read_bytes(), \
                f"{kind} killed after {after:.2f} s: {name} differs"
        if kind == "batch":  # its summary has timings: the trial's status is what counts
            import csv

            with (out / "summary.csv").open(newline="") as fh:
                assert [(r["trial"], r["status"]) for r in csv.DictReader(fh)] == \
                    [("t1", "done")]
    killed_mid = sum(killed)
    n_cases = sum(KILLS.values())
    assert killed_mid >= n_cases - 2, \
        f"only {killed_mid} of {n_cases} runs were killed before they ended"
