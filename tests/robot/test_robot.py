"""The robot file: generated consistently, loads in Newton as documented, stands, reaches its strides."""

from __future__ import annotations

import math
import re
from pathlib import Path

import newton
import numpy as np
import pytest
import torch
import warp as wp

from hexwarp.envs.config import ActionCfg, EnvCfg, with_overrides
from hexwarp.envs.gait_sizes import check_stride, resolve_gait
from hexwarp.robot.builder import add_hexapod
from hexwarp.robot.layout import JOINT_NAMES, LEGS
from hexwarp.robot.rules import RULE_K2, RULE_PHI_RANGE
from hexwarp.robot.spec import DEFAULT_URDF, load_robot_spec
from hexwarp.robot.urdf import RobotFileError

ROOT = Path(__file__).resolve().parents[2]
SMALL_URDF = ROOT / "robots" / "small_hexapod.urdf"
SMALL_DESCRIPTION = ROOT / "robots" / "small_hexapod.json"


def test_urdf_and_readme_match_the_generator(generator):
    gen = generator
    d = gen.Dimensions()
    assert DEFAULT_URDF.read_text() == gen.urdf_text(d), "robots/hexapod.urdf is stale: run robots/generate_hexapod.py"
    assert gen.numbers_table(d) in (ROOT / "robots" / "README.md").read_text(), "robots/README.md table is stale"
    small = gen.SmallDimensions()
    assert SMALL_URDF.read_text() == gen.small_urdf_text(small), "robots/small_hexapod.urdf is stale"
    assert SMALL_DESCRIPTION.read_text() == gen.small_description_text(small), "robots/small_hexapod.json is stale"


def _model(spec, n: int, device: str) -> newton.Model:
    rb = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(rb)
    add_hexapod(rb, spec, wp.transform((0.0, 0.0, 0.3), wp.quat_identity()))
    b = newton.ModelBuilder()
    b.replicate(rb, n)
    b.add_ground_plane()
    return b.finalize(device=device)


def test_loads_with_documented_dofs_masses_and_inertias(device, generator):
    spec = load_robot_spec()
    gen = generator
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
    gravity = env.read_state()["gravity"]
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


# ---------------------------------------------------------------- other robots: the description
def test_second_robot_loads_from_its_description_without_editing_the_urdf(generator):
    """Other names (RH/LH, *_joint), shank along -z, negated left pitch axes, no foot sphere."""
    gen = generator
    d = gen.SmallDimensions()
    spec = load_robot_spec(SMALL_URDF)  # finds small_hexapod.json beside it
    assert load_robot_spec(SMALL_DESCRIPTION).joint_names == spec.joint_names  # or named directly
    assert spec.leg_names == ("RF", "RM", "RH", "LH", "LM", "LF")
    assert spec.joint_names[6:9] == ("RH_hip_joint", "RH_thigh_joint", "RH_shank_joint")
    np.testing.assert_allclose(spec.coxa_length, d.hip_length, atol=1e-12)
    np.testing.assert_allclose(spec.femur_length, d.thigh_length, atol=1e-12)
    np.testing.assert_allclose(spec.tibia_length, d.shank_length, atol=1e-12)
    np.testing.assert_allclose(np.degrees(spec.mount_yaw), [-45, -90, -135, 135, 90, 45], atol=1e-9)
    assert spec.foot_radius == pytest.approx(d.shank_radius)
    left = np.array([leg.startswith("L") for leg in LEGS])
    np.testing.assert_array_equal(spec.joint_sign.reshape(6, 3)[:, 1:], np.where(left, -1.0, 1.0)[:, None] * [1, 1])
    np.testing.assert_allclose(spec.joint_offset.reshape(6, 3)[:, 2], math.pi / 2, atol=1e-12)  # shank hangs down
    assert spec.total_mass == pytest.approx(gen.small_total_mass(d))
    assert spec.total_mass < 0.3 * load_robot_spec().total_mass
    # its sizes come from the rules, scaled to its reach (0.24 m against 0.46 m)
    assert set(spec.gait.from_rules) == {"stance_radius", "stance_height", "d_step_range", "k1_range",
                                         "fixed_d_step", "fixed_k1", "foot_offset_scale"}
    assert 0.13 < spec.gait.stance_radius < 0.17 and 0.08 < spec.gait.stance_height < 0.1


