"""Each reward term against a hand-computed case, and the scaling by scale × dt."""

from __future__ import annotations

import math

import pytest
import torch

from hexwarp.envs.config import JOINT_TERMS, REWARD1, REWARD2, REWARD_TERM_NAMES, RewardCfg
from hexwarp.envs.rewards import REWARD_TERMS, RewardInputs, compute_rewards


def _inputs(**kw) -> RewardInputs:
    n = 2
    base = dict(
        base_lin_vel=torch.zeros(n, 3), base_ang_vel=torch.zeros(n, 3), commands=torch.zeros(n, 3),
        joint_pos=torch.zeros(n, 18), joint_vel=torch.zeros(n, 18), joint_acc=torch.zeros(n, 18),
        torques=torch.zeros(n, 18), actions=torch.zeros(n, 8), last_actions=torch.zeros(n, 8),
        collision_contacts=torch.zeros(n, 13, dtype=torch.bool), first_contact=torch.zeros(n, 6, dtype=torch.bool),
        last_air_time=torch.zeros(n, 6),
        joint_masks={t: torch.ones(18) for t in ("hip_rotation", "joint_vel", "joint_acc", "torques")},
        tracking_sigma=0.25, air_time_target=0.5)
    base.update(kw)
    return RewardInputs(**base)


def test_tracking_terms_are_the_papers_kernel():
    d = _inputs(base_lin_vel=torch.tensor([[0.5, 0.1, 0.0], [1.0, 0.0, 0.0]]),
                commands=torch.tensor([[1.0, 0.0, 0.2], [1.0, 0.0, 0.0]]),
                base_ang_vel=torch.tensor([[0.0, 0.0, -0.3], [0.0, 0.0, 0.0]]))
    lin = REWARD_TERMS["tracking_lin_vel"](d)
    assert lin[0].item() == pytest.approx(math.exp(-(0.25 + 0.01) / 0.25), rel=1e-6)
    assert lin[1].item() == pytest.approx(1.0)
    ang = REWARD_TERMS["tracking_ang_vel"](d)
    assert ang[0].item() == pytest.approx(math.exp(-0.25 / 0.25), rel=1e-6)


def test_penalties_on_hand_made_numbers():
    coxa = torch.zeros(18)
    coxa[0::3] = 1.0
    jp = torch.zeros(2, 18)
    jp[0, 0], jp[0, 1] = 0.3, 0.7  # coxa of RF counts, femur does not
    d = _inputs(base_lin_vel=torch.tensor([[0.0, 0.0, 0.2], [0.0, 0.0, 0.0]]),
                base_ang_vel=torch.tensor([[0.1, -0.2, 5.0], [0.0, 0.0, 0.0]]),
                joint_pos=jp, joint_vel=torch.full((2, 18), 2.0), joint_acc=torch.full((2, 18), 10.0),
                torques=torch.full((2, 18), 3.0), actions=torch.ones(2, 8), last_actions=torch.zeros(2, 8),
                joint_masks={"hip_rotation": coxa, "joint_vel": torch.ones(18), "joint_acc": torch.ones(18),
                             "torques": torch.ones(18)})
    assert REWARD_TERMS["lin_vel_z"](d)[0].item() == pytest.approx(0.04)
    assert REWARD_TERMS["ang_vel_xy"](d)[0].item() == pytest.approx(0.05)
    assert REWARD_TERMS["hip_rotation"](d)[0].item() == pytest.approx(0.09)
    assert REWARD_TERMS["joint_vel"](d)[0].item() == pytest.approx(72.0)
    assert REWARD_TERMS["joint_acc"](d)[0].item() == pytest.approx(1800.0)
    assert REWARD_TERMS["torques"](d)[0].item() == pytest.approx(162.0)
    assert REWARD_TERMS["action_rate"](d)[0].item() == pytest.approx(8.0)


