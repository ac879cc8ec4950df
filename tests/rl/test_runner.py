"""The runner's checkpoints: atomic writes, device mapping, full resume state, slim actor-only copies."""

from __future__ import annotations

import errno
import os
import re

import pytest
import torch

from hexwarp.envs.config import to_dict
from hexwarp.rl import runner


@pytest.mark.parametrize("failure", [OSError(errno.ENOSPC, "No space left on device"),  # what a file object gives
                                     RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 704 "
                                                  "vs 598")],  # what torch's zip writer gave on a full disk
                         ids=["ENOSPC", "torch"])
def test_crash_mid_save_keeps_the_previous_checkpoint(tmp_path, monkeypatch, failure):
    path = str(tmp_path / "model_10.pt")
    runner.atomic_torch_save({"iter": 10, "w": torch.arange(4)}, path)
    real_save = torch.save

    def crashing_save(obj, f, *args, **kwargs):
        real_save({"partial": True}, f)  # some bytes reach the temp file, then the disk is full
        raise failure

    monkeypatch.setattr(torch, "save", crashing_save)
    with pytest.raises(runner.CheckpointSaveError) as info:
        runner.atomic_torch_save({"iter": 11}, str(tmp_path / "model_11.pt"), last_good=path)
    monkeypatch.setattr(torch, "save", real_save)
    assert re.fullmatch(rf"could not save {re.escape(str(tmp_path / 'model_11.pt'))}: .+ \([\d.]+ [kMG]?B free there\); "
                        rf"the last good checkpoint is {re.escape(path)}: free some space, then --resume continues "
                        rf"from it", str(info.value)), str(info.value)
    loaded = torch.load(path, weights_only=False)
    assert loaded["iter"] == 10 and torch.equal(loaded["w"], torch.arange(4))
    assert os.listdir(tmp_path) == ["model_10.pt"], "the temp file must be cleaned up"


def test_a_full_disk_at_a_training_save_is_one_line_naming_the_last_good_checkpoint(tmp_path, monkeypatch, capsys):
    """The second save of a run meets a full disk: the command ends in one line naming the file, the free
    space and the checkpoint it keeps (the first one, whole); no traceback, no temp file."""
    from hexwarp import train
    from hexwarp.cli import run_main

    real_save, saves = torch.save, []

    def full_after_the_first(obj, f, *args, **kwargs):
        saves.append(obj["iter"])
        if len(saves) > 1:
            raise OSError(errno.ENOSPC, "No space left on device")
        real_save(obj, f, *args, **kwargs)

    monkeypatch.setattr(torch, "save", full_after_the_first)
    argv = ["--task", "hexapod_flat", "--num_envs", "2", "--max_iterations", "2", "--device", "cpu", "--log_root",
            str(tmp_path), "--agent", "num_steps_per_env=4", "--agent", "hidden_dims=[16]"]
    with pytest.raises(SystemExit) as stop:
        run_main(lambda: train.main(argv, prog="train.py"), prog="train.py")
    monkeypatch.setattr(torch, "save", real_save)
    (run,) = (tmp_path / "hexapod_flat").iterdir()
    lines = capsys.readouterr().err.strip().splitlines()
    assert stop.value.code == 2 and saves == [0, 1] and len(lines) == 1, lines
    assert re.fullmatch(rf"train.py: error: could not save {re.escape(str(run / 'model_1.pt'))}: no space left on the "
                        rf"device \([\d.]+ [kMG]?B free there\); the last good checkpoint is "
                        rf"{re.escape(str(run / 'model_0.pt'))}: free some space, then --resume continues from it",
                        lines[0]), lines[0]
    assert torch.load(run / "model_0.pt", weights_only=False)["iter"] == 0
    assert not [p for p in run.rglob("*") if p.name.startswith(".tmp_")]


