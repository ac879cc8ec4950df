"""Write the packaged robots (URDF + numbers table of robots/README.md) from one set of dimensions each.

The URDFs are generated, not hand-edited, so that every inertia is computed from the same
geometry as the collision shapes (uniform density) and the README table can never drift
from the file. Run `python robots/generate_hexapod.py` after changing a number below.

Two robots: `hexapod.urdf` (the paper-sized robot, hexwarp's packaged convention) and
`small_hexapod.urdf`, a robot about half its size and a quarter of its mass written the way other
people's URDFs are: joints `<LEG>_<hip|thigh|shank>_joint`, back legs RH/LH, the shank along its
link's -z axis (the knee is bent 90 degrees at angle 0), the left legs' pitch axes negated and no
foot sphere (the shank capsule's end cap is the foot). Its description `small_hexapod.json` tells
hexwarp which joint is which; its stance and stride sizes come from the rules in hexwarp.robot.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent

LEGS = ("RF", "RM", "RB", "LB", "LM", "LF")
# Hip (coxa joint) positions in the body frame (x forward, y left, z up), metres.
HIP_XYZ = {
    "RF": (0.22, -0.12, 0.0), "RM": (0.0, -0.14, 0.0), "RB": (-0.22, -0.12, 0.0),
    "LB": (-0.22, 0.12, 0.0), "LM": (0.0, 0.14, 0.0), "LF": (0.22, 0.12, 0.0),
}
# Mount yaw: the direction the leg points at coxa angle 0.
MOUNT_YAW = {
    "RF": -math.pi / 4, "RM": -math.pi / 2, "RB": -3 * math.pi / 4,
    "LB": 3 * math.pi / 4, "LM": math.pi / 2, "LF": math.pi / 4,
}


@dataclass(frozen=True)
class Dimensions:
    base_size: tuple[float, float, float] = (0.50, 0.24, 0.08)
    base_mass: float = 6.0
    coxa_length: float = 0.06
    coxa_radius: float = 0.03
    coxa_mass: float = 0.25
    femur_length: float = 0.20
    femur_radius: float = 0.025
    femur_mass: float = 0.45
    tibia_length: float = 0.26  # femur-tibia joint to foot centre
    tibia_radius: float = 0.015
    tibia_mass: float = 0.18
    foot_radius: float = 0.02
    foot_mass: float = 0.04
    # Unitree Go1-class actuator (23.7 N·m peak, 30 rad/s).
    effort: float = 23.7
    velocity: float = 30.0
    coxa_limits: tuple[float, float] = (-1.0, 1.0)
    femur_limits: tuple[float, float] = (-1.5, 1.5)
    tibia_limits: tuple[float, float] = (0.0, 2.7)


def box_inertia(m: float, a: float, b: float, c: float) -> tuple[float, float, float]:
    return (m * (b * b + c * c) / 12, m * (a * a + c * c) / 12, m * (a * a + b * b) / 12)


def rod_inertia_x(m: float, r: float, length: float) -> tuple[float, float, float]:
    """Solid cylinder along x about its centre (the capsule body without its caps)."""
    ixx = m * r * r / 2
    iyy = m * (3 * r * r + length * length) / 12
    return (ixx, iyy, iyy)


def tibia_inertial(d: Dimensions) -> tuple[float, float, tuple[float, float, float]]:
    """Shaft (a rod from the knee to the foot) plus the foot sphere at its tip, about their joint COM."""
    m_s, m_f = d.tibia_mass, d.foot_mass
    xs, xf = d.tibia_length / 2, d.tibia_length
    m = m_s + m_f
    com = (m_s * xs + m_f * xf) / m
    ixx_s, iyy_s, _ = rod_inertia_x(m_s, d.tibia_radius, d.tibia_length)
    i_f = 2 / 5 * m_f * d.foot_radius**2
    iyy = iyy_s + m_s * (xs - com) ** 2 + i_f + m_f * (xf - com) ** 2
    return m, com, (ixx_s + i_f, iyy, iyy)


def link_inertial(d: Dimensions, part: str) -> tuple[float, float, tuple[float, float, float]]:
    """(mass, com along the link x axis, principal inertia about the COM) of a leg link."""
    if part == "coxa":
        return d.coxa_mass, d.coxa_length / 2, rod_inertia_x(d.coxa_mass, d.coxa_radius, d.coxa_length)
    if part == "femur":
        return d.femur_mass, d.femur_length / 2, rod_inertia_x(d.femur_mass, d.femur_radius, d.femur_length)
    return tibia_inertial(d)


def _inertial_xml(m: float, com: tuple[float, float, float], inertia: tuple[float, float, float]) -> str:
    ixx, iyy, izz = inertia
    return (
        f'    <inertial>\n      <origin xyz="{com[0]:.6g} {com[1]:.6g} {com[2]:.6g}" rpy="0 0 0"/>\n'
        f'      <mass value="{m:.6g}"/>\n'
        f'      <inertia ixx="{ixx:.6e}" ixy="0" ixz="0" iyy="{iyy:.6e}" iyz="0" izz="{izz:.6e}"/>\n'
        "    </inertial>\n"
    )


def _capsule_x(radius: float, length: float, x0: float, x1: float) -> str:
    """A capsule whose axis runs along the link's x axis from x0 to x1 (URDF capsules run along z)."""
    return (
        f'    <collision>\n      <origin xyz="{(x0 + x1) / 2:.6g} 0 0" rpy="0 1.5707963 0"/>\n'
        f'      <geometry><capsule radius="{radius:.6g}" height="{length:.6g}"/></geometry>\n'
        "    </collision>\n"
    )