def test_collision_counts_touching_bodies_and_air_time_rewards_touchdowns():
    coll = torch.zeros(2, 13, dtype=torch.bool)
    coll[0, [0, 3, 4]] = True
    first = torch.zeros(2, 6, dtype=torch.bool)
    first[0, [1, 2]] = True
    air = torch.zeros(2, 6)
    air[0, 1], air[0, 2], air[0, 3] = 0.7, 0.4, 9.0  # leg 3 did not touch down: ignored
    cmd = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    d = _inputs(collision_contacts=coll, first_contact=first, last_air_time=air, commands=cmd)
    assert REWARD_TERMS["collision"](d).tolist() == [3.0, 0.0]
    assert REWARD_TERMS["feet_air_time"](d)[0].item() == pytest.approx(0.2 - 0.1)
    d_still = _inputs(collision_contacts=coll, first_contact=first, last_air_time=air, commands=torch.zeros(2, 3))
    assert REWARD_TERMS["feet_air_time"](d_still)[0].item() == 0.0


def test_compute_rewards_scales_by_scale_and_dt_and_returns_every_term():
    d = _inputs(commands=torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    total, parts = compute_rewards(d, REWARD1, dt=0.005)
    assert set(parts) == {n for n, _ in REWARD1} and len(REWARD1) == 11
    expected_lin = math.exp(-1.0 / 0.25) * 4.0 * 0.005
    assert parts["tracking_lin_vel"][0].item() == pytest.approx(expected_lin, rel=1e-6)
    assert total[0].item() == pytest.approx(sum(p[0].item() for p in parts.values()), rel=1e-6)
    _, parts2 = compute_rewards(d, REWARD2, dt=0.005)
    assert set(parts2) == {"tracking_lin_vel", "tracking_ang_vel", "torques", "collision"}


def test_only_positive_clips_the_total_at_zero_but_not_the_logged_terms():
    # env 0 tracks its command (total > 0); env 1 bounces at 3 m/s (lin_vel_z: -9 outweighs the tracking 5)
    d = _inputs(base_lin_vel=torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, 3.0]]))
    total, parts = compute_rewards(d, REWARD1, dt=0.005)
    assert total[0].item() > 0 > total[1].item()
    clipped, clipped_parts = compute_rewards(d, REWARD1, dt=0.005, only_positive=True)
    assert clipped[0].item() == pytest.approx(total[0].item()) and clipped[1].item() == 0.0
    assert all(torch.equal(parts[n], clipped_parts[n]) for n in parts)


def test_unknown_reward_term_is_rejected_at_build_time_listing_valid_ones():
    with pytest.raises(ValueError, match="unknown reward terms.*tracking_lin_vel"):
        RewardCfg(terms=(("trackin_lin_vel", 1.0),))
    with pytest.raises(ValueError, match="joint_sets"):
        RewardCfg(joint_sets=(("joint_vel", "knees"),))


PAPER_TASKS = [f"hexapod_{g}{m}{r}" for g in ("flat", "rough") for m in ("", "_foot_rl", "_cpg")
               for r in ("", "_reward2") if not (m == "_cpg" and r)]
# what RewardCfg.joint_sets was before `rewards.joints`: every full checkpoint of that time stores it
ALL_JOINTS_TABLE = (("hip_rotation", "coxa"), ("joint_vel", "all"), ("joint_acc", "all"), ("torques", "all"))


@pytest.mark.parametrize("name", PAPER_TASKS)
def test_paper_tasks_use_table_one_joint_sets_and_all_joints_is_an_option(name):
    from hexwarp.tasks import TASKS, resolve_task

    rewards = TASKS[name].env.rewards
    assert {t: rewards.joint_set(t) for t in ("hip_rotation", "joint_vel", "joint_acc", "torques")} == {
        "hip_rotation": "coxa", "joint_vel": "coxa", "joint_acc": "coxa", "torques": "all"}
    rewards = resolve_task(name, env_overrides={"rewards.joints": "all"}).env.rewards
    assert {t: rewards.joint_set(t) for t in ("hip_rotation", "joint_vel", "joint_acc", "torques")} == {
        "hip_rotation": "coxa", "joint_vel": "all", "joint_acc": "all", "torques": "all"}


