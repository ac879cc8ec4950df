"""Curriculum terrain for hexwarp: config, map generation, Newton heightfield, height sampler, curriculum.

Typical use::

    cfg = TerrainCfg(seed=1)
    tmap = generate_terrain(cfg)
    add_terrain_to_builder(builder, tmap)          # one static heightfield shape
    sampler = TerrainHeightSampler(tmap, device)   # torch heights at world xy
    curriculum = TerrainCurriculum.from_map(tmap, num_envs, device=device)

Only the config is imported with the package; the rest is imported on first use (module ``__getattr__``),
so the configs and the command-line checks that name a ``TerrainCfg`` never pull in torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from hexwarp.terrain.config import BLOCK_PARAMETER_OF_TYPE, SLOPE_DIRECTIONS, TERRAIN_TYPES, TerrainCfg

if TYPE_CHECKING:
    from hexwarp.terrain.curriculum import TerrainCurriculum
    from hexwarp.terrain.generate import TerrainMap, assign_column_types, generate_terrain
    from hexwarp.terrain.geometry import add_terrain_to_builder, export_mesh, terrain_mesh
    from hexwarp.terrain.sampler import TerrainHeightSampler

_LAZY: dict[str, str] = {  # name -> the module of this package that defines it (imported when first asked for)
    "TerrainCurriculum": "curriculum",
    "TerrainMap": "generate", "assign_column_types": "generate", "generate_terrain": "generate",
    "add_terrain_to_builder": "geometry", "export_mesh": "geometry", "terrain_mesh": "geometry",
    "TerrainHeightSampler": "sampler",
}


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    globals()[name] = value
    return value


__all__ = [
    "BLOCK_PARAMETER_OF_TYPE",
    "SLOPE_DIRECTIONS",
    "TERRAIN_TYPES",
    "TerrainCfg",
    "TerrainCurriculum",
    "TerrainHeightSampler",
    "TerrainMap",
    "add_terrain_to_builder",
    "assign_column_types",
    "export_mesh",
    "generate_terrain",
    "terrain_mesh",
]
