"""Sim-to-sim: one policy and one controller in MuJoCo-Warp and in MuJoCo C, side by side.

    hexwarp sim2sim --task hexapod_rough_cpg --num_envs 16 --steps 400
    hexwarp sim2sim --task hexapod_rough_cpg --num_envs 16 --steps 400 --prism
    hexwarp sim2sim --task hexapod_rough \\
        --checkpoint policies/hexapod_rough/2026-12-16_05-39-57_seed1/model_1499.pt \\
        --env sim.dt=0.0005 --env sim.substeps=10

Two envs are built from one task config that differs only in `sim.backend`: the same Newton model, the same
Warp controller kernels (CPG -> foot mapping -> IK -> PD at the physics rate) and the same policy; only the
engine that integrates the contacts and the dynamics changes (MuJoCo-Warp, batched, float32; MuJoCo's C
library, one world holding all robots, float64). MuJoCo-Warp runs the task's own heightfield contacts (the
default `sim.contact.heightfield_contacts=direct`: hexwarp's sphere and capsule contacts, what every training
uses, or what an --env names), MuJoCo C its native collision, prisms (the only kind it has): so the default
checks the contacts training uses against MuJoCo's own implementation. `--prism` gives MuJoCo-Warp the prisms too,
the same collision in both engines: a check of the engines alone. The JSON records each engine's mode (on a
ground plane both are MuJoCo's plane contacts, recorded as "prism"). Both use the same seed,
so robot i gets the same command, heading, spawn point (its own curriculum origin on a terrain map) and CPG
phase in both: the robots are paired, and the difference column is the mean of the per-robot differences
(MuJoCo C - MuJoCo-Warp) with its 95 % interval (1.96 standard errors), so a gap wider than the interval is
the engines', not sampling. The plain CPG tasks (`*_cpg`) need no checkpoint.

What is compared, per robot over the rollout: velocity tracking error (body-frame planar velocity vs
the command, yaw rate vs the commanded yaw rate), falls (episodes ended by a base contact or a
non-finite state), mean forward and planar base speed, distance walked (path length, resets not
counted), duty factor (share of foot-steps in contact, force > rewards.contact_threshold), robot-steps
with the base thrown (> 5 m/s), robot-steps in which the robot gained energy its joints did not supply
(more than hexwarp.envs.energy.THROWN_ENERGY_J_PER_KG: a contact throw, whatever the speed) and the foot
penetration of the ground (pooled p99 of the penetrating foot contacts, no interval); below the table,
how far apart each robot and its twin in the other engine end up (a fall resets a robot to its spawn point).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from hexwarp.cli import (CliError, add_verbose_flag, check_writable_folder, configure_warp, error_message, positive_int,
                         run_main)
from hexwarp.envs.config import SIM_BACKENDS, parse_override_pairs
from hexwarp.envs.energy import THROWN_ENERGY_J_PER_KG, EnergyAudit
from hexwarp.envs.hexapod_env import FOOT_BODIES, HexapodEnv
from hexwarp.files import atomic_write
from hexwarp.tasks import TASKS, Task, resolve_task
from hexwarp.tools.contact_report import THROWN_SPEED
from hexwarp.tools.rollout import Observer, Step
from hexwarp.tools.rollout import rollout as run_rollout

Z95 = 1.96


@dataclass(frozen=True)
class Metric:
    """One row of the table: `key` in the per-robot results, how it is shown and pooled."""

    key: str
    label: str
    fmt: str
    total: bool = False  # summed over robots (counts) instead of averaged
    pooled: bool = False  # one pooled number per backend, not per robot: no interval


METRICS: tuple[Metric, ...] = (
    Metric("lin_vel_error", "lin-vel xy tracking error (m/s)", "{:.3f}"),
    Metric("yaw_rate_error", "yaw-rate tracking error (rad/s)", "{:.3f}"),
    Metric("falls", "falls (base contact), all robots", "{:.0f}", total=True),
    Metric("forward_speed", "forward speed (m/s)", "{:.3f}"),
    Metric("base_speed", "planar base speed (m/s)", "{:.3f}"),
    Metric("distance", "distance walked (m)", "{:.3f}"),
    Metric("duty_factor", "duty factor (foot contact share)", "{:.3f}"),
    Metric("thrown_steps", f"robot-steps thrown (> {THROWN_SPEED:g} m/s), all robots", "{:.0f}", total=True),
    Metric("energy_thrown_steps", f"robot-steps gaining > {THROWN_ENERGY_J_PER_KG:g} J/kg not from the joints",
           "{:.0f}", total=True),
    Metric("penetration_p99_mm", "foot penetration p99 (mm)", "{:.2f}", pooled=True),
)


class Sim2SimMetrics(Observer):
    """Per-robot metrics over a rollout (arrays over robots) and the pooled foot penetration.

    Only the env's public API is read: read_state, commands and the sim's foot contacts, so any
    backend the env supports is measured the same way.
    """

    def start(self, env: HexapodEnv) -> None:
        n, dev = env.num_envs, env.device
        self.env, self.steps = env, 0
        self.zeros = torch.zeros(n, device=dev)
        (self.lin_err, self.yaw_err, self.fwd, self.speed, self.dist, self.falls, self.contact,
         self.thrown, self.energy_thrown) = (self.zeros.clone() for _ in range(9))
        self.audit = EnergyAudit(env)
        self.foot_idx = torch.tensor(FOOT_BODIES, device=dev)
        self.threshold = env.cfg.rewards.contact_threshold
        self.penetration: list[np.ndarray] = []
        self.last_xy = env.read_state()["base_pos"][:, :2].clone()

    def observe(self, step: Step) -> None:
        env, dones = self.env, step.dones
        self.steps += 1
        s = env.read_state()
        v_xy, cmd = s["lin_vel"][:, :2], env.commands
        self.lin_err += torch.linalg.vector_norm(v_xy - cmd[:, :2], dim=1)
        self.yaw_err += (s["ang_vel"][:, 2] - cmd[:, 2]).abs()
        self.fwd += s["lin_vel"][:, 0]
        self.speed += torch.linalg.vector_norm(v_xy, dim=1)
        self.thrown += (torch.linalg.vector_norm(s["lin_vel"], dim=1) > THROWN_SPEED).float()
        self.energy_thrown += (self.audit.update(dones) > THROWN_ENERGY_J_PER_KG).float()
        self.contact += (s["contact_norm"][:, self.foot_idx] > self.threshold).float().mean(dim=1)
        xy = s["base_pos"][:, :2]
        # a reset is no walk
        self.dist += torch.where(dones, self.zeros, torch.linalg.vector_norm(xy - self.last_xy, dim=1))
        self.last_xy = xy.clone()
        self.falls += step.fell.float()
        d = env.foot_ground_contacts()["distance"]
        self.penetration.append(-d[d < 0])

    def result(self) -> dict[str, np.ndarray | float]:
        steps = self.steps
        if steps == 0:
            raise RuntimeError("the sim2sim metrics saw no step")
        depth_mm = np.concatenate(self.penetration) * 1e3
        per_robot = {"lin_vel_error": self.lin_err / steps, "yaw_rate_error": self.yaw_err / steps,
                     "falls": self.falls, "forward_speed": self.fwd / steps, "base_speed": self.speed / steps,
                     "distance": self.dist, "duty_factor": self.contact / steps, "thrown_steps": self.thrown,
                     "energy_thrown_steps": self.energy_thrown}
        out: dict[str, np.ndarray | float] = {k: v.double().cpu().numpy() for k, v in per_robot.items()}
        out["penetration_p99_mm"] = float(np.percentile(depth_mm, 99)) if depth_mm.size else 0.0
        out["final_xy"] = self.last_xy.double().cpu().numpy()
        return out


def rollout(env: HexapodEnv, policy, steps: int) -> dict[str, np.ndarray | float]:
    """Walk `steps` policy steps (the rollout driver); :class:`Sim2SimMetrics`' per-robot results."""
    metrics = Sim2SimMetrics()
    run_rollout(env, policy, steps, [metrics])
    return metrics.result()


