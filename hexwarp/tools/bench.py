"""Throughput benchmark: raw physics ceiling vs the full env step vs end-to-end PPO, per env count.

    hexwarp bench --task hexapod_rough --num_envs 1024 4096 16384 --out bench.json
    hexwarp bench --device cpu --num_envs 4 --steps 20          # smoke run on a CPU

For every (task, N), in one process and one after the other, it builds the task's env and measures

- the physics ceiling: `substeps` x `solver.step` on the env's own solver, state, control and
  contacts (same model, terrain, contact settings), recorded as one graph and replayed; its rate
  is physics steps/s x N / substeps, i.e. the env-steps/s that physics alone would allow;
- `env.sim.step()` alone (controller + physics + contact sensor graph) and the whole `env.step`,
  with actions from one fixed random tensor; their difference is the torch part of the step
  (the ceiling and sim.step run in short runs restarted from a snapshot of the env's states);
- two pieces of that torch part: `env.compute_observations()` and `env.reset` with an empty mask
  (the masked reset every step runs, plus the observations it returns);
- PPO end to end: `HexwarpRunner.learn` with log_dir=None, one untimed warm-up iteration first
  (`--seeds_together G`: G learners on one env of G x N robots, as `train.py --seeds` trains; the
  row's num_envs is then G x N and its training rate the sum over the G seeds);
- with `--overlap_probe`, after the training: one rollout's env steps alone, one PPO update alone, and the
  two queued together (the update on a side stream, the env on its own): whether the GPU runs an update
  beside a collection faster than after it, the question that decides pipelining one half of the seeds'
  updates behind the other half's collection (on a CPU they run in turn: the gain is ~1);
- with `--pipeline` (and `--seeds_together G`, G >= 2): the G seeds trained as `train.py --pipeline` trains
  them, two halves on an env each, first with each half's update after the other's collection in turn,
  then queued beside it (the rates of both, in one process after the one-env training above);
- on CUDA, GPU time per kernel of the bare physics (Warp's activity timing, eager launches);
- memory (torch peak, Warp's memory pool, whole-device use; host RSS on a CPU), contacts and
  constraint rows per world (to size nconmax/njmax), and, on CUDA, host syncs per env.step.

Rates are medians over `--repeats` blocks of `--steps` calls, timed with a device synchronize on
both sides of each block. docs/performance.md explains the method and holds the results.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import os
import statistics
import sys
import time
import warnings
from typing import Any, Callable

import torch
import warp as wp

from hexwarp.cli import (CliError, add_verbose_flag, check_out_file, choose_device, configure_warp, error_message,
                         nonnegative_int, parse_agent_overrides, parse_overrides, positive_int)
from hexwarp.envs.config import to_dict
from hexwarp.files import atomic_write
from hexwarp.tasks import TASKS, Task, resolve_task

PROG = "hexwarp bench"
BYTES_PER_MIB = 1024.0 * 1024.0
DEFAULT_OUT = os.path.join("logs", "bench", "bench.json")
KERNEL_PROFILE_STEPS = 4  # eager policy steps timed kernel by kernel (CUDA)
RESTART_EVERY = 10  # policy steps (50 ms at 1 kHz x 5) per timed run of sim.step or of the bare physics


# ------------------------------------------------------------------------- timing helpers
def synchronize(device: torch.device) -> None:
    """Wait for all queued work: torch and Warp share one CUDA stream; on a CPU Warp is synchronous."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    wp.synchronize_device(str(device))


def seconds_per_call(fn: Callable[[], Any], calls: int, repeats: int, device: torch.device) -> list[float]:
    """Wall time per call of each of `repeats` blocks of `calls` calls, synchronized on both ends
    (the report keeps the median, and every block so the spread of a noisy machine shows)."""
    per_call = []
    for _ in range(repeats):
        synchronize(device)
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        synchronize(device)
        per_call.append((time.perf_counter() - start) / calls)
    return per_call


# ------------------------------------------------------------------------- physics ceiling
class PhysicsCeiling:
    """`substeps` bare solver steps on the env's own solver/state/control/contacts, as one graph.

    Nothing of the controller, the sensor or torch runs, so no env step can be faster than this.
    The state is stepped in place exactly as HexapodSim does it.
    """

    def __init__(self, sim: Any) -> None:
        self.sim = sim
        self.graph = None
        self._physics_steps()  # eager once: any kernel not compiled yet must not compile during capture
        with wp.ScopedCapture(device=sim.device) as capture:
            self._physics_steps()  # recorded, not executed
        self.graph = capture.graph

    def _physics_steps(self) -> None:
        self.sim.physics_steps()

    def replay(self) -> None:
        wp.capture_launch(self.graph)


