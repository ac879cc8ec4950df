"""Train a hexwarp task with rsl_rl PPO (legged_gym-style command line and log layout).

    hexwarp train --task hexapod_rough         # or, in a checkout: python train.py ...
    hexwarp train --task hexapod_flat --num_envs 4096 --max_iterations 1000 --seed 1
    hexwarp train --task hexapod_flat --resume --load_run -1 --checkpoint -1
    hexwarp train --task hexapod_rough --max_wall_time 3000 [--resume]   # a time-limited job, repeated
    hexwarp train --task hexapod_flat --agent learning_rate=3e-4 --agent num_mini_batches=8
    hexwarp train --task hexapod_flat --env cpg.gait=tetrapod --experiment_name tetrapod
    hexwarp train --task hexapod_flat --print_config      # the resolved env + PPO config, then exit
    hexwarp train --task hexapod_rough --seeds 1 2 3 4 [--resume]   # 4 seeds in one process

Logs go to logs/<experiment_name>/<YYYY-mm-dd_HH-MM-SS>[_<run_name>]/ (the experiment name is the task's
unless --experiment_name gives one; TensorBoard events, or W&B with --logger wandb, model_<it>.pt,
params/{env,train,provenance}.json), created with the first logged iteration and never one that exists: a
run started in the same second with the same names gets <stamp>-2[_<run_name>]/. The names and the log
root are checked before anything is built (one folder name each, within the file system's name limit; a
folder this command can write in). Without a GPU it runs on the CPU with small defaults that show
progress in minutes.

SIGTERM or Ctrl-C stops after the iteration in flight and saves model_<it>_interrupted.pt (exit
status 128 + signal); --max_wall_time S does the same before S seconds have passed (exit status 0).
--resume from an interrupted checkpoint carries on to the final iteration that the interrupted
command was to reach (unless --max_iterations names another count: then that many more, as from a
regular checkpoint). A resume checks the checkpoint's task and env config against this command,
and trains on the run's own PPO and network settings (its params/train.json; --agent overrides one).

--seeds S1 S2 ... trains one policy per seed in one process, on one env of len(seeds) x num_envs
robots (each seed its own block of num_envs), which uses a GPU far better than as many processes. Each
seed logs to its own <stamp>[_<run_name>]_seed<S>/ folder; --resume continues every seed from the
newest iteration all of them saved. The seeds share the env's random streams: seed S trained this way
is an independent training, but not the numbers of --seed S alone. --pipeline splits the seeds into two
halves, each on an env of its own, and queues each half's PPO update beside the other half's collection
(bench --overlap_probe measures whether a GPU gains from it); a resume of such a group repeats --pipeline.
"""

from __future__ import annotations

import time

_STARTED = time.monotonic()  # --max_wall_time counts from here (python -m), before the slow imports

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402
from typing import Any  # noqa: E402

from hexwarp import files  # noqa: E402
from hexwarp.cli import (CliError, add_verbose_flag, check_folder_name, check_logger, check_path_fits,  # noqa: E402
                         check_writable_folder, checked_resume, checkpoint_number, choose_device, configure_cpu_threads,
                         configure_warp, experiment_dir, holds_tracked_files, parse_agent_overrides, parse_overrides,
                         positive_float, positive_int, print_config, resolve_task, run_main, signals_as_interrupts,
                         stored_agent_config)
from hexwarp.config_check import field_ranges  # noqa: E402
from hexwarp.envs.config import EnvCfg, to_dict  # noqa: E402
from hexwarp.files import MAX_FOLDER_CLAIMS, atomic_write, claim_run_folders, remove_orphan_temp_files  # noqa: E402
from hexwarp.rl.checkpoints import INTERRUPTED_SUFFIX, find_checkpoint, find_group_checkpoints  # noqa: E402
from hexwarp.tasks import TASKS, Task  # noqa: E402

CPU_DEFAULT_NUM_ENVS = 32
CPU_DEFAULT_MAX_ITERATIONS = 50
# the longest file name a run folder gets: TensorBoard's events.out.tfevents.<time>.<host>.<pid>.<n> (a 64-byte
# host name) or model_<it>_interrupted.pt
RUN_FILE_NAME_BYTES = 128


