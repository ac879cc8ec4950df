"""rsl_rl's OnPolicyRunner with what a long training run must not lose.

- Checkpoints also hold the env state (terrain levels, command RNG, counters), the adaptive
  learning rate, the torch RNG states and the logger's running episode sums and buffers, so a
  resumed run continues where it stopped, and so do its logged curves (without the logger's state
  each resume would restart Train/mean_reward from partial episodes).
- Checkpoints are written atomically (temp file + rename): a crash mid-save never corrupts the
  newest checkpoint.
- A SIGTERM or Ctrl-C (or the wall-time limit of `learn(deadline=...)`) stops training at the next
  iteration boundary: the iteration in flight finishes, and ``model_<it>_interrupted.pt`` holds exactly
  the state after iteration <it>, so resuming from it is bit-exact. Only these write one: an
  exception (a config bug) propagates without a checkpoint. A second signal stops at once, unsaved.
- The run folder is created when there is something to keep (the first iteration's logs), so a start
  that fails leaves no empty folder behind; train.py has it claimed then (``claim_run_folder``), never
  one that another run has taken.
- A save that the disk refuses is a :class:`CheckpointSaveError` naming the file, the free space and the
  last checkpoint saved whole; rsl_rl's policy exports are written whole or not at all too.
- Checkpoints carry what the policy was trained with (task, env config, observation and action
  sizes) under ``infos["hexwarp_meta"]``; :func:`read_checkpoint` refuses a foreign or corrupt file
  with one clear line.
- Distributed training also works on CPU (gloo), which rsl_rl alone restricts to CUDA + NCCL.
- The PPO update is :class:`hexwarp.rl.ppo.FastPPO` (TrainCfg.fast_update, on by default): rsl_rl's
  maths without host syncs, CUDA-graphed on CUDA, as is the rollout's policy inference
  (TrainCfg.cuda_graph_act); checkpoints keep rsl_rl's format.
- :func:`learn_together` trains several runners in step on the groups of one env (``train.py --seeds``),
  each through its :class:`EnvGroupView`: its own transitions, update, logs and checkpoints.
- :func:`slim_checkpoint` keeps a checkpoint's actor only (~0.8 of ~10 MB): small enough to keep
  in git, enough for play.py and the evaluations, refused (with a clear error) by ``--resume``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import errno
import io
import os
import re
import shutil
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

import torch
from rsl_rl.env import VecEnv
from rsl_rl.runners import OnPolicyRunner
from rsl_rl.utils import check_nan
from tensordict import TensorDict

from hexwarp.envs.config import to_dict
from hexwarp.envs.episode_stats import EpisodeStats
from hexwarp.files import atomic_write, staged_folder
from hexwarp.rl.checkpoints import INTERRUPTED_SUFFIX
from hexwarp.rl.ppo import FastPPO, GroupUpdate

META_KEY = "hexwarp_meta"
META_FORMAT = 1
TAG_ELAPSED = "Perf/elapsed_s"  # seconds since the training's first command, logged every iteration


def eta_seconds(iteration_times: Sequence[float], remaining: int) -> float | None:
    """Seconds the ``remaining`` iterations take at the mean pace of this command's iterations after its
    first; None while only the first has run. The first compiles Warp's kernels and captures the graphs
    (seconds to minutes), so rsl_rl's estimate from all of them said 32 min for a 5 min training."""
    if remaining <= 0:
        return 0.0
    steady = list(iteration_times)[1:]
    if not steady:
        return None
    return sum(steady) / len(steady) * remaining


def eta_text(iteration_times: Sequence[float], remaining: int) -> str:
    """What the log's ETA line says: h:mm:ss, or when an estimate comes (after the first iteration)."""
    eta = eta_seconds(iteration_times, remaining)
    if eta is None:
        return "after the second iteration (the first one compiles the kernels)"
    return str(datetime.timedelta(seconds=int(eta)))


_ETA_LINE = re.compile(r"^( *ETA:) .*$", re.M)


def _log_with_eta(log: Callable[..., None], before: Callable[[], None] | None = None) -> Callable[..., None]:
    """rsl_rl's ``Logger.log`` (``before`` called first), its printed ETA line replaced by :func:`eta_text`:
    rsl_rl divides all the time since the start, the first iteration's warm-up and a resumed run's earlier
    time included, by this command's iterations."""
    times: list[float] = []

    def log_then_fix_eta(*args: Any, **kwargs: Any) -> None:
        if before is not None:
            before()
        it, start_it, total_it = kwargs["it"], kwargs["start_it"], kwargs["total_it"]
        if it == start_it:
            times.clear()  # a new learn call: its first iteration warms up again
        times.append(kwargs["collect_time"] + kwargs["learn_time"])
        printed = io.StringIO()
        try:
            with contextlib.redirect_stdout(printed):
                log(*args, **kwargs)
        finally:
            text = printed.getvalue()
            sys.stdout.write(_ETA_LINE.sub(lambda m: f"{m.group(1)} {eta_text(times, total_it - it - 1)}", text))
            sys.stdout.flush()

    return log_then_fix_eta


