"""Success rate per terrain cell (paper Fig. 7), simulated.

Every robot walks ONE episode of the training length under the training command ranges on a fixed
(level, column) block, by default on a map whose blocks hold a whole episode (:mod:`maps`). It
succeeds when the episode ends by time-out (the base never touched the ground and the state never
diverged), it walked at least the walking distance, its base never rose more than
``stats.AIRBORNE_HEIGHT_M`` above the ground, and the contacts never gave it energy its joints did not
supply (hexwarp.envs.energy). A robot that rose that high on its own energy "tumbled", one the contacts
gave energy was "thrown": both are failures, named as such. Auto-resets after the first
termination are ignored. The outcomes go to the device-free tooling (``stats``, ``plots``) as plain
records, so a figure can be re-drawn from the CSVs without the simulator.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from hexwarp.analysis.stats import SuccessRecord, episode_outcome, is_thrown, min_walk_distance
from hexwarp.envs.energy import EnergyAudit
from hexwarp.experiments.maps import (EVAL_TERRAIN_TYPES, TERRAIN_LABELS, cell_assignments, eval_task, map_terrain_type,
                                      slowest_speed)
from hexwarp.rl.policies import Policy, PolicyFactory, build_policy
from hexwarp.tools.rollout import Observer, Step
from hexwarp.tools.rollout import rollout as run_rollout

if TYPE_CHECKING:
    import torch

    from hexwarp.envs.hexapod_env import HexapodEnv

FOOTPRINT_RADIUS_M = 0.4
"""About the feet's distance from the base centre (coxa mount + stance radius 0.28 m). The clearance
is taken above the highest ground within it: in a steep pit the feet stand on the walls, and the base
is legitimately far above the point right under it (0.6-0.8 m at 37-45 deg, measured)."""
DEFAULT_MIN_PROGRESS = 0.5


@dataclass(frozen=True)
class EpisodeOutcome:
    """One robot's evaluation episode, with what explains a success or a failure."""

    method: str
    terrain_type: str  # figure label, see maps.TERRAIN_LABELS
    level: int
    col: int
    success: bool  # no base contact until the time-out (the env's termination); see `outcome` for the score
    fall_time_s: float  # time of the terminating contact; nan without one
    time_on_block: float  # fraction of the episode the base stayed above its assigned block
    distance_m: float  # horizontal distance from the spawn point at the end (or at the fall)
    max_height_m: float  # highest base height above the highest ground within FOOTPRINT_RADIUS_M
    overflow_steps: int = 0  # policy steps in which this world's contacts overflowed sim.nconmax/njmax
    min_distance_m: float = 0.0  # what a robot must cover to count as walking (see stats.min_walk_distance)
    # the largest energy gain in one policy step that the joints did not supply, J/kg (hexwarp.envs.energy);
    # nan where it was not recorded
    max_energy_gain_j_per_kg: float = math.nan

    @property
    def thrown(self) -> bool:
        """The contacts gave the robot energy: a simulation artefact, and a failure."""
        return is_thrown(self.max_height_m, self.max_energy_gain_j_per_kg)

    @property
    def stalled(self) -> bool:
        """No base contact, but the robot stood or was stuck: not walking the terrain, so not a success."""
        return self.outcome == "stalled"

    @property
    def outcome(self) -> str:
        """One of stats.OUTCOMES (stats.episode_outcome)."""
        return episode_outcome(self.success, self.distance_m, self.max_height_m, self.min_distance_m,
                               self.max_energy_gain_j_per_kg)

    def record(self) -> SuccessRecord:
        outcome = self.outcome
        return SuccessRecord(self.method, self.terrain_type, self.level, outcome == "success", outcome)


def footprint_clearance(base_xyz: torch.Tensor, ground_height: Callable[[torch.Tensor], torch.Tensor],
                        radius: float = FOOTPRINT_RADIUS_M, points: int = 8) -> torch.Tensor:
    """Base height above the highest ground under its centre or on a ring of ``radius`` around it ([N])."""
    import torch

    angles = torch.arange(points, device=base_xyz.device, dtype=base_xyz.dtype) * (2.0 * math.pi / points)
    ring = torch.cat([torch.zeros(1, 2, device=base_xyz.device, dtype=base_xyz.dtype),
                      radius * torch.stack([torch.cos(angles), torch.sin(angles)], dim=1)])
    where = base_xyz[:, None, :2] + ring[None]
    ground = ground_height(where.reshape(-1, 2)).view(base_xyz.shape[0], points + 1).amax(dim=1)
    return base_xyz[:, 2] - ground


