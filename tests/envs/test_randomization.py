"""Domain randomisation and disturbances (hexwarp.envs.randomization).

The sampled distributions are checked on many worlds of a stand-in sim (the terms only need its
per-world arrays, so 20k worlds cost no physics); what reaches the physics, resets, latency, pushes,
noise and checkpoints on a real env of a few robots.
"""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import pytest
import torch
import warp as wp

from hexwarp.envs.config import DR_ON, EnvCfg, RandomizationCfg, with_overrides
from hexwarp.envs.hexapod_env import HexapodEnv
from hexwarp.envs.randomization import Randomizer, delay_actions
from hexwarp.tasks import TASKS, resolve_task

torch.set_num_threads(1)

NOBS = 3 + 3 + 18 + 18 + 3 + 8 + 3
BASE_MASS = 6.0


def _fake_sim(n: int, mujoco_c: bool = False) -> SimpleNamespace:
    """What a Randomizer reads of the sim: device, worlds, PD scales, base velocity and per-world model arrays."""
    dev = "cpu"
    nb, ng = 20, 20
    mass = torch.tensor([0.0, BASE_MASS] + [0.3] * (nb - 2))
    mjw = SimpleNamespace(
        geom_friction=wp.array(torch.ones(n, ng, 3).numpy(), dtype=wp.vec3, device=dev),
        body_mass=wp.array(mass.expand(n, nb).numpy(), dtype=wp.float32, device=dev),
        body_ipos=wp.zeros((n, nb), dtype=wp.vec3, device=dev),
        body_inertia=wp.array(torch.full((n, nb, 3), 0.1).numpy(), dtype=wp.vec3, device=dev),
        body_subtreemass=wp.array(torch.full((n, nb), 11.4).numpy(), dtype=wp.float32, device=dev))
    model = SimpleNamespace(body_com=wp.zeros(n * 19, dtype=wp.vec3, device=dev),
                            body_mass=wp.array(torch.full((n * 19,), BASE_MASS).numpy(), dtype=wp.float32, device=dev),
                            body_inv_mass=wp.zeros(n * 19, dtype=wp.float32, device=dev),
                            body_inertia=wp.array((torch.eye(3) * 0.1).expand(n * 19, 3, 3).numpy(), dtype=wp.mat33,
                                                  device=dev),
                            body_inv_inertia=wp.array((torch.eye(3) * 10.0).expand(n * 19, 3, 3).numpy(),
                                                      dtype=wp.mat33, device=dev))
    views = SimpleNamespace(gain_scale=torch.ones(n, 3), joint_qd=torch.zeros(n, 24))
    return SimpleNamespace(device=wp.get_device(dev), num_envs=n, mujoco_c=mujoco_c, views=views,
                           solver=SimpleNamespace(mjw_model=mjw), model=model)


def _randomizer(cfg: RandomizationCfg, n: int, policy_dt: float = 0.005, seed: int = 3) -> Randomizer:
    return Randomizer(cfg, _fake_sim(n), seed, num_actions=8, num_obs=NOBS, obs_scales=(1.0, 1.0, 1.0, 1.0),
                      obs_clip=100.0, policy_dt=policy_dt, nominal_friction=1.0)


def _check_uniform(x: torch.Tensor, lo: float, hi: float) -> None:
    """Within [lo, hi], spread over it, mean and std of a uniform (20k draws: ~1 % error)."""
    x = x.double().flatten()
    assert lo <= float(x.min()) and float(x.max()) <= hi
    width = hi - lo
    assert float(x.min()) < lo + 0.01 * width and float(x.max()) > hi - 0.01 * width
    assert abs(float(x.mean()) - 0.5 * (lo + hi)) < 0.02 * width
    assert abs(float(x.std()) - width / math.sqrt(12)) < 0.02 * width


ALL_ON = dataclasses.replace(DR_ON, friction_range=(0.3, 1.1), added_mass_range=(-0.5, 2.0),
                             kp_scale_range=(0.7, 1.3), kd_scale_range=(0.5, 1.0), motor_strength_range=(0.9, 1.4),
                             latency_steps=(0, 2))


