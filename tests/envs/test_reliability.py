"""Diverged worlds recover without disturbing the others; contact-budget overflow is seen."""

from __future__ import annotations

import pytest
import torch

from hexwarp.envs.config import EnvCfg, with_overrides
from hexwarp.envs.hexapod_env import HexapodEnv

torch.set_num_threads(1)
N = 6
INJECTED = [1, 3, 4]
CLEAN = [0, 2, 5]


def _env(**over) -> HexapodEnv:
    return HexapodEnv(with_overrides(EnvCfg(num_envs=N, seed=11), {"action.mode": "cpg_rl", **over}), "cpu")


def test_nan_and_huge_velocity_worlds_are_reset_and_the_others_untouched():
    ref, hit = _env(), _env()
    g = torch.Generator().manual_seed(3)
    actions = [torch.rand(N, 8, generator=g) * 2 - 1 for _ in range(106)]
    for a in actions[:5]:
        ref.step(a)
        hit.step(a)
    assert torch.equal(ref.v.joint_q, hit.v.joint_q)
    hit.v.joint_qd[1] = float("nan")
    hit.v.joint_q[3, 7:] = float("inf")
    hit.v.joint_qd[4, 6:] = 1.0e6
    obs_r, _, dones_r, _ = ref.step(actions[5])
    obs_h, rew_h, dones_h, extras = hit.step(actions[5])
    assert dones_h[INJECTED].all() and not extras["time_outs"][INJECTED].any()
    assert torch.isfinite(obs_h["policy"]).all() and torch.isfinite(rew_h).all()
    assert hit.counters["nonfinite_resets"].item() == len(INJECTED)
    # the reset worlds start again from the spawn pose
    torch.testing.assert_close(hit.v.joint_q[INJECTED, 7:], hit.nominal_q.expand(3, 18))
    for a in actions[6:]:
        obs_r, rew_r, dones_r, _ = ref.step(a)
        obs_h, rew_h, dones_h, _ = hit.step(a)
        assert torch.isfinite(obs_h["policy"]).all() and torch.isfinite(hit.v.joint_q).all()
        assert torch.equal(ref.v.joint_q[CLEAN], hit.v.joint_q[CLEAN]), "a clean world was disturbed"
        assert torch.equal(obs_r["policy"][CLEAN], obs_h["policy"][CLEAN])
        assert torch.equal(rew_r[CLEAN], rew_h[CLEAN])
    assert hit.counters["nonfinite_resets"].item() == len(INJECTED)  # and they stayed healthy


def test_contact_budget_overflow_is_detected_and_counted():
    small = _env(**{"sim.nconmax": 2, "sim.njmax": 8})
    for _ in range(5):
        _, _, _, extras = small.step(torch.zeros(N, 8))
    assert small.counters["contact_overflow_steps"].item() > 0
    assert extras["log"]["contact_overflow_steps"].item() > 0
    ok = _env()
    for _ in range(5):
        _, _, _, extras = ok.step(torch.zeros(N, 8))
    assert ok.counters["contact_overflow_steps"].item() == 0


def test_a_thrown_base_ends_like_a_time_out_with_no_reward():
    """With the speed guard set below walking speed every moving world is 'thrown': reset, reward 0,
    reported as a time-out (bootstrapped), counted; with the guard off (default) nothing changes."""
    guarded, plain = _env(max_base_speed=0.05), _env()
    g = torch.Generator().manual_seed(5)
    thrown_steps = 0
    for _ in range(40):
        a = torch.rand(N, 8, generator=g) * 2 - 1
        _, rew_g, dones_g, extras_g = guarded.step(a)
        plain.step(a)
        speed_over = dones_g & extras_g["time_outs"]  # no real time-out in 40 steps of a 20 s episode
        thrown_steps += int(speed_over.sum())
        assert (rew_g[speed_over] == 0).all()
    assert thrown_steps > 0 and guarded.counters["thrown_resets"].item() == thrown_steps
    assert plain.counters["thrown_resets"].item() == 0
    with pytest.raises(ValueError, match="max_base_speed"):
        EnvCfg(max_base_speed=-1.0)


def test_a_dropped_env_is_freed_before_the_next_is_built():
    """Newton's model sits in a reference cycle, so without a collection a loop over envs (one per
    evaluated method) would hold every earlier env's arrays at once."""
    import gc
    import weakref

    env = HexapodEnv(EnvCfg(num_envs=2), device="cpu")
    model = weakref.ref(env.sim.model)
    del env
    gc.disable()  # what the collector would do on its own schedule must not decide the outcome
    try:
        HexapodEnv(EnvCfg(num_envs=2), device="cpu")
        assert model() is None, "the previous env's Newton model was still alive when the next env was built"
    finally:
        gc.enable()
