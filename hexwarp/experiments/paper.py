"""The paper's protocol as data: which methods, reward sets, grounds and seeds are trained, at which
scale, with which command, which figure commands read which runs, and what the run folders say about
a training's progress. :mod:`hexwarp.experiments.protocol` runs it, :mod:`hexwarp.experiments.plan`
prices it. Its imports are light: the simulator loads only where a task is resolved.
"""

from __future__ import annotations

import hashlib
import json
import re
import shlex
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

from hexwarp.analysis.curves import DEFAULT_TAGS, TAG_MEAN_REWARD, TAG_TERRAIN_LEVEL, episode_tag
from hexwarp.experiments.groups import SeedGroup, group_trainings, with_iterations_left
from hexwarp.experiments.records import curves_path
from hexwarp.experiments.trainings import GROUNDS, REWARD_SETS, TRAINED_METHODS, TrainingRun, flag_pairs, task_name
from hexwarp.rl.checkpoints import newest_member_checkpoint

EVALUATED_TASKS: tuple[str, ...] = ("hexapod_rough_cpg", "hexapod_flat_cpg")
"""The plain-CPG tasks the figures evaluate beside the trained ones (no training of their own)."""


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
    records_root: str | None = None  # where finished trainings are kept in the repository (records.py)
    pipeline: bool = False  # each group of seeds as two pipelined halves (train.py --pipeline)

    def recorded(self, run: TrainingRun) -> bool:
        """The training's record is in the repository: it is done, whatever logs/ holds."""
        return self.records_root is not None and has_finished_run(self.records_root, run)

    def finished(self, run: TrainingRun) -> bool:
        return self.recorded(run) or has_finished_run(self.log_root, run)

    def steps(self) -> list[Step]:
        """Every command. One seed per process: each training's fresh command. With G > 1: one command per
        group of the unfinished seeds as they stand in the run folders now, resumes included."""
        if self.seeds_together > 1:
            train = [Step("train", f"train {g.task} {g.label}", tuple(g.command(
                self.python, self.log_root, self.scale.num_envs, self.device, self.pipeline)), g.runs[0], g)
                     for g in self.groups()]
        else:
            train = [Step("train", f"train {r.task} seed{r.seed}", tuple(r.argv(
                self.python, self.log_root, self.scale.num_envs, self.device)), r) for r in self.training]
        return train + list(self.figures)

    def groups(self) -> list[SeedGroup]:
        """The unfinished trainings in groups of up to ``seeds_together`` seeds of one progress."""
        pending = [run for run in self.training if not self.finished(run)]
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


FIG6_TAGS: tuple[str, ...] = (TAG_MEAN_REWARD, episode_tag("rew_tracking_lin_vel"), episode_tag("rew_torques"),
                               TAG_TERRAIN_LEVEL)
"""Fig. 6's panels: the curves every rough record keeps (the first rough group's table holds these four)."""