class StateSnapshot:
    """Joint state, solver warm start and CPG state of all worlds as the env left them.

    `sim.step` alone never resets a fallen robot, and the bare physics of the ceiling keeps the
    joint torques frozen at their last value, so both drift away from a walking gait (and MuJoCo's
    iteration count with them). Both are therefore timed in short runs, each started from this
    snapshot of the env's own states, which also makes their difference a like-for-like one.
    """

    def __init__(self, env: Any) -> None:
        self.targets = tuple(env.sim.carried_tensors().values())
        self.saved = [t.clone() for t in self.targets]

    def restore(self) -> None:
        for target, saved in zip(self.targets, self.saved):
            target.copy_(saved)


def restarted_seconds_per_call(fn: Callable[[], Any], snapshot: StateSnapshot, calls: int, repeats: int,
                               device: torch.device, restart_every: int) -> list[float]:
    """As seconds_per_call, but the state is restored every `restart_every` calls, outside the timing."""
    per_call = []
    for _ in range(repeats):
        elapsed, done = 0.0, 0
        while done < calls:
            run = min(restart_every, calls - done)
            snapshot.restore()
            synchronize(device)
            start = time.perf_counter()
            for _ in range(run):
                fn()
            synchronize(device)
            elapsed += time.perf_counter() - start
            done += run
        per_call.append(elapsed / calls)
    return per_call


def kernel_profile(sim: Any, snapshot: StateSnapshot, policy_steps: int, device: torch.device,
                   top: int = 25) -> dict[str, Any] | None:
    """GPU time per kernel of the bare physics (`substeps` x `solver.step`), launched eagerly under
    Warp's activity timing, from the env's snapshot: where a physics step's time goes (collision,
    constraint assembly, the solve). CUDA only: Warp times CUDA activities. The kernels' sum is
    below the ceiling's step time by the launch gaps that graph replay does not remove."""
    if device.type != "cuda":
        return None
    snapshot.restore()
    sim.physics_steps()  # a kernel not compiled yet compiles outside the timing
    snapshot.restore()
    synchronize(device)
    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)
    for _ in range(policy_steps):
        sim.physics_steps()
    results = wp.timing_end()
    snapshot.restore()
    return summarize_kernel_timings(results, policy_steps, top)


def summarize_kernel_timings(results: list[Any], policy_steps: int, top: int = 25) -> dict[str, Any]:
    """Warp TimingResults (name, elapsed ms) summed per kernel name, largest first, per policy step;
    the kernels beyond `top` are folded into one row."""
    total_ms: dict[str, float] = {}
    launches: dict[str, int] = {}
    for r in results:
        total_ms[r.name] = total_ms.get(r.name, 0.0) + r.elapsed
        launches[r.name] = launches.get(r.name, 0) + 1
    all_ms = sum(total_ms.values()) or 1.0
    ranked = sorted(total_ms, key=total_ms.get, reverse=True)

    def row(name: str, keys: list[str]) -> dict[str, Any]:
        ms = sum(total_ms[k] for k in keys)
        return {"name": name, "ms_per_policy_step": ms / policy_steps, "share": ms / all_ms,
                "launches_per_policy_step": sum(launches[k] for k in keys) / policy_steps}

    kernels = [row(k, [k]) for k in ranked[:top]]
    if ranked[top:]:
        kernels.append(row(f"{len(ranked) - top} other kernels", ranked[top:]))
    return {"policy_steps": policy_steps, "kernel_ms_per_policy_step": sum(total_ms.values()) / policy_steps,
            "launches_per_policy_step": sum(launches.values()) / policy_steps, "kernels": kernels}


def format_kernel_profile(profile: dict[str, Any], rows: int = 12) -> str:
    lines = [f"  physics kernels: {profile['kernel_ms_per_policy_step']:.2f} ms GPU time and "
             f"{profile['launches_per_policy_step']:.0f} launches per policy step; the largest:"]
    for k in profile["kernels"][:rows]:
        lines.append(f"    {100 * k['share']:5.1f}%  {k['ms_per_policy_step']:7.3f} ms  "
                     f"x{k['launches_per_policy_step']:<5.0f} {k['name']}")
    return "\n".join(lines)


