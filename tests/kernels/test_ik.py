"""Leg FK/IK kernels vs float64 NumPy references, round trips and the out-of-workspace cases."""

import math

import numpy as np
import pytest
import warp as wp

from hexwarp.kernels.ik import IK_EPS, LegGeometry, forward_kinematics, inverse_kinematics

N = 64
GEOM = LegGeometry.reference()
PSI = np.asarray(GEOM.mount_yaw)
LC, LF, LT = 0.06, 0.20, 0.26
Q_LO = np.tile([-1.0, -1.5, 0.0], 6)
Q_HI = np.tile([1.0, 1.5, 2.7], 6)
# the limits as the kernel sees them (float32 2.7 > float64 2.7)
Q_LO32 = Q_LO.astype(np.float32).astype(np.float64)
Q_HI32 = Q_HI.astype(np.float32).astype(np.float64)


def ref_fk(q):
    """q (..., 18) -> feet (..., 6, 3), float64."""
    q = np.asarray(q, np.float64).reshape(*np.shape(q)[:-1], 6, 3)
    q0, q1, q2 = q[..., 0], q[..., 1], q[..., 2]
    rho = LC + LF * np.cos(q1) + LT * np.cos(q1 + q2)
    z = -(LF * np.sin(q1) + LT * np.sin(q1 + q2))
    a = PSI + q0
    return np.stack([rho * np.cos(a), rho * np.sin(a), z], axis=-1)


def ref_ik(p):
    """float64 version of the documented IK (coxa clamp, plane projection, reach clamp, limits)."""
    return ref_ik_clamped(p)[0]


def ref_ik_clamped(p):
    """(ref_ik(p), clamped (..., 6) bool): which targets the documented IK could not reach exactly."""
    p = np.asarray(p, np.float64)
    out = np.zeros(p.shape[:-1] + (3,))
    clamped = np.ones(p.shape[:-1], bool)
    lo = Q_LO.reshape(6, 3)
    hi = Q_HI.reshape(6, 3)
    for idx in np.ndindex(p.shape[:-1]):
        leg = idx[-1]
        x, y, z = p[idx]
        if not np.all(np.isfinite(p[idx])):
            q = np.zeros(3)
        else:
            q0 = 0.0
            if abs(x) + abs(y) > 1e-9:
                q0 = math.atan2(math.sin(math.atan2(y, x) - PSI[leg]), math.cos(math.atan2(y, x) - PSI[leg]))
            hit = lo[leg, 0] <= q0 <= hi[leg, 0]
            q0 = min(max(q0, lo[leg, 0]), hi[leg, 0])
            a = PSI[leg] + q0
            rp = x * math.cos(a) + y * math.sin(a) - LC
            zz = -z
            dmin, dmax = abs(LF - LT) + IK_EPS, LF + LT - IK_EPS
            d = math.hypot(rp, zz)
            hit = hit and dmin <= d <= dmax
            if d < 1e-9:
                rp, zz, d = dmin, 0.0, dmin
            dc = min(max(d, dmin), dmax)
            rp, zz = rp * dc / d, zz * dc / d
            c2 = (dc * dc - LF * LF - LT * LT) / (2 * LF * LT)
            q2 = math.acos(min(max(c2, -1.0), 1.0))
            q1 = math.atan2(zz, rp) - math.atan2(LT * math.sin(q2), LF + LT * math.cos(q2))
            q1 = math.atan2(math.sin(q1), math.cos(q1))
            q = np.array([q0, q1, q2])
            clamped[idx] = not (hit and np.all((q >= lo[leg]) & (q <= hi[leg])))
        out[idx] = np.clip(q, lo[leg], hi[leg])
    return out.reshape(*p.shape[:-2], 18), clamped


