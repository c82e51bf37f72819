"""``monotrack report``: one HTML page with what users take home (docs/report.md).

:func:`build_report` reads a run's folder (a ``monotrack demo`` output, a batch trial, a tracked
folder) and writes:

* ``angles.csv`` and ``cycles.csv`` beside the poses it reads
  (:mod:`monotrack.biomech._bikefit`: knee angles in degrees, per crank cycle figures);
* ``report.html``: a self-contained page (every figure a base64 PNG inside it) with the overlay
  video, the frame status strip, the bike-fit table (knee angle at top and bottom dead centre,
  ranges of motion, knee travel, cadence: mean ± SD over cycles), the knee angles against the
  crank angle (mean ± SD band over cycles) and against time, the energies and work with their
  sampled bands;
* ``report_overlay.mp4`` beside it: the overlay in H.264 (yuv420p, ``+faststart``), which
  browsers play, re-encoded from the track's ``overlay.mp4`` (MPEG-4 part 2, which they do not)
  or drawn from the tracked video. It needs PyAV (``pip install 'monotrack[report]'``); without
  it the page says so in one line and links the track's own overlay.

:func:`screenshot` renders a page in a headless browser, for the tests and the docs: Qt
WebEngine (the Chromium of the ``PyQt6-WebEngine`` wheel) or a ``chromium`` on the PATH.
"""

from __future__ import annotations

import base64
import contextlib
import html
import io
import json
import math
import os
import shutil
import subprocess
import sys
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from monotrack.errors import InputError

__all__ = ["H264_HINT", "Report", "build_report", "find_inputs", "h264_available",
           "screenshot", "video_info", "write_h264"]

#: The one line a report prints (and shows) when PyAV, the ``report`` extra, is absent.
H264_HINT = ("no H.264 video: the report extra is not installed (pip install "
             "'monotrack[report]', which brings PyAV)")
#: Status colours of the strip plot.
STATUS_COLORS = {"tracked": "#2a9d3a", "predicted": "#f0a020", "lost": "#d03030"}
_ANGLE_LABELS = ("flexion (+) / extension", "adduction = varus (+) / valgus",
                 "internal (+) / external rotation")


# --- inputs -------------------------------------------------------------------------------------

@dataclass
class Inputs:
    """The files a report reads (see :func:`find_inputs`); None where none was found."""

    folder: Path
    poses: Path
    model: Path | None
    energy: Path | None
    overlay: Path | None
    video: Path | None
    camera: dict | None
    working_width: int | None
    side: str
    gravity: np.ndarray | None
    gravity_source: str | None
    track_meta: dict = field(default_factory=dict)


def _first(*paths) -> Path | None:
    for p in paths:
        if p is not None and Path(p).exists():
            return Path(p)
    return None


def _read_json(path: Path) -> dict:
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def find_inputs(folder: str | Path, *, poses=None, model=None, energy=None, overlay=None,
                video=None, gravity=None, side: str | None = None) -> Inputs:
    """The poses, model, energy report, overlay and video of a run's folder.

    Looked for, unless given (the first that exists):

    * poses: ``poses.csv``, ``smooth/poses.csv`` (a batch trial), ``track/smooth_batch/`` and
      ``track/smooth_fixed-lag/poses.csv`` (the demo's smoothing), ``track/poses.csv``: the
      offline solution when there is one, else the filter's;
    * model: ``model/``, ``sequence/model/`` (the demo), a batch trial's ``done.json`` spec,
      ``track.json``'s ``inputs`` (the model a ``track`` was given);
    * energy: ``energy/``, ``energy_smoothed/`` (folders with a ``summary.json``);
    * overlay: ``overlay.mp4`` / ``.avi`` beside ``track.json``, ``track/overlay.*``;
    * video (to draw an overlay when there is none): ``track.json``'s ``video``;
    * gravity: ``meta.json`` beside the poses, in the folder, in ``sequence/``, beside the video.

    Raises
    ------
    InputError
        No poses, or no model (naming the option to give).
    """
    from monotrack.biomech._energy import check_gravity, gravity_from_meta

    folder = Path(folder)
    poses_path = Path(poses) if poses is not None else _first(
        folder / "poses.csv", folder / "smooth" / "poses.csv",
        folder / "track" / "smooth_batch" / "poses.csv",
        folder / "track" / "smooth_fixed-lag" / "poses.csv", folder / "track" / "poses.csv")
    if poses_path is None:
        raise InputError("no poses.csv here (nor in smooth/, track/smooth_batch/, track/): "
                         "give --poses", folder)
    if poses_path.is_dir():
        poses_path = poses_path / "poses.csv"
    track_json = _first(poses_path.parent / "track.json", poses_path.parent.parent / "track.json",
                        folder / "track.json", folder / "track" / "track.json")
    meta = _read_json(track_json) if track_json is not None else {}
    done = _read_json(folder / "done.json")
    spec = done.get("spec") if isinstance(done.get("spec"), dict) else {}
    given = meta.get("inputs") if isinstance(meta.get("inputs"), dict) else {}
    model_path = Path(model) if model is not None else _first(
        folder / "model", folder / "sequence" / "model", spec.get("model"), given.get("model"))
    if model_path is None:
        raise InputError("no model here (model/, sequence/model/, done.json, track.json's "
                         "inputs): give --model", folder)
    energy_path = Path(energy) if energy is not None else next(
        (p for p in (folder / "energy", folder / "energy_smoothed")
         if (p / "summary.json").is_file()), None)
    tdir = track_json.parent if track_json is not None else None
    overlay_path = None if overlay is False else Path(overlay) if overlay is not None else _first(
        *((tdir / "overlay.mp4", tdir / "overlay.avi") if tdir is not None else ()),
        folder / "track" / "overlay.mp4", folder / "track" / "overlay.avi")
    video_path = Path(video) if video is not None else _first(meta.get("video"))
    config = meta.get("config") if isinstance(meta.get("config"), dict) else {}
    side = side or (config.get("side") if config.get("side") in ("right", "left") else "right")
    g_src = None
    if gravity is not None:
        g, g_src = check_gravity(gravity, "--gravity"), "--gravity"
    else:
        g = None
        places = [poses_path.parent / "meta.json", folder / "meta.json",
                  folder / "sequence" / "meta.json"]
        if video_path is not None:
            places.append(video_path.parent / "meta.json")
        for place in places:
            found = gravity_from_meta(place)
            if found is not None:
                g, g_src = found[0], f"{place} gravity_cam"
                break
    return Inputs(folder, poses_path, model_path, energy_path, overlay_path, video_path,
                  meta.get("camera") if isinstance(meta.get("camera"), dict) else None,
                  meta.get("working_width"), side, g, g_src, meta)


