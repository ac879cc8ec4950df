"""Learning curves from the TensorBoard logs that rsl_rl writes.

A run folder is ``logs/<task>/<date_run>/`` and holds one or more
``events.out.tfevents.*`` files (more than one when a run was resumed in place).
``train.py --resume``, like legged_gym, logs the resumed run in a new folder of the same
task and records the checkpoint in ``params/train.json``; such folders are joined to the
run they continue (:func:`chain_resumed_runs`), so one training counts as one seed.
rsl_rl uses the learning iteration as the TensorBoard step, so "step" and
"iteration" are the same thing here.

Seeds of one method are aggregated on the iterations that *every* seed logged
(intersection), so each point of a mean curve averages the same number of runs.
"""

from __future__ import annotations

import csv
import json
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

# Tags rsl_rl 5.5.1 writes itself.
TAG_MEAN_REWARD = "Train/mean_reward"
TAG_MEAN_EPISODE_LENGTH = "Train/mean_episode_length"

# rsl_rl logs keys of ``extras["log"]`` that contain no "/" under "Episode/<key>";
# our env names reward terms ``rew_<term>``.
EPISODE_PREFIX = "Episode/"


def episode_tag(key: str) -> str:
    """TensorBoard tag under which rsl_rl stores the env's ``extras["log"][key]``."""
    return key if "/" in key else EPISODE_PREFIX + key


TAG_TERRAIN_LEVEL = episode_tag("terrain_level")

# The one place that says which curves the paper's figures show by default.
DEFAULT_TAGS: tuple[str, ...] = (
    TAG_MEAN_REWARD,
    episode_tag("rew_tracking_lin_vel"),
    episode_tag("rew_tracking_ang_vel"),
    episode_tag("rew_torques"),
)

EVENT_FILE_GLOB = "events.out.tfevents.*"

Scalars = tuple[np.ndarray, np.ndarray]
"""(steps int64 [N], values float64 [N]) of one tag, steps strictly increasing."""


class MissingTagError(KeyError):
    """A requested tag is absent from a run; the message lists the tags it has."""

    def __str__(self) -> str:  # KeyError would print the message with quotes
        return str(self.args[0])


class AggregatedCurve(NamedTuple):
    """Mean and spread of one tag over seeds, on the iterations all seeds share."""

    iterations: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    n: int


CurveSeries = Mapping[str, Mapping[str, AggregatedCurve]]
"""{method_name: {tag: AggregatedCurve}}"""


def has_event_files(run_dir: str | Path) -> bool:
    """True when ``run_dir`` directly holds TensorBoard event files."""
    path = Path(run_dir)
    return path.is_dir() and any(path.glob(EVENT_FILE_GLOB))


def _open_accumulator(run_dir: Path):
    # Imported here so that importing hexwarp.experiments stays light.
    from tensorboard.backend.event_processing import event_accumulator as ea

    keep_all = {ea.SCALARS: 0, ea.TENSORS: 0}  # 0 = keep every event, no reservoir sampling
    accumulator = ea.EventAccumulator(str(run_dir), size_guidance=keep_all)
    accumulator.Reload()
    return accumulator


def _read_tag(accumulator, tag: str) -> Scalars:
    """Read a tag written either as a classic scalar or as a new-style tensor summary."""
    available = accumulator.Tags()
    if tag in available.get("scalars", []):
        events = [(e.step, e.wall_time, e.value) for e in accumulator.Scalars(tag)]
    else:
        from tensorboard.util import tensor_util

        events = [
            (e.step, e.wall_time, float(tensor_util.make_ndarray(e.tensor_proto)))
            for e in accumulator.Tensors(tag)
        ]
    return _last_value_per_step(events)


def _last_value_per_step(events: list[tuple[int, float, float]]) -> Scalars:
    """Sort by step and keep the latest-written value of a repeated step.

    A run resumed in the same folder re-logs the iterations after its checkpoint;
    the later values are the ones the surviving run actually produced.
    """
    latest: dict[int, tuple[float, float]] = {}
    for step, wall_time, value in events:
        if step not in latest or wall_time >= latest[step][0]:
            latest[step] = (wall_time, value)
    steps = np.array(sorted(latest), dtype=np.int64)
    values = np.array([latest[s][1] for s in steps], dtype=np.float64)
    return steps, values


def load_scalars(
    run_dir: str | Path, tags: Sequence[str] = DEFAULT_TAGS, *, strict: bool = True
) -> dict[str, Scalars]:
    """Load the scalar series of ``tags`` from one run folder.

    With ``strict`` a missing tag raises :class:`MissingTagError` (naming the run and
    the tags it does have), because a silently absent curve makes a wrong figure;
    without it, missing tags are left out of the result.
    """
    path = Path(run_dir)
    if not has_event_files(path):
        raise FileNotFoundError(f"no {EVENT_FILE_GLOB} files in {path}")
    accumulator = _open_accumulator(path)
    tag_lists = accumulator.Tags()
    available = set(tag_lists.get("scalars", [])) | set(tag_lists.get("tensors", []))
    result: dict[str, Scalars] = {}
    for tag in tags:
        if tag in available:
            result[tag] = _read_tag(accumulator, tag)
        elif strict:
            raise MissingTagError(
                f"tag {tag!r} not found in run {path}; it has: {', '.join(sorted(available)) or 'no scalars'}"
            )
    return result


