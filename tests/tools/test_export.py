"""controller.onnx (onnxruntime) against the simulator's own Warp path, on random inputs.

The reference is what ``HexapodSim`` does in one policy step: the env's action clipping and
the action term, then ``substeps`` × (``cpg_step`` → ``foot_mapping`` → ``inverse_kinematics``),
with the same Warp kernels. The policy is a small, randomly initialised rsl_rl ``MLPModel`` built
from the task's config (no training needed), exported through rsl_rl's own ``as_jit()`` module.
"""

from __future__ import annotations

import dataclasses
import errno
import json
import math
from types import SimpleNamespace

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
import warp as wp
from rsl_rl.models import MLPModel
from tensordict import TensorDict

from hexwarp.envs.actions import make_action_term
from hexwarp.kernels import LegGeometry, cpg_step, foot_mapping, inverse_kinematics, phase_table
from hexwarp.kernels.cpg import CPGParams
from hexwarp.robot.layout import JOINT_NAMES, NUM_JOINTS
from hexwarp.robot.spec import DEFAULT_URDF, load_robot_spec
from hexwarp.tasks import get_task
from hexwarp.tools.export import METADATA_KEY, OnnxController, export_controller, load_metadata

B = 256  # random samples per check
TOL_Q = 1e-5  # rad
TOL_CPG = 1e-5


def _random_policy(task, obs_dim: int, seed: int = 0) -> torch.nn.Module:
    """rsl_rl's actor with the task's config, random weights and a non-trivial normaliser, as rsl_rl exports it."""
    torch.manual_seed(seed)
    cfg = dict(task.train.rsl_rl_dict()["actor"])
    cfg.pop("class_name")
    obs = TensorDict({"policy": torch.zeros(2, obs_dim)}, batch_size=[2])
    actor = MLPModel(obs, {"actor": ["policy"]}, "actor", task.env.action.num_actions, **cfg)
    with torch.no_grad():
        actor.obs_normalizer._mean.uniform_(-0.5, 0.5)
        actor.obs_normalizer._std.uniform_(0.5, 2.0)
        last = [m for m in actor.mlp.modules() if isinstance(m, torch.nn.Linear)][-1]
        last.weight.mul_(30.0)  # outputs well beyond ±1, so the clip is exercised
    return actor.as_jit().eval()


def _random_inputs(rng, n_obs: int, mu: float):
    obs = rng.normal(0.0, 1.0, (B, n_obs)).astype(np.float32)
    # oscillator states around and off the limit cycle, including one at the origin (r_eps guard)
    r = rng.uniform(0.0, 1.4, (B, 6))
    a = rng.uniform(-math.pi, math.pi, (B, 6))
    x, y = (mu * r * np.cos(a)).astype(np.float32), (mu * r * np.sin(a)).astype(np.float32)
    x[0], y[0] = 0.0, 0.0
    return obs, x, y


