"""FastPPO's update is rsl_rl's PPO update: from identical copies and a fixed seed, the same losses,
adaptive learning rate, weights, Adam state, normaliser statistics and RNG stream (so the next
rollout is the same too), on CPU where it runs the eager sync-free path. The CUDA set-up's parts
that run on a CPU are checked here too: Adam reading a tensor learning rate, no operator that reads
back to the host, memory a captured step reads staying in place, the capture's warm-up undone
exactly. Checkpoints stay in rsl_rl's format and keep the learning rate."""

from __future__ import annotations

import copy

import pytest
import torch
from rsl_rl.algorithms import PPO
from rsl_rl.models import MLPModel
from rsl_rl.storage import RolloutStorage
from tensordict import TensorDict
from torch.utils._python_dispatch import TorchDispatchMode

from hexwarp.envs.hexapod_env import HexapodEnv
from hexwarp.rl import runner as hexwarp_runner
from hexwarp.rl.ppo import FastPPO, GroupUpdate
from hexwarp.tasks import resolve_task

torch.set_num_threads(1)
N, T, A = 24, 8, 3  # envs, steps per env, actions
OBS = {"policy": 7, "critic": 11}
GROUPS = {"actor": ["policy"], "critic": ["critic"]}


def _obs(gen: torch.Generator) -> TensorDict:
    return TensorDict({k: 2.0 * torch.randn(N, d, generator=gen) + 0.5 for k, d in OBS.items()}, batch_size=[N])


def _make(cls: type[PPO], model_seed: int = 0, device: str = "cpu", **kwargs) -> PPO:
    torch.manual_seed(model_seed)
    obs = _obs(torch.Generator().manual_seed(0)).to(device)
    actor = MLPModel(obs, GROUPS, "actor", A, hidden_dims=[32, 16], obs_normalization=True,
                     distribution_cfg={"class_name": "GaussianDistribution", "init_std": 1.0, "std_type": "scalar"})
    critic = MLPModel(obs, GROUPS, "critic", 1, hidden_dims=[32, 16], obs_normalization=True)
    storage = RolloutStorage("rl", N, T, obs, [A], device)
    cfg = {"num_learning_epochs": 3, "num_mini_batches": 4, "learning_rate": 1e-3, "desired_kl": 0.01, **kwargs}
    return cls(actor, critic, storage, device=device, **cfg)


def _rollout(alg: PPO, data_seed: int) -> None:
    """T steps of random observations, rewards, dones and time-outs (independent of the global RNG,
    which drives the policy's action samples and the mini-batch permutation)."""
    gen = torch.Generator().manual_seed(data_seed)
    obs = _obs(gen).to(alg.device)
    with torch.inference_mode():
        for _ in range(T):
            alg.act(obs)
            obs = _obs(gen).to(alg.device)
            rewards = torch.randn(N, generator=gen).to(alg.device)
            dones = (torch.rand(N, generator=gen) < 0.15).float().to(alg.device)
            extras = {"time_outs": (torch.rand(N, generator=gen) < 0.05).float().to(alg.device)}
            alg.process_env_step(obs, rewards, dones, extras)
        alg.compute_returns(obs)


def _train(alg: PPO, iterations: int, seed: int = 7, before_update=None) -> list[dict]:
    torch.manual_seed(seed)
    out = []
    for it in range(iterations):
        _rollout(alg, data_seed=100 + it)
        if before_update is not None:
            before_update(alg)
        losses = alg.update()
        out.append({**losses, "lr": alg.learning_rate})
    return out


def _tensors(alg: PPO) -> dict[str, torch.Tensor]:
    out = {f"actor/{k}": v for k, v in alg.actor.state_dict().items()}
    out.update({f"critic/{k}": v for k, v in alg.critic.state_dict().items()})
    for i, state in alg.optimizer.state_dict()["state"].items():
        out.update({f"adam/{i}/{k}": torch.as_tensor(v) for k, v in state.items()})
    out["rng"] = torch.get_rng_state()
    if torch.device(alg.device).type == "cuda":
        out["cuda_rng"] = torch.cuda.get_rng_state(alg.device)
    return out


def _assert_same(stock: PPO, fast: PPO, stock_log: list[dict], fast_log: list[dict]) -> None:
    for it, (s, f) in enumerate(zip(stock_log, fast_log)):
        assert s.keys() == f.keys()
        assert f["lr"] == s["lr"], f"iteration {it}: lr {f['lr']} vs {s['lr']}"  # the same float64 arithmetic
        for key in s:
            assert f[key] == pytest.approx(s[key], rel=1e-6, abs=1e-9), f"iteration {it}: {key} {f[key]} vs {s[key]}"
    ts, tf = _tensors(stock), _tensors(fast)
    assert ts.keys() == tf.keys()
    for key in ts:
        torch.testing.assert_close(tf[key], ts[key], rtol=1e-6, atol=1e-7, msg=lambda m: f"{key}: {m}")
    assert [g["lr"] for g in fast.optimizer.param_groups] == [g["lr"] for g in stock.optimizer.param_groups]


