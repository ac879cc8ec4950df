"""success-eval and gait-eval from the command line: checkpoints found and loaded, the files written,
the map and thrown-episode options wired through (tiny CPU setups)."""

from __future__ import annotations

import csv
import math
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
import torch
from analysis.test_curves import assert_real_png

from hexwarp.analysis.stats import read_success_records_csv
from hexwarp.experiments import success_eval
from hexwarp.experiments.__main__ import main
from hexwarp.rl.policies import checkpoint_policy

from .tiny_maps import EXPECTED_CELLS, TINY_TERRAIN, TINY_TERRAIN_ARGS

torch.set_num_threads(1)


def test_cli_success_eval_with_a_checkpoint(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The command line end to end: a saved (untrained) checkpoint is found by glob and loaded into
    an env of another size (the evaluation's 6 robots, not the 2 it was saved with)."""
    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.rl.runner import HexwarpRunner
    from hexwarp.tasks import resolve_task

    task = resolve_task("hexapod_rough", num_envs=2, env_overrides={"curriculum": False, **TINY_TERRAIN})
    run_dir = tmp_path / "logs" / "hexapod_rough" / "2026-01-01_00-00-00_seed1"
    env = HexapodEnv(task.env)
    saved = HexwarpRunner(env, task.train.rsl_rl_dict(), log_dir=None)
    saved.save(str(run_dir / "model_7.pt"))
    loaded = checkpoint_policy(str(run_dir / "model_7.pt"))(task, env)
    with torch.inference_mode():
        obs = env.get_observations()
        torch.testing.assert_close(loaded(obs), saved.get_inference_policy()(obs))

    prefix = tmp_path / "figures" / "fig7"
    argv = ["success-eval", "--methods", "cpg=hexapod_rough_cpg", "cpg_rl=hexapod_rough:*_seed1:-1",
            "--robots_per_cell", "1", "--seconds", "0.25", "--device", "cpu", "--out", str(prefix),
            "--log_root", str(tmp_path / "logs"), *TINY_TERRAIN_ARGS]
    assert main(argv) == 0
    assert "model_7.pt" in capsys.readouterr().out
    records = read_success_records_csv(prefix.with_name("fig7_records.csv"))
    assert Counter(r.method for r in records) == {"cpg": 6, "cpg_rl": 6}
    assert {(r.terrain_type, r.level) for r in records} == EXPECTED_CELLS
    with prefix.with_name("fig7.csv").open() as handle:
        table = list(csv.DictReader(handle))
    assert len(table) == 12 and sum(int(row["n"]) for row in table) == 12
    with prefix.with_name("fig7_episodes.csv").open() as handle:
        episodes = list(csv.DictReader(handle))
    assert len(episodes) == 12 and {row["outcome"] for row in episodes} <= {"success", "fell", "stalled", "thrown"}
    assert_real_png(prefix.with_suffix(".png"))
    with prefix.with_name("fig7_levels.csv").open() as handle:
        levels = list(csv.DictReader(handle))
    assert {row["method"] for row in levels} == {"cpg", "cpg_rl"} and sum(int(row["n"]) for row in levels) == 12
    # the records are the contract with `success`, which re-plots them without the simulator
    assert main(["success", "--csv", str(prefix.with_name("fig7_records.csv")), "--out", str(tmp_path / "replot")]) == 0
    assert_real_png(tmp_path / "replot.png")


def fake_evaluation(calls: list[dict[str, Any]]):
    """Stands in for the simulation: two waves episodes, one of them thrown."""
    def evaluate(task: str, method: str, **kwargs: Any) -> list[success_eval.EpisodeOutcome]:
        calls.append(kwargs)
        return [success_eval.EpisodeOutcome(method, "waves", 0, 0, True, math.nan, 1.0, 10.0, 0.3),
                success_eval.EpisodeOutcome(method, "waves", 0, 0, True, math.nan, 0.4, 412.0, 1.7)]
    return evaluate


def test_cli_success_eval_counts_a_thrown_episode_as_a_named_failure(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[dict[str, Any]] = []
    monkeypatch.setattr(success_eval, "evaluate_success_episodes", fake_evaluation(calls))
    prefix = tmp_path / "fig7"
    base = ["success-eval", "--methods", "cpg=hexapod_rough_cpg", "--robots_per_cell", "1", "--device", "cpu"]
    assert main([*base, "--out", str(prefix)]) == 0
    out = capsys.readouterr().out
    assert "1 of 2 episodes were thrown" in out and "counted as failures" in out and "('cpg', 'waves', 0)" in out
    assert calls[-1]["keep_on_block"] is True  # whole-episode blocks by default
    records = read_success_records_csv(prefix.with_name("fig7_records.csv"))
    assert [(r.success, r.outcome) for r in records] == [(True, "success"), (False, "thrown")]
    with prefix.with_name("fig7_episodes.csv").open() as handle:
        assert [(r["thrown"], r["outcome"]) for r in csv.DictReader(handle)] == [("0", "success"), ("1", "thrown")]
    with prefix.with_name("fig7.csv").open() as handle:
        (cell,) = csv.DictReader(handle)
    assert (cell["successes"], cell["n"]) == ("1", "2")
    assert main([*base, "--out", str(tmp_path / "training"), "--training_blocks"]) == 0
    assert calls[-1]["keep_on_block"] is False
    with pytest.raises(SystemExit):  # the option it replaced is gone
        main([*base, "--out", str(prefix), "--whole_episode_blocks"])


def test_cli_success_eval_reports_a_missing_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["success-eval", "--methods", "cpg_rl=hexapod_rough", "--robots_per_cell", "1",
              "--out", str(tmp_path / "x"), "--log_root", str(tmp_path), "--device", "cpu"])
    assert exit_info.value.code == 2
    assert "cpg_rl: no run with a checkpoint under" in capsys.readouterr().err


def test_cli_gait_eval_plain_cpg(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    prefix = tmp_path / "fig8_gait"
    argv = ["gait-eval", "--methods", "cpg=hexapod_flat_cpg", "--num_envs", "2", "--seconds", "0.5",
            "--warmup", "0.25", "--device", "cpu", "--out", str(prefix)]
    assert main(argv) == 0
    with prefix.with_suffix(".csv").open() as handle:
        rows = list(csv.DictReader(handle))
    duty = [float(r["value"]) for r in rows if r["metric"] == "duty_factor"]
    assert len(duty) == 6 and all(0.0 < d < 1.0 for d in duty)
    assert {r["metric"] for r in rows} >= {"duty_factor", "foot_clearance", "roll_rms", "pitch_rms", "robots",
                                           "yaw_rate_error", "path_progress"}
    assert_real_png(prefix.with_suffix(".png"))
    assert_real_png(tmp_path / "fig8_gait_diagram_cpg.png")
    with pytest.raises(SystemExit) as exit_info:
        main([*argv[:3], "cpg=hexapod_flat_cpg", *argv[3:]])
    assert exit_info.value.code == 2 and "each method name may appear once" in capsys.readouterr().err


def test_cli_evaluations_replay_a_run_with_the_env_config_it_was_trained_with(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    """No retyped --env: the checkpoint's stored config comes back, except what the evaluation decides
    (its map, the speed guard); this command's --env wins."""
    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.rl.runner import HexwarpRunner
    from hexwarp.tasks import resolve_task

    trained = {"sim.contact.foot_link_shapes": "foot", "max_base_speed": 10.0, "terrain.seed": 3,
               "curriculum": False, **TINY_TERRAIN}
    task = resolve_task("hexapod_rough", num_envs=2, env_overrides=trained)
    run_dir = tmp_path / "hexapod_rough" / "2026-01-01_00-00-00_seed1"
    HexwarpRunner(HexapodEnv(task.env), task.train.rsl_rl_dict(), log_dir=None).save(str(run_dir / "model_3.pt"))
    calls: list[dict[str, Any]] = []
    monkeypatch.setattr(success_eval, "evaluate_success_episodes", fake_evaluation(calls))
    base = ["success-eval", "--methods", "cpg_rl=hexapod_rough", "--robots_per_cell", "1", "--device", "cpu",
            "--log_root", str(tmp_path), "--out", str(tmp_path / "fig7")]
    assert main(base) == 0
    assert calls[-1]["env_overrides"] == {"sim.contact.foot_link_shapes": "foot"}
    assert "env config of its training run: sim.contact.foot_link_shapes='foot'" in capsys.readouterr().out
    assert main([*base, "--env", "sim.contact.foot_link_shapes=\"all\"", "--env", "terrain.seed=7"]) == 0
    assert calls[-1]["env_overrides"] == {"sim.contact.foot_link_shapes": "all", "terrain.seed": 7}
