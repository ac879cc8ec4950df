"""The hexapod as data: read and validate the URDF (and its description) once, then add it to Newton builders.

Everything the kernels need (leg geometry for IK, joint sign conventions, joint limits, effort
limits, nominal stance, stride sizes) is read from the robot's files here, so a user who brings
another six-legged robot gets a consistent IK, and a robot file the closed-form IK cannot serve
fails at build time with a message listing every problem instead of walking badly later.

A robot is a URDF plus an optional *description* (JSON, by default `<urdf stem>.json` beside the
URDF; robots/README.md documents the keys): which joint is which leg and part, the foot point, the
joint axes as the robot's author meant them, and optionally the stance and stride sizes. The leg
geometry is not taken on trust from the description: it is measured from the URDF's joint frames
at the zero pose (any frame orientation, tibia along x or z, negated axes), and only legs whose
coxa axis is vertical and whose femur and tibia axes are parallel and horizontal are accepted.
Without a description the packaged convention applies (joints `LEG_PART`, a foot sphere).
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import json
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hexwarp.config_check import BuildCheckError

LEGS: tuple[str, ...] = ("RF", "RM", "RB", "LB", "LM", "LF")
PARTS: tuple[str, ...] = ("coxa", "femur", "tibia")
JOINT_NAMES: tuple[str, ...] = tuple(f"{leg}_{part}" for leg in LEGS for part in PARTS)
NUM_LEGS = len(LEGS)
NUM_JOINTS = len(JOINT_NAMES)


def _robots_dir() -> Path:
    """The packaged robot files: robots/ is installed as the `hexwarp_robots` package (pyproject.toml),
    so a wheel carries them; a checkout run without installing reads its robots/ folder directly."""
    try:
        return Path(str(importlib.resources.files("hexwarp_robots")))
    except ModuleNotFoundError:
        return Path(__file__).resolve().parent.parent / "robots"


ROBOTS_DIR = _robots_dir()
DEFAULT_URDF = ROBOTS_DIR / "hexapod.urdf"
# the packaged convention, used for a URDF without a description
_PACKAGED_AXES = {"coxa": "+z", "femur": "+y", "tibia": "+y"}
_AXIS_NAMES = {"+x": (1.0, 0.0, 0.0), "-x": (-1.0, 0.0, 0.0), "+y": (0.0, 1.0, 0.0), "-y": (0.0, -1.0, 0.0),
               "+z": (0.0, 0.0, 1.0), "-z": (0.0, 0.0, -1.0)}
_TOL = 1e-5  # m / unit vectors: geometric tolerance of the planar-leg checks
DESCRIPTION_KEYS = ("urdf", "legs", "joints", "axes", "foot", "gait")


class RobotFileError(ValueError):
    """The robot file is missing, malformed, or not a hexapod the closed-form IK can drive."""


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
_STRIDE_FIELDS = ("d_step_range", "k1_range", "fixed_d_step", "fixed_k1")
GAIT_FIELDS: dict[str, str] = {  # gait field -> the config section that holds it
    "stance_radius": "robot", "stance_height": "robot", "d_step_range": "action", "k1_range": "action",
    "fixed_d_step": "action", "fixed_k1": "action", "foot_offset_scale": "action"}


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


def gait_from_rules(coxa: np.ndarray, femur: np.ndarray, tibia: np.ndarray, coxa_limit: float) -> dict[str, Any]:
    """GAIT_RULES evaluated for one robot (coxa_limit: the smallest |coxa limit|, rad)."""
    reach = float(np.min(femur + tibia))
    radius = float(np.mean(coxa)) + 0.48 * reach
    d_max = min(0.39 * reach, 0.8 * radius * math.tan(0.9 * min(coxa_limit, 1.5)))
    return {"stance_radius": radius, "stance_height": 0.39 * reach, "d_step_range": (0.0, d_max),
            "k1_range": (0.0, 0.33 * reach), "fixed_d_step": min(0.30 * reach, d_max), "fixed_k1": 0.17 * reach,
            "foot_offset_scale": (0.39 * reach, 0.39 * reach, 0.26 * reach)}


# ------------------------------------------------------------------------------------------ the spec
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


# ------------------------------------------------------------------------------------------ parsing helpers
class _Problems:
    """Collects every problem of a robot file, so that the user sees all of them at once."""

    def __init__(self, where: str) -> None:
        self.where, self.items = where, []

    def add(self, msg: str) -> None:
        self.items.append(msg)

    def raise_if_any(self) -> None:
        if len(self.items) == 1:
            raise RobotFileError(f"{self.where}: {self.items[0]}")
        if self.items:
            raise RobotFileError(f"{self.where}: {len(self.items)} problems:\n  - " + "\n  - ".join(self.items))


def _floats(text: str | None, n: int, what: str, problems: _Problems) -> tuple[float, ...] | None:
    try:
        vals = tuple(float(v) for v in (text or "").split())
    except ValueError:
        problems.add(f"{what}: cannot parse numbers from {text!r}")
        return None
    if len(vals) != n:
        problems.add(f"{what}: expected {n} numbers, got {text!r}")
        return None
    return vals


def _origin(elem: ET.Element, what: str, problems: _Problems) -> np.ndarray:
    """4x4 transform of a URDF <origin> (xyz, rpy = fixed-axis roll, pitch, yaw)."""
    o = elem.find("origin")
    xyz = _floats(o.get("xyz", "0 0 0"), 3, f"{what} origin xyz", problems) if o is not None else None
    rpy = _floats(o.get("rpy", "0 0 0"), 3, f"{what} origin rpy", problems) if o is not None else None
    return _transform(xyz or (0.0, 0.0, 0.0), rpy or (0.0, 0.0, 0.0))


def _transform(xyz, rpy) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    t = np.eye(4)
    t[:3, :3] = [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                 [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                 [-sp, cp * sr, cp * cr]]
    t[:3, 3] = xyz
    return t


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


# ------------------------------------------------------------------------------------------ the description
@dataclass(frozen=True)
class _Description:
    path: Path | None
    urdf: Path
    leg_names: dict[str, str]  # env leg -> the robot's leg name
    joint_names: dict[str, tuple[str, str, str]]  # env leg -> (coxa, femur, tibia) URDF joint names
    axes: dict[str, tuple[str, str, str]]  # env leg -> the axes the author declares, "+z" etc.
    foot_point: tuple[float, float, float] | None  # None: a sphere collision on the tibia link
    foot_radius: float | None
    gait: dict[str, Any]
    foot_links: dict[str, str] | None = None  # env leg -> the link the description says carries the foot


def description_beside(urdf: str | Path) -> Path | None:
    """The description JSON that belongs to a URDF: same folder and stem (hexapod.urdf -> hexapod.json)."""
    p = Path(urdf).with_suffix(".json")
    return p if p.is_file() else None


def _per_leg(value: Any, key: str, problems: _Problems) -> dict[str, Any]:
    """A value for every leg from one value, {"L": .., "R": ..} (sides) or {"RF": .., ...} (legs)."""
    if not isinstance(value, dict):
        return {leg: value for leg in LEGS}
    out = {}
    unknown = sorted(set(value) - set(LEGS) - {"L", "R"})
    if unknown:
        problems.add(f"{key}: unknown keys {unknown}; use the legs {list(LEGS)} or the sides 'L'/'R'")
    for leg in LEGS:
        if leg in value:
            out[leg] = value[leg]
        elif leg[0] in value:
            out[leg] = value[leg[0]]
        else:
            problems.add(f"{key}: no value for leg {leg}")
    return out


def _read_description(path: Path, urdf: Path | None) -> _Description:
    problems = _Problems(f"robot description {path}")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise RobotFileError(f"robot description {path} is not valid JSON: {e}") from e
    if not isinstance(data, dict):
        raise RobotFileError(f"robot description {path}: expected a JSON object with keys {list(DESCRIPTION_KEYS)}")
    unknown = sorted(set(data) - set(DESCRIPTION_KEYS))
    if unknown:
        problems.add(f"unknown keys {unknown}; valid: {list(DESCRIPTION_KEYS)}")
    if urdf is None:
        if "urdf" not in data:
            problems.add("names no 'urdf' (the robot file, relative to the description)")
            problems.raise_if_any()
        urdf = path.parent / str(data["urdf"])
    legs = data.get("legs", {leg: leg for leg in LEGS})
    if not isinstance(legs, dict) or sorted(legs) != sorted(LEGS):
        problems.add(f"legs = {legs!r}: must map each of the env's legs {list(LEGS)} (right front, middle, back, "
                     "left back, middle, front) to the robot's leg name")
        legs = {leg: leg for leg in LEGS}
    parts = PARTS
    joints = data.get("joints", "{leg}_{part}")
    names: dict[str, tuple[str, str, str]] = {}
    if isinstance(joints, str):
        part_names = dict(zip(PARTS, PARTS))
        names = {leg: tuple(joints.format(leg=legs[leg], part=part_names[p]) for p in parts) for leg in LEGS}
    elif isinstance(joints, dict) and "pattern" in joints:
        part_names = {**dict(zip(PARTS, PARTS)), **joints.get("parts", {})}
        names = {leg: tuple(str(joints["pattern"]).format(leg=legs[leg], part=part_names[p]) for p in parts)
                 for leg in LEGS}
    elif isinstance(joints, dict):
        for leg in LEGS:
            v = joints.get(leg)
            if not (isinstance(v, list) and len(v) == 3):
                problems.add(f"joints.{leg} = {v!r}: must list the leg's [coxa, femur, tibia] joint names")
                v = [f"{leg}_{p}" for p in parts]
            names[leg] = tuple(str(x) for x in v)
    else:
        problems.add(f"joints = {joints!r}: must be a pattern like '{{leg}}_{{part}}', "
                     "{'pattern': .., 'parts': {'coxa': .., 'femur': .., 'tibia': ..}} or {leg: [3 names]}")
        names = {leg: tuple(f"{leg}_{p}" for p in parts) for leg in LEGS}
    axes_in = data.get("axes", _PACKAGED_AXES)
    axes_by_part = {}
    for part in PARTS:
        per = _per_leg(axes_in.get(part, _PACKAGED_AXES[part]) if isinstance(axes_in, dict) else None,
                       f"axes.{part}", problems)
        for a in dict.fromkeys(v for v in per.values() if v not in _AXIS_NAMES):
            legs_bad = [leg for leg, v in per.items() if v == a]
            which = "" if len(legs_bad) == NUM_LEGS else f" (legs {', '.join(legs_bad)})"
            problems.add(f"axes.{part} = {a!r}{which}: must be one of {list(_AXIS_NAMES)}")
        axes_by_part[part] = per
    axes = {leg: tuple(axes_by_part[p].get(leg, _PACKAGED_AXES[p]) for p in PARTS) for leg in LEGS}
    foot = data.get("foot", {"sphere": True})
    point, radius = None, None
    if not isinstance(foot, dict) or not (foot.get("sphere") is True or "point" in foot):
        problems.add(f"foot = {foot!r}: must be {{'sphere': true}} (a <sphere> collision on the tibia link) or "
                     "{'point': [x, y, z], 'radius': r} (the foot centre in the tibia link frame, m)")
    elif "point" in foot:
        pt, radius = foot.get("point"), foot.get("radius", 0.0)
        if not (isinstance(pt, list) and len(pt) == 3 and all(isinstance(v, (int, float)) for v in pt)):
            problems.add(f"foot.point = {pt!r}: must be [x, y, z] in metres")
        else:
            point = tuple(float(v) for v in pt)
        if not isinstance(radius, (int, float)) or radius < 0:
            problems.add(f"foot.radius = {radius!r}: must be a number >= 0 (m)")
            radius = 0.0
    foot_link = foot.get("link") if isinstance(foot, dict) else None
    if foot_link is not None and not isinstance(foot_link, str):
        problems.add(f"foot.link = {foot_link!r}: must be the tibia links' name pattern, e.g. '{{leg}}_shank'")
        foot_link = None
    gait = data.get("gait", {})
    if not isinstance(gait, dict) or set(gait) - set(GAIT_FIELDS):
        problems.add(f"gait: unknown keys {sorted(set(gait) - set(GAIT_FIELDS)) if isinstance(gait, dict) else gait}"
                     f"; valid: {list(GAIT_FIELDS)}")
        gait = {}
    for k, v in gait.items():
        n = {"d_step_range": 2, "k1_range": 2, "foot_offset_scale": 3}.get(k, 0)
        good = (isinstance(v, list) and len(v) == n and all(isinstance(x, (int, float)) and x >= 0 for x in v)) if n \
            else (isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0)
        if not good:
            problems.add(f"gait.{k} = {v!r}: must be "
                         + (f"a list of {n} numbers >= 0 (m)" if n else "a number > 0 (m)"))
    problems.raise_if_any()
    gait = {k: tuple(float(x) for x in v) if isinstance(v, list) else float(v) for k, v in gait.items()}
    return _Description(path=path, urdf=urdf, leg_names=dict(legs), joint_names=names, axes=axes,
                        foot_point=point, foot_radius=None if radius is None else float(radius), gait=gait,
                        foot_links=None if foot_link is None else
                        {leg: foot_link.format(leg=legs[leg]) for leg in LEGS})


def _packaged_description(urdf: Path) -> _Description:
    return _Description(path=None, urdf=urdf, leg_names={leg: leg for leg in LEGS},
                        joint_names={leg: tuple(f"{leg}_{p}" for p in PARTS) for leg in LEGS},
                        axes={leg: tuple(_PACKAGED_AXES[p] for p in PARTS) for leg in LEGS},
                        foot_point=None, foot_radius=None, gait={})


# ------------------------------------------------------------------------------------------ loading
def load_robot_spec(path: str | Path | None = DEFAULT_URDF, description: str | Path | None = None) -> RobotSpec:
    """Parse and validate a hexapod: a URDF (its description beside it, if any) or a description JSON.

    Raises RobotFileError listing every problem found (not only the first).
    """
    if path is not None and Path(path).suffix == ".json" and description is None:
        path, description = None, path
    if path is None and description is None:
        path = DEFAULT_URDF
    if description is not None:
        description = Path(description)
        if not description.is_file():
            raise RobotFileError(f"robot description not found: {description}")
        desc = _read_description(description, Path(path) if path is not None else None)
    else:
        beside = description_beside(path)
        desc = _read_description(beside, Path(path)) if beside is not None else _packaged_description(Path(path))
    return _load_urdf(desc)


def spec_for(robot_cfg: Any) -> RobotSpec:
    """The RobotSpec a RobotCfg names (robot.urdf: a URDF or a description .json; empty: the packaged robot)."""
    return load_robot_spec(robot_cfg.urdf or None)


def _load_urdf(desc: _Description) -> RobotSpec:
    path = desc.urdf
    if not path.is_file():
        raise RobotFileError(f"robot file not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise RobotFileError(f"robot file {path} is not valid XML: {e}") from e
    if root.tag != "robot":
        raise RobotFileError(f"robot file {path}: root element is <{root.tag}>, expected <robot>")
    where = f"robot file {path}" + (f" (described by {desc.path})" if desc.path else "")
    problems = _Problems(where)
    links = {ln.get("name"): ln for ln in root.findall("link")}
    joint_list = root.findall("joint")
    joints = {j.get("name"): j for j in joint_list}
    file_index = {j.get("name"): i for i, j in enumerate(joint_list)}
    revolute = [n for n, j in joints.items() if j.get("type") in ("revolute", "continuous")]
    expected = [n for leg in LEGS for n in desc.joint_names[leg]]
    if len(revolute) != NUM_JOINTS:
        problems.add(f"expected {NUM_JOINTS} revolute joints ({', '.join(expected)}), found {len(revolute)}")
    others = [n for n, j in joints.items() if j.get("type") not in ("revolute", "continuous")]
    if others:
        problems.add(f"joints {others} are not revolute: the env needs exactly 18 revolute joints and no fixed "
                     "links (put a foot on its tibia link)")
    missing = [n for n in expected if n not in joints]
    if missing:
        hint = ("joint names must be LEG_PART with LEG in {} and PART in {}, or name them in a robot description "
                "(robots/README.md)".format(LEGS, PARTS)) if desc.path is None else \
            f"the description {desc.path} names them; unmatched URDF joints: {sorted(set(revolute) - set(expected))}"
        problems.add(f"missing joints {missing}; {hint}")
    if len(links) != 1 + NUM_JOINTS:
        problems.add(f"expected {1 + NUM_JOINTS} links (a base and 18 leg links), found {len(links)}")

    hip, yaw, lengths = np.zeros((NUM_LEGS, 3)), np.zeros(NUM_LEGS), np.full((NUM_LEGS, 3), np.nan)
    lower, upper, effort, velocity = (np.zeros(NUM_JOINTS) for _ in range(4))
    sign, offset = np.ones(NUM_JOINTS), np.zeros(NUM_JOINTS)
    foot_point = np.zeros((NUM_LEGS, 3))
    base_link, foot_links, foot_radius = None, [], desc.foot_radius
    for li, leg in enumerate(LEGS):
        names = desc.joint_names[leg]
        if any(n not in joints for n in names):
            foot_links.append("")
            continue
        label = leg if desc.leg_names[leg] == leg else f"{leg} ({desc.leg_names[leg]})"
        frames, axes, parent_expected, ok = [], [], None, True
        t = np.eye(4)
        for pi, (part, name) in enumerate(zip(PARTS, names)):
            j = joints[name]
            k = 3 * li + pi
            parent = j.find("parent").get("link") if j.find("parent") is not None else None
            child = j.find("child").get("link") if j.find("child") is not None else None
            if child not in links:
                problems.add(f"joint {name}: child link {child!r} is not defined")
                ok = False
            if parent_expected is not None and parent != parent_expected:
                problems.add(f"joint {name}: parent is {parent!r}, expected {parent_expected!r} "
                             f"(leg {label}: chain coxa -> femur -> tibia)")
                ok = False
            if part == "coxa":
                if base_link is None:
                    base_link = parent
                elif parent != base_link:
                    problems.add(f"joint {name}: parent {parent!r} differs from the other legs' base {base_link!r}")
            axis_el = j.find("axis")
            axis = _floats(axis_el.get("xyz") if axis_el is not None else "1 0 0", 3, f"joint {name} axis", problems)
            axis = np.asarray(axis if axis is not None else (1.0, 0.0, 0.0))
            axis = axis / max(np.linalg.norm(axis), 1e-12)
            declared = desc.axes[leg][pi]
            if not np.allclose(axis, _AXIS_NAMES.get(declared, (0, 0, 0)), atol=1e-6):
                src = f"the description {desc.path} declares" if desc.path else "the packaged convention needs"
                problems.add(f"joint {name}: axis {tuple(float(a) for a in axis)} but {src} {declared} "
                             f"(leg {label} {part})")
            t = t @ _origin(j, f"joint {name}", problems)
            frames.append(t.copy())
            axes.append(t[:3, :3] @ axis)
            lim = j.find("limit")
            if lim is None or lim.get("effort") is None:
                problems.add(f"joint {name}: needs <limit lower upper effort velocity>")
            else:
                try:
                    lower[k], upper[k] = float(lim.get("lower", -math.pi)), float(lim.get("upper", math.pi))
                    effort[k], velocity[k] = float(lim.get("effort")), float(lim.get("velocity", "inf"))
                except ValueError:
                    problems.add(f"joint {name}: <limit> values must be numbers")
                if not lower[k] < upper[k] or effort[k] <= 0:
                    problems.add(f"joint {name}: limits must satisfy lower < upper and effort > 0")
            parent_expected = child
        if not ok:
            foot_links.append("")
            continue
        tibia_link = parent_expected
        foot_links.append(tibia_link)
        if desc.foot_links is not None and desc.foot_links[leg] != tibia_link:
            problems.add(f"leg {label}: the description puts the foot on link {desc.foot_links[leg]!r}, but the "
                         f"tibia joint {names[2]}'s child is {tibia_link!r}; the foot must be on the tibia link "
                         "(give its point in that link's frame: fixed-joint foot links are not supported)")
        if desc.foot_point is not None:
            foot_point[li] = desc.foot_point
        else:
            sphere = _foot_sphere(links[tibia_link], names[2], problems)
            if sphere is None:
                continue
            foot_point[li], r = sphere
            foot_radius = r if foot_radius is None else foot_radius
        geo = _planar_leg(frames, axes, foot_point[li], label, names, problems)
        if geo is None:
            continue
        hip[li], yaw[li], lengths[li], s, o = geo
        sign[3 * li:3 * li + 3], offset[3 * li:3 * li + 3] = s, o
    if base_link is not None and base_link not in links:
        problems.add(f"base link {base_link!r} is not defined")
    if base_link is not None and any(j.find("child") is not None and j.find("child").get("link") == base_link
                                     for j in joint_list):
        problems.add(f"base link {base_link!r} has a parent joint: the base must be the URDF's root link")
    _check_leg_order(desc, joints, file_index, problems)
    problems.raise_if_any()

    masses = {}
    for name, ln in links.items():
        m = ln.find("inertial/mass")
        masses[name] = float(m.get("value")) if m is not None else 0.0
    spec = RobotSpec(
        urdf_path=str(path), hip_positions=hip, mount_yaw=yaw, coxa_length=lengths[:, 0],
        femur_length=lengths[:, 1], tibia_length=lengths[:, 2], foot_radius=float(foot_radius or 0.0),
        q_lower=lower, q_upper=upper, effort_limit=effort, velocity_limit=velocity,
        link_masses=masses, total_mass=float(sum(masses.values())), base_link=base_link,
        foot_links=tuple(foot_links), joint_names=tuple(expected), joint_sign=sign, joint_offset=offset,
        foot_point=foot_point, description_path=str(desc.path) if desc.path else None,
        leg_names=tuple(desc.leg_names[leg] for leg in LEGS))
    lo_c, hi_c = spec.canonical_limits
    coxa_limit = float(np.min(np.minimum(-lo_c[0::3], hi_c[0::3])))
    rules = gait_from_rules(spec.coxa_length, spec.femur_length, spec.tibia_length, max(coxa_limit, 0.0))
    gait = {**rules, **desc.gait}
    gait = _fit_stride(spec, gait, [k for k in _STRIDE_FIELDS if k not in desc.gait])
    return dataclasses.replace(spec, gait=GaitDefaults(
        **{k: gait[k] for k in GAIT_FIELDS}, from_rules=tuple(k for k in GAIT_FIELDS if k not in desc.gait)))


def _fit_stride(spec: RobotSpec, gait: dict[str, Any], free: list[str]) -> dict[str, Any]:
    """Shrink the rule-made stride sizes by one factor until the cpg_rl range keeps the margins (GAIT_RULES)."""
    if not free:
        return gait
    from types import SimpleNamespace

    from hexwarp.envs.config import ActionCfg  # deferred: the config module does not need the robot

    reach = float(np.min(spec.femur_length + spec.tibia_length))

    def scaled(f: float) -> dict[str, Any]:
        return {**gait, **{k: (gait[k][0], gait[k][1] * f) if isinstance(gait[k], tuple) else gait[k] * f
                           for k in free}}

    def ok(f: float) -> bool:
        g, a = scaled(f), ActionCfg()
        cfg = SimpleNamespace(
            robot=SimpleNamespace(stance_radius=g["stance_radius"], stance_height=g["stance_height"]),
            action=SimpleNamespace(mode="cpg_rl", d_step_range=g["d_step_range"], k1_range=g["k1_range"],
                                   phi_range=a.phi_range, k2=a.k2))
        m = stride_margins(spec, cfg)
        return bool(m["reach"].min() >= STRIDE_MARGIN_REACH * reach and m["limit"].min() >= STRIDE_MARGIN_LIMIT)

    if ok(1.0) or not ok(0.0):
        return gait  # fits already, or the stance itself does not: check_stride reports it
    lo, hi = 0.0, 1.0
    for _ in range(20):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return scaled(math.floor(lo * 1e4) / 1e4)


def _check_leg_order(desc: _Description, joints: dict, file_index: dict[str, int], problems: _Problems) -> None:
    """Newton imports a URDF's legs depth-first in the order their coxa joints appear in the file; the
    env's joint and body layout is leg order RF, RM, RB, LB, LM, LF, each coxa, femur, tibia."""
    coxas = [desc.joint_names[leg][0] for leg in LEGS]
    if any(c not in joints for c in coxas):
        return
    order = sorted(range(NUM_LEGS), key=lambda i: file_index[coxas[i]])
    if order != list(range(NUM_LEGS)):
        found = ", ".join(desc.leg_names[LEGS[i]] for i in order)
        wanted = ", ".join(desc.leg_names[leg] for leg in LEGS)
        problems.add(f"the legs' coxa joints appear in the order {found}, but the env needs {wanted} "
                     f"(= {', '.join(LEGS)}: right front to back, then left back to front). Fix: reorder the "
                     "<joint> elements of the URDF so each leg's coxa joint comes in that order (the other "
                     "joints may stay where they are), or, if the legs are merely named differently, map them "
                     "in the description's \"legs\" (robots/README.md)")


