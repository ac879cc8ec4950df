"""The VecEnv: shapes and finiteness in every action mode, resets, time-outs, bad input."""

from __future__ import annotations

import math

import pytest
import torch

from hexwarp.envs.config import EnvCfg, with_overrides
from hexwarp.envs.hexapod_env import HexapodEnv
from hexwarp.tasks import TASKS, get_task, make_env

torch.set_num_threads(1)


def _env(mode: str = "cpg_rl", n: int = 3, **over) -> HexapodEnv:
    return HexapodEnv(with_overrides(EnvCfg(num_envs=n), {"action.mode": mode, **over}), "cpu")


@pytest.mark.parametrize("mode,num_actions", [("cpg_rl", 8), ("foot_rl", 18), ("cpg", 8)])
def test_steps_with_right_shapes_and_finite_values(mode, num_actions):
    env = _env(mode)
    assert env.num_actions == num_actions
    obs = env.get_observations()
    assert obs["policy"].shape == (3, env.num_obs) and obs["critic"].shape == (3, env.num_obs)
    if mode == "cpg_rl":
        assert env.num_obs == 56  # the paper's observation size
    g = torch.Generator().manual_seed(0)
    for _ in range(30):
        obs, rew, dones, extras = env.step(torch.rand(3, num_actions, generator=g) * 2 - 1)
        assert rew.shape == (3,) and dones.shape == (3,) and extras["time_outs"].shape == (3,)
        assert torch.isfinite(obs["policy"]).all() and torch.isfinite(rew).all()
    for key, value in extras["log"].items():
        assert torch.isfinite(value), key


def test_only_positive_rewards_reaches_the_env():
    # random foot targets make every step's total negative; the option must turn those into zeros
    def rewards(**over) -> torch.Tensor:
        env, g = _env("foot_rl", **over), torch.Generator().manual_seed(0)
        return torch.stack([env.step(torch.rand(3, 18, generator=g) * 2 - 1)[1] for _ in range(20)])

    plain, clipped = rewards(), rewards(**{"rewards.only_positive_rewards": True})
    assert (plain < 0).float().mean() > 0.5
    assert (clipped >= 0).all() and torch.allclose(clipped, plain.clamp(min=0.0), atol=1e-6)


def test_observation_layout():
    env = _env("cpg_rl", n=2)
    actions = torch.tensor([[0.5] * 8, [-0.25] * 8])
    obs, *_ = env.step(actions)
    o = obs["policy"]
    s = env.read_state()
    torch.testing.assert_close(o[:, 0:3], s["lin_vel"])
    torch.testing.assert_close(o[:, 3:6], s["ang_vel"])
    torch.testing.assert_close(o[:, 6:24], s["joint_pos"])
    torch.testing.assert_close(o[:, 24:42], s["joint_vel"])
    torch.testing.assert_close(o[:, 42:45], s["gravity"])
    torch.testing.assert_close(o[:, 45:53], actions)
    torch.testing.assert_close(o[:, 53:56], env.commands)


def test_cpg_rl_actions_map_to_documented_ranges():
    env = _env("cpg_rl", n=2)
    a = env.cfg.action
    env.step(torch.tensor([[-1.0] * 8, [1.0] * 8]))
    torch.testing.assert_close(env.v.k1[0], torch.full((6,), a.k1_range[0]))
    torch.testing.assert_close(env.v.k1[1], torch.full((6,), a.k1_range[1]))
    assert env.v.d_step.tolist() == pytest.approx([a.d_step_range[0], a.d_step_range[1]])
    assert env.v.phi.tolist() == pytest.approx([a.phi_range[0], a.phi_range[1]])
    env.step(torch.zeros(2, 8))  # the middle of every range
    assert env.v.d_step.tolist() == pytest.approx([sum(a.d_step_range) / 2] * 2)


def test_action_ranges_from_the_command_line_are_used():
    """--env action.k1_range=[0,0.1] arrives as a JSON list, not a tuple."""
    env = make_env("hexapod_flat", num_envs=2, env_overrides={"action.k1_range": [0.0, 0.1]})
    env.step(torch.tensor([[1.0] * 8, [0.0] * 8]))
    torch.testing.assert_close(env.v.k1, torch.tensor([[0.1] * 6, [0.05] * 6]))


def test_commands_follow_the_configured_ranges():
    env = _env("cpg", n=64)
    c = env.commands
    assert ((c[:, 0] >= 0.8) & (c[:, 0] <= 1.0)).all() and (c[:, 1] == 0).all()
    assert ((c[:, 2] >= -0.1) & (c[:, 2] <= 0.1)).all()
    assert c[:, 0].std() > 0.01  # sampled, not constant


