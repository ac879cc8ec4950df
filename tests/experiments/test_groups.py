"""Several seeds in one training process (the protocol's --seeds_together G): which seeds go together,
their commands, how the plan prices them, and how the protocol runs them (a fake train.py: no training)."""

from __future__ import annotations

import json
import sys
import textwrap
from pathlib import Path

import pytest

from hexwarp.experiments import protocol
from hexwarp.experiments.groups import SeedGroup, group_trainings, seed_progress
from hexwarp.experiments.protocol import TrainingRun, build_protocol, has_finished_run, make_scale
from hexwarp.rl.checkpoints import find_group_checkpoints

STEPS = 24  # TrainCfg's num_steps_per_env


def _runs(seeds: tuple[int, ...], iterations: int = 10, ground: str = "rough") -> list[TrainingRun]:
    return [TrainingRun("cpg_rl", "reward1", ground, seed, iterations) for seed in seeds]


def _save(log_root: Path, task: str, folder: str, *names: str) -> Path:
    """A fake run folder holding empty checkpoint files ``names``."""
    run_dir = log_root / task / folder
    run_dir.mkdir(parents=True, exist_ok=True)
    for name in names:
        (run_dir / name).touch()
    return run_dir


def _pending(log_root: Path, runs: list[TrainingRun]) -> list[TrainingRun]:
    return [run for run in runs if not has_finished_run(str(log_root), run)]


# ------------------------------------------------------------------------- grouping
def test_seeds_go_together_by_progress_and_finished_ones_not_at_all(tmp_path: Path) -> None:
    runs = _runs((1, 2, 3, 4, 5, 6))
    for seed in (1, 2):
        _save(tmp_path, "hexapod_rough", f"2026-01-01_00-00-00_seed{seed}", "model_0.pt", "model_4.pt")
    _save(tmp_path, "hexapod_rough", "2026-01-01_00-00-00_seed3", "model_0.pt", "model_4.pt")
    _save(tmp_path, "hexapod_rough", "2026-01-02_00-00-00_seed3", "model_6_interrupted.pt")  # a resume, further on
    _save(tmp_path, "hexapod_rough", "2026-01-01_00-00-00_seed4", "model_9.pt")  # finished (10 iterations)
    _save(tmp_path, "hexapod_rough", "2026-01-01_00-00-00_seed5")  # a start that saved nothing: fresh
    _save(tmp_path, "hexapod_rough", "2026-01-01_00-00-00_seed16", "model_4.pt")  # another seed's folder
    assert [seed_progress(str(tmp_path), run) for run in runs] == [4, 4, 6, 9, None, None]

    groups = group_trainings(_pending(tmp_path, runs), str(tmp_path), 4)
    assert [(g.seeds, g.progress, g.iterations_left) for g in groups] == [
        ((1, 2), 4, 5), ((3,), 6, 3), ((5, 6), None, 10)]  # seed 4 finished: in no group
    assert [g.label for g in groups] == ["seed1-2", "seed3", "seed5-6"]
    # chunks of up to G, by seed; the tasks in the order given
    fresh = _runs((4, 2, 1, 3, 5), ground="flat") + _runs((2, 1))
    chunks = group_trainings(fresh, str(tmp_path / "empty"), 2)
    assert [(g.task, g.seeds) for g in chunks] == [("hexapod_flat", (1, 2)), ("hexapod_flat", (3, 4)),
                                                    ("hexapod_flat", (5,)), ("hexapod_rough", (1, 2))]
    assert [g.seeds for g in group_trainings(fresh[:5], str(tmp_path / "empty"), 1)] == [(1,), (2,), (3,), (4,), (5,)]
    with pytest.raises(ValueError, match="--seeds_together must be >= 1, got 0"):
        group_trainings(fresh, str(tmp_path), 0)