# --- video --------------------------------------------------------------------------------------

def h264_available() -> bool:
    """Whether PyAV (the ``report`` extra) and its libx264 encoder are there."""
    try:
        import av
        av.codec.Codec("libx264", "w")
    except Exception:  # ImportError, or a PyAV built without libx264
        return False
    return True


class _FirstFrame:
    """Passes frames through, keeping the first one (the video's poster)."""

    def __init__(self, frames):
        self.frames, self.first = frames, None

    def __iter__(self):
        for img in self.frames:
            if self.first is None:
                self.first = np.array(img)
            yield img


def _jpeg_data_uri(img: np.ndarray) -> str:
    import cv2

    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 85])
    return "data:image/jpeg;base64," + base64.b64encode(buf.tobytes()).decode("ascii") if ok \
        else ""


def write_h264(frames, path: str | Path, fps: float, crf: int = 23) -> dict:
    """Encode BGR frames (uint8, H×W×3) to an H.264 MP4 that browsers play.

    libx264 (PyAV), yuv420p, ``+faststart`` (the index first), odd sizes padded to even. Written
    to a temporary name beside ``path``, then renamed.

    Returns
    -------
    dict
        ``frames``, ``width``, ``height``, ``fps``, ``bytes``, ``seconds``.
    """
    import av

    from monotrack.io import atomic_path

    path = Path(path)
    t0 = _time.perf_counter()
    n = 0
    W = H = 0
    # +faststart (the index before the data, for browsers) re-reads the file by its name: the
    # encoder writes a real temporary file beside ``path``, renamed onto it when complete
    with atomic_path(path) as tmp:
        container = av.open(str(tmp), "w", format="mp4", options={"movflags": "+faststart"})
        stream = None
        try:
            for img in frames:
                img = np.ascontiguousarray(img, dtype=np.uint8)
                if img.ndim == 2:
                    img = np.repeat(img[:, :, None], 3, axis=2)
                if stream is None:
                    from fractions import Fraction

                    H, W = img.shape[0] + img.shape[0] % 2, img.shape[1] + img.shape[1] % 2
                    rate = Fraction(float(fps)).limit_denominator(1001)
                    stream = container.add_stream("libx264", rate=rate)
                    stream.width, stream.height, stream.pix_fmt = W, H, "yuv420p"
                    stream.options = {"crf": str(int(crf)), "preset": "medium"}
                if img.shape[:2] != (H, W):
                    img = np.pad(img, ((0, H - img.shape[0]), (0, W - img.shape[1]), (0, 0)),
                                 mode="edge")
                for packet in stream.encode(av.VideoFrame.from_ndarray(img, format="bgr24")):
                    container.mux(packet)
                n += 1
            if stream is None:
                raise InputError("no frame to encode", path)
            for packet in stream.encode():
                container.mux(packet)
            container.close()  # the index written: a failure here is the write's
        except BaseException:
            with contextlib.suppress(Exception):
                container.close()
            raise
    return {"frames": n, "width": W, "height": H, "fps": float(fps),
            "bytes": path.stat().st_size, "seconds": _time.perf_counter() - t0}


def video_info(path: str | Path) -> dict:
    """Codec, profile, pixel format, size and frame count of a video's first stream (PyAV when
    present, else OpenCV's FourCC)."""
    try:
        import av
    except ImportError:
        import cv2

        cap = cv2.VideoCapture(str(path))
        fourcc = int(cap.get(cv2.CAP_PROP_FOURCC))
        info = {"codec": "".join(chr((fourcc >> 8 * i) & 0xFF) for i in range(4)).strip(),
                "width": int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
                "height": int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)),
                "frames": int(cap.get(cv2.CAP_PROP_FRAME_COUNT)),
                "fps": float(cap.get(cv2.CAP_PROP_FPS)), "probe": "opencv fourcc"}
        cap.release()
        return info
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        cc = s.codec_context
        return {"codec": cc.name, "profile": cc.profile, "pix_fmt": cc.pix_fmt,
                "width": cc.width, "height": cc.height, "frames": s.frames,
                "fps": float(s.average_rate) if s.average_rate else None,
                "format": c.format.name, "probe": "pyav"}