# ------------------------------------------------------------------------------ config
def test_config_errors_name_the_key_in_one_line() -> None:
    cfg = EnvCfg(num_envs=2)
    assert not cfg.randomization.any_on  # off by default, and in every paper task
    assert all(not t.env.randomization.any_on for name, t in TASKS.items() if not name.endswith("_dr"))
    for name in ("hexapod_flat_dr", "hexapod_rough_dr", "hexapod_flat_foot_rl_dr", "hexapod_rough_foot_rl_dr"):
        assert TASKS[name].env.randomization == DR_ON
        assert dataclasses.replace(TASKS[name].env, randomization=RandomizationCfg()) == \
            TASKS[name.removesuffix("_dr")].env
    for key, value, message in [
        ("randomization.friction_range", [1.2, 0.4],
         "randomization.friction_range = (1.2, 0.4): must be a (low, high) pair with low <= high"),
        ("randomization.latency_steps", [0, 11], "randomization.latency_steps[1] = 11: must be an int in [0, 10]"),
        ("randomization.push_interval_s", [0, 2],
         "randomization.push_interval_s[0] = 0: must be a float in (0, 3600]"),
        ("randomization.push", 1, "randomization.push = 1: must be a bool (true or false)"),
    ]:
        with pytest.raises(ValueError) as info:
            with_overrides(cfg, {key: value})
        assert str(info.value) == message


def test_model_terms_need_per_world_model_arrays() -> None:
    with pytest.raises(ValueError, match=r"^randomization.friction = True: .*mujoco_c"):
        Randomizer(RandomizationCfg(friction=True), _fake_sim(4, mujoco_c=True), 0, num_actions=8, num_obs=NOBS,
                   obs_scales=(1.0,) * 4, obs_clip=100.0, policy_dt=0.005, nominal_friction=1.0)
    with pytest.raises(ValueError, match=r"^randomization.added_mass_range = \(-7.0, 1.0\): the base \(6 kg\)"):
        _randomizer(RandomizationCfg(base_mass=True, added_mass_range=(-7.0, 1.0)), 4)


# ------------------------------------------------------------------------------ sampled distributions
def test_reset_terms_sample_their_configured_distributions() -> None:
    n = 20000
    r = _randomizer(ALL_ON, n)
    r.reset(torch.ones(n, dtype=torch.bool))
    p = r.params
    _check_uniform(p["friction"], 0.3, 1.1)
    _check_uniform(p["added_mass"], -0.5, 2.0)
    for axis, half in enumerate(ALL_ON.com_shift):
        _check_uniform(p["com_shift"][:, axis], -half, half)
    for col, (lo, hi) in enumerate((ALL_ON.kp_scale_range, ALL_ON.kd_scale_range, ALL_ON.motor_strength_range)):
        _check_uniform(p["gain_scale"][:, col], lo, hi)
    counts = torch.bincount(p["latency"], minlength=4)
    assert counts[3] == 0 and (counts[:3] - n / 3).abs().max() < 0.03 * n  # 0, 1, 2 steps, equally often
    steps = p["push_timer"].double()  # 3-5 s at 200 Hz: 600-1000 policy steps
    assert 600 <= steps.min() and steps.max() <= 1000 and abs(float(steps.mean()) - 800) < 5


