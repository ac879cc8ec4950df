"""Wilson intervals, success tables, their CSVs, the success figure and the `success` CLI."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hexwarp.analysis.plots import plot_success
from hexwarp.analysis.stats import (OUTCOMES, SuccessRecord, episode_outcome, level_summary, min_walk_distance,
                                    open_csv, read_episodes_as_records, read_success_records_csv, success_table,
                                    wilson_interval, write_success_csv, write_success_records_csv)
from hexwarp.envs.energy import THROWN_ENERGY_J_PER_KG
from hexwarp.experiments.__main__ import main

from .test_curves import assert_real_png


def hand_wilson(k: int, n: int, z: float) -> tuple[float, float]:
    """Textbook formula, written out independently of the implementation."""
    p = k / n
    center = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return center - half, center + half


def test_wilson_known_value() -> None:
    lo, hi = wilson_interval(8, 10)
    assert (round(lo, 3), round(hi, 3)) == (0.490, 0.943)
    assert isinstance(lo, float) and isinstance(hi, float)


def test_wilson_matches_formula_at_other_confidence() -> None:
    lo, hi = wilson_interval(3, 17, confidence=0.9)
    want = hand_wilson(3, 17, 1.6448536269514722)
    assert lo == pytest.approx(want[0], abs=1e-12) and hi == pytest.approx(want[1], abs=1e-12)


def test_wilson_edges() -> None:
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = wilson_interval(10, 10)
    assert hi == 1.0 and lo == pytest.approx(1 - 0.2775, abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_wilson_vectorised() -> None:
    k = np.array([0, 8, 10, 0, 5])
    n = np.array([10, 10, 10, 0, 50])
    lo, hi = wilson_interval(k, n)
    assert lo.shape == hi.shape == (5,)
    for i in range(5):
        assert (lo[i], hi[i]) == pytest.approx(wilson_interval(int(k[i]), int(n[i])))
    assert np.all((0 <= lo) & (lo <= hi) & (hi <= 1))


@pytest.mark.parametrize("k,n,confidence", [(-1, 5, 0.95), (6, 5, 0.95), (1, 5, 1.0), (1, 5, 0.0)])
def test_wilson_rejects_bad_input(k: int, n: int, confidence: float) -> None:
    with pytest.raises(ValueError):
        wilson_interval(k, n, confidence)


def make_records() -> list[SuccessRecord]:
    records = []
    for level in range(3):
        for episode in range(10):
            records.append(SuccessRecord("cpg_rl", "waves", level, episode < 10 - 3 * level))
            records.append(SuccessRecord("cpg", "slopes", level, episode < 5 - level))
    records.append(SuccessRecord("foot_rl", "random_uniform", 4, True))
    return records


def test_success_table_counts() -> None:
    table = success_table(make_records())
    keys = [(c.method, c.terrain_type, c.level) for c in table]
    assert keys == sorted(keys) and len(keys) == 7
    by_key = {(c.method, c.terrain_type, c.level): c for c in table}
    cell = by_key[("cpg_rl", "waves", 1)]
    assert (cell.successes, cell.n, cell.rate) == (7, 10, 0.7)
    assert (cell.ci_lo, cell.ci_hi) == pytest.approx(wilson_interval(7, 10))
    assert by_key[("cpg", "slopes", 2)].successes == 3
    single = by_key[("foot_rl", "random_uniform", 4)]
    assert (single.successes, single.n, single.ci_hi) == (1, 1, 1.0)


def test_success_table_accepts_dicts_and_tuples() -> None:
    rows = [
        {"method": "cpg", "terrain_type": "waves", "level": "2", "success": "True"},
        ("cpg", "waves", 2, 0),
        ("cpg", "waves", 2, "1"),
    ]
    (cell,) = success_table(rows)
    assert (cell.level, cell.successes, cell.n) == (2, 2, 3)
    assert success_table([]) == []


def test_success_csvs_round_trip(tmp_path: Path) -> None:
    records = make_records()
    write_success_records_csv(tmp_path / "episodes.csv", records)
    assert read_success_records_csv(tmp_path / "episodes.csv") == records

    table = success_table(records)
    write_success_csv(tmp_path / "table.csv", table)
    with (tmp_path / "table.csv").open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert list(rows[0]) == ["method", "terrain_type", "level", "successes", "n", "rate", "ci_lo", "ci_hi"]
    assert len(rows) == len(table)
    first = table[0]
    assert rows[0]["method"] == first.method and int(rows[0]["successes"]) == first.successes
    assert float(rows[0]["ci_lo"]) == first.ci_lo


def test_records_say_how_each_episode_ended_and_older_files_still_read(tmp_path: Path) -> None:
    records = [SuccessRecord("cpg", "slopes", 9, False, "thrown"), SuccessRecord("cpg", "slopes", 9, True, "success"),
               SuccessRecord("cpg", "slopes", 9, False)]
    write_success_records_csv(tmp_path / "r.csv", records)
    assert (tmp_path / "r.csv").read_text().splitlines()[:2] == ["method,terrain_type,level,success,outcome",
                                                                 "cpg,slopes,9,0,thrown"]
    assert read_success_records_csv(tmp_path / "r.csv") == records
    (tmp_path / "old.csv").write_text("method,terrain_type,level,success\ncpg,waves,1,1\n")
    assert read_success_records_csv(tmp_path / "old.csv") == [SuccessRecord("cpg", "waves", 1, True, "")]
    (cell,) = success_table(records)
    assert (cell.successes, cell.n) == (1, 3)  # the thrown episode is in the rate, as a failure


def test_gzip_csv_closes_every_layer_and_round_trips(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """GzipFile leaves a file object it was given open: open_csv must close the raw file itself."""
    import builtins

    opened = []
    real_path_open, real_open = Path.open, builtins.open

    def recording(real):
        def record(*args, **kwargs):
            handle = real(*args, **kwargs)
            opened.append(handle)
            return handle
        return record

    monkeypatch.setattr(Path, "open", recording(real_path_open))  # the reader
    monkeypatch.setattr(builtins, "open", recording(real_open))  # the writer's temp file (checkpoints.atomic_write)
    records = make_records()
    write_success_records_csv(tmp_path / "episodes.csv.gz", records)
    assert read_success_records_csv(tmp_path / "episodes.csv.gz") == records
    assert len(opened) == 2 and all(handle.closed for handle in opened)
    with pytest.raises(ValueError, match="mode"):
        with open_csv(tmp_path / "x.csv", "a"):
            pass


def test_read_records_names_missing_columns(tmp_path: Path) -> None:
    path = tmp_path / "bad.csv"
    path.write_text("method,level,success\ncpg,1,1\n")
    with pytest.raises(ValueError, match="terrain_type"):
        read_success_records_csv(path)


def test_plot_success_writes_png(tmp_path: Path) -> None:
    assert_real_png(plot_success(success_table(make_records()), tmp_path / "s.png", "10 episodes per cell"))


def test_cli_success(tmp_path: Path) -> None:
    write_success_records_csv(tmp_path / "episodes.csv", make_records())
    prefix = tmp_path / "out" / "success"
    assert main(["success", "--csv", str(tmp_path / "episodes.csv"), "--out", str(prefix)]) == 0
    assert_real_png(prefix.with_suffix(".png"))
    assert (prefix.with_suffix(".csv")).read_text().count("\n") == 1 + 7
    levels = list(csv.DictReader((prefix.parent / "success_levels.csv").open()))
    assert {(r["method"], r["terrain_type"]) for r in levels} == {(c.method, c.terrain_type)
                                                                 for c in success_table(make_records())}


def _cells(method: str, rates: dict[int, tuple[int, int]]) -> list[SuccessRecord]:
    """Records giving level -> (successes, episodes) on waves."""
    return [SuccessRecord(method, "waves", level, i < k) for level, (k, n) in rates.items() for i in range(n)]


def test_level_summary_stops_at_the_first_failing_level() -> None:
    records = (_cells("cpg_rl", {0: (10, 10), 1: (9, 10), 2: (5, 10), 3: (10, 10)})  # level 3 passes again
               + _cells("cpg", {0: (7, 10), 1: (10, 10)})  # fails the easiest level
               + _cells("foot_rl", {0: (8, 10), 2: (10, 10)}))  # level 1 never evaluated
    summary = {s.method: s for s in level_summary(success_table(records), min_rate=0.8)}
    assert (summary["cpg_rl"].highest_level, summary["cpg_rl"].highest_any) == (1, 3)
    assert summary["cpg_rl"].mean_rate == pytest.approx(34 / 40) and summary["cpg_rl"].n == 40
    assert (summary["cpg"].highest_level, summary["cpg"].highest_any) == (-1, 1)
    assert (summary["foot_rl"].highest_level, summary["foot_rl"].highest_any) == (0, 2)
    assert level_summary(success_table(records), min_rate=0.5)[1].highest_level == 3  # cpg_rl, sorted by method
    with pytest.raises(ValueError, match="min_rate"):
        level_summary(success_table(records), min_rate=0.0)


def test_level_summary_counts_from_the_lowest_evaluated_level() -> None:
    """A stress test of levels 5-9 only: walking all of them is level 9, failing level 5 is -1."""
    records = (_cells("cpg_rl", {5: (8, 8), 6: (8, 8), 7: (8, 8), 8: (7, 8), 9: (8, 8)})
               + _cells("cpg", {5: (5, 8), 6: (8, 8)}) + _cells("foot_rl", {5: (8, 8), 6: (7, 8), 7: (3, 8)}))
    summary = {s.method: s for s in level_summary(success_table(records), min_rate=0.8)}
    assert summary["cpg_rl"].highest_level == 9
    assert (summary["cpg"].highest_level, summary["cpg"].highest_any) == (-1, 6)
    assert summary["foot_rl"].highest_level == 6


def test_cli_success_missing_file_as_subprocess(tmp_path: Path) -> None:
    missing = tmp_path / "nope.csv"
    result = subprocess.run(
        [sys.executable, "-m", "hexwarp.experiments", "success", "--csv", str(missing), "--out", str(tmp_path / "o")],
        capture_output=True, text=True, check=False,
    )
    assert result.returncode == 2
    assert str(missing) in result.stderr and "Traceback" not in result.stderr


def test_cli_stress_pools_records_per_scale(tmp_path: Path) -> None:
    """Records of each terrain scale (the evaluated level is 1 in all of them) become one point per scale."""
    def records(path: Path, slope_successes: int, n: int = 4) -> Path:
        write_success_records_csv(path, [SuccessRecord("cpg", "slopes", 1, i < slope_successes) for i in range(n)]
                                  + [SuccessRecord("cpg", "waves", 1, True)])
        return path

    first = records(tmp_path / "x1a.csv", 4)
    second = records(tmp_path / "x1b.csv", 2)  # the same scale again: pooled
    steep = records(tmp_path / "x2.csv", 1)
    prefix = tmp_path / "stress"
    assert main(["stress", "--records", f"1={first}", f"2={steep}", f"1={second}", "--out", str(prefix)]) == 0
    assert_real_png(prefix.with_suffix(".png"))
    rows = {(float(r["scale"]), r["terrain_type"]): r for r in csv.DictReader(prefix.with_suffix(".csv").open())}
    assert (rows[1.0, "slopes"]["successes"], rows[1.0, "slopes"]["n"]) == ("6", "8")
    assert (rows[2.0, "slopes"]["successes"], rows[2.0, "slopes"]["n"]) == ("1", "4")
    assert rows[1.0, "waves"]["n"] == "2" and set(rows) == {(1.0, "slopes"), (1.0, "waves"), (2.0, "slopes"),
                                                           (2.0, "waves")}
    with pytest.raises(SystemExit) as exit_info:  # not a number: a clear error, no traceback
        main(["stress", "--records", f"x1={first}", "--out", str(prefix)])
    assert exit_info.value.code == 2


def test_a_walking_success_needs_the_distance_and_a_thrown_one_fails() -> None:
    assert min_walk_distance(0.5, 0.8, 20.0) == pytest.approx(8.0)
    assert min_walk_distance(0.0, 0.8, 20.0) == 0.0 and min_walk_distance(0.5, 0.0, 20.0) == 0.0
    with pytest.raises(ValueError, match="min_progress"):
        min_walk_distance(1.5, 0.8, 20.0)
    assert episode_outcome(True, 17.0, 0.3, 8.0) == "success"
    assert episode_outcome(True, 0.4, 0.3, 8.0) != "success"  # stood or stuck: not walking
    assert episode_outcome(False, 17.0, 0.3, 8.0) != "success"
    assert episode_outcome(True, 400.0, 1.7, 8.0) != "success"  # thrown: a failure, not left out
    assert episode_outcome(True, 17.0, 0.3, 8.0, 0.1) == "success"  # audited: the joints explain its energy
    assert episode_outcome(True, 17.0, 0.3, 8.0, 3.0) != "success"  # the contacts gave it 3 J/kg: thrown


def test_outcomes_with_and_without_the_energy_audit() -> None:
    """Unaudited (nan: an old CSV), a base 1.7 m up is thrown; audited, it tumbled unless the energy says thrown."""
    assert episode_outcome(True, 25.0, 1.7, 8.0) == "thrown"
    assert episode_outcome(True, 25.0, 1.7, 8.0, 0.2) == "tumbled"
    assert episode_outcome(False, 25.0, 1.7, 8.0, 0.2) == "tumbled"  # the fall after it is part of the tumble
    assert episode_outcome(False, 3.0, 0.4, 8.0, 2.0) == "thrown"  # low, but the contacts' energy
    assert episode_outcome(False, 3.0, 0.4, 8.0, 0.2) == "fell"
    assert episode_outcome(True, 3.0, 0.4, 8.0, 0.2) == "stalled"
    assert episode_outcome(True, 9.0, 0.4, 8.0, THROWN_ENERGY_J_PER_KG) == "success"  # the threshold itself passes
    assert set(OUTCOMES) == {"success", "fell", "tumbled", "stalled", "thrown"}


def write_episodes(path: Path) -> Path:
    """An episodes CSV as success-eval writes it (its own writer, so the two cannot drift apart)."""
    from hexwarp.experiments.reports import write_episodes_csv
    from hexwarp.experiments.success_eval import EpisodeOutcome

    rows = [("cpg", "slopes", 1, True, 17.0, 0.3), ("cpg", "slopes", 1, True, 0.5, 0.3),
            ("cpg", "slopes", 1, False, 3.0, 0.3), ("cpg", "slopes", 1, True, 90.0, 2.0),
            ("cpg", "waves", 1, True, 12.0, 0.25)]
    return write_episodes_csv(path, [EpisodeOutcome(method, terrain, level, 0, success, float("nan"), 1.0, distance,
                                                    height) for method, terrain, level, success, distance, height in rows])


def test_episodes_are_re_scored_with_a_walking_distance(tmp_path: Path) -> None:
    episodes = write_episodes(tmp_path / "x_episodes.csv")
    contact_only, thrown, stalled = read_episodes_as_records(episodes, 0.0)
    assert (thrown, stalled) == (1, 0) and [r.success for r in contact_only] == [True, True, False, False, True]
    walking, thrown, stalled = read_episodes_as_records(episodes, 8.0)
    assert (thrown, stalled) == (1, 1) and [r.success for r in walking] == [True, False, False, False, True]
    write_success_records_csv(tmp_path / "records.csv", walking)
    with pytest.raises(ValueError, match="distance_m"):  # a records CSV cannot be re-scored
        read_episodes_as_records(tmp_path / "records.csv", 8.0)


def test_cli_stress_re_scores_episodes_csvs_only_when_told_the_distance(tmp_path: Path,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:
    episodes = write_episodes(tmp_path / "x2_episodes.csv")
    prefix = tmp_path / "stress"
    assert main(["stress", "--records", f"2={episodes}", "--min_distance_m", "8", "--out", str(prefix)]) == 0
    assert "1 stalled episodes (< 8 m) and 1 thrown counted as failures" in capsys.readouterr().out
    rows = {r["terrain_type"]: r for r in csv.DictReader(prefix.with_suffix(".csv").open())}
    assert (rows["slopes"]["successes"], rows["slopes"]["n"]) == ("1", "4")
    for argv in (["stress", "--records", f"2={episodes}"],  # an episodes CSV without the distance
                 ["success", "--csv", str(episodes)]):
        with pytest.raises(SystemExit) as exit_info:
            main([*argv, "--out", str(prefix)])
        assert exit_info.value.code == 2
        assert "--min_distance_m" in capsys.readouterr().err


@pytest.mark.parametrize("words", [5, 40])  # one line, five lines
def test_a_long_scale_note_stays_below_the_panels(words: int) -> None:
    from hexwarp.analysis.plots import _add_note, _new_figure

    figure, axes = _new_figure(3, (5.0, 3.5), ncols=3)
    for ax in axes:
        ax.plot([0, 1], [0, 1])
        ax.set_xlabel("difficulty level")
    _add_note(figure, " ".join(["robots per cell, card, seeds;"] * words))
    figure.canvas.draw()
    renderer = figure.canvas.get_renderer()
    note_top = figure.texts[-1].get_window_extent(renderer).y1
    assert all(note_top < ax.get_tightbbox(renderer).y0 for ax in axes)  # x labels and ticks included


def test_cli_stress_selects_and_renames_methods_per_source(tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    """Two evaluations that both call their policy cpg_rl become two series, without copying rows."""
    def evaluation(path: Path, cpg_rl_successes: int) -> Path:
        write_success_records_csv(path, [SuccessRecord("cpg_rl", "waves", 1, i < cpg_rl_successes) for i in range(4)]
                                  + [SuccessRecord("cpg", "waves", 1, True)])
        return path

    first, second = evaluation(tmp_path / "s1.csv", 1), evaluation(tmp_path / "s2.csv", 3)
    prefix = tmp_path / "stress"
    assert main(["stress", "--records", f"2={first}#cpg_rl=seed1,cpg", f"2={second}#cpg_rl=seed2",
                 "--out", str(prefix)]) == 0
    rows = {r["method"]: (r["successes"], r["n"]) for r in csv.DictReader(prefix.with_suffix(".csv").open())}
    assert rows == {"seed1": ("1", "4"), "seed2": ("3", "4"), "cpg": ("1", "1")}  # second's cpg left out
    for spec, message in ((f"2={first}#foot_rl", "has no method foot_rl; it has: cpg, cpg_rl"),
                          (f"2={first}#", "SCALE=RECORDS_CSV[#METHOD[=NAME],...]")):
        with pytest.raises(SystemExit) as exit_info:
            main(["stress", "--records", spec, "--out", str(prefix)])
        assert exit_info.value.code == 2
        assert message in capsys.readouterr().err, spec