def sample_reachable_q(rng, n):
    """Random q within limits (tibia in [0.05, 2.6]) whose foot is outside the coxa axis."""
    q = np.empty((n, 18))
    lo = np.tile([-1.0, -1.5, 0.05], 6)
    hi = np.tile([1.0, 1.5, 2.6], 6)
    for k in range(18):
        q[:, k] = rng.uniform(lo[k], hi[k], n)
    # resample legs whose foot ends up behind or on the coxa axis (rho <= 0.02): IK picks q0
    # from the foot azimuth, so those are a different (out-of-limit) solution, not a miss
    for _ in range(100):
        qq = q.reshape(n, 6, 3)
        rho = LC + LF * np.cos(qq[..., 1]) + LT * np.cos(qq[..., 1] + qq[..., 2])
        bad = rho <= 0.02
        if not bad.any():
            break
        for c in range(3):
            qq[..., c][bad] = rng.uniform(lo[c], hi[c], bad.sum())
    return q


def _setup(device):
    g = GEOM.to_warp(device)
    lo = wp.array(Q_LO.astype(np.float32), dtype=wp.float32, device=device)
    hi = wp.array(Q_HI.astype(np.float32), dtype=wp.float32, device=device)
    return g, lo, hi


def run_ik(targets, device):
    return run_ik_counted(targets, device)[0]


def run_ik_counted(targets, device):
    """(q, clamped targets per world) from the kernel; the counter adds to what it holds (here 5)."""
    g, lo, hi = _setup(device)
    n = targets.shape[0]
    t = wp.array(np.asarray(targets, np.float32), dtype=wp.vec3, device=device)
    q = wp.empty((n, 18), dtype=wp.float32, device=device)
    results = []
    for poison in (np.nan, np.inf):
        q.fill_(poison)
        inverse_kinematics(t, g, lo, hi, q)
        results.append(q.numpy())
    assert np.array_equal(results[0], results[1])
    counts = wp.full(n, 5, dtype=wp.int32, device=device)
    inverse_kinematics(t, g, lo, hi, q, counts)
    assert np.array_equal(q.numpy(), results[0]), "counting changes the angles"
    return results[0].astype(np.float64), counts.numpy() - 5


def run_fk(q, device):
    g, _, _ = _setup(device)
    wq = wp.array(np.asarray(q, np.float32), dtype=wp.float32, device=device)
    feet = wp.empty((q.shape[0], 6), dtype=wp.vec3, device=device)
    results = []
    for poison in (np.nan, np.inf):
        feet.fill_(wp.vec3(poison, poison, poison))
        forward_kinematics(wq, g, feet)
        results.append(feet.numpy())
    assert np.array_equal(results[0], results[1])
    assert forward_kinematics(wq, g).shape == (q.shape[0], 6)  # allocating form
    return results[0].astype(np.float64)


def test_fk_matches_reference(device):
    rng = np.random.default_rng(0)
    q = rng.uniform(-3, 3, (N, 18)).astype(np.float32)
    np.testing.assert_allclose(run_fk(q, device), ref_fk(q), atol=1e-6)


def test_fk_reference_geometry():
    # straight out, then femur +90 deg points the leg straight down (positive pitch = down)
    q = np.zeros((1, 18))
    np.testing.assert_allclose(ref_fk(q)[0, 5], [(LC + LF + LT) * math.cos(math.pi / 4)] * 2 + [0.0], atol=1e-12)
    q[0, 1] = math.pi / 2
    np.testing.assert_allclose(ref_fk(q)[0, 0], [LC * math.cos(-math.pi / 4), LC * math.sin(-math.pi / 4), -LF - LT])


def test_ik_matches_reference(device):
    rng = np.random.default_rng(1)
    # a box around and well beyond the workspace, in every leg's hip frame
    p = rng.uniform(-0.7, 0.7, (N, 6, 3))
    np.testing.assert_allclose(run_ik(p, device), ref_ik(p), atol=3e-5)


def test_fk_ik_round_trip(device):
    rng = np.random.default_rng(2)
    q = sample_reachable_q(rng, N)
    p = ref_fk(q).astype(np.float32)
    q_ik = run_ik(p, device)
    assert np.all(q_ik >= Q_LO32) and np.all(q_ik <= Q_HI32)
    # FK(IK(p)) = p
    err = np.linalg.norm(ref_fk(q_ik) - p.astype(np.float64), axis=-1)
    assert err.max() < 1e-5, f"FK(IK(p)) error {err.max():.2e} m"
    # IK(FK(q)) = q (unique: knee branch q2 >= 0, coxa from the azimuth)
    np.testing.assert_allclose(q_ik, q, atol=1e-4)
    # and the Warp FK agrees on the same angles
    np.testing.assert_allclose(run_fk(q_ik, device), ref_fk(q_ik), atol=1e-6)