def _warp_reference(env_cfg, actions: torch.Tensor | None, x0: np.ndarray, y0: np.ndarray):
    """One policy step of HexapodSim's controller chain with its own kernels (no physics)."""
    d = "cpu"
    spec = load_robot_spec(env_cfg.robot.urdf or DEFAULT_URDF)
    n = x0.shape[0]
    nominal_feet = spec.nominal_feet(env_cfg.robot.stance_radius, env_cfg.robot.stance_height)
    nominal = wp.array(nominal_feet.astype(np.float32), dtype=wp.vec3, device=d)
    geometry = LegGeometry(tuple(spec.mount_yaw), tuple(spec.coxa_length), tuple(spec.femur_length),
                           tuple(spec.tibia_length)).to_warp(d)
    q_lower = wp.array(spec.q_lower.astype(np.float32), dtype=wp.float32, device=d)
    q_upper = wp.array(spec.q_upper.astype(np.float32), dtype=wp.float32, device=d)
    c = env_cfg.cpg
    params = CPGParams(alpha=c.alpha, beta=c.beta, mu=c.mu, omega=c.omega, coupling=c.coupling)
    phases = phase_table(c.phases, n, d)
    x = wp.array(x0, dtype=wp.float32, device=d)
    y = wp.array(y0, dtype=wp.float32, device=d)
    k1 = wp.zeros((n, 6), dtype=wp.float32, device=d)
    d_step = wp.zeros(n, dtype=wp.float32, device=d)
    phi = wp.zeros(n, dtype=wp.float32, device=d)
    omega_scale = wp.ones(n, dtype=wp.float32, device=d)
    feet = wp.array(np.tile(nominal_feet[None].astype(np.float32), (n, 1, 1)), dtype=wp.vec3, device=d)
    q_target = wp.zeros((n, NUM_JOINTS), dtype=wp.float32, device=d)
    views = SimpleNamespace(k1=wp.to_torch(k1), d_step=wp.to_torch(d_step), phi=wp.to_torch(phi),
                            omega_scale=wp.to_torch(omega_scale), foot_targets=wp.to_torch(feet).view(n, 6, 3))
    term = make_action_term(env_cfg.action)
    term.start(views)
    if term.uses_policy:  # HexapodEnv.step: nan_to_num + clamp, then the action term
        clip = env_cfg.action.clip
        clipped = torch.clamp(torch.nan_to_num(actions, nan=0.0, posinf=clip, neginf=-clip), -clip, clip)
        term.apply(clipped, views, torch.as_tensor(nominal_feet, dtype=torch.float32))
    qs = []
    for _ in range(env_cfg.sim.substeps):  # HexapodSim._substeps, controller part
        if term.uses_cpg:
            cpg_step(x, y, phases, params, env_cfg.sim.dt, omega_scale if term.modulates_frequency else None)
            foot_mapping(x, y, k1, d_step, phi, env_cfg.action.k2, nominal, feet)
        inverse_kinematics(feet, geometry, q_lower, q_upper, q_target)
        qs.append(q_target.numpy().copy())
    return np.stack(qs, axis=1), x.numpy(), y.numpy()


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Export every mode once (each export takes a few seconds)."""
    out = {}
    for name in ("hexapod_flat", "hexapod_flat_foot_rl", "hexapod_flat_cpg", "hexapod_flat_freq"):
        task = get_task(name)
        env_cfg = dataclasses.replace(task.env, num_envs=2)
        n_obs = 3 + 3 + 18 + 18 + 3 + env_cfg.action.num_actions + 3
        policy = _random_policy(task, n_obs) if task.trainable else None
        folder = tmp_path_factory.mktemp(name)
        onnx_path, json_path = export_controller(env_cfg, policy, folder)
        out[name] = SimpleNamespace(env_cfg=env_cfg, policy=policy, onnx=onnx_path, json=json_path, n_obs=n_obs,
                                    folder=folder)
    return out


@pytest.mark.parametrize("name", ["hexapod_flat", "hexapod_flat_foot_rl", "hexapod_flat_cpg", "hexapod_flat_freq"])
def test_onnx_matches_warp_path(exported, name):
    e = exported[name]
    cfg = e.env_cfg
    sess = ort.InferenceSession(str(e.onnx), providers=["CPUExecutionProvider"])
    in_names = [i.name for i in sess.get_inputs()]
    out_names = [o.name for o in sess.get_outputs()]
    rng = np.random.default_rng(1)
    obs, x0, y0 = _random_inputs(rng, e.n_obs, cfg.cpg.mu)
    feed = {"obs": obs, "cpg_x": x0, "cpg_y": y0}
    got = dict(zip(out_names, sess.run(None, {k: feed[k] for k in in_names}), strict=True))

    actions = None
    if e.policy is not None:
        # the policy part: rsl_rl's torch actor, then the env's clip
        with torch.no_grad():
            raw = e.policy(torch.clamp(torch.from_numpy(obs), -cfg.obs.clip, cfg.obs.clip))
        assert (raw.abs() > cfg.action.clip).float().mean() > 0.1, "the random policy should saturate sometimes"
        np.testing.assert_allclose(got["actions"], raw.clamp(-cfg.action.clip, cfg.action.clip).numpy(),
                                   rtol=1e-5, atol=1e-5)
        # the chain after the policy gets the very same actions: near full leg extension the IK
        # amplifies a 1e-6 difference in the MLP's float32 output by ~100x, which is not the chain's error
        actions = torch.from_numpy(got["actions"])
    q_ref, x_ref, y_ref = _warp_reference(cfg, actions, x0, y0)

    assert got["q_targets"].shape == (B, cfg.sim.substeps, NUM_JOINTS)
    assert np.abs(got["q_targets"] - q_ref).max() < TOL_Q
    assert np.abs(got["q_target"] - q_ref[:, -1]).max() < TOL_Q
    if cfg.action.mode == "foot_rl":
        assert in_names == ["obs"] and "cpg_x_out" not in got
    else:
        assert np.abs(got["cpg_x_out"] - x_ref).max() < TOL_CPG
        assert np.abs(got["cpg_y_out"] - y_ref).max() < TOL_CPG
    if cfg.action.mode == "cpg_rl_freq":  # the robot side needs to know which action sets the frequency
        assert load_metadata(e.onnx)["action"]["omega_scale_slot"] == 8
        assert np.unique(np.round(got["actions"][:, 8], 3)).size > 2  # the 9th output moves (and saturates)
    # inside the joint limits, always
    spec = load_robot_spec(DEFAULT_URDF)
    assert (got["q_targets"] >= spec.q_lower - 1e-6).all() and (got["q_targets"] <= spec.q_upper + 1e-6).all()


def test_onnx_file_and_metadata(exported):
    e = exported["hexapod_flat"]
    model = onnx.load(str(e.onnx))
    assert any(op.domain in ("", "ai.onnx") and op.version == 18 for op in model.opset_import)
    assert not list(e.folder.glob("*.data")), "weights must live inside controller.onnx"
    meta = load_metadata(e.onnx)
    with open(e.json) as f:
        assert json.load(f) == meta
    assert {p.key for p in model.metadata_props} >= {METADATA_KEY, "mode", "substeps", "policy_dt", "pd_dt"}
    assert meta["mode"] == "cpg_rl" and meta["joint_names"] == list(JOINT_NAMES)
    assert meta["rates"]["substeps"] == 5 and meta["rates"]["pd_dt"] == pytest.approx(1e-3)
    assert meta["observation"]["dim"] == e.n_obs
    layout = meta["observation"]["layout"]
    assert sum(p["size"] for p in layout) == e.n_obs and layout[-1]["name"] == "commands"
    assert meta["cpg"]["phases"] == list(e.env_cfg.cpg.phases)
    assert len(meta["pd"]["kp"]) == NUM_JOINTS and len(meta["joints"]["effort_limit"]) == NUM_JOINTS
    # the nominal joint angles are those of the sim (its IK kernel on the nominal feet)
    spec = load_robot_spec(DEFAULT_URDF)
    feet = spec.nominal_feet(e.env_cfg.robot.stance_radius, e.env_cfg.robot.stance_height).astype(np.float32)
    q = wp.zeros((1, NUM_JOINTS), dtype=wp.float32, device="cpu")
    inverse_kinematics(wp.array(feet[None], dtype=wp.vec3, device="cpu"),
                       LegGeometry(tuple(spec.mount_yaw), tuple(spec.coxa_length), tuple(spec.femur_length),
                                   tuple(spec.tibia_length)).to_warp("cpu"),
                       wp.array(spec.q_lower.astype(np.float32), dtype=wp.float32, device="cpu"),
                       wp.array(spec.q_upper.astype(np.float32), dtype=wp.float32, device="cpu"), q)
    np.testing.assert_allclose(meta["nominal"]["q"], q.numpy()[0], atol=1e-6)


def test_robot_loop_carries_the_oscillator_state(exported):
    """Calling the plain-CPG controller 200 times from the locked state keeps the tripod locked (~2 Hz)."""
    ctrl = OnnxController(str(exported["hexapod_flat_cpg"].onnx))
    x, y = ctrl.initial_state(batch=1, phase0=0.3)
    angles = []
    for _ in range(200):  # 1 s at 200 Hz
        out = ctrl(cpg_x=x, cpg_y=y)
        x, y = out["cpg_x_out"], out["cpg_y_out"]
        angles.append(np.arctan2(y[0], x[0]))
    rel = np.angle(np.exp(1j * (angles[-1] - angles[-1][0])))
    phases = np.asarray(ctrl.meta["cpg"]["phases"])
    expected = np.angle(np.exp(-1j * (phases - phases[0])))  # phi is a lag (hexwarp/kernels/cpg.py)
    np.testing.assert_allclose(np.abs(rel), np.abs(expected), atol=0.05)
    turns = np.ptp(np.unwrap(np.asarray(angles)[:, 0])) / (2 * math.pi)
    assert 1.6 < turns < 2.4


def test_closed_loop_matches_the_env(exported):
    """Inside a running HexapodEnv: from the env's observation and oscillator state before each step,
    controller.onnx gives the joint targets and oscillator state the sim had after that step."""
    from hexwarp.envs.hexapod_env import HexapodEnv

    e = exported["hexapod_flat"]
    env = HexapodEnv(e.env_cfg, device="cpu")
    ctrl = OnnxController(str(e.onnx))
    worst_q = worst_x = 0.0
    with torch.inference_mode():
        obs = env.get_observations()["policy"]
        for _ in range(30):
            x, y = env.v.cpg_x.clone().numpy(), env.v.cpg_y.clone().numpy()
            out = ctrl(obs=obs.numpy(), cpg_x=x, cpg_y=y)
            td, _, dones, _ = env.step(e.policy(obs))
            keep = ~dones.numpy()  # a reset rewrites the oscillator state after the step
            worst_q = max(worst_q, np.abs(out["q_target"] - env.v.q_target.numpy())[keep].max(initial=0.0))
            worst_x = max(worst_x, np.abs(out["cpg_x_out"] - env.v.cpg_x.numpy())[keep].max(initial=0.0))
            np.testing.assert_allclose(out["actions"], env.actions.numpy(), atol=1e-5)
            obs = td["policy"]
    assert worst_q < TOL_Q and worst_x < TOL_CPG


def test_one_substep_export_called_five_times_equals_one_policy_step(exported, tmp_path):
    """docs/deploy.md's 1 kHz option: substeps=1, same obs for 5 calls == one 5-substep call."""
    e = exported["hexapod_flat"]
    path, _ = export_controller(e.env_cfg, e.policy, tmp_path, substeps=1)
    one, five = OnnxController(str(path)), OnnxController(str(e.onnx))
    assert one.meta["rates"]["substeps"] == 1 and one.meta["rates"]["policy_dt"] == pytest.approx(1e-3)
    obs, x0, y0 = _random_inputs(np.random.default_rng(4), e.n_obs, 1.0)
    ref = five(obs=obs, cpg_x=x0, cpg_y=y0)
    x, y = x0, y0
    for k in range(e.env_cfg.sim.substeps):
        out = one(obs=obs, cpg_x=x, cpg_y=y)
        x, y = out["cpg_x_out"], out["cpg_y_out"]
        np.testing.assert_allclose(out["q_target"], ref["q_targets"][:, k], atol=1e-6)
    np.testing.assert_allclose(x, ref["cpg_x_out"], atol=1e-6)


