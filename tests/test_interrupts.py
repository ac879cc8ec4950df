"""Stops are consistent snapshots: a SIGTERM inside the rollout, the PPO update or a save, or the
wall-time limit, ends training at the next iteration boundary with ``model_<it>_interrupted.pt``
holding exactly the state after iteration <it>; resuming from it ends with the same tensors, byte
for byte, as a run that was never interrupted. Exceptions write no checkpoint."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from torch import nn

from hexwarp import train
from hexwarp.envs.hexapod_env import HexapodEnv
from hexwarp.rl.checkpoints import checkpoint_iteration

torch.set_num_threads(1)
ITERATIONS = 4
ARGS = ["--task", "hexapod_flat", "--num_envs", "4", "--device", "cpu", "--seed", "3", "--save_interval", "1",
        "--max_iterations", str(ITERATIONS), "--env", "sim.episode_length_s=0.06"]  # episodes end every iteration
STEPS_PER_ITERATION = 24


def _run(root: Path, *extra: str):
    return train.run(train.parse_args(ARGS + ["--log_root", str(root), *extra]))


def _tensors(obj, prefix: str = "") -> dict[str, torch.Tensor]:
    """Every tensor of a nested checkpoint structure, by path (numbers as 0-d tensors)."""
    out: dict[str, torch.Tensor] = {}
    if isinstance(obj, torch.Tensor):
        out[prefix] = obj
    elif isinstance(obj, dict):
        for key, value in obj.items():
            out.update(_tensors(value, f"{prefix}/{key}"))
    elif isinstance(obj, (list, tuple)):
        for i, value in enumerate(obj):
            out.update(_tensors(value, f"{prefix}/{i}"))
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        out[prefix] = torch.tensor(obj, dtype=torch.float64)
    return out


def _state(path: Path) -> dict[str, torch.Tensor]:
    """What decides the rest of a training: networks, optimiser, learning rate, env, RNG and logger buffers."""
    ckpt = torch.load(path, weights_only=False)
    hexwarp = ckpt["infos"]["hexwarp"]
    logger = {k: v for k, v in hexwarp["logger"].items() if k != "tot_time"}  # wall-clock seconds
    return _tensors({"actor": ckpt["actor_state_dict"], "critic": ckpt["critic_state_dict"],
                     "optimizer": ckpt["optimizer_state_dict"], "iter": ckpt["iter"],
                     "lr": hexwarp["learning_rate"], "env": hexwarp["env_state"], "rng": hexwarp["rng"],
                     "logger": logger})


def _assert_same_state(a: Path, b: Path) -> None:
    sa, sb = _state(a), _state(b)
    assert sa.keys() == sb.keys()
    differ = [k for k in sa if not (sa[k].dtype == sb[k].dtype and sa[k].shape == sb[k].shape
                                    and torch.equal(sa[k], sb[k]))]
    assert not differ, f"{a.name} vs {b.name}: {len(differ)} of {len(sa)} tensors differ, e.g. {differ[:5]}"


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> Path:
    _, log_dir = _run(tmp_path_factory.mktemp("clean"))
    return Path(log_dir)


def _sigterm() -> None:
    assert signal.getsignal(signal.SIGTERM) not in (signal.SIG_DFL, None), "SIGTERM outside learn would kill pytest"
    os.kill(os.getpid(), signal.SIGTERM)


def _on_call(monkeypatch, owner, name: str, call: int, action) -> None:
    """Run ``action`` right before the ``call``-th call (1-based) of ``owner.name``."""
    real, calls = getattr(owner, name), {"n": 0}

    def wrapped(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == call:
            action()
        return real(*args, **kwargs)

    monkeypatch.setattr(owner, name, wrapped)


# where the signal lands -> the iteration whose end the run stops at
POINTS = {
    # step 5 of iteration 1's rollout
    "rollout": (lambda mp: _on_call(mp, HexapodEnv, "step", STEPS_PER_ITERATION + 5, _sigterm), 1),
    # the 7th mini-batch step of iteration 0's update (4 mini-batches x 5 epochs per update)
    "update": (lambda mp: _on_call(mp, nn.utils, "clip_grad_norm_", 2 * 7 - 1, _sigterm), 0),
    # inside torch.save of iteration 1's periodic checkpoint (the 2nd save)
    "save": (lambda mp: _on_call(mp, torch, "save", 2, _sigterm), 1),
    # the first step of all, before any iteration has ended
    "rollout_first_step": (lambda mp: _on_call(mp, HexapodEnv, "step", 1, _sigterm), 0),
    # the last step of iteration 2's rollout
    "rollout_last_step": (lambda mp: _on_call(mp, HexapodEnv, "step", 3 * STEPS_PER_ITERATION, _sigterm), 2),
    # the last mini-batch of iteration 2's update (20 mini-batch steps, 2 clips each, per update)
    "update_last_mini_batch": (lambda mp: _on_call(mp, nn.utils, "clip_grad_norm_", 3 * 2 * 20, _sigterm), 2),
    # inside torch.save of iteration 0's checkpoint
    "first_save": (lambda mp: _on_call(mp, torch, "save", 1, _sigterm), 0),
}


@pytest.mark.parametrize("point", sorted(POINTS))
def test_sigterm_stops_at_an_iteration_boundary_and_resumes_bit_exactly(point, uninterrupted, tmp_path, monkeypatch):
    arm, stops_after = POINTS[point]
    with monkeypatch.context() as mp:
        arm(mp)
        runner, log_dir = _run(tmp_path)
    assert runner.stop_reason == "SIGTERM"
    interrupted = Path(log_dir) / f"model_{stops_after}_interrupted.pt"
    assert runner.stopped_checkpoint == str(interrupted)
    assert sorted(p.name for p in Path(log_dir).glob("*.pt"))[-1] == interrupted.name
    _assert_same_state(interrupted, uninterrupted / f"model_{stops_after}.pt")  # exactly the state after it

    resumed, resumed_dir = _run(tmp_path, "--resume", "--load_run", Path(log_dir).name)
    assert resumed.stop_reason is None and resumed.current_learning_iteration == ITERATIONS - 1
    _assert_same_state(Path(resumed_dir) / f"model_{ITERATIONS - 1}.pt", uninterrupted / f"model_{ITERATIONS - 1}.pt")


def test_wall_time_limit_stops_cleanly_and_the_same_command_resumes_to_the_end(uninterrupted, tmp_path):
    """A limit shorter than one iteration stops after each command's first iteration (which always
    runs); the same command with --resume, repeated, reaches the same final state."""
    limit = ["--max_wall_time", "0.001"]
    runs = [Path(train.main(ARGS + ["--log_root", str(tmp_path), *limit]))]  # returns: exit status 0
    assert sorted(p.name for p in runs[0].glob("*.pt")) == ["model_0.pt", "model_0_interrupted.pt"]
    while not (runs[-1] / f"model_{ITERATIONS - 1}.pt").is_file():
        assert len(runs) <= ITERATIONS, "the resumed commands do not reach the final iteration"
        runs.append(Path(train.main(ARGS + ["--log_root", str(tmp_path), *limit, "--resume"])))
    assert len(runs) == ITERATIONS  # one iteration per command
    for i, run in enumerate(runs[:-1]):
        _assert_same_state(run / f"model_{i}_interrupted.pt", uninterrupted / f"model_{i}.pt")
    _assert_same_state(runs[-1] / f"model_{ITERATIONS - 1}.pt", uninterrupted / f"model_{ITERATIONS - 1}.pt")


def test_an_exception_writes_no_checkpoint_and_a_failed_start_no_folder(tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("a bug in the step")

    _on_call(monkeypatch, HexapodEnv, "step", STEPS_PER_ITERATION + 3, lambda: broken())
    with pytest.raises(RuntimeError, match="a bug in the step"):
        _run(tmp_path / "late")
    (run,) = (tmp_path / "late" / "hexapod_flat").iterdir()
    assert sorted(p.name for p in run.glob("*.pt")) == ["model_0.pt"]  # iteration 0's periodic one, no _interrupted

    monkeypatch.setattr(HexapodEnv, "step", broken)
    with pytest.raises(RuntimeError, match="a bug in the step"):
        _run(tmp_path / "early")
    assert not (tmp_path / "early").exists()  # not even an empty run folder


def test_a_second_signal_stops_at_once_without_a_checkpoint(tmp_path, monkeypatch):
    _on_call(monkeypatch, HexapodEnv, "step", STEPS_PER_ITERATION + 2, lambda: (_sigterm(), _sigterm()))
    with pytest.raises(KeyboardInterrupt, match="again"):
        _run(tmp_path)
    (run,) = (tmp_path / "hexapod_flat").iterdir()
    assert not list(run.glob("*_interrupted.pt"))
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the handlers are given back


def test_sigterm_to_the_command_saves_and_exits_with_128_plus_the_signal(tmp_path):
    """The real command line, signalled from outside while it trains."""
    argv = [sys.executable, "train.py", "--task", "hexapod_flat", "--num_envs", "2", "--device", "cpu",
            "--max_iterations", "500", "--save_interval", "1", "--log_root", str(tmp_path / "logs")]
    with open(tmp_path / "out.txt", "w") as out:
        proc = subprocess.Popen(argv, cwd=Path(__file__).resolve().parents[1], stdout=out, stderr=subprocess.STDOUT)
        try:
            give_up = time.monotonic() + 300
            while not list(tmp_path.glob("logs/hexapod_flat/*/model_1.pt")):
                assert proc.poll() is None and time.monotonic() < give_up, (tmp_path / "out.txt").read_text()[-2000:]
                time.sleep(0.2)
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(timeout=120) == 128 + signal.SIGTERM
        finally:
            if proc.poll() is None:
                proc.kill()
    (interrupted,) = tmp_path.glob("logs/hexapod_flat/*/model_*_interrupted.pt")
    it = checkpoint_iteration(interrupted)
    assert it >= 1 and interrupted.with_name(f"model_{it}.pt").is_file()  # it finished iteration <it> first
    assert f"stopped by SIGTERM after iteration {it}" in (tmp_path / "out.txt").read_text()


def test_two_ranks_stop_at_the_same_boundary(tmp_path):
    """Under torchrun every rank must leave the loop after the same iteration (the stop is agreed on
    with an all-reduce); otherwise the other rank waits forever in the next update's all-reduce."""
    root = Path(__file__).resolve().parents[1]
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29541",
           str(root / "tests" / "distributed_worker.py"), str(tmp_path),
           "--task", "hexapod_flat", "--distributed", "--device", "cpu", "--num_envs", "2", "--max_iterations", "5",
           "--max_wall_time", "0.001", "--log_root", str(tmp_path / "logs")]
    proc = subprocess.run(cmd, cwd=root, env=dict(os.environ, OMP_NUM_THREADS="1"), capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    (run,) = (tmp_path / "logs" / "hexapod_flat").iterdir()
    assert sorted(p.name for p in run.glob("*.pt")) == ["model_0.pt", "model_0_interrupted.pt"]
    r0, r1 = (torch.load(tmp_path / f"rank{r}.pt", weights_only=False) for r in (0, 1))
    assert all(torch.equal(r0["actor"][k], r1["actor"][k]) for k in r0["actor"])
