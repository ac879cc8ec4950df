"""Train a hexwarp task with rsl_rl PPO (legged_gym-style command line and log layout).

    python train.py --task hexapod_rough
    python train.py --task hexapod_flat --num_envs 4096 --max_iterations 1000 --seed 1
    python train.py --task hexapod_flat --resume --load_run -1 --checkpoint -1

Logs go to logs/<task>/<YYYY-mm-dd_HH-MM-SS>[_<run_name>]/ (TensorBoard events, model_<it>.pt,
params/*.json). Without a GPU it runs on the CPU with small defaults that show progress in minutes.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import signal
import sys

import torch

from hexwarp.checkpoints import checkpoint_iteration
from hexwarp.envs.config import parse_override_pairs, to_dict
from hexwarp.tasks import TASKS, resolve_task

CPU_DEFAULT_NUM_ENVS = 32
CPU_DEFAULT_MAX_ITERATIONS = 50


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="hexapod_flat", help=f"one of: {', '.join(sorted(TASKS))}")
    p.add_argument("--num_envs", type=int, default=None)
    p.add_argument("--max_iterations", type=int, default=None)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--device", default=None, help="cuda:0, cpu, ... (default: cuda if available)")
    p.add_argument("--headless", action="store_true", help="accepted for legged_gym compatibility (always headless)")
    p.add_argument("--resume", action="store_true", help="resume from --load_run/--checkpoint")
    p.add_argument("--load_run", default="-1", help="run folder name under logs/<task>/, or -1 for the newest")
    p.add_argument("--checkpoint", type=int, default=-1, help="iteration to load, -1 for the newest")
    p.add_argument("--run_name", default="")
    p.add_argument("--log_root", default="logs")
    p.add_argument("--save_interval", type=int, default=None, help="checkpoint every N iterations")
    p.add_argument("--distributed", action="store_true", help="one process per GPU under torchrun")
    p.add_argument("--video", action="store_true", help="film the policy every --video_interval iterations")
    p.add_argument("--video_interval", type=int, default=50, help="iterations between clips (videos/iter_<it>.mp4)")
    p.add_argument("--video_length", type=float, default=4.0, help="seconds per clip")
    p.add_argument("--env", action="append", default=[], metavar="KEY=VALUE",
                   help="env config override, e.g. --env sim.dt=0.002 (repeatable; JSON values)")
    return p.parse_args(argv)


def parse_overrides(pairs: list[str]) -> dict:
    """--env KEY=VALUE pairs (see hexwarp.envs.config.parse_override_pairs); a bad pair exits with its message."""
    try:
        return parse_override_pairs(pairs)
    except ValueError as e:
        raise SystemExit(str(e)) from None


def find_checkpoint(task_dir: str, load_run: str, checkpoint: int) -> str:
    """legged_gym's resolution: newest run folder / newest model_<it>.pt unless named."""
    if not os.path.isdir(task_dir):
        raise FileNotFoundError(f"no runs under {task_dir}")
    runs = sorted(d for d in os.listdir(task_dir) if os.path.isdir(os.path.join(task_dir, d)))
    if not runs:
        raise FileNotFoundError(f"no runs under {task_dir}")
    run = runs[-1] if load_run in ("-1", "") else load_run
    run_dir = os.path.join(task_dir, run)
    if not os.path.isdir(run_dir):
        raise FileNotFoundError(f"run {run!r} not found under {task_dir}; runs: {runs}")
    models = [f for f in os.listdir(run_dir) if f.startswith("model_") and f.endswith(".pt")]
    if not models:
        raise FileNotFoundError(f"no model_*.pt in {run_dir}")
    if checkpoint == -1:
        return os.path.join(run_dir, max(models, key=checkpoint_iteration))
    # iteration N is model_N.pt, or model_N_interrupted.pt when a SIGTERM / Ctrl-C saved it
    for name in (f"model_{checkpoint}.pt", f"model_{checkpoint}_interrupted.pt"):
        if os.path.isfile(os.path.join(run_dir, name)):
            return os.path.join(run_dir, name)
    raise FileNotFoundError(f"{os.path.join(run_dir, f'model_{checkpoint}.pt')} does not exist; "
                            f"checkpoints: {sorted(models, key=checkpoint_iteration)}")


