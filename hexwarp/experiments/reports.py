"""What the evaluations write and say: the episodes and gait CSVs, the scale notes and the warnings.

Device-free: everything here takes recorded outcomes or metrics, so the wording and the columns are
tested without the simulator.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hexwarp.analysis.stats import AIRBORNE_HEIGHT_M, ENERGY_COLUMN, write_csv
from hexwarp.envs.energy import THROWN_ENERGY_J_PER_KG

if TYPE_CHECKING:
    from hexwarp.experiments.success_eval import EpisodeOutcome

EPISODE_COLUMNS = ("method", "terrain_type", "level", "col", "success", "fall_time_s", "time_on_block",
                   "distance_m", "max_height_m", ENERGY_COLUMN, "overflow_steps", "stalled", "thrown", "outcome")
"""`success` here is "no base contact"; `stalled` and `thrown` mark such an episode that covered less
than the walking distance or that the contacts threw, both failures in the records CSV (see
`stats.episode_outcome`); `outcome` is success, fell, tumbled, stalled or thrown."""
GAIT_COLUMNS = ("method", "metric", "leg", "value")


def write_episodes_csv(path: str | Path, outcomes: Sequence[EpisodeOutcome]) -> Path:
    """Per-episode details (block column, fall time, time on the block, distance, how it ended)."""
    return write_csv(path, EPISODE_COLUMNS, ((o.method, o.terrain_type, o.level, o.col, int(o.success),
                                              repr(o.fall_time_s), repr(o.time_on_block), repr(o.distance_m),
                                              repr(o.max_height_m), repr(o.max_energy_gain_j_per_kg),
                                              o.overflow_steps, int(o.stalled),
                                              int(o.thrown), o.outcome)
                                             for o in outcomes))


def write_gait_csv(path: str | Path, metrics_by_method: Mapping[str, Mapping[str, Any]],
                   leg_names: Sequence[str] | None = None) -> Path:
    """Long-format gait table: one row per (method, metric, leg); leg is empty for whole-body metrics."""
    from hexwarp.analysis.gait import LEG_NAMES

    legs = tuple(leg_names or LEG_NAMES)

    def rows() -> Iterator[tuple[str, str, str, str]]:
        for method, metrics in metrics_by_method.items():
            for name, value in metrics.items():
                values = np.atleast_1d(np.asarray(value, dtype=np.float64))
                if values.size == len(legs) and np.ndim(value) == 1:
                    for leg, v in zip(legs, values, strict=True):
                        yield method, name, leg, repr(float(v))
                else:
                    yield method, name, "", repr(float(values[0]))

    return write_csv(path, GAIT_COLUMNS, rows())


def cells_of(outcomes: Sequence[EpisodeOutcome]) -> list[tuple[str, str, int]]:
    """The (method, terrain type, level) cells the episodes belong to, sorted, for warnings."""
    return sorted({(o.method, o.terrain_type, o.level) for o in outcomes})


def off_block_warnings(outcomes: Sequence[EpisodeOutcome], min_share: float = 0.9) -> list[str]:
    """One line per (method, terrain type) whose robots spent on average less than ``min_share`` of
    the episode on the block they are scored on: their cells then mostly measure the neighbours."""
    shares: dict[tuple[str, str], list[float]] = {}
    for o in outcomes:
        shares.setdefault((o.method, o.terrain_type), []).append(o.time_on_block)
    return [f"{method} on {terrain}: robots were on the block they are scored on {np.mean(v):.0%} of the "
            f"episode; the per-level rates mix in neighbouring blocks (whole-episode blocks hold them: leave out "
            f"--training_blocks and any terrain.block_size / terrain.num_cols override)"
            for (method, terrain), v in sorted(shares.items()) if np.mean(v) < min_share]


def success_note(outcomes: Sequence[EpisodeOutcome], *, robots_per_cell: int, seconds: float | None,
                 confidence: float, device: str, training_blocks: bool, extra: str = "") -> str:
    """The figure's scale note: what the rates rest on and how many episodes failed for which reason."""
    length = f"{seconds:g} s" if seconds is not None else "task default (20 s)"
    blocks = "training map's blocks" if training_blocks else "whole-episode blocks"
    walk = outcomes[0].min_distance_m if outcomes else 0.0
    parts = [f"{robots_per_cell} robots per cell per entry", f"episode {length}", blocks,
             f"{confidence:.0%} Wilson intervals", f"device: {device}",
             f"success also needs >= {walk:.1f} m walked ({sum(o.outcome == 'stalled' for o in outcomes)} stalled)",
             f"on own block {np.mean([o.time_on_block for o in outcomes]) if outcomes else 0.0:.0%} of the time",
             f"{sum(o.outcome == 'tumbled' for o in outcomes)} tumbled and {sum(o.thrown for o in outcomes)} "
             "thrown (failures)",
             f"{sum(1 for o in outcomes if o.overflow_steps)} with contact overflow"]
    if extra:
        parts.append(extra)
    return "; ".join(parts)


def success_warnings(outcomes: Sequence[EpisodeOutcome], min_progress: float) -> list[str]:
    """The lines success-eval prints after its figure: every failure that is not a plain fall, by cell."""
    total = len(outcomes)
    lines = [f"warning: {line}" for line in off_block_warnings(outcomes)]
    thrown = [o for o in outcomes if o.thrown]
    if thrown:
        lines.append(f"warning: {len(thrown)} of {total} episodes were thrown (in one policy step the robot gained "
                     f"more than {THROWN_ENERGY_J_PER_KG} J/kg its joints did not supply: the contacts' doing; "
                     f"outcome 'thrown' in the episodes CSV): counted as failures, in cells {cells_of(thrown)}")
    tumbled = [o for o in outcomes if o.outcome == "tumbled"]
    if tumbled:
        lines.append(f"note: {len(tumbled)} of {total} episodes tumbled (the base rose more than {AIRBORNE_HEIGHT_M} m "
                     f"above the ground within its footprint on the robot's own energy: down a face, or a bounce; "
                     f"outcome 'tumbled'): counted as failures, in cells {cells_of(tumbled)}")
    stalled = [o for o in outcomes if o.outcome == "stalled"]
    if stalled:
        walk = stalled[0].min_distance_m
        lines.append(f"note: {len(stalled)} of {total} episodes had no base contact but covered less than "
                     f"{walk:.1f} m (--min_progress {min_progress} of the slowest command's distance): counted as "
                     f"failures, in cells {cells_of(stalled)}; --min_progress 0 scores base contact alone")
    overflowed = [o for o in outcomes if o.overflow_steps]
    if overflowed:
        lines.append(f"warning: {len(overflowed)} of {total} episodes overflowed the contact budget "
                     f"(sim.nconmax / sim.njmax; overflow_steps in the episodes CSV), in cells {cells_of(overflowed)}: "
                     f"contacts were dropped there, so raise the budget with --env sim.njmax=... and evaluate again")
    return lines


def device_name(device: str) -> str:
    """Human-readable accelerator for scale notes (the CUDA card's name, or 'CPU')."""
    import torch

    if device.startswith("cuda") and torch.cuda.is_available():
        return torch.cuda.get_device_name(torch.device(device))
    return "CPU"
