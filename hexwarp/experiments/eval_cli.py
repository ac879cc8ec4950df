"""The simulating commands of ``hexwarp eval``: success-eval (Fig. 7), gait-eval (Fig. 8) and
gait-switch (gait changes at run time).

Argument parsing needs no simulator; the handlers import it when they run.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hexwarp.analysis.stats import AIRBORNE_HEIGHT_M
from hexwarp.cli import add_verbose_flag
from hexwarp.experiments.maps import EVAL_TERRAIN_TYPES, TERRAIN_LABELS
from hexwarp.experiments.methods import EvalCliError, MethodSpec, parse_method_spec, resolve_checkpoint
from hexwarp.experiments.success_eval import DEFAULT_MIN_PROGRESS
from hexwarp.rl.policies import PolicyFactory, checkpoint_policy


def parse_env_overrides(pairs: Sequence[str]) -> dict[str, Any]:
    """--env KEY=VALUE pairs, parsed as train.py parses them; a bad pair is a CLI error."""
    from hexwarp.cli import CliError, parse_overrides

    try:
        return parse_overrides(list(pairs))
    except CliError as error:
        raise EvalCliError(str(error)) from None


def setup_device(device: str | None, verbose: bool = False) -> str:
    """The device to simulate on (checked), quiet Warp module loading (unless --verbose), and CPU threads
    left to Warp."""
    from hexwarp.cli import CliError, choose_device, configure_cpu_threads, configure_warp

    configure_warp(verbose)  # per-module load lines would drown the progress lines
    try:
        device = choose_device(device)
    except CliError as error:
        raise EvalCliError(str(error)) from None
    if device == "cpu":
        configure_cpu_threads()
    return device


# what an evaluation decides, not the training run: its map (terrain.*), its episode length, and that
# robots stay on their block (no curriculum) and a thrown one ends as thrown (no speed guard)
EVALUATION_KEYS = ("curriculum", "max_base_speed", "sim.episode_length_s")


@dataclass(frozen=True)
class PolicySource:
    """Where a --methods entry's policy comes from, and the env config it was trained with."""

    make_policy: PolicyFactory | None  # None: the plain CPG
    where: str  # a line for the log
    trained_overrides: dict[str, Any]  # --env keys of its training run that the evaluation does not set itself

    def env_overrides(self, user: dict[str, Any]) -> dict[str, Any]:
        """The training run's config with this command's --env on top (a stress test or a held-out
        terrain seed changes what it names, and only that)."""
        return {**self.trained_overrides, **user}


def policy_source(spec: MethodSpec, log_root: str) -> PolicySource:
    """The policy of a spec, read and checked before anything is simulated."""
    from hexwarp.cli import trained_env_overrides
    from hexwarp.tasks import get_task

    path = resolve_checkpoint(spec, log_root)
    if path is None:
        return PolicySource(None, f"{spec.method}: {spec.task} (no checkpoint)", {})
    restored = {key: value for key, value in trained_env_overrides(path, get_task(spec.task)).items()
                if key not in EVALUATION_KEYS and not key.startswith("terrain.")}
    where = f"{spec.method}: {path}"
    if restored:
        where += "; env config of its training run: " + ", ".join(f"{k}={v!r}" for k, v in sorted(restored.items()))
    return PolicySource(checkpoint_policy(path), where, restored)