class CheckpointSaveError(OSError):
    """A checkpoint that could not be written (a full disk, a lost mount): one line naming the file,
    the free space and the last checkpoint that was saved whole."""


def _is_write_failure(error: BaseException) -> bool:
    """An OSError, or the RuntimeError torch's zip writer turns one into (a full disk gave
    ``[enforce fail at inline_container.cc:672] . unexpected pos``)."""
    if isinstance(error, OSError):
        return True
    text = str(error)
    return isinstance(error, RuntimeError) and any(
        mark in text for mark in ("inline_container", "PytorchStreamWriter", "iostream error", "file write failed"))


def _size_text(num_bytes: float) -> str:
    """A byte count as people read it: 0 B, 12.3 MB."""
    for unit in ("B", "kB", "MB", "GB"):
        if num_bytes < 1000 or unit == "GB":
            return f"{num_bytes:.0f} {unit}" if unit == "B" else f"{num_bytes:.1f} {unit}"
        num_bytes /= 1000
    raise AssertionError("unreachable")


def atomic_torch_save(obj: object, path: str, *, last_good: str | None = None) -> None:
    """torch.save to a temp file in the same folder, fsync, then rename over `path`
    (:func:`hexwarp.files.atomic_write`): a crash mid-save never corrupts a checkpoint.

    A failed write is a :class:`CheckpointSaveError` naming `path`, the free space there and
    `last_good` (the newest checkpoint that is whole), the temp file removed."""
    try:
        with atomic_write(path, "wb") as f:
            torch.save(obj, f)
    except (OSError, RuntimeError) as error:
        if not _is_write_failure(error) or isinstance(error, CheckpointSaveError):
            raise
        folder = os.path.dirname(os.path.abspath(path))
        try:
            free = f"{_size_text(shutil.disk_usage(folder).free)} free there"
        except OSError:
            free = "free space unknown"
        reason = error.strerror if isinstance(error, OSError) and error.strerror else " ".join(str(error).split())
        if isinstance(error, OSError) and error.errno in (errno.ENOSPC, errno.EDQUOT):
            reason = "no space left on the device"
        kept = (f"the last good checkpoint is {last_good}: free some space, then --resume continues from it"
                if last_good else "no checkpoint of this run was saved before")
        raise CheckpointSaveError(f"could not save {path}: {reason} ({free}); {kept}") from None


SLIM_MARK = "slim_from"


class TrainingDiverged(RuntimeError):
    """The policy's weights stopped being finite: the training stops without saving them over a good checkpoint."""


class CheckpointError(ValueError):
    """A checkpoint that cannot serve the command: foreign, corrupt, slim where a full one is needed,
    another task, other observation or action sizes, or another env config."""


def read_checkpoint(path: str, map_location: str = "cpu") -> dict:
    """torch.load a checkpoint, or one clear line saying that the file is not one of ours."""
    try:
        loaded = torch.load(path, weights_only=False, map_location=map_location)
    except FileNotFoundError:
        raise
    except Exception:  # pickle, zip and torch errors of a truncated or foreign file
        loaded = None
    if not (isinstance(loaded, dict) and isinstance(loaded.get("actor_state_dict"), dict) and "iter" in loaded):
        raise CheckpointError(f"not a hexwarp checkpoint (or corrupted): {path}")
    bad = non_finite_weight(loaded)
    if bad is not None:
        raise CheckpointError(f"{path}: {bad} is not finite (NaN or inf): the training diverged before iteration "
                              f"{loaded['iter']}; play, export or resume an earlier checkpoint")
    return loaded


def non_finite_weight(checkpoint: dict) -> str | None:
    """``"actor weight <name>"`` (or critic) of the first floating-point tensor of a checkpoint's networks that
    holds a NaN or an inf, or None."""
    for part in ("actor", "critic"):
        for name, value in (checkpoint.get(f"{part}_state_dict") or {}).items():
            if isinstance(value, torch.Tensor) and value.is_floating_point() and not bool(torch.isfinite(value).all()):
                return f"{part} weight {name}"
    return None


def is_slim(checkpoint: dict) -> bool:
    return SLIM_MARK in (checkpoint.get("infos") or {})


def checkpoint_meta(checkpoint: dict) -> dict:
    """What the policy was trained with: task (None if unknown), env_cfg (a to_dict, None if unknown),
    num_obs (group -> size) and num_actions (None if unknown).

    Checkpoints written before the meta was stored still carry the env config in their env state.
    """
    infos = checkpoint.get("infos") or {}
    meta = dict(infos.get(META_KEY) or {})
    if meta.get("env_cfg") is None:
        env_state = (infos.get("hexwarp") or {}).get("env_state") or {}
        meta["env_cfg"] = env_state.get("cfg")
    meta.setdefault("task", None)
    meta.setdefault("num_obs", None)
    meta.setdefault("num_actions", None)
    return meta


