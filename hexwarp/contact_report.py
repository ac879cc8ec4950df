"""Foot-ground contact statistics of a task: how deep the feet sink, how the normals point, who is thrown.

    python -m hexwarp.contact_report --task hexapod_rough_foot_rl --ground flat_hfield --actions uniform
    python -m hexwarp.contact_report --task hexapod_rough_foot_rl --ground plane \
        --checkpoint policies/hexapod_rough_foot_rl/2026-12-16_09-03-26_seed2/model_1499.pt

After every policy step it reads the last physics step's foot-ground contacts (normal and signed
distance) and every base's speed. A foot contact is a ground contact of a foot (tibia) link within
1.5 foot radii of the foot centre the robot description names, so a capsule foot counts at its end
cap and a shank lying on the ground does not (`other_foot_link_contacts` counts those). `--ground flat_hfield` keeps the task's heightfield map but makes
every block flat, `plane` replaces it with a ground plane, `task` keeps the task's own terrain. It prints
one JSON object (and writes it with `--out`); the thresholds are those of robots/README.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
import torch

from hexwarp.rollout import Observer, Step, rollout

TILTED_NZ = 0.7  # a normal more than ~45 degrees off the vertical
THROWN_SPEED = 5.0  # m/s of base speed: no gait gets near it, only a contact that throws the body
FOOT_END_RADII = 1.5  # a contact this many foot radii from the foot centre is the foot's (see select_foot_contacts)
GROUNDS = ("task", "flat_hfield", "plane")
ACTIONS = ("uniform", "zero", "policy")
MJ_GROUND_TYPES = (0, 1)  # mjtGeom plane, hfield


def ground_variant(env_cfg, ground: str):
    """The task's env config on the requested ground (see the module docstring)."""
    if ground not in GROUNDS:
        raise ValueError(f"--ground must be one of {GROUNDS}, got {ground!r}")
    if ground == "plane":
        return dataclasses.replace(env_cfg, terrain=None, curriculum=False)
    if ground == "flat_hfield":
        if env_cfg.terrain is None:
            raise ValueError("--ground flat_hfield needs a task with a terrain map (a rough task)")
        return dataclasses.replace(env_cfg, terrain=dataclasses.replace(env_cfg.terrain, type_proportions=(("flat", 1.0),)))
    return env_cfg


def quat_rotate_wxyz(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4), MuJoCo's w, x, y, z order."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def select_foot_contacts(pair: np.ndarray, pos: np.ndarray, normal: np.ndarray, dist: np.ndarray,
                         world: np.ndarray, geom_type: np.ndarray, geom_body: np.ndarray, foot_bodies: np.ndarray,
                         foot_centre: np.ndarray, foot_radius: float) -> dict[str, np.ndarray]:
    """The foot-ground contacts among a step's contacts (host arrays; one row per contact).

    pair (C, 2) geom ids, pos (C, 3) contact points, normal (C, 3) from the first geom to the second,
    dist (C,) signed distance, world (C,) the robot of each contact; geom_type / geom_body map a geom to
    its MuJoCo type and to its body's index within a robot (-1: the world); foot_bodies (6,) those
    indices of the foot links; foot_centre (robots, 6, 3) the foot centres where the contacts were found.

    A contact counts when one geom is the ground, the other sits on a foot link, and the contact point
    is within FOOT_END_RADII foot radii of that leg's foot centre: a foot sphere's contacts always
    are (the midpoint of the gap lies r + dist/2 from the centre), a capsule's only at the cap that is
    the foot, not where the shank's other end or its side meets the ground. The normal is turned to
    point from the ground to the foot.
    """
    ground0, ground1 = np.isin(geom_type[pair[:, 0]], MJ_GROUND_TYPES), np.isin(geom_type[pair[:, 1]], MJ_GROUND_TYPES)
    ground = ground0 ^ ground1
    other = np.where(ground0, pair[:, 1], pair[:, 0])
    leg_of_body = np.full(max(int(geom_body.max()), int(foot_bodies.max())) + 2, -1)  # [-1] (the world) stays -1
    leg_of_body[foot_bodies] = np.arange(len(foot_bodies))
    leg = leg_of_body[geom_body[other]]
    on_foot_link = ground & (leg >= 0) & (world >= 0) & (world < len(foot_centre))
    centre = foot_centre[world.clip(0, len(foot_centre) - 1), leg.clip(0)]
    near = np.linalg.norm(pos - centre, axis=1) <= FOOT_END_RADII * foot_radius
    foot = on_foot_link & near
    sign = np.where(ground0, 1.0, -1.0)
    return {"normal_z": (sign * normal[:, 2])[foot].astype(np.float32), "distance": dist[foot].astype(np.float32),
            "world": world[foot].astype(np.int32), "leg": leg[foot].astype(np.int32),
            "other_foot_link_contacts": int((on_foot_link & ~near).sum())}