def test_draws_reach_the_solver_arrays() -> None:
    n = 64
    sim = _fake_sim(n)
    r = Randomizer(ALL_ON, sim, 0, num_actions=8, num_obs=NOBS, obs_scales=(1.0,) * 4, obs_clip=100.0,
                   policy_dt=0.005, nominal_friction=1.0)
    r.reset(torch.ones(n, dtype=torch.bool))
    m, p = sim.solver.mjw_model, r.params
    friction = wp.to_torch(m.geom_friction)
    assert torch.equal(friction[:, :, 0], p["friction"][:, None].expand(n, 20))  # every geom, the ground too
    assert torch.equal(friction[:, :, 1:], torch.ones(n, 20, 2))  # torsional, rolling untouched
    mass = wp.to_torch(m.body_mass)
    torch.testing.assert_close(mass[:, 1], BASE_MASS + p["added_mass"])
    assert torch.equal(mass[:, 2:], torch.full((n, 18), 0.3))  # legs untouched
    torch.testing.assert_close(wp.to_torch(m.body_ipos)[:, 1], p["com_shift"])
    torch.testing.assert_close(wp.to_torch(m.body_inertia)[:, 1], 0.1 * (mass[:, 1:2] / BASE_MASS).expand(n, 3))
    torch.testing.assert_close(wp.to_torch(m.body_subtreemass)[:, :2], (11.4 + p["added_mass"])[:, None].expand(n, 2))
    assert torch.equal(wp.to_torch(m.body_subtreemass)[:, 2:], torch.full((n, 18), 11.4))
    torch.testing.assert_close(wp.to_torch(sim.model.body_com).view(n, 19, 3)[:, 0], p["com_shift"])
    ratio = (mass[:, 1] / BASE_MASS)[:, None, None]
    torch.testing.assert_close(wp.to_torch(sim.model.body_inertia).view(n, 19, 3, 3)[:, 0], 0.1 * torch.eye(3) * ratio)
    torch.testing.assert_close(wp.to_torch(sim.model.body_inv_inertia).view(n, 19, 3, 3)[:, 0],
                               10.0 * torch.eye(3) / ratio)
    assert sim.views.gain_scale is p["gain_scale"]  # the PD kernel's own buffer


def test_reset_redraws_only_the_reset_worlds() -> None:
    n = 400
    r = _randomizer(ALL_ON, n)
    r.reset(torch.ones(n, dtype=torch.bool))
    before = {k: v.clone() for k, v in r.params.items()}
    mask = torch.zeros(n, dtype=torch.bool)
    mask[::3] = True
    r.reset(mask)
    for k in ("friction", "added_mass", "com_shift", "gain_scale", "push_timer", "latency"):
        v, old = r.params[k], before[k]
        assert torch.equal(v[~mask], old[~mask]), k
    for k in ("friction", "added_mass", "com_shift", "gain_scale"):  # continuous: every reset world moved
        changed = (r.params[k] != before[k]).reshape(n, -1).all(dim=1)
        assert changed[mask].all(), k
    assert (r.params["latency"][mask] != before["latency"][mask]).float().mean() > 0.5  # 2 in 3 expected


def test_delay_returns_the_action_exactly_k_steps_old() -> None:
    n, a, steps = 3, 4, 6
    history = torch.zeros(n, 3, a)
    latency = torch.tensor([0, 1, 2])
    sent = [torch.full((n, a), float(t + 1)) + torch.arange(n)[:, None] * 100 for t in range(steps)]
    for t in range(steps):
        out = delay_actions(history, sent[t], latency)
        for w, k in enumerate(latency.tolist()):
            expected = sent[t - k][w] if t >= k else torch.zeros(a)  # nothing before the episode started
            assert torch.equal(out[w], expected), (t, w)


def test_pushes_come_at_the_configured_interval() -> None:
    n = 5
    cfg = RandomizationCfg(push=True, push_interval_s=(0.05, 0.05), push_velocity=(1.0, 0.5))
    r = _randomizer(cfg, n)
    qd = r._joint_qd
    qd[:, :6] = torch.arange(6.0)  # some base velocity of its own, kept and added to
    r.reset(torch.ones(n, dtype=torch.bool))
    pushed = []
    for t in range(1, 36):
        before = qd.clone()
        r.interval()
        due = r.last_push.abs().sum(dim=1) > 0
        if due.any():
            pushed.append(t)
            assert due.all()  # one interval for all: every world at once
        torch.testing.assert_close(qd[:, :2], before[:, :2] + r.last_push)
        assert torch.equal(qd[:, 2:], before[:, 2:])  # only vx, vy
        assert (r.last_push[:, 0].abs() <= 1.0).all() and (r.last_push[:, 1].abs() <= 0.5).all()
    assert pushed == [10, 20, 30]  # 0.05 s at 0.005 s per policy step