def slim_checkpoint(source: str, target: str) -> dict:
    """Write ``target`` with ``source``'s actor (weights and observation normaliser), iteration and
    meta (task, env config, sizes) only.

    The critic, the optimiser and the env / RNG / logger state are what a resume needs and a replay
    does not; they are ~90 % of a checkpoint. Returns what was written, less the weights.
    """
    full = read_checkpoint(source)
    if is_slim(full):
        raise ValueError(f"{source} is already a slim checkpoint")
    infos: dict[str, Any] = {SLIM_MARK: os.path.basename(source)}
    meta = checkpoint_meta(full)
    if meta["env_cfg"] is not None:
        infos[META_KEY] = meta
    slim = {"actor_state_dict": full["actor_state_dict"], "iter": full["iter"], "infos": infos}
    atomic_torch_save(slim, target)
    return {"iter": slim["iter"], **slim["infos"]}


def _rng_states() -> dict:
    states = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        states["cuda"] = torch.cuda.get_rng_state_all()
    return states


def _set_rng_states(states: dict) -> None:
    torch.set_rng_state(states["torch"].cpu())  # map_location may have moved it to the GPU
    if "cuda" in states and torch.cuda.is_available():
        torch.cuda.set_rng_state_all([s.cpu() for s in states["cuda"]])


class _LazyWriter:
    """Stands in for the Logger's writer until something is logged, then opens the real one.

    rsl_rl opens its writer (and so the run folder) before the first step, and its bookkeeping only
    runs while a writer exists. This placeholder keeps the bookkeeping on and delays the folder to
    the first logged iteration, so a start that fails leaves no folder behind.
    """

    def __init__(self, open_writer: Callable[[], Any]) -> None:
        self._open_writer = open_writer

    def __getattr__(self, name: str) -> Any:
        return getattr(self._open_writer(), name)


class _StopSignals:
    """While active, SIGTERM / SIGINT ask the runner to stop at the next iteration boundary.

    A second signal restores the previous handlers and raises KeyboardInterrupt at once (no checkpoint).
    Signal handlers exist in the main thread only; elsewhere this does nothing.
    """

    SIGNALS = (signal.SIGTERM, signal.SIGINT)

    def __init__(self) -> None:
        self.received: int | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> _StopSignals:
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        self._restore()

    def _restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}

    def _handle(self, signum: int, frame: object) -> None:
        name = signal.Signals(signum).name
        if self.received is not None:
            self._restore()
            raise KeyboardInterrupt(f"{name} again: stopped without a checkpoint")
        self.received = signum
        # os.write, not print: a handler may run in the middle of another print
        os.write(2, f"\n[hexwarp] {name}: stopping after the iteration in flight "
                    f"(send it again to stop at once, without a checkpoint)\n".encode())


class DeviceEpisodeBook:
    """rsl_rl's per-step episode bookkeeping without its three host syncs per step.

    rsl_rl's Logger finds the finished episodes with `nonzero()` and copies their returns to the host
    on every step, which stalls the CPU until the GPU has finished the step. Here the returns and
    lengths of finished episodes go into a device ring buffer (static shapes, ordered by step then
    env index, as rsl_rl orders them), and reach the Logger's host deques once per iteration, just
    before it logs. The logged values are the same numbers (a test compares them).
    """

    def __init__(self, logger, capacity: int) -> None:
        self.logger = logger
        self.episodes = EpisodeStats(["return", "length"], capacity, logger.cur_reward_sum.device)
        self.flushed = 0

    def process_env_step(self, rewards, dones, extras, intrinsic_rewards=None) -> None:
        lg = self.logger
        if lg.writer is None:
            return
        if "episode" in extras:
            lg.ep_extras.append(extras["episode"])
        elif "log" in extras:
            lg.ep_extras.append(extras["log"])
        lg.cur_reward_sum += rewards
        lg.cur_episode_length += 1
        done = dones > 0
        self.episodes.add(torch.stack([lg.cur_reward_sum, lg.cur_episode_length]), done)
        keep = (~done).float()
        lg.cur_reward_sum *= keep
        lg.cur_episode_length *= keep

    def flush(self) -> None:
        """Move the episodes finished since the last flush to the Logger's deques (one sync)."""
        total = int(self.episodes.count)
        keep = self.logger.rewbuffer.maxlen or self.episodes.capacity
        if total > self.flushed:
            values = self.episodes.recorded_between(max(self.flushed, total - keep), total).cpu()
            self.logger.rewbuffer.extend(values[0].tolist())
            self.logger.lenbuffer.extend(values[1].tolist())
        self.flushed = total

