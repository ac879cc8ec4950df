"""On CUDA, FastPPO's CUDA-graph update is rsl_rl's PPO update: from identical copies and a fixed
seed, the same losses, adaptive learning rate and weights, and a rollout after it samples the same
actions (the graph leaves the generator where stock PPO's draws leave it); several learners' steps in one
graph (GroupUpdate) are their updates in turn, to the bit. Skipped without CUDA; the eager sync-free path
is checked against rsl_rl on every device by tests/rl/test_ppo_update.py."""

from __future__ import annotations

import pytest
import torch
from rsl_rl.algorithms import PPO
from rsl_rl.models import MLPModel
from rsl_rl.storage import RolloutStorage
from tensordict import TensorDict

from hexwarp.rl.ppo import FastPPO, GroupUpdate

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="the CUDA-graph update needs CUDA")
DEVICE = "cuda:0"
N, T, A = 256, 8, 6
OBS = {"policy": 13, "critic": 17}
GROUPS = {"actor": ["policy"], "critic": ["critic"]}


def _obs(gen: torch.Generator) -> TensorDict:
    return TensorDict({k: 2.0 * torch.randn(N, d, generator=gen, device=DEVICE) + 0.5 for k, d in OBS.items()},
                      batch_size=[N], device=DEVICE)


def _make(cls: type[PPO], **kwargs) -> PPO:
    torch.manual_seed(0)
    obs = _obs(torch.Generator(device=DEVICE).manual_seed(0))
    actor = MLPModel(obs, GROUPS, "actor", A, hidden_dims=[64, 32], obs_normalization=True,
                     distribution_cfg={"class_name": "GaussianDistribution", "init_std": 1.0, "std_type": "scalar"})
    critic = MLPModel(obs, GROUPS, "critic", 1, hidden_dims=[64, 32], obs_normalization=True)
    storage = RolloutStorage("rl", N, T, obs, [A], DEVICE)
    cfg = {"num_learning_epochs": 3, "num_mini_batches": 4, "learning_rate": 1e-3, "desired_kl": 0.01, **kwargs}
    return cls(actor.to(DEVICE), critic.to(DEVICE), storage, device=DEVICE, **cfg)


def _rollout(alg: PPO, gen: torch.Generator) -> None:
    obs = _obs(gen)
    with torch.inference_mode():
        for _ in range(T):
            alg.act(obs)
            obs = _obs(gen)
            dones = (torch.rand(N, generator=gen, device=DEVICE) < 0.15).float()
            extras = {"time_outs": (torch.rand(N, generator=gen, device=DEVICE) < 0.05).float()}
            alg.process_env_step(obs, torch.randn(N, generator=gen, device=DEVICE), dones, extras)
        alg.compute_returns(obs)


def _train(alg: PPO, iterations: int) -> tuple[list[dict], torch.Tensor]:
    """`iterations` rollouts + updates, then the actions one more rollout step samples."""
    torch.manual_seed(7)
    log = []
    for it in range(iterations):
        _rollout(alg, torch.Generator(device=DEVICE).manual_seed(100 + it))
        log.append({**alg.update(), "lr": alg.learning_rate})
    with torch.inference_mode():
        next_actions = alg.act(_obs(torch.Generator(device=DEVICE).manual_seed(999))).clone()
    return log, next_actions


@pytest.mark.parametrize("kwargs", [{}, {"desired_kl": 1e-7}, {"schedule": "fixed"}])
def test_cuda_graph_update_matches_rsl_rl(kwargs):
    stock, fast = _make(PPO, **kwargs), _make(FastPPO, **kwargs)
    assert fast.cuda_graph
    stock_log, stock_next = _train(stock, 3)
    with _no_warning():
        fast_log, fast_next = _train(fast, 3)
    assert fast._graph is not None, "the update did not run as a CUDA graph"
    assert fast._act_graph is not None, "the rollout's policy inference did not run as a CUDA graph"
    for s, f in zip(stock_log, fast_log):
        assert f["lr"] == pytest.approx(s["lr"], rel=1e-6)
        for key in ("value", "surrogate", "entropy"):
            assert f[key] == pytest.approx(s[key], rel=1e-4, abs=1e-6), (key, f[key], s[key])
    for (name, ps), pf in zip(stock.actor.state_dict().items(), fast.actor.state_dict().values()):
        torch.testing.assert_close(pf, ps, rtol=1e-4, atol=1e-5, msg=lambda m: f"actor {name}: {m}")
    for (name, ps), pf in zip(stock.critic.state_dict().items(), fast.critic.state_dict().values()):
        torch.testing.assert_close(pf, ps, rtol=1e-4, atol=1e-5, msg=lambda m: f"critic {name}: {m}")
    torch.testing.assert_close(fast_next, stock_next, rtol=1e-4, atol=1e-4)  # the same RNG stream