def test_time_out_is_reported_and_resets_only_that_env():
    env = _env("cpg", n=2, **{"sim.episode_length_s": 0.05})  # 10 policy steps
    env.episode_length_buf[1] = 5  # env 1 is half way through its episode
    cmd1 = env.commands[1].clone()
    for i in range(4):
        _, _, dones, extras = env.step(torch.zeros(2, 8))
        assert not dones.any()
    _, _, dones, extras = env.step(torch.zeros(2, 8))
    assert dones.tolist() == [False, True] and extras["time_outs"].tolist() == [False, True]
    assert env.episode_length_buf.tolist() == [5, 0]
    assert not torch.equal(env.commands[1], cmd1)  # resampled at reset
    # observations after the reset come from the reset state: at the spawn pose, joints at the stance
    torch.testing.assert_close(env.v.joint_q[1, 7:], env.nominal_q)
    assert env.v.joint_qd[1].abs().max() == 0


def test_the_smallest_time_step_runs_the_longest_episode():
    """The low end of sim.dt with one substep and an hour-long episode: 3.6e8 policy steps, a start drawn
    from all of them as training draws it, and a step (sim.dt = 1e-300 was an overflow here)."""
    env = _env("cpg", n=1, **{"sim.dt": 1e-5, "sim.substeps": 1, "sim.episode_length_s": 3600.0})
    assert env.max_episode_length == 360_000_000
    env.episode_length_buf = torch.randint_like(env.episode_length_buf, high=int(env.max_episode_length))
    obs, rewards, _, _ = env.step(torch.zeros(1, 8))
    assert torch.isfinite(obs["policy"]).all() and torch.isfinite(rewards).all()


def test_base_contact_terminates_and_is_not_a_time_out():
    """With the motors off the robot collapses: its body touches the ground and the episode ends."""
    env = _env("cpg", n=2, **{"robot.kp": 0.0, "robot.kd": 0.0})
    for _ in range(200):
        _, _, dones, extras = env.step(torch.zeros(2, 8))
        if dones.all():
            break
    assert dones.all() and not extras["time_outs"].any()
    assert (env.episode_length_buf == 0).all()


def test_resets_touch_only_the_masked_envs():
    env = _env("cpg_rl", n=3)
    for _ in range(5):
        env.step(torch.zeros(3, 8))
    before = env.v.joint_q.clone(), env.v.cpg_x.clone(), env.commands.clone()
    env.reset(torch.tensor([False, True, False]))
    for t_before, t_after in zip(before, (env.v.joint_q, env.v.cpg_x, env.commands)):
        assert torch.equal(t_before[[0, 2]], t_after[[0, 2]])
        assert not torch.equal(t_before[1], t_after[1])


def test_wrong_actions_give_clear_errors():
    env = _env("cpg_rl", n=2)
    with pytest.raises(ValueError, match=r"expected \(2, 8\)"):
        env.step(torch.zeros(2, 18))
    with pytest.raises(ValueError, match=r"expected \(2, 8\)"):
        env.step(torch.zeros(8))
    with pytest.raises(TypeError, match="floating-point"):
        env.step(torch.zeros(2, 8, dtype=torch.long))
    with pytest.raises(TypeError, match="torch.Tensor"):
        env.step([[0.0] * 8] * 2)
    with pytest.raises(ValueError, match="are on meta, the env runs on cpu"):
        env.step(torch.zeros(2, 8, device="meta"))


def test_non_finite_actions_are_sanitised_and_counted():
    env = _env("cpg_rl", n=2)
    a = torch.zeros(2, 8)
    a[0, 3] = float("nan")
    a[1, 0] = float("inf")
    obs, rew, *_ = env.step(a)
    assert torch.isfinite(obs["policy"]).all() and torch.isfinite(rew).all()
    assert env.counters["nonfinite_actions"].item() == 2
    assert env.actions[1, 0].item() == env.cfg.action.clip


