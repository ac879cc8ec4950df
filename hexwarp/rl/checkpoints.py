"""Checkpoint files by name: rsl_rl's ``model_<it>.pt``, the runner's ``model_<it>_interrupted.pt``, and
the run folders that hold them (found and ordered here; created by :mod:`hexwarp.files`).

Kept free of torch and rsl_rl imports, so light tools (the experiment protocol) can read run folders.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

INTERRUPTED_SUFFIX = "_interrupted.pt"
_STAMPED = re.compile(r"^(\d{4}-\d\d-\d\d_\d\d-\d\d-\d\d)(?:-(\d+))?(.*)$", re.S)


class CheckpointNotFoundError(FileNotFoundError):
    """No run folder or checkpoint where the command looked (the message says where and what exists)."""


def is_checkpoint_name(name: str) -> bool:
    if not (name.startswith("model_") and name.endswith(".pt")):
        return False
    head = name[len("model_"):-len(".pt")]
    number, _, rest = head.partition("_")
    return number.isdigit() and rest in ("", "interrupted")


def checkpoint_iteration(path: str | Path) -> int:
    """The iteration ``it`` of ``model_<it>.pt`` or ``model_<it>_interrupted.pt``: it holds iterations 0..it."""
    name = Path(path).name
    if not is_checkpoint_name(name):
        raise ValueError(f"{name!r} is not a checkpoint name (model_<it>.pt or model_<it>_interrupted.pt)")
    return int(name[len("model_"):-len(".pt")].split("_")[0])


def _order(name: str) -> tuple[int, bool]:
    # an interrupted and a regular checkpoint of one iteration hold the same state; the interrupted one
    # also says that its command stopped early, which a resume uses to finish that command's plan
    return checkpoint_iteration(name), name.endswith(INTERRUPTED_SUFFIX)


def checkpoints_in(run_dir: str | Path) -> list[str]:
    """Checkpoint file names in a run folder, oldest iteration first."""
    try:
        names = os.listdir(run_dir)
    except (FileNotFoundError, NotADirectoryError):
        return []
    return sorted((n for n in names if is_checkpoint_name(n) and os.path.isfile(os.path.join(run_dir, n))), key=_order)


def runs_with_checkpoints(task_dir: str | Path) -> list[str]:
    """Run folder names under ``task_dir`` that hold at least one checkpoint, oldest first (by name,
    :func:`run_order_key`).

    Folders without one (a start that failed before its first checkpoint) are skipped, so they never
    shadow the newest real run.
    """
    if not os.path.isdir(task_dir):
        return []
    return sorted((d for d in os.listdir(task_dir) if os.path.isdir(os.path.join(task_dir, d))
                   and checkpoints_in(os.path.join(task_dir, d))), key=run_order_key)


def run_order_key(name: str) -> tuple[str, int, str]:
    """Run folders oldest first: by name, except that ``<stamp>-<k>`` (the k-th run that took the same
    stamp, see :func:`claim_run_folders`) comes after ``<stamp>`` whatever the run names after them."""
    stamped = _STAMPED.match(name)
    if stamped is None:
        return name, 0, ""
    return stamped.group(1), int(stamped.group(2) or 1), stamped.group(3)


def find_checkpoint(task_dir: str | Path, load_run: str = "-1", checkpoint: int = -1) -> str:
    """legged_gym's resolution: the newest run folder that holds a checkpoint and its newest
    ``model_<it>[_interrupted].pt``, unless named. Raises CheckpointNotFoundError saying what exists."""
    task_dir = str(task_dir)
    runs = runs_with_checkpoints(task_dir)
    if load_run in ("-1", ""):
        if not runs:
            raise CheckpointNotFoundError(f"no run with a checkpoint under {task_dir}")
        run = runs[-1]
    else:
        run = load_run
    run_dir = os.path.join(task_dir, run)
    if not os.path.isdir(run_dir):
        raise CheckpointNotFoundError(f"run {run!r} not found under {task_dir}; runs with a checkpoint: {runs}")
    models = checkpoints_in(run_dir)
    if not models:
        raise CheckpointNotFoundError(f"no model_*.pt in {run_dir}")
    if checkpoint == -1:
        return os.path.join(run_dir, models[-1])
    for name in (f"model_{checkpoint}{INTERRUPTED_SUFFIX}", f"model_{checkpoint}.pt"):
        if os.path.isfile(os.path.join(run_dir, name)):
            return os.path.join(run_dir, name)
    raise CheckpointNotFoundError(f"{os.path.join(run_dir, f'model_{checkpoint}.pt')} does not exist; "
                                  f"checkpoints: {models}")


def member_checkpoints(task_dir: str | Path, run_suffix: str) -> dict[int, str]:
    """iteration -> checkpoint path over the run folders ``*_<run_suffix>`` of ``task_dir``; of two files of
    one iteration the newer folder's (:func:`run_order_key`) wins, and in one folder the interrupted one (see _order)."""
    found: dict[int, str] = {}
    for run in runs_with_checkpoints(task_dir):
        if run.endswith(f"_{run_suffix}"):
            for name in checkpoints_in(os.path.join(task_dir, run)):
                found[checkpoint_iteration(name)] = os.path.join(str(task_dir), run, name)
    return found


def newest_member_checkpoint(task_dir: str | Path, run_suffix: str) -> tuple[str, int] | None:
    """(path, iteration) of the newest checkpoint over the run folders ``*_<run_suffix>`` (the rule of
    :func:`member_checkpoints`), or None when there is none."""
    found = member_checkpoints(task_dir, run_suffix)
    if not found:
        return None
    iteration = max(found)
    return found[iteration], iteration


def find_group_checkpoints(task_dir: str | Path, run_suffixes: list[str], checkpoint: int = -1) -> tuple[int, list[str]]:
    """(iteration, one path per member) for resuming a training of several seeds in one process
    (``train.py --seeds``): the newest iteration that every member's run folders ``*_<suffix>`` hold, or
    ``checkpoint``. A save of the group that a crash cut short leaves some members one checkpoint ahead:
    they go back to the last iteration all of them saved, so the members stay in step."""
    per_member = [member_checkpoints(task_dir, suffix) for suffix in run_suffixes]
    missing = [s for s, found in zip(run_suffixes, per_member) if not found]
    if missing:
        raise CheckpointNotFoundError(f"no run *_{missing[0]} with a checkpoint under {task_dir}")
    common = set.intersection(*(set(found) for found in per_member))
    if checkpoint != -1:
        if checkpoint not in common:
            raise CheckpointNotFoundError(f"iteration {checkpoint} is not saved by every one of "
                                          f"{', '.join(run_suffixes)} under {task_dir}; common: {sorted(common)}")
        iteration = checkpoint
    elif not common:
        raise CheckpointNotFoundError(f"{', '.join(run_suffixes)} under {task_dir} share no checkpoint iteration "
                                      f"(each: {[max(found) for found in per_member]})")
    else:
        iteration = max(common)
    return iteration, [found[iteration] for found in per_member]