def test_obs_noise_has_the_configured_scale() -> None:
    n = 4000
    r = _randomizer(RandomizationCfg(obs_noise=True, obs_noise_scales=(0.1, 0.2, 0.05, 0.01, 1.5)), n)
    clean = torch.linspace(-1, 1, NOBS).expand(n, NOBS).contiguous()
    noise = r.observe(clean) - clean
    widths = [(slice(0, 3), 0.1), (slice(3, 6), 0.2), (slice(6, 24), 0.01), (slice(24, 42), 1.5),
              (slice(42, 45), 0.05), (slice(45, NOBS), 0.0)]  # last actions and commands: none
    for sl, w in widths:
        part = noise[:, sl].double()
        if w == 0.0:
            assert torch.equal(part, torch.zeros_like(part))
            continue
        assert float(part.abs().max()) <= w * (1 + 1e-5) and float(part.abs().max()) > 0.99 * w
        assert abs(float(part.std()) - w / math.sqrt(3)) < 0.03 * w
        assert abs(float(part.mean())) < 0.03 * w


# ------------------------------------------------------------------------------ the real env
def _env(randomization: RandomizationCfg, n: int = 4, task: str = "hexapod_flat_foot_rl", **overrides) -> HexapodEnv:
    t = resolve_task(task, num_envs=n, seed=5, env_overrides=overrides)
    return HexapodEnv(dataclasses.replace(t.env, randomization=randomization))


def _rollout(env: HexapodEnv, steps: int, seed: int = 0) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    out = []
    for _ in range(steps):
        obs, rew, dones, _ = env.step(torch.rand(env.num_envs, env.num_actions, generator=g) * 2 - 1)
        out += [obs["policy"].clone(), rew.clone(), dones.clone()]
    return out + [env.v.joint_q.clone()]


def test_every_term_at_its_identity_is_bit_identical_to_randomisation_off() -> None:
    """All six terms on, each drawing the nominal value: the same trajectory, bit for bit, as off (the
    randomizer draws from its own generator, so commands and spawns are unchanged too)."""
    identity = RandomizationCfg(friction=True, friction_range=(1.0, 1.0), base_mass=True, added_mass_range=(0.0, 0.0),
                                com_shift=(0.0, 0.0, 0.0), gains=True, kp_scale_range=(1.0, 1.0),
                                kd_scale_range=(1.0, 1.0), motor_strength_range=(1.0, 1.0), obs_noise=True,
                                obs_noise_scales=(0.0,) * 5, latency=True, latency_steps=(0, 0))
    off = _env(RandomizationCfg(), **{"sim.episode_length_s": 0.1})
    on = _env(identity, **{"sim.episode_length_s": 0.1})
    a, b = _rollout(off, 30), _rollout(on, 30)  # 20 steps per episode: resets included
    for i, (x, y) in enumerate(zip(a, b)):
        assert torch.equal(x, y), i


def test_model_parameters_reach_the_physics() -> None:
    """Standing on the nominal stance: a heavier base sits lower; kicked, a low-friction robot slides further;
    at motor strength 0 the joints get no torque."""
    env = _env(RandomizationCfg(friction=True, base_mass=True, gains=True))
    r, zero = env.randomizer, torch.zeros(4, 18)
    r.set("friction", torch.tensor([1.0, 1.0, 1.0, 0.05]))
    r.set("added_mass", torch.tensor([-1.0, 1.0, 3.0, 0.0]))
    r.set("com_shift", 0.0)
    r.set("gain_scale", torch.tensor([1.0, 1.0, 1.0]))
    for _ in range(60):
        env.step(zero)
    z = env.v.joint_q[:, 2].clone()
    assert z[0] > z[1] > z[2], z  # -1, +1, +3 kg
    start = env.v.joint_q[:, :2].clone()
    env.v.joint_qd[:, 0] += 0.8  # kick every base forward (world frame)
    for _ in range(40):
        env.step(zero)
    slide = torch.linalg.vector_norm(env.v.joint_q[:, :2] - start, dim=1)
    assert slide[3] > 2 * slide[0], slide  # mu 0.05 vs 1.0, same mass
    r.set("gain_scale", torch.tensor([[1.0, 1.0, 1.0], [1.0, 1.0, 0.5], [1.0, 1.0, 1.0], [1.0, 1.0, 0.0]]))
    env.step(zero)
    assert (env.v.torque[3] == 0).all() and (env.v.torque[0] != 0).any()
    assert env.v.torque[1].abs().max() <= 0.5 * float(env.sim.spec.effort_limit.max())


