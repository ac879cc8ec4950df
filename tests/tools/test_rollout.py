"""hexwarp.tools.rollout: one loop, observers see every step, a `done` observer can end it early."""

from __future__ import annotations

import pytest
import torch

from hexwarp.tasks import make_env
from hexwarp.tools.rollout import Observer, PlaySummary, rollout

torch.set_num_threads(1)


class Log(Observer):
    def __init__(self, stop_after: int | None = None) -> None:
        self.stop_after, self.starts, self.seen = stop_after, 0, []

    def start(self, env) -> None:
        self.starts += 1

    def observe(self, step) -> None:
        assert step.signals is step.signals, "one signals read per step, however many observers ask"
        assert torch.equal(step.fell, step.dones & ~step.time_outs)
        self.seen.append((step.index, step.dones.clone(), step.time_outs.clone(), step.signals.base_pos.clone()))

    @property
    def done(self) -> bool:
        return self.stop_after is not None and len(self.seen) >= self.stop_after


@pytest.fixture(scope="module")
def env():
    # 0.05 s episodes: time-outs (not falls) end them every 10 steps
    return make_env("hexapod_flat_cpg", device="cpu", num_envs=2, env_overrides={"sim.episode_length_s": 0.05})


def test_observers_see_every_step_and_the_policy_drives(env) -> None:
    log, summary = Log(), PlaySummary()
    calls = []

    def policy(obs):
        calls.append(obs["policy"].shape)
        return torch.zeros(env.num_envs, env.num_actions)

    assert rollout(env, policy, 25, [log, summary]) == 25
    assert log.starts == 1 and [i for i, *_ in log.seen] == list(range(25)) and len(calls) == 25
    time_outs = torch.stack([t for _, _, t, _ in log.seen])
    assert int(time_outs.sum()) == 2 * env.num_envs, "two time-outs per robot in 25 steps of 10-step episodes"
    out = summary.summary()
    assert out["steps"] == 25 and out["episodes_ended"] == 4 and out["falls"] == 0
    assert out["seconds"] == pytest.approx(25 * env.policy_dt)
    assert not torch.equal(log.seen[0][3], log.seen[5][3]), "the robots moved"


def test_a_done_observer_ends_the_rollout_early(env) -> None:
    short, summary = Log(stop_after=3), PlaySummary()
    assert rollout(env, None, 50, [short, summary]) == 3  # the only observer with a `done` flag is done
    assert summary.summary()["steps"] == 3
    assert rollout(env, None, 50, [Log(stop_after=3), Log(stop_after=7)]) == 7  # until all of them are
    assert rollout(env, None, 5, [PlaySummary()]) == 5  # no `done` flag: all the steps
    with pytest.raises(ValueError, match="steps must be >= 0"):
        rollout(env, None, -1)


class FakeEnv:
    """The rollout loop's view of an env, stepping instantly (the fake clock says how long each step took)."""

    num_envs, num_actions, device, policy_dt = 16, 8, "cpu", 0.02

    def __init__(self, clock: list[float], step_s: float) -> None:
        self.clock, self.step_s, self.steps = clock, step_s, 0

    def get_observations(self):
        return None

    def step(self, actions):
        self.clock[0] += self.step_s
        self.steps += 1
        zeros = torch.zeros(self.num_envs, dtype=torch.bool)
        return None, torch.zeros(self.num_envs), zeros, {"time_outs": zeros}


@pytest.mark.parametrize("step_s, expected_lines", [(2 ** -7, 0), (2 ** -4, 6)])  # exact in binary
def test_a_long_rollout_prints_progress_every_10_s_and_a_short_one_nothing(step_s, expected_lines) -> None:
    """16 robots x 20 s (1000 steps): at 7.8 ms a step (7.8 s in all) no line; at 62.5 ms (62.5 s) one every
    10 s (after 160, 320, ... 960 steps)."""
    from hexwarp.tools.rollout import ProgressLine

    clock, lines = [100.0], []
    env = FakeEnv(clock, step_s)
    progress = ProgressLine(1000, env.num_envs, env.policy_dt, clock=lambda: clock[0], write=lines.append)
    assert rollout(env, None, 1000, progress=progress) == 1000 and env.steps == 1000
    assert len(lines) == expected_lines
    if expected_lines:
        assert lines[0] == ("[hexwarp] rollout: 3.2 / 20.0 s simulated (16 %), 16 robots, 0.32 x real time "
                            "(256 robot-steps/s)")
        assert lines[-1].startswith("[hexwarp] rollout: 19.2 / 20.0 s simulated (96 %)")


def test_the_progress_line_is_on_by_default_and_can_be_left_out(monkeypatch, capsys) -> None:
    from types import SimpleNamespace

    from hexwarp.tools import rollout as rollout_module

    clock = [0.0]
    monkeypatch.setattr(rollout_module, "time", SimpleNamespace(monotonic=lambda: clock[0]))
    env = FakeEnv(clock, 11.0)  # 11 s a step: a line after each
    rollout_module.rollout(env, None, 3)
    assert capsys.readouterr().out.count("[hexwarp] rollout: ") == 3
    rollout_module.rollout(env, None, 3, progress=False)
    assert capsys.readouterr().out == ""


def test_a_sound_walk_has_no_warning_and_its_two_path_lengths_agree() -> None:
    walker = make_env("hexapod_flat_cpg", device="cpu", num_envs=2)
    sound = PlaySummary()
    rollout(walker, None, 150, [sound])  # 0.75 s of the plain CPG's tripod
    out = sound.summary()
    assert out["warnings"] == [] and out["nonfinite_actions"] == 0 and out["thrown_resets"] == 0
    assert out["mean_distance_m"] > 0.3, "the plain CPG walks"
    assert out["mean_distance_from_velocity_m"] == pytest.approx(out["mean_distance_m"], rel=0.1), \
        "the path from the base's positions and the one from its velocities agree on a sound walk"


def test_the_summary_names_non_finite_actions(env) -> None:
    broken = PlaySummary()
    rollout(env, lambda obs: torch.full((env.num_envs, env.num_actions), float("nan")), 4, [broken])
    out = broken.summary()
    assert out["nonfinite_actions"] == 4 * env.num_envs, "one per robot and step, counted from this play on"
    assert any("non-finite action" in w for w in out["warnings"])


@pytest.mark.parametrize(("distance", "from_velocity", "warned"), [
    (2.0, 2.1, False),  # within 20 %
    (3.0, 2.0, True),  # moved without a velocity (a pop)
    (0.3, 0.0, False),  # below the checked length: a standing robot's jitter
    (0.0, 1.0, True),  # a velocity with no motion
])
def test_play_warns_when_positions_and_velocities_disagree(distance, from_velocity, warned) -> None:
    from hexwarp.tools.rollout import play_warnings

    warnings = play_warnings({k: 0 for k in ("nonfinite_actions", "thrown_resets")}, distance, from_velocity)
    assert bool(warnings) is warned and all("from its velocities" in w for w in warnings)
    assert play_warnings({"thrown_resets": 3}, 1.0, 1.0) == [
        w for w in play_warnings({"thrown_resets": 3}, 1.0, 1.0) if "3 robots were thrown" in w] != []
