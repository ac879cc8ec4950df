"""Terrain configuration: one frozen dataclass, validated when it is built.

Layout (legged_gym style): rows of blocks are difficulty levels along world x, columns are
terrain types along world y. A flat border surrounds the blocks.

Every field is type- and range-checked at build (`hexwarp.config_check`, the `@checked` table:
sanity bounds in metres and degrees); `__post_init__` checks what relates several fields (grid
multiples, spawn scatter within a block).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hexwarp.config_check import check_low_high, checked, iv, one_of

TERRAIN_TYPES: tuple[str, ...] = ("flat", "random_uniform", "wave", "slope", "stairs", "stepping_stones")
"""Terrain types a column can have (the paper's map uses the first four; stairs and stepping stones are extra)."""

SLOPE_DIRECTIONS: tuple[str, ...] = ("up", "down", "alternate")
"""Pyramid layouts (slopes and stairs): "up" = hill (climb first, descend at the end), "down" = pit,
"alternate" = hill and pit by turns over that type's columns."""

BLOCK_PARAMETER_OF_TYPE: dict[str, str] = {
    "flat": "none",
    "random_uniform": "height_range_m",
    "wave": "amplitude_m",
    "slope": "angle_deg",
    "stairs": "step_height_m",
    "stepping_stones": "stone_size_m",
}
"""What `TerrainMap.block_params[level, col]` means for each type (slope, stairs: negative = pit)."""

_GRID_TOLERANCE = 1e-6
# MuJoCo counts a heightfield's data and Warp indexes arrays in int32: a map of more vertices cannot be built
MAX_HEIGHTFIELD_VERTICES = 2**31 - 1


def _is_multiple(length: float, step: float) -> bool:
    """True if `length` is a whole number of `step`s (float tolerant)."""
    ratio = length / step
    return abs(ratio - round(ratio)) < _GRID_TOLERANCE * max(1.0, ratio)


@dataclass(frozen=True)
@checked("terrain", num_levels=iv("[2, 100]"), num_cols=iv("[1, 1000]"), block_size=iv("(0, 1000]"),
         horizontal_scale=iv("(0, 10]"), border_size=iv("[0, 1000]"),
         type_proportions=(one_of(*TERRAIN_TYPES), iv("[0, 1e6]")), random_height_range=iv("[-10, 10]"),
         random_cell_size=iv("(0, 100]"), wave_amplitude_max=iv("[0, 10]"), wave_wavelength=iv("(0, 1000]"),
         slope_angle_max_deg=iv("[0, 90)"), slope_direction=one_of(*SLOPE_DIRECTIONS),
         slope_platform_size=iv("[0, 1000]"), stairs_step_height=iv("[0, 1]"), stairs_step_width=iv("(0, 100]"),
         stairs_direction=one_of(*SLOPE_DIRECTIONS), stairs_platform_size=iv("[0, 1000]"),
         stones_size=iv("(0, 100]"), stones_gap=iv("(0, 100]"), stones_depth=iv("(0, 10]"),
         stones_platform_size=iv("[0, 1000]"), friction=iv("[0, 10]"), spawn_scatter=iv("[0, 1000]"),
         seed=iv(f"[0, {2**32 - 1}]"))
class TerrainCfg:
    """Curriculum heightfield map. Lengths in metres, angles in degrees.

    The level parameter is d = level / (num_levels - 1) in [0, 1]: wave amplitude and slope angle
    grow linearly with d. Random-uniform roughness is constant over levels by default (the paper's
    fixed 0.06 m range); set `random_scales_with_level` to scale it by d instead.
    """

    num_levels: int = 10
    num_cols: int = 20
    block_size: tuple[float, float] = (8.0, 8.0)  # (along x = level axis, along y = type axis)
    horizontal_scale: float = 0.1  # heightfield vertex spacing
    # flat border around all blocks, at z = 0: 25 m, so a robot at the top speed of the action range
    # (1.44 m/s) cannot walk off the map within a 20 s episode from any block centre (legged_gym: 25 m)
    border_size: float = 25.0
    # (name, weight) pairs; weights are normalised, zero weights drop the type.
    type_proportions: tuple[tuple[str, float], ...] = (
        ("flat", 0.0),
        ("random_uniform", 1.0 / 3.0),
        ("wave", 1.0 / 3.0),
        ("slope", 1.0 / 3.0),
    )
    # Random uniform: heights drawn uniformly in this range on a grid of `random_cell_size`,
    # bilinearly interpolated onto the heightfield grid (legged_gym's downsampled_scale).
    random_height_range: tuple[float, float] = (-0.03, 0.03)
    random_cell_size: float = 0.2
    random_scales_with_level: bool = False
    # Wave: z = A sin(2 pi x / L) sin(2 pi y / L), zero on every block edge; A = d * wave_amplitude_max.
    wave_amplitude_max: float = 0.45
    wave_wavelength: float = 8.0
    # Slope: four-sided pyramid of constant face angle = d * slope_angle_max_deg, flat top/bottom square.
    slope_angle_max_deg: float = 15.0
    slope_direction: str = "alternate"
    slope_platform_size: float = 1.0
    # Stairs (legged_gym's pyramid stairs): concentric square steps of `stairs_step_width` rising (or, in a
    # pit, falling) by h = lerp(stairs_step_height, d) per step towards a flat centre square where robots
    # spawn. Sized for this robot (legged_gym's 0.05-0.23 m x 0.31 m is for a leg ~2.5x as long). The width
    # is a whole number (>= 3) of cells so that a tread keeps flat cells: on the heightfield each riser is a
    # ramp one cell wide (terrains/README.md, "Stairs and stones").
    stairs_step_height: tuple[float, float] = (0.02, 0.10)
    stairs_step_width: float = 0.4
    stairs_direction: str = "alternate"
    stairs_platform_size: float = 2.0
    # Stepping stones: square stones at z = 0 on a grid, separated by gaps `stones_depth` deep, around a
    # flat centre square. Stone side shrinks and the gap widens linearly with d (first value at d = 0).
    stones_size: tuple[float, float] = (1.0, 0.4)
    stones_gap: tuple[float, float] = (0.2, 0.3)
    stones_depth: float = 0.3
    stones_platform_size: float = 2.0
    friction: float = 1.0  # Coulomb friction of the terrain shape
    # Robots spawn at a uniform random point up to this far (per axis) from their block's centre.
    spawn_scatter: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        self._validate_grid()
        self._validate_proportions()
        self._validate_terrain_parameters()

    # ----------------------------------------------------------------- validation helpers
    def _validate_grid(self) -> None:
        for axis, size in zip("xy", self.block_size):
            if not _is_multiple(size, self.horizontal_scale) or round(size / self.horizontal_scale) < 2:
                raise ValueError(
                    f"terrain.block_size[{axis}] = {size}: must be a whole number (>= 2) of "
                    f"horizontal_scale = {self.horizontal_scale}"
                )
        if not _is_multiple(self.border_size, self.horizontal_scale):
            raise ValueError(
                f"terrain.border_size = {self.border_size}: must be a whole number of horizontal_scale = "
                f"{self.horizontal_scale}"
            )
        rows, cols = self.grid_shape
        if rows * cols > MAX_HEIGHTFIELD_VERTICES:
            count = f"{rows * cols:,}" if rows * cols < 10**15 else f"about 10^{len(str(rows * cols)) - 1}"
            raise ValueError(
                f"terrain.horizontal_scale = {self.horizontal_scale}: the map of {self.num_levels} x {self.num_cols} "
                f"blocks of {self.block_size} m with {self.border_size} m borders would be {count} vertices, over "
                f"the {MAX_HEIGHTFIELD_VERTICES:,} a heightfield holds (int32 indices): raise horizontal_scale or "
                "make the map smaller"
            )
        if not self.spawn_scatter <= 0.5 * min(self.block_size):
            raise ValueError(f"terrain.spawn_scatter = {self.spawn_scatter}: must be in [0, half the block size = "
                             f"{0.5 * min(self.block_size)}]")

    def _validate_proportions(self) -> None:
        seen: set[str] = set()
        for name, _ in self.type_proportions:
            if name in seen:
                raise ValueError(f"terrain.type_proportions = {self.type_proportions}: terrain type {name!r} "
                                 "listed twice")
            seen.add(name)
        if sum(weight for _, weight in self.type_proportions) <= 0.0:
            raise ValueError(f"terrain.type_proportions = {self.type_proportions}: at least one terrain type needs a "
                             "positive weight")

    def _validate_terrain_parameters(self) -> None:
        check_low_high("terrain.random_height_range", self.random_height_range)
        if not _is_multiple(self.random_cell_size, self.horizontal_scale):
            raise ValueError(
                f"terrain.random_cell_size = {self.random_cell_size}: must be a positive whole number of "
                f"horizontal_scale = {self.horizontal_scale}"
            )
        for axis, size in zip("xy", self.block_size):
            if not _is_multiple(size, self.random_cell_size):
                raise ValueError(
                    f"terrain.block_size[{axis}] = {size}: must be a whole number of random_cell_size = "
                    f"{self.random_cell_size}"
                )
            if not _is_multiple(size, self.wave_wavelength):
                raise ValueError(
                    f"terrain.block_size[{axis}] = {size}: must hold whole wave periods "
                    f"(wave_wavelength = {self.wave_wavelength}) so wave blocks meet their neighbours at z = 0"
                )
        for name in ("slope_platform_size", "stairs_platform_size", "stones_platform_size"):
            if not getattr(self, name) < min(self.block_size):
                raise ValueError(
                    f"terrain.{name} = {getattr(self, name)}: must be in [0, min(block_size) = {min(self.block_size)})"
                )
        self._validate_stairs_and_stones()

    def _validate_stairs_and_stones(self) -> None:
        check_low_high("terrain.stairs_step_height", self.stairs_step_height)
        # lengths that become grid cells must be whole cells, or steps/stones would vary by a cell across a block
        # (length, fewest cells, cells a multiple of): a stone is centred on a vertex, so its side is an even
        # number of cells; an odd end would be rounded to another size without a word (stones_at)
        cells = {"stairs_step_width": (self.stairs_step_width, 3, 1)}
        cells.update({f"stones_size[{i}]": (v, 2, 2) for i, v in enumerate(self.stones_size)})
        cells.update({f"stones_gap[{i}]": (v, 2, 1) for i, v in enumerate(self.stones_gap)})
        for name, (length, min_cells, every) in cells.items():
            n = round(length / self.horizontal_scale)
            if not _is_multiple(length, self.horizontal_scale) or n < min_cells or n % every:
                kind = "an even" if every == 2 else "a whole"
                raise ValueError(
                    f"terrain.{name} = {length}: must be {kind} number (>= {min_cells}) of horizontal_scale = "
                    f"{self.horizontal_scale}, so the heightfield resolves its edges"
                )

    # ----------------------------------------------------------------- derived quantities
    @property
    def grid_shape(self) -> tuple[int, int]:
        """(rows along y, columns along x) of the map's heightfield: the blocks, a border on each side, and
        the far edge's vertex row."""
        border = round(self.border_size / self.horizontal_scale)
        return (2 * border + self.num_cols * round(self.block_size[1] / self.horizontal_scale) + 1,
                2 * border + self.num_levels * round(self.block_size[0] / self.horizontal_scale) + 1)

    def level_parameter(self, level: int) -> float:
        """d = level / (num_levels - 1): 0 at the easiest level, 1 at the hardest."""
        return level / (self.num_levels - 1)

    @property
    def max_wave_slope_deg(self) -> float:
        """Steepest surface angle on the hardest wave block: atan(A_max * 2 pi / wavelength)."""
        return math.degrees(math.atan(self.wave_amplitude_max * 2.0 * math.pi / self.wave_wavelength))

    def stairs_step_height_at(self, level: int) -> float:
        """Step height (m, unsigned) of stairs blocks at `level`: linear in d between the range's ends."""
        low, high = self.stairs_step_height
        return low + self.level_parameter(level) * (high - low)

    def stones_at(self, level: int) -> tuple[float, float]:
        """(stone side, gap) in m of stepping-stone blocks at `level`: the side snapped to an even number
        of cells (a stone is centred on a vertex), the gap to whole cells."""
        d = self.level_parameter(level)
        cell = self.horizontal_scale
        size = round((self.stones_size[0] + d * (self.stones_size[1] - self.stones_size[0])) / (2 * cell)) * 2 * cell
        gap = round((self.stones_gap[0] + d * (self.stones_gap[1] - self.stones_gap[0])) / cell) * cell
        return size, gap

    @property
    def normalized_proportions(self) -> tuple[tuple[str, float], ...]:
        """Types with positive weight, weights summing to 1, in the configured order."""
        total = sum(weight for _, weight in self.type_proportions)
        return tuple((name, weight / total) for name, weight in self.type_proportions if weight > 0.0)
