"""The direct heightfield contacts (hexwarp.kernels.terrain_contacts.direct_hfield_contacts_kernel) against a
float64 NumPy reference written apart from it: the surface is every triangle of the elevation grid, searched by
brute force (no window), and a geom's contact rows follow from its samples as the module docstring describes.

The kernel runs inside MuJoCo-Warp's forward pass (``Model.callback.contactfilter``) on models built through
Newton: its spheres and capsules are in collision group 0, so MuJoCo itself collides them with nothing and every
contact they get is the kernel's. Each world of a model holds one pose, so one forward pass checks many poses and
the worlds' ids with them.

The kernel looks for a sample's nearest surface point only among the cells within 2 r of it (at least one cell
either side: 4.5 cm and more here). That cannot matter in these poses: the nearest point of a sample less than
one cell from the surface lies inside the window, and every sample here that touches is less than 4.5 cm from
the surface (above it: a touching sample is closer than r + margin + gap; below it: the deepest sample is at most
1.5 cm down). Samples that do not touch cannot be made to by the window: it only ever finds a farther point."""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco_warp
import numpy as np
import pytest
import warp as wp

import newton
from hexwarp.envs.config import EnvCfg
from hexwarp.envs.sim import apply_contact_cfg, direct_contacts_for
from hexwarp.kernels.terrain_contacts import (CONTACT_CONSTRAINT, FACE_SAME, FACE_TOL, MAX_FACE_ROWS, MJ_CAPSULE,
                                              MJ_HFIELD, MJ_SPHERE)

DEVICES = ["cpu"] + [str(d) for d in wp.get_cuda_devices()]
SPHERE_RADIUS = 0.02
CAPSULE_RADIUS, CAPSULE_HALF = 0.025, 0.075  # robots/hexapod.urdf's femur
FACE_DEG = 37.5  # the x2.5 slopes map's steepest face (tests/envs/test_contacts.py)
PARKED = 10.0  # m above the field: a world's geoms out of the way
DIST_ATOL, NORMAL_ATOL = 2e-5, 1e-4  # float32 kernel vs float64 reference
AMBIGUOUS = 1e-5  # m: a reference decision this close to its threshold could go either way in float32


# ----------------------------------------------------------------------------------------------------------------
# float64 reference


def quat_to_mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.asarray(q, np.float64) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def quat_z_onto(axis: np.ndarray) -> np.ndarray:
    """The quaternion (w, x, y, z) that turns the local z axis (a capsule's) onto the unit vector ``axis``."""
    if axis[2] < -1.0 + 1e-9:
        return np.array([0.0, 1.0, 0.0, 0.0])
    q = np.array([1.0 + axis[2], *np.cross([0.0, 0.0, 1.0], axis)])
    return q / np.linalg.norm(q)