def figure_commands(scale: Scale, runs: Sequence[TrainingRun], *, python: str, log_root: str, out_dir: str,
                    device: str | None, records_root: str | None = None) -> list[Step]:
    """One command per figure whose runs are all in ``runs`` (a figure missing a series is skipped). With a
    ``records_root`` the figures read the records (curve tables, slim actors) instead of the logs."""
    have = {(r.method, r.reward, r.ground) for r in runs}
    policy_root = records_root or log_root

    def curve_source(task: str) -> str:
        return str(curves_path(records_root, task)) if records_root else _run_glob(log_root, task)
    cli = [python, "-m", "hexwarp.experiments"]
    dev = ["--device", device] if device else []
    note = "; ".join([f"scale {scale.name}: seeds {','.join(map(str, scale.seeds))}", *override_notes(scale)])
    env = flag_pairs("--env", scale.env)  # no --agent: the settings it may set do not change how a policy acts
    steps: list[Step] = []

    def curves(label: str, ground: str, series: Sequence[tuple[str, str]], tags: Sequence[str], title: str) -> None:
        if not all((m, r, ground) in have for m, r in series):
            return
        specs = [f"{method_label(m, r)}={curve_source(task_name(m, ground, r))}" for m, r in series]
        iters = scale.iterations(ground)
        steps.append(Step("figure", label, tuple(cli + ["curves", "--runs", *specs, "--tags", *tags,
                                                        "--out", f"{out_dir}/{label}", "--title", title,
                                                        "--note", f"{note}; {iters} iterations"])))

    both = [("cpg_rl", "reward1"), ("foot_rl", "reward1")]
    curves("fig4_flat_curves", "flat", both, DEFAULT_TAGS, "Fig. 4: training on flat ground (reward1)")
    curves("fig6_rough_curves", "rough", both, FIG6_TAGS, "Fig. 6: training on the rough-terrain curriculum (reward1)")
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
                       "--out", f"{out_dir}/{label}", "--log_root", policy_root,
                       "--note", f"{note}; last checkpoint of every seed{where}", *dev, *env, *terrain])))

    gait_series = [(m, r) for r in REWARD_SETS for m in TRAINED_METHODS if (m, r, "flat") in have]
    if gait_series:
        seed = scale.seeds[0]
        specs = ["cpg=hexapod_flat_cpg"] + [f"{method_label(m, r)}={task_name(m, 'flat', r)}:*_seed{seed}:-1"
                                            for m, r in gait_series]
        steps.append(Step("figure", "fig8_gait", tuple(
            cli + ["gait-eval", "--methods", *specs, "--num_envs", str(scale.gait_robots),
                   "--seconds", f"{scale.gait_seconds:g}", "--out", f"{out_dir}/fig8_gait", "--log_root", policy_root,
                   "--note", f"{note}; policies of seed {seed}", *dev, *env])))
    return steps


def build_protocol(scale: Scale = PAPER_SCALE, *, methods: Sequence[str] = TRAINED_METHODS,
                   rewards: Sequence[str] = REWARD_SETS, grounds: Sequence[str] = GROUNDS,
                   log_root: str | None = None, out_dir: str | None = None, python: str = sys.executable,
                   device: str | None = None, seeds_together: int = 1, records_root: str | None = None,
                   pipeline: bool = False) -> Protocol:
    """The training runs and figure commands of a scale (optionally a subset of methods/rewards/grounds),
    its trainings up to ``seeds_together`` seeds per process: more than the scale's seeds is clamped to them
    (all of a task's seeds in one process; one seed is the plain one-seed command). A training recorded under
    ``records_root`` is done, and the figures read the records there."""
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
    figures = figure_commands(scale, runs, python=python, log_root=log_root, out_dir=out_dir, device=device,
                              records_root=records_root)
    return Protocol(scale, log_root, out_dir, tuple(runs), tuple(figures), python, device, seeds_together,
                    records_root, pipeline)


def has_finished_run(log_root: str, run: TrainingRun) -> bool:
    """A run folder ``*_seed<k>`` of the task holding the final ``model_<iterations - 1>.pt``.

    rsl_rl saves ``model_<it>.pt`` after the last iteration with it = iterations - 1 on a fresh run.
    """
    task_dir = Path(log_root) / run.task
    return any((d / f"model_{run.iterations - 1}.pt").is_file() for d in task_dir.glob(f"*_{run.run_name}"))


def newest_checkpoint(log_root: str, run: TrainingRun) -> tuple[Path, int] | None:
    """(run folder, iteration) of the newest checkpoint over the run's ``*_seed<k>`` folders, found as
    train.py's resume finds it (of two folders holding that iteration, the newer one)."""
    found = newest_member_checkpoint(Path(log_root) / run.task, run.run_name)
    return None if found is None else (Path(found[0]).parent, found[1])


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
    return with_iterations_left(argv, run.iterations, iteration) + ["--resume", "--load_run", folder.name,
                                                                    "--checkpoint", "-1"]


def format_command(argv: Sequence[str]) -> str:
    return shlex.join(argv)