def summarise(results: dict[str, dict], backends: tuple[str, str] = SIM_BACKENDS) -> list[dict]:
    """Table rows: each backend's value and the paired difference (second - first) with its 95 % half-width."""
    a, b = (results[k] for k in backends)
    rows = []
    for m in METRICS:
        if m.pooled:
            va, vb = float(a[m.key]), float(b[m.key])
            rows.append({"metric": m.key, "label": m.label, backends[0]: va, backends[1]: vb,
                         "difference": vb - va, "ci95": None})
            continue
        xa, xb = np.asarray(a[m.key]), np.asarray(b[m.key])
        n = xa.size
        scale = n if m.total else 1
        diff = xb - xa
        half = Z95 * diff.std(ddof=1) / math.sqrt(n) * scale if n > 1 else float("nan")
        rows.append({"metric": m.key, "label": m.label, backends[0]: float(xa.mean() * scale),
                     backends[1]: float(xb.mean() * scale), "difference": float(diff.mean() * scale),
                     "ci95": float(half)})
    return rows


def format_table(rows: list[dict], header: str, backends: tuple[str, str] = SIM_BACKENDS) -> str:
    """A plain-text table (also valid Markdown) of `summarise`'s rows."""
    fmt = {m.key: m.fmt for m in METRICS}
    lines = [header, "", f"| metric | {backends[0]} | {backends[1]} | difference (C - Warp), 95 % CI |",
             "| --- | ---: | ---: | ---: |"]
    for r in rows:
        f = fmt[r["metric"]]
        diff = ("+" if r["difference"] >= 0 else "") + f.format(r["difference"])
        if r["ci95"] is not None:
            diff += " ± " + (f.format(r["ci95"]) if math.isfinite(r["ci95"]) else "n/a")
        lines.append(f"| {r['label']} | {f.format(r[backends[0]])} | {f.format(r[backends[1]])} | {diff} |")
    return "\n".join(lines)


