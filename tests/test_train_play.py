"""train.py → checkpoint → play.py, resume continues bit-exactly, same seed → same run."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from hexwarp import play, train
from hexwarp.checkpoints import CheckpointNotFoundError
from hexwarp.cli import CliError

torch.set_num_threads(1)
ARGS = ["--task", "hexapod_flat", "--num_envs", "4", "--device", "cpu"]


def _train(root: Path, *extra: str) -> Path:
    return Path(train.main(ARGS + ["--log_root", str(root), *extra]))


def _losses(run: Path, step: int, tags: tuple[str, ...] | None = None) -> dict[str, float]:
    """The scalars logged at iteration `step`: every Loss/ tag, or the given tags."""
    acc = EventAccumulator(str(run), size_guidance={"scalars": 0})
    acc.Reload()
    tags = tags or tuple(tag for tag in acc.Tags()["scalars"] if tag.startswith("Loss/"))
    return {tag: next(e.value for e in acc.Scalars(tag) if e.step == step) for tag in tags}


def _actor(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, weights_only=False)["actor_state_dict"]


def test_train_writes_checkpoints_and_play_loads_the_newest(tmp_path):
    run = _train(tmp_path, "--max_iterations", "2", "--seed", "5")
    assert {"model_0.pt", "model_1.pt"} <= set(os.listdir(run))
    assert (run / "params" / "env.json").is_file() and any(f.startswith("events.out") for f in os.listdir(run))
    summary = play.main(["--task", "hexapod_flat", "--num_envs", "2", "--seconds", "0.1", "--device", "cpu",
                         "--log_root", str(tmp_path)])
    assert summary["checkpoint"].endswith("model_1.pt")
    assert (run / "exported" / "policy.pt").is_file() and (run / "exported" / "policy.onnx").is_file()
    assert summary["steps"] == 20 and summary["mean_distance_m"] >= 0


def test_resume_continues_bit_exactly(tmp_path):
    short = ("--env", "sim.episode_length_s=0.06")  # 12-step episodes: episodes end in every iteration
    full = _train(tmp_path / "a", "--max_iterations", "3", "--seed", "2", "--save_interval", "1", *short)
    resumed = _train(tmp_path / "a", "--max_iterations", "1", "--seed", "2", "--resume",
                     "--load_run", full.name, "--checkpoint", "1", "--run_name", "resumed", *short)
    assert _losses(full, 2) == _losses(resumed, 2)
    # the logged curves continue too: the same episode returns and lengths in the logger's buffers
    curves = ("Train/mean_reward", "Train/mean_episode_length")
    assert _losses(full, 2, curves) == _losses(resumed, 2, curves)
    a, b = _actor(full / "model_2.pt"), _actor(resumed / "model_2.pt")
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_same_seed_same_run_different_seed_different_run(tmp_path):
    r1 = _train(tmp_path / "s1", "--max_iterations", "1", "--seed", "7")
    r2 = _train(tmp_path / "s2", "--max_iterations", "1", "--seed", "7")
    r3 = _train(tmp_path / "s3", "--max_iterations", "1", "--seed", "8")
    a, b, c = (_actor(r / "model_0.pt") for r in (r1, r2, r3))
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_unknown_task_and_missing_checkpoint_are_clear_errors(tmp_path):
    with pytest.raises(CliError, match="valid tasks"):
        train.main(["--task", "hexapod_nope", "--log_root", str(tmp_path)])
    with pytest.raises(CheckpointNotFoundError, match="no run with a checkpoint under"):
        play.main(["--task", "hexapod_flat", "--device", "cpu", "--num_envs", "1", "--log_root", str(tmp_path)])
