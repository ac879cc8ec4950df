"""How often is a policy's per-step total reward negative? (the foot_rl rough collapse, docs/results.md Fig. 6)

Where nearly every step costs more than it earns and nothing penalises ending an episode, PPO's best
answer is to fall at once. This walks a checkpoint (or zero actions) on its task's map and prints the
share of negative steps, the reward's spread, the body's vertical-speed spread and the episode ends.

    python scripts/reward_sign.py --task hexapod_rough_foot_rl --log_root logs/gpu_s1 \
        --load_run 2026-12-13_22-26-18_seed1 --checkpoint 330 --num_envs 128 --steps 400 --stochastic
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from policy_walk import add_walk_args, walk_task  # noqa: E402  (puts the repository on the path)
from play import load_runner  # noqa: E402
from train import find_checkpoint  # noqa: E402


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_walk_args(p)
    p.add_argument("--zero_actions", action="store_true", help="no policy: zero actions (the nominal gait/stance)")
    p.add_argument("--stochastic", action="store_true",
                   help="sample actions from the policy's distribution, as training does (default: its mean)")
    args = p.parse_args(argv)
    from hexwarp.envs.hexapod_env import HexapodEnv

    task, device = walk_task(args)
    env = HexapodEnv(task.env, device=device)
    policy, ckpt = None, None
    if not args.zero_actions and task.trainable:
        ckpt = find_checkpoint(os.path.join(args.log_root, task.name), args.load_run, args.checkpoint)
        runner = load_runner(task, env, ckpt, device)
        if args.stochastic:
            actor = runner.alg.actor
            policy = lambda obs: actor(obs, stochastic_output=True)  # noqa: E731
        else:
            policy = runner.get_inference_policy(device=device)
    obs = env.get_observations()
    rewards, vz, dones, qd_max = [], [], [], []
    with torch.inference_mode():
        for _ in range(args.steps):
            actions = policy(obs) if policy is not None else torch.zeros(env.num_envs, env.num_actions, device=device)
            obs, reward, done, _ = env.step(actions)
            rewards.append(reward.clone())
            vz.append(env.read_state()["lin_vel"][:, 2].clone())
            qd_max.append(torch.nan_to_num(env.v.joint_qd, nan=float("inf")).abs().amax(dim=1))
            dones.append(done.clone())
    r = torch.stack(rewards).cpu().numpy()
    vz2 = torch.stack(vz).cpu().numpy() ** 2
    ends = float(torch.stack(dones).float().mean())
    qd = torch.stack(qd_max).cpu().numpy()
    worst = np.sort(r.ravel())[: max(1, r.size // 1000)]  # the most negative 0.1 % of the steps
    result = {
        "task": task.name, "checkpoint": ckpt, "stochastic": args.stochastic, "num_envs": args.num_envs,
        "steps": args.steps, "device": device,
        "negative_step_share": float((r < 0).mean()), "reward_mean": float(r.mean()),
        "reward_median": float(np.median(r)), "reward_p1": float(np.percentile(r, 1)), "reward_min": float(r.min()),
        "negative_reward_share_of_worst_0.1pct": float(worst.sum() / r[r < 0].sum()) if (r < 0).any() else 0.0,
        "vz2_mean": float(vz2.mean()), "vz2_median": float(np.median(vz2)), "vz2_max": float(vz2.max()),
        "joint_speed_max": float(qd.max()), "steps_joint_speed_over_50": int((qd > 50).sum()),
        "steps_vz_over_5": int((vz2 > 25).sum()),
        "episode_ends_per_step": ends, "counters": {k: int(v) for k, v in env.counters.items()},
    }
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
