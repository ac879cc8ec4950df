"""The torch views of the sim's Warp arrays: what the action terms write and the env reads each step.

Its own module so that the action terms (which write k1, d_step, phi, ...) and the sim (which makes the views)
both depend on it, not on each other.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch


@dataclass
class TorchViews:
    """Zero-copy torch views of the Warp arrays the env reads and writes each step."""

    joint_q: torch.Tensor  # (N, 25) base pos, quat xyzw, 18 joints
    joint_qd: torch.Tensor  # (N, 24) base lin vel (world, COM), ang vel (world), 18 joints
    contact_force: torch.Tensor  # (N, 19, 3) net contact force per body, world frame
    torque: torch.Tensor  # (N, 18) PD torque of the last physics step
    q_target: torch.Tensor  # (N, 18)
    foot_targets: torch.Tensor  # (N, 6, 3) hip frame
    cpg_x: torch.Tensor  # (N, 6)
    cpg_y: torch.Tensor
    phases: torch.Tensor  # (N, 6) the phase table the CPG's coupling reads now, rad (hexwarp.kernels.cpg)
    phase_from: torch.Tensor  # (N, 6) a gait change blends the table from this one ...
    phase_to: torch.Tensor  # (N, 6) ... to this one (the robot's gait; equal to phases once the blend is done)
    gait_progress: torch.Tensor  # (N,) fraction of the blend done, 1 = in the gait of phase_to
    k1: torch.Tensor  # (N, 6)
    d_step: torch.Tensor  # (N,)
    phi: torch.Tensor  # (N,)
    omega_scale: torch.Tensor  # (N,) per-world factor on cpg.omega (read only by frequency-modulating action terms)
    overflow: torch.Tensor  # (N,) int32 bitmask ORed over the substeps of the last policy step
    ik_clamped: torch.Tensor  # (N,) int32 targets the IK clamped, over legs and substeps of the last policy step
    gain_scale: torch.Tensor  # (N, 3) per-world kp scale, kd scale, motor strength of the PD law (1 unless randomised)
    joint_work: torch.Tensor  # (N,) J the joint torques did over the last policy step (hexwarp.envs.energy)