def _newton_feet(spec, q: np.ndarray) -> np.ndarray:
    """Foot centres (6, 3) relative to the base, from Newton's own FK of the imported URDF at joint angles q."""
    rb = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(rb)
    add_hexapod(rb, spec, wp.transform((0.0, 0.0, 0.5), wp.quat_identity()))
    model = rb.finalize(device="cpu")
    state = model.state()
    jq = state.joint_q.numpy()
    jq[7:] = q
    state.joint_q.assign(jq)
    newton.eval_fk(model, state.joint_q, state.joint_qd, state)
    body_q = state.body_q.numpy()
    feet = []
    for leg in range(6):
        pos, quat = body_q[3 + 3 * leg, :3], body_q[3 + 3 * leg, 3:]
        x, y, z, w = quat
        r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        feet.append(pos + r @ spec.foot_point[leg] - body_q[0, :3])
    return np.array(feet)


@pytest.mark.parametrize("robot", ["hexapod", "small_hexapod"])
def test_ik_geometry_matches_newtons_kinematics_of_the_urdf(robot):
    """The IK's planar model (measured from the URDF) puts Newton's feet where it was asked to."""
    spec = load_robot_spec(ROOT / "robots" / f"{robot}.urdf")
    cfg = resolve_gait(with_overrides(EnvCfg(), {"robot.urdf": spec.urdf_path}), spec)
    nom = spec.nominal_feet(cfg.robot.stance_radius, cfg.robot.stance_height)
    a = cfg.action
    d, k1 = a.d_step_range[1], a.k1_range[1]
    for dx, dy, dz in ((0.0, 0.0, 0.0), (0.7 * d, 0.2 * d, 0.0), (-0.7 * d, 0.0, 0.7 * k1), (0.0, -0.2 * d, -0.3 * k1)):
        target = nom + np.array([dx, dy, dz])
        q, _ = spec.ik(target)
        assert (q >= spec.q_lower).all() and (q <= spec.q_upper).all()
        err = np.linalg.norm(_newton_feet(spec, q) - (spec.hip_positions + target), axis=1)
        assert err.max() < 1e-5, f"{robot}: Newton's foot is {err.max():.2e} m from the IK target"