# ------------------------------------------------------------------------- contacts
class ContactMeter:
    """Per-world MuJoCo contact and constraint-row counts after each policy step, kept on the device.

    The counts are `env.sim.contact_counts()` (nconmax/njmax are per-world budgets, so those are the
    numbers to size them by). Only the state after the last substep of each policy step is seen.
    """

    def __init__(self, env: Any) -> None:
        self.sim = env.sim
        self.num_envs = n = env.num_envs
        self.contact_max = torch.zeros(n, device=env.device)
        self.contact_sum = torch.zeros(n, device=env.device)
        self.nefc_max = torch.zeros(n, device=env.device)
        self.nefc_sum = torch.zeros(n, device=env.device)
        self.niter_step_max = torch.zeros((), device=env.device)  # the slowest world's, summed over samples
        self.niter_sum = torch.zeros(n, device=env.device)
        self.samples = 0

    def sample(self) -> None:
        per_world, rows = self.sim.contact_counts()
        self.contact_max = torch.maximum(self.contact_max, per_world)
        self.contact_sum += per_world
        self.nefc_max = torch.maximum(self.nefc_max, rows)
        self.nefc_sum += rows
        niter = self.sim.solver_iterations()
        self.niter_step_max += niter.max()
        self.niter_sum += niter
        self.samples += 1

    def summary(self) -> dict[str, float]:
        count = max(self.samples, 1) * self.num_envs
        return {"contacts_per_world_max": float(self.contact_max.max()),
                "contacts_per_world_mean": float(self.contact_sum.sum()) / count,
                "nefc_per_world_max": float(self.nefc_max.max()),
                "nefc_per_world_mean": float(self.nefc_sum.sum()) / count,
                "solver_iterations_mean": float(self.niter_sum.sum()) / count,
                "solver_iterations_slowest_world_mean": float(self.niter_step_max) / max(self.samples, 1),
                "samples": self.samples}


def count_host_syncs(step: Callable[[], Any], calls: int) -> float | None:
    """Synchronizing torch ops per call, from torch's sync debug mode (CUDA only; Warp's own syncs
    are not seen). Every one of them stalls the CPU until the GPU has caught up."""
    if not torch.cuda.is_available():
        return None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        torch.cuda.set_sync_debug_mode("warn")
        try:
            for _ in range(calls):
                step()
        finally:
            torch.cuda.set_sync_debug_mode("default")
    return sum("synchroniz" in str(w.message) for w in caught) / calls


# ------------------------------------------------------------------------- memory
class MemoryProbe:
    """Device memory before the env exists and its peak while the benchmark runs.

    On CUDA: torch's peak allocation, Warp's memory-pool use, and the whole-device use (free
    memory as the driver reports it, which also counts CUDA graphs and anything outside the
    pools). On a CPU: the process's resident set.
    """

    def __init__(self, device: torch.device) -> None:
        self.device = device
        self.is_cuda = device.type == "cuda"
        gc.collect()
        if self.is_cuda:
            torch.cuda.synchronize(device)
            torch.cuda.empty_cache()
            torch.cuda.reset_peak_memory_stats(device)
            self.warp_device = wp.get_device(str(device))
            self.used_before = self._device_used()
            self.warp_before = self._warp_pool()
        else:
            self.used_before = _resident_bytes()
        self.used_peak = self.used_before

    def _device_used(self) -> int:
        return int(self.warp_device.total_memory - self.warp_device.free_memory)

    def _warp_pool(self) -> int:
        try:
            return int(wp.get_mempool_used_mem_current(self.warp_device))
        except (RuntimeError, ValueError):
            return 0

    def sample(self) -> None:
        used = self._device_used() if self.is_cuda else _resident_bytes()
        self.used_peak = max(self.used_peak, used)

    def summary(self, num_envs: int) -> dict[str, float]:
        self.sample()
        if not self.is_cuda:
            delta = self.used_peak - self.used_before
            return {"host_rss_delta_bytes": float(delta), "bytes_per_env": delta / num_envs}
        torch_peak = float(torch.cuda.max_memory_allocated(self.device))
        warp_pool = float(self._warp_pool() - self.warp_before)
        device_delta = float(self.used_peak - self.used_before)
        return {"torch_peak_bytes": torch_peak, "warp_pool_bytes": warp_pool, "device_used_delta_bytes": device_delta,
                "bytes_per_env": (torch_peak + warp_pool) / num_envs, "device_bytes_per_env": device_delta / num_envs}


