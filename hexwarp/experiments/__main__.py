"""Command line: ``hexwarp eval <command>``.

Commands
  curves        aggregate rsl_rl TensorBoard runs per method → PREFIX.png + PREFIX.csv (.csv.gz with --gzip_csv)
  success       re-plot success rates from a per-episode records CSV → PREFIX.png + PREFIX.csv
  success-eval  simulate: success per terrain type and level (Fig. 7) → PREFIX_records.csv, PREFIX.csv, PREFIX.png
  gait-eval     simulate: duty factor, foot clearance, roll/pitch RMS, command following (Fig. 8) → PREFIX.csv, PREFIX.png
  stress        success rate vs the scale of the terrain ranges, from success-eval records per scale → PREFIX.png, .csv
  record        keep finished trainings in the repository (slim actors, params, curve tables, runs.csv rows)
  gait-switch   simulate: gait changes at run time (convergence, joint speeds, walking before and after) → PREFIX.csv

Examples
  hexwarp eval curves \\
      --runs cpg_rl='logs/hexapod_cpg_rl/*' foot_rl='logs/hexapod_foot_rl/*' --out figures/curves
  hexwarp eval success --csv results/episodes.csv --out figures/success
  hexwarp eval success-eval --robots_per_cell 32 --out figures/fig7_success \\
      --methods cpg=hexapod_rough_cpg cpg_rl=hexapod_rough:-1:-1 foot_rl=hexapod_rough_foot_rl:-1:-1
  hexwarp eval gait-eval --out figures/fig8_gait \\
      --methods cpg=hexapod_flat_cpg cpg_rl=hexapod_flat foot_rl=hexapod_flat_foot_rl
  hexwarp eval record --runs 'logs/paper/hexapod_rough/*_seed*' --iterations 1500 \\
      --out policies/paper --runs_csv docs/runs.csv
  hexwarp eval gait-switch --out gait_switch --gaits tripod tetrapod wave \\
      --methods cpg=hexapod_flat_cpg
"""

from __future__ import annotations

import argparse
import glob
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

from hexwarp.analysis.curves import (DEFAULT_TAGS, TABLE_SUFFIXES, AggregatedCurve, MissingTagError, Scalars,
                                     aggregate_seeds, has_event_files, load_runs, read_table_source, table_run,
                                     write_curves_csv)
from hexwarp.analysis.stats import SuccessRecord
from hexwarp.experiments.eval_cli import add_gait_eval_command, add_gait_switch_command, add_success_eval_command
from hexwarp.experiments.methods import EvalCliError


class CliError(Exception):
    """A user-facing problem (bad argument, nothing matched); printed without a traceback."""


def parse_method_glob(spec: str) -> tuple[str, str]:
    """Split ``METHOD=GLOB``; the glob may itself contain '='."""
    method, sep, pattern = spec.partition("=")
    if not sep or not method or not pattern:
        raise CliError(f"--runs entry {spec!r} must look like METHOD=GLOB, e.g. cpg_rl='logs/cpg_rl/*'")
    return method, pattern


def resolve_run_dirs(pattern: str) -> list[Path]:
    """Run folders (one per seed) matched by ``pattern`` that hold event files, sorted."""
    matches = sorted(Path(p) for p in glob.glob(pattern))
    if not matches:
        raise CliError(f"no run folders matched {pattern!r}")
    runs = [path for path in matches if has_event_files(path)]
    if not runs:
        raise CliError(
            f"{pattern!r} matched {len(matches)} path(s) but none holds events.out.tfevents.* files "
            f"(point the glob at logs/<task>/<run>/ folders)"
        )
    return runs


def describe_scale(series: dict[str, dict[str, AggregatedCurve]], card: str, extra: str) -> str:
    """One-line note of what the curves rest on: seeds per method, iterations, card."""
    seeds = ", ".join(f"{method}={max(c.n for c in by_tag.values())}" for method, by_tag in series.items())
    last = [int(c.iterations[-1]) for by_tag in series.values() for c in by_tag.values() if c.iterations.size]
    first = [int(c.iterations[0]) for by_tag in series.values() for c in by_tag.values() if c.iterations.size]
    parts = [f"seeds: {seeds}", f"iterations: {min(first)}–{max(last)}", f"card: {card}"]
    if extra:
        parts.append(extra)
    return "; ".join(parts) + "; band = ±1 std over seeds"


