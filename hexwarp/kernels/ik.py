"""Closed-form leg kinematics (coxa yaw, femur pitch, tibia pitch), one thread per (env, leg).

Frames: each leg's hip frame is axis-aligned with the body (x fwd, y left, z up) and has its
origin at the coxa joint. The coxa joint frame is the hip frame yawed by the mount angle psi.
Joint axes are coxa +z, femur +y, tibia +y. The femur joint is at (Lc, 0, 0) in the coxa
frame, the tibia joint at (Lf, 0, 0) in the femur frame, and the foot centre at (Lt, 0, 0)
in the tibia frame. With all angles 0 the leg sticks straight out horizontally. A positive
femur/tibia angle pitches the link DOWN (a +y rotation maps x to -z).

    rho = Lc + Lf cos q1 + Lt cos(q1 + q2);  z = -(Lf sin q1 + Lt sin(q1 + q2))
    x = rho cos(psi + q0);                   y = rho sin(psi + q0)

IK solves q0 from the target's azimuth, then a planar two-link problem on (rho', -z) with
rho' = horizontal reach - Lc. The knee branch is fixed to q2 >= 0 (femur up, tibia down):
cos q2 = (d^2 - Lf^2 - Lt^2) / (2 Lf Lt), evaluated as q2 = 2 atan2(sqrt(1 - c), sqrt(1 + c)) with
1 -/+ c factored, which keeps float32 accurate near full extension and full fold, and
q1 = atan2(-z, rho') - atan2(Lt sin q2, Lf + Lt cos q2).
Reachable targets whose foot lies outside the coxa axis (rho > 0) are hit exactly
(round-trip error < 1e-5 m in float32). Other inputs are handled like this, chosen so the
output is always finite and inside the joint limits:

* Coxa: q0 = wrap(atan2(y, x) - psi) is clamped to its limits FIRST. The target is then
  projected onto the clamped leg plane, so the planar solve finds the nearest point the
  leg can reach in the plane it can actually reach.
* Reach: the planar distance d is clamped into [|Lf - Lt| + IK_EPS, Lf + Lt - IK_EPS]
  by scaling (rho', z) along their own direction. A far target gives a leg stretched
  straight at it.
* Degenerate: if x = y = 0, the azimuth is undefined and q0 = 0 (neutral yaw). If
  d is about 0 (target at the femur joint), the direction defaults to straight out (+rho').
* Non-finite: if the target has a NaN or inf component, or any intermediate angle is not
  finite, the leg falls back to q = (0, 0, 0) (leg straight out), clamped to the limits.
  This makes a bad policy action visible as a stiff, extended leg instead of NaNs in
  the physics.
* Finally every angle is clamped to q_lower/q_upper.

A target is *clamped* when any of these changed the answer (the foot will not reach it): a
non-finite target or angle, the coxa or a final angle held at its limit, or the planar distance
outside [dmin, dmax] (the femur-joint case included). ``inverse_kinematics`` can count them per
world, so a policy that drives feet out of reach shows in the logs instead of only in the gait.

Robots whose joints follow other conventions (negated axes, a tibia that points down at angle 0)
give per-joint signs and offsets: the robot's angle q and the planar model's angle above relate as
canonical = sign * q + offset (hexwarp.robot measures both from the URDF). The kernels take and
return the robot's angles and limits; with signs 1 and offsets 0 (the default) nothing changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import warp as wp

__all__ = [
    "IK_EPS",
    "LegGeometry",
    "LegGeometryWarp",
    "wrap_to_pi",
    "leg_fk",
    "leg_ik",
    "leg_ik_clamped",
    "leg_fk_kernel",
    "leg_ik_kernel",
    "forward_kinematics",
    "inverse_kinematics",
]

IK_EPS = 1.0e-5  # m, margin kept from full extension / full fold
_TINY = 1.0e-9


@wp.struct
class LegGeometryWarp:
    """Per-leg geometry on device: four float32 arrays of 6 (legs RF..LF), sign and offset of 18."""

    mount_yaw: wp.array(dtype=wp.float32)
    coxa: wp.array(dtype=wp.float32)
    femur: wp.array(dtype=wp.float32)
    tibia: wp.array(dtype=wp.float32)
    sign: wp.array(dtype=wp.float32)
    offset: wp.array(dtype=wp.float32)


@dataclass(frozen=True)
class LegGeometry:
    """Host-side leg geometry, tuples of 6 in leg order RF, RM, RB, LB, LM, LF (rad, m)."""

    mount_yaw: tuple[float, ...]
    coxa: tuple[float, ...]
    femur: tuple[float, ...]
    tibia: tuple[float, ...]
    # per joint (18, leg-major): canonical angle = sign * robot angle + offset (module docstring)
    sign: tuple[float, ...] = (1.0,) * 18
    offset: tuple[float, ...] = (0.0,) * 18

    def __post_init__(self) -> None:
        for name in ("mount_yaw", "coxa", "femur", "tibia"):
            if len(getattr(self, name)) != 6:
                raise ValueError(f"LegGeometry.{name} needs 6 values (one per leg)")
        for name in ("sign", "offset"):
            if len(getattr(self, name)) != 18:
                raise ValueError(f"LegGeometry.{name} needs 18 values (one per joint)")
        if any(s not in (1.0, -1.0) for s in self.sign):
            raise ValueError(f"LegGeometry.sign = {self.sign}: each must be 1 or -1")

    @classmethod
    def reference(cls) -> "LegGeometry":
        """The integrator's robot: Lc = 0.06, Lf = 0.20, Lt = 0.26 m, psi = -pi/4 .. pi/4."""
        p = math.pi
        return cls(
            mount_yaw=(-p / 4, -p / 2, -3 * p / 4, 3 * p / 4, p / 2, p / 4),
            coxa=(0.06,) * 6,
            femur=(0.20,) * 6,
            tibia=(0.26,) * 6,
        )

    def to_warp(self, device=None) -> LegGeometryWarp:
        """Upload as a ``LegGeometryWarp`` struct (pass it straight to the kernels)."""
        g = LegGeometryWarp()
        g.mount_yaw = wp.array(np.asarray(self.mount_yaw, np.float32), dtype=wp.float32, device=device)
        g.coxa = wp.array(np.asarray(self.coxa, np.float32), dtype=wp.float32, device=device)
        g.femur = wp.array(np.asarray(self.femur, np.float32), dtype=wp.float32, device=device)
        g.tibia = wp.array(np.asarray(self.tibia, np.float32), dtype=wp.float32, device=device)
        g.sign = wp.array(np.asarray(self.sign, np.float32), dtype=wp.float32, device=device)
        g.offset = wp.array(np.asarray(self.offset, np.float32), dtype=wp.float32, device=device)
        return g


