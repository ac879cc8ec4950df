"""Robots on every terrain block type and level stay on the surface; the curriculum task logs levels."""

from __future__ import annotations

import torch

from hexwarp.envs.config import EnvCfg, with_overrides
from hexwarp.envs.hexapod_env import HexapodEnv
from hexwarp.terrain import TerrainCfg

torch.set_num_threads(1)
SMALL_MAP = TerrainCfg(num_levels=3, num_cols=4, border_size=2.0, seed=4, type_proportions=(
    ("flat", 0.0), ("random_uniform", 0.25), ("wave", 0.25), ("slope", 0.5)))


def test_robots_on_every_block_rest_on_the_surface_for_two_seconds():
    levels, cols = SMALL_MAP.num_levels, SMALL_MAP.num_cols
    n = levels * cols
    cfg = with_overrides(EnvCfg(num_envs=n, terrain=SMALL_MAP, curriculum=False),
                         {"action.mode": "foot_rl", "sim.episode_length_s": 5.0})
    env = HexapodEnv(cfg, "cpu")
    assert set(env.sim.terrain.col_types) == {"random_uniform", "wave", "slope"}
    env.reset(levels=torch.arange(n) // cols, cols=torch.arange(n) % cols)
    zeros = torch.zeros(n, env.num_actions)
    worst_base, worst_foot = float("inf"), float("inf")
    for step in range(int(2.0 / env.policy_dt)):
        _, _, dones, _ = env.step(zeros)
        assert not dones.any(), f"a robot fell at step {step}: {dones.nonzero().flatten().tolist()}"
        if step % 20 == 0:
            s = env.signals()
            base_ground = env.sampler.sample(s.base_pos[:, :2])
            worst_base = min(worst_base, float((s.base_pos[:, 2] - base_ground).min()))
            foot_centre = s.foot_height + env.sim.spec.foot_radius  # above the ground right below it
            worst_foot = min(worst_foot, float(foot_centre.min()))
    assert worst_base > 0.10, f"base came within {worst_base:.3f} m of the terrain"
    assert worst_foot > 0.0, f"a foot centre went {worst_foot:.3f} m below the surface (fall-through)"
    # the terrain parameters grow with the level in every column
    assert env.sim.terrain.block_params[0, 1] < env.sim.terrain.block_params[2, 1]


def test_curriculum_task_logs_the_mean_terrain_level():
    cfg = with_overrides(EnvCfg(num_envs=4, terrain=SMALL_MAP, curriculum=True),
                         {"action.mode": "cpg_rl", "sim.episode_length_s": 0.05})
    env = HexapodEnv(cfg, "cpu")
    assert (env.curriculum.levels == 0).all()  # everyone starts at the lowest level
    for _ in range(12):
        _, _, _, extras = env.step(torch.zeros(4, 8))
    assert "terrain_level" in extras["log"]
    # 0.05 s episodes cover far less than half the commanded distance... which is tiny too; levels stay valid
    assert ((env.curriculum.levels >= 0) & (env.curriculum.levels < SMALL_MAP.num_levels)).all()


def test_spawn_points_scatter_within_spawn_scatter_of_the_block_centre():
    """Robots spawn uniformly within +-spawn_scatter (per axis) of their block centre; 0 puts them on it."""
    for scatter in (0.0, 0.5):
        cfg = with_overrides(EnvCfg(num_envs=16, terrain=SMALL_MAP, curriculum=True),
                             {"action.mode": "cpg_rl", "terrain.spawn_scatter": scatter})
        env = HexapodEnv(cfg, "cpu")
        offset = env.v.joint_q[:, :2] - env.curriculum.env_origins()[:, :2]
        assert offset.abs().max() <= scatter + 1e-5
        if scatter:
            assert offset.abs().max() > 0.5 * scatter  # 32 uniform draws: spread over the square, not at its centre
