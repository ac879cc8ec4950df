"""Checkpoint names → iterations, as train.py --resume and the protocol read them."""

from __future__ import annotations

import pytest

from hexwarp.checkpoints import checkpoint_iteration


def test_checkpoint_iteration_reads_plain_and_interrupted_names() -> None:
    assert checkpoint_iteration("model_0.pt") == 0
    assert checkpoint_iteration("logs/hexapod_rough/run/model_1499.pt") == 1499
    assert checkpoint_iteration("model_387_interrupted.pt") == 387


@pytest.mark.parametrize("name", ["policy.pt", "model_12.onnx", "events.out.tfevents.1"])
def test_checkpoint_iteration_refuses_other_files(name: str) -> None:
    with pytest.raises(ValueError, match="not a checkpoint name"):
        checkpoint_iteration(name)


def test_find_checkpoint_takes_an_interrupted_checkpoint_by_its_iteration(tmp_path) -> None:
    from hexwarp.checkpoints import find_checkpoint

    run = tmp_path / "2026-01-01_00-00-00_seed1"
    run.mkdir()
    for name in ("model_50.pt", "model_100.pt", "model_130_interrupted.pt"):
        (run / name).write_bytes(b"")
    assert find_checkpoint(str(tmp_path), "-1", -1).endswith("model_130_interrupted.pt")
    assert find_checkpoint(str(tmp_path), "-1", 130).endswith("model_130_interrupted.pt")
    assert find_checkpoint(str(tmp_path), "-1", 100).endswith("model_100.pt")
    with pytest.raises(FileNotFoundError, match=r"model_7.pt does not exist.*model_50.pt', 'model_100.pt'"):
        find_checkpoint(str(tmp_path), "-1", 7)
