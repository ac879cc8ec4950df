"""Simulator-driven evaluations: success rate per terrain cell (paper Fig. 7) and gait quality (Fig. 8).

Both roll policies out in :class:`hexwarp.envs.hexapod_env.HexapodEnv` and hand plain records to the
device-free tooling of this package (``stats``, ``gait``, ``plots``), so a figure can always be
re-drawn from the CSVs without the simulator. Simulator, torch and rsl_rl imports are deferred to
the functions that need them: the ``python -m hexwarp.experiments`` CLI imports this module for
its argument parsers, and ``curves``/``success`` must stay usable on a machine without Warp.

Success (Fig. 7): every robot walks ONE episode of the training length under the training command
ranges on a fixed (level, column) block; it succeeds when the episode ends by time-out, i.e. the
base never touched the ground (the env's termination) and the state never diverged. Auto-resets
after the first termination are ignored.
"""

from __future__ import annotations

import argparse
import dataclasses
import glob
import importlib
import math
import sys
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hexwarp.experiments.stats import THROWN_HEIGHT_M, SuccessRecord, min_walk_distance, score_episode, write_csv

if TYPE_CHECKING:
    import torch
    from tensordict import TensorDict

    from hexwarp.envs.hexapod_env import HexapodEnv
    from hexwarp.tasks import Task

Policy = Callable[["TensorDict"], "torch.Tensor"]
"""An inference policy: observation TensorDict → actions (num_envs, num_actions)."""
PolicyFactory = Callable[["Task", "HexapodEnv"], Policy]
"""Builds a policy for an env (rsl_rl needs the env to size the networks)."""

EVAL_TERRAIN_TYPES: tuple[str, ...] = ("wave", "slope", "random_uniform")
"""Terrain column types of the success evaluation, as the terrain map names them."""
TERRAIN_LABELS: Mapping[str, str] = {"wave": "waves", "slope": "slopes", "random_uniform": "random_uniform"}
"""Map column type → label in records and figures (the names ``stats.TERRAIN_TYPES`` plots)."""
MAP_MARGIN_M = 1.0
"""Extra flat border beyond the farthest reachable point: about the robot's half length."""
FOOTPRINT_RADIUS_M = 0.4
"""About the feet's distance from the base centre (coxa mount + stance radius 0.28 m). The clearance
is taken above the highest ground within it: in a steep pit the feet stand on the walls, and the base
is legitimately far above the point right under it (0.6-0.8 m at 37-45 deg, measured)."""
EPISODE_COLUMNS = ("method", "terrain_type", "level", "col", "success", "fall_time_s", "time_on_block",
                   "distance_m", "max_height_m", "overflow_steps", "stalled")
"""`success` here is "no base contact"; `stalled` marks such an episode that covered less than the
walking distance, so it is a failure in the records CSV (see `stats.score_episode`)."""
DEFAULT_MIN_PROGRESS = 0.5
GAIT_COLUMNS = ("method", "metric", "leg", "value")


class EvalCliError(Exception):
    """A user-facing problem of an evaluation command; the CLI prints it without a traceback."""


# --------------------------------------------------------------------------- methods and policies
@dataclass(frozen=True)
class MethodSpec:
    """``NAME=TASK[:RUN[:CKPT]]`` of the command line: a method label, its task and checkpoint.

    RUN is a run folder under ``<log_root>/<task>/``, ``-1`` for the newest, or a glob such as
    ``*_seed2`` (the newest match is used); CKPT an iteration or ``-1`` for the newest.
    """

    method: str
    task: str
    load_run: str = "-1"
    checkpoint: int = -1

    def describe(self) -> str:
        return f"{self.method}={self.task}:{self.load_run}:{self.checkpoint}"


def parse_method_spec(spec: str) -> MethodSpec:
    """Split ``NAME=TASK[:RUN[:CKPT]]``; the task must be registered."""
    from hexwarp.tasks import TASKS  # configs only, no simulator

    method, sep, rest = spec.partition("=")
    parts = rest.split(":") if sep else []
    if not method or not parts or not parts[0] or len(parts) > 3:
        raise EvalCliError(f"--methods entry {spec!r} must look like NAME=TASK[:RUN[:CKPT]], "
                           f"e.g. cpg_rl=hexapod_rough:-1:-1")
    task = parts[0]
    if task not in TASKS:
        raise EvalCliError(f"--methods {spec!r}: unknown task {task!r}; valid: {', '.join(sorted(TASKS))}")
    load_run = parts[1] if len(parts) > 1 and parts[1] else "-1"
    try:
        checkpoint = int(parts[2]) if len(parts) > 2 and parts[2] else -1
    except ValueError:
        raise EvalCliError(f"--methods {spec!r}: CKPT must be an iteration number or -1") from None
    return MethodSpec(method, task, load_run, checkpoint)


def _entry_point(name: str) -> Any:
    """Import ``train`` (a script at the repository root), also when the CLI runs from elsewhere."""
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError:
        root = str(Path(__file__).resolve().parents[2])
        if root not in sys.path:
            sys.path.insert(0, root)
        return importlib.import_module(name)


def resolve_checkpoint(spec: MethodSpec, log_root: str | Path = "logs") -> str | None:
    """The checkpoint file a spec names (None for the plain CPG, which has nothing to load)."""
    from hexwarp.tasks import get_task

    if not get_task(spec.task).trainable:
        if spec.load_run != "-1" or spec.checkpoint != -1:
            raise EvalCliError(f"{spec.method}: task {spec.task} is the plain CPG; it takes no RUN/CKPT")
        return None
    task_dir = Path(log_root) / spec.task
    run = spec.load_run
    if any(ch in run for ch in "*?["):
        matches = sorted(Path(p).name for p in glob.glob(str(task_dir / run)) if Path(p).is_dir())
        if not matches:
            raise EvalCliError(f"{spec.method}: no run folder under {task_dir} matches {run!r}")
        run = matches[-1]
    try:
        return _entry_point("train").find_checkpoint(str(task_dir), run, spec.checkpoint)
    except FileNotFoundError as error:
        raise EvalCliError(f"{spec.method}: {error}") from None


