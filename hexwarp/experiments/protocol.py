"""The paper's experimental protocol as data, and the commands that carry it out.

    hexwarp protocol --dry_run                       # the plan: trainings, K, hours
    hexwarp protocol                                 # paper scale, run it
    hexwarp protocol --max_wall_time 3000            # a time-limited job: repeat it
    hexwarp protocol --seeds 2 --iterations 300      # reduced scale
    hexwarp protocol --seeds_together 1              # one seed per training process
    hexwarp protocol --pipeline                      # each process's seeds as two pipelined halves

Training: every trained method (cpg_rl, foot_rl) x reward set (reward1, reward2) x ground (flat,
rough) x seed runs ``hexwarp train --task T --seed k --run_name seed<k>``, K of them at a
time on one device (K from the device's memory, ``--concurrent`` overrides; one at a time on a CPU),
each a child process with its output in ``<log_root>/protocol/<task>_seed<k>.log``. Then one command
per figure: learning curves for Figs. 4, 6 and 8 (``curves``), the per-terrain success rate for
Fig. 7 (``success-eval``, once on the training map's seed and once on a held-out terrain seed) and
the gait quality for Fig. 8 (``gait-eval``).

``--seeds_together G`` (default 4; 1 for the above) trains up to G seeds of a task in one process instead, ``python -m
hexwarp.train --task T --seeds k1 k2 ...`` on one env of G x N robots (one learner per seed; folders
``<stamp>_seed<k>`` as before), which uses a GPU far better than K processes do. A task's unfinished
seeds go together only when they are at the same progress (their newest checkpoint, or none), by seed
(:mod:`hexwarp.experiments.groups`); a G above the scale's seed count just puts all of them in one
process. Each group logs to ``<log_root>/protocol/<task>_seed<k1>-<k2>-....log``, K groups at a time
(K by G x one training's memory), and the dry run prices a group with the bench's rows of G seeds
together (``hexwarp bench --seeds_together G``).

Records: a finished training is kept in the repository under ``--records_root`` (default
``policies/<scale>``; none with a ``--log_root`` of your own unless named): per seed its slim actor and
params, per task a curve table, per seed a ``--runs_csv`` row (:mod:`hexwarp.experiments.records`). A
recorded training is done, whatever the logs hold, and the figures read the records, so a checkout holds the
paper's results without its logs; ``--dry_run`` lists per task what is recorded and the GPU-minutes left.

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
prices them only with bench rows measured with the same settings (``hexwarp bench --agent``).

Which runs each figure draws is our reading of the paper (Fig. 4 flat curves, Fig. 6 rough
curves, Fig. 7 success on rough terrain, Fig. 8 the simplified reward2 against reward1); it is
written down once, in :func:`hexwarp.experiments.paper.figure_commands`. Each scale logs to its own folder
(``logs/<scale>/``) so that curves never mix runs of two scales.
"""

from __future__ import annotations

import time

_STARTED = time.monotonic()  # --max_wall_time counts from here (python -m), before the imports

import argparse  # noqa: E402
import os  # noqa: E402
import re  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
from collections.abc import Callable, Sequence  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from functools import partial  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import IO  # noqa: E402

from hexwarp.cli import VERBOSE_ENV  # noqa: E402
from hexwarp.experiments.groups import SeedGroup, group_trainings  # noqa: E402
# the protocol's data and its plan, also importable from here (the command's module)
from hexwarp.experiments.paper import (HELD_OUT_TERRAIN_SEED, PAPER_SCALE, Protocol, build_protocol, format_command,  # noqa: E402
                                       has_finished_run, make_scale, newest_checkpoint, override_notes, resume_argv,
                                       training_runs)
from hexwarp.experiments.trainings import GROUNDS, REWARD_SETS, TRAINED_METHODS, TrainingRun, task_name
from hexwarp.experiments.plan import (DEFAULT_CARD, DEFAULT_RATES, PROCESS_OVERHEAD_BYTES,  # noqa: E402
                                      UNMEASURED_BYTES_PER_ENV, DeviceInfo, Measurement, PlanRow, check_card,
                                      choose_concurrency, concurrent_hours, find_rate, format_plan, load_measurements,
                                      physics_settings, plan_rows, probe_device, process_bytes, training_bytes)
from hexwarp.experiments.records import RecordError, SeedRecord, record_runs  # noqa: E402

__all__ = [
    "GROUNDS", "HELD_OUT_TERRAIN_SEED", "PAPER_SCALE", "REWARD_SETS", "TRAINED_METHODS", "Protocol", "TrainingRun",
    "build_protocol", "format_command", "has_finished_run", "make_scale", "newest_checkpoint", "resume_argv",
    "task_name", "training_runs", "PROCESS_OVERHEAD_BYTES", "UNMEASURED_BYTES_PER_ENV", "DeviceInfo", "Measurement",
    "choose_concurrency", "concurrent_hours", "find_rate", "load_measurements", "physics_settings", "plan_rows",
    "process_bytes", "training_bytes", "EXIT_UNFINISHED", "TrainingReport", "run_trainings", "training_log",
    "group_log", "parse_args", "main"]

