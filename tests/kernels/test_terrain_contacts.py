"""The surface heightfield contacts (hexwarp.kernels.terrain_contacts) against a float64 NumPy reference: random
fields, spheres and capsules in random poses (boxes and the rest left as they are), a field that is itself
moved and turned, several worlds."""

from types import SimpleNamespace

import numpy as np
import warp as wp

from hexwarp.kernels.terrain_contacts import (CONTACT_CONSTRAINT, MAX_SEARCH_CELLS, MJ_CAPSULE, MJ_HFIELD, MJ_PLANE,
                                              MJ_SPHERE, surface_hfield_contacts)

MJ_ELLIPSOID, MJ_BOX = 4, 6
NROW, NCOL, SIZE = 9, 12, np.array([0.6, 0.4, 0.3, 1.0])  # a 1.2 m x 0.8 m field, up to 0.3 m high
GEOM_TYPES = np.array([MJ_HFIELD, MJ_SPHERE, MJ_CAPSULE, MJ_BOX, MJ_PLANE, MJ_ELLIPSOID])
GEOM_SIZES = np.array([SIZE[:3], [0.02, 0, 0], [0.025, 0.075, 0], [0.1, 0.06, 0.03], [1, 1, 1], [0.05, 0.04, 0.03]])
WORLDS, CONTACTS = 3, 64


def rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.diag(r)) * np.linalg.det(q * np.sign(np.diag(r)))  # a proper rotation


def reference_surface(field: np.ndarray, x: float, y: float) -> tuple[np.ndarray, float]:
    """Unit normal and height of the surface at (x, y): cell (c, r) split from (c, r) to (c + 1, r + 1)."""
    dx, dy = 2 * SIZE[0] / (NCOL - 1), 2 * SIZE[1] / (NROW - 1)
    fx, fy = (x + SIZE[0]) / dx, (y + SIZE[1]) / dy
    c, r = int(np.clip(np.floor(fx), 0, NCOL - 2)), int(np.clip(np.floor(fy), 0, NROW - 2))
    u, v = np.clip(fx - c, 0, 1), np.clip(fy - r, 0, 1)
    z = field * SIZE[2]
    if u >= v:
        corners = [(c, r), (c + 1, r), (c + 1, r + 1)]
    else:
        corners = [(c, r), (c, r + 1), (c + 1, r + 1)]
    p = np.array([[cc * dx - SIZE[0], rr * dy - SIZE[1], z[rr, cc]] for cc, rr in corners])
    n = np.cross(p[1] - p[0], p[2] - p[0])
    n = n / np.linalg.norm(n) * np.sign(n[2])
    height = p[0, 2] - (n[0] * (x - p[0, 0]) + n[1] * (y - p[0, 1])) / n[2]
    return n, height


