"""Shared by the terrain tests: balls dropped on a map's Newton heightfield, simulated with MuJoCo's
contacts until they rest."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def settle_spheres(tmap, cfg, starts: Sequence[tuple[float, float, float]], radius: float,
                   steps: int = 500, dt: float = 0.002) -> np.ndarray:
    """Final (x, y, z) of free spheres of `radius` started at `starts` over `tmap` (`steps` x `dt`)."""
    import newton
    import warp as wp

    from hexwarp.terrain import add_terrain_to_builder

    builder = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(builder)
    builder.rigid_gap = 0.01
    add_terrain_to_builder(builder, tmap, cfg)
    for x, y, z in starts:
        body = builder.add_body(xform=wp.transform(wp.vec3(x, y, z), wp.quat_identity()))
        builder.add_shape_sphere(body, radius=radius)
    model = builder.finalize(device="cpu")
    solver = newton.solvers.SolverMuJoCo(model, use_mujoco_contacts=True, njmax=200, nconmax=100)
    state, next_state, control = model.state(), model.state(), model.control()
    for _ in range(steps):
        solver.step(state, next_state, control, None, dt)
        state, next_state = next_state, state
    return state.body_q.numpy()[:, :3]
