"""Writes the notebooks (run once by hand when their text changes): python _make_notebooks.py"""

import nbformat as nbf


def nb(cells):
    n = nbf.v4.new_notebook()
    n.cells = [nbf.v4.new_markdown_cell(c[1]) if c[0] == "md" else nbf.v4.new_code_cell(c[1])
               for c in cells]
    n.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    return n


SETUP = '''import os, json, tempfile
from pathlib import Path
import numpy as np
import matplotlib.pyplot as plt

# The sequence to analyse: a folder written by `monotrack synth` (with truth) and, optionally, the
# folder `monotrack track` wrote for it. Left empty, a short reference clip is made and tracked here.
SEQUENCE = os.environ.get("MONOTRACK_NB_SEQUENCE", "")
TRACKED = os.environ.get("MONOTRACK_NB_TRACKED", "")
FRAMES = int(os.environ.get("MONOTRACK_NB_FRAMES", "120"))   # 120 frames = 2 crank turns at 60 rpm
'''

MAKE = '''from monotrack import load_model, load_camera
from monotrack.io import read_init, read_pose_csv
from monotrack.synth import SynthConfig, write_sequence
from monotrack.track import track_video

work = Path(tempfile.mkdtemp(prefix="monotrack_nb_"))
if not SEQUENCE:
    SEQUENCE = work / "sequence"
    write_sequence(SynthConfig(frames=FRAMES, fps=60.0, seed=0, output="ffv1"), SEQUENCE)
SEQUENCE = Path(SEQUENCE)
model = load_model(SEQUENCE / "model")
camera = load_camera(SEQUENCE / "camera.json")
if not TRACKED:
    TRACKED = work / "track"
    video = next(p for p in (SEQUENCE / "video.avi", SEQUENCE / "video.mp4", SEQUENCE / "frames") if p.exists())
    track_video(video, model, camera, read_init(SEQUENCE / "init.json", model.dof_names), TRACKED,
                fps=60.0, progress=False)
TRACKED = Path(TRACKED)
poses = read_pose_csv(TRACKED / "poses.csv", model.dof_names)
truth = read_pose_csv(SEQUENCE / "truth.csv", model.dof_names)
covariance = np.load(TRACKED / "covariance.npy")
meta = json.loads((SEQUENCE / "meta.json").read_text())
gravity_cam = np.array(meta.get("gravity_cam", [0.0, 1.0, 0.0]))
print(model)
print(f"{len(poses)} tracked frames, {len(truth)} truth frames, gravity in the camera frame {gravity_cam.round(3)}")
'''

