"""The legged_gym / Isaac Lab conveniences of train.py and play.py: --experiment_name, --agent
KEY=VALUE, --print_config, --logger wandb and --headless."""

from __future__ import annotations

import importlib.util
import json
import os
import sys
from pathlib import Path

import pytest
import torch

from hexwarp import train
from hexwarp.cli import run_main
from hexwarp.envs.config import GAIT_PHASES
from hexwarp.envs.hexapod_env import HexapodEnv
from hexwarp.rl.checkpoints import CheckpointNotFoundError
from hexwarp.tasks import TrainCfg
from hexwarp.tools import play

torch.set_num_threads(1)
ARGS = ["--task", "hexapod_flat", "--num_envs", "2", "--device", "cpu"]


@pytest.fixture
def no_env(monkeypatch):
    """Building an env fails the test: the options below must act before any env exists."""
    def refuse(self, *args, **kwargs):
        raise AssertionError("an env was built")

    monkeypatch.setattr(HexapodEnv, "__init__", refuse)


def _one_line_error(argv: list[str], module, monkeypatch, capsys) -> str:
    """The command as a user runs it: exit status 2 and one ``PROG: error: ...`` line on stderr."""
    monkeypatch.setattr(sys, "argv", ["prog", *argv])
    with pytest.raises(SystemExit) as stop:
        run_main(lambda: module.main(prog="prog"), prog="prog")
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("prog: error: ") and "\n" not in err, err
    return err


def test_print_config_prints_the_resolved_config_and_builds_nothing(no_env, tmp_path, capsys):
    log_dir = train.main([*ARGS, "--log_root", str(tmp_path), "--print_config", "--experiment_name", "exp",
                          "--agent", "learning_rate=3e-4", "--agent", "num_mini_batches=8",
                          "--agent", "hidden_dims=[64, 32]", "--env", "cpg.gait=ripple", "--max_iterations", "7"])
    assert log_dir is None and not os.listdir(tmp_path)
    printed = json.loads(capsys.readouterr().out)
    assert printed["task"] == "hexapod_flat" and printed["env"]["num_envs"] == 2
    assert printed["env"]["cpg"]["gait"] == "ripple"
    assert tuple(printed["env"]["cpg"]["phases"]) == GAIT_PHASES["ripple"]
    agent = printed["agent"]
    assert (agent["learning_rate"], agent["num_mini_batches"], agent["hidden_dims"]) == (3e-4, 8, [64, 32])
    assert (agent["max_iterations"], agent["experiment_name"]) == (7, "exp")
    assert printed["rsl_rl"]["algorithm"]["learning_rate"] == 3e-4
    assert printed["rsl_rl"]["actor"]["hidden_dims"] == [64, 32] and printed["rsl_rl"]["logger"] == "tensorboard"


def test_agent_max_iterations_is_not_replaced_by_the_cpu_default(no_env, capsys):
    train.main([*ARGS, "--print_config", "--agent", "max_iterations=3"])
    assert json.loads(capsys.readouterr().out)["agent"]["max_iterations"] == 3
    train.main([*ARGS, "--print_config", "--agent", "max_iterations=3", "--max_iterations", "5"])
    assert json.loads(capsys.readouterr().out)["agent"]["max_iterations"] == 5  # the flag wins


def test_play_print_config_builds_nothing(no_env, capsys):
    assert play.main(["--task", "hexapod_flat_cpg", "--device", "cpu", "--num_envs", "2", "--print_config",
                      "--headless", "--env", "cpg.gait=tetrapod"]) == {}
    printed = json.loads(capsys.readouterr().out)
    assert printed["checkpoint"] is None and tuple(printed["env"]["cpg"]["phases"]) == GAIT_PHASES["tetrapod"]


@pytest.mark.parametrize("pair, words", [
    ("lr=3e-4", ["--agent lr=0.0003", "no field 'lr'", "learning_rate", "num_mini_batches"]),
    ("learning_rate=5", ["train.learning_rate = 5", "(0, 1]"]),
    ("num_mini_batches=2.5", ["train.num_mini_batches = 2.5", "int", "[1, 10000]"]),
    ("schedule=cosine", ["train.schedule = 'cosine'", "adaptive", "fixed"]),
    ("hidden_dims=[0]", ["train.hidden_dims", "[1, 65536]"]),
    ("hidden_dims=[]", ["train.hidden_dims = ()", "at least one layer width"]),
    ("learning_rate", ["--agent expects KEY=VALUE", "'learning_rate'"]),
])
def test_bad_agent_settings_are_one_line_errors(pair, words, no_env, monkeypatch, capsys):
    err = _one_line_error([*ARGS, "--agent", pair], train, monkeypatch, capsys)
    assert all(w in err for w in words), err


def test_wandb_without_the_package_is_one_line_error(no_env, tmp_path, monkeypatch, capsys):
    if importlib.util.find_spec("wandb") is not None:
        pytest.skip("wandb is installed here")
    err = _one_line_error([*ARGS, "--log_root", str(tmp_path), "--logger", "wandb"], train, monkeypatch, capsys)
    assert 'pip install -e ".[wandb]"' in err and not os.listdir(tmp_path)