def _resident_bytes() -> int:
    """Resident set size of this process (Linux /proc; 0 where that does not exist)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


# ------------------------------------------------------------------------- one (task, N)
def bench_one(task: Task, device: torch.device, steps: int, repeats: int, warmup: int,
              train_iterations: int, check_for_nan: bool | None = None, train_log_dir: str | None = None,
              log: Callable[[str], None] = print, seeds_together: int = 1,
              probe_overlap: bool = False, pipeline: bool = False) -> dict[str, Any]:
    """Every measurement of one task at one env count (the env of ``seeds_together`` groups); the env
    is freed before returning."""
    from hexwarp.envs.hexapod_env import HexapodEnv

    cfg = task.env
    n, substeps = cfg.num_envs, cfg.sim.substeps
    memory = MemoryProbe(device)
    start = time.perf_counter()
    env = HexapodEnv(cfg, device=str(device), num_groups=seeds_together)
    build_s = time.perf_counter() - start
    memory.sample()

    generator = torch.Generator(device=device)
    generator.manual_seed(cfg.seed)
    actions = torch.rand(n, env.num_actions, generator=generator, device=device) * 2.0 - 1.0

    start = time.perf_counter()
    for _ in range(max(warmup, 2)):  # the first step compiles and records the graph, the second replays it
        env.step(actions)
    synchronize(device)
    warmup_s = time.perf_counter() - start
    log(f"  built in {build_s:.1f} s, {max(warmup, 2)} warm-up steps in {warmup_s:.1f} s")

    blocks = {"env_step": seconds_per_call(lambda: env.step(actions), steps, repeats, device)}
    snapshot = StateSnapshot(env)
    blocks["sim_step"] = restarted_seconds_per_call(env.sim.step, snapshot, steps, repeats, device, RESTART_EVERY)
    snapshot.restore()
    blocks["torch_observations"] = seconds_per_call(env.compute_observations, steps, repeats, device)
    no_reset = torch.zeros(n, dtype=torch.bool, device=device)  # the masked reset every step runs, plus its obs
    blocks["torch_reset"] = seconds_per_call(lambda: env.reset(no_reset), steps, repeats, device)
    memory.sample()

    meter = ContactMeter(env)
    overflow_before = int(env.counters["contact_overflow_steps"].sum())
    for _ in range(steps):
        env.step(actions)
        meter.sample()
    contacts = meter.summary()
    contacts["overflow_world_steps"] = int(env.counters["contact_overflow_steps"].sum()) - overflow_before
    contacts["nconmax"], contacts["njmax"] = cfg.sim.nconmax, cfg.sim.njmax
    syncs = count_host_syncs(lambda: env.step(actions), min(steps, 10)) if device.type == "cuda" else None

    ceiling = PhysicsCeiling(env.sim)
    for _ in range(max(warmup, 2)):
        ceiling.replay()
    blocks["ceiling"] = restarted_seconds_per_call(ceiling.replay, snapshot, steps, repeats, device, RESTART_EVERY)
    snapshot.restore()
    kernels = kernel_profile(env.sim, snapshot, KERNEL_PROFILE_STEPS, device)
    if kernels:
        log(format_kernel_profile(kernels))
    median = {name: statistics.median(times) for name, times in blocks.items()}
    ceiling_s, sim_step_s, env_step_s = median["ceiling"], median["sim_step"], median["env_step"]
    memory.sample()
    log(f"  ceiling {n / ceiling_s:,.0f}  env.step {n / env_step_s:,.0f}  sim.step {n / sim_step_s:,.0f} env-steps/s")

    training = {}
    if train_iterations > 0:
        log_dir = os.path.join(train_log_dir, f"{task.name}_{n}") if train_log_dir else None
        training = bench_training(task, env, device, train_iterations, check_for_nan, log_dir,
                                  probe_overlap=probe_overlap, repeats=repeats)
        training["train_seeds"] = seeds_together
        if pipeline:
            training.update(bench_pipelined(task, device, train_iterations, seeds_together, check_for_nan))
            log(f"  pipelined halves: in turn {training['pipeline_in_turn_env_steps_per_s']:,.0f}, queued beside "
                f"{training['pipeline_queued_beside_env_steps_per_s']:,.0f} policy-steps/s (one env: "
                f"{training['train_env_steps_per_s']:,.0f})")
        if "overlap" in training:
            o = training["overlap"]
            log(f"  overlap: {o['env_steps']} env steps {1e3 * o['env_s']:.1f} ms, update {1e3 * o['update_s']:.1f} ms, "
                f"queued together {1e3 * o['both_s']:.1f} ms: x{o['serial_over_both']:.2f} of the two in turn")
    memory.sample()
    result = {
        "task": task.name, "num_envs": n, "dt": cfg.sim.dt, "substeps": substeps, "sim_cfg": to_dict(cfg.sim),
        "build_s": build_s, "warmup_s": warmup_s,
        "physics_steps_per_s": 1.0 / ceiling_s * substeps,
        "physics_world_steps_per_s": n * substeps / ceiling_s,
        "physics_ceiling_env_steps_per_s": n / ceiling_s,
        "env_step_env_steps_per_s": n / env_step_s,
        "sim_step_env_steps_per_s": n / sim_step_s,
        "ratio_env_to_ceiling": ceiling_s / env_step_s,
        "profile_ms": {
            "ceiling": 1e3 * ceiling_s, "sim_step": 1e3 * sim_step_s, "env_step": 1e3 * env_step_s,
            "controller_and_sensor": 1e3 * (sim_step_s - ceiling_s),
            "torch_part": 1e3 * (env_step_s - sim_step_s),
            "torch_observations": 1e3 * median["torch_observations"], "torch_reset": 1e3 * median["torch_reset"],
            "torch_fraction": (env_step_s - sim_step_s) / env_step_s,
        },
        "blocks_ms": {name: [1e3 * t for t in times] for name, times in blocks.items()},
        "host_syncs_per_env_step": syncs,
        "kernel_profile": kernels,
        "contacts": contacts,
        "memory": memory.summary(n),
        **training,
    }
    del env, ceiling, snapshot, meter
    gc.collect()
    if device.type == "cuda":
        torch.cuda.empty_cache()
    return result


def overlap_probe(env: Any, updates: Any, env_steps: int, repeats: int, device: torch.device) -> dict[str, Any]:
    """Seconds of ``env_steps`` env steps alone, of one update of every learner alone (``updates``, a
    :class:`hexwarp.rl.ppo.GroupUpdate` whose rollout is stored), and of both queued together: the update
    on a side stream, launched first, the env steps on the env's stream, then one join (medians of
    ``repeats``). The update reruns on the stored rollout, so its numbers are not a training's."""
    actions = torch.zeros(env.num_envs, env.num_actions, device=env.device)

    def physics() -> None:
        for _ in range(env_steps):
            env.step(actions)

    from hexwarp.rl.runner import queue_update, read_update

    concurrent = device.type == "cuda"
    side = torch.cuda.Stream(device=device) if concurrent else None

    def both() -> None:
        pending, done = queue_update(updates, side)
        physics()
        read_update(updates, pending, done, device)

    both()  # a warm-up of the side stream's first use
    env_s = statistics.median(seconds_per_call(physics, 1, repeats, device))
    update_s = statistics.median(seconds_per_call(updates.update, 1, repeats, device))
    both_s = statistics.median(seconds_per_call(both, 1, repeats, device))
    return {"env_steps": env_steps, "concurrent": concurrent, "env_s": env_s, "update_s": update_s,
            "both_s": both_s, "serial_over_both": (env_s + update_s) / both_s}