def test_latency_delays_the_applied_foot_targets() -> None:
    env = _env(RandomizationCfg(latency=True, latency_steps=(0, 2)), n=6)
    k = env.randomizer.params["latency"]
    assert set(k.tolist()) == {0, 1, 2}  # seed 5 draws all three among six worlds
    slope = torch.tensor(env.cfg.action.foot_offset_scale) / env.cfg.action.clip
    g = torch.Generator().manual_seed(1)
    sent = []
    for t in range(6):
        sent.append(torch.rand(6, 18, generator=g) * 2 - 1)
        env.step(sent[-1])
        offsets = (env.v.foot_targets - env.nominal_feet) / slope
        for w in range(6):
            lag = int(k[w])
            expected = sent[t - lag][w] if t >= lag else torch.zeros(18)
            torch.testing.assert_close(offsets[w].flatten(), expected, atol=1e-5, rtol=0)
        assert torch.equal(env.actions, sent[-1])  # the policy's own action is what it observes and is charged for


def test_env_pushes_and_noise() -> None:
    cfg = RandomizationCfg(push=True, push_interval_s=(0.05, 0.05), push_velocity=(1.0, 1.0), obs_noise=True)
    env = _env(cfg, n=3)
    for t in range(1, 21):
        v_before = env.v.joint_qd[:, :2].clone()
        env.step(torch.zeros(3, 18))
        kicked = env.randomizer.last_push.abs().sum(dim=1) > 0
        assert bool(kicked.all()) == (t % 10 == 0), t
        if t % 10 == 0:  # one 5 ms policy step of ground friction later the kick is still most of the change
            dv = env.v.joint_qd[:, :2] - v_before
            assert (dv - env.randomizer.last_push).abs().max() < 0.25, (dv, env.randomizer.last_push)
    a, b = env.compute_observations()["policy"], env.compute_observations()["policy"]
    d = (a - b).abs()
    assert (d[:, 24:42] > 0).all() and d[:, 24:42].max() <= 2 * 1.5 + 1e-4  # joint vel, +-1.5 rad/s each
    assert torch.equal(a[:, 45:], b[:, 45:])  # last actions and commands carry no noise


def test_checkpoint_resume_restores_the_randomisation() -> None:
    cfg = dataclasses.replace(ALL_ON, push_interval_s=(0.02, 0.04))
    a = _env(cfg, **{"sim.episode_length_s": 0.05})
    _rollout(a, 7, seed=2)
    saved = a.state_dict()
    b = _env(cfg, **{"sim.episode_length_s": 0.05})
    _rollout(b, 3, seed=9)  # somewhere else
    b.load_state_dict(saved)
    for k, v in a.randomizer.params.items():
        assert torch.equal(b.randomizer.params[k], v), k
    mj_a, mj_b = a.sim.solver.mjw_model, b.sim.solver.mjw_model
    for name in ("geom_friction", "body_mass", "body_ipos"):
        assert torch.equal(wp.to_torch(getattr(mj_a, name)), wp.to_torch(getattr(mj_b, name))), name
    ra, rb = _rollout(a, 12, seed=4), _rollout(b, 12, seed=4)  # pushes, latency, noise and resets ahead
    for i, (x, y) in enumerate(zip(ra, rb)):
        assert torch.equal(x, y), i


