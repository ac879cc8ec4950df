"""Gains, armature and commands that follow the robot (hexwarp.robot.rules.DEFAULT_RULES), applied only on request."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from hexwarp.envs.config import GAIT_PHASES, EnvCfg, with_overrides
from hexwarp.envs.gait_sizes import derived_commands, resolve_gait
from hexwarp.kernels.cpg import locked_step_frequency
from hexwarp.robot.spec import DEFAULT_URDF, load_robot_spec
from hexwarp.robot.urdf import RobotFileError

ROOT = Path(__file__).resolve().parents[2]
SMALL_URDF = ROOT / "robots" / "small_hexapod.urdf"
SMALL_DESCRIPTION = ROOT / "robots" / "small_hexapod.json"
SERVO = ROOT / "robots" / "servo_hexapod.json"


def _integrated_period(phases, omega=3 * math.pi, coupling=2.0, mu=1.0, dt=1e-3) -> float:
    """Float64 explicit Euler of the Hopf network (kernels/cpg.py's equations), from the locked pattern; the
    mean period of x's upward zero crossings over 2 s after 2 s of settling."""
    phi = np.asarray(phases, dtype=np.float64)
    theta = phi[:, None] - phi[None, :]
    x, y = mu * np.cos(-phi), mu * np.sin(-phi)
    crossings = [[] for _ in phi]
    for step in range(4000):
        r2 = x * x + y * y
        s = (x + y) / np.sqrt(r2)
        cx = -np.sin(theta) @ s - (-np.sin(np.diag(theta)) * s)
        cy = np.cos(theta) @ s - np.cos(np.diag(theta)) * s
        x_new = x + dt * (100.0 * (mu * mu - r2) * x - omega * y - coupling * cx)
        y_new = y + dt * (100.0 * (mu * mu - r2) * y + omega * x + coupling * cy)
        if step >= 2000:
            for i in np.flatnonzero((x < 0) & (x_new >= 0)):
                crossings[i].append((step + x[i] / (x[i] - x_new[i])) * dt)
        x, y = x_new, y_new
    return float(np.mean([np.diff(c).mean() for c in crossings]))


@pytest.mark.parametrize("gait", ["tripod", "tetrapod"])
def test_locked_step_frequency_matches_the_integrated_equations(gait):
    for omega in (3 * math.pi, 2 * math.pi):
        closed = 1.0 / locked_step_frequency(omega, 2.0, 1.0, GAIT_PHASES[gait])
        # measured: tripod 0.4997 / 0.5010 s, tetrapod 0.4377 / 0.4355 s at 3 pi; 1.1 % apart at 2 pi
        assert closed == pytest.approx(_integrated_period(GAIT_PHASES[gait], omega=omega), rel=0.012)


def test_leg_inertia_matches_a_planar_computation():
    """I_leg of the packaged robot: its rods pitch in the leg's plane, so the femur axis sees I_yy + m d^2 of each
    link (d: its centre of mass' distance from the axis; the tibia's by the law of cosines at the knee)."""
    spec = load_robot_spec()
    q, _ = spec.ik(spec.nominal_feet(spec.gait.stance_radius, spec.gait.stance_height))
    links = {ln.get("name"): ln.find("inertial") for ln in ET.parse(DEFAULT_URDF).getroot().findall("link")}

    def inertial(name: str) -> tuple[float, float, float]:
        el = links[name]
        return (float(el.find("mass").get("value")), float(el.find("origin").get("xyz").split()[0]),
                float(el.find("inertia").get("iyy")))

    m_f, c_f, i_f = inertial("RF_femur_link")
    m_t, c_t, i_t = inertial("RF_tibia_link")
    lf, knee = spec.femur_length[0], q[2]  # the packaged robot's own knee angle is the canonical one
    reference = i_f + m_f * c_f**2 + i_t + m_t * (lf**2 + c_t**2 + 2 * lf * c_t * math.cos(knee))
    assert spec.control.leg_inertia == pytest.approx(reference, rel=1e-12)


def test_rules_reproduce_the_packaged_robots_gains_and_commands():
    """Fitted to the packaged robot: within 3 % of its kp 100, kd 5, armature 0.01, vx 0.8-1.0 m/s, yaw +-0.1."""
    spec, cfg = load_robot_spec(), EnvCfg()
    c = spec.control
    assert c.kp == pytest.approx(cfg.robot.kp, rel=0.03) and c.kd == pytest.approx(cfg.robot.kd, rel=0.03)
    assert c.armature == pytest.approx(cfg.robot.armature, rel=0.03)
    commands = derived_commands(spec, cfg)
    np.testing.assert_allclose(commands["lin_vel_x"], cfg.commands.lin_vel_x, rtol=0.03)
    np.testing.assert_allclose(commands["ang_vel_yaw"], cfg.commands.ang_vel_yaw, rtol=0.03)


def test_the_rules_apply_only_when_the_description_asks():
    """The packaged and the small robot keep the packaged gains and commands (their kept policies were trained
    on them); the servo robot's description asks, so fields left at the defaults follow its own numbers, and a
    field the user sets is kept."""
    cfg = EnvCfg()
    assert resolve_gait(cfg, load_robot_spec()) is cfg
    small = resolve_gait(with_overrides(cfg, {"robot.urdf": str(SMALL_URDF)}), load_robot_spec(SMALL_URDF))
    assert (small.robot.kp, small.robot.kd, small.robot.armature) == (cfg.robot.kp, cfg.robot.kd, cfg.robot.armature)
    assert small.commands == cfg.commands
    servo = load_robot_spec(SERVO)
    resolved = resolve_gait(with_overrides(cfg, {"robot.urdf": str(SERVO)}), servo)
    c = servo.control
    assert (resolved.robot.kp, resolved.robot.kd, resolved.robot.armature) == (c.kp, c.kd, c.armature)
    assert c.kp == pytest.approx(1.5 / 0.237, rel=1e-3) and c.kd < 0.1 * cfg.robot.kd
    # commands from the resolved stride: 4 d f at 2.001 Hz, (0.56, 0.70) of it
    top = 4 * resolved.action.d_step_range[1] * locked_step_frequency(cfg.cpg.omega, cfg.cpg.coupling, cfg.cpg.mu,
                                                                      cfg.cpg.phases)
    np.testing.assert_allclose(resolved.commands.lin_vel_x, (0.56 * top, 0.70 * top), rtol=1e-3)
    assert 0.25 < resolved.commands.lin_vel_x[0] < resolved.commands.lin_vel_x[1] < 0.4
    assert resolved.commands.ang_vel_yaw[0] == -resolved.commands.ang_vel_yaw[1] > -0.1
    kept = resolve_gait(with_overrides(cfg, {"robot.urdf": str(SERVO), "robot.kd": 0.5,
                                             "commands.lin_vel_x": (0.1, 0.2)}), servo)
    assert kept.robot.kd == 0.5 and kept.commands.lin_vel_x == (0.1, 0.2) and kept.robot.kp == c.kp


def test_derive_defaults_must_be_a_bool(copy_robot):
    path = copy_robot(SMALL_URDF, SMALL_DESCRIPTION, description_edit=lambda d: d.update(derive_defaults="yes"))
    with pytest.raises(RobotFileError, match=r"derive_defaults = 'yes': must be true"):
        load_robot_spec(path)