def exit_reserve_s(max_wall_time: float) -> float:
    """Seconds of --max_wall_time kept for the interpreter's exit after the last checkpoint: tearing
    down torch, Warp and Newton took 4-5 s on a busy CPU (measured), more than a tight limit
    can lose; 2 % of long limits, at least 10 s and at most 60 s."""
    return min(max(10.0, 0.02 * max_wall_time), 60.0)


PROG = "hexwarp train"
SEEDS = field_ranges(EnvCfg)["seed"]  # the valid seeds (an Interval)


class RunFolderClaim:
    """The run folders of one command (one per seed of --seeds), created together and exclusively
    (:func:`hexwarp.files.claim_run_folders`) when the first of them opens: a training started
    beside it in the same second with the same names gets ``<stamp>-2...``, never a shared folder."""

    def __init__(self, parent: str, stamp: str, suffixes: list[str]) -> None:
        self.parent, self.stamp, self.suffixes = parent, stamp, suffixes
        self.folders: list[str] | None = None

    @property
    def wanted(self) -> list[str]:
        return [os.path.join(self.parent, self.stamp + suffix) for suffix in self.suffixes]

    def folder(self, member: int) -> str:
        if self.folders is None:
            self.folders = claim_run_folders(self.parent, self.stamp, self.suffixes)
            if self.folders != self.wanted:
                print(f"[hexwarp] {', '.join(self.wanted)} taken by another run started in the same second: "
                      f"logging to {', '.join(self.folders)}")
        return self.folders[member]


@dataclasses.dataclass(frozen=True)
class TrainRequest:
    """One training command as parsed, the only thing the pipeline's stages read (argparse's namespace is
    not passed on). The --env/--agent pairs are kept as given (a printed resume command repeats them) and
    parsed in :func:`prepare`, where a bad pair is the command's first error."""

    task: str
    num_envs: int | None
    max_iterations: int | None
    seed: int | None
    seeds: tuple[int, ...] | None
    pipeline: bool
    device: str | None
    resume: bool
    load_run: str
    checkpoint: int
    allow_config_change: bool
    run_name: str | None
    experiment_name: str | None
    log_root: str
    save_interval: int | None
    max_wall_time: float | None
    distributed: bool
    video: bool
    video_interval: int
    video_length: float
    env: tuple[str, ...]
    agent: tuple[str, ...]
    logger: str | None
    print_config: bool
    verbose: bool


@dataclasses.dataclass(frozen=True)
class TrainingPlan:
    """What :func:`prepare` made of a request before anything is built: the task, where it runs, one member
    per seed (its env config and run-folder suffix) and what each resumes from."""

    task: Task
    device: str
    rank: int
    world: int
    task_dir: str
    seeds: list[int] | None
    members: list[tuple[EnvCfg, str]]
    resume_paths: list[str | None]
    iterations: int
    requested: int
    deadline: float | None


def parse_args(argv: list[str] | None = None, prog: str = PROG) -> TrainRequest:
    p = argparse.ArgumentParser(prog=prog, description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="hexapod_flat", help=f"one of: {', '.join(sorted(TASKS))}")
    p.add_argument("--num_envs", type=positive_int, default=None,
                   help=f"default: the task's ({CPU_DEFAULT_NUM_ENVS} on a CPU)")
    p.add_argument("--max_iterations", type=positive_int, default=None,
                   help=f"default: the task's ({CPU_DEFAULT_MAX_ITERATIONS} on a CPU)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--seeds", type=int, nargs="+", default=None, metavar="S",
                   help="train one policy per seed in this process, each on its own --num_envs robots of one "
                        "shared env (folders <stamp>_seed<S>; not with --seed, --distributed, --video, --load_run)")
    p.add_argument("--pipeline", action="store_true",
                   help="with --seeds (2 or more): train them as two halves, each on an env of its own, each half's "
                        "PPO update queued beside the other half's collection (on CUDA on a side stream)")
    p.add_argument("--device", default=None, help="cuda:0, cpu, ... (default: cuda if available)")
    p.add_argument("--headless", action="store_true", help="accepted for legged_gym compatibility (always headless)")
    p.add_argument("--resume", action="store_true", help="resume from --load_run/--checkpoint")
    p.add_argument("--load_run", default="-1",
                   help="run folder name under <log_root>/<experiment_name>/, or -1 for the newest that holds "
                        "a checkpoint")
    p.add_argument("--checkpoint", type=checkpoint_number, default=-1, help="iteration to load, -1 for the newest")
    p.add_argument("--allow_config_change", action="store_true",
                   help="resume although the task or env config differs from the checkpoint's")
    p.add_argument("--run_name", default=None, help="appended to the run folder's name: <stamp>_<run_name>")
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
    add_verbose_flag(p)
    args = vars(p.parse_args(argv))
    del args["headless"]  # accepted for legged_gym's command lines; always headless
    return TrainRequest(**{**args, "seeds": tuple(args["seeds"]) if args["seeds"] else None,
                           "env": tuple(args["env"]), "agent": tuple(args["agent"])})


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


