"""Terrain map, heightfield placement in Newton, height sampler and curriculum (CPU)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from hexwarp.terrain import (
    TerrainCfg,
    TerrainCurriculum,
    TerrainHeightSampler,
    TerrainMap,
    export_mesh,
    generate_terrain,
)
from sphere_drops import settle_spheres

# 3 levels x 3 columns of 4 m blocks: one column each of random_uniform, wave, slope.
SMALL_CFG = TerrainCfg(num_levels=3, num_cols=3, block_size=(4.0, 4.0), border_size=1.0, wave_wavelength=4.0, seed=7)


@pytest.fixture(scope="module")
def small_map() -> TerrainMap:
    return generate_terrain(SMALL_CFG)


@pytest.fixture(scope="module")
def default_map() -> TerrainMap:
    return generate_terrain(TerrainCfg())


def _cols_of(tmap: TerrainMap, terrain_type: str) -> list[int]:
    return [col for col, name in enumerate(tmap.col_types) if name == terrain_type]


def _max_slope_deg(block: np.ndarray, spacing: float) -> float:
    grad_y, grad_x = np.gradient(block.astype(np.float64), spacing)
    return math.degrees(math.atan(float(np.hypot(grad_x, grad_y).max())))


# --------------------------------------------------------------------------- layout
def test_default_map_size_and_column_types(default_map: TerrainMap) -> None:
    cfg = default_map.cfg
    # 10 levels x 8 m along x, 20 columns x 8 m along y, 25 m border, 0.1 m vertices.
    assert default_map.heights.shape == (2 * 250 + 20 * 80 + 1, 2 * 250 + 10 * 80 + 1)
    assert default_map.heights.dtype == np.float32
    assert default_map.size_xy == pytest.approx((130.0, 210.0))
    assert default_map.origin_xy == (-25.0, -25.0)
    assert default_map.origins.shape == (10, 20, 3) and default_map.origins.dtype == np.float32
    assert default_map.col_types == ("random_uniform",) * 7 + ("wave",) * 7 + ("slope",) * 6
    assert cfg.max_wave_slope_deg == pytest.approx(19.46, abs=0.01)


def test_column_types_follow_proportions() -> None:
    cfg = replace(SMALL_CFG, num_cols=8, type_proportions=(("flat", 1.0), ("wave", 3.0), ("slope", 0.0)))
    tmap = generate_terrain(cfg)
    assert tmap.col_types == ("flat",) * 2 + ("wave",) * 6
    assert np.all(tmap.block_heights(2, 0) == 0.0)


def test_origins_are_block_centres(small_map: TerrainMap) -> None:
    size_x, size_y = SMALL_CFG.block_size
    for level in range(3):
        for col in range(3):
            x, y, z = small_map.origins[level, col]
            assert (x, y) == pytest.approx(((level + 0.5) * size_x, (col + 0.5) * size_y))
            assert z == pytest.approx(float(small_map.height_at(x, y)), abs=1e-6)


# --------------------------------------------------------------------------- per-type ranges, measured from heights
def test_random_uniform_range_constant_over_levels(small_map: TerrainMap) -> None:
    (col,) = _cols_of(small_map, "random_uniform")
    low, high = SMALL_CFG.random_height_range
    for level in range(SMALL_CFG.num_levels):
        block = small_map.heights[small_map.block_slices(level, col)]
        assert block.min() >= low - 1e-6 and block.max() <= high + 1e-6
        assert np.ptp(block) == pytest.approx(0.06, abs=0.003)
        assert small_map.block_params[level, col] == pytest.approx(0.06)


def test_random_uniform_can_scale_with_level() -> None:
    tmap = generate_terrain(replace(SMALL_CFG, random_scales_with_level=True))
    (col,) = _cols_of(tmap, "random_uniform")
    ptp = [np.ptp(tmap.heights[tmap.block_slices(level, col)]) for level in range(3)]
    assert ptp[0] == 0.0
    assert ptp[1] == pytest.approx(0.03, abs=0.002)
    assert ptp[2] == pytest.approx(0.06, abs=0.003)


def test_wave_amplitude_per_level(small_map: TerrainMap) -> None:
    (col,) = _cols_of(small_map, "wave")
    for level in range(SMALL_CFG.num_levels):
        amplitude = SMALL_CFG.level_parameter(level) * SMALL_CFG.wave_amplitude_max
        block = small_map.block_heights(level, col)
        assert block.max() == pytest.approx(amplitude, abs=1e-4)
        assert block.min() == pytest.approx(-amplitude, abs=1e-4)
        assert small_map.block_params[level, col] == pytest.approx(amplitude)
        # Whole periods: every block edge is at z = 0, so neighbours join without a step.
        for edge in (block[0], block[-1], block[:, 0], block[:, -1]):
            assert np.abs(edge).max() < 1e-6


def test_max_wave_slope_measured(small_map: TerrainMap, default_map: TerrainMap) -> None:
    for tmap in (small_map, default_map):
        cfg = tmap.cfg
        col = _cols_of(tmap, "wave")[0]
        measured = _max_slope_deg(tmap.block_heights(cfg.num_levels - 1, col), cfg.horizontal_scale)
        assert measured == pytest.approx(cfg.max_wave_slope_deg, abs=0.3)
    assert default_map.cfg.max_wave_slope_deg < 20.0  # walkable: gentler than 20 deg at 0.45 m amplitude


def test_slope_angle_per_level(small_map: TerrainMap) -> None:
    (col,) = _cols_of(small_map, "slope")
    spacing = SMALL_CFG.horizontal_scale
    face_length = 0.5 * SMALL_CFG.block_size[0] - 0.5 * SMALL_CFG.slope_platform_size  # 1.5 m
    face_vertices = round(face_length / spacing)
    for level in range(SMALL_CFG.num_levels):
        expected_deg = SMALL_CFG.level_parameter(level) * SMALL_CFG.slope_angle_max_deg
        block = small_map.block_heights(level, col).astype(np.float64)
        middle_row = block[block.shape[0] // 2]
        rise = np.diff(middle_row[: face_vertices + 1]) / spacing  # climbing face from the block edge
        assert np.degrees(np.arctan(rise)) == pytest.approx(np.full(face_vertices, expected_deg), abs=0.05)
        centre = block.shape[0] // 2
        half_platform = round(0.5 * SMALL_CFG.slope_platform_size / spacing)
        platform = block[centre - half_platform : centre + half_platform + 1, centre - half_platform : centre + half_platform + 1]
        assert np.ptp(platform) < 1e-6
        assert platform.mean() == pytest.approx(math.tan(math.radians(expected_deg)) * face_length, abs=1e-5)
        assert small_map.block_params[level, col] == pytest.approx(expected_deg)


def test_alternating_slopes_make_hills_and_pits() -> None:
    cfg = replace(SMALL_CFG, num_cols=2, type_proportions=(("slope", 1.0),))
    tmap = generate_terrain(cfg)
    assert tmap.origins[2, 0, 2] == pytest.approx(math.tan(math.radians(15.0)) * 1.5, abs=1e-5)
    assert tmap.origins[2, 1, 2] == pytest.approx(-math.tan(math.radians(15.0)) * 1.5, abs=1e-5)
    assert tmap.block_params[2].tolist() == pytest.approx([15.0, -15.0])
    down = generate_terrain(replace(cfg, slope_direction="down"))
    assert np.all(down.origins[2, :, 2] < -0.3)


# --------------------------------------------------------------------------- seeds
def test_same_seed_same_map_other_seed_other_random_blocks(small_map: TerrainMap) -> None:
    again = generate_terrain(SMALL_CFG)
    np.testing.assert_array_equal(again.heights, small_map.heights)
    other = generate_terrain(replace(SMALL_CFG, seed=8))
    for level in range(3):
        for col, name in enumerate(small_map.col_types):
            same = np.array_equal(other.block_heights(level, col), small_map.block_heights(level, col))
            assert same == (name != "random_uniform"), (level, name)


# --------------------------------------------------------------------------- world placement
def test_sampler_matches_origins_and_numpy_twin(small_map: TerrainMap) -> None:
    sampler = TerrainHeightSampler(small_map)
    origins = torch.as_tensor(small_map.origins)
    centres = origins[..., :2].reshape(-1, 2)
    torch.testing.assert_close(sampler.sample(centres), origins[..., 2].reshape(-1), atol=1e-5, rtol=0.0)
    generator = torch.Generator().manual_seed(0)
    points = torch.rand(500, 2, generator=generator) * 16.0 - 2.0  # includes points off the map (clamped)
    expected = small_map.height_at(points[:, 0].numpy(), points[:, 1].numpy())
    np.testing.assert_allclose(sampler.sample(points).numpy(), expected, atol=1e-5)


def test_spheres_rest_on_newton_heightfield(small_map: TerrainMap) -> None:
    """Spheres dropped on the top level land at sampler height + radius: the heightfield is placed right."""
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    radius, top = 0.05, SMALL_CFG.num_levels - 1
    size_x, size_y = SMALL_CFG.block_size
    drop_xy: list[tuple[float, float]] = [(-0.5, 5.0)]  # flat border
    allowed_roll = [0.01]  # how far each sphere may roll from its drop point, m
    for col, name in enumerate(small_map.col_types):
        corner_x, corner_y = top * size_x, col * size_y
        if name == "wave":  # both troughs of the block (sin(kx) sin(ky) = -1), stable rest points
            drop_xy += [(corner_x + 1.0, corner_y + 3.0), (corner_x + 3.0, corner_y + 1.0)]
            allowed_roll += [0.01, 0.01]
        elif name == "slope":  # the spawn platform on top of the 15 deg pyramid
            drop_xy += [(corner_x + 2.0, corner_y + 2.0)]
            allowed_roll += [0.01]
        else:  # rough blocks: the sphere rolls into a nearby pocket but stays on the block
            drop_xy += [(corner_x + 2.0, corner_y + 2.0), (corner_x + 1.3, corner_y + 2.7)]
            allowed_roll += [0.7, 0.7]
    sampler = TerrainHeightSampler(small_map)
    ground = sampler.sample(torch.tensor(drop_xy)).tolist()

    starts = [(x, y, z + radius + 0.1) for (x, y), z in zip(drop_xy, ground)]
    final = torch.as_tensor(settle_spheres(small_map, SMALL_CFG, starts, radius))
    rest_height = sampler.sample(final[:, :2]) + radius
    np.testing.assert_allclose(final[:, 2].numpy(), rest_height.numpy(), atol=0.01)
    # Each sphere stayed where it was dropped (stable points) or on its own block (rough terrain).
    rolled = np.linalg.norm(final[:, :2].numpy() - np.array(drop_xy), axis=1)
    assert np.all(rolled <= np.array(allowed_roll)), rolled
    assert small_map.block_params[top, _cols_of(small_map, "wave")[0]] == pytest.approx(0.45)


def test_export_mesh_matches_heights(small_map: TerrainMap, tmp_path) -> None:
    import trimesh

    for suffix in (".obj", ".ply"):
        path = export_mesh(small_map, tmp_path / f"terrain{suffix}")
        mesh = trimesh.load(path, process=False, force="mesh")
        rows, cols = small_map.heights.shape
        assert len(mesh.vertices) == rows * cols and len(mesh.faces) == 2 * (rows - 1) * (cols - 1)
        assert mesh.vertices[:, 2].max() == pytest.approx(float(small_map.heights.max()), abs=1e-5)
        assert mesh.bounds[0, :2] == pytest.approx(small_map.origin_xy)
        assert float(mesh.face_normals[:, 2].min()) > 0.0  # all faces point up


# --------------------------------------------------------------------------- curriculum
def _curriculum(num_envs: int = 6, max_init_level: int = 0) -> TerrainCurriculum:
    origins = generate_terrain(replace(SMALL_CFG, num_levels=4)).origins
    return TerrainCurriculum(origins, num_envs, promote_distance=2.0, max_init_level=max_init_level, seed=3)


def test_curriculum_init() -> None:
    curriculum = _curriculum(num_envs=200, max_init_level=1)
    assert curriculum.levels.dtype == torch.long and curriculum.cols.dtype == torch.long
    assert set(curriculum.levels.tolist()) == {0, 1}
    assert set(curriculum.cols.tolist()) == {0, 1, 2}
    assert torch.equal(_curriculum(200, 1).levels, curriculum.levels)  # seeded
    with pytest.raises(ValueError, match="max_init_level"):
        _curriculum(max_init_level=4)


def test_curriculum_promotion_demotion_and_wrap() -> None:
    curriculum = _curriculum()
    curriculum.levels[:] = torch.tensor([1, 1, 1, 0, 3, 2])
    commanded = torch.full((6,), 3.0)  # demote below 1.5 m; promote above 2.0 m
    walked = torch.tensor([2.5, 1.7, 0.5, 0.1, 2.5, 1.0])
    curriculum.update(torch.arange(6), walked, commanded)
    assert curriculum.levels[:4].tolist() == [2, 1, 0, 0]  # up, stay, down, clamped at 0
    assert 0 <= int(curriculum.levels[4]) < 4  # passed the top level: random level
    assert int(curriculum.levels[5]) == 1
    # Promotion wins when both hold (a large commanded distance would demote).
    curriculum.levels[:] = 1
    curriculum.update(torch.tensor([0, 1]), torch.tensor([2.5, 2.5]), torch.tensor([100.0, 1.0]))
    assert curriculum.levels.tolist() == [2, 2, 1, 1, 1, 1]
    # Only the given envs change; origins follow levels and columns.
    origins = curriculum.env_origins(torch.tensor([0, 5]))
    torch.testing.assert_close(origins[0], curriculum.origins[2, curriculum.cols[0]])
    torch.testing.assert_close(origins[1], curriculum.origins[1, curriculum.cols[5]])
    assert curriculum.env_origins().shape == (6, 3)
    mean = curriculum.mean_level()
    assert mean.ndim == 0 and float(mean) == pytest.approx(8 / 6)


def test_top_level_wrap_spreads_over_levels() -> None:
    curriculum = _curriculum(num_envs=400)
    curriculum.levels[:] = 3
    curriculum.update(torch.arange(400), torch.full((400,), 5.0), 1.0)
    assert set(curriculum.levels.tolist()) == {0, 1, 2, 3}


def test_curriculum_state_dict_round_trip() -> None:
    curriculum = _curriculum(num_envs=50, max_init_level=3)
    state = curriculum.state_dict()
    restored = _curriculum(num_envs=50)
    levels_tensor = restored.levels
    restored.load_state_dict(state)
    assert restored.levels is levels_tensor  # in place
    assert torch.equal(restored.levels, curriculum.levels) and torch.equal(restored.cols, curriculum.cols)
    walked = torch.full((50,), 9.0)  # everyone promoted; top ones draw random levels from the generator
    curriculum.update(torch.arange(50), walked, 1.0)
    restored.update(torch.arange(50), walked, 1.0)
    assert torch.equal(restored.levels, curriculum.levels)
    with pytest.raises(ValueError, match="envs"):
        _curriculum(num_envs=10).load_state_dict(state)


def test_curriculum_from_map(small_map: TerrainMap) -> None:
    curriculum = TerrainCurriculum.from_map(small_map, 8)
    assert curriculum.promote_distance == pytest.approx(2.0)
    assert torch.all(curriculum.levels == 0)
    torch.testing.assert_close(curriculum.env_origins()[:, 0], torch.full((8,), 2.0))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA to detect host syncs")
def test_no_host_sync_on_cuda(small_map: TerrainMap) -> None:
    curriculum = TerrainCurriculum.from_map(small_map, 64, device="cuda")
    sampler = TerrainHeightSampler(small_map, device="cuda")
    env_ids = torch.arange(0, 64, 2, device="cuda")
    walked = torch.rand(32, device="cuda") * 4.0
    torch.cuda.set_sync_debug_mode("error")
    try:
        curriculum.update(env_ids, walked, torch.full((32,), 2.0, device="cuda"))
        origins = curriculum.env_origins(env_ids)
        sampler.sample(origins[:, :2])
        curriculum.mean_level()
    finally:
        torch.cuda.set_sync_debug_mode("default")


# --------------------------------------------------------------------------- config validation
@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"type_proportions": (("lava", 1.0),)}, r"terrain.type_proportions\[0\]\[0\] = 'lava': must be one of"),
        ({"type_proportions": (("wave", -1.0), ("slope", 1.0))}, r"terrain.type_proportions\[0\]\[1\] = -1.0: must be a float in \[0,"),
        ({"type_proportions": (("wave", 0.0), ("slope", 0.0))}, "at least one terrain type"),
        ({"type_proportions": (("wave", 1.0), ("wave", 1.0))}, "listed twice"),
        ({"type_proportions": ("wave",)}, r"terrain.type_proportions\[0\] = 'wave': must be a \(str, float\) tuple"),
        ({"block_size": (-4.0, 4.0)}, r"terrain.block_size\[0\] = -4.0: must be a float in \(0,"),
        ({"border_size": -1.0}, r"terrain.border_size = -1.0: must be a float in \[0,"),
        ({"horizontal_scale": 0.0}, r"terrain.horizontal_scale = 0.0: must be a float in \(0,"),
        ({"block_size": (4.05, 4.0)}, "whole number"),
        ({"wave_wavelength": 3.0}, "whole wave periods"),
        ({"num_levels": 1}, r"terrain.num_levels = 1: must be an int in \[2,"),
        ({"random_height_range": (0.03, -0.03)}, "low <= high"),
        ({"slope_direction": "sideways"}, "slope_direction"),
        ({"slope_platform_size": 5.0}, "slope_platform_size"),
        ({"spawn_scatter": -0.5}, "spawn_scatter"),
        ({"spawn_scatter": 50.0}, "spawn_scatter"),
    ],
)
def test_config_validation(changes: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        replace(SMALL_CFG, **changes)