def test_paper_env_penalises_only_hip_velocity_and_acceleration_the_all_joints_option_all_18():
    """Built envs: motion of the femur and tibia joints costs nothing under Table I, and all 18 joints
    count under `rewards.joints=all`; the hip (coxa) joints count under both."""
    from hexwarp.tasks import make_env

    legs = torch.zeros(2, 18)
    legs[:, 1::3], legs[:, 2::3] = 2.0, 3.0  # femur and tibia only
    hips = torch.zeros(2, 18)
    hips[:, 0::3] = 1.5
    terms = (("joint_vel", -0.001), ("joint_acc", -2.5e-7))
    for joints, n_joints in (("coxa", 6), ("all", 18)):
        env = make_env("hexapod_flat", num_envs=2, env_overrides={"rewards.joints": joints})
        masks = env.joint_masks
        assert [int(masks[t].sum()) for t in ("joint_vel", "joint_acc")] == [n_joints, n_joints]
        assert int(masks["hip_rotation"].sum()) == 6 and int(masks["torques"].sum()) == 18
        _, on_legs = compute_rewards(_inputs(joint_vel=legs, joint_acc=100 * legs, joint_masks=masks), terms, 0.005)
        _, on_hips = compute_rewards(_inputs(joint_vel=hips, joint_acc=100 * hips, joint_masks=masks), terms, 0.005)
        leg_cost = {"coxa": 0.0, "all": 6 * (4.0 + 9.0)}[joints]
        assert on_legs["joint_vel"][0].item() == pytest.approx(-0.001 * 0.005 * leg_cost, rel=1e-5, abs=1e-12)
        assert on_legs["joint_acc"][0].item() == pytest.approx(-2.5e-7 * 0.005 * 1e4 * leg_cost, rel=1e-5, abs=1e-12)
        assert on_hips["joint_vel"][0].item() == pytest.approx(-0.001 * 0.005 * 6 * 2.25)


def test_configs_stored_before_the_option_replay_with_all_joints():
    """A checkpoint's env config from before `rewards.joints` lists all four joint terms, so restoring it
    gives back the all-joints penalties it was trained with, whatever the new default."""
    from hexwarp.cli import restore_config
    from hexwarp.envs.config import EnvCfg, to_dict
    from hexwarp.tasks import get_task

    stored = to_dict(EnvCfg())
    stored["rewards"] = {k: v for k, v in stored["rewards"].items() if k != "joints"}
    stored["rewards"]["joint_sets"] = [list(p) for p in ALL_JOINTS_TABLE]  # as JSON stores it
    rewards = restore_config(get_task("hexapod_rough").env, stored).rewards
    assert [rewards.joint_set(t) for t in ("hip_rotation", "joint_vel", "joint_acc", "torques")] == [
        "coxa", "all", "all", "all"]


def test_joint_sets_name_only_joint_terms_and_joints_only_joint_sets():
    with pytest.raises(ValueError, match=r"^rewards.joint_sets: \['collision'\] sum over no joints"):
        RewardCfg(joint_sets=(("collision", "all"),))
    with pytest.raises(ValueError, match=r"^rewards.joint_sets: \['joint_vel'\] named more than once"):
        RewardCfg(joint_sets=(("joint_vel", "tibia"), ("torques", "all"), ("joint_vel", "coxa")))
    with pytest.raises(ValueError, match=r"^rewards.joints = 'hip': must be one of"):
        RewardCfg(joints="hip")


def test_the_configs_reward_names_are_the_registrys():
    """RewardCfg checks names against REWARD_TERM_NAMES (no torch): the same names as the registry, in order."""
    assert REWARD_TERM_NAMES == tuple(REWARD_TERMS)
    assert set(JOINT_TERMS) <= set(REWARD_TERMS)
