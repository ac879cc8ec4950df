"""Several seeds in one process (train.py --seeds): one env of groups, one learner per group.

Each seed must train on its own robots only, log and checkpoint on its own, resume in step with the
others byte for byte, and leave checkpoints that play and resume like a one-seed training's."""

from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path

import pytest
import torch
from test_interrupts import _state  # every tensor a checkpoint's future depends on

from hexwarp import train
from hexwarp.cli import CliError
from hexwarp.envs.hexapod_env import HexapodEnv
from hexwarp.rl.checkpoints import CheckpointNotFoundError, find_group_checkpoints
from hexwarp.rl.runner import read_checkpoint
from hexwarp.tasks import resolve_task

torch.set_num_threads(1)
N = 4  # robots per seed
ARGS = ["--task", "hexapod_flat", "--num_envs", str(N), "--device", "cpu", "--save_interval", "1",
        "--env", "sim.episode_length_s=0.06"]  # episodes end every iteration


def _run_seeds(root: Path, *extra: str):
    return train.run_seeds(train.parse_args(ARGS + ["--log_root", str(root), *extra]))


@pytest.fixture(scope="module")
def grouped(tmp_path_factory) -> Path:
    """Seeds 1 and 2 for 4 iterations in one process."""
    root = tmp_path_factory.mktemp("grouped")
    _run_seeds(root, "--seeds", "1", "2", "--max_iterations", "4")
    return root


def _model(root: Path, seed: int, iteration: int) -> Path:
    (found,) = (root / "hexapod_flat").glob(f"*_seed{seed}/model_{iteration}.pt")
    return found


def test_each_seed_gets_its_own_folder_policy_and_share_of_the_env(grouped):
    first, second = (read_checkpoint(str(_model(grouped, s, 3))) for s in (1, 2))
    for seed, ckpt in ((1, first), (2, second)):
        meta = ckpt["infos"]["hexwarp_meta"]
        assert meta["env_cfg"]["seed"] == seed and meta["env_cfg"]["num_envs"] == N
        env_state = ckpt["infos"]["hexwarp"]["env_state"]
        assert env_state["tensors"]["joint_q"].shape[0] == N and env_state["obs"].batch_size == torch.Size([N])
    weights = [ckpt["actor_state_dict"] for ckpt in (first, second)]
    assert any(not torch.equal(weights[0][k], weights[1][k]) for k in weights[0])
    assert sorted(p.name for p in (grouped / "hexapod_flat").iterdir()) == \
        sorted(p.parent.name for p in (_model(grouped, 1, 3), _model(grouped, 2, 3)))


def test_a_wall_time_stop_saves_every_seed_at_one_iteration_and_the_command_goes_on(grouped, tmp_path):
    """Each command of a too-short limit runs one iteration, then every seed saves its interrupted
    checkpoint of that iteration; the same command with --resume, repeated, ends byte for byte where the
    straight run did (networks, optimiser, each seed's block of the env, RNG, logger)."""
    command = ["--seeds", "1", "2", "--max_iterations", "4", "--max_wall_time", "0.001"]
    _run_seeds(tmp_path, *command)
    for resumed in range(1, 4):
        for seed in (1, 2):
            assert any((tmp_path / "hexapod_flat").glob(f"*_seed{seed}/model_{resumed - 1}_interrupted.pt"))
        _run_seeds(tmp_path, *command, "--resume")
    for seed in (1, 2):
        ours, straight = _state(_model(tmp_path, seed, 3)), _state(_model(grouped, seed, 3))
        assert ours.keys() == straight.keys()
        assert [k for k in ours if not torch.equal(ours[k], straight[k])] == []


@pytest.fixture(scope="module")
def pipelined(tmp_path_factory) -> Path:
    """Seeds 1, 2 and 3 for 4 iterations with --pipeline: seeds 1 and 2 on one env, seed 3 on another."""
    root = tmp_path_factory.mktemp("pipelined")
    _run_seeds(root, "--seeds", "1", "2", "3", "--pipeline", "--max_iterations", "4")
    return root


