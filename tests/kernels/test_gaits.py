"""Named gaits (`cpg.gait`): the phase table each one sets, that the oscillators lock into it, and
that the plain CPG walks forward with each of them."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import warp as wp

from hexwarp.envs.config import GAIT_PHASES, CPGCfg, EnvCfg, with_overrides
from hexwarp.kernels.cpg import TETRAPOD_PHASES, TRIPOD_PHASES, WAVE_PHASES, CPGParams, cpg_step, phase_table

DT = 1.0e-3
OWN_TABLE = (0.0, 0.5, 1.0, 1.5, 2.0, 2.5)  # a pattern that is no named gait's


def _wrap(a):
    return np.angle(np.exp(1j * np.asarray(a)))


def test_default_is_the_tripod_bit_for_bit():
    cfg = CPGCfg()
    assert cfg.gait == "tripod"
    assert cfg.phases == (math.pi, 0.0, math.pi, 0.0, math.pi, 0.0)
    assert EnvCfg().cpg == CPGCfg(phases=(math.pi, 0.0, math.pi, 0.0, math.pi, 0.0))


def test_named_tables_match_the_kernel_examples():
    assert GAIT_PHASES["tripod"] == TRIPOD_PHASES
    assert GAIT_PHASES["tetrapod"] == TETRAPOD_PHASES
    assert GAIT_PHASES["wave"] == WAVE_PHASES


def test_each_table_is_the_gait_it_names():
    """Legs with the same phase swing together: 2 groups of 3 (tripod), 3 pairs (tetrapod), 6 single
    legs a sixth of a cycle apart (ripple and wave). Ripple's two sides are half a cycle apart leg by
    leg (a third between neighbours); wave runs one side, then the other (a sixth between neighbours)."""
    def groups(table):
        keys = sorted({round(float(_wrap(p)) % (2 * math.pi), 6) for p in table})
        return sorted(sorted(i for i, p in enumerate(table) if round(float(_wrap(p)) % (2 * math.pi), 6) == k)
                      for k in keys)

    assert groups(GAIT_PHASES["tripod"]) == [[0, 2, 4], [1, 3, 5]]
    assert [len(g) for g in groups(GAIT_PHASES["tetrapod"])] == [2, 2, 2]
    assert [len(g) for g in groups(GAIT_PHASES["ripple"])] == [1] * 6
    assert [len(g) for g in groups(GAIT_PHASES["wave"])] == [1] * 6
    ripple = GAIT_PHASES["ripple"]  # RF RM RB | LB LM LF: right leg vs its left twin
    for right, left in ((0, 5), (1, 4), (2, 3)):
        assert abs(_wrap(ripple[left] - ripple[right] - math.pi)) < 1e-9
    for name in ("tetrapod", "ripple", "wave"):  # each side: hind leg first, then middle, then front
        t = GAIT_PHASES[name]
        for hind, middle, front in ((2, 1, 0), (3, 4, 5)):
            step = _wrap(t[middle] - t[hind])
            assert step > 0 and abs(_wrap(t[front] - t[middle]) - step) < 1e-9, name
            assert abs(step - {"tetrapod": 2, "ripple": 2, "wave": 1}[name] * math.pi / 3) < 1e-9, name


@pytest.mark.parametrize("gait", sorted(GAIT_PHASES))
def test_gait_override_sets_the_table(gait):
    cfg = with_overrides(EnvCfg(), {"cpg.gait": gait})
    assert cfg.cpg.gait == gait and cfg.cpg.phases == GAIT_PHASES[gait]
    # another key changed afterwards keeps the gait's table; switching gait again replaces it
    assert with_overrides(cfg, {"cpg.coupling": 3.0}).cpg.phases == GAIT_PHASES[gait]
    other = "wave" if gait != "wave" else "tripod"
    assert with_overrides(cfg, {"cpg.gait": other}).cpg.phases == GAIT_PHASES[other]


def test_own_phases_stay_overridable():
    for order in ({"cpg.gait": "ripple", "cpg.phases": list(OWN_TABLE)},
                  {"cpg.phases": list(OWN_TABLE), "cpg.gait": "ripple"}):
        cfg = with_overrides(EnvCfg(), order).cpg
        assert cfg.gait == "ripple" and cfg.phases == OWN_TABLE


def test_unknown_gait_is_one_line_naming_key_value_and_valid():
    with pytest.raises(ValueError) as info:
        with_overrides(EnvCfg(), {"cpg.gait": "gallop"})
    text = str(info.value)
    assert "\n" not in text and "cpg.gait" in text and "gallop" in text
    assert all(name in text for name in GAIT_PHASES)


@pytest.mark.parametrize("gait", sorted(GAIT_PHASES))
def test_oscillators_lock_into_the_table(gait):
    """From random states, after 4 s the CPG kernel (CPU, the env's 1 kHz) keeps each leg's phase
    lag behind LF at the table's value, to 0.05 rad, measured from the zero crossings of x."""
    cfg = CPGCfg(gait=gait)
    table = np.asarray(cfg.phases)
    n = 8
    rng = np.random.default_rng(11)
    x = wp.array(rng.uniform(-1, 1, (n, 6)).astype(np.float32), dtype=wp.float32, device="cpu")
    y = wp.array(rng.uniform(-1, 1, (n, 6)).astype(np.float32), dtype=wp.float32, device="cpu")
    phases = phase_table(table, n, "cpu")
    params = CPGParams(alpha=cfg.alpha, beta=cfg.beta, mu=cfg.mu, omega=cfg.omega, coupling=cfg.coupling)
    for _ in range(4000):
        cpg_step(x, y, phases, params, DT)
    rec = np.empty((1000, n, 6))
    for t in range(1000):
        cpg_step(x, y, phases, params, DT)
        rec[t] = x.numpy()
    for e in range(n):
        crossings = []
        for i in range(6):
            c = rec[:, e, i]
            up = np.nonzero((c[:-1] < 0) & (c[1:] >= 0))[0]
            crossings.append((up + (-c[up]) / (c[up + 1] - c[up])) * DT)
        period = np.diff(crossings[5]).mean()
        lag = np.array([crossings[i][0] - crossings[5][0] for i in range(6)]) * 2 * math.pi / period
        err = np.abs(_wrap(lag - (table - table[5])))
        assert err.max() < 0.05, f"{gait}, env {e}: phase error {err.max():.3f} rad"


@pytest.mark.parametrize("gait", ["tetrapod", "ripple", "wave"])
def test_plain_cpg_walks_forward(gait):
    """The plain CPG (fixed parameters) on flat ground: 2 envs, 2.5 s; after 0.5 s of start-up the
    mean forward body speed is well above zero (measured 1.10, 1.10 and 0.85 m/s for tetrapod,
    ripple and wave; the tripod 1.03) and nobody falls."""
    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.tasks import resolve_task

    task = resolve_task("hexapod_flat_cpg", num_envs=2, seed=0, env_overrides={"cpg.gait": gait})
    env = HexapodEnv(task.env, device="cpu")
    assert (env.sim.phases.numpy() == np.float32(GAIT_PHASES[gait])).all()
    steps, warm = int(round(2.5 / env.policy_dt)), int(round(0.5 / env.policy_dt))
    speeds, falls = [], 0
    with torch.inference_mode():
        for k in range(steps):
            _, _, dones, extras = env.step(torch.zeros(env.num_envs, env.num_actions))
            falls += int((dones & ~extras["time_outs"]).sum())
            if k >= warm:
                speeds.append(env.read_state()["lin_vel"][:, 0].clone())
    speed = torch.stack(speeds).mean(0)
    assert falls == 0
    assert (speed > 0.6).all(), f"{gait}: forward speed {speed.tolist()} m/s"