@wp.func
def wrap_to_pi(a: wp.float32) -> wp.float32:
    return wp.atan2(wp.sin(a), wp.cos(a))


@wp.func
def leg_fk(
    q0: wp.float32, q1: wp.float32, q2: wp.float32, psi: wp.float32, lc: wp.float32, lf: wp.float32, lt: wp.float32
) -> wp.vec3:
    """Foot centre in the hip frame."""
    rho = lc + lf * wp.cos(q1) + lt * wp.cos(q1 + q2)
    z = -(lf * wp.sin(q1) + lt * wp.sin(q1 + q2))
    a = psi + q0
    return wp.vec3(rho * wp.cos(a), rho * wp.sin(a), z)


@wp.func
def leg_ik_clamped(
    p: wp.vec3,
    psi: wp.float32,
    lc: wp.float32,
    lf: wp.float32,
    lt: wp.float32,
    lo: wp.vec3,
    hi: wp.vec3,
):
    """(q, clamped): the joint angles of ``leg_ik`` and 1 where the target was clamped (module docstring)."""
    q0 = wp.float32(0.0)
    q1 = wp.float32(0.0)
    q2 = wp.float32(0.0)
    clamped = wp.int32(1)  # a non-finite target falls back
    if wp.isfinite(p):
        clamped = wp.int32(0)
        px = p[0]
        py = p[1]
        if wp.abs(px) + wp.abs(py) > wp.float32(_TINY):
            q0 = wrap_to_pi(wp.atan2(py, px) - psi)
        if q0 < lo[0] or q0 > hi[0]:
            clamped = wp.int32(1)
        q0 = wp.clamp(q0, lo[0], hi[0])
        a = psi + q0
        # planar coordinates in the (clamped) leg plane: rp along the leg, zz = -z (down = +)
        rp = px * wp.cos(a) + py * wp.sin(a) - lc
        zz = -p[2]
        dmin = wp.abs(lf - lt) + wp.float32(IK_EPS)
        dmax = lf + lt - wp.float32(IK_EPS)
        m = wp.max(wp.abs(rp), wp.abs(zz))
        u = wp.float32(1.0)
        w = wp.float32(0.0)
        d = dmin
        if m > wp.float32(_TINY):
            u = rp / m
            w = zz / m
            n = wp.sqrt(u * u + w * w)
            d = m * n
            u = u / n
            w = w / n
            if d < dmin or d > dmax:
                clamped = wp.int32(1)
        else:
            clamped = wp.int32(1)  # at the femur joint: closer than the leg can fold
        d = wp.clamp(d, dmin, dmax)
        rp = u * d
        zz = w * d
        # knee angle from the half-angle form tan(q2/2) = sqrt((1 - c2) / (1 + c2)), with
        # 1 -/+ c2 factored so that nothing cancels near full extension or full fold
        # (acos(c2) there loses ~1e-4 rad in float32)
        sa = lf + lt
        sd = wp.abs(lf - lt)
        one_m_c = wp.max((sa - d) * (sa + d), wp.float32(0.0))
        one_p_c = wp.max((d - sd) * (d + sd), wp.float32(0.0))
        q2 = wp.float32(2.0) * wp.atan2(wp.sqrt(one_m_c), wp.sqrt(one_p_c))
        q1 = wrap_to_pi(wp.atan2(zz, rp) - wp.atan2(lt * wp.sin(q2), lf + lt * wp.cos(q2)))
        if not (wp.isfinite(q0) and wp.isfinite(q1) and wp.isfinite(q2)):
            q0 = wp.float32(0.0)
            q1 = wp.float32(0.0)
            q2 = wp.float32(0.0)
            clamped = wp.int32(1)
        elif q1 < lo[1] or q1 > hi[1] or q2 < lo[2] or q2 > hi[2]:
            clamped = wp.int32(1)
    q = wp.vec3(
        wp.clamp(q0, lo[0], hi[0]),
        wp.clamp(q1, lo[1], hi[1]),
        wp.clamp(q2, lo[2], hi[2]),
    )
    return q, clamped