energy_cells = [
    ("md", "# Energy analysis of a tracked pedalling sequence\n\n"
           "Why the paper exists: physiologists measured the external work at the ergometer and "
           "missed the internal kinetic energy of the limbs (Winter 1979). This notebook turns "
           "tracked poses into joint angles, segment energies and the mechanical work per crank "
           "cycle, with uncertainty bands from the pose covariances, and compares with the truth "
           "and with published values. It works on any `poses.csv` (or `truth.csv`)."),
    ("code", SETUP),
    ("code", MAKE),
    ("md", "## Knee angles (Grood & Suntay joint coordinate system)\n\n"
           "Flexion about the femur's medio-lateral axis, adduction (varus) about the floating "
           "axis, internal rotation about the tibia's long axis; signs for a right leg: flexion, "
           "varus and internal rotation positive (mirrored for a left leg with `side='left'`)."),
    ("code", '''from monotrack.biomech import joint_angles, ANGLE_NAMES

def stack(table):
    return np.array([table.pose(i).matrix() for i in range(len(table))]), table.dofs

ang_est = np.degrees(joint_angles(model, *stack(poses), side="right"))
ang_true = np.degrees(joint_angles(model, *stack(truth), side="right"))
fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
for j, ax in enumerate(axes):
    ax.plot(truth.time, ang_true[:, j], color="0.3", lw=2, label="truth")
    ax.plot(poses.time, ang_est[:, j], color="tab:red", lw=1, label="tracked")
    ax.set_ylabel(f"{ANGLE_NAMES[j]} (deg)")
    ax.grid(alpha=.3)
axes[0].legend(); axes[-1].set_xlabel("time (s)")
rmse = np.sqrt(np.mean((ang_est - ang_true[:len(ang_est)]) ** 2, axis=0))
print("RMSE (deg):", dict(zip(ANGLE_NAMES, rmse.round(2))))
'''),
    ("md", "## Body segment inertial parameters\n\nde Leva 1996 (male and female), Dempster via "
           "Winter, and the meshes themselves (uniform tissue density), for a 75 kg subject."),
    ("code", '''from monotrack.biomech import segment_inertias
rows = []
for table, sex in (("deleva", "male"), ("deleva", "female"), ("dempster", "male"), ("mesh", "male")):
    seg = segment_inertias(model, table, body_mass=75.0, sex=sex)
    for name, s in seg.items():
        I = np.linalg.eigvalsh(s.inertia_model)
        rows.append((f"{table} {sex if table != 'mesh' else ''}", name, s.mass, s.length, *I))
print(f"{'table':<16}{'segment':<8}{'mass kg':>8}{'length m':>9}  principal inertia about CoM (kg m^2)")
for r in rows:
    length = "-" if r[3] is None else f"{r[3]:.3f}"
    print(f"{r[0]:<16}{r[1]:<8}{r[2]:8.2f}{length:>9}  {r[4]:.4f} {r[5]:.4f} {r[6]:.4f}")
'''),
    ("md", "## Energies with uncertainty bands, and work per crank cycle"),
    ("code", '''from monotrack.biomech import analyse_energy, plot_energies, plot_work
inertias = segment_inertias(model, "deleva", body_mass=75.0, sex="male")
est = analyse_energy(poses, model, inertias, gravity_cam=gravity_cam, covariance=covariance, n_samples=30, seed=0)
ref = analyse_energy(truth, model, inertias, gravity_cam=gravity_cam)
plot_energies(est, work_dir := Path(tempfile.mkdtemp()) / "energies.png")
from IPython.display import Image, display
display(Image(filename=str(work_dir)))
t = est.energies.time
fig, ax = plt.subplots(figsize=(9, 3.5))
for key, color in (("ke_internal", "tab:purple"),):
    if key in est.columns:
        ax.plot(ref.energies.time, ref.columns[key], color="0.3", lw=2, label=f"{key} truth")
        ax.plot(t, est.columns[key], color=color, lw=1, label=f"{key} tracked")
        if est.columns_sd:
            ax.fill_between(t, est.columns[key] - 2 * est.columns_sd[key], est.columns[key] + 2 * est.columns_sd[key], color=color, alpha=.25, label="± 2 SD")
ax.set_xlabel("time (s)"); ax.set_ylabel("J"); ax.legend(); ax.grid(alpha=.3)
print("energy columns:", sorted(est.columns))
'''),
    ("code", '''def table_of(a):
    return [(r["cycle"] + 1, r["cadence_rpm"], r["w_n"], r["w_w"], r["w_wb"], r["w_internal"], r["p_wb"], r["p_internal"]) for r in a.work]
print("cycle  rpm    W_n(J)  W_w(J)  W_wb(J)  internal(J)  P_wb(W)  P_int(W)")
for name, a in (("tracked", est), ("truth", ref)):
    for r in table_of(a):
        print(f"{name:<8}{r[0]:>2} {r[1]:6.1f} {r[2]:7.2f} {r[3]:7.2f} {r[4]:8.2f} {r[5]:11.2f} {r[6]:8.2f} {r[7]:9.2f}")
assert all(r["w_wb"] <= r["w_w"] + 1e-9 <= r["w_n"] + 2e-9 for r in est.work)
'''),
    ("md", "## Against published values\n\n"
           "Hansen, Jørgensen & Sjøgaard (2004) report the internal power of the whole body at "
           "61 rpm as about 8 W with Winter's segment-energy model (14 W with the centre-of-mass "
           "model). Ours is computed for **one leg (thigh + shank) only**, without the foot, the "
           "other leg or the trunk. It is not comparable number for number: (1) the two legs pedal "
           "half a cycle apart, so much of one leg's rise and fall is exchanged with the other's "
           "in a whole-body sum with exchange between segments, which a single leg cannot do; "
           "(2) the foot (about 1.4 % of body mass, fast on the pedal) is missing; (3) the synthetic "
           "leg's proportions and motion are generic, not the cohort's. Internal power rises steeply "
           "with cadence (their 88 and 115 rpm values: 29 and 81 W), as does ours."),
    ("code", '''p_est = np.mean([r["p_internal"] for r in est.work]) if est.work else float("nan")
p_ref = np.mean([r["p_internal"] for r in ref.work]) if ref.work else float("nan")
wb_est = np.mean([r["p_wb"] for r in est.work]) if est.work else float("nan")
print(f"one leg, {meta['config']['cadence_rpm']:.0f} rpm: internal power (Konig, +dE) tracked {p_est:.2f} W, truth {p_ref:.2f} W;"
      f" W_wb power tracked {wb_est:.1f} W")
print("Hansen et al. 2004, whole body, 61 rpm: Winter model ~8 W, CoM model ~14 W")
'''),
    ("md", "## The whole cyclist: both legs, feet included\n\n"
           "The `cyclist` scene (`monotrack synth --scene cyclist`): a lower body (pelvis, two legs "
           "with feet) on a bicycle, at a cadence that ramps between 50 and 110 rpm. The tracker "
           "measures the **near (right) leg** and the pelvis; the far leg is behind the bicycle and "
           "the near leg, held and reported as not measured (docs/tracker.md, \"A lower body\"). "
           "So: both legs' energies and internal work from the truth, and the near leg's from the "
           "track against the truth. The internal work counts one limb per leg (no exchange "
           "between the legs), about the whole body's centre of mass (`reference=\"body\"`: "
           "the trunk still on the saddle); the crank cycles come from the right pedal spindle. "
           "The first cycle holds the filter's start, where the velocities are not known yet "
           "(on 150 frames, seed 0: near leg 22.2 J tracked vs 8.2 J true in cycle 1, 9.3 vs "
           "8.6 J in cycle 2; both legs 19.4 and 20.4 J true)."),
    ("code", '''from monotrack.biomech import mechanical_work, model_limbs
cyc = work / "cyclist"
write_sequence(SynthConfig(scene="cyclist", frames=FRAMES, fps=60.0, seed=0, output="png"), cyc)
body = load_model(cyc / "model")
track_video(cyc / "frames", body, load_camera(cyc / "camera.json"), read_init(cyc / "init.json", body.dof_names),
            work / "cyclist_track", fps=60.0, progress=False, store_matches=False)
b_poses = read_pose_csv(work / "cyclist_track" / "poses.csv", body.dof_names)
b_truth = read_pose_csv(cyc / "truth.csv", body.dof_names)
b_inertias = segment_inertias(body, "deleva", body_mass=75.0, sex="male")  # both thighs, shanks, feet
near = {k: v for k, v in b_inertias.items() if k.endswith("_r")}
# Konig's split about the whole body's centre of mass (75 kg; the trunk still on the saddle), so
# that one leg's internal energy means the same alone and with the other leg
kw = dict(gravity_cam=gravity_cam, reference="body", body_mass=75.0)
both_true = analyse_energy(b_truth, body, b_inertias, cutoff_hz=None, **kw)
near_true = analyse_energy(b_truth, body, near, cutoff_hz=None, **kw)
near_est = analyse_energy(b_poses, body, near, **kw)
print("segments:", list(b_inertias), "limbs:", model_limbs(body, b_inertias))
print(f"{len(both_true.work)} crank cycles (right pedal spindle); cadence",
      [round(r["cadence_rpm"], 1) for r in both_true.work])
print("cycle  rpm   internal work (J): both legs truth | near leg truth | near leg tracked")
for a, b, c in zip(both_true.work, near_true.work, near_est.work):
    print(f"{a['cycle'] + 1:>5} {a['cadence_rpm']:5.1f}   {a['w_internal']:10.2f} | {b['w_internal']:14.2f} | {c['w_internal']:16.2f}")
fig, ax = plt.subplots(figsize=(9, 3.5))
for part, color in (("thigh_r", "tab:blue"), ("shank_r", "tab:orange"), ("foot_r", "tab:green")):
    ax.plot(b_truth.time, near_true.columns[f"{part}_e"], color=color, lw=2, alpha=.4, label=f"{part} truth")
    ax.plot(b_poses.time, near_est.columns[f"{part}_e"], color=color, lw=1, label=f"{part} tracked")
ax.set_xlabel("time (s)"); ax.set_ylabel("segment energy (J)"); ax.legend(ncol=3, fontsize=8); ax.grid(alpha=.3)
'''),
]

