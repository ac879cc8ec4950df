"""The protocol's trainings: the methods, reward sets and grounds it trains, their task names, and one training
(:class:`TrainingRun`) with the command that runs it. What :mod:`groups` bundles into one process and
:mod:`paper` schedules.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

TRAINED_METHODS: tuple[str, ...] = ("cpg_rl", "foot_rl")
REWARD_SETS: tuple[str, ...] = ("reward1", "reward2")
GROUNDS: tuple[str, ...] = ("flat", "rough")


def task_name(method: str, ground: str, reward: str = "reward1") -> str:
    """Registry name of a (method, ground, reward set), as hexwarp.tasks builds it."""
    from hexwarp.tasks import TASKS

    parts = ["hexapod", ground] + ([] if method == "cpg_rl" else [method]) + ([] if reward == "reward1" else [reward])
    name = "_".join(parts)
    if name not in TASKS:
        raise ValueError(f"no task for method={method!r}, ground={ground!r}, reward={reward!r} (looked for {name!r})")
    return name


def flag_pairs(flag: str, pairs: Sequence[str]) -> list[str]:
    """``[flag, pair]`` for every pair: how ``--env`` / ``--agent`` pairs are passed on to a command."""
    return [arg for pair in pairs for arg in (flag, pair)]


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
        return cmd + flag_pairs("--env", self.env) + flag_pairs("--agent", self.agent)