def checkpoint_policy(path: str) -> PolicyFactory:
    """Factory loading a trained actor (and its observation normaliser) from a train.py checkpoint.

    Loads the actor only, through rsl_rl's OnPolicyRunner.load: HexwarpRunner.load (which
    play.load_policy uses) also restores the training env's state (robots, curriculum, RNG)
    whenever the env counts match, which is not the evaluation's business.
    """

    def make(task: Task, env: HexapodEnv) -> Policy:
        from rsl_rl.runners import OnPolicyRunner

        device = str(env.device)
        runner = OnPolicyRunner(env, task.train.rsl_rl_dict(), log_dir=None, device=device)
        runner.load(path, load_cfg={"actor": True}, strict=True, map_location=device)
        return runner.get_inference_policy(device=device)

    return make


def untrained_policy(task: Task, env: HexapodEnv) -> Policy:
    """A randomly initialised actor of the task's architecture: exercises the trained-policy path
    (networks, normaliser, TensorDict input) in tests and smoke runs without a checkpoint."""
    from hexwarp.runner import HexwarpRunner

    runner = HexwarpRunner(env, task.train.rsl_rl_dict(), log_dir=None, device=str(env.device))
    return runner.get_inference_policy(device=str(env.device))


def _make_policy(task: Task, env: HexapodEnv, policy: Policy | None, make_policy: PolicyFactory | None) -> Policy | None:
    if policy is not None and make_policy is not None:
        raise ValueError("pass policy or make_policy, not both")
    if not task.trainable:
        return None  # the plain CPG ignores its actions; zeros are stepped
    if policy is None and make_policy is None:
        raise ValueError(f"task {task.name} is trained: pass policy= or make_policy= (e.g. checkpoint_policy(path))")
    return policy if policy is not None else make_policy(task, env)


def _actions(env: HexapodEnv, policy: Policy | None, obs: TensorDict) -> torch.Tensor:
    import torch

    if policy is None:
        return torch.zeros(env.num_envs, env.num_actions, device=env.device)
    return policy(obs)


def _device_name(device: str) -> str:
    """Human-readable accelerator for scale notes (the CUDA card's name, or 'CPU')."""
    import torch

    if device.startswith("cuda") and torch.cuda.is_available():
        return torch.cuda.get_device_name(torch.device(device))
    return "CPU"


# --------------------------------------------------------------------------- success evaluation
@dataclass(frozen=True)
class CellAssignment:
    """Where one evaluation robot spawns: a terrain block (level = row, col = column)."""

    terrain_type: str
    level: int
    col: int


@dataclass(frozen=True)
class EpisodeOutcome:
    """One robot's evaluation episode, with what explains a success or a failure."""

    method: str
    terrain_type: str  # figure label, see TERRAIN_LABELS
    level: int
    col: int
    success: bool
    fall_time_s: float  # time of the terminating contact; nan on success
    time_on_block: float  # fraction of the episode the base stayed above its assigned block
    distance_m: float  # horizontal distance from the spawn point at the end (or at the fall)
    max_height_m: float  # highest base height above the highest ground within FOOTPRINT_RADIUS_M
    overflow_steps: int = 0  # policy steps in which this world's contacts overflowed sim.nconmax/njmax
    min_distance_m: float = 0.0  # what a robot must cover to count as walking (see stats.min_walk_distance)

    @property
    def thrown(self) -> bool:
        """The base rose far above the ground: a contact artefact, neither a success nor a fall."""
        return self.max_height_m > THROWN_HEIGHT_M

    @property
    def stalled(self) -> bool:
        """No base contact, but the robot stood or was stuck: not walking the terrain, so not a success."""
        return self.success and self.distance_m < self.min_distance_m

    def record(self) -> SuccessRecord:
        success = score_episode(self.success, self.distance_m, self.max_height_m, self.min_distance_m)
        return SuccessRecord(self.method, self.terrain_type, self.level, bool(success))


def cell_assignments(col_types: Sequence[str], num_levels: int, terrain_types: Sequence[str],
                     levels: Sequence[int], robots_per_cell: int) -> list[CellAssignment]:
    """``robots_per_cell`` robots per (type, level), spread round-robin over that type's columns.

    Spreading matters for slopes, whose columns alternate hills and pits, and for random
    terrain, whose blocks differ per column.
    """
    if robots_per_cell < 1:
        raise ValueError(f"robots_per_cell must be >= 1, got {robots_per_cell}")
    bad_levels = [level for level in levels if not 0 <= level < num_levels]
    if bad_levels or not levels:
        raise ValueError(f"levels must be a non-empty subset of 0..{num_levels - 1}, got {list(levels)}")
    out = []
    for terrain_type in terrain_types:
        cols = [col for col, name in enumerate(col_types) if name == terrain_type]
        if not cols:
            raise ValueError(f"the terrain map has no {terrain_type!r} column (columns: {tuple(col_types)})")
        for level in levels:
            out.extend(CellAssignment(terrain_type, level, cols[k % len(cols)]) for k in range(robots_per_cell))
    return out


def slowest_speed(commands_cfg: Any) -> float:
    """The lowest planar speed the command ranges can ask for (0 when a range holds 0 for both axes)."""
    def nearest_zero(lo: float, hi: float) -> float:
        return 0.0 if lo <= 0.0 <= hi else min(abs(lo), abs(hi))

    return math.hypot(nearest_zero(*commands_cfg.lin_vel_x), nearest_zero(*commands_cfg.lin_vel_y))