class HexwarpRunner(OnPolicyRunner):
    DEVICE_EPISODE_LOG = True
    # the wall-time limit stops when the next iteration (the longest of the last few, this much
    # longer for jitter) plus a checkpoint would no longer fit
    WALL_TIME_MARGIN = 1.5

    def __init__(self, env, train_cfg: dict, log_dir: str | None = None, device: str = "cpu") -> None:
        super().__init__(env, train_cfg, log_dir=log_dir, device=device)
        flush = None
        if self.DEVICE_EPISODE_LOG and not self.cfg["algorithm"].get("rnd_cfg"):
            book = DeviceEpisodeBook(self.logger, capacity=max(env.num_envs, 128))
            self.logger.process_env_step = book.process_env_step
            flush = book.flush
        self.logger.log = _log_with_eta(self.logger.log, before=flush)
        self.task_name: str | None = None
        self.env_cfg_dict: dict | None = to_dict(getattr(env, "cfg", None))
        self.num_obs = {k: int(v.shape[-1]) for k, v in env.get_observations().items()}
        # called with the run folder once it exists (train.py writes params/ there)
        self.run_folder_callbacks: list[Callable[[str], None]] = []
        self.plan: dict | None = None  # {"start", "end", "requested"} of the current learn call, stored in checkpoints
        # the iteration count the command asked for (a continued command keeps its original one)
        self.requested_iterations: int | None = None
        self.loaded_plan: dict | None = None  # the plan stored in the checkpoint last loaded for a resume
        self.stop_reason: str | None = None  # after learn: None (all iterations ran), "SIGTERM", "SIGINT", "wall time"
        self.stopped_checkpoint: str | None = None
        # the newest checkpoint written whole (or resumed from): what a failed save names as kept
        self.last_checkpoint: str | None = None
        # where the run folder comes from when it is opened: log_dir itself (None), or a callable that
        # creates it exclusively and returns it (train.py: never a folder another run has taken)
        self.claim_run_folder: Callable[[], str] | None = None
        self._last_save_s = 0.0
        # when this command began (train.py: the process's start) and the seconds its resumed-from commands took
        self.command_started = time.monotonic()
        self.elapsed_before_s = 0.0

    def elapsed_s(self) -> float:
        """Seconds since the training's first command began, over every resume: the time to a result as a user
        waits for it (builds, kernel compiles and saves included; the gaps between commands not)."""
        return self.elapsed_before_s + time.monotonic() - self.command_started

    def describe(self, task: str, env_cfg: Any) -> None:
        """Name the task and env config that checkpoints store (the env's own cfg by default)."""
        self.task_name = task
        self.env_cfg_dict = to_dict(env_cfg)

    def meta(self) -> dict:
        """What a checkpoint must say about the policy for play and resume to check and restore it."""
        return {"format": META_FORMAT, "task": self.task_name, "env_cfg": self.env_cfg_dict,
                "num_obs": dict(self.num_obs), "num_actions": int(self.env.num_actions)}

    def save(self, path: str, infos: dict | None = None) -> None:
        """rsl_rl's checkpoint plus the env state, RNG and plan a bit-exact resume needs, written whole
        (:func:`hexwarp.files.atomic_torch_save`); weights that are no longer finite are never saved over
        a good checkpoint: the training stops, naming the last good one."""
        started = time.monotonic()
        saved = self.alg.save()
        bad = non_finite_weight(saved)
        if bad is not None:
            kept = f"the last good checkpoint is {self.last_checkpoint}" if self.last_checkpoint else "nothing saved"
            raise TrainingDiverged(f"iteration {self.current_learning_iteration}: {bad} is not finite (NaN or inf); "
                                   f"{path} not written; {kept}. Too few transitions per mini-batch, a too high "
                                   f"learning rate or a broken reward make this; --agent check_for_nan=true stops "
                                   f"at the first one")
        saved["iter"] = self.current_learning_iteration
        extra = dict(infos or {})
        extra["hexwarp"] = {"env_state": self.env.state_dict(), "learning_rate": self.alg.learning_rate,
                            "rng": _rng_states(), "logger": self._logger_state(), "plan": self.plan,
                            "elapsed_s": self.elapsed_s()}
        extra[META_KEY] = self.meta()
        saved["infos"] = extra
        atomic_torch_save(saved, path, last_good=self.last_checkpoint)
        self.last_checkpoint = path
        self.logger.save_model(path, self.current_learning_iteration)
        self._last_save_s = time.monotonic() - started

    def export_policy_to_jit(self, path: str, filename: str = "policy.pt") -> None:
        """rsl_rl's export, written whole or not at all (:func:`hexwarp.files.staged_folder`)."""
        with staged_folder(path) as staging:
            super().export_policy_to_jit(staging, filename)

    def export_policy_to_onnx(self, path: str, filename: str = "policy.onnx", verbose: bool = False) -> None:
        """rsl_rl's export (the .onnx and its external .data file), written whole or not at all."""
        with staged_folder(path) as staging:
            super().export_policy_to_onnx(staging, filename, verbose)

    def check_sizes(self, checkpoint: dict, path: str) -> None:
        """Another task's actor (other observation or action sizes) is refused, naming both."""
        meta = checkpoint_meta(checkpoint)
        ours = (dict(self.num_obs), int(self.env.num_actions))
        if meta["num_obs"] is not None and (meta["num_obs"], meta["num_actions"]) != ours:
            raise CheckpointError(
                f"{path} is for task {meta['task']} with observations {meta['num_obs']} and {meta['num_actions']} "
                f"actions; this env (task {self.task_name}) has observations {ours[0]} and {ours[1]} actions")

    def load(self, path: str, load_cfg: dict | None = None, strict: bool = True,
             map_location: str | None = None) -> dict:
        # onto this runner's device by default: a checkpoint trained on a GPU resumes or plays on a CPU
        loaded = read_checkpoint(path, map_location=map_location or self.device)
        if load_cfg is None and is_slim(loaded):
            raise CheckpointError(f"{path} is a slim checkpoint (the actor only): it replays (play.py, the "
                                  f"evaluations) but cannot resume training; resume from the full one")
        self.check_sizes(loaded, path)
        try:
            load_iteration = self.alg.load(loaded, load_cfg, strict)
        except RuntimeError as error:  # size mismatches of a checkpoint that predates the stored sizes
            first = str(error).strip().splitlines()
            raise CheckpointError(f"{path} does not fit this env (observations {self.num_obs}, "
                                  f"{self.env.num_actions} actions): {first[0] if first else error}") from None
        except KeyError as error:
            raise CheckpointError(f"{path} lacks {error} (not a full hexwarp checkpoint)") from None
        if load_iteration:
            # model_<it>.pt holds the result of iteration <it>: continue with the next one (rsl_rl would repeat it)
            self.current_learning_iteration = loaded["iter"] + 1
        infos = loaded.get("infos") or {}
        state = infos.get("hexwarp")
        if state is not None and load_cfg is None:  # a full resume; play.py loads the actor only
            self.env.load_state_dict(state["env_state"])
            self.alg.learning_rate = state["learning_rate"]
            if not isinstance(self.alg, FastPPO):  # FastPPO's setter sets the optimiser's too (a tensor on CUDA)
                for group in self.alg.optimizer.param_groups:
                    group["lr"] = state["learning_rate"]
            _set_rng_states(state["rng"])
            if "logger" in state:  # checkpoints from before it was saved resume without it
                self._load_logger_state(state["logger"])
            self.loaded_plan = state.get("plan")
            self.elapsed_before_s = float(state.get("elapsed_s", 0.0))  # 0: a checkpoint from before it was kept
            self.last_checkpoint = path
        return infos

    def _logger_state(self) -> dict:
        """What rsl_rl's Logger carries across iterations: per-env running sums and the episode buffers."""
        lg = self.logger
        return {"cur_reward_sum": lg.cur_reward_sum.clone(), "cur_episode_length": lg.cur_episode_length.clone(),
                "rewbuffer": list(lg.rewbuffer), "lenbuffer": list(lg.lenbuffer),
                "tot_timesteps": lg.tot_timesteps, "tot_time": lg.tot_time}

    def _load_logger_state(self, state: dict) -> None:
        lg = self.logger
        if state["cur_reward_sum"].shape != lg.cur_reward_sum.shape:
            print("[hexwarp] checkpoint logger state is for another number of envs: episode statistics start fresh")
            return
        lg.cur_reward_sum.copy_(state["cur_reward_sum"])  # in place: the device episode book holds these tensors
        lg.cur_episode_length.copy_(state["cur_episode_length"])
        lg.rewbuffer.clear()
        lg.rewbuffer.extend(state["rewbuffer"])
        lg.lenbuffer.clear()
        lg.lenbuffer.extend(state["lenbuffer"])
        lg.tot_timesteps, lg.tot_time = state["tot_timesteps"], state["tot_time"]

    def _open_run_folder(self) -> Any:
        """Create the run folder (claimed, where train.py asks for that), open rsl_rl's writer there,
        then let the callbacks fill it."""
        if self.claim_run_folder is not None:
            self.logger.log_dir = self.claim_run_folder()
        self.logger.init_logging_writer()
        git_dir = os.path.join(self.logger.log_dir, "git")
        if os.path.isdir(git_dir) and not os.listdir(git_dir):
            os.rmdir(git_dir)  # rsl_rl's code state of a pip-installed rsl_rl: nothing (params/ has ours)
        for callback in self.run_folder_callbacks:
            callback(self.logger.log_dir)
        return self.logger.writer

    def learn(self, num_learning_iterations: int, init_at_random_ep_len: bool = False, *,
              deadline: float | None = None) -> None:
        """rsl_rl's learning loop, stopping only at iteration boundaries.

        A SIGTERM / SIGINT, or ``deadline`` (a ``time.monotonic()`` value) coming closer than the next
        iteration and a save, ends the loop after the iteration in flight: ``model_<it>_interrupted.pt``
        then holds exactly the state after iteration <it> (``stop_reason`` and ``stopped_checkpoint``
        say so). The first iteration always runs (its cost is unknown until then). An exception writes
        no checkpoint.
        """
        learn_together([self], self.env, num_learning_iterations, init_at_random_ep_len, deadline=deadline)

    def _start_logging(self) -> bool:
        """Put rsl_rl's writer (or the placeholder that opens it on the first log) in place; True if
        this runner writes logs and checkpoints."""
        lg = self.logger
        if lg.log_dir is not None and not lg.disable_logs:
            if lg.writer is None:
                lg.writer = _LazyWriter(self._open_run_folder)
        else:
            lg.init_logging_writer()
        return lg.writer is not None

    def _finish_logging(self) -> None:
        if self.stop_reason is None:
            self.save(os.path.join(self.logger.log_dir, f"model_{self.current_learning_iteration}.pt"))
        self.logger.stop_logging_writer()
        # close, not just flush: TensorBoard's writer thread otherwise holds the exit for seconds
        # (measured ~4.6 s), which a wall-time limit must not lose; it reopens if logged to again
        close = getattr(self.logger.writer, "close", None)
        if callable(close) and not isinstance(self.logger.writer, _LazyWriter):
            close()

    def _stop_requested(self, signals: _StopSignals, deadline: float | None, recent: deque,
                        save_s: float | None = None) -> str | None:
        """Why training stops after this iteration, if it does; every rank agrees (one all-reduce).
        ``save_s``: what one round of saves costs (this runner's last save by default)."""
        code = 0
        save_s = self._last_save_s if save_s is None else save_s
        if signals.received is not None:
            code = 2 + int(signals.received)
        elif deadline is not None:
            next_cost = max(recent) + save_s
            if time.monotonic() + self.WALL_TIME_MARGIN * next_cost + save_s > deadline:
                code = 1
        if self.is_distributed:
            agreed = torch.tensor([code], device=self.device)
            torch.distributed.all_reduce(agreed, op=torch.distributed.ReduceOp.MAX)
            code = int(agreed.item())
        if code == 0:
            return None
        return "wall time" if code == 1 else signal.Signals(code - 2).name

    def _configure_multi_gpu(self) -> None:
        """As rsl_rl's, but a CPU device uses the gloo backend (for tests and CPU clusters)."""
        world = int(os.getenv("WORLD_SIZE", "1"))
        if world <= 1 or str(self.device).startswith("cuda"):
            return super()._configure_multi_gpu()
        self.gpu_world_size = world
        self.is_distributed = True
        self.gpu_local_rank = int(os.getenv("LOCAL_RANK", "0"))
        self.gpu_global_rank = int(os.getenv("RANK", "0"))
        self.cfg["multi_gpu"] = {"global_rank": self.gpu_global_rank, "local_rank": self.gpu_local_rank,
                                 "world_size": world}
        if not torch.distributed.is_initialized():
            torch.distributed.init_process_group(backend="gloo", rank=self.gpu_global_rank, world_size=world)


