"""`HexapodEnv.signals()`: one typed snapshot of what every robot is doing, for the tools.

Play's summary, the rollout plots, the video overlay and the gait evaluation all read the same
quantities (base pose and velocities, attitude, feet, torques, oscillators). They come from the
env's state kernel plus one kernel of their own (hexwarp.kernels.signals), with no host sync, so
reading them works on a CPU, on CUDA and inside a CUDA graph capture. The tensors are the env's
reused buffers or views of the sim's state: the next step (or call) overwrites them, so clone what
must outlive a step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
import warp as wp

from hexwarp.envs.sim import BODIES_PER_WORLD, COORDS_PER_WORLD, FOOT_BODIES
from hexwarp.kernels.signals import robot_signals
from hexwarp.robot.layout import NUM_LEGS

if TYPE_CHECKING:
    from hexwarp.envs.hexapod_env import HexapodEnv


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


class SignalReader:
    """The signal kernel's buffers and its packed launch, made once per env."""

    def __init__(self, env: HexapodEnv) -> None:
        n, d, sim = env.num_envs, env.sim.device, env.sim
        self.env = env
        self._attitude = wp.zeros(n, dtype=wp.vec3, device=d)
        self._foot_pos = wp.zeros((n, NUM_LEGS), dtype=wp.vec3, device=d)
        self._foot_height = wp.zeros((n, NUM_LEGS), dtype=wp.float32, device=d)
        self._foot_force = wp.zeros((n, NUM_LEGS), dtype=wp.float32, device=d)
        self._foot_contact = wp.zeros((n, NUM_LEGS), dtype=wp.bool, device=d)
        self._foot_bodies = wp.array(FOOT_BODIES, dtype=wp.int32, device=d)
        self._foot_point = wp.array(sim.spec.foot_point.astype("float32"), dtype=wp.vec3, device=d)
        state = env._wp_state
        self._launch = robot_signals(
            sim.state.joint_q, sim.state.body_q, state["contact_norm"], self._foot_bodies, self._foot_point,
            COORDS_PER_WORLD, BODIES_PER_WORLD, float(sim.spec.foot_radius), float(env.cfg.rewards.contact_threshold),
            env._terrain_wp, self._attitude, self._foot_pos, self._foot_height, self._foot_force, self._foot_contact,
            record_cmd=True)
        attitude = wp.to_torch(self._attitude)
        v, views = env.v, env._state_views
        self.signals = Signals(
            base_pos=v.joint_q[:, :3], base_quat=v.joint_q[:, 3:7], base_lin_vel=views["lin_vel"],
            base_ang_vel=views["ang_vel"], base_lin_vel_world=v.joint_qd[:, :3], base_ang_vel_world=v.joint_qd[:, 3:6],
            gravity=views["gravity"], roll=attitude[:, 0], pitch=attitude[:, 1], yaw=attitude[:, 2],
            joint_pos=views["joint_pos"], joint_vel=views["joint_vel"], torque=v.torque,
            foot_pos=wp.to_torch(self._foot_pos), foot_height=wp.to_torch(self._foot_height),
            foot_force=wp.to_torch(self._foot_force), foot_contact=wp.to_torch(self._foot_contact),
            cpg_x=v.cpg_x, cpg_y=v.cpg_y)

    def read(self) -> Signals:
        """Refresh the buffers from the current state (two launches) and return the views."""
        self.env.read_state()
        self._launch.launch()
        return self.signals