def _reach(commands_cfg: Any, seconds: float) -> float:
    """Farthest a robot can get from its spawn point in ``seconds`` at the top commanded speed."""
    return max(abs(v) for v in (*commands_cfg.lin_vel_x, *commands_cfg.lin_vel_y)) * seconds


def whole_episode_blocks(terrain_cfg: Any, commands_cfg: Any, seconds: float,
                         terrain_types: Sequence[str]) -> dict[str, Any]:
    """Terrain overrides that keep every robot on its own (type, level) block for a whole episode.

    On the training map (8 m blocks) a robot commanded at ~1 m/s leaves its block after ~4 s of a
    20 s episode and walks on the neighbours (other levels, other types), so a per-cell success
    rate would mostly measure them. Here a block's side grows to twice the reach (plus spawn
    scatter and margin), rounded up to whole wavelengths so the waves keep their shape and stay
    zero on the block edges; slopes keep their face angle over a longer face. The columns shrink
    to the fewest that give every evaluated type two of them (a hill and a pit for slopes), so the
    map stays small. Returns {} when the blocks are already big enough.
    """
    from hexwarp.terrain import assign_column_types

    needed = 2.0 * (_reach(commands_cfg, seconds) + terrain_cfg.spawn_scatter + MAP_MARGIN_M)
    if needed <= min(terrain_cfg.block_size):
        return {}
    side = math.ceil(needed / terrain_cfg.wave_wavelength - 1e-9) * terrain_cfg.wave_wavelength
    for num_cols in range(1, terrain_cfg.num_cols + 1):
        types = assign_column_types(dataclasses.replace(terrain_cfg, num_cols=num_cols))
        if all(types.count(t) >= 2 for t in terrain_types):
            break
    return {"terrain.block_size": (side, side), "terrain.num_cols": num_cols}


def on_map_border(terrain_cfg: Any, commands_cfg: Any, seconds: float) -> float:
    """Flat border wide enough that no robot can walk off the heightfield within ``seconds``.

    Off the map there is no ground: a robot would fall forever, never touch the ground and so
    count as a success. Widening the flat border leaves every block unchanged.
    """
    needed = _reach(commands_cfg, seconds) + terrain_cfg.spawn_scatter + MAP_MARGIN_M - 0.5 * min(terrain_cfg.block_size)
    step = terrain_cfg.horizontal_scale
    return max(terrain_cfg.border_size, math.ceil(max(needed, 0.0) / step - 1e-9) * step)


def _eval_task(task_name: str, num_envs: int, seed: int | None, seconds: float | None,
               env_overrides: Mapping[str, Any] | None, keep_on_map: bool,
               terrain_types: Sequence[str] = EVAL_TERRAIN_TYPES,
               keep_on_block: bool = False) -> tuple[Task, float]:
    """The rough task with curriculum off, the episode length, and (optionally) blocks that hold a
    whole episode and a safe border."""
    from hexwarp.envs.config import with_overrides
    from hexwarp.tasks import resolve_task

    # the evaluation has its own thrown rule (THROWN_HEIGHT_M); a speed guard would end those episodes as time-outs
    overrides: dict[str, Any] = {"curriculum": False, "max_base_speed": 0.0}
    if seconds is not None:
        overrides["sim.episode_length_s"] = float(seconds)
    overrides.update(env_overrides or {})
    task = resolve_task(task_name, num_envs=num_envs, seed=seed, env_overrides=overrides)
    if task.env.terrain is None:
        raise ValueError(f"task {task_name} has flat ground; the success evaluation needs a terrain task")
    episode_s = task.env.sim.episode_length_s
    user = env_overrides or {}
    if keep_on_block and "terrain.block_size" not in user and "terrain.num_cols" not in user:
        blocks = whole_episode_blocks(task.env.terrain, task.env.commands, episode_s, terrain_types)
        if blocks:
            task = dataclasses.replace(task, env=with_overrides(task.env, blocks))
    if keep_on_map and "terrain.border_size" not in user:
        border = on_map_border(task.env.terrain, task.env.commands, episode_s)
        if border > task.env.terrain.border_size:
            task = dataclasses.replace(task, env=with_overrides(task.env, {"terrain.border_size": border}))
    return task, episode_s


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


def _run_single_episode(env: HexapodEnv, policy: Policy | None) -> dict[str, torch.Tensor]:
    """Step every env through exactly one episode from a fresh reset; later auto-resets are ignored."""
    import torch

    n, dev = env.num_envs, env.device
    half_block = torch.tensor(env.sim.terrain.cfg.block_size, device=dev) * 0.5
    centre = env.curriculum.env_origins()[:, :2].clone()
    spawn = env.v.joint_q[:, :2].clone()
    last_xy = spawn.clone()
    ended = torch.zeros(n, dtype=torch.bool, device=dev)
    failed = torch.zeros_like(ended)
    fall_step = torch.full((n,), -1, dtype=torch.long, device=dev)
    on_block = torch.zeros(n, device=dev)
    recorded = torch.zeros(n, device=dev)
    max_height = torch.full((n,), -math.inf, device=dev)
    overflow_steps = torch.zeros(n, dtype=torch.long, device=dev)
    obs = env._observations()  # env.obs predates the reset that placed the robots
    for step in range(env.max_episode_length):
        obs, _, dones, extras = env.step(_actions(env, policy, obs))
        live = ~ended
        # an env that just ended was already re-spawned: its position now is the next episode's
        counted = live & ~dones
        xy = env.v.joint_q[:, :2]
        last_xy = torch.where(counted[:, None], xy, last_xy)
        inside = ((xy - centre).abs() <= half_block).all(dim=1)
        on_block += (counted & inside).float()
        height = footprint_clearance(env.v.joint_q[:, :3], env.sampler.sample)
        max_height = torch.where(counted, torch.maximum(max_height, height), max_height)
        recorded += counted.float()
        overflow_steps += (live & (env.v.overflow != 0)).long()  # the step that ended an episode counts too
        newly_failed = live & dones & ~extras["time_outs"]
        failed |= newly_failed
        fall_step = torch.where(newly_failed, torch.full_like(fall_step, step + 1), fall_step)
        ended |= dones
    if not bool(ended.all()):
        raise RuntimeError("some envs did not reach the end of their episode: episode length bookkeeping is off")
    return {"success": ~failed, "fall_step": fall_step, "on_block": on_block / recorded.clamp(min=1.0),
            "distance": torch.linalg.vector_norm(last_xy - spawn, dim=1), "max_height": max_height,
            "overflow_steps": overflow_steps}


