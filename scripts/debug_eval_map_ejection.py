"""Reproduce the ejection seen on success-eval's whole-episode-block map (docs/results.md, Fig. 7).

    python scripts/debug_eval_map_ejection.py            # 48 m blocks: robot 1 leaves the ground by step 32
    python scripts/debug_eval_map_ejection.py --small    # the 8 m training blocks: all four walk normally

Four plain-CPG robots on waves, level 9, same seed and spawn offsets on both maps. Prints the base
height above the terrain every 8 policy steps (0.04 s). On the 480 m x 240 m map robot 1 (second
wave column, world (456, 168)) is thrown upwards from step ~30 on; on the 8 m-block map it is not.
CPU, ~70 s for the big map (most of it Newton building the heightfield's triangle mesh).
"""

from __future__ import annotations

import argparse

import torch

from hexwarp.envs.hexapod_env import HexapodEnv
from hexwarp.experiments import evaluate
from hexwarp.terrain import assign_column_types


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--small", action="store_true", help="the training map's 8 m blocks instead")
    parser.add_argument("--steps", type=int, default=80)
    args = parser.parse_args()
    torch.set_num_threads(1)
    big = not args.small
    probe, _ = evaluate._eval_task("hexapod_rough_cpg", 1, 1, None, None, True, ["wave"], big)
    cfg = probe.env.terrain
    plan = evaluate.cell_assignments(assign_column_types(cfg), cfg.num_levels, ["wave"], [9], 4)
    task, _ = evaluate._eval_task("hexapod_rough_cpg", len(plan), 1, None, None, True, ["wave"], big)
    env = HexapodEnv(task.env, device="cpu")
    env.curriculum.levels.copy_(torch.tensor([a.level for a in plan]))
    env.curriculum.cols.copy_(torch.tensor([a.col for a in plan]))
    env._reset(torch.ones(env.num_envs, dtype=torch.bool))
    centre = env.curriculum.env_origins()[:, :2]
    print(f"blocks {cfg.block_size} m, heightfield {tuple(env.sampler.heights.shape)}, "
          f"block centres {centre.tolist()}")
    actions = torch.zeros(env.num_envs, env.num_actions)
    for step in range(args.steps):
        _, _, dones, _ = env.step(actions)
        if step % 8 == 0 or bool(dones.any()):
            q = env.v.joint_q
            height = q[:, 2] - env.sampler.sample(q[:, :2])
            print(f"step {step:3d} base above terrain {[round(float(h), 3) for h in height]} done {dones.tolist()}")


if __name__ == "__main__":
    main()
