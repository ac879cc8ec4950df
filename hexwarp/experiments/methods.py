"""What an evaluation compares: methods named on the command line and their checkpoints (the policies
themselves: hexwarp.rl.policies).

Simulator, torch and rsl_rl imports are deferred to the functions that need them, so the
``hexwarp eval`` CLI can parse its arguments on a machine without Warp.
"""

from __future__ import annotations

import glob
from dataclasses import dataclass
from pathlib import Path


class EvalCliError(Exception):
    """A user-facing problem of an evaluation command; the CLI prints it without a traceback."""


@dataclass(frozen=True)
class MethodSpec:
    """``NAME=TASK[:RUN[:CKPT]]`` of the command line: a method label, its task and checkpoint.

    RUN is a run folder under ``<log_root>/<task>/``, ``-1`` for the newest, or a glob such as
    ``*_seed2`` (the newest match is used); with a ``/`` it is a path to a run folder (or a glob of
    them), e.g. one that train.py's ``--experiment_name`` put elsewhere. CKPT: an iteration or ``-1``.
    """

    method: str
    task: str
    load_run: str = "-1"
    checkpoint: int = -1


def parse_method_spec(spec: str) -> MethodSpec:
    """Split ``NAME=TASK[:RUN[:CKPT]]``; the task must be registered."""
    from hexwarp.tasks import TASKS  # configs only, no simulator

    method, sep, rest = spec.partition("=")
    parts = rest.split(":") if sep else []
    if not method or not parts or not parts[0] or len(parts) > 3:
        raise EvalCliError(f"--methods entry {spec!r} must look like NAME=TASK[:RUN[:CKPT]], "
                           f"e.g. cpg_rl=hexapod_rough:-1:-1")
    task = parts[0]
    if task not in TASKS:
        raise EvalCliError(f"--methods {spec!r}: unknown task {task!r}; valid: {', '.join(sorted(TASKS))}")
    load_run = parts[1] if len(parts) > 1 and parts[1] else "-1"
    try:
        checkpoint = int(parts[2]) if len(parts) > 2 and parts[2] else -1
    except ValueError:
        raise EvalCliError(f"--methods {spec!r}: CKPT must be an iteration number or -1") from None
    return MethodSpec(method, task, load_run, checkpoint)


def resolve_checkpoint(spec: MethodSpec, log_root: str | Path = "logs") -> str | None:
    """The checkpoint file a spec names (None for the plain CPG, which has nothing to load)."""
    from hexwarp.rl.checkpoints import find_checkpoint
    from hexwarp.tasks import get_task

    if not get_task(spec.task).trainable:
        if spec.load_run != "-1" or spec.checkpoint != -1:
            raise EvalCliError(f"{spec.method}: task {spec.task} is the plain CPG; it takes no RUN/CKPT")
        return None
    task_dir = Path(log_root) / spec.task
    run = spec.load_run
    if "/" in run:  # a path to the run folder itself
        task_dir, run = Path(run).parent, Path(run).name
    if any(ch in run for ch in "*?["):
        matches = sorted(Path(p).name for p in glob.glob(str(task_dir / run)) if Path(p).is_dir())
        if not matches:
            raise EvalCliError(f"{spec.method}: no run folder under {task_dir} matches {run!r}")
        run = matches[-1]
    try:
        return find_checkpoint(task_dir, run, spec.checkpoint)
    except FileNotFoundError as error:
        raise EvalCliError(f"{spec.method}: {error}") from None