@dataclass
class Field:
    """A MuJoCo heightfield geom in float64: its placement and every triangle of its surface (its own frame)."""

    origin: np.ndarray
    rot: np.ndarray
    heights: np.ndarray  # (nrow, ncol) m above the field's zero
    hx: float
    hy: float
    tris: np.ndarray  # (T, 3, 3)

    @classmethod
    def of(cls, mj_model) -> Field:
        size = np.asarray(mj_model.hfield_size[0], np.float64)
        nrow, ncol = int(mj_model.hfield_nrow[0]), int(mj_model.hfield_ncol[0])
        heights = np.asarray(mj_model.hfield_data, np.float64).reshape(nrow, ncol) * size[2]
        x = np.linspace(-size[0], size[0], ncol)
        y = np.linspace(-size[1], size[1], nrow)
        v = np.stack(np.broadcast_arrays(x[None, :], y[:, None], heights), -1)  # v[r, c]: vertex (c, r)
        # cell (c, r) split along (c, r)-(c + 1, r + 1): corners (c + 1, r) and (c, r + 1)
        lower = np.stack([v[:-1, :-1], v[:-1, 1:], v[1:, 1:]], -2)
        upper = np.stack([v[:-1, :-1], v[1:, :-1], v[1:, 1:]], -2)
        tris = np.concatenate([lower.reshape(-1, 3, 3), upper.reshape(-1, 3, 3)])
        return cls(np.asarray(mj_model.geom_pos[0], np.float64), quat_to_mat(mj_model.geom_quat[0]), heights,
                   float(size[0]), float(size[1]), tris)

    def to_field(self, p: np.ndarray) -> np.ndarray:
        return (np.asarray(p) - self.origin) @ self.rot

    def to_world(self, p: np.ndarray) -> np.ndarray:
        return self.origin + np.asarray(p) @ self.rot.T

    def height_under(self, p: np.ndarray) -> np.ndarray:
        """The surface's height under each point (S, 3): the triangle whose footprint holds it, by brute force."""
        a, b, c = (self.tris[None, :, i, :2] for i in range(3))
        e0, e1, w = b - a, c - a, p[:, None, :2] - a
        det = e0[..., 0] * e1[..., 1] - e0[..., 1] * e1[..., 0]
        s = (w[..., 0] * e1[..., 1] - w[..., 1] * e1[..., 0]) / det
        t = (e0[..., 0] * w[..., 1] - e0[..., 1] * w[..., 0]) / det
        inside = (s >= -1e-12) & (t >= -1e-12) & (s + t <= 1 + 1e-12)
        assert inside.any(1).all(), "a point beyond the field"
        z = self.tris[None, :, 0, 2] + s * (self.tris[None, :, 1, 2] - self.tris[None, :, 0, 2]) \
            + t * (self.tris[None, :, 2, 2] - self.tris[None, :, 0, 2])
        return z[np.arange(len(p)), inside.argmax(1)]

    def normals(self) -> np.ndarray:
        """Each triangle's upward unit normal (T, 3)."""
        n = np.cross(self.tris[:, 1] - self.tris[:, 0], self.tris[:, 2] - self.tris[:, 0])
        return n / np.linalg.norm(n, axis=-1, keepdims=True) * np.sign(n[:, 2:])

    def nearest_on_each(self, p: np.ndarray) -> np.ndarray:
        """The nearest point of every triangle to each point (S, 3): the projection onto the triangle's plane
        where it falls inside, else the nearest point of its edges; (S, T, 3)."""
        a, b, c = (self.tris[None, :, i] for i in range(3))
        pp = p[:, None]
        n = np.cross(b - a, c - a)
        n = n / np.linalg.norm(n, axis=-1, keepdims=True)
        proj = pp - np.sum((pp - a) * n, -1, keepdims=True) * n
        e0, e1, w = b - a, c - a, proj - a
        d00, d01, d11 = np.sum(e0 * e0, -1), np.sum(e0 * e1, -1), np.sum(e1 * e1, -1)
        d20, d21 = np.sum(w * e0, -1), np.sum(w * e1, -1)
        den = d00 * d11 - d01 * d01
        s, t = (d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den
        inside = (s >= 0) & (t >= 0) & (s + t <= 1)

        def on_segment(s0: np.ndarray, s1: np.ndarray) -> np.ndarray:
            u = np.clip(np.sum((pp - s0) * (s1 - s0), -1) / np.sum((s1 - s0) ** 2, -1), 0.0, 1.0)
            return s0 + u[..., None] * (s1 - s0)

        candidates = np.stack([proj, on_segment(a, b), on_segment(b, c), on_segment(c, a)], 2)  # (S, T, 4, 3)
        d = np.linalg.norm(pp[:, :, None] - candidates, axis=-1)
        d[..., 0] = np.where(inside, d[..., 0], np.inf)
        best = d.argmin(2)
        return np.take_along_axis(candidates, best[..., None, None], 2)[:, :, 0]

    def nearest(self, p: np.ndarray) -> np.ndarray:
        """The nearest surface point to each point (S, 3) over all triangles."""
        on_each = self.nearest_on_each(p)
        best = np.linalg.norm(p[:, None] - on_each, axis=-1).argmin(1)
        return on_each[np.arange(len(p)), best]

    def offsets(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(signed distance, unit normal from the surface towards the point, nearest point) of points (S, 3):
        the distance is negative and the normal turned round below the surface."""
        q = self.nearest(p)
        length = np.linalg.norm(p - q, axis=1)
        sign = np.where(p[:, 2] < self.height_under(p), -1.0, 1.0)
        return sign * length, sign[:, None] * (p - q) / length[:, None], q


def axis_samples(radius: float, half: float) -> np.ndarray:
    """A capsule's sample offsets along its axis, every half radius end to end (a sphere: its centre)."""
    if half <= 0.0:
        return np.zeros(1)
    count = min(math.ceil(2.0 * half / (0.5 * radius) - 1e-9) + 1, 64)  # the exact-arithmetic ceil
    return np.linspace(-half, half, count)


@dataclass
class Row:
    t: float  # the sample's place along the axis
    dist: float
    normal: np.ndarray  # world frame, from the field towards the geom
    pos: np.ndarray  # world frame
    extra: bool = False  # a row for another face the sample presses (it follows the sample's own row)


def pressed_faces(field: Field, p: np.ndarray, press: float, n_main: np.ndarray,
                  q_main: np.ndarray) -> tuple[list[tuple[np.ndarray, float]], bool]:
    """The faces other than its nearest point's that a sample at p (field frame) presses, by brute force over every
    triangle: p above the triangle's plane by less than ``press``, its projection in the triangle (within FACE_TOL),
    the normal more than FACE_SAME from the main contact's (n_main) and from each other's, and the main contact's
    surface point q_main above the plane (a concave fold between them). (normal, height of p above the plane) of
    each, and whether float32 could decide differently (a test within its noise of a threshold)."""
    nt = field.normals()
    a = field.tris[:, 0]
    height = np.einsum("tk,tk->t", p - a, nt)
    q = field.nearest_on_each(p[None])[0]
    tangential = np.linalg.norm(p - q - height[:, None] * nt, axis=1)
    fold = np.einsum("tk,tk->t", q_main - a, nt)
    same = nt @ n_main
    tests = np.stack([height > 0.0, height < press, tangential <= FACE_TOL, same < FACE_SAME, fold > FACE_TOL])
    near = np.stack([np.abs(height) < AMBIGUOUS, np.abs(height - press) < AMBIGUOUS,
                     np.abs(tangential - FACE_TOL) < 2e-6, np.abs(same - FACE_SAME) < 1e-6,
                     np.abs(fold - FACE_TOL) < 1e-5])
    passed = tests.all(0)
    # a test near its threshold matters where the triangle passes every other test
    ambiguous = bool(any((near[i] & np.delete(tests, i, 0).all(0)).any() for i in range(len(tests))))
    faces: list[tuple[np.ndarray, float]] = []
    for t in np.flatnonzero(passed):
        dots = [nt[t] @ n for n, _ in faces]
        ambiguous |= any(abs(d - FACE_SAME) < 1e-6 for d in dots)
        if all(d < FACE_SAME for d in dots):
            faces.append((nt[t], float(height[t])))
    # which faces the kernel keeps of more than it has rows for depends on its search order
    ambiguous |= len(faces) > MAX_FACE_ROWS - 1
    # a face as near as the main contact's: float32 could make either the main one
    ambiguous |= any(abs(h - np.linalg.norm(p - q_main)) < AMBIGUOUS for _, h in faces)
    return faces, ambiguous


def reference_rows(field: Field, radius: float, half: float, centre: np.ndarray, axis: np.ndarray,
                   within: float, margin: float = 0.0) -> tuple[list[Row], bool]:
    """A geom's contact rows (centre, axis in the field's frame), and whether a float32 computation could decide
    differently: a sample within AMBIGUOUS of the threshold, two deepest samples as deep, a depth comparison
    within float32 noise of its tie margin, or a face test near its threshold (pressed_faces). Each chosen
    sample's row is followed by a row for every other face it presses (closer than radius + margin) across a
    concave fold, where its axis point lies above the surface."""
    ts = axis_samples(radius, half)
    p = centre[None] + ts[:, None] * axis[None]
    sd, n, q = field.offsets(p)
    dist = sd - radius
    touching = np.flatnonzero(dist < within)
    ambiguous = bool(np.any(np.abs(dist - within) < AMBIGUOUS))
    if len(touching) == 0:
        return [], ambiguous
    deepest = int(np.argmin(dist))
    ambiguous |= bool(np.sum(dist < dist[deepest] + AMBIGUOUS) > 1)
    ambiguous |= bool(np.abs(sd[touching]).min() < 2e-3)  # a normal ill-defined at the surface
    first, last = int(touching[0]), int(touching[-1])
    # the span's two ends; the deepest replaces an end it lies within a radius of, or joins as a third row,
    # where it is deeper by more than the tie margin
    apart = math.ceil(radius / (ts[1] - ts[0]) - 1e-3) if len(ts) > 1 else len(ts)
    tie = 1e-3 * radius

    def deeper(j: int) -> bool:
        nonlocal ambiguous
        ambiguous |= abs(dist[deepest] - (dist[j] - tie)) < 1e-6
        return bool(dist[deepest] < dist[j] - tie)

    if last - first < apart:
        chosen = [deepest]
    elif deepest - first < apart:
        chosen = [deepest if deeper(first) else first, last]
    elif last - deepest < apart:
        chosen = [first, deepest if deeper(last) else last]
    else:
        chosen = [first, last] + ([deepest] if deeper(first) and deeper(last) else [])
    rows = []
    for j in chosen:
        pos = q[j] + 0.5 * dist[j] * n[j]
        rows.append(Row(float(ts[j]), float(dist[j]), field.rot @ n[j], field.to_world(pos)))
        if sd[j] <= 0.0:
            continue
        faces, unsure = pressed_faces(field, p[j], radius + margin, n[j], q[j])
        ambiguous |= unsure
        for normal, height in faces:
            face_dist = height - radius
            pos = p[j] - height * normal + 0.5 * face_dist * normal
            rows.append(Row(float(ts[j]), face_dist, field.rot @ normal, field.to_world(pos), extra=True))
    return rows, ambiguous


def place(field: Field, radius: float, half: float, xy: np.ndarray, axis: np.ndarray, target: float) -> np.ndarray:
    """The centre (field frame) over ``xy`` at which the geom's deepest sample is ``target`` from the surface
    (dist = signed distance - radius): bisection, a sample's signed distance rising with its height. Only the
    triangles within 25 cm are searched here, for speed: the geom's rows are then found over all of them."""
    ts = axis_samples(radius, half)
    near = np.linalg.norm(field.tris[:, :, :2].mean(1) - xy, axis=1) < 0.25
    local = Field(field.origin, field.rot, field.heights, field.hx, field.hy, field.tris[near])
    lo, hi = field.heights.min() - 0.1, field.heights.max() + 0.1 + half

    def deepest(z: float) -> float:
        centre = np.array([xy[0], xy[1], z])
        return local.offsets(centre[None] + ts[:, None] * axis[None])[0].min() - radius

    for _ in range(26):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if deepest(mid) < target else (lo, mid)
    return np.array([xy[0], xy[1], 0.5 * (lo + hi)])


def random_axis(rng: np.random.Generator) -> np.ndarray:
    a = rng.normal(size=3)
    return a / np.linalg.norm(a)


# ----------------------------------------------------------------------------------------------------------------
# the models and the kernel's contacts


@dataclass
class Scene:
    solver: newton.solvers.SolverMuJoCo
    field: Field
    worlds: int
    geoms: dict[str, int]  # "sphere", "capsule": MuJoCo geom id
    within: dict[str, float]  # margin + gap of the geom's pair with the field, as MuJoCo-Warp sums them


def build_scene(device: str, heights: np.ndarray, hx: float, hy: float, worlds: int,
                xform: wp.transform | None = None) -> Scene:
    """Worlds with one free sphere and one free capsule (collision group 0: left to the kernel) over one field."""
    robot = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(robot)
    robot.rigid_gap = 0.01
    kernel_only = newton.ModelBuilder.ShapeConfig(collision_group=0)
    body = robot.add_body(xform=wp.transform((0.0, 0.0, PARKED), wp.quat_identity()))
    robot.add_shape_sphere(body, radius=SPHERE_RADIUS, cfg=kernel_only)
    body = robot.add_body(xform=wp.transform((0.0, 0.0, PARKED), wp.quat_identity()))
    robot.add_shape_capsule(body, radius=CAPSULE_RADIUS, half_height=CAPSULE_HALF, cfg=kernel_only)
    world = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(world)
    world.rigid_gap = 0.01
    world.replicate(robot, worlds)
    nrow, ncol = heights.shape
    world.add_shape_heightfield(xform=xform, heightfield=newton.Heightfield(
        data=heights.astype(np.float32), nrow=nrow, ncol=ncol, hx=hx, hy=hy))
    model = world.finalize(device=device)
    apply_contact_cfg(model, EnvCfg().sim.contact)
    solver = newton.solvers.SolverMuJoCo(model, use_mujoco_contacts=True, njmax=64, nconmax=16)
    mj = solver.mj_model
    kinds = np.asarray(mj.geom_type)
    geoms = {"sphere": 1, "capsule": 2}
    assert list(kinds) == [MJ_HFIELD, MJ_SPHERE, MJ_CAPSULE] and mj.nq == 14
    # MuJoCo collides them with nothing: no contype, no conaffinity, no explicit pair
    assert not (np.asarray(mj.geom_contype)[1:].any() or np.asarray(mj.geom_conaffinity)[1:].any() or mj.npair)
    np.testing.assert_allclose(mj.geom_size[geoms["capsule"], :2], [CAPSULE_RADIUS, CAPSULE_HALF])
    solver.mjw_model.callback.contactfilter = direct_contacts_for(mj, device, crease_rows=True)
    field = Field.of(mj)
    # the field is the one given, laid out as the reference reads it (row r at y = -hy + r dy), less Newton's shift
    np.testing.assert_allclose(field.heights - field.heights.min(), heights - heights.min(), atol=1e-6)
    np.testing.assert_allclose([field.hx, field.hy], [hx, hy], rtol=1e-6)
    margin, gap = solver.mjw_model.geom_margin.numpy()[0], solver.mjw_model.geom_gap.numpy()[0]
    within = {k: float(margin[0] + margin[g] + gap[0] + gap[g]) for k, g in geoms.items()}
    assert all(abs(w - 0.02) < 1e-6 for w in within.values())  # rigid_gap 0.01 on either geom
    assert not margin.any()  # margin 0: a face presses a geom closer than its radius (reference_rows' default)
    return Scene(solver, field, worlds, geoms, within)


@dataclass
class Pose:
    """A geom's pose in the field's frame; the reference's rows for it."""

    centre: np.ndarray
    axis: np.ndarray
    rows: list[Row]


def qpos_of(scene: Scene, poses: list[dict[str, Pose | None]]) -> np.ndarray:
    """MuJoCo free-joint coordinates (x, y, z, qw, qx, qy, qz), sphere then capsule, of each world (None: parked)."""
    qpos = np.zeros((scene.worlds, 14))
    qpos[:, 2] = qpos[:, 9] = PARKED
    qpos[:, 3] = qpos[:, 10] = 1.0
    field_quat = np.asarray(scene.solver.mj_model.geom_quat[0], np.float64)
    for w, world in enumerate(poses):
        for k, start in (("sphere", 0), ("capsule", 7)):
            pose = world.get(k)
            if pose is not None:
                qpos[w, start:start + 3] = scene.field.to_world(pose.centre)
                qpos[w, start + 3:start + 7] = quat_mul(field_quat, quat_z_onto(pose.axis))
    return qpos


@dataclass
class Contact:
    world: int
    geom: int
    row: int  # geomcollisionid
    dist: float
    pos: np.ndarray
    frame: np.ndarray
    kind: int  # contact type bits
    includemargin: float


def kernel_contacts(scene: Scene, qpos: np.ndarray) -> list[Contact]:
    """MuJoCo-Warp's contacts after one forward pass at ``qpos`` (worlds x 14)."""
    d = scene.solver.mjw_data
    d.qpos.assign(qpos.astype(np.float32))
    mujoco_warp.forward(scene.solver.mjw_model, d)
    c, k = d.contact, int(d.nacon.numpy()[0])
    assert k <= d.naconmax
    geom, world, row = c.geom.numpy()[:k], c.worldid.numpy()[:k], c.geomcollisionid.numpy()[:k]
    dist, pos, frame = c.dist.numpy()[:k], c.pos.numpy()[:k], c.frame.numpy()[:k]
    kind, margin = c.type.numpy()[:k], c.includemargin.numpy()[:k]
    out = []
    for i in range(k):
        assert geom[i, 0] == 0, "the field is the pair's first geom (MuJoCo's order of types)"
        out.append(Contact(int(world[i]), int(geom[i, 1]), int(row[i]), float(dist[i]), pos[i], frame[i],
                           int(kind[i]), float(margin[i])))
    return out


def by_geom(contacts: list[Contact]) -> dict[tuple[int, int], list[Contact]]:
    """(world, geom) -> its contacts in row order; every row listed once."""
    out: dict[tuple[int, int], list[Contact]] = {}
    for c in contacts:
        out.setdefault((c.world, c.geom), []).append(c)
    for key, rows in out.items():
        rows.sort(key=lambda c: c.row)
        assert [c.row for c in rows] == list(range(len(rows))), key
    return out


def matched(ours: list[Contact], rows: list[Row]) -> list[Contact]:
    """The kernel's rows of one geom in the reference's order: a sample's own row comes first, the rows for the
    other faces it presses follow in the kernel's search order, so those are paired with the reference's by
    their normals."""
    out: list[Contact] = []
    start = 0
    while start < len(rows):
        end = start + 1
        while end < len(rows) and rows[end].extra:
            end += 1
        out.append(ours[start])
        extras = ours[start + 1:end]
        for r in rows[start + 1:end]:
            out.append(extras.pop(int(np.argmax([c.frame[0] @ r.normal for c in extras]))))
        start = end
    return out


def assert_matches(scene: Scene, poses: list[dict[str, Pose | None]], contacts: list[Contact]) -> None:
    """Every geom's contacts are the reference's rows (count, dist, normal, point) and nothing else is listed."""
    got = by_geom(contacts)
    expected = {(w, scene.geoms[k]): pose.rows for w, world in enumerate(poses) for k, pose in world.items()
                if pose is not None and pose.rows}
    assert set(got) == set(expected), (sorted(got), sorted(expected))
    for key, rows in expected.items():
        ours = got[key]
        assert len(ours) == len(rows), (key, [c.dist for c in ours], [r.dist for r in rows])
        for c, r in zip(matched(ours, rows), rows, strict=True):
            np.testing.assert_allclose(c.dist, r.dist, atol=DIST_ATOL, err_msg=str(key))
            np.testing.assert_allclose(c.frame[0], r.normal, atol=NORMAL_ATOL, err_msg=str(key))
            np.testing.assert_allclose(c.pos, r.pos, atol=DIST_ATOL, err_msg=str(key))
            np.testing.assert_allclose(c.frame @ c.frame.T, np.eye(3), atol=1e-5)  # orthonormal
            assert c.kind & CONTACT_CONSTRAINT  # in the solve
            assert c.includemargin == pytest.approx(0.0)  # margin 0: the contact pushes from dist 0


# ----------------------------------------------------------------------------------------------------------------
# a rough field, moved and turned


ROUGH_ROWS, ROUGH_COLS, ROUGH_HX, ROUGH_HY = 17, 21, 0.5, 0.36  # cells 5 cm (x) by 4.5 cm (y), rows != columns
ROUGH_XFORM = wp.transform((0.3, -0.2, 0.1), wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), math.radians(30.0)))
ROUGH_WORLDS = 40