PROTOCOL_RESERVE_S = 2.0
"""Seconds of ``--max_wall_time`` kept for the protocol itself after its last training has exited."""
DEFAULT_MIN_CHILD_TIME_S = 120.0
"""A training is not started with less time left: a start on a GPU (imports, env build, kernel load)
takes tens of seconds and train.py keeps 10 s of its limit for its exit."""
EXIT_UNFINISHED = 75
"""Exit status while trainings or figures are left for a rerun (EX_TEMPFAIL: try again)."""
DEFAULT_SEEDS_TOGETHER = 4
"""A task's seeds per training process by default: the paper's four, x1.46 the rate of one seed per process
on an H100 (docs/performance.md) and how the records in policies/paper were trained."""
"""Exit status while trainings or figures are left for a rerun (EX_TEMPFAIL: try again)."""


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
                     partial(g.command, python, log_root, num_envs, device, protocol.pipeline))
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
        if protocol.finished(run):
            report.finished.append(_seed_label(run))
            print(f"skip {_seed_label(run)}: {'recorded' if protocol.recorded(run) else 'finished'}", flush=True)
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


def figures_of(protocol: Protocol, task: str) -> str:
    """The figures whose commands read ``task``'s runs, as docs/runs.csv names them (``fig6;fig7``)."""
    uses = re.compile(rf"(?<![\w]){re.escape(task)}(?=[/:])")
    labels = [step.label.split("_")[0] for step in protocol.figures if any(uses.search(arg) for arg in step.argv)]
    return ";".join(dict.fromkeys(labels))


def record_trainings(protocol: Protocol, runs_csv: str | None) -> list[SeedRecord]:
    """Record every training that finished in the logs and is not recorded yet (records.py): its slim actor and
    params, its curves in the task's table, its runs.csv row."""
    done: list[SeedRecord] = []
    if protocol.records_root is None:
        return done
    by_task: dict[str, list[TrainingRun]] = {}
    for run in protocol.training:
        if not protocol.recorded(run) and has_finished_run(protocol.log_root, run):
            by_task.setdefault(run.task, []).append(run)
    if not by_task:
        return done
    # the figures a task feeds are those of the whole protocol at this scale, not only of the subset run here
    whole = build_protocol(protocol.scale, log_root=protocol.log_root, out_dir=protocol.out_dir,
                           records_root=protocol.records_root)
    for task, runs in by_task.items():
        folders = sorted({d for run in runs for d in (Path(protocol.log_root) / task).glob(f"*_{run.run_name}")})
        records, _ = record_runs(folders, protocol.records_root, runs[0].iterations, runs_csv=runs_csv,
                                 figure=figures_of(whole, task))
        for record in records:
            print(f"recorded {task} seed{record.seed}: {protocol.records_root}/{task}/{record.name}", flush=True)
        done += records
    return done