def _iterations(request: TrainRequest, default: int, checkpoint: dict | None,
                path: str | None) -> tuple[int, int]:
    """(iterations this command runs, the count its command asked for); see the module docstring."""
    if checkpoint is None or not path.endswith(INTERRUPTED_SUFFIX):
        return default, default
    plan = ((checkpoint.get("infos") or {}).get("hexwarp") or {}).get("plan")
    if not plan or (request.max_iterations is not None and request.max_iterations != plan["requested"]):
        return default, default
    left = plan["end"] - (checkpoint["iter"] + 1)
    print(f"[hexwarp] continuing the interrupted command to its final iteration {plan['end'] - 1} ({left} left)")
    return left, plan["requested"]


def check_seeds(request: TrainRequest) -> list[int] | None:
    """The --seeds list, checked: distinct, in the seed range, and none of the options one process of
    one seed needs."""
    if request.seeds is None or len(request.seeds) < 2:
        if request.pipeline:
            raise CliError("--pipeline: needs --seeds with two seeds or more (it interleaves two halves of them)")
    if request.seeds is None:
        return None
    if len(set(request.seeds)) != len(request.seeds):
        raise CliError(f"--seeds {' '.join(map(str, request.seeds))}: each seed once")
    outside = [s for s in request.seeds if s not in SEEDS]
    if outside:
        raise CliError(f"--seeds {' '.join(map(str, request.seeds))}: {outside[0]} is not a seed (an int in {SEEDS})")
    for flag, given in (("--seed", request.seed is not None), ("--distributed", request.distributed),
                        ("--video", request.video), ("--load_run", request.load_run not in ("-1", ""))):
        if given:
            raise CliError(f"--seeds with {flag}: not supported (--seeds names every seed and resumes each "
                           f"from its own newest <stamp>_seed<S> folder)")
    return list(request.seeds)


def run(request: TrainRequest, started: float | None = None):
    """Build env + runner, train, and return (runner, log_dir) (tests and torchrun workers use this);
    with --print_config, print the resolved config and return (None, None); with --seeds, the first
    seed's runner and folder (:func:`run_seeds` returns all)."""
    runners, log_dirs = run_seeds(request, started)
    return (runners[0], log_dirs[0]) if runners else (None, None)


def run_seeds(request: TrainRequest, started: float | None = None) -> tuple[list, list[str]]:
    """What :func:`run` does, returning every seed's runner and log folder (one unless --seeds): the pipeline
    request -> plan (task, checks, resume: no torch yet) -> env -> runners -> learn -> report."""
    started = time.monotonic() if started is None else started
    with signals_as_interrupts():  # a SIGTERM before the runners take the signals over: one line, nothing left
        plan = prepare(request, started)
        if plan is None:  # --print_config
            return [], []
        cohorts, runners, claim = build(request, plan)
    from hexwarp.rl.runner import learn_pipelined, learn_together  # torch: only once the plan holds

    for runner in runners:  # Perf/elapsed_s counts from the command, the build and kernel compiles included
        runner.command_started = started
    fresh = not plan.resume_paths[0]
    if len(cohorts) == 2:
        learn_pipelined(cohorts, plan.iterations, init_at_random_ep_len=fresh, deadline=plan.deadline)
    else:
        learn_together(cohorts[0][0], cohorts[0][1], plan.iterations, init_at_random_ep_len=fresh,
                       deadline=plan.deadline)
    _report_stop(runners[0], request, started)
    folders = claim.folders or claim.wanted
    if plan.rank == 0 and runners[0].stop_reason is None:
        print(done_message(request, plan.task.name, folders, plan.iterations, runners[0].current_learning_iteration))
    return runners, folders


