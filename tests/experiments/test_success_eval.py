"""The success evaluation on tiny CPU setups: outcomes, cells, counts, the failure criteria.

Every simulation here is small (<= 12 envs, <= 800 steps) because the CI machine has 2 cores.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest
import torch

from hexwarp.analysis.stats import success_table
from hexwarp.experiments.maps import TERRAIN_LABELS
from hexwarp.experiments.success_eval import (EpisodeOutcome, evaluate_success, evaluate_success_episodes,
                                              footprint_clearance)
from hexwarp.rl.policies import untrained_policy

from .tiny_maps import EXPECTED_CELLS, TINY_TERRAIN, tiny_col_types

torch.set_num_threads(1)


# ----------------------------------------------------------------------------- outcomes
def test_a_thrown_base_is_a_failure_and_says_so() -> None:
    walking = EpisodeOutcome("cpg", "waves", 9, 2, True, math.nan, 1.0, 20.0, 0.33)
    thrown = EpisodeOutcome("cpg", "waves", 9, 3, True, math.nan, 0.3, 412.0, 1.7)
    thrown_then_fell = EpisodeOutcome("cpg", "waves", 9, 3, False, 2.0, 0.3, 40.0, 1.7)
    assert not walking.thrown and walking.outcome == "success" and walking.record().success
    assert thrown.thrown and thrown.outcome == "thrown" and not thrown.record().success
    assert thrown_then_fell.outcome == "thrown" and not thrown_then_fell.record().success
    assert not thrown.stalled  # a throw is named as a throw, not as a stall


def test_audited_episodes_tell_a_tumble_from_a_throw() -> None:
    """With the energy audit a base far up is a tumble (the robot's own energy) unless the contacts gave energy."""
    tumbled = EpisodeOutcome("cpg", "slopes", 9, 3, True, math.nan, 0.4, 28.0, 1.2, max_energy_gain_j_per_kg=0.15)
    thrown_low = EpisodeOutcome("cpg", "slopes", 9, 3, False, 1.0, 1.0, 2.0, 0.4, max_energy_gain_j_per_kg=5.0)
    assert tumbled.outcome == "tumbled" and not tumbled.thrown and not tumbled.record().success
    assert not tumbled.stalled and tumbled.record().outcome == "tumbled"
    assert thrown_low.thrown and thrown_low.outcome == "thrown" and not thrown_low.record().success


def test_a_robot_that_does_not_walk_is_stalled_not_a_success() -> None:
    walked = EpisodeOutcome("cpg", "slopes", 9, 2, True, math.nan, 1.0, 17.0, 0.3, min_distance_m=8.0)
    stuck = EpisodeOutcome("cpg", "slopes", 9, 2, True, math.nan, 1.0, 0.9, 0.3, min_distance_m=8.0)
    fell = EpisodeOutcome("cpg", "slopes", 9, 2, False, 3.0, 1.0, 2.0, 0.3, min_distance_m=8.0)
    assert walked.record().success and not walked.stalled
    assert stuck.stalled and not stuck.record().success and stuck.outcome == "stalled"
    assert not fell.stalled and not fell.record().success and fell.outcome == "fell"


def test_footprint_clearance_measures_above_the_highest_ground_in_reach() -> None:
    """In a V-shaped pit the feet stand on the walls: the base is not 'high' because the point under it is low."""
    def pit(xy: torch.Tensor) -> torch.Tensor:  # 45 deg walls meeting at x = 0
        return xy[:, 0].abs()

    def flat(xy: torch.Tensor) -> torch.Tensor:
        return torch.full((xy.shape[0],), 0.5)

    base = torch.tensor([[0.0, 0.0, 0.2], [3.0, 1.0, 5.0]], dtype=torch.float64)
    torch.testing.assert_close(footprint_clearance(base, pit, radius=0.4),
                               torch.tensor([0.2 - 0.4, 5.0 - 3.4], dtype=torch.float64))
    torch.testing.assert_close(footprint_clearance(base, flat), base[:, 2] - 0.5)


# ----------------------------------------------------------------------------- simulated
def test_success_eval_fails_a_cpg_that_steps_in_place() -> None:
    """A stride of 0 keeps the robot up but in place: no base contact, yet not walking the block."""
    kw = dict(robots_per_cell=1, levels=[0], terrain_types=["wave"], seconds=2.0, env_overrides=TINY_TERRAIN)
    walking = evaluate_success_episodes("hexapod_rough_cpg", "cpg", **kw)
    in_place = evaluate_success_episodes("hexapod_rough_cpg", "cpg", **{
        **kw, "env_overrides": {**TINY_TERRAIN, "action.fixed_d_step": 0.0}})
    assert all(o.min_distance_m == pytest.approx(0.8) for o in walking + in_place)  # 0.5 x 0.8 m/s x 2 s
    assert all(o.outcome == "success" and o.record().success for o in walking)
    assert all(o.success and o.outcome == "stalled" and not o.record().success for o in in_place)


def test_success_eval_counts_contact_overflow_per_episode() -> None:
    """A budget too small for six feet overflows on every step of every robot, and each episode says so."""
    tiny_budget = {**TINY_TERRAIN, "sim.nconmax": 2, "sim.njmax": 8}
    outcomes = evaluate_success_episodes("hexapod_rough_cpg", "cpg", robots_per_cell=1, seconds=0.2,
                                         env_overrides=tiny_budget, levels=[0])
    assert outcomes
    for o in outcomes:  # every step up to the end of the episode, or to the fall that ended it
        assert o.overflow_steps == round((0.2 if o.success else o.fall_time_s) / 0.005)


def test_success_eval_cells_and_counts() -> None:
    """Plain CPG in two batches (12 robots, 8 at a time) and an untrained cpg_rl actor."""
    col_types = tiny_col_types()
    cpg = evaluate_success_episodes("hexapod_rough_cpg", "cpg", robots_per_cell=2, seconds=0.5,
                                    env_overrides=TINY_TERRAIN, max_envs=8)
    cpg_rl = evaluate_success("hexapod_rough", "cpg_rl", robots_per_cell=1, seconds=0.5,
                              env_overrides=TINY_TERRAIN, make_policy=untrained_policy)
    assert Counter((o.terrain_type, o.level) for o in cpg) == {cell: 2 for cell in EXPECTED_CELLS}
    assert Counter((r.terrain_type, r.level) for r in cpg_rl) == {cell: 1 for cell in EXPECTED_CELLS}
    assert all(TERRAIN_LABELS[col_types[o.col]] == o.terrain_type for o in cpg)
    for o in cpg:
        assert 0.0 <= o.time_on_block <= 1.0 and o.distance_m >= 0.0
        assert 0.1 < o.max_height_m < 0.6 and not o.thrown  # standing ~0.2 m, spawned ~0.33 m above the ground
        assert o.max_energy_gain_j_per_kg < 0.5  # audited every episode, and walking gains no energy
        assert o.overflow_steps == 0  # the default contact budget holds six feet on every block
        assert math.isnan(o.fall_time_s) == o.success
    # level 0 is flat for waves and slopes: the plain CPG walks half a second without touching down
    assert all(o.success for o in cpg if o.level == 0 and o.terrain_type != "random_uniform")
    table = success_table([o.record() for o in cpg] + cpg_rl)
    assert {(c.method, c.terrain_type, c.level) for c in table} == {(m, t, lv) for m in ("cpg", "cpg_rl")
                                                                   for t, lv in EXPECTED_CELLS}
    assert sum(c.n for c in table) == 12 + 6
    assert all(0 <= c.successes <= c.n and c.ci_lo <= c.rate <= c.ci_hi for c in table)


def test_success_fails_when_spawned_lying_on_the_ground() -> None:
    """The criterion can fail: a base spawned inside the ground touches it on the first step."""
    lying = {**TINY_TERRAIN, "robot.spawn_clearance": -0.18}  # base centre 2 cm above the ground, half-height 4 cm
    outcomes = evaluate_success_episodes("hexapod_rough_cpg", "cpg", robots_per_cell=1, levels=[0], seconds=0.1,
                                         env_overrides=lying)
    assert len(outcomes) == 3
    assert not any(o.success for o in outcomes) and {o.outcome for o in outcomes} == {"fell"}
    assert all(math.isclose(o.fall_time_s, 0.005) for o in outcomes)  # first policy step; later resets ignored


def test_robots_stay_on_their_block_for_the_whole_episode() -> None:
    """4 s at ~0.9 m/s: on 4 m training blocks robots walk off theirs; the default (whole-episode) blocks hold them."""
    small = {"terrain.wave_wavelength": 4.0, "terrain.num_levels": 2, "terrain.border_size": 1.0}
    kept = evaluate_success_episodes("hexapod_rough_cpg", "cpg", robots_per_cell=1, levels=[0], seconds=4.0,
                                     env_overrides=small)
    left = evaluate_success_episodes("hexapod_rough_cpg", "cpg", robots_per_cell=1, levels=[0], seconds=4.0,
                                     env_overrides=TINY_TERRAIN, keep_on_block=False)
    assert all(o.distance_m > 2.5 for o in kept + left)  # they walked farther than half a 4 m block
    assert min(o.time_on_block for o in kept) == 1.0
    assert np.mean([o.time_on_block for o in left]) < 0.9


def test_trained_task_needs_a_policy() -> None:
    with pytest.raises(ValueError, match="policy"):
        evaluate_success("hexapod_rough", "cpg_rl", robots_per_cell=1, levels=[0], terrain_types=["wave"],
                         seconds=0.05, env_overrides=TINY_TERRAIN)


def test_a_group_of_policies_shares_one_env_each_its_own_block_on_the_same_cells(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A task's seeds evaluated together: one env (one map build), each policy acting on its own robots only."""
    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.experiments.success_eval import Member, evaluate_success_group

    builds, seen = [], {}
    init = HexapodEnv.__init__
    monkeypatch.setattr(HexapodEnv, "__init__", lambda self, *a, **k: builds.append(1) or init(self, *a, **k))

    def constant(value: float):
        def make(task, env):
            def act(obs):
                seen.setdefault(value, set()).add(obs.batch_size[0])
                return torch.full((obs.batch_size[0], env.num_actions), value)
            return act
        return make

    outcomes = evaluate_success_group("hexapod_rough", [Member("low", make_policy=constant(-1.0)),
                                                        Member("high", make_policy=constant(1.0))],
                                      robots_per_cell=1, seconds=0.5, env_overrides=TINY_TERRAIN, max_envs=8)
    assert len(builds) == 1 and seen == {-1.0: {4}, 1.0: {4}}  # 6 cells in 2 batches of 4 robots per policy
    by_method = {m: [o for o in outcomes if o.method == m] for m in ("low", "high")}
    cells = [(o.terrain_type, o.level, o.col) for o in by_method["low"]]
    assert Counter((t, lv) for t, lv, _ in cells) == {cell: 1 for cell in EXPECTED_CELLS}
    assert cells == [(o.terrain_type, o.level, o.col) for o in by_method["high"]]  # paired: the same cells
    low, high = (np.array([o.distance_m for o in by_method[m]]) for m in ("low", "high"))
    assert not np.allclose(low, high, atol=1e-3)  # each block walked under its own policy's actions