def test_warp_and_exported_ik_follow_the_robots_joint_conventions():
    from hexwarp.kernels.ik import LegGeometry, inverse_kinematics
    from hexwarp.tools.export import LegIK

    spec = load_robot_spec(SMALL_URDF)
    rng = np.random.default_rng(0)
    feet = spec.nominal_feet(spec.gait.stance_radius, spec.gait.stance_height)[None] + \
        rng.uniform(-0.05, 0.05, (16, 6, 3))
    geom = LegGeometry(tuple(spec.mount_yaw), tuple(spec.coxa_length), tuple(spec.femur_length),
                       tuple(spec.tibia_length), tuple(spec.joint_sign.tolist()), tuple(spec.joint_offset.tolist()))
    q = wp.zeros((16, 18), dtype=wp.float32, device="cpu")
    inverse_kinematics(wp.array(feet.astype(np.float32), dtype=wp.vec3, device="cpu"), geom.to_warp("cpu"),
                       wp.array(spec.q_lower.astype(np.float32), dtype=wp.float32, device="cpu"),
                       wp.array(spec.q_upper.astype(np.float32), dtype=wp.float32, device="cpu"), q)
    q_ref, _ = spec.ik(feet)
    inside = ((q_ref >= spec.q_lower) & (q_ref <= spec.q_upper)).all(axis=1)
    assert inside.sum() >= 8
    np.testing.assert_allclose(q.numpy()[inside], q_ref[inside], atol=1e-4)
    with torch.no_grad():
        q_torch = LegIK(spec)(torch.as_tensor(feet, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(q_torch, q.numpy(), atol=2e-5)


def test_rules_reproduce_the_packaged_robots_numbers(tmp_path):
    """Without its description the packaged robot gets its sizes from the rules: within 3 % of the stated ones."""
    (tmp_path / "hexapod.urdf").write_text(DEFAULT_URDF.read_text())
    ruled, stated = load_robot_spec(tmp_path / "hexapod.urdf").gait, load_robot_spec().gait
    assert stated.from_rules == () and len(ruled.from_rules) == 7
    for name in ("stance_radius", "stance_height", "fixed_d_step", "fixed_k1"):
        assert getattr(ruled, name) == pytest.approx(getattr(stated, name), rel=0.03), name
    for name in ("d_step_range", "k1_range", "foot_offset_scale"):
        np.testing.assert_allclose(getattr(ruled, name), getattr(stated, name), rtol=0.03, err_msg=name)
    # and the packaged robot's config is left exactly as it was
    cfg = EnvCfg()
    assert resolve_gait(cfg, load_robot_spec()) is cfg


def test_a_field_the_user_sets_is_kept_and_the_others_follow_the_robot():
    spec = load_robot_spec(SMALL_URDF)
    cfg = resolve_gait(with_overrides(EnvCfg(), {"robot.urdf": str(SMALL_URDF), "robot.stance_height": 0.085}), spec)
    assert cfg.robot.stance_height == 0.085
    assert cfg.robot.stance_radius == spec.gait.stance_radius and cfg.action.d_step_range == spec.gait.d_step_range


def test_stride_fits_itself_to_narrow_joint_limits(copy_robot):
    """A robot whose thigh turns only +-1.1 rad gets a shorter stride from the rules, one that fits."""
    path = copy_robot(SMALL_URDF, SMALL_DESCRIPTION,
                      lambda t: t.replace('lower="-1.5" upper="1.5"', 'lower="-1.1" upper="1.1"'))
    narrow, wide = load_robot_spec(path), load_robot_spec(SMALL_URDF)
    assert narrow.gait.d_step_range[1] < 0.9 * wide.gait.d_step_range[1]
    assert narrow.gait.k1_range[1] < 0.9 * wide.gait.k1_range[1]
    cfg = resolve_gait(with_overrides(EnvCfg(), {"robot.urdf": str(path)}), narrow)
    check_stride(narrow, cfg)  # passes
    with pytest.raises(ValueError, match=r"leg RF: joint RF_thigh_joint \(femur\) goes \d\.\d{4} rad past"):
        check_stride(narrow, with_overrides(cfg, {"action.d_step_range": wide.gait.d_step_range,
                                                  "action.k1_range": wide.gait.k1_range}))


def test_stance_out_of_reach_fails_at_build_naming_each_leg_and_the_margin():
    """A stance sized for the packaged robot on the small one: feet 0.26 m out and 0.17 m down on a 0.24 m leg."""
    from hexwarp.envs.hexapod_env import HexapodEnv

    spec = load_robot_spec(SMALL_URDF)
    cfg = with_overrides(EnvCfg(num_envs=1), {"robot.urdf": str(SMALL_URDF), "robot.stance_radius": 0.3,
                                              "robot.stance_height": 0.17})
    with pytest.raises(ValueError) as e:
        HexapodEnv(cfg, "cpu")
    msg = str(e.value)
    for leg in spec.leg_names:
        assert f"{leg}" in msg
    assert "leg RB (RH): foot targets leave the reach by 0." in msg and "robot.stance_radius" in msg


def test_every_problem_of_a_robot_file_is_reported_at_once(copy_robot):
    def edit(t: str) -> str:
        head = ('<joint name="LM_thigh_joint" type="revolute">\n    <parent link="LM_hip"/>\n'
                '    <child link="LM_thigh"/>\n    <origin xyz="0.04 0 0" rpy="0 0 0"/>\n')
        t = t.replace(head + '    <axis xyz="0 -1 0"/>', head + '    <axis xyz="1 0 0"/>')
        t = t.replace('effort="4.0"', "", 1)  # RF_hip_joint
        return t.replace('<origin xyz="0.1 0 0" rpy="0 0 0"/>', '<origin xyz="0.1 0.02 0" rpy="0 0 0"/>', 1)

    with pytest.raises(RobotFileError) as e:
        load_robot_spec(copy_robot(SMALL_URDF, SMALL_DESCRIPTION, edit))
    msg = str(e.value)
    assert "5 problems" in msg  # the three edits and what follows from them, one per line
    assert "joint LM_thigh_joint: axis (1.0, 0.0, 0.0) but the description" in msg and "declares -y" in msg
    assert "leg LM: femur and tibia axes [0.0, 1.0, 0.0] and [1.0, 0.0, 0.0]" in msg
    assert "joint RF_hip_joint: needs <limit" in msg
    assert "leg RF: the knee lies +0.0200 m off the leg's plane" in msg
    assert "leg RF: the foot lies +0.0200 m off the leg's plane" in msg


def test_description_mistakes_are_reported_together(copy_robot):
    def edit(desc: dict) -> None:
        desc["legs"] = {**desc["legs"], "RB": "RB"}  # the URDF calls it RH
        desc["axes"]["coxa"] = "z"
        desc["foot"] = {"point": [0, 0]}
        desc["color"] = "red"
        desc["gait"] = {"stance_radius": -0.1, "d_step_range": [0.1]}

    with pytest.raises(RobotFileError) as e:
        load_robot_spec(copy_robot(SMALL_URDF, SMALL_DESCRIPTION, description_edit=edit))
    msg = str(e.value)
    assert "5 problems" in msg and "unknown keys ['color']" in msg and "axes.coxa = 'z'" in msg
    assert "foot.point = [0, 0]" in msg and "gait.stance_radius = -0.1: must be a number > 0 (m)" in msg
    assert "gait.d_step_range = [0.1]: must be a list of 2 numbers >= 0 (m)" in msg
    # the foot must sit on the tibia link
    with pytest.raises(RobotFileError, match=r"leg RB \(RH\): the description puts the foot on link 'RH_foot', but "
                                             r"the tibia joint RH_shank_joint's child is 'RH_shank'"):
        load_robot_spec(copy_robot(SMALL_URDF, SMALL_DESCRIPTION,
                                   description_edit=lambda d: d["foot"].update(link="{leg}_foot")))
    # once the description parses, the joint names it implies are checked against the URDF, all of them
    with pytest.raises(RobotFileError, match=r"missing joints \['RB_hip_joint', 'RB_thigh_joint', 'RB_shank_joint'\]"):
        load_robot_spec(copy_robot(SMALL_URDF, SMALL_DESCRIPTION,
                                   description_edit=lambda d: d["legs"].update(RB="RB")))


def test_robot_report_command(capsys, tmp_path):
    """`hexwarp robot ROBOT` prints the measured legs, conventions, sizes and margins; errors exit 2."""
    from hexwarp.tools.robot_report import main

    assert main([str(SMALL_URDF), "--stand", "0"]) == 0  # the stand: tests/robot/test_servo_robot.py
    out = capsys.readouterr().out
    assert "LB (LH)    -0.120, +0.070, +0.000" in out and "+1 -1 -1  +0.000, +0.000, +1.571" in out
    assert "robot.stance_height = 0.0936 m (rules)" in out and "action.k1_range = (0.0000, 0.1500)" not in out
    # what binds its stride, and its gains and commands: the packaged ones (its description does not ask)
    assert ("the rules' stride sizes x 0.9511, bound by joint RF_thigh_joint (femur) at its lower limit -1.500 rad"
            in out)
    assert "robot.kp = 100 N m/rad (packaged; the rules give 16.88: effort 4 N m / 0.237 rad)" in out
    assert main(["--stand", "0"]) == 0 and "robot.stance_radius = 0.2800 m (description)" in capsys.readouterr().out
    assert main([str(tmp_path / "none.urdf")]) == 2 and "error: robot file not found" in capsys.readouterr().out


def _box_foot(text: str) -> str:
    """The URDF with the RF shank's capsule (the small robot's foot: its end cap) replaced by a box."""
    start = text.index('<link name="RF_shank">')
    end = text.index("</link>", start)
    return text[:start] + re.sub(r"<capsule [^>]*/>", '<box size="0.024 0.024 0.122"/>', text[start:end]) + text[end:]


def test_a_foot_that_is_not_round_is_named_once_with_the_contacts_it_gets(copy_robot):
    """Surface and direct heightfield contacts measure spheres and capsules only; a box (or mesh) foot keeps
    MuJoCo's prism contacts. Building such a robot says so in one line naming the geom and its mode, once however
    often it is built, and leaves that geom to MuJoCo's collision while the round ones go to hexwarp's kernel.
    The packaged robots' feet are round: nothing to say."""
    import warnings

    from hexwarp.envs.sim import build_world_model, prism_foot_shapes
    from hexwarp.tasks import resolve_task
    from hexwarp.terrain import generate_terrain

    path = copy_robot(SMALL_URDF, SMALL_DESCRIPTION, _box_foot)
    small_map = {"terrain.num_levels": 2, "terrain.num_cols": 1, "terrain.border_size": 1.0}
    cfg = resolve_task("hexapod_rough_cpg", num_envs=1, env_overrides={"robot.urdf": str(path), **small_map}).env
    assert cfg.sim.contact.heightfield_contacts == "direct"  # the default
    spec = load_robot_spec(path)
    cfg = resolve_gait(cfg, spec)
    terrain = generate_terrain(cfg.terrain)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        models = [build_world_model(cfg, spec, terrain, 1, "cpu") for _ in range(2)]
    messages = [str(w.message) for w in caught if issubclass(w.category, UserWarning)]
    assert messages == ["sim.contact.heightfield_contacts = 'direct' measures spheres and capsules only: foot geom "
                        "RF_shank box gets MuJoCo's prism contacts ('prism'; robots/README.md, Contacts)"], messages
    model = models[0]
    kinds, groups = model.shape_type.numpy(), model.shape_collision_group.numpy()
    bodies = model.shape_body.numpy()
    box = np.flatnonzero(kinds == int(newton.GeoType.BOX))
    assert len(box) == 2 and bodies[box].min() == 0  # the base and the RF foot
    assert (groups[box] != 0).all()  # MuJoCo collides both with the field
    round_shapes = np.isin(kinds, [int(newton.GeoType.SPHERE), int(newton.GeoType.CAPSULE)])
    assert round_shapes.sum() == 11 and (groups[round_shapes] == 0).all()  # left to the direct kernel
    for urdf in (DEFAULT_URDF, SMALL_URDF):
        builder = newton.ModelBuilder()
        add_hexapod(builder, load_robot_spec(urdf), wp.transform_identity())
        assert prism_foot_shapes(builder) == []


def test_the_stride_rules_fit_the_default_cpg_rl_range() -> None:
    """The robot layer fits a robot's stride to the cpg_rl range without reading the env's config: its own copy
    of the stepping directions and the stance slope must be ActionCfg's defaults."""
    assert RULE_PHI_RANGE == ActionCfg().phi_range and RULE_K2 == ActionCfg().k2