def _foot_sphere(link: ET.Element, joint: str, problems: _Problems) -> tuple[np.ndarray, float] | None:
    """(centre in the tibia frame, radius) of the round foot: a sphere collision on the tibia link."""
    for c in link.findall("collision"):
        s = c.find("geometry/sphere")
        if s is not None:
            o = c.find("origin")
            xyz = _floats(o.get("xyz", "0 0 0") if o is not None else "0 0 0", 3, f"foot of {joint}", problems)
            return np.asarray(xyz or (0.0, 0.0, 0.0)), float(s.get("radius"))
    problems.add(f"link {link.get('name')!r} (after joint {joint}) has no foot: add a <sphere> collision at its "
                 "tip, or give the foot point in a robot description (\"foot\": {\"point\": .., \"radius\": ..})")
    return None


def _planar_leg(frames: list[np.ndarray], axes: list[np.ndarray], foot: np.ndarray, label: str,
                names: tuple[str, ...], problems: _Problems):
    """The leg's planar model from its zero pose: hip, mount yaw, (Lc, Lf, Lt), joint signs and offsets.

    Needs: a vertical coxa axis; femur and tibia axes parallel and horizontal; femur joint, knee and
    foot in the vertical plane through the coxa axis normal to them. Returns None after reporting.
    """
    z = np.array([0.0, 0.0, 1.0])
    hip = frames[0][:3, 3]
    p1, p2 = frames[1][:3, 3], frames[2][:3, 3]
    p3 = frames[2][:3, :3] @ foot + p2
    a0, a1, a2 = axes
    bad = False
    if np.linalg.norm(np.cross(a0, z)) > _TOL:
        problems.add(f"leg {label}: coxa joint {names[0]} turns about {np.round(a0, 4).tolist()} in the base frame; "
                     "the closed-form IK needs a vertical coxa axis")
        bad = True
    if abs(a1 @ z) > _TOL or np.linalg.norm(np.cross(a1, a2)) > _TOL:
        problems.add(f"leg {label}: femur and tibia axes {(np.round(a1, 4) + 0.0).tolist()} and "
                     f"{(np.round(a2, 4) + 0.0).tolist()} "
                     "(base frame, zero pose) must be parallel and horizontal")
        bad = True
    if bad:
        return None
    u = np.cross(a1, z)
    u /= np.linalg.norm(u)
    out = p2 - hip if np.linalg.norm((p2 - hip)[:2]) > _TOL else p3 - hip
    s1 = 1.0
    if u @ out < 0:
        u, s1 = -u, -1.0
    c = np.cross(z, u)  # canonical pitch axis: +angle pitches the leg down
    for what, p in (("femur joint", p1), ("knee", p2), ("foot", p3)):
        if abs((p - hip) @ c) > _TOL:
            problems.add(f"leg {label}: the {what} lies {(p - hip) @ c:+.4f} m off the leg's plane (the vertical "
                         "plane through the coxa axis normal to the femur axis); the closed-form IK needs all three "
                         "in that plane")
            bad = True
    lc = (p1 - hip) @ u
    if lc < -_TOL:
        problems.add(f"leg {label}: the femur joint sits {lc:.4f} m behind the coxa axis (coxa length must be >= 0)")
        bad = True
    dr, dz = (p2 - p1) @ u, (p2 - p1) @ z
    dr2, dz2 = (p3 - p2) @ u, (p3 - p2) @ z
    lf, lt = math.hypot(dr, dz), math.hypot(dr2, dz2)
    if lf < _TOL or lt < _TOL:
        problems.add(f"leg {label}: femur {lf:.4f} m and tibia {lt:.4f} m must both be longer than zero")
        bad = True
    if bad:
        return None
    beta, gamma = math.atan2(-dz, dr), math.atan2(-dz2, dr2)
    s = np.array([float(np.sign(a0 @ z)), s1, float(np.sign(a2 @ c))])
    o = np.array([0.0, beta, _wrap(gamma - beta)])
    hip_frame = np.array([hip[0], hip[1], p1[2]])  # the coxa axis is vertical: slide the hip to the femur height
    # snapped to 1e-12 (URDF numbers carry far fewer digits): the rotations' 1e-16 round-off is dropped, so an
    # axis-aligned leg gets exactly the file's numbers
    return (_snap(hip_frame), _snap(math.atan2(u[1], u[0])), _snap(np.array([max(lc, 0.0), lf, lt])), s,
            _snap(o))


