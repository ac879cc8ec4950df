"""Action terms: one object per action mode, chosen once at build, and the same physics as before.

The rollout digests below were computed with the mode-string code that the action terms replaced; a
term that maps, resets or orders its writes differently changes them. The training digest pins the
action-term code's training after it had matched the mode-string code's: it is computed with torch's
CPU-independent math (generic ATen kernels, MKL's reproducible code path, one thread), since the
vectorised kernels round differently on CPUs with other instruction sets.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from hexwarp.envs.actions import ACTION_TERMS, make_action_term
from hexwarp.envs.config import ACTION_MODE_FACTS, ACTION_MODES, ActionCfg, EnvCfg, with_overrides
from hexwarp.envs.hexapod_env import HexapodEnv

# sha256 of joint_q after 20 steps of seeded random actions (4 envs, seed 3), per action mode
ROLLOUT_DIGESTS = {
    "cpg_rl": "13cc4bc763e5dff1468dcf1853b223761ed0bee17dd13c74c229577ade3b0424",
    "foot_rl": "4220634ff44206790385a46ac43081e33c6413f68b4d05fb6bae61225890118c",
    "cpg": "843cba65d41d34bdb90e56e069bca683af5304ea831dbc89c90101d0941fed72",
}
# sha256 of the actor's weights after 2 PPO iterations of hexapod_flat (4 envs, 4 steps per env, seed 5),
# in a process with CPU_INDEPENDENT_MATH
TRAINING_DIGEST = "64de61f2c6a20f33a3846ace72c518c0dbc104ec851aa19a09d7f181595afee8"
# environment variables that make torch's CPU results the same on every x86-64 CPU (read at import)
CPU_INDEPENDENT_MATH = {"ATEN_CPU_CAPABILITY": "default", "MKL_CBWR": "COMPATIBLE", "OMP_NUM_THREADS": "1"}


def _digest(tensors: list[torch.Tensor]) -> str:
    h = hashlib.sha256()
    for t in tensors:
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def rollout_digest(mode: str) -> str:
    env = HexapodEnv(with_overrides(EnvCfg(num_envs=4, seed=3), {"action.mode": mode}), "cpu")
    g = torch.Generator().manual_seed(7)
    for _ in range(20):
        env.step(torch.rand(4, env.num_actions, generator=g) * 2.4 - 1.2)  # some beyond the clip
    return _digest([env.sim.views.joint_q])


def training_digest() -> str:
    from hexwarp.rl.runner import HexwarpRunner
    from hexwarp.tasks import resolve_task

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # a reduction split over another thread count rounds differently
    try:
        # the reward the digest was computed with: joint velocity and acceleration over all 18 joints
        task = resolve_task("hexapod_flat", num_envs=4, seed=5, env_overrides={"rewards.joints": "all"})
        torch.manual_seed(task.env.seed)
        env = HexapodEnv(task.env, device="cpu")
        cfg = task.train.rsl_rl_dict()
        cfg["num_steps_per_env"] = 4
        cfg["algorithm"]["num_mini_batches"] = 2
        runner = HexwarpRunner(env, cfg, log_dir=None, device="cpu")
        runner.learn(num_learning_iterations=2)
        state = runner.alg.actor.state_dict()
        return _digest([state[k] for k in sorted(state)])
    finally:
        torch.set_num_threads(threads)


@pytest.mark.parametrize("mode", sorted(ROLLOUT_DIGESTS))
def test_rollout_is_bit_identical_to_the_mode_string_code(mode):
    assert rollout_digest(mode) == ROLLOUT_DIGESTS[mode]


def test_training_is_bit_identical_to_the_mode_string_code():
    here = Path(__file__).resolve().parent
    code = f"import sys; sys.path.insert(0, {str(here)!r}); import test_actions; print(test_actions.training_digest())"
    done = subprocess.run([sys.executable, "-c", code], env={**os.environ, **CPU_INDEPENDENT_MATH},
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split()[-1] == TRAINING_DIGEST


def test_every_config_mode_has_a_term_of_the_configs_size():
    assert tuple(ACTION_TERMS) == ACTION_MODES
    for mode, term in ACTION_TERMS.items():
        assert term.num_actions == ActionCfg(mode=mode).num_actions
    assert [m for m, t in ACTION_TERMS.items() if t.uses_cpg] == ["cpg_rl", "cpg", "cpg_rl_freq"]
    assert [m for m, t in ACTION_TERMS.items() if t.modulates_frequency] == ["cpg_rl_freq"]
    assert [m for m, t in ACTION_TERMS.items() if t.paper_method] == ["cpg_rl", "foot_rl", "cpg"]
    assert [m for m, t in ACTION_TERMS.items() if not t.uses_policy] == ["cpg"]


def test_the_torch_free_action_mode_table_agrees_with_the_terms():
    """The task registry reads ACTION_MODE_FACTS (no torch); every mode has a term, which takes its facts from it."""
    assert list(ACTION_MODE_FACTS) == list(ACTION_TERMS)
    for mode, term in ACTION_TERMS.items():
        facts = ACTION_MODE_FACTS[mode]
        assert (facts.description, facts.uses_policy, facts.paper_method) == \
            (term.description, term.uses_policy, term.paper_method), mode


def test_the_env_and_sim_hold_the_term_of_their_mode():
    env = HexapodEnv(with_overrides(EnvCfg(num_envs=2), {"action.mode": "foot_rl"}), "cpu")
    assert type(env.action_term) is ACTION_TERMS["foot_rl"] and env.sim.action_term is env.action_term


def test_a_term_refuses_another_modes_config():
    with pytest.raises(ValueError, match="action.mode = 'cpg'"):
        ACTION_TERMS["cpg_rl"](ActionCfg(mode="cpg"))


def test_cpg_rl_maps_the_clip_ends_to_the_range_ends():
    cfg = ActionCfg(mode="cpg_rl")
    term = make_action_term(cfg)
    views = type("Views", (), {})()
    views.k1, views.d_step, views.phi = torch.zeros(2, 6), torch.zeros(2), torch.zeros(2)
    term.apply(torch.tensor([[-cfg.clip] * 8, [cfg.clip] * 8]), views, torch.zeros(6, 3))
    torch.testing.assert_close(views.k1, torch.tensor([[cfg.k1_range[0]] * 6, [cfg.k1_range[1]] * 6]))
    torch.testing.assert_close(views.d_step, torch.tensor(cfg.d_step_range, dtype=torch.float32))
    torch.testing.assert_close(views.phi, torch.tensor(cfg.phi_range, dtype=torch.float32))


def test_foot_rl_reset_puts_only_the_reset_worlds_back_on_the_stance():
    term = make_action_term(ActionCfg(mode="foot_rl"))
    views = type("Views", (), {})()
    views.foot_targets = torch.ones(3, 6, 3)
    nominal = torch.full((6, 3), 0.25)
    term.reset(torch.tensor([True, False, True]), views, nominal)
    assert torch.equal(views.foot_targets[1], torch.ones(6, 3))
    assert torch.equal(views.foot_targets[0], nominal) and torch.equal(views.foot_targets[2], nominal)


def test_feet_driven_out_of_reach_are_counted_and_logged():
    """The IK's clamp counter reaches the env's log: zero for the plain CPG's gait, each robot-step
    with a foot out of reach for foot_rl actions that push every foot far past the leg's length."""
    cpg = HexapodEnv(with_overrides(EnvCfg(num_envs=2), {"action.mode": "cpg"}), "cpu")
    for _ in range(3):
        _, _, _, extras = cpg.step(torch.zeros(2, cpg.num_actions))
    assert cpg.counters["ik_clamped_steps"].item() == 0 and extras["log"]["ik_clamped_steps"].item() == 0
    env = HexapodEnv(with_overrides(EnvCfg(num_envs=2), {"action.mode": "foot_rl",
                                                         "action.foot_offset_scale": [1.0, 1.0, 1.0]}), "cpu")
    actions = torch.zeros(2, env.num_actions)
    actions[1] = env.cfg.action.clip  # robot 1: every foot 1 m out in x, y and z
    for _ in range(3):
        _, _, _, extras = env.step(actions)
        assert env.sim.views.ik_clamped.tolist() == [0, 6 * env.cfg.sim.substeps]
    assert env.counters["ik_clamped_steps"].item() == 3 and extras["log"]["ik_clamped_steps"].item() == 3


