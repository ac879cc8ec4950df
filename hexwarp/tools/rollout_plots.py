"""What one robot did during a play rollout: time series, summary numbers and four figures.

:class:`RolloutRecorder` copies one env's signals each policy step (on the env's device, no host
sync until the end), :func:`summarize` turns them into the numbers of ``rollout_report.json``
(tracking errors, duty factor per leg, oscillator phase relations, cost of transport, torque use,
falls) and :func:`write_plots` draws

* ``gait_diagram.png``      stance (foot contact force > threshold) of the six legs over time
* ``velocity_tracking.png`` commanded vs measured forward/lateral velocity and yaw rate
* ``oscillator_phases.png`` the CPG's x_i and each leg's phase relative to RF (CPG modes only)
* ``joint_torques.png``     PD torques of the 18 joints against their effort limits

Figures use matplotlib's object API (no pyplot, no GUI backend), like ``hexwarp.analysis.plots``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hexwarp.analysis.gait import cost_of_transport, duty_factor, foot_clearance, rms_roll_pitch
from hexwarp.files import atomic_write
from hexwarp.robot.layout import LEGS, NUM_JOINTS, NUM_LEGS, PARTS
from hexwarp.tools.rollout import Observer, Step

__all__ = ["RolloutRecorder", "RolloutSeries", "summarize", "write_plots", "write_report", "GRAVITY"]

GRAVITY = 9.81

# one row per policy step: (name, width)
_FIELDS: tuple[tuple[str, int], ...] = (
    ("cmd", 3), ("lin_vel", 3), ("ang_vel", 3), ("world_vel", 3), ("base_pos", 3), ("roll", 1), ("pitch", 1),
    ("cpg_x", NUM_LEGS), ("cpg_y", NUM_LEGS), ("torque", NUM_JOINTS), ("joint_vel", NUM_JOINTS),
    ("contact_force", NUM_LEGS), ("foot_z", NUM_LEGS), ("done", 1), ("fell", 1),
)


@dataclass
class RolloutSeries:
    """Time-major numpy arrays of one env (T steps); ``t`` is the time at the end of each step [s]."""

    t: np.ndarray
    data: dict[str, np.ndarray]
    dt: float
    env_index: int
    contact_threshold: float
    effort_limit: np.ndarray
    total_mass: float
    phases: tuple[float, ...]
    mode: str
    task: str = ""
    uses_cpg: bool = True  # the action term runs the oscillators (there are CPG states to plot)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.data[key]

    @property
    def contact(self) -> np.ndarray:
        return self.data["contact_force"] > self.contact_threshold

    @property
    def steps(self) -> int:
        return int(self.t.shape[0])


class RolloutRecorder(Observer):
    """Record env ``env_index`` of a :class:`~hexwarp.envs.hexapod_env.HexapodEnv` once per policy step.

    A :func:`hexwarp.tools.rollout.rollout` observer (its ``env.signals()``, the step's ``dones`` and falls);
    :meth:`series` returns the numpy arrays.
    """

    def __init__(self, env, env_index: int = 0, task: str = "") -> None:
        if not 0 <= env_index < env.num_envs:
            raise ValueError(f"env_index {env_index} outside 0..{env.num_envs - 1}")
        self.env, self.i, self.task = env, int(env_index), task
        self.rows: list[torch.Tensor] = []

    def observe(self, step: Step) -> None:
        s, i = step.signals, self.i
        row = torch.cat([
            self.env.commands[i], s.base_lin_vel[i], s.base_ang_vel[i], s.base_lin_vel_world[i], s.base_pos[i],
            s.roll[i:i + 1], s.pitch[i:i + 1], s.cpg_x[i], s.cpg_y[i], s.torque[i], s.joint_vel[i], s.foot_force[i],
            s.foot_height[i], step.dones[i:i + 1].float(), step.fell[i:i + 1].float(),
        ])
        self.rows.append(row.clone())

    def series(self) -> RolloutSeries:
        if not self.rows:
            raise ValueError("nothing recorded: pass the recorder to hexwarp.tools.rollout.rollout as an observer")
        arr = torch.stack(self.rows).cpu().numpy().astype(np.float64)
        data, col = {}, 0
        for name, width in _FIELDS:
            data[name] = arr[:, col:col + width]
            col += width
        data["roll"], data["pitch"] = data["roll"][:, 0], data["pitch"][:, 0]
        data["done"] = data["done"][:, 0] > 0.5
        data["fell"] = data["fell"][:, 0] > 0.5
        cfg = self.env.cfg
        dt = float(self.env.policy_dt)
        return RolloutSeries(
            t=(np.arange(arr.shape[0]) + 1) * dt, data=data, dt=dt, env_index=self.i,
            contact_threshold=float(cfg.rewards.contact_threshold),
            effort_limit=np.asarray(self.env.sim.spec.effort_limit, dtype=np.float64),
            total_mass=float(self.env.sim.spec.total_mass), phases=tuple(cfg.cpg.phases), mode=cfg.action.mode,
            task=self.task, uses_cpg=bool(self.env.sim.action_term.uses_cpg))


# ----------------------------------------------------------------------------- numbers
def _wrap(a: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * a))


def phase_groups(phases: tuple[float, ...], tol: float = 1e-3) -> list[list[int]]:
    """Legs whose table phases are equal (mod 2π): the legs that should move together (tripods)."""
    groups: list[list[int]] = []
    for leg, ph in enumerate(phases):
        for g in groups:
            if abs(_wrap(np.asarray(ph - phases[g[0]]))) < tol:
                g.append(leg)
                break
        else:
            groups.append([leg])
    return groups


def _agreement(contact: np.ndarray, pairs: list[tuple[int, int]]) -> float:
    if not pairs:
        return float("nan")
    return float(np.mean([np.mean(contact[:, a] == contact[:, b]) for a, b in pairs]))


def _f(x: Any) -> Any:
    """JSON-friendly floats (nan → None)."""
    if isinstance(x, dict):
        return {k: _f(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_f(v) for v in x]
    if x is None or isinstance(x, str):
        return x
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    x = float(x)
    return None if not math.isfinite(x) else round(x, 6)


def summarize(s: RolloutSeries, settle_s: float = 0.2) -> dict[str, Any]:
    """Summary numbers of one recorded env (gait metrics skip the first ``settle_s`` seconds)."""
    k0 = min(int(round(settle_s / s.dt)), max(s.steps - 1, 0))
    sl = slice(k0, None)
    cmd, lin, ang = s["cmd"][sl], s["lin_vel"][sl], s["ang_vel"][sl]
    contact = s.contact[sl]
    power = np.abs(s["torque"][sl] * s["joint_vel"][sl]).sum(axis=1)
    speed = np.linalg.norm(s["world_vel"][sl, :2], axis=1)
    roll_rms, pitch_rms = rms_roll_pitch(s["roll"][sl], s["pitch"][sl])
    duty = duty_factor(contact)
    clearance = foot_clearance(s["foot_z"][sl], contact)
    groups = phase_groups(s.phases)
    within = [(a, b) for g in groups for ai, a in enumerate(g) for b in g[ai + 1:]]
    across = [(a, b) for gi, g in enumerate(groups) for h in groups[gi + 1:] for a in g for b in h]
    tau_ratio = np.abs(s["torque"][sl]) / s.effort_limit
    out: dict[str, Any] = {
        "task": s.task, "mode": s.mode, "env_index": s.env_index, "seconds": s.steps * s.dt, "policy_dt": s.dt,
        "settle_s": k0 * s.dt, "steps_used": int(contact.shape[0]),
        "command_mean": {"vx_m_s": cmd[:, 0].mean(), "vy_m_s": cmd[:, 1].mean(), "yaw_rate_rad_s": cmd[:, 2].mean()},
        "measured_mean": {"vx_m_s": lin[:, 0].mean(), "vy_m_s": lin[:, 1].mean(), "yaw_rate_rad_s": ang[:, 2].mean(),
                          "horizontal_speed_m_s": speed.mean()},
        "tracking_error": {
            "vx_mean_abs_m_s": np.abs(lin[:, 0] - cmd[:, 0]).mean(),
            "vx_rms_m_s": np.sqrt(np.mean((lin[:, 0] - cmd[:, 0]) ** 2)),
            "lin_vel_xy_mean_norm_m_s": np.linalg.norm(lin[:, :2] - cmd[:, :2], axis=1).mean(),
            "yaw_rate_mean_abs_rad_s": np.abs(ang[:, 2] - cmd[:, 2]).mean(),
            "vx_of_mean_m_s": abs(lin[:, 0].mean() - cmd[:, 0].mean())},
        "duty_factor": dict(zip(LEGS, duty, strict=True)), "duty_factor_mean": duty.mean(),
        "foot_clearance_m": dict(zip(LEGS, clearance, strict=True)),
        "phase_groups": [[LEGS[i] for i in g] for g in groups],
        "contact_agreement_within_groups": _agreement(contact, within),
        "contact_agreement_between_groups": _agreement(contact, across),
        "roll_rms_rad": roll_rms, "pitch_rms_rad": pitch_rms,
        "mean_mechanical_power_w": power.mean(), "mass_kg": s.total_mass,
        "cost_of_transport": cost_of_transport(power, s.total_mass, GRAVITY, speed) if speed.mean() > 1e-3 else np.nan,
        "cost_of_transport_note": "mean(sum_j |tau_j qd_j|) / (m g mean horizontal base speed), sampled per policy step",
        "torque_peak_over_limit": {p: tau_ratio[:, j::3].max() for j, p in enumerate(PARTS)},
        "torque_saturated_fraction": float(np.mean(tau_ratio >= 0.999)),
        "falls": int(s["fell"].sum()), "episodes_ended": int(s["done"].sum()),
    }
    if s.uses_cpg:
        theta = np.arctan2(s["cpg_y"][sl], s["cpg_x"][sl])
        rel = np.angle(np.exp(1j * (theta - theta[:, :1])).mean(axis=0))
        turns = np.ptp(np.unwrap(theta[:, 0])) / (2 * math.pi) if theta.shape[0] > 1 else 0.0
        out["oscillator_phase_rel_RF_rad"] = dict(zip(LEGS, rel, strict=True))
        out["oscillator_frequency_hz"] = turns / max((theta.shape[0] - 1) * s.dt, s.dt)
    return _f(out)


def write_report(summary: dict[str, Any], path: str | Path) -> Path:
    path = Path(path)
    with atomic_write(path) as f:
        json.dump(summary, f, indent=2)
    return path


# ----------------------------------------------------------------------------- figures
LEG_COLORS = ("tab:red", "tab:orange", "tab:olive", "tab:green", "tab:blue", "tab:purple")


def _figure(nrows: int, size: tuple[float, float]):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, list(axes)


def _mark_resets(ax, s: RolloutSeries) -> None:
    for k in np.flatnonzero(s["done"]):
        ax.axvline(s.t[k], color="0.4", linestyle=":", linewidth=1.0)


def _title(s: RolloutSeries, what: str) -> str:
    head = f"{s.task}: " if s.task else ""
    return f"{head}{what} (env {s.env_index}, {s.steps * s.dt:.1f} s)"


def plot_velocity_tracking(s: RolloutSeries, path: str | Path, summary: dict | None = None) -> Path:
    fig, axes = _figure(3, (8.0, 6.5))
    rows = [("forward velocity $v_x$ [m/s]", "cmd", 0, s["lin_vel"][:, 0]),
            ("lateral velocity $v_y$ [m/s]", "cmd", 1, s["lin_vel"][:, 1]),
            ("yaw rate $\\omega_z$ [rad/s]", "cmd", 2, s["ang_vel"][:, 2])]
    for ax, (label, _, j, measured) in zip(axes, rows, strict=True):
        ax.plot(s.t, measured, color="tab:blue", linewidth=1.2, label="measured (base frame)")
        ax.plot(s.t, s["cmd"][:, j], color="black", linestyle="--", linewidth=1.5, label="commanded")
        _mark_resets(ax, s)
        ax.set_ylabel(label, fontsize=9)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, loc="lower right")
    axes[-1].set_xlabel("time [s]")
    sub = ""
    if summary:
        te = summary["tracking_error"]
        sub = (f"\nmean |v_x error| {te['vx_mean_abs_m_s']:.3f} m/s, mean |yaw-rate error| "
               f"{te['yaw_rate_mean_abs_rad_s']:.3f} rad/s" + (", dotted line = reset" if s["done"].any() else ""))
    fig.suptitle(_title(s, "commanded vs measured base velocity") + sub, fontsize=10)
    return _save(fig, path)


def plot_oscillator_phases(s: RolloutSeries, path: str | Path) -> Path:
    fig, (ax_x, ax_p) = _figure(2, (8.0, 5.5))
    theta = np.arctan2(s["cpg_y"], s["cpg_x"])
    rel = np.mod(theta - theta[:, :1] + 0.5 * math.pi, 2 * math.pi) - 0.5 * math.pi  # in [-π/2, 3π/2): 0 and π lines
    groups = phase_groups(s.phases)
    styles = {leg: ("-" if gi == 0 else "--" if gi == 1 else ":") for gi, g in enumerate(groups) for leg in g}
    for leg in range(NUM_LEGS):
        ax_x.plot(s.t, s["cpg_x"][:, leg], color=LEG_COLORS[leg], linestyle=styles[leg], linewidth=1.1,
                  label=LEGS[leg])
        ax_p.plot(s.t, rel[:, leg], color=LEG_COLORS[leg], linestyle="none", marker=".", markersize=2.5,
                  label=LEGS[leg])
    ax_x.set_ylabel("oscillator state $x_i$ [-]\n(fore-aft foot sweep)", fontsize=9)
    ax_x.legend(fontsize=8, ncols=6, loc="upper center", bbox_to_anchor=(0.5, 1.22), frameon=False)
    ax_x.grid(True, alpha=0.3)
    ax_p.set_ylabel("phase relative to RF\n$\\theta_i - \\theta_{RF}$ [rad]", fontsize=9)
    for g in groups:  # name the legs of each in-phase group where the group sits at the end
        level = float(np.angle(np.exp(1j * rel[-max(1, len(rel) // 10):, g]).mean()))
        level = level + 2 * math.pi if level < -0.5 * math.pi else level
        ax_p.annotate(", ".join(LEGS[i] for i in g), (s.t[-1], level), xytext=(-4, 5),
                      textcoords="offset points", ha="right", fontsize=8)
    ax_p.set_ylim(-0.5 * math.pi - 0.2, 1.5 * math.pi + 0.2)
    ax_p.set_yticks([-math.pi / 2, 0, math.pi / 2, math.pi, 1.5 * math.pi], labels=["-π/2", "0", "π/2", "π", "3π/2"])
    ax_p.grid(True, alpha=0.3)
    ax_p.set_xlabel("time [s]")
    names = " | ".join(",".join(LEGS[i] for i in g) for g in groups)
    fig.suptitle(_title(s, "CPG oscillators") + f"\nin-phase groups of the phase table: {names} "
                 f"(θ = atan2(y, x); same line style = same group)", fontsize=10)
    return _save(fig, path)


def plot_joint_torques(s: RolloutSeries, path: str | Path) -> Path:
    fig, axes = _figure(3, (8.0, 7.0))
    tau = s["torque"]
    for p, (ax, part) in enumerate(zip(axes, PARTS, strict=True)):
        lim = s.effort_limit[p::3]
        for leg in range(NUM_LEGS):
            ax.plot(s.t, tau[:, 3 * leg + p], color=LEG_COLORS[leg], linewidth=1.0, label=LEGS[leg])
        ax.axhline(lim.max(), color="black", linestyle="--", linewidth=1.2, label="effort limit")
        ax.axhline(-lim.max(), color="black", linestyle="--", linewidth=1.2)
        peak = np.abs(tau[:, p::3]).max() / lim.max() if tau.size else 0.0
        ax.set_ylabel(f"{part} torque [N·m]", fontsize=9)
        ax.set_title(f"{part} joints: peak |τ| = {100 * peak:.0f} % of the {lim.max():g} N·m limit", fontsize=9)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, ncols=7, loc="upper center", bbox_to_anchor=(0.5, 1.45), frameon=False)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(_title(s, "PD joint torques (last 1 kHz tick of each policy step)"), fontsize=10)
    return _save(fig, path)


def plot_gait(s: RolloutSeries, path: str | Path, summary: dict | None = None) -> Path:
    from hexwarp.analysis.plots import plot_gait_diagram

    duty = ""
    if summary:
        duty = "\nduty factor: " + " ".join(f"{k} {v:.2f}" for k, v in summary["duty_factor"].items())
    title = (_title(s, f"gait diagram, black = stance (foot force > {s.contact_threshold:g} N)") + duty)
    return plot_gait_diagram(s.contact, s.dt, path, leg_names=LEGS, title=title)


def _save(fig, path: str | Path) -> Path:
    from hexwarp.analysis.plots import save_png

    return save_png(fig, path, dpi=110)


def write_plots(s: RolloutSeries, out_dir: str | Path, summary: dict | None = None) -> dict[str, str]:
    """All figures of one recorded env into ``out_dir``; returns {name: path}."""
    out = Path(out_dir)
    files = {
        "gait_diagram": plot_gait(s, out / "gait_diagram.png", summary),
        "velocity_tracking": plot_velocity_tracking(s, out / "velocity_tracking.png", summary),
        "joint_torques": plot_joint_torques(s, out / "joint_torques.png"),
    }
    if s.uses_cpg:
        files["oscillator_phases"] = plot_oscillator_phases(s, out / "oscillator_phases.png")
    return {k: str(v) for k, v in files.items()}
