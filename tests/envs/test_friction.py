"""Friction, as a standing robot feels it: below the friction angle (friction 1: 45 deg) it holds on a slope up
to MuJoCo's slow creep of soft contacts; above it, it slides. Slopes are made by tilting sim.gravity."""

from __future__ import annotations

import math

import pytest
import torch

from hexwarp.tasks import make_env

torch.set_num_threads(1)


def slide_speed(tilt_deg: float, seconds: float = 2.0) -> float:
    """Mean downhill speed (m/s) of a robot standing in its nominal stance, after 0.5 s to settle."""
    tilt = math.radians(tilt_deg)
    env = make_env("hexapod_flat_foot_rl", num_envs=1, env_overrides={
        "sim.gravity": [-9.81 * math.sin(tilt), 0.0, -9.81 * math.cos(tilt)], "max_base_speed": 0.0,
        "commands.random_heading": False})
    zeros = torch.zeros(1, env.num_actions)
    settle, steps = round(0.5 / env.policy_dt), round(seconds / env.policy_dt)
    for _ in range(settle):
        env.step(zeros)
    x0 = float(env.read_state()["base_pos"][0, 0])
    for _ in range(steps):
        _, _, dones, _ = env.step(zeros)
        assert not bool(dones.any()), "the robot fell over instead of standing or sliding"
    return (x0 - float(env.read_state()["base_pos"][0, 0])) / seconds


@pytest.mark.parametrize("tilt_deg", [30.0, 37.5])
def test_a_standing_robot_holds_below_the_friction_angle(tilt_deg: float) -> None:
    """MuJoCo's soft friction lets a loaded foot creep: 12 mm/s at 30 deg, 23 mm/s at 37.5 deg (measured)."""
    assert abs(slide_speed(tilt_deg)) < 0.04


def test_a_standing_robot_slides_above_it() -> None:
    """At 55 deg the slope pulls harder than friction 1 can hold: g (sin - cos) = 2.4 m/s^2 downhill."""
    assert slide_speed(55.0, seconds=1.0) > 0.5