def foot_ground_contacts(env) -> dict[str, np.ndarray]:
    """The last physics step's foot-ground contacts of ``env`` (select_foot_contacts; a diagnostic: it syncs).

    Reads MuJoCo-Warp's (on the mujoco_c backend MuJoCo C's) contact buffers and the foot links' poses
    of the same collision pass (so a robot reset since then, or a fast foot, is no mismatch), and puts
    the foot centre where the robot description does (``spec.foot_point``: sphere centre or capsule cap).
    """
    from hexwarp.envs.hexapod_env import FOOT_BODIES
    from hexwarp.envs.sim import BODIES_PER_WORLD

    sim, feet = env.sim, np.asarray(FOOT_BODIES)
    to_newton = sim.solver.mjc_body_to_newton.numpy()[0]  # MuJoCo body -> Newton body (within a world)
    if sim.mujoco_c:  # one MjData holding every robot: the robot is read from the body
        model, data = sim.solver.mj_model, sim.solver.mj_data
        contact = data.contact
        pair = np.asarray(contact.geom).reshape(-1, 2)
        body = to_newton[np.asarray(model.geom_bodyid)]
        geom_body = np.where(body >= 0, body % BODIES_PER_WORLD, -1)
        geom_type = np.asarray(model.geom_type)
        world = np.where(body >= 0, body // BODIES_PER_WORLD, -1)[
            np.where(np.isin(geom_type[pair[:, 0]], MJ_GROUND_TYPES), pair[:, 1], pair[:, 0])]
        pos, normal = np.asarray(contact.pos).reshape(-1, 3), np.asarray(contact.frame).reshape(-1, 9)[:, :3]
        dist = np.asarray(contact.dist)
        mj_of_newton = np.argsort(np.where(to_newton >= 0, to_newton, np.iinfo(np.int32).max))  # Newton -> MuJoCo
        robots = np.arange(env.num_envs)[:, None] * BODIES_PER_WORLD
        foot_mj = mj_of_newton[robots + feet[None, :]]  # (robots, 6)
        xpos, xquat = np.asarray(data.xpos)[foot_mj], np.asarray(data.xquat)[foot_mj]
    else:
        data, model = sim.solver.mjw_data, sim.solver.mjw_model
        count = int(data.nacon.numpy()[0])
        pair, dist = data.contact.geom.numpy()[:count], data.contact.dist.numpy()[:count]
        pos, normal = data.contact.pos.numpy()[:count], data.contact.frame.numpy()[:count, 0]
        world = data.contact.worldid.numpy()[:count]
        geom_type, geom_body = model.geom_type.numpy(), to_newton[model.geom_bodyid.numpy()]
        foot_mj = np.array([int(np.flatnonzero(to_newton == b)[0]) for b in feet])
        xpos, xquat = data.xpos.numpy()[:, foot_mj], data.xquat.numpy()[:, foot_mj]
    centre = xpos.astype(np.float64) + quat_rotate_wxyz(xquat.astype(np.float64), np.asarray(sim.spec.foot_point))
    return select_foot_contacts(pair, pos.astype(np.float64), normal.astype(np.float64), dist, world, geom_type,
                                geom_body, feet, centre, float(sim.spec.foot_radius))


class ContactRecorder(Observer):
    """After every policy step: the last physics step's foot-ground contacts and every base's speed."""

    def start(self, env) -> None:
        self.env = env
        self.normal_z: list[np.ndarray] = []
        self.distance: list[np.ndarray] = []
        self.speeds: list[np.ndarray] = []
        self.other_foot_link_contacts = 0

    def observe(self, step: Step) -> None:
        contacts = foot_ground_contacts(self.env)
        self.normal_z.append(contacts["normal_z"])
        self.distance.append(contacts["distance"])
        self.other_foot_link_contacts += contacts["other_foot_link_contacts"]
        self.speeds.append(torch.linalg.vector_norm(self.env.read_state()["lin_vel"], dim=1).cpu().numpy())

    def summary(self) -> dict:
        """Penetration depths, normal directions and thrown bases (the thresholds TILTED_NZ, THROWN_SPEED)."""
        if not self.speeds:
            raise RuntimeError("the contact recorder saw no step")
        nz, d, speed = np.concatenate(self.normal_z), np.concatenate(self.distance), np.stack(self.speeds)
        pen = d < 0
        thrown = speed > THROWN_SPEED
        depth_mm = -d[pen] * 1e3 if pen.any() else np.zeros(1)
        return {
            "world_steps": int(speed.size), "foot_contacts": int(d.size), "penetrating": int(pen.sum()),
            "other_foot_link_contacts": self.other_foot_link_contacts,
            "penetration_median_mm": float(np.median(depth_mm)),
            "penetration_p99_mm": float(np.percentile(depth_mm, 99)),
            "penetration_max_mm": float(depth_mm.max()),
            "tilted_share": float((nz[pen] < TILTED_NZ).mean()) if pen.any() else 0.0,
            "downward_share": float((nz[pen] < 0).mean()) if pen.any() else 0.0,
            "thrown_world_steps": int(thrown.sum()), "thrown_worlds": int(thrown.any(axis=0).sum()),
            "max_base_speed": float(speed.max()),
        }


