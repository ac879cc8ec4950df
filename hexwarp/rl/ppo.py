"""rsl_rl's PPO update without host syncs, and on CUDA one CUDA-graph replay per mini-batch.

rsl_rl 5.5.1's `PPO.update` is launch- and sync-bound on a GPU: per mini-batch it reads the KL to
the host to adapt the learning rate, reads three losses with `.item()`, indexes a TensorDict in
Python, and the observation normaliser copies a count from the host (a blocking H2D copy) and
reallocates its std. :class:`FastPPO` does the same maths with the GPU never waiting for the host:

- mini-batch indices come from the same single `torch.randperm` draw (so a fixed seed gives the
  same permutation), gathered with `index_select` from flat copies of the rollout storage;
- the adaptive learning rate is a float64 device tensor updated with `torch.where` (the same
  1.5 factors, the same [1e-5, 1e-2] clamp, the same float64 arithmetic as rsl_rl's Python float);
  on CUDA Adam reads it as a tensor (`capturable=True`), on CPU it is written to the optimiser as
  rsl_rl writes it (a CPU read costs nothing there);
- the losses accumulate on the device in float64 and reach the host once, with the learning rate;
- the normaliser update is rsl_rl's formula done in place.

On CUDA one mini-batch step (gather, forward, KL and learning rate, losses, backward, gradient
clip, Adam step, loss sums) is captured once in a CUDA graph, after a warm-up on a side stream as
torch documents (whose effects on weights, optimiser, learning rate and RNG are undone), and then
replayed for every mini-batch; only the mini-batch's index slice is copied in before each replay.
The action sample rsl_rl's forward makes in each mini-batch step is never used, only its draw
advances the RNG: the graph leaves the draw out and each replay advances the CUDA generator's offset
on the host by what that draw takes (measured once), so the RNG stream, and with it the next rollout,
is the one stock PPO would give, and the graph holds no random op.

The seeds trained in one process (:func:`hexwarp.rl.runner.learn_together`) update through
:class:`GroupUpdate`: one graph per mini-batch holds every seed's step, each on a stream of its own,
so the GPU runs them side by side (``overlap_updates``), with the numbers of the updates in turn.

The rollout's policy inference (:meth:`FastPPO.act`: actor and critic forward, the action sample,
its log-probability) is a second CUDA graph, replayed once per env step with the observations copied
in: rsl_rl's act dispatches ~40 small operators per step from Python (33 that launch work), which a
4096-env rollout waits for. It draws the sample as rsl_rl does, so actions and RNG stream stay stock PPO's.

``matmul_precision="tf32"`` runs the networks' float32 matrix products of both graphs (and of the eager
paths) on TF32 tensor cores, as Isaac Lab's train.py and JAX's default GPU precision do: ~1e-3 relative
rounding in the products instead of float32's ~1e-7. It is scoped to PPO's own calls (the env's torch
code keeps the process's setting) and does nothing on a CPU. The default, "ieee", is float32 throughout.

What it does not cover (RND, symmetry, recurrent models, multi-GPU, a non-Adam optimiser) runs
rsl_rl's own update unchanged. A failed capture falls back to the eager sync-free step, with a warning.
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import torch
import torch.nn as nn
from rsl_rl.algorithms import PPO
from rsl_rl.models import MLPModel
from rsl_rl.modules import EmpiricalNormalization, GaussianDistribution
from tensordict import TensorDict

from hexwarp.envs.graph_capture import cuda_graph_capture

LR_MIN, LR_MAX, LR_FACTOR = 1e-5, 1e-2, 1.5  # rsl_rl's adaptive schedule
MATMUL_PRECISIONS = ("ieee", "tf32")  # torch.backends.cuda.matmul.fp32_precision's values


@contextlib.contextmanager
def cuda_matmul_precision(precision: str) -> Iterator[None]:
    """CUDA float32 matrix products in ``precision`` ("ieee" or "tf32") inside the block, the process's
    setting restored after it. Only the CUDA backend's flag is touched (torch's global
    ``set_float32_matmul_precision`` would switch the CPU's oneDNN products too)."""
    if precision not in MATMUL_PRECISIONS:
        raise ValueError(f"matmul_precision = {precision!r}: must be one of {', '.join(MATMUL_PRECISIONS)}")
    matmul = torch.backends.cuda.matmul
    before = matmul.fp32_precision
    matmul.fp32_precision = precision
    try:
        yield
    finally:
        matmul.fp32_precision = before