class EnvGroupView(VecEnv):
    """Group ``group`` of an env of several groups (``HexapodEnv(num_groups=...)``): the VecEnv that one
    of the trainings of :func:`learn_together` sees, its own robots' observations, episode counters
    and resumable state. ``cfg`` is that training's config: its share of the robots and its seed
    (by default the env's seed + group)."""

    def __init__(self, env: Any, group: int, cfg: Any = None) -> None:
        if cfg is None:
            cfg = dataclasses.replace(env.cfg, num_envs=env.group_size, seed=env.cfg.seed + group)
        self.env, self.group, self.cfg = env, group, cfg
        self.block = env.group_slice(group)
        self.num_envs = env.group_size
        self.num_actions = env.num_actions
        self.max_episode_length = env.max_episode_length
        self.device = env.device

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return self.env.episode_length_buf[self.block]

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.env.episode_length_buf[self.block] = value

    def get_observations(self) -> TensorDict:
        return self.env.get_observations()[self.block]

    def step(self, actions: torch.Tensor):
        raise RuntimeError("a group is stepped with its whole env, by hexwarp.rl.runner.learn_together")

    def state_dict(self) -> dict:
        return self.env.state_dict(group=self.group)

    def load_state_dict(self, d: dict) -> None:
        self.env.load_state_dict(d, group=self.group)


