"""Stairs and stepping-stone blocks, and the paper's map left as it was (CPU, NumPy only)."""

from __future__ import annotations

import hashlib
from dataclasses import replace

import numpy as np
import pytest

from hexwarp.terrain import TerrainCfg, generate_terrain
from sphere_drops import settle_spheres

# 4 levels x 4 columns of 8 m blocks: stairs hill, stairs pit, and two stepping-stone columns.
CFG = TerrainCfg(num_levels=4, num_cols=4, border_size=1.0,
                 type_proportions=(("stairs", 1.0), ("stepping_stones", 1.0)), seed=3)

# sha256 of the default TerrainCfg() map's heights rounded to 10 um (float64), taken before stairs and
# stepping stones existed: the paper's map must not move by a single vertex.
PAPER_MAP_SHA256 = "1cd61f89e92f1b411239f0d4986afc0c4ebdb66bb3bc81951e38cb6c08fa436f"


@pytest.fixture(scope="module")
def tmap():
    return generate_terrain(CFG)


def test_paper_map_unchanged() -> None:
    tmap = generate_terrain(TerrainCfg())
    assert tmap.col_types == ("random_uniform",) * 7 + ("wave",) * 7 + ("slope",) * 6
    digest = hashlib.sha256(np.round(tmap.heights.astype(np.float64), 5).tobytes()).hexdigest()
    assert digest == PAPER_MAP_SHA256
    assert "stairs" not in dict(TerrainCfg().type_proportions)