def _revolute_xml(name: str, parent: str, child: str, xyz: tuple[float, float, float], yaw: float, axis: str,
                  limits: tuple[float, float], d) -> str:
    """One revolute <joint>: both robots' generators write their joints through this."""
    ox, oy, oz = xyz
    return (f'  <joint name="{name}" type="revolute">\n'
            f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n'
            f'    <origin xyz="{ox:.6g} {oy:.6g} {oz:.6g}" rpy="0 0 {yaw:.9g}"/>\n'
            f'    <axis xyz="{axis}"/>\n'
            f'    <limit lower="{limits[0]}" upper="{limits[1]}" effort="{d.effort}" velocity="{d.velocity}"/>\n'
            "  </joint>\n")


def urdf_text(d: Dimensions) -> str:
    sx, sy, sz = d.base_size
    out = ['<?xml version="1.0"?>\n<robot name="hexapod">\n',
           "  <!-- generated by robots/generate_hexapod.py; edit that file, not this one -->\n",
           '  <link name="base">\n', _inertial_xml(d.base_mass, (0, 0, 0), box_inertia(d.base_mass, sx, sy, sz)),
           f'    <collision>\n      <origin xyz="0 0 0" rpy="0 0 0"/>\n'
           f'      <geometry><box size="{sx} {sy} {sz}"/></geometry>\n    </collision>\n  </link>\n']
    limits = {"coxa": d.coxa_limits, "femur": d.femur_limits, "tibia": d.tibia_limits}
    for leg in LEGS:
        parent, (hx, hy, hz) = "base", HIP_XYZ[leg]
        origins = {"coxa": (hx, hy, hz, MOUNT_YAW[leg]), "femur": (d.coxa_length, 0, 0, 0.0),
                   "tibia": (d.femur_length, 0, 0, 0.0)}
        axes = {"coxa": "0 0 1", "femur": "0 1 0", "tibia": "0 1 0"}
        for part in ("coxa", "femur", "tibia"):
            link = f"{leg}_{part}_link"
            ox, oy, oz, yaw = origins[part]
            lo, hi = limits[part]
            m, com, inertia = link_inertial(d, part)
            out.append(f'  <link name="{link}">\n')
            out.append(_inertial_xml(m, (com, 0, 0), inertia))
            if part == "femur":
                out.append(_capsule_x(d.femur_radius, d.femur_length - 2 * d.femur_radius,
                                      d.femur_radius, d.femur_length - d.femur_radius))
            elif part == "tibia":
                # shaft stops short of the foot so that only the round foot touches flat ground
                out.append(_capsule_x(d.tibia_radius, d.tibia_length * 0.6, d.tibia_length * 0.1,
                                      d.tibia_length * 0.7))
                out.append(f'    <collision name="{leg}_foot">\n      <origin xyz="{d.tibia_length:.6g} 0 0" rpy="0 0 0"/>\n'
                           f'      <geometry><sphere radius="{d.foot_radius:.6g}"/></geometry>\n    </collision>\n')
            out.append("  </link>\n")
            out.append(_revolute_xml(f"{leg}_{part}", parent, link, (ox, oy, oz), yaw, axes[part], (lo, hi), d))
            parent = link
    out.append("</robot>\n")
    return "".join(out)


