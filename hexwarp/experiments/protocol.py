"""The paper's experimental protocol as data, and the commands that carry it out.

    python -m hexwarp.experiments.protocol --dry_run                       # the plan: trainings, K, hours
    python -m hexwarp.experiments.protocol                                 # paper scale, run it
    python -m hexwarp.experiments.protocol --max_wall_time 3000            # a time-limited job: repeat it
    python -m hexwarp.experiments.protocol --seeds 2 --iterations 300      # reduced scale
    python -m hexwarp.experiments.protocol --seeds_together 4              # 4 seeds per training process

Training: every trained method (cpg_rl, foot_rl) x reward set (reward1, reward2) x ground (flat,
rough) x seed runs ``python -m hexwarp.train --task T --seed k --run_name seed<k>``, K of them at a
time on one device (K from the device's memory, ``--concurrent`` overrides; one at a time on a CPU),
each a child process with its output in ``<log_root>/protocol/<task>_seed<k>.log``. Then one command
per figure: learning curves for Figs. 4, 6 and 8 (``curves``), the per-terrain success rate for
Fig. 7 (``success-eval``, once on the training map's seed and once on a held-out terrain seed) and
the gait quality for Fig. 8 (``gait-eval``).

``--seeds_together G`` (default 1) trains up to G seeds of a task in one process instead, ``python -m
hexwarp.train --task T --seeds k1 k2 ...`` on one env of G x N robots (one learner per seed; folders
``<stamp>_seed<k>`` as before), which uses a GPU far better than K processes do. A task's unfinished
seeds go together only when they are at the same progress (their newest checkpoint, or none), by seed
(:mod:`hexwarp.experiments.groups`); a G above the scale's seed count just puts all of them in one
process. Each group logs to ``<log_root>/protocol/<task>_seed<k1>-<k2>-....log``, K groups at a time
(K by G x one training's memory), and the dry run prices a group with the bench's rows of G seeds
together (``python -m hexwarp.bench --seeds_together G``).

Run again, the same command skips finished trainings and resumes the others from their newest
checkpoint (``--max_wall_time S`` gives every training a deadline inside S, so each saves and
exits before it); it exits 0 once every training and figure is done, 75 while work is left (run it
again), 1 when a training failed (named with its log; the others go on).

Every command runs the tasks' own physics (1 kHz, the paper's). ``--env KEY=VALUE`` (repeatable)
passes a plain config override to every training and simulating evaluation, e.g.
``--env sim.dt=0.0005 --env sim.substeps=10`` for 2 kHz physics under the same 200 Hz policy; a
scale with overrides logs under a name of its own. ``--agent KEY=VALUE`` (repeatable) sets a PPO
setting (a TrainCfg field) of every training, e.g. ``--agent matmul_precision=tf32`` for TF32 matrix
products on CUDA; settings other than the defaults log under a name of their own too, and the dry run
prices them only with bench rows measured with the same settings (``python -m hexwarp.bench --agent``).

Which runs each figure draws is our reading of the paper (Fig. 4 flat curves, Fig. 6 rough
curves, Fig. 7 success on rough terrain, Fig. 8 the simplified reward2 against reward1); it is
written down once, in :func:`figure_commands`. Each scale logs to its own folder
(``logs/<scale>/``) so that curves never mix runs of two scales.
"""

from __future__ import annotations

import time

_STARTED = time.monotonic()  # --max_wall_time counts from here (python -m), before the imports

import argparse  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import re  # noqa: E402
import shlex  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
from collections.abc import Callable, Sequence  # noqa: E402
from dataclasses import dataclass, field, replace  # noqa: E402
from functools import partial  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import IO  # noqa: E402

from hexwarp.checkpoints import checkpoint_iteration  # noqa: E402
from hexwarp.experiments.curves import DEFAULT_TAGS, TAG_MEAN_EPISODE_LENGTH, TAG_TERRAIN_LEVEL  # noqa: E402
from hexwarp.experiments.groups import SeedGroup, group_trainings  # noqa: E402

TRAINED_METHODS: tuple[str, ...] = ("cpg_rl", "foot_rl")
REWARD_SETS: tuple[str, ...] = ("reward1", "reward2")
GROUNDS: tuple[str, ...] = ("flat", "rough")
EVALUATED_TASKS: tuple[str, ...] = ("hexapod_rough_cpg", "hexapod_flat_cpg")
"""The plain-CPG tasks the figures evaluate beside the trained ones (no training of their own)."""


def task_name(method: str, ground: str, reward: str = "reward1") -> str:
    """Registry name of a (method, ground, reward set), as hexwarp.tasks builds it."""
    from hexwarp.tasks import TASKS

    parts = ["hexapod", ground] + ([] if method == "cpg_rl" else [method]) + ([] if reward == "reward1" else [reward])
    name = "_".join(parts)
    if name not in TASKS:
        raise ValueError(f"no task for method={method!r}, ground={ground!r}, reward={reward!r} (looked for {name!r})")
    return name


def method_label(method: str, reward: str) -> str:
    """Series name in figures: the method, suffixed with the reward set unless it is the default."""
    return method if reward == "reward1" else f"{method}_{reward}"


@dataclass(frozen=True)
class Scale:
    """How much to run. ``PAPER_SCALE`` is the paper's; reduced scales change only the numbers."""

    name: str
    seeds: tuple[int, ...]
    flat_iterations: int
    rough_iterations: int
    num_envs: int | None = None  # None: train.py's default (the task's 4096 on a GPU)
    robots_per_cell: int = 32  # success-eval robots per (terrain, level) per seed (our choice)
    gait_robots: int = 64
    gait_seconds: float = 10.0
    env: tuple[str, ...] = ()  # --env KEY=VALUE pairs of every training and simulating evaluation
    agent: tuple[str, ...] = ()  # --agent KEY=VALUE pairs (PPO settings) of every training

    def iterations(self, ground: str) -> int:
        return self.flat_iterations if ground == "flat" else self.rough_iterations


PAPER_SCALE = Scale("paper", seeds=(1, 2, 3, 4), flat_iterations=1000, rough_iterations=1500)


def trained_tasks() -> list[str]:
    """Every task the protocol trains, grouped by ground and reward set as :func:`training_runs` orders them."""
    return [task_name(m, g, r) for g in GROUNDS for r in REWARD_SETS for m in TRAINED_METHODS]


def _check_overrides(kind: str, pairs: Sequence[str], tasks: Sequence[str]) -> dict:
    """``--env`` or ``--agent`` (``kind``) pairs parsed and resolved with each of ``tasks`` (configs only, no
    simulator), so a bad key or value is a one-line ValueError before the first training starts."""
    from hexwarp.cli import CliError, error_message, parse_agent_overrides
    from hexwarp.envs.config import parse_override_pairs
    from hexwarp.tasks import resolve_task

    if not pairs:
        return {}
    errors = (ValueError, KeyError, TypeError, CliError)
    try:
        overrides = (parse_agent_overrides if kind == "agent" else parse_override_pairs)(list(pairs))
    except errors as error:
        raise ValueError(error_message(error)) from None
    for task in tasks:
        try:
            resolve_task(task, **{f"{kind}_overrides": overrides})
        except errors as error:  # resolve_task's KeyError names the pair already: said once, in front
            text = re.sub(rf"^--{kind} [^:]*: ", "", error_message(error))
            raise ValueError(f"--{kind} {' '.join(pairs)}: task {task}: {text}") from None
    return overrides


