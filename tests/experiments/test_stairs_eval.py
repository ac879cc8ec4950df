"""The success evaluation scores stairs blocks, also for the paper's tasks whose map has none (CPU, tiny)."""

from __future__ import annotations

from collections import Counter

import torch

from hexwarp.experiments.maps import EVAL_TERRAIN_TYPES, eval_task, map_terrain_type, with_evaluated_types
from hexwarp.experiments.success_eval import evaluate_success_episodes
from hexwarp.terrain import TerrainCfg, assign_column_types

torch.set_num_threads(1)

# 2 levels x 4 columns of 4 m blocks: the paper's three types plus the added stairs, one column each
TINY = {"terrain.wave_wavelength": 4.0, "terrain.block_size": (4.0, 4.0), "terrain.num_levels": 2,
        "terrain.num_cols": 4, "terrain.border_size": 1.0}


def test_stairs_is_an_evaluated_type() -> None:
    assert map_terrain_type("stairs") == "stairs" and map_terrain_type("stepping_stones") == "stepping_stones"
    paper = TerrainCfg()
    assert with_evaluated_types(paper, EVAL_TERRAIN_TYPES) == {}  # the paper's evaluation map stays as it was
    added = with_evaluated_types(paper, ("stairs", "wave"))["terrain.type_proportions"]
    assert added == (*paper.type_proportions, ("stairs", 1.0 / 3.0))


def test_paper_task_gets_stairs_blocks_for_the_evaluation() -> None:
    task, _ = eval_task("hexapod_rough_cpg", 2, terrain_types=("stairs", "slope"))
    counts = Counter(assign_column_types(task.env.terrain))
    assert counts["stairs"] >= 2 and counts["slope"] >= 2  # a hill and a pit of each
    assert min(task.env.terrain.block_size) > 40.0  # whole-episode blocks: a 20 s walk stays on its flight
    plain, _ = eval_task("hexapod_rough_cpg", 2)
    assert "stairs" not in dict(plain.env.terrain.type_proportions)
    given, _ = eval_task("hexapod_rough_cpg", 2, terrain_types=("stairs",),
                         env_overrides={"terrain.type_proportions": (("stairs", 1.0),)})
    assert dict(given.env.terrain.type_proportions) == {"stairs": 1.0}  # an explicit map wins


def test_plain_cpg_scored_on_stairs() -> None:
    outcomes = evaluate_success_episodes("hexapod_rough_cpg", "cpg", robots_per_cell=2, levels=[0, 1],
                                         terrain_types=("stairs",), seconds=0.3, env_overrides=TINY)
    assert Counter((o.terrain_type, o.level) for o in outcomes) == {("stairs", 0): 2, ("stairs", 1): 2}
    for o in outcomes:
        assert 0.0 <= o.time_on_block <= 1.0 and not o.thrown
        assert o.overflow_steps == 0
    # 0.3 s scores the cells, it does not test climbing: every robot stands on its block's centre platform
    assert all(0.1 < o.max_height_m < 0.6 for o in outcomes)