def test_the_graph_advances_the_rng_as_rsl_rls_update_draws():
    """The graph leaves the unused action draw out and moves the generator on by its offset step: after
    an update the CUDA generator is where stock PPO's leaves it, to the bit."""
    after = []
    for alg in (_make(PPO), _make(FastPPO)):
        _rollout(alg, torch.Generator(device=DEVICE).manual_seed(5))
        torch.manual_seed(21)
        alg.update()
        after.append(torch.cuda.get_rng_state(DEVICE))
    assert alg._graph is not None and alg._draw_offset > 0
    assert torch.equal(after[0], after[1])


def _train_group(make_algs, side_by_side: bool, iterations: int = 3) -> tuple:
    algs = make_algs()
    group = GroupUpdate(algs)
    assert group.graphed
    torch.manual_seed(7)
    log = []
    for it in range(iterations):
        for k, alg in enumerate(algs):
            _rollout(alg, torch.Generator(device=DEVICE).manual_seed(100 * k + it))
        log.append(group.update() if side_by_side else [alg.update() for alg in algs])
    torch.cuda.synchronize()
    weights = [torch.cat([p.detach().flatten() for p in (*alg.actor.parameters(), *alg.critic.parameters())])
               for alg in algs]
    return log, weights, [alg.learning_rate for alg in algs], torch.cuda.get_rng_state(DEVICE), group


def _three_learners() -> list[FastPPO]:
    return [_make(FastPPO), _make(FastPPO, desired_kl=1e-7), _make(FastPPO, schedule="fixed")]


def test_a_group_graph_is_the_updates_one_after_the_other():
    """Three learners' steps in one graph per mini-batch (as the seeds of one process update) give every
    learner the losses, learning rate and weights, and the generator the state, of the same updates in turn."""
    log0, w0, lr0, rng0, _ = _train_group(_three_learners, side_by_side=False)
    with _no_warning():
        log1, w1, lr1, rng1, group = _train_group(_three_learners, side_by_side=True)
    assert group._graph is not None and group.graphed
    assert log1 == log0 and lr1 == lr0 and torch.equal(rng1, rng0)
    assert all(torch.equal(a, b) for a, b in zip(w0, w1))
    assert not torch.equal(w0[0], w0[1])  # the learners did train differently


def test_a_failed_group_capture_updates_in_turn_with_the_same_numbers(monkeypatch):
    step = FastPPO._step

    def step_with_a_host_read(self, idx, draw=True):
        step(self, idx, draw)
        if torch.cuda.is_current_stream_capturing():
            float(self._acc.sum())  # not allowed while capturing: the capture fails

    log0, w0, lr0, rng0, _ = _train_group(_three_learners, side_by_side=False)
    monkeypatch.setattr(FastPPO, "_step", step_with_a_host_read)
    with pytest.warns(RuntimeWarning, match="3 learners' mini-batch steps failed"):
        log1, w1, lr1, rng1, group = _train_group(_three_learners, side_by_side=True)
    assert group._graph is None and not group.graphed
    assert lr1 == lr0 and torch.equal(rng1, rng0)
    for a, b in zip(log0, log1):
        for la, lb in zip(a, b):
            assert lb == pytest.approx(la, rel=1e-5, abs=1e-7)
    for a, b in zip(w0, w1):
        torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-6)
    _every_pooled_stream_captures()  # the failed branch was joined: no stream was left capturing


def _every_pooled_stream_captures() -> None:
    """A graph captured on each of torch's pooled streams (handed out round-robin, 32 per priority): a stream
    left capturing by a failed capture aborted the next capture on it (the env's step graph, in one process)."""
    for _ in range(40):
        graph, stream = torch.cuda.CUDAGraph(), torch.cuda.Stream(device=DEVICE)
        with torch.cuda.graph(graph, stream=stream):
            out = torch.ones(4, device=DEVICE) * 2.0
        graph.replay()
        assert float(out.sum()) == 8.0


def test_learners_that_cannot_share_a_graph_update_in_turn():
    assert not GroupUpdate([_make(FastPPO)]).graphed  # one learner: nothing to overlap
    assert not GroupUpdate([_make(FastPPO), _make(PPO)]).graphed  # rsl_rl's update waits for the GPU
    assert not GroupUpdate([_make(FastPPO), _make(FastPPO, overlap_updates=False)]).graphed
    assert not GroupUpdate([_make(FastPPO), _make(FastPPO, num_mini_batches=2)]).graphed