def bench_training(task: Task, env: Any, device: torch.device, iterations: int,
                   check_for_nan: bool | None = None, log_dir: str | None = None,
                   probe_overlap: bool = False, repeats: int = 3) -> dict[str, Any]:
    """PPO end to end on the benchmark's env: `iterations` + 1 iterations in one `learn` call, timed
    from the end of the first PPO update (compiles, allocates) to the end of the last one, so the
    rate covers `iterations` whole collect + learn (+ log) cycles.

    check_for_nan None keeps the task's setting (rsl_rl's check syncs the host four times per
    step); log_dir None, as asked for the benchmark, also skips rsl_rl's per-step episode
    bookkeeping, which a logged run (train.py) pays for with three more syncs per step. An env of
    several groups trains one learner per group (train.py --seeds): the rate is the sum over them.
    """
    from hexwarp.rl.ppo import GroupUpdate
    from hexwarp.rl.runner import EnvGroupView, HexwarpRunner, learn_together

    train_cfg = task.train.rsl_rl_dict()
    if check_for_nan is not None:
        train_cfg["check_for_nan"] = check_for_nan

    groups = env.num_groups
    if groups == 1:
        runners = [HexwarpRunner(env, train_cfg, log_dir=log_dir, device=str(device))]
    else:  # as train.py --seeds builds them
        runners = [HexwarpRunner(EnvGroupView(env, g), dict(train_cfg),
                                 log_dir=log_dir and os.path.join(log_dir, f"seed{g}"), device=str(device))
                   for g in range(groups)]
    update_s: list[float] = []  # each iteration's update of every learner
    update_end: list[float] = []
    updates = GroupUpdate([r.alg for r in runners])  # the one train.py's loop builds, timed as a whole
    group_update = updates.update

    def timed_update() -> list[dict[str, float]]:
        synchronize(device)
        start = time.perf_counter()
        out = group_update()
        synchronize(device)
        update_end.append(time.perf_counter())
        update_s.append(update_end[-1] - start)
        return out

    updates.update = timed_update
    learn_together(runners, env, iterations + 1, updates=updates)
    wall = update_end[-1] - update_end[0]
    steps = iterations * train_cfg["num_steps_per_env"] * env.num_envs
    learning = sum(update_s[1:]) / iterations
    probe = {}
    if probe_overlap:
        updates.update = group_update
        probe["overlap"] = overlap_probe(env, updates, train_cfg["num_steps_per_env"], repeats, device)
    return {**probe, "train_iterations": iterations, "train_env_steps_per_s": steps / wall,
            "train_s_per_iteration": wall / iterations, "train_learn_s_per_iteration": learning,
            "train_collect_s_per_iteration": wall / iterations - learning,
            "train_check_for_nan": bool(train_cfg.get("check_for_nan", True)), "train_logged": log_dir is not None}


