"""One rollout loop for every tool that walks a policy: observers see each step.

    rollout(env, policy, steps, [PlaySummary(), RolloutRecorder(env), VideoRecorder(env, "a.mp4")])

``policy`` maps the observation TensorDict to actions (None: zero actions, i.e. the plain CPG or
the nominal stance). After every ``env.step`` each observer's ``observe(step)`` gets a :class:`Step`
(the step's outputs and, read on first use, ``env.signals()``). The loop ends after ``steps`` steps,
or earlier once every observer that has a ``done`` flag says it is done (a video of a set length).
A rollout that runs longer than 10 s of wall time prints a progress line every 10 s (:class:`ProgressLine`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import torch
from tensordict import TensorDict

if TYPE_CHECKING:
    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.envs.signals import Signals

Policy = Callable[[TensorDict], torch.Tensor]


class Step:
    """One policy step as the observers see it (tensors are the env's: clone what must outlive it)."""

    __slots__ = ("env", "index", "obs", "reward", "dones", "extras", "_signals")

    def __init__(self, env: HexapodEnv, index: int, obs: TensorDict, reward: torch.Tensor, dones: torch.Tensor,
                 extras: dict) -> None:
        self.env, self.index, self.obs, self.reward, self.dones, self.extras = env, index, obs, reward, dones, extras
        self._signals: Signals | None = None

    @property
    def time_outs(self) -> torch.Tensor:
        return self.extras["time_outs"]

    @property
    def fell(self) -> torch.Tensor:
        """Episodes that ended this step by termination (a fall), not by a time-out."""
        return self.dones & ~self.extras["time_outs"]

    @property
    def signals(self) -> Signals:
        """``env.signals()`` after this step, read once however many observers ask."""
        if self._signals is None:
            self._signals = self.env.signals()
        return self._signals


class Observer:
    """Base of the rollout observers: ``start`` before the first step, ``observe`` after each one."""

    def start(self, env: HexapodEnv) -> None:
        """Called once, before the first step (the env is as the rollout found it)."""

    def observe(self, step: Step) -> None:
        raise NotImplementedError


def zero_actions(env: HexapodEnv) -> torch.Tensor:
    return torch.zeros(env.num_envs, env.num_actions, device=env.device)


def start_observers(env: HexapodEnv, observers: Sequence[Any]) -> None:
    """Call every observer's ``start`` (those that have one) with the env as it is now."""
    for o in observers:
        if hasattr(o, "start"):
            o.start(env)


def policy_step(env: HexapodEnv, policy: Policy | None, obs: TensorDict, index: int,
                observers: Sequence[Any] = ()) -> TensorDict:
    """One env step with ``policy``'s actions for ``obs`` (zeros without a policy), shown to every
    observer as step ``index``; returns the next observations."""
    actions = policy(obs) if policy is not None else zero_actions(env)
    obs, reward, dones, extras = env.step(actions.to(env.device))
    step = Step(env, index, obs, reward, dones, extras)
    for o in observers:
        o.observe(step)
    return obs


PROGRESS_EVERY_S = 10.0


class ProgressLine:
    """A line at most every ``every_s`` seconds of wall time: simulated seconds done of the total, robots,
    and the rate; nothing at all for a rollout that ends sooner (a long play printed nothing for minutes)."""

    def __init__(self, steps: int, num_envs: int, policy_dt: float, *, every_s: float = PROGRESS_EVERY_S,
                 clock: Callable[[], float] | None = None, write: Callable[[str], None] = print) -> None:
        self.steps, self.num_envs, self.policy_dt = steps, num_envs, policy_dt
        self.every_s, self.clock, self.write = every_s, clock or time.monotonic, write
        self.started = self.last = self.clock()

    def line(self, done: int, now: float) -> str:
        wall = max(now - self.started, 1e-9)
        simulated, total = done * self.policy_dt, self.steps * self.policy_dt
        return (f"[hexwarp] rollout: {simulated:.1f} / {total:.1f} s simulated ({100 * done / self.steps:.0f} %), "
                f"{self.num_envs} robots, {simulated / wall:.2f} x real time "
                f"({done * self.num_envs / wall:.0f} robot-steps/s)")

    def stepped(self, done: int) -> None:
        """After ``done`` steps of the rollout."""
        now = self.clock()
        if now - self.last >= self.every_s:
            self.last = now
            self.write(self.line(done, now))


def rollout(env: HexapodEnv, policy: Policy | None, steps: int, observers: Sequence[Any] = (),
            progress: ProgressLine | bool = True) -> int:
    """Step ``env`` with ``policy`` up to ``steps`` times, from its current observations; returns the
    number of steps run. Runs under ``torch.inference_mode``. ``progress``: the progress line (True: one
    every 10 s of wall time; False: none)."""
    if steps < 0:
        raise ValueError(f"rollout steps must be >= 0, got {steps}")
    stoppable = [o for o in observers if hasattr(o, "done")]
    with torch.inference_mode():
        start_observers(env, observers)
        if progress is True:
            progress = ProgressLine(steps, env.num_envs, env.policy_dt)
        obs = env.get_observations()
        for i in range(steps):
            if stoppable and all(o.done for o in stoppable):
                return i
            obs = policy_step(env, policy, obs, i, observers)
            if progress:
                progress.stepped(i + 1)
    return steps


HEALTH_COUNTERS = ("nonfinite_actions", "nonfinite_resets", "thrown_resets", "contact_overflow_steps")
DISTANCE_MISMATCH = 0.2  # relative gap between the two path lengths that play reports as a warning
DISTANCE_CHECKED_FROM_M = 0.5  # paths shorter than this are not compared (a standing robot's jitter)


class PlaySummary(Observer):
    """Per-env forward speed, tracking errors, distance walked and falls: play's summary numbers, and the
    warnings a user must not miss: non-finite actions (the env replaces them, so the robot still walks),
    resets the physics forced (non-finite states, thrown robots), and a path length from the base's
    positions that disagrees with the one from its velocities (the base moved without a velocity: contacts
    popped it, or a velocity signal is wrong)."""

    def start(self, env: HexapodEnv) -> None:
        n, dev = env.num_envs, env.device
        self.env, self.steps = env, 0
        self.speed_sum, self.cmd_sum = torch.zeros(n, device=dev), torch.zeros(n, device=dev)
        self.lin_err_sum, self.yaw_err_sum = torch.zeros(n, device=dev), torch.zeros(n, device=dev)
        self.dist, self.vel_dist, self.falls, self.episodes = (torch.zeros(n, device=dev) for _ in range(4))
        self.last_xy = env.signals().base_pos[:, :2].clone()
        self.counters_at_start = {k: int(env.counters[k].sum()) for k in HEALTH_COUNTERS}

    def observe(self, step: Step) -> None:
        s, cmd = step.signals, self.env.commands
        self.steps += 1
        self.speed_sum += s.base_lin_vel[:, 0]
        self.cmd_sum += cmd[:, 0]
        self.lin_err_sum += torch.linalg.vector_norm(s.base_lin_vel[:, :2] - cmd[:, :2], dim=1)
        self.yaw_err_sum += (s.base_ang_vel[:, 2] - cmd[:, 2]).abs()
        xy = s.base_pos[:, :2]
        walked = torch.linalg.vector_norm(xy - self.last_xy, dim=1)
        from_velocity = torch.linalg.vector_norm(s.base_lin_vel_world[:, :2], dim=1) * self.env.policy_dt
        zero = torch.zeros_like(self.dist)
        self.dist += torch.where(step.dones, zero, walked)
        self.vel_dist += torch.where(step.dones, zero, from_velocity)
        self.last_xy = xy.clone()
        self.falls += step.fell.float()
        self.episodes += step.dones.float()

    def health(self) -> dict[str, int]:
        """Robot-steps of each health counter since ``start`` (all zero in a sound play)."""
        return {k: int(self.env.counters[k].sum()) - v for k, v in self.counters_at_start.items()}

    def summary(self) -> dict:
        steps = self.steps
        health = self.health()
        distance, from_velocity = float(self.dist.mean()), float(self.vel_dist.mean())
        return {
            "num_envs": self.env.num_envs, "steps": steps, "seconds": steps * self.env.policy_dt,
            "mean_forward_speed": float((self.speed_sum / steps).mean()),
            "mean_command_speed": float((self.cmd_sum / steps).mean()),
            "forward_speed_error": float(((self.speed_sum - self.cmd_sum) / steps).abs().mean()),
            "mean_lin_vel_tracking_error": float((self.lin_err_sum / steps).mean()),
            "mean_yaw_rate_tracking_error": float((self.yaw_err_sum / steps).mean()),
            "mean_distance_m": distance, "mean_distance_from_velocity_m": from_velocity,
            "falls": int(self.falls.sum()), "fall_rate_per_env": float(self.falls.mean()),
            "episodes_ended": int(self.episodes.sum()),
            **health,
            "warnings": play_warnings(health, distance, from_velocity),
        }


def play_warnings(health: dict[str, int], distance_m: float, from_velocity_m: float) -> list[str]:
    """One line per thing wrong with a play, for its summary and its console."""
    warnings = []
    if health.get("nonfinite_actions"):
        warnings.append(f"{health['nonfinite_actions']} robot-steps had a non-finite action (NaN/inf; the env "
                        "replaced it by 0 or the clip): the policy is broken, its numbers describe the fallback")
    if health.get("nonfinite_resets"):
        warnings.append(f"{health['nonfinite_resets']} robots were reset because their state went non-finite")
    if health.get("thrown_resets"):
        warnings.append(f"{health['thrown_resets']} robots were thrown (base speed beyond max_base_speed) and "
                        "reset: check the contacts (hexwarp contacts) and the robot (hexwarp robot)")
    if health.get("contact_overflow_steps"):
        warnings.append(f"{health['contact_overflow_steps']} robot-steps overflowed the contact buffer "
                        "(contacts were dropped)")
    longer = max(distance_m, from_velocity_m)
    if longer >= DISTANCE_CHECKED_FROM_M and abs(distance_m - from_velocity_m) > DISTANCE_MISMATCH * longer:
        warnings.append(f"the base's path is {distance_m:.2f} m from its positions but {from_velocity_m:.2f} m "
                        "from its velocities: it moved without a matching velocity (a contact pop or a "
                        "teleport) or a velocity signal is wrong")
    return warnings