def test_wandb_logger_config_selects_rsl_rl_wandb_writer():
    """rsl_rl 5.5.1 builds cfg["logger"] = {"class_name", **kwargs} as a LogWriter (the plain
    string "wandb" is deprecated there); its W&B writer needs a project name."""
    from rsl_rl.utils import resolve_callable
    from rsl_rl.utils.wandb_log_writer import WandbLogWriter

    assert TrainCfg().rsl_rl_dict()["logger"] == "tensorboard"
    logger = TrainCfg(logger="wandb", experiment_name="exp").rsl_rl_dict()["logger"]
    assert resolve_callable(logger["class_name"]) is WandbLogWriter
    assert logger["project_name"] == "exp"
    named = TrainCfg(logger="wandb", experiment_name="exp", wandb_project="p")
    assert named.rsl_rl_dict()["logger"]["project_name"] == "p"


def test_experiment_name_is_where_runs_go_and_are_found(tmp_path, capsys):
    """Train into logs/<experiment_name>/, with a network set by --agent; --resume and play find the
    run there (not under the task's name), and play rebuilds the network from params/train.json."""
    small = ["--log_root", str(tmp_path), "--experiment_name", "small_net", "--seed", "3", "--max_iterations", "1",
             "--agent", "hidden_dims=[16, 16]", "--agent", "num_steps_per_env=4"]
    run = Path(train.main([*ARGS, *small]))
    assert run.parent == tmp_path / "small_net" and not (tmp_path / "hexapod_flat").exists()
    assert (run / "model_0.pt").is_file()
    stored = json.loads((run / "params" / "train.json").read_text())
    assert stored["agent"]["hidden_dims"] == [16, 16] and stored["agent"]["experiment_name"] == "small_net"
    assert stored["rsl_rl"]["actor"]["hidden_dims"] == [16, 16] and stored["rsl_rl"]["num_steps_per_env"] == 4

    resumed = Path(train.main([*ARGS, *small, "--resume", "--run_name", "again"]))
    assert resumed.parent == tmp_path / "small_net" and (resumed / "model_1.pt").is_file()

    with pytest.raises(CheckpointNotFoundError, match="hexapod_flat"):  # nothing under the task's own name
        play.main(["--task", "hexapod_flat", "--device", "cpu", "--num_envs", "2", "--log_root", str(tmp_path),
                   "--print_config"])
    capsys.readouterr()
    summary = play.main(["--task", "hexapod_flat", "--device", "cpu", "--num_envs", "2", "--log_root", str(tmp_path),
                         "--experiment_name", "small_net", "--seconds", "0.05", "--no_plots", "--no_export"])
    assert summary["checkpoint"] == str(resumed / "model_1.pt") and summary["steps"] == 10


class FakeWandb:
    """Stands in for the wandb package: records what rsl_rl's W&B writer sends it."""

    def __init__(self) -> None:
        self.inits: list[dict] = []
        self.logged: dict[str, float] = {}
        self.config: dict = {}
        self.saved: list[str] = []
        self.finished = False
        fake = self

        class Config:
            def update(self, values: dict) -> None:
                fake.config.update(values)

        self.config_obj = Config()

    def init(self, **kwargs) -> None:
        self.inits.append(kwargs)

    def log(self, values: dict, step=None) -> None:
        self.logged.update(values)

    def save(self, path: str, base_path=None) -> None:
        self.saved.append(path)

    def finish(self) -> None:
        self.finished = True


def test_wandb_logger_trains_through_rsl_rl_writer(tmp_path, monkeypatch):
    """With a stand-in wandb package, --logger wandb reaches rsl_rl's W&B writer: the run is named
    after the log folder, the project after the experiment, and the training curves go to it."""
    import importlib.machinery
    import types

    from rsl_rl.utils import wandb_log_writer

    fake = FakeWandb()
    module = types.ModuleType("wandb")
    module.__spec__ = importlib.machinery.ModuleSpec("wandb", None)
    monkeypatch.setitem(sys.modules, "wandb", module)
    monkeypatch.setattr(wandb_log_writer, "wandb", types.SimpleNamespace(
        init=fake.init, log=fake.log, save=fake.save, finish=fake.finish, config=fake.config_obj))
    run = Path(train.main([*ARGS, "--log_root", str(tmp_path), "--logger", "wandb", "--experiment_name", "exp",
                           "--max_iterations", "1", "--agent", "num_steps_per_env=4", "--agent", "hidden_dims=[16]"]))
    assert fake.inits == [{"project": "exp", "entity": os.environ.get("WANDB_USERNAME"), "name": run.name,
                           "config": {"log_dir": str(run)}}]
    assert any(tag.startswith("Loss/") for tag in fake.logged), sorted(fake.logged)
    assert fake.config["train_cfg"]["logger"]["project_name"] == "exp"
    assert any(path.endswith("model_0.pt") for path in fake.saved)
