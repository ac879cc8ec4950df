"""Central pattern generator: six coupled Hopf oscillators per env (paper eqs. 2-3).

One oscillator per leg, leg order RF, RM, RB, LB, LM, LF (index 0..5). Per env and leg i:

    x_i' = alpha (mu^2 - r_i^2) x_i - omega y_i - k sum_{j!=i} D_ij,x
    y_i' = beta  (mu^2 - r_i^2) y_i + omega x_i + k sum_{j!=i} D_ij,y
    D_ij,x = -sin(theta_ij) (x_j + y_j) / r_j,   D_ij,y = cos(theta_ij) (x_j + y_j) / r_j
    theta_ij = phi_i - phi_j,   r_j = max(sqrt(x_j^2 + y_j^2), R_EPS)

integrated with explicit Euler at ``dt`` (1 kHz in the env). The phase table ``phi`` is data, one
row of 6 floats per env (a ``wp.array2d`` (N, 6)), so a gait is a config value and a gait change at run
time is a write into that array: the captured step graph reads it at every replay.

Gait changes (``gait_blend`` / ``gait_settle``): the oscillator state is never written by a switch, so
x, y stay continuous; the coupling term pulls the phases towards the new table. ``gait_blend`` moves
each env's table from ``phase_from`` to ``phase_to`` at a constant rate over ``cpg.gait_transition_s``
(one full step when that is 0: a raw switch), and ``gait_settle`` ends a blend at once (resets).

Constants: the equations, alpha = beta = 100, the tripod table and the 1 kHz rate are the paper's;
mu = 1, omega = 3 pi and k = 2 are chosen here, not taken from the paper, for a ~2 Hz
tripod that locks within ~1 s; the tetrapod and wave tables are examples of our own.

Measured behaviour with the defaults (alpha = beta = 100, mu = 1, omega = 3 pi, k = 2,
dt = 1e-3, tripod table; float64 NumPy and this float32 kernel agree):

* Locked period 0.501 s (1.996 Hz; the uncoupled oscillator would give 0.667 s). The
  coupling term also pushes y, so it shifts the frequency. The period depends on the
  gait: the tetrapod and wave tables below lock at 0.436 s.
* Lock time from random states (x, y uniform in [-1, 1]^2, 3 x 4096 envs; "locked" means
  every relative phase is within 0.05 rad of the table and stays there): median 1.0 s,
  99th percentile 1.9 s, worst 3.2 s.
* The locked cycle is not a circle. (x_j + y_j)/r_j is not norm-preserving, so r oscillates
  in [0.990, 1.056] mu (mean 1.024 mu), with x in +-0.998 and y in +-1.049. That is not
  within 0.02 of mu. Only the phases lock exactly.
* Sign convention (follows from the equations): once locked, the oscillator angle
  atan2(y_i, x_i) runs as Omega t - phi_i + const, so phi is a phase LAG. Tripod tables
  (0/pi) don't care about the sign. Tables such as ``WAVE_PHASES`` lock to the mirrored
  pattern: measured from zero-crossing times, the tetrapod and wave tables settle at
  exactly -(phi_i - phi_LF). ``cpg_reset`` therefore puts the angle at phase0 - phi_i, the
  locked pattern itself, so a reset never has to re-lock, whatever the table.
* Gait changes while walking (plain CPG, flat ground; robots/README.md, "Gait changes"): with the
  table blended over 0.5 s, tripod -> tetrapod -> wave -> tripod settle within 1.02, 1.04 and 1.23 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

__all__ = [
    "CPGParams",
    "TRIPOD_PHASES",
    "TETRAPOD_PHASES",
    "WAVE_PHASES",
    "NUM_LEGS",
    "hopf_cpg_step",
    "hopf_cpg_step_scaled",
    "hopf_cpg_reset",
    "hopf_gait_blend",
    "hopf_gait_settle",
    "cpg_step",
    "cpg_reset",
    "locked_step_frequency",
    "gait_blend",
    "gait_settle",
    "phase_table",
]

NUM_LEGS = 6
R_EPS = 1.0e-6  # chosen guard for (x_j + y_j) / r_j; never divide by 0

_PI = math.pi
# Leg order RF, RM, RB, LB, LM, LF. Tripod (the paper's): {LF, RM, LB} at 0, {RF, LM, RB} at pi.
TRIPOD_PHASES: tuple[float, ...] = (_PI, 0.0, _PI, 0.0, _PI, 0.0)
# Tetrapod example: three diagonal pairs 2 pi / 3 apart: {LF, RM}, {RF, LB}, {LM, RB}.
TETRAPOD_PHASES: tuple[float, ...] = (2 * _PI / 3, 0.0, 4 * _PI / 3, 2 * _PI / 3, 4 * _PI / 3, 0.0)
# Wave (ripple) example: each leg pi / 3 from the next; the same ordering on each side.
WAVE_PHASES: tuple[float, ...] = (2 * _PI / 3, _PI / 3, 0.0, _PI, 4 * _PI / 3, 5 * _PI / 3)


@dataclass(frozen=True)
class CPGParams:
    """Hopf-CPG constants, the env's defaults (``CPGCfg``). ``coupling`` is k in eqs. (2)-(3)."""

    alpha: float = 100.0  # paper
    beta: float = 100.0  # paper
    mu: float = 1.0  # chosen: unit amplitude
    omega: float = 3.0 * _PI  # chosen: ~2 Hz once locked with k = 2
    coupling: float = 2.0  # chosen


