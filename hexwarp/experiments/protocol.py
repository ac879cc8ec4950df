"""The paper's experimental protocol as data, and the commands that carry it out.

    python -m hexwarp.experiments.protocol --dry_run                       # paper scale, print only
    python -m hexwarp.experiments.protocol --seeds 2 --iterations 300      # reduced scale, run it
    scripts/reproduce_paper.sh ...                                          # the same, from the shell

Training: every trained method (cpg_rl, foot_rl) x reward set (reward1, reward2) x ground (flat,
rough) x seed runs ``train.py --task T --seed k --run_name seed<k>``. Then one command per figure:
learning curves for Figs. 4, 6 and 8 (``curves``), the per-terrain success rate for Fig. 7
(``success-eval``) and the gait quality for Fig. 8 (``gait-eval``).

Every command runs the tasks' own physics (1 kHz, the paper's). ``--env KEY=VALUE`` (repeatable)
passes a plain config override to every training and simulating evaluation, e.g.
``--env sim.dt=0.0005 --env sim.substeps=10`` for 2 kHz physics under the same 200 Hz policy; a
scale with overrides logs under a name of its own.

Which runs each figure draws is our reading of the paper (Fig. 4 flat curves, Fig. 6 rough
curves, Fig. 7 success on rough terrain, Fig. 8 the simplified reward2 against reward1); it is
written down once, in :func:`figure_commands`. Each scale logs to its own folder
(``logs/<scale>/``) so that curves never mix runs of two scales.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shlex
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

from hexwarp.checkpoints import checkpoint_iteration
from hexwarp.experiments.curves import DEFAULT_TAGS, TAG_MEAN_EPISODE_LENGTH, TAG_TERRAIN_LEVEL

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

    def iterations(self, ground: str) -> int:
        return self.flat_iterations if ground == "flat" else self.rough_iterations


PAPER_SCALE = Scale("paper", seeds=(1, 2, 3, 4), flat_iterations=1000, rough_iterations=1500)


def check_env_overrides(pairs: Sequence[str]) -> dict:
    """The parsed ``--env`` pairs, checked against every task the protocol runs (configs only, no
    simulator), so a bad key or value fails before the first training starts."""
    from hexwarp.envs.config import parse_override_pairs
    from hexwarp.tasks import resolve_task

    def message(error: Exception) -> str:  # a KeyError's str() is its repr
        return str(error.args[0]) if isinstance(error, KeyError) and error.args else str(error)

    try:
        overrides = parse_override_pairs(list(pairs))
    except (ValueError, KeyError, TypeError) as error:
        raise ValueError(message(error)) from None
    tasks = [task_name(m, g, r) for g in GROUNDS for r in REWARD_SETS for m in TRAINED_METHODS]
    for task in (*tasks, *EVALUATED_TASKS):
        try:
            resolve_task(task, env_overrides=overrides)
        except (ValueError, KeyError, TypeError) as error:
            raise ValueError(f"--env {' '.join(pairs)}: task {task}: {message(error)}") from None
    return overrides


def env_suffix(pairs: Sequence[str]) -> str:
    """A scale-name suffix that tells runs with other config overrides apart ('' without any)."""
    if not pairs:
        return ""
    canonical = json.dumps(check_env_overrides(pairs), sort_keys=True)
    return "_env" + hashlib.sha1(canonical.encode()).hexdigest()[:8]


def make_scale(seeds: int | None = None, iterations: int | None = None, *, num_envs: int | None = None,
               robots_per_cell: int | None = None, env: Sequence[str] = ()) -> Scale:
    """The paper's scale, or a reduced one: ``seeds`` seeds (1..seeds), ``iterations`` for both grounds.

    ``env`` (``KEY=VALUE`` pairs) overrides the config of every training and evaluation; such a scale
    gets a name of its own, so its logs and figures never mix with the plain one's.
    """
    scale = PAPER_SCALE
    env = tuple(env)
    suffix = env_suffix(env)  # fails early on a bad pair
    if seeds is None and iterations is None and num_envs is None and robots_per_cell is None:
        return scale if not env else replace(scale, name=scale.name + suffix, env=env)
    if seeds is not None and seeds < 1:
        raise ValueError(f"seeds must be >= 1, got {seeds}")
    if iterations is not None and iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    seed_list = scale.seeds if seeds is None else tuple(range(1, seeds + 1))
    flat = scale.flat_iterations if iterations is None else iterations
    rough = scale.rough_iterations if iterations is None else iterations
    name = f"s{len(seed_list)}_flat{flat}_rough{rough}" + (f"_n{num_envs}" if num_envs else "")
    if (seed_list, flat, rough, num_envs) == (scale.seeds, scale.flat_iterations, scale.rough_iterations, None):
        name = scale.name  # only robots_per_cell differs: still the paper's training runs
    return Scale(name + suffix, seed_list, flat, rough, num_envs,
                 scale.robots_per_cell if robots_per_cell is None else robots_per_cell,
                 scale.gait_robots, scale.gait_seconds, env)


@dataclass(frozen=True)
class TrainingRun:
    """One training: a (method, reward set, ground, seed) at a number of iterations."""

    method: str
    reward: str
    ground: str
    seed: int
    iterations: int
    env: tuple[str, ...] = ()  # train.py --env KEY=VALUE pairs

    @property
    def task(self) -> str:
        return task_name(self.method, self.ground, self.reward)

    @property
    def run_name(self) -> str:
        return f"seed{self.seed}"

    def argv(self, python: str, log_root: str, num_envs: int | None, device: str | None) -> list[str]:
        cmd = [python, "train.py", "--task", self.task, "--seed", str(self.seed), "--run_name", self.run_name,
               "--max_iterations", str(self.iterations), "--log_root", log_root, "--headless"]
        if num_envs is not None:
            cmd += ["--num_envs", str(num_envs)]
        if device is not None:
            cmd += ["--device", device]
        for pair in self.env:
            cmd += ["--env", pair]
        return cmd


@dataclass(frozen=True)
class Step:
    """One command of the protocol, with what it is for."""

    kind: str  # "train" or "figure"
    label: str
    argv: tuple[str, ...]
    run: TrainingRun | None = None


@dataclass(frozen=True)
class Protocol:
    scale: Scale
    log_root: str
    out_dir: str
    training: tuple[TrainingRun, ...]
    figures: tuple[Step, ...]
    python: str = field(default=sys.executable)
    device: str | None = None

    def steps(self) -> list[Step]:
        train = [Step("train", f"train {r.task} seed{r.seed}", tuple(r.argv(self.python, self.log_root,
                                                                               self.scale.num_envs, self.device)), r)
                 for r in self.training]
        return train + list(self.figures)


def training_runs(scale: Scale, methods: Sequence[str] = TRAINED_METHODS, rewards: Sequence[str] = REWARD_SETS,
                  grounds: Sequence[str] = GROUNDS) -> list[TrainingRun]:
    """The cross product methods x reward sets x grounds x seeds, grouped by task."""
    return [TrainingRun(method, reward, ground, seed, scale.iterations(ground), scale.env)
            for ground in grounds for reward in rewards for method in methods for seed in scale.seeds]


def _run_glob(log_root: str, task: str) -> str:
    return f"{log_root}/{task}/*_seed*"


def figure_commands(scale: Scale, runs: Sequence[TrainingRun], *, python: str, log_root: str, out_dir: str,
                    device: str | None) -> list[Step]:
    """One command per figure whose runs are all in ``runs`` (a figure missing a series is skipped)."""
    have = {(r.method, r.reward, r.ground) for r in runs}
    cli = [python, "-m", "hexwarp.experiments"]
    dev = ["--device", device] if device else []
    note = f"scale {scale.name}: seeds {','.join(map(str, scale.seeds))}" + (
        f"; env {' '.join(scale.env)}" if scale.env else "")
    env = [arg for pair in scale.env for arg in ("--env", pair)]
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
        steps.append(Step("figure", "fig7_success", tuple(
            cli + ["success-eval", "--methods", *specs, "--robots_per_cell", str(scale.robots_per_cell),
                   "--out", f"{out_dir}/fig7_success", "--log_root", log_root,
                   "--note", f"{note}; last checkpoint of every seed", *dev, *env])))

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
                   device: str | None = None) -> Protocol:
    """The training runs and figure commands of a scale (optionally a subset of methods/rewards/grounds)."""
    for name, chosen, valid in (("methods", methods, TRAINED_METHODS), ("rewards", rewards, REWARD_SETS),
                                ("grounds", grounds, GROUNDS)):
        unknown = [c for c in chosen if c not in valid]
        if unknown or not chosen:
            raise ValueError(f"{name} must be a non-empty subset of {valid}, got {list(chosen)}")
    log_root = log_root or f"logs/{scale.name}"
    out_dir = out_dir or f"figures/{scale.name}"
    runs = training_runs(scale, methods, rewards, grounds)
    figures = figure_commands(scale, runs, python=python, log_root=log_root, out_dir=out_dir, device=device)
    return Protocol(scale, log_root, out_dir, tuple(runs), tuple(figures), python, device)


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
    parser.add_argument("--methods", nargs="+", default=list(TRAINED_METHODS), choices=TRAINED_METHODS)
    parser.add_argument("--rewards", nargs="+", default=list(REWARD_SETS), choices=REWARD_SETS)
    parser.add_argument("--grounds", nargs="+", default=list(GROUNDS), choices=GROUNDS)
    parser.add_argument("--log_root", default=None, help="default: logs/<scale name>")
    parser.add_argument("--out_dir", default=None, help="default: figures/<scale name>")
    parser.add_argument("--device", default=None)
    parser.add_argument("--python", default=sys.executable, help="interpreter for the commands")
    parser.add_argument("--stage", choices=("all", "train", "figures"), default="all")
    parser.add_argument("--skip_finished", action="store_true",
                        help="skip a training whose *_seed<k> run already holds its final checkpoint, and resume "
                             "one that stopped earlier from its newest checkpoint")
    parser.add_argument("--dry_run", action="store_true", help="print the commands, run nothing")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Print (``--dry_run``) or run the protocol's commands in order; stops at the first failure."""
    args = parse_args(argv)
    try:
        scale = make_scale(args.seeds, args.iterations, num_envs=args.num_envs, robots_per_cell=args.robots_per_cell,
                           env=args.env)
        protocol = build_protocol(scale, methods=args.methods, rewards=args.rewards, grounds=args.grounds,
                                  log_root=args.log_root, out_dir=args.out_dir, python=args.python,
                                  device=args.device)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    steps = [s for s in protocol.steps() if args.stage == "all" or (s.kind == "train") == (args.stage == "train")]
    print(f"# scale {scale.name}: {len(protocol.training)} trainings (seeds {list(scale.seeds)}, "
          f"{scale.flat_iterations} flat / {scale.rough_iterations} rough iterations"
          f"{', env ' + ' '.join(scale.env) if scale.env else ''}), "
          f"{len(protocol.figures)} figure commands; logs {protocol.log_root}, figures {protocol.out_dir}")
    for index, step in enumerate(steps, 1):
        command = format_command(step.argv)
        if args.dry_run:
            print(command)
            continue
        run_argv = list(step.argv)
        if step.run is not None and args.skip_finished:
            if has_finished_run(protocol.log_root, step.run):
                print(f"[{index}/{len(steps)}] skip {step.label}: finished run exists", flush=True)
                continue
            run_argv = resume_argv(step.argv, protocol.log_root, step.run) or run_argv
            command = format_command(run_argv)
        print(f"[{index}/{len(steps)}] {step.label}\n  {command}", flush=True)
        result = subprocess.run(run_argv, check=False)
        if result.returncode != 0:
            print(f"error: {step.label} failed with exit status {result.returncode}", file=sys.stderr)
            return result.returncode
    return 0


if __name__ == "__main__":
    sys.exit(main())