@pytest.fixture(scope="module", params=DEVICES)
def rough(request) -> Scene:
    """A random rough field (heights uniform 0..8 cm, seeded) turned 30 deg about z and moved."""
    heights = np.random.default_rng(1).uniform(0.0, 0.08, (ROUGH_ROWS, ROUGH_COLS))
    return build_scene(request.param, heights, ROUGH_HX, ROUGH_HY, ROUGH_WORLDS, ROUGH_XFORM)


def random_poses(scene: Scene, rng: np.random.Generator, targets: dict[str, tuple[float, float]],
                 count: int, spots: np.ndarray | None = None) -> list[dict[str, Pose]]:
    """Random poses of the sphere and the capsule (any orientation) over the field's inner part (or within 1.5 cm
    of one of ``spots``, (K, 2) in the field's frame), their deepest sample a uniform ``targets[kind]`` from the
    surface; poses the reference finds ambiguous are drawn again."""
    dims = {"sphere": (SPHERE_RADIUS, 0.0), "capsule": (CAPSULE_RADIUS, CAPSULE_HALF)}
    inner = np.array([scene.field.hx, scene.field.hy]) - 0.15
    poses = []
    for _ in range(count):
        world = {}
        for k, (radius, half) in dims.items():
            while True:
                axis = random_axis(rng) if half else np.array([0.0, 0.0, 1.0])
                xy = rng.uniform(-inner, inner) if spots is None else spots[rng.integers(len(spots))] + \
                    rng.uniform(-0.015, 0.015, 2)
                centre = place(scene.field, radius, half, xy, axis, rng.uniform(*targets[k]))
                rows, ambiguous = reference_rows(scene.field, radius, half, centre, axis, scene.within[k])
                if not ambiguous:
                    break
            world[k] = Pose(centre, axis, rows)
        poses.append(world)
    return poses


