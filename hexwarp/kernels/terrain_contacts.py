"""Heightfield contacts measured against the terrain's surface instead of MuJoCo's prisms.

MuJoCo (C and Warp) collides a heightfield as a row of triangular prisms, one pair of triangles per cell,
and each prism's contact takes that prism's easiest way out: its top, a top edge or a side wall. A capsule
pressed into a steep face therefore gets normals up to the face's slope off the face (straight up, or
sideways), and the solver pushes the body along them (robots/README.md, "Limit"). This kernel keeps
MuJoCo's choice of which contacts exist and rewrites each one's geometry from the surface MuJoCo draws:
the point of the surface nearest the robot geom's axis point, the normal from it to that point and the
distance between them less the radius. On a planar face every contact then carries the face's normal and
its true depth, as a plane or a tilted box would give; at a ridge or a crease the normal turns smoothly
from one face to the next, where a face's plane alone would cut into the next face and overstate the depth.

The surface: cell (c, r) spans columns c..c+1 and rows r..r+1 of the elevation grid, split along the
diagonal from (c, r) to (c + 1, r + 1), as MuJoCo's prisms are (tests/envs/test_contacts.py checks it
against MuJoCo C). The nearest point is searched in the triangles of the cells within twice the radius of
the axis point (a sphere's centre, or the point of a capsule's axis nearest the contact), and the distance
is negative where that point lies below the surface. A sphere keeps one contact of the several MuJoCo
gives it against neighbouring prisms, as on a plane: the others are taken out of the solve. Only round
geoms (sphere, capsule) are rewritten: their curvature is the terrain's, where a box's flat faces meet a
ridge by its edges, which only MuJoCo's own prism test finds (a box measured against the surface under
its corners loses a ridge pressing into its face, and sinks). Other geoms keep MuJoCo's contacts.

``DirectHfieldContacts`` goes one step further for the same round geoms: it finds their contacts itself, so
MuJoCo never collides them with the field (they are taken out of its collision masks) and its convex
narrow phase (GJK/EPA against every prism under a geom, a third of a physics step's GPU time on the rough
map) runs for the box alone. A sphere is its centre; a capsule is its axis sampled every half radius
(a convex ridge under it is then met at most r/32 too shallow; on a planar face the depth is exact). Each
sample is measured against the surface as above; a sphere gets one contact row, a capsule the two ends of its
touching span (lying on a face it stands on both ends, as on a plane) and its deepest sample where that is
deeper (a ridge under its middle): as its own row, or moved onto an end it lies within a radius of.

A nearest point is one face's, so in a concave crease (wave troughs, random cells, pyramid bases) its row alone
pushes the geom into the next face, and a foot there never settles (a 2 cm sphere in a 30 deg V: up to 9 mm/s to
and fro), where MuJoCo C, with a contact per prism, holds it still. So each row's sample gets a row on every
other face it presses across a concave fold from its nearest point too: that face's normal and its depth below
the face's plane, up to MAX_FACE_ROWS rows a sample (a corner of four faces). Pressing, not within the gap: only
a face the geom reaches into carries force. The nearest-point search counts the faces it meets that the sample
presses, so only a sample near a crease searches its cells again (other_faces); on a planar face or a ridge
nothing changes. tests/envs/test_contacts.py checks crease and corner against MuJoCo C.
"""

from __future__ import annotations

import numpy as np
import warp as wp
from mujoco_warp._src.collision_core import contact_margin_gap, contact_material_params, write_contact
from mujoco_warp._src.math import make_frame
from mujoco_warp._src.types import vec5

