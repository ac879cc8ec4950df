"""Gait metrics on hand-made contact patterns, and the gait figures."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hexwarp.analysis.gait import (DUTY_FACTOR, FOOT_CLEARANCE, LEG_NAMES, PATH_PROGRESS, YAW_RATE_ERROR, Segment,
                                   cost_of_transport, duty_factor, foot_clearance, gait_quality, path_progress,
                                   rms_roll_pitch, stance_swing_segments, yaw_rate_error)
from hexwarp.analysis.plots import plot_gait_diagram, plot_gait_quality

from .test_curves import assert_real_png


def tripod_contact(cycles: int = 4, half_period: int = 5) -> np.ndarray:
    """Alternating tripods: RF, RB, LM together, then RM, LB, LF."""
    phase = (np.arange(cycles * 2 * half_period) // half_period) % 2 == 0
    group_a = np.array([True, False, True, False, True, False])  # RF RM RB LB LM LF
    return np.where(group_a[None, :], phase[:, None], ~phase[:, None])


def test_leg_order() -> None:
    assert LEG_NAMES == ("RF", "RM", "RB", "LB", "LM", "LF")


def test_duty_factor() -> None:
    np.testing.assert_array_equal(duty_factor(tripod_contact()), np.full(6, 0.5))
    contact = np.array([[1, 0], [1, 0], [1, 1], [0, 0]], dtype=bool)
    np.testing.assert_array_equal(duty_factor(contact), [0.75, 0.25])
    with pytest.raises(ValueError):
        duty_factor(np.ones(5, dtype=bool))


def test_segments_tile_the_sequence() -> None:
    contact = np.array([1, 1, 0, 0, 0, 1, 0], dtype=bool)
    assert stance_swing_segments(contact) == [
        Segment(0, 2, True), Segment(2, 5, False), Segment(5, 6, True), Segment(6, 7, False)
    ]
    assert stance_swing_segments(np.ones(3, dtype=bool)) == [Segment(0, 3, True)]
    assert stance_swing_segments(np.zeros(0, dtype=bool)) == []
    assert Segment(2, 5, False).length == 3


def test_foot_clearance_averages_swing_peaks() -> None:
    contact = np.array([0, 1, 0, 0, 1, 1, 0, 0, 0, 1, 0], dtype=bool)
    height = np.array([0.9, 0, 0.02, 0.05, 0, 0, 0.03, 0.07, 0.01, 0, 0.8])
    two_legs_contact = np.stack([contact, np.ones_like(contact)], axis=1)
    two_legs_height = np.stack([height, np.zeros_like(height)], axis=1)
    clearance = foot_clearance(two_legs_height, two_legs_contact)
    assert clearance[0] == pytest.approx((0.05 + 0.07) / 2)  # truncated swings at both ends ignored
    assert math.isnan(clearance[1])  # never swings
    with_edges = foot_clearance(two_legs_height, two_legs_contact, include_truncated=True)
    assert with_edges[0] == pytest.approx((0.9 + 0.05 + 0.07 + 0.8) / 4)
    with pytest.raises(ValueError):
        foot_clearance(two_legs_height[:, :1], two_legs_contact)


def test_rms_roll_pitch() -> None:
    roll = np.array([0.1, -0.1, 0.1, -0.1])
    pitch = np.full(4, 0.2)  # constant tilt counts: RMS is about zero, not about the mean
    assert rms_roll_pitch(roll, pitch) == pytest.approx((0.1, 0.2))


def test_cost_of_transport() -> None:
    power = np.array([10.0, 30.0])
    speed = np.array([0.1, 0.3])
    assert cost_of_transport(power, 2.0, 10.0, speed) == pytest.approx(20.0 / (2.0 * 10.0 * 0.2))
    assert math.isnan(cost_of_transport(power, 2.0, 9.81, np.zeros(2)))
    with pytest.raises(ValueError):
        cost_of_transport(power, 0.0, 9.81, speed)


def arc(speed: float, yaw_rate: float, seconds: float, dt: float) -> np.ndarray:
    """Base positions [T, 2] of a robot walking at ``speed`` while turning at ``yaw_rate`` (exact)."""
    t = np.arange(int(round(seconds / dt)) + 1) * dt
    if yaw_rate == 0.0:
        return np.stack([speed * t, np.zeros_like(t)], axis=1)
    radius = speed / yaw_rate
    return np.stack([radius * np.sin(yaw_rate * t), radius * (1.0 - np.cos(yaw_rate * t))], axis=1)


def test_path_progress_straight_arc_and_circles() -> None:
    dt = 0.005
    assert path_progress(arc(0.9, 0.0, 10.0, dt), 0.9, dt) == pytest.approx(1.0)
    assert path_progress(arc(0.45, 0.0, 10.0, dt), 0.9, dt) == pytest.approx(0.5)  # half the asked speed
    # a perfect follower of a 0.1 rad/s yaw command: the chord of its arc, sin(wT/2) / (wT/2)
    assert path_progress(arc(0.9, 0.1, 10.0, dt), 0.9, dt) == pytest.approx(math.sin(0.5) / 0.5)
    # speed tracked in the body frame, but turning at 1.4 rad/s: a circle of 0.64 m radius
    circling = path_progress(arc(0.9, 1.4, 10.0, dt), 0.9, dt)
    assert circling < 0.15
    assert circling == pytest.approx(2 * abs(math.sin(0.7 * 10.0)) / (1.4 * 10.0))
    assert math.isnan(path_progress(arc(0.9, 0.0, 1.0, dt), 0.0, dt))  # nothing commanded
    with pytest.raises(ValueError):
        path_progress(np.zeros((5, 3)), 0.9, dt)
    with pytest.raises(ValueError):
        path_progress(np.zeros((5, 2)), 0.9, 0.0)


def test_yaw_rate_error() -> None:
    assert yaw_rate_error(np.full(50, 0.1), 0.1) == pytest.approx(0.0)
    assert yaw_rate_error(np.array([1.5, -1.3]), np.array([0.1, -0.1])) == pytest.approx(1.3)
    with pytest.raises(ValueError):
        yaw_rate_error(np.zeros(0), 0.0)


def test_gait_quality_bundle() -> None:
    contact = tripod_contact()
    height = np.where(contact, 0.0, 0.04)
    metrics = gait_quality(contact, height, np.zeros(len(contact)), np.zeros(len(contact)))
    np.testing.assert_array_equal(metrics[DUTY_FACTOR], np.full(6, 0.5))
    np.testing.assert_allclose(metrics[FOOT_CLEARANCE], np.full(6, 0.04))
    assert "cost_of_transport" not in metrics
    with_cot = gait_quality(contact, height, np.zeros(40), np.zeros(40), power=np.ones(40), mass=1.0,
                            speed=np.ones(40))
    assert with_cot["cost_of_transport"] == pytest.approx(1 / 9.81)
    assert with_cot["base_speed"] == pytest.approx(1.0)
    assert YAW_RATE_ERROR not in with_cot and PATH_PROGRESS not in with_cot
    following = gait_quality(contact, height, np.zeros(40), np.zeros(40), yaw_rate=np.full(40, 0.3),
                             yaw_rate_command=np.zeros(40), base_xy=arc(1.0, 0.0, 39 * 0.01, 0.01),
                             commanded_speed=np.full(40, 1.0), dt=0.01)
    assert following[YAW_RATE_ERROR] == pytest.approx(0.3)
    assert following[PATH_PROGRESS] == pytest.approx(1.0)


def test_gait_figures(tmp_path: Path) -> None:
    contact = tripod_contact()
    assert_real_png(plot_gait_diagram(contact, 0.02, tmp_path / "gait.png"))
    with pytest.raises(ValueError):
        plot_gait_diagram(contact[:, :4], 0.02, tmp_path / "bad.png")
    height = np.where(contact, 0.0, 0.04)
    rng = np.random.default_rng(0)
    metrics = {
        method: gait_quality(contact, height * (1 + i), rng.normal(0, 0.05, 40), rng.normal(0, 0.03, 40))
        for i, method in enumerate(("foot_rl", "cpg", "cpg_rl"))
    }
    assert_real_png(plot_gait_quality(metrics, tmp_path / "quality.png", scale_note="1 rollout each"))
    for i, m in enumerate(metrics.values()):  # the fourth panel, command following
        m.update({YAW_RATE_ERROR: 0.1 * (i + 1), PATH_PROGRESS: 0.9 - 0.3 * i})
    assert_real_png(plot_gait_quality(metrics, tmp_path / "following.png", scale_note="1 rollout each"))