def test_a_group_command_is_the_one_seed_command_with_all_its_seeds(tmp_path: Path) -> None:
    scale = make_scale(4, 10, env=("sim.dt=0.0005", "sim.substeps=10"), agent=("matmul_precision=tf32",))
    runs = protocol.training_runs(scale, ["foot_rl"], ["reward1"], ["rough"])
    group = SeedGroup(tuple(runs[:3]), None)
    argv = group.argv("py", "L", 8, "cpu")
    one = runs[0].argv("py", "L", 8, "cpu")
    assert argv[:7] == ["py", "-m", "hexwarp.train", "--task", "hexapod_rough_foot_rl", "--seeds", "1"]
    assert argv[5:9] == ["--seeds", "1", "2", "3"] and "--seed" not in argv and "--run_name" not in argv
    assert [a for a in argv if a not in ("--seeds", "2", "3")] == [
        a for a in one if a not in ("--seed", "--run_name", "seed1")]  # the rest as one seed's, overrides too
    assert argv[argv.index("--max_iterations") + 1] == "10" and argv[-2:] == ["--agent", "matmul_precision=tf32"]
    assert group.resume_argv(argv, str(tmp_path)) is None  # nothing saved yet: the fresh command runs
    assert group.command("py", str(tmp_path), 8, "cpu") == group.argv("py", str(tmp_path), 8, "cpu")
    piped = group.argv("py", "L", 8, "cpu", pipeline=True)
    assert piped[5:10] == ["--seeds", "1", "2", "3", "--pipeline"] and [a for a in piped if a != "--pipeline"] == argv
    assert "--pipeline" not in SeedGroup(tuple(runs[:1]), None).argv("py", "L", 8, "cpu", pipeline=True)