def test_random_poses_match_the_float64_reference(rough: Scene):
    """Spheres and capsules 0-10 mm into or above a random rough field, and some with their centre or axis below
    the surface (the distance's sign turned): each geom's contact rows are the brute-force reference's."""
    rng = np.random.default_rng(2)
    shallow = {"sphere": (-0.01, 0.01), "capsule": (-0.01, 0.01)}
    deep = {"sphere": (-SPHERE_RADIUS - 0.015, -SPHERE_RADIUS - 0.003),
            "capsule": (-CAPSULE_RADIUS - 0.015, -CAPSULE_RADIUS - 0.003)}
    poses = random_poses(rough, rng, shallow, 30) + random_poses(rough, rng, deep, 10)
    contacts = kernel_contacts(rough, qpos_of(rough, poses))
    assert_matches(rough, poses, contacts)
    # the poses cover both kinds of capsule contact and both signs
    capsules = [world["capsule"].rows for world in poses]
    assert sum(len(rows) == 2 for rows in capsules) >= 5 and sum(len(rows) == 1 for rows in capsules) >= 5
    assert min(c.dist for c in contacts) < -SPHERE_RADIUS and max(c.dist for c in contacts) > 0.0


def pits(field: Field) -> np.ndarray:
    """The inner vertices lower than their eight neighbours, (x, y) in the field's frame: where faces meet in a
    concave corner."""
    h = field.heights
    nrow, ncol = h.shape
    r, c = np.meshgrid(np.arange(2, nrow - 2), np.arange(2, ncol - 2), indexing="ij")
    lowest = np.ones(r.shape, bool)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr or dc:
                lowest &= h[r, c] < h[r + dr, c + dc]
    x = -field.hx + c[lowest] * 2.0 * field.hx / (ncol - 1)
    y = -field.hy + r[lowest] * 2.0 * field.hy / (nrow - 1)
    return np.stack([x, y], 1)