def numbers_table(d: Dimensions) -> str:
    """Markdown rows for robots/README.md."""
    total = d.base_mass + 6 * (d.coxa_mass + d.femur_mass + d.tibia_mass + d.foot_mass)
    rows = ["| part | size (m) | mass (kg) | inertia about COM (kg·m², xx / yy / zz) |", "|---|---|---|---|"]
    bi = box_inertia(d.base_mass, *d.base_size)
    rows.append(f"| base | box {d.base_size[0]} × {d.base_size[1]} × {d.base_size[2]} | {d.base_mass} | "
                + " / ".join(f"{v:.4e}" for v in bi) + " |")
    sizes = {"coxa": f"rod L {d.coxa_length}, r {d.coxa_radius} (no collision)",
             "femur": f"capsule L {d.femur_length}, r {d.femur_radius}",
             "tibia": f"rod L {d.tibia_length}, r {d.tibia_radius} + foot sphere r {d.foot_radius} ({d.foot_mass} kg)"}
    for part in ("coxa", "femur", "tibia"):
        m, com, inertia = link_inertial(d, part)
        rows.append(f"| {part} (×6) | {sizes[part]} | {m:.3g} | " + " / ".join(f"{v:.4e}" for v in inertia)
                    + f" (COM {com:.4f} m along the link) |")
    rows.append(f"| **total** | | **{total:.2f}** | |")
    return "\n".join(rows) + "\n"


# ------------------------------------------------------------------------------- the second robot
SMALL_LEGS = {"RF": "RF", "RM": "RM", "RB": "RH", "LB": "LH", "LM": "LM", "LF": "LF"}  # env leg -> its name
SMALL_PARTS = {"coxa": "hip", "femur": "thigh", "tibia": "shank"}
SMALL_HIP_XYZ = {
    "RF": (0.12, -0.07, 0.0), "RM": (0.0, -0.08, 0.0), "RB": (-0.12, -0.07, 0.0),
    "LB": (-0.12, 0.07, 0.0), "LM": (0.0, 0.08, 0.0), "LF": (0.12, 0.07, 0.0),
}


@dataclass(frozen=True)
class SmallDimensions:
    base_size: tuple[float, float, float] = (0.30, 0.14, 0.05)
    base_mass: float = 1.6
    hip_length: float = 0.04
    hip_radius: float = 0.015
    hip_mass: float = 0.05
    thigh_length: float = 0.10
    thigh_radius: float = 0.014
    thigh_mass: float = 0.08
    shank_length: float = 0.14  # knee to the centre of the shank's end cap (the foot)
    shank_radius: float = 0.012
    shank_mass: float = 0.05
    effort: float = 4.0
    velocity: float = 20.0
    # limits in hexwarp's planar convention (knee angle 0 = shank in line with the thigh, + = down);
    # the URDF's limits follow from its own axes and zero pose (small_limits)
    hip_limits: tuple[float, float] = (-0.9, 0.9)
    thigh_limits: tuple[float, float] = (-1.5, 1.5)
    knee_limits: tuple[float, float] = (0.2, 2.7)


def small_limits(d: SmallDimensions, leg: str) -> dict[str, tuple[float, float]]:
    """URDF limits: the left legs' pitch axes are negated (angle -> -angle); the shank hangs down at 0 (-pi/2)."""
    s = -1.0 if leg.startswith("L") else 1.0

    def urdf(lo: float, hi: float, offset: float) -> tuple[float, float]:
        a, b = s * (lo - offset), s * (hi - offset)
        return (round(min(a, b), 6), round(max(a, b), 6))

    return {"coxa": d.hip_limits, "femur": urdf(*d.thigh_limits, 0.0), "tibia": urdf(*d.knee_limits, math.pi / 2)}


