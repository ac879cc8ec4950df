"""Reward terms of the paper's Table I as small named functions, and the explicit registry.

A term reads a `RewardInputs` snapshot and returns one value per env (unscaled). Scales and
the policy dt are applied by `compute_rewards`, which also returns every term separately so
each can be logged (Brax-style explicit reward dict). A new term is one function plus one
line in REWARD_TERMS and one (name, scale) pair in the config.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch


@dataclass
class RewardInputs:
    """What the terms may read, all on the env's device, batch-first."""

    base_lin_vel: torch.Tensor  # (N, 3) body frame
    base_ang_vel: torch.Tensor  # (N, 3) body frame
    commands: torch.Tensor  # (N, 3) vx, vy, yaw rate
    joint_pos: torch.Tensor  # (N, 18) relative to the nominal stance
    joint_vel: torch.Tensor  # (N, 18)
    joint_acc: torch.Tensor  # (N, 18) finite difference over the policy step
    torques: torch.Tensor  # (N, 18) applied at the last physics step
    actions: torch.Tensor  # (N, A) clipped policy output
    last_actions: torch.Tensor  # (N, A)
    collision_contacts: torch.Tensor  # (N, B) bool: base, coxa and femur bodies touching
    first_contact: torch.Tensor  # (N, 6) bool: foot touched down this step
    last_air_time: torch.Tensor  # (N, 6) air time that just ended (valid where first_contact)
    joint_masks: dict[str, torch.Tensor]  # hexwarp.envs.config.JOINT_TERMS name -> (18,) float mask of its joint set
    tracking_sigma: float
    air_time_target: float


Term = Callable[[RewardInputs], torch.Tensor]



def _masked_sq(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    return torch.sum(torch.square(x) * mask, dim=1)


def tracking_lin_vel(d: RewardInputs) -> torch.Tensor:
    err = torch.sum(torch.square(d.commands[:, :2] - d.base_lin_vel[:, :2]), dim=1)
    return torch.exp(-err / d.tracking_sigma)


def tracking_ang_vel(d: RewardInputs) -> torch.Tensor:
    err = torch.square(d.commands[:, 2] - d.base_ang_vel[:, 2])
    return torch.exp(-err / d.tracking_sigma)


def lin_vel_z(d: RewardInputs) -> torch.Tensor:
    return torch.square(d.base_lin_vel[:, 2])


def ang_vel_xy(d: RewardInputs) -> torch.Tensor:
    return torch.sum(torch.square(d.base_ang_vel[:, :2]), dim=1)


def hip_rotation(d: RewardInputs) -> torch.Tensor:
    return _masked_sq(d.joint_pos, d.joint_masks["hip_rotation"])


def joint_vel(d: RewardInputs) -> torch.Tensor:
    return _masked_sq(d.joint_vel, d.joint_masks["joint_vel"])


def joint_acc(d: RewardInputs) -> torch.Tensor:
    return _masked_sq(d.joint_acc, d.joint_masks["joint_acc"])


def action_rate(d: RewardInputs) -> torch.Tensor:
    return torch.sum(torch.square(d.actions - d.last_actions), dim=1)


def torques(d: RewardInputs) -> torch.Tensor:
    return _masked_sq(d.torques, d.joint_masks["torques"])


def collision(d: RewardInputs) -> torch.Tensor:
    return torch.sum(d.collision_contacts.float(), dim=1)


def feet_air_time(d: RewardInputs) -> torch.Tensor:
    """Σ (t_air − target) at touch-down; zero when the command is (near) standing, as in legged_gym."""
    r = torch.sum((d.last_air_time - d.air_time_target) * d.first_contact.float(), dim=1)
    moving = torch.norm(d.commands[:, :2], dim=1) > 0.1
    return r * moving.float()


REWARD_TERMS: dict[str, Term] = {
    "tracking_lin_vel": tracking_lin_vel,
    "tracking_ang_vel": tracking_ang_vel,
    "lin_vel_z": lin_vel_z,
    "ang_vel_xy": ang_vel_xy,
    "hip_rotation": hip_rotation,
    "joint_vel": joint_vel,
    "joint_acc": joint_acc,
    "action_rate": action_rate,
    "torques": torques,
    "collision": collision,
    "feet_air_time": feet_air_time,
}


def compute_rewards(d: RewardInputs, terms: tuple[tuple[str, float], ...], dt: float,
                    only_positive: bool = False) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Total reward and each scaled term (scale × dt × term), per env.

    `only_positive` clips the total at 0 (legged_gym's `only_positive_rewards`): where the penalties
    outweigh what a policy can earn, a negative total makes ending the episode early the best policy.
    The terms are returned unclipped, so the logged terms show what was really paid.
    """
    parts = {name: REWARD_TERMS[name](d) * (scale * dt) for name, scale in terms}
    total = torch.stack(list(parts.values()), dim=0).sum(dim=0)
    return (total.clamp(min=0.0) if only_positive else total), parts