def _snap(x):
    return np.round(x, 12) + 0.0 if isinstance(x, np.ndarray) else round(x, 12) + 0.0


# ------------------------------------------------------------------------------------------ config defaults + check
def resolve_gait(cfg: Any, spec: RobotSpec) -> Any:
    """The env config with the robot's own stance and stride sizes where the config keeps the defaults.

    The config's defaults are the packaged robot's numbers; a field still at that default takes this
    robot's value (its description's, else GAIT_RULES), a field set to anything else is kept. On the
    packaged robot nothing changes. A config cannot tell "left at the default" from "set to the default",
    so to run another robot with exactly a packaged number, state it in that robot's description ("gait").
    """
    if spec.gait is None:
        return cfg
    sections = {"robot": cfg.robot, "action": cfg.action}
    packaged = {"robot": type(cfg.robot)(), "action": type(cfg.action)()}
    changes: dict[str, dict[str, Any]] = {"robot": {}, "action": {}}
    for name, section in GAIT_FIELDS.items():
        if getattr(sections[section], name) == getattr(packaged[section], name):
            value = getattr(spec.gait, name)
            if value != getattr(sections[section], name):
                changes[section][name] = value
    if not changes["robot"] and not changes["action"]:
        return cfg
    return dataclasses.replace(cfg, robot=dataclasses.replace(cfg.robot, **changes["robot"]),
                               action=dataclasses.replace(cfg.action, **changes["action"]))


