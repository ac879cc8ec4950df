"""Gait changes at run time (``HexapodEnv.set_gait``), measured: how soon the oscillators hold the new phase
table, how hard the joints and feet move through the change, and how the robots walk before and after.

The schedule: the robots start in the first gait and walk ``every`` seconds in it, then ``every`` seconds
in each next one. Each leg's phase is read from its oscillator through the new table's locked cycle
(:class:`LockedCycle`): the angle atan2(y, x) alone is up to 0.09 rad off the phase (the locked cycle
of the tetrapod and wave tables is not a circle), more than the 0.05 rad a converged pattern is held to.

The recording is plain arrays (:class:`SwitchRecord`) and :func:`segment_rows` is device-free, so the
numbers are computed the same way in the tests and by ``hexwarp eval gait-switch``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from hexwarp.rl.policies import Policy, PolicyFactory, build_policy, policy_actions
from hexwarp.tools.rollout import Observer, Step
from hexwarp.tools.rollout import rollout as run_rollout

if TYPE_CHECKING:
    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.kernels.cpg import CPGParams

LOCK_TOLERANCE = 0.05  # rad: every leg's lag behind LF this close to the table, as the lock times of kernels/cpg.py
WINDOW_S = 2.0  # s: the transition window after a switch, and the steady window at the end of each segment


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * np.asarray(a, np.float64)))


@dataclass(frozen=True)
class LockedCycle:
    """One period of a table's locked cycle (one leg): the oscillator angle atan2(y, x), unwrapped and
    increasing, at equal time steps; the phase of a state is the time along it, as an angle."""

    angle: np.ndarray  # (K + 1,) rad, from angle[0] to angle[0] + 2 pi
    period: float  # s

    def phase(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The phase (rad, in [0, 2 pi)) of oscillator states x, y (any shape) on this cycle."""
        a0 = self.angle[0]
        rel = np.mod(np.arctan2(y, x) - a0, 2 * math.pi) + a0
        return np.interp(rel, self.angle, np.linspace(0.0, 2 * math.pi, len(self.angle)))


def locked_cycle(table: Sequence[float], params: CPGParams, dt: float, settle_s: float = 2.0) -> LockedCycle:
    """Leg LF's locked cycle under ``table``, from the CPG kernel itself (one env on the CPU): started on the
    locked pattern (``cpg_reset``), run ``settle_s``, then one period recorded at ``dt``."""
    import warp as wp

    from hexwarp.kernels.cpg import cpg_reset, cpg_step, phase_table

    d = "cpu"
    x = wp.zeros((1, 6), dtype=wp.float32, device=d)
    y = wp.zeros((1, 6), dtype=wp.float32, device=d)
    phases = phase_table(table, 1, d)
    cpg_reset(x, y, wp.ones(1, dtype=wp.int32, device=d), wp.zeros(1, dtype=wp.float32, device=d), phases, params.mu)
    for _ in range(int(round(settle_s / dt))):
        cpg_step(x, y, phases, params, dt)
    angles = [math.atan2(float(y.numpy()[0, 5]), float(x.numpy()[0, 5]))]
    for _ in range(int(round(4.0 / dt))):  # at most 4 s (the slowest lock of cpg.omega's range is ~1 s a cycle)
        cpg_step(x, y, phases, params, dt)
        a = angles[-1] + float(_wrap(math.atan2(float(y.numpy()[0, 5]), float(x.numpy()[0, 5])) - angles[-1]))
        angles.append(a)
        if a - angles[0] >= 2 * math.pi:
            break
    a = np.asarray(angles)
    if a[-1] - a[0] < 2 * math.pi:
        raise ValueError(f"table {tuple(table)}: no whole cycle within 4 s (is cpg.omega 0?)")
    # the last step passes 2 pi: cut it there, so that the cycle spans exactly one turn
    frac = (a[0] + 2 * math.pi - a[-2]) / (a[-1] - a[-2])
    period = (len(a) - 2 + frac) * dt
    return LockedCycle(np.append(a[:-1], a[0] + 2 * math.pi), period)


def lag_errors(x: np.ndarray, y: np.ndarray, table: Sequence[float], cycle: LockedCycle) -> np.ndarray:
    """|error| (rad) of each leg's phase lag behind LF against ``table``, for oscillator states (..., 6).

    phi is a lag (kernels/cpg.py): locked, leg i's phase runs phi_i - phi_LF behind LF's."""
    ph = cycle.phase(np.asarray(x, np.float64), np.asarray(y, np.float64))
    t = np.asarray(table, np.float64)
    return np.abs(_wrap(ph - ph[..., 5:6] + (t - t[5])))