def _overlay_frames(src: Path):
    import cv2

    cap = cv2.VideoCapture(str(src))
    try:
        while True:
            ok, img = cap.read()
            if not ok:
                return
            yield img
    finally:
        cap.release()


def _drawn_frames(inputs: Inputs, model, table):
    """The tracked video with the projected model of each frame's pose (lost: none)."""
    import cv2

    from monotrack.camera import Camera
    from monotrack.io import open_video
    from monotrack.track import draw_overlay

    camera = Camera(**{k: v for k, v in inputs.camera.items()
                       if k in ("width", "height", "fx", "fy", "cx", "cy", "dist")})
    rows = {int(f): i for i, f in enumerate(table.frame)}
    status = table.extra.get("status", np.full(len(table), "tracked"))
    reader = open_video(inputs.video)
    first, last = int(table.frame[0]), int(table.frame[-1]) + 1
    for idx, image in reader.frames(first, last):
        if image.shape[1] != camera.width or image.shape[0] != camera.height:
            image = cv2.resize(image, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
        i = rows.get(int(idx))
        img = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image
        if i is not None and np.all(np.isfinite(table.rvec[i])) and \
                np.all(np.isfinite(table.dofs[i])):
            img = draw_overlay(img, model, camera, table.pose(i), table.dofs[i])
        label = f"frame {idx}  {status[i] if i is not None else 'no pose'}"
        cv2.putText(img, label, (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (30, 30, 30), 1,
                    cv2.LINE_AA)
        yield img


# --- figures ------------------------------------------------------------------------------------

def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, dpi=100, format="png")
    _pyplot().close(fig)
    return buf.getvalue()


def _status_runs(status: np.ndarray) -> list[tuple[int, int, str]]:
    runs, start = [], 0
    for i in range(1, len(status) + 1):
        if i == len(status) or status[i] != status[start]:
            runs.append((start, i, str(status[start])))
            start = i
    return runs


def _plot_status(ka) -> bytes:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(10, 1.5))
    t = ka.time
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    for a, b, st in _status_runs(ka.status):
        ax.axvspan(t[a] - dt / 2, t[b - 1] + dt / 2, color=STATUS_COLORS.get(st, "0.5"), lw=0)
    counts = {s: int(np.sum(ka.status == s)) for s in STATUS_COLORS}
    for s, c in STATUS_COLORS.items():
        ax.plot([], [], color=c, lw=8, label=f"{s} ({counts[s]})")
    ax.set_yticks([])
    ax.set_xlim(t[0] - dt / 2, t[-1] + dt / 2)
    ax.set_xlabel("time (s)")
    fig.legend(loc="upper center", ncol=3, fontsize=9, frameon=False)
    fig.subplots_adjust(left=0.03, right=0.98, top=0.72, bottom=0.32)
    return _png(fig)


