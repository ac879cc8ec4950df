"""Joint PD torque on Newton's flat state arrays, one thread per (env, joint).

    tau = clip(s (kp g_p (q* - q) - kd g_d qd), -s effort_limit, +s effort_limit)

with per-world scales ``gain_scale[e] = (g_p, g_d, s)``: PD gain and motor strength randomisation
(hexwarp.envs.randomization). All ones is the plain PD law, bit for bit (x * 1.0 is exact).

Newton stores all worlds in flat arrays. Joint j (0..17) of env e is
``joint_q[e * coord_stride + coord_offset + j]`` (coord layout: 7 free-joint coords first)
and ``joint_qd/joint_f[e * dof_stride + dof_offset + j]`` (dof layout: 6 free-joint dofs
first). The hexapod uses coord_stride = 25, coord_offset = 7, dof_stride = 24, dof_offset = 6.
Only the 18 joint entries of ``joint_f`` are written. The free-joint entries stay as they
are, so external base wrenches put there by someone else survive.
"""

from __future__ import annotations

import warp as wp

__all__ = ["pd_torque_kernel", "pd_torque"]


@wp.kernel
def pd_torque_kernel(
    joint_q: wp.array(dtype=wp.float32),
    joint_qd: wp.array(dtype=wp.float32),
    q_target: wp.array2d(dtype=wp.float32),
    kp: wp.array(dtype=wp.float32),
    kd: wp.array(dtype=wp.float32),
    effort_limit: wp.array(dtype=wp.float32),
    gain_scale: wp.array2d(dtype=wp.float32),
    coord_stride: wp.int32,
    coord_offset: wp.int32,
    dof_stride: wp.int32,
    dof_offset: wp.int32,
    joint_f: wp.array(dtype=wp.float32),
    torque: wp.array2d(dtype=wp.float32),
):
    e, j = wp.tid()
    q = joint_q[e * coord_stride + coord_offset + j]
    di = e * dof_stride + dof_offset + j
    qd = joint_qd[di]
    strength = gain_scale[e, 2]
    lim = effort_limit[j] * strength
    tau = wp.clamp(strength * ((kp[j] * gain_scale[e, 0]) * (q_target[e, j] - q) - (kd[j] * gain_scale[e, 1]) * qd),
                   -lim, lim)
    joint_f[di] = tau
    torque[e, j] = tau


def pd_torque(
    joint_q: wp.array,
    joint_qd: wp.array,
    q_target: wp.array2d,
    kp: wp.array,
    kd: wp.array,
    effort_limit: wp.array,
    gain_scale: wp.array2d,
    joint_f: wp.array,
    torque: wp.array2d,
    coord_stride: int = 25,
    coord_offset: int = 7,
    dof_stride: int = 24,
    dof_offset: int = 6,
) -> None:
    """Compute clipped PD torques into Newton's flat ``joint_f`` and the (N, 18) ``torque`` buffer.

    ``gain_scale`` is (N, 3) per world: kp scale, kd scale, motor strength (torque and its limit).

    Reads and writes Newton's state/control arrays in place, so the torch side needs no
    gather/scatter. Nothing is allocated or synced, so the launch can be graph-captured.
    """
    n, nj = q_target.shape
    wp.launch(
        pd_torque_kernel,
        dim=(n, nj),
        inputs=[joint_q, joint_qd, q_target, kp, kd, effort_limit, gain_scale, coord_stride, coord_offset, dof_stride,
                dof_offset],
        outputs=[joint_f, torque],
        device=q_target.device,
    )
