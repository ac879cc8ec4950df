"""Records: what a finished training leaves in the repository, so that its figures outlive the machine.

A run folder under ``logs/`` holds full checkpoints (~10 MB each) and TensorBoard events; neither belongs
in git. A record keeps, per seed, what every figure and evaluation needs and nothing more:

    <records>/<task>/<run>_seed<k>/model_<last>.pt   the final actor, slimmed (scripts/slim_checkpoint.py)
    <records>/<task>/<run>_seed<k>/params/           env.json, train.json, provenance.json of that folder
    <records>/<task>/curves.csv.gz                   every seed's logged curves, one method per run (n = 1)
    <records>/SHA256SUMS                             every actor's digest (``sha256sum -c SHA256SUMS`` checks them)

and one ``docs/runs.csv`` row per seed (task, iterations, card, wall time, rate, commit). The layout is the
run layout, so every command that takes ``--log_root logs`` takes ``--log_root <records>`` (play, success-eval,
gait-eval), and :func:`hexwarp.experiments.paper.has_finished_run` counts a recorded training as done.

Paths of the machine that trained a run (an absolute ``--log_root``) are written as if it had been the default
``logs``: a record names no machine, and the curve tool joins resumed folders by their names alone.
"""

from __future__ import annotations

import csv
import hashlib
import json
import re
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hexwarp.analysis.curves import (DEFAULT_TAGS, EVENT_FILE_GLOB, TAG_MEAN_EPISODE_LENGTH, TAG_MEAN_REWARD,
                                     TAG_TERRAIN_LEVEL, AggregatedCurve, Scalars, chain_resumed_runs, episode_tag,
                                     load_scalars, read_curves_csv, splice, write_curves_csv)
from hexwarp.files import atomic_path, atomic_write

TAG_TOTAL_FPS = "Perf/total_fps"
TAG_COLLECTION_TIME = "Perf/collection_time"
TAG_LEARNING_TIME = "Perf/learning_time"
TAG_ELAPSED = "Perf/elapsed_s"  # hexwarp.rl.runner's: since the first command, resumes summed
TAG_THROWN = episode_tag("thrown_resets")
TAG_NONFINITE = episode_tag("nonfinite_resets")
RECORD_TAGS: tuple[str, ...] = (*DEFAULT_TAGS, TAG_TERRAIN_LEVEL, TAG_MEAN_EPISODE_LENGTH, TAG_TOTAL_FPS,
                                TAG_COLLECTION_TIME, TAG_LEARNING_TIME, TAG_ELAPSED, TAG_THROWN, TAG_NONFINITE)
"""The scalars a record keeps: the figures' curves, and what its runs.csv row is computed from. A tag a run
did not log (terrain level on flat ground) is left out of its rows."""
CURVES_NAME = "curves.csv.gz"
DIGESTS_NAME = "SHA256SUMS"
DEFAULT_LOG_ROOT = "logs"  # train.py's
RUNS_CSV_COLUMNS = ("run", "task", "seed", "iterations", "physics_hz", "card", "wall_s", "steps_per_s",
                    "gpu_shared_with", "figure", "notes", "commit")
_SEED = re.compile(r"_seed(\d+)$")
_CHECKPOINT = re.compile(r"^model_(\d+)\.pt$")
_INTERRUPTED = re.compile(r"^model_(\d+)_interrupted\.pt$")


class RecordError(ValueError):
    """A run that cannot be recorded (unfinished, no events, a record of other content in the way)."""


def curves_path(records_root: str | Path, task: str) -> Path:
    return Path(records_root) / task / CURVES_NAME


def portable_params(train: dict) -> dict:
    """``params/train.json`` with an absolute ``--log_root`` written as the default ``logs`` (in ``argv`` and in
    every path under it, e.g. ``resumed_from``), and an absolute program (``python -m hexwarp.train`` puts the
    module's file in ``argv[0]``) written from the package folder on (``hexwarp/train.py``)."""
    argv = list(train.get("argv") or [])
    if argv and Path(argv[0]).is_absolute():
        train = {**train, "argv": [_portable_program(argv[0]), *argv[1:]]}
    root = argv[argv.index("--log_root") + 1] if "--log_root" in argv[:-1] else None
    if not root or not Path(root).is_absolute():
        return train
    prefix = root.rstrip("/") + "/"

    def portable(value):
        if isinstance(value, str):
            return DEFAULT_LOG_ROOT if value.rstrip("/") == root.rstrip("/") else (
                DEFAULT_LOG_ROOT + "/" + value[len(prefix):] if value.startswith(prefix) else value)
        if isinstance(value, list):
            return [portable(v) for v in value]
        if isinstance(value, dict):
            return {k: portable(v) for k, v in value.items()}
        return value

    return portable(train)