def make_policy(task: Task, env: HexapodEnv, checkpoint: str | None):
    """The checkpoint's actor on `env`'s device (None for the plain CPG: it ignores its actions)."""
    if not task.trainable:
        return None
    from hexwarp.rl.policies import checkpoint_policy

    with contextlib.redirect_stdout(io.StringIO()):  # rsl_rl prints both networks on every load
        return checkpoint_policy(checkpoint)(task, env)


HFIELD_KEY = "sim.contact.heightfield_contacts"


def engine_overrides(overrides: dict, prism: bool) -> dict[str, dict]:
    """Each engine's config overrides: MuJoCo C gets prisms (its only heightfield collision), MuJoCo-Warp the
    task's mode or the one --env names, or prisms too with ``prism``."""
    if "sim.backend" in overrides:
        raise ValueError("sim2sim sets sim.backend itself (it runs both); drop --env sim.backend=...")
    if prism and overrides.get(HFIELD_KEY, "prism") != "prism":
        raise ValueError(f"--prism runs MuJoCo-Warp on prism contacts, but --env {HFIELD_KEY}="
                         f"{overrides[HFIELD_KEY]!r} names another mode: drop one of them")
    warp = {**overrides, "sim.backend": "mujoco_warp"}
    if prism:
        warp[HFIELD_KEY] = "prism"
    return {"mujoco_warp": warp, "mujoco_c": {**overrides, HFIELD_KEY: "prism", "sim.backend": "mujoco_c"}}


def compare(task_name: str, checkpoint: str | None = None, num_envs: int = 16, steps: int = 400,
            env_overrides: dict | None = None, seed: int | None = None, device: str = "cpu",
            prism: bool = False) -> dict:
    """Run the rollout on both backends; returns the per-backend results, the rows and the set-up.

    MuJoCo-Warp runs the task's heightfield contacts (or prisms with ``prism``), MuJoCo C its own prisms."""
    overrides = dict(env_overrides or {})
    per_engine = engine_overrides(overrides, prism)
    if steps < 1 or num_envs < 1:
        raise ValueError(f"--steps and --num_envs must be >= 1, got steps={steps}, num_envs={num_envs}")
    base = resolve_task(task_name, num_envs=num_envs, seed=seed, env_overrides=overrides)
    if base.trainable and not checkpoint:
        raise ValueError(f"task {task_name} runs a trained policy: pass --checkpoint PATH (a model_<it>.pt)")
    if not base.trainable and checkpoint:
        raise ValueError(f"task {task_name} is the plain CPG with fixed parameters: it takes no --checkpoint")
    if checkpoint and not Path(checkpoint).is_file():
        raise FileNotFoundError(f"--checkpoint {checkpoint}: no such file")
    results, seconds, modes = {}, {}, {}
    for backend in SIM_BACKENDS:
        task = resolve_task(task_name, num_envs=num_envs, seed=seed, env_overrides=per_engine[backend])
        env = HexapodEnv(task.env, device=device if backend == "mujoco_warp" else "cpu")
        modes[backend] = env.sim.heightfield_contacts  # "prism" on a plane: MuJoCo's own plane contacts
        policy = make_policy(task, env, checkpoint)
        start = time.perf_counter()
        results[backend] = rollout(env, policy, steps)
        seconds[backend] = time.perf_counter() - start
        del env
    cfg = base.env
    gap = np.linalg.norm(results["mujoco_c"]["final_xy"] - results["mujoco_warp"]["final_xy"], axis=1)
    setup = {"task": task_name, "checkpoint": checkpoint, "num_envs": num_envs, "steps": steps,
             "seconds": steps * cfg.sim.policy_dt, "physics_hz": 1.0 / cfg.sim.dt,
             "policy_hz": 1.0 / cfg.sim.policy_dt, "seed": cfg.seed, "env_overrides": overrides,
             "heightfield_contacts": modes, "terrain": cfg.terrain is not None, "mujoco_warp_device": device,
             "wall_s": seconds}
    return {"setup": setup, "rows": summarise(results), "end_gap_m": gap.tolist(),
            "per_robot": {b: {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in r.items()}
                          for b, r in results.items()}}