def configure_cpu_threads() -> None:
    """Leave half the cores to Warp's CPU kernels: MKL/OpenMP threads spinning against them made
    PPO's small matrix products ~30x slower on a 2-core machine (measured)."""
    torch.set_num_threads(max(1, (os.cpu_count() or 2) // 2))


def default_device() -> str:
    return "cuda:0" if torch.cuda.is_available() else "cpu"


def _raise_on_sigterm(signum, frame) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def main(argv: list[str] | None = None) -> str:
    """Train as the command line says; returns the run's log folder."""
    return run(parse_args(argv))[1]


def run(args: argparse.Namespace):
    """Build env + runner, train, and return (runner, log_dir) (tests and torchrun workers use this)."""
    # a scheduler's SIGTERM becomes an exception, so the runner saves an _interrupted checkpoint
    signal.signal(signal.SIGTERM, _raise_on_sigterm)
    from hexwarp.runner import HexwarpRunner
    from hexwarp.envs.hexapod_env import HexapodEnv

    device = args.device or default_device()
    rank, world = int(os.getenv("RANK", "0")), int(os.getenv("WORLD_SIZE", "1"))
    if world > 1 and not args.distributed:
        raise SystemExit("WORLD_SIZE > 1 (torchrun?) but --distributed was not given")
    if args.distributed and world > 1 and device.startswith("cuda"):
        device = f"cuda:{int(os.getenv('LOCAL_RANK', '0'))}"
    on_cpu = device == "cpu"
    if on_cpu:
        configure_cpu_threads()
    num_envs = args.num_envs or (CPU_DEFAULT_NUM_ENVS if on_cpu else None)
    max_it = args.max_iterations or (CPU_DEFAULT_MAX_ITERATIONS if on_cpu else None)
    task = resolve_task(args.task, num_envs=num_envs, max_iterations=max_it, seed=args.seed,
                        env_overrides=parse_overrides(args.env))
    if not task.trainable:
        raise SystemExit(f"task {task.name!r} is the plain CPG (nothing to train); evaluate it with play.py")
    seed = task.env.seed + rank  # distinct per rank: different commands, spawn and terrain start
    torch.manual_seed(seed)
    env_cfg = dataclasses.replace(task.env, seed=seed)

    task_dir = os.path.join(args.log_root, task.name)
    stamp = datetime.datetime.now().strftime("%Y-%m-%d_%H-%M-%S")
    log_dir = os.path.join(task_dir, stamp + (f"_{args.run_name}" if args.run_name else ""))
    resume_path = find_checkpoint(task_dir, args.load_run, args.checkpoint) if args.resume else None

    env = HexapodEnv(env_cfg, device=device)
    train_cfg = task.train.rsl_rl_dict()
    if args.save_interval:
        train_cfg["save_interval"] = args.save_interval
    train_cfg["run_name"] = args.run_name
    runner = HexwarpRunner(env, train_cfg, log_dir=log_dir if rank == 0 else None, device=device)
    if rank == 0:
        os.makedirs(os.path.join(log_dir, "params"), exist_ok=True)
        with open(os.path.join(log_dir, "params", "env.json"), "w") as f:
            json.dump(to_dict(env_cfg), f, indent=2)
        with open(os.path.join(log_dir, "params", "train.json"), "w") as f:
            json.dump({"task": task.name, "device": device, "world_size": world,
                       "total_envs": env_cfg.num_envs * world, "rsl_rl": train_cfg,
                       "resumed_from": resume_path, "argv": sys.argv}, f, indent=2)
        print(f"[hexwarp] task {task.name}: {env_cfg.num_envs} envs x {world} process(es) on {device}, "
              f"{task.train.max_iterations} iterations, logging to {log_dir}")
    if resume_path:
        runner.load(resume_path)
        print(f"[hexwarp] resumed from {resume_path} (iteration {runner.current_learning_iteration})")
    if args.video and rank == 0:
        from hexwarp.video import attach_training_video

        attach_training_video(runner, env_cfg, log_dir, args.video_interval, seconds=args.video_length, title=task.name)
    runner.learn(num_learning_iterations=task.train.max_iterations, init_at_random_ep_len=not resume_path)
    return runner, log_dir


if __name__ == "__main__":
    main()
