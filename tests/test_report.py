"""What users take home (issue 17): the energy report as a library call, ``angles.csv`` in
degrees, the per-crank-cycle bike-fit figures, ``monotrack report``'s HTML page and its H.264
video, and the page in a headless browser when one is on the machine."""

from __future__ import annotations

import base64
import csv
import html.parser
import json
import math
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_biomech_helpers import pedalling_angles, pedalling_table, standin_leg

from monotrack.biomech import (
    ANGLE_COLUMNS,
    cycle_figures,
    energy_report,
    knee_angles,
    write_angles_csv,
    write_cycles_csv,
)
from monotrack.cli import main
from monotrack.io import read_pose_csv, write_pose_csv
from monotrack.model import load_model, save_model
from monotrack.report import H264_HINT, build_report, h264_available, screenshot, video_info

CADENCE = 67.0  # rpm: at 100 frames/s the dead centres fall between frames
ANGLE_HEADER = ["frame", "time", "status", *ANGLE_COLUMNS, "crank_angle_deg", "crank_cycle",
                "knee_medial_mm"]


def read_csv(path):
    with Path(path).open(newline="") as fh:
        return list(csv.DictReader(fh))


def fl(v):
    return float(v)  # "nan" -> nan


# --- fixtures -----------------------------------------------------------------------------------

def _pedalling(duration=3.0, cadence=CADENCE, lost=(), predicted=(), varus_deg=0.0):
    """The stand-in right leg pedalling (ankle exactly on a 0.17 m crank circle, top dead centre
    at t = 0), with an axial rotation of the shank (which leaves the ankle where it is) and
    optionally a varus swing (which moves it off the circle), some frames lost, some predicted."""
    t = pedalling_table(duration=duration, cadence_rpm=cadence)
    n = len(t)
    psi = 2 * np.pi * cadence / 60.0 * t.time
    t.dofs[:, 1] = np.radians(3.0) * np.sin(psi + 0.4)   # internal rotation
    t.dofs[:, 2] = np.radians(varus_deg) * np.sin(psi - 1.0)
    status = np.full(n, "tracked", dtype=object)
    for a, b in predicted:
        status[a:b] = "predicted"
    for a, b in lost:
        status[a:b] = "lost"
        t.rvec[a:b] = t.tvec[a:b] = t.dofs[a:b] = np.nan
    t.extra["status"] = status
    return t


