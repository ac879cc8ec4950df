"""Task registry: a name → (env config, PPO config). `train.py --task NAME` and `play.py` read it.

Methods (the paper's comparison): `cpg_rl` (CPG + RL, the paper's method), `foot_rl` (RL that
outputs 18 foot positions) and `cpg` (the plain CPG with fixed parameters, evaluation only).
Each exists on flat ground and on the rough-terrain curriculum, and with the paper's two reward
sets (`reward1`: all 11 terms, default; `reward2`: tracking + torque + collision).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from hexwarp.config_check import checked, iv, one_of
from hexwarp.envs.config import (ACTION_MODE_FACTS, REWARD_SETS, ActionCfg, EnvCfg, HeightScanCfg, RewardCfg,
                                 with_overrides)
from hexwarp.files import folder_name_problem
from hexwarp.terrain.config import TerrainCfg

# rsl-rl-lib 5.5.1's activation names (rsl_rl.utils.resolve_nn_activation) and PPO learning-rate schedules
ACTIVATIONS = ("elu", "selu", "relu", "crelu", "lrelu", "tanh", "sigmoid", "softplus", "gelu", "swish", "mish",
               "identity")
SCHEDULES = ("adaptive", "fixed")
LOGGERS = ("tensorboard", "wandb")  # wandb needs the [wandb] extra
MATMUL_PRECISIONS = ("ieee", "tf32")  # hexwarp.rl.ppo's (repeated so that configs load without rsl_rl)


@dataclass(frozen=True)
@checked("train", max_iterations=iv("[1, 1000000]"), num_steps_per_env=iv("[1, 10000]"),
         num_mini_batches=iv("[1, 10000]"), num_learning_epochs=iv("[1, 1000]"), clip_param=iv("(0, 1]"),
         entropy_coef=iv("[0, 1]"), gamma=iv("[0, 1]"), lam=iv("[0, 1]"), desired_kl=iv("(0, 1]"),
         learning_rate=iv("(0, 1]"), schedule=one_of(*SCHEDULES), value_loss_coef=iv("[0, 1000]"),
         max_grad_norm=iv("(0, 1000]"), hidden_dims=iv("[1, 65536]"), activation=one_of(*ACTIVATIONS),
         init_std=iv("(0, 100]"), save_interval=iv("[1, 1000000]"), logger=one_of(*LOGGERS),
         matmul_precision=one_of(*MATMUL_PRECISIONS))
class TrainCfg:
    """PPO settings of the paper's Table II (rsl-rl-lib 5.5.1 schema is built by `rsl_rl_dict`).

    Every field is type- and range-checked at build (`hexwarp.config_check`): a zero or negative
    iteration count or save interval is an error, never a silent default.
    """

    # Table II: 24 steps x 4096 envs, 4 mini-batches, 5 epochs, clip 0.2, entropy 0.01, gamma, lambda,
    # desired KL, adaptive schedule, [512, 256, 128] ELU; 1000 / 1500 iterations (flat / rough).
    # Chosen here (legged_gym's defaults): the start learning rate, value-loss coefficient, gradient
    # clip, initial action std and the save interval.
    max_iterations: int = 1000
    num_steps_per_env: int = 24
    num_mini_batches: int = 4
    num_learning_epochs: int = 5
    clip_param: float = 0.2
    entropy_coef: float = 0.01
    gamma: float = 0.99
    lam: float = 0.95
    desired_kl: float = 0.01
    learning_rate: float = 1e-3
    schedule: str = "adaptive"
    value_loss_coef: float = 1.0
    max_grad_norm: float = 1.0
    hidden_dims: tuple[int, ...] = (512, 256, 128)
    activation: str = "elu"
    init_std: float = 1.0
    save_interval: int = 50
    experiment_name: str = ""  # the log folder under --log_root (the task's name when empty)
    logger: str = "tensorboard"
    wandb_project: str = ""  # W&B project of --logger wandb (the experiment name when empty)
    # rsl_rl's NaN check syncs the host 4x per step; the env already returns finite obs/rewards (nan_guard)
    check_for_nan: bool = False
    # PPO update without host syncs, CUDA-graphed on CUDA (hexwarp.rl.ppo.FastPPO); false: rsl_rl's own
    fast_update: bool = True
    # with fast_update on CUDA: the rollout's policy inference as one CUDA-graph replay per step
    cuda_graph_act: bool = True
    # the networks' float32 matrix products on CUDA: "ieee" (float32), or "tf32" (tensor cores, ~1e-3
    # relative rounding, as Isaac Lab's train.py sets); needs fast_update; no effect on a CPU
    matmul_precision: str = "ieee"
    # with fast_update on CUDA and several seeds in one process (train.py --seeds): the seeds' mini-batch steps
    # as branches of one CUDA graph, so the GPU runs them side by side; the same numbers as one after the other
    overlap_updates: bool = True

    def __post_init__(self) -> None:
        problem = folder_name_problem(self.experiment_name) if self.experiment_name else None
        if problem:  # a folder under the log root: '../x' would write outside it, 'a/b' nest where nothing looks
            raise ValueError(f"train.experiment_name = {self.experiment_name!r}: {problem}")
        if not self.hidden_dims:  # rsl_rl's MLP needs one hidden layer (an IndexError after the env is built)
            raise ValueError(f"train.hidden_dims = {self.hidden_dims}: must list at least one layer width, "
                             "e.g. [512, 256, 128]")
        if self.matmul_precision != "ieee" and not self.fast_update:
            raise ValueError(f"train.matmul_precision = {self.matmul_precision!r} needs train.fast_update = true "
                             "(rsl_rl's own update runs in float32): drop one of the two")

    def _logger_cfg(self) -> str | dict[str, str]:
        """rsl_rl's writer: the plain "tensorboard", or the dict form its W&B writer wants (the
        string "wandb" is deprecated there)."""
        if self.logger == "tensorboard":
            return "tensorboard"
        return {"class_name": "rsl_rl.utils.wandb_log_writer:WandbLogWriter",
                "project_name": self.wandb_project or self.experiment_name}

    def rsl_rl_dict(self) -> dict[str, Any]:
        model = {"class_name": "MLPModel", "hidden_dims": list(self.hidden_dims), "activation": self.activation,
                 "obs_normalization": True}
        return {
            "num_steps_per_env": self.num_steps_per_env, "save_interval": self.save_interval,
            "check_for_nan": self.check_for_nan,
            "obs_groups": {"actor": ["policy"], "critic": ["critic"]}, "logger": self._logger_cfg(),
            "algorithm": {"class_name": "hexwarp.rl.ppo:FastPPO" if self.fast_update else "PPO",
                          "learning_rate": self.learning_rate, "schedule": self.schedule,
                          "desired_kl": self.desired_kl, "num_learning_epochs": self.num_learning_epochs,
                          "num_mini_batches": self.num_mini_batches, "clip_param": self.clip_param,
                          "gamma": self.gamma, "lam": self.lam, "value_loss_coef": self.value_loss_coef,
                          "entropy_coef": self.entropy_coef, "max_grad_norm": self.max_grad_norm,
                          "use_clipped_value_loss": True, "optimizer": "adam",
                          **({"cuda_graph_act": self.cuda_graph_act, "matmul_precision": self.matmul_precision,
                                 "overlap_updates": self.overlap_updates}
                             if self.fast_update else {})},
            "actor": {**model, "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": self.init_std,
                                                    "std_type": "scalar"}},
            "critic": dict(model),
        }


@dataclass(frozen=True)
class Task:
    name: str
    env: EnvCfg
    train: TrainCfg = field(default_factory=TrainCfg)
    description: str = ""

    @property
    def trainable(self) -> bool:
        return ACTION_MODE_FACTS[self.env.action.mode].uses_policy


def _variant(name: str, mode: str, rough: bool, reward: str) -> Task:
    env = EnvCfg(action=ActionCfg(mode=mode), rewards=RewardCfg(terms=REWARD_SETS[reward]),
                 terrain=TerrainCfg() if rough else None, curriculum=rough)
    train = TrainCfg(max_iterations=1500 if rough else 1000, experiment_name=name)
    ground = "rough-terrain curriculum" if rough else "flat ground"
    what = ACTION_MODE_FACTS[mode].description
    return Task(name=name, env=env, train=train, description=f"{what}, {ground}, {reward}")


def _build_registry() -> dict[str, Task]:
    tasks = {}
    for rough in (False, True):
        ground = "rough" if rough else "flat"
        for mode, term in ACTION_MODE_FACTS.items():
            if not term.paper_method:
                continue  # beyond the paper: named tasks of their own below
            for reward in ("reward1", "reward2"):
                if not term.uses_policy and reward == "reward2":
                    continue  # the plain CPG does not learn: the reward set changes nothing
                parts = ["hexapod", ground] + ([] if mode == ActionCfg.mode else [mode]) + ([] if reward == "reward1" else [reward])
                name = "_".join(parts)
                tasks[name] = _variant(name, mode, rough, reward)
                if reward == "reward1":  # the same task with every randomisation term on (hexwarp.envs.randomization)
                    tasks[f"{name}_dr"] = _with_randomization(tasks[name], f"{name}_dr")
    return tasks


def _with_randomization(task: Task, name: str) -> Task:
    from hexwarp.envs.config import DR_ON

    return dataclasses.replace(task, name=name, env=dataclasses.replace(task.env, randomization=DR_ON),
                               train=dataclasses.replace(task.train, experiment_name=name),
                               description=f"{task.description}, domain randomisation and pushes")


# The map of the perception tasks: stairs beside the paper's three block types, a quarter of the columns each.
SCAN_TERRAIN_PROPORTIONS: tuple[tuple[str, float], ...] = (
    ("random_uniform", 0.25), ("wave", 0.25), ("slope", 0.25), ("stairs", 0.25))


def _scan_variant(base: Task) -> Task:
    """`base` (a rough task) on a map with stairs, with the height scan in the actor's and the critic's
    observation; `--env height_scan.target='"critic"'` makes it asymmetric (a blind actor)."""
    name = f"{base.name}_scan"
    terrain = dataclasses.replace(base.env.terrain, type_proportions=SCAN_TERRAIN_PROPORTIONS)
    env = dataclasses.replace(base.env, height_scan=HeightScanCfg(target="both"), terrain=terrain)
    return Task(name=name, env=env, train=dataclasses.replace(base.train, experiment_name=name),
                description=f"{base.description}, stairs in the map, height scan to actor and critic")


TASKS: dict[str, Task] = _build_registry()
# beyond the paper: CPG + RL that also sets the oscillators' frequency (action.mode cpg_rl_freq)
TASKS.update({t.name: t for t in (_variant(f"hexapod_{g}_freq", "cpg_rl_freq", g == "rough", "reward1")
                                  for g in ("flat", "rough"))})
TASKS.update({task.name: task for task in map(_scan_variant, (TASKS["hexapod_rough"], TASKS["hexapod_rough_foot_rl"]))})


def get_task(name: str) -> Task:
    """The registered task `name`; an unknown name is an error that lists the valid ones."""
    if name not in TASKS:
        raise KeyError(f"unknown task {name!r}; valid tasks: {', '.join(sorted(TASKS))}")
    return TASKS[name]


def resolve_task(name: str, *, num_envs: int | None = None, seed: int | None = None,
                 max_iterations: int | None = None, env_overrides: dict[str, Any] | None = None,
                 agent_overrides: dict[str, Any] | None = None) -> Task:
    """The task with command-line style overrides applied (validated: unknown keys are errors).

    `agent_overrides` are TrainCfg fields (`--agent KEY=VALUE`); `max_iterations` is applied after them."""
    task = get_task(name)
    env = task.env
    if num_envs is not None:
        env = dataclasses.replace(env, num_envs=num_envs)
    if seed is not None:
        env = dataclasses.replace(env, seed=seed)
    if env_overrides:
        env = with_overrides(env, env_overrides)
    train = task.train
    for key, value in (agent_overrides or {}).items():
        names = [f.name for f in dataclasses.fields(TrainCfg)]
        if key not in names:
            raise KeyError(f"--agent {key}={value!r}: TrainCfg has no field {key!r}; valid: {', '.join(names)}")
        train = dataclasses.replace(train, **{key: value})
    if max_iterations is not None:
        train = dataclasses.replace(train, max_iterations=max_iterations)
    return dataclasses.replace(task, env=env, train=train)


def make_env(task: Task | str, device: str = "cpu", **overrides: Any):
    """Build the env of a task (name or Task); keyword overrides as in `resolve_task`."""
    from hexwarp.envs.hexapod_env import HexapodEnv

    if isinstance(task, str):
        task = resolve_task(task, **overrides)
    return HexapodEnv(task.env, device=device)