# ----------------------------------------------------------------------------- hexwarp export
def test_cli_exports_a_kept_policy_with_its_stored_robot(tmp_path):
    """The command finds the newest checkpoint, restores the env config it was trained with (here another
    robot, which no --env names) and writes both files without a rollout."""
    from hexwarp.rl.runner import checkpoint_meta, read_checkpoint
    from hexwarp.tools.export import main

    files = main(["--task", "hexapod_flat", "--experiment_name", "small_hexapod_flat", "--log_root", "policies",
                  "--out", str(tmp_path)])
    meta = load_metadata(files["controller_onnx"])
    stored = checkpoint_meta(read_checkpoint(meta["checkpoint"]))["env_cfg"]
    assert meta["checkpoint"].endswith("model_499.pt") and meta["task"] == "hexapod_flat"
    assert meta["env_cfg"]["robot"]["urdf"] == stored["robot"]["urdf"] and stored["robot"]["urdf"].endswith("small_hexapod.json")
    assert not np.allclose(meta["geometry"]["femur"], load_robot_spec(DEFAULT_URDF).femur_length)
    ctrl = OnnxController(files["controller_onnx"])
    x, y = ctrl.initial_state(3)
    out = ctrl(obs=np.zeros((3, meta["observation"]["dim"]), np.float32), cpg_x=x, cpg_y=y)
    assert out["q_targets"].shape == (3, meta["rates"]["substeps"], NUM_JOINTS) and np.isfinite(out["q_targets"]).all()


