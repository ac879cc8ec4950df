"""Build the curriculum height map (NumPy float64, stored as float32).

Grid convention = Newton heightfield: `heights[row, col]` is the vertex at
x = origin_x + col * horizontal_scale, y = origin_y + row * horizontal_scale.
World placement follows legged_gym: the corner of block (level 0, col 0) is at world (0, 0), so
cell (0, 0) of the array sits at (-border_size, -border_size).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hexwarp.terrain.config import TerrainCfg


@dataclass(frozen=True, eq=False)
class TerrainMap:
    """A generated map: heights, where they are in the world, and what each block holds."""

    heights: np.ndarray  # float32 (num_rows_y, num_cols_x); heights[row=y index, col=x index]
    horizontal_scale: float  # vertex spacing, m
    origin_xy: tuple[float, float]  # world (x, y) of heights[0, 0]
    origins: np.ndarray  # float32 (num_levels, num_cols, 3): block centres, z = terrain height there
    col_types: tuple[str, ...]  # terrain type of each column (world y)
    block_params: np.ndarray  # float32 (num_levels, num_cols): see config.BLOCK_PARAMETER_OF_TYPE
    cfg: TerrainCfg

    @property
    def num_levels(self) -> int:
        return self.origins.shape[0]

    @property
    def num_cols(self) -> int:
        return self.origins.shape[1]

    @property
    def size_xy(self) -> tuple[float, float]:
        """World extent of the whole map (blocks + borders)."""
        rows, cols = self.heights.shape
        return ((cols - 1) * self.horizontal_scale, (rows - 1) * self.horizontal_scale)

    @property
    def center_xy(self) -> tuple[float, float]:
        """World (x, y) of the map centre (where the heightfield shape is placed)."""
        size_x, size_y = self.size_xy
        return (self.origin_xy[0] + 0.5 * size_x, self.origin_xy[1] + 0.5 * size_y)

    def block_slices(self, level: int, col: int) -> tuple[slice, slice]:
        """(row slice, col slice) of `heights` owned by block (level, col); its far edge is the next block's."""
        bpx, bpy = _block_vertices(self.cfg)
        border = _border_vertices(self.cfg)
        x0, y0 = border + level * bpx, border + col * bpy
        return slice(y0, y0 + bpy), slice(x0, x0 + bpx)

    def block_heights(self, level: int, col: int) -> np.ndarray:
        """Heights of block (level, col) including its far edges (shared with the neighbours)."""
        rows, cols = self.block_slices(level, col)
        return self.heights[rows.start : rows.stop + 1, cols.start : cols.stop + 1]

    def height_at(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Bilinear height at world (x, y), clamped to the map (NumPy twin of TerrainHeightSampler)."""
        u = (np.asarray(x, dtype=np.float64) - self.origin_xy[0]) / self.horizontal_scale
        v = (np.asarray(y, dtype=np.float64) - self.origin_xy[1]) / self.horizontal_scale
        return _bilinear(self.heights.astype(np.float64), u, v)


def _block_vertices(cfg: TerrainCfg) -> tuple[int, int]:
    return (round(cfg.block_size[0] / cfg.horizontal_scale), round(cfg.block_size[1] / cfg.horizontal_scale))


def _border_vertices(cfg: TerrainCfg) -> int:
    return round(cfg.border_size / cfg.horizontal_scale)


def _bilinear(grid: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear lookup at fractional (col u, row v) indices, clamped to the grid."""
    rows, cols = grid.shape
    u = np.clip(u, 0.0, cols - 1.0)
    v = np.clip(v, 0.0, rows - 1.0)
    c0 = np.minimum(np.floor(u).astype(np.int64), cols - 2)
    r0 = np.minimum(np.floor(v).astype(np.int64), rows - 2)
    fu, fv = u - c0, v - r0
    bottom = grid[r0, c0] * (1.0 - fu) + grid[r0, c0 + 1] * fu
    top = grid[r0 + 1, c0] * (1.0 - fu) + grid[r0 + 1, c0 + 1] * fu
    return bottom * (1.0 - fv) + top * fv


def assign_column_types(cfg: TerrainCfg) -> tuple[str, ...]:
    """Split columns among types by proportion (largest remainder), contiguous, in config order."""
    proportions = cfg.normalized_proportions
    exact = np.array([weight * cfg.num_cols for _, weight in proportions])
    counts = np.floor(exact).astype(int)
    leftover = cfg.num_cols - counts.sum()
    # Stable sort: ties go to the type listed first.
    for index in np.argsort(-(exact - counts), kind="stable")[:leftover]:
        counts[index] += 1
    return tuple(name for (name, _), count in zip(proportions, counts) for _ in range(count))


def _slope_signs(cfg: TerrainCfg, col_types: tuple[str, ...], terrain_type: str = "slope") -> dict[int, float]:
    """+1 for a hill, -1 for a pit, per column of `terrain_type` ("slope" or "stairs")."""
    direction = cfg.slope_direction if terrain_type == "slope" else cfg.stairs_direction
    cols = [col for col, name in enumerate(col_types) if name == terrain_type]
    if direction == "up":
        return {col: 1.0 for col in cols}
    if direction == "down":
        return {col: -1.0 for col in cols}
    return {col: 1.0 if k % 2 == 0 else -1.0 for k, col in enumerate(cols)}


def _random_uniform_block(cfg: TerrainCfg, d: float, rng: np.random.Generator, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float]:
    low, high = cfg.random_height_range
    if cfg.random_scales_with_level:
        low, high = low * d, high * d
    cell = cfg.random_cell_size
    nodes_x = round(cfg.block_size[0] / cell) + 1
    nodes_y = round(cfg.block_size[1] / cell) + 1
    node_heights = rng.uniform(low, high, size=(nodes_y, nodes_x))
    return _bilinear(node_heights, x / cell, y / cell), high - low


def _wave_block(cfg: TerrainCfg, d: float, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float]:
    amplitude = d * cfg.wave_amplitude_max
    k = 2.0 * np.pi / cfg.wave_wavelength
    return amplitude * np.sin(k * x) * np.sin(k * y), amplitude


def _slope_block(cfg: TerrainCfg, d: float, sign: float, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float]:
    angle_deg = d * cfg.slope_angle_max_deg
    size_x, size_y = cfg.block_size
    distance_to_edge = np.minimum(np.minimum(x, size_x - x), np.minimum(y, size_y - y))
    platform_edge = 0.5 * min(size_x, size_y) - 0.5 * cfg.slope_platform_size
    z = np.tan(np.radians(angle_deg)) * np.minimum(distance_to_edge, platform_edge)
    return sign * z, sign * angle_deg


def _stairs_block(cfg: TerrainCfg, level: int, sign: float, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float]:
    """Pyramid stairs: the k-th ring of `stairs_step_width` in from the edge is k steps up (or down).

    Counted on whole cells (the width is a whole number of cells), so every step is the same number
    of vertices wide; rings stop at the centre square of at least `stairs_platform_size`.
    """
    step_height = cfg.stairs_step_height_at(level)
    cell = cfg.horizontal_scale
    width_cells = round(cfg.stairs_step_width / cell)
    size_x, size_y = cfg.block_size
    to_edge_cells = np.rint(np.minimum(np.minimum(x, size_x - x), np.minimum(y, size_y - y)) / cell).astype(np.int64)
    num_steps = int((0.5 * min(size_x, size_y) - 0.5 * cfg.stairs_platform_size) // cfg.stairs_step_width + 1e-9)
    steps = np.minimum(to_edge_cells // width_cells, num_steps)
    return sign * step_height * steps + 0.0, sign * step_height  # + 0.0: no -0.0 in a pit's edge ring


def _stepping_stones_block(cfg: TerrainCfg, level: int, bpx: int, bpy: int) -> tuple[np.ndarray, float]:
    """Square stones at z = 0 on a grid centred on the block, gaps `stones_depth` deep, flat centre square.

    On whole vertices: a stone's flat top spans exactly its side (an even number of cells, centred on
    a vertex) and each gap opens `gap` wide at the top, narrowing by one cell per side (the heightfield
    ramps down over one cell). The centre square grows to the nearest stone edge, so no gap is cut
    into a notch next to it.
    """
    size, gap = cfg.stones_at(level)
    cell = cfg.horizontal_scale
    half_v, period_v = round(0.5 * size / cell), round((size + gap) / cell)
    platform_v = half_v
    while platform_v < 0.5 * cfg.stones_platform_size / cell - 1e-9:
        platform_v += period_v

    def on_axis(num: int) -> tuple[np.ndarray, np.ndarray]:
        rel = np.arange(num) - num // 2  # vertex index relative to the block centre
        offset = (rel + period_v // 2) % period_v - period_v // 2  # relative to the nearest stone centre
        return np.abs(offset) <= half_v, np.abs(rel) <= platform_v

    stone_x, platform_x = on_axis(bpx)
    stone_y, platform_y = on_axis(bpy)
    high = (stone_y[:, None] & stone_x[None, :]) | (platform_y[:, None] & platform_x[None, :])
    return np.where(high, 0.0, -cfg.stones_depth), size


def generate_terrain(cfg: TerrainCfg) -> TerrainMap:
    """Generate the map. Deterministic: block (level, col) draws from its own stream seeded by (seed, level, col)."""
    bpx, bpy = _block_vertices(cfg)
    border = _border_vertices(cfg)
    num_y, num_x = cfg.grid_shape
    heights = np.zeros((num_y, num_x), dtype=np.float64)
    block_params = np.zeros((cfg.num_levels, cfg.num_cols), dtype=np.float64)

    col_types = assign_column_types(cfg)
    slope_signs = _slope_signs(cfg, col_types)
    stairs_signs = _slope_signs(cfg, col_types, "stairs")
    # Block-local vertex coordinates, half-open [0, size): the far edge belongs to the next block.
    local_x, local_y = np.meshgrid(np.arange(bpx) * cfg.horizontal_scale, np.arange(bpy) * cfg.horizontal_scale, indexing="xy")

    for col, terrain_type in enumerate(col_types):
        for level in range(cfg.num_levels):
            d = cfg.level_parameter(level)
            if terrain_type == "random_uniform":
                rng = np.random.default_rng([cfg.seed, level, col])
                block, param = _random_uniform_block(cfg, d, rng, local_x, local_y)
            elif terrain_type == "wave":
                block, param = _wave_block(cfg, d, local_x, local_y)
            elif terrain_type == "slope":
                block, param = _slope_block(cfg, d, slope_signs[col], local_x, local_y)
            elif terrain_type == "stairs":
                block, param = _stairs_block(cfg, level, stairs_signs[col], local_x, local_y)
            elif terrain_type == "stepping_stones":
                block, param = _stepping_stones_block(cfg, level, bpx, bpy)
            else:  # flat
                block, param = np.zeros_like(local_x), 0.0
            y0, x0 = border + col * bpy, border + level * bpx
            heights[y0 : y0 + bpy, x0 : x0 + bpx] = block
            block_params[level, col] = param

    heights_stored = heights.astype(np.float32)  # origins come from the stored surface, as the sampler sees it
    origin_xy = (-cfg.border_size, -cfg.border_size)
    centres_x = (np.arange(cfg.num_levels) + 0.5) * cfg.block_size[0]
    centres_y = (np.arange(cfg.num_cols) + 0.5) * cfg.block_size[1]
    grid_x, grid_y = np.meshgrid(centres_x, centres_y, indexing="ij")  # (levels, cols)
    centre_z = _bilinear(heights_stored.astype(np.float64), (grid_x - origin_xy[0]) / cfg.horizontal_scale, (grid_y - origin_xy[1]) / cfg.horizontal_scale)
    origins = np.stack([grid_x, grid_y, centre_z], axis=-1)

    return TerrainMap(
        heights=heights_stored,
        horizontal_scale=cfg.horizontal_scale,
        origin_xy=origin_xy,
        origins=origins.astype(np.float32),
        col_types=col_types,
        block_params=block_params.astype(np.float32),
        cfg=cfg,
    )