MJ_PLANE, MJ_HFIELD, MJ_SPHERE, MJ_CAPSULE = 0, 1, 2, 3  # mjtGeom
CONTACT_CONSTRAINT = 1  # MuJoCo-Warp's ContactType.CONSTRAINT bit: the contact enters the solve
MAX_SEARCH_CELLS = 4  # the nearest-point search looks at most this many cells either side of the axis point
AXIS_SAMPLE_SPACING = 0.5  # radii between a capsule's axis samples (direct contacts)
MAX_AXIS_SAMPLES = 64
DEPTH_TIE = 1.0e-3  # radii: depths closer than this are equal (a capsule lying on a plane touches evenly)
# A sample pressed into a concave crease (or a cell corner) gets a row per face it presses, as MuJoCo C gets one per
# prism: one row on the nearest face alone pushes it into the other face, and it never settles
MAX_FACE_ROWS = 4  # rows of one sample at most: its nearest point's and three more faces' (other_faces keeps three)
FACE_SAME = 0.9999  # cosine: triangles whose normals are closer than 0.8 deg are one face (a plane split in cells)
FACE_TOL = 1.0e-4  # m: a projection this close to a triangle lies in it (float32 field coordinates, up to ~100 m)


@wp.func
def hfield_surface(data: wp.array(dtype=float), adr: int, nrow: int, ncol: int, size: wp.vec4,
                   x: float, y: float) -> wp.vec4:
    """(unit normal, height) of the heightfield's surface at (x, y), in the field's frame."""
    dx = 2.0 * size[0] / float(ncol - 1)
    dy = 2.0 * size[1] / float(nrow - 1)
    fx = (x + size[0]) / dx
    fy = (y + size[1]) / dy
    c = wp.clamp(int(wp.floor(fx)), 0, ncol - 2)
    r = wp.clamp(int(wp.floor(fy)), 0, nrow - 2)
    u = wp.clamp(fx - float(c), 0.0, 1.0)
    v = wp.clamp(fy - float(r), 0.0, 1.0)
    z00 = data[adr + r * ncol + c] * size[2]
    z10 = data[adr + r * ncol + c + 1] * size[2]
    z01 = data[adr + (r + 1) * ncol + c] * size[2]
    z11 = data[adr + (r + 1) * ncol + c + 1] * size[2]
    du = z10 - z00  # the triangle (c, r), (c + 1, r), (c + 1, r + 1)
    dv = z11 - z10
    if u < v:  # the triangle (c, r), (c, r + 1), (c + 1, r + 1)
        du = z11 - z01
        dv = z01 - z00
    n = wp.normalize(wp.vec3(-du / dx, -dv / dy, 1.0))
    return wp.vec4(n[0], n[1], n[2], z00 + u * du + v * dv)


@wp.func
def closest_point_on_triangle(p: wp.vec3, a: wp.vec3, b: wp.vec3, c: wp.vec3) -> wp.vec3:
    """The point of triangle abc nearest p: a vertex, a point of an edge, or p's projection inside."""
    ab = b - a
    ac = c - a
    d1 = wp.dot(ab, p - a)
    d2 = wp.dot(ac, p - a)
    if d1 <= 0.0 and d2 <= 0.0:
        return a
    d3 = wp.dot(ab, p - b)
    d4 = wp.dot(ac, p - b)
    if d3 >= 0.0 and d4 <= d3:
        return b
    d5 = wp.dot(ab, p - c)
    d6 = wp.dot(ac, p - c)
    if d6 >= 0.0 and d5 <= d6:
        return c
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        return a + d1 / (d1 - d3) * ab
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        return a + d2 / (d2 - d6) * ac
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0:
        return b + (d4 - d3) / ((d4 - d3) + (d5 - d6)) * (c - b)
    scale = 1.0 / (va + vb + vc)
    return a + (vb * scale) * ab + (vc * scale) * ac


@wp.func
def hfield_vertex(data: wp.array(dtype=float), adr: int, ncol: int, size: wp.vec4, dx: float, dy: float,
                  c: int, r: int) -> wp.vec3:
    return wp.vec3(float(c) * dx - size[0], float(r) * dy - size[1], data[adr + r * ncol + c] * size[2])


