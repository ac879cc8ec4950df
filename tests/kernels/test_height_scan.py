"""Height-scan kernel against a float64 NumPy reference, and under graph capture (CPU, and CUDA if any)."""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp

from hexwarp.kernels.height_scan import height_scan, scan_points
from hexwarp.terrain import TerrainCfg, generate_terrain

COORDS = 25  # per world: base pos 3 + quat 4 + 18 joints
TMAP = generate_terrain(TerrainCfg(num_levels=2, num_cols=3, block_size=(4.0, 4.0), border_size=1.0,
                                   wave_wavelength=4.0, type_proportions=(("stairs", 1.0), ("wave", 1.0),
                                                                          ("random_uniform", 1.0)), seed=5))


def _quat_xyzw(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """ZYX Euler angles to quaternions (x, y, z, w)."""
    cr, sr, cp, sp, cy, sy = (f(a / 2) for a in (roll, pitch, yaw) for f in (np.cos, np.sin))
    return np.stack([sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy], axis=1)


def _reference(base: np.ndarray, quat: np.ndarray, points: np.ndarray, terrain: bool, clip) -> np.ndarray:
    """float64: the heading is read off the rotated body x axis, not off a yaw formula."""
    x, y, z, w = quat.T
    heading_x = 1 - 2 * (y * y + z * z)  # first column of the rotation matrix
    heading_y = 2 * (x * y + w * z)
    yaw = np.arctan2(heading_y, heading_x)
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    world_x = base[:, :1] + c * points[None, :, 0] - s * points[None, :, 1]
    world_y = base[:, 1:2] + s * points[None, :, 0] + c * points[None, :, 1]
    ground = TMAP.height_at(world_x, world_y) if terrain else np.zeros_like(world_x)
    return np.clip(base[:, 2:3] - ground, *clip)


def _terrain(device: str, on: bool) -> dict:
    if not on:
        return {"has_terrain": 0, "heights": wp.zeros((2, 2), dtype=wp.float32, device=device),
                "origin_x": 0.0, "origin_y": 0.0, "inv_scale": 1.0}
    return {"has_terrain": 1, "heights": wp.array(TMAP.heights, dtype=wp.float32, device=device),
            "origin_x": TMAP.origin_xy[0], "origin_y": TMAP.origin_xy[1], "inv_scale": 1.0 / TMAP.horizontal_scale}


def _poses(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    size_x, size_y = TMAP.size_xy
    # some bases off the map (the lookup clamps to its edge), heights from below to above the clip
    base = np.stack([rng.uniform(-2.0, size_x, n), rng.uniform(-2.0, size_y, n), rng.uniform(-0.5, 1.5, n)], axis=1)
    quat = _quat_xyzw(rng.uniform(-0.6, 0.6, n), rng.uniform(-0.6, 0.6, n), rng.uniform(-np.pi, np.pi, n))
    return base, quat


def _joint_q(base: np.ndarray, quat: np.ndarray, device: str) -> wp.array:
    q = np.zeros((base.shape[0], COORDS), dtype=np.float32)
    q[:, :3], q[:, 3:7] = base, quat
    q[:, 7:] = 0.3  # joints: never read
    return wp.array(q.ravel(), dtype=wp.float32, device=device)


def test_scan_points_match_legged_gym_grid() -> None:
    pts = scan_points((17, 11), 0.1)
    assert pts.shape == (187, 2)
    np.testing.assert_allclose(np.unique(pts[:, 0]), np.linspace(-0.8, 0.8, 17), atol=1e-12)
    np.testing.assert_allclose(np.unique(pts[:, 1]), np.linspace(-0.5, 0.5, 11), atol=1e-12)
    np.testing.assert_allclose(pts[:11, 0], -0.8)  # x-major: the first 11 points are the rear row
    np.testing.assert_allclose(pts[1], (-0.8, -0.4), atol=1e-12)


@pytest.mark.parametrize("on_terrain", [True, False])
def test_height_scan_matches_reference(on_terrain: bool) -> None:
    n, clip = 64, (-0.4, 0.9)
    base, quat = _poses(n, seed=1)
    points = scan_points((5, 3), 0.13)
    scan = wp.zeros((n, len(points)), dtype=wp.float32, device="cpu")
    height_scan(_joint_q(base, quat, "cpu"), COORDS, wp.array(points, dtype=wp.vec2, device="cpu"),
                _terrain("cpu", on_terrain), clip, scan)
    expected = _reference(base, quat, points, on_terrain, clip)
    np.testing.assert_allclose(scan.numpy(), expected, atol=2e-5, rtol=0)
    assert (expected == clip[0]).any() and (expected == clip[1]).any()  # both clip ends exercised
    if on_terrain:  # the scan does see the terrain: it differs from the flat-ground answer
        assert np.abs(expected - _reference(base, quat, points, False, clip)).max() > 0.05
    else:  # flat ground: every point of a robot reads the same (its clipped base height)
        np.testing.assert_array_equal(scan.numpy(), np.repeat(scan.numpy()[:, :1], len(points), axis=1))


def test_height_scan_yaw_frame_and_nonfinite() -> None:
    """A pure yaw of 90 deg turns the forward point to +y; roll and pitch do not move the points."""
    base = np.array([[2.0, 3.0, 0.8], [2.0, 3.0, 0.8], [np.nan, 3.0, 0.8]])
    quat = _quat_xyzw(np.array([0.0, 0.5, 0.0]), np.array([0.0, -0.4, 0.0]), np.array([np.pi / 2] * 3))
    points = np.array([[1.0, 0.0]])
    scan = wp.zeros((3, 1), dtype=wp.float32, device="cpu")
    height_scan(_joint_q(base, quat, "cpu"), COORDS, wp.array(points, dtype=wp.vec2, device="cpu"),
                _terrain("cpu", True), (-5.0, 5.0), scan)
    out = scan.numpy()[:, 0]
    assert out[0] == pytest.approx(0.8 - float(TMAP.height_at(2.0, 4.0)), abs=2e-5)
    assert out[1] == pytest.approx(out[0], abs=1e-6)
    assert out[2] == 0.0


def test_height_scan_under_graph_capture(device: str) -> None:
    """Recorded once and replayed (CUDA graph, or Warp's CPU replay): the same numbers as an eager launch."""
    n, clip = 16, (-1.0, 1.0)
    base, quat = _poses(n, seed=2)
    points = wp.array(scan_points((17, 11), 0.1), dtype=wp.vec2, device=device)
    joint_q = _joint_q(base, quat, device)
    terrain = _terrain(device, True)
    eager = wp.zeros((n, points.shape[0]), dtype=wp.float32, device=device)
    graphed = wp.zeros_like(eager)
    height_scan(joint_q, COORDS, points, terrain, clip, eager)  # also compiles before the capture
    launch = height_scan(joint_q, COORDS, points, terrain, clip, graphed, record_cmd=True)
    with wp.ScopedCapture(device=device) as cap:
        launch.launch()
    wp.capture_launch(cap.graph)
    np.testing.assert_array_equal(graphed.numpy(), eager.numpy())
    # the replay reads the current state: move every base up 0.1 m and replay again
    moved = _joint_q(base + np.array([0.0, 0.0, 0.1]), quat, device)
    wp.copy(joint_q, moved)
    wp.capture_launch(cap.graph)
    expected = _reference(base + np.array([0.0, 0.0, 0.1]), quat, scan_points((17, 11), 0.1), True, clip)
    np.testing.assert_allclose(graphed.numpy(), expected, atol=2e-5, rtol=0)