def _group_extras(extras: dict, group: int, block: slice) -> dict:
    """The step's extras of one group: its time-outs and its entry of every per-group log value."""
    return {"time_outs": extras["time_outs"][block], "log": {k: v[group] for k, v in extras["log"].items()}}


class _Cohort:
    """The runners that train on one env in step (one, or one per group of the env): collection, logging,
    checkpoints and the end of a learn call, as :func:`learn_together` runs them and
    :func:`learn_pipelined` interleaves two of them."""

    def __init__(self, runners: list[HexwarpRunner], env: Any, num_learning_iterations: int,
                 init_at_random_ep_len: bool, updates: GroupUpdate | None) -> None:
        lead = runners[0]
        self.runners, self.env, self.lead = runners, env, lead
        self.many = len(runners) > 1
        if self.many and any(r.is_distributed for r in runners):
            raise ValueError("several trainings on one env do not run distributed (torchrun)")
        if len({r.current_learning_iteration for r in runners}) > 1:
            raise ValueError(f"the runners are at different iterations: "
                             f"{[r.current_learning_iteration for r in runners]}")
        if updates is not None and updates.algs != [r.alg for r in runners]:
            raise ValueError("learn_together: `updates` must update the runners' own learners, in the runners' order")
        self.blocks = [r.env.block for r in runners] if self.many else [slice(None)]
        for r in runners:
            r.stop_reason = r.stopped_checkpoint = None
        if init_at_random_ep_len:
            env.episode_length_buf = torch.randint_like(env.episode_length_buf, high=int(env.max_episode_length))
        self.obs = env.get_observations().to(lead.device)
        for r in runners:
            r.alg.train_mode()
            if r.is_distributed:
                print(f"Synchronizing parameters for rank {r.gpu_global_rank}...")
                r.alg.broadcast_parameters()
        self.writes = [r._start_logging() for r in runners]
        self.start_it = lead.current_learning_iteration
        self.total_it = self.start_it + num_learning_iterations
        for r in runners:
            r.plan = {"start": self.start_it, "end": self.total_it,
                      "requested": r.requested_iterations or num_learning_iterations}
        # on one GPU, the seeds' updates side by side
        self.updates = updates if updates is not None else GroupUpdate([r.alg for r in runners])
        self.steps, self.rnd = lead.cfg["num_steps_per_env"], bool(lead.cfg["algorithm"].get("rnd_cfg"))
        self.check = lead.cfg.get("check_for_nan", True)
        self.collect_time = 0.0  # the last rollout's seconds
        self._queued: tuple[float, list, torch.cuda.Event | None] | None = None  # an update launched, not read

    @property
    def save_s(self) -> float:
        return sum(r._last_save_s for r in self.runners)

    def collect(self) -> float:
        """One rollout of every runner and its returns; the seconds it took (the whole env's, also kept as
        ``collect_time`` for the log of its update)."""
        runners, blocks, many, env, lead = self.runners, self.blocks, self.many, self.env, self.lead
        start = time.time()
        with torch.inference_mode():
            obs = self.obs
            for _ in range(self.steps):
                if many:
                    actions = torch.cat([r.alg.act(obs[b]) for r, b in zip(runners, blocks)])
                else:
                    actions = lead.alg.act(obs)
                obs, rewards, dones, extras = env.step(actions.to(env.device))
                if self.check:
                    check_nan(obs, rewards, dones)
                obs, rewards, dones = (obs.to(lead.device), rewards.to(lead.device), dones.to(lead.device))
                for g, (r, b) in enumerate(zip(runners, blocks)):
                    part = (obs[b], rewards[b], dones[b], _group_extras(extras, g, b)) if many else \
                        (obs, rewards, dones, extras)
                    r.alg.process_env_step(*part)
                    r.logger.process_env_step(*part[1:], r.alg.intrinsic_rewards if self.rnd else None)
            self.collect_time = time.time() - start
            for r, b in zip(runners, blocks):
                r.alg.compute_returns(obs[b] if many else obs)
        self.obs = obs
        return self.collect_time

    def launch_update(self, side: torch.cuda.Stream | None) -> None:
        """Queue every runner's update (on ``side`` behind the rollout, see :func:`queue_update`); its losses
        are read by :meth:`read_update`."""
        self._queued = (time.time(), *queue_update(self.updates, side))

    def read_update(self, it: int) -> None:
        """Wait for the launched update (later work on the env's stream too), read its losses, log and save."""
        started, pending, done = self._queued
        self._queued = None
        self.log(it, self.collect_time, time.time() - started,
                 read_update(self.updates, pending, done, self.lead.device))

    def log(self, it: int, collect_time: float, learn_time: float, losses: list[dict[str, float]]) -> None:
        """Every runner's log line and scalars of iteration ``it``, and its checkpoint when one is due."""
        for r, loss_dict, w in zip(self.runners, losses, self.writes):
            r.current_learning_iteration = it
            r.logger.log(it=it, start_it=self.start_it, total_it=self.total_it, collect_time=collect_time,
                         learn_time=learn_time, loss_dict=loss_dict, learning_rate=r.alg.learning_rate,
                         action_std=r.alg.get_policy().output_std, rnd_weight=r.alg.rnd.weight if self.rnd else None)
            if w:
                r.logger.writer.add_scalar(TAG_ELAPSED, r.elapsed_s(), it)
            if w and it % r.cfg["save_interval"] == 0:
                r.save(os.path.join(r.logger.log_dir, f"model_{it}.pt"))

    def stop(self, it: int, reason: str) -> None:
        """End every runner after iteration ``it`` for ``reason``, each with its interrupted checkpoint."""
        for r, w in zip(self.runners, self.writes):
            r.stop_reason = reason
            if w:
                path = os.path.join(r.logger.log_dir, f"model_{it}{INTERRUPTED_SUFFIX}")
                r.save(path)
                r.stopped_checkpoint = path

    def finish(self) -> None:
        for r, w in zip(self.runners, self.writes):
            if w:
                r._finish_logging()