def test_task_registry_names_and_errors():
    for name in ("hexapod_flat", "hexapod_flat_foot_rl", "hexapod_flat_cpg", "hexapod_rough",
                 "hexapod_rough_foot_rl", "hexapod_rough_cpg", "hexapod_flat_reward2", "hexapod_flat_foot_rl_reward2"):
        assert name in TASKS
    assert get_task("hexapod_rough").env.curriculum and get_task("hexapod_rough").train.max_iterations == 1500
    assert get_task("hexapod_flat").train.max_iterations == 1000
    with pytest.raises(KeyError, match="valid tasks: .*hexapod_flat"):
        get_task("hexapod_flatt")
    with pytest.raises(KeyError, match="unknown config key 'sim.dtt'.*valid"):
        make_env("hexapod_flat", num_envs=1, env_overrides={"sim.dtt": 0.002})
    with pytest.raises(ValueError, match="action.mode"):
        with_overrides(EnvCfg(), {"action.mode": "cpg_lr"})


def test_ppo_config_is_the_papers_table_ii():
    t = get_task("hexapod_flat")
    assert t.env.num_envs == 4096
    d = t.train.rsl_rl_dict()
    alg = d["algorithm"]
    assert d["num_steps_per_env"] == 24
    assert (alg["num_mini_batches"], alg["num_learning_epochs"], alg["clip_param"], alg["entropy_coef"]) == (4, 5, 0.2, 0.01)
    assert (alg["gamma"], alg["lam"], alg["desired_kl"], alg["schedule"]) == (0.99, 0.95, 0.01, "adaptive")
    assert d["actor"]["hidden_dims"] == [512, 256, 128] == d["critic"]["hidden_dims"]
    assert d["actor"]["activation"] == "elu"


def test_paper_timing_defaults():
    cfg = EnvCfg()
    assert cfg.sim.dt == 0.001 and cfg.sim.substeps == 5 and cfg.sim.episode_length_s == 20.0
    assert math.isclose(cfg.sim.policy_dt, 0.005)


def test_solver_iteration_caps_reach_mujoco():
    """0 keeps MuJoCo's defaults; a cap is passed through to the MuJoCo-Warp model; negative is refused."""
    capped = make_env("hexapod_flat", num_envs=2, env_overrides={"sim.solver_iterations": 10, "sim.ls_iterations": 20})
    opt = capped.sim.solver.mjw_model.opt
    assert (opt.iterations, opt.ls_iterations) == (10, 20)
    default = make_env("hexapod_flat", num_envs=2).sim.solver.mjw_model.opt
    assert (default.iterations, default.ls_iterations) == (100, 50)
    with pytest.raises(ValueError, match="solver_iterations"):
        make_env("hexapod_flat", num_envs=2, env_overrides={"sim.solver_iterations": -1})


def test_solver_tolerances_and_cone_reach_mujoco():
    """0 keeps Newton's tolerances (1e-6, 0.01) and its pyramidal cone; set values reach the
    MuJoCo-Warp model; an unknown cone is refused naming the key and the choices."""
    from hexwarp.envs.config import EnvCfg, with_overrides

    default = make_env("hexapod_flat", num_envs=2).sim.solver.mjw_model.opt
    assert default.tolerance.numpy()[0] == pytest.approx(1e-6) and default.ls_tolerance.numpy()[0] == pytest.approx(0.01)
    assert default.cone == 0
    opt = make_env("hexapod_flat", num_envs=2, env_overrides={
        "sim.solver_tolerance": 1e-5, "sim.ls_tolerance": 0.1, "sim.cone": "elliptic"}).sim.solver.mjw_model.opt
    assert opt.tolerance.numpy()[0] == pytest.approx(1e-5) and opt.ls_tolerance.numpy()[0] == pytest.approx(0.1)
    assert opt.cone == 1
    with pytest.raises(ValueError, match=r"sim\.cone.*pyramidal"):
        with_overrides(EnvCfg(), {"sim.cone": "round"})
    with pytest.raises(ValueError, match="solver_tolerance"):
        with_overrides(EnvCfg(), {"sim.solver_tolerance": -1.0})


def test_command_line_overrides_of_nested_tuples_build_a_valid_config():
    """`--env terrain.type_proportions=[["wave", 1.0]]` (JSON lists at every depth) must pass build-time validation."""
    from hexwarp.envs.config import parse_override_pairs
    from hexwarp.tasks import resolve_task

    pairs = ['terrain.type_proportions=[["wave", 1.0]]', "terrain.random_height_range=[-0.05, 0.05]"]
    overrides = parse_override_pairs(pairs)
    assert overrides == {"terrain.type_proportions": (("wave", 1.0),), "terrain.random_height_range": (-0.05, 0.05)}
    terrain = resolve_task("hexapod_rough", env_overrides=overrides).env.terrain
    assert terrain.type_proportions == (("wave", 1.0),) and terrain.random_height_range == (-0.05, 0.05)
