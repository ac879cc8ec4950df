"""success-eval and gait-eval on tiny CPU setups: cells, counts, the failure criterion, outputs.

Every simulation here is small (<= 12 envs, <= 200 steps) because the CI machine has 2 cores.
"""

from __future__ import annotations

import csv
import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import torch

from hexwarp.experiments.__main__ import main
from hexwarp.experiments.evaluate import (
    EVAL_TERRAIN_TYPES,
    TERRAIN_LABELS,
    EvalCliError,
    MethodSpec,
    cell_assignments,
    checkpoint_policy,
    evaluate_success,
    evaluate_success_episodes,
    foot_heights,
    footprint_clearance,
    gait_metrics,
    EpisodeOutcome,
    off_block_warnings,
    on_map_border,
    whole_episode_blocks,
    parse_method_spec,
    resolve_checkpoint,
    roll_pitch,
    rollout_gait,
    slowest_speed,
    untrained_policy,
)
from hexwarp.experiments.stats import read_success_records_csv, success_table
from hexwarp.terrain import TerrainCfg, assign_column_types

from .test_curves import assert_real_png

torch.set_num_threads(1)

# 2 levels x 3 columns (one per type) of 4 m blocks; the wavelength must divide the block, and it
# is overridden first because every override is validated on its own.
TINY_TERRAIN = {
    "terrain.wave_wavelength": 4.0,
    "terrain.block_size": (4.0, 4.0),
    "terrain.num_levels": 2,
    "terrain.num_cols": 3,
    "terrain.border_size": 1.0,
}
TINY_TERRAIN_ARGS = [arg for key, value in (
    ("terrain.wave_wavelength", "4.0"), ("terrain.block_size", "[4.0,4.0]"), ("terrain.num_levels", "2"),
    ("terrain.num_cols", "3"), ("terrain.border_size", "1.0")) for arg in ("--env", f"{key}={value}")]
EXPECTED_CELLS = {(TERRAIN_LABELS[t], level) for t in EVAL_TERRAIN_TYPES for level in (0, 1)}


def tiny_col_types() -> tuple[str, ...]:
    return assign_column_types(TerrainCfg(num_levels=2, num_cols=3, block_size=(4.0, 4.0), wave_wavelength=4.0))


# ----------------------------------------------------------------------------- pure parts
def test_cell_assignments_spread_over_columns() -> None:
    col_types = ("random_uniform", "random_uniform", "wave", "slope", "slope")
    plan = cell_assignments(col_types, num_levels=3, terrain_types=("slope", "wave"), levels=(0, 2), robots_per_cell=3)
    assert len(plan) == 2 * 2 * 3
    assert Counter((a.terrain_type, a.level) for a in plan) == {(t, lv): 3 for t in ("slope", "wave") for lv in (0, 2)}
    assert [a.col for a in plan if a.terrain_type == "slope" and a.level == 0] == [3, 4, 3]  # hill, pit, hill
    assert all(col_types[a.col] == a.terrain_type for a in plan)
    with pytest.raises(ValueError, match="no 'flat' column"):
        cell_assignments(col_types, 3, ("flat",), (0,), 1)
    with pytest.raises(ValueError, match="levels"):
        cell_assignments(col_types, 3, ("wave",), (3,), 1)


def test_border_keeps_a_full_episode_on_the_map() -> None:
    from hexwarp.envs.config import CommandCfg

    cfg = TerrainCfg()
    border = on_map_border(cfg, CommandCfg(), 20.0)  # 1 m/s for 20 s from anywhere on an 8 m block
    assert border >= 20.0 + 1.0 - 4.0
    assert math.isclose(border / cfg.horizontal_scale, round(border / cfg.horizontal_scale), abs_tol=1e-6)
    assert on_map_border(cfg, CommandCfg(), 0.5) == cfg.border_size  # never shrinks the map


def test_whole_episode_blocks_hold_the_reach() -> None:
    from hexwarp.envs.config import CommandCfg

    cfg = TerrainCfg()  # 8 m blocks, 20 columns, three types
    blocks = whole_episode_blocks(cfg, CommandCfg(), 20.0, EVAL_TERRAIN_TYPES)
    side, _ = blocks["terrain.block_size"]
    assert side >= 2.0 * (1.0 * 20.0 + 1.0 + 1.0)  # top command 1 m/s for 20 s, spawn scatter, margin
    assert math.isclose(side / cfg.wave_wavelength, round(side / cfg.wave_wavelength))  # waves keep their shape
    big = TerrainCfg(block_size=(side, side), num_cols=blocks["terrain.num_cols"])  # the overrides validate
    assert Counter(assign_column_types(big)) == {"random_uniform": 2, "wave": 2, "slope": 2}
    assert whole_episode_blocks(cfg, CommandCfg(), 1.0, EVAL_TERRAIN_TYPES) == {}  # 8 m already holds 1 s
    only_waves = whole_episode_blocks(cfg, CommandCfg(), 20.0, ("wave",))
    assert Counter(assign_column_types(TerrainCfg(block_size=(side, side), num_cols=only_waves["terrain.num_cols"])))["wave"] >= 2