def prepare(request: TrainRequest, started: float) -> TrainingPlan | None:
    """Every check a training can fail before it builds anything: the seeds, the names, the task with its
    overrides (before torch is imported), the device and processes, the folders, the checkpoints to resume and
    their configs. None with --print_config (printed here)."""
    deadline = (started + request.max_wall_time - exit_reserve_s(request.max_wall_time)
                if request.max_wall_time else None)
    seeds = check_seeds(request)
    _check_flags(request)
    for flag, name in (("--experiment_name", request.experiment_name), ("--run_name", request.run_name)):
        if name is not None:
            check_folder_name(flag, name)
    agent = _agent_overrides(request)
    env_overrides = parse_overrides(list(request.env))
    # the task's name, keys and values, before torch is imported (choose_device) and the CPU defaults applied
    resolve_task(request.task, num_envs=request.num_envs, max_iterations=request.max_iterations,
                 seed=seeds[0] if seeds else request.seed, env_overrides=env_overrides, agent_overrides=agent)
    device = choose_device(request.device)
    rank, world = int(os.getenv("RANK", "0")), int(os.getenv("WORLD_SIZE", "1"))
    if world > 1 and not request.distributed:
        raise CliError("WORLD_SIZE > 1 (torchrun?) but --distributed was not given")
    if request.distributed and world > 1 and device.startswith("cuda"):
        device = f"cuda:{int(os.getenv('LOCAL_RANK', '0'))}"
    on_cpu = device == "cpu"
    if on_cpu:
        configure_cpu_threads()
    num_envs = request.num_envs or (CPU_DEFAULT_NUM_ENVS if on_cpu else None)
    max_it = request.max_iterations or (CPU_DEFAULT_MAX_ITERATIONS if on_cpu and "max_iterations" not in agent
                                        else None)
    task = resolve_task(request.task, num_envs=num_envs, max_iterations=max_it,
                        seed=seeds[0] if seeds else request.seed, env_overrides=env_overrides,
                        agent_overrides=agent)
    if request.print_config:
        print_config(task, device=device)
        return None
    if not task.trainable:
        raise CliError(f"task {task.name!r} is the plain CPG (nothing to train); replay it with hexwarp play")

    check_logger(task.train.logger)
    task_dir = experiment_dir(request.log_root, task)
    # one member per seed: its env config (its seed, its share of the robots) and run-folder suffix
    member_seeds = seeds or [task.env.seed + rank]  # distinct per rank: different commands, spawn and terrain start
    if member_seeds[0] not in SEEDS:  # rank r trains seed + r
        raise CliError(f"--seed {task.env.seed} with {world} processes: process {rank}'s seed {member_seeds[0]} is "
                       f"not in {SEEDS}; give a smaller --seed")
    suffix = f"_{request.run_name}" if request.run_name else ""
    members = [(dataclasses.replace(task.env, seed=s), f"{suffix}_seed{s}" if seeds else suffix) for s in member_seeds]
    _check_folders(request, task, task_dir, [m[1] for m in members])
    if rank == 0:
        for path in remove_orphan_temp_files(task_dir):
            print(f"[hexwarp] removed {path}, left by a save that did not finish")
    resume_paths: list[str | None] = [None] * len(members)
    checkpoint = None
    if request.resume:
        if seeds:
            _, resume_paths = find_group_checkpoints(task_dir, [m[1].lstrip("_") for m in members],
                                                     request.checkpoint)
        else:
            resume_paths = [find_checkpoint(task_dir, request.load_run, request.checkpoint)]
        for (cfg, _), path in zip(members, resume_paths):
            print(f"[hexwarp] resuming from run {os.path.basename(os.path.dirname(path))}, "
                  f"checkpoint {os.path.basename(path)}")
            checkpoint = checked_resume(path, task.name, cfg if seeds else task.env, request.allow_config_change,
                                        remedy=_resume_remedy(path, seeds))
        task = dataclasses.replace(task, train=_resumed_agent_config(task, resume_paths[0], agent))
    check_batch(task.train, members[0][0].num_envs)
    iterations, requested = _iterations(request, task.train.max_iterations, checkpoint, resume_paths[0])
    return TrainingPlan(task=task, device=device, rank=rank, world=world, task_dir=task_dir, seeds=seeds,
                        members=members, resume_paths=resume_paths, iterations=iterations, requested=requested,
                        deadline=deadline)


