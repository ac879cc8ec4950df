"""Gait quality (paper Fig. 8), simulated: record a rollout's signals, then score them with ``gait``.

The rollout is recorded into plain arrays (:class:`GaitRollout`) and :func:`gait_metrics` is
device-free, so the scoring is tested without the simulator.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from hexwarp.rl.policies import Policy, PolicyFactory, build_policy, policy_actions
from hexwarp.tools.rollout import Observer, Step
from hexwarp.tools.rollout import rollout as run_rollout

if TYPE_CHECKING:
    import torch

    from hexwarp.envs.hexapod_env import HexapodEnv


@dataclass(frozen=True)
class GaitRollout:
    """Recorded signals of one method's rollout, time-major: [T, N(, legs)]."""

    method: str
    dt: float
    contact: np.ndarray  # bool [T, N, 6]: foot (tibia) contact force above the env's threshold
    foot_height: np.ndarray  # [T, N, 6] foot sphere bottom above the ground below it, m
    roll: np.ndarray  # [T, N] rad
    pitch: np.ndarray  # [T, N] rad
    power: np.ndarray  # [T, N] sum over joints of |torque * joint velocity|, W
    speed: np.ndarray  # [T, N] horizontal base speed, m/s
    fell: np.ndarray  # bool [N]: terminated during warm-up or recording; excluded from the metrics
    mass: float  # robot mass, kg
    yaw_rate: np.ndarray  # [T, N] base-frame yaw rate, rad/s (what the yaw-tracking term reads)
    command: np.ndarray  # [T, N, 3] the velocity command (vx, vy, yaw rate)
    base_xy: np.ndarray  # [T, N, 2] base position in the world, m