@wp.func
def leg_ik(
    p: wp.vec3,
    psi: wp.float32,
    lc: wp.float32,
    lf: wp.float32,
    lt: wp.float32,
    lo: wp.vec3,
    hi: wp.vec3,
) -> wp.vec3:
    """Joint angles (q0, q1, q2) for hip-frame target p, always finite and within [lo, hi]."""
    q, clamped = leg_ik_clamped(p, psi, lc, lf, lt, lo, hi)
    return q


@wp.kernel
def leg_fk_kernel(
    q: wp.array2d(dtype=wp.float32),
    geom: LegGeometryWarp,
    feet: wp.array2d(dtype=wp.vec3),
):
    """q (N, 18) -> hip-frame feet (N, 6); one thread per (env, leg)."""
    e, leg = wp.tid()
    j = 3 * leg
    feet[e, leg] = leg_fk(
        geom.sign[j] * q[e, j] + geom.offset[j],
        geom.sign[j + 1] * q[e, j + 1] + geom.offset[j + 1],
        geom.sign[j + 2] * q[e, j + 2] + geom.offset[j + 2],
        geom.mount_yaw[leg], geom.coxa[leg], geom.femur[leg], geom.tibia[leg],
    )


@wp.kernel
def leg_ik_kernel(
    targets: wp.array2d(dtype=wp.vec3),
    geom: LegGeometryWarp,
    q_lower: wp.array(dtype=wp.float32),
    q_upper: wp.array(dtype=wp.float32),
    q_target: wp.array2d(dtype=wp.float32),
    clamped: wp.array(dtype=wp.int32),
):
    """Hip-frame targets (N, 6) -> joint targets (N, 18); one thread per (env, leg). Where ``clamped``
    is given (N,), each clamped target adds 1 to its world's entry (a null array counts nothing)."""
    e, leg = wp.tid()
    j = 3 * leg
    s = wp.vec3(geom.sign[j], geom.sign[j + 1], geom.sign[j + 2])
    o = wp.vec3(geom.offset[j], geom.offset[j + 1], geom.offset[j + 2])
    # the robot's limits in canonical angles (a negative sign swaps the ends)
    a = wp.cw_mul(s, wp.vec3(q_lower[j], q_lower[j + 1], q_lower[j + 2])) + o
    b = wp.cw_mul(s, wp.vec3(q_upper[j], q_upper[j + 1], q_upper[j + 2])) + o
    lo = wp.min(a, b)
    hi = wp.max(a, b)
    q, was_clamped = leg_ik_clamped(targets[e, leg], geom.mount_yaw[leg], geom.coxa[leg], geom.femur[leg],
                                    geom.tibia[leg], lo, hi)
    if was_clamped != 0 and clamped.shape[0] > 0:
        wp.atomic_add(clamped, e, 1)
    q = wp.cw_mul(s, q - o)  # back to the robot's angles (s = +-1 is its own inverse)
    q_target[e, j] = q[0]
    q_target[e, j + 1] = q[1]
    q_target[e, j + 2] = q[2]


def inverse_kinematics(
    targets: wp.array2d,
    geom: LegGeometryWarp,
    q_lower: wp.array,
    q_upper: wp.array,
    q_target: wp.array2d,
    clamped: wp.array | None = None,
) -> None:
    """Write joint targets q_target (N, 18), columns 3*leg + {0,1,2}, from hip-frame foot targets.

    The output buffers come from the caller, so the launch allocates nothing, syncs nothing
    and can be graph-captured. Out-of-workspace or non-finite targets still give finite,
    in-limit angles (see the module docstring); ``clamped`` (N,) int32, if given, gains the
    number of this call's clamped targets per world (the caller zeroes it when it wants).
    """
    n = targets.shape[0]
    wp.launch(
        leg_ik_kernel,
        dim=(n, 6),
        inputs=[targets, geom, q_lower, q_upper],
        outputs=[q_target, clamped],
        device=targets.device,
    )


def forward_kinematics(
    q: wp.array2d,
    geom: LegGeometryWarp,
    feet: wp.array2d | None = None,
) -> wp.array2d:
    """Hip-frame foot positions (N, 6) vec3 from joint angles q (N, 18).

    Pass ``feet`` to reuse a buffer (graph-safe); only ``feet=None`` allocates.
    """
    n = q.shape[0]
    if feet is None:
        feet = wp.empty((n, 6), dtype=wp.vec3, device=q.device)
    wp.launch(leg_fk_kernel, dim=(n, 6), inputs=[q, geom], outputs=[feet], device=q.device)
    return feet
