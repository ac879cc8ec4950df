"""What the evaluations write and say: the episodes and gait CSVs, the scale note, the warnings."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from hexwarp.analysis.stats import read_episodes_as_records
from hexwarp.experiments.reports import (EPISODE_COLUMNS, off_block_warnings, success_note, success_warnings,
                                         write_episodes_csv, write_gait_csv)
from hexwarp.experiments.success_eval import EpisodeOutcome


def outcome(terrain: str = "waves", level: int = 0, *, no_contact: bool = True, distance: float = 10.0,
            height: float = 0.3, share: float = 1.0, overflow: int = 0, method: str = "cpg",
            gain: float = math.nan) -> EpisodeOutcome:
    return EpisodeOutcome(method, terrain, level, 0, no_contact, math.nan if no_contact else 2.0, share, distance,
                          height, overflow, min_distance_m=8.0, max_energy_gain_j_per_kg=gain)


def test_off_block_warnings_name_the_cells_that_mix_in_neighbours() -> None:
    outcomes = [outcome(share=0.2), outcome(share=0.3), outcome("slopes"),
                outcome(share=0.95, method="cpg_rl"), outcome(share=0.9, method="cpg_rl")]
    lines = off_block_warnings(outcomes)
    assert len(lines) == 1 and lines[0].startswith("cpg on waves") and "25%" in lines[0]
    assert "--training_blocks" in lines[0]
    assert off_block_warnings(outcomes, min_share=0.1) == []


def test_the_episodes_csv_names_every_outcome_and_re_scores_to_the_same_records(tmp_path: Path) -> None:
    outcomes = [outcome(), outcome(distance=1.0), outcome(no_contact=False), outcome("slopes", 9, height=1.7,
                                                                                        distance=412.0)]
    path = write_episodes_csv(tmp_path / "x_episodes.csv", outcomes)
    with path.open() as handle:
        rows = list(csv.DictReader(handle))
    assert tuple(rows[0]) == EPISODE_COLUMNS
    assert [r["outcome"] for r in rows] == ["success", "stalled", "fell", "thrown"]
    assert [r["thrown"] for r in rows] == ["0", "0", "0", "1"] and [r["stalled"] for r in rows] == ["0", "1", "0", "0"]
    records, thrown, stalled = read_episodes_as_records(path, 8.0)
    assert (thrown, stalled) == (1, 1)
    assert records == [o.record() for o in outcomes]  # the thrown episode is in, as a failure
    assert [r.success for r in records] == [True, False, False, False]


def test_thrown_episodes_are_counted_and_named_by_cell() -> None:
    outcomes = [outcome(), outcome("slopes", 9, height=1.7, distance=412.0), outcome("slopes", 9, height=0.9),
                outcome(distance=1.0), outcome(overflow=3)]
    lines = success_warnings(outcomes, min_progress=0.5)
    thrown = [line for line in lines if "thrown" in line]
    assert len(thrown) == 1 and "2 of 5 episodes were thrown" in thrown[0]
    assert "counted as failures" in thrown[0] and "('cpg', 'slopes', 9)" in thrown[0]
    assert any("1 of 5 episodes had no base contact but covered less than 8.0 m" in line for line in lines)
    assert any("1 of 5 episodes overflowed the contact budget" in line for line in lines)
    assert success_warnings([outcome()], 0.5) == []
    note = success_note(outcomes, robots_per_cell=4, seconds=None, confidence=0.95, device="CPU",
                        training_blocks=False, extra="seed 1")
    assert "0 tumbled and 2 thrown (failures)" in note and "1 stalled" in note and "whole-episode blocks" in note
    assert "1 with contact overflow" in note and note.endswith("; seed 1") and "task default (20 s)" in note
    assert "training map's blocks" in success_note(outcomes, robots_per_cell=4, seconds=2.0, confidence=0.95,
                                                   device="CPU", training_blocks=True)


def test_gait_csv_has_one_row_per_leg_or_one_per_body_metric(tmp_path: Path) -> None:
    metrics = {"cpg": {"duty_factor": np.linspace(0.5, 0.75, 6), "roll_rms": 0.02, "robots": 3}}
    path = write_gait_csv(tmp_path / "g.csv", metrics)
    with path.open() as handle:
        rows = list(csv.DictReader(handle))
    duty = [r for r in rows if r["metric"] == "duty_factor"]
    assert [r["leg"] for r in duty] == ["RF", "RM", "RB", "LB", "LM", "LF"]
    assert float(duty[-1]["value"]) == 0.75
    assert [(r["leg"], float(r["value"])) for r in rows if r["metric"] != "duty_factor"] == [("", 0.02), ("", 3.0)]


def test_the_energy_audit_tells_a_tumble_from_a_throw_in_the_csv_and_the_warnings(tmp_path: Path) -> None:
    """A base 1.2 m up on the robot's own energy tumbled; one the contacts gave 4 J/kg was thrown, even low."""
    outcomes = [outcome(gain=0.05), outcome("slopes", 9, height=1.2, distance=25.0, gain=0.1),
                outcome("slopes", 9, no_contact=False, height=0.4, gain=4.0)]
    assert [o.outcome for o in outcomes] == ["success", "tumbled", "thrown"]
    path = write_episodes_csv(tmp_path / "e_episodes.csv", outcomes)
    with path.open() as handle:
        rows = list(csv.DictReader(handle))
    assert [float(r["max_energy_gain_j_per_kg"]) for r in rows] == [0.05, 0.1, 4.0]
    assert [r["thrown"] for r in rows] == ["0", "0", "1"]
    records, thrown, stalled = read_episodes_as_records(path, 8.0)
    assert records == [o.record() for o in outcomes] and (thrown, stalled) == (1, 0)
    assert [r.outcome for r in records] == ["success", "tumbled", "thrown"]
    lines = success_warnings(outcomes, min_progress=0.5)
    assert any("1 of 3 episodes were thrown" in line and "J/kg" in line for line in lines)
    assert any("1 of 3 episodes tumbled" in line and "('cpg', 'slopes', 9)" in line for line in lines)
    note = success_note(outcomes, robots_per_cell=1, seconds=None, confidence=0.95, device="CPU",
                        training_blocks=False)
    assert "1 tumbled and 1 thrown (failures)" in note