def settle_times(errors: np.ndarray, dt: float, tol: float = LOCK_TOLERANCE) -> np.ndarray:
    """Per robot, the time after the first sample from which its error (``errors`` [T, N]) stays below
    ``tol`` to the end; nan where it is still above at the last sample."""
    errors = np.asarray(errors)
    above = errors >= tol
    times = np.empty(errors.shape[1])
    for e in range(errors.shape[1]):
        bad = np.flatnonzero(above[:, e])
        times[e] = 0.0 if bad.size == 0 else (np.nan if bad[-1] == len(errors) - 1 else (bad[-1] + 1) * dt)
    return times


@dataclass(frozen=True)
class SwitchRecord:
    """A recorded gait schedule, time-major ([T, N, ...]), one sample per policy step."""

    method: str
    dt: float  # s per sample (the policy step)
    gaits: tuple[str, ...]  # in schedule order
    switch_steps: tuple[int, ...]  # sample index at which each gait after the first was set
    cycles: tuple[LockedCycle, ...]  # each gait's locked cycle
    tables: tuple[tuple[float, ...], ...]
    cpg_x: np.ndarray  # [T, N, 6]
    cpg_y: np.ndarray
    joint_speed: np.ndarray  # [T, N] largest |joint velocity| of the robot, rad/s
    slip: np.ndarray  # [T, N] mean horizontal speed of the feet in contact, m/s (nan: no foot down)
    forward_speed: np.ndarray  # [T, N] base-frame vx, m/s
    command: np.ndarray  # [T, N, 3]
    lin_vel: np.ndarray  # [T, N, 2] base-frame vx, vy
    yaw_rate: np.ndarray  # [T, N]
    fell: np.ndarray  # bool [T, N]: the episode ended by a termination at this step


class GaitSwitchRecorder(Observer):
    """Sets each gait of the schedule at its step (``env.set_gait`` after the step, so the next step runs
    in it) for robots ``env_ids`` (all by default) and records what :class:`SwitchRecord` holds."""

    def __init__(self, gaits: Sequence[str], every_steps: int, env_ids: Sequence[int] | None = None) -> None:
        if len(gaits) < 2 or every_steps < 1:
            raise ValueError(f"a gait schedule needs >= 2 gaits and >= 1 step per gait, got {list(gaits)}, "
                             f"{every_steps}")
        self.gaits, self.every, self.env_ids = tuple(gaits), every_steps, env_ids

    def start(self, env: HexapodEnv) -> None:
        import torch

        self.env = env
        self.rows: dict[str, list[torch.Tensor]] = {k: [] for k in (
            "cpg_x", "cpg_y", "joint_speed", "slip", "forward_speed", "command", "lin_vel", "yaw_rate", "fell")}
        self.last_feet = env.signals().foot_pos.clone()

    def observe(self, step: Step) -> None:
        import torch

        s, rows = step.signals, self.rows
        rows["cpg_x"].append(s.cpg_x.clone())
        rows["cpg_y"].append(s.cpg_y.clone())
        rows["joint_speed"].append(s.joint_vel.abs().amax(dim=1))
        feet_v = torch.linalg.vector_norm((s.foot_pos - self.last_feet)[..., :2], dim=2) / self.env.policy_dt
        self.last_feet = s.foot_pos.clone()
        down = s.foot_contact.float()
        rows["slip"].append((feet_v * down).sum(dim=1) / down.sum(dim=1))  # nan with no foot down
        rows["forward_speed"].append(s.base_lin_vel[:, 0].clone())
        rows["command"].append(self.env.commands.clone())
        rows["lin_vel"].append(s.base_lin_vel[:, :2].clone())
        rows["yaw_rate"].append(s.base_ang_vel[:, 2].clone())
        rows["fell"].append(step.fell.clone())
        k = (step.index + 1) // self.every
        if (step.index + 1) % self.every == 0 and k < len(self.gaits):
            self.env.set_gait(self.gaits[k], env_ids=self.env_ids)

    def result(self, method: str) -> SwitchRecord:
        import torch

        from hexwarp.envs.config import gait_table
        from hexwarp.kernels.cpg import CPGParams

        c = self.env.cfg.cpg
        params = CPGParams(alpha=c.alpha, beta=c.beta, mu=c.mu, omega=c.omega, coupling=c.coupling)
        tables = tuple(gait_table(g) for g in self.gaits)
        cycles = tuple(locked_cycle(t, params, self.env.cfg.sim.dt) for t in tables)
        a = {k: torch.stack(v).cpu().numpy() for k, v in self.rows.items()}
        return SwitchRecord(method, self.env.policy_dt, self.gaits,
                            tuple(k * self.every for k in range(1, len(self.gaits))), cycles, tables,
                            a["cpg_x"], a["cpg_y"], a["joint_speed"], a["slip"], a["forward_speed"], a["command"],
                            a["lin_vel"], a["yaw_rate"], a["fell"])