def test_off_block_warnings_name_the_cells_that_mix_in_neighbours() -> None:
    def outcome(method: str, terrain: str, share: float) -> EpisodeOutcome:
        return EpisodeOutcome(method, terrain, 0, 0, True, math.nan, share, 1.0, 0.3)

    outcomes = [outcome("cpg", "waves", 0.2), outcome("cpg", "waves", 0.3), outcome("cpg", "slopes", 1.0),
                outcome("cpg_rl", "waves", 0.95), outcome("cpg_rl", "waves", 0.9)]
    lines = off_block_warnings(outcomes)
    assert len(lines) == 1 and lines[0].startswith("cpg on waves") and "25%" in lines[0]
    assert off_block_warnings(outcomes, min_share=0.1) == []


def test_a_thrown_base_is_an_artefact_not_a_success() -> None:
    walking = EpisodeOutcome("cpg", "waves", 9, 2, True, math.nan, 1.0, 20.0, 0.33)
    thrown = EpisodeOutcome("cpg", "waves", 9, 3, True, math.nan, 0.3, 412.0, 1.7)
    assert not walking.thrown and thrown.thrown


def test_a_robot_that_does_not_walk_is_stalled_not_a_success() -> None:
    from hexwarp.envs.config import CommandCfg

    walked = EpisodeOutcome("cpg", "slopes", 9, 2, True, math.nan, 1.0, 17.0, 0.3, min_distance_m=8.0)
    stuck = EpisodeOutcome("cpg", "slopes", 9, 2, True, math.nan, 1.0, 0.9, 0.3, min_distance_m=8.0)
    fell = EpisodeOutcome("cpg", "slopes", 9, 2, False, 3.0, 1.0, 2.0, 0.3, min_distance_m=8.0)
    assert walked.record().success and not walked.stalled
    assert stuck.stalled and not stuck.record().success
    assert not fell.stalled and not fell.record().success
    assert slowest_speed(CommandCfg()) == pytest.approx(0.8)
    assert slowest_speed(CommandCfg(lin_vel_x=(-1.0, 1.0))) == 0.0
    assert slowest_speed(CommandCfg(lin_vel_x=(-1.0, -0.6), lin_vel_y=(0.3, 0.5))) == pytest.approx(math.hypot(0.6, 0.3))


def test_success_eval_fails_a_cpg_that_steps_in_place() -> None:
    """A stride of 0 keeps the robot up but in place: no base contact, yet not walking the block."""
    kw = dict(robots_per_cell=1, levels=[0], terrain_types=["wave"], seconds=2.0, env_overrides=TINY_TERRAIN)
    walking = evaluate_success_episodes("hexapod_rough_cpg", "cpg", **kw)
    in_place = evaluate_success_episodes("hexapod_rough_cpg", "cpg", **{
        **kw, "env_overrides": {**TINY_TERRAIN, "action.fixed_d_step": 0.0}})
    assert all(o.min_distance_m == pytest.approx(0.8) for o in walking + in_place)  # 0.5 x 0.8 m/s x 2 s
    assert all(o.success and not o.stalled and o.record().success for o in walking)
    assert all(o.success and o.stalled and not o.record().success for o in in_place)


def test_parse_method_spec() -> None:
    assert parse_method_spec("cpg=hexapod_rough_cpg") == MethodSpec("cpg", "hexapod_rough_cpg", "-1", -1)
    assert parse_method_spec("cpg_rl=hexapod_rough:*_seed2:300") == MethodSpec("cpg_rl", "hexapod_rough", "*_seed2", 300)
    for bad in ("hexapod_rough", "x=nope", "x=hexapod_rough:run:last", "=hexapod_rough"):
        with pytest.raises(EvalCliError):
            parse_method_spec(bad)


def test_resolve_checkpoint_globs_and_newest(tmp_path: Path) -> None:
    for run, models in (("2026-01-01_00-00-00_seed1", (50, 100)), ("2026-01-02_00-00-00_seed1", (50,)),
                        ("2026-01-01_00-00-00_seed2", (100,))):
        folder = tmp_path / "hexapod_rough" / run
        folder.mkdir(parents=True)
        for it in models:
            (folder / f"model_{it}.pt").touch()
    newest_seed1 = resolve_checkpoint(parse_method_spec("a=hexapod_rough:*_seed1:-1"), tmp_path)
    assert newest_seed1.endswith("2026-01-02_00-00-00_seed1/model_50.pt")
    assert resolve_checkpoint(parse_method_spec("a=hexapod_rough:2026-01-01_00-00-00_seed1:-1"), tmp_path).endswith("model_100.pt")
    assert resolve_checkpoint(parse_method_spec("cpg=hexapod_rough_cpg"), tmp_path) is None
    with pytest.raises(EvalCliError, match="matches"):
        resolve_checkpoint(parse_method_spec("a=hexapod_rough:*_seed9"), tmp_path)
    with pytest.raises(EvalCliError, match="no runs"):
        resolve_checkpoint(parse_method_spec("a=hexapod_rough_foot_rl"), tmp_path)