def stride_margins(spec: RobotSpec, cfg: Any) -> dict[str, np.ndarray]:
    """Worst reach margin (m, per leg) and joint-limit margin (rad, per joint) over the action range.

    What is swept is the action term's `stride_envelope` (cpg_rl: the whole action range over the
    oscillator's cycle; cpg: its fixed parameters; foot_rl: the nominal stance, its offsets are clamped
    by the IK by design); the mapping is z = -h + k1 y in swing (y > 0), -h + k2 y in stance.
    """
    from hexwarp.envs.actions import action_term_class  # deferred: the env package imports this module

    a, r = cfg.action, cfg.robot
    nom = spec.nominal_feet(r.stance_radius, r.stance_height)
    d, phi, k1, x, y = action_term_class(a.mode).stride_envelope(a)
    D, P, K, X = np.meshgrid(d, phi, k1, np.arange(x.size), indexing="ij")
    xs, ys = x[X], y[X]
    zs = np.where(ys > 0, K * ys, a.k2 * ys)
    off = np.stack([-D * xs * np.cos(P), -D * xs * np.sin(P), zs], axis=-1).reshape(-1, 1, 3)
    q, reach = spec.ik(nom[None] + off)
    reach_margin = (spec.femur_length + spec.tibia_length - reach).min(axis=0)
    fold_margin = (reach - np.abs(spec.femur_length - spec.tibia_length)).min(axis=0)
    # joint limits only where the leg can reach at all (an unreachable target has no angles to check)
    reachable = np.repeat((reach <= spec.femur_length + spec.tibia_length)
                          & (reach >= np.abs(spec.femur_length - spec.tibia_length)), 3, axis=-1)
    limit_margin = np.where(reachable, np.minimum(q - spec.q_lower, spec.q_upper - q), np.inf).min(axis=0)
    return {"reach": np.minimum(reach_margin, fold_margin), "limit": limit_margin}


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