def build(request: TrainRequest, plan: TrainingPlan):
    """The env of every member's robots and one runner per member, resumed where the plan says; returns
    (env, runners, the run-folder claim they log through)."""
    configure_warp(request.verbose)
    import torch

    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.rl.runner import EnvGroupView, HexwarpRunner, pipeline_halves

    task, members, seeds, rank = plan.task, plan.members, plan.seeds, plan.rank
    torch.manual_seed(members[0][0].seed)
    claim = RunFolderClaim(plan.task_dir, files.run_stamp(), [m[1] for m in members])
    # one env of every member's robots; with --pipeline one per half of the members
    cuts = [0, pipeline_halves(len(members))[0], len(members)] if request.pipeline else [0, len(members)]
    envs, home = [], []  # home[member] = (its env, its group there)
    for lo, hi in zip(cuts, cuts[1:]):
        wide_cfg = dataclasses.replace(members[lo][0], num_envs=members[lo][0].num_envs * (hi - lo))
        envs.append(HexapodEnv(wide_cfg, device=plan.device, num_groups=hi - lo))
        home += [(envs[-1], group) for group in range(hi - lo)]
    train_cfg = task.train.rsl_rl_dict()
    train_cfg["run_name"] = request.run_name or ""
    runners = []
    for member, ((cfg, _), resume_path) in enumerate(zip(members, plan.resume_paths)):
        if seeds:
            torch.manual_seed(cfg.seed)  # each seed's own initial weights
        env, group = home[member]
        view = EnvGroupView(env, group, cfg) if seeds else env
        runner = HexwarpRunner(view, dict(train_cfg), log_dir=claim.wanted[member] if rank == 0 else None,
                               device=plan.device)
        if rank == 0:
            runner.claim_run_folder = functools.partial(claim.folder, member)
        # rank 0's config: every rank resumes from rank 0's checkpoints
        runner.describe(task.name, cfg if seeds else task.env)
        runner.requested_iterations = plan.requested
        runner.run_folder_callbacks.append(
            _params_writer(task, cfg, plan.device, plan.world, train_cfg, resume_path, seeds,
                           halves=[seeds[lo:hi] for lo, hi in zip(cuts, cuts[1:])] if request.pipeline else None))
        runners.append(runner)
    if rank == 0:
        together = f" x {len(seeds)} seeds in one env" if seeds else ""
        if request.pipeline:
            together = f" x {len(seeds)} seeds in two pipelined envs ({cuts[1]} + {len(seeds) - cuts[1]})"
        print(f"[hexwarp] task {task.name}: {members[0][0].num_envs} envs{together} x {plan.world} process(es) on "
              f"{plan.device}, {plan.iterations} iterations, logging to {', '.join(claim.wanted)}")
    for runner, resume_path in zip(runners, plan.resume_paths):
        if resume_path:
            runner.load(resume_path)
            print(f"[hexwarp] resumed from {resume_path} (iteration {runner.current_learning_iteration})")
    if request.video and rank == 0:
        from hexwarp.tools.video import attach_training_video

        attach_training_video(runners[0], members[0][0], claim.wanted[0], request.video_interval,
                              seconds=request.video_length, title=task.name)
    cohorts = [(runners[lo:hi], env) for (lo, hi), env in zip(zip(cuts, cuts[1:]), envs)]
    return cohorts, runners, claim


def _check_flags(request: TrainRequest) -> None:
    """Flags that would otherwise be ignored without a word, or run something other than asked."""
    if not request.log_root:
        raise CliError("--log_root '': must not be empty (the default is logs)")
    if not request.resume and (request.load_run != "-1" or request.checkpoint != -1):
        flag = f"--load_run {request.load_run}" if request.load_run != "-1" else f"--checkpoint {request.checkpoint}"
        raise CliError(f"{flag} without --resume: it names the run to continue; add --resume, or replay the "
                       f"run with hexwarp play {flag}")
    if request.distributed and "WORLD_SIZE" not in os.environ:
        raise CliError("--distributed: WORLD_SIZE is not set, so this is one process; start one per GPU with "
                       "torchrun --nproc_per_node N train.py ... --distributed")


