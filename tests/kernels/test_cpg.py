"""Hopf CPG kernels vs a float64 NumPy reference, plus tripod phase locking. The kernels read one phase
table per env (a (N, 6) array); ``phase_table`` repeats one table for every env."""

import math

import numpy as np
import pytest
import warp as wp

from hexwarp.kernels.cpg import (
    R_EPS,
    TETRAPOD_PHASES,
    TRIPOD_PHASES,
    WAVE_PHASES,
    CPGParams,
    cpg_reset,
    cpg_step,
    gait_blend,
    gait_settle,
    phase_table,
)

N = 64
DT = 1.0e-3


def ref_step(x, y, phases, p: CPGParams, dt, omega_scale=None):
    """float64 Euler step of the paper's eqs. (2)-(3); x, y: (N, 6); phases: one table (6,) or one per env
    (N, 6); omega_scale (N,): env e's omega factor."""
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    ph = np.broadcast_to(np.asarray(phases, np.float64), x.shape)
    r = np.maximum(np.sqrt(x * x + y * y), R_EPS)
    s = (x + y) / r  # (N, j)
    th = ph[:, :, None] - ph[:, None, :]  # theta_ij = phi_i - phi_j, per env
    off = 1.0 - np.eye(6)  # no self-coupling
    S = np.sin(th) * off
    C = np.cos(th) * off
    sum_dx = -np.einsum("nij,nj->ni", S, s)  # sum_j -sin(theta_ij) s_j
    sum_dy = np.einsum("nij,nj->ni", C, s)  # sum_j  cos(theta_ij) s_j
    g = p.mu**2 - (x * x + y * y)
    omega = p.omega if omega_scale is None else p.omega * np.asarray(omega_scale, np.float64)[:, None]
    dx = p.alpha * g * x - omega * y - p.coupling * sum_dx
    dy = p.beta * g * y + omega * x + p.coupling * sum_dy
    return x + dt * dx, y + dt * dy


def _wrap(a):
    return np.angle(np.exp(1j * a))


