"""The gait evaluation's recording: roll/pitch, foot heights from the env, a plain-CPG rollout and its metrics."""

from __future__ import annotations

import math

import numpy as np
import torch

from hexwarp.experiments.gait_eval import GaitRollout, foot_heights, gait_metrics, roll_pitch, rollout_gait

torch.set_num_threads(1)


def test_roll_pitch_of_known_rotations() -> None:
    half = 0.5 * 0.3
    quat = torch.tensor([[math.sin(half), 0.0, 0.0, math.cos(half)], [0.0, math.sin(half), 0.0, math.cos(half)]])
    roll, pitch = roll_pitch(quat)
    torch.testing.assert_close(roll, torch.tensor([0.3, 0.0]))
    torch.testing.assert_close(pitch, torch.tensor([0.0, 0.3]))


def test_foot_heights_at_the_nominal_stance() -> None:
    """Right after a reset the feet hang spawn_clearance above flat ground (tibia frame + (Lt, 0, 0))."""
    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.tasks import resolve_task

    task = resolve_task("hexapod_flat_cpg", num_envs=2)
    env = HexapodEnv(task.env)
    torch.testing.assert_close(foot_heights(env), torch.full((2, 6), task.env.robot.spawn_clearance),
                               atol=2e-3, rtol=0.0)


def test_gait_metrics_leave_out_the_robots_that_fell() -> None:
    """Two robots, one fell: the averages are the standing one's; all fallen gives nan metrics and 0 robots."""
    t = 40
    contact = np.zeros((t, 2, 6), dtype=bool)
    contact[::2, :, :3] = True  # half of the time on three legs
    contact[1::2, :, 3:] = True
    contact[:, 1] = True  # the fallen robot: every foot down all the time
    zeros = np.zeros((t, 2))
    rollout = GaitRollout("m", 0.005, contact, np.zeros((t, 2, 6)), zeros, zeros, zeros, np.full((t, 2), 0.5),
                          np.array([False, True]), 2.7, zeros, np.zeros((t, 2, 3)), np.zeros((t, 2, 2)))
    metrics = gait_metrics(rollout)
    assert metrics["robots"] == 1 and metrics["fallen"] == 1
    np.testing.assert_allclose(metrics["duty_factor"], 0.5)  # not the fallen robot's 1.0
    assert metrics["base_speed"] == 0.5
    none = gait_metrics(GaitRollout(**{**rollout.__dict__, "fell": np.array([True, True])}))
    assert none["robots"] == 0 and none["fallen"] == 2 and np.isnan(none["duty_factor"]).all()


def test_gait_eval_plain_cpg_on_flat_ground() -> None:
    rollout = rollout_gait("hexapod_flat_cpg", "cpg", num_envs=2, seconds=1.0, warmup_s=0.0)
    assert rollout.contact.shape == (200, 2, 6) and not rollout.fell.any()
    assert -0.05 < rollout.foot_height.min() and rollout.foot_height.max() < 0.3
    metrics = gait_metrics(rollout)
    assert np.all((metrics["duty_factor"] > 0.0) & (metrics["duty_factor"] < 1.0))
    assert metrics["robots"] == 2 and metrics["fallen"] == 0
    assert 0.0 <= metrics["roll_rms"] < 0.2 and 0.0 <= metrics["pitch_rms"] < 0.2
    assert np.nanmax(metrics["foot_clearance"]) > 0.0
    assert metrics["cost_of_transport"] > 0.0  # the joints do work
    # the plain CPG walks straight ahead at about the commanded 0.8-1.0 m/s, turning little
    assert rollout.command.shape == (200, 2, 3) and rollout.base_xy.shape == (200, 2, 2)
    assert 0.5 < metrics["path_progress"] < 1.5 and 0.0 <= metrics["yaw_rate_error"] < 0.5
    assert 0.5 < metrics["base_speed"] < 1.5


def test_gait_recorder_skips_the_warmup_but_flags_its_ended_episodes() -> None:
    """Warm-up steps are not recorded; a robot whose episode ends during them is still flagged (its later
    signals belong to a new episode)."""
    import pytest

    from hexwarp.experiments.gait_eval import GaitRecorder
    from hexwarp.tasks import make_env
    from hexwarp.tools.rollout import rollout

    short = {"sim.episode_length_s": 0.01}  # two-step episodes: both robots' first one ends in the warm-up
    env = make_env("hexapod_flat_cpg", device="cpu", num_envs=2, env_overrides=short)
    recorder = GaitRecorder(0.5, warmup=2)
    assert rollout(env, None, 3, [recorder]) == 3  # episodes end after steps 2 and 4: only the first is run
    recorded = recorder.result("cpg")
    assert recorded.contact.shape == (1, 2, 6) and recorded.command.shape == (1, 2, 3)
    assert recorded.fell.all()
    with pytest.raises(RuntimeError, match="no step after its warm-up"):
        empty = GaitRecorder(0.5, warmup=3)
        rollout(env, None, 3, [empty])
        empty.result("cpg")