class FastPPO(PPO):
    """rsl_rl's PPO with a sync-free (and on CUDA, CUDA-graphed) update; same losses, KL, learning
    rate and weights. Checkpoints have rsl_rl's format (either class loads the other's)."""

    GRAPH_WARMUP_STEPS = 3  # torch's documented warm-up before capture

    def __init__(self, *args: Any, cuda_graph: bool = True, cuda_graph_act: bool = True,
                 capturable: bool | None = None, matmul_precision: str = "ieee", overlap_updates: bool = True,
                 **kwargs: Any) -> None:
        """`cuda_graph`: replay a captured mini-batch step on CUDA. `cuda_graph_act`: replay the
        rollout's policy inference as a captured graph on CUDA. `capturable` (default: on CUDA):
        Adam reads the learning rate from a device tensor; off, it gets a host float as in rsl_rl.
        `matmul_precision`: "ieee" (float32) or "tf32" for the networks' products on CUDA.
        `overlap_updates`: in a group of seeds on CUDA, this update's steps may be branches of the group's
        graph (:class:`GroupUpdate`)."""
        if matmul_precision not in MATMUL_PRECISIONS:
            raise ValueError(f"train.matmul_precision = {matmul_precision!r}: must be one of "
                             f"{', '.join(MATMUL_PRECISIONS)}")
        super().__init__(*args, **kwargs)
        self._device = torch.device(self.device)
        self._on_cuda = self._device.type == "cuda"
        self.matmul_precision = matmul_precision
        # what the fast update covers; anything else runs rsl_rl's update
        self.fast = (self.rnd is None and self.symmetry is None and not self.actor.is_recurrent
                     and not self.critic.is_recurrent and not self.is_multi_gpu
                     and isinstance(self.optimizer, torch.optim.Adam))
        self._graph: torch.cuda.CUDAGraph | None = None
        self._data: dict[str, Any] | None = None
        # float64 so that the device schedule is rsl_rl's Python-float arithmetic, bit for bit
        self._lr = torch.tensor(self._lr_value, dtype=torch.float64, device=self._device)
        self._lr_opt: torch.Tensor | None = None
        self._acc = torch.zeros(3, dtype=torch.float64, device=self._device)  # value, surrogate, entropy sums
        self._idx: torch.Tensor | None = None
        if self.fast and (self._on_cuda if capturable is None else capturable):
            self._lr_opt = torch.tensor(self._lr_value, dtype=torch.float32, device=self._device)
            self._configure_optimizer()
        # a graph needs the capturable optimiser; autocast's cast cache does not belong in one
        self.cuda_graph = (bool(cuda_graph) and self._on_cuda and self._lr_opt is not None
                           and not self.use_mixed_precision)
        self.cuda_graph_act = (bool(cuda_graph_act) and self._on_cuda and self.fast and _plain_gaussian_mlp(self.actor)
                               and type(self.critic) is MLPModel and not self.use_mixed_precision)
        self._act_graph: torch.cuda.CUDAGraph | None = None
        self._act_in: dict[str, torch.Tensor] | None = None
        self._act_out: tuple[torch.Tensor, ...] | None = None
        self._draw_offset: int | None = None  # what the step's unused action draw moves the CUDA generator by
        self.buffers_version = 0  # changes whenever what a captured step reads moves (a graph must be captured anew)
        self.overlap_updates = bool(overlap_updates)

    @property
    def overlappable(self) -> bool:
        """Whether this update can be one branch of a :class:`GroupUpdate` graph: the CUDA-graph update of a
        Gaussian MLP actor, whose left-out action draw keeps random ops out of the graph."""
        return (self.fast and self._on_cuda and self.overlap_updates and self.cuda_graph
                and _plain_gaussian_mlp(self.actor))

    def compile(self, mode: str | None = None) -> None:
        """rsl_rl's torch.compile of the models; compiled models run the eager sync-free step."""
        super().compile(mode)
        if mode is not None:
            self.cuda_graph = self.cuda_graph_act = False

    # ------------------------------------------------------------------ rollout
    def act(self, obs: TensorDict) -> torch.Tensor:
        """rsl_rl's act; on CUDA one graph replay (captured on the first call) instead of its launches."""
        with self._precision():
            return self._act(obs)

    def _act(self, obs: TensorDict) -> torch.Tensor:
        if not self.cuda_graph_act or not self.actor.training:
            return super().act(obs)
        shapes = {k: (tuple(v.shape), v.dtype) for k, v in obs.items()}
        if self._act_in is None or {k: (tuple(v.shape), v.dtype) for k, v in self._act_in.items()} != shapes:
            with torch.inference_mode(False):  # plain tensors: written inside and outside inference mode alike
                self._act_in = {k: torch.empty_like(v) for k, v in obs.items()}
            self._act_graph = None
        for key, value in obs.items():
            self._act_in[key].copy_(value)
        with torch.cuda.device(self._device):
            if self._act_graph is None:
                self._capture_act()
            if self._act_graph is not None:
                self._act_graph.replay()
        if self._act_graph is None:  # the capture failed: rsl_rl's act from now on
            return super().act(obs)
        actions, values, log_prob, mean, std = self._act_out
        t = self.transition
        t.hidden_states = (self.actor.get_hidden_state(), self.critic.get_hidden_state())
        # a fresh tensor, as rsl_rl returns one: the env may keep it across steps (last actions)
        t.actions = actions.clone()
        t.values, t.actions_log_prob, t.distribution_params = values, log_prob, (mean, std)
        t.observations = obs
        return t.actions

    def policy_outputs(self, obs: TensorDict) -> tuple[torch.Tensor, ...]:
        """What rsl_rl's act computes, in its order: (actions, values, log-prob, mean, std). The
        sample is ``normal_`` scaled by the std and shifted by the mean, the draws and arithmetic of
        ``torch.normal(mean, std)`` without its host-side ``std >= 0`` check."""
        actor = self.actor
        mean = actor.mlp(actor.get_latent(obs))
        actor.distribution.update(mean)
        std = actor.distribution.std
        actions = torch.empty_like(mean).normal_().mul_(std).add_(mean)
        values = self.critic(obs)
        log_prob = actor.get_output_log_prob(actions)
        return actions, values, log_prob, actor.distribution.mean, std

    def _capture_act(self) -> None:
        """Capture :meth:`policy_outputs` on the fixed input buffers; the warm-up's draws are undone."""
        obs = TensorDict(dict(self._act_in), batch_size=[next(iter(self._act_in.values())).shape[0]])
        rng = torch.cuda.get_rng_state(self._device)

        def outputs() -> tuple[torch.Tensor, ...]:
            with torch.no_grad():
                return self.policy_outputs(obs)

        try:
            self._act_graph, self._act_out = self._capture_graph(
                outputs, lambda: torch.cuda.set_rng_state(rng, self._device))
        except Exception as error:
            self._act_graph = self._act_out = None
            self.cuda_graph_act = False
            warnings.warn(f"FastPPO: CUDA-graph capture of the rollout's policy inference failed ({error}); "
                          f"running rsl_rl's act instead", RuntimeWarning, stacklevel=4)

    def _precision(self) -> contextlib.AbstractContextManager:
        """The networks' CUDA matrix-product precision around PPO's own calls (a no-op on a CPU)."""
        return cuda_matmul_precision(self.matmul_precision) if self._on_cuda else contextlib.nullcontext()

    # ------------------------------------------------------------------ learning rate
    @property
    def learning_rate(self) -> float:
        """The current learning rate (a host copy, refreshed at the end of each update)."""
        return self._lr_value

    @learning_rate.setter
    def learning_rate(self, value: float) -> None:
        """Setting it also sets the optimiser's (which on CUDA reads a device tensor)."""
        self._lr_value = float(value)
        if "_lr" not in self.__dict__:  # PPO.__init__ sets it before the tensors exist
            return
        self._lr.fill_(self._lr_value)
        if self._lr_opt is not None:
            self._lr_opt.fill_(self._lr_value)
        elif self.fast:
            for group in self.optimizer.param_groups:
                group["lr"] = self._lr_value

    def _configure_optimizer(self) -> None:
        """Adam that reads the learning rate from a device tensor and keeps its step counts on the
        device (capturable): no `.item()` per step, and capturable in a CUDA graph."""
        for group in self.optimizer.param_groups:
            group["capturable"] = True
            group["lr"] = self._lr_opt
        for param, state in self.optimizer.state.items():
            step = state.get("step")
            if isinstance(step, torch.Tensor) and step.device != param.device:
                state["step"] = step.to(device=param.device, dtype=torch.float32)

    def _adapt_learning_rate(self, kl_mean: torch.Tensor) -> None:
        """rsl_rl's adaptive schedule on the device: /1.5 above 2x the desired KL, x1.5 below half of it."""
        lr = self._lr
        decrease = kl_mean > self.desired_kl * 2.0
        increase = (kl_mean < self.desired_kl / 2.0) & (kl_mean > 0.0)
        lr.copy_(torch.where(decrease, (lr / LR_FACTOR).clamp(min=LR_MIN),
                             torch.where(increase, (lr * LR_FACTOR).clamp(max=LR_MAX), lr)))
        if self._lr_opt is not None:
            self._lr_opt.copy_(lr)
        else:  # a host float, as rsl_rl gives it (the CPU default: a CPU tensor's read costs nothing)
            value = float(lr)
            for group in self.optimizer.param_groups:
                group["lr"] = value

    # ------------------------------------------------------------------ update
    def update(self) -> dict[str, float]:
        if not self.fast:
            with self._precision():
                return super().update()
        return self._mean_losses(self.launch_update())

    def launch_update(self) -> torch.Tensor:
        """The whole update queued on the device with no host read (on CUDA the host returns before the GPU is
        done, so other work can be queued beside it); returns the loss sums :meth:`_mean_losses` reads."""
        with self._precision(), self._on_device():
            batches = self._begin_update()
            if self.cuda_graph and self._graph is None:
                self._capture(batches[0])
            generator = _cuda_generator() if self._graph is not None else None
            for batch in batches:
                if self._graph is not None:
                    self._idx.copy_(batch)
                    self._graph.replay()
                    generator.set_offset(generator.get_offset() + self._draw_offset)  # the draw left out
                else:
                    self._step(batch)
            return self._end_update()

    def compute_returns(self, obs: TensorDict) -> None:
        with self._precision():  # the critic's forward of the last observations
            super().compute_returns(obs)

    def _on_device(self) -> contextlib.AbstractContextManager:
        """Graphs capture and replay on the current device's stream: make it this algorithm's device."""
        return torch.cuda.device(self._device) if self._on_cuda else contextlib.nullcontext()

    def _begin_update(self) -> list[torch.Tensor]:
        """The rollout staged, the loss sums zeroed, and the mini-batches' indices, epoch by epoch, from the
        same single draw as rsl_rl's mini_batch_generator (one permutation for all epochs)."""
        st = self.storage
        mini_batch = st.num_envs * st.num_transitions_per_env // self.num_mini_batches
        indices = torch.randperm(self.num_mini_batches * mini_batch, requires_grad=False, device=st.device)
        self._stage(mini_batch)
        self._acc.zero_()
        return [indices[i * mini_batch:(i + 1) * mini_batch]
                for _ in range(self.num_learning_epochs) for i in range(self.num_mini_batches)]

    def _end_update(self) -> torch.Tensor:
        """The normalisers' update from the rollout; returns the loss sums and learning rate, still on the device."""
        obs = self.storage.observations.flatten(0, 1)
        update_normalization(self.actor, obs)
        update_normalization(self.critic, obs)
        return torch.cat([self._acc, self._lr.view(1)])

    def _mean_losses(self, sums: torch.Tensor) -> dict[str, float]:
        """The update's mean losses from :meth:`_end_update`'s sums (the update's one host read)."""
        value, surrogate, entropy, lr = sums.tolist()
        self._lr_value = lr
        num_updates = self.num_learning_epochs * self.num_mini_batches
        self.storage.clear()
        return {"value": value / num_updates, "surrogate": surrogate / num_updates, "entropy": entropy / num_updates}

    def _stage(self, mini_batch: int) -> None:
        """Copy the rollout into flat buffers of fixed address (compute_returns reassigns the
        advantages tensor; a graph must read memory that stays where it was captured)."""
        st = self.storage
        sources = {"actions": st.actions, "values": st.values, "advantages": st.advantages, "returns": st.returns,
                   "old_actions_log_prob": st.actions_log_prob}
        sources.update({f"old_param_{i}": p for i, p in enumerate(st.distribution_params)})
        sources.update({f"obs/{k}": v for k, v in st.observations.items()})
        shapes = {k: tuple(v.shape) for k, v in sources.items()}
        if self._data is None or self._data["shapes"] != shapes or self._idx.shape[0] != mini_batch:
            self._data = {"shapes": shapes, **{k: torch.empty_like(v.flatten(0, 1)) for k, v in sources.items()}}
            self._idx = torch.zeros(mini_batch, dtype=torch.long, device=self._device)
            self._graph = None
            self._draw_offset = None
            self.buffers_version += 1
        for key, value in sources.items():
            self._data[key].copy_(value.flatten(0, 1))

    def _step(self, idx: torch.Tensor, draw: bool = True) -> None:
        """One mini-batch of rsl_rl's update (same operations, same order), with no host read.
        ``draw=False`` leaves out the action sample's draw, whose value nothing reads (the graph's case)."""
        d = self._data
        take = lambda key: d[key].index_select(0, idx)  # noqa: E731
        obs = TensorDict({k[4:]: take(k) for k in d if k.startswith("obs/")}, batch_size=[idx.shape[0]])
        actions, old_values, returns = take("actions"), take("values"), take("returns")
        advantages, old_log_prob = take("advantages"), take("old_actions_log_prob")
        old_params = tuple(take(k) for k in d if k.startswith("old_param_"))
        if self.normalize_advantage_per_mini_batch:
            with torch.no_grad():
                advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
        with torch.amp.autocast(device_type=self._device.type, enabled=self.use_mixed_precision,
                                dtype=torch.bfloat16):
            self._stochastic_forward(obs, draw)
            actions_log_prob = self.actor.get_output_log_prob(actions)
            values = self.critic(obs)
            distribution_params = self.actor.output_distribution_params
            entropy = self.actor.output_entropy
            if self.desired_kl is not None and self.schedule == "adaptive":
                with torch.no_grad():
                    kl_mean = torch.mean(self.actor.get_kl_divergence(old_params, distribution_params))
                    self._adapt_learning_rate(kl_mean)
            ratio = torch.exp(actions_log_prob - torch.squeeze(old_log_prob))
            surrogate = -torch.squeeze(advantages) * ratio
            surrogate_clipped = -torch.squeeze(advantages) * torch.clamp(ratio, 1.0 - self.clip_param,
                                                                          1.0 + self.clip_param)
            surrogate_loss = torch.max(surrogate, surrogate_clipped).mean()
            if self.use_clipped_value_loss:
                value_clipped = old_values + (values - old_values).clamp(-self.clip_param, self.clip_param)
                value_losses = (values - returns).pow(2)
                value_losses_clipped = (value_clipped - returns).pow(2)
                value_loss = torch.max(value_losses, value_losses_clipped).mean()
            else:
                value_loss = (returns - values).pow(2).mean()
            loss = surrogate_loss + self.value_loss_coef * value_loss - self.entropy_coef * entropy.mean()
        self.optimizer.zero_grad()
        loss.backward()
        # total norms stay on the device (no error_if_nonfinite check, which would read them)
        nn.utils.clip_grad_norm_(self.actor.parameters(), self.max_grad_norm)
        nn.utils.clip_grad_norm_(self.critic.parameters(), self.max_grad_norm)
        self.optimizer.step()
        with torch.no_grad():
            self._acc += torch.stack([value_loss.detach().double(), surrogate_loss.detach().double(),
                                      entropy.mean().detach().double()])

    def _stochastic_forward(self, obs: TensorDict, draw: bool = True) -> None:
        """The actor's forward with stochastic output, as rsl_rl's update runs it: it sets the
        distribution the losses read, and its sample (unused) advances the RNG. A Gaussian's sample
        is drawn as ``normal_`` on a fresh tensor, the same Philox draws as ``torch.normal(mean, std)``
        (which is normal_(0, 1), then * std + mean) without that op's host-side ``std >= 0`` check,
        which no CUDA graph can hold; ``draw=False`` leaves it out (the caller advances the RNG)."""
        actor = self.actor
        if not _plain_gaussian_mlp(actor):
            actor(obs, stochastic_output=True)
            return
        distribution = actor.distribution
        distribution.update(actor.mlp(actor.get_latent(obs)))
        if draw:
            with torch.no_grad():  # the sample's shape is the mean's (the std broadcasts to it)
                torch.empty_like(distribution.mean).normal_()

    # ------------------------------------------------------------------ CUDA graph
    def _params(self) -> list[torch.Tensor]:
        return [p for group in self.optimizer.param_groups for p in group["params"]]

    def snapshot(self) -> dict[str, Any]:
        """What a mini-batch step changes: weights, Adam state, learning rate, loss sums, RNG."""
        params = self._params()
        return {"params": [p.detach().clone() for p in params],
                "state": [{k: v.clone() for k, v in self.optimizer.state[p].items() if isinstance(v, torch.Tensor)}
                          if p in self.optimizer.state else None for p in params],
                "lr": self._lr.clone(), "lr_opt": None if self._lr_opt is None else self._lr_opt.clone(),
                "acc": self._acc.clone(), "rng": torch.get_rng_state(),
                "cuda_rng": torch.cuda.get_rng_state(self._device) if self._on_cuda else None}

    def restore(self, saved: dict[str, Any]) -> None:
        """Undo the steps since `snapshot`. Adam state created since is zeroed, which is exactly
        the state Adam creates on a first step (step 0, zero moments)."""
        with torch.no_grad():
            for p, value, state in zip(self._params(), saved["params"], saved["state"]):
                p.copy_(value)
                for key, tensor in self.optimizer.state.get(p, {}).items():
                    if not isinstance(tensor, torch.Tensor):
                        continue
                    if state is None:
                        tensor.zero_()
                    else:
                        tensor.copy_(state[key])
            self._lr.copy_(saved["lr"])
            if self._lr_opt is not None:
                self._lr_opt.copy_(saved["lr_opt"])
            self._acc.copy_(saved["acc"])
        torch.set_rng_state(saved["rng"])
        if saved["cuda_rng"] is not None:
            torch.cuda.set_rng_state(saved["cuda_rng"], self._device)

    def _capture_graph(self, step: Callable[[], Any], undo: Callable[[], None]) -> tuple[torch.cuda.CUDAGraph, Any]:
        """torch's recipe: `step` warmed up on a side stream, `undo` of what the warm-up did, then one call
        captured; returns the graph and that call's result. A failure (a host sync or an op no graph holds)
        is raised after `undo` has run, and :func:`cuda_graph_capture` has left nothing of the capture
        behind (stream, allocator pool, generator), so the caller can stay eager."""
        try:
            side = torch.cuda.Stream(device=self._device)
            side.wait_stream(torch.cuda.current_stream(self._device))
            with torch.cuda.stream(side):
                for _ in range(self.GRAPH_WARMUP_STEPS):
                    step()
            torch.cuda.current_stream(self._device).wait_stream(side)
            undo()
            graph = torch.cuda.CUDAGraph()
            with cuda_graph_capture(graph, self._device):
                result = step()
            return graph, result
        except Exception:
            torch.cuda.synchronize(self._device)
            undo()
            raise

    def _capture(self, first: torch.Tensor) -> None:
        """Capture one mini-batch step in a CUDA graph (warm-up on a side stream first, undone). The step
        is captured without its unused action draw when the actor's sample is :meth:`_stochastic_forward`'s
        own draw, whose offset step is measured here; any other actor's sample stays in the graph."""
        self._idx.copy_(first)
        saved = self.snapshot()
        draw = not _plain_gaussian_mlp(self.actor)
        self._draw_offset = 0 if draw else self._measure_draw_offset()

        def undo() -> None:
            self.restore(saved)
            self.optimizer.zero_grad(set_to_none=True)  # backward allocates the grads in the graph's pool

        try:
            self._graph, _ = self._capture_graph(lambda: self._step(self._idx, draw), undo)
        except Exception as error:  # a sync or an unsupported op in the step: keep the eager sync-free path
            self._graph = None
            self.cuda_graph = False
            warnings.warn(f"FastPPO: CUDA-graph capture of the PPO mini-batch step failed ({error}); "
                          f"running the eager sync-free update instead", RuntimeWarning, stacklevel=2)

    def _measure_draw_offset(self) -> int:
        """How far one mini-batch step's action draw (``normal_`` of a [mini-batch, actions] tensor)
        advances the CUDA generator: Philox's offset step depends on the tensor's size and the device,
        not on the values. The generator is put back."""
        generator = _cuda_generator()
        before = generator.get_offset()
        torch.empty(self._idx.shape[0], self._data["actions"].shape[1], device=self._device).normal_()
        step = generator.get_offset() - before
        generator.set_offset(before)
        return step

    # ------------------------------------------------------------------ checkpoints
    def save(self) -> dict:
        """rsl_rl's format: the optimiser's learning rate a float and its step counts on the CPU
        (not capturable), so stock PPO loads it as one of its own."""
        saved = super().save()
        if self._lr_opt is not None:
            sd = saved["optimizer_state_dict"]
            sd["param_groups"] = [{**g, "lr": self._lr_value, "capturable": False} for g in sd["param_groups"]]
            sd["state"] = {k: {n: (v.cpu() if n == "step" else v) for n, v in s.items()}
                           for k, s in sd["state"].items()}
        return saved

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        """rsl_rl's load, then the optimiser set up again (its state tensors are new: recapture)."""
        result = super().load(loaded_dict, load_cfg, strict)  # its learning_rate assignment sets ours
        self._graph = self._act_graph = None
        self.buffers_version += 1
        if self._lr_opt is not None:
            self._configure_optimizer()
        return result