def common_iterations(step_arrays: Sequence[np.ndarray]) -> np.ndarray:
    """Iterations present in every array (sorted)."""
    if not step_arrays:
        return np.array([], dtype=np.int64)
    common = step_arrays[0]
    for steps in step_arrays[1:]:
        common = np.intersect1d(common, steps)
    return np.asarray(common, dtype=np.int64)


def aggregate(runs: Sequence[Mapping[str, Scalars]], tag: str, *, ddof: int = 0) -> AggregatedCurve:
    """Mean and std of ``tag`` over runs (one per seed), on their common iterations.

    Runs are aligned on the intersection of their logged iterations, so every point
    averages all ``n`` runs; iterations logged by only some runs are dropped (with a
    warning), e.g. the first ones before rsl_rl has a finished episode to report.
    ``ddof=0`` is numpy's default (population) std; pass 1 for the sample std.
    """
    if not runs:
        raise ValueError("aggregate() needs at least one run")
    missing = [i for i, run in enumerate(runs) if tag not in run]
    if missing:
        raise MissingTagError(f"tag {tag!r} missing from run(s) at index {missing}")
    series = [run[tag] for run in runs]
    iterations = common_iterations([steps for steps, _ in series])
    if iterations.size == 0:
        raise ValueError(f"the {len(runs)} runs share no iteration for tag {tag!r}")
    dropped = max(steps.size for steps, _ in series) - iterations.size
    if dropped:
        warnings.warn(
            f"{tag}: {dropped} iteration(s) not logged by every run were dropped "
            f"(curves use the {iterations.size} common iterations)",
            stacklevel=2,
        )
    stacked = np.stack([values[np.isin(steps, iterations)] for steps, values in series])
    return AggregatedCurve(
        iterations=iterations,
        mean=stacked.mean(axis=0),
        std=stacked.std(axis=0, ddof=ddof),
        n=len(runs),
    )


CSV_COLUMNS = ("method", "tag", "iteration", "mean", "std", "n")


def write_curves_csv(path: str | Path, series: CurveSeries) -> None:
    """Write aggregated curves in long format, one row per (method, tag, iteration).

    Long format keeps methods with different iteration ranges in one file and is
    what pandas/spreadsheets pivot easily. Floats get 9 significant digits: read back as float32, that
    returns the values TensorBoard stores bit for bit, and keeps the files small enough to travel with the
    working tree to the GPU machine (64 MiB in all).
    """
    from hexwarp.analysis.stats import write_csv

    write_csv(path, CSV_COLUMNS, ((method, tag, int(it), f"{float(m):.9g}", f"{float(s):.9g}", int(n))
                                  for method, by_tag in series.items()
                                  for tag, (iterations, mean, std, n) in by_tag.items()
                                  for it, m, s in zip(iterations, mean, std, strict=True)))


def read_curves_csv(path: str | Path) -> dict[str, dict[str, AggregatedCurve]]:
    """Inverse of :func:`write_curves_csv` (a .csv.gz too), so figures can be redrawn without the logs."""
    from hexwarp.analysis.stats import open_csv

    rows: dict[str, dict[str, list[tuple[int, float, float, int]]]] = {}
    with open_csv(path) as handle:
        for row in csv.DictReader(handle):
            point = (int(row["iteration"]), float(row["mean"]), float(row["std"]), int(row["n"]))
            rows.setdefault(row["method"], {}).setdefault(row["tag"], []).append(point)
    series: dict[str, dict[str, AggregatedCurve]] = {}
    for method, by_tag in rows.items():
        series[method] = {}
        for tag, points in by_tag.items():
            points.sort()
            its, means, stds, ns = zip(*points)
            series[method][tag] = AggregatedCurve(
                np.array(its, dtype=np.int64), np.array(means), np.array(stds), int(min(ns))
            )
    return series


TABLE_SUFFIXES = (".csv", ".csv.gz")


def table_run(path: str | Path, method: str, tags: Sequence[str] = DEFAULT_TAGS) -> dict[str, Scalars]:
    """One seed's curves read back from a table that :func:`write_curves_csv` wrote.

    A method's rows with ``n = 1`` are that one run's logged values (9 significant digits give
    TensorBoard's float32 back exactly), so a figure can pool a run whose logs are gone with new
    runs' logs. Rows averaged over several seeds are refused: their seeds cannot be recovered.
    """
    series = read_curves_csv(path)
    if method not in series:
        raise MissingTagError(f"method {method!r} not in table {path}; it has: {', '.join(sorted(series))}")
    result: dict[str, Scalars] = {}
    for tag in tags:
        curve = series[method].get(tag)
        if curve is None:
            raise MissingTagError(f"tag {tag!r} not found for {method!r} in table {path}; "
                                  f"it has: {', '.join(sorted(series[method]))}")
        if curve.n != 1:
            raise ValueError(f"{path}#{method}: {tag} is a mean over {curve.n} seeds, not one run; "
                             f"pool the seeds' own logs instead")
        result[tag] = (curve.iterations, curve.mean)
    return result