def _portable_program(program: str) -> str:
    """An absolute script path from its last ``hexwarp`` folder on (the checkout's root dropped), else its name."""
    parts = Path(program).parts
    if "hexwarp" in parts:
        return "/".join(parts[len(parts) - 1 - parts[::-1].index("hexwarp"):])
    return Path(program).name


def final_checkpoint(folder: Path) -> tuple[Path, int] | None:
    """The newest ``model_<it>.pt`` of a run's last folder, or None when the newest checkpoint there is an
    interrupted one (``model_<it>_interrupted.pt``: the training was stopped, not finished) or there is none."""
    regular = [(int(m.group(1)), p) for p in folder.iterdir() if (m := _CHECKPOINT.match(p.name))]
    stopped = [int(m.group(1)) for p in folder.iterdir() if (m := _INTERRUPTED.match(p.name))]
    if not regular or (stopped and max(stopped) >= max(regular)[0]):
        return None
    iteration, path = max(regular)
    return path, iteration


def _chain_scalars(chain: Sequence[Path], tags: Sequence[str]) -> dict[str, Scalars]:
    """One seed's scalars over its resumed folders; a tag is kept if its first folder logged it."""
    joined = load_scalars(chain[0], tags, strict=False)
    for folder in chain[1:]:
        later = load_scalars(folder, tags, strict=False)
        joined = {tag: splice(series, later[tag]) if tag in later else series for tag, series in joined.items()}
    return joined


@dataclass(frozen=True)
class SeedRecord:
    """One recorded training: its folders (oldest first), final checkpoint and scalars."""

    task: str
    seed: int | None
    chain: tuple[Path, ...]
    checkpoint: Path
    iteration: int
    scalars: dict[str, Scalars]

    @property
    def name(self) -> str:
        """The record's folder (and its method in the curve table): the last folder's name."""
        return self.chain[-1].name

    def params(self, name: str) -> dict:
        path = self.chain[-1] / "params" / name
        return json.loads(path.read_text()) if path.is_file() else {}


def read_seed_records(run_dirs: Sequence[str | Path], iterations: int,
                      tags: Sequence[str] = RECORD_TAGS) -> tuple[list[SeedRecord], list[str]]:
    """The trainings among ``run_dirs`` (resumed folders joined) that reached ``model_<iterations - 1>.pt``, and
    why each other one is left out (stopped, or a checkpoint of another iteration last)."""
    dirs = [Path(d) for d in run_dirs]
    records, skipped = [], []
    for chain in chain_resumed_runs(dirs):
        found = final_checkpoint(chain[-1])
        if found is None or found[1] != iterations - 1:
            last = "no finished checkpoint" if found is None else f"its last checkpoint is {found[0].name}"
            skipped.append(f"{chain[-1]}: {last}, not model_{iterations - 1}.pt")
            continue
        no_events = [d for d in chain if not any(d.glob(EVENT_FILE_GLOB))]
        if no_events:
            raise RecordError(f"{no_events[0]} holds no {EVENT_FILE_GLOB} files: a record keeps the logged curves")
        train_json = chain[-1] / "params" / "train.json"
        train = json.loads(train_json.read_text()) if train_json.is_file() else {}
        seed = _SEED.search(chain[-1].name)
        records.append(SeedRecord(train.get("task") or chain[-1].parent.name, int(seed.group(1)) if seed else None,
                                  tuple(chain), found[0], found[1], _chain_scalars(chain, tags)))
    return sorted(records, key=lambda r: (r.task, r.seed if r.seed is not None else -1, r.name)), skipped


def write_record(record: SeedRecord, records_root: str | Path) -> Path:
    """The seed's slim actor and params under ``<records_root>/<task>/<name>/``; an actor already slim is copied.

    A record that exists with another actor is refused (never overwritten); the same one is left as it is.
    """
    from hexwarp.rl.runner import is_slim, read_checkpoint, slim_checkpoint

    target = Path(records_root) / record.task / record.name
    actor = target / record.checkpoint.name
    if target.exists():
        if actor.is_file() and _same_actor(actor, record.checkpoint):
            return target
        raise RecordError(f"{target} exists and holds another training: record into another folder or remove it")
    (target / "params").mkdir(parents=True)
    if is_slim(read_checkpoint(str(record.checkpoint))):
        _copy(record.checkpoint, actor)
    else:
        slim_checkpoint(str(record.checkpoint), str(actor))
    for name in ("env.json", "provenance.json"):
        source = record.chain[-1] / "params" / name
        if source.is_file():
            _copy(source, target / "params" / name)
    train = record.params("train.json")
    if train:
        with atomic_write(target / "params" / "train.json") as handle:
            handle.write(json.dumps(portable_params(train), indent=2) + "\n")
    return target