def check_env_overrides(pairs: Sequence[str]) -> dict:
    """The parsed ``--env`` pairs, checked against every task the protocol trains or evaluates."""
    return _check_overrides("env", pairs, (*trained_tasks(), *EVALUATED_TASKS))


_NETWORK = "the evaluations build every checkpoint's policy with the task's own network"
FIXED_AGENT_KEYS = {"max_iterations": "the protocol sets it (use --iterations)",
                    "experiment_name": "the protocol finds the runs under the task's name (use --log_root)",
                    "hidden_dims": _NETWORK, "activation": _NETWORK}
"""TrainCfg fields ``--agent`` may not set, and why: a training would stop or log where the protocol does not
look (and so rerun forever), or the figures would fail to load its checkpoints or run them wrongly."""


def check_agent_overrides(pairs: Sequence[str]) -> dict:
    """The parsed ``--agent`` pairs (PPO settings, TrainCfg fields), checked against every task trained (the
    evaluations take none: PPO settings do not change how a trained policy acts)."""
    overrides = _check_overrides("agent", pairs, trained_tasks())
    fixed = sorted(overrides.keys() & FIXED_AGENT_KEYS.keys())
    if fixed:
        raise ValueError(f"--agent {fixed[0]}={json.dumps(overrides[fixed[0]])}: {FIXED_AGENT_KEYS[fixed[0]]}")
    return overrides


def agent_settings(overrides: dict) -> dict:
    """The PPO overrides that differ from TrainCfg's defaults (compared as JSON), so that an explicit default
    (``fast_update=true``) is the plain setup, for rate matching and scale names alike. A key TrainCfg lacks
    (a bench of another version) is kept: it matches no plan."""
    from hexwarp.envs.config import to_dict
    from hexwarp.tasks import TrainCfg

    defaults = json.loads(json.dumps(to_dict(TrainCfg())))
    given = json.loads(json.dumps(overrides))
    return {key: value for key, value in given.items() if key not in defaults or defaults[key] != value}


def _digest(values: dict) -> str:
    return hashlib.sha1(json.dumps(values, sort_keys=True).encode()).hexdigest()[:8]


def scale_suffix(env: Sequence[str] = (), agent: Sequence[str] = ()) -> str:
    """A scale-name suffix that tells runs with other config (``_env<hash>``) or PPO settings (``_agent<hash>``)
    apart: '' without either, and an ``--agent`` of default values only adds nothing (the same training).
    Checks the pairs, so a bad one fails here, early."""
    parts = (("env", check_env_overrides(env)), ("agent", agent_settings(check_agent_overrides(agent))))
    return "".join(f"_{kind}{_digest(values)}" for kind, values in parts if values)


def _flag_pairs(flag: str, pairs: Sequence[str]) -> list[str]:
    """``[flag, pair]`` for every pair: how ``--env`` / ``--agent`` pairs are passed on to a command."""
    return [arg for pair in pairs for arg in (flag, pair)]


def override_notes(scale: Scale) -> list[str]:
    """The scale's ``--env`` and ``--agent`` pairs in words, for headers and figure notes."""
    return [f"{kind} {' '.join(pairs)}" for kind, pairs in (("env", scale.env), ("agent", scale.agent)) if pairs]


def make_scale(seeds: int | None = None, iterations: int | None = None, *, num_envs: int | None = None,
               robots_per_cell: int | None = None, env: Sequence[str] = (), agent: Sequence[str] = ()) -> Scale:
    """The paper's scale, or a reduced one: ``seeds`` seeds (1..seeds), ``iterations`` for both grounds.

    ``env`` (``KEY=VALUE`` pairs) overrides the config of every training and evaluation, ``agent`` the PPO
    settings of every training; such a scale gets a name of its own, so its logs and figures never mix
    with the plain one's and its trainings never resume from the plain one's checkpoints.
    """
    scale = PAPER_SCALE
    env, agent = tuple(env), tuple(agent)
    suffix = scale_suffix(env, agent)  # fails early on a bad pair
    if seeds is None and iterations is None and num_envs is None and robots_per_cell is None:
        return replace(scale, name=scale.name + suffix, env=env, agent=agent) if env or agent else scale
    if seeds is not None and seeds < 1:
        raise ValueError(f"seeds must be >= 1, got {seeds}")
    if iterations is not None and iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    for key, value in (("num_envs", num_envs), ("robots_per_cell", robots_per_cell)):
        if value is not None and value < 1:  # else a traceback from the first task's config, or an empty eval
            raise ValueError(f"{key} must be >= 1, got {value}")
    seed_list = scale.seeds if seeds is None else tuple(range(1, seeds + 1))
    flat = scale.flat_iterations if iterations is None else iterations
    rough = scale.rough_iterations if iterations is None else iterations
    name = f"s{len(seed_list)}_flat{flat}_rough{rough}" + (f"_n{num_envs}" if num_envs else "")
    if (seed_list, flat, rough, num_envs) == (scale.seeds, scale.flat_iterations, scale.rough_iterations, None):
        name = scale.name  # only robots_per_cell differs: still the paper's training runs
    return Scale(name + suffix, seed_list, flat, rough, num_envs,
                 scale.robots_per_cell if robots_per_cell is None else robots_per_cell,
                 scale.gait_robots, scale.gait_seconds, env, agent)


@dataclass(frozen=True)
class TrainingRun:
    """One training: a (method, reward set, ground, seed) at a number of iterations."""

    method: str
    reward: str
    ground: str
    seed: int
    iterations: int
    env: tuple[str, ...] = ()  # train.py --env KEY=VALUE pairs
    agent: tuple[str, ...] = ()  # train.py --agent KEY=VALUE pairs

    @property
    def task(self) -> str:
        return task_name(self.method, self.ground, self.reward)

    @property
    def run_name(self) -> str:
        return f"seed{self.seed}"

    def argv(self, python: str, log_root: str, num_envs: int | None, device: str | None) -> list[str]:
        cmd = [python, "-m", "hexwarp.train", "--task", self.task, "--seed", str(self.seed),
               "--run_name", self.run_name, "--max_iterations", str(self.iterations), "--log_root", log_root,
               "--headless"]
        if num_envs is not None:
            cmd += ["--num_envs", str(num_envs)]
        if device is not None:
            cmd += ["--device", device]
        return cmd + _flag_pairs("--env", self.env) + _flag_pairs("--agent", self.agent)


@dataclass(frozen=True)
class Step:
    """One command of the protocol, with what it is for."""

    kind: str  # "train" or "figure"
    label: str
    argv: tuple[str, ...]
    run: TrainingRun | None = None  # the training (of a group: its first seed)
    group: SeedGroup | None = None  # with --seeds_together G > 1: the seeds this one command trains