def split_table_source(pattern: str) -> tuple[Path, str | None] | None:
    """``TABLE.csv[.gz]#METHOD`` -> (table, method), ``TABLE.csv[.gz]`` -> (table, None): the whole table;
    None for a glob of run folders."""
    table, sep, method = pattern.rpartition("#")
    if not sep:
        table, method = pattern, None
    if not table.endswith(TABLE_SUFFIXES):
        return None
    if sep and not method:
        raise CliError(f"--runs source {pattern!r} names no method: TABLE.csv.gz#METHOD, or TABLE.csv.gz for all")
    if not Path(table).is_file():
        raise CliError(f"table {table} does not exist")
    return Path(table), method


def load_source_runs(pattern: str, tags: Sequence[str]) -> tuple[list[dict[str, Scalars]] | dict[str, AggregatedCurve],
                                                                  str]:
    """The runs (one scalar set per seed) of one --runs source, or the curves of a table that averaged its seeds,
    and what they came from, for messages."""
    table = split_table_source(pattern)
    if table is not None and table[1] is not None:
        return [table_run(*table, tags)], f"1 seed from {table[0].name}"
    if table is not None:
        source = read_table_source(table[0], tags)
        what = f"{len(source)} seeds from {table[0]}" if isinstance(source, list) else f"a mean from {table[0]}"
        return source, what
    run_dirs = resolve_run_dirs(pattern)
    return load_runs(run_dirs, tags), f"{len(run_dirs)} run folders"


def run_curves(args: argparse.Namespace) -> None:
    from hexwarp.analysis.plots import plot_curves

    sources: dict[str, list[str]] = {}  # a method given several times pools its sources' seeds
    for spec in args.runs:
        method, pattern = parse_method_glob(spec)
        sources.setdefault(method, []).append(pattern)
    series: dict[str, dict[str, AggregatedCurve]] = {}
    for method, patterns in sources.items():
        runs, origins = [], []
        try:
            averaged = None
            for pattern in patterns:
                source_runs, origin = load_source_runs(pattern, args.tags)
                origins.append(origin)
                if isinstance(source_runs, dict):
                    if len(patterns) > 1:
                        raise CliError(f"{method}: {pattern} holds a mean over seeds, which pools with no other source")
                    averaged = source_runs
                else:
                    runs += source_runs
            with warnings.catch_warnings(record=True) as dropped:
                warnings.simplefilter("always")
                series[method] = averaged or aggregate_seeds(runs, args.tags, ddof=args.ddof)
        except MissingTagError as error:
            raise CliError(f"{method}: {error}") from None
        except ValueError as error:  # e.g. two runs resumed from one folder, a table row of several seeds
            raise CliError(f"{method}: {error}") from None
        for warning in dropped:  # name the method, which the library warning cannot know
            print(f"note: {method} ({', '.join(origins)}): {warning.message}", file=sys.stderr)
    prefix = Path(args.out)
    csv_path = prefix.with_name(prefix.name + (".csv.gz" if args.gzip_csv else ".csv"))
    write_curves_csv(csv_path, series)
    note = describe_scale(series, args.card, args.note)
    png = plot_curves(series, args.tags, prefix.with_name(prefix.name + ".png"), args.title, note)
    print(f"wrote {png} and {csv_path} ({note})")