Vec3 = tuple[float, float, float]


def small_link_inertial(d: SmallDimensions, part: str) -> tuple[float, Vec3, Vec3]:
    """(mass, COM, principal inertia about the COM) of a leg link of the small robot."""
    if part == "coxa":
        return d.hip_mass, (d.hip_length / 2, 0.0, 0.0), rod_inertia_x(d.hip_mass, d.hip_radius, d.hip_length)
    if part == "femur":
        return (d.thigh_mass, (d.thigh_length / 2, 0.0, 0.0),
                rod_inertia_x(d.thigh_mass, d.thigh_radius, d.thigh_length))
    ixx, iyy, _ = rod_inertia_x(d.shank_mass, d.shank_radius, d.shank_length)
    return d.shank_mass, (0.0, 0.0, -d.shank_length / 2), (iyy, iyy, ixx)  # a rod along z


def small_urdf_text(d: SmallDimensions) -> str:
    sx, sy, sz = d.base_size
    out = ['<?xml version="1.0"?>\n<robot name="small_hexapod">\n',
           "  <!-- generated by robots/generate_hexapod.py; edit that file, not this one -->\n",
           '  <link name="body">\n', _inertial_xml(d.base_mass, (0, 0, 0), box_inertia(d.base_mass, sx, sy, sz)),
           f'    <collision>\n      <origin xyz="0 0 0" rpy="0 0 0"/>\n'
           f'      <geometry><box size="{sx} {sy} {sz}"/></geometry>\n    </collision>\n  </link>\n']
    for leg in LEGS:
        name = SMALL_LEGS[leg]
        parent, (hx, hy, hz) = "body", SMALL_HIP_XYZ[leg]
        pitch_axis = "0 -1 0" if leg.startswith("L") else "0 1 0"
        origins = {"coxa": (hx, hy, hz, MOUNT_YAW[leg]), "femur": (d.hip_length, 0, 0, 0.0),
                   "tibia": (d.thigh_length, 0, 0, 0.0)}
        axes = {"coxa": "0 0 1", "femur": pitch_axis, "tibia": pitch_axis}
        limits = small_limits(d, leg)
        for part in ("coxa", "femur", "tibia"):
            link = f"{name}_{SMALL_PARTS[part]}"
            ox, oy, oz, yaw = origins[part]
            lo, hi = limits[part]
            m, com, inertia = small_link_inertial(d, part)
            out.append(f'  <link name="{link}">\n')
            out.append(_inertial_xml(m, com, inertia))
            if part == "femur":
                out.append(_capsule_x(d.thigh_radius, d.thigh_length - 2 * d.thigh_radius,
                                      d.thigh_radius, d.thigh_length - d.thigh_radius))
            elif part == "tibia":
                # along -z from 30 % of the shank to its end; the lower cap's centre is the foot
                z0, z1 = -0.3 * d.shank_length, -d.shank_length
                out.append(f'    <collision>\n      <origin xyz="0 0 {(z0 + z1) / 2:.6g}" rpy="0 0 0"/>\n'
                           f'      <geometry><capsule radius="{d.shank_radius:.6g}" height="{z0 - z1:.6g}"/>'
                           "</geometry>\n    </collision>\n")
            out.append("  </link>\n")
            out.append(_revolute_xml(f"{name}_{SMALL_PARTS[part]}_joint", parent, link, (ox, oy, oz), yaw, axes[part],
                                     (lo, hi), d))
            parent = link
    out.append("</robot>\n")
    return "".join(out)


def small_description(d: SmallDimensions) -> dict:
    """The robot description hexwarp reads beside small_hexapod.urdf (robots/README.md)."""
    return {
        "urdf": "small_hexapod.urdf",
        "legs": dict(SMALL_LEGS),
        "joints": {"pattern": "{leg}_{part}_joint", "parts": dict(SMALL_PARTS)},
        "axes": {"coxa": "+z", "femur": {"R": "+y", "L": "-y"}, "tibia": {"R": "+y", "L": "-y"}},
        "foot": {"link": "{leg}_shank", "point": [0.0, 0.0, -d.shank_length], "radius": d.shank_radius},
    }


