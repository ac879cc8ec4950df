"""Checkpoint files by name: rsl_rl's ``model_<it>.pt``, the runner's ``model_<it>_interrupted.pt``,
the run folders that hold them (named, created and ordered here), and the files the tools write:
each through a temp file in its own folder, renamed into place when complete, so a crash, a signal
or a full disk never leaves a truncated file under the final name.

Kept free of torch and rsl_rl imports, so light tools (the experiment protocol) can read run folders.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

INTERRUPTED_SUFFIX = "_interrupted.pt"
TEMP_PREFIX = ".tmp_"
# a temp file without a live writer's pid in its name (the old naming) counts as orphaned after this long:
# a checkpoint save takes well under a second
ORPHAN_AGE_S = 600.0
# run folders are named <stamp>[-<k>][_<run_name>][_seed<S>]: -<k> (k >= 2) when <stamp> was taken
RUN_STAMP_FORMAT = "%Y-%m-%d_%H-%M-%S"
MAX_FOLDER_CLAIMS = 1000  # tries of one name before giving up: -2 .. -1000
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


def temp_name(pid: int | None = None) -> str:
    """Prefix of a save's temp file: it names the writing process, so a later start can tell an
    orphan (its writer is gone) from the temp file of a training saving next door."""
    return f"{TEMP_PREFIX}{os.getpid() if pid is None else pid}_"


def file_mode() -> int:
    """0666 less the umask (0644 under the usual 022), as open() gives; mkstemp's is 0600."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def new_temp_file(path: str | os.PathLike) -> str:
    """An empty temp file beside ``path`` (same suffix) to write instead of it, then to
    :func:`commit_temp_file` (the folder is created). Its name carries this process's id, so a later
    start removes it only once its writer is gone (:func:`remove_orphan_temp_files`)."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=temp_name(), suffix=Path(path).suffix, dir=folder)
    os.close(fd)
    return tmp


def commit_temp_file(tmp: str, path: str | os.PathLike) -> None:
    """Flush ``tmp`` to disk and rename it over ``path``: readers see the old file or the whole new one."""
    fd = os.open(tmp, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    os.chmod(tmp, file_mode())
    os.replace(tmp, path)


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[str]:
    """A temp file's name to write instead of ``path`` (for writers that want a name: ONNX, ffmpeg);
    when the block ends without an error it replaces ``path`` (:func:`commit_temp_file`), else it is
    removed: a crash, a signal or a full disk never leaves a truncated file under the final name."""
    tmp = new_temp_file(path)
    try:
        yield tmp
        commit_temp_file(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


@contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w", **open_kwargs: Any) -> Iterator[IO]:
    """``open(path, mode)`` for writing through :func:`atomic_path`: the file appears whole or not at all."""
    with atomic_path(path) as tmp, open(tmp, mode, **open_kwargs) as handle:
        yield handle


@contextmanager
def staged_folder(folder: str | os.PathLike) -> Iterator[str]:
    """A temp folder inside ``folder`` for a writer that makes several files that name each other
    (rsl_rl's policy.onnx + policy.onnx.data); when the block ends without an error each file is moved
    into ``folder`` under its own name (the ``.data`` files first, so the file naming them never appears
    without them), else the temp folder is removed."""
    os.makedirs(folder, exist_ok=True)
    staging = tempfile.mkdtemp(prefix=temp_name(), dir=folder)
    try:
        yield staging
        names = sorted(os.listdir(staging), key=lambda n: (not n.endswith(".data"), n))
        for name in names:
            with atomic_path(os.path.join(folder, name)) as tmp:
                os.replace(os.path.join(staging, name), tmp)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def run_stamp() -> str:
    """The time stamp of a run folder (one per command): the second it was started."""
    return time.strftime(RUN_STAMP_FORMAT)


def claim_run_folders(parent: str | os.PathLike, stamp: str, suffixes: list[str]) -> list[str]:
    """Create ``<parent>/<stamp><suffix>`` for every suffix, each exclusively (never one that exists):
    where one is taken (another run started in the same second), all of them move on together to
    ``<stamp>-2<suffix>``, ``<stamp>-3<suffix>``, ..., so the folders of one command keep one stamp.
    Returns the folders created, in the order of ``suffixes``."""
    os.makedirs(parent, exist_ok=True)
    for k in range(1, MAX_FOLDER_CLAIMS + 1):
        tag = "" if k == 1 else f"-{k}"
        made: list[str] = []
        try:
            for suffix in suffixes:
                folder = os.path.join(str(parent), f"{stamp}{tag}{suffix}")
                os.mkdir(folder)
                made.append(folder)
            return made
        except FileExistsError:
            for folder in made:  # still empty: nothing was written into them yet
                os.rmdir(folder)
    raise FileExistsError(f"{os.path.join(str(parent), stamp)}: {MAX_FOLDER_CLAIMS} folders of this stamp exist")


def folder_name_problem(name: str) -> str | None:
    """Why ``name`` cannot be one folder inside another (the experiment or run name), or None: a path
    separator would nest folders that --resume and play do not look in, and '..' would leave the log root."""
    if not name:
        return "must not be empty"
    if "/" in name or (os.sep != "/" and os.sep in name) or (os.altsep and os.altsep in name):
        return "must be one folder name, without '/'"
    if name in (".", ".."):
        return f"must name a folder of its own, not {name!r}"
    if "\0" in name:
        return "must not hold a NUL character"
    return None


def _writer_alive(name: str) -> bool | None:
    pid_text = name[len(TEMP_PREFIX):].split("_", 1)[0]
    if not pid_text.isdigit():
        return None
    pid = int(pid_text)
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def remove_orphan_temp_files(task_dir: str | Path, now: float | None = None) -> list[str]:
    """Delete the temp files and folders (``.tmp_*``) that a killed save left in the run folders of
    ``task_dir`` and below them (exported/, videos/, ...); returns them.

    One whose writer is still running (a concurrent training or play of the same task) is kept.
    """
    removed: list[str] = []
    if not os.path.isdir(task_dir):
        return removed
    now = time.time() if now is None else now
    for run in sorted(os.listdir(task_dir)):
        run_dir = os.path.join(task_dir, run)
        if not os.path.isdir(run_dir):
            continue
        for folder, dirs, files in os.walk(run_dir):
            for name in sorted(dirs + files):
                if not name.startswith(TEMP_PREFIX):
                    continue
                path = os.path.join(folder, name)
                alive = _writer_alive(name)
                try:
                    if alive is False or (alive is None and now - os.path.getmtime(path) > ORPHAN_AGE_S):
                        if os.path.isdir(path):
                            shutil.rmtree(path)
                        else:
                            os.unlink(path)
                        removed.append(path)
                except FileNotFoundError:  # its writer renamed it meanwhile
                    pass
            dirs[:] = [d for d in dirs if not d.startswith(TEMP_PREFIX)]
    return removed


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
