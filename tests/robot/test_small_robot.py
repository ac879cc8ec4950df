"""The second packaged robot (robots/small_hexapod.*): every task builds it, it stands, and the plain CPG walks it.

It is a different robot from the packaged one in every way the loader has to cope with (size, mass, joint
names, leg names, axis signs, the shank's zero pose, capsule feet), and its stance and stride sizes come from
the rules in hexwarp.robot, not from hand tuning. Measured on the CPU (2 robots, plain CPG, flat ground, from
1 s to 3 s): 0.47 m/s forward (0.51 of the commanded 0.88 / 0.96 m/s, which the plain CPG does not track),
base height 0.110 m; the packaged robot walks 1.03 m/s in the same run.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
from experiments.tiny_maps import TINY_TERRAIN

from hexwarp.envs.config import with_overrides
from hexwarp.envs.gait_sizes import check_stride, resolve_gait
from hexwarp.robot.spec import load_robot_spec
from hexwarp.tasks import TASKS, make_env

ROOT = Path(__file__).resolve().parents[2]
SMALL_URDF = "robots/small_hexapod.urdf"
SMALL_DESCRIPTION = "robots/small_hexapod.json"


@pytest.fixture(scope="module")
def spec():
    return load_robot_spec(ROOT / SMALL_URDF)


@pytest.mark.parametrize("task", sorted(TASKS))
def test_every_task_config_takes_the_small_robots_own_sizes(task, spec):
    cfg = with_overrides(TASKS[task].env, {"robot.urdf": str(ROOT / SMALL_URDF)})
    resolved = resolve_gait(cfg, spec)
    assert resolved.robot.stance_radius == spec.gait.stance_radius
    assert resolved.action.d_step_range == spec.gait.d_step_range
    assert resolved.action.fixed_d_step == spec.gait.fixed_d_step
    check_stride(spec, resolved)  # the nominal stance and the whole action range fit
    # the packaged robot's sizes would not (the check this robot needs them out of)
    with pytest.raises(ValueError, match="out of the robot's reach or joint limits"):
        check_stride(spec, cfg)


@pytest.mark.parametrize("task,path", [
    ("hexapod_flat", SMALL_URDF), ("hexapod_flat_reward2", SMALL_DESCRIPTION),
    ("hexapod_flat_foot_rl", SMALL_URDF), ("hexapod_flat_foot_rl_reward2", SMALL_DESCRIPTION),
    ("hexapod_flat_cpg", SMALL_DESCRIPTION), ("hexapod_rough", SMALL_URDF)])
def test_tasks_build_and_step_the_small_robot(task, path, spec):
    """robot.urdf names the URDF (its description is found beside it) or the description itself."""
    torch.set_num_threads(1)
    env = make_env(task, num_envs=2, env_overrides={"robot.urdf": path, **(TINY_TERRAIN if "rough" in task else {})})
    assert env.sim.spec.joint_names == spec.joint_names
    assert env.cfg.robot.stance_height == spec.gait.stance_height  # the env runs on the resolved config
    obs = None
    for _ in range(3):
        obs, rew, dones, _ = env.step(torch.zeros(2, env.num_actions))
    assert torch.isfinite(obs["policy"]).all() and torch.isfinite(rew).all() and not dones.any()


def test_small_robot_stands_on_its_nominal_stance():
    """foot_rl with zero actions = PD to the nominal stance: the base settles near h + foot radius, level."""
    torch.set_num_threads(1)
    env = make_env("hexapod_flat_foot_rl", num_envs=2, env_overrides={"robot.urdf": SMALL_URDF,
                                                                      "commands.random_heading": False})
    zeros = torch.zeros(2, env.num_actions)
    for _ in range(int(1.5 / env.policy_dt)):
        _, _, dones, _ = env.step(zeros)
        assert not dones.any()
    nominal = env.cfg.robot.stance_height + env.sim.spec.foot_radius
    h = env.v.joint_q[:, 2]
    assert (h > nominal - 0.015).all() and (h < nominal + 0.01).all(), f"base height {h} (nominal {nominal:.4f})"
    assert (env.read_state()["gravity"][:, 2] < -0.999).all(), "body tilted"
    # the feet stand on the ground: their centres (the shank's foot point, along its -z) one radius above it
    clearance = env.signals().foot_pos[..., 2] - env.sim.spec.foot_radius
    assert (clearance.abs() < 0.003).all(), f"foot centre height - radius: {clearance}"


def test_plain_cpg_walks_the_small_robot_forward():
    """3 s of the plain CPG on flat ground: no fall, the base at its stance height, forward at a good part of
    the commanded speed (measured 0.51 of it; the fixed stride gives ~0.5 m/s, the command is 0.8-1.0 m/s)."""
    torch.set_num_threads(1)
    env = make_env("hexapod_flat_cpg", num_envs=2, env_overrides={"robot.urdf": SMALL_URDF,
                                                                  "commands.random_heading": False})
    zeros = torch.zeros(2, env.num_actions)
    steps, settle = int(3.0 / env.policy_dt), int(1.0 / env.policy_dt)
    heights = []
    x1 = None
    for i in range(steps):
        _, _, dones, _ = env.step(zeros)
        assert not dones.any(), "a robot fell or timed out"
        heights.append(env.v.joint_q[:, 2].clone())
        if i == settle - 1:
            x1 = env.v.joint_q[:, :2].clone()
    speed = (env.v.joint_q[:, 0] - x1[:, 0]) / ((steps - settle) * env.policy_dt)
    drift = (env.v.joint_q[:, 1] - x1[:, 1]).abs()
    commanded = env.commands[:, 0]
    assert (speed > 0.4 * commanded).all(), f"forward {speed.tolist()} m/s for commands {commanded.tolist()}"
    assert (drift < 0.25 * (speed * 2.0)).all(), f"sideways drift {drift.tolist()} m"
    h = torch.stack(heights[settle:])
    nominal = env.cfg.robot.stance_height + env.sim.spec.foot_radius
    assert (h.mean(0) > nominal - 0.02).all() and (h.min(0).values > 0.5 * nominal).all(), f"base height {h.mean(0)}"
    # the stride is the rules' (0.30 L, fitted to the joint limits), not the packaged robot's 0.14 m
    assert env.cfg.action.fixed_d_step < 0.08 and not math.isclose(env.cfg.action.fixed_d_step, 0.14)