def read_records_or_fail(path: Path, min_distance_m: float | None = None) -> list[SuccessRecord]:
    """A success-eval records CSV, or an episodes CSV re-scored with a walking distance; else a CliError."""
    import csv

    from hexwarp.analysis.stats import (EPISODE_SCORE_COLUMNS, open_csv, read_episodes_as_records,
                                        read_success_records_csv)

    if not path.is_file():
        raise CliError(f"records CSV {path} does not exist")
    with open_csv(path) as handle:
        header = next(csv.reader(handle), [])
    try:
        if not set(EPISODE_SCORE_COLUMNS) <= set(header):
            if min_distance_m is not None:
                raise CliError(f"{path} is a records CSV; --min_distance_m needs the episodes CSV "
                               f"(PREFIX_episodes.csv, with distance_m)")
            return read_success_records_csv(path)
        if min_distance_m is None:
            raise CliError(f"{path} is an episodes CSV: give --min_distance_m (success-eval's default is 8 m, half of "
                           f"16 m = 0.8 m/s x 20 s; 0 scores base contact alone)")
        records, thrown, stalled = read_episodes_as_records(path, min_distance_m)
        print(f"{path.name}: {stalled} stalled episodes (< {min_distance_m:g} m) and {thrown} thrown counted as "
              f"failures")
        return records
    except ValueError as error:
        raise CliError(str(error)) from None


def run_success(args: argparse.Namespace) -> None:
    from hexwarp.analysis.plots import save_success_outputs
    from hexwarp.analysis.stats import success_table

    source = Path(args.csv)
    records = read_records_or_fail(source, args.min_distance_m)
    if not records:
        raise CliError(f"records CSV {source} has no episodes")
    table = success_table(records, confidence=args.confidence)
    per_cell = sorted({cell.n for cell in table})
    note = f"episodes per cell: {per_cell[0]}–{per_cell[-1]}; {args.confidence:.0%} Wilson intervals; source: {source.name}"
    if args.note:
        note += f"; {args.note}"
    png, csv_path, summary_path = save_success_outputs(args.out, table, note, args.min_rate)
    print(f"wrote {png}, {csv_path} and {summary_path} ({len(records)} episodes, {len(table)} cells)")


def parse_scaled_records(spec: str) -> tuple[float, Path, dict[str, str] | None]:
    """Split ``SCALE=RECORDS_CSV[#METHOD[=NAME],...]``: the scale of the terrain ranges the records were
    evaluated at, the CSV, and which of its methods to keep under which name (None: all, as named).

    The selection lets one figure compare evaluations whose method names collide (every stress run
    calls its policy ``cpg_rl``) without copying their rows into new files.
    """
    scale, sep, source = spec.partition("=")
    path, hash_sign, selection = source.partition("#")
    try:
        value = float(scale)
    except ValueError:
        value = float("nan")
    if not sep or not path or not value > 0 or (hash_sign and not selection):
        raise CliError(f"--records entry {spec!r} must look like SCALE=RECORDS_CSV[#METHOD[=NAME],...] with SCALE > 0, "
                       f"e.g. 1.5=x1.5_records.csv or 2=x2_episodes.csv#cpg_rl=cpg_rl_seed2,cpg")
    if not hash_sign:
        return value, Path(path), None
    renames = {}
    for item in selection.split(","):
        method, _, name = item.partition("=")
        renames[method] = name or method
    return value, Path(path), renames


def select_methods(records: list[SuccessRecord], renames: dict[str, str] | None, path: Path) -> list[SuccessRecord]:
    """The records of the selected methods under their new names; a method the CSV lacks is an error."""
    if renames is None:
        return records
    present = {r.method for r in records}
    missing = sorted(set(renames) - present)
    if missing:
        raise CliError(f"{path} has no method {', '.join(missing)}; it has: {', '.join(sorted(present))}")
    return [SuccessRecord(renames[r.method], r.terrain_type, r.level, r.success, r.outcome)
            for r in records if r.method in renames]