class SingleEpisode(Observer):
    """Follows every env through exactly one episode from the reset before the rollout; later
    auto-resets are ignored. :meth:`result` gives per-env tensors: success (no base contact),
    fall_step, on_block, distance, max_height, overflow_steps, max_energy_gain (J/kg in one step)."""

    def start(self, env: HexapodEnv) -> None:
        import torch

        n, dev = env.num_envs, env.device
        self.env = env
        self.half_block = torch.tensor(env.cfg.terrain.block_size, device=dev) * 0.5
        self.centre = env.curriculum.env_origins()[:, :2].clone()
        self.spawn = env.read_state()["base_pos"][:, :2].clone()
        self.last_xy = self.spawn.clone()
        self.ended = torch.zeros(n, dtype=torch.bool, device=dev)
        self.failed = torch.zeros_like(self.ended)
        self.fall_step = torch.full((n,), -1, dtype=torch.long, device=dev)
        self.on_block = torch.zeros(n, device=dev)
        self.recorded = torch.zeros(n, device=dev)
        self.max_height = torch.full((n,), -math.inf, device=dev)
        self.overflow_steps = torch.zeros(n, dtype=torch.long, device=dev)
        self.audit = EnergyAudit(env)
        self.max_energy_gain = torch.full((n,), -math.inf, device=dev)

    def observe(self, step: Step) -> None:
        import torch

        dones, state = step.dones, self.env.read_state()
        live = ~self.ended
        # an env that just ended was already re-spawned: its position now is the next episode's
        counted = live & ~dones
        base = state["base_pos"]
        self.last_xy = torch.where(counted[:, None], base[:, :2], self.last_xy)
        inside = ((base[:, :2] - self.centre).abs() <= self.half_block).all(dim=1)
        self.on_block += (counted & inside).float()
        height = footprint_clearance(base, self.env.sampler.sample)
        self.max_height = torch.where(counted, torch.maximum(self.max_height, height), self.max_height)
        self.recorded += counted.float()
        gain = self.audit.update(dones)
        self.max_energy_gain = torch.where(counted, torch.maximum(self.max_energy_gain, gain), self.max_energy_gain)
        # the step that ended an episode counts too
        self.overflow_steps += (live & (state["contact_overflow"] != 0)).long()
        newly_failed = live & step.fell
        self.failed |= newly_failed
        self.fall_step = torch.where(newly_failed, torch.full_like(self.fall_step, step.index + 1), self.fall_step)
        self.ended |= dones

    def result(self) -> dict[str, torch.Tensor]:
        import torch

        if not bool(self.ended.all()):
            raise RuntimeError("some envs did not reach the end of their episode: episode length bookkeeping is off")
        return {"success": ~self.failed, "fall_step": self.fall_step,
                "on_block": self.on_block / self.recorded.clamp(min=1.0),
                "distance": torch.linalg.vector_norm(self.last_xy - self.spawn, dim=1),
                "max_height": self.max_height, "overflow_steps": self.overflow_steps,
                "max_energy_gain": self.max_energy_gain}


def run_single_episode(env: HexapodEnv, policy: Policy | None) -> dict[str, torch.Tensor]:
    """Step every env for one episode length from its current observations (right after a reset)
    and return :class:`SingleEpisode`'s per-env results."""
    episode = SingleEpisode()
    run_rollout(env, policy, env.max_episode_length, [episode])
    return episode.result()


@dataclass(frozen=True)
class Member:
    """One policy of a shared evaluation: its method name and where its actions come from (neither for the
    plain CPG)."""

    method: str
    policy: Policy | None = None
    make_policy: PolicyFactory | None = None


class BlockPolicy:
    """Several policies stepping one env, each its own contiguous block of ``block`` robots: one build and
    one rollout for every seed of a task, the seeds on the same cells."""

    def __init__(self, policies: Sequence[Policy], block: int) -> None:
        self.policies, self.block = list(policies), block

    def __call__(self, obs):  # TensorDict [G * block] -> actions [G * block, A]
        import torch

        return torch.cat([policy(obs[g * self.block:(g + 1) * self.block]) for g, policy in enumerate(self.policies)])


def evaluate_success_episodes(
    task: str,
    method: str,
    *,
    policy: Policy | None = None,
    make_policy: PolicyFactory | None = None,
    **kwargs: Any,
) -> list[EpisodeOutcome]:
    """Walk ``robots_per_cell`` robots per (terrain type, level) for one episode each (one policy; see
    :func:`evaluate_success_group` for the arguments)."""
    return evaluate_success_group(task, [Member(method, policy, make_policy)], **kwargs)


