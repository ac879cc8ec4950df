"""rsl_rl's OnPolicyRunner with what a long training run must not lose.

- Checkpoints also hold the env state (terrain levels, command RNG, counters), the adaptive
  learning rate, the torch RNG states and the logger's running episode sums and buffers, so a
  resumed run continues where it stopped, and so do its logged curves (without the logger's state
  each resume would restart Train/mean_reward from partial episodes).
- Checkpoints are written atomically (temp file + rename): a crash mid-save never corrupts the
  newest checkpoint.
- A crash or Ctrl-C inside `learn` saves an `model_<it>_interrupted.pt` before re-raising.
- Distributed training also works on CPU (gloo), which rsl_rl alone restricts to CUDA + NCCL.
- :func:`slim_checkpoint` keeps a checkpoint's actor only (~0.8 of ~10 MB): small enough to keep
  in git, enough for play.py and the evaluations, refused (with a clear error) by ``--resume``.
"""

from __future__ import annotations

import os
import tempfile

import torch
from rsl_rl.runners import OnPolicyRunner

from hexwarp.envs.episode_stats import EpisodeStats


def atomic_torch_save(obj: object, path: str) -> None:
    """torch.save to a temp file in the same folder, fsync, then rename over `path`."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp_", suffix=".pt", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


SLIM_MARK = "slim_from"


def slim_checkpoint(source: str, target: str) -> dict:
    """Write ``target`` with ``source``'s actor (weights and observation normaliser) and iteration only.

    The critic, the optimiser and the env / RNG / logger state are what a resume needs and a replay
    does not; they are ~90 % of a checkpoint. Returns what was written, less the weights.
    """
    full = torch.load(source, weights_only=False, map_location="cpu")
    if SLIM_MARK in (full.get("infos") or {}):
        raise ValueError(f"{source} is already a slim checkpoint")
    slim = {"actor_state_dict": full["actor_state_dict"], "iter": full["iter"],
            "infos": {SLIM_MARK: os.path.basename(source)}}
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

    def __init__(self, env, train_cfg: dict, log_dir: str | None = None, device: str = "cpu") -> None:
        super().__init__(env, train_cfg, log_dir=log_dir, device=device)
        if self.DEVICE_EPISODE_LOG and not self.cfg["algorithm"].get("rnd_cfg"):
            book = DeviceEpisodeBook(self.logger, capacity=max(env.num_envs, 128))
            self.logger.process_env_step = book.process_env_step
            log = self.logger.log

            def flush_then_log(*args, **kwargs):
                book.flush()
                return log(*args, **kwargs)

            self.logger.log = flush_then_log

    def save(self, path: str, infos: dict | None = None) -> None:
        saved = self.alg.save()
        saved["iter"] = self.current_learning_iteration
        extra = dict(infos or {})
        extra["hexwarp"] = {"env_state": self.env.state_dict(), "learning_rate": self.alg.learning_rate,
                            "rng": _rng_states(), "logger": self._logger_state()}
        saved["infos"] = extra
        atomic_torch_save(saved, path)
        self.logger.save_model(path, self.current_learning_iteration)

    def load(self, path: str, load_cfg: dict | None = None, strict: bool = True,
             map_location: str | None = None) -> dict:
        # onto this runner's device by default: a checkpoint trained on a GPU resumes or plays on a CPU
        try:
            infos = super().load(path, load_cfg=load_cfg, strict=strict, map_location=map_location or self.device)
        except KeyError:  # only on this failure path is the file read a second time, to say why
            if load_cfg is None and SLIM_MARK in (torch.load(path, weights_only=False, map_location="cpu")
                                                  .get("infos") or {}):
                raise ValueError(f"{path} is a slim checkpoint (the actor only): it replays (play.py, the "
                                 f"evaluations) but cannot resume training; resume from the full one") from None
            raise
        # model_<it>.pt holds the result of iteration <it>: continue with the next one (rsl_rl would repeat it)
        if load_cfg is None or load_cfg.get("iteration", False):
            self.current_learning_iteration += 1
        state = (infos or {}).get("hexwarp")
        if state is not None and load_cfg is None:  # a full resume; play.py loads the actor only
            self.env.load_state_dict(state["env_state"])
            self.alg.learning_rate = state["learning_rate"]
            for group in self.alg.optimizer.param_groups:
                group["lr"] = state["learning_rate"]
            _set_rng_states(state["rng"])
            if "logger" in state:  # checkpoints from before it was saved resume without it
                self._load_logger_state(state["logger"])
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

    def learn(self, num_learning_iterations: int, init_at_random_ep_len: bool = False) -> None:
        try:
            super().learn(num_learning_iterations, init_at_random_ep_len)
        except BaseException:
            if self.logger.writer is not None and self.logger.log_dir is not None:
                path = os.path.join(self.logger.log_dir, f"model_{self.current_learning_iteration}_interrupted.pt")
                self.save(path)
                print(f"[hexwarp] training stopped by an exception; saved {path}")
            raise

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