def evaluate_success_episodes(
    task: str,
    method: str,
    *,
    robots_per_cell: int,
    levels: Sequence[int] | None = None,
    terrain_types: Sequence[str] = EVAL_TERRAIN_TYPES,
    seconds: float | None = None,
    policy: Policy | None = None,
    make_policy: PolicyFactory | None = None,
    device: str = "cpu",
    seed: int | None = None,
    env_overrides: Mapping[str, Any] | None = None,
    max_envs: int = 4096,
    keep_on_map: bool = True,
    keep_on_block: bool = False,
    min_progress: float = DEFAULT_MIN_PROGRESS,
) -> list[EpisodeOutcome]:
    """Walk ``robots_per_cell`` robots per (terrain type, level) for one episode each.

    ``task`` is a terrain task (e.g. hexapod_rough_cpg); the curriculum is switched off and each
    robot is placed on its block by writing the curriculum's levels/cols before a full reset.
    ``seconds`` shortens the episode (default: the task's 20 s). A trained task needs ``policy``
    or ``make_policy``; the plain CPG needs neither. More than ``max_envs`` robots run in
    batches on one env. ``keep_on_map`` widens the flat border so nobody walks off the map;
    ``min_progress``: a robot must also cover that share of the distance the slowest command asks
    for in the episode (:func:`stats.min_walk_distance`), or it is "stalled" and fails.
    ``keep_on_block`` enlarges the blocks so nobody leaves their own (see :func:`whole_episode_blocks`;
    an explicit ``terrain.block_size`` or ``terrain.num_cols`` override wins). It is off by default:
    on the resulting 480 m x 288 m heightfield some robots were thrown off the ground within 0.5 s
    (MuJoCo-Warp contact artefact on that map, not seen on the 8 m-block map; docs/results.md, Fig. 7).
    """
    import torch

    from hexwarp.terrain import assign_column_types

    terrain_types = [_map_type(name) for name in terrain_types]
    probe, _ = _eval_task(task, 1, seed, seconds, env_overrides, keep_on_map, terrain_types, keep_on_block)
    terrain_cfg = probe.env.terrain
    levels = list(range(terrain_cfg.num_levels)) if levels is None else [int(level) for level in levels]
    plan = cell_assignments(assign_column_types(terrain_cfg), terrain_cfg.num_levels, terrain_types, levels,
                            robots_per_cell)
    batch = min(len(plan), max_envs)
    resolved, episode_s = _eval_task(task, batch, seed, seconds, env_overrides, keep_on_map, terrain_types,
                                     keep_on_block)

    from hexwarp.envs.hexapod_env import HexapodEnv

    min_distance = min_walk_distance(min_progress, slowest_speed(resolved.env.commands), episode_s)
    env = HexapodEnv(resolved.env, device=device)
    if tuple(env.sim.terrain.col_types) != tuple(assign_column_types(terrain_cfg)):
        raise RuntimeError("the env's terrain columns differ from the planned ones")
    outcomes: list[EpisodeOutcome] = []
    with torch.inference_mode():
        actor = _make_policy(resolved, env, policy, make_policy)
        for start in range(0, len(plan), batch):
            chunk = plan[start:start + batch]
            padded = chunk + plan[: batch - len(chunk)]  # the last batch is topped up; extras are dropped
            env.curriculum.levels.copy_(torch.tensor([a.level for a in padded], device=env.device))
            env.curriculum.cols.copy_(torch.tensor([a.col for a in padded], device=env.device))
            env._reset(torch.ones(env.num_envs, dtype=torch.bool, device=env.device))
            result = {k: v.cpu().numpy() for k, v in _run_single_episode(env, actor).items()}
            for i, cell in enumerate(chunk):
                success = bool(result["success"][i])
                fall_time = math.nan if success else float(result["fall_step"][i]) * env.policy_dt
                outcomes.append(EpisodeOutcome(method, TERRAIN_LABELS[cell.terrain_type], cell.level, cell.col,
                                               success, fall_time, float(result["on_block"][i]),
                                               float(result["distance"][i]), float(result["max_height"][i]),
                                               int(result["overflow_steps"][i]), min_distance))
    return outcomes


def evaluate_success(task: str, method: str, **kwargs: Any) -> list[SuccessRecord]:
    """Success records of :func:`evaluate_success_episodes` (same arguments), for ``stats``; thrown
    episodes (see ``EpisodeOutcome.thrown``) are left out."""
    return [outcome.record() for outcome in evaluate_success_episodes(task, method, **kwargs) if not outcome.thrown]