@pytest.fixture
def pedal_dir(tmp_path):
    """A folder with the stand-in model, its poses.csv (and a meta.json with +y gravity)."""
    save_model(standin_leg(), tmp_path / "model")
    table = _pedalling(lost=[(12, 16)], predicted=[(140, 152)])
    write_pose_csv(tmp_path / "poses.csv", table)
    (tmp_path / "meta.json").write_text(json.dumps({"gravity_cam": [0.0, 1.0, 0.0]}))
    return tmp_path


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A synthetic cycling-leg run laid out like `monotrack demo`'s: sequence/ (90 frames at 90
    rpm: two crank cycles) and track/ (tracked, with the mp4v overlay)."""
    from monotrack import load_camera
    from monotrack.io import read_init
    from monotrack.synth import SynthConfig, write_sequence
    from monotrack.track import track_video

    d = tmp_path_factory.mktemp("run")
    write_sequence(SynthConfig(frames=90, fps=60.0, seed=1, cadence_rpm=90.0, output="png"),
                   d / "sequence", overwrite=True, progress=False)
    model = load_model(d / "sequence" / "model")
    init = read_init(d / "sequence" / "init.json", model.dof_names)
    track_video(d / "sequence" / "frames", model, load_camera(d / "sequence" / "camera.json"),
                init, d / "track", fps=60.0, overlay=d / "track" / "overlay.mp4", progress=False)
    return d


# --- the energy report as a library function ----------------------------------------------------

def test_energy_report_writes_what_the_command_writes(pedal_dir, tmp_path):
    np.save(pedal_dir / "covariance.npy", _covariance(read_pose_csv(pedal_dir / "poses.csv")))
    rep = energy_report(pedal_dir, str(pedal_dir / "model"), tmp_path / "lib", body_mass=70.0,
                        sex="male", n_samples=4, gravity_source="--gravity",
                        model_label=str(pedal_dir / "model"), velocity="differentiate")
    assert main(["energy", str(pedal_dir), "--model", str(pedal_dir / "model"), "--mass", "70",
                 "--sex", "male", "--samples", "4", "--velocity", "differentiate", "--out",
                 str(tmp_path / "cli")]) == 0
    for name in ("energies.csv", "work.csv", "summary.json", "energies.png", "work.png"):
        assert rep.files[name] == tmp_path / "lib" / name
        assert rep.files[name].read_bytes() == (tmp_path / "cli" / name).read_bytes(), name
    # the results are in the returned report: nothing to read back
    assert rep.summary == json.loads((tmp_path / "lib" / "summary.json").read_text())
    work = read_csv(tmp_path / "lib" / "work.csv")
    assert len(rep.work_rows) == len(work) == rep.summary["cycles"] >= 2
    for row, written in zip(rep.work_rows, work):
        assert {k: float(v) for k, v in written.items()} == row
    assert rep.message.startswith(f"{len(work)} crank cycles") and str(tmp_path / "lib") in \
        rep.message


def test_batch_runs_the_energy_report_as_the_command_does(pedal_dir, tmp_path):
    from monotrack.batch._task import _energy

    spec = {"model": str(pedal_dir / "model"), "mass_kg": 70, "sex": "female",
            "energy": {"table": "dempster", "samples": 3}}
    rep = _energy(pedal_dir / "poses.csv", spec, [0.0, 0.8, 0.6], tmp_path / "batch")
    assert main(["energy", str(pedal_dir / "poses.csv"), "--model", spec["model"], "--mass",
                 "70", "--sex", "female", "--table", "dempster", "--samples", "3", "--gravity",
                 "0", "0.8", "0.6", "--out", str(tmp_path / "cli")]) == 0
    for name in ("energies.csv", "work.csv", "summary.json"):
        assert (tmp_path / "batch" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes()
    assert (tmp_path / "batch" / "energy.log").read_text() == rep.message + "\n"


def test_energy_report_names_the_option_of_a_bad_value(pedal_dir, tmp_path):
    from monotrack.errors import InputError

    with pytest.raises(InputError) as exc:
        energy_report(pedal_dir, pedal_dir / "model", tmp_path, sex="male")
    assert exc.value.field == "body_mass" and exc.value.file is None
    with pytest.raises(InputError) as exc:
        energy_report(pedal_dir, pedal_dir / "model", tmp_path, seed=-1)
    assert exc.value.field == "seed"


def _covariance(table):
    C = np.zeros((len(table), 9, 9))
    C[:, 6, 6] = np.radians(0.5) ** 2
    lost = ~np.all(np.isfinite(table.dofs), axis=1)
    C[lost] = np.nan
    return C


# --- angles.csv ---------------------------------------------------------------------------------

@pytest.mark.parametrize("varus_deg", [0.0, 2.0])
def test_angles_csv_is_poses_csv_in_degrees(pedal_dir, varus_deg):
    model = load_model(pedal_dir / "model")
    write_pose_csv(pedal_dir / "poses.csv", _pedalling(lost=[(12, 16)], predicted=[(140, 152)],
                                                       varus_deg=varus_deg))
    table = read_pose_csv(pedal_dir / "poses.csv", model.dof_names)
    ka = knee_angles(table, model, gravity_cam=[0, 1, 0])
    path = write_angles_csv(pedal_dir / "angles.csv", ka)
    # a varus swing of 2 deg moves the ankle +-15 mm off the crank plane, tilting the fitted
    # circle: measured 0.42 deg of crank angle at most; without, the ankle is on the crank
    crank_tol = 1e-6 if varus_deg == 0 else 0.5
    rows = read_csv(path)
    with path.open() as fh:
        assert fh.readline().strip().split(",") == ANGLE_HEADER
    assert [int(r["frame"]) for r in rows] == list(table.frame)
    assert [r["status"] for r in rows] == list(table.extra["status"])
    ip, isd = model.part_index("thigh"), model.part_index("shank")
    for i in range(len(table)):
        r = rows[i]
        assert float(r["time"]) == pytest.approx(table.time[i], abs=1e-9)
        if r["status"] == "lost":
            assert all(math.isnan(fl(r[c])) for c in ANGLE_COLUMNS + ("crank_angle_deg",))
            continue
        # independently: the shank in the thigh's frame, Grood & Suntay = intrinsic Y-X-Z
        kin = model.kinematics(table.pose(i), table.dofs[i])
        R = kin.cam_T_parts[ip, :3, :3].T @ kin.cam_T_parts[isd, :3, :3]
        flex, add, rot = Rotation.from_matrix(R).as_euler("YXZ", degrees=True)
        assert fl(r["knee_flexion_deg"]) == pytest.approx(flex, abs=1e-4)
        assert fl(r["knee_adduction_deg"]) == pytest.approx(add, abs=1e-4)
        assert fl(r["knee_internal_rotation_deg"]) == pytest.approx(rot, abs=1e-4)
        # the crank angle: top dead centre at t = 0, 4 decimals in the file
        psi = math.degrees(2 * math.pi * CADENCE / 60.0 * table.time[i])
        got = fl(r["crank_angle_deg"])
        assert 0.0 <= got < 360.0
        assert (got - psi + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=crank_tol + 1e-4)
        if varus_deg == 0:  # a dead centre belongs to the frame nearest its crossing
            step = 360.0 * CADENCE / 60.0 * (table.time[1] - table.time[0])
            assert int(r["crank_cycle"]) == math.floor((psi + step / 2) / 360.0) + 1
    # flexion is the DOF itself (degrees, not radians) up to the small rotations' coupling
    ok = np.isfinite(table.dofs[:, 0])
    assert np.abs(ka.degrees[ok, 0] - np.degrees(table.dofs[ok, 0])).max() < 0.2


def test_no_crank_angle_when_the_ankle_path_is_no_circle(pedal_dir):
    model = load_model(pedal_dir / "model")
    table = read_pose_csv(pedal_dir / "poses.csv", model.dof_names)
    still = table.select(np.arange(len(table)))
    still.rvec[:] = table.rvec[0]
    still.dofs[:] = table.dofs[0]
    still.tvec[:] = table.tvec[0] + np.linspace(0, 0.2, len(table))[:, None] * [1, 0, 0]
    ka = knee_angles(still, model)
    assert ka.crank is None and "no circle" in ka.crank_note
    rows = read_csv(write_angles_csv(pedal_dir / "a.csv", ka))
    assert all(math.isnan(fl(r["crank_angle_deg"])) and r["crank_cycle"] == "nan" for r in rows)
    assert cycle_figures(ka).rows == []


# --- bike-fit figures per crank cycle -----------------------------------------------------------

def test_dead_centre_figures_against_the_known_crank_phase(pedal_dir):
    model = load_model(pedal_dir / "model")
    table = read_pose_csv(pedal_dir / "poses.csv", model.dof_names)
    ka = knee_angles(table, model)
    cf = cycle_figures(ka)
    period = 60.0 / CADENCE
    assert len(cf.rows) == 3  # 3 s at 67 rpm: 3.35 turns
    _, flex_tdc, _ = pedalling_angles(np.array([0.0]), CADENCE)
    _, flex_bdc, _ = pedalling_angles(np.array([0.5 * period]), CADENCE)
    # the exact knee flexion over a turn, finely sampled, for the range of motion
    _, fine, _ = pedalling_angles(np.linspace(0, period, 20001), CADENCE)
    for r in cf.rows:
        # the dead centres fall between frames: linear interpolation over 2.4 deg of crank
        # (measured errors <= 0.026 deg); the range of motion from the frames misses the true
        # extremes by a little (measured <= 0.049 deg)
        assert r["flexion_tdc_deg"] == pytest.approx(math.degrees(flex_tdc[0]), abs=0.05)
        assert r["flexion_bdc_deg"] == pytest.approx(math.degrees(flex_bdc[0]), abs=0.05)
        assert r["flexion_rom_deg"] == pytest.approx(math.degrees(np.ptp(fine)), abs=0.1)
        assert r["cadence_rpm"] == pytest.approx(CADENCE, rel=0.02)  # whole frames
        assert r["adduction_rom_deg"] < 1e-9  # no varus here
        assert r["internal_rotation_rom_deg"] == pytest.approx(6.0, abs=0.01)  # 3 deg amplitude
        assert r["knee_medial_travel_mm"] < 1e-3  # a sagittal-plane leg: no medial travel
    # cycle 1 has lost frames, cycle 2 only 86 % tracked: neither enters the statistics
    assert [r["used"] for r in cf.rows] == [False, False, True]
    assert "4 lost frames" in cf.rows[0]["note"] and "% tracked" in cf.rows[1]["note"]
    cf_all = cycle_figures(ka, min_tracked=0.0)
    assert [r["used"] for r in cf_all.rows] == [False, True, True]
    # mean ± SD over the used cycles
    vals = [r["flexion_bdc_deg"] for r in cf_all.rows if r["used"]]
    s = cf_all.stats["flexion_bdc_deg"]
    assert (s["mean"], s["sd"], s["n"]) == (pytest.approx(np.mean(vals)),
                                            pytest.approx(np.std(vals, ddof=1)), 2)
    # the curves against the crank angle: the exact flexion at each crank angle
    assert cf_all.curves.shape == (2, 180, 3)
    _, want, _ = pedalling_angles(np.radians(cf_all.grid_deg) / (2 * np.pi) * period, CADENCE)
    assert np.abs(cf_all.mean[:, 0] - np.degrees(want)).max() < 0.1  # measured 0.036
    assert np.all(cf_all.sd[:, 0] < 0.1)  # the same motion each turn: measured 0.02
    rows = read_csv(write_cycles_csv(pedal_dir / "cycles.csv", cf_all))
    assert [int(r["used"]) for r in rows] == [0, 1, 1]
    assert float(rows[2]["flexion_bdc_deg"]) == pytest.approx(cf_all.rows[2]["flexion_bdc_deg"],
                                                              rel=1e-5)


def test_crank_angle_of_the_synthetic_cyclist_follows_the_pedal(run_dir):
    """On the synth's truth: the ankle-based crank angle against the scene's crank (the pedal):
    the foot between them shifts it by a few degrees (measured -1.4 to 6.1 on the demo)."""
    seq = run_dir / "sequence"
    model = load_model(seq / "model")
    truth = read_pose_csv(seq / "truth.csv", model.dof_names)
    meta = json.loads((seq / "meta.json").read_text())
    ka = knee_angles(truth, model, gravity_cam=meta["gravity_cam"])
    p = meta["scene"]["params"]
    pedal = p["crank_phase0_deg"] + 360.0 * p["cadence_rpm"] / 60.0 * truth.time
    d = (ka.crank_angle_deg - pedal + 180.0) % 360.0 - 180.0
    assert np.all(np.abs(d) < 8.0), (d.min(), d.max())
    cf = cycle_figures(ka)
    assert [r["used"] for r in cf.rows] == [True, True]
    # knee flexion at the pedal's bottom dead centre vs the report's (ankle-based) one
    flex = ka.degrees[:, 0]
    for r, k in zip(cf.rows, (0, 1)):
        at_pedal_bdc = np.interp(360.0 * k + 180.0, pedal, flex)
        assert r["flexion_bdc_deg"] == pytest.approx(at_pedal_bdc, abs=0.5)
    assert 20.0 < cf.stats["knee_medial_travel_mm"]["mean"] < 45.0  # the scene's knee sway


# --- track writes angles.csv --------------------------------------------------------------------

def test_track_writes_angles_csv_beside_poses_csv(run_dir):
    trk = run_dir / "track"
    model = load_model(run_dir / "sequence" / "model")
    poses = read_pose_csv(trk / "poses.csv", model.dof_names)
    rows = read_csv(trk / "angles.csv")
    assert list(rows[0]) == ANGLE_HEADER
    assert len(rows) == len(poses) == 90
    assert [r["status"] for r in rows] == list(poses.extra["status"])
    meta = json.loads((run_dir / "sequence" / "meta.json").read_text())
    ka = knee_angles(poses, model, gravity_cam=meta["gravity_cam"])  # the video's meta.json
    np.testing.assert_allclose([fl(r["knee_flexion_deg"]) for r in rows], ka.degrees[:, 0],
                               atol=1e-4)
    np.testing.assert_allclose([fl(r["crank_angle_deg"]) for r in rows], ka.crank_angle_deg,
                               atol=1e-4)


# --- the HTML page ------------------------------------------------------------------------------

class StrictPage(html.parser.HTMLParser):
    """Checks that every element is closed in order (void elements aside) and collects ids,
    images, links and the video."""

    VOID = {"meta", "img", "br", "hr", "link", "input", "source", "wbr"}

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.stack, self.ids, self.images, self.links, self.videos = [], [], [], [], []
        self.errors = []
        self.doctype = False

    def handle_decl(self, decl):
        self.doctype = decl.lower() == "doctype html"

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.append(a["id"])
        if tag == "img":
            self.images.append((self.stack[-1][1] if self.stack else None, a.get("src", "")))
        if tag == "a" and "href" in a:
            self.links.append(a["href"])
        if tag == "video":
            self.videos.append(a)
        if tag not in self.VOID:
            self.stack.append((tag, a.get("id")))

    def handle_endtag(self, tag):
        if tag in self.VOID:
            return
        if not self.stack or self.stack[-1][0] != tag:
            self.errors.append(f"</{tag}> closes {self.stack[-1] if self.stack else None}")
            return
        self.stack.pop()


def parse_page(path: Path) -> StrictPage:
    p = StrictPage()
    p.feed(path.read_text(encoding="utf-8"))
    p.close()
    assert p.doctype and not p.errors and not p.stack, (p.errors, p.stack)
    assert len(p.ids) == len(set(p.ids)), "duplicate ids"
    return p


def _check_images(page: StrictPage, want: set[str]) -> None:
    figs = {}
    for fig_id, src in page.images:
        m = re.fullmatch(r"data:image/png;base64,([A-Za-z0-9+/=]+)", src)
        assert m, src[:40]
        img = cv2.imdecode(np.frombuffer(base64.b64decode(m.group(1)), np.uint8),
                           cv2.IMREAD_COLOR)
        assert img is not None and img.shape[0] > 50 and img.std() > 5, fig_id
        figs[fig_id] = img
    assert set(figs) == want


def test_report_cli_on_a_synthetic_run(run_dir, capsys):
    assert main(["report", str(run_dir), "--mass", "70", "--sex", "male"]) == 0
    out = capsys.readouterr()
    assert "2/2 cycles, knee flexion at BDC" in out.out
    page = parse_page(run_dir / "report.html")
    _check_images(page, {"fig-status", "fig-angles-crank", "fig-angles-time", "fig-energies",
                         "fig-work"})
    for sec in ("video", "status", "bikefit", "angles-crank", "angles-time", "energy",
                "definitions", "files", "bikefit-table", "power-table"):
        assert sec in page.ids, sec
    for href in page.links:  # every link is a file (or folder) that exists
        if not href.startswith(("#", "http")):
            assert (run_dir / href).exists(), href
    text = (run_dir / "report.html").read_text()
    assert "knee flexion at bottom dead centre" in text
    # the energies were computed for the report (none were there) and the files read back
    summary = json.loads((run_dir / "energy" / "summary.json").read_text())
    assert summary["cycles"] == 2 and summary["body_mass_kg"] == 70.0
    # angles.csv / cycles.csv beside the poses read (the tracker's: no smoothing here)
    rows = read_csv(run_dir / "track" / "cycles.csv")
    assert [int(r["used"]) for r in rows] == [1, 1]
    assert float(rows[0]["cadence_rpm"]) == pytest.approx(90.0)
    assert 25.0 < float(rows[0]["flexion_bdc_deg"]) < 40.0
    if h264_available():
        assert len(page.videos) == 1 and page.videos[0]["src"] == "report_overlay.mp4"
        assert page.videos[0]["poster"].startswith("data:image/jpeg;base64,")
        info = video_info(run_dir / "report_overlay.mp4")
        assert (info["codec"], info["pix_fmt"], info["frames"]) == ("h264", "yuv420p", 90)
        assert (info["width"], info["height"]) == (640, 480) and info["fps"] == 60.0
        head = (run_dir / "report_overlay.mp4").read_bytes()[:4096]
        assert b"moov" in head  # +faststart: the index first, a browser starts at once
    else:
        assert page.videos == [] and H264_HINT in html.unescape(text) and H264_HINT in out.err


def test_report_without_the_extra_says_so_in_one_line(run_dir, tmp_path, monkeypatch, capsys):
    from monotrack import report

    monkeypatch.setattr(report, "h264_available", lambda: False)
    assert main(["report", str(run_dir), "--model", str(run_dir / "sequence" / "model"),
                 "--poses", str(run_dir / "track" / "poses.csv"), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and H264_HINT in err
    page = parse_page(run_dir / "report.html")
    assert page.videos == [] and "track/overlay.mp4" in page.links


def test_report_draws_an_overlay_when_there_is_none(run_dir, tmp_path):
    if not h264_available():
        pytest.skip("the report extra (PyAV) is not installed")
    rep = build_report(run_dir, overlay=False, html_name="drawn.html", make_video=True)
    assert rep.video is not None and "drawn on frames" in rep.video_note
    info = video_info(rep.video)
    assert info["codec"] == "h264" and info["frames"] == 90


def test_report_without_energy_or_video(pedal_dir):
    rep = build_report(pedal_dir, poses=pedal_dir / "poses.csv", make_video=False)
    page = parse_page(rep.html)
    assert "no energy report here" in rep.html.read_text()
    assert {"fig-status", "fig-angles-time", "fig-angles-crank"} <= {f for f, _ in page.images}
    assert rep.video is None and rep.figures == ["fig-status", "fig-angles-crank",
                                                 "fig-angles-time"]


def test_demo_runs_and_writes_its_reports(tmp_path, capsys):
    """One short demo run (the demo is the slowest thing a test can run: all its checks here)."""
    assert main(["demo", "--out", str(tmp_path), "--frames", "30", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "frames: 30 tracked of 30" in out and "pedalling plane" in out
    assert "batch smoothing of the same matches" in out
    for f in ("report.md", "report.json", "dofs.png", "attitudes.png", "overlay_frames.png",
              "track/overlay.mp4", "energy_smoothed/energies.png",
              "track/smooth_batch/poses.csv"):
        assert (tmp_path / f).exists(), f
    assert f"html report: {tmp_path / 'report.html'}" in out
    assert out.strip().endswith(f"report: {tmp_path}/report.md")
    page = parse_page(tmp_path / "report.html")
    assert "fig-energies" in {f for f, _ in page.images}
    figures = json.loads((tmp_path / "report.json").read_text())["report_html"]
    assert Path(figures["angles_csv"]) == tmp_path / "track" / "smooth_batch" / "angles.csv"
    assert len(read_csv(figures["angles_csv"])) == 30
    assert len(read_csv(tmp_path / "track" / "angles.csv")) == 30  # the tracker's
    md = (tmp_path / "report.md").read_text()
    assert "[report.html](report.html)" in md
    # the energy folders were written by the library call, the one-line reports beside them
    assert (tmp_path / "energy_smoothed.txt").read_text().endswith(
        f"-> {tmp_path / 'energy_smoothed'}\n")
    # the demo's export in OpenSim with no hand edits (issue 17): inverse kinematics of its
    # .trc on the subject-specific .osim gives monotrack's knee angle back
    import importlib.util

    if importlib.util.find_spec("opensim") is None:
        return  # the OpenSim tests skip with their reason (test_opensim_export.py)
    from test_opensim_export import _ik, read_mot

    trc = tmp_path / "osim" / "demo.trc"
    sm = tmp_path / "track" / "smooth_batch"
    for fmt, dest in (("trc", trc), ("mot", trc.with_suffix(".mot"))):
        assert main(["export", str(sm), "--model", str(tmp_path / "sequence" / "model"),
                     "--format", fmt, "--out", str(dest), "--opensim-model", "monotrack",
                     "--mass", "75", "--sex", "male"]) == 0
    cols, rms = _ik(trc.parent, "demo", "monotrack", scale=False)
    _, labels, ours = read_mot(trc.with_suffix(".mot"))
    err = cols["knee_flexion"] - ours[:, labels.index("knee_flexion")]
    print(f"\ndemo in OpenSim: knee error max {np.abs(err).max():.4f} deg; marker RMS mean "
          f"{1000 * rms.mean():.3f} mm")
    assert len(err) == 30 and np.abs(err).max() < 1.0 and 1000 * rms.mean() < 1.0


# --- a headless browser -------------------------------------------------------------------------

def _browser_available() -> bool:
    import importlib.util
    import shutil

    try:
        qt = importlib.util.find_spec("PyQt6.QtWebEngineWidgets") is not None
    except (ImportError, ValueError):
        qt = False
    return qt or shutil.which("chromium") is not None


@pytest.mark.skipif(not _browser_available(),
                    reason="no headless browser: PyQt6-WebEngine (PyPI) or chromium (Debian)")
def test_a_headless_browser_renders_the_page(run_dir, tmp_path):
    rep = build_report(run_dir, html_name="browser.html", mass=70.0, sex="male")
    facts = screenshot(rep.html, tmp_path / "shot.png", width=1000)
    img = cv2.imread(str(tmp_path / "shot.png"))
    assert img is not None and img.shape[1] == 1000 and img.shape[0] > 2000
    assert img.std() > 10  # not a blank page
    if facts["backend"] == "qt":
        assert facts["loaded"] and facts["title"].startswith("monotrack report")
        assert all(i["complete"] and i["width"] > 0 for i in facts["images"])
        assert {"video", "status", "bikefit", "energy"} <= set(facts["sections"])
    else:
        assert "fig-angles-crank" in facts["dom"]
    if rep.video is not None and facts["backend"] == "chromium":
        assert facts["video"] == "playable 640x480"  # Chromium decodes the H.264 overlay
    elif rep.video is not None:  # Qt WebEngine's Chromium has no H.264: the page says so
        assert facts["h264"] == "" and facts["video"] is not None
