"""The robot into a Newton builder: one floating-base hexapod per call, torque-driven."""

from __future__ import annotations

from typing import TYPE_CHECKING

from hexwarp.robot.urdf import RobotFileError

if TYPE_CHECKING:
    from hexwarp.robot.model import RobotSpec


def add_hexapod(builder, spec: RobotSpec, xform, *, armature: float = 0.01, contact_gap: float | None = None) -> None:
    """Add one floating-base hexapod to a Newton builder, torque-driven (our PD kernel writes joint_f).

    The URDF importer makes position actuators by default; we set their gains to zero and mark the
    joints EFFORT so MuJoCo applies exactly the torques our PD law computed, clipped by our kernel.
    """
    import newton  # deferred so the spec can be read without the simulator

    start_joint = builder.joint_count
    start_dof = builder.joint_dof_count
    builder.add_urdf(spec.newton_source or spec.urdf_path, xform=xform, floating=True, enable_self_collisions=False)
    labels = [str(lbl).split("/")[-1] for lbl in builder.joint_label[start_joint:]]
    if labels[1:] != list(spec.joint_names):
        raise RobotFileError(f"Newton imported joints in order {labels[1:]}, expected {list(spec.joint_names)}")
    for d in range(start_dof + 6, builder.joint_dof_count):
        builder.joint_target_ke[d] = 0.0
        builder.joint_target_kd[d] = 0.0
        builder.joint_armature[d] = armature
        builder.joint_target_mode[d] = int(newton.JointTargetMode.EFFORT)