@wp.func
def search_window(nrow: int, ncol: int, size: wp.vec4, p: wp.vec3, reach: float) -> wp.vec4i:
    """The cells (first and last column, first and last row) within ``reach`` of p's cell, at least one either
    side and at most MAX_SEARCH_CELLS; beyond the field, its border cells."""
    dx = 2.0 * size[0] / float(ncol - 1)
    dy = 2.0 * size[1] / float(nrow - 1)
    c0 = wp.clamp(int(wp.floor((p[0] + size[0]) / dx)), 0, ncol - 2)
    r0 = wp.clamp(int(wp.floor((p[1] + size[1]) / dy)), 0, nrow - 2)
    kc = wp.min(int(reach / dx) + 1, MAX_SEARCH_CELLS)
    kr = wp.min(int(reach / dy) + 1, MAX_SEARCH_CELLS)
    return wp.vec4i(wp.max(c0 - kc, 0), wp.min(c0 + kc, ncol - 2), wp.max(r0 - kr, 0), wp.min(r0 + kr, nrow - 2))


@wp.func
def pressed_face(p: wp.vec3, q: wp.vec3, a: wp.vec3, b: wp.vec3, c: wp.vec3, press: float) -> wp.vec4:
    """(upward unit normal, height of p above its plane) of triangle abc where p lies above that plane by less
    than ``press`` and q, p's nearest point of the triangle, is p's projection onto it: a minimum of p's distance
    from the surface on that face. Height -1 for any other triangle."""
    n = wp.normalize(wp.cross(b - a, c - a))
    n = wp.where(n[2] < 0.0, -n, n)
    s = wp.dot(p - a, n)
    if s <= 0.0 or s >= press or wp.length_sq(p - q - s * n) > FACE_TOL * FACE_TOL:
        s = -1.0
    return wp.vec4(n[0], n[1], n[2], s)


@wp.func
def nearest_surface_point(data: wp.array(dtype=float), adr: int, nrow: int, ncol: int, size: wp.vec4,
                          p: wp.vec3, reach: float, press: float):
    """The point of the surface nearest p among the cells within ``reach`` of it (in the field's frame); and,
    for the faces p presses (pressed_face), the first one's normal and how many differ (0, 1, or 2: more than
    one), so that only a sample near a crease pays for other_faces. press 0: no faces looked at."""
    dx = 2.0 * size[0] / float(ncol - 1)
    dy = 2.0 * size[1] / float(nrow - 1)
    window = search_window(nrow, ncol, size, p, reach)
    best = wp.vec3(0.0)
    best_d2 = float(1.0e30)
    press2 = press * press
    first_face = wp.vec3(0.0)
    faces = int(0)
    for r in range(window[2], window[3] + 1):
        for c in range(window[0], window[1] + 1):
            v00 = hfield_vertex(data, adr, ncol, size, dx, dy, c, r)
            v11 = hfield_vertex(data, adr, ncol, size, dx, dy, c + 1, r + 1)
            for t in range(2):  # the cell's triangles: corner (c + 1, r), then (c, r + 1)
                corner = hfield_vertex(data, adr, ncol, size, dx, dy, c + 1 - t, r + t)
                q = closest_point_on_triangle(p, v00, corner, v11)
                d2 = wp.length_sq(p - q)
                if d2 < best_d2:
                    best_d2 = d2
                    best = q
                if d2 < press2 and faces < 2:
                    face = pressed_face(p, q, v00, corner, v11, press)
                    n = wp.vec3(face[0], face[1], face[2])
                    if face[3] >= 0.0:
                        if faces == 0:
                            first_face = n
                            faces = 1
                        elif wp.dot(n, first_face) < FACE_SAME:
                            faces = 2
    return best, first_face, faces


