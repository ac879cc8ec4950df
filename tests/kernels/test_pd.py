"""PD torque on Newton's flat joint arrays, with per-world gain and strength scales, vs a float64 NumPy reference."""

import numpy as np
import pytest
import warp as wp

from hexwarp.kernels.pd import pd_torque

N = 64
NJ = 18
SENTINEL = 12345.0


@pytest.mark.parametrize(
    "layout",
    [(25, 7, 24, 6), (31, 9, 27, 7)],  # hexapod layout, and a padded one to prove the ints are used
    ids=["hexapod", "padded"],
)
def test_pd_matches_reference(device, layout):
    cs, co, ds, do = layout
    rng = np.random.default_rng(0)
    joint_q = rng.uniform(-3, 3, N * cs).astype(np.float32)
    joint_qd = rng.uniform(-20, 20, N * ds).astype(np.float32)
    q_target = rng.uniform(-3, 3, (N, NJ)).astype(np.float32)
    kp = rng.uniform(5, 60, NJ).astype(np.float32)
    kd = rng.uniform(0.1, 2, NJ).astype(np.float32)
    limit = rng.uniform(1, 10, NJ).astype(np.float32)
    scale = rng.uniform(0.5, 1.5, (N, 3)).astype(np.float32)  # per world: kp scale, kd scale, strength
    scale[0] = 1.0  # one world with the plain law

    q_idx = np.arange(N)[:, None] * cs + co + np.arange(NJ)[None, :]
    d_idx = np.arange(N)[:, None] * ds + do + np.arange(NJ)[None, :]
    q = joint_q[q_idx].astype(np.float64)
    qd = joint_qd[d_idx].astype(np.float64)
    s = scale.astype(np.float64)
    lim_ref = s[:, 2:3] * limit
    tau_ref = np.clip(s[:, 2:3] * (kp * s[:, 0:1] * (q_target.astype(np.float64) - q) - kd * s[:, 1:2] * qd),
                      -lim_ref, lim_ref)
    assert (np.abs(tau_ref) == lim_ref).any() and (np.abs(tau_ref) < lim_ref).any()  # both regimes hit
    plain = np.clip(kp * (q_target[0].astype(np.float64) - q[0]) - kd * qd[0], -limit, limit)
    np.testing.assert_array_equal(tau_ref[0], plain)

    other = np.ones(N * ds, bool)
    other[d_idx.ravel()] = False  # free-joint (and padding) dofs

    wq = wp.array(joint_q, dtype=wp.float32, device=device)
    wqd = wp.array(joint_qd, dtype=wp.float32, device=device)
    wqt = wp.array(q_target, dtype=wp.float32, device=device)
    wkp, wkd, wlim, wscale = (wp.array(a, dtype=wp.float32, device=device) for a in (kp, kd, limit, scale))
    torque = wp.empty((N, NJ), dtype=wp.float32, device=device)
    for poison in (np.nan, np.inf):
        jf0 = np.full(N * ds, poison, np.float32)
        jf0[other] = SENTINEL
        joint_f = wp.array(jf0, dtype=wp.float32, device=device)
        torque.fill_(poison)
        pd_torque(wq, wqd, wqt, wkp, wkd, wlim, wscale, joint_f, torque, cs, co, ds, do)
        jf, tau = joint_f.numpy(), torque.numpy()
        np.testing.assert_allclose(tau, tau_ref, rtol=1e-6, atol=1e-5)
        np.testing.assert_array_equal(jf[d_idx], tau)  # same value in both outputs
        assert np.all(np.abs(tau) <= lim_ref * (1 + 1e-6))
        assert np.all(jf[other] == SENTINEL)  # free-joint entries untouched
    # inputs are read-only
    np.testing.assert_array_equal(wq.numpy(), joint_q)
    np.testing.assert_array_equal(wqd.numpy(), joint_qd)


def test_chain_is_graph_capturable(device):
    """CPG -> mapping -> IK -> PD captured once and replayed equals the same launches run eagerly.

    Checks that no launcher syncs or allocates, and that the in-place CPG state advances on
    every replay.
    """
    import math

    from hexwarp.kernels import (
        TRIPOD_PHASES,
        CPGParams,
        LegGeometry,
        cpg_step,
        foot_mapping,
        inverse_kinematics,
        phase_table,
    )

    n = 8
    geom = LegGeometry.reference()
    psi = np.asarray(geom.mount_yaw)
    nominal = np.stack([0.28 * np.cos(psi), 0.28 * np.sin(psi), np.full(6, -0.18)], axis=1).astype(np.float32)
    rng = np.random.default_rng(4)
    x0 = rng.uniform(-1, 1, (n, 6)).astype(np.float32)
    y0 = rng.uniform(-1, 1, (n, 6)).astype(np.float32)
    jq0 = rng.uniform(-0.5, 0.5, n * 25).astype(np.float32)
    jqd0 = rng.uniform(-1, 1, n * 24).astype(np.float32)
    scale0 = rng.uniform(0.8, 1.2, (n, 3)).astype(np.float32)

    def make():
        f32 = lambda a: wp.array(np.asarray(a, np.float32), dtype=wp.float32, device=device)  # noqa: E731
        b = dict(
            x=f32(x0), y=f32(y0), phases=phase_table(TRIPOD_PHASES, n, device),
            k1=f32(np.full((n, 6), 0.06)), d_step=f32(np.full(n, 0.05)), phi=f32(np.full(n, 0.3)),
            nominal=wp.array(nominal, dtype=wp.vec3, device=device),
            targets=wp.zeros((n, 6), dtype=wp.vec3, device=device),
            geom=geom.to_warp(device), lo=f32(np.tile([-1.0, -1.5, 0.0], 6)), hi=f32(np.tile([1.0, 1.5, 2.7], 6)),
            q_target=wp.zeros((n, 18), dtype=wp.float32, device=device),
            jq=f32(jq0), jqd=f32(jqd0), kp=f32(np.full(18, 20.0)), kd=f32(np.full(18, 0.5)), lim=f32(np.full(18, 3.0)),
            scale=f32(scale0),
            jf=wp.zeros(n * 24, dtype=wp.float32, device=device),
            tau=wp.zeros((n, 18), dtype=wp.float32, device=device),
        )  # fmt: skip
        return b

    def chain(b):
        for _ in range(5):
            cpg_step(b["x"], b["y"], b["phases"], CPGParams(), 1e-3)
        foot_mapping(b["x"], b["y"], b["k1"], b["d_step"], b["phi"], 0.01, b["nominal"], b["targets"])
        inverse_kinematics(b["targets"], b["geom"], b["lo"], b["hi"], b["q_target"])
        pd_torque(b["jq"], b["jqd"], b["q_target"], b["kp"], b["kd"], b["lim"], b["scale"], b["jf"], b["tau"])

    eager, graphed = make(), make()
    chain(eager)  # also compiles everything before the capture
    chain(eager)
    chain(eager)
    with wp.ScopedCapture(device=device) as cap:
        chain(graphed)
    wp.capture_launch(cap.graph)
    wp.capture_launch(cap.graph)
    wp.capture_launch(cap.graph)
    for key in ("x", "y", "targets", "q_target", "jf", "tau"):
        np.testing.assert_array_equal(graphed[key].numpy(), eager[key].numpy(), err_msg=key)
    assert math.isfinite(float(np.abs(eager["tau"].numpy()).max()))
