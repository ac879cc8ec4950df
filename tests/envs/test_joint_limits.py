"""Joint limits are stiff and damped (sim.joint_limit_solref): a leg joint that swings into its limit
stops there, where Newton's default limits (springs converted from its limit gains, damping ratio
~0.05) let it overshoot and bounce back almost as fast as it came. That bounce is energy the joints
never supplied: on the 37.5 deg stress slopes it threw robots (robots/README.md, "Joint limits").
Measured in MuJoCo C on the compiled model, which MuJoCo-Warp shares (the first test)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

from hexwarp.envs.config import SimCfg
from hexwarp.tasks import make_env

torch.set_num_threads(1)
IMPACT_SPEED = 10.0  # rad/s into the upper limit
LEG_JOINTS = (1, 2, 3)  # MuJoCo joint ids of the first leg (0 is the free joint)


def _env(backend: str, solref):
    return make_env("hexapod_flat_foot_rl", num_envs=1,
                    env_overrides={"sim.backend": backend, "sim.joint_limit_solref": solref})


def test_both_engines_compile_the_configured_limits() -> None:
    solref = SimCfg().joint_limit_solref
    warp_solref = _env("mujoco_warp", solref).sim.solver.mjw_model.jnt_solref.numpy().reshape(-1, 2)
    c_model = _env("mujoco_c", solref).sim.solver.mj_model
    hinges = c_model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE
    assert hinges.sum() == 18 and c_model.jnt_limited[hinges].all()
    np.testing.assert_allclose(c_model.jnt_solref[hinges], np.tile(solref, (18, 1)), rtol=1e-6)
    np.testing.assert_allclose(warp_solref[:len(hinges)][hinges], np.tile(solref, (18, 1)), rtol=1e-6)


def _swing_into_limits(solref) -> list[tuple[float, float]]:
    """(overshoot rad, rebound speed rad/s) of each first-leg joint started 0.05 rad below its upper
    limit at IMPACT_SPEED, the robot 5 m up in zero gravity, no torques, 0.3 s at the sim's dt."""
    env = _env("mujoco_c", solref)
    model = env.sim.solver.mj_model
    model.opt.gravity[:] = 0.0
    out = []
    for joint in LEG_JOINTS:
        data = mujoco.MjData(model)
        data.qpos[:] = env.sim.solver.mj_data.qpos
        data.qpos[2] += 5.0
        qpos, dof, upper = model.jnt_qposadr[joint], model.jnt_dofadr[joint], model.jnt_range[joint][1]
        data.qpos[qpos] = upper - 0.05
        data.qvel[dof] = IMPACT_SPEED
        angles, speeds = [], []
        for _ in range(300):
            mujoco.mj_step(model, data)
            angles.append(data.qpos[qpos])
            speeds.append(data.qvel[dof])
        peak = int(np.argmax(angles))
        out.append((angles[peak] - upper, -min(speeds[peak:])))
    return out


def test_a_joint_swinging_into_its_limit_stops_there() -> None:
    for overshoot, rebound in _swing_into_limits(SimCfg().joint_limit_solref):
        assert overshoot < 0.02, overshoot
        assert rebound < 0.2 * IMPACT_SPEED, rebound


def test_newtons_default_limits_bounce_back() -> None:
    """The failure mode the setting removes (null keeps Newton's conversion): nearly elastic limits."""
    bounces = _swing_into_limits(None)
    assert max(overshoot for overshoot, _ in bounces) > 0.04
    assert min(rebound for _, rebound in bounces) > 0.7 * IMPACT_SPEED


@pytest.mark.parametrize("value, message", [([0.001, 1.0], ">= 2 x sim.dt"), ([0.005], "tuple of 2 finite floats"),
                                            ([0.005, -1.0], r"\(0, 10\]")])
def test_bad_limit_settings_are_refused(value, message) -> None:
    with pytest.raises(ValueError, match=message):
        make_env("hexapod_flat", num_envs=1, env_overrides={"sim.joint_limit_solref": value})