def test_nominal_pose_is_reachable(device):
    nom = np.stack([0.28 * np.cos(PSI), 0.28 * np.sin(PSI), np.full(6, -0.18)], axis=1)[None]
    q = run_ik(nom, device)
    assert np.linalg.norm(ref_fk(q) - nom, axis=-1).max() < 1e-5
    np.testing.assert_allclose(q.reshape(6, 3)[:, 0], 0.0, atol=1e-6)  # straight out along psi


@pytest.mark.parametrize(
    "bad",
    [
        (np.nan, 0.1, -0.1),
        (0.1, np.nan, -0.1),
        (0.1, 0.1, np.nan),
        (np.inf, 0.0, 0.0),
        (-np.inf, 1.0, np.inf),
        (0.0, 0.0, 0.0),  # coxa joint: azimuth undefined
        (1e30, 1e30, -1e30),
        (3e38, -3e38, 3e38),
        (1e-12, -1e-12, 0.0),
        (0.0, 0.0, -5.0),  # straight below the coxa axis
        (0.0, 0.0, 5.0),
    ],
)
def test_unreachable_targets_are_finite_and_in_limits(device, bad):
    p = np.tile(np.asarray(bad, np.float64), (2, 6, 1))
    # the femur joint itself (d = 0) in leg 0's plane for the second env
    p[1, 0] = [LC * math.cos(PSI[0]), LC * math.sin(PSI[0]), 0.0]
    with np.errstate(invalid="ignore", over="ignore"):
        q = run_ik(p.astype(np.float32), device)
    assert np.isfinite(q).all()
    assert np.all(q >= Q_LO32) and np.all(q <= Q_HI32)
    if not np.all(np.isfinite(np.asarray(bad, np.float32))):
        np.testing.assert_array_equal(q[0], np.clip(0.0, Q_LO32, Q_HI32))  # documented fallback


def test_far_target_points_the_leg_at_it(device):
    rng = np.random.default_rng(3)
    az = rng.uniform(-0.8, 0.8, (N, 6))  # relative to psi, inside the coxa limits
    el = rng.uniform(-1.2, 1.2, (N, 6))  # downward pitch of the stretched leg, inside femur limits
    dist = rng.uniform(1.0, 10.0, (N, 6))
    a = PSI + az
    femur_joint = np.stack([LC * np.cos(a), LC * np.sin(a), np.zeros_like(a)], axis=-1)
    u = np.stack([np.cos(el) * np.cos(a), np.cos(el) * np.sin(a), -np.sin(el)], axis=-1)
    p = femur_joint + dist[..., None] * u
    q = run_ik(p, device)
    foot = ref_fk(q)
    v = foot - femur_joint
    reach = np.linalg.norm(v, axis=-1)
    np.testing.assert_allclose(reach, LF + LT - IK_EPS, atol=2e-6)  # stretched, clamped to the limit
    cos_angle = np.sum(v * u, axis=-1) / reach
    assert np.all(cos_angle > 1 - 1e-6), f"min cos {cos_angle.min()}"
    np.testing.assert_allclose(q.reshape(N, 6, 3)[..., 0], az, atol=1e-5)


def test_target_past_coxa_limit_clamps_coxa(device):
    # far out at +/-90 deg from the mount direction: coxa sits on its limit, leg in that plane
    a = PSI + np.array([1.5, -1.5, 1.5, -1.5, 1.5, -1.5])
    p = np.stack([0.3 * np.cos(a), 0.3 * np.sin(a), np.full(6, -0.15)], axis=-1)[None]
    q = run_ik(p, device).reshape(6, 3)
    np.testing.assert_allclose(q[:, 0], np.tile([1.0, -1.0], 3), atol=1e-6)


