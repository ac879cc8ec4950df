"""The energy audit tells a contact throw from a fall: sunk feet pushed out by the contacts gain energy the
joints did not supply (a throw the speed guard misses), a robot sliding and tumbling down a steep slope is
fast but gains none. Also: sim.gravity reaches the physics."""

from __future__ import annotations

import math

import pytest
import torch

from hexwarp.envs.energy import THROWN_ENERGY_J_PER_KG, EnergyAudit
from hexwarp.tasks import make_env
from hexwarp.tools.rollout import Observer, Step, rollout

torch.set_num_threads(1)


class GainRecorder(Observer):
    def start(self, env) -> None:
        self.audit = EnergyAudit(env)
        self.gains: list[torch.Tensor] = []
        self.speeds: list[torch.Tensor] = []

    def observe(self, step: Step) -> None:
        self.gains.append(self.audit.update(step.dones).clone())
        self.speeds.append(torch.linalg.vector_norm(step.signals.base_lin_vel_world, dim=1))


def walk(steps: int, **env_overrides) -> tuple[torch.Tensor, torch.Tensor]:
    """(gains, speeds), each (steps, 2), of two robots with zero actions (the nominal stance)."""
    env = make_env("hexapod_flat_foot_rl", num_envs=2, env_overrides={"max_base_speed": 0.0, **env_overrides})
    recorder = GainRecorder()
    rollout(env, None, steps, [recorder])
    return torch.stack(recorder.gains), torch.stack(recorder.speeds)


def test_standing_still_gains_nothing_and_the_mass_is_the_robots() -> None:
    env = make_env("hexapod_flat_foot_rl", num_envs=2)
    torch.testing.assert_close(env.robot_mass(), torch.full((2,), 11.52), atol=1e-3, rtol=0)
    gains, speeds = walk(30)
    assert gains.max() < 0.05 and speeds.max() < 0.5  # settling from the spawn loses a little, gains none


@pytest.mark.parametrize("backend", ["mujoco_warp", "mujoco_c"])
def test_feet_sunk_into_the_ground_are_pushed_out_with_energy_the_joints_did_not_give(backend: str) -> None:
    """A spawn 10 cm too low: the contacts push the feet out and the robot gains ~12.6 J/kg in a few steps,
    while its base never gets near the 5 m/s that a speed threshold would call a throw. Either engine."""
    gains, speeds = walk(40, **{"robot.spawn_clearance": -0.1, "sim.backend": backend})
    assert gains.max() > 3 * THROWN_ENERGY_J_PER_KG
    assert speeds.max() < 5.0


def test_sliding_down_a_steep_slope_is_fast_but_gains_no_energy() -> None:
    """Gravity tilted 60 deg (tan 60 > friction 1): the robot slides and tumbles to > 5 m/s, which is
    potential energy turned kinetic, not a throw."""
    tilt = math.radians(60.0)
    gravity = [-9.81 * math.sin(tilt), 0.0, -9.81 * math.cos(tilt)]
    gains, speeds = walk(400, **{"sim.gravity": gravity})
    assert speeds.max() > 5.0
    assert gains.max() < 0.2 * THROWN_ENERGY_J_PER_KG