@pytest.mark.parametrize("kwargs, direction", [
    ({}, None),
    ({"desired_kl": 1e-7, "learning_rate": 3e-5}, "down"),   # KL far above: /1.5 per mini-batch to the 1e-5 floor
    ({"desired_kl": 0.9, "learning_rate": 4e-3}, "up"),      # KL far below: x1.5 per mini-batch to the 1e-2 cap
    ({"schedule": "fixed", "use_clipped_value_loss": False, "normalize_advantage_per_mini_batch": True}, "fixed"),
])
def test_fast_update_matches_rsl_rl(kwargs, direction):
    stock, fast = _make(PPO, **kwargs), _make(FastPPO, **kwargs)
    assert fast.fast and not fast.cuda_graph  # the eager sync-free path on CPU
    stock_log, fast_log = _train(stock, 3), _train(fast, 3)
    _assert_same(stock, fast, stock_log, fast_log)
    lrs = [row["lr"] for row in stock_log]
    if direction == "down":
        assert lrs[-1] == 1e-5
    elif direction == "up":
        assert lrs[-1] == 1e-2
    elif direction == "fixed":
        assert lrs == [1e-3] * 3
    else:
        assert len(set(lrs)) > 1 and all(1e-5 <= lr <= 1e-2 for lr in lrs)  # the schedule moved


@pytest.mark.parametrize("after_updates", [0, 1])
def test_undone_warm_up_leaves_the_update_unchanged(after_updates):
    """A CUDA-graph capture first runs mini-batch steps (torch's warm-up) and undoes them; undone,
    the update is the one that never warmed up: weights, Adam state (new or not), lr and RNG."""
    calls = []

    def warm_up_and_undo(alg: FastPPO) -> None:
        if len(calls) == after_updates:
            mini_batch = N * T // alg.num_mini_batches
            alg._stage(mini_batch)
            saved = alg.snapshot()
            perm = torch.randperm(N * T)
            for i in range(FastPPO.GRAPH_WARMUP_STEPS):
                alg._step(perm[i * mini_batch:(i + 1) * mini_batch])
            assert not torch.equal(alg.actor.mlp[0].weight, saved["params"][0])  # it did train
            alg.restore(saved)
        calls.append(1)

    stock, fast = _make(PPO, desired_kl=1e-3), _make(FastPPO, desired_kl=1e-3)
    stock_log = _train(stock, 2)
    fast_log = _train(fast, 2, before_update=warm_up_and_undo)
    _assert_same(stock, fast, stock_log, fast_log)


def test_checkpoints_are_rsl_rl_checkpoints():
    """Either class resumes the other's checkpoint and then trains as if it had never stopped."""
    reference = _make(PPO, desired_kl=1e-3)
    log = _train(reference, 2)
    for first, second in ((PPO, FastPPO), (FastPPO, PPO), (FastPPO, FastPPO)):
        a = _make(first, desired_kl=1e-3)
        _train(a, 1)
        saved = a.save()
        rng = torch.get_rng_state()
        b = _make(second, model_seed=1, learning_rate=5e-4, desired_kl=1e-3)  # other weights, other lr
        b.load(saved, None, True)
        assert b.learning_rate == a.learning_rate == b.optimizer.param_groups[0]["lr"]
        torch.set_rng_state(rng)
        _rollout(b, data_seed=101)
        assert b.update()["value"] == pytest.approx(log[1]["value"], rel=1e-6)
        assert b.learning_rate == pytest.approx(log[1]["lr"], rel=1e-12)
        torch.testing.assert_close(_tensors(b)["actor/mlp.0.weight"], _tensors(reference)["actor/mlp.0.weight"])


@pytest.fixture
def capturable_adam_on_cpu(monkeypatch):
    """torch's capturable Adam (the CUDA path: a tensor learning rate, step counts on the device)
    refuses the CPU only by a device list; with the CPU on it, its maths runs here."""
    import torch.optim.adam as adam

    monkeypatch.setattr(adam, "_get_capturable_supported_devices", lambda supports_xla=True: ["cuda", "cpu"])