def run_stress(args: argparse.Namespace) -> None:
    """Success rate against the scale of the terrain ranges: one records CSV (or several, pooled) per scale."""
    from hexwarp.analysis.plots import plot_success
    from hexwarp.analysis.stats import TERRAIN_TYPES, success_table, write_csv

    entries = [parse_scaled_records(spec) for spec in args.records]
    scales = sorted({scale for scale, _, _ in entries})
    records = []
    for scale, path, renames in entries:
        index = scales.index(scale)  # the scale's position stands in for the level
        records += [SuccessRecord(r.method, r.terrain_type, index, r.success, r.outcome)
                    for r in select_methods(read_records_or_fail(path, args.min_distance_m), renames, path)]
    if not records:
        raise CliError("the records CSVs hold no episodes")
    table = success_table(records, confidence=args.confidence)
    prefix = Path(args.out)
    csv_path = write_csv(prefix.with_name(prefix.name + ".csv"),
                         ("scale", "method", "terrain_type", "successes", "n", "rate", "ci_lo", "ci_hi"),
                         ((scales[c.level], c.method, c.terrain_type, c.successes, c.n, repr(c.rate), repr(c.ci_lo),
                           repr(c.ci_hi)) for c in table))
    per_cell = sorted({cell.n for cell in table})
    note = f"episodes per point: {per_cell[0]}–{per_cell[-1]}; {args.confidence:.0%} Wilson intervals"
    if args.note:
        note += f"; {args.note}"
    labels = {index: f"x{scale:g}" for index, scale in enumerate(scales)}
    types = [t for t in TERRAIN_TYPES if any(c.terrain_type == t for c in table)]
    png = plot_success(table, prefix.with_name(prefix.name + ".png"), note, terrain_types=types,
                       title=args.title, level_labels=labels, xlabel="terrain ranges, multiple of the training range")
    print(f"wrote {png} and {csv_path} ({len(records)} episodes, {len(table)} points)")


def add_curves_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("curves", help="learning curves (mean ± std over seeds) from TensorBoard runs")
    parser.add_argument("--runs", nargs="+", required=True, metavar="METHOD=GLOB",
                        help="GLOB matches a method's run folders, one per seed (quote it); TABLE.csv[.gz]#NAME "
                             "instead takes one seed's curve from a table written earlier (rows of n = 1), for runs "
                             "whose logs are gone, and TABLE.csv[.gz] every seed of it (a record's curves.csv.gz; a "
                             "table of one mean over seeds is used as it is); a method given several entries pools "
                             "their seeds")
    parser.add_argument("--tags", nargs="+", default=list(DEFAULT_TAGS), metavar="TAG",
                        help=f"TensorBoard scalar tags, one panel each (default: {' '.join(DEFAULT_TAGS)})")
    parser.add_argument("--out", required=True, metavar="PREFIX", help="writes PREFIX.png and PREFIX.csv")
    parser.add_argument("--title", default="Training curves")
    parser.add_argument("--card", default="unspecified card", help="accelerator the runs used, for the scale note")
    parser.add_argument("--note", default="", help="extra text for the scale note")
    parser.add_argument("--ddof", type=int, default=0, choices=(0, 1),
                        help="std over seeds: 0 = population (numpy default), 1 = sample")
    parser.add_argument("--gzip_csv", action="store_true",
                        help="write PREFIX.csv.gz instead (how docs/figures keeps its per-iteration tables small)")
    parser.set_defaults(handler=run_curves)


def add_min_distance_option(parser: argparse.ArgumentParser) -> None:
    """`success` and `stress` re-score stored episodes CSVs with a walking distance."""
    parser.add_argument("--min_distance_m", type=float, default=None,
                        help="read success-eval episodes CSVs instead and count a success only if the robot covered "
                             "this many metres (re-scores stored evaluations; 0 = base contact alone)")


def add_success_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("success", help="success rate vs terrain level from a per-episode records CSV")
    parser.add_argument("--csv", required=True, metavar="IN",
                        help="per-episode records with columns method,terrain_type,level,success (or an "
                             "episodes CSV, with --min_distance_m)")
    add_min_distance_option(parser)
    parser.add_argument("--out", required=True, metavar="PREFIX", help="writes PREFIX.png and PREFIX.csv (table)")
    parser.add_argument("--confidence", type=float, default=0.95)
    parser.add_argument("--min_rate", type=float, default=0.8,
                        help="success rate that counts as 'keeps walking' in PREFIX_levels.csv (default 0.8)")
    parser.add_argument("--note", default="", help="extra text for the scale note (seeds, card, ...)")
    parser.set_defaults(handler=run_success)