def reference_closest_on_triangle(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """The nearest point of a triangle: its plane's projection if inside, else the nearest of its edges."""
    a, b, c = tri
    n = np.cross(b - a, c - a)
    n = n / np.linalg.norm(n)
    q = p - ((p - a) @ n) * n
    coords = np.linalg.lstsq(np.stack([b - a, c - a], 1), q - a, rcond=None)[0]
    if coords.min() >= 0 and coords.sum() <= 1:
        return q
    on_edges = []
    for s, e in ((a, b), (b, c), (c, a)):
        t = np.clip((p - s) @ (e - s) / ((e - s) @ (e - s)), 0, 1)
        on_edges.append(s + t * (e - s))
    return min(on_edges, key=lambda x: np.linalg.norm(p - x))


def reference_nearest(field: np.ndarray, p: np.ndarray, reach: float) -> np.ndarray:
    """The nearest surface point over every triangle of the cells within reach (MAX_SEARCH_CELLS at most)."""
    dx, dy = 2 * SIZE[0] / (NCOL - 1), 2 * SIZE[1] / (NROW - 1)
    c0 = int(np.clip(np.floor((p[0] + SIZE[0]) / dx), 0, NCOL - 2))
    r0 = int(np.clip(np.floor((p[1] + SIZE[1]) / dy), 0, NROW - 2))
    kc, kr = min(int(reach / dx) + 1, MAX_SEARCH_CELLS), min(int(reach / dy) + 1, MAX_SEARCH_CELLS)
    z = field * SIZE[2]

    def vertex(c: int, r: int) -> np.ndarray:
        return np.array([c * dx - SIZE[0], r * dy - SIZE[1], z[r, c]])

    best = None
    for r in range(max(r0 - kr, 0), min(r0 + kr, NROW - 2) + 1):
        for c in range(max(c0 - kc, 0), min(c0 + kc, NCOL - 2) + 1):
            for corner in ((c + 1, r), (c, r + 1)):
                q = reference_closest_on_triangle(p, np.stack([vertex(c, r), vertex(*corner), vertex(c + 1, r + 1)]))
                if best is None or np.linalg.norm(p - q) < np.linalg.norm(p - best):
                    best = q
    return best


def reference_contact(field, origin, rot, kind, centre, axes, half, point):
    """(dist, pos, normal) of one contact, all in the world frame, or None for a geom left as MuJoCo gave it."""
    to_field = rot.T
    p, c, a = to_field @ (point - origin), to_field @ (centre - origin), to_field @ axes
    if kind == MJ_SPHERE:
        axis_point = c
    elif kind == MJ_CAPSULE:
        axis_point = c + np.clip((p - c) @ a[:, 2], -half[1], half[1]) * a[:, 2]
    else:
        return None  # a box (or anything else) keeps MuJoCo's prism contact
    radius = half[0]
    below = axis_point[2] < reference_surface(field, *axis_point[:2])[1]
    q = reference_nearest(field, axis_point, 2 * radius)
    sign = -1.0 if below else 1.0
    n = sign * (axis_point - q) / np.linalg.norm(axis_point - q)
    dist = sign * np.linalg.norm(axis_point - q) - radius
    return dist, origin + rot @ (q + 0.5 * dist * n), rot @ n


def random_scene(rng: np.random.Generator) -> dict:
    field = rng.uniform(0, 1, (NROW, NCOL))
    origin = np.array([0.3, -0.2, 0.1])
    geoms = len(GEOM_TYPES)
    xpos = np.zeros((WORLDS, geoms, 3))
    xmat = np.zeros((WORLDS, geoms, 3, 3))
    for w in range(WORLDS):
        # world 0: the field as terrain (level, at the origin); the others moved and turned
        rot = np.eye(3) if w == 0 else rotation(rng)
        xpos[w, 0], xmat[w, 0] = (np.zeros(3) if w == 0 else origin), rot
        for g in range(1, geoms):
            local = np.array([rng.uniform(-0.55, 0.55), rng.uniform(-0.35, 0.35), rng.uniform(0.0, 0.35)])
            xpos[w, g] = xpos[w, 0] + xmat[w, 0] @ local
            xmat[w, g] = rotation(rng)
    pair = np.zeros((CONTACTS, 2), np.int64)
    other = rng.integers(1, geoms, CONTACTS)
    swap = rng.uniform(size=CONTACTS) < 0.3  # the field second in some pairs: the normal must turn round
    pair[:, 0] = np.where(swap, other, 0)
    pair[:, 1] = np.where(swap, 0, other)
    pair[:4] = [[1, 2], [2, 3], [4, 1], [1, 4]]  # pairs without a heightfield stay as they are
    world = rng.integers(0, WORLDS, CONTACTS)
    pos = xpos[world, other] + rng.normal(scale=0.05, size=(CONTACTS, 3))
    frame = np.stack([rotation(rng) for _ in range(CONTACTS)])
    return {"field": field, "xpos": xpos, "xmat": xmat, "pair": pair, "world": world, "pos": pos, "frame": frame,
            "dist": rng.uniform(-0.02, 0.01, CONTACTS), "collision_id": rng.integers(0, 4, CONTACTS),
            "type": rng.integers(0, 4, CONTACTS)}


def warp_contacts(s: dict, device, active: int) -> SimpleNamespace:
    f32, i32 = np.float32, np.int32
    model = SimpleNamespace(
        geom_type=wp.array(GEOM_TYPES.astype(i32), dtype=int, device=device),
        geom_dataid=wp.array(np.where(GEOM_TYPES == MJ_HFIELD, 0, -1)[None].astype(i32), dtype=int, device=device),
        geom_size=wp.array(GEOM_SIZES[None].astype(f32), dtype=wp.vec3, device=device),
        hfield_size=wp.array(SIZE[None].astype(f32), dtype=wp.vec4, device=device),
        hfield_nrow=wp.array([NROW], dtype=int, device=device), hfield_ncol=wp.array([NCOL], dtype=int, device=device),
        hfield_adr=wp.array([0], dtype=int, device=device),
        hfield_data=wp.array(s["field"].ravel().astype(f32), dtype=float, device=device))
    contact = SimpleNamespace(
        geom=wp.array(s["pair"].astype(i32), dtype=wp.vec2i, device=device),
        worldid=wp.array(s["world"].astype(i32), dtype=int, device=device),
        geomcollisionid=wp.array(s["collision_id"].astype(i32), dtype=int, device=device),
        dist=wp.array(s["dist"].astype(f32), dtype=float, device=device),
        pos=wp.array(s["pos"].astype(f32), dtype=wp.vec3, device=device),
        frame=wp.array(s["frame"].astype(f32), dtype=wp.mat33, device=device),
        type=wp.array(s["type"].astype(i32), dtype=int, device=device))
    data = SimpleNamespace(nacon=wp.array([active], dtype=int, device=device), contact=contact,
                           geom_xpos=wp.array(s["xpos"].astype(f32), dtype=wp.vec3, device=device),
                           geom_xmat=wp.array(s["xmat"].astype(f32), dtype=wp.mat33, device=device))
    surface_hfield_contacts(model, data)
    return contact


def test_contacts_match_the_float64_reference(device):
    rng = np.random.default_rng(11)
    s = random_scene(rng)
    active = CONTACTS - 5  # the buffer's tail beyond nacon is not touched
    out = warp_contacts(s, device, active)
    dist, pos, frame, kind = out.dist.numpy(), out.pos.numpy(), out.frame.numpy(), out.type.numpy()
    rewritten = 0
    for i in range(CONTACTS):
        a, b = s["pair"][i]
        field_first = GEOM_TYPES[a] == MJ_HFIELD
        other = b if field_first else a
        expect = None
        if i < active and (field_first or GEOM_TYPES[b] == MJ_HFIELD):
            w = s["world"][i]
            expect = reference_contact(s["field"], s["xpos"][w, 0], s["xmat"][w, 0], GEOM_TYPES[other],
                                       s["xpos"][w, other], s["xmat"][w, other], GEOM_SIZES[other], s["pos"][i])
        if expect is None:
            np.testing.assert_array_equal(dist[i], s["dist"][i].astype(np.float32))
            np.testing.assert_array_equal(frame[i], s["frame"][i].astype(np.float32))
            assert kind[i] == s["type"][i]
            continue
        rewritten += 1
        d, p, n = expect
        n = n if field_first else -n
        np.testing.assert_allclose(dist[i], d, atol=2e-5)
        np.testing.assert_allclose(pos[i], p, atol=2e-5)
        np.testing.assert_allclose(frame[i][0], n, atol=2e-5)
        np.testing.assert_allclose(frame[i] @ frame[i].T, np.eye(3), atol=2e-5)  # orthonormal
        np.testing.assert_allclose(np.linalg.det(frame[i]), 1.0, atol=2e-5)  # right-handed
        spare = GEOM_TYPES[other] == MJ_SPHERE and s["collision_id"][i] != 0
        assert kind[i] == (s["type"][i] & ~CONTACT_CONSTRAINT if spare else s["type"][i]), i
    assert rewritten > 20


def test_a_flat_field_gives_the_plane_contact(device):
    """A level field at height h: a sphere's or capsule's contact is the plane's, normal up, depth from h."""
    rng = np.random.default_rng(12)
    s = random_scene(rng)
    s["field"][:] = 0.5
    s["xpos"][:, 0], s["xmat"][:, 0] = 0.0, np.eye(3)
    s["xpos"][:, 1:, :2] = np.clip(s["xpos"][:, 1:, :2], -SIZE[:2] + 0.1, SIZE[:2] - 0.1)  # over the field
    s["pair"][:, 0], s["pair"][:, 1] = 0, rng.integers(1, 3, CONTACTS)  # sphere, capsule
    out = warp_contacts(s, device, CONTACTS)
    h = 0.5 * SIZE[2]
    for i in range(CONTACTS):
        g, w = s["pair"][i, 1], s["world"][i]
        centre, axes, half = s["xpos"][w, g], s["xmat"][w, g], GEOM_SIZES[g]
        t = 0.0 if GEOM_TYPES[g] == MJ_SPHERE else np.clip((s["pos"][i] - centre) @ axes[:, 2], -half[1], half[1])
        lowest = centre[2] + t * axes[2, 2] - half[0]
        np.testing.assert_allclose(out.dist.numpy()[i], lowest - h, atol=2e-5)
        np.testing.assert_allclose(out.frame.numpy()[i][0], [0, 0, 1], atol=1e-6)


def test_a_sphere_on_a_ridge_measures_its_depth_to_the_ridge_not_to_a_faces_plane(device):
    """Over a 40-degree ridge a sphere's nearest surface point is on the ridge line: the plane of the face across
    the ridge would cut through the sphere's side and more than double the depth (a hard push, a throw)."""
    rng = np.random.default_rng(13)
    s = random_scene(rng)
    ridge_col = 6
    s["field"][:] = np.clip(1.0 - 0.3 * np.abs(np.arange(NCOL) - ridge_col), 0.0, 1.0)[None, :]
    dx = 2 * SIZE[0] / (NCOL - 1)
    apex = np.array([ridge_col * dx - SIZE[0], 0.0, SIZE[2]])
    offset = np.array([0.005, 0.0, 0.015])  # above the ridge, a little to one side
    s["xpos"][:, 0], s["xmat"][:, 0] = 0.0, np.eye(3)
    s["xpos"][0, 1] = apex + offset
    s["pair"][:], s["world"][:], s["collision_id"][:] = [0, 1], 0, 0
    out = warp_contacts(s, device, 1)
    radius = GEOM_SIZES[1][0]
    np.testing.assert_allclose(out.dist.numpy()[0], np.linalg.norm(offset) - radius, atol=1e-5)
    np.testing.assert_allclose(out.frame.numpy()[0][0], offset / np.linalg.norm(offset), atol=1e-5)
    face_normal = np.array([0.3 * SIZE[2] / dx, 0.0, 1.0]) / np.linalg.norm([0.3 * SIZE[2] / dx, 0.0, 1.0])
    across = offset @ (face_normal * [-1, 1, 1]) - radius  # the depth to the far face's plane
    assert across < 2 * (np.linalg.norm(offset) - radius)
