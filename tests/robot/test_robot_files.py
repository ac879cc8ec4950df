"""Robot files as users bring them: fixed-joint links folded, capsules in either spelling, legs in any order,
and every broken value of a file reported at once (hexwarp.robot.urdf, hexwarp.robot)."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import newton
import numpy as np
import pytest
import warp as wp

from hexwarp.robot.builder import add_hexapod
from hexwarp.robot.spec import DEFAULT_URDF, load_robot_spec
from hexwarp.robot.urdf import Problems, RobotFileError, fold_fixed_joints, parse_urdf, read_tree, rpy_of, transform

ROOT = Path(__file__).resolve().parents[2]
SMALL_URDF = ROOT / "robots" / "small_hexapod.urdf"
SMALL_DESCRIPTION = ROOT / "robots" / "small_hexapod.json"
SERVO_URDF = ROOT / "robots" / "servo_hexapod.urdf"
SERVO_DESCRIPTION = ROOT / "robots" / "servo_hexapod.json"


# ---------------------------------------------------------------- folding, checked independently
def _rot(rpy) -> np.ndarray:
    """URDF rpy as the product of elementary rotations Rz(yaw) Ry(pitch) Rx(roll) (the reference)."""
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _pose(el) -> tuple[np.ndarray, np.ndarray]:
    o = el.find("origin")
    xyz = [float(v) for v in (o.get("xyz", "0 0 0") if o is not None else "0 0 0").split()]
    rpy = [float(v) for v in (o.get("rpy", "0 0 0") if o is not None else "0 0 0").split()]
    return _rot(rpy), np.array(xyz)


def _reference_fold(urdf: Path, parent: str, children: dict[str, str]) -> tuple[float, np.ndarray, np.ndarray]:
    """Float64, straight from the file: mass, centre of mass and inertia about the parent's origin of `parent`
    with its fixed-joint children {child link: fixed joint} (each placed by its joint's origin)."""
    root = ET.parse(urdf).getroot()
    links = {ln.get("name"): ln for ln in root.findall("link")}
    joints = {j.get("name"): j for j in root.findall("joint")}
    bodies = [(parent, np.eye(3), np.zeros(3))] + [(c, *_pose(joints[j])) for c, j in children.items()]
    mass, first, inertia = 0.0, np.zeros(3), np.zeros((3, 3))
    for name, r_frame, p_frame in bodies:
        inertial = links[name].find("inertial")
        r_i, p_i = _pose(inertial)
        m = float(inertial.find("mass").get("value"))
        a = {k: float(inertial.find("inertia").get(k)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        i_com = np.array([[a["ixx"], a["ixy"], a["ixz"]], [a["ixy"], a["iyy"], a["iyz"]],
                          [a["ixz"], a["iyz"], a["izz"]]])
        r = r_frame @ r_i
        c = r_frame @ p_i + p_frame
        mass += m
        first += m * c
        inertia += r @ i_com @ r.T + m * (c @ c * np.eye(3) - np.outer(c, c))
    return mass, first / mass, inertia


@pytest.fixture(scope="module")
def servo_model():
    """The servo robot's spec and the Newton model of what hexwarp gives Newton (one robot, built once)."""
    spec = load_robot_spec(SERVO_DESCRIPTION)
    rb = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(rb)
    add_hexapod(rb, spec, wp.transform((0.0, 0.0, 0.3), wp.quat_identity()))
    return spec, rb.finalize(device="cpu")


def test_fold_matches_an_independent_float64_computation(servo_model):
    """Fixed-joint feet and the IMU are folded into the tibia links and the body: total mass, centre of mass and
    inertia about the parent's origin agree with a computation straight from the file, in hexwarp's float64 fold
    (1e-12) and in the model Newton builds from the folded text (float32)."""
    spec, model = servo_model
    problems = Problems("test")
    tree = read_tree(SERVO_URDF, parse_urdf(SERVO_URDF), problems)
    fold_fixed_joints(tree, problems)
    assert not problems.items
    assert tree.folded.keys() == {f"foot_{leg}" for leg in ("lf", "lm", "lr", "rf", "rm", "rr")} | {"imu_link"}
    labels = [str(lbl).split("/")[-1] for lbl in model.body_label]
    mass, com, inertia = model.body_mass.numpy(), model.body_com.numpy(), model.body_inertia.numpy()
    cases = {"MP_BODY": {"imu_link": "j_imu"}, **{f"tibia_{leg}": {f"foot_{leg}": f"j_foot_{leg}"}
                                                  for leg in ("rf", "lr")}, "thigh_lm": {}}
    for parent, children in cases.items():
        m_ref, c_ref, i_ref = _reference_fold(SERVO_URDF, parent, children)
        folded = tree.links[parent].inertial
        assert folded.mass == pytest.approx(m_ref, rel=1e-12)
        np.testing.assert_allclose(folded.com, c_ref, atol=1e-12)
        np.testing.assert_allclose(folded.about(np.zeros(3)), i_ref, atol=1e-14, rtol=1e-12)
        b = labels.index(parent)
        c = com[b].astype(np.float64)
        about_origin = inertia[b].astype(np.float64) + mass[b] * (c @ c * np.eye(3) - np.outer(c, c))
        assert mass[b] == pytest.approx(m_ref, rel=1e-6)
        np.testing.assert_allclose(c, c_ref, atol=1e-7)
        np.testing.assert_allclose(about_origin, i_ref, atol=1e-9, rtol=1e-5)
    assert model.body_count == 19 and spec.total_mass == pytest.approx(float(mass.sum()), rel=1e-6)
    # the foot spheres moved into the tibia frames, at the fixed joints' origins
    np.testing.assert_allclose(spec.foot_point, np.tile([0.14, 0.0, 0.0], (6, 1)), atol=1e-15)
    spheres = [s for s in range(model.shape_count) if model.shape_type.numpy()[s] == int(newton.GeoType.SPHERE)]
    assert len(spheres) == 6
    for s in spheres:
        assert labels[model.shape_body.numpy()[s]].startswith("tibia_")
        np.testing.assert_allclose(model.shape_transform.numpy()[s][:3], [0.14, 0.0, 0.0], atol=1e-6)


def test_rpy_round_trip():
    rng = np.random.default_rng(3)
    for rpy in [*rng.uniform(-math.pi, math.pi, (50, 3)), (0.3, math.pi / 2, -0.7), (0.2, -math.pi / 2, 1.1)]:
        r = transform((0, 0, 0), rpy)[:3, :3]
        np.testing.assert_allclose(transform((0, 0, 0), rpy_of(r))[:3, :3], r, atol=1e-12)
        np.testing.assert_allclose(_rot(rpy), r, atol=1e-15)


# ---------------------------------------------------------------- capsules and sizes
def test_capsule_written_with_length_reads_as_with_height(copy_robot):
    """The small robot with its shank capsules sized by `length`: the same robot, and Newton gets `height`."""
    path = copy_robot(SMALL_URDF, SMALL_DESCRIPTION, lambda t: re.sub(r'(<capsule radius="[^"]+") height=',
                                                                           r"\1 length=", t))
    spec, ref = load_robot_spec(path), load_robot_spec(SMALL_URDF)
    assert spec.length_capsules == 12 and ref.length_capsules == 0
    assert ref.newton_source == str(SMALL_URDF)  # a file that needs nothing is imported as it stands
    caps = ET.fromstring(spec.newton_source).findall(".//capsule")
    assert len(caps) == 12 and all(c.get("length") is None and c.get("height") for c in caps)
    assert [(c.link, c.kind, c.reach) for c in spec.collision_shapes] == \
        [(c.link, c.kind, c.reach) for c in ref.collision_shapes]


@pytest.mark.parametrize("edit,message", [
    (lambda t: t.replace('height="0.098"', "", 1),
     r"link 'RF_shank' collision 0 capsule: no 'height' \(or 'length'\): the simulator would make it 1 m long"),
    (lambda t: t.replace('height="0.098"', 'height="0.098" length="0.1"', 1),
     r"link 'RF_shank' collision 0 capsule: height = '0.098' and length = '0.1' disagree"),
    (lambda t: t.replace('<capsule radius="0.014"', "<cylinder", 1).replace(
        'height="0.072"/></geometry>', 'length="0.072"/></geometry>', 1),
     r"link 'RF_thigh' collision 0 cylinder: no 'radius': the simulator would make it 1 m"),
    (lambda t: t.replace('<box size="0.3 0.14 0.05"/>', '<box size="0.3 0.14"/>'),
     r"link 'body' collision 0 box size: expected 3 numbers, got '0.3 0.14'"),
])
def test_a_shape_without_the_size_the_simulator_reads_is_refused(copy_robot, edit, message):
    with pytest.raises(RobotFileError, match=message):
        load_robot_spec(copy_robot(SMALL_URDF, SMALL_DESCRIPTION, edit))


def test_four_faults_of_a_file_are_listed_at_once(copy_robot):
    """A negative mass, a zero foot radius, a NaN joint origin and an impossible inertia: four lines, nothing
    else (a fault does not hide another, nor bring follow-on complaints)."""
    def edit(t: str) -> str:
        t = t.replace('<mass value="0.45"/>', '<mass value="-0.45"/>', 1)  # RF_femur_link
        t = re.sub(r'(<collision name="RB_foot">.*?<sphere radius=)"0.02"', r'\1"0"', t, flags=re.S)
        t = t.replace('<origin xyz="0.06 0 0" rpy="0 0 0"/>', '<origin xyz="0.06 nan 0" rpy="0 0 0"/>', 1)
        return t.replace('ixx="3.200000e-02"', 'ixx="3.200000e-01"')  # base: 0.32 > 0.128 + 0.154

    with pytest.raises(RobotFileError) as e:
        load_robot_spec(copy_robot(DEFAULT_URDF, None, edit))
    msg = str(e.value)
    assert "4 problems" in msg, msg
    assert "link 'RF_femur_link': mass '-0.45': must be a finite number >= 0" in msg
    assert "link 'RB_tibia_link' collision 1 'RB_foot' sphere radius = '0': must be > 0 (m)" in msg
    assert "joint RF_femur origin xyz = '0.06 nan 0': every number must be finite" in msg
    assert "link 'base': inertia has principal moments (0.1282, 0.1538, 0.32): no body has these" in msg


@pytest.mark.parametrize("edit,message", [
    (lambda t: t.replace('<axis xyz="0 1 0"/>', '<axis xyz="0 2 0"/>', 1), r"joint RF_femur: axis \(0.0, 2.0, 0.0\) "
                                                                           r"has length 2: it must be a unit vector"),
    (lambda t: t.replace('<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>', 1), r"joint RF_femur: axis .* is zero"),
    (lambda t: t.replace('effort="23.7"', 'effort="inf"', 1), r"joint RF_coxa: <limit> lower, upper and effort must "
                                                             r"be finite"),
    (lambda t: re.sub(r'<inertial>.*?</inertial>', "", t, count=1, flags=re.S), r"link 'base' has no mass"),
])
def test_masses_axes_and_limits_the_simulator_cannot_take_are_refused(copy_robot, edit, message):
    with pytest.raises(RobotFileError, match=message):
        load_robot_spec(copy_robot(DEFAULT_URDF, None, edit))


# ---------------------------------------------------------------- names, order, feet
def test_wrong_part_names_and_missing_feet_are_reported_together(copy_robot):
    """The description calls the shank 'knee' and the file has no foot: both in one error."""
    path = copy_robot(SMALL_URDF, SMALL_DESCRIPTION,
                 description_edit=lambda d: (d["joints"]["parts"].update(tibia="knee"),
                                             d.update(foot={"sphere": True})))
    with pytest.raises(RobotFileError) as e:
        load_robot_spec(path)
    msg = str(e.value)
    assert "missing joints ['RF_knee_joint', 'RM_knee_joint', 'RH_knee_joint'" in msg
    for leg in ("RF", "RM", "RH", "LH", "LM", "LF"):
        assert f"link '{leg}_shank' (after joint {leg}_shank_joint) has no foot" in msg
    assert "7 problems" in msg


def test_legs_in_any_file_order_are_mapped_by_name(copy_robot):
    """RF's links and joints moved to the end of the file: the legs are found by name and Newton imports them
    in the env's order (add_hexapod checks it), with the same kinematics."""
    def move_rf_last(t: str) -> str:
        start = t.index('  <link name="RF_hip">')
        end = t.index('  <link name="RM_hip">')
        return t[:start] + t[end:].replace("</robot>", t[start:end] + "</robot>")

    spec, ref = load_robot_spec(copy_robot(SMALL_URDF, SMALL_DESCRIPTION, move_rf_last)), load_robot_spec(SMALL_URDF)
    assert spec.newton_source != spec.urdf_path and spec.joint_names == ref.joint_names
    np.testing.assert_array_equal(spec.hip_positions, ref.hip_positions)
    models = []
    for s in (spec, ref):
        rb = newton.ModelBuilder()
        add_hexapod(rb, s, wp.transform((0.0, 0.0, 0.3), wp.quat_identity()))
        models.append(rb.finalize(device="cpu"))
    np.testing.assert_array_equal(models[0].body_q.numpy(), models[1].body_q.numpy())
    np.testing.assert_array_equal(models[0].body_mass.numpy(), models[1].body_mass.numpy())


def test_the_description_may_name_a_foot_link_fixed_to_the_tibia(copy_robot):
    """servo_hexapod names foot_{leg} (a fixed child of the tibia); a link that is not fixed to the tibia is
    refused, and a foot point is read in the named link's frame."""
    spec = load_robot_spec(SERVO_DESCRIPTION)
    assert spec.foot_links[0] == "tibia_rf" and spec.folded_links["foot_rf"] == "tibia_rf"
    with pytest.raises(RobotFileError, match=r"leg RF \(rf\): the description puts the foot on link 'thigh_rf', but "
                                             r"the tibia joint j_tibia_rf's child is 'tibia_rf'; the foot must be on "
                                             r"the tibia link or on a link fixed to it"):
        load_robot_spec(copy_robot(SERVO_URDF, SERVO_DESCRIPTION,
                              description_edit=lambda d: d["foot"].update(link="thigh_{leg}")))
    moved = load_robot_spec(copy_robot(SERVO_URDF, SERVO_DESCRIPTION, description_edit=lambda d: d.update(
        foot={"link": "foot_{leg}", "point": [0.01, 0.0, 0.0], "radius": 0.011})))
    np.testing.assert_allclose(moved.foot_point, np.tile([0.15, 0.0, 0.0], (6, 1)), atol=1e-15)