# ----------------------------------------------------------------------- other joint conventions
def _signed_geometry(rng):
    """The reference leg with random axis signs and zero-angle offsets (canonical = sign * q + offset), and
    robot limits that map onto the reference limits, so the reference IK stays the float64 answer."""
    sign = rng.choice([-1.0, 1.0], 18)
    offset = np.tile([0.0, 0.3, math.pi / 2], 6) * rng.choice([-1.0, 1.0], 18)
    lo = np.where(sign > 0, Q_LO - offset, -(Q_HI - offset))
    hi = np.where(sign > 0, Q_HI - offset, -(Q_LO - offset))
    g = LegGeometry(GEOM.mount_yaw, GEOM.coxa, GEOM.femur, GEOM.tibia, tuple(sign), tuple(offset))
    return g, sign, offset, lo, hi


def test_signed_and_offset_joints_match_the_reference(device):
    rng = np.random.default_rng(5)
    g, sign, offset, lo, hi = _signed_geometry(rng)
    gw = g.to_warp(device)
    p = rng.uniform(-0.7, 0.7, (N, 6, 3))
    t = wp.array(p.astype(np.float32), dtype=wp.vec3, device=device)
    q = wp.empty((N, 18), dtype=wp.float32, device=device)
    inverse_kinematics(t, gw, wp.array(lo.astype(np.float32), dtype=wp.float32, device=device),
                       wp.array(hi.astype(np.float32), dtype=wp.float32, device=device), q)
    q_robot = q.numpy().astype(np.float64)
    assert np.all(q_robot >= lo - 1e-5) and np.all(q_robot <= hi + 1e-5), "outside the robot's own limits"
    np.testing.assert_allclose(sign * q_robot + offset, ref_ik(p), atol=5e-5)
    # FK takes the robot's angles too
    feet = forward_kinematics(wp.array(q_robot.astype(np.float32), dtype=wp.float32, device=device), gw).numpy()
    np.testing.assert_allclose(feet, ref_fk(sign * q_robot + offset), atol=2e-6)


def test_signs_must_be_unit():
    with pytest.raises(ValueError, match="sign"):
        LegGeometry(GEOM.mount_yaw, GEOM.coxa, GEOM.femur, GEOM.tibia, (2.0,) * 18, (0.0,) * 18)


# ----------------------------------------------------------------------- the clamp counter
def test_clamp_counter_matches_the_reference_per_world(device):
    rng = np.random.default_rng(1)
    p = rng.uniform(-0.7, 0.7, (N, 6, 3))  # the box of test_ik_matches_reference: both kinds of target
    _, counts = run_ik_counted(p, device)
    _, clamped = ref_ik_clamped(p)
    assert 0 < clamped.sum() < clamped.size
    np.testing.assert_array_equal(counts, clamped.sum(axis=1))


def test_reachable_targets_count_nothing(device):
    rng = np.random.default_rng(2)
    q = sample_reachable_q(rng, N)
    q.reshape(N, 6, 3)[..., 1] *= 0.98  # femur off its limits: FK(IK) rounding must not land on one
    _, counts = run_ik_counted(ref_fk(q).astype(np.float32), device)
    np.testing.assert_array_equal(counts, 0)


def test_unreachable_and_nonfinite_targets_are_counted_per_world(device):
    nom = np.stack([0.28 * np.cos(PSI), 0.28 * np.sin(PSI), np.full(6, -0.18)], axis=1)
    p = np.tile(nom, (5, 1, 1))
    p[1, 2] *= 10.0  # one leg out of reach
    p[2, :, 2] = np.nan  # all six legs NaN
    p[3, 0] = [np.inf, 0.0, 0.0]
    p[3, 4] = [0.0, 0.0, 0.0]  # at the coxa joint: closer than the leg folds
    p[4, 1] = [0.3 * math.cos(PSI[1] + 1.5), 0.3 * math.sin(PSI[1] + 1.5), -0.15]  # past the coxa limit
    with np.errstate(invalid="ignore"):
        _, counts = run_ik_counted(p.astype(np.float32), device)
        _, clamped = ref_ik_clamped(p)
    np.testing.assert_array_equal(counts, [0, 1, 6, 2, 1])
    np.testing.assert_array_equal(clamped.sum(axis=1), counts)
