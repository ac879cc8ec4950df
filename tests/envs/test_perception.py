"""The height-scan observation option: group sizes per target, the paper tasks untouched, a *_scan task
stepping on stairs with the scan matching an independent float64 lookup (CPU; the capture test is CUDA only)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hexwarp.envs.config import SCAN_TARGETS, HeightScanCfg
from hexwarp.envs.hexapod_env import HexapodEnv
from hexwarp.tasks import TASKS, resolve_task
from hexwarp.terrain import generate_terrain

torch.set_num_threads(1)

PROPRIO = 3 + 3 + 18 + 18 + 3 + 8 + 3  # cpg_rl
SCAN = 17 * 11
# one column per block type of the scan tasks' map (random, wave, slope, stairs), two levels
SMALL_SCAN_MAP = {"terrain.num_levels": 2, "terrain.num_cols": 4, "terrain.border_size": 2.0}


def _env(name: str, n: int = 2, device: str = "cpu", **overrides) -> HexapodEnv:
    return HexapodEnv(resolve_task(name, num_envs=n, seed=3, env_overrides=overrides).env, device=device)


def _reference_scan(env: HexapodEnv, tmap, cfg: HeightScanCfg) -> np.ndarray:
    """float64, from the body poses and the map's NumPy lookup: base z - terrain z on the yaw-frame grid."""
    state = env.read_state()  # the free joint's coordinates, which the physics steps from
    pose = torch.cat([state["base_pos"], state["quat"]], dim=1).double().cpu().numpy()  # pos + quat xyzw
    x, y, z, w = pose[:, 3:7].T
    yaw = np.arctan2(2 * (x * y + w * z), 1 - 2 * (y * y + z * z))
    px = (np.arange(cfg.num_points[0]) - 0.5 * (cfg.num_points[0] - 1)) * cfg.spacing
    py = (np.arange(cfg.num_points[1]) - 0.5 * (cfg.num_points[1] - 1)) * cfg.spacing
    gx, gy = (a.ravel() for a in np.meshgrid(px, py, indexing="ij"))
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    wx = pose[:, :1] + c * gx - s * gy
    wy = pose[:, 1:2] + s * gx + c * gy
    ground = tmap.height_at(wx, wy) if tmap is not None else np.zeros_like(wx)
    return np.clip(pose[:, 2:3] - ground, *cfg.clip)


def test_config_validation() -> None:
    with pytest.raises(ValueError, match=r"height_scan.target = 'policy': must be one of"):
        HeightScanCfg(target="policy")
    with pytest.raises(ValueError, match=r"height_scan.clip = \(1.0, -1.0\): must be a \(low, high\) pair with low < high"):
        HeightScanCfg(clip=(1.0, -1.0))
    with pytest.raises(ValueError, match=r"height_scan.num_points\[0\] = 0: must be an int in \[1, 101\]"):
        HeightScanCfg(num_points=(0, 11))
    assert HeightScanCfg(target="both", num_points=(3, 5)).num_scan == 15 and HeightScanCfg().num_scan == 0


@pytest.mark.parametrize("target", SCAN_TARGETS)
def test_observation_sizes_per_target(target: str) -> None:
    env = _env("hexapod_flat", **{"height_scan.target": target})
    for step in range(2):  # the reset's observation, then a step's
        obs = env.get_observations() if step == 0 else env.step(torch.zeros(2, env.num_actions))[0]
        policy_dim = PROPRIO + (SCAN if target in ("actor", "both") else 0)
        critic_dim = PROPRIO + (SCAN if target in ("critic", "both") else 0)
        assert obs["policy"].shape == (2, policy_dim) and obs["critic"].shape == (2, critic_dim)
        assert (env.perception.policy_dim, env.perception.critic_dim) == (policy_dim, critic_dim)
        torch.testing.assert_close(obs["policy"][:, :PROPRIO], obs["critic"][:, :PROPRIO], rtol=0, atol=0)
        if target != "none":  # flat ground: every point reads the base height
            scan = (obs["policy"] if target in ("actor", "both") else obs["critic"])[:, PROPRIO:]
            np.testing.assert_allclose(scan.double().numpy(), _reference_scan(env, None, env.cfg.height_scan),
                                       atol=1e-6, rtol=0)
            assert float(scan.std(dim=1).max()) == 0.0 and 0.1 < float(scan.min()) < 0.3


