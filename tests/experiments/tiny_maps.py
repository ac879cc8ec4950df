"""A tiny terrain map shared by the simulating evaluation tests (2 cores in CI: few robots, short episodes)."""

from __future__ import annotations

from hexwarp.experiments.maps import EVAL_TERRAIN_TYPES, TERRAIN_LABELS
from hexwarp.terrain import TerrainCfg, assign_column_types

# 2 levels x 3 columns (one per type) of 4 m blocks; the wavelength must divide the block (the two are
# checked together). Naming terrain.block_size keeps these blocks (an explicit override wins over the
# whole-episode blocks).
TINY_TERRAIN = {
    "terrain.wave_wavelength": 4.0,
    "terrain.block_size": (4.0, 4.0),
    "terrain.num_levels": 2,
    "terrain.num_cols": 3,
    "terrain.border_size": 1.0,
}
TINY_TERRAIN_ARGS = [arg for key, value in (
    ("terrain.wave_wavelength", "4.0"), ("terrain.block_size", "[4.0,4.0]"), ("terrain.num_levels", "2"),
    ("terrain.num_cols", "3"), ("terrain.border_size", "1.0")) for arg in ("--env", f"{key}={value}")]
EXPECTED_CELLS = {(TERRAIN_LABELS[t], level) for t in EVAL_TERRAIN_TYPES for level in (0, 1)}


def tiny_col_types() -> tuple[str, ...]:
    return assign_column_types(TerrainCfg(num_levels=2, num_cols=3, block_size=(4.0, 4.0), wave_wavelength=4.0))