def test_cpg_rl_freq_maps_its_ninth_output_to_the_omega_scale_range():
    cfg = ActionCfg(mode="cpg_rl_freq", omega_scale_range=(0.6, 1.4))
    term = make_action_term(cfg)
    views = type("Views", (), {})()
    views.k1, views.d_step, views.phi, views.omega_scale = torch.zeros(3, 6), torch.zeros(3), torch.zeros(3), torch.ones(3)
    term.apply(torch.tensor([[-cfg.clip] * 9, [cfg.clip] * 9, [0.0] * 8 + [0.5 * cfg.clip]]), views, torch.zeros(6, 3))
    torch.testing.assert_close(views.omega_scale, torch.tensor([0.6, 1.4, 1.2]))
    torch.testing.assert_close(views.k1[:2], torch.tensor([[cfg.k1_range[0]] * 6, [cfg.k1_range[1]] * 6]))
    torch.testing.assert_close(views.d_step[:2], torch.tensor(cfg.d_step_range, dtype=torch.float32))
    torch.testing.assert_close(views.phi[:2], torch.tensor(cfg.phi_range, dtype=torch.float32))
    with pytest.raises(ValueError, match=r"^action.omega_scale_range = \(1.5, 0.5\): must be a \(low, high\) pair"):
        ActionCfg(mode="cpg_rl_freq", omega_scale_range=(1.5, 0.5))


