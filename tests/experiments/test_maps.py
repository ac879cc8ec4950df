"""Map planning of the success evaluation: cells, whole-episode blocks, the border, the evaluated task."""

from __future__ import annotations

import math
from collections import Counter

import pytest

from hexwarp.envs.config import CommandCfg
from hexwarp.experiments.maps import (
    EVAL_TERRAIN_TYPES,
    cell_assignments,
    eval_task,
    map_terrain_type,
    on_map_border,
    slowest_speed,
    whole_episode_blocks,
)
from hexwarp.terrain import TerrainCfg, assign_column_types


def test_cell_assignments_spread_over_columns() -> None:
    col_types = ("random_uniform", "random_uniform", "wave", "slope", "slope")
    plan = cell_assignments(col_types, num_levels=3, terrain_types=("slope", "wave"), levels=(0, 2),
                            robots_per_cell=3)
    assert len(plan) == 2 * 2 * 3
    assert Counter((a.terrain_type, a.level) for a in plan) == {(t, lv): 3 for t in ("slope", "wave") for lv in (0, 2)}
    assert [a.col for a in plan if a.terrain_type == "slope" and a.level == 0] == [3, 4, 3]  # hill, pit, hill
    assert all(col_types[a.col] == a.terrain_type for a in plan)
    with pytest.raises(ValueError, match="no 'flat' column"):
        cell_assignments(col_types, 3, ("flat",), (0,), 1)
    with pytest.raises(ValueError, match="levels"):
        cell_assignments(col_types, 3, ("wave",), (3,), 1)
    with pytest.raises(ValueError, match="robots_per_cell"):
        cell_assignments(col_types, 3, ("wave",), (0,), 0)


def test_terrain_types_by_map_name_or_figure_label() -> None:
    assert map_terrain_type("waves") == "wave" and map_terrain_type("slope") == "slope"
    with pytest.raises(ValueError, match="unknown terrain type 'lava'"):
        map_terrain_type("lava")


def test_slowest_speed_of_the_command_ranges() -> None:
    assert slowest_speed(CommandCfg()) == pytest.approx(0.8)
    assert slowest_speed(CommandCfg(lin_vel_x=(-1.0, 1.0))) == 0.0
    sideways = CommandCfg(lin_vel_x=(-1.0, -0.6), lin_vel_y=(0.3, 0.5))
    assert slowest_speed(sideways) == pytest.approx(math.hypot(0.6, 0.3))


def test_border_keeps_a_full_episode_on_the_map() -> None:
    cfg = TerrainCfg()
    border = on_map_border(cfg, CommandCfg(), 20.0)  # 1 m/s for 20 s from anywhere on an 8 m block
    assert border >= 20.0 + 1.0 - 4.0
    assert math.isclose(border / cfg.horizontal_scale, round(border / cfg.horizontal_scale), abs_tol=1e-6)
    assert on_map_border(cfg, CommandCfg(), 0.5) == cfg.border_size  # never shrinks the map


def test_whole_episode_blocks_hold_the_reach() -> None:
    cfg = TerrainCfg()  # 8 m blocks, 20 columns, three types
    blocks = whole_episode_blocks(cfg, CommandCfg(), 20.0, EVAL_TERRAIN_TYPES)
    side, _ = blocks["terrain.block_size"]
    assert side >= 2.0 * (1.0 * 20.0 + 1.0 + 1.0)  # top command 1 m/s for 20 s, spawn scatter, margin
    assert math.isclose(side / cfg.wave_wavelength, round(side / cfg.wave_wavelength))  # waves keep their shape
    big = TerrainCfg(block_size=(side, side), num_cols=blocks["terrain.num_cols"])  # the overrides validate
    assert Counter(assign_column_types(big)) == {"random_uniform": 2, "wave": 2, "slope": 2}
    assert whole_episode_blocks(cfg, CommandCfg(), 1.0, EVAL_TERRAIN_TYPES) == {}  # 8 m already holds 1 s
    only_waves = whole_episode_blocks(cfg, CommandCfg(), 20.0, ("wave",))
    waves_map = TerrainCfg(block_size=(side, side), num_cols=only_waves["terrain.num_cols"])
    assert Counter(assign_column_types(waves_map))["wave"] >= 2


def test_the_evaluated_task_has_whole_episode_blocks_unless_told_otherwise() -> None:
    task, seconds = eval_task("hexapod_rough_cpg", 4)
    blocks = whole_episode_blocks(TerrainCfg(), task.env.commands, seconds, EVAL_TERRAIN_TYPES)
    assert seconds == 20.0 and task.env.num_envs == 4
    assert task.env.terrain.block_size == blocks["terrain.block_size"]
    assert task.env.terrain.num_cols == blocks["terrain.num_cols"]
    assert not task.env.curriculum and task.env.max_base_speed == 0.0  # robots stay put; a throw stays a throw
    assert task.env.terrain.border_size == on_map_border(task.env.terrain, task.env.commands, seconds)
    training, _ = eval_task("hexapod_rough_cpg", 4, keep_on_block=False)
    assert training.env.terrain.block_size == TerrainCfg().block_size
    assert training.env.terrain.num_cols == TerrainCfg().num_cols
    explicit, _ = eval_task("hexapod_rough_cpg", 4, env_overrides={"terrain.num_cols": 6})  # the user's map wins
    assert explicit.env.terrain.block_size == TerrainCfg().block_size and explicit.env.terrain.num_cols == 6
    short, seconds = eval_task("hexapod_rough_cpg", 1, seconds=1.0)  # 8 m blocks already hold 1 s
    assert seconds == 1.0 and short.env.terrain.block_size == TerrainCfg().block_size
    with pytest.raises(ValueError, match="flat ground"):
        eval_task("hexapod_flat_cpg", 1)
