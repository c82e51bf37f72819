"""Shared fixtures and the tolerance table (one place for every tolerance the tests use)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from monotrack.camera import Camera
from monotrack.model import ArticulatedModel, Dof, Part, load_model

#: The shipped leg model (data/models/leg).
LEG_PATH = Path(__file__).resolve().parents[1] / "data" / "models" / "leg" / "model.json"

#: The common test camera (VGA, fx != fy, off-centre principal point) and the same camera with
#: distortion (k1, k2, p1, p2, k3). Modules that need another camera define it locally.
CAMERA = Camera(640, 480, 800.0, 780.0, 322.0, 238.0)
CAMERA_DIST = Camera(640, 480, 800.0, 780.0, 322.0, 238.0,
                     np.array([-0.2, 0.05, 1e-3, -2e-3, 0.01]))

#: Tolerances, named once (one table, as kornia does).
TOL = {
    # biomech: kinetic / potential energy against pinocchio's on the same configuration (relative)
    "biomech_pinocchio_rel": 1e-9,
    # biomech: energy identities (König split, rigid translation, closed forms), joules
    "biomech_energy_abs": 1e-9,
    # biomech: mesh mass properties of a box against the closed form (relative)
    "biomech_mesh_rel": 1e-9,
    # biomech: kinetic energy from Butterworth (8 Hz) differentiation vs exact velocities on the
    # 60 rpm synthetic pedalling, interior frames, relative to the peak; measured ~0.008
    "biomech_diff_rel": 0.02,
    # biomech: body twist from unfiltered central differences (1 kHz) vs manifold derivative
    "biomech_twist_abs": 1e-4,
    # biomech: C3D stores float32 millimetres (~2000 mm: eps ~2.4e-4 mm)
    "biomech_c3d_mm": 1e-3,
    # features: ZNCC sub-pixel point matches on an exactly moved analytic texture (px): median,
    # 90th percentile and worst point of 30; worst over 32 runs measured 0.025 / 0.036 / 0.12
    "features_point_median_px": 0.03,
    "features_point_p90_px": 0.06,
    "features_point_px": 0.15,
    # features: step-edge / limb registration on blurred noisy edges (px)
    "features_edge_px": 0.2,
    # features: local affine vs central difference of the tangent-plane mapping (relative)
    "features_affine_rel": 1e-6,
    # analytic vs central-difference Jacobians (step 1e-6): truncation ~1e-12, round-off ~1e-10
    "jacobian_abs": 1e-7,
    # solve: whitened residual Jacobians vs central differences (step 1e-6), relative to the
    # largest entry (whitened entries reach ~1e3 per rad / per m)
    "solve_jacobian_rel": 1e-7,
    # solve: two exact implementations of the same quantity (fast path vs reference path)
    "solve_same_rel": 1e-10,
    # solve: Marginals vs the paper's J+ W J+^T (issue 4: 1e-9 relative)
    "solve_covariance_rel": 1e-9,
    # solve: noise-free data recovers the truth (rad, m)
    "solve_noise_free_abs": 1e-8,
    # solve: peer check, median pose error of localize vs cv2.solvePnP (relative, issue 4)
    "solve_peer_rel": 0.10,
    # forward kinematics against an independent composition
    "fk_abs": 1e-12,
    # calibration: relative error of fx, fy, cx, cy
    "calib_rel": 0.005,
    # render: reprojection of a rendered surface point onto its pixel centre (px), depth (m)
    "render_point_px": 1e-6,
    "render_point_px_distorted": 1e-4,
    "render_depth_abs": 1e-9,
    # render: rendered mask vs cv2.fillPoly union of the projected triangles
    "render_silhouette_iou": 0.99,
    # synth: truth reprojected (independent mask) vs the frame's dark pixels (issue 3)
    "synth_mask_iou": 0.97,
    # synth: exact kinematics of the scenes (m, rad)
    "synth_kinematics_abs": 1e-9,
    # synth cyclist: closed-form solves (Euler, two-axis), placements and pose round trips
    "synth_exact_abs": 1e-12,
    # synth cyclist: central differences of the crank angle vs the cadence (relative)
    "synth_cadence_diff_rel": 1e-6,
    # synth cyclist: lengths of a model rebuilt and saved as PLY (float32 vertices), metres
    "synth_lengths_abs": 1e-6,
    # synth cyclist: float32 images scaled by the exposure gain (relative)
    "synth_float32_rel": 1e-6,
    # synth cyclist: a wheel's outer vertices vs its radius (m)
    "synth_bike_mesh_abs": 1e-3,
    # synth: ZNCC of a surface point's patch across frames after the true motion
    "synth_texture_zncc": 0.9,
    # calibration on synthetic views (tests/test_calibrate.py; measured figures in docs/camera.md)
    "calib_corner_px": 0.5,   # detected vs true corner, any coordinate (measured max ~0.3)
    "calib_rms_px": 0.15,     # overall RMS reprojection error (measured 0.05-0.08)
    "calib_k1_abs": 0.015,    # k1 (true -0.12; measured within 0.008)
    "calib_rot_deg": 0.5,     # per-view board rotation (measured max ~0.3 deg)
    "calib_trans_rel": 0.01,  # per-view board translation, relative to its norm (measured < 0.4 %)
    # camera: round trips (project / unproject) in pixels
    "camera_px": 1e-6,
    # motion: graph filter / smoothers vs textbook KF / RTS twins, relative to max(1, |value|)
    "motion_twin_rel": 1e-9,
    # motion: iSAM2 fixed lag (relinearisation threshold 0.05) vs LM-converged, in posterior sigmas
    "motion_isam_sigma": 0.1,
    # builders: closed-form polyhedral volumes (frustum / prism stacks), relative
    "builders_volume_rel": 1e-9,
    # builders: resampled rings of the same polyline given in another order / direction (m)
    "builders_ring_abs": 1e-12,
    # builders: contour from a binary mask vs the true ellipse, in pixels
    "builders_mask_px": 1.0,
    # model files: PLY stores float32 vertices (trimesh), so |x| < 1 m round-trips to ~6e-8 m
    "model_ply_abs": 1e-7,
    # init: success criteria of an initialisation (docs/init.md): bending DOF, degrees; root
    # origin, metres
    "init_bend_deg": 2.0,
    "init_root_m": 0.010,
    # tracker, cyclist (issue 15's targets): near-leg knee and hip flexion RMSE, degrees
    "cyclist_knee_flexion_deg": 1.0,
    "cyclist_hip_flexion_deg": 2.0,
    # tracker, cyclist: no frame reported tracked has its near knee this far off, degrees
    "cyclist_tracked_knee_max_deg": 5.0,
    # tracker, cyclist (issue 15's target): near-ankle flexion RMSE, degrees (measured 1.7-2.5
    # over 120 frames on tights seeds 0, 1, 3 and jeans seed 0; 2.3 over tights seed 0's first
    # 24 frames: docs/tracker.md)
    "cyclist_ankle_flexion_deg": 3.0,
}


def random_tree_model(rng: np.random.Generator, n_parts: int = 5, dofs_per_joint: int = 2,
                      chain: bool = False) -> ArticulatedModel:
    """A random articulated model: boxes in a random tree (or a chain), mixed DOF types."""
    parts = []
    dofs = []
    for i in range(n_parts):
        mesh = trimesh.creation.box(extents=rng.uniform(0.05, 0.2, 3))
        mesh.apply_translation(rng.normal(0, 0.3, 3))
        parent = None if i == 0 else f"p{(i - 1) if chain else int(rng.integers(0, i))}"
        parts.append(Part(f"p{i}", mesh, parent))
        if i == 0:
            continue
        for j in range(dofs_per_joint):
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
            kind = "translation" if rng.random() < 0.25 else "rotation"
            dofs.append(Dof(f"d{i}_{j}", kind, f"p{i}", axis, rng.normal(0, 0.3, 3)))
    return ArticulatedModel("random", parts, dofs)


@pytest.fixture(scope="session")
def leg_model() -> ArticulatedModel:
    """The shipped leg model, loaded once per session (tests must not mutate it)."""
    return load_model(LEG_PATH)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
