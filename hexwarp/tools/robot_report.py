"""`hexwarp robot [ROBOT]`: what hexwarp made of a robot file, checked before anything trains on it.

It prints the measured legs, joint conventions, sizes, gains and commands (and where each came from), the
stride margins of an action mode, and stands the robot for a second in plain physics (hexwarp.robot.check);
anything wrong exits 2 with every problem listed.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from hexwarp.envs.config import EnvCfg, with_overrides
from hexwarp.envs.gait_sizes import (check_stride, derived_commands, resolve_gait, step_frequency, stride_margins,
                                     tightest)
from hexwarp.robot.layout import NUM_LEGS
from hexwarp.robot.rules import (ARMATURE_PER_LEG_INERTIA, COMMAND_FIELDS, COMMAND_SPEED_SHARE, COMMAND_YAW_FOOT_SPEED,
                                 CONTROL_FIELDS, GAIT_FIELDS, PD_DAMPING_RATIO, PD_SATURATION_RAD)
from hexwarp.robot.model import RobotSpec
from hexwarp.robot.spec import DEFAULT_URDF, load_robot_spec, oversized_shapes
from hexwarp.robot.urdf import RobotFileError

PROG = "hexwarp robot"


def summary(spec: RobotSpec, mode: str = "cpg_rl", cfg: Any = None) -> str:
    """What hexwarp made of a robot: geometry per leg, joint conventions, sizes, gains and commands (and where
    they came from), and the stride margins of action mode `mode` with what a default config gets (`cfg`: that
    config, resolved; made here if not given)."""
    if cfg is None:
        cfg = resolve_gait(with_overrides(EnvCfg(), {"robot.urdf": spec.urdf_path, "action.mode": mode}), spec)
    lines = [f"robot {spec.urdf_path}" + (f" (description {spec.description_path})" if spec.description_path else
                                         " (no description: the packaged convention)"),
             f"mass {spec.total_mass:.3f} kg, base link {spec.base_link!r}, foot radius {spec.foot_radius:.4f} m"]
    if spec.folded_links:
        lines.append(f"folded {len(spec.folded_links)} fixed-joint links into their parents: "
                     + ", ".join(f"{a} -> {b}" for a, b in spec.folded_links.items()))
    if spec.length_capsules:
        lines.append(f"{spec.length_capsules} capsules sized with 'length' (given to the simulator as their 'height')")
    lines.append("leg        hip x, y, z (m)        yaw (deg)  coxa    femur   tibia   signs     offsets (rad)")

    def nums(v, digits: int = 4) -> str:
        return ", ".join(f"{x:+.{digits}f}" for x in np.atleast_1d(v))

    for li in range(NUM_LEGS):
        k = slice(3 * li, 3 * li + 3)
        lines.append(f"{spec.leg_label(li):<10} {nums(spec.hip_positions[li], 3):<22} "
                     f"{math.degrees(spec.mount_yaw[li]):>8.1f}  {spec.coxa_length[li]:.4f}  "
                     f"{spec.femur_length[li]:.4f}  {spec.tibia_length[li]:.4f}  "
                     f"{' '.join(f'{int(x):+d}' for x in spec.joint_sign[k]):<9} {nums(spec.joint_offset[k], 3)}")
    for name, section in GAIT_FIELDS.items():
        value = getattr(getattr(cfg, section), name)
        source = "rules" if spec.gait and name in spec.gait.from_rules else "description"
        shown = f"({', '.join(f'{x:.4f}' for x in value)})" if isinstance(value, tuple) else f"{value:.4f}"
        lines.append(f"{section}.{name} = {shown} m ({source})")
    if spec.gait is not None and spec.gait.stride_bound:
        lines.append(f"the rules' stride sizes x {spec.gait.stride_factor:.4f}, bound by {spec.gait.stride_bound}")
    lines.extend(_defaults_lines(spec, cfg))
    m = stride_margins(spec, cfg)
    worst = tightest(spec, cfg)
    lines.append(f"{mode}: the feet stay {m['reach'].min():.4f} m inside the reach and the joints "
                 f"{m['limit'].min():.4f} rad inside their limits (nearest: {worst['reach']}; {worst['limit']})")
    return "\n".join(lines)


def _defaults_lines(spec: RobotSpec, cfg: Any) -> list[str]:
    """robot.kp, robot.kd, robot.armature and the commands: the value in use, and what DEFAULT_RULES give."""
    if spec.control is None:
        return []
    c = spec.control
    commands = derived_commands(spec, cfg)
    units = {"kp": "N m/rad", "kd": "N m s/rad", "armature": "kg m^2", "lin_vel_x": "m/s", "ang_vel_yaw": "rad/s"}
    why = {"kp": f"effort {c.effort:g} N m / {PD_SATURATION_RAD:g} rad",
           "kd": f"damping ratio {PD_DAMPING_RATIO:g} on I_leg {c.leg_inertia:.4g} + armature {c.armature:.4g} kg m^2",
           "armature": f"{ARMATURE_PER_LEG_INERTIA:g} x I_leg {c.leg_inertia:.4g} kg m^2",
           "lin_vel_x": f"{COMMAND_SPEED_SHARE} x 4 x d_step {cfg.action.d_step_range[1]:.4f} m x "
                        f"{step_frequency(cfg):.3f} Hz",
           "ang_vel_yaw": f"{COMMAND_YAW_FOOT_SPEED:g} x the top speed / the nominal feet's radius"}
    rule = {**{k: getattr(c, k) for k in CONTROL_FIELDS}, **commands}
    lines = []
    for section, names in (("robot", CONTROL_FIELDS), ("commands", COMMAND_FIELDS)):
        for name in names:
            value = getattr(getattr(cfg, section), name)
            shown = f"({value[0]:.4g}, {value[1]:.4g})" if isinstance(value, tuple) else f"{value:.4g}"
            ruled = rule[name]
            ruled_s = f"({ruled[0]:.4g}, {ruled[1]:.4g})" if isinstance(ruled, tuple) else f"{ruled:.4g}"
            if not spec.derive_defaults:
                source = f"packaged; the rules give {ruled_s}: {why[name]}"
            elif value == ruled:
                source = f"derived: {why[name]}"
            else:
                source = f"set; the rules give {ruled_s}: {why[name]}"
            lines.append(f"{section}.{name} = {shown} {units[name]} ({source})")
    if not spec.derive_defaults:
        lines.append('("derive_defaults": true in the robot\'s description makes the rules\' gains and commands its '
                     "defaults)")
    return lines


def main(argv: list[str] | None = None) -> int:
    """`hexwarp robot [ROBOT]`: load a robot (URDF or description), print what hexwarp made of it, and
    stand it for a second; exit 2 if anything is wrong with it."""
    import argparse

    p = argparse.ArgumentParser(prog=PROG, description=main.__doc__)
    p.add_argument("robot", nargs="?", default=str(DEFAULT_URDF), help="a URDF or a robot description .json")
    p.add_argument("--mode", default="cpg_rl", choices=("cpg_rl", "foot_rl", "cpg"), help="action mode to check")
    p.add_argument("--stand", type=float, default=1.0, metavar="SECONDS",
                   help="stand the robot this long in plain physics (0: skip)")
    args = p.parse_args(argv)
    if not (math.isfinite(args.stand) and 0 <= args.stand <= 60):
        p.error(f"--stand {args.stand}: must be seconds in [0, 60]")
    try:
        spec = load_robot_spec(args.robot)
    except RobotFileError as e:
        print(f"error: {e}")
        return 2
    cfg = resolve_gait(with_overrides(EnvCfg(), {"robot.urdf": spec.urdf_path, "action.mode": args.mode}), spec)
    print(summary(spec, args.mode, cfg))
    problems = oversized_shapes(spec)
    try:
        check_stride(spec, cfg)
    except ValueError as e:
        problems.append(str(e))
    if args.stand > 0:
        from hexwarp.robot.check import stand  # deferred: it needs the simulator

        r = cfg.robot
        result = stand(spec, stance_radius=r.stance_radius, stance_height=r.stance_height, kp=r.kp, kd=r.kd,
                       armature=r.armature, seconds=args.stand)
        print(result.line())
        problems += result.problems
    for problem in problems:
        print(f"error: {problem}")
    return 2 if problems else 0


def cli(argv: list[str] | None = None) -> None:
    """The command line (`hexwarp robot`): exit status 2 when anything is wrong with the robot."""
    raise SystemExit(main(argv))


if __name__ == "__main__":
    cli()