def locked_step_frequency(omega: float, coupling: float, mu: float, phases) -> float:
    """The step frequency (Hz) of the locked network, in closed form (float64, host).

    On the locked cycle (r = mu, angle_j = angle_i + phi_i - phi_j) the coupling turns oscillator i at
    omega + (k / mu) sum_j g(angle_j), g(a) = cos a (cos a + sin a), and a cycle lasts the integral of
    d angle over that rate. It neglects the radius' +-3 % ripple: 0.4997 s against the 0.501 s of the
    integrated equations for the tripod, 0.4377 s against 0.4355 s for the tetrapod, 1.1 % apart at
    omega = 2 pi (tests/robot/test_robot_defaults.py). Mean over the legs (equal for the tables in GAIT_PHASES).
    """
    angle = np.linspace(0.0, 2.0 * math.pi, 4096, endpoint=False)
    phi = np.asarray(phases, dtype=np.float64)
    periods = []
    for i in range(len(phi)):
        a = angle[:, None] + phi[i] - np.delete(phi, i)[None, :]
        rate = omega + coupling / mu * np.sum(np.cos(a) * (np.cos(a) + np.sin(a)), axis=1)
        if rate.min() <= 0:
            raise ValueError(f"cpg: omega {omega} and coupling {coupling} do not make a locked forward cycle")
        periods.append(2.0 * math.pi * float(np.mean(1.0 / rate)))
    return 1.0 / float(np.mean(periods))


_vec6 = wp.types.vector(length=NUM_LEGS, dtype=wp.float32)


@wp.func
def _hopf_env_step(
    x: wp.array2d(dtype=wp.float32),
    y: wp.array2d(dtype=wp.float32),
    phases: wp.array2d(dtype=wp.float32),
    e: int,
    alpha: wp.float32,
    beta: wp.float32,
    mu: wp.float32,
    omega: wp.float32,
    k: wp.float32,
    dt: wp.float32,
):
    """One Euler step of env ``e``'s six oscillators, in place (the body of both step kernels)."""
    # Pass 1: the coupling only sees (x_j + y_j) / r_j, so cache that for all legs
    # before anything is written. Each leg's update then needs just its own x_i, y_i.
    s = _vec6()
    ph = _vec6()  # env e's phase table
    for j in range(NUM_LEGS):
        xj = x[e, j]
        yj = y[e, j]
        rj = wp.max(wp.sqrt(xj * xj + yj * yj), wp.float32(R_EPS))
        s[j] = (xj + yj) / rj
        ph[j] = phases[e, j]
    mu2 = mu * mu
    for i in range(NUM_LEGS):
        xi = x[e, i]
        yi = y[e, i]
        phi_i = ph[i]
        cx = wp.float32(0.0)
        cy = wp.float32(0.0)
        for j in range(NUM_LEGS):
            if j != i:
                th = phi_i - ph[j]
                cx = cx - wp.sin(th) * s[j]
                cy = cy + wp.cos(th) * s[j]
        g = mu2 - (xi * xi + yi * yi)
        dx = alpha * g * xi - omega * yi - k * cx
        dy = beta * g * yi + omega * xi + k * cy
        x[e, i] = xi + dt * dx
        y[e, i] = yi + dt * dy


@wp.kernel
def hopf_cpg_step(
    x: wp.array2d(dtype=wp.float32),
    y: wp.array2d(dtype=wp.float32),
    phases: wp.array2d(dtype=wp.float32),
    alpha: wp.float32,
    beta: wp.float32,
    mu: wp.float32,
    omega: wp.float32,
    k: wp.float32,
    dt: wp.float32,
):
    """One Euler step, in place; one thread per env; the same omega for every env."""
    e = wp.tid()
    _hopf_env_step(x, y, phases, e, alpha, beta, mu, omega, k, dt)


@wp.kernel
def hopf_cpg_step_scaled(
    x: wp.array2d(dtype=wp.float32),
    y: wp.array2d(dtype=wp.float32),
    phases: wp.array2d(dtype=wp.float32),
    omega_scale: wp.array(dtype=wp.float32),
    alpha: wp.float32,
    beta: wp.float32,
    mu: wp.float32,
    omega: wp.float32,
    k: wp.float32,
    dt: wp.float32,
):
    """As ``hopf_cpg_step`` with env e's omega = omega * omega_scale[e] (a policy sets the frequency)."""
    e = wp.tid()
    _hopf_env_step(x, y, phases, e, alpha, beta, mu, omega * omega_scale[e], k, dt)