def test_roll_pitch_of_known_rotations() -> None:
    half = 0.5 * 0.3
    quat = torch.tensor([[math.sin(half), 0.0, 0.0, math.cos(half)], [0.0, math.sin(half), 0.0, math.cos(half)]])
    roll, pitch = roll_pitch(quat)
    torch.testing.assert_close(roll, torch.tensor([0.3, 0.0]))
    torch.testing.assert_close(pitch, torch.tensor([0.0, 0.3]))


# ----------------------------------------------------------------------------- success-eval
def test_footprint_clearance_measures_above_the_highest_ground_in_reach() -> None:
    """In a V-shaped pit the feet stand on the walls: the base is not 'high' because the point under it is low."""
    def pit(xy: torch.Tensor) -> torch.Tensor:  # 45 deg walls meeting at x = 0
        return xy[:, 0].abs()

    def flat(xy: torch.Tensor) -> torch.Tensor:
        return torch.full((xy.shape[0],), 0.5)

    base = torch.tensor([[0.0, 0.0, 0.2], [3.0, 1.0, 5.0]], dtype=torch.float64)
    torch.testing.assert_close(footprint_clearance(base, pit, radius=0.4),
                               torch.tensor([0.2 - 0.4, 5.0 - 3.4], dtype=torch.float64))
    torch.testing.assert_close(footprint_clearance(base, flat), base[:, 2] - 0.5)


def test_success_eval_counts_contact_overflow_per_episode() -> None:
    """A budget too small for six feet overflows on every step of every robot, and each episode says so."""
    tiny_budget = {**TINY_TERRAIN, "sim.nconmax": 2, "sim.njmax": 8}
    outcomes = evaluate_success_episodes("hexapod_rough_cpg", "cpg", robots_per_cell=1, seconds=0.2,
                                         env_overrides=tiny_budget, levels=[0])
    assert outcomes
    for o in outcomes:  # every step up to the end of the episode, or to the fall that ended it
        assert o.overflow_steps == round((0.2 if o.success else o.fall_time_s) / 0.005)


def test_success_eval_cells_and_counts() -> None:
    """Plain CPG in two batches (12 robots, 8 at a time) and an untrained cpg_rl actor."""
    col_types = tiny_col_types()
    cpg = evaluate_success_episodes("hexapod_rough_cpg", "cpg", robots_per_cell=2, seconds=0.5,
                                    env_overrides=TINY_TERRAIN, max_envs=8)
    cpg_rl = evaluate_success("hexapod_rough", "cpg_rl", robots_per_cell=1, seconds=0.5,
                              env_overrides=TINY_TERRAIN, make_policy=untrained_policy)
    assert Counter((o.terrain_type, o.level) for o in cpg) == {cell: 2 for cell in EXPECTED_CELLS}
    assert Counter((r.terrain_type, r.level) for r in cpg_rl) == {cell: 1 for cell in EXPECTED_CELLS}
    assert all(TERRAIN_LABELS[col_types[o.col]] == o.terrain_type for o in cpg)
    for o in cpg:
        assert 0.0 <= o.time_on_block <= 1.0 and o.distance_m >= 0.0
        assert 0.1 < o.max_height_m < 0.6 and not o.thrown  # standing ~0.2 m, spawned ~0.33 m above the ground
        assert o.overflow_steps == 0  # the default contact budget holds six feet on every block
        assert math.isnan(o.fall_time_s) == o.success
    # level 0 is flat for waves and slopes: the plain CPG walks half a second without touching down
    assert all(o.success for o in cpg if o.level == 0 and o.terrain_type != "random_uniform")
    table = success_table([o.record() for o in cpg] + cpg_rl)
    assert {(c.method, c.terrain_type, c.level) for c in table} == {(m, t, lv) for m in ("cpg", "cpg_rl")
                                                                   for t, lv in EXPECTED_CELLS}
    assert sum(c.n for c in table) == 12 + 6
    assert all(0 <= c.successes <= c.n and c.ci_lo <= c.rate <= c.ci_hi for c in table)