def learn_together(runners: list[HexwarpRunner], env: Any, num_learning_iterations: int,
                   init_at_random_ep_len: bool = False, *, deadline: float | None = None,
                   updates: GroupUpdate | None = None) -> None:
    """rsl_rl's learning loop for one runner, or for several on the groups of one env, in step.

    With several, runner g trains on group g (``runners[g].env`` is its :class:`EnvGroupView`): each
    policy step, every runner acts on its own robots' observations, the whole env steps once, and
    each runner stores its own transitions; each then updates its own policy, logs to its own run
    folder and saves its own checkpoints at the same iterations. They share the env's random
    streams and the torch RNG, so a runner's numbers are not those of the same seed trained alone.
    A stop (signal, deadline) ends every runner after the same iteration, each with its interrupted
    checkpoint. Collection and update times are the whole group's (what one iteration costs); on CUDA
    the runners' updates run side by side in one graph (``TrainCfg.overlap_updates``). ``updates``: the
    :class:`GroupUpdate` of the runners' learners to use (default: a new one), e.g. one whose update is timed.
    """
    with _StopSignals() as signals:
        cohort = _Cohort(runners, env, num_learning_iterations, init_at_random_ep_len, updates)
        recent: deque[float] = deque(maxlen=5)
        for it in range(cohort.start_it, cohort.total_it):
            began = time.monotonic()
            collect_time = cohort.collect()
            start = time.time()
            losses = cohort.updates.update()
            cohort.log(it, collect_time, time.time() - start, losses)
            if it == cohort.total_it - 1:
                break
            recent.append(time.monotonic() - began)
            reason = cohort.lead._stop_requested(signals, deadline, recent, save_s=cohort.save_s)
            if reason is not None:
                cohort.stop(it, reason)
                break
        cohort.finish()