def run_success_eval(args: argparse.Namespace) -> None:
    """CLI handler: evaluate every spec, write PREFIX_records.csv, PREFIX_episodes.csv, PREFIX.csv, PREFIX.png."""
    from hexwarp.analysis.plots import save_success_outputs
    from hexwarp.analysis.stats import success_table, write_success_records_csv
    from hexwarp.experiments.reports import device_name, success_note, success_warnings, write_episodes_csv
    from hexwarp.experiments.success_eval import (EpisodeOutcome, Member, evaluate_success_episodes,
                                                  evaluate_success_group)

    specs = [parse_method_spec(entry) for entry in args.methods]
    overrides = parse_env_overrides(args.env)
    device = setup_device(args.device, args.verbose)
    sources = [policy_source(spec, args.log_root) for spec in specs]  # fail on a bad checkpoint before simulating
    # entries of one task and one config (a task's seeds) share one env and its map: one build for them all
    groups: dict[str, list[int]] = {}
    for index, (spec, source) in enumerate(zip(specs, sources, strict=True)):
        key = json.dumps([spec.task, source.env_overrides(overrides)], sort_keys=True, default=repr)
        groups.setdefault(key, []).append(index)
    outcomes: list[EpisodeOutcome] = []
    for indices in groups.values():
        first, seed = specs[indices[0]], args.seed + indices[0]
        for index in indices:
            print(f"[success-eval] {sources[index].where} (env seed {seed}"
                  + (f", one env with {len(indices) - 1} more" if len(indices) > 1 else "") + ")", flush=True)
        common = dict(robots_per_cell=args.robots_per_cell, levels=args.levels, terrain_types=args.terrain_types,
                      seconds=args.seconds, device=device, seed=seed,
                      env_overrides=sources[indices[0]].env_overrides(overrides), max_envs=args.max_envs,
                      keep_on_block=not args.training_blocks, min_progress=args.min_progress)
        try:
            if len(indices) == 1:
                outcomes += evaluate_success_episodes(first.task, first.method,
                                                      make_policy=sources[indices[0]].make_policy, **common)
            else:
                outcomes += evaluate_success_group(
                    first.task, [Member(specs[i].method, make_policy=sources[i].make_policy) for i in indices],
                    **common)
        except (ValueError, KeyError) as error:
            raise EvalCliError(f"{first.method}: {error}") from None
    records = [o.record() for o in outcomes]
    prefix = Path(args.out)
    records_path = prefix.with_name(prefix.name + "_records.csv")
    write_success_records_csv(records_path, records)
    episodes_path = write_episodes_csv(prefix.with_name(prefix.name + "_episodes.csv"), outcomes)
    table = success_table(records, confidence=args.confidence)
    note = success_note(outcomes, robots_per_cell=args.robots_per_cell, seconds=args.seconds,
                        confidence=args.confidence, device=device_name(device), training_blocks=args.training_blocks,
                        extra=args.note)
    png, table_path, summary_path = save_success_outputs(
        prefix, table, note, args.min_rate,
        title="Success rate by terrain difficulty (no base-ground contact, walked, not airborne or thrown)")
    for line in success_warnings(outcomes, args.min_progress):
        print(line)
    print(f"wrote {png}, {table_path}, {summary_path}, {records_path} and {episodes_path} "
          f"({len(records)} episodes, {len(table)} cells)")


def run_gait_eval(args: argparse.Namespace) -> None:
    """CLI handler: roll out every spec on its (flat) task, write PREFIX.csv, PREFIX.png and gait diagrams."""
    from hexwarp.analysis.plots import plot_gait_diagram, plot_gait_quality
    from hexwarp.experiments.gait_eval import gait_metrics, rollout_gait
    from hexwarp.experiments.reports import device_name, write_gait_csv

    specs = [parse_method_spec(entry) for entry in args.methods]
    if len({spec.method for spec in specs}) != len(specs):
        raise EvalCliError("gait-eval: each method name may appear once in --methods")
    overrides = parse_env_overrides(args.env)
    device = setup_device(args.device, args.verbose)
    sources = [policy_source(spec, args.log_root) for spec in specs]
    prefix = Path(args.out)
    metrics: dict[str, dict[str, Any]] = {}
    for spec, source in zip(specs, sources, strict=True):
        print(f"[gait-eval] {source.where}", flush=True)
        try:
            rollout = rollout_gait(spec.task, spec.method, num_envs=args.num_envs, seconds=args.seconds,
                                   warmup_s=args.warmup, make_policy=source.make_policy, device=device,
                                   seed=args.seed, env_overrides=source.env_overrides(overrides))
        except (ValueError, KeyError) as error:
            raise EvalCliError(f"{spec.method}: {error}") from None
        metrics[spec.method] = gait_metrics(rollout)
        standing = np.flatnonzero(~rollout.fell)
        if standing.size:
            plot_gait_diagram(rollout.contact[:, standing[0]], rollout.dt,
                              prefix.with_name(f"{prefix.name}_diagram_{spec.method}.png"),
                              title=f"{spec.method}: gait diagram (bars = stance)")
    csv_path = write_gait_csv(prefix.with_name(prefix.name + ".csv"), metrics)
    fallen = ", ".join(f"{m}={v['fallen']}" for m, v in metrics.items())
    note = (f"{args.num_envs} robots per method, {args.seconds:g} s after {args.warmup:g} s warm-up; "
            f"fallen (excluded): {fallen}; device: {device_name(device)}")
    if args.note:
        note += f"; {args.note}"
    png = plot_gait_quality(metrics, prefix.with_name(prefix.name + ".png"), scale_note=note)
    print(f"wrote {png} and {csv_path}")