def test_geoms_pressed_into_pits_get_a_row_per_face_as_the_reference(rough: Scene):
    """Spheres and capsules pressed 1-8 mm into the random field's pits (vertices lower than their neighbours,
    where faces meet in concave folds): a sample's own row and a row for every other face it presses, each that
    face's normal and depth, as the reference finds them."""
    rng = np.random.default_rng(7)
    spots = pits(rough.field)
    assert len(spots) >= 10
    poses = random_poses(rough, rng, {"sphere": (-0.008, -0.001), "capsule": (-0.008, -0.001)}, 30, spots)
    contacts = kernel_contacts(rough, qpos_of(rough, poses))
    assert_matches(rough, poses, contacts)
    extras = {k: [sum(r.extra for r in world[k].rows) for world in poses] for k in rough.geoms}
    assert sum(e > 0 for e in extras["sphere"]) >= 10 and max(extras["sphere"]) >= 2, extras
    assert sum(e > 0 for e in extras["capsule"]) >= 3, extras
    assert all(c.dist < 0.0 for c in contacts if c.row > 0 and c.geom == rough.geoms["sphere"])  # faces pressed


def test_each_contact_names_its_own_world(rough: Scene):
    """Geoms touching in only some worlds: the contacts carry those worlds' ids and the geoms' own poses."""
    rng = np.random.default_rng(3)
    poses: list[dict[str, Pose | None]] = [{} for _ in range(rough.worlds)]
    touched = [3, 17, 38]
    for w, pose in zip(touched, random_poses(rough, rng, {"sphere": (-0.008, -0.002), "capsule": (-0.008, -0.002)},
                                             len(touched)), strict=True):
        poses[w] = pose if w != 17 else {"capsule": pose["capsule"]}
    contacts = kernel_contacts(rough, qpos_of(rough, poses))
    assert {(c.world, c.geom) for c in contacts} == {(3, 1), (3, 2), (17, 2), (38, 1), (38, 2)}
    assert_matches(rough, poses, contacts)