@pytest.mark.skipif(not torch.cuda.is_available(), reason="the whole-step graph is CUDA only")
def test_captured_step_draws_the_same_randomisation_as_eager() -> None:
    """Every draw depends only on the generators and the step count: the graph replays them in order."""
    def make(capture: bool) -> HexapodEnv:
        t = resolve_task("hexapod_flat_dr", num_envs=64, seed=7,
                         env_overrides={"sim.episode_length_s": 0.05, "sim.capture_env_step": capture,
                                        "randomization.push_interval_s": [0.02, 0.04]})
        return HexapodEnv(t.env, device="cuda:0")

    graphed, eager = make(True), make(False)
    for t in range(30):
        actions = torch.zeros(64, graphed.num_actions, device="cuda:0")
        graphed.step(actions)
        eager.step(actions)
        for k, v in eager.randomizer.params.items():
            assert torch.equal(graphed.randomizer.params[k], v), (t, k)
        assert torch.equal(graphed.randomizer.last_push, eager.randomizer.last_push), t
    assert graphed.step_is_captured


def test_direct_writes_match_newtons_notify_model_changed() -> None:
    """The base's mass, CoM, inertia and subtree masses written directly equal what Newton's own path
    (edit the model, notify_model_changed) gives; only MuJoCo's derived constraint weights stay nominal,
    and at the feet, the bodies that touch the ground, they move under 2 %."""
    import newton

    env = _env(RandomizationCfg(base_mass=True), n=2)
    env.randomizer.set("added_mass", 0.0)  # back to the nominal base, in both copies (MuJoCo-Warp's and Newton's)
    env.randomizer.set("com_shift", 0.0)
    model, mj = env.sim.model, env.sim.solver.mjw_model
    names = ("body_mass", "body_ipos", "body_inertia", "body_subtreemass", "body_invweight0")
    added, shift = 1.0, torch.tensor([0.02, -0.01, 0.005])
    base = 19  # world 1's base in Newton's flat body arrays
    mass, com = wp.to_torch(model.body_mass), wp.to_torch(model.body_com)
    inertia, inv_inertia = wp.to_torch(model.body_inertia), wp.to_torch(model.body_inv_inertia)
    m0 = float(mass[base])
    ratio = (m0 + added) / m0
    mass[base] = m0 + added
    wp.to_torch(model.body_inv_mass)[base] = 1.0 / (m0 + added)
    com[base] += shift
    inertia[base] *= ratio
    inv_inertia[base] /= ratio
    env.sim.solver.notify_model_changed(newton.ModelFlags.BODY_INERTIAL_PROPERTIES)  # world 1, Newton's way
    notified = {k: wp.to_torch(getattr(mj, k))[1].clone() for k in names}
    env.randomizer.set("added_mass", added)  # every world, directly
    env.randomizer.set("com_shift", shift)
    direct = {k: wp.to_torch(getattr(mj, k))[0].clone() for k in names}
    for k in names[:-1]:
        torch.testing.assert_close(direct[k], notified[k], rtol=1e-5, atol=1e-6, msg=k)
    stale = (direct["body_invweight0"] - notified["body_invweight0"]).abs() / notified["body_invweight0"]
    feet = [1 + 3 * leg + 3 for leg in range(6)]  # MuJoCo bodies: world 0, base 1, then coxa, femur, tibia per leg
    assert float(stale[feet].max()) < 0.02, stale[feet]
    assert float(stale[1].max()) > 0.01  # the base's own weight is what goes stale
    env.randomizer.reset(torch.ones(2, dtype=torch.bool))  # fresh draws in both worlds
    drawn = {k: wp.to_torch(getattr(mj, k)).clone() for k in names[:-1]}
    env.sim.solver.notify_model_changed(newton.ModelFlags.BODY_INERTIAL_PROPERTIES)  # Newton's copy is in step
    for k in names[:-1]:
        torch.testing.assert_close(wp.to_torch(getattr(mj, k)), drawn[k], rtol=1e-5, atol=1e-6, msg=k)