def _min_span(ax, values, span: float = 2.0) -> None:
    """At least ``span`` degrees on the y axis (a flat curve is not magnified into noise)."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size and np.ptp(v) < span:
        mid = 0.5 * (v.max() + v.min())
        ax.set_ylim(mid - span / 2, mid + span / 2)


def _plot_angles_time(ka) -> bytes:
    plt = _pyplot()
    deg = ka.degrees
    fig, axes = plt.subplots(4 if ka.crank is not None else 3, 1, figsize=(10, 8.5),
                             sharex=True)
    names = ("knee flexion", "knee adduction", "knee internal rotation")
    tdc = np.asarray(ka.crank.boundaries, int) if ka.crank is not None else []
    for j in range(3):
        ax = axes[j]
        ax.plot(ka.time, deg[:, j], color="tab:red", lw=1.1)
        pred = ka.status != "tracked"
        if pred.any():
            ax.plot(ka.time[pred], deg[pred, j], ".", color=STATUS_COLORS["predicted"], ms=3,
                    label="not tracked (predicted)")
            ax.legend(fontsize=8, loc="upper right")
        ax.set_ylabel(f"{names[j]}\n(deg)")
        ax.set_title(_ANGLE_LABELS[j], fontsize=8, loc="left")
        _min_span(ax, deg[:, j])
        for b in tdc:
            ax.axvline(ka.time[b], color="0.6", lw=0.6, ls="--")
        ax.grid(alpha=0.3)
    if ka.crank is not None:
        axes[3].plot(ka.time, ka.crank_angle_deg, ".", color="tab:blue", ms=2)
        axes[3].set_ylabel("crank angle\n(deg)")
        axes[3].set_yticks([0, 90, 180, 270, 360])
        axes[3].grid(alpha=0.3)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("Knee angles (Grood & Suntay) over time; dashed: top dead centre", fontsize=10)
    fig.tight_layout()
    return _png(fig)


def _plot_angles_crank(cf) -> bytes:
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    names = ("knee flexion", "knee adduction", "knee internal rotation")
    x = np.r_[cf.grid_deg, 360.0]

    def closed(a):
        return np.r_[a, a[:1]]

    for j in range(3):
        ax = axes[j]
        for c in cf.curves:
            ax.plot(x, closed(c[:, j]), color="0.75", lw=0.6)
        m, s = closed(cf.mean[:, j]), closed(cf.sd[:, j])
        ax.plot(x, m, color="tab:red", lw=1.6, label=f"mean of {len(cf.curves)} cycles")
        if np.isfinite(s).any():
            ax.fill_between(x, m - s, m + s, color="tab:red", alpha=0.25, lw=0, label="± 1 SD")
        ax.set_ylabel(f"{names[j]}\n(deg)")
        ax.set_title(_ANGLE_LABELS[j], fontsize=8, loc="left")
        _min_span(ax, np.r_[m - np.nan_to_num(s), m + np.nan_to_num(s), cf.curves[:, :, j].ravel()])
        for v in (0, 180, 360):
            ax.axvline(v, color="0.5", lw=0.8, ls="--")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[-1].set_xticks([0, 90, 180, 270, 360], ["0\nTDC", "90", "180\nBDC", "270", "360\nTDC"])
    axes[-1].set_xlabel("crank angle (deg)")
    fig.suptitle("Knee angles against the crank angle: each cycle (grey), mean ± SD over cycles",
                 fontsize=10)
    fig.tight_layout()
    return _png(fig)


# --- energy -------------------------------------------------------------------------------------

@dataclass
class _Energy:
    folder: Path | None
    summary: dict
    work: list[dict]
    images: dict[str, bytes]
    computed: bool = False


def _energy_from(report=None, folder: Path | None = None) -> _Energy | None:
    import csv

    if report is not None:
        imgs = {k: Path(report.files[k]).read_bytes() for k in ("energies.png", "work.png")
                if k in report.files and Path(report.files[k]).is_file()}
        return _Energy(Path(report.out), report.summary, report.work_rows, imgs)
    if folder is None:
        return None
    summary = _read_json(folder / "summary.json")
    work = []
    if (folder / "work.csv").is_file():
        with (folder / "work.csv").open(newline="") as fh:
            for r in csv.DictReader(fh):
                work.append({k: (float(v) if v not in ("", None) else math.nan)
                             for k, v in r.items()})
    imgs = {k: (folder / k).read_bytes() for k in ("energies.png", "work.png")
            if (folder / k).is_file()}
    return _Energy(folder, summary, work, imgs)


# --- the page -----------------------------------------------------------------------------------

@dataclass
class Report:
    """What :func:`build_report` wrote and found.

    Attributes
    ----------
    html : Path
    video : Path or None
        The H.264 overlay, when written.
    video_note : str
        How the video was made, or why there is none.
    angles_csv, cycles_csv : Path
    inputs : Inputs
    angles : KneeAngles
    cycles : CycleFigures
    energy_folder : Path or None
    figures : list of str
        The ids of the page's figures.
    seconds : float
    """

    html: Path
    video: Path | None
    video_note: str
    angles_csv: Path
    cycles_csv: Path
    inputs: Inputs
    angles: object
    cycles: object
    energy_folder: Path | None
    figures: list[str]
    seconds: float
    video_seconds: float = 0.0


def _esc(v) -> str:
    return html.escape(str(v), quote=True)


def _num(v, spec="%.1f") -> str:
    return "–" if v is None or not np.isfinite(v) else spec % v


def _figure(fig_id: str, png: bytes, alt: str, caption: str) -> str:
    data = base64.b64encode(png).decode("ascii")
    return (f'<figure id="{fig_id}"><img alt="{_esc(alt)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{caption}</figcaption></figure>")


def _rel(path: Path, start: Path) -> str:
    return Path(os.path.relpath(Path(path).resolve(), Path(start).resolve())).as_posix()


_CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;max-width:1060px;margin:1.5em auto;
padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.6em;margin-bottom:.2em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;margin:.6em 0}th,td{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th:first-child,td:first-child{text-align:left}thead th{background:#f2f2f2}
figure{margin:.8em 0}figure img{max-width:100%;height:auto;border:1px solid #ddd}
figcaption{font-size:.9em;color:#555}.note{color:#7a4b00;background:#fff6e0;padding:.4em .7em;border-radius:4px}
.sources{font-size:.9em;color:#555}code{font-size:.92em}video{max-width:100%;background:#000}
nav a{margin-right:1em}dl dt{font-weight:600}dl dd{margin:0 0 .5em 1.2em}
"""

#: Marks the page with whether this browser plays the video (shown to the user when not).
_VIDEO_SCRIPT = """
<script>
(function(){var v=document.getElementById('overlay-video');if(!v)return;
var s=document.getElementById('video-state');
function mark(t,ok){document.body.setAttribute('data-video',t);
 if(!ok&&s){s.textContent='This browser cannot play the video here ('+t+'): open '+v.getAttribute('src')+' in a video player.';s.hidden=false;}}
v.addEventListener('loadeddata',function(){mark('playable '+v.videoWidth+'x'+v.videoHeight,true);});
v.addEventListener('error',function(){mark('error '+(v.error?v.error.code:'?'),false);},true);
if(!v.canPlayType('video/mp4; codecs="avc1.640028"'))mark('no H.264 support',false);})();
</script>
"""


def _bikefit_table(cf, ka) -> str:
    from monotrack.biomech._bikefit import CYCLE_FIGURES

    rows = []
    for key, label, unit in CYCLE_FIGURES:
        s = cf.stats[key]
        if key == "knee_medial_travel_mm" and ka.knee_medial is None:
            rows.append(f"<tr><td>{_esc(label)}</td><td colspan=3>not measured (no crank "
                        f"angle or no knee centre)</td></tr>")
            continue
        rows.append(f"<tr><td>{_esc(label)} ({unit})</td><td>{_num(s['mean'])}</td>"
                    f"<td>{_num(s['sd'], '%.2f')}</td><td>{s['n']}</td></tr>")
    return ("<table id=\"bikefit-table\"><thead><tr><th>figure</th><th>mean</th><th>SD</th>"
            "<th>cycles</th></tr></thead><tbody>" + "".join(rows) + "</tbody></table>")