@pytest.mark.parametrize("table", [TRIPOD_PHASES, TETRAPOD_PHASES, WAVE_PHASES], ids=["tripod", "tetrapod", "wave"])
def test_step_matches_reference(device, table):
    rng = np.random.default_rng(0)
    x0 = rng.uniform(-1.5, 1.5, (N, 6)).astype(np.float32)
    y0 = rng.uniform(-1.5, 1.5, (N, 6)).astype(np.float32)
    x0[0, 2] = y0[0, 2] = 0.0  # r_j = 0: the epsilon guard must keep things finite
    x0[1, :] = y0[1, :] = 0.0
    params = CPGParams(alpha=90.0, beta=110.0, mu=0.8, omega=2.5 * math.pi, coupling=1.5)
    for p in (CPGParams(), params):
        x = wp.array(x0, dtype=wp.float32, device=device)
        y = wp.array(y0, dtype=wp.float32, device=device)
        phases = phase_table(table, N, device)
        cpg_step(x, y, phases, p, DT)
        xr, yr = ref_step(x0, y0, np.asarray(table, np.float32), p, DT)
        xs, ys = x.numpy(), y.numpy()
        assert np.isfinite(xs).all() and np.isfinite(ys).all()
        np.testing.assert_allclose(xs, xr, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(ys, yr, rtol=1e-5, atol=1e-6)


def test_step_reads_each_envs_own_table(device):
    """Env e's coupling uses row e of the phase table (random tables, one per env, float64 reference)."""
    rng = np.random.default_rng(2)
    x0 = rng.uniform(-1.5, 1.5, (N, 6)).astype(np.float32)
    y0 = rng.uniform(-1.5, 1.5, (N, 6)).astype(np.float32)
    tables = rng.uniform(-2 * math.pi, 2 * math.pi, (N, 6)).astype(np.float32)
    x = wp.array(x0, dtype=wp.float32, device=device)
    y = wp.array(y0, dtype=wp.float32, device=device)
    cpg_step(x, y, wp.array(tables, dtype=wp.float32, device=device), CPGParams(), DT)
    xr, yr = ref_step(x0, y0, tables, CPGParams(), DT)
    np.testing.assert_allclose(x.numpy(), xr, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(y.numpy(), yr, rtol=1e-5, atol=1e-6)
    xs, _ = ref_step(x0, y0, tables[0], CPGParams(), DT)  # and not env 0's table for everyone
    assert np.abs(x.numpy()[1:] - xs[1:]).max() > 1e-3


def test_reset_masked_only(device):
    rng = np.random.default_rng(1)
    mask = (rng.random(N) < 0.4).astype(np.int32)
    mask[0], mask[1] = 1, 0
    mask[2] = 7  # any nonzero value means reset
    phase0 = rng.uniform(-math.pi, math.pi, N).astype(np.float32)
    x0 = rng.uniform(-1, 1, (N, 6)).astype(np.float32)
    y0 = rng.uniform(-1, 1, (N, 6)).astype(np.float32)
    m = mask != 0
    x0[m] = np.nan  # masked envs must be fully overwritten
    y0[m] = np.inf
    mu = 0.9
    phases = np.tile(np.asarray(WAVE_PHASES, np.float32), (N, 1))
    phases[::2] = np.asarray(TETRAPOD_PHASES, np.float32)  # each env's own table
    x = wp.array(x0, dtype=wp.float32, device=device)
    y = wp.array(y0, dtype=wp.float32, device=device)
    cpg_reset(
        x,
        y,
        wp.array(mask, dtype=wp.int32, device=device),
        wp.array(phase0, dtype=wp.float32, device=device),
        wp.array(phases, dtype=wp.float32, device=device),
        mu,
    )
    xs, ys = x.numpy(), y.numpy()
    ang = phase0[:, None].astype(np.float64) - phases.astype(np.float64)
    np.testing.assert_allclose(xs[m], (mu * np.cos(ang))[m], atol=1e-6)
    np.testing.assert_allclose(ys[m], (mu * np.sin(ang))[m], atol=1e-6)
    # no cross-talk: unmasked envs are bit-for-bit unchanged
    assert np.array_equal(xs[~m].view(np.uint32), x0[~m].view(np.uint32))
    assert np.array_equal(ys[~m].view(np.uint32), y0[~m].view(np.uint32))


@pytest.mark.parametrize("seed", [0, 1])
def test_tripod_locks_from_random_states(device, seed):
    """Within 3 s at 1 kHz the relative phases match the tripod table to 0.05 rad.

    The radii stay near mu but not within 0.02: with this coupling the float64 locked cycle
    has r in [0.990, 1.056] mu (mean 1.024), so the check is |r - mu| < 0.06 mu and the
    cycle mean is within 0.03 mu. The locked period is 0.501 s.
    """
    rng = np.random.default_rng(100 + seed)
    x0 = rng.uniform(-1, 1, (N, 6)).astype(np.float32)
    y0 = rng.uniform(-1, 1, (N, 6)).astype(np.float32)
    p = CPGParams()
    table = np.asarray(TRIPOD_PHASES, np.float64)
    x = wp.array(x0, dtype=wp.float32, device=device)
    y = wp.array(y0, dtype=wp.float32, device=device)
    phases = phase_table(table, N, device)
    for _ in range(3000):
        cpg_step(x, y, phases, p, DT)
    xs, ys = x.numpy().astype(np.float64), y.numpy().astype(np.float64)
    th = np.arctan2(ys, xs)
    rel = th - th[:, 5:6]  # relative to LF (table value 0)
    err = np.abs(_wrap(rel - (table - table[5])))
    assert err.max() < 0.05, f"phase error {err.max():.4f} rad"

    # 1.1 s more of the locked cycle: radius band and period (two upward zero crossings of x)
    n_rec = 1100
    rec_x = np.empty((n_rec, N, 6))
    rec_r = np.empty((n_rec, N, 6))
    for t in range(n_rec):
        cpg_step(x, y, phases, p, DT)
        xs, ys = x.numpy().astype(np.float64), y.numpy().astype(np.float64)
        rec_x[t] = xs
        rec_r[t] = np.hypot(xs, ys)
    assert np.abs(rec_r - p.mu).max() < 0.06 * p.mu
    assert np.abs(rec_r[:501].mean(axis=0) - p.mu).max() < 0.03 * p.mu
    c = rec_x[:, :, 5]  # LF leg, all envs
    periods = []
    for e in range(N):
        up = np.nonzero((c[:-1, e] < 0) & (c[1:, e] >= 0))[0]
        tz = (up + (-c[up, e]) / (c[up + 1, e] - c[up, e])) * DT
        periods.extend(np.diff(tz))
    assert len(periods) >= N
    np.testing.assert_allclose(periods, 0.501, atol=0.002)


def test_reference_locks_too():
    """The float64 reference reaches the same lock (guards the reference, not the kernel)."""
    rng = np.random.default_rng(7)
    x = rng.uniform(-1, 1, (16, 6))
    y = rng.uniform(-1, 1, (16, 6))
    table = np.asarray(TRIPOD_PHASES)
    for _ in range(3000):
        x, y = ref_step(x, y, table, CPGParams(), DT)
    th = np.arctan2(y, x)
    assert np.abs(_wrap(th - th[:, 5:6] - (table - table[5]))).max() < 0.05


@pytest.mark.parametrize("table", [TETRAPOD_PHASES, WAVE_PHASES], ids=["tetrapod", "wave"])
def test_asymmetric_table_locks_to_mirrored_pattern(device, table):
    """Pins the documented sign convention: with theta_ij = phi_i - phi_j, phi is a phase lag.

    Phases are measured from the upward zero crossings of x (atan2 would be biased, the
    locked cycle is not a circle).
    """
    n = 8
    rng = np.random.default_rng(5)
    x = wp.array(rng.uniform(-1, 1, (n, 6)).astype(np.float32), dtype=wp.float32, device=device)
    y = wp.array(rng.uniform(-1, 1, (n, 6)).astype(np.float32), dtype=wp.float32, device=device)
    phases = phase_table(table, n, device)
    p = CPGParams()
    for _ in range(4000):
        cpg_step(x, y, phases, p, DT)
    rec = np.empty((1000, n, 6))
    for t in range(1000):
        cpg_step(x, y, phases, p, DT)
        rec[t] = x.numpy()
    tab = np.asarray(table)
    for e in range(n):
        tz = []
        for i in range(6):
            c = rec[:, e, i]
            up = np.nonzero((c[:-1] < 0) & (c[1:] >= 0))[0]
            tz.append((up + (-c[up]) / (c[up + 1] - c[up])) * DT)
        period = np.diff(tz[5]).mean()
        np.testing.assert_allclose(period, 0.436, atol=0.002)
        # leg i crosses zero (phi_i - phi_LF) / (2 pi) of a period after LF
        lag = np.array([tz[i][0] - tz[5][0] for i in range(6)]) * 2 * math.pi / period
        assert np.abs(_wrap(lag - (tab - tab[5]))).max() < 0.05


@pytest.mark.parametrize("table", [TETRAPOD_PHASES, WAVE_PHASES])
def test_reset_state_is_already_locked(device, table):
    """cpg_reset starts every table on its own locked pattern: relative phases hold from step 0."""
    n = 4
    x = wp.zeros((n, 6), dtype=wp.float32, device=device)
    y = wp.zeros((n, 6), dtype=wp.float32, device=device)
    phases = phase_table(table, n, device)
    phase0 = np.linspace(0.0, 3.0, n).astype(np.float32)
    cpg_reset(x, y, wp.array(np.ones(n, np.int32), dtype=wp.int32, device=device),
              wp.array(phase0, dtype=wp.float32, device=device), phases, 1.0)
    rel0 = _wrap(np.arctan2(y.numpy(), x.numpy()) - np.arctan2(y.numpy(), x.numpy())[:, 5:6])
    for _ in range(1000):
        cpg_step(x, y, phases, CPGParams(), DT)
    rel = _wrap(np.arctan2(y.numpy(), x.numpy()) - np.arctan2(y.numpy(), x.numpy())[:, 5:6])
    assert np.abs(_wrap(rel - rel0)).max() < 0.1


# ----------------------------------------------------------------- per-env frequency (action.mode cpg_rl_freq)
@pytest.mark.parametrize("table", [TRIPOD_PHASES, WAVE_PHASES], ids=["tripod", "wave"])
def test_scaled_step_matches_reference(device, table):
    """hopf_cpg_step_scaled: env e runs at omega * omega_scale[e] (float64 reference, random scales)."""
    rng = np.random.default_rng(3)
    x0 = rng.uniform(-1.5, 1.5, (N, 6)).astype(np.float32)
    y0 = rng.uniform(-1.5, 1.5, (N, 6)).astype(np.float32)
    x0[1, :] = y0[1, :] = 0.0
    scale = rng.uniform(0.1, 3.0, N).astype(np.float32)
    p = CPGParams(alpha=90.0, beta=110.0, mu=0.8, omega=2.5 * math.pi, coupling=1.5)
    x = wp.array(x0, dtype=wp.float32, device=device)
    y = wp.array(y0, dtype=wp.float32, device=device)
    phases = phase_table(table, N, device)
    cpg_step(x, y, phases, p, DT, wp.array(scale, dtype=wp.float32, device=device))
    xr, yr = ref_step(x0, y0, np.asarray(table, np.float32), p, DT, omega_scale=scale)
    np.testing.assert_allclose(x.numpy(), xr, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(y.numpy(), yr, rtol=1e-5, atol=1e-6)
    # and not the unscaled step: the scale reaches the update
    xu, _ = ref_step(x0, y0, np.asarray(table, np.float32), p, DT)
    assert np.abs(x.numpy() - xu).max() > 1e-3


def test_unit_scale_is_the_plain_kernel_bit_for_bit(device):
    """A scale of exactly 1 computes what the fixed-frequency kernel computes, to the bit."""
    rng = np.random.default_rng(4)
    x0 = rng.uniform(-1.2, 1.2, (N, 6)).astype(np.float32)
    y0 = rng.uniform(-1.2, 1.2, (N, 6)).astype(np.float32)
    phases = phase_table(TRIPOD_PHASES, N, device)
    out = []
    for scale in (None, wp.ones(N, dtype=wp.float32, device=device)):
        x = wp.array(x0, dtype=wp.float32, device=device)
        y = wp.array(y0, dtype=wp.float32, device=device)
        for _ in range(50):
            cpg_step(x, y, phases, CPGParams(), DT, scale)
        out.append((x.numpy(), y.numpy()))
    assert np.array_equal(out[0][0], out[1][0]) and np.array_equal(out[0][1], out[1][1])


def test_locked_frequency_follows_the_scale(device):
    """Across action.omega_scale_range's default (x0.5 - x1.5) the tripod still locks, at 1.06 - 2.82 Hz.

    The coupling adds to the frequency (x1: 2.00 Hz locked vs omega / 2 pi = 1.5 Hz), so the locked
    frequency grows with the scale but not in proportion. Measured from upward zero crossings of x.
    """
    scales = np.array([0.5, 1.0, 1.5], np.float32)
    expected_hz = np.array([1.061, 1.996, 2.823])  # periods 0.942, 0.501, 0.354 s
    n = len(scales)
    rng = np.random.default_rng(9)
    x = wp.array(rng.uniform(-1, 1, (n, 6)).astype(np.float32), dtype=wp.float32, device=device)
    y = wp.array(rng.uniform(-1, 1, (n, 6)).astype(np.float32), dtype=wp.float32, device=device)
    table = np.asarray(TRIPOD_PHASES, np.float64)
    phases = phase_table(table, n, device)
    scale = wp.array(scales, dtype=wp.float32, device=device)
    for _ in range(4000):
        cpg_step(x, y, phases, CPGParams(), DT, scale)
    th = np.arctan2(y.numpy().astype(np.float64), x.numpy().astype(np.float64))
    assert np.abs(_wrap(th - th[:, 5:6] - (table - table[5]))).max() < 0.05  # still the tripod
    rec = np.empty((2500, n))
    for t in range(len(rec)):
        cpg_step(x, y, phases, CPGParams(), DT, scale)
        rec[t] = x.numpy()[:, 5]
    hz = []
    for e in range(n):
        c = rec[:, e]
        up = np.nonzero((c[:-1] < 0) & (c[1:] >= 0))[0]
        tz = (up + (-c[up]) / (c[up + 1] - c[up])) * DT
        hz.append(1.0 / np.diff(tz).mean())
    np.testing.assert_allclose(hz, expected_hz, atol=0.01)


# ----------------------------------------------------------------- gait changes (HexapodEnv.set_gait)
def ref_gait_blend(phase_from, phase_to, progress, rate):
    """float64: progress += rate (at most 1), table = from + progress (to - from)."""
    s = np.minimum(np.asarray(progress, np.float64) + rate, 1.0)
    a = np.asarray(phase_from, np.float64)
    return s, a + s[:, None] * (np.asarray(phase_to, np.float64) - a)


@pytest.mark.parametrize("rate", [0.002, 0.3, 1.0, 7.0], ids=["slow", "fast", "raw", "beyond"])
def test_gait_blend_matches_reference(device, rate):
    """hopf_gait_blend over several steps (progress clamps at 1, where the table stays at phase_to)."""
    rng = np.random.default_rng(12)
    frm = rng.uniform(-math.pi, math.pi, (N, 6)).astype(np.float32)
    to = (frm + rng.uniform(-math.pi, math.pi, (N, 6))).astype(np.float32)
    prog = rng.uniform(0.0, 1.0, N).astype(np.float32)
    prog[:4] = (0.0, 1.0, 0.999, 0.5)
    w_from, w_to = (wp.array(a, dtype=wp.float32, device=device) for a in (frm, to))
    w_prog = wp.array(prog, dtype=wp.float32, device=device)
    phases = wp.zeros((N, 6), dtype=wp.float32, device=device)
    s = prog.astype(np.float64)
    for _ in range(3):
        gait_blend(w_from, w_to, w_prog, rate, phases)
        s, table = ref_gait_blend(frm, to, s, rate)
        np.testing.assert_allclose(w_prog.numpy(), s, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(phases.numpy(), table, rtol=1e-6, atol=2e-6)
    np.testing.assert_array_equal(w_from.numpy(), frm)  # the ends are read only
    np.testing.assert_array_equal(w_to.numpy(), to)
    done = w_prog.numpy() == 1.0
    assert np.allclose(phases.numpy()[done], to[done], atol=2e-6) and (done.all() or rate < 1.0)
    # from == to (no gait change): the table is phase_to bit for bit, whatever the progress
    gait_blend(w_to, w_to, w_prog, rate, phases)
    assert np.array_equal(phases.numpy().view(np.uint32), to.view(np.uint32))


def test_gait_settle_masked_only(device):
    """hopf_gait_settle ends the masked envs' blends (table = from = to, progress 1); the others are untouched."""
    rng = np.random.default_rng(13)
    mask = (rng.random(N) < 0.5).astype(np.int32)
    mask[0], mask[1], mask[2] = 1, 0, 3
    frm, to, table = (rng.uniform(-6, 6, (N, 6)).astype(np.float32) for _ in range(3))
    prog = rng.uniform(0, 1, N).astype(np.float32)
    w = {k: wp.array(a, dtype=wp.float32, device=device) for k, a in
         (("from", frm), ("to", to), ("prog", prog), ("table", table))}
    gait_settle(wp.array(mask, dtype=wp.int32, device=device), w["from"], w["to"], w["prog"], w["table"])
    m = mask != 0
    for key, expect in (("from", frm), ("table", table)):
        np.testing.assert_array_equal(w[key].numpy()[m], to[m])
        np.testing.assert_array_equal(w[key].numpy()[~m], expect[~m])
    np.testing.assert_array_equal(w["prog"].numpy(), np.where(m, 1.0, prog).astype(np.float32))
    np.testing.assert_array_equal(w["to"].numpy(), to)
