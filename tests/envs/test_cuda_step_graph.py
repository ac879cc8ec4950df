"""CUDA only: the whole env.step captured as one CUDA graph behaves like the eager step.

On a GPU, MuJoCo-Warp and the contact sensor sum with atomics (its deterministic modes do not
compile with Warp 1.19), so two eager runs already drift apart, and contacts on a heightfield
amplify that. So continuous outputs of graph vs eager are held to a small tolerance or, where two
eager runs drift too, to a few times that eager-vs-eager drift. Everything that depends only on
the step count and the random generators (dones at time-out, resampled commands, episode lengths)
must match exactly: that shows the graph redraws random numbers on every replay, in the eager
order, and resets inside the graph. (On the CPU, `test_graph_equivalence.py` checks bit for bit
that the inline launches the capture records equal the Warp-graph path.)
"""

from __future__ import annotations

import pytest
import torch

from hexwarp.envs.hexapod_env import HexapodEnv
from hexwarp.tasks import resolve_task

from .test_graph_equivalence import SMALL_TERRAIN

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="the whole-step graph is CUDA only")

NUM_STEPS = 30
SEED = 11
CASES = {
    "flat": ("hexapod_flat", 64, {"sim.episode_length_s": 0.05}),
    "rough": ("hexapod_rough", 32, {"sim.episode_length_s": 0.05, **SMALL_TERRAIN}),
    "foot_rl": ("hexapod_flat_foot_rl", 16, {"sim.episode_length_s": 0.05}),
}


def _env(case: str, capture: bool) -> HexapodEnv:
    name, n, overrides = CASES[case]
    task = resolve_task(name, num_envs=n, seed=SEED, env_overrides={**overrides, "sim.capture_env_step": capture})
    return HexapodEnv(task.env, device="cuda:0")


def _mean_abs(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a.double() - b.double()).abs().mean())


@pytest.mark.parametrize("case", sorted(CASES))
def test_captured_step_matches_eager(case: str) -> None:
    graphed, eager, eager_again = _env(case, True), _env(case, False), _env(case, False)
    assert graphed._capture_step and not eager._capture_step
    gen = torch.Generator(device="cuda:0").manual_seed(SEED)
    actions = torch.rand(NUM_STEPS, graphed.num_envs, graphed.num_actions, generator=gen, device="cuda:0") * 2.2 - 1.1
    resets, eager_drift, worst = 0, 0.0, []
    for t in range(NUM_STEPS):
        obs_g, rew_g, done_g, ext_g = graphed.step(actions[t])
        obs_e, rew_e, done_e, ext_e = eager.step(actions[t])
        obs_a, _, _, _ = eager_again.step(actions[t])
        assert torch.equal(done_g, done_e), f"dones differ at step {t}"
        assert torch.equal(ext_g["time_outs"], ext_e["time_outs"]), f"time_outs differ at step {t}"
        assert torch.equal(graphed.commands, eager.commands), f"resampled commands differ at step {t}"
        assert torch.equal(graphed.episode_length_buf, eager.episode_length_buf), f"episode lengths differ at {t}"
        assert set(ext_g["log"]) == set(ext_e["log"])
        eager_drift = max(eager_drift, _mean_abs(obs_a["policy"], obs_e["policy"]))
        allowed = 1e-4 + 4.0 * eager_drift
        drift = _mean_abs(obs_g["policy"], obs_e["policy"])
        worst.append((t, drift, eager_drift))
        assert drift <= allowed, f"obs drift {drift:.2e} at step {t}, eager-vs-eager drift so far {eager_drift:.2e}"
        assert _mean_abs(rew_g, rew_e) <= 1e-4 + 4.0 * eager_drift + 1e-3 * float(rew_e.abs().mean())
        resets += int(done_g.sum())
    print(f"{case}: (step, graph-vs-eager, eager-vs-eager) mean |obs diff|, last 3: {worst[-3:]}")
    assert graphed.step_is_captured, "the captured env never recorded its graph"
    assert resets >= 2 * graphed.num_envs, "resets must happen inside the compared steps"
    assert torch.isfinite(graphed.v.joint_q).all()


def test_returned_tensors_survive_the_next_step() -> None:
    """rsl_rl keeps the previous obs and each step's log; a replay must not overwrite them."""
    env = _env("flat", True)
    actions = torch.zeros(env.num_envs, env.num_actions, device="cuda:0")
    for _ in range(3):  # eager, capture + replay, replay
        obs, reward, _, extras = env.step(actions)
    kept = (obs["policy"].clone(), reward.clone(), {k: v.clone() for k, v in extras["log"].items()})
    env.step(actions + 0.5)
    assert torch.equal(obs["policy"], kept[0]) and torch.equal(reward, kept[1])
    assert all(torch.equal(extras["log"][k], v) for k, v in kept[2].items())


def test_replayed_step_has_no_host_sync() -> None:
    env = _env("rough", True)
    actions = torch.zeros(env.num_envs, env.num_actions, device="cuda:0")
    env.step(actions)
    env.step(actions)  # captures
    torch.cuda.synchronize()
    torch.cuda.set_sync_debug_mode("error")
    try:
        for _ in range(5):
            env.step(actions)
    finally:
        torch.cuda.set_sync_debug_mode(0)
