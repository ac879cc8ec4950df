"""Files that a crash, a signal, a full disk or a second run beside this one cannot spoil.

Every file the project writes goes through a temp file in its own folder and is renamed into place when
complete (:func:`atomic_write`, :func:`atomic_path`, :func:`staged_folder`), so no truncated file ever
appears under the final name; a run folder is claimed exclusively (:func:`claim_run_folders`); a temp
file names its writer, so a later start removes only the orphans. Standard library only: every layer
may import it.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

TEMP_PREFIX = ".tmp_"
# a temp file without a live writer's pid in its name (the old naming) counts as orphaned after this long:
# a checkpoint save takes well under a second
ORPHAN_AGE_S = 600.0
# run folders are named <stamp>[-<k>][_<run_name>][_seed<S>]: -<k> (k >= 2) when <stamp> was taken
RUN_STAMP_FORMAT = "%Y-%m-%d_%H-%M-%S"
MAX_FOLDER_CLAIMS = 1000  # tries of one name before giving up: -2 .. -1000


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
