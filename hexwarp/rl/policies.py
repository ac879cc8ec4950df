"""Inference policies: what the tools and evaluations step an env with, from a checkpoint or untrained.

Torch and rsl_rl are imported where they are used, so a command can parse its arguments without them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch
    from tensordict import TensorDict

    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.tasks import Task

Policy = Callable[["TensorDict"], "torch.Tensor"]
"""An inference policy: observation TensorDict → actions (num_envs, num_actions)."""
PolicyFactory = Callable[["Task", "HexapodEnv"], Policy]
"""Builds a policy for an env (rsl_rl needs the env to size the networks)."""


def checkpoint_policy(path: str) -> PolicyFactory:
    """Factory loading a trained actor (and its observation normaliser) from a train.py checkpoint.

    Loads the actor only, through rsl_rl's OnPolicyRunner.load: HexwarpRunner.load also restores
    the training env's state (robots, curriculum, RNG) whenever the env counts match, which is not
    an evaluation's business.
    """

    def make(task: Task, env: HexapodEnv) -> Policy:
        from rsl_rl.runners import OnPolicyRunner

        device = str(env.device)
        runner = OnPolicyRunner(env, task.train.rsl_rl_dict(), log_dir=None, device=device)
        runner.load(path, load_cfg={"actor": True}, strict=True, map_location=device)
        return runner.get_inference_policy(device=device)

    return make


def untrained_policy(task: Task, env: HexapodEnv) -> Policy:
    """A randomly initialised actor of the task's architecture: exercises the trained-policy path
    (networks, normaliser, TensorDict input) in tests and smoke runs without a checkpoint."""
    from hexwarp.rl.runner import HexwarpRunner

    runner = HexwarpRunner(env, task.train.rsl_rl_dict(), log_dir=None, device=str(env.device))
    return runner.get_inference_policy(device=str(env.device))


def build_policy(task: Task, env: HexapodEnv, policy: Policy | None,
                 make_policy: PolicyFactory | None) -> Policy | None:
    """The policy to step ``env`` with; None for the plain CPG, which ignores its actions."""
    if policy is not None and make_policy is not None:
        raise ValueError("pass policy or make_policy, not both")
    if not task.trainable:
        return None
    if policy is None and make_policy is None:
        raise ValueError(f"task {task.name} is trained: pass policy= or make_policy= (e.g. checkpoint_policy(path))")
    return policy if policy is not None else make_policy(task, env)


def policy_actions(env: HexapodEnv, policy: Policy | None, obs: TensorDict) -> torch.Tensor:
    """The policy's actions, or zeros for the plain CPG."""
    import torch

    if policy is None:
        return torch.zeros(env.num_envs, env.num_actions, device=env.device)
    return policy(obs)
