"""env.signals(): the typed per-robot signals agree with the state, the body poses and the terrain."""

from __future__ import annotations

import math

import pytest
import torch

from hexwarp.envs.hexapod_env import FOOT_BODIES, HexapodEnv
from hexwarp.envs.signals import Signals
from hexwarp.kernels.signals import attitude
from hexwarp.tasks import resolve_task

torch.set_num_threads(1)


def _rotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Reference quaternion rotation (xyzw), written out independently of the kernel."""
    qv, w = q[..., :3], q[..., 3:4]
    t = 2.0 * torch.cross(qv, v, dim=-1)
    return v + w * t + torch.cross(qv, t, dim=-1)


def _walked_env(task: str, device: str = "cpu", steps: int = 6) -> HexapodEnv:
    env = HexapodEnv(resolve_task(task, num_envs=3, seed=5).env, device=device)
    g = torch.Generator(device=device).manual_seed(1)
    for _ in range(steps):
        env.step(torch.rand(3, env.num_actions, generator=g, device=device) * 2 - 1)
    return env


def test_attitude_of_known_rotations() -> None:
    h = 0.5 * 0.3
    quat = torch.tensor([[math.sin(h), 0.0, 0.0, math.cos(h)], [0.0, math.sin(h), 0.0, math.cos(h)],
                         [0.0, 0.0, math.sin(h), math.cos(h)]])
    torch.testing.assert_close(attitude(quat), 0.3 * torch.eye(3))
    assert attitude(torch.zeros(0, 4)).shape == (0, 3)


@pytest.mark.parametrize("task", ["hexapod_flat_cpg", "hexapod_rough_cpg"])
def test_signals_match_the_state_and_the_body_poses(task: str) -> None:
    env = _walked_env(task)
    s = env.signals()
    assert isinstance(s, Signals)
    state = env.read_state()
    for name, key in (("base_pos", "base_pos"), ("base_quat", "quat"), ("base_lin_vel", "lin_vel"),
                      ("base_ang_vel", "ang_vel"), ("base_lin_vel_world", "base_vel_world"), ("gravity", "gravity"),
                      ("joint_pos", "joint_pos"), ("joint_vel", "joint_vel"), ("torque", "torque")):
        torch.testing.assert_close(getattr(s, name), state[key], msg=name)
    torch.testing.assert_close(s.base_ang_vel_world, env.v.joint_qd[:, 3:6])
    angles = attitude(s.base_quat)
    torch.testing.assert_close(torch.stack([s.roll, s.pitch, s.yaw], dim=1), angles)
    assert s.roll.abs().max() > 0.0, "the robots should have rocked after random actions"
    # feet: the tibia link's pose applied to the robot's foot point, measured from the terrain below
    tibia = env.body_poses()[:, FOOT_BODIES]
    point = torch.as_tensor(env.sim.spec.foot_point, dtype=torch.float32).expand(3, 6, 3)
    feet = tibia[..., :3] + _rotate(tibia[..., 3:], point)
    torch.testing.assert_close(s.foot_pos, feet, atol=2e-5, rtol=0.0)
    ground = torch.zeros(3, 6) if env.sampler is None else env.sampler.sample(feet[..., :2].reshape(-1, 2)).view(3, 6)
    if env.sampler is not None:
        assert ground.abs().max() > 1e-3, "rough ground should not be flat under the feet"
    torch.testing.assert_close(s.foot_height, feet[..., 2] - ground - env.sim.spec.foot_radius, atol=2e-5, rtol=0.0)
    torch.testing.assert_close(s.foot_force, state["contact_norm"][:, FOOT_BODIES])
    assert s.foot_contact.dtype == torch.bool
    assert torch.equal(s.foot_contact, s.foot_force > env.cfg.rewards.contact_threshold)
    assert torch.equal(s.cpg_x, env.v.cpg_x) and s.foot_pos.shape == (3, 6, 3)


def test_signals_follow_the_next_step() -> None:
    """The signals are live buffers: a later call shows the later state."""
    env = _walked_env("hexapod_flat_cpg", steps=2)
    before = env.signals().foot_pos.clone()
    env.step(torch.zeros(3, env.num_actions))
    after = env.signals()
    assert not torch.equal(before, after.foot_pos)
    torch.testing.assert_close(after.base_pos, env.v.joint_q[:, :3])


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_signals_inside_a_cuda_graph_capture() -> None:
    """Replaying a captured env.signals() gives what an eager call gives after the next step (no host sync)."""
    env = _walked_env("hexapod_rough_cpg", device="cuda")
    env.signals()  # buffers and kernels made before the capture
    import warp as wp

    graph, stream = torch.cuda.CUDAGraph(), torch.cuda.current_stream()
    warp_stream = wp.get_stream(env.sim.device)
    with torch.cuda.graph(graph, stream=stream):  # torch owns the capture and Warp joins it, as env.step's
        wp.capture_begin(stream=warp_stream, external=True, force_module_load=False)
        try:
            foot_height = env.signals().foot_height * 1.0
        finally:
            wp.capture_end(stream=warp_stream)
    env.step(torch.zeros(3, env.num_actions, device="cuda"))
    graph.replay()
    torch.cuda.synchronize()
    replayed = foot_height.clone()
    eager = env.signals().foot_height.clone()
    torch.testing.assert_close(replayed, eager)
