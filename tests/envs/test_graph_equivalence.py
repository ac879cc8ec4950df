"""The recorded-graph step must be the eager step, bit for bit.

The graph is only a faster way to issue the same launches on the same buffers, so anything but
exact equality means a launch was dropped, doubled, reordered or bound to a stale array (e.g. a
buffer reallocated after capture). Runs on the CPU, where Warp replays graphs too (APIC);
episodes are kept short so resets (FK, solver reset, CPG reset) happen inside the compared steps.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
import warp as wp

from hexwarp.envs.hexapod_env import HexapodEnv
from hexwarp.envs.sim import HexapodSim
from hexwarp.tasks import resolve_task

NUM_STEPS = 20
SEED = 7
# small map: heightfield contacts are exercised without building the 10 x 20 block curriculum map
SMALL_TERRAIN = {"terrain.num_levels": 2, "terrain.num_cols": 2, "terrain.border_size": 1.0}
CASES = {
    # flat: 4 worlds; episodes of 10 policy steps, so every world times out and resets twice
    "flat": ("hexapod_flat", 4, {"sim.episode_length_s": 0.05}),
    # heightfield terrain with the curriculum's spawn heights
    "rough": ("hexapod_rough", 2, {"sim.episode_length_s": 0.05, **SMALL_TERRAIN}),
}


def _env(case: str, use_graph: bool) -> HexapodEnv:
    name, num_envs, overrides = CASES[case]
    task = resolve_task(name, num_envs=num_envs, seed=SEED, env_overrides={**overrides, "sim.use_cuda_graph": use_graph})
    return HexapodEnv(task.env, device="cpu")


def _assert_same(a: torch.Tensor, b: torch.Tensor, what: str, step: int) -> None:
    assert a.shape == b.shape and a.dtype == b.dtype, f"{what} differ in shape/dtype at step {step}"
    assert torch.equal(a, b), f"{what} differ at step {step}: max |diff| {(a.double() - b.double()).abs().max():.3e}"


@pytest.mark.parametrize("case", sorted(CASES))
def test_graph_env_step_equals_eager(case: str) -> None:
    torch.set_num_threads(1)
    graph_env, eager_env = _env(case, True), _env(case, False)
    assert graph_env.sim.cfg.sim.use_cuda_graph and not eager_env.sim.cfg.sim.use_cuda_graph
    _assert_same(graph_env.get_observations()["policy"], eager_env.get_observations()["policy"], "initial obs", 0)
    generator = torch.Generator().manual_seed(SEED)
    # beyond ±1 on purpose: the clipping path is part of the step
    actions = torch.rand(NUM_STEPS, graph_env.num_envs, graph_env.num_actions, generator=generator) * 2.4 - 1.2
    start_q = graph_env.v.joint_q.clone()
    resets = 0
    for t in range(NUM_STEPS):
        obs_g, rew_g, done_g, extras_g = graph_env.step(actions[t].clone())
        obs_e, rew_e, done_e, extras_e = eager_env.step(actions[t].clone())
        _assert_same(obs_g["policy"], obs_e["policy"], "observations", t)
        _assert_same(obs_g["critic"], obs_e["critic"], "critic observations", t)
        _assert_same(rew_g, rew_e, "rewards", t)
        _assert_same(done_g, done_e, "dones", t)
        _assert_same(extras_g["time_outs"], extras_e["time_outs"], "time_outs", t)
        _assert_same(graph_env.v.joint_q, eager_env.v.joint_q, "joint_q", t)
        _assert_same(graph_env.v.joint_qd, eager_env.v.joint_qd, "joint_qd", t)
        _assert_same(graph_env.v.contact_force, eager_env.v.contact_force, "contact forces", t)
        resets += int(done_g.sum())
    assert graph_env.sim._graph is not None, "the graph env never recorded its graph"
    assert eager_env.sim._graph is None
    assert resets >= graph_env.num_envs, "no reset happened inside the compared steps"
    assert torch.isfinite(graph_env.v.joint_q).all()
    assert not torch.equal(graph_env.v.joint_q, start_q), "the state did not move"


def _sim(use_graph: bool) -> HexapodSim:
    task = resolve_task("hexapod_flat", num_envs=2, seed=SEED, env_overrides={"sim.use_cuda_graph": use_graph})
    sim = HexapodSim(task.env, "cpu")
    # mid-range CPG inputs: the feet move, so every substep changes the state
    sim.views.k1.fill_(0.08)
    sim.views.d_step.fill_(0.1)
    sim.views.phi.fill_(0.1)
    return sim


def test_one_graph_step_is_one_policy_step() -> None:
    """Each HexapodSim.step() (the first one eager + record, later ones replays) advances the
    physics by exactly `substeps` x dt, in step with the eager loop."""
    torch.set_num_threads(1)
    graph_sim, eager_sim = _sim(True), _sim(False)
    cfg = graph_sim.cfg.sim
    assert torch.equal(graph_sim.views.joint_q, eager_sim.views.joint_q)
    previous = graph_sim.views.joint_q.clone()
    for call in range(1, 5):
        graph_sim.step()
        eager_sim.step()
        wp.synchronize_device("cpu")
        for sim in (graph_sim, eager_sim):
            sim_time = sim.solver_time()
            np.testing.assert_allclose(sim_time, call * cfg.substeps * cfg.dt, rtol=1e-5,
                                       err_msg=f"after {call} step() calls")
        _assert_same(graph_sim.views.joint_q, eager_sim.views.joint_q, "joint_q", call)
        _assert_same(graph_sim.views.cpg_x, eager_sim.views.cpg_x, "CPG x", call)
        _assert_same(graph_sim.views.torque, eager_sim.views.torque, "PD torque", call)
        assert not torch.equal(graph_sim.views.joint_q, previous), f"step() call {call} did not advance the state"
        previous = graph_sim.views.joint_q.clone()
        if call == 1:
            assert graph_sim._graph is not None, "the first call should record the graph"


@pytest.mark.parametrize("case", sorted(CASES))
def test_inline_launches_equal_the_warp_graphs(case: str) -> None:
    """The whole-step CUDA graph records the sim's launches inline (not its Warp graphs): on the
    CPU that code path must give the graph path's results bit for bit, resets included."""
    torch.set_num_threads(1)
    inline_env, graph_env = _env(case, True), _env(case, True)
    inline_env._inline_launches = True
    generator = torch.Generator().manual_seed(SEED + 1)
    actions = torch.rand(NUM_STEPS, graph_env.num_envs, graph_env.num_actions, generator=generator) * 2 - 1
    for t in range(NUM_STEPS):
        obs_i, rew_i, done_i, _ = inline_env.step(actions[t].clone())
        obs_g, rew_g, done_g, _ = graph_env.step(actions[t].clone())
        _assert_same(obs_i["policy"], obs_g["policy"], "observations", t)
        _assert_same(rew_i, rew_g, "rewards", t)
        _assert_same(done_i, done_g, "dones", t)
        _assert_same(inline_env.v.joint_q, graph_env.v.joint_q, "joint_q", t)
    assert inline_env.sim._graph is None and graph_env.sim._graph is not None
