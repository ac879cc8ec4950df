"""The reproduction protocol as data: which trainings and figure commands a scale expands to."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from hexwarp.experiments import protocol
from hexwarp.experiments.protocol import (
    PAPER_SCALE,
    TrainingRun,
    build_protocol,
    has_finished_run,
    resume_argv,
    make_scale,
    task_name,
)
from hexwarp.tasks import TASKS

REPO = Path(__file__).resolve().parents[2]
FIGURES = {"fig4_flat_curves", "fig6_rough_curves", "fig8_flat_reward_curves", "fig8_rough_reward_curves",
           "fig7_success", "fig8_gait"}


def dry_run_commands(capsys: pytest.CaptureFixture[str], *argv: str) -> list[str]:
    assert protocol.main(["--dry_run", *argv]) == 0
    return [line for line in capsys.readouterr().out.splitlines() if line and not line.startswith("#")]


def test_paper_scale_is_the_papers() -> None:
    assert make_scale() is PAPER_SCALE
    assert PAPER_SCALE.seeds == (1, 2, 3, 4)
    assert (PAPER_SCALE.iterations("flat"), PAPER_SCALE.iterations("rough")) == (1000, 1500)


def test_every_trained_task_exists() -> None:
    names = {task_name(m, g, r) for m in protocol.TRAINED_METHODS for g in protocol.GROUNDS for r in protocol.REWARD_SETS}
    assert len(names) == 8 and names <= set(TASKS) and all(TASKS[n].trainable for n in names)
    with pytest.raises(ValueError):
        task_name("cpg", "flat", "reward2")


def test_paper_dry_run_lists_38_commands(capsys: pytest.CaptureFixture[str]) -> None:
    commands = dry_run_commands(capsys)
    trainings = [c for c in commands if " train.py " in c]
    assert len(trainings) == 2 * 2 * 2 * 4 and len(commands) == 32 + len(FIGURES)
    assert len(set(trainings)) == len(trainings)
    assert sum("--task hexapod_rough_foot_rl_reward2 " in c and "--max_iterations 1500" in c for c in trainings) == 4
    assert sum("--task hexapod_flat " in c and "--max_iterations 1000" in c for c in trainings) == 4
    assert all("--run_name seed" in c and "--log_root logs/paper" in c for c in trainings)


def test_reduced_scale(capsys: pytest.CaptureFixture[str]) -> None:
    commands = dry_run_commands(capsys, "--seeds", "2", "--iterations", "300")
    trainings = [c for c in commands if " train.py " in c]
    assert len(trainings) == 16 and len(commands) == 16 + len(FIGURES)
    assert all("--max_iterations 300" in c for c in trainings)
    assert {c.split("--seed ")[1].split()[0] for c in trainings} == {"1", "2"}
    success = next(c for c in commands if "success-eval" in c)
    # two plain-CPG entries, so each method gets as many episodes per cell as the two trained seeds
    assert success.count("cpg=hexapod_rough_cpg") == 2 and success.count("cpg_rl=hexapod_rough:") == 2


def test_every_command_runs_the_tasks_own_physics(capsys: pytest.CaptureFixture[str]) -> None:
    commands = dry_run_commands(capsys, "--seeds", "1", "--iterations", "5")
    assert len([c for c in commands if " train.py " in c and "--task hexapod_rough" in c]) == 4
    assert not any("--env" in c for c in commands)
    success = next(c for c in commands if "success-eval" in c)
    assert "--training_blocks" not in success  # whole-episode blocks, success-eval's default
    with pytest.raises(SystemExit) as exit_info:  # the rough-only rate option is gone
        protocol.parse_args(["--rough_physics_hz", "2000"])
    assert exit_info.value.code == 2


def test_env_overrides_reach_every_simulating_command_and_get_their_own_logs(
        capsys: pytest.CaptureFixture[str]) -> None:
    two_khz = ("--env", "sim.dt=0.0005", "--env", "sim.substeps=10")
    commands = dry_run_commands(capsys, "--seeds", "1", "--iterations", "5", *two_khz)
    simulating = [c for c in commands if " train.py " in c or "success-eval" in c or "gait-eval" in c]
    assert len(simulating) == 8 + 2
    assert all("--env sim.dt=0.0005 --env sim.substeps=10" in c for c in simulating)
    assert not any("--env" in c for c in commands if " curves " in c)  # curves read logs, they simulate nothing
    scale = make_scale(1, 5, env=two_khz[1::2])
    assert scale.name.startswith("s1_flat5_rough5_env") and scale.name != make_scale(1, 5).name
    assert all(f"--log_root logs/{scale.name}" in c for c in commands if " train.py " in c)
    assert make_scale(env=two_khz[1::2]).name.startswith("paper_env")
    assert make_scale(1, 5, env=("sim.substeps=10", "sim.dt=0.0005")).name == scale.name  # same config, same logs
    assert make_scale(1, 5, env=("sim.dt=0.0005", "sim.substeps=10", "seed=3")).name != scale.name
    for bad, message in (("sim.nope=1", "sim.nope"), ("sim.dt=-1", "sim.dt"), ("sim.dt", "KEY=VALUE")):
        assert protocol.main(["--dry_run", "--env", bad]) == 2
        assert message in capsys.readouterr().err


def test_an_interrupted_training_resumes_with_its_overrides(tmp_path: Path) -> None:
    run = protocol.training_runs(make_scale(1, 10, env=("sim.dt=0.0005", "sim.substeps=10")),
                                 ["foot_rl"], ["reward1"], ["rough"])[0]
    folder = tmp_path / run.task / "2026-01-01_00-00-00_seed1"
    folder.mkdir(parents=True)
    (folder / "model_4_interrupted.pt").write_bytes(b"")
    argv = resume_argv(run.argv("python", str(tmp_path), None, None), str(tmp_path), run)
    assert argv is not None and "--resume" in argv and "--env" in argv
    assert argv[argv.index("--max_iterations") + 1] == "5" and "sim.substeps=10" in argv


def test_subsets_drop_the_figures_they_cannot_draw() -> None:
    plan = build_protocol(make_scale(seeds=1, iterations=5), grounds=["flat"], rewards=["reward1"])
    assert [r.task for r in plan.training] == ["hexapod_flat", "hexapod_flat_foot_rl"]
    assert [s.label for s in plan.figures] == ["fig4_flat_curves", "fig8_gait"]
    gait = next(s for s in plan.figures if s.label == "fig8_gait")
    assert "cpg=hexapod_flat_cpg" in gait.argv and "cpg_rl=hexapod_flat:*_seed1:-1" in gait.argv
    with pytest.raises(ValueError):
        build_protocol(PAPER_SCALE, methods=["cpg"])


def test_figures_read_the_runs_the_trainings_write() -> None:
    plan = build_protocol(make_scale(seeds=2, iterations=10), log_root="L", out_dir="F", python="py")
    assert {s.label for s in plan.figures} == FIGURES
    fig6 = next(s for s in plan.figures if s.label == "fig6_rough_curves")
    assert "cpg_rl=L/hexapod_rough/*_seed*" in fig6.argv and "Episode/terrain_level" in fig6.argv
    for step in plan.steps():
        if step.run is not None:
            assert step.argv[:2] == ("py", "train.py")
            assert f"L/{step.run.task}/*_seed*" in " ".join(" ".join(f.argv) for f in plan.figures)


def test_has_finished_run(tmp_path: Path) -> None:
    run = TrainingRun("cpg_rl", "reward1", "flat", seed=2, iterations=300)
    folder = tmp_path / "hexapod_flat" / "2026-01-01_00-00-00_seed2"
    folder.mkdir(parents=True)
    (folder / "model_250.pt").touch()
    assert not has_finished_run(str(tmp_path), run)
    (folder / "model_299.pt").touch()
    assert has_finished_run(str(tmp_path), run)


def test_an_interrupted_training_resumes_from_its_newest_checkpoint(tmp_path: Path) -> None:
    run = TrainingRun("cpg_rl", "reward1", "rough", seed=1, iterations=300)
    argv = run.argv("py", str(tmp_path), None, None)
    assert resume_argv(argv, str(tmp_path), run) is None  # nothing trained yet: the plain command runs
    first = tmp_path / "hexapod_rough" / "2026-01-01_00-00-00_seed1"
    first.mkdir(parents=True)
    (first / "model_200.pt").touch()
    later = tmp_path / "hexapod_rough" / "2026-01-02_00-00-00_seed1"  # an earlier resume, stopped again
    later.mkdir()
    (later / "model_249_interrupted.pt").touch()
    (tmp_path / "hexapod_rough" / "2026-01-03_00-00-00_seed11").mkdir()  # another seed's folder is not looked at
    (tmp_path / "hexapod_rough" / "2026-01-03_00-00-00_seed11" / "model_298.pt").touch()
    resumed = resume_argv(argv, str(tmp_path), run)
    assert resumed[resumed.index("--max_iterations") + 1] == "50"  # 250..299
    assert resumed[-5:] == ["--resume", "--load_run", later.name, "--checkpoint", "-1"]
    assert resumed[:resumed.index("--max_iterations")] == argv[:argv.index("--max_iterations")]
    (later / "model_299.pt").touch()
    assert resume_argv(argv, str(tmp_path), run) is None and has_finished_run(str(tmp_path), run)


def test_dry_run_executes_nothing(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("dry run must not execute commands")

    monkeypatch.setattr(protocol.subprocess, "run", refuse)
    assert len(dry_run_commands(capsys, "--stage", "figures")) == len(FIGURES)


def test_shell_script_dry_run() -> None:
    result = subprocess.run(["bash", str(REPO / "scripts" / "reproduce_paper.sh"), "--dry_run", "--seeds", "2",
                             "--iterations", "300"], capture_output=True, text=True, check=True, timeout=120)
    lines = [line for line in result.stdout.splitlines() if line and not line.startswith("#")]
    assert len(lines) == 16 + len(FIGURES)
