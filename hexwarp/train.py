"""Train a hexwarp task with rsl_rl PPO (legged_gym-style command line and log layout).

    python -m hexwarp.train --task hexapod_rough         # or, in a checkout: python train.py ...
    python -m hexwarp.train --task hexapod_flat --num_envs 4096 --max_iterations 1000 --seed 1
    python -m hexwarp.train --task hexapod_flat --resume --load_run -1 --checkpoint -1
    python -m hexwarp.train --task hexapod_rough --max_wall_time 3000 [--resume]   # a time-limited job, repeated
    python -m hexwarp.train --task hexapod_flat --agent learning_rate=3e-4 --agent num_mini_batches=8
    python -m hexwarp.train --task hexapod_flat --env cpg.gait=tetrapod --experiment_name tetrapod
    python -m hexwarp.train --task hexapod_flat --print_config      # the resolved env + PPO config, then exit

Logs go to logs/<experiment_name>/<YYYY-mm-dd_HH-MM-SS>[_<run_name>]/ (the experiment name is the task's
unless --experiment_name gives one; TensorBoard events, or W&B with --logger wandb, model_<it>.pt,
params/{env,train,provenance}.json), created with the first logged iteration. Without a GPU it runs
on the CPU with small defaults that show progress in minutes.

SIGTERM or Ctrl-C stops after the iteration in flight and saves model_<it>_interrupted.pt (exit
status 128 + signal); --max_wall_time S does the same before S seconds have passed (exit status 0).
--resume from an interrupted checkpoint carries on to the final iteration that the interrupted
command was to reach (unless --max_iterations names another count: then that many more, as from a
regular checkpoint). A resume checks the checkpoint's task and env config against this command.
"""

from __future__ import annotations

import time

_STARTED = time.monotonic()  # --max_wall_time counts from here (python -m), before the slow imports

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import datetime  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402

import torch  # noqa: E402

from hexwarp.checkpoints import INTERRUPTED_SUFFIX, find_checkpoint, remove_orphan_temp_files  # noqa: E402
from hexwarp.cli import (  # noqa: E402
    CliError, check_logger, checked_resume, checkpoint_number, choose_device, configure_cpu_threads, experiment_dir,
    holds_tracked_files, parse_agent_overrides, parse_overrides, positive_float, positive_int, print_config,
    resolve_task, run_main)
from hexwarp.envs.config import to_dict  # noqa: E402
from hexwarp.tasks import TASKS  # noqa: E402

CPU_DEFAULT_NUM_ENVS = 32
CPU_DEFAULT_MAX_ITERATIONS = 50


def exit_reserve_s(max_wall_time: float) -> float:
    """Seconds of --max_wall_time kept for the interpreter's exit after the last checkpoint: tearing
    down torch, Warp and Newton took 4-5 s on a busy CPU (measured), more than a tight limit
    can lose; 2 % of long limits, at least 10 s and at most 60 s."""
    return min(max(10.0, 0.02 * max_wall_time), 60.0)


PROG = "python -m hexwarp.train"


def parse_args(argv: list[str] | None = None, prog: str = PROG) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog=prog, description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="hexapod_flat", help=f"one of: {', '.join(sorted(TASKS))}")
    p.add_argument("--num_envs", type=positive_int, default=None,
                   help=f"default: the task's ({CPU_DEFAULT_NUM_ENVS} on a CPU)")
    p.add_argument("--max_iterations", type=positive_int, default=None,
                   help=f"default: the task's ({CPU_DEFAULT_MAX_ITERATIONS} on a CPU)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--device", default=None, help="cuda:0, cpu, ... (default: cuda if available)")
    p.add_argument("--headless", action="store_true", help="accepted for legged_gym compatibility (always headless)")
    p.add_argument("--resume", action="store_true", help="resume from --load_run/--checkpoint")
    p.add_argument("--load_run", default="-1",
                   help="run folder name under <log_root>/<experiment_name>/, or -1 for the newest that holds "
                        "a checkpoint")
    p.add_argument("--checkpoint", type=checkpoint_number, default=-1, help="iteration to load, -1 for the newest")
    p.add_argument("--allow_config_change", action="store_true",
                   help="resume although the task or env config differs from the checkpoint's")
    p.add_argument("--run_name", default="")
    p.add_argument("--experiment_name", default=None,
                   help="log folder under --log_root for this run and for --resume (default: the task's name)")
    p.add_argument("--log_root", default="logs")
    p.add_argument("--save_interval", type=positive_int, default=None, help="checkpoint every N iterations")
    p.add_argument("--max_wall_time", type=positive_float, default=None, metavar="S",
                   help="checkpoint and exit (status 0) before S seconds of wall time, counted from the start "
                        "of the command (min(60, max(10, S/50)) s are kept for the exit); --resume continues")
    p.add_argument("--distributed", action="store_true", help="one process per GPU under torchrun")
    p.add_argument("--video", action="store_true", help="film the policy every --video_interval iterations")
    p.add_argument("--video_interval", type=positive_int, default=50,
                   help="iterations between clips (videos/iter_<it>.mp4)")
    p.add_argument("--video_length", type=positive_float, default=4.0, help="seconds per clip")
    p.add_argument("--env", action="append", default=[], metavar="KEY=VALUE",
                   help="env config override, e.g. --env sim.dt=0.002 (repeatable; JSON values)")
    p.add_argument("--agent", action="append", default=[], metavar="KEY=VALUE",
                   help="PPO setting (a TrainCfg field of hexwarp/tasks.py), e.g. --agent learning_rate=3e-4 "
                        "(repeatable; JSON values; --max_iterations, --save_interval, --experiment_name and "
                        "--logger win over the same key here)")
    p.add_argument("--logger", choices=("tensorboard", "wandb"), default=None,
                   help="training curves: TensorBoard (default) or Weights & Biases (needs the [wandb] extra; "
                        "project: --agent wandb_project=NAME, default the experiment name)")
    p.add_argument("--print_config", action="store_true",
                   help="print the resolved env and agent config as JSON and exit, building nothing")
    return p.parse_args(argv)


