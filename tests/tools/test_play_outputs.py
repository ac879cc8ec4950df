"""play.py on the plain CPG (no checkpoint): figures, rollout_report.json and the controller export."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from hexwarp.tools import play

PNGS = ("gait_diagram.png", "velocity_tracking.png", "oscillator_phases.png", "joint_torques.png")
SUMMARY_KEYS = ("num_envs", "steps", "seconds", "mean_forward_speed", "mean_command_speed", "forward_speed_error",
                "mean_lin_vel_tracking_error", "mean_yaw_rate_tracking_error", "mean_distance_m", "falls",
                "fall_rate_per_env", "episodes_ended")


@pytest.fixture(scope="module")
def played(tmp_path_factory):
    """One play of the plain CPG into its default folder: <log_root>/<task>/play/play_<stamp>."""
    root = tmp_path_factory.mktemp("logs")
    summary = play.main(["--task", "hexapod_flat_cpg", "--num_envs", "2", "--seconds", "1.5", "--seed", "2",
                         "--log_root", str(root), "--export"])
    out = Path(summary["folder"])
    assert out.parent == root / "hexapod_flat_cpg" / "play" and out.name.startswith("play_")
    return out, summary


def test_a_second_play_writes_a_folder_of_its_own(played):
    """Even in the same second: the first play's summary and figures stay as they were."""
    out, summary = played
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    again = play.main(["--task", "hexapod_flat_cpg", "--num_envs", "1", "--seconds", "0.05", "--no_plots",
                       "--log_root", str(out.parents[2])])
    assert Path(again["folder"]).parent == out.parent and again["folder"] != summary["folder"]
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert json.loads((Path(again["folder"]) / "play_summary.json").read_text())["steps"] == 10
    assert not [p for p in out.parent.rglob(".tmp_*")]


def test_files_written(played):
    out, summary = played
    for name in PNGS + ("rollout_report.json", "play_summary.json"):
        assert (out / name).stat().st_size > 1000, name
    exported = out.parent / "exported"  # exports belong to the run (the plain CPG's: its play folder), not to one play
    assert (exported / "controller.onnx").exists() and (exported / "controller.json").exists()
    for name in PNGS:  # real figures, not empty canvases
        from matplotlib.image import imread

        img = imread(out / name)
        assert img.shape[0] > 300 and img.shape[1] > 600 and img[..., :3].std() > 0.05
    with open(out / "play_summary.json") as f:
        on_disk = json.load(f)
    for key in SUMMARY_KEYS:  # play.py's summary keeps its keys
        assert key in on_disk and key in summary
    assert on_disk["steps"] == 300 and on_disk["num_envs"] == 2


def test_report_is_sane(played):
    out, _ = played
    with open(out / "rollout_report.json") as f:
        r = json.load(f)
    duty = r["duty_factor"]
    assert list(duty) == ["RF", "RM", "RB", "LB", "LM", "LF"]
    assert all(0.0 < d < 1.0 for d in duty.values()), duty
    # tripod: legs of one tripod touch down together, the two tripods alternate
    assert r["phase_groups"] == [["RF", "RB", "LM"], ["RM", "LB", "LF"]]
    assert r["contact_agreement_within_groups"] > 0.7
    assert r["contact_agreement_between_groups"] < 0.5
    rel = r["oscillator_phase_rel_RF_rad"]
    for leg in ("RB", "LM"):
        assert abs(rel[leg]) < 0.05
    for leg in ("RM", "LB", "LF"):
        assert abs(abs(rel[leg]) - math.pi) < 0.05
    assert 1.5 < r["oscillator_frequency_hz"] < 2.5
    assert r["falls"] == 0
    assert 0.3 < r["measured_mean"]["vx_m_s"] < 2.0  # the plain CPG walks forward
    assert 0.05 < r["cost_of_transport"] < 10.0
    assert r["tracking_error"]["vx_mean_abs_m_s"] >= 0.0
    assert 0.0 < r["torque_peak_over_limit"]["femur"] <= 1.0 + 1e-6
    assert np.isfinite(r["mean_mechanical_power_w"]) and r["mean_mechanical_power_w"] > 0
