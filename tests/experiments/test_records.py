"""Records of finished trainings: slim actors, portable params, curve tables, runs.csv rows, and the protocol
counting a recorded training as done (synthetic run folders, no simulator)."""

from __future__ import annotations

import csv
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.tensorboard import SummaryWriter

from hexwarp.analysis.curves import TAG_MEAN_REWARD, TAG_TERRAIN_LEVEL, read_curves_csv
from hexwarp.experiments import protocol
from hexwarp.experiments.__main__ import main
from hexwarp.experiments.records import (RECORD_TAGS, RUNS_CSV_COLUMNS, TAG_ELAPSED, RecordError, curves_path,
                                         portable_params, record_runs, time_to_walking, update_runs_csv)
from hexwarp.rl import runner
from hexwarp.rl.runner import is_slim, read_checkpoint

TASK = "hexapod_rough_foot_rl"
MACHINE_ROOT = "/somewhere/runs"  # the absolute --log_root of the machine that trained the runs
ITERATIONS = 6  # each seed: iterations 0-2 in a first folder, 3-5 resumed in a second


def _value(seed: int, tag_index: int, iteration: int) -> float:
    return 10.0 * seed + tag_index + 0.25 * iteration


def _segment(task_dir: Path, stamp: str, seed: int, iterations: range, resumed_from: str | None,
             checkpoint: str) -> Path:
    folder = task_dir / f"{stamp}_seed{seed}"
    writer = SummaryWriter(log_dir=str(folder))
    for it in iterations:
        for index, tag in enumerate(RECORD_TAGS):
            writer.add_scalar(tag, _value(seed, index, it), it)
    writer.close()
    (folder / "params").mkdir()
    argv = ["train.py", "--task", TASK, "--seeds", "1", "2", "--log_root", MACHINE_ROOT] + (
        ["--resume"] if resumed_from else [])
    train = {"task": TASK, "seeds_together": [1, 2], "argv": argv,
             **({"resumed_from": resumed_from} if resumed_from else {})}
    (folder / "params" / "train.json").write_text(json.dumps(train))
    (folder / "params" / "env.json").write_text(json.dumps({"sim": {"dt": 0.001}}))
    (folder / "params" / "provenance.json").write_text(json.dumps(
        {"device_name": "Test Card", "git": {"commit": "0123456789abcdef", "dirty": False}}))
    actor = {"net.weight": torch.full((2, 3), float(seed))}
    torch.save({"actor_state_dict": actor, "critic_state_dict": {}, "optimizer_state_dict": {},
                "iter": iterations[-1], "infos": {}}, folder / checkpoint)
    return folder


@pytest.fixture()
def logs(tmp_path: Path) -> Path:
    """Two seeds of one task, each stopped by a wall time after iteration 2 and resumed to the end; a third seed
    stopped and never resumed."""
    task_dir = tmp_path / "logs" / TASK
    for seed in (1, 2):
        _segment(task_dir, "2026-01-01_00-00-00", seed, range(0, 3), None, "model_2_interrupted.pt")
        _segment(task_dir, "2026-01-01_01-00-00", seed, range(3, ITERATIONS),
                 f"{MACHINE_ROOT}/{TASK}/2026-01-01_00-00-00_seed{seed}/model_2_interrupted.pt",
                 f"model_{ITERATIONS - 1}.pt")
    stopped = _segment(task_dir, "2026-01-01_00-00-00", 3, range(0, 3), None, "model_2_interrupted.pt")
    torch.save({"actor_state_dict": {}, "iter": 1, "infos": {}}, stopped / "model_1.pt")  # older regular file
    return tmp_path / "logs"


