"""The policies kept in git (policies/) still load into their task's actor and act."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[1]
POLICY_FILES = sorted((REPO / "policies").glob("*/*/model_*.pt"))
RECORDS = REPO / "policies" / "paper"  # the paper's trainings, recorded (hexwarp.experiments.records)
RECORD_FILES = sorted(RECORDS.glob("*/*/model_*.pt"))


def test_every_policy_is_listed_with_its_digest() -> None:
    readme = (REPO / "policies" / "README.md").read_text()
    assert POLICY_FILES, "policies/ holds no model_<it>.pt"
    for path in POLICY_FILES:
        relative = path.relative_to(REPO / "policies").as_posix()
        assert f"`{relative}`" in readme, f"{relative} is not described in policies/README.md"
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        assert re.search(rf"{re.escape(relative)}`:\s*`{digest}`", readme), f"{relative}: sha256 {digest} not in README"


@pytest.mark.parametrize("path", POLICY_FILES, ids=lambda p: p.relative_to(REPO / "policies").as_posix())
def test_policy_loads_strictly_and_acts(path: Path) -> None:
    from hexwarp.cli import trained_env_overrides
    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.rl.policies import checkpoint_policy
    from hexwarp.rl.runner import checkpoint_meta, read_checkpoint
    from hexwarp.tasks import get_task, resolve_task

    # the task the file stores (an --experiment_name folder is not a task's name), else its folder's
    task_name = checkpoint_meta(read_checkpoint(str(path)))["task"] or path.parts[-3]
    trained = {k: v for k, v in trained_env_overrides(str(path), get_task(task_name)).items()
               if not k.startswith("terrain.")}  # its robot and physics, on a small map
    small = {"terrain.num_levels": 2, "terrain.num_cols": 3} if "rough" in task_name else {}
    task = resolve_task(task_name, num_envs=2, env_overrides={**trained, **small})
    env = HexapodEnv(task.env, device="cpu")
    policy = checkpoint_policy(str(path))(task, env)  # strict: every actor weight and normaliser buffer
    with torch.no_grad():
        actions = policy(env.get_observations())
    assert actions.shape == (2, env.num_actions) and torch.isfinite(actions).all()


def test_every_record_is_in_its_digest_list() -> None:
    listed = dict(reversed(line.split("  ", 1)) for line in (RECORDS / "SHA256SUMS").read_text().splitlines())
    assert RECORD_FILES and sorted(listed) == sorted(f"./{p.relative_to(RECORDS).as_posix()}" for p in RECORD_FILES)
    for path in RECORD_FILES:
        assert listed[f"./{path.relative_to(RECORDS).as_posix()}"] == hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("task_dir", sorted({p.parents[1] for p in RECORD_FILES}), ids=lambda p: p.name)
def test_every_seed_of_a_record_loads_strictly_and_acts(task_dir: Path) -> None:
    """One small env per task, every seed's actor on it: each was trained with today's task config (no stored key
    differs from today's; fields added since take their defaults)."""
    from hexwarp.cli import trained_env_overrides
    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.rl.policies import checkpoint_policy
    from hexwarp.rl.runner import checkpoint_meta, read_checkpoint
    from hexwarp.tasks import get_task, resolve_task

    small = {"terrain.num_levels": 2, "terrain.num_cols": 3} if "rough" in task_dir.name else {}
    task = resolve_task(task_dir.name, num_envs=2, env_overrides=small)
    env = HexapodEnv(task.env, device="cpu")
    for path in sorted(task_dir.glob("*/model_*.pt")):
        assert checkpoint_meta(read_checkpoint(str(path)))["task"] == task_dir.name
        changed = trained_env_overrides(str(path), get_task(task_dir.name))
        assert changed == {}, f"{path}: trained on another config than today's: {changed}"
        with torch.no_grad():
            actions = checkpoint_policy(str(path))(task, env)(env.get_observations())
        assert actions.shape == (2, env.num_actions) and torch.isfinite(actions).all()