def _map_type(name: str) -> str:
    """Accept either a map column type ('wave') or its figure label ('waves')."""
    inverse = {label: kind for kind, label in TERRAIN_LABELS.items()}
    if name in TERRAIN_LABELS:
        return name
    if name in inverse:
        return inverse[name]
    raise ValueError(f"unknown terrain type {name!r}; use one of {tuple(TERRAIN_LABELS)}")


def off_block_warnings(outcomes: Sequence[EpisodeOutcome], min_share: float = 0.9) -> list[str]:
    """One line per (method, terrain type) whose robots spent on average less than ``min_share`` of
    the episode on the block they are scored on: their cells then mostly measure the neighbours."""
    shares: dict[tuple[str, str], list[float]] = {}
    for o in outcomes:
        shares.setdefault((o.method, o.terrain_type), []).append(o.time_on_block)
    return [f"{method} on {terrain}: robots were on the block they are scored on {np.mean(v):.0%} of the "
            f"episode; the per-level rates mix in neighbouring blocks (see --whole_episode_blocks)"
            for (method, terrain), v in sorted(shares.items()) if np.mean(v) < min_share]


def write_episodes_csv(path: str | Path, outcomes: Sequence[EpisodeOutcome]) -> Path:
    """Per-episode details (block column, fall time, time on the block, distance) next to the records."""
    return write_csv(path, EPISODE_COLUMNS, ((o.method, o.terrain_type, o.level, o.col, int(o.success),
                                              repr(o.fall_time_s), repr(o.time_on_block), repr(o.distance_m),
                                              repr(o.max_height_m), o.overflow_steps, int(o.stalled))
                                             for o in outcomes))


# --------------------------------------------------------------------------- gait evaluation
@dataclass(frozen=True)
class GaitRollout:
    """Recorded signals of one method's rollout, time-major: [T, N(, legs)]."""

    method: str
    dt: float
    contact: np.ndarray  # bool [T, N, 6]: foot (tibia) contact force above the env's threshold
    foot_height: np.ndarray  # [T, N, 6] foot sphere bottom above the ground below it, m
    roll: np.ndarray  # [T, N] rad
    pitch: np.ndarray  # [T, N] rad
    power: np.ndarray  # [T, N] sum over joints of |torque * joint velocity|, W
    speed: np.ndarray  # [T, N] horizontal base speed, m/s
    fell: np.ndarray  # bool [N]: terminated during warm-up or recording; excluded from the metrics
    mass: float  # robot mass, kg
    yaw_rate: np.ndarray  # [T, N] base-frame yaw rate, rad/s (what the yaw-tracking term reads)
    command: np.ndarray  # [T, N, 3] the velocity command (vx, vy, yaw rate)
    base_xy: np.ndarray  # [T, N, 2] base position in the world, m


def _quat_rotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors v [..., 3] by unit quaternions q [..., 4] (xyzw)."""
    import torch

    qv, w = q[..., :3], q[..., 3:4]
    t = 2.0 * torch.cross(qv, v, dim=-1)
    return v + w * t + torch.cross(qv, t, dim=-1)


def roll_pitch(quat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Roll and pitch (ZYX Euler) of base quaternions [N, 4] (xyzw), radians."""
    import torch

    x, y, z, w = quat.unbind(dim=-1)
    roll = torch.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = torch.asin(torch.clamp(2.0 * (w * y - z * x), -1.0, 1.0))
    return roll, pitch


def foot_heights(env: HexapodEnv) -> torch.Tensor:
    """Bottom of each foot sphere above the ground below it [N, 6], from the tibia body poses.

    The foot centre sits ``tibia_length`` along the tibia's x axis (see hexwarp.robot).
    """
    import torch
    import warp as wp

    from hexwarp.envs.hexapod_env import FOOT_BODIES
    from hexwarp.envs.sim import BODIES_PER_WORLD

    n = env.num_envs
    body_q = wp.to_torch(env.sim.state.body_q).view(n, BODIES_PER_WORLD, 7)[:, FOOT_BODIES]
    spec = env.sim.spec
    offset = torch.zeros(len(FOOT_BODIES), 3, device=env.device)
    offset[:, 0] = torch.as_tensor(spec.tibia_length, dtype=torch.float32, device=env.device)
    feet = body_q[..., :3] + _quat_rotate(body_q[..., 3:7], offset.expand(n, -1, -1))
    ground = torch.zeros(feet.shape[:2], device=env.device) if env.sampler is None else \
        env.sampler.sample(feet[..., :2].reshape(-1, 2)).view(n, -1)
    return feet[..., 2] - ground - spec.foot_radius


