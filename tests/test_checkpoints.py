"""Checkpoint names → iterations, as train.py --resume and the protocol read them."""

from __future__ import annotations

import pytest

from hexwarp.rl.checkpoints import checkpoint_iteration


def test_checkpoint_iteration_reads_plain_and_interrupted_names() -> None:
    assert checkpoint_iteration("model_0.pt") == 0
    assert checkpoint_iteration("logs/hexapod_rough/run/model_1499.pt") == 1499
    assert checkpoint_iteration("model_387_interrupted.pt") == 387


@pytest.mark.parametrize("name", ["policy.pt", "model_12.onnx", "events.out.tfevents.1"])
def test_checkpoint_iteration_refuses_other_files(name: str) -> None:
    with pytest.raises(ValueError, match="not a checkpoint name"):
        checkpoint_iteration(name)


def test_find_checkpoint_takes_an_interrupted_checkpoint_by_its_iteration(tmp_path) -> None:
    from hexwarp.rl.checkpoints import find_checkpoint

    run = tmp_path / "2026-01-01_00-00-00_seed1"
    run.mkdir()
    for name in ("model_50.pt", "model_100.pt", "model_130_interrupted.pt"):
        (run / name).write_bytes(b"")
    assert find_checkpoint(str(tmp_path), "-1", -1).endswith("model_130_interrupted.pt")
    assert find_checkpoint(str(tmp_path), "-1", 130).endswith("model_130_interrupted.pt")
    assert find_checkpoint(str(tmp_path), "-1", 100).endswith("model_100.pt")
    with pytest.raises(FileNotFoundError, match=r"model_7.pt does not exist.*model_50.pt', 'model_100.pt'"):
        find_checkpoint(str(tmp_path), "-1", 7)


def test_run_folders_are_claimed_exclusively_and_a_command_keeps_one_stamp(tmp_path) -> None:
    """A second run of the same stamp never gets the first one's folder; the seeds of one command move on
    together (one taken member moves all of them), and a tagged folder sorts after its stamp's first."""
    from hexwarp.files import claim_run_folders
    from hexwarp.rl.checkpoints import find_checkpoint

    stamp = "2026-01-01_00-00-00"
    assert claim_run_folders(tmp_path, stamp, ["_a"]) == [str(tmp_path / f"{stamp}_a")]
    assert claim_run_folders(tmp_path, stamp, ["_a"]) == [str(tmp_path / f"{stamp}-2_a")]
    (tmp_path / f"{stamp}_seed2").mkdir()  # another command's seed 2
    assert claim_run_folders(tmp_path, stamp, ["_seed1", "_seed2"]) == \
        [str(tmp_path / f"{stamp}-2_seed1"), str(tmp_path / f"{stamp}-2_seed2")]
    assert not (tmp_path / f"{stamp}_seed1").exists()  # tried, then given back for the group's stamp
    for run in (f"{stamp}_a", f"{stamp}-2_a", "2025-12-31_23-59-59_z"):
        (tmp_path / run).mkdir(exist_ok=True)
        (tmp_path / run / "model_0.pt").write_bytes(b"")
    assert find_checkpoint(tmp_path).endswith(f"{stamp}-2_a/model_0.pt")  # the later of the two


def test_an_interrupted_write_leaves_the_previous_file_whole(tmp_path) -> None:
    import os
    import stat

    from hexwarp.files import atomic_write, staged_folder

    target = tmp_path / "summary.json"
    target.write_text("old")
    with pytest.raises(OSError, match="No space left"):
        with atomic_write(target) as f:
            f.write("half of the new")
            raise OSError(28, "No space left on device")
    assert target.read_text() == "old" and os.listdir(tmp_path) == ["summary.json"]
    old_umask = os.umask(0o022)
    try:
        with atomic_write(target) as f:
            f.write("new")
    finally:
        os.umask(old_umask)
    assert target.read_text() == "new" and stat.S_IMODE(target.stat().st_mode) == 0o644

    exported = tmp_path / "exported"
    with staged_folder(exported) as staging:  # a model and the external weights it names
        for name in ("policy.onnx", "policy.onnx.data"):
            (tmp_path / staging / name).write_text(name)
        assert sorted(os.listdir(exported)) == [os.path.basename(staging)]  # nothing under the final names yet
    assert sorted(os.listdir(exported)) == ["policy.onnx", "policy.onnx.data"]
    with pytest.raises(RuntimeError):
        with staged_folder(exported) as staging:
            (tmp_path / staging / "policy.onnx").write_text("truncated")
            raise RuntimeError("export failed")
    assert (exported / "policy.onnx").read_text() == "policy.onnx"
    assert sorted(os.listdir(exported)) == ["policy.onnx", "policy.onnx.data"]