@wp.func
def other_faces(data: wp.array(dtype=float), adr: int, nrow: int, ncol: int, size: wp.vec4, p: wp.vec3,
                reach: float, press: float, n_main: wp.vec3, q_main: wp.vec3):
    """Up to MAX_FACE_ROWS - 1 faces p presses (pressed_face) besides the one of its nearest surface point q_main
    (normal n_main), each across a concave fold from it (q_main lies above the face's plane: at a convex ridge
    the nearest point is the one contact): (normal, height of p above the face) of each, and how many."""
    dx = 2.0 * size[0] / float(ncol - 1)
    dy = 2.0 * size[1] / float(nrow - 1)
    window = search_window(nrow, ncol, size, p, reach)
    press2 = press * press
    found = wp.vec4(0.0)
    found2 = wp.vec4(0.0)
    found3 = wp.vec4(0.0)
    count = int(0)
    for r in range(window[2], window[3] + 1):
        for c in range(window[0], window[1] + 1):
            v00 = hfield_vertex(data, adr, ncol, size, dx, dy, c, r)
            v11 = hfield_vertex(data, adr, ncol, size, dx, dy, c + 1, r + 1)
            for t in range(2):
                corner = hfield_vertex(data, adr, ncol, size, dx, dy, c + 1 - t, r + t)
                q = closest_point_on_triangle(p, v00, corner, v11)
                if wp.length_sq(p - q) >= press2 or count == MAX_FACE_ROWS - 1:
                    continue
                face = pressed_face(p, q, v00, corner, v11, press)
                n = wp.vec3(face[0], face[1], face[2])
                new = face[3] >= 0.0 and wp.dot(n, n_main) < FACE_SAME and wp.dot(q_main - v00, n) > FACE_TOL
                if count > 0:
                    new = new and wp.dot(n, wp.vec3(found[0], found[1], found[2])) < FACE_SAME
                if count > 1:
                    new = new and wp.dot(n, wp.vec3(found2[0], found2[1], found2[2])) < FACE_SAME
                if new:
                    if count == 0:
                        found = face
                    elif count == 1:
                        found2 = face
                    else:
                        found3 = face
                    count += 1
    return found, found2, found3, count


@wp.func
def frame_from_normal(n: wp.vec3) -> wp.mat33:
    """A contact frame: the normal as its first row, then two tangents (right-handed)."""
    helper = wp.where(wp.abs(n[0]) < 0.9, wp.vec3(1.0, 0.0, 0.0), wp.vec3(0.0, 1.0, 0.0))
    t1 = wp.normalize(helper - wp.dot(helper, n) * n)
    t2 = wp.cross(n, t1)
    return wp.mat33(n[0], n[1], n[2], t1[0], t1[1], t1[2], t2[0], t2[1], t2[2])


@wp.func
def surface_offset(data: wp.array(dtype=float), adr: int, nrow: int, ncol: int, size: wp.vec4,
                   p: wp.vec3, reach: float, press: float):
    """(unit normal from the surface towards p, signed distance of p from the surface; < 0 below it) and the
    surface point nearest p, all in the field's frame; and 1 where p, above the surface, presses a face other
    than its nearest point's (other_faces finds them; press as there, 0: never), else 0."""
    surface = hfield_surface(data, adr, nrow, ncol, size, p[0], p[1])
    below = p[2] < surface[3]
    q, first_face, faces = nearest_surface_point(data, adr, nrow, ncol, size, p, reach, press)
    offset = p - q
    length = wp.length(offset)
    n = wp.vec3(surface[0], surface[1], surface[2])  # p on the surface itself
    if length > 1.0e-6:
        n = wp.where(below, -offset / length, offset / length)
    concave = int(0)
    if not below and (faces == 2 or (faces == 1 and wp.dot(n, first_face) < FACE_SAME)):
        concave = 1
    return wp.vec4(n[0], n[1], n[2], wp.where(below, -length, length)), q, concave