def small_description_text(d: SmallDimensions) -> str:
    return json.dumps(small_description(d), indent=2) + "\n"


def small_total_mass(d: SmallDimensions) -> float:
    return d.base_mass + 6 * (d.hip_mass + d.thigh_mass + d.shank_mass)


# ------------------------------------------------------------------------------- the third robot
# A hobby-servo hexapod written the way CAD exporters and hand-made URDFs write them: its own leg and joint
# names (lf, lm, lr, rf, rm, rr; j_c1_*, j_thigh_*, j_tibia_*), the left legs first and the joints grouped by
# kind after all the links, the thigh frames rolled so every pitch axis is the local z, the tibia hanging down
# at angle 0, a sphere foot on a fixed-joint link, an IMU on a fixed joint, capsules sized with `length`,
# inertias written in rotated frames. Its description (servo_hexapod.json) maps it without an edit of the file.
SERVO_LEGS = {"RF": "rf", "RM": "rm", "RB": "rr", "LB": "lr", "LM": "lm", "LF": "lf"}  # env leg -> its name
SERVO_FILE_ORDER = ("lf", "lm", "lr", "rf", "rm", "rr")
SERVO_PARTS = {"coxa": "c1", "femur": "thigh", "tibia": "tibia"}
SERVO_HIP_XYZ = {"lf": (0.12, 0.06, 0.0), "lm": (0.0, 0.1, 0.0), "lr": (-0.12, 0.06, 0.0),
                 "rf": (0.12, -0.06, 0.0), "rm": (0.0, -0.1, 0.0), "rr": (-0.12, -0.06, 0.0)}
SERVO_MOUNT_YAW = {"lf": math.pi / 4, "lm": math.pi / 2, "lr": 3 * math.pi / 4,
                   "rf": -math.pi / 4, "rm": -math.pi / 2, "rr": -3 * math.pi / 4}  # diagonal corner legs


@dataclass(frozen=True)
class ServoDimensions:
    body_size: tuple[float, float, float] = (0.28, 0.16, 0.045)
    body_mass: float = 0.95
    imu_mass: float = 0.02
    imu_xyz: tuple[float, float, float] = (0.03, 0.0, 0.03)
    coxa_length: float = 0.052
    coxa_mass: float = 0.055
    coxa_box: tuple[float, float, float] = (0.045, 0.032, 0.036)  # the servo, along the coxa
    thigh_length: float = 0.082
    thigh_radius: float = 0.012
    thigh_mass: float = 0.07
    tibia_length: float = 0.14  # knee to the foot centre
    tibia_radius: float = 0.01
    tibia_mass: float = 0.06
    foot_radius: float = 0.011
    foot_mass: float = 0.008
    effort: float = 1.5  # N m: hobby servos
    velocity: float = 5.6
    # limits in hexwarp's planar convention (femur + = down, knee 0 = in line with the thigh, + = down); the
    # URDF's own follow from its axes and zero pose (servo_limits)
    coxa_limits: tuple[float, float] = (-1.2, 1.2)
    femur_limits: tuple[float, float] = (-1.5, 1.5)
    knee_limits: tuple[float, float] = (0.1, 2.8)


def servo_limits(d: ServoDimensions) -> dict[str, tuple[float, float]]:
    """URDF limits: the pitch axes are the rolled frames' z (angle -> -angle), the tibia hangs down at 0."""
    def urdf(lo: float, hi: float, offset: float) -> tuple[float, float]:
        a, b = offset - lo, offset - hi
        return (round(min(a, b), 6), round(max(a, b), 6))

    return {"coxa": d.coxa_limits, "femur": urdf(*d.femur_limits, 0.0), "tibia": urdf(*d.knee_limits, math.pi / 2)}