def test_pipelined_halves_train_every_seed_on_an_env_of_its_half(pipelined, grouped):
    for seed in (1, 2, 3):
        for it in range(4):
            assert _model(pipelined, seed, it).is_file()
        train_json = _model(pipelined, seed, 3).parent / "params" / "train.json"
        assert json.loads(train_json.read_text())["pipelined_halves"] == [[1, 2], [3]]
        env_state = read_checkpoint(str(_model(pipelined, seed, 3)))["infos"]["hexwarp"]["env_state"]
        assert env_state["tensors"]["joint_q"].shape[0] == N
    weights = [read_checkpoint(str(_model(pipelined, s, 3)))["actor_state_dict"] for s in (1, 2, 3)]
    assert all(any(not torch.equal(a[k], b[k]) for k in a) for a, b in ((weights[0], weights[1]),
                                                                         (weights[1], weights[2])))
    # another env layout, other numbers: seed 1 here is not seed 1 of the one-env group
    one_env = read_checkpoint(str(_model(grouped, 1, 3)))["actor_state_dict"]
    assert any(not torch.equal(weights[0][k], one_env[k]) for k in one_env)


def test_a_pipelined_group_stopped_and_resumed_ends_byte_for_byte_where_the_straight_run_did(pipelined, tmp_path,
                                                                                             capsys):
    """The stop is decided before the first half collects its next rollout, so each half's interrupted
    checkpoint holds its state after the same iteration; the resumes repeat --pipeline."""
    command = ["--seeds", "1", "2", "3", "--pipeline", "--max_iterations", "4", "--max_wall_time", "0.001"]
    _run_seeds(tmp_path, *command)
    for resumed in range(1, 4):
        for seed in (1, 2, 3):
            assert any((tmp_path / "hexapod_flat").glob(f"*_seed{seed}/model_{resumed - 1}_interrupted.pt"))
        _run_seeds(tmp_path, *command, "--resume")
    for seed in (1, 2, 3):
        ours, straight = _state(_model(tmp_path, seed, 3)), _state(_model(pipelined, seed, 3))
        assert ours.keys() == straight.keys()
        assert [k for k in ours if not torch.equal(ours[k], straight[k])] == []
    assert "--seeds 1 2 3 --pipeline --resume" in capsys.readouterr().out


@pytest.mark.skipif(not torch.cuda.is_available(), reason="the side stream the updates are queued on is CUDA's")
def test_updates_queued_beside_the_other_halfs_collection_train_the_numbers_of_the_halves_in_turn(tmp_path,
                                                                                                  monkeypatch):
    """Every draw is made in the same host order either way, so the overlap changes when the GPU works, not what."""
    from hexwarp.rl import runner

    argv = ["--task", "hexapod_flat", "--num_envs", "64", "--device", "cuda:0", "--seeds", "1", "2", "--pipeline",
            "--max_iterations", "3"]
    train.run_seeds(train.parse_args(argv + ["--log_root", str(tmp_path / "beside")]))
    monkeypatch.setattr(runner, "learn_pipelined", functools.partial(runner.learn_pipelined, overlap=False))
    train.run_seeds(train.parse_args(argv + ["--log_root", str(tmp_path / "in_turn")]))
    for seed in (1, 2):
        beside, in_turn = (read_checkpoint(str(_model(tmp_path / run, seed, 2)))["actor_state_dict"]
                           for run in ("beside", "in_turn"))
        assert [k for k in beside if not torch.equal(beside[k].cpu(), in_turn[k].cpu())] == []


def test_a_seed_of_a_group_resumes_alone(grouped, tmp_path):
    """Its checkpoint holds its own robots' state: a one-seed command of that seed takes it up."""
    source = _model(grouped, 2, 3).parent
    target = tmp_path / "hexapod_flat" / source.name
    target.mkdir(parents=True)
    (target / "model_3.pt").write_bytes((source / "model_3.pt").read_bytes())
    runner, _ = train.run(train.parse_args(ARGS + ["--log_root", str(tmp_path), "--seed", "2", "--resume",
                                                   "--max_iterations", "1"]))
    assert runner.current_learning_iteration == 4