def update_digests(records_root: str | Path, actors: Sequence[Path]) -> Path:
    """``<records_root>/SHA256SUMS`` with these actors' digests (paths relative to the root, sorted), in the
    format ``sha256sum -c`` reads."""
    root = Path(records_root)
    path = root / DIGESTS_NAME
    lines = {}
    if path.is_file():
        for line in path.read_text().splitlines():
            digest, _, name = line.partition("  ")
            lines[name] = digest
    for actor in actors:
        lines["./" + actor.relative_to(root).as_posix()] = hashlib.sha256(actor.read_bytes()).hexdigest()
    with atomic_write(path) as handle:
        handle.write("".join(f"{lines[name]}  {name}\n" for name in sorted(lines)))
    return path


def _copy(source: Path, target: Path) -> None:
    with atomic_path(target) as tmp:
        shutil.copyfile(source, tmp)


def _same_actor(recorded: Path, source: Path) -> bool:
    import torch

    from hexwarp.rl.runner import read_checkpoint

    old, new = read_checkpoint(str(recorded)), read_checkpoint(str(source))
    a, b = old["actor_state_dict"], new["actor_state_dict"]
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def write_curves(records: Sequence[SeedRecord], records_root: str | Path) -> list[Path]:
    """Each task's curve table with these seeds' rows (n = 1, method = the record's name) added; the rows of
    other seeds already there are kept, a seed recorded again is replaced."""
    written = []
    for task in sorted({r.task for r in records}):
        path = curves_path(records_root, task)
        series: dict[str, dict[str, AggregatedCurve]] = read_curves_csv(path) if path.is_file() else {}
        for record in (r for r in records if r.task == task):
            series[record.name] = {tag: AggregatedCurve(steps, values, np.zeros_like(values), 1)
                                   for tag, (steps, values) in record.scalars.items()}
        path.parent.mkdir(parents=True, exist_ok=True)
        write_curves_csv(path, dict(sorted(series.items())))
        written.append(path)
    return written


def _total(scalars: dict[str, Scalars], *tags: str) -> float | None:
    if not all(tag in scalars for tag in tags):
        return None
    return float(sum(scalars[tag][1].sum() for tag in tags))


WALKING_LEVEL = 8.0  # rough ground: the terrain level that counts as a walking robot
WALKING_REWARD_SHARE = 0.95  # flat ground: this share of the final mean reward


def time_to_walking(scalars: dict[str, Scalars]) -> str | None:
    """When the seed first walked, as users count it: on rough ground the first iteration at terrain level 8,
    on flat ground (no terrain level) the first at 95 % of the final mean reward, with the seconds since the
    training's first command (Perf/elapsed_s); None for a run that did not log those or never got there."""
    if TAG_ELAPSED not in scalars:
        return None
    if TAG_TERRAIN_LEVEL in scalars:
        iterations, values = scalars[TAG_TERRAIN_LEVEL]
        mark, target = f"terrain level {WALKING_LEVEL:g}", WALKING_LEVEL
    elif TAG_MEAN_REWARD in scalars and scalars[TAG_MEAN_REWARD][1].size and scalars[TAG_MEAN_REWARD][1][-1] > 0:
        iterations, values = scalars[TAG_MEAN_REWARD]
        mark, target = f"{100 * WALKING_REWARD_SHARE:g} % of the final mean reward", WALKING_REWARD_SHARE * values[-1]
    else:
        return None
    reached = np.flatnonzero(values >= target)
    if not reached.size:
        return None
    iteration = int(iterations[reached[0]])
    elapsed_iterations, elapsed = scalars[TAG_ELAPSED]
    at = np.flatnonzero(elapsed_iterations == iteration)
    if not at.size:
        return None
    return f"{mark} at iteration {iteration}, {float(elapsed[at[0]]):.0f} s after the first command"


