"""The robot file: generated consistently, loads in Newton as documented, stands, reaches its strides."""

from __future__ import annotations

import importlib.util
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import warp as wp

import newton

from hexwarp.envs.config import EnvCfg, with_overrides
from hexwarp.robot import DEFAULT_URDF, JOINT_NAMES, RobotFileError, add_hexapod, load_robot_spec

ROOT = Path(__file__).resolve().parent.parent


def _generator():
    spec = importlib.util.spec_from_file_location("generate_hexapod", ROOT / "robots" / "generate_hexapod.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def test_urdf_and_readme_match_the_generator():
    gen = _generator()
    d = gen.Dimensions()
    assert DEFAULT_URDF.read_text() == gen.urdf_text(d), "robots/hexapod.urdf is stale: run robots/generate_hexapod.py"
    assert gen.numbers_table(d) in (ROOT / "robots" / "README.md").read_text(), "robots/README.md table is stale"


def _model(spec, n: int, device: str) -> newton.Model:
    rb = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(rb)
    add_hexapod(rb, spec, wp.transform((0.0, 0.0, 0.3), wp.quat_identity()))
    b = newton.ModelBuilder()
    b.replicate(rb, n)
    b.add_ground_plane()
    return b.finalize(device=device)


def test_loads_with_documented_dofs_masses_and_inertias(device):
    spec = load_robot_spec()
    gen = _generator()
    d = gen.Dimensions()
    n = 3
    model = _model(spec, n, device)
    assert model.joint_coord_count == n * 25 and model.joint_dof_count == n * 24
    labels = [str(lbl).split("/")[-1] for lbl in model.joint_label]
    for w in range(n):
        assert labels[w * 19 + 1: (w + 1) * 19] == list(JOINT_NAMES)
    jt = model.joint_type.numpy().reshape(n, 19)
    assert (jt[:, 1:] == int(newton.JointType.REVOLUTE)).all()
    mass = model.body_mass.numpy().reshape(n, 19)
    expected = [d.base_mass] + [gen.link_inertial(d, p)[0] for _ in range(6) for p in ("coxa", "femur", "tibia")]
    np.testing.assert_allclose(mass, np.tile(expected, (n, 1)), rtol=1e-6)
    assert abs(mass[0].sum() - spec.total_mass) < 1e-5 and 10.0 <= spec.total_mass <= 25.0
    inertia = model.body_inertia.numpy().reshape(n, 19, 3, 3)
    np.testing.assert_allclose(np.diagonal(inertia[0, 0]), gen.box_inertia(d.base_mass, *d.base_size), rtol=1e-5)
    for leg in range(6):
        for k, part in enumerate(("coxa", "femur", "tibia")):
            np.testing.assert_allclose(np.diagonal(inertia[1, 1 + 3 * leg + k]), gen.link_inertial(d, part)[2], rtol=1e-5)
    np.testing.assert_allclose(model.joint_effort_limit.numpy().reshape(n, 24)[:, 6:], d.effort, rtol=1e-6)


def test_spec_geometry_matches_the_documented_numbers():
    spec = load_robot_spec()
    np.testing.assert_allclose(spec.coxa_length, 0.06)
    np.testing.assert_allclose(spec.femur_length, 0.20)
    np.testing.assert_allclose(spec.tibia_length, 0.26)
    np.testing.assert_allclose(np.degrees(spec.mount_yaw), [-45, -90, -135, 135, 90, 45], atol=1e-6)
    assert spec.foot_radius == pytest.approx(0.02)


def _ik_np(p: np.ndarray, spec) -> np.ndarray:
    """Float64 closed-form IK (unclamped), the reference for the reach check."""
    rho = np.hypot(p[..., 0], p[..., 1]) - spec.coxa_length
    lf, lt = spec.femur_length, spec.tibia_length
    d2 = rho**2 + p[..., 2] ** 2
    q0 = np.angle(np.exp(1j * (np.arctan2(p[..., 1], p[..., 0]) - spec.mount_yaw)))
    q2 = np.arccos(np.clip((d2 - lf**2 - lt**2) / (2 * lf * lt), -1, 1))
    q1 = np.arctan2(-p[..., 2], rho) - np.arctan2(lt * np.sin(q2), lf + lt * np.cos(q2))
    return np.stack([q0, q1, q2], axis=-1), np.sqrt(d2)


def test_nominal_stance_and_full_stride_range_are_reachable_with_margin():
    spec = load_robot_spec()
    cfg = EnvCfg()
    nom = spec.nominal_feet(cfg.robot.stance_radius, cfg.robot.stance_height)
    a = cfg.action
    th = np.linspace(0, 2 * np.pi, 61)
    xs, ys = np.cos(th) * 1.0, np.sin(th) * 1.06  # the locked cycle's extent (kernels/cpg.py docstring)
    worst_reach, worst_limit = np.inf, np.inf
    for d in np.linspace(*a.d_step_range, 5):
        for phi in np.linspace(*a.phi_range, 5):
            for k1 in a.k1_range:
                for x, y in zip(xs, ys):
                    z = k1 * y if y > 0 else a.k2 * y
                    p = nom + np.array([-d * x * math.cos(phi), -d * x * math.sin(phi), z])
                    q, reach = _ik_np(p, spec)
                    worst_reach = min(worst_reach, (spec.femur_length + spec.tibia_length - reach).min())
                    q = q.reshape(-1)
                    worst_limit = min(worst_limit, (q - spec.q_lower).min(), (spec.q_upper - q).min())
    assert worst_reach > 0.02, f"stride leaves the workspace (margin {worst_reach:.4f} m)"
    assert worst_limit > 0.03, f"stride hits a joint limit (margin {worst_limit:.4f} rad)"


def test_stands_on_flat_ground_under_pd_for_two_seconds():
    """foot_rl with zero actions = PD to the nominal stance: no drift, no sinking."""
    from hexwarp.envs.hexapod_env import HexapodEnv

    torch.set_num_threads(1)
    cfg = with_overrides(EnvCfg(num_envs=2), {"action.mode": "foot_rl", "commands.random_heading": False})
    env = HexapodEnv(cfg, "cpu")
    zeros = torch.zeros(2, env.num_actions)
    heights, xy0 = [], env.v.joint_q[:, :2].clone()
    for _ in range(int(2.0 / env.policy_dt)):
        _, _, dones, _ = env.step(zeros)
        assert not dones.any()
        heights.append(env.v.joint_q[:, 2].clone())
    h = torch.stack(heights)
    # the base creeps down while it settles (measured 1.0 / 0.7 / 0.5 mm per half second from 0.5 s on,
    # with 5 ms contacts as with 20 ms ones): MuJoCo's soft friction lets the feet spread slowly
    settle = h[int(1.0 / env.policy_dt):]
    assert (settle.max(0).values - settle.min(0).values < 0.0015).all(), "base still moving after 1 s"
    nominal = cfg.robot.stance_height + 0.02
    assert (h[-1] > nominal - 0.03).all() and (h[-1] < nominal + 0.01).all(), f"base height {h[-1]}"
    assert (torch.linalg.vector_norm(env.v.joint_q[:, :2] - xy0, dim=1) < 0.01).all()
    gravity = env._read_state()["gravity"]
    assert (gravity[:, 2] < -0.999).all(), "body tilted"


# ---------------------------------------------------------------- bad robot files fail at build time
def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "robot.urdf"
    p.write_text(text)
    return p


BAD_FILES = {
    "missing file": (None, "not found"),
    "malformed xml": ("<robot><link name='a'></robot", "not valid XML"),
    "not a robot": ("<model/>", "expected <robot>"),
    "wrong joint count": (lambda t: t.replace('<joint name="LF_tibia" type="revolute">',
                                              '<joint name="LF_tibia" type="fixed">'), "expected 18 revolute"),
    "missing leg joint": (lambda t: t.replace('"LM_femur"', '"LM_thigh"'), "missing joints"),
    "missing foot": (lambda t: re.sub(r'<collision name="RB_foot">.*?</collision>', "", t, flags=re.S), "has no foot"),
    "wrong axis": (lambda t: t.replace('<axis xyz="0 1 0"/>', '<axis xyz="1 0 0"/>', 1), "axis"),
    "no effort limit": (lambda t: t.replace('effort="23.7"', "", 1), "needs <limit"),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_robot_file_fails_at_build_time_naming_the_problem(tmp_path, case):
    edit, message = BAD_FILES[case]
    if edit is None:
        path = tmp_path / "does_not_exist.urdf"
    elif isinstance(edit, str):
        path = _write(tmp_path, edit)
    else:
        text = DEFAULT_URDF.read_text()
        edited = edit(text)
        assert edited != text, "the test's edit did not apply"
        path = _write(tmp_path, edited)
    with pytest.raises(RobotFileError, match=message):
        load_robot_spec(path)


def test_env_build_fails_early_on_a_bad_robot_file(tmp_path):
    from hexwarp.envs.hexapod_env import HexapodEnv

    cfg = with_overrides(EnvCfg(num_envs=1), {"robot.urdf": str(tmp_path / "nope.urdf")})
    with pytest.raises(RobotFileError, match="not found"):
        HexapodEnv(cfg, "cpu")