@wp.kernel
def surface_hfield_contacts_kernel(
    nacon: wp.array(dtype=int),
    geom_type: wp.array(dtype=int),
    geom_dataid: wp.array2d(dtype=int),
    geom_size: wp.array2d(dtype=wp.vec3),
    hfield_size: wp.array(dtype=wp.vec4),
    hfield_nrow: wp.array(dtype=int),
    hfield_ncol: wp.array(dtype=int),
    hfield_adr: wp.array(dtype=int),
    hfield_data: wp.array(dtype=float),
    geom_xpos: wp.array2d(dtype=wp.vec3),
    geom_xmat: wp.array2d(dtype=wp.mat33),
    contact_geom: wp.array(dtype=wp.vec2i),
    contact_worldid: wp.array(dtype=int),
    contact_geomcollisionid: wp.array(dtype=int),
    contact_dist: wp.array(dtype=float),
    contact_pos: wp.array(dtype=wp.vec3),
    contact_frame: wp.array(dtype=wp.mat33),
    contact_type: wp.array(dtype=int),
):
    i = wp.tid()
    if i >= nacon[0]:
        return
    pair = contact_geom[i]
    field = pair[0]
    other = pair[1]
    toward_second = 1.0  # MuJoCo's normal points from the pair's first geom to its second
    if geom_type[field] != MJ_HFIELD:
        field = pair[1]
        other = pair[0]
        toward_second = -1.0
        if geom_type[field] != MJ_HFIELD:
            return
    kind = geom_type[other]
    if kind != MJ_SPHERE and kind != MJ_CAPSULE:
        return
    w = contact_worldid[i]
    hid = geom_dataid[w % geom_dataid.shape[0], field]
    size = hfield_size[hid]
    nrow = hfield_nrow[hid]
    ncol = hfield_ncol[hid]
    adr = hfield_adr[hid]
    rot = geom_xmat[w, field]
    origin = geom_xpos[w, field]
    # the robot geom and the contact point in the field's frame
    point = wp.transpose(rot) * (contact_pos[i] - origin)
    centre = wp.transpose(rot) * (geom_xpos[w, other] - origin)
    axes = wp.transpose(rot) * geom_xmat[w, other]  # columns: the geom's axes
    half = geom_size[w % geom_size.shape[0], other]
    radius = half[0]
    axis_point = centre  # the point of the sphere's centre or the capsule's axis the contact belongs to
    if kind == MJ_SPHERE:
        if contact_geomcollisionid[i] != 0:  # a sphere has one contact with a surface, as with a plane
            contact_type[i] = contact_type[i] - (contact_type[i] & CONTACT_CONSTRAINT)
    else:
        axis = wp.vec3(axes[0, 2], axes[1, 2], axes[2, 2])
        axis_point = centre + wp.clamp(wp.dot(point - centre, axis), -half[1], half[1]) * axis
    offset, q, _concave = surface_offset(hfield_data, adr, nrow, ncol, size, axis_point, 2.0 * radius, 0.0)
    n = wp.vec3(offset[0], offset[1], offset[2])
    dist = offset[3] - radius
    contact_dist[i] = dist
    contact_pos[i] = origin + rot * (q + 0.5 * dist * n)  # midway between the two surfaces
    contact_frame[i] = frame_from_normal(toward_second * (rot * n))


def surface_hfield_contacts(model, data) -> None:
    """Rewrite MuJoCo-Warp's heightfield contacts in ``data`` (an mjw Data after collision) from the surface.

    Fits MuJoCo-Warp's ``Model.callback.contactfilter`` slot, which runs after the narrow phase and before
    the constraints are built: device-side only, so it records into a CUDA graph.
    """
    c = data.contact
    wp.launch(surface_hfield_contacts_kernel, dim=c.dist.shape[0], device=c.dist.device,
              inputs=[data.nacon, model.geom_type, model.geom_dataid, model.geom_size, model.hfield_size,
                      model.hfield_nrow, model.hfield_ncol, model.hfield_adr, model.hfield_data, data.geom_xpos,
                      data.geom_xmat, c.geom, c.worldid, c.geomcollisionid, c.dist, c.pos, c.frame, c.type])


