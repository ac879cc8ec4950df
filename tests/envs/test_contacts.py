"""Foot contacts on the heightfield hold like on a plane, in MuJoCo-Warp (through Newton) and in MuJoCo C.

The failure these guard against: with MuJoCo's default contact time constant (solref 20 ms) a pressed
2 cm foot sinks as deep as its radius; MuJoCo collides a heightfield prism by prism, so a foot that
deep meets the prisms' sides (tilted or downward normals) and at 300 N sinks through the terrain
entirely, while a plane holds it. robots/README.md ("Contacts") has the measurements. What is left of MuJoCo's
prism collision (`heightfield_contacts="prism"`): on a steep face a lying capsule gets contacts off the face's
normal, which hexwarp's default surface contacts replace with the face's (the last tests). In a concave crease and
a corner where four faces meet, the direct contacts hold a foot still as MuJoCo C's prisms do (the very last).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import mujoco
import mujoco_warp
import newton
import numpy as np
import pytest
import torch
import warp as wp

from hexwarp.envs.config import ContactCfg, EnvCfg
from hexwarp.envs.hexapod_env import HexapodEnv
from hexwarp.envs.sim import apply_contact_cfg, direct_contacts_for
from hexwarp.kernels.terrain_contacts import CONTACT_CONSTRAINT, surface_hfield_contacts
from hexwarp.tasks import get_task

FOOT_RADIUS = 0.02
FOOT_MASS = 0.22  # kg, the tibia link that carries the foot
DT = 1e-3
FACE_DEG = 37.5  # the x2.5 slopes map's steepest face
FACE_NORMAL = np.array([-math.sin(math.radians(FACE_DEG)), 0.0, math.cos(math.radians(FACE_DEG))])  # out of it
FACE_UPHILL = np.array([math.cos(math.radians(FACE_DEG)), 0.0, math.sin(math.radians(FACE_DEG))])
FACE_HEIGHT_AT_0 = 1.5  # m, the face's height at x = 0
FEMUR_RADIUS, FEMUR_HALF_LENGTH = 0.025, 0.075  # robots/hexapod.urdf
SOFT = ContactCfg(solref=(0.02, 1.0), hfield_base=1e-4)  # MuJoCo's and Newton's defaults: the model before


def _foot_model(ground: str, contact: ContactCfg) -> newton.Model:
    """One free 2 cm sphere just above a flat heightfield (6 m, 0.1 m cells) or a plane."""
    b = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(b)
    b.rigid_gap = 0.01
    body = b.add_body(xform=wp.transform((0.013, 0.027, FOOT_RADIUS + 1e-3), wp.quat_identity()))
    density = FOOT_MASS / (4.0 / 3.0 * np.pi * FOOT_RADIUS**3)
    b.add_shape_sphere(body, radius=FOOT_RADIUS, cfg=newton.ModelBuilder.ShapeConfig(density=density))
    if ground == "plane":
        b.add_ground_plane()
    else:
        n = 61
        b.add_shape_heightfield(heightfield=newton.Heightfield(data=np.zeros((n, n), np.float32), nrow=n, ncol=n,
                                                               hx=3.0, hy=3.0))
    model = b.finalize(device="cpu")
    apply_contact_cfg(model, contact)
    return model


def _press(ground: str, contact: ContactCfg, force: float, backend: str, seconds: float = 0.5) -> dict:
    """Push the sphere down with `force` N: deepest penetration, final height, and the lowest normal z of
    the enforced (penetrating) contacts; contacts within the gap are listed but carry no force."""
    model = _foot_model(ground, contact)
    solver = newton.solvers.SolverMuJoCo(model, use_mujoco_contacts=True, njmax=64, nconmax=16)
    deepest, normal_z = 0.0, 1.0
    if backend == "mujoco_c":  # the very model MuJoCo-Warp runs, stepped by the C library
        mj_model = solver.mj_model
        mj_model.opt.timestep = DT
        data = mujoco.MjData(mj_model)
        for _ in range(int(seconds / DT)):
            data.xfrc_applied[1, 2] = -force
            mujoco.mj_step(mj_model, data)
            deepest = max(deepest, FOOT_RADIUS - data.xpos[1, 2])
            active = np.asarray(data.contact.dist)[: data.ncon] < 0  # within the gap: listed, not enforced
            if active.any():
                normal_z = min(normal_z, float(np.asarray(data.contact.frame)[: data.ncon, 2][active].min()))
        return {"deepest": deepest, "z": float(data.xpos[1, 2]), "normal_z": normal_z}
    state, control = model.state(), model.control()
    push = np.array([[0.0, 0.0, -force, 0.0, 0.0, 0.0]], np.float32)
    for _ in range(int(seconds / DT)):
        state.body_f.assign(push)
        solver.step(state, state, control, None, DT)
        deepest = max(deepest, FOOT_RADIUS - float(state.body_q.numpy()[0, 2]))
        count = int(solver.mjw_data.nacon.numpy()[0])
        active = solver.mjw_data.contact.dist.numpy()[:count] < 0
        if active.any():
            normal_z = min(normal_z, float(solver.mjw_data.contact.frame.numpy()[:count, 0, 2][active].min()))
    return {"deepest": deepest, "z": float(state.body_q.numpy()[0, 2]), "normal_z": normal_z}


@pytest.mark.parametrize("backend", ["mujoco_warp", "mujoco_c"])
def test_soft_contacts_let_a_pressed_foot_sink_through_the_heightfield(backend):
    """The cause, reproduced: at solref 20 ms, 300 N takes the foot through the heightfield; the plane holds."""
    hfield = _press("hfield", SOFT, 300.0, backend)
    plane = _press("plane", SOFT, 300.0, backend)
    assert hfield["z"] < -0.1, hfield
    assert plane["z"] > -0.03 and plane["deepest"] > FOOT_RADIUS, plane  # deep, but held


@pytest.mark.parametrize("backend", ["mujoco_warp", "mujoco_c"])
@pytest.mark.parametrize("force", [300.0, 1000.0])
def test_project_contacts_hold_a_pressed_foot_on_the_heightfield_like_the_plane(backend, force):
    contact = EnvCfg().sim.contact
    hfield = _press("hfield", contact, force, backend)
    plane = _press("plane", contact, force, backend)
    assert hfield["deepest"] < 0.5 * FOOT_RADIUS, hfield
    assert abs(hfield["deepest"] - plane["deepest"]) < 5e-4, (hfield, plane)
    # 300 N: only the prisms' top faces; 1000 N sinks 9.5 mm (as on the plane) and some normals tilt
    # (measured 0.61) where the foot reaches the prisms' edges, but none points down
    assert hfield["normal_z"] > (0.99 if force <= 300.0 else 0.0), hfield


def _standing_env(ground: str, backend: str, contact: ContactCfg | None = None, n: int = 4) -> HexapodEnv:
    """foot_rl with zero actions holds the nominal stance: the robot dropped from its spawn height stands."""
    task = get_task("hexapod_rough_foot_rl" if ground == "hfield" else "hexapod_flat_foot_rl")
    cfg = task.env
    if ground == "hfield":
        cfg = dataclasses.replace(cfg, terrain=dataclasses.replace(cfg.terrain, type_proportions=(("flat", 1.0),)))
    contact = contact or cfg.sim.contact
    if backend == "mujoco_c":  # MuJoCo C has MuJoCo's prism contacts only
        contact = dataclasses.replace(contact, heightfield_contacts="prism")
    sim = dataclasses.replace(cfg.sim, backend=backend, contact=contact)
    cfg = dataclasses.replace(cfg, num_envs=n, sim=sim, commands=dataclasses.replace(cfg.commands, random_heading=False))
    return HexapodEnv(cfg, device="cpu")


def _stand(env: HexapodEnv, steps: int = 100) -> dict:
    depth, normal_z = [], []
    zeros = torch.zeros(env.num_envs, env.num_actions)
    for _ in range(steps):
        env.step(zeros)
        contacts = env.foot_ground_contacts()
        active = contacts["distance"] < 0
        depth.append(-contacts["distance"][active])
        normal_z.append(contacts["normal_z"][active])
    state = env.read_state()
    ground_z = env.sampler.sample(state["base_pos"][:, :2]) if getattr(env, "sampler", None) is not None else 0.0
    return {"height": (state["base_pos"][:, 2] - ground_z).numpy(), "depth": np.concatenate(depth),
            "normal_z": np.concatenate(normal_z), "speed": torch.linalg.vector_norm(state["lin_vel"], dim=1).numpy()}


@functools.lru_cache(maxsize=None)
def _default_stand(backend: str) -> tuple[HexapodEnv, dict]:
    """The default robot stood 100 steps on a flat field: built once for the tests that read it (each
    build is most of a test's time on a CPU); they only read the env and the result."""
    env = _standing_env("hfield", backend)
    return env, _stand(env)


@pytest.mark.parametrize("backend", ["mujoco_warp", "mujoco_c"])
def test_robot_dropped_on_a_flat_heightfield_stands_as_on_the_plane(backend):
    _, hfield = _default_stand(backend)  # MuJoCo-Warp: the default direct contacts
    plane = _stand(_standing_env("plane", backend))
    assert np.abs(hfield["height"] - plane["height"]).max() < 1e-3, (hfield["height"], plane["height"])
    assert np.percentile(hfield["depth"], 99) < 5e-3
    # MuJoCo C's 1 m prisms tilt a few of ~2,300 foot contacts where a foot sits on a cell edge (min 0.966
    # measured); MuJoCo-Warp's surface contacts stand on the plane's normal
    assert hfield["normal_z"].min() > 0.95
    assert hfield["speed"].max() < 0.05 and plane["speed"].max() < 0.05  # at rest


def test_newtons_thin_heightfield_base_gives_a_standing_foot_a_downward_normal():
    """Why sim.contact.hfield_base is 1 m: on Newton's default 1e-4 m base a flat field is 0.2 mm thick
    prisms, and MuJoCo-Warp now and then turns a standing foot's contact straight down (-1.0 measured).
    Contacts re-measured from the surface do not depend on the base: the same feet stand on normals straight up."""
    thin = dataclasses.replace(EnvCfg().sim.contact, hfield_base=1e-4)
    prisms = _stand(_standing_env("hfield", "mujoco_warp", contact=dataclasses.replace(thin, heightfield_contacts="prism")))
    assert prisms["normal_z"].min() < 0.0
    surface = _stand(_standing_env("hfield", "mujoco_warp", contact=thin))
    assert surface["normal_z"].min() > 0.9999


def test_direct_contacts_leave_mujoco_the_box_and_stand_as_the_re_measured_ones():
    """Direct contacts take the robot's spheres and capsules out of MuJoCo's collision masks (so its narrow
    phase has the base box against the field alone) and find their contacts from the surface as the
    re-measured ones do: a robot standing on a flat field stands the same, on one contact per foot."""
    direct, ours = _default_stand("mujoco_warp")
    surface = _standing_env("hfield", "mujoco_warp", contact=dataclasses.replace(
        direct.cfg.sim.contact, heightfield_contacts="surface"))
    mj = direct.sim.solver.mj_model
    kinds = np.asarray(mj.geom_type)
    robot_round = np.isin(kinds, (mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_CAPSULE))
    def collides(env: HexapodEnv) -> np.ndarray:
        model = env.sim.solver.mj_model
        return np.asarray(model.geom_contype) | np.asarray(model.geom_conaffinity)

    assert robot_round.sum() == 18 and not collides(direct)[robot_round].any() and collides(surface)[robot_round].all()
    pairs = [(int(a), int(b)) for a, b in direct.sim.solver.mjw_model.nxn_geom_pair_filtered.numpy()]
    assert {tuple(sorted((int(kinds[a]), int(kinds[b])))) for a, b in pairs} == {
        (int(mujoco.mjtGeom.mjGEOM_HFIELD), int(mujoco.mjtGeom.mjGEOM_BOX))}
    theirs = _stand(surface)
    np.testing.assert_allclose(ours["height"], theirs["height"], atol=2e-4)
    assert ours["normal_z"].min() > 0.9999 and ours["speed"].max() < 0.05
    contacts = direct.foot_ground_contacts()
    per_foot = np.bincount(contacts["world"] * 6 + contacts["leg"], minlength=direct.num_envs * 6)
    assert per_foot.max() == 1


def test_foot_only_collision_drops_the_shank_capsules_and_stands_the_same():
    """sim.contact.foot_link_shapes = "foot": the six shank capsules above the foot spheres leave the
    MuJoCo model (20 -> 14 geoms a world) and a standing robot does not notice."""
    foot_only = dataclasses.replace(EnvCfg().sim.contact, foot_link_shapes="foot")
    (every_shape, standing), foot = _default_stand("mujoco_warp"), _standing_env("hfield", "mujoco_warp", foot_only)
    types = {k: env.sim.solver.mjw_model.geom_type.numpy() for k, env in (("all", every_shape), ("foot", foot))}
    capsule = int(mujoco.mjtGeom.mjGEOM_CAPSULE)
    assert len(types["all"]) - len(types["foot"]) == 6
    assert (types["all"] == capsule).sum() - (types["foot"] == capsule).sum() == 6
    assert np.abs(standing["height"] - _stand(foot)["height"]).max() < 1e-3


def test_foot_only_collision_keeps_a_capsule_foot():
    """A robot whose foot is its shank capsule's end cap (robots/small_hexapod.json) keeps that capsule."""
    from hexwarp.tasks import make_env

    geoms = {v: make_env("hexapod_flat", device="cpu", num_envs=1, env_overrides={  # the rule ignores the ground
        "robot.urdf": "robots/small_hexapod.json", "sim.contact.foot_link_shapes": v}).sim.solver.mjw_model.ngeom
        for v in ("all", "foot")}
    assert geoms["all"] == geoms["foot"]


def _face_height(x: float | np.ndarray) -> float | np.ndarray:
    return FACE_HEIGHT_AT_0 + math.tan(math.radians(FACE_DEG)) * x


def _face_point(x: float, y: float) -> np.ndarray:
    return np.array([x, y, _face_height(x)])


def _capsule_over_face(ground: str, cell: float = 0.05, foot: bool = False,
                       mode: str = "prism") -> newton.solvers.SolverMuJoCo:
    """A free femur capsule (or a foot sphere) above a 37.5 deg face rising along +x: a 4 m heightfield
    (0.05 m cells, the stress maps') or a tilted box whose top face is the same plane. mode: the heightfield's
    contacts as sim.contact.heightfield_contacts names them ("surface": MuJoCo's re-measured from the surface;
    "direct", hexwarp's default: found from the surface too, the geom left out of MuJoCo's masks)."""
    b = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(b)
    b.rigid_gap = 0.01
    if ground == "hfield":
        n = int(round(4.0 / cell)) + 1
        heights = np.tile(_face_height(np.linspace(-2.0, 2.0, n)), (n, 1)).astype(np.float32)
        b.add_shape_heightfield(heightfield=newton.Heightfield(data=heights, nrow=n, ncol=n, hx=2.0, hy=2.0))
    else:
        tilt = wp.quat_from_axis_angle(wp.vec3(0.0, 1.0, 0.0), -math.radians(FACE_DEG))
        centre = _face_point(0.0, 0.0) - 0.5 * FACE_NORMAL
        b.add_shape_box(-1, xform=wp.transform(wp.vec3(*centre), tilt), hx=3.0, hy=3.0, hz=0.5)
    body = b.add_body(xform=wp.transform((0.0, 0.0, 3.0), wp.quat_identity()))
    shape = newton.ModelBuilder.ShapeConfig(collision_group=0 if mode == "direct" else 1)
    if foot:
        b.add_shape_sphere(body, radius=FOOT_RADIUS, cfg=shape)
    else:
        b.add_shape_capsule(body, radius=FEMUR_RADIUS, half_height=FEMUR_HALF_LENGTH, cfg=shape)
    model = b.finalize(device="cpu")
    apply_contact_cfg(model, EnvCfg().sim.contact)
    solver = newton.solvers.SolverMuJoCo(model, use_mujoco_contacts=True, njmax=64, nconmax=16)
    if mode == "surface":
        solver.mjw_model.callback.contactfilter = surface_hfield_contacts
    elif mode == "direct":
        solver.mjw_model.callback.contactfilter = direct_contacts_for(
            solver.mj_model, "cpu", EnvCfg().sim.contact.crease_rows)
    return solver


def _from_ground(solver: newton.solvers.SolverMuJoCo, first_geom: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Contact normals turned to point from the ground: MuJoCo's point from a contact's first geom to its second,
    and the ground is either (its body is 0, the world)."""
    return np.where(np.asarray(solver.mj_model.geom_bodyid)[first_geom] == 0, 1.0, -1.0)[:, None] * normal


def _pressed_poses(depth: float, count: int, seed: int = 0) -> np.ndarray:
    """MuJoCo free-joint qpos (x, y, z, qw, qx, qy, qz) of the capsule lying on the face, `depth` m into it."""
    rng = np.random.default_rng(seed)
    poses = []
    for _ in range(count):
        heading = rng.uniform(0.0, math.pi)
        axis = math.cos(heading) * FACE_UPHILL + math.sin(heading) * np.array([0.0, 1.0, 0.0])
        x, y = rng.uniform(-0.5, 0.5, 2)
        centre = _face_point(x, y) + (FEMUR_RADIUS - depth) * FACE_NORMAL
        half = np.cross([0.0, 0.0, 1.0], axis)  # the quaternion turning the capsule's z axis onto `axis`
        quat = np.array([1.0 + axis[2], *half])
        poses.append(np.concatenate([centre, quat / np.linalg.norm(quat)]))
    return np.array(poses)


def _active_normal_cosines(ground: str, backend: str, depth: float = 0.005, count: int = 40) -> np.ndarray:
    """cos(angle) between each enforced contact's normal (ground -> capsule) and the face's normal."""
    solver = _capsule_over_face(ground)
    cosines = []
    if backend == "mujoco_c":
        data = mujoco.MjData(solver.mj_model)
    for qpos in _pressed_poses(depth, count):
        if backend == "mujoco_c":
            data.qpos[:] = qpos
            mujoco.mj_forward(solver.mj_model, data)
            dist = np.asarray(data.contact.dist)[: data.ncon]
            normal = np.asarray(data.contact.frame)[: data.ncon, :3]
            first = np.asarray(data.contact.geom)[: data.ncon, 0]
        else:
            solver.mjw_data.qpos.assign(qpos[None].astype(np.float32))
            mujoco_warp.forward(solver.mjw_model, solver.mjw_data)
            k = int(solver.mjw_data.nacon.numpy()[0])
            dist, normal = solver.mjw_data.contact.dist.numpy()[:k], solver.mjw_data.contact.frame.numpy()[:k, 0]
            first = solver.mjw_data.contact.geom.numpy()[:k, 0]
        cosines.append(_from_ground(solver, first, normal)[dist < 0] @ FACE_NORMAL)
    return np.concatenate(cosines)


@pytest.mark.parametrize("ground", ["hfield", "box"])
def test_a_foot_within_the_gap_reads_the_faces_normal(ground):
    """MuJoCo-Warp lists a foot 5 mm above a face (within the 1 cm gap, no force). Its heightfield collision
    writes that contact's normal reversed (the box's points out of the face); foot_ground_contacts turns it."""
    from hexwarp.envs.foot_contacts import gap_band_hfield_contacts

    solver = _capsule_over_face(ground, foot=True)
    centre = _face_point(0.013, 0.027) + (FOOT_RADIUS + 0.005) * FACE_NORMAL
    solver.mjw_data.qpos.assign(np.concatenate([centre, [1.0, 0.0, 0.0, 0.0]])[None].astype(np.float32))
    mujoco_warp.forward(solver.mjw_model, solver.mjw_data)
    count = int(solver.mjw_data.nacon.numpy()[0])
    assert count >= 1
    dist, normal = solver.mjw_data.contact.dist.numpy()[:count], solver.mjw_data.contact.frame.numpy()[:count, 0]
    assert dist.min() > 0.004 and dist.max() < 0.01, dist
    pair = solver.mjw_data.contact.geom.numpy()[:count]
    from_ground = _from_ground(solver, pair[:, 0], normal)
    flipped = gap_band_hfield_contacts(pair, dist, solver.mjw_model.geom_type.numpy())
    assert flipped.all() == (ground == "hfield") and flipped.any() == (ground == "hfield")
    np.testing.assert_allclose(from_ground @ FACE_NORMAL, -1.0 if ground == "hfield" else 1.0, atol=1e-3)
    np.testing.assert_allclose(np.where(flipped[:, None], -from_ground, from_ground) @ FACE_NORMAL, 1.0, atol=1e-3)


@pytest.mark.parametrize("backend", ["mujoco_warp", "mujoco_c"])
def test_a_capsule_on_a_steep_heightfield_face_gets_normals_off_the_face(backend):
    """Why MuJoCo's prism contacts threw robots off the 37.5 deg faces (robots/README.md, "Limit"): it collides a
    heightfield prism by prism, and where a prism is left most easily through its top edge or a side wall the
    contact takes that direction. A femur capsule lying 5 mm deep in the face gets contacts 37.5 deg off the
    face's normal (straight up: measured 34 of 108 enforced contacts in MuJoCo-Warp, 82 of 467 in MuJoCo C);
    the same capsule in a tilted box gets the face's normal only. If an engine update fixes this, the "prism"
    option gets the face's normal too."""
    box = _active_normal_cosines("box", backend)
    hfield = _active_normal_cosines("hfield", backend)
    assert len(box) and box.min() > 0.999, box
    off = hfield < math.cos(math.radians(26.0))
    assert off.mean() > 0.12, (off.sum(), len(hfield))


def _warp_contacts(solver: newton.solvers.SolverMuJoCo, qpos: np.ndarray) -> dict[str, np.ndarray]:
    """MuJoCo-Warp's contacts of the free body at `qpos` that enter the solve: distance, point, normal from
    the ground."""
    solver.mjw_data.qpos.assign(qpos[None].astype(np.float32))
    mujoco_warp.forward(solver.mjw_model, solver.mjw_data)
    c, k = solver.mjw_data.contact, int(solver.mjw_data.nacon.numpy()[0])
    solved = (c.type.numpy()[:k] & CONTACT_CONSTRAINT) != 0
    normal = _from_ground(solver, c.geom.numpy()[:k, 0], c.frame.numpy()[:k, 0])
    return {"dist": c.dist.numpy()[:k][solved], "pos": c.pos.numpy()[:k][solved], "normal": normal[solved]}


@pytest.mark.parametrize("mode", ["surface", "direct"])
@pytest.mark.parametrize("cell", [0.025, 0.05, 0.1])
@pytest.mark.parametrize("depth", [0.002, 0.01])
def test_surface_contacts_give_a_capsule_on_a_steep_face_the_faces_normal_and_depth(cell, depth, mode):
    """The cure for the test above: measured from the surface, every contact of the capsule lying `depth`
    into the 37.5 deg face carries the face's normal and that depth, as the tilted box does."""
    solver = _capsule_over_face("hfield", cell=cell, mode=mode)
    counts = []
    for qpos in _pressed_poses(depth, 20):
        contacts = _warp_contacts(solver, qpos)
        counts.append(len(contacts["dist"]))
        np.testing.assert_allclose(contacts["normal"] @ FACE_NORMAL, 1.0, atol=1e-4)
        np.testing.assert_allclose(contacts["dist"], -depth, atol=3e-4)
        # each point lies midway between the capsule's surface and the face
        height_above_face = (contacts["pos"] - _face_point(0.0, 0.0)) @ FACE_NORMAL
        np.testing.assert_allclose(height_above_face, -0.5 * depth, atol=3e-4)
    assert min(counts) >= 1
    if mode == "direct":  # a capsule lying on a face stands on both ends, as on a plane
        assert set(counts) == {2}, counts


@pytest.mark.parametrize("mode", ["surface", "direct"])
def test_surface_contacts_give_a_pressed_foot_one_contact_as_a_plane_does(mode):
    """MuJoCo gives a sphere up to four contacts against neighbouring prisms; measured from the surface
    they are one contact (re-measured: the others leave the solve)."""
    solver = _capsule_over_face("hfield", foot=True, mode=mode)
    prisms = _capsule_over_face("hfield", foot=True)
    rng = np.random.default_rng(1)
    several = 0
    for x, y in rng.uniform(-0.5, 0.5, (20, 2)):
        qpos = np.concatenate([_face_point(x, y) + (FOOT_RADIUS - 0.004) * FACE_NORMAL, [1.0, 0.0, 0.0, 0.0]])
        contacts = _warp_contacts(solver, qpos)
        assert len(contacts["dist"]) == 1
        np.testing.assert_allclose(contacts["dist"], -0.004, atol=2e-4)
        np.testing.assert_allclose(contacts["normal"] @ FACE_NORMAL, 1.0, atol=1e-4)
        several += len(_warp_contacts(prisms, qpos)["dist"]) > 1
    assert several > 0  # MuJoCo's own prisms gave the same foot more than one


def test_the_surface_splits_each_cell_as_mujocos_prisms_do():
    """A saddle cell (corners 0, 1 / 1, 0 m high) whose two possible diagonals differ by 1 m under its centre:
    a sphere there gets the distance MuJoCo C measures, so the surface is the one MuJoCo collides with."""
    b = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(b)
    b.rigid_gap = 0.01
    saddle = np.array([[0.0, 1.0], [1.0, 0.0]], np.float32)
    b.add_shape_heightfield(heightfield=newton.Heightfield(data=saddle, nrow=2, ncol=2, hx=0.5, hy=0.5))
    body = b.add_body(xform=wp.transform((0.0, 0.0, 2.0), wp.quat_identity()))
    b.add_shape_sphere(body, radius=0.1)
    model = b.finalize(device="cpu")
    apply_contact_cfg(model, EnvCfg().sim.contact)
    solver = newton.solvers.SolverMuJoCo(model, use_mujoco_contacts=True, njmax=64, nconmax=16)
    solver.mjw_model.callback.contactfilter = surface_hfield_contacts
    data = mujoco.MjData(solver.mj_model)
    z_field = float(solver.mj_model.geom_pos[0, 2])  # where Newton put the field's zero
    for z in (0.165, 0.17, 0.172):
        qpos = np.array([0.0, 0.0, z_field + z, 1.0, 0.0, 0.0, 0.0])
        data.qpos[:] = qpos
        mujoco.mj_forward(solver.mj_model, data)
        assert data.ncon >= 1
        ours = _warp_contacts(solver, qpos)["dist"]
        assert len(ours) == 1
        np.testing.assert_allclose(ours, np.asarray(data.contact.dist)[: data.ncon].min(), atol=2e-5)


CREASE_DEG = 30.0  # each face rises 30 deg from its crease
CREASE_X, PIT_X = -0.5, 0.5  # a V crease along y at x = -0.5, a pit of four faces at (0.5, 0): on 10 cm grid lines
CREASE_T = math.tan(math.radians(CREASE_DEG))
SETTLED = 5e-4  # m/s


def _crease_rest_heights() -> tuple[float, float, float]:
    """Heights above the crease (or corner) at which the V sphere, the capsule along the V and the pit sphere rest
    touching every face: r / cos of the angle between a face's normal and the vertical."""
    pit_cos = 1.0 / math.sqrt(1.0 + CREASE_T**2)  # a pit face z = b (x + y), b = tan / sqrt 2: |n| = sqrt(1 + 2b^2)
    v_cos = math.cos(math.radians(CREASE_DEG))
    return FOOT_RADIUS / v_cos, FEMUR_RADIUS / v_cos, FOOT_RADIUS / pit_cos


def _creases(mode: str) -> newton.solvers.SolverMuJoCo:
    """A 2 m heightfield of 10 cm cells with a 30 deg V crease and a pit where four planar faces meet (creases
    along the grid lines, each face 30 deg steep); over it, released 1 mm above rest and 1 mm off the crease:
    a foot sphere in the V, a femur capsule lying along the V and a foot sphere in the pit. mode "direct": the
    geoms left to hexwarp's kernel; "prism": MuJoCo's own collision (MuJoCo C steps that model)."""
    b = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(b)
    b.rigid_gap = 0.01
    xs = np.linspace(-1.0, 1.0, 21)
    x, y = np.meshgrid(xs, xs)  # heights[r, c]: x along the columns
    heights = np.minimum(CREASE_T * np.abs(x - CREASE_X), CREASE_T / math.sqrt(2.0) * (np.abs(x - PIT_X) + np.abs(y)))
    b.add_shape_heightfield(heightfield=newton.Heightfield(data=heights.astype(np.float32), nrow=21, ncol=21,
                                                           hx=1.0, hy=1.0))
    density = FOOT_MASS / (4.0 / 3.0 * np.pi * FOOT_RADIUS**3)
    shape = newton.ModelBuilder.ShapeConfig(collision_group=0 if mode == "direct" else 1, density=density)
    v_sphere, v_capsule, pit_sphere = _crease_rest_heights()
    along_y = wp.quat_from_axis_angle(wp.vec3(1.0, 0.0, 0.0), math.pi / 2)
    for xyz, capsule in (((CREASE_X + 0.001, 0.0287, v_sphere), False), ((CREASE_X + 0.001, -0.3, v_capsule), True),
                         ((PIT_X + 0.001, 0.0017, pit_sphere), False)):
        pose = along_y if capsule else wp.quat_identity()
        body = b.add_body(xform=wp.transform((xyz[0], xyz[1], xyz[2] + 0.001), pose))
        if capsule:
            b.add_shape_capsule(body, radius=FEMUR_RADIUS, half_height=FEMUR_HALF_LENGTH,
                                cfg=dataclasses.replace(shape, density=1000.0))
        else:
            b.add_shape_sphere(body, radius=FOOT_RADIUS, cfg=shape)
    model = b.finalize(device="cpu")
    apply_contact_cfg(model, EnvCfg().sim.contact)
    solver = newton.solvers.SolverMuJoCo(model, use_mujoco_contacts=True, njmax=128, nconmax=32)
    if mode == "direct":
        solver.mjw_model.callback.contactfilter = direct_contacts_for(solver.mj_model, "cpu", crease_rows=True)
    return solver


@functools.cache
def _settle_in_creases(backend: str) -> dict[str, np.ndarray]:
    """1 s at 1 ms: the three bodies' largest speed after 0.6 s (m/s, (3,)), their final positions relative to the
    crease or corner ((3, 3), m) and the enforced contacts' normals (ground -> geom) per body at the end."""
    solver = _creases("prism" if backend == "mujoco_c" else "direct")
    zero = float(solver.mj_model.geom_pos[0, 2])  # where Newton put the field's zero
    steps, late = int(1.0 / DT), int(0.6 / DT)
    speed = np.zeros(3)
    if backend == "mujoco_c":  # the same model, stepped by the C library with its own heightfield collision
        mj_model = solver.mj_model
        mj_model.opt.timestep = DT
        data = mujoco.MjData(mj_model)
        for i in range(steps):
            mujoco.mj_step(mj_model, data)
            if i >= late:
                speed = np.maximum(speed, np.linalg.norm(data.qvel.reshape(3, 6)[:, :3], axis=1))
        qpos = np.asarray(data.qpos).reshape(3, 7)
        k = data.ncon
        dist, frame = np.asarray(data.contact.dist)[:k], np.asarray(data.contact.frame)[:k, :3]
        pair = np.asarray(data.contact.geom)[:k]
    else:
        m, data = solver.mjw_model, solver.mjw_data
        m.opt.timestep.fill_(DT)
        mujoco_warp.step(m, data)  # eager: it compiles the kernels, which a capture must not do
        with wp.ScopedCapture(device="cpu") as capture:  # then replayed as a graph, 50x faster on the CPU
            mujoco_warp.step(m, data)
        for i in range(1, steps):
            wp.capture_launch(capture.graph)
            if i >= late:
                speed = np.maximum(speed, np.linalg.norm(data.qvel.numpy()[0].reshape(3, 6)[:, :3], axis=1))
        qpos = data.qpos.numpy()[0].reshape(3, 7)
        k = int(data.nacon.numpy()[0])
        dist, frame = data.contact.dist.numpy()[:k], data.contact.frame.numpy()[:k, 0]
        pair = data.contact.geom.numpy()[:k]
    normal = _from_ground(solver, pair[:, 0], frame)
    body = np.asarray(solver.mj_model.geom_bodyid)[pair.max(1)] - 1  # the field is geom 0, on the world
    corner = np.array([[CREASE_X, 0.0287, zero], [CREASE_X, -0.3, zero], [PIT_X, 0.0017, zero]])
    return {"speed": speed, "pos": qpos[:, :3] - corner,
            "normals": [normal[(dist < 0) & (body == i)] for i in range(3)]}


def test_a_foot_in_a_crease_or_a_corner_settles_as_in_mujoco_c():
    """A foot sphere released in a 30 deg V crease, a femur capsule lying along it and a foot sphere in a corner
    where four faces meet: MuJoCo C (its heightfield collision, one contact per prism) holds each still; so do
    the direct contacts, which give each a row on every face it presses (one on the nearest face alone pushed
    the sphere to and fro at up to 9 mm/s). Both engines: below 0.5 mm/s after 0.6 s, at rest in the same place
    (within 0.1 mm), with an enforced contact carrying each face's normal (the V's 2, the pit's 4)."""
    sin, cos = math.sin(math.radians(CREASE_DEG)), math.cos(math.radians(CREASE_DEG))
    faces_v = np.array([[-sin, 0.0, cos], [sin, 0.0, cos]])
    b = CREASE_T / math.sqrt(2.0)
    faces_pit = np.array([[-b, -b, 1.0], [-b, b, 1.0], [b, -b, 1.0], [b, b, 1.0]]) / math.sqrt(1.0 + 2.0 * b * b)
    results = {backend: _settle_in_creases(backend) for backend in ("mujoco_c", "mujoco_warp")}
    for backend, r in results.items():
        assert (r["speed"] < SETTLED).all(), (backend, r["speed"])
        for normals, faces in zip(r["normals"], (faces_v, faces_v, faces_pit), strict=True):
            on_face = np.abs(normals @ faces.T - 1.0) < 1e-3  # (contacts, faces)
            assert on_face.any(0).all(), (backend, normals)
    np.testing.assert_allclose(results["mujoco_warp"]["pos"], results["mujoco_c"]["pos"], atol=1e-4)
    direct = results["mujoco_warp"]["normals"]
    assert [len(n) for n in direct] == [2, 4, 4]  # a row per face, a capsule's on both ends
