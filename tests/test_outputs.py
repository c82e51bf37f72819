"""Outputs without damage: output paths checked first, folder locks, atomic files, data-only
checkpoints and resume fingerprints (issue 18)."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from monotrack.cli import main
from monotrack.errors import InputError
from monotrack.io import (FolderLock, atomic_write, load_state, output_dir, output_file,
                          save_npy, save_state, write_text)
from monotrack.synth import SynthConfig, write_sequence


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    d = tmp_path_factory.mktemp("clip")
    write_sequence(SynthConfig(frames=24, fps=60.0, seed=5, output="png"), d, overwrite=True)
    return d


def _track_args(clip, out, *extra):
    return ["track", str(clip / "frames"), "--fps", "60", "--model", str(clip / "model"),
            "--camera", str(clip / "camera.json"), "--init", str(clip / "init.json"),
            "--out", str(out), "--quiet", *extra]


# ------------------------------------------------------------------ output paths, up front
def test_output_paths_are_checked_before_the_work(tmp_path, capsys):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    with pytest.raises(InputError, match="exists and is not a folder"):
        output_dir(a_file)
    with pytest.raises(InputError, match="is a file, not a folder"):
        output_dir(a_file / "sub")
    with pytest.raises(InputError, match="is a folder; expected a file name"):
        output_file(tmp_path)
    with pytest.raises(InputError, match="is a file, not a folder"):
        output_file(a_file / "x.csv")
    with pytest.raises(InputError, match="cannot write here"):
        output_file("/proc/x.c3d")
    assert output_dir(tmp_path / "new" / "deep").is_dir()
    assert not (tmp_path / "never").exists() and \
        output_dir(tmp_path / "never", create=False) == tmp_path / "never"
    assert not (tmp_path / "never").exists()
    assert not list(tmp_path.glob("**/.monotrack-probe-*"))  # probes removed


@pytest.mark.parametrize("argv", [
    ["energy", "P", "--model", "M", "--mass", "70", "--sex", "male", "--out", "{file}"],
    ["export", "P", "--model", "M", "--format", "c3d", "--out", "/proc/x.c3d"],
    ["export", "P", "--model", "M", "--format", "trc", "--out", "{dir}"],
    ["init", "V", "--model", "M", "--camera", "C", "--auto", "--out", "{file}/init.json"],
    ["synth", "--out", "{file}"],
    ["track", "V", "--model", "M", "--camera", "C", "--init", "I", "--out", "{file}/sub"],
    ["smooth", "T", "--model", "M", "--out", "{file}"],
    ["batch", "MANIFEST.csv", "--out", "{file}"],
    ["model", "build-pipes", "--out", "{file}"],
])
def test_cli_bad_output_path_is_one_line_exit_2_before_reading_inputs(tmp_path, capsys, argv):
    """The inputs (P, M, V ...) do not exist: the output path is refused first, in one line."""
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    argv = [a.format(file=a_file, dir=tmp_path) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "Traceback" not in err[0], err


def test_an_oserror_anywhere_is_one_line(monkeypatch, capsys):
    import monotrack.cli as cli

    def boom(args):
        raise OSError(errno.EROFS, "Read-only file system", "/some/where.csv")

    monkeypatch.setattr(cli, "_run", boom)
    assert main(["camera", "info", "x.json"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "monotrack: error: /some/where.csv: cannot write here (Read-only file system)"


# ------------------------------------------------------------------ atomic files
def test_atomic_write_on_a_full_disk_keeps_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "poses.csv"
    target.write_text("old\n")

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(InputError, match="no space left on the device"):
        write_text(target, "new content\n" * 1000)
    with pytest.raises(InputError, match=str(tmp_path / "c.npy")):
        save_npy(tmp_path / "c.npy", np.zeros((3, 9, 9)))
    assert target.read_text() == "old\n" and not (tmp_path / "c.npy").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["poses.csv"]  # no temporary left


def test_atomic_write_failing_inside_leaves_nothing(tmp_path):
    with pytest.raises(RuntimeError):
        with atomic_write(tmp_path / "x.txt") as fh:
            fh.write("half")
            raise RuntimeError("killed")
    assert list(tmp_path.iterdir()) == []
    save_npy(tmp_path / "c.npy", np.arange(6.0).reshape(2, 3))
    np.testing.assert_array_equal(np.load(tmp_path / "c.npy"), np.arange(6.0).reshape(2, 3))


# ------------------------------------------------------------------ locks
def test_a_held_lock_refuses_a_second_holder_and_a_dead_ones_is_taken_over(tmp_path):
    with FolderLock(tmp_path, "track") as first:
        with pytest.raises(InputError, match=rf"in use by another monotrack track \(process "
                                             rf"{os.getpid()}"):
            FolderLock(tmp_path, "smooth").acquire()
        assert first.path.exists()
    assert not (tmp_path / ".monotrack.lock").exists()
    # a killed process's lock file: nobody holds its OS lock any more
    (tmp_path / ".monotrack.lock").write_text(json.dumps({"command": "track", "pid": 999999,
                                                          "host": "h"}) + "\n")
    with FolderLock(tmp_path, "track") as again:
        assert again.took_over == {"command": "track", "pid": 999999, "host": "h"}


def test_a_killed_holder_releases_its_lock(tmp_path):
    code = ("import sys, time; from monotrack.io import FolderLock; "
            f"held = FolderLock({str(tmp_path)!r}, 'track').acquire(); print('held', flush=True); "
            "time.sleep(60)")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "held"
        with pytest.raises(InputError, match=f"process {proc.pid}"):
            FolderLock(tmp_path, "track").acquire()
        proc.kill()
        proc.wait(timeout=30)
        with FolderLock(tmp_path, "track") as lock:
            assert lock.took_over["pid"] == proc.pid
    finally:
        if proc.poll() is None:
            proc.kill()


def test_concurrent_track_runs_on_one_folder(clip, tmp_path):
    """The second run is refused in one line while the first runs; the first's files are
    those of a run alone."""
    alone, shared = tmp_path / "alone", tmp_path / "shared"
    assert main(_track_args(clip, alone)) == 0
    cmd = [sys.executable, "-m", "monotrack"]
    first = subprocess.Popen(cmd + _track_args(clip, shared), stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (shared / "poses.csv.partial").exists() and time.monotonic() < deadline:
            time.sleep(0.02)
        first.send_signal(signal.SIGSTOP)  # held mid-run while the second one tries
        try:
            assert first.poll() is None, "the first run ended before the second started"
            second = subprocess.run(cmd + _track_args(clip, shared), capture_output=True,
                                    text=True)
        finally:
            first.send_signal(signal.SIGCONT)
        assert second.returncode == 2
        lines = second.stderr.strip().splitlines()
        assert len(lines) == 1 and f"in use by another monotrack track (process {first.pid}" \
            in lines[0], second.stderr
        assert first.wait(timeout=300) == 0, first.stderr.read()
    finally:
        if first.poll() is None:
            first.kill()
    for name in ("poses.csv", "covariance.npy", "velocity_covariance.npy"):
        assert (shared / name).read_bytes() == (alone / name).read_bytes(), name
    assert not (shared / ".monotrack.lock").exists()


# ------------------------------------------------------------------ checkpoints: data only
def test_state_round_trip_and_no_pickle(tmp_path):
    state = {"a": np.arange(4.0), "t": (1, 2.5, "x", None, True), "n": [{"m": np.eye(2)}],
             "big": 2 ** 100, "nan": float("nan")}
    save_state(tmp_path / "s.npz", state)
    back = load_state(tmp_path / "s.npz")
    np.testing.assert_array_equal(back["a"], state["a"])
    assert back["t"] == state["t"] and back["big"] == 2 ** 100 and np.isnan(back["nan"])
    np.testing.assert_array_equal(back["n"][0]["m"], np.eye(2))
    with pytest.raises(TypeError, match="not data"):
        save_state(tmp_path / "o.npz", {"f": object()})
    # a pickled member is refused, not unpickled
    np.savez(tmp_path / "evil.npz", __state__=np.array("{}"), a0=np.array([object()], object))
    with pytest.raises(InputError, match="unreadable"):
        load_state(tmp_path / "evil.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(2))
    with pytest.raises(InputError, match="not a monotrack checkpoint"):
        load_state(tmp_path / "other.npz")
    (tmp_path / "junk.npz").write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(InputError, match="unreadable"):
        load_state(tmp_path / "junk.npz")


def test_tracker_state_survives_the_data_only_checkpoint(clip, tmp_path):
    """A tracker restored from a checkpoint file continues exactly as the original."""
    import cv2

    from monotrack import load_camera, load_model
    from monotrack.io import read_init
    from monotrack.track import Tracker

    model = load_model(clip / "model")
    camera = load_camera(clip / "camera.json")
    init = read_init(clip / "init.json", model.dof_names)
    frames = [cv2.imread(str(clip / "frames" / f"{k:05d}.png"), 0) for k in range(6)]
    a = Tracker(model, camera, 60.0)
    a.initialize(0, frames[0], init.cam_T_model, init.dofs)
    for k in (1, 2):
        a.step(k, frames[k])
    save_state(tmp_path / "c.npz", a.state_dict())
    b = Tracker(model, camera, 60.0)
    b.load_state_dict(load_state(tmp_path / "c.npz"))
    for k in (3, 4, 5):
        ra, rb = a.step(k, frames[k]), b.step(k, frames[k])
        assert ra.state.pose.equals(rb.state.pose, 0.0)
        np.testing.assert_array_equal(ra.state.dofs, rb.state.dofs)
        np.testing.assert_array_equal(ra.state.covariance, rb.state.covariance)


# ------------------------------------------------------------------ resume fingerprints
def _interrupted_run(clip, out):
    """A run stopped after its first checkpoint (as a kill would leave it)."""
    from monotrack import load_camera, load_model
    from monotrack.io import read_init
    from monotrack.track import track_video

    model = load_model(clip / "model")
    camera = load_camera(clip / "camera.json")
    init = read_init(clip / "init.json", model.dof_names)
    import monotrack.track._run as run

    original = run.save_npy

    def killed(*a, **k):  # the end of the filter: stop there, as a kill would
        raise KeyboardInterrupt

    run.save_npy = killed
    try:
        with pytest.raises(KeyboardInterrupt):
            track_video(clip / "frames", model, camera, init, out, fps=60.0, end=15,
                        progress=False)
    finally:
        run.save_npy = original
    assert (out / "checkpoint.npz").exists() and not (out / "poses.csv").exists()
    return model, camera, init


def test_resume_refuses_another_camera_video_or_setting(clip, tmp_path):
    import shutil

    from monotrack.track import TrackerConfig, track_video

    model, camera, init = _interrupted_run(clip, tmp_path / "out")
    out = tmp_path / "out"
    other = camera.to_dict()
    other["fx"] = other["fx"] * 1.1
    from monotrack.camera import Camera

    with pytest.raises(InputError, match="another camera") as e:
        track_video(clip / "frames", model, Camera(**other), init, out, fps=60.0, end=15,
                    progress=False, resume=True)
    assert e.value.field == "fingerprint.camera"
    video = tmp_path / "frames"
    shutil.copytree(clip / "frames", video)
    import cv2

    first = sorted(video.iterdir())[0]
    img = cv2.imread(str(first), cv2.IMREAD_UNCHANGED)
    img[0, 0] = 255 - img[0, 0]  # one pixel: another video for the fingerprint
    cv2.imwrite(str(first), img)
    with pytest.raises(InputError, match="another video"):
        track_video(video, model, camera, init, out, fps=60.0, end=15, progress=False,
                    resume=True)
    with pytest.raises(InputError, match=r"other settings \(n_points\)"):
        track_video(clip / "frames", model, camera, init, out, fps=60.0, end=15,
                    progress=False, resume=True, config=TrackerConfig(n_points=30))
    with pytest.raises(InputError, match="another fps"):
        track_video(clip / "frames", model, camera, init, out, fps=50.0, end=15,
                    progress=False, resume=True)
    # the same inputs resume to the uninterrupted result
    track_video(clip / "frames", model, camera, init, out, fps=60.0, end=15, progress=False,
                resume=True)
    ref = tmp_path / "ref"
    track_video(clip / "frames", model, camera, init, ref, fps=60.0, end=15, progress=False)
    assert (out / "poses.csv").read_bytes() == (ref / "poses.csv").read_bytes()
    meta = json.loads((out / "track.json").read_text())
    assert meta["done"] is True and meta["fingerprint"]["camera"]["fx"] == camera.fx
    with pytest.raises(InputError, match="nothing to resume: the run finished"):
        track_video(clip / "frames", model, camera, init, out, fps=60.0, end=15,
                    progress=False, resume=True)


def test_an_old_pickle_checkpoint_is_never_read(clip, tmp_path):
    model, camera, init = _interrupted_run(clip, tmp_path)
    from monotrack.track import track_video

    (tmp_path / "checkpoint.pkl").write_bytes(b"\x80\x04cos\nsystem\n.")  # would run code
    with pytest.raises(InputError, match="not read"):
        track_video(clip / "frames", model, camera, init, tmp_path, fps=60.0, end=15,
                    progress=False, resume=True)


def test_tampered_checkpoint_is_an_input_error(clip, tmp_path):
    model, camera, init = _interrupted_run(clip, tmp_path)
    from monotrack.track import track_video

    (tmp_path / "checkpoint.npz").write_bytes(b"garbage")
    with pytest.raises(InputError, match="checkpoint.npz: the checkpoint is unreadable"):
        track_video(clip / "frames", model, camera, init, tmp_path, fps=60.0, end=15,
                    progress=False, resume=True)


def test_an_overlay_of_another_kind_is_refused_first(clip, tmp_path, capsys):
    assert main(_track_args(clip, tmp_path / "o", "--overlay", str(tmp_path / "x.txt"))) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "x.txt: --overlay: expected an .mp4 or .avi" in err[0], err
    assert not (tmp_path / "o").exists()