# ------------------------------------------------------------------------------------------ building
def add_hexapod(builder, spec: RobotSpec, xform, *, armature: float = 0.01, contact_gap: float | None = None) -> None:
    """Add one floating-base hexapod to a Newton builder, torque-driven (our PD kernel writes joint_f).

    The URDF importer makes position actuators by default; we set their gains to zero and mark the
    joints EFFORT so MuJoCo applies exactly the torques our PD law computed, clipped by our kernel.
    """
    import newton  # deferred so the spec can be read without the simulator

    start_joint = builder.joint_count
    start_dof = builder.joint_dof_count
    builder.add_urdf(spec.urdf_path, xform=xform, floating=True, enable_self_collisions=False)
    labels = [str(lbl).split("/")[-1] for lbl in builder.joint_label[start_joint:]]
    if labels[1:] != list(spec.joint_names):
        raise RobotFileError(f"Newton imported joints in order {labels[1:]}, expected {list(spec.joint_names)}")
    for d in range(start_dof + 6, builder.joint_dof_count):
        builder.joint_target_ke[d] = 0.0
        builder.joint_target_kd[d] = 0.0
        builder.joint_armature[d] = armature
        builder.joint_target_mode[d] = int(newton.JointTargetMode.EFFORT)


# ------------------------------------------------------------------------------------------ report
def summary(spec: RobotSpec, mode: str = "cpg_rl") -> str:
    """What hexwarp made of a robot: geometry per leg, joint conventions, sizes (and where they came from),
    and the stride margins of action mode `mode` with the sizes a default config gets."""
    from hexwarp.envs.config import EnvCfg, with_overrides  # deferred: the config module does not need the robot

    cfg = resolve_gait(with_overrides(EnvCfg(), {"robot.urdf": spec.urdf_path, "action.mode": mode}), spec)
    lines = [f"robot {spec.urdf_path}" + (f" (description {spec.description_path})" if spec.description_path else
                                         " (no description: the packaged convention)"),
             f"mass {spec.total_mass:.3f} kg, base link {spec.base_link!r}, foot radius {spec.foot_radius:.4f} m",
             "leg        hip x, y, z (m)        yaw (deg)  coxa    femur   tibia   signs     offsets (rad)"]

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
    m = stride_margins(spec, cfg)
    lines.append(f"{mode}: the feet stay {m['reach'].min():.4f} m inside the reach and the joints "
                 f"{m['limit'].min():.4f} rad inside their limits (worst leg and joint)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """`python -m hexwarp.robot [ROBOT]`: load a robot (URDF or description), print what hexwarp made of it."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m hexwarp.robot", description=main.__doc__)
    p.add_argument("robot", nargs="?", default=str(DEFAULT_URDF), help="a URDF or a robot description .json")
    p.add_argument("--mode", default="cpg_rl", choices=("cpg_rl", "foot_rl", "cpg"), help="action mode to check")
    args = p.parse_args(argv)
    try:
        spec = load_robot_spec(args.robot)
    except RobotFileError as e:
        print(f"error: {e}")
        return 2
    print(summary(spec, args.mode))
    from hexwarp.envs.config import EnvCfg, with_overrides

    try:
        check_stride(spec, resolve_gait(with_overrides(EnvCfg(), {"robot.urdf": spec.urdf_path,
                                                                  "action.mode": args.mode}), spec))
    except ValueError as e:
        print(f"error: {e}")
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
