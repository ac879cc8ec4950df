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
"""

from __future__ import annotations

import warp as wp

MJ_PLANE, MJ_HFIELD, MJ_SPHERE, MJ_CAPSULE = 0, 1, 2, 3  # mjtGeom
CONTACT_CONSTRAINT = 1  # MuJoCo-Warp's ContactType.CONSTRAINT bit: the contact enters the solve
MAX_SEARCH_CELLS = 4  # the nearest-point search looks at most this many cells either side of the axis point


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
def nearest_surface_point(data: wp.array(dtype=float), adr: int, nrow: int, ncol: int, size: wp.vec4,
                          p: wp.vec3, reach: float) -> wp.vec3:
    """The point of the surface nearest p among the cells within ``reach`` of it (in the field's frame)."""
    dx = 2.0 * size[0] / float(ncol - 1)
    dy = 2.0 * size[1] / float(nrow - 1)
    c0 = wp.clamp(int(wp.floor((p[0] + size[0]) / dx)), 0, ncol - 2)  # beyond the field: its border cells
    r0 = wp.clamp(int(wp.floor((p[1] + size[1]) / dy)), 0, nrow - 2)
    kc = wp.min(int(reach / dx) + 1, MAX_SEARCH_CELLS)
    kr = wp.min(int(reach / dy) + 1, MAX_SEARCH_CELLS)
    best = wp.vec3(0.0)
    best_d2 = float(1.0e30)
    for r in range(wp.max(r0 - kr, 0), wp.min(r0 + kr, nrow - 2) + 1):
        for c in range(wp.max(c0 - kc, 0), wp.min(c0 + kc, ncol - 2) + 1):
            v00 = hfield_vertex(data, adr, ncol, size, dx, dy, c, r)
            v11 = hfield_vertex(data, adr, ncol, size, dx, dy, c + 1, r + 1)
            for t in range(2):  # the cell's triangles: corner (c + 1, r), then (c, r + 1)
                corner = hfield_vertex(data, adr, ncol, size, dx, dy, c + 1 - t, r + t)
                q = closest_point_on_triangle(p, v00, corner, v11)
                d2 = wp.length_sq(p - q)
                if d2 < best_d2:
                    best_d2 = d2
                    best = q
    return best


@wp.func
def frame_from_normal(n: wp.vec3) -> wp.mat33:
    """A contact frame: the normal as its first row, then two tangents (right-handed)."""
    helper = wp.where(wp.abs(n[0]) < 0.9, wp.vec3(1.0, 0.0, 0.0), wp.vec3(0.0, 1.0, 0.0))
    t1 = wp.normalize(helper - wp.dot(helper, n) * n)
    t2 = wp.cross(n, t1)
    return wp.mat33(n[0], n[1], n[2], t1[0], t1[1], t1[2], t2[0], t2[1], t2[2])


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
    surface = hfield_surface(hfield_data, adr, nrow, ncol, size, axis_point[0], axis_point[1])
    below = axis_point[2] < surface[3]
    q = nearest_surface_point(hfield_data, adr, nrow, ncol, size, axis_point, 2.0 * radius)
    gap = axis_point - q
    length = wp.length(gap)
    n = wp.vec3(surface[0], surface[1], surface[2])  # where the axis point lies on the surface itself
    if length > 1.0e-6:
        n = wp.where(below, -gap / length, gap / length)
    dist = wp.where(below, -length, length) - radius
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
