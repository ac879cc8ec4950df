"""Terrain perception: a height scan around the body, in the actor's and/or the critic's observation.

The env's TensorDict has two groups, "policy" (the actor's input) and "critic" (rsl_rl's
`obs_groups` map actor -> ["policy"], critic -> ["critic"]). With `height_scan.target`:

- "none" (the default, every paper task): both groups are the proprioceptive observation, as before;
- "actor" / "critic" / "both": the scan is appended to that group's observation, so "critic" alone
  is the asymmetric actor-critic (a blind policy, a value function that sees the terrain).

Appending to a group (legged_gym's layout: proprioception, then height measurements) rather than
adding a third group keeps `obs_groups` and every tool that reads them (export, play, checkpoints)
unchanged; the runner's per-group sizes tell a scan policy from a blind one. The scan is one Warp
launch plus one concatenation per step, on the device, no host syncs (it records into the env's
CUDA graph like the rest of the observation).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from tensordict import TensorDict

if TYPE_CHECKING:
    import warp as wp

    from hexwarp.envs.config import HeightScanCfg
    from hexwarp.terrain import TerrainHeightSampler


class Perception:
    """Appends the height scan to the observation and splits the result into the env's groups."""

    def __init__(self, cfg: HeightScanCfg, joint_q: wp.array, coord_stride: int, num_proprio: int,
                 sampler: TerrainHeightSampler | None, num_envs: int, device: torch.device,
                 generator: torch.Generator | None = None) -> None:
        if cfg.enabled and cfg.noise > 0.0 and generator is None:
            raise ValueError("height_scan.noise > 0 needs the env's generator (a seeded torch.Generator)")
        self.cfg = cfg
        self.generator = generator
        self.num_envs = num_envs
        self.num_proprio = num_proprio
        self.num_scan = cfg.num_scan
        self.scan: torch.Tensor | None = None  # (N, num_scan), rewritten by every observation
        if not cfg.enabled:
            return
        import warp as wp

        from hexwarp.kernels.height_scan import height_scan, scan_points

        wp_device = joint_q.device
        if sampler is not None:  # the map the physics collides with, shared with the sampler (no copy)
            terrain = {"has_terrain": 1, "heights": wp.from_torch(sampler.heights),
                       "origin_x": float(sampler.origin_x), "origin_y": float(sampler.origin_y),
                       "inv_scale": float(sampler.inverse_scale)}
        else:
            terrain = {"has_terrain": 0, "heights": wp.zeros((2, 2), dtype=wp.float32, device=wp_device),
                       "origin_x": 0.0, "origin_y": 0.0, "inv_scale": 1.0}
        self._points = wp.array(scan_points(cfg.num_points, cfg.spacing), dtype=wp.vec2, device=wp_device)
        self._wp_scan = wp.zeros((num_envs, self.num_scan), dtype=wp.float32, device=wp_device)
        self.scan = wp.to_torch(self._wp_scan)
        self._terrain = terrain  # keeps the arrays the packed launch points at alive
        self._launch = height_scan(joint_q, coord_stride, self._points, terrain, cfg.clip, self._wp_scan,
                                   record_cmd=True)

    @property
    def policy_dim(self) -> int:
        """Width of the "policy" group."""
        return self.num_proprio + (self.num_scan if self.cfg.to_actor else 0)

    @property
    def critic_dim(self) -> int:
        """Width of the "critic" group."""
        return self.num_proprio + (self.num_scan if self.cfg.to_critic else 0)

    def append(self, obs: torch.Tensor) -> torch.Tensor:
        """[N, proprio] -> [N, proprio + scan] from the current state; `obs` itself when the scan is off."""
        if not self.cfg.enabled:
            return obs
        self._launch.launch()
        scan = self.scan
        if self.cfg.noise > 0.0:
            uniform = torch.rand(scan.shape, generator=self.generator, device=scan.device)
            scan = scan + self.cfg.noise * (2.0 * uniform - 1.0)
        return torch.cat([obs, scan], dim=1)

    def groups(self, full: torch.Tensor) -> TensorDict:
        """The env's observation groups from `append`'s output (prefix views, no copies)."""
        if not self.cfg.enabled:
            return TensorDict({"policy": full, "critic": full}, batch_size=[self.num_envs])
        blind = full[:, : self.num_proprio]
        return TensorDict({"policy": full if self.cfg.to_actor else blind,
                           "critic": full if self.cfg.to_critic else blind}, batch_size=[self.num_envs])