def main(argv: list[str] | None = None, started: float | None = None, prog: str = PROG) -> str:
    """Train as the command line says; returns the run's log folder. A signal's stop exits with
    status 128 + signal number after its checkpoint is saved; the wall-time limit's returns."""
    runner, log_dir = run(parse_args(argv, prog=prog), started=started)
    if runner is None:  # --print_config
        return log_dir
    if runner.stop_reason not in (None, "wall time"):
        import signal

        raise SystemExit(128 + int(getattr(signal, runner.stop_reason)))
    return log_dir


def _iterations(args: argparse.Namespace, default: int, checkpoint: dict | None,
                path: str | None) -> tuple[int, int]:
    """(iterations this command runs, the count its command asked for); see the module docstring."""
    if checkpoint is None or not path.endswith(INTERRUPTED_SUFFIX):
        return default, default
    plan = ((checkpoint.get("infos") or {}).get("hexwarp") or {}).get("plan")
    if not plan or (args.max_iterations is not None and args.max_iterations != plan["requested"]):
        return default, default
    left = plan["end"] - (checkpoint["iter"] + 1)
    print(f"[hexwarp] continuing the interrupted command to its final iteration {plan['end'] - 1} ({left} left)")
    return left, plan["requested"]


def run(args: argparse.Namespace, started: float | None = None):
    """Build env + runner, train, and return (runner, log_dir) (tests and torchrun workers use this);
    with --print_config, print the resolved config and return (None, None)."""
    started = time.monotonic() if started is None else started
    deadline = started + args.max_wall_time - exit_reserve_s(args.max_wall_time) if args.max_wall_time else None
    device = choose_device(args.device)
    rank, world = int(os.getenv("RANK", "0")), int(os.getenv("WORLD_SIZE", "1"))
    if world > 1 and not args.distributed:
        raise CliError("WORLD_SIZE > 1 (torchrun?) but --distributed was not given")
    if args.distributed and world > 1 and device.startswith("cuda"):
        device = f"cuda:{int(os.getenv('LOCAL_RANK', '0'))}"
    on_cpu = device == "cpu"
    if on_cpu:
        configure_cpu_threads()
    num_envs = args.num_envs or (CPU_DEFAULT_NUM_ENVS if on_cpu else None)
    agent = _agent_overrides(args)
    max_it = args.max_iterations or (CPU_DEFAULT_MAX_ITERATIONS if on_cpu and "max_iterations" not in agent else None)
    task = resolve_task(args.task, num_envs=num_envs, max_iterations=max_it, seed=args.seed,
                        env_overrides=parse_overrides(args.env), agent_overrides=agent)
    if args.print_config:
        print_config(task, device=device)
        return None, None
    if not task.trainable:
        raise CliError(f"task {task.name!r} is the plain CPG (nothing to train); replay it with python -m hexwarp.play")

    check_logger(task.train.logger)
    task_dir = experiment_dir(args.log_root, task)
    if holds_tracked_files(args.log_root):
        raise CliError(f"--log_root {args.log_root} holds files kept in git (kept policies?): "
                       f"train into another folder, e.g. --log_root logs")
    if rank == 0:
        for path in remove_orphan_temp_files(task_dir):
            print(f"[hexwarp] removed {path}, left by a save that did not finish")
    resume_path = checkpoint = None
    if args.resume:
        resume_path = find_checkpoint(task_dir, args.load_run, args.checkpoint)
        print(f"[hexwarp] resuming from run {os.path.basename(os.path.dirname(resume_path))}, "
              f"checkpoint {os.path.basename(resume_path)}")
        checkpoint = checked_resume(resume_path, task.name, task.env, args.allow_config_change)
    iterations, requested = _iterations(args, task.train.max_iterations, checkpoint, resume_path)
    del checkpoint  # the runner reads it again onto its device

    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.runner import HexwarpRunner

    seed = task.env.seed + rank  # distinct per rank: different commands, spawn and terrain start
    torch.manual_seed(seed)
    env_cfg = dataclasses.replace(task.env, seed=seed)
    stamp = datetime.datetime.now().strftime("%Y-%m-%d_%H-%M-%S")
    log_dir = os.path.join(task_dir, stamp + (f"_{args.run_name}" if args.run_name else ""))

    env = HexapodEnv(env_cfg, device=device)
    train_cfg = task.train.rsl_rl_dict()
    train_cfg["run_name"] = args.run_name
    runner = HexwarpRunner(env, train_cfg, log_dir=log_dir if rank == 0 else None, device=device)
    runner.describe(task.name, task.env)  # rank 0's config: every rank resumes from rank 0's checkpoints
    runner.requested_iterations = requested

    def write_params(folder: str) -> None:
        from hexwarp.provenance import write_provenance

        params = os.path.join(folder, "params")
        os.makedirs(params, exist_ok=True)
        with open(os.path.join(params, "env.json"), "w") as f:
            json.dump(to_dict(env_cfg), f, indent=2)
        with open(os.path.join(params, "train.json"), "w") as f:
            json.dump({"task": task.name, "device": device, "world_size": world,
                       "total_envs": env_cfg.num_envs * world, "agent": to_dict(task.train), "rsl_rl": train_cfg,
                       "resumed_from": resume_path, "argv": sys.argv}, f, indent=2)
        write_provenance(params, device)

    runner.run_folder_callbacks.append(write_params)
    if rank == 0:
        print(f"[hexwarp] task {task.name}: {env_cfg.num_envs} envs x {world} process(es) on {device}, "
              f"{iterations} iterations, logging to {log_dir}")
    if resume_path:
        runner.load(resume_path)
        print(f"[hexwarp] resumed from {resume_path} (iteration {runner.current_learning_iteration})")
    if args.video and rank == 0:
        from hexwarp.video import attach_training_video

        attach_training_video(runner, env_cfg, log_dir, args.video_interval, seconds=args.video_length, title=task.name)
    runner.learn(num_learning_iterations=iterations, init_at_random_ep_len=not resume_path, deadline=deadline)
    _report_stop(runner, args, started)
    return runner, log_dir


