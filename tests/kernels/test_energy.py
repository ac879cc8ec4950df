"""Mechanical energy of each robot (bodies and joint rotors) and the joints' work, vs float64 NumPy references;
the energy also against free flight."""

import numpy as np
import warp as wp

from hexwarp.kernels.energy import accumulate_joint_work, mechanical_energy

ROBOTS, BODIES, DOFS = 16, 5, 7


def rotation_matrices(quat_xyzw: np.ndarray) -> np.ndarray:
    x, y, z, w = quat_xyzw.T
    return np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
                     2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                     2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=1).reshape(-1, 3, 3)


def random_bodies(rng: np.random.Generator, worlds: np.ndarray) -> dict[str, np.ndarray]:
    n = ROBOTS * BODIES
    quat = rng.normal(size=(n, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    a = rng.normal(size=(n, 3, 3))
    inertia = a @ a.transpose(0, 2, 1) * 0.01 + np.eye(3) * 1e-3  # symmetric positive definite
    gravity = np.vstack([rng.normal(size=(worlds.max() + 1, 3)) * 5.0, [[0.0, 0.0, -9.81]]])
    return {"pos": rng.uniform(-3, 3, (n, 3)), "quat": quat, "v": rng.uniform(-4, 4, (n, 3)),
            "w": rng.uniform(-8, 8, (n, 3)), "mass": rng.uniform(0.05, 6.0, n), "inertia": inertia,
            "com": rng.uniform(-0.1, 0.1, (n, 3)), "world": worlds, "gravity": gravity,
            "qd": rng.uniform(-30, 30, ROBOTS * DOFS), "armature": rng.uniform(0.0, 0.02, ROBOTS * DOFS)}


def reference_energy(b: dict[str, np.ndarray]) -> np.ndarray:
    rot = rotation_matrices(b["quat"])
    com = b["pos"] + np.einsum("nij,nj->ni", rot, b["com"])
    w_body = np.einsum("nji,nj->ni", rot, b["w"])  # R^T w
    kinetic = 0.5 * b["mass"] * (b["v"] ** 2).sum(1) + 0.5 * np.einsum("ni,nij,nj->n", w_body, b["inertia"], w_body)
    potential = -b["mass"] * np.einsum("ni,ni->n", b["gravity"][b["world"]], com)
    rotors = (0.5 * b["armature"] * b["qd"] ** 2).reshape(ROBOTS, DOFS).sum(1)
    return (kinetic + potential).reshape(ROBOTS, BODIES).sum(1) + rotors


def warp_energy(b: dict[str, np.ndarray], device) -> np.ndarray:
    f32 = np.float32
    arrays = [wp.array(np.hstack([b["pos"], b["quat"]]).astype(f32), dtype=wp.transform, device=device),
              wp.array(np.hstack([b["v"], b["w"]]).astype(f32), dtype=wp.spatial_vector, device=device),
              wp.array(b["mass"].astype(f32), dtype=wp.float32, device=device),
              wp.array(b["inertia"].astype(f32), dtype=wp.mat33, device=device),
              wp.array(b["com"].astype(f32), dtype=wp.vec3, device=device),
              wp.array(b["world"].astype(np.int32), dtype=wp.int32, device=device),
              wp.array(b["gravity"].astype(f32), dtype=wp.vec3, device=device),
              wp.array(b["qd"].astype(f32), dtype=wp.float32, device=device),
              wp.array(b["armature"].astype(f32), dtype=wp.float32, device=device)]
    energy = wp.full(ROBOTS, np.nan, dtype=wp.float32, device=device)
    mechanical_energy(*arrays, BODIES, DOFS, energy)
    return energy.numpy()


def test_energy_matches_reference_with_a_gravity_per_world(device):
    rng = np.random.default_rng(3)
    worlds = np.repeat(np.arange(ROBOTS), BODIES)  # one robot per world, each its own gravity
    bodies = random_bodies(rng, worlds)
    np.testing.assert_allclose(warp_energy(bodies, device), reference_energy(bodies), rtol=2e-5, atol=1e-3)


def test_robots_sharing_one_world_use_its_gravity(device):
    """MuJoCo C's layout: every robot in world 0, so one gravity for all."""
    rng = np.random.default_rng(4)
    bodies = random_bodies(rng, np.zeros(ROBOTS * BODIES, np.int64))
    np.testing.assert_allclose(warp_energy(bodies, device), reference_energy(bodies), rtol=2e-5, atol=1e-3)


def test_free_flight_conserves_it(device):
    """A body thrown upwards in gravity: kinetic turns into potential, the sum stays put, and the
    rotational term does not depend on the orientation the spin is expressed in."""
    rng = np.random.default_rng(5)
    bodies = random_bodies(rng, np.repeat(np.arange(ROBOTS), BODIES))
    g = bodies["gravity"][bodies["world"]]
    t = 0.3
    later = dict(bodies)
    later["v"] = bodies["v"] + g * t
    # torque-free spin about a principal axis keeps |w| and the body-frame w: rotate body and w together
    axis_angle = rng.normal(size=3)
    half = 0.5 * np.linalg.norm(axis_angle)
    turn = np.concatenate([np.sin(half) * axis_angle / np.linalg.norm(axis_angle), [np.cos(half)]])
    rot = rotation_matrices(turn[None])[0]
    q = bodies["quat"]
    x1, y1, z1, w1 = turn
    x2, y2, z2, w2 = q.T
    later["quat"] = np.stack([w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2, w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                              w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2, w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2], axis=1)
    later["w"] = bodies["w"] @ rot.T
    # the centre of mass flies the parabola; the body origin is wherever the new orientation puts it
    com_before = bodies["pos"] + np.einsum("nij,nj->ni", rotation_matrices(q), bodies["com"])
    com_after = com_before + bodies["v"] * t + 0.5 * g * t * t
    later["pos"] = com_after - np.einsum("nij,nj->ni", rotation_matrices(later["quat"]), bodies["com"])
    before, after = warp_energy(bodies, device), warp_energy(later, device)
    np.testing.assert_allclose(after, before, rtol=1e-4, atol=2e-3)
    assert np.ptp(reference_energy(bodies)) > 1.0  # the robots differ: the check is not trivially flat


def test_joint_work_accumulates_torque_times_velocity_times_dt(device):
    """Two physics steps into one sum, on a padded dof layout (stride 9, joints from offset 2)."""
    rng = np.random.default_rng(6)
    stride, offset, joints, dt = 9, 2, 6, 0.001
    qd = [rng.uniform(-20, 20, ROBOTS * stride) for _ in range(2)]
    torque = [rng.uniform(-25, 25, (ROBOTS, joints)) for _ in range(2)]
    start = rng.uniform(-1, 1, ROBOTS)
    columns = np.arange(ROBOTS)[:, None] * stride + offset + np.arange(joints)[None, :]
    expected = start + sum(dt * (t * v[columns]).sum(1) for t, v in zip(torque, qd, strict=True))
    work = wp.array(start.astype(np.float32), dtype=wp.float32, device=device)
    for t, v in zip(torque, qd, strict=True):
        accumulate_joint_work(wp.array(v.astype(np.float32), dtype=wp.float32, device=device),
                              wp.array(t.astype(np.float32), dtype=wp.float32, device=device), stride, offset, dt, work)
    np.testing.assert_allclose(work.numpy(), expected, rtol=1e-5, atol=1e-5)
