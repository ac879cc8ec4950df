"""train.py → checkpoint → play.py, resume continues bit-exactly, same seed → same run."""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from hexwarp import files, train
from hexwarp.cli import CliError
from hexwarp.rl.checkpoints import CheckpointNotFoundError
from hexwarp.tools import play

torch.set_num_threads(1)
ARGS = ["--task", "hexapod_flat", "--num_envs", "4", "--device", "cpu"]
REPO = Path(__file__).resolve().parents[1]
STAMP = "2026-01-01_00-00-00"  # the second the side-by-side trainings all start in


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


def test_train_writes_checkpoints_and_play_loads_the_newest(tmp_path, capsys):
    run = _train(tmp_path, "--max_iterations", "2", "--seed", "5")
    assert {"model_0.pt", "model_1.pt"} <= set(os.listdir(run))
    assert (run / "params" / "env.json").is_file() and any(f.startswith("events.out") for f in os.listdir(run))
    done = capsys.readouterr().out.strip().splitlines()[-1]
    play_command = f"hexwarp play --task hexapod_flat --load_run {run.name} --log_root {tmp_path}"
    assert done == (f"[hexwarp] done: 2 iterations in {run}/ (model_1.pt); play: {play_command}; resume: hexwarp "
                    f"train --task hexapod_flat --resume --load_run {run.name} --seed 5 --num_envs 4 "
                    f"--log_root {tmp_path}")
    # the printed play command is one that plays this run
    summary = play.main(shlex.split(play_command)[2:] + ["--num_envs", "2", "--seconds", "0.1", "--device", "cpu"])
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
    # the time since the first command goes on across the resume, the build and the first compile included
    elapsed = ("Perf/elapsed_s",)
    first = _losses(full, 0, elapsed + ("Perf/collection_time", "Perf/learning_time"))
    assert first["Perf/elapsed_s"] > first["Perf/collection_time"] + first["Perf/learning_time"]
    saved = torch.load(full / "model_1.pt", weights_only=False)["infos"]["hexwarp"]["elapsed_s"]
    assert first["Perf/elapsed_s"] < _losses(full, 1, elapsed)["Perf/elapsed_s"] <= saved
    assert _losses(resumed, 2, elapsed)["Perf/elapsed_s"] > saved


@pytest.fixture(scope="module", autouse=True)
def seeds_beside(tmp_path_factory):
    """A --seeds 7 8 training in a process of its own, started with this module so that its imports (most
    of its time) overlap the tests before the one that needs it; it trains once that test creates `go`."""
    folder = tmp_path_factory.mktemp("beside")
    beside = SimpleNamespace(root=folder / "logs", go=folder / "go", output=folder / "output.txt")
    code = ("import pathlib, time\n"
            "from hexwarp import files, train\n"
            "import hexwarp.envs.hexapod_env, hexwarp.rl.runner  # the slow imports, before the wait\n"
            f"go, waited = pathlib.Path({str(beside.go)!r}), 0.0\n"
            "while not go.exists() and waited < 900:\n"
            "    time.sleep(0.05)\n"
            "    waited += 0.05\n"
            f"files.run_stamp = lambda: {STAMP!r}\n"
            "train.cli()\n")
    argv = [*ARGS, "--log_root", str(beside.root), "--max_iterations", "1", "--seeds", "7", "8"]
    with open(beside.output, "w") as output:
        beside.process = subprocess.Popen([sys.executable, "-c", code, *argv], cwd=REPO, stdout=output,
                                          stderr=subprocess.STDOUT)
    yield beside
    if beside.process.poll() is None:  # the test that lets it train did not run
        beside.process.kill()
        beside.process.wait()


def test_trainings_side_by_side_keep_their_own_folders_and_same_seed_same_run(seeds_beside, tmp_path, monkeypatch):
    """Trainings started in one second under one experiment never share a run folder: a --seeds 7 8 process
    and, beside it, two of --seed 7 --run_name seed7 (the protocol's naming, so every one wants
    <stamp>_seed7) each get folders of their own, the group's two under one stamp; none overwrote
    another's checkpoints. The two of seed 7 alone train the same policy; seed 8 alone another."""
    monkeypatch.setattr(files, "run_stamp", lambda: STAMP)  # every command's clock reads the same second
    root = seeds_beside.root
    seeds_beside.go.touch()  # the other process trains from now on, beside these
    r1 = _train(root, "--max_iterations", "1", "--seed", "7", "--run_name", "seed7")
    r2 = _train(root, "--max_iterations", "1", "--seed", "7", "--run_name", "seed7")
    r3 = _train(tmp_path / "other", "--max_iterations", "1", "--seed", "8")
    assert seeds_beside.process.wait(timeout=600) == 0, seeds_beside.output.read_text()[-3000:]
    runs = sorted((root / "hexapod_flat").iterdir())
    assert len(runs) == 4 and {r1, r2} < set(runs) and all(r.name.startswith(STAMP) for r in runs)
    (seed8,) = [r for r in runs if r.name.endswith("_seed8")]
    seed7 = seed8.with_name(seed8.name.replace("_seed8", "_seed7"))  # the group's seeds keep one stamp
    assert set(runs) == {r1, r2, seed7, seed8}
    for run, seed in ((r1, 7), (r2, 7), (seed7, 7), (seed8, 8)):
        assert torch.load(run / "model_0.pt", weights_only=False)["infos"]["hexwarp_meta"]["env_cfg"]["seed"] == seed
    assert json.loads((seed7 / "params" / "train.json").read_text())["seeds_together"] == [7, 8]
    a, b, c = (_actor(r / "model_0.pt") for r in (r1, r2, r3))
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_unknown_task_and_missing_checkpoint_are_clear_errors(tmp_path):
    with pytest.raises(CliError, match="valid tasks"):
        train.main(["--task", "hexapod_nope", "--log_root", str(tmp_path)])
    with pytest.raises(CheckpointNotFoundError, match="no run with a checkpoint under"):
        play.main(["--task", "hexapod_flat", "--device", "cpu", "--num_envs", "1", "--log_root", str(tmp_path)])


def test_a_finished_group_of_seeds_lists_each_folder_and_one_resume_command():
    args = train.parse_args(["--task", "hexapod_rough", "--seeds", "1", "2", "--num_envs", "8", "--env",
                             "sim.dt=0.002", "--experiment_name", "rough two", "--log_root", "/tmp/runs"])
    folders = [f"/tmp/runs/rough two/{STAMP}_seed1", f"/tmp/runs/rough two/{STAMP}_seed2"]
    where = "--experiment_name 'rough two' --log_root /tmp/runs"
    assert train.done_message(args, "hexapod_rough", folders, 1500, 1499) == (
        f"[hexwarp] done: 1500 iterations x 2 seeds in {folders[0]}/, {folders[1]}/ (model_1499.pt each); "
        f"play: hexwarp play --task hexapod_rough --load_run {STAMP}_seed1 {where}; "
        f"hexwarp play --task hexapod_rough --load_run {STAMP}_seed2 {where}; "
        f"resume: hexwarp train --task hexapod_rough --seeds 1 2 --resume --num_envs 8 --env sim.dt=0.002 {where}")
