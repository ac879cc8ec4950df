"""The third packaged robot (robots/servo_hexapod.*), made as users bring theirs: it builds from its description
with no edit of its URDF, the robot check stands it, the plain CPG walks it and PPO trains on it.

Its file has diagonal corner legs, its own leg and joint names (lf..rr, j_c1_* / j_thigh_* / j_tibia_*), the left
legs first and the joints grouped by kind, rolled thigh frames (every pitch axis is its local z), the tibia
hanging down at angle 0, sphere feet and an IMU on fixed joints, capsules sized with `length` and 1.5 N m servos;
its description asks for the gains and commands DEFAULT_RULES derive from it. Measured on the CPU (plain CPG,
flat ground, 2 robots, from 1 s to 3 s): 0.365 m/s, base 0.0985 m (nominal h + foot radius 0.0976 m).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch

from hexwarp.robot.spec import load_robot_spec
from hexwarp.tasks import make_env
from hexwarp.tools.robot_report import main

ROOT = Path(__file__).resolve().parents[2]
SERVO_URDF = ROOT / "robots" / "servo_hexapod.urdf"
SERVO_DESCRIPTION = ROOT / "robots" / "servo_hexapod.json"
SMALL_URDF = ROOT / "robots" / "small_hexapod.urdf"
SMALL_DESCRIPTION = ROOT / "robots" / "small_hexapod.json"


def test_servo_robot_files_match_the_generator(generator):
    gen = generator
    d = gen.ServoDimensions()
    assert SERVO_URDF.read_text() == gen.servo_urdf_text(d), "robots/servo_hexapod.urdf is stale"
    assert SERVO_DESCRIPTION.read_text() == gen.servo_description_text(d), "robots/servo_hexapod.json is stale"
    assert load_robot_spec(SERVO_DESCRIPTION).total_mass == pytest.approx(gen.servo_total_mass(d), rel=1e-9)


def test_robot_check_folds_names_the_binding_joint_derives_the_defaults_and_stands(capsys):
    assert main([str(SERVO_DESCRIPTION)]) == 0
    out = capsys.readouterr().out
    assert "folded 7 fixed-joint links into their parents: foot_lf -> tibia_lf" in out and "imu_link -> MP_BODY" in out
    assert "12 capsules sized with 'length'" in out
    assert "RB (rr)    -0.120, -0.060, +0.000   -135.0  0.0520  0.0820  0.1400  +1 -1 -1  +0.000, +0.000, +1.571" in out
    assert re.search(r"the rules' stride sizes x 0\.70\d\d, bound by joint j_thigh_rf \(femur\) at its upper limit "
                     r"\+1\.500 rad", out)
    assert "robot.kp = 6.329 N m/rad (derived: effort 1.5 N m / 0.237 rad)" in out
    assert re.search(r"commands\.lin_vel_x = \(0\.27\d*, 0\.34\d*\) m/s \(derived", out)
    stand = re.search(r"stand \(3 robots, 1 s, MuJoCo C, plain physics\): base at (0\.\d+)-(0\.\d+) m \(nominal "
                      r"(0\.\d+)\).*energy gain <= (\d\.\d+) J/kg: ok", out)
    assert stand, out
    low, high, nominal, gain = map(float, stand.groups())
    assert nominal - 0.01 < low <= high < nominal and gain < 0.01  # sags 6 mm under its soft servos


def test_robot_check_fails_a_robot_whose_capsules_are_a_metre_long(copy_robot, capsys):
    """The small robot with every shank capsule 1 m long: larger than its link, and the stand throws it."""
    path = copy_robot(SMALL_URDF, SMALL_DESCRIPTION, lambda t: t.replace('height="0.098"', 'height="1.0"'))
    assert main([str(path)]) == 2
    out = capsys.readouterr().out
    assert out.count("collision 0 (capsule) reaches 0.603 m from the link's origin, more than 1.5 x the link's "
                     "span of 0.152 m") == 6
    for robot in range(3):
        assert re.search(rf"error: stand, robot {robot} \(dropped from [\d.]+ cm\): thrown: a body reached \d+\.\d+ "
                         r"m/s.*gained \d+\.\d+ J/kg its joints did not put in", out), out


@pytest.fixture(scope="module")
def walked():
    """3 s of the plain CPG on flat ground, 2 robots: forward speed from 1 s on, base heights, falls."""
    torch.set_num_threads(1)
    env = make_env("hexapod_flat_cpg", num_envs=2, env_overrides={"robot.urdf": str(SERVO_DESCRIPTION),
                                                                  "commands.random_heading": False})
    zeros = torch.zeros(2, env.num_actions)
    steps, settle = int(3.0 / env.policy_dt), int(1.0 / env.policy_dt)
    heights, fell, x1 = [], False, None
    for i in range(steps):
        _, _, dones, _ = env.step(zeros)
        fell |= bool(dones.any())
        heights.append(env.v.joint_q[:, 2].clone())
        if i == settle - 1:
            x1 = env.v.joint_q[:, :2].clone()
    speed = (env.v.joint_q[:, 0] - x1[:, 0]) / ((steps - settle) * env.policy_dt)
    return env, speed, torch.stack(heights[settle:]), fell


def test_plain_cpg_walks_the_servo_robot(walked):
    env, speed, heights, fell = walked
    assert not fell and env.counters["thrown_resets"] == 0
    assert env.cfg.robot.kp == pytest.approx(1.5 / 0.237, rel=1e-3)  # the derived gains ran
    # 4 d f = 4 x 0.046 m x 2.0 Hz = 0.37 m/s for a foot that slips nowhere; measured 0.365
    assert (speed > 0.3).all() and (speed < 0.45).all(), f"forward {speed.tolist()} m/s"
    nominal = env.cfg.robot.stance_height + env.sim.spec.foot_radius
    assert (heights.mean(0) - nominal).abs().max() < 0.01 and heights.min() > 0.8 * nominal


def test_ppo_trains_two_iterations_on_the_servo_robot(tmp_path):
    from hexwarp import train
    from hexwarp.rl.runner import checkpoint_meta, read_checkpoint

    torch.set_num_threads(1)
    run = Path(train.main(["--task", "hexapod_flat", "--num_envs", "4", "--device", "cpu", "--max_iterations", "2",
                           "--log_root", str(tmp_path), "--env", f"robot.urdf={SERVO_DESCRIPTION}"]))
    checkpoints = sorted(run.glob("model_*.pt"))
    assert checkpoints, f"no checkpoint in {run}"
    stored = read_checkpoint(str(checkpoints[-1]))
    assert checkpoint_meta(stored)["env_cfg"]["robot"]["urdf"] == str(SERVO_DESCRIPTION)
    assert all(torch.isfinite(v).all() for v in stored["actor_state_dict"].values())