class GroupUpdate:
    """The PPO updates of several learners in one process (the seeds of :func:`hexwarp.rl.runner.learn_together`).

    FastPPO learners on one CUDA device with one mini-batch plan update as one CUDA graph per mini-batch
    that holds every learner's step as a branch on a stream of its own: one launch, and the GPU runs the
    steps side by side. Each learner's numbers and the RNG stream are those of the updates one after the
    other: the permutations are drawn in the same order, each followed by the offset step of its learner's
    left-out action draws. Anything else (one learner, a CPU, rsl_rl's update, ``overlap_updates`` off, a
    capture that fails) updates the learners in turn.
    """

    def __init__(self, algs: Sequence[PPO]) -> None:
        self.algs = list(algs)
        self.graphed = _group_graphable(self.algs)
        self._graph: torch.cuda.CUDAGraph | None = None
        self._versions: tuple[int, ...] | None = None

    def update(self) -> list[dict[str, float]]:
        """Every learner's update; returns each one's mean losses (one host read per learner, at the end)."""
        return self.finish(self.launch())

    def launch(self) -> list[torch.Tensor | dict[str, float]]:
        """Every learner's update queued on the device, their losses not read yet: :meth:`finish` reads them.
        A learner that cannot defer its read (rsl_rl's update) is updated whole here and gives its losses."""
        if not self.graphed:
            return [alg.launch_update() if isinstance(alg, FastPPO) and alg.fast else alg.update()
                    for alg in self.algs]
        lead = self.algs[0]
        with lead._precision(), lead._on_device():
            generator = _cuda_generator()
            plans = []
            for alg in self.algs:
                plans.append(alg._begin_update())
                if alg._draw_offset is None:
                    alg._draw_offset = alg._measure_draw_offset()
                generator.set_offset(generator.get_offset() + len(plans[-1]) * alg._draw_offset)  # its draws
            versions = tuple(alg.buffers_version for alg in self.algs)
            if self._graph is None or versions != self._versions:
                self._capture([plan[0] for plan in plans])
                self._versions = versions
            for batches in zip(*plans, strict=True):
                if self._graph is None:  # the capture failed: this update eagerly, the next ones in turn
                    for alg, batch in zip(self.algs, batches):
                        alg._step(batch, draw=False)
                    continue
                for alg, batch in zip(self.algs, batches):
                    alg._idx.copy_(batch)
                self._graph.replay()
            return [alg._end_update() for alg in self.algs]

    def finish(self, launched: Sequence[torch.Tensor | dict[str, float]]) -> list[dict[str, float]]:
        """Each learner's mean losses from :meth:`launch`'s result (the update's one host read per learner)."""
        return [alg._mean_losses(sums) if isinstance(sums, torch.Tensor) else sums
                for alg, sums in zip(self.algs, launched)]

    def _capture(self, first: list[torch.Tensor]) -> None:
        """One mini-batch step of every learner, each forked onto a stream of its own and joined again,
        captured as one graph (warmed up and undone first, as :meth:`FastPPO._capture_graph` does)."""
        lead = self.algs[0]
        for alg, batch in zip(self.algs, first):
            alg._idx.copy_(batch)
        saved = [alg.snapshot() for alg in self.algs]
        streams = [torch.cuda.Stream(device=lead._device) for _ in self.algs]

        def step() -> None:
            here = torch.cuda.current_stream(lead._device)
            forked = []
            try:
                for alg, stream in zip(self.algs, streams):
                    stream.wait_stream(here)
                    forked.append(stream)
                    with torch.cuda.stream(stream):
                        alg._step(alg._idx, draw=False)
            finally:  # a branch that raised mid-capture is joined too: an unjoined fork would leave its stream,
                # which torch's pool hands out again, capturing, and a later capture there aborts the process
                for stream in forked:
                    with contextlib.suppress(RuntimeError):
                        here.wait_stream(stream)

        def undo() -> None:
            for alg, state in zip(self.algs, saved):
                alg.restore(state)
                alg.optimizer.zero_grad(set_to_none=True)

        try:
            self._graph, _ = lead._capture_graph(step, undo)
        except Exception as error:
            self._graph = None
            self.graphed = False
            warnings.warn(f"FastPPO: CUDA-graph capture of the {len(self.algs)} learners' mini-batch steps failed "
                          f"({error}); updating them in turn instead", RuntimeWarning, stacklevel=3)