def read_table_source(path: str | Path, tags: Sequence[str] = DEFAULT_TAGS
                      ) -> list[dict[str, Scalars]] | dict[str, AggregatedCurve]:
    """A whole curve table as a method's source: every method of it with rows of ``n = 1`` is one seed (a
    record's table, :mod:`hexwarp.experiments.records`); a table of one method averaged over several seeds is
    that method's curves as they are (their seeds cannot be pooled with others)."""
    series = read_curves_csv(path)
    if not series:
        raise ValueError(f"table {path} has no rows")
    averaged = [method for method, by_tag in series.items() if any(c.n != 1 for c in by_tag.values())]
    if averaged and len(series) > 1:
        raise ValueError(f"table {path} mixes seeds with a mean over seeds ({averaged[0]}): name one with #METHOD")
    if averaged:
        missing = [tag for tag in tags if tag not in series[averaged[0]]]
        if missing:
            raise MissingTagError(f"tag {missing[0]!r} not found in table {path}; "
                                  f"it has: {', '.join(sorted(series[averaged[0]]))}")
        return {tag: series[averaged[0]][tag] for tag in tags}
    return [table_run(path, method, tags) for method in sorted(series)]


def resumed_from_run(run_dir: str | Path) -> Path | None:
    """The run folder whose checkpoint ``run_dir`` was resumed from (train.py's params/train.json), if any."""
    params = Path(run_dir) / "params" / "train.json"
    if not params.is_file():
        return None
    checkpoint = json.loads(params.read_text()).get("resumed_from")
    return Path(checkpoint).parent if checkpoint else None


def chain_resumed_runs(run_dirs: Sequence[str | Path]) -> list[list[Path]]:
    """Group run folders into trainings: each chain is a run and the folders resumed from it, oldest first.

    A folder continues another when its recorded checkpoint lies in a folder of the same name in
    the same task folder, and that folder is among ``run_dirs`` (a resumed run whose start is not
    given stays a run of its own, starting at its checkpoint's iteration). Two runs resumed from
    one folder are refused: which of them continues the training is not knowable from the logs.
    """
    dirs = [Path(d) for d in run_dirs]
    by_location = {(d.parent.resolve(), d.name): d for d in dirs}
    parent_of: dict[Path, Path] = {}
    for run in dirs:
        source = resumed_from_run(run)
        if source is None:
            continue
        parent = by_location.get((run.parent.resolve(), source.name))
        if parent is not None and parent != run:
            parent_of[run] = parent
    children: dict[Path, list[Path]] = {}
    for child, parent in parent_of.items():
        children.setdefault(parent, []).append(child)
    for parent, kids in children.items():
        if len(kids) > 1:
            raise ValueError(f"{len(kids)} runs were resumed from {parent}: {', '.join(map(str, sorted(kids)))}; "
                             f"select one continuation with the glob")
    chains = []
    for root in (d for d in dirs if d not in parent_of):
        chain = [root]
        while chain[-1] in children:
            chain.append(children[chain[-1]][0])
        chains.append(chain)
    return chains


def splice(older: Scalars, newer: Scalars) -> Scalars:
    """``older`` up to where ``newer`` starts, then ``newer`` (a resumed run re-logs its first iteration)."""
    if newer[0].size == 0:
        return older
    keep = older[0] < newer[0][0]
    return np.concatenate([older[0][keep], newer[0]]), np.concatenate([older[1][keep], newer[1]])


def load_chain_scalars(chain: Sequence[str | Path], tags: Sequence[str] = DEFAULT_TAGS) -> dict[str, Scalars]:
    """The scalars of one training logged over several folders (see :func:`chain_resumed_runs`)."""
    joined = load_scalars(chain[0], tags)
    for folder in chain[1:]:
        later = load_scalars(folder, tags)
        joined = {tag: splice(joined[tag], later[tag]) for tag in tags}
    return joined


def load_runs(run_dirs: Sequence[str | Path], tags: Sequence[str] = DEFAULT_TAGS) -> list[dict[str, Scalars]]:
    """One scalar set per training among ``run_dirs`` (resumed folders joined to their run)."""
    return [load_chain_scalars(chain, tags) for chain in chain_resumed_runs(run_dirs)]


def aggregate_seeds(
    runs: Sequence[Mapping[str, Scalars]], tags: Sequence[str] = DEFAULT_TAGS, *, ddof: int = 0
) -> dict[str, AggregatedCurve]:
    """Every tag of one method's runs (one per seed) aggregated by :func:`aggregate`."""
    return {tag: aggregate(runs, tag, ddof=ddof) for tag in tags}


def aggregate_runs(
    run_dirs: Sequence[str | Path], tags: Sequence[str] = DEFAULT_TAGS, *, ddof: int = 0
) -> dict[str, AggregatedCurve]:
    """Load every run of one method (resumed folders joined to their run) and aggregate each tag."""
    return aggregate_seeds(load_runs(run_dirs, tags), tags, ddof=ddof)