def test_group_env_keeps_statistics_and_state_per_group():
    cfg = resolve_task("hexapod_flat", num_envs=2 * N, seed=5).env
    env = HexapodEnv(cfg, num_groups=2)
    actions = torch.zeros(2 * N, env.num_actions)
    actions[N + 1, 0] = float("nan")  # one robot of group 1 gets a bad action
    _, _, _, extras = env.step(actions)
    assert env.counters["nonfinite_actions"].tolist() == [0, 1]
    assert all(v.shape == (2,) for v in extras["log"].values())
    assert extras["log"]["nonfinite_actions"].tolist() == [0.0, 1.0]
    # group 1's state is a one-group env's state of N robots, and goes back into either group
    lone = HexapodEnv(dataclasses.replace(cfg, num_envs=N))
    lone.load_state_dict(env.state_dict(group=1))
    assert torch.equal(lone.get_observations()["policy"], env.get_observations()["policy"][N:])
    assert int(lone.counters["nonfinite_actions"]) == 1
    env.load_state_dict(env.state_dict(group=1), group=0)
    assert torch.equal(env.get_observations()["policy"][:N], env.get_observations()["policy"][N:])
    with pytest.raises(ValueError, match="num_groups must be a positive divisor of num_envs=8, got 3"):
        HexapodEnv(cfg, num_groups=3)
    with pytest.raises(ValueError, match="one group at a time"):
        env.state_dict()


def test_group_resume_goes_back_to_the_iteration_every_seed_saved(tmp_path):
    for seed, iterations in ((1, (0, 1, 2)), (2, (0, 1))):  # a crash between the two saves of iteration 2
        folder = tmp_path / f"2026-01-01_00-00-00_seed{seed}"
        folder.mkdir()
        for it in iterations:
            (folder / f"model_{it}.pt").write_bytes(b"")
    iteration, paths = find_group_checkpoints(tmp_path, ["seed1", "seed2"])
    assert iteration == 1 and [Path(p).name for p in paths] == ["model_1.pt", "model_1.pt"]
    with pytest.raises(CheckpointNotFoundError, match="iteration 2 is not saved by every one"):
        find_group_checkpoints(tmp_path, ["seed1", "seed2"], checkpoint=2)
    with pytest.raises(CheckpointNotFoundError, match=r"no run \*_seed3"):
        find_group_checkpoints(tmp_path, ["seed1", "seed3"])


@pytest.mark.parametrize("extra, message", [
    (["--seeds", "1", "1"], "each seed once"),
    (["--seeds", "1", "2", "--seed", "3"], "--seeds with --seed: not supported"),
    (["--seeds", "1", "2", "--load_run", "x"], "--seeds with --load_run: not supported"),
    (["--seeds", "1", "-2"], r"--seeds 1 -2: -2 is not a seed \(an int in \[0, 4294967295\]\)"),
    (["--pipeline"], "--pipeline: needs --seeds with two seeds or more"),
    (["--seeds", "4", "--pipeline"], "--pipeline: needs --seeds with two seeds or more"),
])
def test_bad_seed_lists_are_one_line_errors(extra, message, tmp_path):
    with pytest.raises(CliError, match=message):
        _run_seeds(tmp_path, *extra)


def test_the_loop_refuses_an_update_group_of_other_learners():
    """learn_together's `updates` (the bench passes a timed one) must hold the runners' own learners in order:
    another order would give seed g's update to seed h's rollout. Refused before the env is touched."""
    from types import SimpleNamespace

    from hexwarp.rl.ppo import GroupUpdate
    from hexwarp.rl.runner import learn_together

    runners = [SimpleNamespace(alg=object(), is_distributed=False, current_learning_iteration=0) for _ in range(2)]
    untouched = object()  # an env that any use would fail on
    with pytest.raises(ValueError, match="must update the runners' own learners"):
        learn_together(runners, untouched, 1, updates=GroupUpdate([runners[1].alg, runners[0].alg]))
    with pytest.raises(ValueError, match="must update the runners' own learners"):
        learn_together(runners, untouched, 1, updates=GroupUpdate([runners[0].alg]))