@pytest.mark.parametrize("foreach", [False, True])
def test_device_learning_rate_path_matches_rsl_rl(capturable_adam_on_cpu, foreach):
    """The optimiser set-up CUDA uses: Adam reads the learning rate from a tensor the update writes
    on the device. The same numbers as rsl_rl within float tolerance (Adam's capturable arithmetic
    rounds differently), and its checkpoints are stock ones: FastPPO resumes them exactly, rsl_rl's
    PPO within float tolerance (its Adam arithmetic)."""
    stock, fast = _make(PPO, desired_kl=1e-3), _make(FastPPO, desired_kl=1e-3, capturable=True)
    for group in fast.optimizer.param_groups:
        assert group["capturable"] and isinstance(group["lr"], torch.Tensor)
        group["foreach"] = foreach  # the multi-tensor kernels CUDA picks, or the per-tensor ones
    stock_log, fast_log = _train(stock, 3), _train(fast, 3)
    assert [r["lr"] for r in fast_log] == [r["lr"] for r in stock_log]
    assert len({r["lr"] for r in stock_log}) > 1
    for s, f in zip(stock_log, fast_log):
        assert f == pytest.approx(s, rel=1e-4, abs=1e-6)
    ts, tf = _tensors(stock), _tensors(fast)
    for key in ts:
        torch.testing.assert_close(tf[key], ts[key], rtol=1e-4, atol=1e-6, msg=lambda m: f"{key}: {m}")
    saved = copy.deepcopy(fast.save())  # state_dict()s alias the live tensors, as torch.save would not
    groups = saved["optimizer_state_dict"]["param_groups"]
    assert all(g["lr"] == fast.learning_rate and type(g["lr"]) is float and not g["capturable"] for g in groups)
    assert fast.optimizer.param_groups[0]["lr"] is fast._lr_opt  # the live optimiser is untouched
    rng = torch.get_rng_state()
    _rollout(fast, data_seed=200)  # the uninterrupted run's next iteration
    fast.update()
    after = _tensors(fast)
    for cls, kwargs, tol in ((FastPPO, {"capturable": True}, 0.0), (PPO, {}, 1e-5)):
        resumed = _make(cls, model_seed=1, learning_rate=5e-4, desired_kl=1e-3, **kwargs)
        resumed.load(copy.deepcopy(saved), None, True)  # Adam.load_state_dict aliases what it is given
        assert resumed.learning_rate == groups[0]["lr"]
        if cls is FastPPO:
            assert resumed.optimizer.param_groups[0]["lr"] is resumed._lr_opt
            assert all(g["capturable"] for g in resumed.optimizer.param_groups)
        torch.set_rng_state(rng)
        _rollout(resumed, data_seed=200)
        resumed.update()
        got = _tensors(resumed)
        for key in after:
            torch.testing.assert_close(got[key], after[key], rtol=tol, atol=tol,
                                       msg=lambda m: f"{cls.__name__} {key}: {m}")
    # setting the learning rate reaches the tensor Adam reads
    fast.learning_rate = 2.5e-4
    assert float(fast._lr_opt) == pytest.approx(2.5e-4, rel=1e-7) and float(fast._lr) == 2.5e-4


def test_what_a_captured_step_reads_stays_in_place(capturable_adam_on_cpu):
    """A CUDA graph replays reads and writes at the addresses it was captured with: the staged
    rollout, the index buffer, weights, normaliser statistics (rsl_rl reallocates the std each
    update), Adam's state, the learning-rate tensors and the loss sums must stay where they were."""
    fast = _make(FastPPO, capturable=True)

    def addresses() -> dict[str, int]:
        out = {f"model/{k}": v.data_ptr() for m in (fast.actor, fast.critic) for k, v in m.state_dict().items()}
        out.update({f"adam/{id(p)}/{k}": v.data_ptr() for p, st in fast.optimizer.state.items() for k, v in st.items()})
        out.update({f"data/{k}": v.data_ptr() for k, v in fast._data.items() if isinstance(v, torch.Tensor)})
        out.update(idx=fast._idx.data_ptr(), lr=fast._lr.data_ptr(), lr_opt=fast._lr_opt.data_ptr(),
                   acc=fast._acc.data_ptr())
        return out

    _train(fast, 1)
    before = addresses()
    _train(fast, 2, seed=8)
    assert addresses() == before


