"""Foot-heightfield contacts of a policy: how deep, how tilted, and do they come with the throws?

The rough foot_rl baseline gets its body thrown on a perfectly flat heightfield, at 1 kHz and at
2 kHz physics, never on the plane (docs/results.md, Fig. 6, correction). MuJoCo-Warp collides a sphere with
a heightfield prism by prism (GJK/EPA), so a contact normal can come out of a prism's side instead
of its top. This walks a checkpoint on its task's map and reads, after every policy step (the last
substep's contacts), each foot-heightfield contact's normal and distance, and the base's vertical
speed per world, to test whether tilted deep contacts and the throws go together.

    python scripts/hfield_contacts.py --log_root logs/gpu_s1 --load_run 2026-12-13_22-26-18_seed1 \
        --checkpoint 330 --num_envs 96 --steps 400 --env 'terrain.type_proportions=[["wave",1.0]]'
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

MJ_GEOM_HFIELD, MJ_GEOM_SPHERE = 1, 2  # mjtGeom
TILTED_NZ = 0.7  # a normal more than ~45 degrees off the vertical
DEEP_M = 0.003  # penetration that counts as deep (the feet are 0.02 m spheres)
THROWN_VZ = 5.0  # m/s of vertical base speed, as in scripts/reward_sign.py


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_walk_args(p, task="hexapod_rough_foot_rl", num_envs=96)
    args = p.parse_args(argv)
    from hexwarp.envs.hexapod_env import HexapodEnv

    task, device = walk_task(args)
    if task.env.terrain is None:
        raise SystemExit(f"{task.name} has no heightfield (flat ground); pick a rough task")
    env = HexapodEnv(task.env, device=device)
    ckpt = find_checkpoint(os.path.join(args.log_root, task.name), args.load_run, args.checkpoint)
    actor = load_runner(task, env, ckpt, device).alg.actor  # sampled actions, as in training
    data, geom_type = env.sim.solver.mjw_data, env.sim.solver.mjw_model.geom_type.numpy()
    normal_z, dist, base_vz, deep_tilted = [], [], [], []
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(args.steps):
            obs, *_ = env.step(actor(obs, stochastic_output=True))
            k = int(data.nacon.numpy()[0])
            pair = data.contact.geom.numpy()[:k]
            foot = (geom_type[pair[:, 0]] == MJ_GEOM_HFIELD) & (geom_type[pair[:, 1]] == MJ_GEOM_SPHERE)
            nz, d = data.contact.frame.numpy()[:k, 0, 2][foot], data.contact.dist.numpy()[:k][foot]
            world = data.contact.worldid.numpy()[:k][foot]
            flagged = np.zeros(env.num_envs, dtype=bool)
            flagged[world[(d < -DEEP_M) & (nz < TILTED_NZ)]] = True
            normal_z.append(nz)
            dist.append(d)
            deep_tilted.append(flagged)
            base_vz.append(env.read_state()["lin_vel"][:, 2].abs().cpu().numpy())
    nz, d = np.concatenate(normal_z), np.concatenate(dist)
    vz, flagged = np.stack(base_vz), np.stack(deep_tilted)  # [steps, envs]
    thrown = vz > THROWN_VZ
    near = flagged.copy()
    near[1:] |= flagged[:-1]  # a deep tilted contact on the step or on the one before
    penetrating = d < 0
    result = {
        "task": task.name, "checkpoint": ckpt, "num_envs": args.num_envs, "steps": args.steps,
        "dt": task.env.sim.dt, "device": device, "foot_contacts": int(nz.size),
        "penetrating": int(penetrating.sum()),
        "penetration_median_mm": float(-np.median(d[penetrating]) * 1e3),
        "penetration_p99_mm": float(-np.percentile(d[penetrating], 1) * 1e3),
        "tilted_share_of_penetrating": float((nz[penetrating] < TILTED_NZ).mean()),
        "downward_share_of_penetrating": float((nz[penetrating] < 0).mean()),
        "tilted_share_of_separated": float((nz[~penetrating] < TILTED_NZ).mean()),
        "world_steps": int(vz.size), "thrown_world_steps": int(thrown.sum()),
        "thrown_worlds": int(thrown.any(axis=0).sum()),  # robots thrown at least once
        "deep_tilted_world_steps": int(flagged.sum()),
        "thrown_near_deep_tilted": int((thrown & near).sum()),
        "p_thrown_near_deep_tilted": float(thrown[near].mean()) if near.any() else None,
        "p_thrown_otherwise": float(thrown[~near].mean()),
    }
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