@wp.func
def highest_vertex(data: wp.array(dtype=float), adr: int, nrow: int, ncol: int, size: wp.vec4,
                   lo: wp.vec2, hi: wp.vec2) -> float:
    """The highest elevation among the grid vertices of every cell that overlaps the box [lo, hi]."""
    dx = 2.0 * size[0] / float(ncol - 1)
    dy = 2.0 * size[1] / float(nrow - 1)
    c0 = wp.clamp(int(wp.floor((lo[0] + size[0]) / dx)), 0, ncol - 1)
    c1 = wp.clamp(int(wp.ceil((hi[0] + size[0]) / dx)), 0, ncol - 1)
    r0 = wp.clamp(int(wp.floor((lo[1] + size[1]) / dy)), 0, nrow - 1)
    r1 = wp.clamp(int(wp.ceil((hi[1] + size[1]) / dy)), 0, nrow - 1)
    top = float(-1.0e30)
    for r in range(r0, r1 + 1):
        for c in range(c0, c1 + 1):
            top = wp.max(top, data[adr + r * ncol + c] * size[2])
    return top


@wp.kernel
def direct_hfield_contacts_kernel(
    round_geoms: wp.array(dtype=int),
    field: int,
    crease_rows: int,
    geom_type: wp.array(dtype=int),
    geom_condim: wp.array(dtype=int),
    geom_priority: wp.array(dtype=int),
    geom_solmix: wp.array2d(dtype=float),
    geom_solref: wp.array2d(dtype=wp.vec2),
    geom_solimp: wp.array2d(dtype=vec5),
    geom_friction: wp.array2d(dtype=wp.vec3),
    geom_margin: wp.array2d(dtype=float),
    geom_gap: wp.array2d(dtype=float),
    geom_adhesion: wp.array2d(dtype=float),
    pair_dim: wp.array(dtype=int),
    pair_solref: wp.array2d(dtype=wp.vec2),
    pair_solreffriction: wp.array2d(dtype=wp.vec2),
    pair_solimp: wp.array2d(dtype=vec5),
    pair_margin: wp.array2d(dtype=float),
    pair_gap: wp.array2d(dtype=float),
    pair_adhesion: wp.array2d(dtype=float),
    pair_friction: wp.array2d(dtype=vec5),
    geom_dataid: wp.array2d(dtype=int),
    geom_size: wp.array2d(dtype=wp.vec3),
    hfield_size: wp.array(dtype=wp.vec4),
    hfield_nrow: wp.array(dtype=int),
    hfield_ncol: wp.array(dtype=int),
    hfield_adr: wp.array(dtype=int),
    hfield_data: wp.array(dtype=float),
    geom_xpos: wp.array2d(dtype=wp.vec3),
    geom_xmat: wp.array2d(dtype=wp.mat33),
    naconmax: int,
    contact_dist: wp.array(dtype=float),
    contact_pos: wp.array(dtype=wp.vec3),
    contact_frame: wp.array(dtype=wp.mat33),
    contact_includemargin: wp.array(dtype=float),
    contact_friction: wp.array(dtype=vec5),
    contact_solref: wp.array(dtype=wp.vec2),
    contact_solreffriction: wp.array(dtype=wp.vec2),
    contact_solimp: wp.array(dtype=vec5),
    contact_dim: wp.array(dtype=int),
    contact_geom: wp.array(dtype=wp.vec2i),
    contact_efc_address: wp.array2d(dtype=int),
    contact_worldid: wp.array(dtype=int),
    contact_type: wp.array(dtype=int),
    contact_geomcollisionid: wp.array(dtype=int),
    contact_adhesion: wp.array(dtype=float),
    nacon: wp.array(dtype=int),
):
    w, k = wp.tid()
    g = round_geoms[k]
    geoms = wp.vec2i(field, g)  # MuJoCo's order: the field's type comes first, the normal points away from it
    margin, gap = contact_margin_gap(geom_margin, geom_gap, pair_margin, pair_gap, geoms, -1, w)
    within = margin + gap  # MuJoCo lists a pair's contact while the geoms are closer than this
    hid = geom_dataid[w % geom_dataid.shape[0], field]
    size = hfield_size[hid]
    nrow = hfield_nrow[hid]
    ncol = hfield_ncol[hid]
    adr = hfield_adr[hid]
    rot = geom_xmat[w, field]
    origin = geom_xpos[w, field]
    centre = wp.transpose(rot) * (geom_xpos[w, g] - origin)  # the robot geom in the field's frame
    axes = wp.transpose(rot) * geom_xmat[w, g]
    axis = wp.vec3(axes[0, 2], axes[1, 2], axes[2, 2])
    dims = geom_size[w % geom_size.shape[0], g]
    radius = dims[0]
    half = wp.where(geom_type[g] == MJ_CAPSULE, dims[1], 0.0)
    # nothing to do above the highest terrain under the geom (most geoms, most steps)
    extent = wp.vec2(wp.abs(axis[0]) * half + radius + within, wp.abs(axis[1]) * half + radius + within)
    top = highest_vertex(hfield_data, adr, nrow, ncol, size, wp.vec2(centre[0], centre[1]) - extent,
                         wp.vec2(centre[0], centre[1]) + extent)
    if centre[2] - wp.abs(axis[2]) * half - radius - within >= top:
        return
    samples = 1
    if half > 0.0:
        samples = wp.min(int(wp.ceil(2.0 * half / (AXIS_SAMPLE_SPACING * radius))) + 1, MAX_AXIS_SAMPLES)
    press = float(0.0)  # 0: a sample's nearest face alone, as before the crease rows
    if crease_rows != 0:
        press = radius + margin  # a face a sample is closer to than this pushes it (other_faces)
    deepest = wp.vec4(0.0, 0.0, 1.0, 1.0e30)
    deepest_j = int(0)
    deepest_c = int(0)  # the sample presses more faces than its nearest point's (surface_offset)
    first = wp.vec4(0.0)
    first_j = int(-1)
    first_c = int(0)
    last = wp.vec4(0.0)
    last_j = int(-1)
    last_c = int(0)
    step = float(0.0)
    if samples > 1:
        step = 2.0 * half / float(samples - 1)
    for j in range(samples):
        p = centre + (float(j) * step - half) * axis
        if p[2] - radius - within >= top:
            continue
        offset, _surface_point, concave = surface_offset(hfield_data, adr, nrow, ncol, size, p, 2.0 * radius, press)
        if offset[3] - radius >= within:
            continue
        if first_j < 0:
            first = offset
            first_j = j
            first_c = concave
        last = offset
        last_j = j
        last_c = concave
        if offset[3] < deepest[3]:
            deepest = offset
            deepest_j = j
            deepest_c = concave
    if first_j < 0:
        return
    condim, friction, solref, solreffriction, solimp, adhesion = contact_material_params(
        geom_condim, geom_priority, geom_solmix, geom_solref, geom_solimp, geom_friction, geom_adhesion, pair_dim,
        pair_solref, pair_solreffriction, pair_solimp, pair_adhesion, pair_friction, geoms, -1, w)
    # rows: the touching span's two ends (a capsule on a face stands on both), one of them moved to the deepest
    # sample where that lies within a radius of it and is deeper, or the deepest as a third row between them;
    # each followed by a row for every other face its sample presses across a concave fold (other_faces)
    apart = samples  # samples a radius apart: a sphere, or a span shorter than that, is one row, the deepest
    if step > 0.0:
        apart = int(wp.ceil(radius / step - 1.0e-3))
    tie = DEPTH_TIE * radius
    a = first
    a_j = first_j
    a_c = first_c
    b = last
    b_j = last_j
    b_c = last_c
    rows = 2
    if b_j - a_j < apart:
        a = deepest
        a_j = deepest_j
        a_c = deepest_c
        rows = 1
    elif deepest_j - a_j < apart:
        if deepest[3] < a[3] - tie:
            a = deepest
            a_j = deepest_j
            a_c = deepest_c
    elif b_j - deepest_j < apart:
        if deepest[3] < b[3] - tie:
            b = deepest
            b_j = deepest_j
            b_c = deepest_c
    elif deepest[3] < wp.min(a[3], b[3]) - tie:
        rows = 3
    written = int(0)
    for row in range(rows):
        offset = a
        j = a_j
        concave = a_c
        if row == 1:
            offset = b
            j = b_j
            concave = b_c
        elif row == 2:
            offset = deepest
            j = deepest_j
            concave = deepest_c
        p = centre + (float(j) * step - half) * axis
        n_main = wp.vec3(offset[0], offset[1], offset[2])
        faces = int(1)
        face1 = wp.vec4(0.0)
        face2 = wp.vec4(0.0)
        face3 = wp.vec4(0.0)
        if concave != 0:
            face1, face2, face3, more = other_faces(hfield_data, adr, nrow, ncol, size, p, 2.0 * radius, press,
                                                    n_main, p - offset[3] * n_main)
            faces += more
        for k in range(faces):
            face = offset
            if k == 1:
                face = face1
            elif k == 2:
                face = face2
            elif k == 3:
                face = face3
            n = wp.vec3(face[0], face[1], face[2])
            dist = face[3] - radius
            q = p - face[3] * n  # the surface point under the sample
            write_contact(naconmax, written, dist, origin + rot * (q + 0.5 * dist * n), make_frame(rot * n), margin,
                          gap, condim, friction, solref, solreffriction, solimp, adhesion, geoms, wp.vec2i(-1, -1), w,
                          contact_dist, contact_pos, contact_frame, contact_includemargin, contact_friction,
                          contact_solref, contact_solreffriction, contact_solimp, contact_dim, contact_geom,
                          contact_efc_address, contact_worldid, contact_type, contact_geomcollisionid,
                          contact_adhesion, nacon)
            written += 1