def _agent_overrides(args: argparse.Namespace) -> dict:
    """--agent pairs, then the dedicated flags (which win: they are the documented way to set them)."""
    overrides = parse_agent_overrides(args.agent)
    flags = {"save_interval": args.save_interval, "experiment_name": args.experiment_name, "logger": args.logger}
    overrides.update({k: v for k, v in flags.items() if v is not None})
    return overrides


def _report_stop(runner, args: argparse.Namespace, started: float) -> None:
    if runner.stop_reason is None:
        return
    saved = f"saved {runner.stopped_checkpoint}" if runner.stopped_checkpoint else "nothing saved on this rank"
    if runner.stop_reason == "wall time":
        elapsed = time.monotonic() - started
        over = (f"; the limit was passed by {elapsed - args.max_wall_time:.0f} s (one iteration always runs): "
                f"give more time" if elapsed > args.max_wall_time else "")
        print(f"[hexwarp] stopped after iteration {runner.current_learning_iteration} before the wall-time limit "
              f"of {args.max_wall_time:g} s ({elapsed:.0f} s used); {saved}; the same command with --resume "
              f"continues{over}")
    else:
        print(f"[hexwarp] stopped by {runner.stop_reason} after iteration {runner.current_learning_iteration}; "
              f"{saved}; --resume continues")


def cli(started: float | None = None, prog: str = PROG) -> None:
    """The command line (this module's and the checkout's train.py): a user error is one
    ``PROG: error: ...`` line and exit status 2. `started` is when the process began (--max_wall_time)."""
    run_main(lambda: main(started=started, prog=prog), prog=prog)


if __name__ == "__main__":
    cli(_STARTED)
