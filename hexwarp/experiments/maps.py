"""Where the success evaluation's robots walk: one terrain block per robot, on a map that holds an episode.

Configs only, no simulator: the plan (which block each robot spawns on) and the map overrides (blocks
that hold a whole episode, a border nobody walks off) are decided before an env is built, so they can
be checked and tested without Warp.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from hexwarp.tasks import Task

EVAL_TERRAIN_TYPES: tuple[str, ...] = ("wave", "slope", "random_uniform")
"""Terrain column types of the success evaluation, as the terrain map names them."""
TERRAIN_LABELS: Mapping[str, str] = {"wave": "waves", "slope": "slopes", "random_uniform": "random_uniform",
                                     "stairs": "stairs", "stepping_stones": "stepping_stones"}
"""Map column type → label in records and figures (``stats.TERRAIN_TYPES`` plots the paper's three; pass
``terrain_types`` to plot stairs or stepping stones)."""
MAP_MARGIN_M = 1.0
"""Extra flat border beyond the farthest reachable point: about the robot's half length."""


@dataclass(frozen=True)
class CellAssignment:
    """Where one evaluation robot spawns: a terrain block (level = row, col = column)."""

    terrain_type: str
    level: int
    col: int


def map_terrain_type(name: str) -> str:
    """Accept either a map column type ('wave') or its figure label ('waves')."""
    if name in TERRAIN_LABELS:
        return name
    inverse = {label: kind for kind, label in TERRAIN_LABELS.items()}
    if name in inverse:
        return inverse[name]
    raise ValueError(f"unknown terrain type {name!r}; use one of {tuple(TERRAIN_LABELS)}")


def cell_assignments(col_types: Sequence[str], num_levels: int, terrain_types: Sequence[str],
                     levels: Sequence[int], robots_per_cell: int) -> list[CellAssignment]:
    """``robots_per_cell`` robots per (type, level), spread round-robin over that type's columns.

    Spreading matters for slopes, whose columns alternate hills and pits, and for random
    terrain, whose blocks differ per column.
    """
    if robots_per_cell < 1:
        raise ValueError(f"robots_per_cell must be >= 1, got {robots_per_cell}")
    bad_levels = [level for level in levels if not 0 <= level < num_levels]
    if bad_levels or not levels:
        raise ValueError(f"levels must be a non-empty subset of 0..{num_levels - 1}, got {list(levels)}")
    out = []
    for terrain_type in terrain_types:
        cols = [col for col, name in enumerate(col_types) if name == terrain_type]
        if not cols:
            raise ValueError(f"the terrain map has no {terrain_type!r} column (columns: {tuple(col_types)})")
        for level in levels:
            out.extend(CellAssignment(terrain_type, level, cols[k % len(cols)]) for k in range(robots_per_cell))
    return out


def slowest_speed(commands_cfg: Any) -> float:
    """The lowest planar speed the command ranges can ask for (0 when a range holds 0 for both axes)."""
    def nearest_zero(lo: float, hi: float) -> float:
        return 0.0 if lo <= 0.0 <= hi else min(abs(lo), abs(hi))

    return math.hypot(nearest_zero(*commands_cfg.lin_vel_x), nearest_zero(*commands_cfg.lin_vel_y))


def reach(commands_cfg: Any, seconds: float) -> float:
    """Farthest a robot can get from its spawn point in ``seconds`` at the top commanded speed."""
    return max(abs(v) for v in (*commands_cfg.lin_vel_x, *commands_cfg.lin_vel_y)) * seconds


def whole_episode_blocks(terrain_cfg: Any, commands_cfg: Any, seconds: float,
                         terrain_types: Sequence[str]) -> dict[str, Any]:
    """Terrain overrides that keep every robot on its own (type, level) block for a whole episode.

    On the training map (8 m blocks) a robot commanded at ~1 m/s leaves its block after ~4 s of a
    20 s episode and walks on the neighbours (other levels, other types), so a per-cell success
    rate would mostly measure them. Here a block's side grows to twice the reach (plus spawn
    scatter and margin), rounded up to whole wavelengths so the waves keep their shape and stay
    zero on the block edges; slopes keep their face angle over a longer face. The columns shrink
    to the fewest that give every evaluated type two of them (a hill and a pit for slopes), so the
    map stays small. Returns {} when the blocks are already big enough.
    """
    from hexwarp.terrain import assign_column_types

    needed = 2.0 * (reach(commands_cfg, seconds) + terrain_cfg.spawn_scatter + MAP_MARGIN_M)
    if needed <= min(terrain_cfg.block_size):
        return {}
    side = math.ceil(needed / terrain_cfg.wave_wavelength - 1e-9) * terrain_cfg.wave_wavelength
    for num_cols in range(1, terrain_cfg.num_cols + 1):
        types = assign_column_types(dataclasses.replace(terrain_cfg, num_cols=num_cols))
        if all(types.count(t) >= 2 for t in terrain_types):
            break
    return {"terrain.block_size": (side, side), "terrain.num_cols": num_cols}


