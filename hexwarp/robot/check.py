"""Stand a robot for a second in plain physics: the robot check's test that a file which parses also behaves.

A robot file can be valid and still wrong in a way only the physics shows: a capsule 1 m long where
0.1 m was meant, an inertia a factor of 1000 off, a foot below the ground. So `hexwarp robot` drops a few copies of the robot from just above its
nominal stance onto a plane and holds that stance with the env's PD law for about a second, in MuJoCo's
C library through Newton (all copies in one world, cheap on a CPU), with Newton's and MuJoCo's own
contact defaults. It fails on a throw (a body faster than a stand can make it), on an energy gain (the
robot gained mechanical energy its joints did not put in: contacts only take energy out, the audit of
hexwarp.envs.energy) and on a fall or a tilt.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hexwarp.robot.builder import add_hexapod
from hexwarp.robot.layout import NUM_JOINTS
from hexwarp.robot.model import RobotSpec

STAND_MAX_SPEED = 1.5  # m/s: no body of a robot settling onto its feet from 1-2 cm moves this fast
STAND_MAX_ENERGY_GAIN = 0.5  # J/kg the joints did not supply (hexwarp.envs.energy's throws start at 1 J/kg)
STAND_MAX_TILT_DEG = 10.0
STAND_CLEARANCES = (0.005, 0.01, 0.02)  # m: feet above the ground at the start, one robot each


@dataclass
class StandResult:
    """What the stand measured, per robot, and the problems it found (empty: the robot stands)."""

    seconds: float
    robots: int
    nominal_height: float  # m: base height with the feet on the ground at the nominal stance
    base_height: np.ndarray  # (robots,) m at the end
    tilt_deg: np.ndarray  # (robots,) largest tilt of the base over the stand
    max_speed: np.ndarray  # (robots,) m/s, fastest body
    max_energy_gain: np.ndarray  # (robots,) J/kg, largest gain the joints do not explain
    problems: list[str] = field(default_factory=list)

    def line(self) -> str:
        return (f"stand ({self.robots} robots, {self.seconds:g} s, MuJoCo C, plain physics): base at "
                f"{self.base_height.min():.4f}-{self.base_height.max():.4f} m (nominal {self.nominal_height:.4f}), "
                f"tilt <= {self.tilt_deg.max():.2f} deg, fastest body {self.max_speed.max():.2f} m/s, energy gain "
                f"<= {max(self.max_energy_gain.max(), 0.0):.3f} J/kg: " + ("ok" if not self.problems else "FAILED"))


def stand(spec: RobotSpec, *, stance_radius: float, stance_height: float, kp: float, kd: float, armature: float,
          seconds: float = 1.0, dt: float = 0.001) -> StandResult:
    """Stand len(STAND_CLEARANCES) copies of the robot for `seconds` (PD to the nominal stance's joint angles)."""
    import newton
    import warp as wp

    from hexwarp.kernels import pd_torque
    from hexwarp.kernels.energy import accumulate_joint_work, mechanical_energy

    n = len(STAND_CLEARANCES)
    bodies, coords, dofs = 1 + NUM_JOINTS, 7 + NUM_JOINTS, 6 + NUM_JOINTS
    q_nominal, _ = spec.ik(spec.nominal_feet(stance_radius, stance_height))
    nominal_height = stance_height - float(spec.hip_positions[:, 2].mean()) + spec.foot_radius
    robot = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(robot)
    robot.rigid_gap = 0.01  # Newton's 0.1 m default inflates MuJoCo's contact count
    add_hexapod(robot, spec, wp.transform((0.0, 0.0, nominal_height), wp.quat_identity()), armature=armature)
    world = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(world)
    world.rigid_gap = 0.01
    size = float(np.max(np.linalg.norm(spec.hip_positions, axis=1) + spec.coxa_length + spec.femur_length
                        + spec.tibia_length))
    world.replicate(robot, n, spacing=(4.0 * size, 0.0, 0.0), separate_worlds=False)  # MuJoCo C: one world
    world.add_ground_plane()
    model = world.finalize(device="cpu")
    state, control = model.state(), model.control()
    jq = state.joint_q.numpy().reshape(n, coords)
    jq[:, 2] += np.asarray(STAND_CLEARANCES)
    jq[:, 7:] = q_nominal
    state.joint_q.assign(jq.reshape(-1))
    newton.eval_fk(model, state.joint_q, state.joint_qd, state)
    solver = newton.solvers.SolverMuJoCo(model, use_mujoco_cpu=True, use_mujoco_contacts=True,
                                         njmax=128 * n, nconmax=64 * n)
    f32 = wp.float32
    target = wp.array(np.tile(q_nominal, (n, 1)).astype(np.float32), dtype=f32, device="cpu")
    kp_a, kd_a = wp.full(NUM_JOINTS, kp, dtype=f32, device="cpu"), wp.full(NUM_JOINTS, kd, dtype=f32, device="cpu")
    effort = wp.array(spec.effort_limit.astype(np.float32), dtype=f32, device="cpu")
    scale = wp.ones((n, 3), dtype=f32, device="cpu")
    torque = wp.zeros((n, NUM_JOINTS), dtype=f32, device="cpu")
    work, energy = wp.zeros(n, dtype=f32, device="cpu"), wp.zeros(n, dtype=f32, device="cpu")
    mass = model.body_mass.numpy().reshape(n, bodies).sum(axis=1)

    def audit() -> np.ndarray:
        mechanical_energy(state.body_q, state.body_qd, model.body_mass, model.body_inertia, model.body_com,
                          model.body_world, model.gravity, state.joint_qd, model.joint_armature, bodies, dofs, energy)
        return energy.numpy().astype(np.float64)

    e0 = audit()
    gain = np.full(n, -np.inf)
    speed, tilt = np.zeros(n), np.zeros(n)
    finite = True
    for _ in range(max(1, round(seconds / dt))):
        pd_torque(state.joint_q, state.joint_qd, target, kp_a, kd_a, effort, scale, control.joint_f, torque,
                  coords, 7, dofs, 6)
        solver.step(state, state, control, None, dt)
        accumulate_joint_work(state.joint_qd, torque, dofs, 6, dt, work)
        qd = state.body_qd.numpy().reshape(n, bodies, 6)
        base = state.joint_q.numpy().reshape(n, coords)[:, 3:7]  # quaternion xyzw
        if not (np.isfinite(qd).all() and np.isfinite(base).all()):
            finite = False
            break
        speed = np.maximum(speed, np.linalg.norm(qd[..., :3], axis=-1).max(axis=1))
        up = 1.0 - 2.0 * (base[:, 0] ** 2 + base[:, 1] ** 2)  # the base z axis' world z component
        tilt = np.maximum(tilt, np.degrees(np.arccos(np.clip(up, -1.0, 1.0))))
        gain = np.maximum(gain, (audit() - e0 - work.numpy()) / mass)
    height = state.joint_q.numpy().reshape(n, coords)[:, 2].astype(np.float64)
    result = StandResult(seconds, n, nominal_height, height, tilt, speed, gain)
    problems = result.problems
    if not finite:
        problems.append("the simulation gave non-finite numbers: a mass, inertia or size in the file is wrong")
        return result
    for i in range(n):
        failed = []
        if speed[i] > STAND_MAX_SPEED:
            failed.append(f"thrown: a body reached {speed[i]:.2f} m/s (a stand stays under {STAND_MAX_SPEED:g})")
        if gain[i] > STAND_MAX_ENERGY_GAIN:
            failed.append(f"gained {gain[i]:.2f} J/kg its joints did not put in (> {STAND_MAX_ENERGY_GAIN:g}: the "
                          "contacts threw it)")
        if tilt[i] > STAND_MAX_TILT_DEG or not 0.5 * nominal_height < height[i] < 1.5 * nominal_height:
            failed.append(f"does not stand: base at {height[i]:.4f} m (nominal {nominal_height:.4f}), tilted up to "
                          f"{tilt[i]:.1f} deg")
        if failed:
            problems.append(f"stand, robot {i} (dropped from {STAND_CLEARANCES[i] * 100:g} cm): " + "; ".join(failed)
                            + ": a collision shape, mass or inertia in the file is wrong")
    return result
