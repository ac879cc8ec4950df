"""The benchmark runs end to end on a CPU at tiny size and reports every field the GPU runs rely on."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from hexwarp.cli import CliError
from hexwarp.tasks import make_env
from hexwarp.tools import bench

POSITIVE_FIELDS = (
    "physics_steps_per_s", "physics_world_steps_per_s", "physics_ceiling_env_steps_per_s",
    "env_step_env_steps_per_s", "sim_step_env_steps_per_s", "ratio_env_to_ceiling", "train_env_steps_per_s",
    "train_s_per_iteration", "train_learn_s_per_iteration", "build_s",
)
PROFILE_FIELDS = ("ceiling", "sim_step", "env_step", "torch_observations", "torch_reset")
CONTACT_FIELDS = ("contacts_per_world_max", "contacts_per_world_mean", "nefc_per_world_max", "nefc_per_world_mean")


def _finite_number(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def test_bench_cpu_smoke(tmp_path) -> None:
    out = tmp_path / "bench.json"
    bench.main(["--device", "cpu", "--task", "hexapod_flat", "--num_envs", "2", "--steps", "3", "--repeats", "1",
                "--warmup", "2", "--train_iterations", "1", "--out", str(out)])
    report = json.loads(out.read_text())
    assert report["device"] == "cpu"
    assert len(report["results"]) == 1
    r = report["results"][0]
    assert r["task"] == "hexapod_flat" and r["num_envs"] == 2 and r["substeps"] >= 1
    for key in POSITIVE_FIELDS:
        assert _finite_number(r[key]) and r[key] > 0, f"{key} = {r[key]!r}"
    assert math.isclose(r["physics_ceiling_env_steps_per_s"], r["physics_world_steps_per_s"] / r["substeps"])
    assert math.isclose(r["ratio_env_to_ceiling"], r["env_step_env_steps_per_s"] / r["physics_ceiling_env_steps_per_s"])
    for key in PROFILE_FIELDS:
        assert _finite_number(r["profile_ms"][key]) and r["profile_ms"][key] > 0, f"profile_ms.{key}"
    assert _finite_number(r["profile_ms"]["torch_part"]) and _finite_number(r["profile_ms"]["torch_fraction"])
    c = r["contacts"]
    for key in CONTACT_FIELDS:
        assert _finite_number(c[key]) and c[key] >= 0, f"contacts.{key}"
    assert c["contacts_per_world_max"] >= 1, "robots standing on the ground have foot contacts"
    assert c["contacts_per_world_max"] >= c["contacts_per_world_mean"]
    assert c["nconmax"] > 0 and c["njmax"] > 0 and c["overflow_world_steps"] >= 0
    assert _finite_number(r["memory"]["bytes_per_env"]) and r["memory"]["bytes_per_env"] >= 0
    assert r["host_syncs_per_env_step"] is None  # only counted on CUDA
    assert "hexapod_flat" in bench.format_table(report["results"])


def test_seeds_together_trains_one_learner_per_group_on_the_wide_env(tmp_path, monkeypatch, capsys) -> None:
    """--seeds_together G: the row is the env of G x N robots, trained by G learners, one update each per iteration."""
    from hexwarp.rl.ppo import FastPPO

    updates: list[int] = []
    launch = FastPPO.launch_update  # what every update of a FastPPO learner queues, alone or in a group

    def counted(self, *args, **kwargs):
        updates.append(id(self))
        return launch(self, *args, **kwargs)

    monkeypatch.setattr(FastPPO, "launch_update", counted)
    out = tmp_path / "bench.json"
    bench.main(["--device", "cpu", "--task", "hexapod_flat", "--num_envs", "2", "--steps", "2", "--repeats", "1",
                "--warmup", "2", "--train_iterations", "1", "--seeds_together", "3", "--out", str(out)])
    (row,) = json.loads(out.read_text())["results"]
    assert row["num_envs"] == 6 and row["train_seeds"] == 3
    assert len(updates) == 2 * 3 and len(set(updates)) == 3  # warm-up + 1 timed iteration, 3 learners
    assert _finite_number(row["train_env_steps_per_s"]) and row["train_env_steps_per_s"] > 0
    with pytest.raises(SystemExit) as caught:
        bench.main(["--device", "cpu", "--seeds_together", "0", "--out", str(out)])
    assert caught.value.code == 2 and "argument --seeds_together: expected an integer >= 1, got 0" in capsys.readouterr().err


def test_the_overlap_probe_times_the_env_steps_the_update_and_both(tmp_path, capsys) -> None:
    out = tmp_path / "bench.json"
    bench.main(["--device", "cpu", "--task", "hexapod_flat", "--num_envs", "2", "--steps", "2", "--repeats", "1",
                "--warmup", "2", "--train_iterations", "1", "--seeds_together", "2", "--overlap_probe", "--out", str(out)])
    (row,) = json.loads(out.read_text())["results"]
    probe = row["overlap"]
    assert probe["concurrent"] is False and probe["env_steps"] == 24  # a CPU queues nothing beside anything
    for key in ("env_s", "update_s", "both_s", "serial_over_both"):
        assert _finite_number(probe[key]) and probe[key] > 0, f"overlap.{key} = {probe[key]!r}"
    assert "overlap: 24 env steps" in capsys.readouterr().out
    with pytest.raises(CliError, match="--overlap_probe needs --train_iterations >= 1"):
        bench.main(["--device", "cpu", "--train_iterations", "0", "--overlap_probe", "--out", str(out)])


def test_pipelined_halves_are_trained_in_turn_and_queued_beside_each_other(tmp_path, capsys) -> None:
    out = tmp_path / "bench.json"
    bench.main(["--device", "cpu", "--task", "hexapod_flat", "--num_envs", "2", "--steps", "2", "--repeats", "1",
                "--warmup", "2", "--train_iterations", "1", "--seeds_together", "3", "--pipeline", "--out", str(out)])
    (row,) = json.loads(out.read_text())["results"]
    assert row["pipeline_halves"] == [2, 1] and row["pipeline_iterations"] == 1
    for key in ("pipeline_in_turn_env_steps_per_s", "pipeline_queued_beside_env_steps_per_s",
                "pipeline_in_turn_s_per_iteration", "pipeline_queued_beside_s_per_iteration"):
        assert _finite_number(row[key]) and row[key] > 0, f"{key} = {row[key]!r}"
    assert "pipelined halves: in turn" in capsys.readouterr().out
    with pytest.raises(CliError, match="--pipeline needs --seeds_together >= 2 and --train_iterations >= 1"):
        bench.main(["--device", "cpu", "--pipeline", "--out", str(out)])


def test_contact_meter_matches_solver_contact_list() -> None:
    """Per-world counts from the device-side meter equal a NumPy count over the solver's contact list."""
    torch.set_num_threads(1)
    env = make_env("hexapod_flat", device="cpu", num_envs=3, seed=2)
    meter = bench.ContactMeter(env)
    actions = torch.zeros(env.num_envs, env.num_actions)
    expected_max = np.zeros(env.num_envs)
    data = env.sim.solver.mjw_data
    iterations, slowest = np.zeros(env.num_envs), 0.0
    for _ in range(4):
        env.step(actions)
        meter.sample()
        nacon = int(data.nacon.numpy()[0])
        per_world = np.bincount(data.contact.worldid.numpy()[:nacon], minlength=env.num_envs)
        expected_max = np.maximum(expected_max, per_world)
        np.testing.assert_array_equal(meter.nefc_max.numpy() >= data.nefc.numpy(), True)
        iterations += data.solver_niter.numpy()
        slowest += data.solver_niter.numpy().max()
    np.testing.assert_array_equal(meter.contact_max.numpy(), expected_max)
    summary = meter.summary()
    assert summary["samples"] == 4 and summary["contacts_per_world_max"] == expected_max.max()
    assert iterations.min() >= 4, "standing robots' feet are in contact: every step iterates the solver"
    assert summary["solver_iterations_mean"] == iterations.mean() / 4
    assert summary["solver_iterations_slowest_world_mean"] == slowest / 4