def _inertial_full(m: float, com: Vec3, rpy: Vec3, inertia: Vec3) -> str:
    """An <inertial> whose principal axes are rotated by rpy (how CAD exports write them)."""
    ixx, iyy, izz = inertia
    return (f'    <inertial>\n      <origin xyz="{com[0]:.6g} {com[1]:.6g} {com[2]:.6g}" '
            f'rpy="{rpy[0]:.9g} {rpy[1]:.9g} {rpy[2]:.9g}"/>\n      <mass value="{m:.6g}"/>\n'
            f'      <inertia ixx="{ixx:.6e}" ixy="0" ixz="0" iyy="{iyy:.6e}" iyz="0" izz="{izz:.6e}"/>\n'
            "    </inertial>\n")


def _capsule_length_x(radius: float, length: float, x0: float, x1: float) -> str:
    """A capsule along the link's x axis, sized with `length` (the spelling Newton does not read)."""
    return (f'    <collision>\n      <origin xyz="{(x0 + x1) / 2:.6g} 0 0" rpy="0 1.5707963 0"/>\n'
            f'      <geometry><capsule radius="{radius:.6g}" length="{length:.6g}"/></geometry>\n'
            "    </collision>\n")


def servo_urdf_text(d: ServoDimensions) -> str:
    sx, sy, sz = d.body_size
    out = ['<?xml version="1.0"?>\n<robot name="servo_hexapod">\n',
           "  <!-- generated by robots/generate_hexapod.py; edit that file, not this one -->\n",
           '  <link name="MP_BODY">\n', _inertial_xml(d.body_mass, (0, 0, 0), box_inertia(d.body_mass, sx, sy, sz)),
           f'    <visual>\n      <geometry><box size="{sx} {sy} {sz}"/></geometry>\n    </visual>\n'
           f'    <collision>\n      <origin xyz="0 0 0" rpy="0 0 0"/>\n'
           f'      <geometry><box size="{sx} {sy} {sz}"/></geometry>\n    </collision>\n  </link>\n',
           '  <link name="imu_link">\n',
           _inertial_xml(d.imu_mass, (0, 0, 0), box_inertia(d.imu_mass, 0.02, 0.02, 0.01)),
           "  </link>\n"]
    cx, cy, cz = d.coxa_box
    rod_y = rod_inertia_x(d.thigh_mass, d.thigh_radius, d.thigh_length)
    tibia_rod = rod_inertia_x(d.tibia_mass, d.tibia_radius, d.tibia_length)
    for leg in SERVO_FILE_ORDER:
        out.append(f'  <link name="c1_{leg}">\n')
        out.append(_inertial_xml(d.coxa_mass, (d.coxa_length / 2, 0, 0), box_inertia(d.coxa_mass, cx, cy, cz)))
        out.append(f'    <collision>\n      <origin xyz="{d.coxa_length / 2:.6g} 0 0" rpy="0 0 0"/>\n'
                   f'      <geometry><box size="{cx} {cy} {cz}"/></geometry>\n    </collision>\n  </link>\n')
        # the thigh's rod runs along its x; written as a rod along z turned by pitch pi/2 (principal axes rotated)
        out.append(f'  <link name="thigh_{leg}">\n')
        out.append(_inertial_full(d.thigh_mass, (d.thigh_length / 2, 0, 0), (0, math.pi / 2, 0),
                                  (rod_y[1], rod_y[2], rod_y[0])))
        out.append(_capsule_length_x(d.thigh_radius, d.thigh_length - 2 * d.thigh_radius, d.thigh_radius,
                                     d.thigh_length - d.thigh_radius))
        out.append("  </link>\n")
        out.append(f'  <link name="tibia_{leg}">\n')
        out.append(_inertial_xml(d.tibia_mass, (d.tibia_length / 2, 0, 0), tibia_rod))
        # the shaft stops short of the foot so only the foot touches flat ground
        out.append(_capsule_length_x(d.tibia_radius, d.tibia_length * 0.55, d.tibia_length * 0.1,
                                     d.tibia_length * 0.65))
        out.append("  </link>\n")
        out.append(f'  <link name="foot_{leg}">\n')
        out.append(_inertial_xml(d.foot_mass, (0, 0, 0), (2 / 5 * d.foot_mass * d.foot_radius**2,) * 3))
        out.append(f'    <collision>\n      <geometry><sphere radius="{d.foot_radius:.6g}"/></geometry>\n'
                   "    </collision>\n  </link>\n")
    limits = servo_limits(d)
    for part in ("coxa", "femur", "tibia"):
        for leg in SERVO_FILE_ORDER:
            name = f"j_{SERVO_PARTS[part]}_{leg}"
            if part == "coxa":
                parent, child, xyz, rpy = "MP_BODY", f"c1_{leg}", SERVO_HIP_XYZ[leg], (0.0, 0.0, SERVO_MOUNT_YAW[leg])
            elif part == "femur":
                parent, child, xyz, rpy = f"c1_{leg}", f"thigh_{leg}", (d.coxa_length, 0, 0), (math.pi / 2, 0.0, 0.0)
            else:
                parent, child = f"thigh_{leg}", f"tibia_{leg}"
                xyz, rpy = (d.thigh_length, 0, 0), (0.0, 0.0, -math.pi / 2)
            lo, hi = limits[part]
            out.append(f'  <joint name="{name}" type="revolute">\n    <parent link="{parent}"/>\n'
                       f'    <child link="{child}"/>\n'
                       f'    <origin xyz="{xyz[0]:.6g} {xyz[1]:.6g} {xyz[2]:.6g}" rpy="{rpy[0]:.9g} {rpy[1]:.9g} '
                       f'{rpy[2]:.9g}"/>\n    <axis xyz="0 0 1"/>\n'
                       f'    <limit lower="{lo}" upper="{hi}" effort="{d.effort}" velocity="{d.velocity}"/>\n'
                       "  </joint>\n")
    for leg in SERVO_FILE_ORDER:
        out.append(f'  <joint name="j_foot_{leg}" type="fixed">\n    <parent link="tibia_{leg}"/>\n'
                   f'    <child link="foot_{leg}"/>\n    <origin xyz="{d.tibia_length:.6g} 0 0" rpy="0 0 0"/>\n'
                   "  </joint>\n")
    ix, iy, iz = d.imu_xyz
    out.append('  <joint name="j_imu" type="fixed">\n    <parent link="MP_BODY"/>\n    <child link="imu_link"/>\n'
               f'    <origin xyz="{ix:.6g} {iy:.6g} {iz:.6g}" rpy="0 0 0"/>\n  </joint>\n')
    out.append("</robot>\n")
    return "".join(out)


