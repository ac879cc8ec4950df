"""Gait changes at run time (``HexapodEnv.set_gait``): the blend's ends, the switch on walking robots (the
oscillators reach the new table in a bounded time, their state is continuous, the joints move no harder
than in steady walking), resets, the recorded CPU graph, and the errors.

The walking test runs the plain CPG on flat ground (4 robots) inside the env's recorded CPU graph: 1.5 s of
tripod, then tetrapod for robots 0-2 (robot 3 keeps the tripod) for 1.75 s. Measured (CPU, default
``cpg.gait_transition_s`` = 0.5 s): every leg's lag within 0.05 rad of the tetrapod table for good after
0.99-1.02 s; largest |joint velocity| 8.30 rad/s in the switch against 6.81 rad/s in steady tripod walking
(the tetrapod's own steady walking peaks at 8.2: it steps 15 % faster); the largest change of an
oscillator state in one policy step 0.1055 against 0.1044 in steady walking.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from hexwarp.envs.config import GAIT_PHASES, EnvCfg, gait_table, with_overrides
from hexwarp.envs.hexapod_env import HexapodEnv, gait_blend_ends
from hexwarp.experiments.gait_switch import GaitSwitchRecorder, lag_errors, segment_rows, settle_times
from hexwarp.tasks import resolve_task
from hexwarp.tools.rollout import rollout

SWITCH_STEP, STEPS = 300, 650  # policy steps (5 ms): switch at 1.5 s, 1.75 s after it
SETTLE_BOUND_S = 1.25  # measured 0.99-1.02 s
JOINT_SPEED_BOUND = 1.3  # x the steady tripod's peak; measured 1.22 (the tetrapod's own steady walking: 1.20)
STATE_STEP_BOUND = 1.1  # x the steady largest oscillator change per policy step; measured 1.01


def _wrap(a):
    return np.angle(np.exp(1j * np.asarray(a, np.float64)))


def _env(num_envs: int, **overrides) -> HexapodEnv:
    task = resolve_task("hexapod_flat_cpg", num_envs=num_envs, seed=0,
                        env_overrides={"sim.episode_length_s": 30.0, **overrides})
    return HexapodEnv(task.env, device="cpu")


@pytest.fixture(scope="module")
def walked():
    torch.set_num_threads(1)
    env = _env(4)
    recorder = GaitSwitchRecorder(["tripod", "tetrapod"], SWITCH_STEP, env_ids=[0, 1, 2])  # robot 3 keeps the tripod
    rollout(env, None, STEPS, [recorder])
    return env, recorder.result("cpg")


def test_blend_ends_move_each_leg_the_least():
    """gait_blend_ends against a float64 brute force over shifts of the whole table: the same patterns
    at both ends, and the largest move of a leg the smallest any shift gives."""
    rng = np.random.default_rng(0)
    starts = np.concatenate([np.array([GAIT_PHASES[g] for g in ("tripod", "tetrapod", "wave", "ripple")]),
                             rng.uniform(-3 * math.pi, 3 * math.pi, (24, 6))])
    shifts = np.arange(0.0, 2 * math.pi, 1e-3)
    for name in ("tripod", "tetrapod", "wave"):
        table = np.asarray(GAIT_PHASES[name])
        frm, to = (t.double().numpy() for t in gait_blend_ends(torch.tensor(starts, dtype=torch.float32),
                                                                 torch.tensor(table, dtype=torch.float32)))
        assert np.abs(_wrap(frm - starts)).max() < 1e-5 and np.abs(frm).max() <= math.pi + 1e-6  # wrapped
        pattern = _wrap(to - table)  # the same shift for every leg: the table's pattern
        assert np.abs(_wrap(pattern - pattern[:, :1])).max() < 1e-5
        move = np.abs(to - frm).max(axis=1)
        d = table - starts
        best = np.abs(_wrap(d[:, None, :] - shifts[None, :, None])).max(axis=2).min(axis=1)
        np.testing.assert_allclose(move, best, atol=6e-4)  # the grid's half step
    # tripod -> tetrapod moves no lag more than pi / 2; a lag of its own each: wave -> tripod 2 pi / 3
    frm, to = gait_blend_ends(torch.tensor([GAIT_PHASES["tripod"]]), torch.tensor(GAIT_PHASES["tetrapod"]))
    assert float((to - frm).abs().max()) == pytest.approx(math.pi / 2, abs=1e-5)
    frm, to = gait_blend_ends(torch.tensor([GAIT_PHASES["wave"]]), torch.tensor(GAIT_PHASES["tripod"]))
    assert float((to - frm).abs().max()) == pytest.approx(2 * math.pi / 3, abs=1e-5)


def test_switch_converges_continuously_and_gently(walked):
    env, r = walked
    assert env.sim._graph is not None, "the steps were not replays of the recorded graph"
    dt, k = r.dt, SWITCH_STEP
    # before: locked tripod; robot 3 stays in it throughout, robots 0-2 reach the tetrapod for good
    before = lag_errors(r.cpg_x[:k], r.cpg_y[:k], r.tables[0], r.cycles[0]).max(axis=2)
    assert before[k // 2:].max() < 0.01
    after = lag_errors(r.cpg_x[k:], r.cpg_y[k:], r.tables[1], r.cycles[1]).max(axis=2)
    kept = lag_errors(r.cpg_x[k:, 3], r.cpg_y[k:, 3], r.tables[0], r.cycles[0]).max(axis=1)
    assert kept.max() < 0.01, "robot 3 was not switched, yet its pattern moved"
    times = settle_times(after[:, :3], dt)
    assert np.isfinite(times).all() and times.max() < SETTLE_BOUND_S, f"settle times {times} s"
    assert after[:int(0.5 / dt), :3].max() > 0.5, "the new table was in place at once (no switch?)"
    # no phase jump: one step's change of the oscillator state across the switch, against steady walking
    step = np.maximum(np.abs(np.diff(r.cpg_x, axis=0)), np.abs(np.diff(r.cpg_y, axis=0))).max(axis=(1, 2))
    steady = step[k // 2:k - 1].max()
    assert step[k - 1:].max() < STATE_STEP_BOUND * steady, (step[k - 1:].max(), steady)
    # the joints: the largest speed of the switch against the largest of steady tripod walking
    steady_peak = r.joint_speed[k // 2:k].max()
    switch_peak = r.joint_speed[k:].max()
    assert switch_peak < JOINT_SPEED_BOUND * steady_peak, (switch_peak, steady_peak)
    assert not r.fell.any()
    # the sim's state: robots 0-2 blended to the end (table = the tetrapod's, shifted whole), robot 3 untouched
    v = env.v
    assert torch.equal(v.gait_progress, torch.ones(4))
    assert torch.equal(v.phases[3], torch.tensor(GAIT_PHASES["tripod"]))
    pattern = _wrap(v.phases[:3].double().numpy() - np.asarray(GAIT_PHASES["tetrapod"]))
    assert np.abs(_wrap(pattern - pattern[:, :1])).max() < 1e-5


def test_a_reset_robot_keeps_its_gait_and_starts_locked_in_it(walked):
    env, _ = walked
    v = env.v
    env.set_gait("wave", env_ids=torch.tensor([1]))
    env.step(torch.zeros(4, env.num_actions))  # a blend under way ...
    assert 0.0 < float(v.gait_progress[1]) < 1.0 and float(v.gait_progress[0]) == 1.0
    untouched = {k: getattr(v, k)[[0, 2, 3]].clone() for k in ("phases", "cpg_x", "cpg_y")}
    env.reset(torch.tensor([False, True, False, False]))  # ... is ended by a reset
    assert float(v.gait_progress[1]) == 1.0
    assert torch.equal(v.phases[1], v.phase_to[1]) and torch.equal(v.phase_from[1], v.phase_to[1])
    wave = np.asarray(gait_table("wave"))
    pattern = _wrap(v.phases[1].double().numpy() - wave)
    assert np.abs(_wrap(pattern - pattern[0])).max() < 1e-5
    angle = np.arctan2(v.cpg_y[1].double().numpy(), v.cpg_x[1].double().numpy())  # on the circle at reset
    assert np.abs(_wrap(angle - angle[5] + (wave - wave[5]))).max() < 1e-5  # the wave's locked pattern
    for key, value in untouched.items():
        assert torch.equal(getattr(v, key)[[0, 2, 3]], value), f"a reset of robot 1 changed the others' {key}"


def test_switch_inside_the_recorded_graph_is_the_eager_step():
    """A gait change and a reset between replays of the recorded CPU graph: bit for bit the eager steps."""
    torch.set_num_threads(1)
    envs = [_env(2, **{"sim.use_cuda_graph": graph, "sim.episode_length_s": 0.1}) for graph in (True, False)]
    resets = 0
    for t in range(24):  # episodes of 20 steps: both robots reset at step 20, mid-blend
        if t == 4:
            for env in envs:
                env.set_gait("tetrapod")
        if t == 12:
            for env in envs:
                env.set_gait([0.0, 1.0, 2.0, 3.0, 4.0, 5.0], env_ids=[1])
        out = [env.step(torch.zeros(2, env.num_actions)) for env in envs]
        assert torch.equal(out[0][0]["policy"], out[1][0]["policy"]) and torch.equal(out[0][2], out[1][2])
        for key in ("cpg_x", "cpg_y", "phases", "gait_progress", "joint_q"):
            assert torch.equal(getattr(envs[0].v, key), getattr(envs[1].v, key)), f"{key} at step {t}"
        resets += int(out[0][2].sum())
    assert envs[0].sim._graph is not None and envs[1].sim._graph is None
    assert resets == 2, "both robots should reset inside the compared steps"
    assert torch.equal(envs[0].v.gait_progress, torch.ones(2))  # the resets ended the blends


def test_bad_gaits_are_one_line_errors(walked):
    env, _ = walked
    for bad in ("gallop", [0.0, 1.0], [0.0, 1.0, 2.0, 3.0, 4.0, 99.0], ["a"] * 6, 3.0):
        with pytest.raises(ValueError) as info:
            env.set_gait(bad)
        text = str(info.value)
        assert "\n" not in text and text.startswith("set_gait: gait = ") and repr(bad) in text
        assert all(name in text for name in GAIT_PHASES)
    with pytest.raises(ValueError, match=r"env_ids must lie in \[0, 3\]"):
        env.set_gait("wave", env_ids=[4])
    assert gait_table([0, 1, 2, 3, 4, 5]) == (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)
    with pytest.raises(ValueError, match=r"cpg.gait_transition_s = -1.0: must be a float in \[0, 60\]"):
        with_overrides(EnvCfg(), {"cpg.gait_transition_s": -1.0})


def test_segment_rows_summarise_the_schedule(walked):
    """gait-switch's table from the same record: one row per gait; robot 3 never walks the tetrapod, so the
    largest settle time is nan (not a number that looks converged), the median is the others'."""
    _, r = walked
    rows = segment_rows(r, window_s=0.5)
    assert [(row["from"], row["gait"]) for row in rows] == [("", "tripod"), ("tripod", "tetrapod")]
    assert "settle_s_max" not in rows[0] and math.isnan(rows[1]["settle_s_max"]) and rows[1]["unsettled"] == 1
    assert 0.9 < rows[1]["settle_s_median"] < SETTLE_BOUND_S and rows[1]["falls"] == 0
    assert rows[1]["switch_joint_speed"] == pytest.approx(float(r.joint_speed[SWITCH_STEP:SWITCH_STEP + 100].max()))
    assert rows[0]["steady_lag_error_rad"] < 0.01 < rows[1]["steady_lag_error_rad"]  # robot 3's tripod
    with pytest.raises(ValueError, match="needs >= 2 x 1 s"):
        segment_rows(r, window_s=1.0)


@pytest.mark.parametrize(("args", "message"), [
    (["--gaits", "tripod"], "--gaits tripod: give >= 2 of tripod, tetrapod, ripple, wave"),
    (["--gaits", "tripod", "gallop"], "--gaits tripod gallop: give >= 2 of"),
    (["--every", "3"], "--every 3: must hold the switch and the steady window, >= 2 x --window = 4 s"),
])
def test_gait_switch_command_refuses_a_bad_schedule(tmp_path, capsys, args, message):
    from hexwarp.experiments.__main__ import main

    with pytest.raises(SystemExit) as info:
        main(["gait-switch", "--out", str(tmp_path / "g"), "--methods", "cpg=hexapod_flat_cpg", *args])
    assert info.value.code == 2 and message in capsys.readouterr().err