@wp.kernel
def hopf_gait_blend(
    phase_from: wp.array2d(dtype=wp.float32),
    phase_to: wp.array2d(dtype=wp.float32),
    progress: wp.array(dtype=wp.float32),
    rate: wp.float32,
    phases: wp.array2d(dtype=wp.float32),
):
    """Advance env e's gait blend by ``rate`` (dt / transition time) and write the table the coupling
    reads: phases = from + s (to - from), s = min(progress + rate, 1). Idempotent once s = 1."""
    e = wp.tid()
    s = wp.min(progress[e] + rate, wp.float32(1.0))
    progress[e] = s
    for i in range(NUM_LEGS):
        a = phase_from[e, i]
        phases[e, i] = a + s * (phase_to[e, i] - a)


@wp.kernel
def hopf_gait_settle(
    reset_mask: wp.array(dtype=wp.int32),
    phase_from: wp.array2d(dtype=wp.float32),
    phase_to: wp.array2d(dtype=wp.float32),
    progress: wp.array(dtype=wp.float32),
    phases: wp.array2d(dtype=wp.float32),
):
    """End the masked envs' blends at once: their table becomes phase_to (a reset starts in the new gait)."""
    e = wp.tid()
    if reset_mask[e] != 0:
        progress[e] = wp.float32(1.0)
        for i in range(NUM_LEGS):
            b = phase_to[e, i]
            phase_from[e, i] = b
            phases[e, i] = b


@wp.kernel
def hopf_cpg_reset(
    x: wp.array2d(dtype=wp.float32),
    y: wp.array2d(dtype=wp.float32),
    reset_mask: wp.array(dtype=wp.int32),
    phase0: wp.array(dtype=wp.float32),
    phases: wp.array2d(dtype=wp.float32),
    mu: wp.float32,
):
    """Put masked envs on the limit circle at angle phase0[e] - phi_ei (phi is a lag); others untouched."""
    e, i = wp.tid()
    if reset_mask[e] != 0:
        a = phase0[e] - phases[e, i]
        x[e, i] = mu * wp.cos(a)
        y[e, i] = mu * wp.sin(a)


def cpg_step(
    x: wp.array2d,
    y: wp.array2d,
    phases: wp.array2d,
    params: CPGParams,
    dt: float,
    omega_scale: wp.array | None = None,
) -> None:
    """Advance every env's CPG by one Euler step of ``dt``, in place.

    In place, with no allocation and no host sync, so the launch can sit inside a captured
    CUDA/CPU graph. ``phases`` (float32, (N, 6)) is env e's table in row e, read at every replay;
    ``params`` and ``dt`` are baked in at capture time; ``omega_scale`` (float32, N),
    when given, is read at every replay: env e runs at omega * omega_scale[e]. Without it the
    kernel is the plain one, so the fixed-frequency tasks compute exactly what they always did.
    """
    n = x.shape[0]
    p = params
    if omega_scale is None:
        wp.launch(hopf_cpg_step, dim=n, inputs=[x, y, phases, p.alpha, p.beta, p.mu, p.omega, p.coupling, dt],
                  device=x.device)
    else:
        wp.launch(hopf_cpg_step_scaled, dim=n,
                  inputs=[x, y, phases, omega_scale, p.alpha, p.beta, p.mu, p.omega, p.coupling, dt], device=x.device)


def cpg_reset(
    x: wp.array2d,
    y: wp.array2d,
    reset_mask: wp.array,
    phase0: wp.array,
    phases: wp.array2d,
    mu: float,
) -> None:
    """Reset the envs where ``reset_mask`` (int32, N) is nonzero to the phase pattern ``phases``.

    Works on a device mask rather than an index list so that the number of resets need not
    reach the host (graph friendly). ``phase0`` (float32, N) is a per-env global phase offset.
    """
    n = x.shape[0]
    wp.launch(
        hopf_cpg_reset,
        dim=(n, NUM_LEGS),
        inputs=[x, y, reset_mask, phase0, phases, mu],
        device=x.device,
    )


def gait_blend(phase_from: wp.array2d, phase_to: wp.array2d, progress: wp.array, rate: float,
               phases: wp.array2d) -> None:
    """One blend step of every env's phase table (``hopf_gait_blend``), in place, graph friendly.

    ``rate`` is the fraction of the transition one step covers (dt / cpg.gait_transition_s; >= 1 for a
    raw switch). It is baked in at capture time; the tables and ``progress`` are read at every replay.
    """
    wp.launch(hopf_gait_blend, dim=phases.shape[0], inputs=[phase_from, phase_to, progress, rate, phases],
              device=phases.device)


def gait_settle(reset_mask: wp.array, phase_from: wp.array2d, phase_to: wp.array2d, progress: wp.array,
                phases: wp.array2d) -> None:
    """Finish the blends of the envs where ``reset_mask`` (int32, N) is nonzero (``hopf_gait_settle``)."""
    wp.launch(hopf_gait_settle, dim=phases.shape[0], inputs=[reset_mask, phase_from, phase_to, progress, phases],
              device=phases.device)


def phase_table(table, n: int, device) -> wp.array2d:
    """A float32 (n, 6) per-env phase table with every row ``table`` (6 lags, rad)."""
    row = np.asarray(table, np.float32).reshape(NUM_LEGS)
    return wp.array(np.tile(row, (n, 1)), dtype=wp.float32, device=device)