class _HostReads(TorchDispatchMode):
    """Counts the operators that make the host wait for a device's result (.item(), bool(), nonzero),
    and those that do so inside their kernel: torch.normal with a tensor std checks std >= 0 with a
    host read, which no CUDA graph can hold (it broke every capture of the PPO step on a GPU)."""

    OPS = {"_local_scalar_dense", "is_nonzero", "nonzero", "equal", "item"}
    READING_OVERLOADS = {"aten::normal.Tensor_Tensor", "aten::normal.float_Tensor",
                         "aten::normal.Tensor_Tensor_out", "aten::normal.float_Tensor_out"}

    def __init__(self) -> None:
        super().__init__()
        self.count = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        self.count += func.overloadpacket.__name__ in self.OPS or func.name() in self.READING_OVERLOADS
        return func(*args, **(kwargs or {}))


def test_update_reads_nothing_back_but_its_result(capturable_adam_on_cpu):
    """With the optimiser set up as on CUDA, the whole update runs no operator that reads a value
    back to the host (its one read, the final `tolist` of losses and learning rate, is no operator);
    rsl_rl's reads hundreds (the KL test, .item() of losses, Adam's step counts)."""
    counts = {}
    for name, alg in (("stock", _make(PPO)), ("fast", _make(FastPPO, capturable=True))):
        torch.manual_seed(0)
        _rollout(alg, data_seed=1)
        with _HostReads() as reads:
            alg.update()
        counts[name] = reads.count
    assert counts["fast"] == 0 and counts["stock"] > 100, counts


def test_a_group_on_a_cpu_updates_in_turn():
    """On a CPU (and wherever the steps cannot share a graph) a GroupUpdate is each learner's update in
    turn: the same losses, weights and RNG."""
    together = [_make(FastPPO), _make(PPO, model_seed=1)]
    in_turn = [_make(FastPPO), _make(PPO, model_seed=1)]
    group = GroupUpdate(together)
    assert not group.graphed
    torch.manual_seed(7)
    logs = []
    for it in range(2):
        for k, alg in enumerate(together):
            _rollout(alg, data_seed=100 * k + it)
        logs.append(group.update())
    torch.manual_seed(7)
    reference = []
    for it in range(2):
        for k, alg in enumerate(in_turn):
            _rollout(alg, data_seed=100 * k + it)
        reference.append([alg.update() for alg in in_turn])
    assert logs == reference
    for a, b in zip(together, in_turn):
        ta, tb = _tensors(a), _tensors(b)
        assert all(torch.equal(ta[k], tb[k]) for k in ta)


def test_learning_rate_setter_reaches_the_optimiser():
    fast = _make(FastPPO)
    fast.learning_rate = 2.5e-4
    assert fast.learning_rate == 2.5e-4 and float(fast._lr) == 2.5e-4
    assert all(g["lr"] == 2.5e-4 for g in fast.optimizer.param_groups)


def _runner(fast_update: bool) -> hexwarp_runner.HexwarpRunner:
    task = resolve_task("hexapod_flat", num_envs=2, seed=5, agent_overrides={"fast_update": fast_update,
                                                                             "num_steps_per_env": 4})
    torch.manual_seed(5)
    return hexwarp_runner.HexwarpRunner(HexapodEnv(task.env, device="cpu"), task.train.rsl_rl_dict(), device="cpu")


def test_runner_uses_fast_update_by_default_and_trains_the_same(tmp_path):
    fast, stock = _runner(True), _runner(False)
    assert type(fast.alg) is FastPPO and type(stock.alg) is PPO
    assert resolve_task("hexapod_flat").train.fast_update
    torch.manual_seed(11)
    fast.learn(2)
    torch.manual_seed(11)
    stock.learn(2)
    assert fast.alg.learning_rate == stock.alg.learning_rate
    for (name, a), b in zip(fast.alg.actor.state_dict().items(), stock.alg.actor.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-7, msg=lambda m: f"{name}: {m}")
    # the runner's checkpoint keeps the learning rate and restores it into the optimiser
    fast.alg.learning_rate = 3.3e-4
    path = tmp_path / "model.pt"
    fast.save(str(path))
    assert torch.load(path, weights_only=False)["infos"]["hexwarp"]["learning_rate"] == 3.3e-4
    resumed = _runner(True)
    resumed.load(str(path))
    assert resumed.alg.learning_rate == 3.3e-4
    assert [g["lr"] for g in resumed.alg.optimizer.param_groups] == [3.3e-4]