def test_a_record_keeps_the_actor_the_curves_and_a_row_and_names_no_machine(logs: Path, tmp_path: Path) -> None:
    out, table = tmp_path / "policies" / "paper", tmp_path / "runs.csv"
    records, skipped = record_runs(sorted((logs / TASK).iterdir()), out, ITERATIONS, runs_csv=table, figure="fig6")
    assert [(r.seed, len(r.chain), r.iteration) for r in records] == [(1, 2, 5), (2, 2, 5)]
    assert len(skipped) == 1 and "2026-01-01_00-00-00_seed3" in skipped[0] and "no finished checkpoint" in skipped[0]
    for seed in (1, 2):
        folder = out / TASK / f"2026-01-01_01-00-00_seed{seed}"
        actor = read_checkpoint(str(folder / f"model_{ITERATIONS - 1}.pt"))
        assert is_slim(actor) and set(actor) == {"actor_state_dict", "iter", "infos"}
        assert torch.equal(actor["actor_state_dict"]["net.weight"], torch.full((2, 3), float(seed)))
        train = json.loads((folder / "params" / "train.json").read_text())
        assert train["resumed_from"] == f"logs/{TASK}/2026-01-01_00-00-00_seed{seed}/model_2_interrupted.pt"
        assert train["argv"][train["argv"].index("--log_root") + 1] == "logs"
        assert MACHINE_ROOT not in (folder / "params" / "train.json").read_text()
        assert (folder / "params" / "env.json").is_file() and (folder / "params" / "provenance.json").is_file()
    assert not (out / TASK / "2026-01-01_00-00-00_seed3").exists()
    digests = (out / "SHA256SUMS").read_text().splitlines()
    assert [line.split("  ")[1] for line in digests] == [
        f"./{TASK}/2026-01-01_01-00-00_seed{k}/model_{ITERATIONS - 1}.pt" for k in (1, 2)]
    assert digests[0].split("  ")[0] == hashlib.sha256(
        (out / TASK / "2026-01-01_01-00-00_seed1" / f"model_{ITERATIONS - 1}.pt").read_bytes()).hexdigest()

    series = read_curves_csv(curves_path(out, TASK))
    assert sorted(series) == ["2026-01-01_01-00-00_seed1", "2026-01-01_01-00-00_seed2"]
    curve = series["2026-01-01_01-00-00_seed2"][TAG_MEAN_REWARD]  # both folders joined, float32 back exactly
    assert curve.n == 1 and list(curve.iterations) == list(range(ITERATIONS))
    expected = np.array([_value(2, 0, it) for it in range(ITERATIONS)], dtype=np.float32)
    assert np.array_equal(curve.mean.astype(np.float32), expected)

    with table.open() as handle:
        rows = list(csv.DictReader(handle))
    assert [r["run"] for r in rows] == [f"{TASK}/2026-01-01_01-00-00_seed{k}" for k in (1, 2)]
    row = rows[0]
    index = {tag: i for i, tag in enumerate(RECORD_TAGS)}
    wall = sum(_value(1, index[t], it) for t in ("Perf/collection_time", "Perf/learning_time")
               for it in range(ITERATIONS))
    fps = np.median(np.array([_value(1, index["Perf/total_fps"], it) for it in range(ITERATIONS)], np.float32))
    assert (row["task"], row["seed"], row["iterations"], row["physics_hz"], row["card"]) == (
        TASK, "1", "0-5", "1000", "Test Card")
    assert row["wall_s"] == f"{wall:.0f}" and row["steps_per_s"] == f"{fps:.0f}"
    assert row["gpu_shared_with"] == "seed2" and row["figure"] == "fig6" and row["commit"] == "0123456789ab"
    assert f"terrain level {_value(1, index[TAG_TERRAIN_LEVEL], ITERATIONS - 1):.2f} at 5" in row["notes"]
    assert f"terrain level 8 at iteration 0, {_value(1, index['Perf/elapsed_s'], 0):.0f} s after the first command" \
        in row["notes"]

    # recording again changes nothing; another training in a recorded folder is refused, not overwritten
    assert record_runs(sorted((logs / TASK).iterdir()), out, ITERATIONS, runs_csv=table)[0]
    with table.open() as handle:
        assert len(list(csv.DictReader(handle))) == 2
    final = logs / TASK / "2026-01-01_01-00-00_seed1" / f"model_{ITERATIONS - 1}.pt"
    saved = torch.load(final, weights_only=False)
    saved["actor_state_dict"]["net.weight"] += 1.0
    torch.save(saved, final)
    with pytest.raises(RecordError, match="exists and holds another training"):
        record_runs(sorted((logs / TASK).iterdir()), out, ITERATIONS)