def test_device_episode_book_logs_the_same_numbers_as_rsl_rl(tmp_path, monkeypatch):
    """Train/mean_reward and mean_episode_length are identical with rsl_rl's own per-step bookkeeping."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from hexwarp import train

    def scalars(run):
        acc = EventAccumulator(str(run), size_guidance={"scalars": 0})
        acc.Reload()
        return {t: [e.value for e in acc.Scalars(t)] for t in ("Train/mean_reward", "Train/mean_episode_length")}

    argv = ["--task", "hexapod_flat", "--num_envs", "3", "--max_iterations", "3", "--device", "cpu", "--seed", "4",
            "--env", "sim.episode_length_s=0.06"]  # 12-step episodes: several end in every iteration
    ours = train.main(argv + ["--log_root", str(tmp_path / "ours")])
    monkeypatch.setattr(runner.HexwarpRunner, "DEVICE_EPISODE_LOG", False)
    stock = train.main(argv + ["--log_root", str(tmp_path / "stock")])
    a, b = scalars(ours), scalars(stock)
    assert len(a["Train/mean_reward"]) == 3
    assert a == b


def test_load_maps_a_checkpoint_onto_the_runners_device(tmp_path, monkeypatch):
    """A checkpoint saved on a GPU must resume on a CPU: load maps to the runner's device unless told."""
    from rsl_rl.runners import on_policy_runner

    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.tasks import resolve_task

    task = resolve_task("hexapod_flat", num_envs=2)
    hexwarp_runner = runner.HexwarpRunner(HexapodEnv(task.env, device="cpu"), task.train.rsl_rl_dict(), device="cpu")
    hexwarp_runner.save(str(tmp_path / "model_3.pt"))
    seen, real_load = [], torch.load

    def spy(*args, **kwargs):
        seen.append(kwargs.get("map_location"))
        return real_load(*args, **kwargs)

    monkeypatch.setattr(on_policy_runner.torch, "load", spy)
    hexwarp_runner.load(str(tmp_path / "model_3.pt"))
    assert seen == ["cpu"] and hexwarp_runner.current_learning_iteration == 1


def test_resume_restores_env_and_curriculum_generators(tmp_path, device):
    """A full resume on the device that trained: generator states are CPU tensors even for CUDA generators.

    map_location moves every tensor of a checkpoint to the runner's device; a CUDA generator's state must
    be handed back on the CPU (a resume on an H100 failed with "RNG state must be a torch.ByteTensor").
    """
    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.tasks import resolve_task

    task = resolve_task("hexapod_rough", num_envs=2, env_overrides={"terrain.num_levels": 2, "terrain.num_cols": 3})

    def fresh_runner() -> runner.HexwarpRunner:
        return runner.HexwarpRunner(HexapodEnv(task.env, device=device), task.train.rsl_rl_dict(), device=device)

    trained = fresh_runner()
    torch.rand(5, generator=trained.env.generator, device=device)  # both generators move on from the seed
    torch.rand(5, generator=trained.env.curriculum.generator, device=trained.env.curriculum.generator.device)
    trained.save(str(tmp_path / "model_7.pt"))
    resumed = fresh_runner()
    assert not torch.equal(resumed.env.generator.get_state(), trained.env.generator.get_state())
    resumed.load(str(tmp_path / "model_7.pt"))
    assert torch.equal(resumed.env.generator.get_state(), trained.env.generator.get_state())
    assert torch.equal(resumed.env.curriculum.generator.get_state(), trained.env.curriculum.generator.get_state())


def test_slim_checkpoint_replays_the_same_actor_and_refuses_to_resume(tmp_path):
    """The actor-only file acts exactly like the full checkpoint and is a fraction of its size."""
    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.rl.policies import checkpoint_policy
    from hexwarp.tasks import resolve_task

    task = resolve_task("hexapod_flat", num_envs=2)
    env = HexapodEnv(task.env, device="cpu")
    trained = runner.HexwarpRunner(env, task.train.rsl_rl_dict(), device="cpu")
    generator = torch.Generator().manual_seed(0)
    with torch.no_grad():  # move weights and normaliser statistics off their initial values
        for tensor in [*trained.alg.actor.parameters(), *trained.alg.actor.buffers()]:
            if tensor.is_floating_point():
                tensor.add_(0.1 * torch.rand(tensor.shape, generator=generator))
    full, slim = tmp_path / "model_0.pt", tmp_path / "slim" / "model_0.pt"
    trained.save(str(full))
    written = runner.slim_checkpoint(str(full), str(slim))
    assert {k: v for k, v in written.items() if k != runner.META_KEY} == {"iter": 0, runner.SLIM_MARK: "model_0.pt"}
    assert written[runner.META_KEY]["env_cfg"] == to_dict(task.env)  # the policy keeps its config
    assert written[runner.META_KEY]["num_actions"] == env.num_actions
    assert set(torch.load(slim, weights_only=False)) == {"actor_state_dict", "iter", "infos"}
    assert slim.stat().st_size < 0.6 * full.stat().st_size  # no critic (nor, after training, optimiser and env state)

    obs = env.get_observations()
    actions = [checkpoint_policy(str(path))(task, env)(obs) for path in (full, slim)]
    assert torch.equal(actions[0], actions[1])
    fresh = runner.HexwarpRunner(env, task.train.rsl_rl_dict(), device="cpu")
    assert not torch.equal(fresh.get_inference_policy(device="cpu")(obs), actions[0])

    with pytest.raises(runner.CheckpointError, match="slim checkpoint .* cannot resume"):
        fresh.load(str(slim))
    with pytest.raises(ValueError, match="already a slim checkpoint"):
        runner.slim_checkpoint(str(slim), str(tmp_path / "again.pt"))