@dataclass(frozen=True)
class Protocol:
    scale: Scale
    log_root: str
    out_dir: str
    training: tuple[TrainingRun, ...]
    figures: tuple[Step, ...]
    python: str = field(default=sys.executable)
    device: str | None = None
    seeds_together: int = 1  # G: seeds per training process (train.py --seeds)

    def steps(self) -> list[Step]:
        """Every command. One seed per process: each training's fresh command. With G > 1: one command per
        group of the unfinished seeds as they stand in the run folders now, resumes included."""
        if self.seeds_together > 1:
            train = [Step("train", f"train {g.task} {g.label}", tuple(g.command(
                self.python, self.log_root, self.scale.num_envs, self.device)), g.runs[0], g)
                     for g in self.groups()]
        else:
            train = [Step("train", f"train {r.task} seed{r.seed}", tuple(r.argv(
                self.python, self.log_root, self.scale.num_envs, self.device)), r) for r in self.training]
        return train + list(self.figures)

    def groups(self) -> list[SeedGroup]:
        """The unfinished trainings in groups of up to ``seeds_together`` seeds of one progress."""
        pending = [run for run in self.training if not has_finished_run(self.log_root, run)]
        return group_trainings(pending, self.log_root, self.seeds_together)


def training_runs(scale: Scale, methods: Sequence[str] = TRAINED_METHODS, rewards: Sequence[str] = REWARD_SETS,
                  grounds: Sequence[str] = GROUNDS) -> list[TrainingRun]:
    """The cross product methods x reward sets x grounds x seeds, grouped by task."""
    return [TrainingRun(method, reward, ground, seed, scale.iterations(ground), scale.env, scale.agent)
            for ground in grounds for reward in rewards for method in methods for seed in scale.seeds]


def _run_glob(log_root: str, task: str) -> str:
    return f"{log_root}/{task}/*_seed*"


HELD_OUT_TERRAIN_SEED = 7
"""The map seed of the held-out success evaluation: every training builds its map with terrain.seed 0.
A seed redraws the random-uniform blocks only; waves and slopes depend on their level alone."""


def figure_commands(scale: Scale, runs: Sequence[TrainingRun], *, python: str, log_root: str, out_dir: str,
                    device: str | None) -> list[Step]:
    """One command per figure whose runs are all in ``runs`` (a figure missing a series is skipped)."""
    have = {(r.method, r.reward, r.ground) for r in runs}
    cli = [python, "-m", "hexwarp.experiments"]
    dev = ["--device", device] if device else []
    note = "; ".join([f"scale {scale.name}: seeds {','.join(map(str, scale.seeds))}", *override_notes(scale)])
    env = _flag_pairs("--env", scale.env)  # no --agent: the settings it may set do not change how a policy acts
    steps: list[Step] = []

    def curves(label: str, ground: str, series: Sequence[tuple[str, str]], tags: Sequence[str], title: str) -> None:
        if not all((m, r, ground) in have for m, r in series):
            return
        specs = [f"{method_label(m, r)}={_run_glob(log_root, task_name(m, ground, r))}" for m, r in series]
        iters = scale.iterations(ground)
        steps.append(Step("figure", label, tuple(cli + ["curves", "--runs", *specs, "--tags", *tags,
                                                        "--out", f"{out_dir}/{label}", "--title", title,
                                                        "--note", f"{note}; {iters} iterations"])))

    both = [("cpg_rl", "reward1"), ("foot_rl", "reward1")]
    curves("fig4_flat_curves", "flat", both, DEFAULT_TAGS, "Fig. 4: training on flat ground (reward1)")
    curves("fig6_rough_curves", "rough", both, (*DEFAULT_TAGS, TAG_TERRAIN_LEVEL, TAG_MEAN_EPISODE_LENGTH),
           "Fig. 6: training on the rough-terrain curriculum (reward1)")
    all_rewards = [(m, r) for r in REWARD_SETS for m in TRAINED_METHODS]
    for ground in GROUNDS:
        curves(f"fig8_{ground}_reward_curves", ground, all_rewards, DEFAULT_TAGS,
               f"Fig. 8: reward1 vs the simplified reward2, {ground} ground")

    if all((m, "reward1", "rough") in have for m in TRAINED_METHODS):
        specs = ["cpg=hexapod_rough_cpg"] * len(scale.seeds)  # as many plain-CPG episodes as per trained method
        for method in TRAINED_METHODS:
            task = task_name(method, "rough")
            specs += [f"{method}={task}:*_seed{seed}:-1" for seed in scale.seeds]
        for label, terrain, where in (("fig7_success", [], ""),
                                      ("fig7_success_heldout", ["--env", f"terrain.seed={HELD_OUT_TERRAIN_SEED}"],
                                       f"; held-out terrain seed {HELD_OUT_TERRAIN_SEED}")):
            steps.append(Step("figure", label, tuple(
                cli + ["success-eval", "--methods", *specs, "--robots_per_cell", str(scale.robots_per_cell),
                       "--out", f"{out_dir}/{label}", "--log_root", log_root,
                       "--note", f"{note}; last checkpoint of every seed{where}", *dev, *env, *terrain])))

    gait_series = [(m, r) for r in REWARD_SETS for m in TRAINED_METHODS if (m, r, "flat") in have]
    if gait_series:
        seed = scale.seeds[0]
        specs = ["cpg=hexapod_flat_cpg"] + [f"{method_label(m, r)}={task_name(m, 'flat', r)}:*_seed{seed}:-1"
                                            for m, r in gait_series]
        steps.append(Step("figure", "fig8_gait", tuple(
            cli + ["gait-eval", "--methods", *specs, "--num_envs", str(scale.gait_robots),
                   "--seconds", f"{scale.gait_seconds:g}", "--out", f"{out_dir}/fig8_gait", "--log_root", log_root,
                   "--note", f"{note}; policies of seed {seed}", *dev, *env])))
    return steps


def build_protocol(scale: Scale = PAPER_SCALE, *, methods: Sequence[str] = TRAINED_METHODS,
                   rewards: Sequence[str] = REWARD_SETS, grounds: Sequence[str] = GROUNDS,
                   log_root: str | None = None, out_dir: str | None = None, python: str = sys.executable,
                   device: str | None = None, seeds_together: int = 1) -> Protocol:
    """The training runs and figure commands of a scale (optionally a subset of methods/rewards/grounds),
    its trainings up to ``seeds_together`` seeds per process: more than the scale's seeds is clamped to them
    (all of a task's seeds in one process; one seed is the plain one-seed command)."""
    if seeds_together < 1:
        raise ValueError(f"--seeds_together must be >= 1 (1: one seed per training process), got {seeds_together}")
    seeds_together = min(seeds_together, len(scale.seeds))
    for name, chosen, valid in (("methods", methods, TRAINED_METHODS), ("rewards", rewards, REWARD_SETS),
                                ("grounds", grounds, GROUNDS)):
        unknown = [c for c in chosen if c not in valid]
        if unknown or not chosen:
            raise ValueError(f"{name} must be a non-empty subset of {valid}, got {list(chosen)}")
    log_root = log_root or f"logs/{scale.name}"
    out_dir = out_dir or f"figures/{scale.name}"
    runs = training_runs(scale, methods, rewards, grounds)
    figures = figure_commands(scale, runs, python=python, log_root=log_root, out_dir=out_dir, device=device)
    return Protocol(scale, log_root, out_dir, tuple(runs), tuple(figures), python, device, seeds_together)