def check_batch(train: Any, num_envs: int) -> None:
    """Each PPO mini-batch holds at least two transitions: with fewer the advantages' std is not defined and
    the weights turn NaN (or a mini-batch is empty and nothing learns), which would otherwise train on to exit 0."""
    batch = num_envs * train.num_steps_per_env
    if batch < 2 * train.num_mini_batches:
        raise CliError(f"--num_envs {num_envs} x num_steps_per_env {train.num_steps_per_env} = {batch} transitions "
                       f"per update: num_mini_batches {train.num_mini_batches} needs at least "
                       f"{2 * train.num_mini_batches} (2 per mini-batch); give more envs or steps, or fewer "
                       f"mini-batches (--agent num_mini_batches=N)")


RESUME_KEEPS = ("max_iterations", "save_interval", "experiment_name", "logger", "wandb_project")
"""Agent settings a resume takes from its own command; every other one (the PPO maths and the networks) is
the run's, from its params/train.json, unless the resume's --agent names it."""


def _resumed_agent_config(task: Task, path: str, agent: dict) -> Any:
    """The run's PPO settings (its params/train.json), this command's --agent and RESUME_KEEPS on top; the
    settings that differ from the task's are printed, so a resume never trains on other numbers unsaid."""
    stored = stored_agent_config(task, path, agent, keep=RESUME_KEEPS)
    changed = [f"{key} {getattr(stored, key)!r} (the task's {getattr(task.train, key)!r})"
               for key in to_dict(stored) if getattr(stored, key) != getattr(task.train, key)]
    if changed:
        print(f"[hexwarp] resume: the run's PPO settings: {', '.join(changed)}")
    return stored


def _check_folders(request: TrainRequest, task: Task, task_dir: str, suffixes: list[str]) -> None:
    """Before an env is built: the experiment and run folder names fit the file system (with the
    stamp, a same-second tag and the seed suffix), and the log root is a folder this command can write in."""
    check_folder_name("--experiment_name", task.train.experiment_name or task.name, request.log_root)
    # the longest run folder this command can get: its stamp, a same-second tag and the longest suffix
    longest = max((f"{files.run_stamp()}-{MAX_FOLDER_CLAIMS}{suffix}" for suffix in suffixes), key=len)
    if request.run_name:
        check_folder_name("--run_name", request.run_name, task_dir, longest=longest)
    if holds_tracked_files(request.log_root):
        raise CliError(f"--log_root {request.log_root} holds files kept in git (kept policies?): "
                       f"train into another folder, e.g. --log_root logs")
    check_writable_folder("--log_root", task_dir, given=request.log_root)
    check_path_fits("--log_root", task_dir, len(longest.encode()) + 1 + RUN_FILE_NAME_BYTES, given=request.log_root)


def _resume_remedy(path: str, seeds: list[int] | None) -> str:
    """What to give to resume ``path`` as trained: a run of several seeds trained together (its
    params/train.json lists them) resumes with --seeds naming all of them, not with --seed."""
    if not seeds:
        try:
            with open(os.path.join(os.path.dirname(path), "params", "train.json")) as f:
                together = json.load(f).get("seeds_together")
        except (OSError, ValueError, AttributeError):
            together = None
        if together:
            listed = " ".join(map(str, together))
            return (f"it is one of seeds {listed} trained together: resume them with --seeds {listed} and the "
                    f"same --env/--num_envs")
    return "give the same --env/--num_envs/--seed" if not seeds else "give the same --env/--num_envs"