def pipeline_halves(count: int) -> tuple[int, int]:
    """How many of ``count`` seeds each half of a pipelined training takes (``train.py --pipeline``): the
    first half takes the odd one."""
    return (count + 1) // 2, count // 2


def learn_pipelined(halves: Sequence[tuple[list[HexwarpRunner], Any]], num_learning_iterations: int,
                    init_at_random_ep_len: bool = False, *, deadline: float | None = None,
                    overlap: bool = True) -> None:
    """:func:`learn_together` for two cohorts of runners, each on an env of its own, with each one's update
    queued behind the other one's collection: on CUDA the updates run on a side stream while the other
    env collects, so an iteration of both costs about max(collection, update) per half instead of their sum.

    Each cohort's work runs in its own order (collect, update, log, save); the cohorts share the torch RNG,
    so their numbers are not those of a cohort trained alone, and on a CPU (or with ``overlap`` off, the
    baseline a benchmark compares with) the two take turns. A stop ends both after the same iteration. A
    cohort's logged update time runs from its launch to its losses' read, across the other's collection.
    """
    if len(halves) != 2:
        raise ValueError(f"learn_pipelined interleaves two cohorts (runners, env), got {len(halves)}")
    if any(r.is_distributed for runners, _ in halves for r in runners):
        raise ValueError("pipelined cohorts do not run distributed (torchrun)")
    with _StopSignals() as signals:
        cohorts = [_Cohort(runners, env, num_learning_iterations, init_at_random_ep_len, None)
                   for runners, env in halves]
        if len({(c.start_it, c.total_it) for c in cohorts}) > 1:
            raise ValueError(f"the two cohorts are at different iterations: {[c.start_it for c in cohorts]}")
        device = torch.device(cohorts[0].lead.device)
        side = torch.cuda.Stream(device=device) if device.type == "cuda" and overlap else None
        first, second = cohorts
        recent: deque[float] = deque(maxlen=5)
        first.collect()
        for it in range(first.start_it, first.total_it):
            began = time.monotonic()
            first.launch_update(side)
            second.collect()  # beside the first cohort's update
            second.launch_update(side)
            first.read_update(it)
            last, reason = it == first.total_it - 1, None
            if not last:  # decided before the first cohort's next rollout: a stop leaves its env after iteration it
                recent.append(time.monotonic() - began)
                reason = first.lead._stop_requested(signals, deadline, recent, save_s=first.save_s + second.save_s)
                if reason is None:
                    first.collect()  # beside the second cohort's update
            second.read_update(it)
            if reason is not None:
                for cohort in cohorts:
                    cohort.stop(it, reason)
            if last or reason is not None:
                break
        for cohort in cohorts:
            cohort.finish()


def queue_update(updates: GroupUpdate, side: torch.cuda.Stream | None) -> tuple[list, torch.cuda.Event | None]:
    """Launch ``updates`` (:meth:`GroupUpdate.launch`), on CUDA on the stream ``side`` behind everything the
    current stream has queued (the rollout it learns from), so that work queued next on the current stream
    runs beside it; returns what :func:`read_update` reads and the event of its end (None: it ran in turn)."""
    if side is None:
        return updates.launch(), None
    side.wait_stream(torch.cuda.current_stream(side.device))
    with torch.cuda.stream(side):
        pending = updates.launch()
        done = torch.cuda.Event()
        done.record(side)
    return pending, done


def read_update(updates: GroupUpdate, pending: list, done: torch.cuda.Event | None,
                device: torch.device | str) -> list[dict[str, float]]:
    """The losses of an update :func:`queue_update` launched, once it ended; work queued later on ``device``'s
    current stream waits for it too (but not for an update queued on the side stream after it)."""
    if done is not None:
        torch.cuda.current_stream(device).wait_event(done)
    return updates.finish(pending)