def _cycles_table(cf) -> str:
    head = ("<tr><th>cycle</th><th>frames</th><th>cadence (rpm)</th><th>tracked</th>"
            "<th>flexion TDC</th><th>flexion BDC</th><th>flexion ROM</th><th>medial travel (mm)"
            "</th><th>used</th></tr>")
    body = []
    for r in cf.rows:
        body.append(f"<tr><td>{r['cycle']}</td><td>{r['start_frame']}–{r['end_frame']}</td>"
                    f"<td>{_num(r['cadence_rpm'])}</td><td>{100 * r['tracked_share']:.0f} %</td>"
                    f"<td>{_num(r['flexion_tdc_deg'])}</td><td>{_num(r['flexion_bdc_deg'])}</td>"
                    f"<td>{_num(r['flexion_rom_deg'])}</td>"
                    f"<td>{_num(r['knee_medial_travel_mm'])}</td>"
                    f"<td>{'yes' if r['used'] else _esc('no: ' + r['note'])}</td></tr>")
    return ("<details><summary>every cycle</summary><table id=\"cycles-table\"><thead>" + head
            + "</thead><tbody>" + "".join(body) + "</tbody></table></details>")


def _energy_section(en: _Energy | None, hint: str, html_dir: Path) -> tuple[str, list[str]]:
    if en is None:
        return (f'<section id="energy"><h2>Energies and work</h2><p class="note">{_esc(hint)}'
                f"</p></section>"), []
    s = en.summary
    figs, ids = [], []
    if "energies.png" in en.images:
        ids.append("fig-energies")
        figs.append(_figure("fig-energies", en.images["energies.png"], "segment energies",
                            "Segment energies over time; shaded bands ± 2 SD of the sampled "
                            "pose uncertainty (when the covariances were there)."))
    if "work.png" in en.images:
        ids.append("fig-work")
        figs.append(_figure("fig-work", en.images["work.png"], "work per crank cycle",
                            "Work per crank cycle (Winter's W_n, W_w, W_wb; internal work), "
                            "error bars ± 2 SD of the samples."))
    rows = []
    labels = (("p_wb", "W_wb: within and between segments"), ("p_w", "W_w: within segments"),
              ("p_n", "W_n: no exchange"), ("p_internal", "internal (König)"))
    for k, label in labels:
        vals = [r[k] for r in en.work if k in r and np.isfinite(r[k])]
        sds = [r[f"{k}_sd"] for r in en.work if f"{k}_sd" in r and np.isfinite(r[f"{k}_sd"])]
        mean = float(np.mean(vals)) if vals else math.nan
        sd = float(np.std(vals, ddof=1)) if len(vals) > 1 else math.nan
        band = float(np.mean(sds)) if sds else math.nan
        rows.append(f"<tr><td>{_esc(label)}</td><td>{_num(mean, '%.2f')}</td>"
                    f"<td>{_num(sd, '%.2f')}</td><td>{_num(band, '%.2f')}</td></tr>")
    where = _rel(en.folder, html_dir) if en.folder is not None else ""
    table = ("<table id=\"power-table\"><thead><tr><th>mean power (W)</th><th>mean over cycles"
             "</th><th>SD over cycles</th><th>sampled SD (mean per cycle)</th></tr></thead>"
             "<tbody>" + "".join(rows) + "</tbody></table>")
    seg = ", ".join(f"{k} {v['mass_kg']:.2f} kg" for k, v in (s.get("segments") or {}).items())
    text = (f"<p>{s.get('cycles', len(en.work))} crank cycles, "
            f"{_num(s.get('cadence_rpm_mean'))} rpm; table {_esc(s.get('table'))}, body mass "
            f"{_esc(s.get('body_mass_kg'))} kg ({_esc(s.get('sex'))}): {_esc(seg)}; "
            f"velocities: {_esc(s.get('velocity_source'))}; "
            f"{s.get('samples', 0)} samples for the bands. "
            + ("Computed for this report. " if en.computed else "")
            + f"Files: <a href=\"{_esc(where)}/\">{_esc(where)}/</a> (energies.csv, work.csv, "
              "summary.json).</p>")
    return ('<section id="energy"><h2>Energies and work</h2>' + text + table + "".join(figs)
            + "</section>", ids)