def has_finished_run(log_root: str, run: TrainingRun) -> bool:
    """A run folder ``*_seed<k>`` of the task holding the final ``model_<iterations - 1>.pt``.

    rsl_rl saves ``model_<it>.pt`` after the last iteration with it = iterations - 1 on a fresh run.
    """
    task_dir = Path(log_root) / run.task
    return any((d / f"model_{run.iterations - 1}.pt").is_file() for d in task_dir.glob(f"*_{run.run_name}"))


def newest_checkpoint(log_root: str, run: TrainingRun) -> tuple[Path, int] | None:
    """(run folder, iteration) of the newest ``model_<it>[_interrupted].pt`` over the run's ``*_seed<k>`` folders."""
    newest: tuple[Path, int] | None = None
    for folder in sorted((Path(log_root) / run.task).glob(f"*_{run.run_name}")):
        for model in folder.glob("model_*.pt"):
            iteration = checkpoint_iteration(model)
            if newest is None or iteration > newest[1]:
                newest = (folder, iteration)
    return newest


def resume_argv(argv: Sequence[str], log_root: str, run: TrainingRun) -> list[str] | None:
    """The training command that continues an interrupted run from its newest checkpoint, or None
    when there is none to continue from (or the run is already finished).

    ``model_<it>.pt`` holds iterations 0..it, so ``iterations - 1 - it`` are left; train.py logs the
    continuation in a new folder, which ``curves`` joins to the run.
    """
    found = newest_checkpoint(log_root, run)
    if found is None or found[1] >= run.iterations - 1:
        return None
    folder, iteration = found
    cmd = list(argv)
    cmd[cmd.index("--max_iterations") + 1] = str(run.iterations - 1 - iteration)
    return cmd + ["--resume", "--load_run", folder.name, "--checkpoint", "-1"]


def format_command(argv: Sequence[str]) -> str:
    return shlex.join(argv)


# ------------------------------------------------------------------------- measured rates and memory
DEFAULT_RATES = Path(__file__).resolve().parents[2] / "docs" / "perf"
"""Where the checkout keeps ``python -m hexwarp.bench`` results (one JSON per measurement, the card in it)."""
DEFAULT_CARD = "H100"
"""The card whose rates a plan uses when this machine has no GPU (the card the targets are stated for)."""
PROCESS_OVERHEAD_BYTES = 1 << 30
"""Device memory of one training beyond what the bench measures per env: the CUDA context, torch's and
Warp's kernels and allocator slack (the bench's probe starts after them). Our allowance, not measured."""
UNMEASURED_BYTES_PER_ENV = 2 << 20
"""Device memory per env of a task the bench has not measured: 2 MiB, over twice the largest measured
figure at 4096 envs (0.93 MiB, hexapod_rough) and close to the 1024-env one (2.4 MiB, fixed costs)."""
MEMORY_FRACTION = 0.9
"""Share of the device's free memory that the K trainings may plan to use."""
PROTOCOL_RESERVE_S = 2.0
"""Seconds of ``--max_wall_time`` kept for the protocol itself after its last training has exited."""
DEFAULT_MIN_CHILD_TIME_S = 120.0
"""A training is not started with less time left: a start on a GPU (imports, env build, kernel load)
takes tens of seconds and train.py keeps 10 s of its limit for its exit."""
EXIT_UNFINISHED = 75
"""Exit status while trainings or figures are left for a rerun (EX_TEMPFAIL: try again)."""

_DATE = re.compile(r"(\d{4}-\d{2}-\d{2})")


@dataclass(frozen=True)
class Measurement:
    """One (task, N) row of a bench JSON: its end-to-end PPO rate and device memory, and the PPO settings
    (the file's ``agent_overrides``) it ran with: a rate holds for those only. A row of ``bench
    --seeds_together G`` trained G seeds in one process: ``seeds`` G, ``num_envs`` the wide env's G x N
    robots and ``train_rate`` the G seeds' aggregate; it prices a group of G seeds only, never one seed."""

    task: str
    num_envs: int
    card: str
    source: str  # the file's name
    date: str  # YYYY-MM-DD from the file's name ('' if it has none)
    sim_cfg: dict
    train_rate: float | None  # policy steps x envs per second (bench's train_env_steps_per_s)
    device_bytes_per_env: float | None
    agent: dict = field(default_factory=dict)  # the bench's --agent overrides ({}: TrainCfg's defaults)
    seeds: int = 1  # the row's "train_seeds" (absent: one seed)


def load_measurements(paths: Sequence[str | Path]) -> list[Measurement]:
    """Every bench row in ``paths`` (JSON files, or folders of ``bench*.json``); a missing path is an error."""
    files: list[Path] = []
    for path in map(Path, paths):
        if path.is_dir():
            files += sorted(path.glob("bench*.json"))
        elif path.is_file():
            files.append(path)
        else:
            raise ValueError(f"--rates {path}: no such file or folder")
    found = []
    for file in files:
        try:
            data = json.loads(file.read_text())
        except (OSError, json.JSONDecodeError) as error:
            raise ValueError(f"--rates {file}: not a bench JSON ({error})") from None
        if not isinstance(data, dict) or not isinstance(data.get("results"), list):
            raise ValueError(f"--rates {file}: not a bench JSON (no 'results' list)")
        date = _DATE.search(file.name)
        for row in data["results"]:
            memory = row.get("memory") or {}
            found.append(Measurement(
                task=str(row["task"]), num_envs=int(row["num_envs"]), card=str(data.get("device", "?")),
                source=file.name, date=date.group(1) if date else "", sim_cfg=dict(row.get("sim_cfg") or {}),
                train_rate=row.get("train_env_steps_per_s"), device_bytes_per_env=memory.get("device_bytes_per_env"),
                agent=dict(data.get("agent_overrides") or {}), seeds=int(row.get("train_seeds") or 1)))
    return found


def _same_physics(measured: dict, sim_cfg: dict) -> bool:
    """Every sim setting that both the bench row and this config record is equal (as JSON: tuples are
    lists there); a row without its sim config matches nothing. A setting ``physics_settings`` leaves out
    of a group (marked None) is left out of the row's group too."""
    ours = json.loads(json.dumps(sim_cfg))

    def without_unset(row_value, our_value):
        if isinstance(row_value, dict) and isinstance(our_value, dict):
            return {k: v for k, v in row_value.items() if our_value.get(k, ...) is not None}, \
                {k: v for k, v in our_value.items() if v is not None}
        return row_value, our_value

    return bool(measured) and all(a == b for a, b in (without_unset(v, ours[k]) for k, v in measured.items()
                                                      if k in ours))


def physics_settings(env_cfg) -> dict:
    """The sim settings that can change a task's speed, for matching bench rows: on a plane the heightfield
    contact mode means nothing (MuJoCo collides the plane itself), so a flat task's rows match whatever mode
    they recorded."""
    from hexwarp.envs.config import to_dict

    sim = to_dict(env_cfg.sim)
    if env_cfg.terrain is None:
        sim["contact"]["heightfield_contacts"] = None
    return sim