def test_geoms_far_above_the_field_get_no_contact(rough: Scene):
    """5 cm above the highest vertex anywhere under it (the kernel's early exit) a geom has no contact; the
    same geoms lowered into the field in other worlds do, so the worlds are not simply empty."""
    rng = np.random.default_rng(4)
    poses = random_poses(rough, rng, {"sphere": (-0.005, 0.0), "capsule": (-0.005, 0.0)}, 4)
    top = rough.field.heights.max()
    for world in poses[2:]:
        for k, radius, half in (("sphere", SPHERE_RADIUS, 0.0), ("capsule", CAPSULE_RADIUS, CAPSULE_HALF)):
            pose = world[k]
            pose.centre = np.array([*pose.centre[:2], top + 0.05 + radius + abs(pose.axis[2]) * half])
            pose.rows, _ = reference_rows(rough.field, radius, half, pose.centre, pose.axis, rough.within[k])
            assert pose.rows == []
    contacts = kernel_contacts(rough, qpos_of(rough, poses))
    assert {c.world for c in contacts} == {0, 1}
    assert_matches(rough, poses, contacts)


def test_a_geom_within_margin_plus_gap_is_listed_and_one_beyond_it_is_not(rough: Scene):
    """MuJoCo-Warp lists a pair's contact while the geoms are closer than margin + gap (2 cm here): a geom 12 to
    19 mm above the surface gets its contact rows (dist > 0, no force), one 21 to 30 mm above none."""
    rng = np.random.default_rng(5)
    within = rough.within["sphere"]
    near = random_poses(rough, rng, {k: (within - 0.008, within - 0.001) for k in rough.geoms}, 6)
    far = random_poses(rough, rng, {k: (within + 0.001, within + 0.01) for k in rough.geoms}, 6)
    assert all(pose.rows for world in near for pose in world.values())
    assert not any(pose.rows for world in far for pose in world.values())
    contacts = kernel_contacts(rough, qpos_of(rough, near + far))
    assert {c.world for c in contacts} == set(range(len(near)))
    assert all(0.0 < c.dist < within for c in contacts)
    assert_matches(rough, near + far, contacts)


# ----------------------------------------------------------------------------------------------------------------
# a planar 37.5 deg face


FACE_NORMAL = np.array([-math.sin(math.radians(FACE_DEG)), 0.0, math.cos(math.radians(FACE_DEG))])  # out of it
FACE_UPHILL = np.array([math.cos(math.radians(FACE_DEG)), 0.0, math.sin(math.radians(FACE_DEG))])
FACE_WORLDS = 16


@pytest.fixture(scope="module", params=DEVICES)
def face(request) -> Scene:
    """A field (1 m square, 5 cm cells) that is one plane rising 37.5 deg along +x."""
    n = 21
    heights = np.tile(0.5 + math.tan(math.radians(FACE_DEG)) * np.linspace(-0.5, 0.5, n), (n, 1))
    scene = build_scene(request.param, heights, 0.5, 0.5, FACE_WORLDS)
    f = scene.field
    assert np.allclose(f.rot, np.eye(3)) and np.allclose(f.origin[:2], 0.0)
    return scene