class DirectHfieldContacts:
    """MuJoCo-Warp's ``Model.callback.contactfilter`` that adds the round robot geoms' heightfield contacts.

    round_geoms: the MuJoCo geom ids (of one world: every world has the same) that MuJoCo's collision masks
    leave out and this finds the contacts of; field: the heightfield's geom id; crease_rows: a row on every
    other face a sample presses across a concave fold (off: its nearest face's row alone). Device-side only,
    so it records into a CUDA graph.
    """

    def __init__(self, round_geoms: np.ndarray, field: int, device, crease_rows: bool) -> None:
        self.round_geoms = wp.array(np.asarray(round_geoms, np.int32), dtype=int, device=device)
        self.field = int(field)
        self.crease_rows = int(bool(crease_rows))

    def __call__(self, model, data) -> None:
        c, m = data.contact, model
        wp.launch(direct_hfield_contacts_kernel, dim=(data.nworld, self.round_geoms.shape[0]),
                  device=self.round_geoms.device,
                  inputs=[self.round_geoms, self.field, self.crease_rows, m.geom_type, m.geom_condim, m.geom_priority, m.geom_solmix,
                          m.geom_solref, m.geom_solimp, m.geom_friction, m.geom_margin, m.geom_gap, m.geom_adhesion,
                          m.pair_dim, m.pair_solref, m.pair_solreffriction, m.pair_solimp, m.pair_margin, m.pair_gap,
                          m.pair_adhesion, m.pair_friction, m.geom_dataid, m.geom_size, m.hfield_size,
                          m.hfield_nrow, m.hfield_ncol, m.hfield_adr, m.hfield_data, data.geom_xpos, data.geom_xmat,
                          data.naconmax, c.dist, c.pos, c.frame, c.includemargin, c.friction, c.solref,
                          c.solreffriction, c.solimp, c.dim, c.geom, c.efc_address, c.worldid, c.type,
                          c.geomcollisionid, c.adhesion, data.nacon])
