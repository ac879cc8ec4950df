"""The sizes, gains and commands hexwarp derives for a robot from its geometry, and the stride geometry they
are checked with.

GAIT_RULES give the stance and stride sizes as fractions of the leg reach, DEFAULT_RULES the PD gains,
armature and command ranges (applied only where a robot's description asks for them); both reproduce the
packaged robot's hand-tuned numbers within 3 %, so another robot of the same proportions gets the same
gait scaled by size. :func:`stride_margins` sweeps foot targets over an action range and reports how far
each leg stays inside its reach and its joint limits: the rules fit the stride with it here, the env
checks every action mode with it at build time (hexwarp.envs.gait_sizes).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from hexwarp.robot.layout import PARTS
from hexwarp.robot.model import ControlDefaults, RobotSpec

# ------------------------------------------------------------------------------------------ gait sizes
# Fractions of the leg reach L = femur + tibia (the shortest leg's), chosen so that they reproduce the
# packaged robot's hand-tuned numbers within 3 % (tests/test_robot.py checks it): on another robot of
# the same proportions they give the same gait scaled by size.
GAIT_RULES: dict[str, str] = {
    "stance_radius": "coxa + 0.48 L (foot distance from the coxa axis)",
    "stance_height": "0.39 L (foot centre below the femur joint)",
    "d_step_range": "(0, min(0.39 L, 0.8 stance_radius tan(0.9 q_coxa)))  (q_coxa: the smallest coxa limit)",
    "k1_range": "(0, 0.33 L)",
    "fixed_d_step": "0.30 L, at most the top of d_step_range",
    "fixed_k1": "0.17 L",
    "foot_offset_scale": "(0.39 L, 0.39 L, 0.26 L)",
    "then": "d_step_range, k1_range, fixed_d_step and fixed_k1 (those from the rules) shrink by one common factor "
            "(bisection) until the whole cpg_rl action range stays 0.03 L inside the reach and 0.03 rad inside "
            "every joint limit",
}
STRIDE_MARGIN_REACH = 0.03  # x L
STRIDE_MARGIN_LIMIT = 0.03  # rad
STRIDE_FIELDS = ("d_step_range", "k1_range", "fixed_d_step", "fixed_k1")


GAIT_FIELDS: dict[str, str] = {  # gait field -> the config section that holds it
    "stance_radius": "robot", "stance_height": "robot", "d_step_range": "action", "k1_range": "action",
    "fixed_d_step": "action", "fixed_k1": "action", "foot_offset_scale": "action"}


def gait_from_rules(coxa: np.ndarray, femur: np.ndarray, tibia: np.ndarray, coxa_limit: float) -> dict[str, Any]:
    """GAIT_RULES evaluated for one robot (coxa_limit: the smallest |coxa limit|, rad)."""
    reach = float(np.min(femur + tibia))
    radius = float(np.mean(coxa)) + 0.48 * reach
    d_max = min(0.39 * reach, 0.8 * radius * math.tan(0.9 * min(coxa_limit, 1.5)))
    return {"stance_radius": radius, "stance_height": 0.39 * reach, "d_step_range": (0.0, d_max),
            "k1_range": (0.0, 0.33 * reach), "fixed_d_step": min(0.30 * reach, d_max), "fixed_k1": 0.17 * reach,
            "foot_offset_scale": (0.39 * reach, 0.39 * reach, 0.26 * reach)}


# ------------------------------------------------------------------------------------------ control defaults
# Fitted to the packaged robot (within 3 %, tests/test_robot_defaults.py), applied only to a robot whose description
# asks for them ("derive_defaults": true): a kept policy stores the config it was trained with as defaults
# plus changes, so deriving for every robot would silently change how a policy trained on packaged values
# replays (robots/README.md, "Using another robot").
PD_SATURATION_RAD = 0.237  # kp = effort / this: the packaged robot's 23.7 N m at kp 100


ARMATURE_PER_LEG_INERTIA = 0.55  # its 0.01 kg m^2 over its leg's 0.0182 kg m^2


PD_DAMPING_RATIO = 1.5  # its kd 5 on kp 100 and leg + armature 0.0282 kg m^2: heavily damped (touch-down)


COMMAND_SPEED_SHARE = (0.56, 0.70)  # of 4 d_step f: its 0.8-1.0 m/s at d_step 0.18 m and 2.0 Hz


COMMAND_YAW_FOOT_SPEED = 0.049  # share of the top speed the yaw rate gives the nominal feet: its +-0.1 rad/s
DEFAULT_RULES: dict[str, str] = {
    "robot.kp": "effort / 0.237 rad (the weakest joint's effort limit; the torque saturates 0.237 rad off target)",
    "robot.armature": "0.55 I_leg (I_leg: femur and tibia links about the femur axis at the nominal stance)",
    "robot.kd": "2 x 1.5 sqrt(kp (I_leg + armature)) (damping ratio 1.5)",
    "commands.lin_vel_x": "(0.56, 0.70) x 4 d_step f (d_step: the top of action.d_step_range, f: the CPG's "
                          "locked step frequency; 4 d f is the speed of a foot that slips nowhere)",
    "commands.ang_vel_yaw": "+-0.049 x the top of lin_vel_x / R (R: mean distance of the nominal feet from the "
                            "base centre)",
}
CONTROL_FIELDS = ("kp", "kd", "armature")  # robot.* fields DEFAULT_RULES sets
COMMAND_FIELDS = ("lin_vel_x", "ang_vel_yaw")  # commands.* fields DEFAULT_RULES sets


def control_from_rules(spec: RobotSpec, leg_inertia: float) -> ControlDefaults:
    effort = float(np.min(spec.effort_limit))
    kp = effort / PD_SATURATION_RAD
    armature = ARMATURE_PER_LEG_INERTIA * leg_inertia
    kd = 2.0 * PD_DAMPING_RATIO * math.sqrt(kp * (leg_inertia + armature))
    return ControlDefaults(kp=_round4(kp), kd=_round4(kd), armature=_round4(armature), effort=effort,
                           leg_inertia=leg_inertia)


def _round4(x: float) -> float:
    """Four significant digits: a derived default reads as a number someone chose (it is no more precise)."""
    return float(f"{x:.4g}")


def commands_from_rules(spec: RobotSpec, stance_radius: float, d_step: float, step_hz: float
                        ) -> dict[str, tuple[float, float]]:
    """commands.lin_vel_x and ang_vel_yaw of DEFAULT_RULES for a stance, a top half stride d_step (m) and the
    CPG's step frequency (Hz)."""
    top = 4.0 * d_step * step_hz
    vx = (COMMAND_SPEED_SHARE[0] * top, COMMAND_SPEED_SHARE[1] * top)
    feet = spec.hip_positions[:, :2] + stance_radius * np.stack([np.cos(spec.mount_yaw), np.sin(spec.mount_yaw)], 1)
    yaw = COMMAND_YAW_FOOT_SPEED * vx[1] / float(np.mean(np.linalg.norm(feet, axis=1)))
    return {"lin_vel_x": (_round4(vx[0]), _round4(vx[1])), "ang_vel_yaw": (-_round4(yaw), _round4(yaw))}