def rollout_gait(
    task: str,
    method: str,
    *,
    num_envs: int = 16,
    seconds: float = 10.0,
    warmup_s: float = 2.0,
    policy: Policy | None = None,
    make_policy: PolicyFactory | None = None,
    device: str = "cpu",
    seed: int | None = None,
    env_overrides: Mapping[str, Any] | None = None,
) -> GaitRollout:
    """Walk ``num_envs`` robots for ``warmup_s`` (start-up transient, not recorded) then ``seconds``.

    The episode is made longer than the rollout so no time-out reset cuts it; robots that
    terminate are flagged in ``fell`` (their later signals belong to a new episode).
    """
    import torch

    from hexwarp.envs.hexapod_env import FOOT_BODIES, HexapodEnv
    from hexwarp.tasks import resolve_task

    if seconds <= 0 or warmup_s < 0:
        raise ValueError("seconds must be > 0 and warmup_s >= 0")
    probe = resolve_task(task)
    dt = probe.env.sim.policy_dt
    warmup, steps = int(round(warmup_s / dt)), max(1, int(round(seconds / dt)))
    overrides = {"sim.episode_length_s": (warmup + steps + 2) * dt, **(env_overrides or {})}
    resolved = resolve_task(task, num_envs=num_envs, seed=seed, env_overrides=overrides)
    env = HexapodEnv(resolved.env, device=device)
    threshold = resolved.env.rewards.contact_threshold
    n = env.num_envs
    fell = torch.zeros(n, dtype=torch.bool, device=env.device)
    signals: dict[str, list[torch.Tensor]] = {
        k: [] for k in ("contact", "foot", "roll", "pitch", "power", "speed", "yaw_rate", "command", "base_xy")}
    with torch.inference_mode():
        actor = _make_policy(resolved, env, policy, make_policy)
        obs = env.get_observations()
        for step in range(warmup + steps):
            obs, _, dones, _ = env.step(_actions(env, actor, obs))
            fell |= dones
            if step < warmup:
                continue
            s = env._read_state()
            roll, pitch = roll_pitch(s["quat"])
            signals["contact"].append(s["contact_norm"][:, FOOT_BODIES] > threshold)
            signals["foot"].append(foot_heights(env))
            signals["roll"].append(roll)
            signals["pitch"].append(pitch)
            signals["power"].append((env.v.torque * s["joint_vel"]).abs().sum(dim=1))
            signals["speed"].append(torch.linalg.vector_norm(env.v.joint_qd[:, :2], dim=1))
            signals["yaw_rate"].append(s["ang_vel"][:, 2].clone())
            signals["command"].append(env.commands.clone())
            signals["base_xy"].append(s["base_pos"][:, :2].clone())
    stacked = {k: torch.stack(v).cpu().numpy() for k, v in signals.items()}
    return GaitRollout(method, dt, stacked["contact"], stacked["foot"], stacked["roll"], stacked["pitch"],
                       stacked["power"], stacked["speed"], fell.cpu().numpy(), float(env.sim.spec.total_mass),
                       stacked["yaw_rate"], stacked["command"], stacked["base_xy"])


def gait_metrics(rollout: GaitRollout) -> dict[str, Any]:
    """Per-robot :func:`hexwarp.experiments.gait.gait_quality`, averaged over robots that did not fall.

    Adds ``robots`` (robots averaged) and ``fallen``. Clearance is a nan-mean: a leg that never
    completed a swing in the window has no clearance. The command following (yaw-rate error, path
    progress, base speed) sits beside the gait metrics because a policy can trade heading for speed.
    """
    from hexwarp.experiments.gait import (
        BASE_SPEED,
        COST_OF_TRANSPORT,
        DUTY_FACTOR,
        FOOT_CLEARANCE,
        PATH_PROGRESS,
        PITCH_RMS,
        ROLL_RMS,
        YAW_RATE_ERROR,
        gait_quality,
    )

    kept = np.flatnonzero(~rollout.fell)
    legs = rollout.contact.shape[2]
    if kept.size == 0:
        nan_legs = np.full(legs, np.nan)
        return {DUTY_FACTOR: nan_legs, FOOT_CLEARANCE: nan_legs.copy(), ROLL_RMS: math.nan, PITCH_RMS: math.nan,
                COST_OF_TRANSPORT: math.nan, BASE_SPEED: math.nan, YAW_RATE_ERROR: math.nan, PATH_PROGRESS: math.nan,
                "robots": 0, "fallen": int(rollout.fell.sum())}
    commanded_speed = np.linalg.norm(rollout.command[..., :2], axis=-1)
    per_robot = [
        gait_quality(rollout.contact[:, i], rollout.foot_height[:, i], rollout.roll[:, i], rollout.pitch[:, i],
                     power=rollout.power[:, i], mass=rollout.mass, speed=rollout.speed[:, i],
                     yaw_rate=rollout.yaw_rate[:, i], yaw_rate_command=rollout.command[:, i, 2],
                     base_xy=rollout.base_xy[:, i], commanded_speed=commanded_speed[:, i], dt=rollout.dt)
        for i in kept
    ]
    with warnings.catch_warnings():  # an all-nan leg (no complete swing) is a legitimate nan
        warnings.filterwarnings("ignore", message="Mean of empty slice", category=RuntimeWarning)
        clearance = np.nanmean(np.stack([m[FOOT_CLEARANCE] for m in per_robot]), axis=0)
        cot = float(np.nanmean([m[COST_OF_TRANSPORT] for m in per_robot]))
        progress = float(np.nanmean([m[PATH_PROGRESS] for m in per_robot]))  # nan where nothing was commanded
    return {
        DUTY_FACTOR: np.mean(np.stack([m[DUTY_FACTOR] for m in per_robot]), axis=0),
        FOOT_CLEARANCE: clearance,
        ROLL_RMS: float(np.mean([m[ROLL_RMS] for m in per_robot])),
        PITCH_RMS: float(np.mean([m[PITCH_RMS] for m in per_robot])),
        COST_OF_TRANSPORT: cot,
        BASE_SPEED: float(np.mean([m[BASE_SPEED] for m in per_robot])),
        YAW_RATE_ERROR: float(np.mean([m[YAW_RATE_ERROR] for m in per_robot])),
        PATH_PROGRESS: progress,
        "robots": int(kept.size),
        "fallen": int(rollout.fell.sum()),
    }


def write_gait_csv(path: str | Path, metrics_by_method: Mapping[str, Mapping[str, Any]],
                   leg_names: Sequence[str] | None = None) -> Path:
    """Long-format gait table: one row per (method, metric, leg); leg is empty for whole-body metrics."""
    from hexwarp.experiments.gait import LEG_NAMES

    legs = tuple(leg_names or LEG_NAMES)

    def rows():
        for method, metrics in metrics_by_method.items():
            for name, value in metrics.items():
                values = np.atleast_1d(np.asarray(value, dtype=np.float64))
                if values.size == len(legs) and np.ndim(value) == 1:
                    for leg, v in zip(legs, values, strict=True):
                        yield method, name, leg, repr(float(v))
                else:
                    yield method, name, "", repr(float(values[0]))

    return write_csv(path, GAIT_COLUMNS, rows())


