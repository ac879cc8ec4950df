"""What hexwarp knows of a robot, as data: its legs and joints (RobotSpec), its collision shapes, and the
gait sizes and control defaults derived for it. Made by hexwarp.robot.spec from the robot's files, with the
rules of hexwarp.robot.rules; read by every layer above.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hexwarp.robot.layout import JOINT_NAMES, LEGS, NUM_JOINTS, NUM_LEGS


@dataclass(frozen=True)
class GaitDefaults:
    """Stance and stride sizes of one robot (m): stated by its description, else from GAIT_RULES."""

    stance_radius: float
    stance_height: float
    d_step_range: tuple[float, float]
    k1_range: tuple[float, float]
    fixed_d_step: float
    fixed_k1: float
    foot_offset_scale: tuple[float, float, float]
    from_rules: tuple[str, ...] = ()  # the fields the description did not state
    stride_factor: float | None = None  # the common factor the rule-made stride sizes were shrunk by (None: none made)
    stride_bound: str | None = None  # what bound that factor (a joint and its limit, or a leg's reach); None: nothing


@dataclass(frozen=True)
class ControlDefaults:
    """PD gains and armature of one robot from DEFAULT_RULES, and the numbers they come from."""

    kp: float  # N m / rad
    kd: float  # N m s / rad
    armature: float  # kg m^2
    effort: float  # N m, the weakest joint's limit
    leg_inertia: float  # kg m^2, I_leg of DEFAULT_RULES (mean over the legs)


@dataclass(frozen=True)
class CollisionShape:
    """A collision shape of a link (after folding) and how far it reaches against how far its link does."""

    link: str
    written_on: str  # the link the file puts it on
    label: str
    kind: str
    reach: float  # m from the link's origin (a bound)
    link_span: float  # m: to the link's farthest joint or foot (the base: a hip plus a whole leg)


@dataclass(frozen=True)
class RobotSpec:
    """What the env and kernels need to know about the robot, in leg order RF..LF.

    Angles of the IK's planar model ("canonical": coxa yaw about +z, femur and tibia pitch with a
    positive angle pitching the link down, all zero = leg straight out) relate to the robot's own
    joint angles as canonical = joint_sign * q + joint_offset; q_lower/q_upper are the robot's own.
    """

    urdf_path: str
    hip_positions: np.ndarray  # (6, 3) coxa axis at the femur joint's height, body frame
    mount_yaw: np.ndarray  # (6,) leg direction at coxa angle 0
    coxa_length: np.ndarray  # (6,) coxa axis to femur joint, horizontal
    femur_length: np.ndarray  # (6,) femur joint to knee
    tibia_length: np.ndarray  # (6,) knee joint to foot centre
    foot_radius: float
    q_lower: np.ndarray  # (18,)
    q_upper: np.ndarray  # (18,)
    effort_limit: np.ndarray  # (18,)
    velocity_limit: np.ndarray  # (18,)
    link_masses: dict[str, float]
    total_mass: float
    base_link: str
    foot_links: tuple[str, ...]  # the tibia links that carry the feet
    joint_names: tuple[str, ...] = JOINT_NAMES  # the URDF's names, in env order
    joint_sign: np.ndarray = field(default_factory=lambda: np.ones(NUM_JOINTS))  # (18,) +-1
    joint_offset: np.ndarray = field(default_factory=lambda: np.zeros(NUM_JOINTS))  # (18,) rad
    foot_point: np.ndarray | None = None  # (6, 3) foot centre in each tibia link's frame
    description_path: str | None = None
    gait: GaitDefaults | None = None
    leg_names: tuple[str, ...] = LEGS  # the robot's own names of legs RF..LF (RH for RB, ...)
    newton_source: str | None = None  # what Newton imports: the file (None: urdf_path) or its rewritten text
    folded_links: dict[str, str] = field(default_factory=dict)  # fixed-joint link -> the link it was folded into
    length_capsules: int = 0  # capsules the file sizes with `length` (Newton is given `height`)
    collision_shapes: tuple[CollisionShape, ...] = ()
    control: ControlDefaults | None = None  # PD gains and armature from DEFAULT_RULES
    derive_defaults: bool = False  # the description asks for `control` and the rule-made commands (resolve_gait)

    def leg_label(self, leg: int) -> str:
        """"RB" or, where the robot names it otherwise, "RB (RH)"."""
        return LEGS[leg] if self.leg_names[leg] == LEGS[leg] else f"{LEGS[leg]} ({self.leg_names[leg]})"

    def nominal_feet(self, stance_radius: float, stance_height: float) -> np.ndarray:
        """Nominal foot positions (6, 3) in each hip frame: along the mount direction, h below the hip."""
        return np.stack(
            [stance_radius * np.cos(self.mount_yaw), stance_radius * np.sin(self.mount_yaw),
             np.full(NUM_LEGS, -stance_height)], axis=1)

    @property
    def canonical_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint limits in the IK's canonical angles (18,) each."""
        a = self.joint_sign * self.q_lower + self.joint_offset
        b = self.joint_sign * self.q_upper + self.joint_offset
        return np.minimum(a, b), np.maximum(a, b)

    def ik(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Float64 closed-form IK without clamping: hip-frame targets (..., 6, 3) -> the robot's joint
        angles (..., 18) and the femur-joint-to-foot distance (..., 6), the reference of the reach check."""
        rho = np.hypot(p[..., 0], p[..., 1]) - self.coxa_length
        lf, lt = self.femur_length, self.tibia_length
        d2 = rho**2 + p[..., 2] ** 2
        q0 = np.angle(np.exp(1j * (np.arctan2(p[..., 1], p[..., 0]) - self.mount_yaw)))
        q2 = np.arccos(np.clip((d2 - lf**2 - lt**2) / (2 * lf * lt), -1, 1))
        q1 = np.arctan2(-p[..., 2], rho) - np.arctan2(lt * np.sin(q2), lf + lt * np.cos(q2))
        canon = np.stack([q0, q1, q2], axis=-1).reshape(*p.shape[:-2], NUM_JOINTS)
        return (canon - self.joint_offset) * self.joint_sign, np.sqrt(d2)