def add_stress_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("stress", help="success rate vs the scale of the terrain ranges (records per scale)")
    parser.add_argument("--records", nargs="+", required=True, metavar="SCALE=CSV[#METHOD[=NAME],...]",
                        help="success-eval records CSV of each scale (e.g. 1.5=x1.5_records.csv); repeat a scale to pool; "
                             "#METHOD=NAME,... keeps only those methods, renamed (e.g. #cpg_rl=cpg_rl_seed2,cpg)")
    add_min_distance_option(parser)
    parser.add_argument("--out", required=True, metavar="PREFIX", help="writes PREFIX.png and PREFIX.csv")
    parser.add_argument("--confidence", type=float, default=0.95)
    parser.add_argument("--title", default="Success rate beyond the training range (hardest level alone)")
    parser.add_argument("--note", default="", help="extra text for the scale note (robots, card, checkpoint)")
    parser.set_defaults(handler=run_stress)


def run_record(args: argparse.Namespace) -> None:
    from hexwarp.experiments.records import RecordError, record_runs

    folders = sorted({Path(p) for pattern in args.runs for p in glob.glob(pattern) if Path(p).is_dir()})
    if not folders:
        raise CliError(f"no run folders matched {' '.join(args.runs)}")
    try:
        records, skipped = record_runs(folders, args.out, args.iterations, runs_csv=args.runs_csv, figure=args.figure)
    except RecordError as error:
        raise CliError(str(error)) from None
    for reason in skipped:
        print(f"skipped {reason}")
    if not records:
        raise CliError(f"none of the {len(folders)} folders ends a training at model_{args.iterations - 1}.pt")
    for record in records:
        print(f"recorded {record.task} seed{record.seed} ({len(record.chain)} folders, iteration {record.iteration}): "
              f"{Path(args.out) / record.task / record.name}")
    print(f"curves in {', '.join(sorted({str(Path(args.out) / r.task / 'curves.csv.gz') for r in records}))}"
          + (f"; rows in {args.runs_csv}" if args.runs_csv else ""))


def add_record_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("record", help="keep finished trainings in the repository: slim actors, params, "
                                                  "curve tables, runs.csv rows")
    parser.add_argument("--runs", nargs="+", required=True, metavar="GLOB",
                        help="run folders of the trainings, resumed folders included (quote it), e.g. "
                             "'logs/paper/hexapod_rough/*_seed*'")
    parser.add_argument("--iterations", type=int, required=True,
                        help="the trainings' length: only one that reached model_<iterations - 1>.pt is recorded")
    parser.add_argument("--out", default="policies/paper", help="the records' root (default policies/paper)")
    parser.add_argument("--runs_csv", default=None, help="add a row per seed to this run table (e.g. docs/runs.csv)")
    parser.add_argument("--figure", default="", help="the figures the runs feed, for the runs.csv rows")
    parser.set_defaults(handler=run_record)


# The simulating commands (hexwarp.experiments.eval_cli) import the simulator in their handlers only,
# so this module stays free of it; success-eval's records CSV is what `success` re-plots.
COMMANDS: tuple[Callable[[argparse._SubParsersAction], None], ...] = (
    add_curves_command,
    add_success_command,
    add_stress_command,
    add_success_eval_command,
    add_gait_eval_command,
    add_record_command,
    add_gait_switch_command,
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hexwarp eval",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add_command in COMMANDS:
        add_command(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns 0, or exits with status 2 and a one-line message on a user error."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.handler(args)
    except (CliError, EvalCliError) as error:
        parser.exit(2, f"{parser.prog} {args.command}: error: {error}\n")
    return 0


def cli(argv: Sequence[str] | None = None) -> None:
    """The command line (`hexwarp eval`)."""
    sys.exit(main(argv))


if __name__ == "__main__":
    cli()
