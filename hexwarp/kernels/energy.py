"""Mechanical energy of every robot, and the work its joint torques do: the two sides of an energy balance.

A contact solver that throws a body adds energy no actuator supplied; a robot that tumbles down a
slope only turns potential into kinetic energy. Comparing the change of the energy over a policy step
with the joints' work in it (hexwarp.envs.energy) tells the two apart, which a speed or height threshold
cannot. The energy is the bodies' kinetic and potential energy plus the joints' rotor (armature) kinetic
energy; the work is summed every physics step as torque x new joint velocity x dt, which is exactly the
work of a constant torque under MuJoCo's update (position moves by the new velocity x dt). One thread
per robot sums its own bodies and joints in a fixed order, so results repeat bit for bit (no atomics).
"""

from __future__ import annotations

import warp as wp


@wp.kernel
def mechanical_energy_kernel(
    body_q: wp.array(dtype=wp.transform),
    body_qd: wp.array(dtype=wp.spatial_vector),
    body_mass: wp.array(dtype=wp.float32),
    body_inertia: wp.array(dtype=wp.mat33),
    body_com: wp.array(dtype=wp.vec3),
    body_world: wp.array(dtype=wp.int32),
    gravity: wp.array(dtype=wp.vec3),
    joint_qd: wp.array(dtype=wp.float32),
    joint_armature: wp.array(dtype=wp.float32),
    bodies_per_robot: int,
    dofs_per_robot: int,
    energy: wp.array(dtype=wp.float32),
):
    robot = wp.tid()
    total = float(0.0)
    for k in range(dofs_per_robot):
        d = robot * dofs_per_robot + k
        total += 0.5 * joint_armature[d] * joint_qd[d] * joint_qd[d]
    for k in range(bodies_per_robot):
        b = robot * bodies_per_robot + k
        pose = body_q[b]
        rotation = wp.transform_get_rotation(pose)
        com = wp.transform_point(pose, body_com[b])
        v = wp.spatial_top(body_qd[b])  # centre-of-mass velocity, world frame
        w = wp.quat_rotate_inv(rotation, wp.spatial_bottom(body_qd[b]))  # angular velocity, body frame
        m = body_mass[b]
        total += 0.5 * m * wp.dot(v, v) + 0.5 * wp.dot(w, body_inertia[b] * w) - m * wp.dot(gravity[body_world[b]], com)
    energy[robot] = total


def mechanical_energy(body_q: wp.array, body_qd: wp.array, body_mass: wp.array, body_inertia: wp.array,
                      body_com: wp.array, body_world: wp.array, gravity: wp.array, joint_qd: wp.array,
                      joint_armature: wp.array, bodies_per_robot: int, dofs_per_robot: int, energy: wp.array,
                      record_cmd: bool = False):
    """Kinetic + potential energy (J) of each robot's `bodies_per_robot` consecutive bodies, plus the rotor
    energy 1/2 armature qd^2 of its `dofs_per_robot` consecutive dofs, into `energy`.

    Newton's layout: body_qd = (centre-of-mass velocity, angular velocity), both in the world frame;
    body_inertia about the centre of mass in the body frame; gravity per world (body_world indexes it).
    With ``record_cmd`` nothing runs: the packed launch is returned, for ``.launch()`` every step.
    """
    return wp.launch(mechanical_energy_kernel, dim=energy.shape[0], device=energy.device, record_cmd=record_cmd,
                     inputs=[body_q, body_qd, body_mass, body_inertia, body_com, body_world, gravity, joint_qd,
                             joint_armature, int(bodies_per_robot), int(dofs_per_robot)],
                     outputs=[energy])


@wp.kernel
def accumulate_joint_work_kernel(
    joint_qd: wp.array(dtype=wp.float32),
    torque: wp.array2d(dtype=wp.float32),
    dof_stride: int,
    dof_offset: int,
    dt: float,
    work: wp.array(dtype=wp.float32),
):
    robot = wp.tid()
    power = float(0.0)
    for j in range(torque.shape[1]):
        power += torque[robot, j] * joint_qd[robot * dof_stride + dof_offset + j]
    work[robot] = work[robot] + power * dt


def accumulate_joint_work(joint_qd: wp.array, torque: wp.array2d, dof_stride: int, dof_offset: int, dt: float,
                          work: wp.array) -> None:
    """work[robot] += dt * sum_j torque[robot, j] * joint_qd[robot * dof_stride + dof_offset + j], after a physics
    step (joint_qd is then the new velocity the step moved the joints with)."""
    wp.launch(accumulate_joint_work_kernel, dim=work.shape[0], device=work.device,
              inputs=[joint_qd, torque, int(dof_stride), int(dof_offset), float(dt)], outputs=[work])