def run_gait_switch(args: argparse.Namespace) -> None:
    """CLI handler: walk every spec through the gait schedule, write PREFIX.csv (one row per gait and method)."""
    from hexwarp.analysis.stats import write_csv
    from hexwarp.envs.config import GAIT_PHASES
    from hexwarp.experiments.gait_switch import rollout_gait_switch, segment_rows
    from hexwarp.experiments.reports import device_name

    unknown = [g for g in args.gaits if g not in GAIT_PHASES]
    if unknown or len(args.gaits) < 2:
        raise EvalCliError(f"--gaits {' '.join(args.gaits)}: give >= 2 of {', '.join(GAIT_PHASES)}")
    if args.every < 2 * args.window:
        raise EvalCliError(f"--every {args.every:g}: must hold the switch and the steady window, >= 2 x --window "
                           f"= {2 * args.window:g} s")
    specs = [parse_method_spec(entry) for entry in args.methods]
    overrides = parse_env_overrides(args.env)
    device = setup_device(args.device, args.verbose)
    sources = [policy_source(spec, args.log_root) for spec in specs]
    rows: list[dict[str, Any]] = []
    for spec, source in zip(specs, sources, strict=True):
        print(f"[gait-switch] {source.where}", flush=True)
        try:
            record = rollout_gait_switch(spec.task, spec.method, args.gaits, every_s=args.every,
                                         num_envs=args.num_envs, make_policy=source.make_policy, device=device,
                                         seed=args.seed, env_overrides=source.env_overrides(overrides))
        except (ValueError, KeyError) as error:
            raise EvalCliError(f"{spec.method}: {error}") from None
        rows += segment_rows(record, window_s=args.window)
    columns = list(dict.fromkeys(k for row in rows for k in row))
    path = write_csv(Path(args.out).with_name(Path(args.out).name + ".csv"), columns,
                     ([row.get(k, "") for k in columns] for row in rows))
    for row in rows:
        switch = (f"settle {row['settle_s_median']:.2f} / {row['settle_s_max']:.2f} s, joint speed "
                  f"{row['switch_joint_speed']:.2f} rad/s, slip {row['switch_slip']:.3f} m/s, speed "
                  f"{row['switch_forward_speed']:.2f} m/s; " if "settle_s_max" in row else "")
        print(f"{row['method']:>8} {row['from'] or 'start':>8} -> {row['gait']:<8} {switch}steady: joint speed "
              f"{row['steady_joint_speed']:.2f} rad/s, slip {row['steady_slip']:.3f} m/s, speed "
              f"{row['forward_speed']:.2f} m/s (command {row['command_speed']:.2f}), |v - command| "
              f"{row['lin_vel_error']:.3f} m/s, yaw-rate error {row['yaw_rate_error']:.3f} rad/s, falls {row['falls']}")
    print(f"wrote {path} ({args.num_envs} robots per method, {args.every:g} s per gait; device: {device_name(device)})")


def _add_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--methods", nargs="+", required=True, metavar="NAME=TASK[:RUN[:CKPT]]",
                        help="one entry per method; RUN: folder, -1 (newest), glob, or a path with a / to a run "
                             "folder; CKPT: iteration or -1")
    parser.add_argument("--out", required=True, metavar="PREFIX")
    parser.add_argument("--device", default=None, help="cuda:0, cpu, ... (default: cuda if available)")
    parser.add_argument("--seed", type=int, default=1, help="env seed (spawn points, commands, CPG phases)")
    parser.add_argument("--log_root", default="logs", help="where train.py wrote logs/<task>/<run>/")
    parser.add_argument("--env", action="append", default=[], metavar="KEY=VALUE",
                        help="env config override (JSON value), repeatable, e.g. --env terrain.seed=3 or "
                             "--env sim.dt=0.0005 --env sim.substeps=10 for 2 kHz physics")
    parser.add_argument("--note", default="", help="extra text for the figure's scale note")
    add_verbose_flag(parser)