def _group_graphable(algs: Sequence[PPO]) -> bool:
    """Two or more FastPPO learners whose steps can share one graph: each :attr:`FastPPO.overlappable`, on
    one device, with one matrix-product precision and one count of epochs and mini-batches."""
    if len(algs) < 2 or not all(isinstance(alg, FastPPO) and alg.overlappable for alg in algs):
        return False
    first = algs[0]
    return all(alg._device == first._device and alg.matmul_precision == first.matmul_precision
               and alg.num_learning_epochs == first.num_learning_epochs
               and alg.num_mini_batches == first.num_mini_batches for alg in algs[1:])


def _cuda_generator() -> torch.Generator:
    """The current CUDA device's default generator (the one rsl_rl's draws use)."""
    return torch.cuda.default_generators[torch.cuda.current_device()]


def _plain_gaussian_mlp(model: nn.Module) -> bool:
    """An MLPModel with a Gaussian output: what :meth:`FastPPO.policy_outputs` reproduces exactly."""
    return type(model) is MLPModel and type(getattr(model, "distribution", None)) is GaussianDistribution


def update_normalization(model: nn.Module, obs: TensorDict) -> None:
    """rsl_rl's `EmpiricalNormalization.update`, in place and without its host-to-device count copy.

    In place keeps the std's address (rsl_rl reassigns it each update), which a captured graph reads.
    Distributed training or an `until` limit runs rsl_rl's own update (then copied back in place).
    """
    if not getattr(model, "obs_normalization", False):
        return
    norm = model.obs_normalizer
    if type(norm) is not EmpiricalNormalization or norm.until is not None or torch.distributed.is_initialized():
        std = norm._std
        model.update_normalization(obs)
        if norm._std is not std:
            std.copy_(norm._std)
            norm._std = std
        return
    if not norm.training:
        return
    x = torch.cat([obs[group] for group in model.obs_groups], dim=-1)
    count_x = torch.full_like(norm.count, x.shape[0])
    var_x = torch.var(x, dim=0, unbiased=False, keepdim=True)
    mean_x = torch.mean(x, dim=0, keepdim=True)
    norm.count += count_x
    rate = count_x / norm.count
    delta_mean = mean_x - norm._mean
    norm._mean += rate * delta_mean
    norm._var += rate * (var_x - norm._var + delta_mean * (mean_x - norm._mean))
    torch.sqrt(norm._var, out=norm._std)