def test_success_fails_when_spawned_lying_on_the_ground() -> None:
    """The criterion can fail: a base spawned inside the ground touches it on the first step."""
    lying = {**TINY_TERRAIN, "robot.spawn_clearance": -0.18}  # base centre 2 cm above the ground, half-height 4 cm
    outcomes = evaluate_success_episodes("hexapod_rough_cpg", "cpg", robots_per_cell=1, levels=[0], seconds=0.1,
                                         env_overrides=lying)
    assert len(outcomes) == 3
    assert not any(o.success for o in outcomes)
    assert all(math.isclose(o.fall_time_s, 0.005) for o in outcomes)  # first policy step; later resets ignored


def test_robots_stay_on_their_block_for_the_whole_episode() -> None:
    """4 s at ~0.9 m/s: on 4 m training blocks robots walk off theirs; the enlarged blocks hold them."""
    small = {"terrain.wave_wavelength": 4.0, "terrain.num_levels": 2, "terrain.border_size": 1.0}
    kept = evaluate_success_episodes("hexapod_rough_cpg", "cpg", robots_per_cell=1, levels=[0], seconds=4.0,
                                     env_overrides=small, keep_on_block=True)
    left = evaluate_success_episodes("hexapod_rough_cpg", "cpg", robots_per_cell=1, levels=[0], seconds=4.0,
                                     env_overrides=TINY_TERRAIN)
    assert all(o.distance_m > 2.5 for o in kept + left)  # they walked farther than half a 4 m block
    assert min(o.time_on_block for o in kept) == 1.0
    assert np.mean([o.time_on_block for o in left]) < 0.9


def test_trained_task_needs_a_policy() -> None:
    with pytest.raises(ValueError, match="policy"):
        evaluate_success("hexapod_rough", "cpg_rl", robots_per_cell=1, levels=[0], terrain_types=["wave"],
                         seconds=0.05, env_overrides=TINY_TERRAIN)


def test_cli_success_eval_with_a_checkpoint(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The command line end to end: a saved (untrained) checkpoint is found by glob and loaded into
    an env of another size (the evaluation's 6 robots, not the 2 it was saved with)."""
    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.runner import HexwarpRunner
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
        assert len(list(csv.DictReader(handle))) == 12
    assert_real_png(prefix.with_suffix(".png"))
    with prefix.with_name("fig7_levels.csv").open() as handle:
        levels = list(csv.DictReader(handle))
    assert {row["method"] for row in levels} == {"cpg", "cpg_rl"} and sum(int(row["n"]) for row in levels) == 12
    # the records are the contract with `success`, which re-plots them without the simulator
    assert main(["success", "--csv", str(prefix.with_name("fig7_records.csv")), "--out", str(tmp_path / "replot")]) == 0
    assert_real_png(tmp_path / "replot.png")


def test_cli_success_eval_reports_a_missing_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["success-eval", "--methods", "cpg_rl=hexapod_rough", "--robots_per_cell", "1",
              "--out", str(tmp_path / "x"), "--log_root", str(tmp_path), "--device", "cpu"])
    assert exit_info.value.code == 2
    assert "cpg_rl: no runs under" in capsys.readouterr().err


# ----------------------------------------------------------------------------- gait-eval
def test_foot_heights_at_the_nominal_stance() -> None:
    """Right after a reset the feet hang spawn_clearance above flat ground (tibia frame + (Lt, 0, 0))."""
    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.tasks import resolve_task

    task = resolve_task("hexapod_flat_cpg", num_envs=2)
    env = HexapodEnv(task.env)
    torch.testing.assert_close(foot_heights(env), torch.full((2, 6), task.env.robot.spawn_clearance),
                               atol=2e-3, rtol=0.0)


def test_gait_eval_plain_cpg_on_flat_ground(tmp_path: Path) -> None:
    rollout = rollout_gait("hexapod_flat_cpg", "cpg", num_envs=2, seconds=1.0, warmup_s=0.0)
    assert rollout.contact.shape == (200, 2, 6) and not rollout.fell.any()
    assert -0.05 < rollout.foot_height.min() and rollout.foot_height.max() < 0.3
    metrics = gait_metrics(rollout)
    assert np.all((metrics["duty_factor"] > 0.0) & (metrics["duty_factor"] < 1.0))
    assert metrics["robots"] == 2 and metrics["fallen"] == 0
    assert 0.0 <= metrics["roll_rms"] < 0.2 and 0.0 <= metrics["pitch_rms"] < 0.2
    assert np.nanmax(metrics["foot_clearance"]) > 0.0
    # the plain CPG walks straight ahead at about the commanded 0.8-1.0 m/s, turning little
    assert rollout.command.shape == (200, 2, 3) and rollout.base_xy.shape == (200, 2, 2)
    assert 0.5 < metrics["path_progress"] < 1.5 and 0.0 <= metrics["yaw_rate_error"] < 0.5
    assert 0.5 < metrics["base_speed"] < 1.5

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
