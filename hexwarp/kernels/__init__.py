"""Batched Warp kernels for the CPG -> foot mapping -> IK -> PD control chain."""

from .cpg import (
    TETRAPOD_PHASES,
    TRIPOD_PHASES,
    WAVE_PHASES,
    CPGParams,
    cpg_reset,
    cpg_step,
    gait_blend,
    gait_settle,
    hopf_cpg_reset,
    hopf_cpg_step,
    hopf_gait_blend,
    hopf_gait_settle,
    phase_table,
)
from .ik import (
    IK_EPS,
    LegGeometry,
    LegGeometryWarp,
    forward_kinematics,
    inverse_kinematics,
    leg_fk,
    leg_fk_kernel,
    leg_ik,
    leg_ik_kernel,
)
from .mapping import foot_mapping, foot_mapping_kernel
from .pd import pd_torque, pd_torque_kernel

__all__ = [
    "CPGParams",
    "TRIPOD_PHASES",
    "TETRAPOD_PHASES",
    "WAVE_PHASES",
    "hopf_cpg_step",
    "hopf_cpg_reset",
    "cpg_step",
    "cpg_reset",
    "hopf_gait_blend",
    "hopf_gait_settle",
    "gait_blend",
    "gait_settle",
    "phase_table",
    "foot_mapping_kernel",
    "foot_mapping",
    "IK_EPS",
    "LegGeometry",
    "LegGeometryWarp",
    "leg_fk",
    "leg_ik",
    "leg_fk_kernel",
    "leg_ik_kernel",
    "forward_kinematics",
    "inverse_kinematics",
    "pd_torque_kernel",
    "pd_torque",
]