def _params_writer(task, env_cfg, device: str, world: int, train_cfg: dict, resume_path: str | None,
                   seeds: list[int] | None, halves: list[list[int]] | None = None):
    """The run-folder callback that writes params/{env,train,provenance}.json for one seed."""
    def write_params(folder: str) -> None:
        from hexwarp.rl.provenance import write_provenance

        params = os.path.join(folder, "params")
        with atomic_write(os.path.join(params, "env.json")) as f:
            json.dump(to_dict(env_cfg), f, indent=2)
        together = {"seeds_together": seeds} if seeds else {}
        if halves:
            together["pipelined_halves"] = halves
        with atomic_write(os.path.join(params, "train.json")) as f:
            json.dump({"task": task.name, "device": device, "world_size": world,
                       "total_envs": env_cfg.num_envs * world * (len(seeds) if seeds else 1), **together,
                       "agent": to_dict(task.train), "rsl_rl": train_cfg, "resumed_from": resume_path,
                       "argv": sys.argv}, f, indent=2)
        write_provenance(params, device)

    return write_params


def _agent_overrides(request: TrainRequest) -> dict:
    """--agent pairs, then the dedicated flags (which win: they are the documented way to set them)."""
    overrides = parse_agent_overrides(list(request.agent))
    flags = {"save_interval": request.save_interval, "experiment_name": request.experiment_name, "logger": request.logger}
    overrides.update({k: v for k, v in flags.items() if v is not None})
    return overrides


def done_message(request: TrainRequest, task_name: str, folders: list[str], iterations: int,
                 last_iteration: int) -> str:
    """What a finished training says last: where its checkpoints are, and the commands that play it and
    resume it (with the log root, experiment name and config flags this command was given, which a resume
    checks and play would otherwise not find)."""
    import shlex

    where = [f"--experiment_name {shlex.quote(request.experiment_name)}"] if request.experiment_name else []
    if request.log_root != "logs":
        where.append(f"--log_root {shlex.quote(request.log_root)}")
    config = [f"--num_envs {request.num_envs}"] if request.num_envs else []
    config += [f"--env {shlex.quote(pair)}" for pair in request.env]
    config += [f"--agent {shlex.quote(pair)}" for pair in request.agent]
    task = f"--task {task_name}"
    runs = [os.path.basename(folder) for folder in folders]
    saved = f"model_{last_iteration}.pt"
    if request.seeds:
        seeds = " ".join(map(str, request.seeds))
        plays = "; ".join(" ".join(["hexwarp play", task, f"--load_run {shlex.quote(run)}", *where]) for run in runs)
        layout = ["--pipeline"] if request.pipeline else []
        resume = " ".join(["hexwarp train", task, f"--seeds {seeds}", *layout, "--resume", *config, *where])
        return (f"[hexwarp] done: {iterations} iterations x {len(runs)} seeds in "
                f"{', '.join(f + os.sep for f in folders)} ({saved} each); play: {plays}; resume: {resume}")
    if request.seed is not None:
        config.insert(0, f"--seed {request.seed}")
    load = f"--load_run {shlex.quote(runs[0])}"
    play = " ".join(["hexwarp play", task, load, *where])
    resume = " ".join(["hexwarp train", task, "--resume", load, *config, *where])
    return f"[hexwarp] done: {iterations} iterations in {folders[0]}{os.sep} ({saved}); play: {play}; resume: {resume}"


def _report_stop(runner, request: TrainRequest, started: float) -> None:
    if runner.stop_reason is None:
        return
    saved = f"saved {runner.stopped_checkpoint}" if runner.stopped_checkpoint else "nothing saved on this rank"
    if runner.stop_reason == "wall time":
        elapsed = time.monotonic() - started
        over = (f"; the limit was passed by {elapsed - request.max_wall_time:.0f} s (one iteration always runs): "
                f"give more time" if elapsed > request.max_wall_time else "")
        print(f"[hexwarp] stopped after iteration {runner.current_learning_iteration} before the wall-time limit "
              f"of {request.max_wall_time:g} s ({elapsed:.0f} s used); {saved}; the same command with --resume "
              f"continues{over}")
    else:
        print(f"[hexwarp] stopped by {runner.stop_reason} after iteration {runner.current_learning_iteration}; "
              f"{saved}; --resume continues")


def cli(argv: list[str] | None = None, started: float | None = None, prog: str = PROG) -> None:
    """The command line (`hexwarp train` and the checkout's train.py): a user error is one ``PROG: error: ...``
    line and exit status 2. `started` is when the process began (--max_wall_time; default: this module's import)."""
    run_main(lambda: main(argv, started=_STARTED if started is None else started, prog=prog), prog=prog)


if __name__ == "__main__":
    cli()