def bench_pipelined(task: Task, device: torch.device, iterations: int, seeds: int,
                    check_for_nan: bool | None = None) -> dict[str, Any]:
    """``seeds`` learners as two halves on an env each (``train.py --pipeline``): one untimed iteration, then
    ``iterations`` with the halves in turn and ``iterations`` with each half's update queued beside the other's
    collection (:func:`hexwarp.rl.runner.learn_pipelined`), each timed whole, synchronized on both ends."""
    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.rl.runner import EnvGroupView, HexwarpRunner, learn_pipelined, pipeline_halves

    train_cfg = task.train.rsl_rl_dict()
    if check_for_nan is not None:
        train_cfg["check_for_nan"] = check_for_nan
    per_seed = task.env.num_envs // seeds
    halves = []
    for groups in pipeline_halves(seeds):
        env = HexapodEnv(dataclasses.replace(task.env, num_envs=per_seed * groups), device=str(device),
                         num_groups=groups)
        halves.append(([HexwarpRunner(EnvGroupView(env, g), dict(train_cfg), device=str(device))
                        for g in range(groups)], env))
    learn_pipelined(halves, 1)  # compiles, captures
    rates = {}
    for name, overlap in (("in_turn", False), ("queued_beside", True)):
        synchronize(device)
        start = time.perf_counter()
        learn_pipelined(halves, iterations, overlap=overlap)
        synchronize(device)
        wall = time.perf_counter() - start
        rates[name] = {"env_steps_per_s": iterations * train_cfg["num_steps_per_env"] * per_seed * seeds / wall,
                       "s_per_iteration": wall / iterations}
    del halves
    gc.collect()
    return {"pipeline_iterations": iterations, "pipeline_halves": list(pipeline_halves(seeds)), **{
        f"pipeline_{name}_{key}": value for name, rate in rates.items() for key, value in rate.items()}}


# ------------------------------------------------------------------------- report
def device_name(device: torch.device) -> str:
    return torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"