def test_parse_overrides() -> None:
    assert bench.parse_overrides(["sim.nconmax=64", "cpg.phases=[0, 1, 0, 1, 0, 1]", "task=x"]) == {
        "sim.nconmax": 64, "cpg.phases": (0, 1, 0, 1, 0, 1), "task": "x"}


def test_kernel_timings_are_summed_per_name_and_ranked() -> None:
    from types import SimpleNamespace as T

    results = [T(name="collide", elapsed=3.0), T(name="solve", elapsed=1.0), T(name="collide", elapsed=3.0),
               T(name="sensor", elapsed=0.5), T(name="fk", elapsed=0.5)]
    profile = bench.summarize_kernel_timings(results, policy_steps=2, top=2)
    assert profile["kernel_ms_per_policy_step"] == 4.0 and profile["launches_per_policy_step"] == 2.5
    names = [k["name"] for k in profile["kernels"]]
    assert names == ["collide", "solve", "2 other kernels"]
    collide, solve, rest = profile["kernels"]
    assert (collide["ms_per_policy_step"], collide["launches_per_policy_step"], collide["share"]) == (3.0, 1.0, 0.75)
    assert rest["ms_per_policy_step"] == 0.5 and math.isclose(sum(k["share"] for k in profile["kernels"]), 1.0)
    assert "collide" in bench.format_kernel_profile(profile)


def test_a_bad_task_or_size_anywhere_in_the_lists_stops_before_the_first_measurement(tmp_path, monkeypatch) -> None:

    def measured(*args, **kwargs):
        raise AssertionError("nothing is measured before every (task, N) resolves")

    monkeypatch.setattr(bench, "bench_one", measured)
    out = tmp_path / "b.json"
    for argv, words in ((["--task", "hexapod_flat", "hexapod_nope"], "unknown task 'hexapod_nope'"),
                        (["--num_envs", "2", "2000000"], "num_envs = 2000000"),
                        (["--agent", "fast=1"], "no field 'fast'")):
        with pytest.raises(CliError, match=words):
            bench.main(["--device", "cpu", "--num_envs", "2", "--out", str(out), *argv])
    with pytest.raises(SystemExit):  # a size below one: argparse's error (tests/tools/test_measure_checks.py)
        bench.main(["--device", "cpu", "--num_envs", "2", "0", "--out", str(out)])
    assert not out.exists()