def add_success_eval_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "success-eval", help="Fig. 7: success rate per terrain type and level (simulates; needs Warp)",
        description="Each robot walks one episode on a fixed terrain block, by default a block enlarged to hold "
                    "the whole episode; success = no base-ground contact, at least --min_progress of the commanded "
                    f"distance covered, the base never more than {AIRBORNE_HEIGHT_M} m above the ground, and no energy "
                    "the joints did not supply (a failure is named in the episodes CSV: fell, tumbled, stalled, or "
                    "thrown by the contacts). "
                    "Writes PREFIX_records.csv (re-plot with `success`), PREFIX_episodes.csv, PREFIX.csv, PREFIX.png. "
                    "Repeating a NAME pools its entries (e.g. one per training seed). Entries of one task and one "
                    "config (a task's seeds) share one env and its map, built once: each entry drives its own "
                    "robots, all on the same cells, with env seed --seed + i of the group's first entry i (from "
                    "0); an entry's episodes depend on its group, not on the other groups.")
    _add_common(parser)
    parser.add_argument("--robots_per_cell", type=int, required=True, metavar="M",
                        help="robots per (terrain type, level) and --methods entry")
    parser.add_argument("--levels", type=int, nargs="+", default=None, help="difficulty levels (default: all)")
    parser.add_argument("--terrain_types", nargs="+", default=list(EVAL_TERRAIN_TYPES),
                        choices=sorted({*TERRAIN_LABELS, *TERRAIN_LABELS.values()}))
    parser.add_argument("--seconds", type=float, default=None, help="episode length (default: the task's, 20 s)")
    parser.add_argument("--max_envs", type=int, default=4096, help="robots simulated at once (batches beyond)")
    parser.add_argument("--confidence", type=float, default=0.95)
    parser.add_argument("--min_rate", type=float, default=0.8,
                        help="success rate that counts as 'keeps walking' in PREFIX_levels.csv (default 0.8)")
    parser.add_argument("--min_progress", type=float, default=DEFAULT_MIN_PROGRESS,
                        help="a success must also cover this share of the distance the slowest command asks for in "
                             f"the episode (default {DEFAULT_MIN_PROGRESS}: 8 m of 16 m at 0.8 m/s for 20 s); "
                             "0 scores base contact alone")
    parser.add_argument("--training_blocks", action="store_true",
                        help="evaluate on the training map's blocks (8 m) instead of whole-episode blocks: a robot "
                             "then leaves its block within ~4 s and the per-level rates mix in the neighbours")
    parser.set_defaults(handler=run_success_eval)


def add_gait_eval_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "gait-eval", help="Fig. 8: duty factor, foot clearance, base roll/pitch RMS, yaw-rate error and path progress "
                          "(simulates)",
        description="Rolls each method out, skips the warm-up, and writes PREFIX.csv, PREFIX.png and "
                    "PREFIX_diagram_<method>.png. Robots that fall are left out of the averages.")
    _add_common(parser)
    parser.add_argument("--num_envs", type=int, default=16)
    parser.add_argument("--seconds", type=float, default=10.0, help="recorded time after the warm-up")
    parser.add_argument("--warmup", type=float, default=2.0, help="seconds not recorded (gait start-up)")
    parser.set_defaults(handler=run_gait_eval)


def add_gait_switch_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "gait-switch", help="gait changes at run time: convergence time, joint speeds and walking across each switch "
                            "(simulates)",
        description="Each method's robots start in the first of --gaits and switch (env.set_gait, blended over "
                    "cpg.gait_transition_s) to the next one every --every seconds. Writes PREFIX.csv: per gait, the "
                    "switch into it (the first --window seconds: settle time of the oscillators' phase lags, largest "
                    "joint speed, stance-foot slip, speed) and steady walking in it (the last --window seconds: the "
                    "same and the tracking errors and falls).")
    _add_common(parser)
    parser.add_argument("--gaits", nargs="+", default=["tripod", "tetrapod", "wave"], help="the schedule, in order")
    parser.add_argument("--every", type=float, default=5.0, help="seconds per gait (default 5)")
    parser.add_argument("--window", type=float, default=2.0, help="seconds of the switch and of steady walking")
    parser.add_argument("--num_envs", type=int, default=8)
    parser.set_defaults(handler=run_gait_switch)
