"""Which of a physics step's contacts are foot-ground contacts, for the foot the robot description names.

A foot contact is a ground (plane or heightfield) contact of a geom on a foot (tibia) link whose contact
point lies within FOOT_END_RADII foot radii of that leg's foot centre (``spec.foot_point`` in the link's
frame: a foot sphere's centre or a capsule's end cap). So a capsule foot counts at its cap, and a shank
lying on the ground elsewhere does not (those are counted apart as ``other_foot_link_contacts``). The foot
centres come from the foot links' poses of the same collision pass as the contacts, so a robot reset
since then, or a fast foot, is no mismatch. A diagnostic on host arrays: it syncs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from hexwarp.envs.sim import BODIES_PER_WORLD, FOOT_BODIES
from hexwarp.kernels.terrain_contacts import CONTACT_CONSTRAINT, MJ_HFIELD, MJ_PLANE

if TYPE_CHECKING:
    from hexwarp.envs.sim import HexapodSim

FOOT_END_RADII = 1.5  # a gap's midpoint lies r + dist/2 from a touching sphere's centre: 1.5 r leaves room
MJ_GROUND_TYPES = (MJ_PLANE, MJ_HFIELD)


def quat_rotate_wxyz(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4) in MuJoCo's w, x, y, z order."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def gap_band_hfield_contacts(pair: np.ndarray, dist: np.ndarray, geom_type: np.ndarray) -> np.ndarray:
    """Which of MuJoCo-Warp's prism contacts (sim.contact.heightfield_contacts = 'prism') carry a reversed
    normal: its heightfield collision (the field is always the pair's first geom) writes the normal from the
    geom's witness point to the field's, which points from the first geom to the second only for penetrating
    prisms. Contacts within the gap (dist > 0) get no force, so only tools that read the normals see it
    (tests/envs/test_contacts.py)."""
    return (geom_type[pair[:, 0]] == MJ_HFIELD) & (dist > 0)


def select_foot_contacts(pair: np.ndarray, pos: np.ndarray, normal: np.ndarray, dist: np.ndarray,
                         world: np.ndarray, geom_type: np.ndarray, geom_body: np.ndarray, foot_bodies: np.ndarray,
                         foot_centre: np.ndarray, foot_radius: float) -> dict[str, np.ndarray | int]:
    """The foot-ground contacts among a step's contacts (one row per contact).

    pair (C, 2) geom ids, pos (C, 3) contact points, normal (C, 3) from the first geom to the second,
    dist (C,) signed distance, world (C,) the robot of each contact; geom_type / geom_body map a geom to
    its MuJoCo type and to its body's index within a robot (-1: the world); foot_bodies (6,) those
    indices of the foot links; foot_centre (robots, 6, 3) the foot centres. The returned normal_z is
    turned to point from the ground to the foot, whichever geom of the pair is the ground.
    """
    ground0 = np.isin(geom_type[pair[:, 0]], MJ_GROUND_TYPES)
    ground = ground0 ^ np.isin(geom_type[pair[:, 1]], MJ_GROUND_TYPES)
    other = np.where(ground0, pair[:, 1], pair[:, 0])
    leg_of_body = np.full(max(int(geom_body.max()), int(foot_bodies.max())) + 2, -1)  # index -1 (world) stays -1
    leg_of_body[foot_bodies] = np.arange(len(foot_bodies))
    leg = leg_of_body[geom_body[other]]
    on_foot_link = ground & (leg >= 0) & (world >= 0) & (world < len(foot_centre))
    centre = foot_centre[world.clip(0, len(foot_centre) - 1), leg.clip(0)]
    near = np.linalg.norm(pos - centre, axis=1) <= FOOT_END_RADII * foot_radius
    foot = on_foot_link & near
    sign = np.where(ground0, 1.0, -1.0)
    return {"normal_z": (sign * normal[:, 2])[foot].astype(np.float32), "distance": dist[foot].astype(np.float32),
            "world": world[foot].astype(np.int32), "leg": leg[foot].astype(np.int32),
            "other_foot_link_contacts": int((on_foot_link & ~near).sum())}


def foot_ground_contacts(sim: HexapodSim) -> dict[str, np.ndarray | int]:
    """The last physics step's foot-ground contacts of ``sim`` (MuJoCo-Warp's buffers, or MuJoCo C's
    single MjData on the mujoco_c backend, where the robot is read from the foot's body)."""
    feet = np.asarray(FOOT_BODIES)
    to_newton = sim.solver.mjc_body_to_newton.numpy()[0]  # MuJoCo body -> Newton body (within a world)
    if sim.mujoco_c:
        model, data = sim.solver.mj_model, sim.solver.mj_data
        contact = data.contact
        pair = np.asarray(contact.geom).reshape(-1, 2)
        body = to_newton[np.asarray(model.geom_bodyid)]
        geom_body = np.where(body >= 0, body % BODIES_PER_WORLD, -1)
        geom_type = np.asarray(model.geom_type)
        world = np.where(body >= 0, body // BODIES_PER_WORLD, -1)[
            np.where(np.isin(geom_type[pair[:, 0]], MJ_GROUND_TYPES), pair[:, 1], pair[:, 0])]
        pos, normal = np.asarray(contact.pos).reshape(-1, 3), np.asarray(contact.frame).reshape(-1, 9)[:, :3]
        dist = np.asarray(contact.dist)
        newton_to_mj = np.argsort(np.where(to_newton >= 0, to_newton, np.iinfo(np.int32).max))
        foot_mj = newton_to_mj[np.arange(sim.num_envs)[:, None] * BODIES_PER_WORLD + feet[None, :]]  # (robots, 6)
        xpos, xquat = np.asarray(data.xpos)[foot_mj], np.asarray(data.xquat)[foot_mj]
    else:
        data, model = sim.solver.mjw_data, sim.solver.mjw_model
        count = int(data.nacon.numpy()[0])
        pair, dist = data.contact.geom.numpy()[:count], data.contact.dist.numpy()[:count]
        pos, normal = data.contact.pos.numpy()[:count], data.contact.frame.numpy()[:count, 0]
        world = data.contact.worldid.numpy()[:count]
        geom_type, geom_body = model.geom_type.numpy(), to_newton[model.geom_bodyid.numpy()]
        if sim.surface_contacts:  # the normals are the surface's; a sphere's spare contacts left the solve
            solved = (data.contact.type.numpy()[:count] & CONTACT_CONSTRAINT) != 0
            pair, dist, pos, normal, world = pair[solved], dist[solved], pos[solved], normal[solved], world[solved]
        else:
            normal = np.where(gap_band_hfield_contacts(pair, dist, geom_type)[:, None], -normal, normal)
        foot_mj = np.array([int(np.flatnonzero(to_newton == b)[0]) for b in feet])
        xpos, xquat = data.xpos.numpy()[:, foot_mj], data.xquat.numpy()[:, foot_mj]
    centre = xpos.astype(np.float64) + quat_rotate_wxyz(xquat.astype(np.float64), np.asarray(sim.spec.foot_point))
    return select_foot_contacts(pair, pos.astype(np.float64), normal.astype(np.float64), dist, world, geom_type,
                                geom_body, feet, centre, float(sim.spec.foot_radius))