walk_cells = [
    ("md", "# Tracking walkthrough\n\nThe method of Lerasle, Rives, Dhome & Yassine (1996) step by "
           "step on a short synthetic clip: the model, the camera, the operator's starting pose, "
           "the first-frame registration on the limbs, the texture points, one tracked frame's "
           "matches, and the result against the truth."),
    ("code", SETUP.replace('"120"', '"40"')),
    ("code", '''from monotrack import load_model, load_camera
from monotrack.io import read_init, read_pose_csv, open_video
from monotrack.synth import SynthConfig, write_sequence
work = Path(tempfile.mkdtemp(prefix="monotrack_walk_"))
if not SEQUENCE:
    SEQUENCE = work / "clip"
    write_sequence(SynthConfig(frames=FRAMES, fps=60.0, seed=0, output="png"), SEQUENCE)
SEQUENCE = Path(SEQUENCE)
model = load_model(SEQUENCE / "model")
camera = load_camera(SEQUENCE / "camera.json")
init = read_init(SEQUENCE / "init.json", model.dof_names)
truth = read_pose_csv(SEQUENCE / "truth.csv", model.dof_names)
frames = list(open_video(SEQUENCE / "frames").frames())
print(model); print(camera)
'''),
    ("md", "## The model at the operator's pose (init.json) on frame 0"),
    ("code", '''from monotrack.track import Tracker, draw_overlay
img0 = frames[0][1]
plt.figure(figsize=(7, 5)); plt.imshow(draw_overlay(img0, model, camera, init.cam_T_model, init.dofs)[..., ::-1]); plt.axis("off")
'''),
    ("md", "## Frame 0: limbs registered under the operator's prior, then texture points"),
    ("code", '''tracker = Tracker(model, camera, fps=60.0)
r0 = tracker.initialize(0, img0, init.cam_T_model, init.dofs)
print("\\n".join(tracker.log))
plt.figure(figsize=(7, 5)); plt.imshow(draw_overlay(img0, model, camera, r0.state.pose, r0.state.dofs, r0)[..., ::-1]); plt.axis("off")
lc = truth.pose(0).localCoordinates(r0.state.pose)
print("frame-0 error: rotation (deg)", np.degrees(lc[:3]).round(2), " translation (mm)", (1000 * lc[3:]).round(1),
      " DOFs (deg)", np.degrees(r0.state.dofs - truth.dofs[0]).round(2))
'''),
    ("md", "## Tracking: prediction, matching, gating, update, LIFO renewal — frame by frame"),
    ("code", '''results = [r0]
for k, img in frames[1:]:
    results.append(tracker.step(k, img))
r = results[len(results) // 2]
print(f"frame {r.frame}: {r.status}, {r.n_points}/{r.n_points_tried} points, {r.n_limbs}/{r.n_limbs_tried} limbs, RMS {r.rms_px:.2f} px")
plt.figure(figsize=(7, 5)); plt.imshow(draw_overlay(frames[r.frame][1], model, camera, r.state.pose, r.state.dofs, r)[..., ::-1]); plt.axis("off")
'''),
    ("md", "## Against the truth"),
    ("code", '''from monotrack.io import PoseTable
from monotrack.evaluate import evaluate_poses, format_evaluation
est = PoseTable.from_poses([r.frame for r in results], [r.frame / 60 for r in results], [r.state.pose for r in results],
                           [r.state.dofs for r in results], model.dof_names, {"status": np.array([r.status for r in results], dtype=object)})
cov = np.array([r.state.covariance[:9, :9] for r in results])
ev = evaluate_poses(est, truth, [d.type for d in model.dofs], cov)
print(format_evaluation(ev))
fig, axes = plt.subplots(len(model.dof_names), 1, figsize=(8, 6), sharex=True)
for j, ax in enumerate(axes):
    ax.plot(truth.time[:len(est)], np.degrees(truth.dofs[:len(est), j]), color="0.3", lw=2, label="truth")
    ax.plot(est.time, np.degrees(est.dofs[:, j]), color="tab:red", lw=1, label="tracked")
    ax.set_ylabel(model.dof_names[j].replace("knee_", "") + " (deg)"); ax.grid(alpha=.3)
axes[0].legend(); axes[-1].set_xlabel("time (s)")
assert ev["frames_tracked"] == len(results)
'''),
    ("md", "## Starting from clicks instead of init.json\n\n"
           "`monotrack init VIDEO --model MODEL --camera CAMERA --landmarks clicks.json --out "
           "init.json` solves the first pose from a few clicked landmarks (see docs/init.md). In a "
           "notebook with an interactive backend (`%matplotlib widget` or `qt`), this cell collects "
           "the clicks; it is skipped when run headless."),
    ("code", '''import matplotlib
names = ["hip_center", "knee_center", "ankle_center"]
if matplotlib.get_backend().lower() not in ("agg", "module://matplotlib_inline.backend_inline"):
    plt.figure(); plt.imshow(img0, cmap="gray"); plt.title("click: " + ", ".join(names))
    clicks = plt.ginput(len(names), timeout=0)
    Path("clicks.json").write_text(json.dumps({"frame": 0, "landmarks": dict(zip(names, map(list, clicks)))}, indent=2))
    print("wrote clicks.json")
else:
    print("non-interactive backend: skipped (run with an interactive backend to click)")
'''),
]

nbf.write(nb(energy_cells), "energy_analysis.ipynb")
nbf.write(nb(walk_cells), "tracking_walkthrough.ipynb")
print("wrote energy_analysis.ipynb, tracking_walkthrough.ipynb")