def evaluate_success_group(
    task: str,
    members: Sequence[Member],
    *,
    robots_per_cell: int,
    levels: Sequence[int] | None = None,
    terrain_types: Sequence[str] = EVAL_TERRAIN_TYPES,
    seconds: float | None = None,
    device: str = "cpu",
    seed: int | None = None,
    env_overrides: Mapping[str, Any] | None = None,
    max_envs: int = 4096,
    keep_on_block: bool = True,
    keep_on_map: bool = True,
    min_progress: float = DEFAULT_MIN_PROGRESS,
) -> list[EpisodeOutcome]:
    """Walk ``robots_per_cell`` robots per (terrain type, level) for one episode each, for every member.

    ``task`` is a terrain task (e.g. hexapod_rough_cpg); each robot is placed on its block through
    ``env.reset(levels=, cols=)``. The members (e.g. the seeds of one task, trained with one config) share one
    env: each drives its own block of robots, every block on the same cells, so a map is built once for all.
    ``seconds`` shortens the episode (default: the task's 20 s). A trained task needs each member's ``policy``
    or ``make_policy``; the plain CPG needs neither. More than ``max_envs`` robots in all run in batches on
    one env. ``keep_on_block`` (default) enlarges the blocks so nobody leaves their own, ``keep_on_map``
    widens the flat border so nobody walks off the map (see :func:`maps.eval_task`). ``min_progress``: a
    robot must also cover that share of the distance the slowest command asks for in the episode
    (:func:`stats.min_walk_distance`), or it is "stalled" and fails.
    """
    import torch

    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.terrain import assign_column_types

    if not members:
        raise ValueError("evaluate_success_group needs at least one member")
    terrain_types = [map_terrain_type(name) for name in terrain_types]
    options = dict(seed=seed, seconds=seconds, env_overrides=env_overrides, terrain_types=terrain_types,
                   keep_on_block=keep_on_block, keep_on_map=keep_on_map)
    probe, _ = eval_task(task, 1, **options)
    terrain_cfg = probe.env.terrain
    levels = list(range(terrain_cfg.num_levels)) if levels is None else [int(level) for level in levels]
    plan = cell_assignments(assign_column_types(terrain_cfg), terrain_cfg.num_levels, terrain_types, levels,
                            robots_per_cell)
    batch = min(len(plan), max(max_envs // len(members), 1))  # robots per member and batch
    resolved, episode_s = eval_task(task, batch * len(members), **options)
    min_distance = min_walk_distance(min_progress, slowest_speed(resolved.env.commands), episode_s)
    env = HexapodEnv(resolved.env, device=device)
    outcomes: list[list[EpisodeOutcome]] = [[] for _ in members]
    with torch.inference_mode():
        actors = [build_policy(resolved, env, m.policy, m.make_policy) for m in members]
        actor = actors[0] if len(actors) == 1 else (
            None if actors[0] is None else BlockPolicy(actors, batch))
        for start in range(0, len(plan), batch):
            chunk = plan[start:start + batch]
            padded = (chunk + plan[: batch - len(chunk)]) * len(members)  # topped up; extras are dropped
            env.reset(levels=torch.tensor([a.level for a in padded], device=env.device),
                      cols=torch.tensor([a.col for a in padded], device=env.device))
            result = {k: v.cpu().numpy() for k, v in run_single_episode(env, actor).items()}
            for g, member in enumerate(members):
                for i, cell in enumerate(chunk):
                    j = g * batch + i
                    success = bool(result["success"][j])
                    fall_time = math.nan if success else float(result["fall_step"][j]) * env.policy_dt
                    outcomes[g].append(EpisodeOutcome(
                        member.method, TERRAIN_LABELS[cell.terrain_type], cell.level, cell.col, success, fall_time,
                        float(result["on_block"][j]), float(result["distance"][j]), float(result["max_height"][j]),
                        int(result["overflow_steps"][j]), min_distance, float(result["max_energy_gain"][j])))
    return [outcome for member_outcomes in outcomes for outcome in member_outcomes]


def evaluate_success(task: str, method: str, **kwargs: Any) -> list[SuccessRecord]:
    """Success records of :func:`evaluate_success_episodes` (same arguments), for ``stats``; a thrown
    episode is a failure."""
    return [outcome.record() for outcome in evaluate_success_episodes(task, method, **kwargs)]
