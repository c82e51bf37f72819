"""Real clips from PyPI wheels: extraction, manifest, cache reuse, damage, offline.

The extraction tests build a small wheel of their own (same layout and name as the pinned
distribution) so that they run in milliseconds and offline; one test uses the real pre-fetched
Pose2Sim wheel when a copy is at hand, and another the real ``pip download`` through
:func:`require_clip` (skipped when offline).

Reuse pattern for other test modules::

    from monotrack.clips import require_clip

    def test_on_real_video():
        folder = require_clip("pose2sim")   # skips when the clip cannot be had
        video = folder / "Pose2Sim/Demo_SinglePerson/videos/cam04.mp4"
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import zipfile
from pathlib import Path

import pytest

from monotrack import clips
from monotrack.clips import CLIPS, ClipUnavailable, clip_dir, clip_path, require_clip
from monotrack.errors import InputError

#: A real wheel fetched beforehand on the development machine (used when present).
REAL_WHEEL = Path("/tmp/clips/sports2d-0.8.34-py3-none-any.whl")


def fake_wheel(folder: Path, name: str = "sports2d", extra: dict | None = None,
               drop: str | None = None) -> Path:
    """A wheel holding the registered files of clip ``name`` (small contents) plus ``extra``."""
    spec = CLIPS[name]
    wheel = folder / f"{spec.project}-{spec.version}-py3-none-any.whl"
    with zipfile.ZipFile(wheel, "w") as zf:
        for rel in spec.files:
            if rel != drop:
                zf.writestr(rel, f"contents of {rel}\n")
        for rel, data in (extra or {}).items():
            zf.writestr(rel, data)
    return wheel


def no_pip(monkeypatch):
    def fail(*args, **kwargs):
        raise AssertionError("pip must not run")
    monkeypatch.setattr(subprocess, "run", fail)


def test_extract_from_wheel_and_manifest(tmp_path, monkeypatch):
    no_pip(monkeypatch)
    wheel = fake_wheel(tmp_path, extra={"Sports2D/other.py": "not registered"})
    folder = clip_dir("sports2d", cache=tmp_path / "cache", wheel=wheel)
    assert folder == tmp_path / "cache" / "sports2d"
    manifest = json.loads((folder / "MANIFEST.json").read_text())
    assert manifest["requirement"] == "sports2d==0.8.34"
    assert manifest["wheel"] == wheel.name
    assert manifest["wheel_sha256"] == hashlib.sha256(wheel.read_bytes()).hexdigest()
    assert manifest["license"] == "BSD-3-Clause"
    assert set(manifest["files"]) == set(CLIPS["sports2d"].files)
    for rel, entry in manifest["files"].items():
        data = (folder / rel).read_bytes()
        assert data == f"contents of {rel}\n".encode()
        assert entry == {"sha256": hashlib.sha256(data).hexdigest(), "size": len(data)}
    # only the registered files (and the manifest), no temporary folders left
    files = {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()}
    assert files == set(CLIPS["sports2d"].files) | {"MANIFEST.json"}
    assert [p.name for p in (tmp_path / "cache").iterdir()] == ["sports2d"]


def test_cache_reuse_does_not_call_pip(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    clip_dir("sports2d", cache=cache, wheel=fake_wheel(tmp_path))
    no_pip(monkeypatch)
    assert clip_dir("sports2d", cache=cache) == cache / "sports2d"
    assert clip_dir("sports2d", cache=cache, download=False) == cache / "sports2d"
    # the environment variable names the cache too
    monkeypatch.setenv("MONOTRACK_CLIPS", str(cache))
    p = clip_path("sports2d", "demo.mp4")
    assert p == cache / "sports2d" / "Sports2D/Demo/demo.mp4" and p.is_file()


def test_damaged_cache_is_detected_and_re_extracted(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    wheel = fake_wheel(tmp_path)
    folder = clip_dir("sports2d", cache=cache, wheel=wheel)
    video = folder / "Sports2D/Demo/demo.mp4"
    good = video.read_bytes()
    video.write_bytes(good.replace(b"contents", b"CONTENTS"))  # same size, other sha256
    no_pip(monkeypatch)
    with pytest.raises(ClipUnavailable, match="does not match its SHA-256"):
        clip_dir("sports2d", cache=cache, download=False)
    assert clip_dir("sports2d", cache=cache, wheel=wheel) == folder
    assert video.read_bytes() == good
    (folder / "Sports2D/Demo/Calib_demo.toml").unlink()
    with pytest.raises(ClipUnavailable, match="Calib_demo.toml is missing"):
        clip_dir("sports2d", cache=cache, download=False)
    (folder / "MANIFEST.json").write_text("{")
    with pytest.raises(ClipUnavailable, match="unreadable MANIFEST.json"):
        clip_dir("sports2d", cache=cache, download=False)
    clip_dir("sports2d", cache=cache, wheel=wheel)
    assert [p.name for p in cache.iterdir()] == ["sports2d"]


def test_offline_raises_clip_unavailable(tmp_path, monkeypatch):
    def offline(cmd, **kwargs):
        assert cmd[1:4] == ["-m", "pip", "download"] and "sports2d==0.8.34" in cmd
        return subprocess.CompletedProcess(cmd, 1, "", "WARNING: Retrying ...\nERROR: Could not "
                                           "find a version that satisfies the requirement\n")
    monkeypatch.setattr(subprocess, "run", offline)
    with pytest.raises(ClipUnavailable, match="pip download sports2d==0.8.34 failed .*Could not"):
        clip_dir("sports2d", cache=tmp_path)
    with pytest.raises(ClipUnavailable, match="not in the cache, and downloads are off"):
        clip_dir("sports2d", cache=tmp_path, download=False)
    assert issubclass(ClipUnavailable, InputError)
    assert not (tmp_path / "sports2d").exists()
    # the test helper turns it into a skip
    with pytest.raises(pytest.skip.Exception, match="unavailable"):
        require_clip("sports2d", cache=tmp_path)
    monkeypatch.setenv("MONOTRACK_CLIPS_OFFLINE", "1")
    monkeypatch.setattr(subprocess, "run", lambda *a, **k: pytest.fail("pip ran offline"))
    with pytest.raises(pytest.skip.Exception, match="downloads are off"):
        require_clip("sports2d", cache=tmp_path)


def test_pip_timeout(tmp_path, monkeypatch):
    def slow(cmd, **kwargs):
        raise subprocess.TimeoutExpired(cmd, kwargs.get("timeout"))
    monkeypatch.setattr(subprocess, "run", slow)
    with pytest.raises(ClipUnavailable, match="took more than"):
        clip_dir("pose2sim", cache=tmp_path)


def test_bad_wheels_and_names(tmp_path):
    with pytest.raises(ClipUnavailable, match="has no Sports2D/Demo/demo.mp4"):
        clip_dir("sports2d", cache=tmp_path / "c",
                 wheel=fake_wheel(tmp_path, drop="Sports2D/Demo/demo.mp4"))
    assert not (tmp_path / "c" / "sports2d").exists()
    assert [p.name for p in (tmp_path / "c").iterdir()] == []  # no temporary folder left
    other = tmp_path / "sports2d-0.8.33-py3-none-any.whl"
    fake_wheel(tmp_path).rename(other)
    with pytest.raises(ClipUnavailable, match="not the registered sports2d==0.8.34"):
        clip_dir("sports2d", cache=tmp_path / "c", wheel=other)
    with pytest.raises(ClipUnavailable, match="no such wheel"):
        clip_dir("sports2d", cache=tmp_path / "c", wheel=tmp_path / "absent.whl")
    with pytest.raises(InputError, match="unknown clip 'nope'"):
        clip_dir("nope", cache=tmp_path)
    with pytest.raises(InputError, match="no registered file"):
        clip_path("pose2sim", ".mp4", cache=tmp_path)  # suffixes are whole path components
    with pytest.raises(InputError, match="no registered file"):
        clip_path("pose2sim", "videos/cam05.mp4", cache=tmp_path)


def test_registry():
    assert CLIPS["pose2sim"].requirement == "pose2sim==0.10.49"
    assert CLIPS["sports2d"].requirement == "sports2d==0.8.34"
    assert "Pose2Sim/Demo_SinglePerson/videos/cam04.mp4" in CLIPS["pose2sim"].files
    assert all(spec.license == "BSD-3-Clause" for spec in CLIPS.values())


@pytest.mark.skipif(not REAL_WHEEL.is_file(), reason=f"no pre-fetched {REAL_WHEEL}")
def test_real_wheel(tmp_path, monkeypatch):
    no_pip(monkeypatch)
    folder = clip_dir("sports2d", cache=tmp_path, wheel=REAL_WHEEL)
    manifest = json.loads((folder / "MANIFEST.json").read_text())
    assert manifest["files"]["Sports2D/Demo/demo.mp4"]["size"] == 3968304
    assert (folder / "Sports2D/Demo/Calib_demo.toml").read_text().startswith("[demo]")


def test_real_download_through_require_clip():
    """The real path (pip download into the default cache, once); skipped when offline."""
    folder = require_clip("sports2d")
    assert (folder / "Sports2D/Demo/demo.mp4").stat().st_size == 3968304
    assert clips.clip_dir("sports2d", download=False) == folder
