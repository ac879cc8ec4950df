"""scripts/hfield_contacts.py in miniature: it must find the feet's heightfield contacts in MuJoCo-Warp's
arrays (geom types, normals, distances) or its statistics on the 1 kHz throws mean nothing."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from tests.experiments.test_evaluate import TINY_TERRAIN, TINY_TERRAIN_ARGS

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "scripts"))


def test_hfield_contacts_reads_the_feet_on_the_heightfield(tmp_path: Path) -> None:
    import hfield_contacts

    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.runner import HexwarpRunner
    from hexwarp.tasks import resolve_task

    task = resolve_task("hexapod_rough_foot_rl", num_envs=2, env_overrides={"curriculum": False, **TINY_TERRAIN})
    HexwarpRunner(HexapodEnv(task.env), task.train.rsl_rl_dict(), log_dir=None).save(
        str(tmp_path / "hexapod_rough_foot_rl" / "2026-01-01_00-00-00_seed1" / "model_3.pt"))
    result = hfield_contacts.main(["--log_root", str(tmp_path), "--num_envs", "2", "--steps", "60", "--device", "cpu",
                                   *TINY_TERRAIN_ARGS])
    assert result["checkpoint"].endswith("model_3.pt") and result["world_steps"] == 120
    # dropped from its spawn height, a hexapod lands on its feet within ~0.15 s and stays on
    # several of them: dozens of foot contacts, most of them pressed in
    assert result["foot_contacts"] >= 100 and result["penetrating"] >= 50
    assert 0.0 < result["penetration_median_mm"] < 20.0  # less than a foot radius
    for share in ("tilted_share_of_penetrating", "downward_share_of_penetrating", "p_thrown_otherwise"):
        assert 0.0 <= result[share] <= 1.0
    assert result["thrown_world_steps"] == 0 and result["thrown_worlds"] == 0  # 0.3 s of a fresh policy throws nothing


def test_hfield_contacts_refuses_flat_ground() -> None:
    import hfield_contacts

    with pytest.raises(SystemExit, match="no heightfield"):
        hfield_contacts.main(["--task", "hexapod_flat_foot_rl", "--num_envs", "1", "--steps", "1", "--device", "cpu"])