def roll_pitch(quat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Roll and pitch (ZYX Euler) of base quaternions [N, 4] (xyzw), radians (hexwarp.kernels.signals)."""
    from hexwarp.kernels.signals import roll_pitch as attitude_roll_pitch

    return attitude_roll_pitch(quat)


def foot_heights(env: HexapodEnv) -> torch.Tensor:
    """Bottom of each foot sphere above the ground right below it [N, 6] (a copy of the env's signal)."""
    return env.signals().foot_height.clone()


class GaitRecorder(Observer):
    """Records every step after ``warmup`` steps into a :class:`GaitRollout`; flags as fallen the
    robots whose episode ended at any step, warm-up included (later signals are a new episode's)."""

    def __init__(self, contact_threshold: float, warmup: int = 0) -> None:
        self.threshold, self.warmup = contact_threshold, warmup

    def start(self, env: HexapodEnv) -> None:
        import torch

        self.env = env
        self.fell = torch.zeros(env.num_envs, dtype=torch.bool, device=env.device)
        self.signals: dict[str, list[torch.Tensor]] = {
            k: [] for k in ("contact", "foot", "roll", "pitch", "power", "speed", "yaw_rate", "command", "base_xy")}

    def observe(self, step: Step) -> None:
        import torch

        from hexwarp.envs.hexapod_env import FOOT_BODIES

        self.fell |= step.dones
        if step.index < self.warmup:
            return
        s, signals = self.env.read_state(), self.signals
        roll, pitch = roll_pitch(s["quat"])
        signals["contact"].append(s["contact_norm"][:, FOOT_BODIES] > self.threshold)
        signals["foot"].append(step.signals.foot_height.clone())
        signals["roll"].append(roll)
        signals["pitch"].append(pitch)
        signals["power"].append((s["torque"] * s["joint_vel"]).abs().sum(dim=1))
        signals["speed"].append(torch.linalg.vector_norm(s["base_vel_world"][:, :2], dim=1))
        signals["yaw_rate"].append(s["ang_vel"][:, 2].clone())
        signals["command"].append(self.env.commands.clone())
        signals["base_xy"].append(s["base_pos"][:, :2].clone())

    def result(self, method: str) -> GaitRollout:
        import torch

        if not self.signals["contact"]:
            raise RuntimeError("the gait recorder saw no step after its warm-up")
        stacked = {k: torch.stack(v).cpu().numpy() for k, v in self.signals.items()}
        return GaitRollout(method, self.env.policy_dt, stacked["contact"], stacked["foot"], stacked["roll"],
                           stacked["pitch"], stacked["power"], stacked["speed"], self.fell.cpu().numpy(),
                           float(self.env.sim.spec.total_mass), stacked["yaw_rate"], stacked["command"],
                           stacked["base_xy"])


def rollout_gait(
    task: str,
    method: str,
    *,
    num_envs: int = 16,
    seconds: float = 10.0,
    warmup_s: float = 2.0,
    policy: Policy | None = None,
    make_policy: PolicyFactory | None = None,
    device: str = "cpu",
    seed: int | None = None,
    env_overrides: Mapping[str, Any] | None = None,
) -> GaitRollout:
    """Walk ``num_envs`` robots for ``warmup_s`` (start-up transient, not recorded) then ``seconds``.

    The episode is made longer than the rollout so no time-out reset cuts it; robots that
    terminate are flagged in ``fell`` (their later signals belong to a new episode).
    """
    import torch

    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.tasks import resolve_task

    if seconds <= 0 or warmup_s < 0:
        raise ValueError("seconds must be > 0 and warmup_s >= 0")
    probe = resolve_task(task, env_overrides=env_overrides)
    dt = probe.env.sim.policy_dt
    warmup, steps = int(round(warmup_s / dt)), max(1, int(round(seconds / dt)))
    overrides = {"sim.episode_length_s": (warmup + steps + 2) * dt, **(env_overrides or {})}
    resolved = resolve_task(task, num_envs=num_envs, seed=seed, env_overrides=overrides)
    env = HexapodEnv(resolved.env, device=device)
    with torch.inference_mode():
        actor = build_policy(resolved, env, policy, make_policy)
    recorder = GaitRecorder(resolved.env.rewards.contact_threshold, warmup)
    run_rollout(env, lambda obs: policy_actions(env, actor, obs), warmup + steps, [recorder])
    return recorder.result(method)


def gait_metrics(rollout: GaitRollout) -> dict[str, Any]:
    """Per-robot :func:`hexwarp.analysis.gait.gait_quality`, averaged over robots that did not fall.

    Adds ``robots`` (robots averaged) and ``fallen``. Clearance is a nan-mean: a leg that never
    completed a swing in the window has no clearance. The command following (yaw-rate error, path
    progress, base speed) sits beside the gait metrics because a policy can trade heading for speed.
    """
    from hexwarp.analysis.gait import (BASE_SPEED, COST_OF_TRANSPORT, DUTY_FACTOR, FOOT_CLEARANCE, PATH_PROGRESS,
                                       PITCH_RMS, ROLL_RMS, YAW_RATE_ERROR, gait_quality)

    kept = np.flatnonzero(~rollout.fell)
    legs = rollout.contact.shape[2]
    if kept.size == 0:
        nan_legs = np.full(legs, np.nan)
        return {DUTY_FACTOR: nan_legs, FOOT_CLEARANCE: nan_legs.copy(), ROLL_RMS: math.nan, PITCH_RMS: math.nan,
                COST_OF_TRANSPORT: math.nan, BASE_SPEED: math.nan, YAW_RATE_ERROR: math.nan, PATH_PROGRESS: math.nan,
                "robots": 0, "fallen": int(rollout.fell.sum())}
    commanded_speed = np.linalg.norm(rollout.command[..., :2], axis=-1)
    per_robot = [
        gait_quality(rollout.contact[:, i], rollout.foot_height[:, i], rollout.roll[:, i], rollout.pitch[:, i],
                     power=rollout.power[:, i], mass=rollout.mass, speed=rollout.speed[:, i],
                     yaw_rate=rollout.yaw_rate[:, i], yaw_rate_command=rollout.command[:, i, 2],
                     base_xy=rollout.base_xy[:, i], commanded_speed=commanded_speed[:, i], dt=rollout.dt)
        for i in kept
    ]
    with warnings.catch_warnings():  # an all-nan leg (no complete swing) is a legitimate nan
        warnings.filterwarnings("ignore", message="Mean of empty slice", category=RuntimeWarning)
        clearance = np.nanmean(np.stack([m[FOOT_CLEARANCE] for m in per_robot]), axis=0)
        cot = float(np.nanmean([m[COST_OF_TRANSPORT] for m in per_robot]))
        progress = float(np.nanmean([m[PATH_PROGRESS] for m in per_robot]))  # nan where nothing was commanded
    return {
        DUTY_FACTOR: np.mean(np.stack([m[DUTY_FACTOR] for m in per_robot]), axis=0),
        FOOT_CLEARANCE: clearance,
        ROLL_RMS: float(np.mean([m[ROLL_RMS] for m in per_robot])),
        PITCH_RMS: float(np.mean([m[PITCH_RMS] for m in per_robot])),
        COST_OF_TRANSPORT: cot,
        BASE_SPEED: float(np.mean([m[BASE_SPEED] for m in per_robot])),
        YAW_RATE_ERROR: float(np.mean([m[YAW_RATE_ERROR] for m in per_robot])),
        PATH_PROGRESS: progress,
        "robots": int(kept.size),
        "fallen": int(rollout.fell.sum()),
    }