def build_report(folder: str | Path, *, poses=None, model=None, energy=None, overlay=None,
                 video=None, gravity=None, side: str | None = None, mass: float | None = None,
                 sex: str | None = None, html_name: str = "report.html",
                 make_video: bool = True, min_tracked: float = 0.9, title: str | None = None,
                 progress: bool = False) -> Report:
    """Write ``report.html`` (and ``report_overlay.mp4``) into ``folder``, and ``angles.csv``,
    ``cycles.csv`` beside the poses.

    Parameters
    ----------
    folder : str or Path
        The run's folder (inputs found as :func:`find_inputs` says) and where the page goes.
    poses, model, overlay, video : str or Path, optional
        Instead of the ones found; ``overlay=False``: draw the overlay from the tracked video
        (``video``, else ``track.json``'s) even when the track wrote one.
    energy : str, Path or EnergyReport, optional
        An energy folder (with ``summary.json``), or the report of
        :func:`monotrack.biomech.energy_report`; default the one found, else one computed into
        ``folder/energy`` when ``mass`` and ``sex`` are given, else none (the page says so).
    gravity : array-like, optional
        Gravity in camera coordinates (default: ``meta.json``, else +y).
    side : {"right", "left"}, optional
        Default ``track.json``'s, else right.
    mass, sex : optional
        For an energy report computed here.
    make_video : bool
        Write the H.264 overlay (needs the ``report`` extra).
    min_tracked : float
        Share of tracked frames a cycle needs for the statistics.

    Returns
    -------
    Report
    """
    from monotrack.biomech import (
        cycle_figures,
        energy_report,
        knee_angles,
        write_angles_csv,
        write_cycles_csv,
    )
    from monotrack.io import read_pose_csv, write_text
    from monotrack.model import load_model

    t0 = _time.perf_counter()
    folder = Path(folder)
    report_obj = energy if energy is not None and hasattr(energy, "work_rows") else None
    inputs = find_inputs(folder, poses=poses, model=model,
                         energy=None if report_obj is not None else energy, overlay=overlay,
                         video=video, gravity=gravity, side=side)
    model_obj = load_model(inputs.model)
    table = read_pose_csv(inputs.poses, model_obj.dof_names)
    ka = knee_angles(table, model_obj, gravity_cam=inputs.gravity,
                     gravity_source=inputs.gravity_source, side=inputs.side)
    cf = cycle_figures(ka, min_tracked=min_tracked)
    angles_csv = write_angles_csv(inputs.poses.parent / "angles.csv", ka)
    cycles_csv = write_cycles_csv(inputs.poses.parent / "cycles.csv", cf)
    folder.mkdir(parents=True, exist_ok=True)
    html_path = folder / html_name
    html_dir = html_path.parent

    # energy: given, found, or computed
    energy_hint = "no energy report here (give --energy, or --mass and --sex to compute one)"
    en = _energy_from(report_obj, inputs.energy)
    if en is None and mass is not None and sex is not None:
        rep = energy_report(inputs.poses, inputs.model, folder / "energy", body_mass=mass,
                            sex=sex, gravity=inputs.gravity,
                            gravity_source=inputs.gravity_source or "gravity")
        en = _energy_from(rep)
        en.computed = True

    # video
    video_path, video_note, video_seconds, poster = None, "", 0.0, ""
    if make_video:
        src = None
        if inputs.overlay is not None:
            src, how = _overlay_frames(inputs.overlay), \
                f"re-encoded from {_rel(inputs.overlay, html_dir)}"
        elif inputs.video is not None and inputs.camera is not None:
            src, how = _drawn_frames(inputs, model_obj, table), \
                f"drawn on {inputs.video.name} from {_rel(inputs.poses, html_dir)}"
        if src is None:
            video_note = "no video: no overlay and no tracked video found (give --overlay or --video)"
        elif not h264_available():
            video_note = H264_HINT
        else:
            fps = float(inputs.track_meta.get("fps") or 0) or (
                1.0 / float(np.median(np.diff(table.time))) if len(table) > 1 else 30.0)
            video_path = html_dir / "report_overlay.mp4"
            src = _FirstFrame(src)
            info = write_h264(src, video_path, fps)
            poster = _jpeg_data_uri(src.first) if src.first is not None else ""
            video_seconds = info["seconds"]
            video_note = (f"H.264 ({info['width']}×{info['height']}, {info['frames']} frames, "
                          f"{info['fps']:g} frames/s, {info['bytes'] / 1e6:.1f} MB), {how}")
    else:
        video_note = "no video (not asked for)"

    # the page
    figures, parts = [], []
    name = title or f"monotrack report: {folder.resolve().name}"
    import monotrack

    src_rows = [("poses", _rel(inputs.poses, html_dir)), ("model", _rel(inputs.model, html_dir)),
                ("gravity", ka.gravity_source), ("side", ka.side),
                ("energy", _rel(en.folder, html_dir) if en is not None and en.folder else "none")]
    parts.append(f"<h1>{_esc(name)}</h1><p class=\"sources\">"
                 + "; ".join(f"{_esc(k)}: <code>{_esc(v)}</code>" for k, v in src_rows)
                 + f"; {len(ka)} frames, {_num(ka.time[-1] - ka.time[0], '%.2f')} s.</p>")
    parts.append('<nav><a href="#video">video</a><a href="#status">frame status</a>'
                 '<a href="#bikefit">bike fit</a><a href="#angles-crank">angles vs crank</a>'
                 '<a href="#angles-time">angles vs time</a><a href="#energy">energy</a>'
                 '<a href="#definitions">definitions</a><a href="#files">files</a></nav>')
    if video_path is not None:
        rel = _rel(video_path, html_dir)
        parts.append(f'<section id="video"><h2>Overlay video</h2><video id="overlay-video" '
                     f'controls muted loop playsinline preload="metadata" src="{_esc(rel)}"'
                     + (f' poster="{poster}"' if poster else "") + ">"
                     f'<a href="{_esc(rel)}">{_esc(rel)}</a></video>'
                     f'<p class="note" id="video-state" hidden></p>'
                     f"<p>{_esc(video_note)}. The projected model on every frame: mesh edges "
                     "(blue), occluding contours (yellow), matched points (green), matched limbs "
                     "(magenta).</p></section>")
    else:
        link = ""
        if inputs.overlay is not None:
            rel = _rel(inputs.overlay, html_dir)
            link = f' The track\'s own overlay: <a href="{_esc(rel)}">{_esc(rel)}</a>.'
        parts.append(f'<section id="video"><h2>Overlay video</h2><p class="note">'
                     f"{_esc(video_note)}.{link}</p></section>")
    counts = {s: int(np.sum(ka.status == s)) for s in STATUS_COLORS}
    figures.append("fig-status")
    parts.append('<section id="status"><h2>Frame status</h2>'
                 + _figure("fig-status", _plot_status(ka), "status of every frame",
                           "Every frame: " + ", ".join(f"{v} {k}" for k, v in counts.items())
                           + " (tracked: measured and agreeing; predicted: the motion model "
                           "alone or a weak measurement; lost: no pose).") + "</section>")
    crank_line = f"<p>{_esc(ka.crank_note)}.</p>"
    if ka.crank is not None and cf.rows:
        body = (crank_line + f"<p>{cf.n_used} of {len(cf.rows)} complete cycles enter the mean "
                f"± SD (no lost frame, at least {100 * cf.min_tracked:.0f} % tracked).</p>"
                + _bikefit_table(cf, ka) + _cycles_table(cf))
    else:
        body = crank_line + f'<p class="note">{_esc(cf.note or ka.crank_note)}: no per-cycle ' \
                            "figures.</p>"
    parts.append('<section id="bikefit"><h2>Bike-fit figures</h2>' + body + "</section>")
    if cf.curves.shape[0]:
        figures.append("fig-angles-crank")
        parts.append('<section id="angles-crank"><h2>Knee angles against the crank angle</h2>'
                     + _figure("fig-angles-crank", _plot_angles_crank(cf),
                               "knee angles against the crank angle",
                               f"{cf.curves.shape[0]} cycles resampled every "
                               f"{cf.grid_deg[1] - cf.grid_deg[0]:g}° of crank angle; red: "
                               "mean, band: ± 1 SD over cycles.") + "</section>")
    else:
        parts.append('<section id="angles-crank"><h2>Knee angles against the crank angle</h2>'
                     '<p class="note">no complete cycle to show.</p></section>')
    figures.append("fig-angles-time")
    parts.append('<section id="angles-time"><h2>Knee angles over time</h2>'
                 + _figure("fig-angles-time", _plot_angles_time(ka), "knee angles over time",
                           "Grood & Suntay angles of the shank relative to the thigh, degrees "
                           "(the values of angles.csv).") + "</section>")
    sec, ids = _energy_section(en, energy_hint, html_dir)
    parts.append(sec)
    figures += ids
    parts.append(_DEFINITIONS)
    files = [("angles.csv", angles_csv), ("cycles.csv", cycles_csv)]
    if video_path is not None:
        files.append(("report_overlay.mp4", video_path))
    parts.append('<section id="files"><h2>Files</h2><ul>' + "".join(
        f'<li><a href="{_esc(_rel(p, html_dir))}">{_esc(_rel(p, html_dir))}</a></li>'
        for _, p in files) + "</ul></section>")
    parts.append(f"<footer><p class=\"sources\">monotrack {_esc(monotrack.__version__)}; "
                 "definitions and columns: docs/report.md.</p></footer>")
    page = ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n"
            f"<title>{_esc(name)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
            + "\n".join(parts) + "\n" + (_VIDEO_SCRIPT if video_path is not None else "")
            + "</body>\n</html>\n")
    write_text(html_path, page)
    if progress:
        print(f"monotrack: report {html_path} ({len(page) / 1e6:.1f} MB)", file=sys.stderr)
    return Report(html_path, video_path, video_note, angles_csv, cycles_csv, inputs, ka, cf,
                  en.folder if en is not None else None, figures, _time.perf_counter() - t0,
                  video_seconds)


