"""Game-inspired terrain curriculum (legged_gym rule), device-resident, no host syncs in update()."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from hexwarp.terrain.generate import TerrainMap


class TerrainCurriculum:
    """Per-env terrain level (row, world x) and column (type, world y), and their spawn origins.

    Rule, applied to envs at reset: walked farther than `promote_distance` -> one level up; else
    walked less than half the commanded distance -> one level down (clamped at 0). An env promoted
    past the top level is sent to a uniformly random level so the hardest blocks never hoard envs.
    Columns are drawn once at random and kept.
    """

    def __init__(
        self,
        origins: torch.Tensor | np.ndarray,
        num_envs: int,
        *,
        promote_distance: float,
        max_init_level: int = 0,
        seed: int = 0,
        device: torch.device | str = "cpu",
    ) -> None:
        self.device = torch.device(device)
        self.origins = torch.as_tensor(origins, dtype=torch.float32, device=self.device)
        if self.origins.ndim != 3 or self.origins.shape[-1] != 3:
            raise ValueError(f"origins must be (num_levels, num_cols, 3), got {tuple(self.origins.shape)}")
        self.num_levels, self.num_cols = int(self.origins.shape[0]), int(self.origins.shape[1])
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        if not 0 <= max_init_level < self.num_levels:
            raise ValueError(f"max_init_level must be in [0, {self.num_levels - 1}], got {max_init_level}")
        if not promote_distance > 0.0:
            raise ValueError(f"promote_distance must be > 0, got {promote_distance}")
        self.num_envs = num_envs
        self.promote_distance = float(promote_distance)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)
        self.levels = torch.randint(0, max_init_level + 1, (num_envs,), generator=self.generator, device=self.device)
        self.cols = torch.randint(0, self.num_cols, (num_envs,), generator=self.generator, device=self.device)

    @classmethod
    def from_map(
        cls, tmap: TerrainMap, num_envs: int, *, max_init_level: int = 0, device: torch.device | str = "cpu"
    ) -> TerrainCurriculum:
        """Curriculum over `tmap`: promotion at half the smaller block side, seeded by the map's cfg.seed."""
        return cls(
            tmap.origins,
            num_envs,
            promote_distance=0.5 * min(tmap.cfg.block_size),
            max_init_level=max_init_level,
            seed=tmap.cfg.seed,
            device=device,
        )

    def update(self, env_ids: torch.Tensor, distance_walked: torch.Tensor, commanded_distance: torch.Tensor | float) -> None:
        """Move `env_ids` (long indices) up/down a level from their last episode; call before reading origins.

        distance_walked: [B] horizontal distance from the spawn origin; commanded_distance: [B] or scalar,
        |commanded velocity| x episode length in seconds.
        """
        move_up = distance_walked > self.promote_distance
        move_down = (distance_walked < 0.5 * commanded_distance) & ~move_up
        levels = self.levels[env_ids] + move_up.long() - move_down.long()
        # Drawn for every env (not only the wrapped ones) so the shape, hence no sync, is fixed.
        random_levels = torch.randint(0, self.num_levels, levels.shape, generator=self.generator, device=self.device)
        levels = torch.where(levels >= self.num_levels, random_levels, levels.clamp(min=0))
        self.levels[env_ids] = levels

    def env_origins(self, env_ids: torch.Tensor | None = None) -> torch.Tensor:
        """Spawn origins [B, 3] (block centre, z = terrain height) of `env_ids` (all envs if None)."""
        if env_ids is None:
            return self.origins[self.levels, self.cols]
        return self.origins[self.levels[env_ids], self.cols[env_ids]]

    def mean_level(self, groups: int = 1) -> torch.Tensor:
        """Mean terrain level over envs, a 0-dim tensor on the device (log it without .item()); with
        ``groups`` > 1, one mean per equal, contiguous block of envs (the env's groups)."""
        if groups == 1:
            return self.levels.float().mean()
        return self.levels.view(groups, -1).float().mean(dim=1)

    def state_dict(self, block: slice = slice(None)) -> dict[str, Any]:
        """Levels and columns of the envs in ``block`` (all by default) and the generator state, for checkpoints."""
        return {"levels": self.levels[block].clone(), "cols": self.cols[block].clone(),
                "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict[str, Any], block: slice = slice(None)) -> None:
        """Restore in place (tensor identities kept, so views held elsewhere stay valid)."""
        levels = torch.as_tensor(state["levels"]).to(self.device, torch.long)
        cols = torch.as_tensor(state["cols"]).to(self.device, torch.long)
        ours = self.levels[block].shape
        if levels.shape != ours or cols.shape != ours:
            raise ValueError(f"curriculum state is for {tuple(levels.shape)} envs, this curriculum has {tuple(ours)}")
        if bool((levels < 0).any() | (levels >= self.num_levels).any() | (cols < 0).any() | (cols >= self.num_cols).any()):
            raise ValueError(f"curriculum state has levels/cols outside this map ({self.num_levels} x {self.num_cols})")
        self.levels[block].copy_(levels)
        self.cols[block].copy_(cols)
        if "generator" in state:
            self.generator.set_state(state["generator"].cpu())  # CPU ByteTensor even for a CUDA generator