def test_graphed_act_is_rsl_rl_act():
    """The rollout's act as a graph replay: rsl_rl's actions, values, log-probabilities and
    distribution parameters for new observations every step, a fresh actions tensor each call (an env
    may keep the last one), and the same RNG stream."""
    stock, fast = _make(PPO), _make(FastPPO)
    assert fast.cuda_graph_act
    outs = {}
    for name, alg in (("stock", stock), ("fast", fast)):
        torch.manual_seed(11)
        gen = torch.Generator(device=DEVICE).manual_seed(3)
        rows = []
        with torch.inference_mode():
            for _ in range(4):
                actions = alg.act(_obs(gen))
                t = alg.transition
                rows.append([actions, t.values.clone(), t.actions_log_prob.clone(),
                             *(p.clone() for p in t.distribution_params)])
                alg.transition.clear()
        outs[name] = (rows, torch.cuda.get_rng_state(DEVICE))
    assert fast._act_graph is not None
    assert len({row[0].data_ptr() for row in outs["fast"][0]}) == 4  # a new actions tensor per step
    for s_row, f_row in zip(outs["stock"][0], outs["fast"][0]):
        for s_t, f_t in zip(s_row, f_row):
            torch.testing.assert_close(f_t, s_t, rtol=1e-6, atol=1e-6)
    assert torch.equal(outs["fast"][1], outs["stock"][1])


def test_a_failed_capture_falls_back_to_the_eager_update_and_the_rng_still_works(monkeypatch):
    """A step that cannot be captured (here a host read inside it) must leave a working eager update:
    a failed capture marks the CUDA generator as capturing, after which every random op raised."""
    stock, fast = _make(PPO), _make(FastPPO)
    step = FastPPO._step

    def step_with_a_host_read(self, idx):
        step(self, idx)
        if torch.cuda.is_current_stream_capturing():
            float(self._acc.sum())  # not allowed while capturing: the capture fails

    monkeypatch.setattr(FastPPO, "_step", step_with_a_host_read)
    stock_log, stock_next = _train(stock, 2)
    with pytest.warns(RuntimeWarning, match="CUDA-graph capture of the PPO mini-batch step failed"):
        fast_log, fast_next = _train(fast, 2)
    assert fast._graph is None and not fast.cuda_graph
    for s, f in zip(stock_log, fast_log):
        for key in ("value", "surrogate", "entropy"):
            assert f[key] == pytest.approx(s[key], rel=1e-4, abs=1e-6), (key, f[key], s[key])
    torch.testing.assert_close(fast_next, stock_next, rtol=1e-4, atol=1e-4)


def test_tf32_update_is_the_float32_update_within_tf32_rounding():
    """matmul_precision="tf32": both graphs run TF32 products (the weights differ from float32's, so the
    setting reached the captured kernels), within TF32's ~1e-3 rounding of the float32 run, and the
    process's own setting is back after every call. A fixed learning rate: an adaptive one may tip at a
    KL threshold and take the runs apart by more than rounding."""
    before = torch.backends.cuda.matmul.fp32_precision
    ieee, tf32 = _make(FastPPO, schedule="fixed"), _make(FastPPO, schedule="fixed", matmul_precision="tf32")
    ieee_log, _ = _train(ieee, 2)
    with _no_warning():
        tf32_log, _ = _train(tf32, 2)
    assert tf32._graph is not None and tf32._act_graph is not None
    assert torch.backends.cuda.matmul.fp32_precision == before
    for s, f in zip(ieee_log, tf32_log):
        for key in ("value", "surrogate", "entropy"):
            assert f[key] == pytest.approx(s[key], rel=2e-2, abs=1e-4), (key, f[key], s[key])
    pairs = list(zip(ieee.actor.state_dict().values(), tf32.actor.state_dict().values()))
    assert any(not torch.equal(a, b) for a, b in pairs), "TF32 changed nothing: the setting did not reach the graph"
    for a, b in pairs:
        torch.testing.assert_close(b, a, rtol=2e-2, atol=2e-3)


class _no_warning:
    """Fails if FastPPO falls back to the eager path (it warns when the capture fails)."""

    def __enter__(self):
        import warnings

        self._catch = warnings.catch_warnings(record=True)
        self._caught = self._catch.__enter__()
        warnings.simplefilter("always")
        return self

    def __exit__(self, *exc):
        self._catch.__exit__(*exc)
        fallbacks = [w for w in self._caught if "CUDA-graph capture" in str(w.message)]
        assert not fallbacks, fallbacks[0].message
        return False
