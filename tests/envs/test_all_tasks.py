"""Every registered task builds and steps on every available device with the right shapes."""

from __future__ import annotations

import pytest
import torch

from hexwarp.tasks import TASKS, make_env

torch.set_num_threads(1)


# every rough task but hexapod_rough itself builds a small map (5 columns x 3 levels): its config is what
# is tested here, and a full training map costs ~10 s of CPU per build
SMALL_MAP = {"terrain.num_cols": 5, "terrain.num_levels": 3}


@pytest.mark.parametrize("name", sorted(TASKS))
def test_every_task_builds_and_steps(name, device):
    small = TASKS[name].env.terrain is not None and name != "hexapod_rough"
    env = make_env(name, device=device, num_envs=2, env_overrides=SMALL_MAP if small else None)
    assert env.num_obs == 3 + 3 + 18 + 18 + 3 + env.num_actions + 3
    for _ in range(3):
        obs, rew, dones, extras = env.step(torch.zeros(2, env.num_actions, device=env.device))
    scan = 17 * 11 if TASKS[name].env.height_scan.to_actor else 0  # the *_scan tasks: proprioception + height scan
    assert obs["policy"].shape == (2, env.num_obs + scan) and rew.shape == (2,) and dones.dtype == torch.bool
    assert torch.isfinite(obs["policy"]).all() and torch.isfinite(rew).all()
    assert not dones.any(), "a robot fell within 3 steps of spawning"
    if TASKS[name].env.terrain is not None:
        assert "terrain_level" in extras["log"]