# --------------------------------------------------------------------------- command line
def parse_env_overrides(pairs: Sequence[str]) -> dict[str, Any]:
    """--env KEY=VALUE pairs, parsed as train.py parses them; a bad pair is a CLI error."""
    from hexwarp.envs.config import parse_override_pairs

    try:
        return parse_override_pairs(list(pairs))
    except ValueError as e:
        raise EvalCliError(str(e)) from None


def _specs(entries: Sequence[str]) -> list[MethodSpec]:
    return [parse_method_spec(entry) for entry in entries]


def _setup_device(device: str | None) -> str:
    import torch
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING  # per-module load lines would drown the progress lines
    device = device or ("cuda:0" if torch.cuda.is_available() else "cpu")
    if device == "cpu":
        _entry_point("train").configure_cpu_threads()
    return device


def _policy_source(spec: MethodSpec, log_root: str) -> tuple[PolicyFactory | None, str]:
    path = resolve_checkpoint(spec, log_root)
    if path is None:
        return None, f"{spec.method}: {spec.task} (no checkpoint)"
    return checkpoint_policy(path), f"{spec.method}: {path}"


def _cells_of(outcomes: Sequence[EpisodeOutcome]) -> list[tuple[str, str, int]]:
    """The (method, terrain type, level) cells the episodes belong to, sorted, for warnings."""
    return sorted({(o.method, o.terrain_type, o.level) for o in outcomes})


def run_success_eval(args: argparse.Namespace) -> None:
    """CLI handler: evaluate every spec, write PREFIX_records.csv, PREFIX_episodes.csv, PREFIX.csv, PREFIX.png."""
    from hexwarp.experiments.plots import save_success_outputs
    from hexwarp.experiments.stats import success_table, write_success_records_csv

    specs = _specs(args.methods)
    overrides = parse_env_overrides(args.env)
    device = _setup_device(args.device)
    sources = [_policy_source(spec, args.log_root) for spec in specs]  # fail on a bad checkpoint before simulating
    outcomes: list[EpisodeOutcome] = []
    for index, (spec, (make_policy, where)) in enumerate(zip(specs, sources, strict=True)):
        print(f"[success-eval] {where}", flush=True)
        try:
            outcomes += evaluate_success_episodes(
                spec.task, spec.method, robots_per_cell=args.robots_per_cell, levels=args.levels,
                terrain_types=args.terrain_types, seconds=args.seconds, make_policy=make_policy, device=device,
                seed=args.seed + index, env_overrides=overrides, max_envs=args.max_envs,
                keep_on_block=args.whole_episode_blocks, min_progress=args.min_progress)
        except (ValueError, KeyError) as error:
            raise EvalCliError(f"{spec.method}: {error}") from None
    thrown = [o for o in outcomes if o.thrown]
    records = [o.record() for o in outcomes if not o.thrown]
    prefix = Path(args.out)
    records_path = prefix.with_name(prefix.name + "_records.csv")
    write_success_records_csv(records_path, records)
    write_episodes_csv(prefix.with_name(prefix.name + "_episodes.csv"), outcomes)
    table = success_table(records, confidence=args.confidence)
    seconds = args.seconds if args.seconds is not None else "task default (20)"
    note = (f"{args.robots_per_cell} robots per cell per entry; episode {seconds} s; "
            f"{args.confidence:.0%} Wilson intervals; device: {_device_name(device)}")
    stalled = [o for o in outcomes if o.stalled and not o.thrown]
    walk = outcomes[0].min_distance_m if outcomes else 0.0
    note += f"; success also needs >= {walk:.1f} m walked ({len(stalled)} stalled episodes failed)"
    note += (f"; on own block {np.mean([o.time_on_block for o in outcomes]):.0%} of the time; "
             f"{len(thrown)} thrown episodes left out; "
             f"{sum(1 for o in outcomes if o.overflow_steps)} with contact overflow")
    if args.note:
        note += f"; {args.note}"
    png, table_path, summary_path = save_success_outputs(
        prefix, table, note, args.min_rate,
        title="Success rate by terrain difficulty (no base-ground contact, walked)")
    for line in off_block_warnings(outcomes):
        print(f"warning: {line}")
    if thrown:
        cells = _cells_of(thrown)
        print(f"warning: {len(thrown)} of {len(outcomes)} episodes left out of the rates: the base rose more than "
              f"{THROWN_HEIGHT_M} m above the ground within its footprint (a contact artefact; max_height_m in "
              f"the episodes CSV), "
              f"in cells {cells}")
    if stalled:
        print(f"note: {len(stalled)} of {len(outcomes)} episodes had no base contact but covered less than "
              f"{walk:.1f} m (--min_progress {args.min_progress} of the slowest command's distance): counted as "
              f"failures, in cells {_cells_of(stalled)}; --min_progress 0 scores base contact alone")
    overflowed = [o for o in outcomes if o.overflow_steps]
    if overflowed:
        cells = _cells_of(overflowed)
        print(f"warning: {len(overflowed)} of {len(outcomes)} episodes overflowed the contact budget "
              f"(sim.nconmax / sim.njmax; overflow_steps in the episodes CSV), in cells {cells}: contacts were "
              f"dropped there, so raise the budget with --env sim.njmax=... and evaluate again")
    print(f"wrote {png}, {table_path}, {summary_path} and {records_path} ({len(records)} episodes, {len(table)} cells)")


