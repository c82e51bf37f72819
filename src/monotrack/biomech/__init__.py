"""Biomechanics of tracked poses: joint angles, segment inertia, energies, work, exports.

Owns what sport scientists compute from ``poses.csv`` (or ``truth.csv``): Grood & Suntay knee
angles, body segment inertial parameters (de Leva 1996, Dempster via Winter, or the meshes),
segment centre-of-mass kinematics (from the smoother's velocities or a zero-lag Butterworth
differentiation), potential / kinetic energies, König's internal kinetic energy, Winter's
mechanical work per crank cycle with sampled uncertainty (:func:`energy_report` writes it),
knee angles in degrees per frame and per crank cycle (``angles.csv``, the bike-fit figures of
``monotrack report``), and exports to C3D, TRC and OpenSim
(.mot with a model's coordinates, marker sets, IK setups, a subject .osim). See
``docs/biomech.md`` and ``docs/opensim.md``.
"""

from monotrack.biomech._analysis import (
    EnergyAnalysis,
    analyse_energy,
    energy_columns,
    sample_poses,
)
from monotrack.biomech._angles import ANGLE_NAMES, grood_suntay_angles, joint_angles
from monotrack.biomech._bikefit import (
    ANGLE_COLUMNS,
    CYCLE_FIGURES,
    CycleFigures,
    KneeAngles,
    cycle_figures,
    knee_angles,
    track_angles,
    write_angles_csv,
    write_cycles_csv,
)
from monotrack.biomech._energy import (
    G_ACCEL,
    CrankCycles,
    Energies,
    SegmentStates,
    crank_cycles,
    mechanical_work,
    segment_energies,
    segment_states,
    work_per_cycle,
)
from monotrack.biomech._export import (
    GapFill,
    LabFrame,
    fill_gaps,
    joint_centers,
    lab_frame,
    lost_rows,
    write_c3d,
    write_mot,
    write_trc,
    yup_R_cam,
)
from monotrack.biomech._inertia import (
    BODY_SEGMENTS,
    DELEVA_1996,
    DEMPSTER_WINTER,
    LEG_SEGMENTS,
    WINTER_DENSITY,
    SegmentInertia,
    SegmentSpec,
    model_limbs,
    model_segments,
    segment_inertias,
)
from monotrack.biomech._motion import (
    VELOCITY_COLUMNS,
    ChainMotion,
    butter_zero_lag,
    chain_motion,
    differentiate_poses,
)
from monotrack.biomech._opensim import OPENSIM_MODELS, OsimTarget, subject_osim
from monotrack.biomech._plots import plot_energies, plot_work
from monotrack.biomech._report import (
    EnergyReport,
    energy_report,
    find_poses,
    gravity_for_poses,
)

__all__ = [
    "ANGLE_COLUMNS",
    "ANGLE_NAMES",
    "CYCLE_FIGURES",
    "DELEVA_1996",
    "DEMPSTER_WINTER",
    "G_ACCEL",
    "BODY_SEGMENTS",
    "LEG_SEGMENTS",
    "OPENSIM_MODELS",
    "VELOCITY_COLUMNS",
    "WINTER_DENSITY",
    "ChainMotion",
    "CrankCycles",
    "CycleFigures",
    "Energies",
    "EnergyAnalysis",
    "EnergyReport",
    "GapFill",
    "KneeAngles",
    "LabFrame",
    "OsimTarget",
    "SegmentInertia",
    "SegmentSpec",
    "SegmentStates",
    "analyse_energy",
    "butter_zero_lag",
    "chain_motion",
    "crank_cycles",
    "cycle_figures",
    "differentiate_poses",
    "energy_columns",
    "energy_report",
    "fill_gaps",
    "find_poses",
    "gravity_for_poses",
    "grood_suntay_angles",
    "joint_angles",
    "joint_centers",
    "knee_angles",
    "lab_frame",
    "lost_rows",
    "mechanical_work",
    "plot_energies",
    "plot_work",
    "sample_poses",
    "segment_energies",
    "model_limbs",
    "model_segments",
    "segment_inertias",
    "segment_states",
    "subject_osim",
    "track_angles",
    "work_per_cycle",
    "write_angles_csv",
    "write_c3d",
    "write_cycles_csv",
    "write_mot",
    "write_trc",
    "yup_R_cam",
]