def test_policy_outputs_are_rsl_rl_act():
    """What the rollout's CUDA graph records (FastPPO.policy_outputs) is rsl_rl's act bit for bit on a
    CPU: the same sample from the same draws, values, log-probabilities and distribution parameters,
    and the RNG left where act leaves it."""
    stock, fast = _make(PPO), _make(FastPPO)
    obs = _obs(torch.Generator().manual_seed(5))
    with torch.inference_mode():
        torch.manual_seed(3)
        actions = stock.act(obs)
        t = stock.transition
        expected = (actions, t.values, t.actions_log_prob, *t.distribution_params)
        rng = torch.get_rng_state()
        torch.manual_seed(3)
        got = fast.policy_outputs(obs)
    assert len(got) == len(expected)
    for name, g, e in zip(("actions", "values", "log_prob", "mean", "std"), got, expected):
        assert g.shape == e.shape and torch.equal(g, e), name
    assert torch.equal(torch.get_rng_state(), rng)
    assert not fast.cuda_graph_act  # on a CPU act is rsl_rl's own


def test_fast_update_option_is_validated():
    with pytest.raises(Exception, match="fast_update"):
        resolve_task("hexapod_flat", agent_overrides={"fast_update": 1})


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("kwargs", [{"desired_kl": 1e-7, "learning_rate": 3e-5},
                                    {"desired_kl": 0.9, "learning_rate": 4e-3}, {"schedule": "fixed"}, {}])
def test_cuda_graph_update_matches_rsl_rl(kwargs):
    """On CUDA: the captured step replayed per mini-batch gives its eager twin's numbers (the same
    kernels and random draws), and rsl_rl's within float tolerance where the adaptive schedule is
    far from a threshold (Adam's capturable arithmetic rounds differently; a KL next to one may
    tip the other way)."""
    import warnings

    device = "cuda"
    stock = _make(PPO, device=device, **kwargs)
    graphed = _make(FastPPO, device=device, **kwargs)
    eager = _make(FastPPO, device=device, cuda_graph=False, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # a failed capture warns
        logs = {name: _train(alg, 3) for name, alg in (("stock", stock), ("graphed", graphed), ("eager", eager))}
    assert graphed._graph is not None and eager._graph is None
    pairs = [("eager", eager, 1e-5)] + ([("stock", stock, 1e-4)] if kwargs else [])
    for name, other, tol in pairs:
        assert [r["lr"] for r in logs["graphed"]] == [r["lr"] for r in logs[name]]
        for a, b in zip(logs["graphed"], logs[name]):
            assert a == pytest.approx(b, rel=tol, abs=tol)
        ta, tb = _tensors(graphed), _tensors(other)
        for key in tb:
            torch.testing.assert_close(ta[key].cpu(), tb[key].cpu(), rtol=tol, atol=tol,
                                       msg=lambda m: f"graphed vs {name} {key}: {m}")


def test_matmul_precision_is_validated_and_named_alike():
    from hexwarp import tasks
    from hexwarp.rl import ppo

    assert tasks.MATMUL_PRECISIONS == ppo.MATMUL_PRECISIONS
    with pytest.raises(ValueError, match=r"matmul_precision.*'fp16'.*ieee.*tf32"):
        resolve_task("hexapod_flat", agent_overrides={"matmul_precision": "fp16"})
    with pytest.raises(ValueError, match=r"matmul_precision = 'tf32' needs train.fast_update"):
        resolve_task("hexapod_flat", agent_overrides={"matmul_precision": "tf32", "fast_update": False})
    with pytest.raises(ValueError, match="matmul_precision"):
        _make(FastPPO, matmul_precision="bf16")
    algorithm = resolve_task("hexapod_flat", agent_overrides={"matmul_precision": "tf32"}).train.rsl_rl_dict()
    assert algorithm["algorithm"]["matmul_precision"] == "tf32"


def test_cuda_matmul_precision_is_scoped_to_its_block():
    """PPO's precision must not leak into the env's torch code: restored after the block, also after an error."""
    from hexwarp.rl.ppo import cuda_matmul_precision

    matmul = torch.backends.cuda.matmul
    before = matmul.fp32_precision
    with cuda_matmul_precision("tf32"):
        assert matmul.fp32_precision == "tf32"
    assert matmul.fp32_precision == before
    with pytest.raises(RuntimeError, match="inside"):
        with cuda_matmul_precision("tf32"):
            raise RuntimeError("inside")
    assert matmul.fp32_precision == before
    with pytest.raises(ValueError, match="'fp8'"):
        with cuda_matmul_precision("fp8"):
            pass


def test_tf32_changes_nothing_on_a_cpu():
    """TF32 is a CUDA setting: a CPU update with it is the float32 update, bit for bit."""
    ieee, tf32 = _make(FastPPO), _make(FastPPO, matmul_precision="tf32")
    ieee_log, tf32_log = _train(ieee, 2), _train(tf32, 2)
    assert ieee_log == tf32_log
    for key, value in _tensors(ieee).items():
        assert torch.equal(_tensors(tf32)[key], value), key