def test_the_record_command_refuses_what_it_cannot_record(logs: Path, tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    out = str(tmp_path / "records")
    for argv, message in ((["--runs", str(tmp_path / "none*")], "no run folders matched"),
                          (["--runs", str(logs / TASK / "*_seed3")], "none of the 1 folders ends a training at model_5")):
        with pytest.raises(SystemExit) as stop:
            main(["record", *argv, "--iterations", str(ITERATIONS), "--out", out])
        assert stop.value.code == 2 and message in capsys.readouterr().err
    assert main(["record", "--runs", str(logs / TASK / "*"), "--iterations", str(ITERATIONS), "--out", out]) == 0
    assert "recorded hexapod_rough_foot_rl seed2 (2 folders, iteration 5)" in capsys.readouterr().out


def test_portable_params_leave_relative_roots_alone() -> None:
    relative = {"argv": ["train.py", "--log_root", "runs"], "resumed_from": "runs/t/a/model_1.pt"}
    assert portable_params(relative) == relative
    assert portable_params({"argv": ["train.py"]}) == {"argv": ["train.py"]}
    absolute = {"argv": ["train.py", "--log_root", "/x/runs/"], "resumed_from": "/x/runs/t/a/model_1.pt",
                "other": "/x/runsfoo"}
    assert portable_params(absolute) == {"argv": ["train.py", "--log_root", "logs"],
                                         "resumed_from": "logs/t/a/model_1.pt", "other": "/x/runsfoo"}
    module = {"argv": ["/x/checkout/hexwarp/train.py", "--log_root", "/x/runs"], "other": "/x/checkout"}
    assert portable_params(module) == {"argv": ["hexwarp/train.py", "--log_root", "logs"], "other": "/x/checkout"}
    assert portable_params({"argv": ["/x/bin/train.py"]}) == {"argv": ["train.py"]}


def test_a_runs_table_of_fewer_columns_gets_the_new_ones(tmp_path: Path) -> None:
    table = tmp_path / "runs.csv"
    table.write_text("run,task,seed,notes\nold,hexapod_flat,1,\"a, b\"\n")
    update_runs_csv(table, [{"run": "new", "task": "hexapod_rough", "seed": "2", "commit": "abc"}])
    with table.open() as handle:
        reader = csv.DictReader(handle)
        rows = list(reader)
    assert reader.fieldnames[:4] == ["run", "task", "seed", "notes"] and set(RUNS_CSV_COLUMNS) <= set(reader.fieldnames)
    assert (rows[0]["notes"], rows[0]["commit"], rows[1]["commit"]) == ("a, b", "", "abc")


def test_the_protocol_counts_a_record_as_done_and_its_figures_read_the_records(
        logs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    records = tmp_path / "policies"
    scale = protocol.make_scale(seeds=2, iterations=ITERATIONS)
    plan = protocol.build_protocol(scale, methods=["foot_rl"], rewards=["reward1"], grounds=["rough"],
                                   log_root=str(tmp_path / "empty"), records_root=str(records), seeds_together=2)
    assert not any(plan.finished(run) for run in plan.training) and len(plan.groups()) == 1
    record_runs(sorted((logs / TASK).iterdir()), records, ITERATIONS)
    assert all(plan.recorded(run) and plan.finished(run) for run in plan.training) and plan.groups() == []
    assert not [step for step in plan.steps() if step.kind == "train"]

    argv = ["--dry_run", "--concurrent", "1", "--seeds", "2", "--iterations", str(ITERATIONS), "--methods",
            "foot_rl", "cpg_rl", "--rewards", "reward1", "--grounds", "rough", "--log_root", str(tmp_path / "empty"),
            "--records_root", str(records), "--seeds_together", "2", "--rates", str(tmp_path / "no_rates")]
    (tmp_path / "no_rates").mkdir()
    assert protocol.main(argv) == 0
    out = capsys.readouterr().out
    assert f"# records ({records})" in out
    assert f"#   {TASK:<32} done: seeds 1,2 recorded" in out
    assert "#   hexapod_rough                    missing: 2 of 2 trainings (seeds 1,2), no measured rate" in out
    both = protocol.build_protocol(scale, methods=["foot_rl", "cpg_rl"], rewards=["reward1"], grounds=["rough"],
                                   records_root=str(records))
    figures = both.figures
    fig6 = next(step for step in figures if step.label == "fig6_rough_curves")
    assert f"foot_rl={records}/{TASK}/curves.csv.gz" in fig6.argv
    fig7 = next(step for step in figures if step.label == "fig7_success")
    assert fig7.argv[fig7.argv.index("--log_root") + 1] == str(records)
    assert protocol.figures_of(both, TASK) == "fig6;fig7" and protocol.figures_of(plan, TASK) == ""


def test_a_record_table_is_a_curve_source_of_all_its_seeds(logs: Path, tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    from hexwarp.analysis.curves import AggregatedCurve, write_curves_csv

    out = tmp_path / "records"
    record_runs(sorted((logs / TASK).iterdir()), out, ITERATIONS)
    table = curves_path(out, TASK)
    assert main(["curves", "--runs", f"foot_rl={table}", "--tags", TAG_MEAN_REWARD, "--out", str(tmp_path / "a")]) == 0
    curve = read_curves_csv(tmp_path / "a.csv")["foot_rl"][TAG_MEAN_REWARD]
    seeds = np.array([[_value(k, 0, it) for it in range(ITERATIONS)] for k in (1, 2)], dtype=np.float32)
    assert curve.n == 2 and np.allclose(curve.mean, seeds.astype(np.float64).mean(axis=0))

    mean = tmp_path / "mean.csv.gz"  # a table that kept only the mean over its seeds: used as it is, pooled with none
    steps = np.arange(3)
    write_curves_csv(mean, {"cpg_rl": {TAG_MEAN_REWARD: AggregatedCurve(steps, steps + 1.0, steps * 0.5, 4)}})
    assert main(["curves", "--runs", f"cpg_rl={mean}", "--tags", TAG_MEAN_REWARD, "--out", str(tmp_path / "b")]) == 0
    assert read_curves_csv(tmp_path / "b.csv")["cpg_rl"][TAG_MEAN_REWARD].n == 4
    for runs, tags, message in (([f"cpg_rl={mean}", f"cpg_rl={table}"], [TAG_MEAN_REWARD], "pools with no other"),
                                ([f"cpg_rl={mean}"], [TAG_TERRAIN_LEVEL], "tag 'Episode/terrain_level' not found")):
        with pytest.raises(SystemExit) as stop:
            main(["curves", "--runs", *runs, "--tags", *tags, "--out", str(tmp_path / "c")])
        assert stop.value.code == 2 and message in capsys.readouterr().err


def test_a_record_made_by_a_subset_of_the_protocol_names_every_figure_its_task_feeds(tmp_path: Path,
                                                                                     monkeypatch) -> None:
    """Run with only the rough reward2 trainings, the protocol draws no figure (each needs reward1 too), yet the
    runs.csv rows name the figure the task feeds in the whole protocol (Fig. 8)."""
    scale = protocol.make_scale(seeds=1, iterations=ITERATIONS)
    plan = protocol.build_protocol(scale, methods=["cpg_rl"], rewards=["reward2"], grounds=["rough"],
                                   log_root=str(tmp_path / "logs"), records_root=str(tmp_path / "policies"))
    (run,) = plan.training
    finished = tmp_path / "logs" / run.task / f"2026-01-01_00-00-00_{run.run_name}"
    finished.mkdir(parents=True)
    (finished / f"model_{ITERATIONS - 1}.pt").write_bytes(b"")
    asked: list[str] = []
    monkeypatch.setattr(protocol, "record_runs", lambda *a, figure, **k: (asked.append(figure), ([], []))[1])
    assert protocol.figures_of(plan, run.task) == ""
    protocol.record_trainings(plan, runs_csv=None)
    assert asked == ["fig8"]


def test_time_to_walking_is_the_first_iteration_at_the_mark_with_the_time_since_the_command() -> None:
    its = np.arange(6)
    elapsed = (its, 40.0 + 10.0 * its)  # a 40 s build, then 10 s per iteration
    rough = {TAG_TERRAIN_LEVEL: (its, np.array([0.0, 2.0, 4.0, 7.9, 8.0, 8.7])), TAG_ELAPSED: elapsed}
    assert time_to_walking(rough) == "terrain level 8 at iteration 4, 80 s after the first command"
    flat = {TAG_MEAN_REWARD: (its, np.array([1.0, 50.0, 94.0, 95.5, 99.0, 100.0])), TAG_ELAPSED: elapsed}
    assert time_to_walking(flat) == "95 % of the final mean reward at iteration 3, 70 s after the first command"
    assert time_to_walking({TAG_TERRAIN_LEVEL: rough[TAG_TERRAIN_LEVEL]}) is None  # logged before elapsed was
    assert time_to_walking({**rough, TAG_TERRAIN_LEVEL: (its, np.full(6, 7.5))}) is None  # never got there
    assert runner.TAG_ELAPSED == TAG_ELAPSED, "the record reads the tag the runner writes"