# ------------------------------------------------------------------------------------------ stride geometry
# The oscillator's locked cycle (measured, hexwarp.kernels.cpg's docstring): x sweeps [-1, 1] while y reaches
# this amplitude.
LOCKED_CYCLE = 1.06
# The cpg_rl action range the rule-made stride sizes must fit besides their own sizes: the stepping
# directions and the stance slope of the paper's action (ActionCfg's defaults; tests/test_robot.py checks
# they agree), so a robot's defaults do not depend on a config it has not been given yet.
RULE_PHI_RANGE = (-0.4, 0.4)  # rad
RULE_K2 = 0.01

Envelope = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def locked_cycle(samples: int = 61) -> tuple[np.ndarray, np.ndarray]:
    """The oscillator's (x, y) over one locked cycle."""
    th = np.linspace(0, 2 * np.pi, samples)
    return np.cos(th), LOCKED_CYCLE * np.sin(th)


def cpg_rl_envelope(d_step_range: tuple[float, float], phi_range: tuple[float, float],
                    k1_range: tuple[float, float]) -> Envelope:
    """Every stride length, direction and lift of a cpg_rl action range over the whole cycle: the sweep
    (d_step, phi, k1 samples; the cycle's x, y) of :func:`stride_margins`."""
    return (np.linspace(*d_step_range, 5), np.linspace(*phi_range, 5), np.array(k1_range), *locked_cycle())