def find_rate(measurements: Sequence[Measurement], task: str, num_envs: int, sim_cfg: dict,
              card: str, agent: dict | None = None, seeds: int = 1) -> Measurement | None:
    """The rate of (task, N) with this sim config and these PPO overrides (``agent``; None: the defaults)
    on a card whose name contains ``card``: from the newest file (by the date in its name), and of its
    rows the fastest (an older, slower row of the same config is a measurement before a fix). None when
    nothing matches: the plan says so. PPO settings match by :func:`agent_settings`: a tf32 row does not
    price a default training, nor a ``fast_update=false`` one. ``seeds`` > 1: a group's aggregate rate, from
    rows of that many seeds in one process with N = all their envs (a one-seed row never prices a group,
    nor a group row one seed)."""
    ours = agent_settings(agent or {})
    rows = [m for m in measurements if m.task == task and m.num_envs == num_envs and m.train_rate
            and m.seeds == seeds and card.lower() in m.card.lower() and _same_physics(m.sim_cfg, sim_cfg)
            and agent_settings(m.agent) == ours]
    return max(rows, key=lambda m: (m.date, m.train_rate), default=None)


def training_bytes(measurements: Sequence[Measurement], task: str, num_envs: int, sim_cfg: dict) -> tuple[int, str]:
    """(planned device bytes of one training, where the figure comes from): the largest measured bytes
    per env of (task, N) on any card, else the unmeasured rule, plus the per-process allowance. PPO settings
    are not told apart: most leave memory alone, and num_steps_per_env and the network sizes change only the
    rollout storage and the networks, beside the simulator's state. One-seed rows only: a group of G seeds
    is planned as G of these (:func:`process_bytes`)."""
    rows = [m for m in measurements if m.task == task and m.num_envs == num_envs and m.device_bytes_per_env
            and m.seeds == 1 and _same_physics(m.sim_cfg, sim_cfg)]
    if rows:
        worst = max(rows, key=lambda m: m.device_bytes_per_env)
        return int(worst.device_bytes_per_env * num_envs) + PROCESS_OVERHEAD_BYTES, worst.source
    return UNMEASURED_BYTES_PER_ENV * num_envs + PROCESS_OVERHEAD_BYTES, "not measured: 2 MiB/env"


@dataclass(frozen=True)
class DeviceInfo:
    name: str
    free_bytes: int
    total_bytes: int


def probe_device(device: str | None, python: str = sys.executable) -> DeviceInfo | None:
    """The GPU that the trainings will use (None: a CPU), asked in a child process so that this one never
    holds a CUDA context of its own next to the trainings'."""
    if device is not None and not device.startswith("cuda"):
        return None
    index = int(device.split(":")[1]) if device and ":" in device else 0
    code = ("import torch\nif torch.cuda.is_available():\n"
            f"    f, t = torch.cuda.mem_get_info({index}); print(f, t, torch.cuda.get_device_name({index}))")
    try:
        out = subprocess.run([python, "-c", code], capture_output=True, text=True, timeout=120, check=False).stdout
    except (OSError, subprocess.TimeoutExpired):
        return None
    parts = out.split(maxsplit=2)
    if len(parts) < 3:
        return None
    return DeviceInfo(parts[2].strip(), int(parts[0]), int(parts[1]))