def servo_description(d: ServoDimensions) -> dict:
    """The robot description beside servo_hexapod.urdf: names, axes, the foot link, and gains and commands from
    the robot's own numbers (derive_defaults)."""
    return {
        "urdf": "servo_hexapod.urdf",
        "legs": dict(SERVO_LEGS),
        "joints": {"pattern": "j_{part}_{leg}", "parts": dict(SERVO_PARTS)},
        "axes": {"coxa": "+z", "femur": "+z", "tibia": "+z"},
        "foot": {"link": "foot_{leg}", "sphere": True},
        "derive_defaults": True,
    }


def servo_description_text(d: ServoDimensions) -> str:
    return json.dumps(servo_description(d), indent=2) + "\n"


def servo_total_mass(d: ServoDimensions) -> float:
    return d.body_mass + d.imu_mass + 6 * (d.coxa_mass + d.thigh_mass + d.tibia_mass + d.foot_mass)


def main() -> None:
    d = Dimensions()
    (HERE / "hexapod.urdf").write_text(urdf_text(d))
    print(numbers_table(d))
    small = SmallDimensions()
    (HERE / "small_hexapod.urdf").write_text(small_urdf_text(small))
    (HERE / "small_hexapod.json").write_text(small_description_text(small))
    print(f"small_hexapod: {small_total_mass(small):.2f} kg")
    servo = ServoDimensions()
    (HERE / "servo_hexapod.urdf").write_text(servo_urdf_text(servo))
    (HERE / "servo_hexapod.json").write_text(servo_description_text(servo))
    print(f"servo_hexapod: {servo_total_mass(servo):.3f} kg")


if __name__ == "__main__":
    main()