def format_table(results: list[dict[str, Any]]) -> str:
    """One line per (task, N): rates in env-steps/s (policy steps x envs per second)."""
    head = (f"{'task':<15} {'N':>6} {'ceiling':>11} {'env.step':>11} {'ratio':>6} {'sim.step':>11} "
            f"{'train':>11} {'torch%':>7} {'MiB/env':>8} {'con max/mean':>13} {'nefc max/mean':>14} {'iters':>6} {'syncs':>6}")
    lines = [head, "-" * len(head)]
    for r in results:
        c = r["contacts"]
        train = r.get("train_env_steps_per_s")
        syncs = r["host_syncs_per_env_step"]
        lines.append(
            f"{r['task']:<15} {r['num_envs']:>6} {r['physics_ceiling_env_steps_per_s']:>11,.0f} "
            f"{r['env_step_env_steps_per_s']:>11,.0f} {r['ratio_env_to_ceiling']:>6.2f} "
            f"{r['sim_step_env_steps_per_s']:>11,.0f} {(f'{train:,.0f}' if train else '-'):>11} "
            f"{100 * r['profile_ms']['torch_fraction']:>6.1f}% {r['memory']['bytes_per_env'] / BYTES_PER_MIB:>8.3f} "
            f"{c['contacts_per_world_max']:>5.0f}/{c['contacts_per_world_mean']:<7.1f} "
            f"{c['nefc_per_world_max']:>5.0f}/{c['nefc_per_world_mean']:<8.1f} "
            f"{c['solver_iterations_slowest_world_mean']:>6.1f} "
            f"{'-' if syncs is None else f'{syncs:.1f}':>6}")
    return "\n".join(lines)


def scaling_summary(results: list[dict[str, Any]]) -> dict[str, list[dict[str, float]]]:
    """Per task, env.step and ceiling rates relative to the smallest N: a saturated GPU gives ~1x
    (time per step grows linearly with N), an underused one up to N/N_min."""
    summary: dict[str, list[dict[str, float]]] = {}
    for task in dict.fromkeys(r["task"] for r in results):
        rows = sorted((r for r in results if r["task"] == task), key=lambda r: r["num_envs"])
        base = rows[0]
        summary[task] = [{
            "num_envs": r["num_envs"], "env_count_ratio": r["num_envs"] / base["num_envs"],
            "env_step_rate_ratio": r["env_step_env_steps_per_s"] / base["env_step_env_steps_per_s"],
            "ceiling_rate_ratio": r["physics_ceiling_env_steps_per_s"] / base["physics_ceiling_env_steps_per_s"],
            "env_step_ms": r["profile_ms"]["env_step"]} for r in rows]
    return summary


