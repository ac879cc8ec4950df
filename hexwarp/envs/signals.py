"""`HexapodEnv.signals()`: one typed snapshot of what every robot is doing, for the tools.

Play's summary, the rollout plots, the video overlay and the gait evaluation all read the same
quantities (base pose and velocities, attitude, feet, torques, oscillators). They come from the
env's state kernel plus one kernel of their own (hexwarp.kernels.signals), with no host sync, so
reading them works on a CPU, on CUDA and inside a CUDA graph capture. The tensors are the env's
reused buffers or views of the sim's state: the next step (or call) overwrites them, so clone what
must outlive a step. The env fills them (hexwarp.envs.hexapod_env.SignalReader).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch


@dataclass(frozen=True)
class Signals:
    """Per-robot signals after the last physics step; N robots, 6 legs (hexwarp.robot.layout.LEGS order)."""

    base_pos: torch.Tensor  # (N, 3) world, m
    base_quat: torch.Tensor  # (N, 4) xyzw, base to world
    base_lin_vel: torch.Tensor  # (N, 3) base frame, m/s
    base_ang_vel: torch.Tensor  # (N, 3) base frame, rad/s
    base_lin_vel_world: torch.Tensor  # (N, 3) world frame (base COM), m/s
    base_ang_vel_world: torch.Tensor  # (N, 3) world frame, rad/s
    gravity: torch.Tensor  # (N, 3) unit gravity in the base frame
    roll: torch.Tensor  # (N,) ZYX Euler angles, rad
    pitch: torch.Tensor  # (N,)
    yaw: torch.Tensor  # (N,)
    joint_pos: torch.Tensor  # (N, 18) relative to the nominal stance, rad
    joint_vel: torch.Tensor  # (N, 18) rad/s
    torque: torch.Tensor  # (N, 18) PD torque of the last 1 kHz tick, N·m
    foot_pos: torch.Tensor  # (N, 6, 3) foot centres, world, m
    foot_height: torch.Tensor  # (N, 6) bottom of the foot sphere above the ground right below it, m
    foot_force: torch.Tensor  # (N, 6) norm of the tibia link's contact force, N
    foot_contact: torch.Tensor  # (N, 6) bool: foot_force above rewards.contact_threshold
    cpg_x: torch.Tensor  # (N, 6) oscillator states (unused by foot_rl)
    cpg_y: torch.Tensor  # (N, 6)