_DEFINITIONS = """<section id="definitions"><h2>Definitions</h2><dl>
<dt>Knee angles</dt><dd>Grood &amp; Suntay (1983) joint coordinate system of the shank relative
to the thigh: flexion about the thigh's medio-lateral axis (0° = straight leg), ab/adduction about
the floating axis (+ = varus), axial rotation about the shank's long axis (+ = internal).</dd>
<dt>Crank angle</dt><dd>The angle of the ankle joint centre about the centre of the circle fitted
to its path, 0° at the circle's highest point (along −gravity), growing with pedalling. It is the
ankle's angle, not the crank arm's: the foot shifts it by a phase that varies with ankling.</dd>
<dt>Top / bottom dead centre (TDC / BDC)</dt><dd>Crank angle 0° / 180°; the knee angle there is
interpolated linearly between the two frames around it.</dd>
<dt>Cycle</dt><dd>From one top dead centre to the next. It enters the mean ± SD when none of its
frames is lost and most are tracked (see the bike-fit section).</dd>
<dt>Range of motion</dt><dd>Largest minus smallest value over a cycle's frames.</dd>
<dt>Knee medio-lateral travel</dt><dd>Largest minus smallest distance of the knee centre from the
plane of the ankle's circle over a cycle. Seen from the side this distance lies along the
camera's depth, the direction a single camera measures worst.</dd>
<dt>Energies</dt><dd>Winter's segment energies and work per cycle, König's internal kinetic
energy (docs/biomech.md); bands from sampling the poses' covariances.</dd>
</dl></section>"""


# --- headless browser ---------------------------------------------------------------------------