def run_gait_eval(args: argparse.Namespace) -> None:
    """CLI handler: roll out every spec on its (flat) task, write PREFIX.csv, PREFIX.png and gait diagrams."""
    from hexwarp.experiments.plots import plot_gait_diagram, plot_gait_quality

    specs = _specs(args.methods)
    if len({spec.method for spec in specs}) != len(specs):
        raise EvalCliError("gait-eval: each method name may appear once in --methods")
    overrides = parse_env_overrides(args.env)
    device = _setup_device(args.device)
    sources = [_policy_source(spec, args.log_root) for spec in specs]
    prefix = Path(args.out)
    metrics: dict[str, dict[str, Any]] = {}
    for spec, (make_policy, where) in zip(specs, sources, strict=True):
        print(f"[gait-eval] {where}", flush=True)
        try:
            rollout = rollout_gait(spec.task, spec.method, num_envs=args.num_envs, seconds=args.seconds,
                                   warmup_s=args.warmup, make_policy=make_policy, device=device, seed=args.seed,
                                   env_overrides=overrides)
        except (ValueError, KeyError) as error:
            raise EvalCliError(f"{spec.method}: {error}") from None
        metrics[spec.method] = gait_metrics(rollout)
        standing = np.flatnonzero(~rollout.fell)
        if standing.size:
            plot_gait_diagram(rollout.contact[:, standing[0]], rollout.dt,
                              prefix.with_name(f"{prefix.name}_diagram_{spec.method}.png"),
                              title=f"{spec.method}: gait diagram (bars = stance)")
    csv_path = write_gait_csv(prefix.with_name(prefix.name + ".csv"), metrics)
    fallen = ", ".join(f"{m}={v['fallen']}" for m, v in metrics.items())
    note = (f"{args.num_envs} robots per method, {args.seconds:g} s after {args.warmup:g} s warm-up; "
            f"fallen (excluded): {fallen}; device: {_device_name(device)}")
    if args.note:
        note += f"; {args.note}"
    png = plot_gait_quality(metrics, prefix.with_name(prefix.name + ".png"), scale_note=note)
    print(f"wrote {png} and {csv_path}")


def _add_common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--methods", nargs="+", required=True, metavar="NAME=TASK[:RUN[:CKPT]]",
                        help="one entry per method; RUN: folder, -1 (newest) or glob; CKPT: iteration or -1")
    parser.add_argument("--out", required=True, metavar="PREFIX")
    parser.add_argument("--device", default=None, help="cuda:0, cpu, ... (default: cuda if available)")
    parser.add_argument("--seed", type=int, default=1, help="env seed (spawn points, commands, CPG phases)")
    parser.add_argument("--log_root", default="logs", help="where train.py wrote logs/<task>/<run>/")
    parser.add_argument("--env", action="append", default=[], metavar="KEY=VALUE",
                        help="env config override (JSON value), repeatable, e.g. --env terrain.seed=3")
    parser.add_argument("--note", default="", help="extra text for the figure's scale note")


def add_success_eval_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "success-eval", help="Fig. 7: success rate per terrain type and level (simulates; needs Warp)",
        description="Each robot walks one episode on a fixed terrain block; success = no base-ground contact and "
                    "at least --min_progress of the commanded distance covered. "
                    "Writes PREFIX_records.csv (re-plot with `success`), PREFIX_episodes.csv, PREFIX.csv, PREFIX.png. "
                    "Repeating a NAME pools its entries (e.g. one per training seed).")
    _add_common(parser)
    parser.add_argument("--robots_per_cell", type=int, required=True, metavar="M",
                        help="robots per (terrain type, level) and --methods entry")
    parser.add_argument("--levels", type=int, nargs="+", default=None, help="difficulty levels (default: all)")
    parser.add_argument("--terrain_types", nargs="+", default=list(EVAL_TERRAIN_TYPES),
                        choices=sorted({*TERRAIN_LABELS, *TERRAIN_LABELS.values()}))
    parser.add_argument("--seconds", type=float, default=None, help="episode length (default: the task's, 20 s)")
    parser.add_argument("--max_envs", type=int, default=4096, help="robots simulated at once (batches beyond)")
    parser.add_argument("--confidence", type=float, default=0.95)
    parser.add_argument("--min_rate", type=float, default=0.8,
                        help="success rate that counts as 'keeps walking' in PREFIX_levels.csv (default 0.8)")
    parser.add_argument("--min_progress", type=float, default=DEFAULT_MIN_PROGRESS,
                        help="a success must also cover this share of the distance the slowest command asks for in "
                             f"the episode (default {DEFAULT_MIN_PROGRESS}: 8 m of 16 m at 0.8 m/s for 20 s); "
                             "0 scores base contact alone")
    parser.add_argument("--whole_episode_blocks", action="store_true",
                        help="enlarge the blocks so a robot stays on its own for the whole episode (on the training "
                             "map's 8 m blocks it leaves within ~4 s); experimental: see docs/results.md, Fig. 7")
    parser.set_defaults(handler=run_success_eval)


def add_gait_eval_command(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "gait-eval", help="Fig. 8: duty factor, foot clearance, base roll/pitch RMS, yaw-rate error and path progress "
                          "(simulates)",
        description="Rolls each method out, skips the warm-up, and writes PREFIX.csv, PREFIX.png and "
                    "PREFIX_diagram_<method>.png. Robots that fall are left out of the averages.")
    _add_common(parser)
    parser.add_argument("--num_envs", type=int, default=16)
    parser.add_argument("--seconds", type=float, default=10.0, help="recorded time after the warm-up")
    parser.add_argument("--warmup", type=float, default=2.0, help="seconds not recorded (gait start-up)")
    parser.set_defaults(handler=run_gait_eval)