def header(setup: dict) -> str:
    walls = ", ".join(f"{b} {s:.0f} s" for b, s in setup["wall_s"].items())
    ground = ("heightfield contacts " + ", ".join(f"{b} {m}" for b, m in setup["heightfield_contacts"].items())
              if setup["terrain"] else "ground plane")
    return (f"sim2sim {setup['task']}: {setup['num_envs']} robots x {setup['steps']} policy steps "
            f"({setup['seconds']:.1f} s), physics {setup['physics_hz']:.0f} Hz, policy {setup['policy_hz']:.0f} Hz, "
            f"seed {setup['seed']}, {ground} (wall time: {walls})")


def footer(end_gap_m: list[float]) -> str:
    gap = np.asarray(end_gap_m)
    return (f"\nthe paired robots (same command, spawn and phase) end {np.median(gap):.3f} m apart "
            f"(median; max {gap.max():.3f} m)")


PROG = "hexwarp sim2sim"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", required=True, help=f"one of: {', '.join(sorted(TASKS))}")
    p.add_argument("--checkpoint", default=None, help="model_<it>.pt of the task's policy (not for *_cpg tasks)")
    p.add_argument("--num_envs", type=positive_int, default=16)
    p.add_argument("--steps", type=positive_int, default=400, help="policy steps (400 = 2 s at 200 Hz)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--device", default="cpu",
                   help="device of the MuJoCo-Warp run (MuJoCo C always runs on the CPU); on another device "
                        "than the CPU the commands are drawn from another random stream, so robots are not paired")
    p.add_argument("--env", action="append", default=[], metavar="KEY=VALUE",
                   help="config override (both runs; sim.contact.heightfield_contacts: the MuJoCo-Warp run's)")
    p.add_argument("--prism", action="store_true",
                   help="MuJoCo-Warp on MuJoCo's prism heightfield contacts too (default: the task's own, direct), "
                        "so both engines collide the same way")
    p.add_argument("--out", default=None, help="also write the table's numbers and per-robot values as JSON")
    add_verbose_flag(p)
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> dict:
    """Compare as the command line says; a bad argument is a CliError (one line, exit status 2 from
    the command line, as every hexwarp command), found before an env is built."""
    args = parse_args(argv)
    configure_warp(args.verbose)  # per-module load lines would bury the table
    if args.out:
        check_writable_folder("--out", os.path.dirname(os.path.abspath(args.out)))
    try:
        report = compare(args.task, args.checkpoint, args.num_envs, args.steps, parse_override_pairs(args.env),
                         args.seed, args.device, args.prism)
    except (ValueError, KeyError, FileNotFoundError) as error:
        raise CliError(error_message(error)) from None
    print(format_table(report["rows"], header(report["setup"])))
    print(footer(report["end_gap_m"]))
    if args.out:
        with atomic_write(args.out) as f:
            f.write(json.dumps(report, indent=1))
    return report


def cli(argv: list[str] | None = None) -> None:
    """The command line (`hexwarp sim2sim`): a user error is one ``hexwarp sim2sim: error: ...`` line and exit status 2."""
    run_main(lambda: main(argv), prog=PROG)


if __name__ == "__main__":
    cli()