def contact_statistics(env, act, steps: int) -> dict:
    """Walk `steps` policy steps with `act(obs) -> actions` and summarise the foot-ground contacts."""
    recorder = ContactRecorder()
    rollout(env, act, steps, [recorder])
    return recorder.summary()


def make_actor(kind: str, env, checkpoint: str | None, device: str, seed: int, train_cfg: dict):
    """The action source: uniform in [-1, 1], zeros, or a checkpoint's policy with sampled actions."""
    if kind not in ACTIONS:
        raise ValueError(f"--actions must be one of {ACTIONS}, got {kind!r}")
    gen = torch.Generator(device=device).manual_seed(seed)
    shape = (env.num_envs, env.num_actions)
    if kind == "uniform":
        return lambda obs: torch.rand(shape, generator=gen, device=device) * 2 - 1
    if kind == "zero":
        return lambda obs: torch.zeros(shape, device=device)
    if checkpoint is None:
        raise ValueError("--actions policy needs --checkpoint PATH")
    from hexwarp.runner import HexwarpRunner

    torch.manual_seed(seed)  # the policy samples its actions from torch's global generator
    runner = HexwarpRunner(env, train_cfg, log_dir=None, device=device)
    runner.load(checkpoint, load_cfg={"actor": True}, strict=True, map_location=device)
    actor = runner.alg.actor
    return lambda obs: actor(obs, stochastic_output=True)


def main(argv: list[str] | None = None) -> dict:
    from hexwarp.envs.config import parse_override_pairs
    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.tasks import resolve_task

    p = argparse.ArgumentParser(prog="python -m hexwarp.contact_report", description=__doc__.splitlines()[0])
    p.add_argument("--task", default="hexapod_rough_foot_rl")
    p.add_argument("--ground", choices=GROUNDS, default="flat_hfield")
    p.add_argument("--actions", choices=ACTIONS, default="uniform")
    p.add_argument("--checkpoint", default=None, help="a checkpoint file (full or slim), for --actions policy")
    p.add_argument("--num_envs", type=int, default=32)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--level", type=int, default=None, help="start every robot on this terrain level (a map ground)")
    p.add_argument("--seed", type=int, default=3, help="env seed (spawn points, commands)")
    p.add_argument("--action_seed", type=int, default=0)
    p.add_argument("--device", default="cpu")
    p.add_argument("--env", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", default=None, help="also write the JSON here")
    args = p.parse_args(argv)
    if args.num_envs < 1 or args.steps < 1:
        p.error(f"--num_envs and --steps must be >= 1, got {args.num_envs} and {args.steps}")
    try:
        task = resolve_task(args.task, num_envs=args.num_envs, seed=args.seed,
                            env_overrides=parse_override_pairs(args.env))
        env_cfg = ground_variant(task.env, args.ground)
    except (KeyError, ValueError) as e:
        p.error(str(e.args[0]) if e.args else str(e))
    env = HexapodEnv(env_cfg, device=args.device)
    if args.level is not None:
        try:
            env.reset(levels=torch.tensor(args.level))
        except ValueError as e:
            p.error(f"--level {args.level}: {e}")
    act = make_actor(args.actions, env, args.checkpoint, args.device, args.action_seed, task.train.rsl_rl_dict())
    result = {"task": task.name, "ground": args.ground, "actions": args.actions, "checkpoint": args.checkpoint,
              "num_envs": args.num_envs, "steps": args.steps, "level": args.level, "dt": env_cfg.sim.dt,
              "contact": dataclasses.asdict(env_cfg.sim.contact), **contact_statistics(env, act, args.steps)}
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return result


if __name__ == "__main__":
    main()