def choose_concurrency(per_training_bytes: Sequence[int], info: DeviceInfo | None, pending: int,
                       cpus: int | None = None, unit: str = "training") -> tuple[int, str]:
    """(K, why): as many trainings (processes: ``unit``) as fit in MEMORY_FRACTION of the device's free
    memory (sized by the largest), at most one per CPU core (each drives its own launches) and no more than
    are pending."""
    if info is None:
        return 1, "a CPU: one training at a time"
    cpus = cpus or os.cpu_count() or 1
    largest = max(per_training_bytes, default=PROCESS_OVERHEAD_BYTES)
    by_memory = int(MEMORY_FRACTION * info.free_bytes // largest)
    k = max(1, min(by_memory, cpus, max(pending, 1)))
    return k, (f"{info.name}: {info.free_bytes / 2**30:.1f} GiB free / {largest / 2**30:.2f} GiB per {unit} "
               f"-> {by_memory} by memory, {cpus} CPU cores, {pending} to run")


# ------------------------------------------------------------------------- the plan
@dataclass(frozen=True)
class PlanRow:
    """One training of the plan: what is left of it and what it should cost at the measured rate. With
    seeds together, ``rate`` is its group's aggregate rate, so ``hours`` is the row's share of the group's
    wall time and the rows of a group add up to it."""

    run: TrainingRun
    num_envs: int  # its own robots (a group's env holds len(group) x num_envs)
    steps_per_iteration: int  # policy steps per env per iteration
    iterations_left: int  # 0: finished; fewer than run.iterations: resumes from a checkpoint
    bytes: int
    bytes_source: str
    rate: Measurement | None
    group: tuple[int, ...] = ()  # with --seeds_together G > 1: the seeds of its process (): one seed / finished

    @property
    def policy_steps(self) -> int:
        return self.iterations_left * self.steps_per_iteration * self.num_envs

    @property
    def hours(self) -> float | None:
        return None if self.rate is None else self.policy_steps / self.rate.train_rate / 3600.0

    @property
    def group_label(self) -> str:
        return "seed" + "-".join(map(str, self.group))


def iterations_left(log_root: str, run: TrainingRun) -> int:
    if has_finished_run(log_root, run):
        return 0
    found = newest_checkpoint(log_root, run)
    return run.iterations if found is None else max(run.iterations - 1 - found[1], 0)


def plan_rows(protocol: Protocol, measurements: Sequence[Measurement], card: str) -> list[PlanRow]:
    """Each training's envs, iterations left (from its run folders) and measured rate on ``card``; with
    seeds together, its group and the group's aggregate rate (a finished seed has neither)."""
    from hexwarp.tasks import resolve_task

    overrides = check_env_overrides(protocol.scale.env)
    agent = check_agent_overrides(protocol.scale.agent)
    num_envs = protocol.scale.num_envs
    if num_envs is None and protocol.device == "cpu":
        from hexwarp.train import CPU_DEFAULT_NUM_ENVS  # what train.py uses on a CPU

        num_envs = CPU_DEFAULT_NUM_ENVS
    together = protocol.seeds_together > 1
    group_of = {(g.task, run.seed): g for g in protocol.groups() for run in g.runs} if together else {}
    rows = []
    for run in protocol.training:
        task = resolve_task(run.task, num_envs=num_envs, env_overrides=overrides, agent_overrides=agent)
        sim = physics_settings(task.env)
        n = task.env.num_envs
        size, size_source = training_bytes(measurements, run.task, n, sim)
        group = group_of.get((run.task, run.seed))
        if not together:
            left, rate = iterations_left(protocol.log_root, run), find_rate(measurements, run.task, n, sim, card, agent)
        elif group is None:  # finished: in no group
            left, rate = 0, None
        else:
            g = len(group.runs)
            left, rate = group.iterations_left, find_rate(measurements, run.task, g * n, sim, card, agent, seeds=g)
        rows.append(PlanRow(run, n, task.train.num_steps_per_env, left, size, size_source, rate,
                            group.seeds if group else ()))
    return rows


def process_bytes(rows: Sequence[PlanRow]) -> list[int]:
    """Planned device bytes of each training process still to run: one training's, or a group's, its seeds'
    sum (G x one training's: each seed's robots, rollout storage and networks; the per-process allowance
    counted G times errs on the safe side)."""
    per_process: dict[tuple, int] = {}
    for row in rows:
        if row.iterations_left:
            key = (row.run.task, row.group or (row.run.seed,))
            per_process[key] = per_process.get(key, 0) + row.bytes
    return list(per_process.values())


def concurrent_hours(rows: Sequence[PlanRow], measurements: Sequence[Measurement], k: int,
                     card: str) -> float | None:
    """Wall hours of ``rows`` run K at a time, if K processes share the GPU like one process of K times the
    envs (one training of K x N envs; a group of G seeds of K x N envs each): sum of policy steps /
    that rate with the row's physics and PPO settings. None unless that rate is measured for every row."""
    if k <= 1:
        return None
    total = 0.0
    for row in rows:
        if not row.iterations_left:
            continue
        rate = row.rate
        wide = find_rate(measurements, row.run.task, k * rate.num_envs, rate.sim_cfg, card, rate.agent,
                         seeds=rate.seeds) if rate and rate.sim_cfg else None
        if wide is None:
            return None
        total += row.policy_steps / wide.train_rate / 3600.0
    return total


def _bench_hint(missing: Sequence[PlanRow]) -> str:
    """The bench command(s) that measure the rates ``missing`` lacks: one per group size (``--seeds_together``
    for groups; its --num_envs per seed, as train.py's)."""
    by_size: dict[int, list[PlanRow]] = {}
    for row in missing:
        by_size.setdefault(len(row.group) or 1, []).append(row)
    run = missing[0].run  # every training of a plan has the scale's overrides
    commands = []
    for size, group_rows in sorted(by_size.items(), reverse=True):
        commands.append(format_command(
            ["python", "-m", "hexwarp.bench", "--task", *sorted({r.run.task for r in group_rows}), "--num_envs",
             *sorted({str(r.num_envs) for r in group_rows}, key=int),
             *(["--seeds_together", str(size)] if size > 1 else []),
             *_flag_pairs("--env", run.env), *_flag_pairs("--agent", run.agent)]))
    return "; ".join(commands)


def format_plan(rows: Sequence[PlanRow], k: int, k_reason: str, card: str, rates: Sequence[str],
                measurements: Sequence[Measurement], seeds_together: int = 1) -> str:
    """The plan as a table of ``# `` lines (the dry run stays a runnable shell script)."""
    together = seeds_together > 1
    head = (f"{'training':<36} {'iters':>6} {'left':>6} {'envs':>6} {'policy-steps':>14} {'steps/s':>9} "
            f"{'hours':>7}  rate measured in")
    if together:
        pending = sum(1 for r in rows if r.iterations_left)
        lines = [f"plan: {len(rows)} trainings, {pending} to run in {len(process_bytes(rows))} processes of up to "
                 f"{seeds_together} seeds each (--seeds_together {seeds_together}), K = {k} at a time "
                 f"({k_reason})",
                 f"rates: python -m hexwarp.bench end-to-end PPO rows of {', '.join(rates)} on a card named "
                 f"'{card}' (same task, sim config and PPO settings, as many seeds together and all their envs)",
                 "steps/s: the aggregate rate of the training's group (its seeds in one process); hours: the "
                 "training's share of its group's time"]
    else:
        lines = [f"plan: {len(rows)} trainings, K = {k} at a time ({k_reason})",
                 f"rates: python -m hexwarp.bench end-to-end PPO rows of {', '.join(rates)} on a card named "
                 f"'{card}' (same task, envs, sim config and PPO settings)"]
    lines += [head, "-" * len(head)]
    for r in rows:
        where = f"{r.rate.source} ({r.rate.card})" if r.rate else "no measured rate for this task, envs and settings"
        if together:
            where = ("finished" if not r.iterations_left else
                     f"group {r.group_label}: {where}" if r.rate else
                     f"no measured rate for {len(r.group)} seeds together of this task, envs and settings"
                     if len(r.group) > 1 else where)
        lines.append(f"{r.run.task + ' seed' + str(r.run.seed):<36} {r.run.iterations:>6} {r.iterations_left:>6} "
                     f"{r.num_envs:>6} {r.policy_steps:>14,} "
                     f"{(f'{r.rate.train_rate:,.0f}' if r.rate else '-'):>9} "
                     f"{(f'{r.hours:.3f}' if r.hours is not None else '-'):>7}  {where}")
    measured = [r for r in rows if r.hours is not None]
    missing = [r for r in rows if r.hours is None and r.iterations_left]
    total = sum(r.hours for r in measured)
    if together:
        lines.append(f"total: {total:.2f} h of wall time for the {len(measured)} trainings with a measured rate, "
                     f"{len(process_bytes(measured))} processes run one after the other, each its seeds' policy "
                     f"steps at its aggregate rate (PPO iterations only: each start adds its build and kernel load)")
    else:
        lines.append(f"total: {total:.2f} GPU-hours for the {len(measured)} trainings with a measured rate, run one "
                     f"after the other (PPO iterations only: each start adds its build and kernel load)")
    if missing:
        lines.append(f"not in the total: {len(missing)} trainings without a measured rate; measure them with "
                     f"{_bench_hint(missing)}")
    wide = concurrent_hours(rows, measurements, k, card) if not missing else None
    if k > 1 and together:
        lines.append(f"K = {k} at a time: {wide:.2f} h of wall time if they share the GPU like one process of its "
                     f"seeds on K x N envs each (its measured rate; optimistic: two hexapod_rough trainings at "
                     f"once ran at 1.02 x one alone on an H200, docs/performance.md)" if wide is not None else
                     f"K = {k} at a time: no rate measured for a group's seeds on K x N envs each, so no gain "
                     f"over one at a time assumed")
    elif k > 1:
        lines.append(f"K = {k} at a time: {wide:.2f} h of wall time if they share the GPU like one training of "
                     f"K x N envs (its measured rate; optimistic: two hexapod_rough trainings at "
                     f"once ran at 1.02 x one alone on an H200, docs/performance.md)" if wide is not None else
                     f"K = {k} at a time: no rate measured at K x N envs, so no gain over one at a time assumed")
    return "\n".join(f"# {line}" for line in lines)


# ------------------------------------------------------------------------- running the trainings
@dataclass(frozen=True)
class _Job:
    """One child process to start: the trainings it runs (one, or a group's seeds), its name and log, and
    its command (built when it starts, so that it resumes from the checkpoints there are then)."""

    runs: tuple[TrainingRun, ...]
    label: str
    log_path: Path
    command: Callable[[], list[str]]


@dataclass
class _Child:
    runs: tuple[TrainingRun, ...]
    label: str
    log_path: Path
    proc: subprocess.Popen
    log_file: IO[str]


@dataclass
class TrainingReport:
    """How each training ended in this call (labels), for the exit status and the summary."""

    finished: list[str] = field(default_factory=list)  # already finished or finished now
    stopped: list[str] = field(default_factory=list)  # stopped by its deadline or a signal, checkpoint saved
    not_started: list[str] = field(default_factory=list)  # too little time left
    failed: list[str] = field(default_factory=list)  # "label (exit status N; log PATH)"
    max_running: int = 0  # most children seen alive at once (counted at each start)

    @property
    def done(self) -> bool:
        return not (self.stopped or self.not_started or self.failed)


def training_log(log_root: str, run: TrainingRun) -> Path:
    return Path(log_root) / "protocol" / f"{run.task}_{run.run_name}.log"


def group_log(log_root: str, group: SeedGroup) -> Path:
    """The one log of a group's process: ``protocol/<task>_seed1-2-3-4.log``."""
    return Path(log_root) / "protocol" / f"{group.task}_{group.label}.log"


def _seed_label(run: TrainingRun) -> str:
    return f"{run.task} seed{run.seed}"


def _training_jobs(protocol: Protocol, pending: Sequence[TrainingRun]) -> list[_Job]:
    """A process per unfinished training, or with ``seeds_together`` > 1 one per group of seeds."""
    python, log_root, num_envs, device = protocol.python, protocol.log_root, protocol.scale.num_envs, protocol.device
    if protocol.seeds_together > 1:
        return [_Job(g.runs, f"{g.task} {g.label}", group_log(log_root, g),
                     partial(g.command, python, log_root, num_envs, device))
                for g in group_trainings(pending, log_root, protocol.seeds_together)]

    def command(run: TrainingRun) -> list[str]:
        base = run.argv(python, log_root, num_envs, device)
        return resume_argv(base, log_root, run) or base

    return [_Job((run,), _seed_label(run), training_log(log_root, run), partial(command, run)) for run in pending]


def run_trainings(protocol: Protocol, concurrent: int, *, deadline: float | None = None,
                  min_child_time: float = DEFAULT_MIN_CHILD_TIME_S, poll_s: float = 0.2) -> TrainingReport:
    """Run the unfinished trainings, ``concurrent`` processes at a time, each a child process of train.py
    (of one training, or with ``protocol.seeds_together`` > 1 of a group of seeds; the report still names
    every seed).

    A finished training is skipped, an unfinished one resumes from its newest checkpoint. With a
    ``deadline`` (time.monotonic()), each child gets ``--max_wall_time`` up to it less the protocol's
    reserve, so it saves and exits before it; none starts with less than ``min_child_time`` left.
    A SIGTERM / Ctrl-C of the protocol is passed on once to every child (each saves after its iteration
    in flight); the children run in sessions of their own so a terminal's Ctrl-C reaches them only so.
    """
    report = TrainingReport()
    pending: list[TrainingRun] = []
    for run in protocol.training:
        if has_finished_run(protocol.log_root, run):
            report.finished.append(_seed_label(run))
            print(f"skip {_seed_label(run)}: finished", flush=True)
        else:
            pending.append(run)
    jobs = _training_jobs(protocol, pending)
    running: list[_Child] = []
    stopping: list[int] = []

    def forward(signum: int, frame: object) -> None:
        stopping.append(signum)
        for child in running:
            if child.proc.poll() is None:
                child.proc.send_signal(signal.SIGTERM)

    in_main = threading.current_thread() is threading.main_thread()
    previous = {s: signal.signal(s, forward) for s in (signal.SIGTERM, signal.SIGINT)} if in_main else {}
    try:
        while jobs or running:
            while jobs and len(running) < concurrent and not stopping:
                job = jobs.pop(0)
                label, log_path = job.label, job.log_path
                argv = job.command()
                if deadline is not None:
                    left = deadline - time.monotonic() - PROTOCOL_RESERVE_S
                    if left < max(min_child_time, 1.0):
                        report.not_started += [_seed_label(run) for run in job.runs]
                        print(f"not started {label}: {max(left, 0):.0f} s left (< {min_child_time:g} s)", flush=True)
                        continue
                    argv += ["--max_wall_time", f"{left:.1f}"]
                log_path.parent.mkdir(parents=True, exist_ok=True)
                log_file = open(log_path, "a")
                log_file.write(f"\n# {time.strftime('%Y-%m-%d %H:%M:%S')} {format_command(argv)}\n")
                log_file.flush()
                try:
                    proc = subprocess.Popen(argv, stdout=log_file, stderr=subprocess.STDOUT, start_new_session=True)
                except OSError as error:  # e.g. a --python that does not exist
                    log_file.close()
                    report.failed += [f"{_seed_label(run)} (could not start: {error}; log {log_path})"
                                      for run in job.runs]
                    print(f"error: {label} could not start: {error}", file=sys.stderr, flush=True)
                    continue
                running.append(_Child(job.runs, label, log_path, proc, log_file))
                report.max_running = max(report.max_running, sum(c.proc.poll() is None for c in running))
                print(f"start {label} ({len(running)} running): {format_command(argv)}", flush=True)
            if stopping:
                report.not_started += [_seed_label(run) for job in jobs for run in job.runs]
                jobs = []
            time.sleep(poll_s)
            for child in [c for c in running if c.proc.poll() is not None]:
                running.remove(child)
                child.log_file.close()
                code = child.proc.returncode
                for run in child.runs:  # every seed of a group for itself, as it stands in its run folders
                    label = _seed_label(run)
                    if has_finished_run(protocol.log_root, run):
                        report.finished.append(label)
                        print(f"finished {label}", flush=True)
                    elif stopping or (code == 0 and newest_checkpoint(protocol.log_root, run)):
                        report.stopped.append(label)  # a child stopped before its first iteration saved nothing
                        print(f"stopped {label} before the end (a rerun continues from its newest checkpoint); "
                              f"log {child.log_path}", flush=True)
                    else:
                        report.failed.append(f"{label} (exit status {code}; log {child.log_path})")
                        print(f"error: {label} failed with exit status {code}; log {child.log_path}",
                              file=sys.stderr, flush=True)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return report


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m hexwarp.experiments.protocol", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=None, help="number of seeds, 1..K (paper: 4)")
    parser.add_argument("--iterations", type=int, default=None,
                        help="iterations for flat AND rough (paper: 1000 flat, 1500 rough)")
    parser.add_argument("--num_envs", type=int, default=None, help="training envs (default: train.py's)")
    parser.add_argument("--robots_per_cell", type=int, default=None,
                        help=f"success-eval robots per cell and seed (default {PAPER_SCALE.robots_per_cell})")
    parser.add_argument("--env", action="append", default=[], metavar="KEY=VALUE",
                        help="config override of every training and simulating evaluation (repeatable), e.g. "
                             "--env sim.dt=0.0005 --env sim.substeps=10 for 2 kHz physics; logs under a scale name "
                             "of its own")
    parser.add_argument("--agent", action="append", default=[], metavar="KEY=VALUE",
                        help="PPO setting (a TrainCfg field) of every training (repeatable), e.g. "
                             "--agent matmul_precision=tf32; logs under a scale name of its own unless it is the "
                             "default, and the plan takes rates measured with the same settings only")
    parser.add_argument("--methods", nargs="+", default=list(TRAINED_METHODS), choices=TRAINED_METHODS)
    parser.add_argument("--rewards", nargs="+", default=list(REWARD_SETS), choices=REWARD_SETS)
    parser.add_argument("--grounds", nargs="+", default=list(GROUNDS), choices=GROUNDS)
    parser.add_argument("--log_root", default=None, help="default: logs/<scale name>")
    parser.add_argument("--out_dir", default=None, help="default: figures/<scale name>")
    parser.add_argument("--device", default=None, help="device of every command (default: train.py's, a GPU if any)")
    parser.add_argument("--python", default=sys.executable, help="interpreter for the commands")
    parser.add_argument("--stage", choices=("all", "train", "figures"), default="all")
    parser.add_argument("--concurrent", type=int, default=None, metavar="K",
                        help="trainings (with --seeds_together: processes) at a time (default: as many as the "
                             "device's memory holds, by the bench's measured memory per env; 1 on a CPU)")
    parser.add_argument("--seeds_together", type=int, default=1, metavar="G",
                        help="train up to G seeds of a task in one process (train.py --seeds, one env of G x N "
                             "robots), seeds of the same progress only; a G above the seed count puts them all in "
                             "one (default 1: one seed per process)")
    parser.add_argument("--max_wall_time", type=float, default=None, metavar="S",
                        help="every training saves and exits before S seconds from now; run the same command again "
                             "to continue (exit status 75 while work is left)")
    parser.add_argument("--min_child_time", type=float, default=DEFAULT_MIN_CHILD_TIME_S, metavar="S",
                        help=f"with --max_wall_time, start no training with less than S seconds left "
                             f"(default {DEFAULT_MIN_CHILD_TIME_S:g})")
    parser.add_argument("--rates", action="append", default=None, metavar="PATH",
                        help="bench JSON file or folder of them for the plan's rates and memory (repeatable; "
                             "default the checkout's docs/perf, if present)")
    parser.add_argument("--card", default=None,
                        help=f"use the rates of a card whose name contains this (default: this machine's GPU, "
                             f"else {DEFAULT_CARD})")
    parser.add_argument("--skip_finished", action="store_true",
                        help="accepted for older command lines: finished trainings are always skipped and "
                             "unfinished ones resumed from their newest checkpoint")
    parser.add_argument("--dry_run", action="store_true", help="print the plan and the commands, run nothing")
    args = parser.parse_args(argv)
    for name in ("concurrent", "max_wall_time", "min_child_time"):
        value = getattr(args, name)
        if value is not None and (value <= 0 if name != "min_child_time" else value < 0):
            parser.error(f"--{name} must be {'>= 0' if name == 'min_child_time' else '> 0'}, got {value:g}")
    if args.max_wall_time is not None and args.max_wall_time <= args.min_child_time:  # else exit 75 forever
        parser.error(f"--max_wall_time {args.max_wall_time:g} leaves no training its --min_child_time "
                     f"{args.min_child_time:g} s: give more time, or a smaller --min_child_time")
    return args


def main(argv: Sequence[str] | None = None, started: float | None = None) -> int:
    """Print (``--dry_run``) or run the protocol: the trainings K at a time, then the figure commands.
    ``--max_wall_time`` counts from ``started`` (time.monotonic(); default: now)."""
    started = time.monotonic() if started is None else started
    args = parse_args(argv)
    try:
        scale = make_scale(args.seeds, args.iterations, num_envs=args.num_envs, robots_per_cell=args.robots_per_cell,
                           env=args.env, agent=args.agent)
        protocol = build_protocol(scale, methods=args.methods, rewards=args.rewards, grounds=args.grounds,
                                  log_root=args.log_root, out_dir=args.out_dir, python=args.python,
                                  device=args.device, seeds_together=args.seeds_together)
        rates = args.rates if args.rates is not None else (
            [os.path.relpath(DEFAULT_RATES)] if DEFAULT_RATES.is_dir() else [])
        measurements = load_measurements(rates)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"# scale {scale.name}: {len(protocol.training)} trainings (seeds {list(scale.seeds)}, "
          f"{scale.flat_iterations} flat / {scale.rough_iterations} rough iterations"
          f"{''.join(', ' + note for note in override_notes(scale))}), "
          f"{len(protocol.figures)} figure commands; logs {protocol.log_root}, figures {protocol.out_dir}")
    if args.seeds_together > protocol.seeds_together:
        n = len(scale.seeds)
        print(f"# --seeds_together {args.seeds_together} > the scale's {n} seed{'s' * (n > 1)}: "
              + (f"{n} together" if n > 1 else "one seed per process"))
    train_stage, figure_stage = args.stage in ("all", "train"), args.stage in ("all", "figures")
    report = TrainingReport()
    if train_stage:
        info = probe_device(args.device, args.python) if args.concurrent is None else None
        card = args.card or (info.name if info else DEFAULT_CARD)
        rows = plan_rows(protocol, measurements, card)
        pending = [r for r in rows if r.iterations_left]
        processes = process_bytes(rows)  # one per pending training, or per group of seeds
        together = protocol.seeds_together > 1
        if args.concurrent is not None:
            k, why = args.concurrent, "--concurrent"
        else:
            k, why = choose_concurrency(processes, info, len(processes), unit="process" if together else "training")
        print(format_plan(rows, k, why, card, rates or ["(none)"], measurements, protocol.seeds_together), flush=True)
        if args.dry_run:
            for step in protocol.steps():
                if step.run is not None:
                    print(format_command(step.argv))
        else:
            in_groups = f" in {len(processes)} processes of up to {protocol.seeds_together} seeds" if together else ""
            print(f"# {len(pending)} of {len(rows)} trainings to run{in_groups}, K = {k} at a time ({why})", flush=True)
            deadline = started + args.max_wall_time if args.max_wall_time else None
            report = run_trainings(protocol, k, deadline=deadline, min_child_time=args.min_child_time)
            print(f"# trainings: {len(report.finished)} finished, {len(report.stopped)} stopped before the end, "
                  f"{len(report.not_started)} not started, {len(report.failed)} failed", flush=True)
            for failure in report.failed:
                print(f"error: failed: {failure}", file=sys.stderr)
            if report.failed:
                return 1
            if not report.done:
                print("# run the same command again to continue", flush=True)
                return EXIT_UNFINISHED
    if figure_stage:
        for index, step in enumerate(protocol.figures, 1):
            command = format_command(step.argv)
            if args.dry_run:
                print(command)
                continue
            if args.max_wall_time and started + args.max_wall_time - time.monotonic() < args.min_child_time:
                print(f"# no time left for {step.label} and the figures after it: run the same command again",
                      flush=True)
                return EXIT_UNFINISHED
            print(f"[{index}/{len(protocol.figures)}] {step.label}\n  {command}", flush=True)
            result = subprocess.run(list(step.argv), check=False)
            if result.returncode != 0:
                print(f"error: {step.label} failed with exit status {result.returncode}", file=sys.stderr)
                return result.returncode
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main(started=_STARTED))
    except BrokenPipeError:  # `--dry_run | head`: the reader has all it wanted; no traceback
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # Python's flush at exit fails else
        sys.exit(1)