def _cpg_envs(mode: str, actions: torch.Tensor, steps: int) -> HexapodEnv:
    env = HexapodEnv(with_overrides(EnvCfg(num_envs=actions.shape[0], seed=3), {"action.mode": mode}), "cpu")
    for _ in range(steps):
        env.step(actions)
    return env


def test_cpg_rl_freq_at_unit_scale_moves_as_cpg_rl_to_the_bit_and_the_scale_sets_the_pace():
    """Output 9 = 0 (scale exactly 1) gives cpg_rl's rollout bit for bit; at -1 / +1 (x0.5 / x1.5) the
    oscillators of those robots turn slower / faster than at 1 over the same steps."""
    g = torch.Generator().manual_seed(11)
    gait = torch.rand(3, 8, generator=g) * 2 - 1
    plain = _cpg_envs("cpg_rl", gait, 12)
    freq = _cpg_envs("cpg_rl_freq", torch.cat([gait, torch.tensor([[0.0], [-1.0], [1.0]])], dim=1), 12)
    assert torch.equal(freq.sim.views.joint_q[0], plain.sim.views.joint_q[0])
    assert not torch.equal(freq.sim.views.joint_q[1:], plain.sim.views.joint_q[1:])
    torch.testing.assert_close(freq.sim.views.omega_scale, torch.tensor([1.0, 0.5, 1.5]))

    def angle(env: HexapodEnv) -> torch.Tensor:  # the LF oscillator's angle, per robot
        return torch.atan2(env.sim.views.cpg_y[:, 5], env.sim.views.cpg_x[:, 5])

    wrap = lambda a: torch.atan2(torch.sin(a), torch.cos(a))  # noqa: E731
    advance = {"plain": torch.zeros(3), "freq": torch.zeros(3)}
    for _ in range(60):  # 300 ms, summed per policy step (< 0.1 rad each), so no wrap is missed
        before = {"plain": angle(plain), "freq": angle(freq)}
        plain.step(gait)
        freq.step(torch.cat([gait, torch.tensor([[0.0], [-1.0], [1.0]])], dim=1))
        for name, env in (("plain", plain), ("freq", freq)):
            advance[name] += wrap(angle(env) - before[name])
    # the same robot (same start phase and gait outputs) at scale 1 and at x0.5 / x1.5; the locked ratios
    # are 1.06 / 2.00 = 0.53 and 2.82 / 2.00 = 1.41 (tests/kernels/test_cpg.py), 0.39 and 1.45 over this window
    ratio = advance["freq"] / advance["plain"]
    assert ratio[0] == 1.0 and ratio[1] < 0.7 and ratio[2] > 1.25, ratio