def test_cli_plain_cpg_needs_no_checkpoint_and_a_scan_policy_is_refused(tmp_path):
    from hexwarp.cli import CliError
    from hexwarp.tools.export import main

    files = main(["--task", "hexapod_flat_cpg", "--substeps", "1", "--out", str(tmp_path)])
    meta = load_metadata(files["controller_onnx"])
    assert meta["checkpoint"] is None and meta["mode"] == "cpg" and meta["rates"]["substeps"] == 1
    assert "obs" not in OnnxController(files["controller_onnx"]).input_names
    written = {name: (tmp_path / name).read_bytes() for name in ("controller.onnx", "controller.json")}

    def full_disk(model, path, *args, **kwargs):  # half of the file reaches the disk, then it is full
        with open(path, "wb") as f:
            f.write(model.SerializeToString()[:1000])
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.MonkeyPatch.context() as patch:
        exported = SimpleNamespace(model_proto=onnx.load(str(tmp_path / "controller.onnx")))
        patch.setattr(torch.onnx, "export", lambda *args, **kwargs: exported)  # the same graph, without the wait
        patch.setattr(onnx, "save", full_disk)
        with pytest.raises(OSError, match="No space left"):
            main(["--task", "hexapod_flat_cpg", "--out", str(tmp_path)])
    assert {name: (tmp_path / name).read_bytes() for name in written} == written  # the last export, whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["controller.json", "controller.onnx"]
    with pytest.raises(CliError, match="height_scan.target"):
        main(["--task", "hexapod_flat_cpg", "--env", "height_scan.target=actor", "--out", str(tmp_path)])