def test_stairs_step_height_per_level(tmap) -> None:
    cell = CFG.horizontal_scale
    width_v = round(CFG.stairs_step_width / cell)
    stairs_cols = [c for c, name in enumerate(tmap.col_types) if name == "stairs"]
    assert len(stairs_cols) == 2
    for level in range(CFG.num_levels):
        expected_h = 0.02 + level / 3 * (0.10 - 0.02)
        for k, col in enumerate(stairs_cols):
            sign = 1.0 if k == 0 else -1.0  # "alternate": hill, then pit
            assert tmap.block_params[level, col] == pytest.approx(sign * expected_h, rel=1e-6)
            block = tmap.block_heights(level, col).astype(np.float64)
            profile = block[block.shape[0] // 2, : block.shape[1] // 2 + 1]  # edge to centre, middle row
            rises = np.diff(profile)
            risers = np.flatnonzero(np.abs(rises) > 1e-6)
            # every riser is one step of h, in the pyramid's direction, one cell wide (vertex to vertex)
            np.testing.assert_allclose(rises[risers], sign * expected_h, rtol=1e-5)
            # treads are the step width apart, so each keeps width_v - 1 flat cells
            assert np.all(np.diff(risers) == width_v) and risers[0] == width_v - 1
            num_steps = int((4.0 - 0.5 * CFG.stairs_platform_size) // CFG.stairs_step_width)
            assert len(risers) == num_steps
            # spawn origin: the centre platform, num_steps up (or down)
            assert tmap.origins[level, col, 2] == pytest.approx(sign * num_steps * expected_h, abs=1e-5)
            # the block edge is at z = 0, so stairs meet any neighbour without a step
            own = block[:-1, :-1]  # the far edges belong to the next blocks
            assert np.abs(own[0]).max() == 0.0 and np.abs(own[:, 0]).max() == 0.0 and np.abs(own[-1]).max() == 0.0


def test_stepping_stones_per_level(tmap) -> None:
    cell = CFG.horizontal_scale
    col = tmap.col_types.index("stepping_stones")
    sizes = []
    for level in range(CFG.num_levels):
        size, gap = CFG.stones_at(level)
        sizes.append(size)
        block = tmap.block_heights(level, col)[:-1, :-1].astype(np.float64)  # own vertices only
        np.testing.assert_allclose(np.unique(block), [-CFG.stones_depth, 0.0], atol=1e-6)  # stones and gaps only
        assert tmap.block_params[level, col] == pytest.approx(size)
        row = block[block.shape[0] // 2 + 3 * round((size + gap) / cell)]  # through a row of stones, off the platform
        high = row == 0.0
        # runs of stone vertices: a flat top of `size` (size / cell + 1 vertices) between gaps
        edges = np.flatnonzero(np.diff(high.astype(int)))
        runs = np.diff(edges)
        stone_runs = [r for r, start in zip(runs, edges[:-1]) if high[start + 1]]
        gap_runs = [r for r, start in zip(runs, edges[:-1]) if not high[start + 1]]
        assert set(stone_runs) == {round(size / cell) + 1}
        assert set(gap_runs) == {round(gap / cell) - 1}  # low vertices; the opening is `gap` at the top
        centre = block.shape[0] // 2
        half = round(0.5 * CFG.stones_platform_size / cell)
        assert np.all(block[centre - half : centre + half + 1, centre - half : centre + half + 1] == 0.0)
        assert tmap.origins[level, col, 2] == 0.0
    assert sizes[0] == pytest.approx(1.0) and sizes[-1] == pytest.approx(0.4)
    assert all(a >= b for a, b in zip(sizes, sizes[1:]))


def test_stair_edges_are_resolved_by_the_grid() -> None:
    """A step must span whole cells: flat treads survive the heightfield's one-cell risers."""
    with pytest.raises(ValueError, match=r"terrain.stairs_step_width = 0.25: must be a whole number \(>= 3\)"):
        replace(CFG, stairs_step_width=0.25)
    with pytest.raises(ValueError, match=r"terrain.stairs_step_width = 0.2: must be a whole number \(>= 3\)"):
        replace(CFG, stairs_step_width=0.2)
    replace(CFG, stairs_step_width=0.2, horizontal_scale=0.05)  # four 5 cm cells: fine


@pytest.mark.parametrize(("changes", "message"), [
    ({"stairs_step_height": (0.1, 0.05)}, r"terrain.stairs_step_height = \(0.1, 0.05\): must be a \(low, high\) pair with low <= high"),
    ({"stairs_step_height": (-0.1, 0.05)}, r"terrain.stairs_step_height\[0\] = -0.1: must be a float in \[0, 1\]"),
    ({"stairs_direction": "sideways"}, "stairs_direction"),
    ({"stairs_platform_size": 9.0}, r"terrain.stairs_platform_size = 9.0: must be in"),
    ({"stones_gap": (0.1, 0.3)}, r"terrain.stones_gap\[0\] = 0.1: must be a whole number \(>= 2\)"),
    ({"stones_size": (1.0, 0.45)}, r"terrain.stones_size\[1\] = 0.45: must be an even number \(>= 2\)"),
    ({"stones_size": (0.5, 0.4)}, r"terrain.stones_size\[0\] = 0.5: must be an even number"),  # not rounded to 0.4
    ({"stones_depth": 0.0}, r"terrain.stones_depth = 0.0: must be a float in \(0, 10\]"),
    ({"type_proportions": (("stair", 1.0),)}, "must be one of"),
])
def test_stairs_and_stones_validation(changes: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        replace(CFG, **changes)


def test_spheres_rest_on_every_tread(tmap) -> None:
    """On the Newton heightfield (MuJoCo contacts) a ball dropped on each tread of the top level's hill and
    pit stays there at tread height + radius: the 0.1 m grid keeps every tread flat between its risers."""
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    radius, top, width = 0.05, CFG.num_levels - 1, CFG.stairs_step_width
    step = CFG.stairs_step_height_at(top)
    num_steps = int((4.0 - 0.5 * CFG.stairs_platform_size) // width)
    drops, expected = [], []
    for k, col in enumerate(c for c, name in enumerate(tmap.col_types) if name == "stairs"):
        sign = 1.0 if k == 0 else -1.0
        for tread in range(num_steps + 1):  # tread `num_steps` is the platform
            # the tread's flat part spans [width * tread, width * tread + width - one cell] from the edge
            drops.append((top * 8.0 + width * tread + 0.5 * (width - CFG.horizontal_scale), col * 8.0 + 4.0))
            expected.append(sign * tread * step + radius)
    final = settle_spheres(tmap, CFG, [(x, y, z + 0.1) for (x, y), z in zip(drops, expected)], radius)
    np.testing.assert_allclose(final[:, 2], expected, atol=2e-3)
    assert np.linalg.norm(final[:, :2] - np.array(drops), axis=1).max() < 0.01  # nobody rolled off a tread