def test_checkpoints_are_written_0644_and_orphan_temp_files_are_removed(tmp_path):
    import stat
    import subprocess
    import sys

    from hexwarp.files import ORPHAN_AGE_S, remove_orphan_temp_files

    old_umask = os.umask(0o022)
    try:
        runner.atomic_torch_save({"iter": 1}, str(tmp_path / "model_1.pt"))
    finally:
        os.umask(old_umask)
    assert stat.S_IMODE((tmp_path / "model_1.pt").stat().st_mode) == 0o644  # mkstemp alone gives 0600

    run = tmp_path / "task" / "run"
    run.mkdir(parents=True)
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    files = {"killed": f".tmp_{int(gone.stdout)}_a1.pt", "live": f".tmp_{os.getpid()}_b2.pt",
             "old_unnamed": ".tmp_c3.pt", "new_unnamed": ".tmp_d4.pt", "checkpoint": "model_3.pt"}
    for name in files.values():
        (run / name).write_bytes(b"x")
    long_ago = (run / files["old_unnamed"]).stat().st_mtime - 2 * ORPHAN_AGE_S
    os.utime(run / files["old_unnamed"], (long_ago, long_ago))
    (run / "exported").mkdir()  # and below the run folder: a killed export's file and staging folder
    (run / "exported" / f".tmp_{int(gone.stdout)}_e5.onnx").write_bytes(b"x")
    (run / "exported" / f".tmp_{int(gone.stdout)}_f6").mkdir()
    removed = remove_orphan_temp_files(tmp_path / "task")
    assert sorted(os.path.basename(p) for p in removed) == sorted(
        [files["killed"], files["old_unnamed"], f".tmp_{int(gone.stdout)}_e5.onnx", f".tmp_{int(gone.stdout)}_f6"])
    assert sorted(os.listdir(run)) == sorted([files["live"], files["new_unnamed"], files["checkpoint"], "exported"])
    assert os.listdir(run / "exported") == []


def test_the_eta_leaves_out_the_first_iterations_warm_up():
    from hexwarp.rl.runner import eta_seconds, eta_text

    # a 60 s first iteration (kernels compiled, graphs captured), then 2 s each: rsl_rl said 64/2*98 = 52 min
    assert eta_seconds([60.0], 99) is None
    assert eta_text([60.0], 99) == "after the second iteration (the first one compiles the kernels)"
    assert eta_seconds([60.0, 2.0, 4.0], 97) == pytest.approx(3.0 * 97)
    assert eta_text([60.0, 2.0, 2.0], 98) == "0:03:16"
    assert eta_seconds([60.0], 0) == 0.0 and eta_text([60.0, 2.0], 0) == "0:00:00"


def test_the_logged_eta_line_is_the_estimate_from_after_the_first_iteration(capsys):
    """rsl_rl's printed block keeps every line but the ETA one, which counts from the second iteration
    of each learn call (a resumed command warms up again)."""
    from hexwarp.rl.runner import _log_with_eta

    flushed = []

    def rsl_rl_log(**kw):  # the footer of rsl_rl 5.5.1's Logger.log
        print(f"{'Iteration time:':>40} {kw['collect_time'] + kw['learn_time']:.2f}s\n{'ETA:':>40} 0:52:16\n")

    log = _log_with_eta(rsl_rl_log, before=lambda: flushed.append(True))
    etas = []
    for it, seconds in zip(range(10, 13), (60.0, 2.0, 4.0)):  # a resume at iteration 10, to 110
        log(it=it, start_it=10, total_it=110, collect_time=seconds - 1.0, learn_time=1.0)
        out = capsys.readouterr().out
        assert f"{'Iteration time:':>40} {seconds:.2f}s" in out
        etas.append(out.splitlines()[1])
    assert etas == [f"{'ETA:':>40} after the second iteration (the first one compiles the kernels)",
                    f"{'ETA:':>40} 0:03:16", f"{'ETA:':>40} 0:04:51"]  # 2 s x 98, then 3 s x 97
    assert len(flushed) == 3
    log(it=0, start_it=0, total_it=5, collect_time=30.0, learn_time=1.0)  # a new learn call starts over
    assert "after the second iteration" in capsys.readouterr().out
