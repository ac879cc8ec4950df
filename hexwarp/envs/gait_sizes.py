"""A robot's own sizes in an env config, and the build-time check that an action mode fits the robot.

The config's defaults are the packaged robot's numbers; :func:`resolve_gait` gives another robot its own
(hexwarp.robot.rules) where the config keeps them, and :func:`check_stride` refuses a config whose stance
or action range leaves a leg's reach or joint limits, naming every failing leg and the keys to change.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import numpy as np

from hexwarp.config_check import BuildCheckError
from hexwarp.envs.actions import action_term_class
from hexwarp.robot import rules
from hexwarp.robot.layout import LEGS, PARTS
from hexwarp.robot.rules import COMMAND_FIELDS, CONTROL_FIELDS, GAIT_FIELDS, commands_from_rules

if TYPE_CHECKING:
    from hexwarp.robot.model import RobotSpec


def resolve_gait(cfg: Any, spec: RobotSpec) -> Any:
    """The env config with the robot's own sizes (and, if its description asks, gains and commands) where the
    config keeps the defaults.

    The config's defaults are the packaged robot's numbers; a field still at that default takes this
    robot's value (its description's, else GAIT_RULES), a field set to anything else is kept. On the
    packaged robot nothing changes. A config cannot tell "left at the default" from "set to the default",
    so to run another robot with exactly a packaged number, state it in that robot's description ("gait").
    With "derive_defaults" in the description, robot.kp, robot.kd, robot.armature, commands.lin_vel_x and
    commands.ang_vel_yaw follow DEFAULT_RULES the same way (the commands from the resolved stride and the
    config's CPG).
    """
    if spec.gait is None:
        return cfg
    sections = {"robot": cfg.robot, "action": cfg.action}
    packaged = {"robot": type(cfg.robot)(), "action": type(cfg.action)()}
    changes: dict[str, dict[str, Any]] = {"robot": {}, "action": {}, "commands": {}}
    for name, section in GAIT_FIELDS.items():
        if getattr(sections[section], name) == getattr(packaged[section], name):
            value = getattr(spec.gait, name)
            if value != getattr(sections[section], name):
                changes[section][name] = value
    if spec.derive_defaults and spec.control is not None:
        for name in CONTROL_FIELDS:
            if getattr(cfg.robot, name) == getattr(packaged["robot"], name):
                changes["robot"][name] = getattr(spec.control, name)
        derived = derived_commands(spec, cfg, changes)
        for name in COMMAND_FIELDS:
            if getattr(cfg.commands, name) == getattr(type(cfg.commands)(), name):
                changes["commands"][name] = derived[name]
    if not any(changes.values()):
        return cfg
    return dataclasses.replace(cfg, robot=dataclasses.replace(cfg.robot, **changes["robot"]),
                               action=dataclasses.replace(cfg.action, **changes["action"]),
                               commands=dataclasses.replace(cfg.commands, **changes["commands"]))


def derived_commands(spec: RobotSpec, cfg: Any, changes: dict[str, dict[str, Any]] | None = None
                     ) -> dict[str, tuple[float, float]]:
    """DEFAULT_RULES' commands for a config (with `changes` of resolve_gait applied to its robot and action)."""
    changes = changes or {}
    radius = changes.get("robot", {}).get("stance_radius", cfg.robot.stance_radius)
    d_step = changes.get("action", {}).get("d_step_range", cfg.action.d_step_range)[1]
    return commands_from_rules(spec, radius, d_step, step_frequency(cfg))


def step_frequency(cfg: Any) -> float:
    """The step frequency (Hz) of a config's CPG once locked (hexwarp.kernels.cpg.locked_step_frequency)."""
    from hexwarp.kernels.cpg import locked_step_frequency  # deferred: reading a config needs no Warp

    return locked_step_frequency(cfg.cpg.omega, cfg.cpg.coupling, cfg.cpg.mu, cfg.cpg.phases)


def check_stride(spec: RobotSpec, cfg: Any) -> None:
    """Build-time check: the nominal stance and the whole action range stay inside each leg's reach and
    joint limits. The error names every failing leg, its worst margin and the keys to change."""
    m = stride_margins(spec, cfg)
    bad = []
    for li, leg in enumerate(LEGS):
        if m["reach"][li] <= 0:
            bad.append(f"leg {spec.leg_label(li)}: foot targets leave the reach by {-m['reach'][li]:.4f} m")
        for pi, part in enumerate(PARTS):
            k = 3 * li + pi
            if m["limit"][k] < 0:
                bad.append(f"leg {spec.leg_label(li)}: joint {spec.joint_names[k]} ({part}) goes "
                           f"{-m['limit'][k]:.4f} rad past "
                           f"its limits [{spec.q_lower[k]:.3f}, {spec.q_upper[k]:.3f}]")
    if bad:
        keys = {"cpg_rl": "action.d_step_range, action.k1_range", "cpg": "action.fixed_d_step, action.fixed_k1",
                "foot_rl": ""}.get(cfg.action.mode, "action.d_step_range, action.k1_range")
        raise BuildCheckError(
            f"robot {spec.urdf_path}, action.mode {cfg.action.mode!r}: the nominal stance (robot.stance_radius = "
            f"{cfg.robot.stance_radius:g}, robot.stance_height = {cfg.robot.stance_height:g} m) or the action range "
            f"is out of the robot's reach or joint limits: " + "; ".join(bad)
            + f". Change robot.stance_radius, robot.stance_height{', ' + keys if keys else ''} "
            "(or leave them at their defaults to get this robot's own sizes, robots/README.md)")


def stride_margins(spec: RobotSpec, cfg: Any) -> dict[str, np.ndarray]:
    """hexwarp.robot.rules.stride_margins over a config's action range: what is swept is the action term's
    `stride_envelope` (cpg_rl: the whole action range over the oscillator's cycle; cpg: its fixed parameters;
    foot_rl: the nominal stance, its offsets are clamped by the IK by design)."""
    a, r = cfg.action, cfg.robot
    return rules.stride_margins(spec, r.stance_radius, r.stance_height, a.k2,
                                action_term_class(a.mode).stride_envelope(a))


def tightest(spec: RobotSpec, cfg: Any) -> dict[str, str]:
    """Over a config's action range: the leg nearest its reach and the joint nearest a limit."""
    return rules.tightest(spec, stride_margins(spec, cfg))