def runs_csv_row(record: SeedRecord, records_root: str | Path, figure: str = "") -> dict[str, str]:
    """The seed's docs/runs.csv row, every number computed from the record's own files.

    ``wall_s`` is the sum of the iterations' collection and learning times (the PPO loop; start-ups, kernel
    compiles and checkpoint saves are not in it); ``steps_per_s`` the median of the seed's Perf/total_fps.
    """
    env = record.params("env.json")
    train = record.params("train.json")
    provenance = record.params("provenance.json")
    dt = (env.get("sim") or {}).get("dt")
    s = record.scalars
    first = int(min(series[0][0] for series in s.values() if series[0].size))
    together = [int(k) for k in (train.get("seeds_together") or [])]
    others = [k for k in together if k != record.seed]
    notes = [f"train.py --seeds {' '.join(map(str, together))} (one process)" if together else "one seed alone",
             f"{len(record.chain)} command{'s' * (len(record.chain) > 1)} chained by --resume"]
    wall = _total(s, TAG_COLLECTION_TIME, TAG_LEARNING_TIME)
    if wall is not None:
        notes.append("wall_s: the iterations' collection + learning time")
    if TAG_TOTAL_FPS in s:
        notes.append("median Perf/total_fps of this seed")
    if TAG_TERRAIN_LEVEL in s:
        notes.append(f"terrain level {s[TAG_TERRAIN_LEVEL][1][-1]:.2f} at {record.iteration}")
    if TAG_MEAN_REWARD in s:
        notes.append(f"mean reward {s[TAG_MEAN_REWARD][1][-1]:.1f} at {record.iteration}")
    walked = time_to_walking(s)
    if walked is not None:
        notes.append(walked)
    for tag, what in ((TAG_THROWN, "thrown"), (TAG_NONFINITE, "non-finite resets")):
        if tag in s:
            notes.append(f"{what} {s[tag][1].max():g} (largest per-iteration mean)")
    notes.append(f"actor in {Path(records_root).as_posix()}/{record.task}/{record.name}")
    commit = ((provenance.get("git") or {}).get("commit") or "")[:12]
    return {
        "run": f"{record.task}/{record.name}",
        "task": record.task,
        "seed": "" if record.seed is None else str(record.seed),
        "iterations": f"{first}-{record.iteration}",
        "physics_hz": f"{round(1.0 / dt)}" if dt else "",
        "card": provenance.get("device_name") or provenance.get("device") or "",
        "wall_s": f"{wall:.0f}" if wall is not None else "",
        "steps_per_s": f"{np.median(s[TAG_TOTAL_FPS][1]):.0f}" if TAG_TOTAL_FPS in s else "",
        "gpu_shared_with": " ".join(f"seed{k}" for k in others),
        "figure": figure,
        "notes": "; ".join(notes),
        "commit": commit,
    }


def update_runs_csv(path: str | Path, rows: Sequence[dict[str, str]]) -> Path:
    """Add ``rows`` to a runs table (a row of the same run and seed is replaced); a table of fewer columns
    gets the new ones, empty in its old rows. Written whole or not at all."""
    path = Path(path)
    old: list[dict[str, str]] = []
    columns = list(RUNS_CSV_COLUMNS)
    if path.is_file():
        with path.open(newline="") as handle:
            reader = csv.DictReader(handle)
            columns = list(reader.fieldnames or []) + [c for c in RUNS_CSV_COLUMNS if c not in (reader.fieldnames or [])]
            old = list(reader)
    keys = {(row["run"], row["seed"]) for row in rows}
    kept = [row for row in old if (row.get("run"), row.get("seed")) not in keys]
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path, newline="") as handle:
        writer = csv.DictWriter(handle, columns, restval="", lineterminator="\n")
        writer.writeheader()
        writer.writerows([*kept, *rows])
    return path


def record_runs(run_dirs: Sequence[str | Path], records_root: str | Path, iterations: int, *,
                runs_csv: str | Path | None = None, figure: str = "") -> tuple[list[SeedRecord], list[str]]:
    """Record every training among ``run_dirs`` that reached ``iterations``: actors and params, curve tables,
    runs.csv rows. Returns the records and the trainings left out (with why)."""
    records, skipped = read_seed_records(run_dirs, iterations)
    folders = [write_record(record, records_root) for record in records]
    if records:
        update_digests(records_root, [folder / record.checkpoint.name for folder, record in zip(folders, records)])
        write_curves(records, records_root)
        if runs_csv is not None:
            update_runs_csv(runs_csv, [runs_csv_row(r, records_root, figure) for r in records])
    return records, skipped
