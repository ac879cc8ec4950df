"""What the CPU diagnostics that walk a checkpoint share: their command line and their task set-up.

scripts/reward_sign.py and scripts/hfield_contacts.py both walk N robots for some policy steps on a
task's map with a checkpoint's policy; the same options mean the same there.
"""

from __future__ import annotations

import argparse
import os
import sys

import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from hexwarp.tasks import Task, resolve_task  # noqa: E402
from train import configure_cpu_threads, default_device, parse_overrides  # noqa: E402


def add_walk_args(parser: argparse.ArgumentParser, *, task: str | None = None, num_envs: int = 128) -> None:
    """The task, checkpoint, batch, seeds, device and --env overrides of a walk (--task required without a default)."""
    parser.add_argument("--task", required=task is None, default=task)
    parser.add_argument("--log_root", default="logs")
    parser.add_argument("--load_run", default="-1")
    parser.add_argument("--checkpoint", type=int, default=-1)
    parser.add_argument("--num_envs", type=int, default=num_envs)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--action_seed", type=int, default=0,
                        help="torch seed of the sampled actions (before 2026-12-14 they were unseeded, so runs differed)")
    parser.add_argument("--device", default=None)
    parser.add_argument("--env", action="append", default=[], metavar="KEY=VALUE")


def walk_task(args: argparse.Namespace) -> tuple[Task, str]:
    """The resolved task and the device, with CPU threads set and the action sampling seeded."""
    device = args.device or default_device()
    if device == "cpu":
        configure_cpu_threads()
    torch.manual_seed(args.action_seed)
    task = resolve_task(args.task, num_envs=args.num_envs, seed=args.seed, env_overrides=parse_overrides(args.env))
    return task, device
