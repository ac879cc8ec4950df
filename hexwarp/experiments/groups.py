"""Several seeds of one task in one training process (the protocol's ``--seeds_together G``).

Why: K training processes on one GPU hardly help (two at once ran at 1.02 x one alone), but
``hexwarp train --seeds S1 S2 ...`` trains G seeds on one env of G x N robots, one PPO
learner per seed, which keeps the GPU far busier. This module says which unfinished trainings go
into one such process and what its command is; :mod:`hexwarp.experiments.protocol` runs and prices
the groups.

A group's seeds must be at the same progress: train.py resumes every seed of a ``--seeds`` command
from the newest iteration that all of them saved (:func:`hexwarp.rl.checkpoints.find_group_checkpoints`),
so a seed ahead of the others would lose its lead. Seeds are therefore grouped by their own newest
checkpoint (or none: fresh), and a seed at another iteration goes into another group, never forced
back. Kept free of the simulator and of the protocol module (no import cycle; it takes the
protocol's ``TrainingRun`` objects as they are).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from hexwarp.rl.checkpoints import CheckpointNotFoundError, find_group_checkpoints, newest_member_checkpoint

if TYPE_CHECKING:
    from hexwarp.experiments.trainings import TrainingRun


def seed_progress(log_root: str, run: TrainingRun) -> int | None:
    """The newest iteration that the run's ``*_seed<k>`` folders hold a checkpoint of (None: none yet),
    read as train.py's group resume reads it."""
    found = newest_member_checkpoint(Path(log_root) / run.task, run.run_name)
    return None if found is None else found[1]


def with_iterations_left(argv: Sequence[str], iterations: int, newest: int) -> list[str]:
    """A training command with ``--max_iterations`` set to what is left of ``iterations`` after the checkpoint
    of iteration ``newest`` (``model_<it>.pt`` holds iterations 0..it)."""
    cmd = list(argv)
    cmd[cmd.index("--max_iterations") + 1] = str(iterations - 1 - newest)
    return cmd


@dataclass(frozen=True)
class SeedGroup:
    """Unfinished trainings of one task and one progress that one ``train.py --seeds`` process runs."""

    runs: tuple[TrainingRun, ...]  # ordered by seed; same task, iterations and overrides
    progress: int | None  # the newest iteration every member saved (the same for each); None: fresh

    @property
    def task(self) -> str:
        return self.runs[0].task

    @property
    def iterations(self) -> int:
        return self.runs[0].iterations

    @property
    def seeds(self) -> tuple[int, ...]:
        return tuple(run.seed for run in self.runs)

    @property
    def label(self) -> str:
        """``seed1-2-3-4``: the group's name in its log file and messages."""
        return "seed" + "-".join(map(str, self.seeds))

    @property
    def iterations_left(self) -> int:
        """What the group still runs; ``model_<it>.pt`` holds iterations 0..it."""
        return self.iterations if self.progress is None else max(self.iterations - 1 - self.progress, 0)

    def argv(self, python: str, log_root: str, num_envs: int | None, device: str | None,
             pipeline: bool = False) -> list[str]:
        """The fresh command: the first seed's one-seed command with ``--seed S --run_name seedS`` replaced by
        ``--seeds ...`` (train.py names each folder ``<stamp>_seed<S>`` itself), so both stay one command line;
        ``pipeline``: with ``--pipeline`` (two halves of the seeds, when there are two or more)."""
        cmd = self.runs[0].argv(python, log_root, num_envs, device)
        at = cmd.index("--seed")
        rest = cmd[at + 2:]
        if "--run_name" in rest:
            name_at = rest.index("--run_name")
            rest = rest[:name_at] + rest[name_at + 2:]
        layout = ["--pipeline"] if pipeline and len(self.seeds) > 1 else []
        return cmd[:at] + ["--seeds", *map(str, self.seeds), *layout] + rest

    def resume_argv(self, argv: Sequence[str], log_root: str) -> list[str] | None:
        """The command that continues the group from the newest iteration all its seeds saved, as train.py's
        ``--resume`` with ``--seeds`` (and ``--load_run -1``) finds it; None when there is none to continue
        from (fresh) or nothing is left."""
        try:
            iteration, _ = find_group_checkpoints(Path(log_root) / self.task, [run.run_name for run in self.runs])
        except CheckpointNotFoundError:
            return None
        if iteration >= self.iterations - 1:
            return None
        return with_iterations_left(argv, self.iterations, iteration) + ["--resume"]

    def command(self, python: str, log_root: str, num_envs: int | None, device: str | None,
                pipeline: bool = False) -> list[str]:
        """The command to run now: the resume if there is one, else the fresh one."""
        fresh = self.argv(python, log_root, num_envs, device, pipeline)
        return self.resume_argv(fresh, log_root) or fresh


def group_trainings(pending: Sequence[TrainingRun], log_root: str, seeds_together: int) -> list[SeedGroup]:
    """The unfinished trainings ``pending`` (the caller leaves finished ones out) in groups of up to
    ``seeds_together`` seeds: per task, seeds of one progress together, by seed, chunked; the groups in the
    order of the tasks in ``pending``, then by first seed."""
    if seeds_together < 1:
        raise ValueError(f"--seeds_together must be >= 1, got {seeds_together}")
    buckets: dict[tuple, list[TrainingRun]] = {}
    for run in pending:
        progress = seed_progress(log_root, run)
        buckets.setdefault((run.task, run.iterations, run.env, run.agent, progress), []).append(run)
    groups = []
    for key, members in buckets.items():
        members.sort(key=lambda run: run.seed)
        groups += [SeedGroup(tuple(members[i:i + seeds_together]), key[-1])
                   for i in range(0, len(members), seeds_together)]
    task_order = {task: index for index, task in enumerate(dict.fromkeys(run.task for run in pending))}
    return sorted(groups, key=lambda group: (task_order[group.task], group.seeds[0]))