def format_records(protocol: Protocol, rows: Sequence[PlanRow]) -> str:
    """Per task: recorded (done), or what is left and its GPU-minutes at the plan's rates."""
    lines = [f"records ({protocol.records_root}): a recorded training is done; the figures read the records"]
    minutes_left, unpriced = 0.0, 0
    for task in dict.fromkeys(r.run.task for r in rows):
        task_rows = [r for r in rows if r.run.task == task]
        recorded = [r.run.seed for r in task_rows if protocol.recorded(r.run)]
        left = [r for r in task_rows if r.iterations_left]
        seeds = ",".join(map(str, recorded))
        if not left:
            state = (f"done: seeds {seeds} recorded" if len(recorded) == len(task_rows) else
                     f"done: seeds {seeds or '-'} recorded, the others finished in {protocol.log_root} (to record)")
        else:
            minutes = [r.hours * 60 for r in left if r.hours is not None]
            minutes_left += sum(minutes)
            unpriced += len(left) - len(minutes)
            cost = f"{sum(minutes):.1f} GPU-minutes" if len(minutes) == len(left) else "no measured rate"
            state = (f"missing: {len(left)} of {len(task_rows)} trainings "
                     f"(seeds {','.join(str(r.run.seed) for r in left)}), {cost}")
        lines.append(f"  {task:<32} {state}")
    lines.append(f"left: {minutes_left:.1f} GPU-minutes of PPO iterations"
                 + (f" (+ {unpriced} trainings without a measured rate)" if unpriced else ""))
    return "\n".join(f"# {line}" for line in lines)


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="hexwarp protocol", description=__doc__,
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
    parser.add_argument("--records_root", default=None,
                        help="where finished trainings are kept (slim actors, params, curve tables; a recorded "
                             "training is done and the figures read it; default: policies/<scale name>, or none "
                             "with a --log_root of your own: its runs are then only in the logs)")
    parser.add_argument("--runs_csv", default="docs/runs.csv",
                        help="the run table that gets a row per recorded seed (default docs/runs.csv)")
    parser.add_argument("--out_dir", default=None, help="default: figures/<scale name>")
    parser.add_argument("--device", default=None, help="device of every command (default: train.py's, a GPU if any)")
    parser.add_argument("--python", default=sys.executable, help="interpreter for the commands")
    parser.add_argument("--stage", choices=("all", "train", "figures"), default="all")
    parser.add_argument("--concurrent", type=int, default=None, metavar="K",
                        help="trainings (with --seeds_together: processes) at a time (default: as many as the "
                             "device's memory holds, by the bench's measured memory per env; 1 on a CPU)")
    parser.add_argument("--seeds_together", type=int, default=None, metavar="G",
                        help="train up to G seeds of a task in one process (train.py --seeds, one env of G x N "
                             "robots), seeds of the same progress only; a G above the seed count puts them all in "
                             f"one (default {DEFAULT_SEEDS_TOGETHER}: the paper's four seeds of a task in one "
                             "process, as its records were trained; 1: one seed per process)")
    parser.add_argument("--pipeline", action="store_true",
                        help="train each group of seeds as two pipelined halves (train.py --pipeline: an env per "
                             "half, each half's update beside the other's collection); the plan prices it at the "
                             "one-env rates")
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
                        help=f"use the rates of a card whose name contains this (case aside), one the --rates files "
                             f"hold (default: this machine's GPU, else {DEFAULT_CARD})")
    parser.add_argument("--skip_finished", action="store_true",
                        help="accepted for older command lines: finished trainings are always skipped and "
                             "unfinished ones resumed from their newest checkpoint")
    parser.add_argument("--dry_run", action="store_true", help="print the plan and the commands, run nothing")
    parser.add_argument("--verbose", action="store_true",
                        help="Warp's line of every kernel module it loads, in every command this runs (hidden by "
                             f"default; the commands get {VERBOSE_ENV}=1)")
    args = parser.parse_args(argv)
    args.seeds_together_given = args.seeds_together is not None  # the clamp to the seeds is said only then
    if args.seeds_together is None:
        args.seeds_together = DEFAULT_SEEDS_TOGETHER
    if args.pipeline and args.seeds_together < 2:
        parser.error(f"--pipeline needs --seeds_together >= 2 (got {args.seeds_together}): it splits a process's "
                     f"seeds into two halves")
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
    if args.verbose:  # every command started from here (training and evaluation alike) reads it
        os.environ[VERBOSE_ENV] = "1"
    try:
        scale = make_scale(args.seeds, args.iterations, num_envs=args.num_envs, robots_per_cell=args.robots_per_cell,
                           env=args.env, agent=args.agent)
        protocol = build_protocol(scale, methods=args.methods, rewards=args.rewards, grounds=args.grounds,
                                  log_root=args.log_root, out_dir=args.out_dir, python=args.python,
                                  device=args.device, seeds_together=args.seeds_together, pipeline=args.pipeline,
                                  records_root=args.records_root or (None if args.log_root else f"policies/{scale.name}"))
        rates = args.rates if args.rates is not None else (
            [os.path.relpath(DEFAULT_RATES)] if DEFAULT_RATES.is_dir() else [])
        measurements = load_measurements(rates)
        if args.card is not None:  # one that matches no file would leave every rate '-' without a word
            check_card(measurements, args.card, rates)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"# scale {scale.name}: {len(protocol.training)} trainings (seeds {list(scale.seeds)}, "
          f"{scale.flat_iterations} flat / {scale.rough_iterations} rough iterations"
          f"{''.join(', ' + note for note in override_notes(scale))}), "
          f"{len(protocol.figures)} figure commands; logs {protocol.log_root}, figures {protocol.out_dir}")
    if args.seeds_together_given and args.seeds_together > protocol.seeds_together:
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
        if protocol.records_root:
            print(format_records(protocol, rows), flush=True)
        if args.dry_run:
            for step in protocol.steps():
                if step.run is not None:
                    print(format_command(step.argv))
        else:
            in_groups = f" in {len(processes)} processes of up to {protocol.seeds_together} seeds" if together else ""
            print(f"# {len(pending)} of {len(rows)} trainings to run{in_groups}, K = {k} at a time ({why})", flush=True)
            deadline = started + args.max_wall_time if args.max_wall_time else None
            report = run_trainings(protocol, k, deadline=deadline, min_child_time=args.min_child_time)
            try:
                record_trainings(protocol, args.runs_csv)
            except (RecordError, OSError) as error:
                print(f"error: recording: {error}", file=sys.stderr)
                return 1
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


def cli(argv: Sequence[str] | None = None) -> None:
    """The command line (`hexwarp protocol`); --max_wall_time counts from this module's import."""
    try:
        sys.exit(main(argv, started=_STARTED))
    except BrokenPipeError:  # `--dry_run | head`: the reader has all it wanted; no traceback
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # Python's flush at exit fails else
        sys.exit(1)


if __name__ == "__main__":
    cli()