def with_evaluated_types(terrain_cfg: Any, terrain_types: Sequence[str]) -> dict[str, Any]:
    """A `terrain.type_proportions` override that adds the evaluated types the map lacks, {} if none.

    So the paper's tasks can be scored on stairs (their training map has none): each missing type
    joins with the weight of the heaviest type already there. A map that already holds every
    evaluated type is left as it is, so the paper's evaluation map does not move.
    """
    weights = dict(terrain_cfg.type_proportions)
    missing = [t for t in terrain_types if weights.get(t, 0.0) <= 0.0]
    if not missing:
        return {}
    top = max(weights.values())
    kept = tuple((name, weight) for name, weight in terrain_cfg.type_proportions if name not in missing)
    return {"terrain.type_proportions": kept + tuple((name, top) for name in missing)}


def on_map_border(terrain_cfg: Any, commands_cfg: Any, seconds: float) -> float:
    """Flat border wide enough that no robot can walk off the heightfield within ``seconds``.

    Off the map there is no ground: a robot would fall forever, never touch the ground and so
    count as a success. Widening the flat border leaves every block unchanged.
    """
    needed = reach(commands_cfg, seconds) + terrain_cfg.spawn_scatter + MAP_MARGIN_M - 0.5 * min(terrain_cfg.block_size)
    step = terrain_cfg.horizontal_scale
    return max(terrain_cfg.border_size, math.ceil(max(needed, 0.0) / step - 1e-9) * step)


def eval_task(task_name: str, num_envs: int, *, seed: int | None = None, seconds: float | None = None,
              env_overrides: Mapping[str, Any] | None = None, terrain_types: Sequence[str] = EVAL_TERRAIN_TYPES,
              keep_on_block: bool = True, keep_on_map: bool = True) -> tuple[Task, float]:
    """The terrain task as the success evaluation runs it, and its episode length in seconds.

    The curriculum is off (robots stay on the block they are placed on) and so is the env's speed
    guard (a thrown robot must end as thrown, not as a time-out). ``keep_on_block`` enlarges the
    blocks to hold a whole episode (:func:`whole_episode_blocks`), ``keep_on_map`` widens the flat
    border (:func:`on_map_border`); an explicit ``terrain.block_size`` / ``terrain.num_cols`` or
    ``terrain.border_size`` override wins over either. An evaluated type the task's map lacks (stairs
    on a paper task) is added to it (:func:`with_evaluated_types`) unless ``terrain.type_proportions``
    is given.
    """
    from hexwarp.envs.config import with_overrides
    from hexwarp.tasks import resolve_task

    overrides: dict[str, Any] = {"curriculum": False, "max_base_speed": 0.0}
    if seconds is not None:
        overrides["sim.episode_length_s"] = float(seconds)
    user = dict(env_overrides or {})
    task = resolve_task(task_name, num_envs=num_envs, seed=seed, env_overrides={**overrides, **user})
    if task.env.terrain is None:
        raise ValueError(f"task {task_name} has flat ground; the success evaluation needs a terrain task")
    episode_s = task.env.sim.episode_length_s
    if "terrain.type_proportions" not in user:
        added = with_evaluated_types(task.env.terrain, terrain_types)
        if added:
            task = dataclasses.replace(task, env=with_overrides(task.env, added))
    if keep_on_block and "terrain.block_size" not in user and "terrain.num_cols" not in user:
        blocks = whole_episode_blocks(task.env.terrain, task.env.commands, episode_s, terrain_types)
        if blocks:
            task = dataclasses.replace(task, env=with_overrides(task.env, blocks))
    if keep_on_map and "terrain.border_size" not in user:
        border = on_map_border(task.env.terrain, task.env.commands, episode_s)
        if border > task.env.terrain.border_size:
            task = dataclasses.replace(task, env=with_overrides(task.env, {"terrain.border_size": border}))
    return task, episode_s
