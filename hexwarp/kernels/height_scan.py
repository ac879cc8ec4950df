"""Height scan around the body: base height minus terrain height at a grid of points, one launch.

legged_gym's `_get_heights` in one kernel: the grid is fixed in the base's *yaw* frame (it turns
with the heading but stays level when the body rolls or pitches), and the terrain is the same
bilinear heightfield lookup the reset uses (`kernels.resets.terrain_height`), so the scan sees the
map the physics collides with, at the map's 0.1 m resolution.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from hexwarp.kernels.resets import terrain_height


def scan_points(num_points: tuple[int, int], spacing: float) -> np.ndarray:
    """(P, 2) body-frame (x forward, y left) offsets of a grid centred on the base, x-major.

    Point k = ix * ny + iy sits at ((ix - (nx - 1) / 2) * spacing, (iy - (ny - 1) / 2) * spacing), so
    legged_gym's 17 x 11 grid at 0.1 m spans x in [-0.8, 0.8] and y in [-0.5, 0.5].
    """
    nx, ny = num_points
    xs = (np.arange(nx) - 0.5 * (nx - 1)) * spacing
    ys = (np.arange(ny) - 0.5 * (ny - 1)) * spacing
    grid_x, grid_y = np.meshgrid(xs, ys, indexing="ij")
    return np.stack([grid_x.ravel(), grid_y.ravel()], axis=1)


@wp.kernel
def height_scan_kernel(
    joint_q: wp.array(dtype=wp.float32),
    coord_stride: int,
    points: wp.array(dtype=wp.vec2),
    has_terrain: int,
    heights: wp.array2d(dtype=wp.float32),
    origin_x: float,
    origin_y: float,
    inv_scale: float,
    clip_low: float,
    clip_high: float,
    scan: wp.array2d(dtype=wp.float32),
):
    e, p = wp.tid()
    c = e * coord_stride
    bx = joint_q[c]
    by = joint_q[c + 1]
    bz = joint_q[c + 2]
    qx = joint_q[c + 3]
    qy = joint_q[c + 4]
    qz = joint_q[c + 5]
    qw = joint_q[c + 6]
    if not (wp.isfinite(bx) and wp.isfinite(by) and wp.isfinite(bz) and wp.isfinite(qx) and wp.isfinite(qy)
            and wp.isfinite(qz) and wp.isfinite(qw)):
        scan[e, p] = 0.0  # a diverged world (the env resets it this step): finite, like the other observations
        return
    # heading of the body x axis projected on the ground (quaternion xyzw)
    yaw = wp.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    cy = wp.cos(yaw)
    sy = wp.sin(yaw)
    offset = points[p]
    x = bx + cy * offset[0] - sy * offset[1]
    y = by + sy * offset[0] + cy * offset[1]
    ground = float(0.0)
    if has_terrain != 0:
        ground = terrain_height(heights, origin_x, origin_y, inv_scale, x, y)
    scan[e, p] = wp.clamp(bz - ground, clip_low, clip_high)


def height_scan(joint_q: wp.array, coord_stride: int, points: wp.array, terrain: dict, clip: tuple[float, float],
                scan: wp.array2d, record_cmd: bool = False):
    """Fill ``scan`` (num_envs, P) with clip(base z - terrain z) at ``points`` around each base.

    ``terrain``: has_terrain (0/1), heights (2-D), origin_x, origin_y, inv_scale, as for
    ``kernels.resets.reset_envs`` (flat ground: has_terrain 0, terrain z = 0 everywhere).
    ``record_cmd`` returns the packed launch for ``.launch()`` every step instead of running it.
    """
    return wp.launch(height_scan_kernel, dim=scan.shape, device=scan.device, record_cmd=record_cmd,
                     inputs=[joint_q, coord_stride, points, terrain["has_terrain"], terrain["heights"],
                             terrain["origin_x"], terrain["origin_y"], terrain["inv_scale"], clip[0], clip[1]],
                     outputs=[scan])