def test_the_protocol_passes_pipeline_to_every_group_and_refuses_it_without_groups(
        capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["--dry_run", "--concurrent", "1", "--seeds", "4", "--iterations", "5", "--grounds", "flat",
            "--rewards", "reward1", "--methods", "cpg_rl", "foot_rl"]
    assert protocol.main([*argv, "--pipeline"]) == 0
    commands = [line for line in capsys.readouterr().out.splitlines() if "hexwarp.train" in line]
    assert len(commands) == 2 and all("--seeds 1 2 3 4 --pipeline --max_iterations 5" in c for c in commands)
    with pytest.raises(SystemExit):
        protocol.main([*argv, "--pipeline", "--seeds_together", "1"])
    assert "--pipeline needs --seeds_together >= 2 (got 1)" in capsys.readouterr().err


def test_a_group_resumes_from_the_iteration_all_its_seeds_saved_as_train_py_does(tmp_path: Path) -> None:
    runs = _runs((1, 2, 3), iterations=300)
    for seed in (1, 2, 3):
        _save(tmp_path, "hexapod_rough", f"2026-01-01_00-00-00_seed{seed}", "model_0.pt", "model_200.pt")
        _save(tmp_path, "hexapod_rough", f"2026-01-02_00-00-00_seed{seed}", "model_249_interrupted.pt")
    (group,) = group_trainings(runs, str(tmp_path), 4)
    assert group.seeds == (1, 2, 3) and group.progress == 249
    fresh = group.argv("py", str(tmp_path), None, None)
    resumed = group.resume_argv(fresh, str(tmp_path))
    assert resumed == [*fresh[:fresh.index("--max_iterations") + 1], "50", *fresh[fresh.index("--max_iterations") + 2:],
                       "--resume"]  # 250..299 left; --load_run / --checkpoint stay train.py's -1
    assert find_group_checkpoints(tmp_path / "hexapod_rough", ["seed1", "seed2", "seed3"])[0] == 249
    # a save that a crash cut short: seed 3 one checkpoint ahead goes into a group of its own
    _save(tmp_path, "hexapod_rough", "2026-01-02_00-00-00_seed3", "model_260.pt")
    first, second = group_trainings(runs, str(tmp_path), 4)
    assert (first.seeds, first.progress, second.seeds, second.progress) == ((1, 2), 249, (3,), 260)
    alone = second.command("py", str(tmp_path), None, None)
    at = alone.index("--seeds")
    assert alone[at:at + 4] == ["--seeds", "3", "--max_iterations", "39"]  # 261..299
    assert alone[-1] == "--resume"
    # train.py would put all three back to their common 249: the same count the protocol gives a forced group
    forced = SeedGroup(tuple(runs), 249).resume_argv(fresh, str(tmp_path))
    assert forced == resumed


def test_steps_list_one_command_per_group_and_skip_finished_seeds(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    _save(logs, "hexapod_flat", "2026-01-01_00-00-00_seed2", "model_9.pt")  # finished
    plan = build_protocol(make_scale(3, 10), grounds=["flat"], rewards=["reward1"], log_root=str(logs), python="py",
                          seeds_together=4)
    assert plan.seeds_together == 3  # clamped to the scale's seeds
    trains = [s for s in plan.steps() if s.kind == "train"]
    assert [(s.label, s.group.seeds) for s in trains] == [("train hexapod_flat seed1-3", (1, 3)),
                                                          ("train hexapod_flat_foot_rl seed1-2-3", (1, 2, 3))]
    assert " ".join(trains[0].argv).startswith("py -m hexwarp.train --task hexapod_flat --seeds 1 3 "
                                               "--max_iterations 10 ")
    assert protocol.group_log(str(logs), trains[0].group) == logs / "protocol" / "hexapod_flat_seed1-3.log"
    one = build_protocol(make_scale(3, 10), grounds=["flat"], rewards=["reward1"], log_root=str(logs), python="py")
    assert len([s for s in one.steps() if s.kind == "train"]) == 6 and all(s.group is None for s in one.steps())


# ------------------------------------------------------------------------- pricing
def _bench(path: Path, rows: list[tuple[int, float, int | None]], sim: dict, card: str = "Card") -> Path:
    """A bench JSON of hexapod_flat rows (envs of the process, aggregate rate, train_seeds or None: one seed)."""
    results = [{"task": "hexapod_flat", "num_envs": n, "sim_cfg": sim, "train_env_steps_per_s": rate,
                "memory": {"device_bytes_per_env": 1e6}, **({} if seeds is None else {"train_seeds": seeds})}
               for n, rate, seeds in rows]
    path.write_text(json.dumps({"device": card, "results": results}))
    return path


@pytest.fixture()
def flat_sim() -> dict:
    from hexwarp.envs.config import to_dict
    from hexwarp.tasks import resolve_task

    return to_dict(resolve_task("hexapod_flat", num_envs=4).env.sim)


def _plan(tmp_path: Path, seeds: int, together: int) -> protocol.Protocol:
    return build_protocol(make_scale(seeds, 3, num_envs=4), methods=["cpg_rl"], rewards=["reward1"], grounds=["flat"],
                          log_root=str(tmp_path / "logs"), seeds_together=together)


def test_a_group_is_priced_by_group_rows_only_and_one_seed_by_one_seed_rows_only(tmp_path: Path,
                                                                                flat_sim: dict) -> None:
    rates = tmp_path / "perf"
    rates.mkdir()
    _bench(rates / "bench_one_2026-01-01.json", [(4, 1.0, None), (8, 1.5, None)], flat_sim)
    _bench(rates / "bench_two_2026-01-02.json", [(8, 3.0, 2), (16, 4.0, 2), (4, 9.0, 2)], flat_sim)  # newer, faster
    measurements = protocol.load_measurements([rates])
    assert {(m.num_envs, m.seeds) for m in measurements} == {(4, 1), (8, 1), (8, 2), (16, 2), (4, 2)}

    one = protocol.plan_rows(_plan(tmp_path, 2, 1), measurements, "card")
    assert [(r.rate.source, r.rate.train_rate, r.group) for r in one] == [("bench_one_2026-01-01.json", 1.0, ())] * 2
    assert protocol.concurrent_hours(one, measurements, 2, "card") == pytest.approx(2 * 3 * STEPS * 4 / 1.5 / 3600)

    two = protocol.plan_rows(_plan(tmp_path, 2, 2), measurements, "card")
    assert [(r.rate.source, r.rate.num_envs, r.group) for r in two] == [("bench_two_2026-01-02.json", 8, (1, 2))] * 2
    assert sum(r.hours for r in two) == pytest.approx(2 * 3 * STEPS * 4 / 3.0 / 3600)  # the group's wall time
    assert protocol.concurrent_hours(two, measurements, 2, "card") == pytest.approx(2 * 3 * STEPS * 4 / 4.0 / 3600)
    assert protocol.process_bytes(two) == [2 * one[0].bytes]  # one process, G x one training's memory
    assert protocol.process_bytes(one) == [one[0].bytes] * 2

    only_one_seed = protocol.load_measurements([rates / "bench_one_2026-01-01.json"])
    assert all(r.rate is None for r in protocol.plan_rows(_plan(tmp_path, 2, 2), only_one_seed, "card"))
    only_groups = protocol.load_measurements([rates / "bench_two_2026-01-02.json"])
    assert all(r.rate is None for r in protocol.plan_rows(_plan(tmp_path, 2, 1), only_groups, "card"))
    # a lone seed of a group plan (3 seeds, G = 2: seeds 1-2 and 3) is one seed: a one-seed row prices it
    mixed = protocol.plan_rows(_plan(tmp_path, 3, 2), measurements, "card")
    assert [(r.group, r.rate.seeds) for r in mixed] == [((1, 2), 2), ((1, 2), 2), ((3,), 1)]


def test_the_dry_run_prints_the_groups_wall_time_and_how_to_measure_a_missing_rate(
        tmp_path: Path, flat_sim: dict, capsys: pytest.CaptureFixture[str]) -> None:
    rates = tmp_path / "perf"
    rates.mkdir()
    _bench(rates / "bench_groups_2026-01-01.json", [(8, 0.4, 2)], flat_sim, card="Test Card")
    logs = tmp_path / "logs"
    _save(logs, "hexapod_flat", "2026-01-01_00-00-00_seed3", "model_0.pt")  # seed 3: 2 of 3 iterations left
    _save(logs, "hexapod_flat", "2026-01-01_00-00-00_seed4", "model_0.pt")  # seed 4 too
    argv = ["--dry_run", "--concurrent", "1", "--rates", str(rates), "--card", "test", "--num_envs", "4",
            "--iterations", "3", "--seeds", "5", "--methods", "cpg_rl", "--rewards", "reward1", "--grounds", "flat",
            "--log_root", str(logs), "--seeds_together", "2"]
    assert protocol.main(argv) == 0
    out = capsys.readouterr().out
    per_seed = STEPS * 4  # policy steps per iteration of one seed's 4 envs
    fresh, resumed = 3 * per_seed / 0.4 / 3600, 2 * per_seed / 0.4 / 3600  # each seed's share of its group
    assert "5 to run in 3 processes of up to 2 seeds each (--seeds_together 2)" in out
    assert f"{fresh:.3f}  group seed1-2: bench_groups_2026-01-01.json (Test Card)" in out
    assert f"{resumed:.3f}  group seed3-4: bench_groups_2026-01-01.json (Test Card)" in out
    assert "-       -  no measured rate for this task, envs and settings" in out  # seed 5 alone: no one-seed row
    assert f"total: {2 * fresh + 2 * resumed:.2f} h of wall time for the 4 trainings with a measured rate, " \
           f"2 processes run one after the other" in out
    assert "not in the total: 1 trainings without a measured rate; measure them with " \
           "hexwarp bench --task hexapod_flat --num_envs 4\n" in out
    commands = [line for line in out.splitlines() if " hexwarp.train " in line]
    assert [c.split("--seeds ")[1].split(" --")[0] for c in commands] == ["1 2", "3 4", "5"]
    assert commands[1].endswith("--max_iterations 2 --log_root " + str(logs) + " --headless --num_envs 4 --resume")

    (rates / "bench_groups_2026-01-01.json").unlink()
    _bench(rates / "bench_plain_2026-01-01.json", [(4, 1.0, None), (8, 1.0, None)], flat_sim, card="Test Card")
    assert protocol.main(argv) == 0  # seed 5 alone is one seed: priced now; seeds 1-2 and 3-4 are not
    out = capsys.readouterr().out
    assert f"{3 * per_seed / 1.0 / 3600:.3f}  group seed5: bench_plain_2026-01-01.json (Test Card)" in out
    assert "not in the total: 4 trainings without a measured rate; measure them with " \
           "hexwarp bench --task hexapod_flat --num_envs 4 --seeds_together 2\n" in out
    assert "for the 1 trainings with a measured rate, 1 processes" in out
    assert protocol.main([*argv[:-1], "4"]) == 0  # by progress: seeds 1, 2 and 5 fresh, 3 and 4 resumed
    out = capsys.readouterr().out
    assert "--seeds_together 3; hexwarp bench --task hexapod_flat --num_envs 4 --seeds_together 2\n" in out


def test_seeds_together_below_one_is_a_one_line_error_and_above_the_seeds_is_clamped(
        capsys: pytest.CaptureFixture[str]) -> None:
    for bad in ("0", "-2"):
        assert protocol.main(["--dry_run", "--concurrent", "1", "--seeds_together", bad]) == 2
        assert capsys.readouterr().err == f"error: --seeds_together must be >= 1 (1: one seed per training process), " \
                                          f"got {bad}\n"
    with pytest.raises(ValueError, match="--seeds_together must be >= 1"):
        build_protocol(make_scale(1, 5), seeds_together=0)
    argv = ["--dry_run", "--concurrent", "1", "--seeds", "2", "--iterations", "5", "--grounds", "flat",
            "--rewards", "reward1", "--methods", "cpg_rl"]
    assert protocol.main([*argv, "--seeds_together", "8"]) == 0
    out = capsys.readouterr().out
    assert "# --seeds_together 8 > the scale's 2 seeds: 2 together" in out and "--seeds 1 2 --max_iterations 5" in out
    assert protocol.main([*argv[:3], "--seeds", "1", *argv[5:], "--seeds_together", "4"]) == 0  # the plain command
    out = capsys.readouterr().out
    assert "# --seeds_together 4 > the scale's 1 seed: one seed per process" in out
    assert "--seed 1 --run_name seed1" in out and " --seeds " not in out
    assert protocol.main(argv) == 0  # the default: a task's seeds in one process, clamped without a word
    out = capsys.readouterr().out
    assert "> the scale's" not in out and "--seeds 1 2 --max_iterations 5" in out


# ------------------------------------------------------------------------- running groups (a fake train.py)
FAKE_TRAIN = textwrap.dedent("""
    import pathlib, sys
    a = sys.argv
    value = lambda key: a[a.index(key) + 1]
    seeds = a[a.index("--seeds") + 1:a.index("--max_iterations")]
    print("argv", " ".join(a[1:]))
    if "1" in seeds and "--resume" not in a:
        print("boom")
        sys.exit(3)
    for seed in seeds:
        task = pathlib.Path(value("--log_root"), value("--task"))
        saved = [int(m.name.split("_")[1].split(".")[0]) for m in task.glob(f"*_seed{seed}/model_*.pt")]
        start = max(saved) + 1 if "--resume" in a else 0  # model_<it>.pt holds iterations 0..it
        run = task / ("2026-01-05_00-00-00_seed" + seed)
        run.mkdir(parents=True, exist_ok=True)
        (run / f"model_{start + int(value('--max_iterations')) - 1}.pt").touch()  # its final iteration
    """)


def test_groups_run_as_one_process_each_and_are_reported_seed_by_seed(tmp_path: Path,
                                                                       capsys: pytest.CaptureFixture[str]) -> None:
    fake = tmp_path / "fake_python"  # stands in for the interpreter: the group with seed 1 fails, the others "train"
    fake.write_text(f"#!{sys.executable}\n" + FAKE_TRAIN)
    fake.chmod(0o755)
    logs = tmp_path / "logs"
    _save(logs, "hexapod_flat", "2026-01-01_00-00-00_seed5", "model_1.pt")  # finished (2 iterations)
    argv = ["--device", "cpu", "--num_envs", "4", "--iterations", "2", "--seeds", "5", "--methods", "cpg_rl",
            "--rewards", "reward1", "--grounds", "flat", "--stage", "train", "--concurrent", "2",
            "--seeds_together", "2", "--log_root", str(logs), "--python", str(fake)]
    reports: list[protocol.TrainingReport] = []
    real = protocol.run_trainings
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(protocol, "run_trainings", lambda *a, **k: reports.append(real(*a, **k)) or reports[-1])
        assert protocol.main(argv) == 1
    (report,) = reports
    assert sorted(report.finished) == ["hexapod_flat seed3", "hexapod_flat seed4", "hexapod_flat seed5"]
    failed_log = logs / "protocol" / "hexapod_flat_seed1-2.log"
    assert report.failed == [f"hexapod_flat seed{s} (exit status 3; log {failed_log})" for s in (1, 2)]
    assert report.max_running == 2 and not report.stopped and not report.not_started
    assert "boom" in failed_log.read_text() and "--seeds 1 2 --max_iterations 2" in failed_log.read_text()
    assert "argv -m hexwarp.train --task hexapod_flat --seeds 3 4 --max_iterations 2" in (
        logs / "protocol" / "hexapod_flat_seed3-4.log").read_text()
    assert f"hexapod_flat seed2 failed with exit status 3; log {failed_log}" in capsys.readouterr().err

    # seeds 1 and 2 stopped at iteration 0: the rerun resumes them together (the fake finishes them then)
    for seed in (1, 2):
        _save(logs, "hexapod_flat", f"2026-01-04_00-00-00_seed{seed}", "model_0_interrupted.pt")
    assert protocol.main(argv) == 0
    text = failed_log.read_text()
    assert "argv -m hexwarp.train --task hexapod_flat --seeds 1 2 --max_iterations 1 " in text
    assert text.rstrip().endswith("--resume")
    assert all(has_finished_run(str(logs), run) for run in _runs((1, 2, 3, 4, 5), iterations=2, ground="flat"))
