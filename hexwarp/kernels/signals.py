"""What the tools read about each robot beyond the policy's state: attitude angles and the feet.

One launch over (env, leg): the base's roll/pitch/yaw from its quaternion, each foot centre in the
world (the tibia link's pose applied to its foot point), the foot's height above the ground right
below it (bilinear terrain lookup, as the reset kernel's), and its contact force and contact flag.
The rest of the signals come from the state kernel (kernels/observations.py) and the sim's buffers.
"""

from __future__ import annotations

import torch
import warp as wp

from hexwarp.kernels.resets import terrain_height


@wp.func
def roll_pitch_yaw(q: wp.quat) -> wp.vec3:
    """ZYX Euler angles (roll, pitch, yaw) of a unit quaternion (xyzw), radians."""
    x, y, z, w = q[0], q[1], q[2], q[3]
    roll = wp.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = wp.asin(wp.clamp(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = wp.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return wp.vec3(roll, pitch, yaw)


@wp.kernel
def robot_signals_kernel(
    joint_q: wp.array(dtype=wp.float32),
    body_q: wp.array(dtype=wp.transform),
    contact_norm: wp.array2d(dtype=wp.float32),
    foot_bodies: wp.array(dtype=wp.int32),
    foot_point: wp.array(dtype=wp.vec3),
    coord_stride: int,
    bodies_per_world: int,
    foot_radius: float,
    contact_threshold: float,
    has_terrain: int,
    heights: wp.array2d(dtype=wp.float32),
    origin_x: float,
    origin_y: float,
    inv_scale: float,
    attitude: wp.array(dtype=wp.vec3),
    foot_pos: wp.array2d(dtype=wp.vec3),
    foot_height: wp.array2d(dtype=wp.float32),
    foot_force: wp.array2d(dtype=wp.float32),
    foot_contact: wp.array2d(dtype=wp.bool),
):
    e, leg = wp.tid()
    if leg == 0:
        c = e * coord_stride
        attitude[e] = roll_pitch_yaw(wp.quat(joint_q[c + 3], joint_q[c + 4], joint_q[c + 5], joint_q[c + 6]))
    body = foot_bodies[leg]
    p = wp.transform_point(body_q[e * bodies_per_world + body], foot_point[leg])
    foot_pos[e, leg] = p
    ground = float(0.0)
    if has_terrain != 0:
        ground = terrain_height(heights, origin_x, origin_y, inv_scale, p[0], p[1])
    foot_height[e, leg] = p[2] - ground - foot_radius
    force = contact_norm[e, body]
    foot_force[e, leg] = force
    foot_contact[e, leg] = force > contact_threshold


def robot_signals(joint_q: wp.array, body_q: wp.array, contact_norm: wp.array2d, foot_bodies: wp.array,
                  foot_point: wp.array, coord_stride: int, bodies_per_world: int, foot_radius: float,
                  contact_threshold: float, terrain: dict, attitude: wp.array, foot_pos: wp.array2d,
                  foot_height: wp.array2d, foot_force: wp.array2d, foot_contact: wp.array2d,
                  record_cmd: bool = False):
    """Attitude and foot signals of every robot (see the module docstring).

    ``terrain``: has_terrain (0/1), heights (2-D), origin_x, origin_y, inv_scale (as reset_envs takes).
    With ``record_cmd`` nothing runs: the packed launch is returned, for ``.launch()`` every step.
    """
    n, legs = foot_pos.shape
    return wp.launch(robot_signals_kernel, dim=(n, legs), device=foot_pos.device, record_cmd=record_cmd,
                     inputs=[joint_q, body_q, contact_norm, foot_bodies, foot_point, coord_stride, bodies_per_world,
                             float(foot_radius), float(contact_threshold), int(terrain["has_terrain"]),
                             terrain["heights"], float(terrain["origin_x"]), float(terrain["origin_y"]),
                             float(terrain["inv_scale"])],
                     outputs=[attitude, foot_pos, foot_height, foot_force, foot_contact])


@wp.kernel
def attitude_kernel(quat: wp.array(dtype=wp.quat), out: wp.array(dtype=wp.vec3)):
    i = wp.tid()
    out[i] = roll_pitch_yaw(quat[i])


def attitude(quat: torch.Tensor) -> torch.Tensor:
    """Roll, pitch, yaw (ZYX Euler, radians) of any unit quaternions (..., 4) xyzw -> (..., 3) float32,
    on their device: the signal kernel's formula, for quaternions that are not the env's."""
    q = quat.detach().to(torch.float32).reshape(-1, 4).contiguous()
    out = torch.empty(q.shape[0], 3, dtype=torch.float32, device=q.device)
    if q.shape[0]:
        wp.init()  # a no-op once Warp runs; from_torch needs it
        wq = wp.from_torch(q, dtype=wp.quat)
        wp.launch(attitude_kernel, dim=q.shape[0], device=wq.device, inputs=[wq],
                  outputs=[wp.from_torch(out, dtype=wp.vec3)])
    return out.view(*quat.shape[:-1], 3)


def roll_pitch(quat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Roll and pitch (ZYX Euler) of base quaternions (..., 4) xyzw, radians."""
    angles = attitude(quat)
    return angles[..., 0], angles[..., 1]
