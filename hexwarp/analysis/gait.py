"""Gait-quality metrics from recorded rollouts (plain numpy, one robot per call).

Arrays are time-major: ``contact[T, L]`` is True while leg ``l`` is in stance at
step ``t``. Legs are ordered like the robot's action/contact vectors.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

LEG_NAMES: tuple[str, ...] = ("RF", "RM", "RB", "LB", "LM", "LF")

# Keys of the metrics dict that gait_quality() returns and plots.plot_gait_quality() reads.
DUTY_FACTOR = "duty_factor"
FOOT_CLEARANCE = "foot_clearance"
ROLL_RMS = "roll_rms"
PITCH_RMS = "pitch_rms"
COST_OF_TRANSPORT = "cost_of_transport"
YAW_RATE_ERROR = "yaw_rate_error"
PATH_PROGRESS = "path_progress"
BASE_SPEED = "base_speed"


@dataclass(frozen=True)
class Segment:
    """Half-open step range ``[start, stop)`` in which a leg is in one phase."""

    start: int
    stop: int
    stance: bool

    @property
    def length(self) -> int:
        return self.stop - self.start


def _as_contact_matrix(contact: np.ndarray) -> np.ndarray:
    matrix = np.asarray(contact).astype(bool)
    if matrix.ndim != 2 or matrix.shape[0] == 0:
        raise ValueError(f"contact must be [T, L] with T > 0, got shape {matrix.shape}")
    return matrix


def duty_factor(contact: np.ndarray) -> np.ndarray:
    """Fraction of steps each leg spends in stance, shape [L].

    0.5 for a tripod gait, about 2/3 for a tetrapod gait, 5/6 for a wave gait.
    """
    return _as_contact_matrix(contact).mean(axis=0)


def stance_swing_segments(contact: np.ndarray) -> list[Segment]:
    """Split one leg's contact sequence [T] into alternating stance/swing runs.

    The segments tile ``[0, T)`` in order; the first and last may be truncated by
    the recording window. Used for gait diagrams and per-swing statistics.
    """
    flags = np.asarray(contact).astype(bool)
    if flags.ndim != 1:
        raise ValueError(f"contact must be one leg's sequence [T], got shape {flags.shape}")
    if flags.size == 0:
        return []
    change_points = np.flatnonzero(flags[1:] != flags[:-1]) + 1
    starts = np.concatenate(([0], change_points))
    stops = np.concatenate((change_points, [flags.size]))
    return [Segment(int(a), int(b), bool(flags[a])) for a, b in zip(starts, stops, strict=True)]


def foot_clearance(
    foot_z_above_ground: np.ndarray, contact: np.ndarray, *, include_truncated: bool = False
) -> np.ndarray:
    """Mean over swing phases of the peak foot height in that swing, shape [L].

    A swing phase is a maximal run of ``contact == False``. Its peak height is what
    decides whether the foot clears an obstacle, so we average peaks rather than all
    swing samples. Swings cut by the start or end of the recording are skipped
    unless ``include_truncated`` (their peak may not have happened yet). A leg with
    no (complete) swing phase gets nan.
    """
    heights = np.asarray(foot_z_above_ground, dtype=np.float64)
    flags = _as_contact_matrix(contact)
    if heights.shape != flags.shape:
        raise ValueError(f"foot heights {heights.shape} and contact {flags.shape} differ in shape")
    steps = flags.shape[0]
    clearance = np.full(flags.shape[1], np.nan)
    for leg in range(flags.shape[1]):
        peaks = [
            heights[seg.start : seg.stop, leg].max()
            for seg in stance_swing_segments(flags[:, leg])
            if not seg.stance and (include_truncated or (seg.start > 0 and seg.stop < steps))
        ]
        if peaks:
            clearance[leg] = float(np.mean(peaks))
    return clearance


def rms(signal: np.ndarray) -> float:
    """Root mean square about zero (not about the mean): a constant tilt counts."""
    values = np.asarray(signal, dtype=np.float64)
    if values.size == 0:
        raise ValueError("rms of an empty signal")
    return float(np.sqrt(np.mean(values**2)))


def rms_roll_pitch(roll: np.ndarray, pitch: np.ndarray) -> tuple[float, float]:
    """RMS of base roll and pitch [T] (same unit as given, normally rad): body steadiness."""
    return rms(roll), rms(pitch)


def cost_of_transport(power: np.ndarray, mass: float, g: float, speed: np.ndarray) -> float:
    """Dimensionless cost of transport, ``mean(P) / (m * g * mean(v))``.

    ``power[T]`` is the power spent (W), e.g. sum over joints of ``|tau * omega|``;
    ``speed[T]`` the base's horizontal speed (m/s). Taking the ratio of means equals
    energy over (weight * distance) for uniform steps, and stays finite when the
    robot briefly stands still. Returns nan when the mean speed is not positive
    (no distance covered, CoT undefined).
    """
    if mass <= 0 or g <= 0:
        raise ValueError("mass and g must be positive")
    mean_power = float(np.mean(np.asarray(power, dtype=np.float64)))
    mean_speed = float(np.mean(np.asarray(speed, dtype=np.float64)))
    if mean_speed <= 0:
        return float("nan")
    return mean_power / (mass * g * mean_speed)


def yaw_rate_error(yaw_rate: np.ndarray, command: np.ndarray) -> float:
    """Mean ``|yaw rate - commanded yaw rate|`` over a rollout [T] (rad/s).

    The tracking terms reward heading and speed separately, so a policy can earn most of the
    speed term while turning far faster than asked; this is the part of that it gives up.
    """
    yaw_rate = np.asarray(yaw_rate, dtype=np.float64)
    command = np.broadcast_to(np.asarray(command, dtype=np.float64), yaw_rate.shape)
    if yaw_rate.size == 0:
        raise ValueError("yaw_rate_error of an empty rollout")
    return float(np.mean(np.abs(yaw_rate - command)))


def path_progress(base_xy: np.ndarray, commanded_speed: np.ndarray, dt: float) -> float:
    """Net displacement over the path length the command asks for: ``|xy[-1] - xy[0]| / sum(|v_cmd| dt)``.

    ``base_xy[T, 2]`` is the base position in the world (m), ``commanded_speed[T]`` the commanded
    planar speed (m/s). 1 is a straight walk at the commanded speed; a robot that stands or walks
    in circles scores near 0 however well its body-frame speed tracks. A yaw command of w over
    the rollout's T seconds bends even a perfect follower's path into an arc, whose chord is
    ``sin(wT/2) / (wT/2)`` of its length (0.96 for 0.1 rad/s over 10 s). nan when nothing is commanded.
    """
    base_xy = np.asarray(base_xy, dtype=np.float64)
    if base_xy.ndim != 2 or base_xy.shape[1] != 2 or len(base_xy) < 2:
        raise ValueError(f"base_xy must be [T>=2, 2], got {base_xy.shape}")
    if dt <= 0:
        raise ValueError("dt must be positive")
    speed = np.broadcast_to(np.abs(np.asarray(commanded_speed, dtype=np.float64)), (len(base_xy),))
    asked = float(np.sum(speed[1:]) * dt)  # T-1 intervals between the T recorded positions
    if asked <= 0:
        return float("nan")
    return float(np.linalg.norm(base_xy[-1] - base_xy[0]) / asked)


def gait_quality(
    contact: np.ndarray,
    foot_z_above_ground: np.ndarray,
    roll: np.ndarray,
    pitch: np.ndarray,
    *,
    power: np.ndarray | None = None,
    mass: float | None = None,
    g: float = 9.81,
    speed: np.ndarray | None = None,
    yaw_rate: np.ndarray | None = None,
    yaw_rate_command: np.ndarray | None = None,
    base_xy: np.ndarray | None = None,
    commanded_speed: np.ndarray | None = None,
    dt: float | None = None,
) -> dict[str, Any]:
    """All metrics of one rollout in the dict layout that plot_gait_quality() expects.

    Cost of transport is included only when power, mass and speed are all given; the mean base
    speed when speed is (with path progress it tells walking in circles from standing still); the
    yaw-rate error when yaw_rate and yaw_rate_command are; path progress when base_xy,
    commanded_speed and dt are.
    """
    roll_rms, pitch_rms = rms_roll_pitch(roll, pitch)
    metrics: dict[str, Any] = {
        DUTY_FACTOR: duty_factor(contact),
        FOOT_CLEARANCE: foot_clearance(foot_z_above_ground, contact),
        ROLL_RMS: roll_rms,
        PITCH_RMS: pitch_rms,
    }
    if power is not None and mass is not None and speed is not None:
        metrics[COST_OF_TRANSPORT] = cost_of_transport(power, mass, g, speed)
    if speed is not None:
        metrics[BASE_SPEED] = float(np.mean(np.asarray(speed, dtype=np.float64)))
    if yaw_rate is not None and yaw_rate_command is not None:
        metrics[YAW_RATE_ERROR] = yaw_rate_error(yaw_rate, yaw_rate_command)
    if base_xy is not None and commanded_speed is not None and dt is not None:
        metrics[PATH_PROGRESS] = path_progress(base_xy, commanded_speed, dt)
    return metrics