def face_point(scene: Scene, x: float, y: float) -> np.ndarray:
    """The point of the face over (x, y), world frame (the field's zero is wherever Newton put it)."""
    f = scene.field
    return f.to_world([x, y, f.heights[:, f.heights.shape[1] // 2].mean() + math.tan(math.radians(FACE_DEG)) * x])


def lying_on_the_face(face: Scene, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """qpos of each world's sphere and capsule lying in the face 2-10 mm deep (the capsule in any heading within
    it); the depths (worlds x 2: sphere, capsule) and the capsules' axes (world frame)."""
    rng = np.random.default_rng(seed)
    qpos = qpos_of(face, [{}] * face.worlds)
    depths = rng.uniform(0.002, 0.01, (face.worlds, 2))
    axes = np.zeros((face.worlds, 3))
    for w in range(face.worlds):
        heading = rng.uniform(0.0, 2.0 * math.pi)
        axes[w] = math.cos(heading) * FACE_UPHILL + math.sin(heading) * np.array([0.0, 1.0, 0.0])
        centre = face_point(face, *rng.uniform(-0.25, 0.25, 2)) + (CAPSULE_RADIUS - depths[w, 1]) * FACE_NORMAL
        qpos[w, 7:10], qpos[w, 10:14] = centre, quat_z_onto(axes[w])
        qpos[w, 0:3] = face_point(face, *rng.uniform(-0.25, 0.25, 2)) + (SPHERE_RADIUS - depths[w, 0]) * FACE_NORMAL
    return qpos, depths, axes


def sample_index(contact: Contact, centre: np.ndarray, axis: np.ndarray) -> float:
    """Which of the capsule's samples (0 .. 12 from -half to +half) a contact row was measured at."""
    sample = contact.pos + (CAPSULE_RADIUS + 0.5 * contact.dist) * contact.frame[0]  # back up to the axis
    t = (sample - centre) @ axis
    np.testing.assert_allclose(np.linalg.norm(sample - centre - t * axis), 0.0, atol=DIST_ATOL)  # on the axis
    return (t + CAPSULE_HALF) / (2.0 * CAPSULE_HALF / (len(axis_samples(CAPSULE_RADIUS, CAPSULE_HALF)) - 1))


def test_a_capsule_lying_on_a_planar_face_gets_two_rows_with_the_faces_normal_and_depth(face: Scene):
    """A capsule lying in a 37.5 deg face, 2-10 mm deep, in any heading within it: two contacts, at samples of
    its axis at least a radius apart, one of them an end, each with the face's normal and the true depth (a
    planar face is exact), midway between the capsule and the face. A sphere in the same face: one contact,
    the same normal and depth."""
    qpos, depths, axes = lying_on_the_face(face, 6)
    got = by_geom(kernel_contacts(face, qpos))
    assert set(got) == {(w, g) for w in range(face.worlds) for g in face.geoms.values()}
    for w in range(face.worlds):
        sphere, capsule = got[w, face.geoms["sphere"]], got[w, face.geoms["capsule"]]
        assert len(sphere) == 1
        np.testing.assert_allclose(sphere[0].dist, -depths[w, 0], atol=DIST_ATOL)
        np.testing.assert_allclose(sphere[0].frame[0], FACE_NORMAL, atol=NORMAL_ATOL)
        np.testing.assert_allclose(sphere[0].pos, qpos[w, :3] - (SPHERE_RADIUS - 0.5 * depths[w, 0]) * FACE_NORMAL,
                                   atol=DIST_ATOL)
        assert len(capsule) == 2, (w, [c.dist for c in capsule])
        for c in capsule:
            np.testing.assert_allclose(c.dist, -depths[w, 1], atol=DIST_ATOL)
            np.testing.assert_allclose(c.frame[0], FACE_NORMAL, atol=NORMAL_ATOL)
        at = [sample_index(c, qpos[w, 7:10], axes[w]) for c in capsule]
        np.testing.assert_allclose(at, np.round(at), atol=1e-3)  # at samples
        assert abs(at[1] - at[0]) >= 2 - 1e-3 and max(abs(np.round(at) - 6)) == 6, (w, at)  # r apart, one an end


def test_a_capsule_lying_on_a_planar_face_stands_on_both_ends(face: Scene):
    """A capsule lying in a planar face stands on both its end samples, as on a plane, whichever of its equally
    deep samples float32 rounding makes the deepest: contacts anywhere else leave part of it unsupported."""
    qpos, _, axes = lying_on_the_face(face, 6)
    got = by_geom(kernel_contacts(face, qpos))
    at = {w: sorted(round(sample_index(c, qpos[w, 7:10], axes[w])) for c in got[w, face.geoms["capsule"]])
          for w in range(face.worlds)}
    assert all(rows == [0, 12] for rows in at.values()), at


def test_a_capsule_gets_the_same_rows_whichever_way_its_axis_points(face: Scene):
    """The same capsule, its local z axis pointing either way along it, is the same geometry and should get the
    same contacts. Tilted out of the face so that its lowest three samples touch (the lowest 2 mm deep, the
    third 16 mm above, the fourth 25 mm: beyond margin + gap), its touching span is two sample spacings, exactly
    one radius: two rows either way (samples are counted in whole spacings, not float32 offsets)."""
    sin_tilt = 0.009 / (2.0 * CAPSULE_HALF / 12)  # 9 mm higher per sample
    tilt = math.asin(sin_tilt)
    up = math.cos(tilt) * FACE_UPHILL + math.sin(tilt) * FACE_NORMAL  # from the low end to the high end
    centre = face_point(face, 0.05, 0.02) + (CAPSULE_RADIUS - 0.002 + CAPSULE_HALF * sin_tilt) * FACE_NORMAL
    qpos = qpos_of(face, [{}] * face.worlds)
    for w, axis in ((0, up), (1, -up)):
        qpos[w, 7:10], qpos[w, 10:14] = centre, quat_z_onto(axis)
    got = by_geom(kernel_contacts(face, qpos))
    rows = {w: sorted(round(c.dist, 4) for c in got[w, face.geoms["capsule"]]) for w in (0, 1)}
    assert rows[0] == rows[1] == [-0.002, 0.016], rows


def test_a_capsule_across_a_ridge_gets_its_deepest_sample_as_a_third_row():
    """A capsule lying across a gentle (5 deg) ridge, its middle 2 mm into the crest and its ends 4.6 mm above
    the flanks (listed, within margin + gap): rows at both ends of the touching span and the crest sample
    between them, whose normal is straight up; the reference agrees row for row."""
    n, half_width = 21, 0.5
    xs = np.linspace(-half_width, half_width, n)
    heights = np.tile(0.1 - np.abs(xs) * math.tan(math.radians(5.0)), (n, 1))  # crest along y at x = 0
    scene = build_scene("cpu", heights, half_width, half_width, 4)
    poses: list[dict[str, Pose | None]] = []
    for y in (-0.1, 0.0, 0.07, 0.12):
        axis = np.array([1.0, 0.0, 0.0])
        centre = place(scene.field, CAPSULE_RADIUS, CAPSULE_HALF, np.array([0.0, y]), axis, -0.002)
        rows, ambiguous = reference_rows(scene.field, CAPSULE_RADIUS, CAPSULE_HALF, centre, axis,
                                         scene.within["capsule"])
        assert not ambiguous and len(rows) == 3, [r.dist for r in rows]
        poses.append({"capsule": Pose(centre, axis, rows)})
    contacts = kernel_contacts(scene, qpos_of(scene, poses))
    assert_matches(scene, poses, contacts)
    for w in range(len(poses)):
        crest = [c for c in contacts if c.world == w and c.row == 2]
        assert len(crest) == 1 and crest[0].dist == pytest.approx(-0.002, abs=DIST_ATOL)
        np.testing.assert_allclose(crest[0].frame[0] @ scene.field.rot[:, 2], 1.0, atol=NORMAL_ATOL)


# ----------------------------------------------------------------------------------------------------------------
# a concave crease and a corner of four faces


CREASE_DEG = 30.0  # each face of the V rises 30 deg from its crease
CREASE_X, PIT_X = -0.5, 0.5  # the V's crease (along y) and the pit (at y = 0) lie on grid lines of 10 cm cells


@pytest.fixture(scope="module")
def creases() -> Scene:
    """A 2 m field of 10 cm cells: a V crease along y at x = -0.5 and, at (0.5, 0), a pit where four planar faces
    meet in creases along the grid lines (z = b (|x| + |y|), each face 30 deg steep)."""
    xs = np.linspace(-1.0, 1.0, 21)
    x, y = np.meshgrid(xs, xs)  # heights[r, c]: x along the columns
    a = math.tan(math.radians(CREASE_DEG))
    heights = np.minimum(a * np.abs(x - CREASE_X), a / math.sqrt(2.0) * (np.abs(x - PIT_X) + np.abs(y)))
    return build_scene("cpu", heights, 1.0, 1.0, 3)


def test_a_geom_in_a_crease_or_a_corner_gets_a_row_on_every_face_it_presses(creases: Scene):
    """Where the nearest face alone would push a geom into the next face, it gets a row on each face it presses,
    each with that face's normal and its own depth, as MuJoCo C gets one per prism (tests/envs/test_contacts.py
    checks that they hold it still). A sphere 3 mm off a 30 deg V crease, 4 mm into the nearer face: 4 and 1 mm
    into the two faces. A capsule lying along the crease 2 mm off it: both end samples on both faces. A sphere
    1 and 2 mm off a pit's corner, 5 mm into its nearest face: four rows, one per face. The reference agrees."""
    field = creases.field
    assert np.allclose(field.rot, np.eye(3))
    zero = field.heights[10, 5]  # the crease's height (the field's zero is wherever Newton put it)
    sin, cos = math.sin(math.radians(CREASE_DEG)), math.cos(math.radians(CREASE_DEG))
    faces_v = np.array([[-sin, 0.0, cos], [sin, 0.0, cos]])  # the V's faces: x above the crease, then below
    b = math.tan(math.radians(CREASE_DEG)) / math.sqrt(2.0)
    signs = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]])  # the pit's faces: z = b (sx x + sy y)
    faces_pit = np.concatenate([-b * signs, np.ones((4, 1))], 1) / math.sqrt(1.0 + 2.0 * b * b)

    def over(x: float, y: float, normal: np.ndarray, gap: float, offset: np.ndarray) -> np.ndarray:
        """The point offset from the crease (or corner) at (x, y) whose distance from the face ``normal`` is gap."""
        height = (gap - normal[:2] @ offset) / normal[2]  # n . (offset, height) = gap
        return np.array([x + offset[0], y + offset[1], zero + height])

    v_centre = over(CREASE_X, 0.23, faces_v[0], SPHERE_RADIUS - 0.004, np.array([0.003, 0.0]))
    capsule_centre = over(CREASE_X, -0.3, faces_v[0], CAPSULE_RADIUS - 0.004, np.array([0.002, 0.0]))
    pit_centre = over(PIT_X, 0.0, faces_pit[0], SPHERE_RADIUS - 0.005, np.array([0.001, 0.002]))
    along = np.array([0.0, 1.0, 0.0])
    poses: list[dict[str, Pose | None]] = [{"sphere": Pose(v_centre, along, []),
                                            "capsule": Pose(capsule_centre, along, [])},
                                           {"sphere": Pose(pit_centre, along, [])}, {}]
    for world in poses:
        for k, pose in world.items():
            radius, half = (SPHERE_RADIUS, 0.0) if k == "sphere" else (CAPSULE_RADIUS, CAPSULE_HALF)
            axis = pose.axis if half else np.array([0.0, 0.0, 1.0])
            pose.rows, ambiguous = reference_rows(field, radius, half, pose.centre, axis, creases.within[k])
            # a capsule lying level has every sample as deep, which the reference calls ambiguous (which is the
            # deepest): its rows are both ends whichever it is
            assert not ambiguous or k == "capsule"
    contacts = kernel_contacts(creases, qpos_of(creases, poses))
    assert_matches(creases, poses, contacts)
    got = by_geom(contacts)
    # each row: a face's normal and the depth of the geom's axis point below that face's plane
    for key, origin, radius, faces in (((0, 1), [CREASE_X, 0.0, zero], SPHERE_RADIUS, faces_v),
                                       ((0, 2), [CREASE_X, 0.0, zero], CAPSULE_RADIUS, faces_v),
                                       ((1, 1), [PIT_X, 0.0, zero], SPHERE_RADIUS, faces_pit)):
        rows = got[key]
        normals = np.array([c.frame[0] for c in rows])
        face = np.argmax(normals @ faces.T, axis=1)  # the face of each row
        np.testing.assert_allclose(normals, faces[face], atol=NORMAL_ATOL)
        # back up the normal to the axis point (the field's frame is the world's turned by nothing)
        axis_point = field.to_field(np.array([c.pos + (radius + 0.5 * c.dist) * c.frame[0] for c in rows]))
        np.testing.assert_allclose([c.dist for c in rows], np.einsum("ik,ik->i", axis_point - origin, faces[face])
                                   - radius, atol=DIST_ATOL)
        assert all(c.dist < 0.0 for c in rows)
        assert sorted(face) == ([0, 1] if key == (0, 1) else [0, 0, 1, 1] if key == (0, 2) else [0, 1, 2, 3])
    np.testing.assert_allclose(sorted(c.dist for c in got[0, 1]), [-0.004, -0.001], atol=DIST_ATOL)
    np.testing.assert_allclose(min(c.dist for c in got[1, 1]), -0.005, atol=DIST_ATOL)
    ends = sorted({round(float((field.to_field(c.pos) - capsule_centre) @ along), 3) for c in got[0, 2]})
    assert ends == [-CAPSULE_HALF, CAPSULE_HALF]  # both rows of each face at the capsule's end samples
    # without crease rows (the default physics, sim.contact.crease_rows) each sample keeps its nearest face's row
    callback = creases.solver.mjw_model.callback.contactfilter
    callback.crease_rows = 0
    try:
        nearest = by_geom(kernel_contacts(creases, qpos_of(creases, poses)))
    finally:
        callback.crease_rows = 1
    assert {key: len(rows) for key, rows in nearest.items()} == {(0, 1): 1, (0, 2): 2, (1, 1): 1}
    np.testing.assert_allclose(nearest[0, 1][0].dist, -0.004, atol=DIST_ATOL)  # the nearer face's
