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