def format_scaling(summary: dict[str, list[dict[str, float]]]) -> list[str]:
    lines = []
    for task, rows in summary.items():
        if len(rows) > 1:
            parts = [f"N x{r['env_count_ratio']:g}: env.step rate x{r['env_step_rate_ratio']:.2f}, "
                     f"ceiling x{r['ceiling_rate_ratio']:.2f}" for r in rows[1:]]
            lines.append(f"[bench] scaling {task} vs N={rows[0]['num_envs']}: " + "; ".join(parts))
    return lines


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", nargs="+", default=["hexapod_rough"], help=f"one or more of: {', '.join(sorted(TASKS))}")
    p.add_argument("--num_envs", nargs="+", type=positive_int, default=[1024, 4096, 16384])
    p.add_argument("--device", default=None, help="cuda:0, cpu, ... (default: cuda:0 if available)")
    p.add_argument("--steps", type=positive_int, default=100, help="calls per timed block")
    p.add_argument("--repeats", type=positive_int, default=3, help="timed blocks per measurement (the median is kept)")
    p.add_argument("--warmup", type=nonnegative_int, default=5, help="env steps before timing (at least 2)")
    p.add_argument("--train_iterations", type=nonnegative_int, default=5,
                   help="timed PPO iterations after one warm-up (0: skip)")
    p.add_argument("--seeds_together", type=positive_int, default=1, metavar="G",
                   help="train G seeds in one env of G x N robots, as train.py --seeds (rows: num_envs G x N)")
    p.add_argument("--overlap_probe", action="store_true",
                   help="after the training, time one rollout's env steps and one update alone and queued together "
                        "on two streams (needs --train_iterations >= 1)")
    p.add_argument("--pipeline", action="store_true",
                   help="also train the --seeds_together G seeds as two pipelined halves, in turn and queued beside "
                        "each other (train.py --pipeline; needs G >= 2 and --train_iterations >= 1)")
    p.add_argument("--no_nan_check", action="store_true",
                   help="train with rsl_rl's check_for_nan off (it syncs the host four times per step)")
    p.add_argument("--train_log_dir", default=None,
                   help="train with rsl_rl's TensorBoard logging into this folder, as train.py does (default: off)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--env", action="append", default=[], metavar="KEY=VALUE",
                   help="env config override, e.g. --env sim.nconmax=64 (repeatable; JSON values)")
    p.add_argument("--agent", action="append", default=[], metavar="KEY=VALUE",
                   help="PPO setting (a TrainCfg field), e.g. --agent fast_update=false (repeatable)")
    p.add_argument("--out", default=DEFAULT_OUT,
                   help=f"JSON results file, rewritten after every (task, N) (default: {DEFAULT_OUT}; '': none)")
    add_verbose_flag(p)
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Measure as the command line says; a bad argument (one line, exit status 2 from the command line) is
    found before any env is built, an unwritable --out included."""
    args = parse_args(argv)
    if args.pipeline and (args.seeds_together < 2 or args.train_iterations == 0):
        raise CliError(f"--pipeline needs --seeds_together >= 2 and --train_iterations >= 1 (got "
                       f"{args.seeds_together} and {args.train_iterations}): it trains two halves of the seeds")
    if args.overlap_probe and args.train_iterations == 0:
        raise CliError("--overlap_probe needs --train_iterations >= 1 (it times the update of a stored rollout)")
    if args.out:
        check_out_file("--out", args.out, os.path.basename(DEFAULT_OUT))
    device = torch.device(choose_device(args.device))
    if device.type == "cpu":
        torch.set_num_threads(1)  # torch threads would fight Warp's kernels for the cores
    configure_warp(args.verbose)
    overrides = parse_overrides(args.env)
    agent = parse_agent_overrides(args.agent)
    report: dict[str, Any] = {
        "device": device_name(device), "torch_device": str(device), "torch": torch.__version__,
        "warp": wp.config.version, "argv": sys.argv[1:] if argv is None else list(argv),
        "env_overrides": overrides, "agent_overrides": agent, "results": []}
    try:  # every (task, N) resolved up front: a bad one is one line, not a traceback after the others ran
        tasks = {(name, n): resolve_task(name, num_envs=n * args.seeds_together, seed=args.seed, env_overrides=overrides,
                                         agent_overrides=agent) for name in args.task for n in args.num_envs}
    except (KeyError, ValueError) as e:
        raise CliError(error_message(e)) from None
    for name in args.task:
        for n in args.num_envs:
            task = tasks[name, n]
            together = f" ({args.seeds_together} seeds x {n})" if args.seeds_together > 1 else ""
            print(f"[bench] {name} N={n * args.seeds_together}{together} on {report['device']}", flush=True)
            report["results"].append(bench_one(task, device, args.steps, args.repeats, args.warmup,
                                               args.train_iterations, False if args.no_nan_check else None,
                                               args.train_log_dir, seeds_together=args.seeds_together,
                                               probe_overlap=args.overlap_probe, pipeline=args.pipeline))
            if args.out:  # written after every N, so a run cut short keeps what it measured
                write_json(args.out, report)
    report["scaling"] = scaling_summary(report["results"])
    if args.out:
        write_json(args.out, report)
    print(format_table(report["results"]))
    for line in format_scaling(report["scaling"]):
        print(line)
    if args.out:
        print(f"[bench] wrote {args.out}")
    return report


def write_json(path: str, report: dict[str, Any]) -> None:
    """Rewrite a results file (folders made as needed); the bench and the long run call it after each step."""
    with atomic_write(path) as f:  # a crash mid-write keeps the previous step's file whole
        json.dump(report, f, indent=2, default=str)


def cli(argv: list[str] | None = None) -> None:
    """The command line (`hexwarp bench`): a user error is one ``hexwarp bench: error: ...`` line and exit status 2."""
    from hexwarp.cli import run_main

    run_main(lambda: main(argv), prog=PROG)


if __name__ == "__main__":
    cli()