def segment_rows(r: SwitchRecord, window_s: float = WINDOW_S, tol: float = LOCK_TOLERANCE) -> list[dict[str, Any]]:
    """One row per gait of the schedule: its steady walking (the last ``window_s`` of its segment) and, for
    every gait after the first, the switch into it (the first ``window_s`` after it was set).

    settle_s: median (over the robots that settle) and largest over the robots of the time until every leg's lag
    is within ``tol`` of the new table for good (the largest is nan when some robot never settles within the
    segment; unsettled counts them); jump: the largest change of an
    oscillator state in one policy step (the switch writes none, so it is the steady step size); joint speed:
    the largest |joint velocity| over robots and joints in the window; slip: the stance feet's horizontal
    speed, averaged over feet, robots and the window; speed, tracking errors and falls as play's summary counts them."""
    w = int(round(window_s / r.dt))
    bounds = (0, *r.switch_steps, r.cpg_x.shape[0])
    rows = []
    for k, gait in enumerate(r.gaits):
        start, end = bounds[k], bounds[k + 1]
        if end - start < 2 * w:
            raise ValueError(f"segment {gait!r} holds {(end - start) * r.dt:g} s: needs >= 2 x {window_s:g} s")
        steady = slice(end - w, end)
        err = lag_errors(r.cpg_x[start:end], r.cpg_y[start:end], r.tables[k], r.cycles[k]).max(axis=2)
        row: dict[str, Any] = {
            "method": r.method, "gait": gait, "from": r.gaits[k - 1] if k else "",
            "steady_lag_error_rad": float(err[-w:].max()),
            "steady_joint_speed": float(r.joint_speed[steady].max()),
            "steady_slip": float(np.nanmean(r.slip[steady])),
            "forward_speed": float(r.forward_speed[steady].mean()),
            "command_speed": float(r.command[steady, :, 0].mean()),
            "lin_vel_error": float(np.linalg.norm(r.lin_vel[steady] - r.command[steady, :, :2], axis=2).mean()),
            "yaw_rate_error": float(np.abs(r.yaw_rate[steady] - r.command[steady, :, 2]).mean()),
            "falls": int(r.fell[start:end].sum()),
        }
        if k:
            times = settle_times(err, r.dt, tol)
            window = slice(start, start + w)
            prev = slice(start - 1, start + w)
            jump = np.maximum(np.abs(np.diff(r.cpg_x[prev], axis=0)), np.abs(np.diff(r.cpg_y[prev], axis=0)))
            row.update({
                "settle_s_median": float(np.nanmedian(times)) if np.isfinite(times).any() else math.nan,
                "settle_s_max": float(np.max(times)), "unsettled": int(np.isnan(times).sum()),
                "switch_joint_speed": float(r.joint_speed[window].max()),
                "switch_slip": float(np.nanmean(r.slip[window])),
                "switch_state_jump": float(jump.max()),
                "switch_forward_speed": float(r.forward_speed[window].mean()),
            })
        rows.append(row)
    return rows


def rollout_gait_switch(
    task: str,
    method: str,
    gaits: Sequence[str],
    *,
    every_s: float = 5.0,
    num_envs: int = 8,
    policy: Policy | None = None,
    make_policy: PolicyFactory | None = None,
    device: str = "cpu",
    seed: int | None = None,
    env_overrides: Mapping[str, Any] | None = None,
) -> SwitchRecord:
    """Walk ``num_envs`` robots through ``gaits`` (the first from the start, ``cpg.gait``), ``every_s`` each.

    The episode is made longer than the rollout, so no time-out resets a robot (a fall still does)."""
    import torch

    from hexwarp.envs.config import gait_table
    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.tasks import resolve_task

    for g in gaits:
        gait_table(g, key="gait-switch --gaits")
    probe = resolve_task(task, env_overrides=env_overrides)
    dt = probe.env.sim.policy_dt
    every = int(round(every_s / dt))
    steps = every * len(gaits)
    overrides = {"sim.episode_length_s": (steps + 2) * dt, **(env_overrides or {}), "cpg.gait": gaits[0]}
    resolved = resolve_task(task, num_envs=num_envs, seed=seed, env_overrides=overrides)
    env = HexapodEnv(resolved.env, device=device)
    with torch.inference_mode():
        actor = build_policy(resolved, env, policy, make_policy)
    recorder = GaitSwitchRecorder(gaits, every)
    run_rollout(env, lambda obs: policy_actions(env, actor, obs), steps, [recorder])
    return recorder.result(method)