def test_paper_tasks_keep_their_observation_and_map() -> None:
    """Every task but the *_scan ones is blind and on the paper's map; the scan leaves the rest alone."""
    for name, task in TASKS.items():
        if name.endswith("_scan"):
            assert task.env.height_scan.target == "both" and "stairs" in dict(task.env.terrain.type_proportions)
            continue
        assert task.env.height_scan == HeightScanCfg(), name
        if task.env.terrain is not None:
            assert "stairs" not in dict(task.env.terrain.type_proportions), name
    # the same robot with and without a critic scan: the proprioceptive observation stays bit-identical
    blind, seeing = _env("hexapod_flat"), _env("hexapod_flat", **{"height_scan.target": "critic"})
    assert blind.get_observations()["policy"] is blind.get_observations()["critic"]  # one tensor, as before
    actions = torch.linspace(-1.0, 1.0, 2 * blind.num_actions).view(2, -1)
    for _ in range(3):
        a, b = blind.step(actions)[0], seeing.step(actions)[0]
        assert torch.equal(a["policy"], b["policy"]) and torch.equal(a["critic"], b["critic"][:, :PROPRIO])


def test_scan_task_steps_on_stairs() -> None:
    env = _env("hexapod_rough_scan", **SMALL_SCAN_MAP, **{"terrain.stairs_platform_size": 0.4})
    tmap = generate_terrain(env.cfg.terrain)
    stairs = tmap.col_types.index("stairs")
    obs = env.reset(levels=torch.tensor([1, 1]), cols=torch.tensor([stairs, stairs]))
    for _ in range(2):
        obs, rew, dones, _ = env.step(torch.zeros(2, env.num_actions))
    assert obs["policy"].shape == (2, PROPRIO + SCAN) and obs["critic"].shape == (2, PROPRIO + SCAN)
    assert torch.isfinite(obs["policy"]).all() and torch.isfinite(rew).all() and not dones.any()
    scan = obs["policy"][:, PROPRIO:].double().numpy()
    np.testing.assert_allclose(scan, _reference_scan(env, tmap, env.cfg.height_scan), atol=2e-5, rtol=0)
    # with a 0.8 m top platform the 1.6 m x 1.0 m grid spans at least one 0.1 m step wherever it spawns
    step = abs(float(tmap.block_params[1, stairs]))
    assert step == pytest.approx(0.10) and float((scan.max(axis=1) - scan.min(axis=1)).min()) > 0.5 * step


@pytest.mark.skipif(not torch.cuda.is_available(), reason="the whole-step CUDA graph needs CUDA")
def test_scan_task_step_captures_in_cuda_graph() -> None:
    env = _env("hexapod_rough_scan", n=16, device="cuda:0", **SMALL_SCAN_MAP,
               **{"sim.capture_env_step": True, "sim.episode_length_s": 0.05})
    tmap = generate_terrain(env.cfg.terrain)
    actions = torch.zeros(16, env.num_actions, device="cuda:0")
    for _ in range(14):  # eager warm-up, capture, replays through the episode's time-outs and resets
        obs = env.step(actions)[0]
    assert env.step_is_captured
    scan = obs["policy"][:, PROPRIO:].double().cpu().numpy()
    np.testing.assert_allclose(scan, _reference_scan(env, tmap, env.cfg.height_scan), atol=2e-5, rtol=0)


def test_controller_export_refuses_a_policy_that_sees_the_scan() -> None:
    from hexwarp.tools.export import build_controller

    with pytest.raises(ValueError, match=r"height_scan.target = 'both': the controller export has no height-scan input"):
        build_controller(TASKS["hexapod_rough_scan"].env)


def test_scan_noise_is_uniform_per_point_and_leaves_proprioception_alone() -> None:
    clean = _env("hexapod_flat", n=8, **{"height_scan.target": "both"})
    noisy = _env("hexapod_flat", n=8, **{"height_scan.target": "both", "height_scan.noise": 0.05})
    actions = torch.zeros(8, clean.num_actions)
    deltas = []
    for _ in range(3):
        a, b = clean.step(actions)[0], noisy.step(actions)[0]
        assert torch.equal(a["policy"][:, :PROPRIO], b["policy"][:, :PROPRIO])  # same robots, same draws
        assert torch.equal(b["policy"], b["critic"])  # actor and critic see the same noisy scan
        deltas.append((b["policy"][:, PROPRIO:] - a["policy"][:, PROPRIO:]).flatten())
    delta = torch.cat(deltas)
    assert float(delta.abs().max()) <= 0.05 + 1e-6 and float(delta.abs().max()) > 0.045
    assert abs(float(delta.mean())) < 0.005 and float(delta.std()) == pytest.approx(0.05 / 3 ** 0.5, rel=0.1)
    assert len(torch.unique(delta)) > 0.99 * delta.numel()  # a fresh draw per point and step