_QT_MAIN = r"""
import json, os, sys
html, png, width, max_height, out = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
os.environ.setdefault("QTWEBENGINE_CHROMIUM_FLAGS", "--no-sandbox --disable-gpu "
                      "--disable-background-networking --disable-component-update")
os.environ.setdefault("QTWEBENGINE_DISABLE_SANDBOX", "1")
from PyQt6.QtCore import QSize, QTimer, QUrl
from PyQt6.QtWidgets import QApplication
from PyQt6.QtWebEngineWidgets import QWebEngineView
app = QApplication(["monotrack-report"])
view = QWebEngineView()
view.resize(QSize(width, 900))
facts = {}
JS = ("JSON.stringify({title: document.title, height: document.documentElement.scrollHeight,"
      "images: Array.from(document.images).map(function(i){return {id: i.parentNode.id,"
      " complete: i.complete, width: i.naturalWidth};}),"
      "sections: Array.from(document.querySelectorAll('section')).map(function(s){return s.id;}),"
      "video: document.body.getAttribute('data-video'),"
      "h264: (function(){var v=document.createElement('video');"
      "return v.canPlayType('video/mp4; codecs=\"avc1.640028\"');})()})")
def shoot():
    img = view.grab()
    facts["saved"] = bool(img.save(png))
    facts["size"] = [img.width(), img.height()]
    with open(out, "w") as fh:
        json.dump(facts, fh)
    app.quit()
def measured(result):
    facts.update(json.loads(result))
    view.resize(QSize(width, min(max_height, int(facts["height"]) + 16)))
    QTimer.singleShot(1500, shoot)
def loaded(ok):
    facts["loaded"] = bool(ok)
    QTimer.singleShot(1500, lambda: view.page().runJavaScript(JS, measured))
view.loadFinished.connect(loaded)
view.load(QUrl.fromLocalFile(os.path.abspath(html)))
view.show()
QTimer.singleShot(60000, app.quit)
app.exec()
"""


def _trim_png(path: Path) -> None:
    """Cut the uniform rows below a page's content (chromium shoots the whole window)."""
    from PIL import Image

    with Image.open(path) as im:
        a = np.asarray(im.convert("RGB"))
    rows = np.flatnonzero(np.any(a != a[-1:, :, :], axis=(1, 2)))
    if len(rows) and rows[-1] + 17 < len(a):
        Image.fromarray(a[:rows[-1] + 17]).save(path)


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        p = shutil.which(name)
        if p:
            return p
    return None


def screenshot(html_path: str | Path, png_path: str | Path, *, width: int = 1100,
               max_height: int = 16000, backend: str = "auto", timeout: float = 120.0) -> dict:
    """Render a page in a headless browser to a PNG and return what the browser saw.

    Backends, none of which downloads anything: ``qt`` (Qt WebEngine's Chromium, from the
    ``PyQt6-WebEngine`` wheel, offscreen; it also reports the page's images, sections, height and
    whether it can play H.264) or ``chromium`` (a ``chromium`` binary on the PATH, e.g.
    Debian's; screenshot and the DOM after scripts). ``auto``: qt, else chromium.

    Returns
    -------
    dict
        ``backend``, ``png``, and what the backend reports (``title``, ``images``, ``sections``,
        ``video``, ``h264`` …).

    Raises
    ------
    InputError
        Field ``backend``: none is available, or it failed.
    """
    html_path, png_path = Path(html_path).resolve(), Path(png_path).resolve()
    tried = []
    order = ("qt", "chromium") if backend == "auto" else (backend,)
    for b in order:
        if b == "qt":
            try:
                import importlib.util

                if importlib.util.find_spec("PyQt6.QtWebEngineWidgets") is None:
                    raise ImportError
            except (ImportError, ValueError):
                tried.append("qt: PyQt6-WebEngine not installed")
                continue
            facts_path = png_path.with_suffix(".facts.json")
            proc = subprocess.run([sys.executable, "-c", _QT_MAIN, str(html_path), str(png_path),
                                   str(width), str(max_height), str(facts_path)],
                                  capture_output=True, text=True, timeout=timeout)
            if proc.returncode != 0 or not facts_path.exists():
                tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
                tried.append(f"qt: exit status {proc.returncode} ({tail})")
                continue
            facts = json.loads(facts_path.read_text())
            facts_path.unlink()
            return {"backend": "qt", "png": str(png_path), **facts}
        if b == "chromium":
            exe = _chromium()
            if exe is None:
                tried.append("chromium: none on the PATH")
                continue
            import tempfile

            flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                     "--no-first-run", "--disable-background-networking",
                     "--disable-component-update", "--disable-sync", "--hide-scrollbars",
                     "--virtual-time-budget=5000"]
            with tempfile.TemporaryDirectory() as profile:
                url = html_path.as_uri()
                dom = subprocess.run([exe, *flags, f"--user-data-dir={profile}", "--dump-dom",
                                      url], capture_output=True, text=True, timeout=timeout)
                shot = subprocess.run([exe, *flags, f"--user-data-dir={profile}",
                                       f"--screenshot={png_path}",
                                       f"--window-size={width},{max_height}", url],
                                      capture_output=True, text=True, timeout=timeout)
            if shot.returncode != 0 or not png_path.exists():
                tail = (shot.stderr.strip().splitlines() or ["no output"])[-1]
                tried.append(f"chromium: exit status {shot.returncode} ({tail})")
                continue
            import re

            _trim_png(png_path)
            m = re.search(r'<body[^>]*data-video="([^"]*)"', dom.stdout)
            return {"backend": "chromium", "png": str(png_path), "dom": dom.stdout,
                    "video": m.group(1) if m else None}
        else:
            tried.append(f"{b}: unknown backend")
    raise InputError("no headless browser rendered the page (" + "; ".join(tried) + ")",
                     None, "backend")