def stride_margins(spec: RobotSpec, stance_radius: float, stance_height: float, k2: float,
                   envelope: Envelope) -> dict[str, np.ndarray]:
    """Worst reach margin (m, per leg) and joint-limit margin (rad, per joint; also to each limit apart) over
    an envelope of (d_step, phi, k1) samples and the oscillator's (x, y) around the nominal stance.

    The mapping is hexwarp.kernels.mapping's: the foot moves -d x along phi, and z = -h + k1 y in swing
    (y > 0), -h + k2 y in stance.
    """
    nom = spec.nominal_feet(stance_radius, stance_height)
    d, phi, k1, x, y = envelope
    D, P, K, X = np.meshgrid(d, phi, k1, np.arange(x.size), indexing="ij")
    xs, ys = x[X], y[X]
    zs = np.where(ys > 0, K * ys, k2 * ys)
    off = np.stack([-D * xs * np.cos(P), -D * xs * np.sin(P), zs], axis=-1).reshape(-1, 1, 3)
    q, reach = spec.ik(nom[None] + off)
    reach_margin = (spec.femur_length + spec.tibia_length - reach).min(axis=0)
    fold_margin = (reach - np.abs(spec.femur_length - spec.tibia_length)).min(axis=0)
    # joint limits only where the leg can reach at all (an unreachable target has no angles to check)
    reachable = np.repeat((reach <= spec.femur_length + spec.tibia_length)
                          & (reach >= np.abs(spec.femur_length - spec.tibia_length)), 3, axis=-1)
    lower = np.where(reachable, q - spec.q_lower, np.inf).min(axis=0)
    upper = np.where(reachable, spec.q_upper - q, np.inf).min(axis=0)
    return {"reach": np.minimum(reach_margin, fold_margin), "limit": np.minimum(lower, upper),
            "limit_lower": lower, "limit_upper": upper}


def tightest(spec: RobotSpec, margins: dict[str, np.ndarray]) -> dict[str, str]:
    """Of :func:`stride_margins`: the leg nearest its reach and the joint nearest a limit (which limit, how near)."""
    m = margins
    leg = int(np.argmin(m["reach"]))
    k = int(np.argmin(m["limit"]))
    lower = m["limit_lower"][k] <= m["limit_upper"][k]
    side, value = ("lower", spec.q_lower[k]) if lower else ("upper", spec.q_upper[k])
    return {"reach": f"leg {spec.leg_label(leg)}'s reach ({m['reach'][leg]:.4f} m inside it)",
            "limit": f"joint {spec.joint_names[k]} ({PARTS[k % 3]}) at its {side} limit {value:+.3f} rad "
                     f"({m['limit'][k]:.4f} rad inside it)"}


def fit_stride(spec: RobotSpec, gait: dict[str, Any], free: list[str]
               ) -> tuple[dict[str, Any], float, str | None]:
    """Shrink the rule-made stride sizes (`free`) by one factor until the cpg_rl range keeps the margins
    (GAIT_RULES).

    Returns the sizes, the factor and what binds the stride there (the joint and limit, or the leg's reach; None
    where nothing was shrunk)."""
    reach = float(np.min(spec.femur_length + spec.tibia_length))

    def scaled(f: float) -> dict[str, Any]:
        return {**gait, **{k: (gait[k][0], gait[k][1] * f) if isinstance(gait[k], tuple) else gait[k] * f
                           for k in free}}

    def margins_at(f: float) -> dict[str, np.ndarray]:
        g = scaled(f)
        return stride_margins(spec, g["stance_radius"], g["stance_height"], RULE_K2,
                              cpg_rl_envelope(g["d_step_range"], RULE_PHI_RANGE, g["k1_range"]))

    def fits(f: float) -> tuple[bool, bool]:
        m = margins_at(f)
        return bool(m["reach"].min() >= STRIDE_MARGIN_REACH * reach), bool(m["limit"].min() >= STRIDE_MARGIN_LIMIT)

    if not free or all(fits(1.0)) or not all(fits(0.0)):
        return gait, 1.0, None  # fits already, or the stance itself does not (the env's stride check reports it)
    lo, hi = 0.0, 1.0
    for _ in range(20):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if all(fits(mid)) else (lo, mid)
    factor = math.floor(lo * 1e4) / 1e4
    reach_ok, limit_ok = fits(hi)
    tight = tightest(spec, margins_at(hi))
    bound = " and ".join(tight[k] for k, good in (("reach", reach_ok), ("limit", limit_ok)) if not good)
    return scaled(factor), factor, bound
