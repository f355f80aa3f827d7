"""bench/train_throughput.py on the CPU: the stages of a training iteration add up to the iteration."""

import json
import math
import os

import pytest

from .test_train import _dataset


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    tmp = str(tmp_path_factory.mktemp("data"))
    _dataset(tmp, "train")
    return tmp


def _rollout(vec, alg, obs, steps: int):
    """One rollout of ``steps`` steps into ``alg``'s storage and its returns; the last observations."""
    import torch

    with torch.inference_mode():
        for _ in range(steps):
            obs, rew, done, extras = vec.step(alg.act(obs))
            alg.process_env_step(obs, rew, done, extras)
        alg.compute_returns(obs)
    return obs


def test_stage_breakdown_adds_up_to_the_iteration(data, tmp_path):
    from bench.train_throughput import main

    out = str(tmp_path / "tt")
    assert main(["--data", data, "--skill", "freemove", "--worlds", "4", "--device", "cpu", "--preset", "tiny",
                 "--variants", "hot,rsl_rl", "--iterations", "3", "--warmup", "1", "--physics-steps", "2", "--out", out]) == 0
    (rec,) = json.load(open(out + ".json"))
    assert rec["worlds"] == 4 and rec["physics_only_env_steps_per_s"] > 0 and rec["env_only_env_steps_per_s"] > 0
    hot, base = rec["variants"]
    assert hot["variant"] == "hot" and base["variant"] == "rsl_rl" and "stages_ms" not in base
    stages = hot["stages_ms"]
    # every stage of the loop was seen, the env step split into its physics and its MDP kernels
    for name in ("policy", "adapter", "mdp", "physics", "sampling", "storage", "logging", "returns", "ppo_update", "normalisation"):
        assert stages.get(name, 0.0) > 0.0, name
    # the stages tile the iteration: their sum is the host's clock around the same iterations
    assert hot["stages_sum_ms"] == pytest.approx(hot["stages_wall_ms"], rel=0.02)
    assert stages["physics"] > stages["mdp"]
    for v in (hot, base):
        assert v["env_steps_per_s"] == pytest.approx(4 * 4 / (v["iteration_ms"] / 1e3))
        assert v["ratio"] == pytest.approx(v["env_steps_per_s"] / rec["physics_only_env_steps_per_s"])
    md = open(out + ".md").read()
    assert "| hot |" in md and "| rsl_rl |" in md and "physics" in md


def test_hot_loop_logs_what_the_rsl_rl_loop_logs(data, tmp_path):
    """The project's loop writes the same TensorBoard scalars as rsl-rl's (same keys, same step mean)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from hot_warp.train import main

    keys = {}
    for loop in ("hot", "rsl_rl"):
        runs = str(tmp_path / loop)
        assert main(["--data", data, "--skills", "freemove", "--preset", "tiny", "--device", "cpu", "--max-iterations", "2",
                     "--runs", runs, "--no-eval", "--run-name", "r"] + ["--loop", loop]) == 0
        acc = EventAccumulator(os.path.join(runs, "r"))
        acc.Reload()
        keys[loop] = set(acc.Tags()["scalars"])
        if loop == "hot":
            hot_acc = acc
        else:
            base_acc = acc
    assert keys["hot"] == keys["rsl_rl"]
    # same seed, same env, same algorithm: the first iteration's logged means agree
    for key in ("/reward/total", "/metrics/e_h_cm", "Train/mean_reward"):
        if key in keys["hot"]:
            a = hot_acc.Scalars(key)[0].value
            b = base_acc.Scalars(key)[0].value
            assert a == pytest.approx(b, rel=1e-4, abs=1e-6), key


def test_hot_ppo_update_is_rsl_rl_update(data):
    """HotPPO.update (losses kept on the device) moves the networks exactly as rsl-rl's PPO.update does."""
    import copy

    import torch
    from rsl_rl.algorithms import PPO

    from bench.train_throughput import build
    from hot_warp.policy import make_runner, rsl_rl_config

    env, vec, preset = build(data, "freemove", 8, "cpu", "tiny")
    cfg = rsl_rl_config(dict(preset, num_mini_batches=2, num_learning_epochs=2), 0)
    for schedule in ("fixed", "adaptive"):
        cfg["algorithm"]["schedule"] = schedule
        runner = make_runner(vec, copy.deepcopy(cfg), None, "cpu")
        alg = runner.alg
        assert type(alg).__name__ == "HotPPO"
        _rollout(vec, alg, vec.get_observations(), cfg["num_steps_per_env"])
        saved = copy.deepcopy({"actor": alg.actor.state_dict(), "critic": alg.critic.state_dict(),
                               "opt": alg.optimizer.state_dict(), "lr": alg.learning_rate})
        storage = copy.deepcopy(alg.storage)
        torch.manual_seed(7)
        hot = alg.update()
        hot_params = [p.detach().clone() for p in list(alg.actor.parameters()) + list(alg.critic.parameters())]
        moved = [not torch.equal(p, saved["actor"][name]) for name, p in alg.actor.named_parameters()]
        hot_lr = alg.learning_rate
        alg.actor.load_state_dict(saved["actor"])
        alg.critic.load_state_dict(saved["critic"])
        alg.optimizer.load_state_dict(saved["opt"])
        alg.learning_rate = saved["lr"]
        alg.storage = storage
        torch.manual_seed(7)
        base = PPO.update(alg)
        base_params = list(alg.actor.parameters()) + list(alg.critic.parameters())
        for a, b in zip(hot_params, base_params):
            assert torch.allclose(a, b, atol=1e-6), schedule
        assert hot_lr == alg.learning_rate
        for k in ("value", "surrogate", "entropy"):
            assert hot[k] == pytest.approx(base[k], rel=1e-5, abs=1e-7), (schedule, k)
        assert any(moved), "the update moved no actor parameter"


def test_graphed_update_reads_the_minibatches_rsl_rl_draws(data):
    """The graphed update's own copy of the rollout (HotPPO._sources / _unpack), indexed by one permutation, gives the
    minibatches of rsl-rl's generator under the same seed, field by field (the CPU half of the graph's inputs)."""
    import torch

    from bench.train_throughput import build
    from hot_warp.policy import make_runner, rsl_rl_config

    env, vec, preset = build(data, "freemove", 8, "cpu", "tiny")
    cfg = rsl_rl_config(dict(preset, num_steps_per_env=4, num_mini_batches=2, num_learning_epochs=1), 0)
    alg = make_runner(vec, cfg, None, "cpu").alg
    _rollout(vec, alg, vec.get_observations(), cfg["num_steps_per_env"])
    src = [t.clone() for t in alg._sources()]
    obs_all, actions, values, adv, returns, log_prob, params = alg._unpack(src)
    total = alg.storage.num_envs * alg.storage.num_transitions_per_env
    mb = total // 2
    torch.manual_seed(5)
    batches = list(alg.storage.mini_batch_generator(2, 1))
    torch.manual_seed(5)
    indices = torch.randperm(total)
    assert len(batches) == 2 and len(params) == len(batches[0].old_distribution_params) > 0
    for i, b in enumerate(batches):
        idx = indices[i * mb : (i + 1) * mb]
        assert sorted(b.observations.keys()) == sorted(obs_all.keys())
        for k in obs_all.keys():
            assert torch.equal(b.observations[k], obs_all[k][idx]), k
        for name, got, want in (("actions", actions, b.actions), ("values", values, b.values), ("advantages", adv, b.advantages),
                                ("returns", returns, b.returns), ("log_prob", log_prob, b.old_actions_log_prob)):
            assert torch.equal(got[idx], want), name
        for got, want in zip(params, b.old_distribution_params):
            assert torch.equal(got[idx], want)
    assert not torch.equal(values, returns)  # distinct fields: a swapped layout would fail above


def _cuda_rollouts(data, rollouts: int):
    """A tiny-preset HotPPO on 64 CUDA worlds with the graphed update on, ``rollouts`` stored rollouts of its start
    policy, the start's actor, critic and optimizer state (the CUDA graph tests replay updates from there) and the
    vec env."""
    import copy

    import torch

    from bench.train_throughput import build
    from hot_warp.policy import make_runner, rsl_rl_config

    torch.set_float32_matmul_precision("highest")
    env, vec, preset = build(data, "freemove", 64, "cuda", "tiny")
    cfg = rsl_rl_config(dict(preset, num_mini_batches=2, num_learning_epochs=2, matmul_precision="highest", cuda_graph_update=True), 0)
    alg = make_runner(vec, copy.deepcopy(cfg), None, "cuda").alg
    obs = vec.get_observations()
    storages = []
    with torch.inference_mode():
        for _ in range(rollouts):
            obs = _rollout(vec, alg, obs, cfg["num_steps_per_env"])
            storages.append(copy.deepcopy(alg.storage))
            alg.storage.clear()
    start = copy.deepcopy({"actor": alg.actor.state_dict(), "critic": alg.critic.state_dict(), "opt": alg.optimizer.state_dict()})
    return alg, storages, start, vec


def _restart(alg, start, graph: bool) -> None:
    """``alg`` back at ``start``, with the graphed update on or off and no graph captured."""
    alg.actor.load_state_dict(start["actor"])
    alg.critic.load_state_dict(start["critic"])
    alg.optimizer.load_state_dict(start["opt"])
    alg.cuda_graph, alg._graph, alg._graph_warm = graph, None, False


@pytest.mark.skipif(not __import__("torch").cuda.is_available(), reason="the graphed update needs CUDA")
def test_cuda_graphed_update_is_the_eager_update(data):
    """HotPPO.cuda_graph: three updates (eager warm-up, capture + replay, replay) move the networks as three eager ones."""
    import copy

    import torch

    alg, storages, start, _ = _cuda_rollouts(data, 3)

    def run(graph: bool):
        _restart(alg, start, graph)
        losses = []
        for k, st in enumerate(storages):
            alg.storage = copy.deepcopy(st)
            torch.manual_seed(11 + k)
            losses.append(alg.update())
        return [p.detach().clone() for p in list(alg.actor.parameters()) + list(alg.critic.parameters())], losses

    eager, eager_losses = run(False)
    graphed, graphed_losses = run(True)
    assert alg._graph is not None, "the capture did not hold"
    for a, b in zip(graphed, eager):
        assert torch.allclose(a, b, atol=1e-5, rtol=1e-4)
    for a, b in zip(graphed_losses, eager_losses):
        for key in ("value", "surrogate", "entropy"):
            assert a[key] == pytest.approx(b[key], rel=1e-4, abs=1e-6), key


def test_graph_captured_while_frozen_is_dropped_at_the_unfreeze(data):
    """A captured step leaves out the parameters frozen at its capture (the critic-only iterations): once the actor is
    unfrozen, HotPPO forgets the graph and warms up again, so the actor trains (the CPU half: the decision; session 35's
    GPU teachers kept a graph captured while frozen and never moved their actor)."""
    from bench.train_throughput import build
    from hot_warp.policy import make_runner, rsl_rl_config
    from hot_warp.warmstart import freeze

    env, vec, preset = build(data, "freemove", 8, "cpu", "tiny")
    alg = make_runner(vec, rsl_rl_config(dict(preset, cuda_graph_update=True), 0), None, "cpu").alg
    freeze(alg.actor, True)
    alg._graph, alg._graph_warm, alg._graph_optimizer = object(), True, alg.optimizer  # as after a capture
    alg._graph_trainable = alg._trainable()
    alg._drop_stale_graph()
    assert alg._graph is not None and alg._graph_warm  # nothing changed: the graph stays
    freeze(alg.actor, False)
    assert alg._trainable() != alg._graph_trainable
    alg._drop_stale_graph()
    assert alg._graph is None and not alg._graph_warm


@pytest.mark.skipif(not __import__("torch").cuda.is_available(), reason="the graphed update needs CUDA")
def test_cuda_graphed_update_trains_what_was_unfrozen(data):
    """Graphed updates with the actor frozen for the first three (warm-up, capture, replay) and unfrozen for three more
    leave the actor unchanged while frozen and then move the networks as the same eager sequence does."""
    import copy

    import torch

    from hot_warp.warmstart import freeze

    alg, storages, start, _ = _cuda_rollouts(data, 6)

    def run(graph: bool):
        _restart(alg, start, graph)
        freeze(alg.actor, True)
        frozen_actor = None
        for k, st in enumerate(storages):
            if k == 3:
                frozen_actor = [p.detach().clone() for p in alg.actor.parameters()]
                freeze(alg.actor, False)
            alg.storage = copy.deepcopy(st)
            torch.manual_seed(11 + k)
            alg.update()
        return frozen_actor, [p.detach().clone() for p in list(alg.actor.parameters()) + list(alg.critic.parameters())]

    eager_frozen, eager = run(False)
    graphed_frozen, graphed = run(True)
    assert alg._graph is not None, "the capture did not hold"
    start_actor = [start["actor"][name] for name, _ in alg.actor.named_parameters()]
    for a, b, c in zip(graphed_frozen, eager_frozen, start_actor):
        assert torch.equal(a, c) and torch.equal(b, c)  # frozen: neither update moved the actor
    moved = [not torch.equal(a, b) for a, b in zip(graphed[: len(start_actor)], start_actor)]
    assert any(moved), "the unfrozen actor did not move"
    for a, b in zip(graphed, eager):
        assert torch.allclose(a, b, atol=1e-5, rtol=1e-4)


@pytest.mark.skipif(not __import__("torch").cuda.is_available(), reason="the graphed update needs CUDA")
def test_cuda_failed_capture_falls_back_to_a_working_eager_update(data, monkeypatch):
    """A capture that fails (here: a host sync inside the captured step) warns, and the eager update that follows runs
    and draws its minibatches from the generator as before (a failed capture must not leave it in capture mode)."""
    import copy

    import torch

    from bench.train_throughput import build
    from hot_warp.policy import make_runner, rsl_rl_config
    from hot_warp.ppo import HotPPO

    env, vec, preset = build(data, "freemove", 64, "cuda", "tiny")
    cfg = rsl_rl_config(dict(preset, num_mini_batches=2, num_learning_epochs=1, cuda_graph_update=True), 0)
    alg = make_runner(vec, copy.deepcopy(cfg), None, "cuda").alg
    obs = vec.get_observations()

    def rollout():
        nonlocal obs
        obs = _rollout(vec, alg, obs, cfg["num_steps_per_env"])

    rollout()
    alg.update()  # the eager warm-up
    step = HotPPO._step
    monkeypatch.setattr(HotPPO, "_step", lambda self, loss: (loss.item(), step(self, loss)))
    rollout()
    with pytest.warns(UserWarning, match="capture of the update failed"):
        out = alg.update()
    assert not alg.cuda_graph and alg._graph is None and math.isfinite(out["value"])
    torch.manual_seed(3)
    a = torch.randperm(16, device="cuda")
    torch.manual_seed(3)
    assert torch.equal(a, torch.randperm(16, device="cuda"))
    rollout()
    assert math.isfinite(alg.update()["surrogate"])


def test_pinned_normaliser_std_takes_each_update(data):
    """update_normalization rebinds a normaliser's std to a new tensor; a captured graph reads the old one by address, so
    HotPPO pins it: after an update the pinned tensor holds the new std and is the normaliser's std again."""
    import torch

    from bench.train_throughput import build
    from hot_warp.policy import make_runner, rsl_rl_config

    env, vec, preset = build(data, "freemove", 8, "cpu", "tiny")
    alg = make_runner(vec, rsl_rl_config(preset, 0), None, "cpu").alg
    alg._pin_normalizers()
    pinned = list(alg._pinned_std)
    assert pinned and all(p is n._std for p, n in zip(pinned, alg._normalizers()))
    obs = vec.get_observations()
    batch = obs.clone()
    for k in batch.keys():
        batch[k] = batch[k] + torch.randn_like(batch[k])
    alg.actor.update_normalization(batch)
    alg.critic.update_normalization(batch)
    assert any(n._std is not p for p, n in zip(pinned, alg._normalizers()))  # rsl-rl rebound them
    want = [n._std.clone() for n in alg._normalizers()]
    alg._restore_pinned()
    for p, n, w in zip(pinned, alg._normalizers(), want):
        assert n._std is p and torch.equal(p, w) and not torch.equal(w, torch.ones_like(w))


def test_graphed_act_off_cuda_is_rsl_rl_act(data):
    """cuda_graph_act on a CPU device acts as rsl-rl's PPO.act (the same draw from the same seed)."""
    import torch
    from rsl_rl.algorithms import PPO

    from bench.train_throughput import build
    from hot_warp.policy import make_runner, rsl_rl_config

    env, vec, preset = build(data, "freemove", 8, "cpu", "tiny")
    alg = make_runner(vec, rsl_rl_config(dict(preset, cuda_graph_act=True), 0), None, "cpu").alg
    assert alg.cuda_graph_act
    obs = vec.get_observations()
    with torch.inference_mode():
        torch.manual_seed(5)
        a = alg.act(obs).clone()
        torch.manual_seed(5)
        b = PPO.act(alg, obs).clone()
    assert alg._act is None and torch.equal(a, b)


@pytest.mark.skipif(not __import__("torch").cuda.is_available(), reason="the graphed inference needs CUDA")
def test_cuda_graphed_act_is_the_eager_act(data):
    """HotPPO.cuda_graph_act: the replayed inference gives the eager act's values and distribution, its actions are
    draws of that distribution with their log-probabilities, new noise at every step, and after an update (new
    weights, a rebound normaliser std) it follows the networks as they are now."""
    import torch

    from rsl_rl.algorithms import PPO

    alg, storages, start, vec = _cuda_rollouts(data, 1)
    alg.cuda_graph_act = True
    obs = vec.get_observations()

    def eager(o):
        with torch.inference_mode():
            PPO.act(alg, o)
            t = alg.transition
            return t.values.clone(), tuple(p.clone() for p in t.distribution_params)

    def graphed(o):
        with torch.inference_mode():
            actions = alg.act(o)
            t = alg.transition
            return (actions.clone(), t.values.clone(), t.actions_log_prob.clone(), tuple(p.clone() for p in t.distribution_params))

    graphed(obs)  # the eager warm-up
    assert alg._act is None and alg._act_warm
    a1, v1, lp1, params1 = graphed(obs)  # the capture and its first replay
    assert alg._act is not None, "the capture did not hold"
    a2 = graphed(obs)[0]
    v, params = eager(obs)
    assert torch.allclose(v1, v, atol=1e-5, rtol=1e-4)
    for g, e in zip(params1, params):
        assert torch.allclose(g, e, atol=1e-5, rtol=1e-4)
    with torch.inference_mode():
        alg.actor.distribution.update(alg.actor.mlp(alg.actor.get_latent(obs)))
        assert torch.allclose(lp1, alg.actor.get_output_log_prob(a1), atol=1e-4, rtol=1e-4)
    assert not torch.equal(a1, a2)  # fresh noise each replay
    mean, std = params1
    assert torch.all(((a1 - mean) / std).abs() < 8)
    # an update moves the weights and rebinds the normalisers' std: the graph sees both
    alg.storage = storages[0]
    alg.update()
    v_after, params_after = eager(obs)
    _, v3, _, params3 = graphed(obs)
    assert not torch.allclose(v_after, v1)
    assert torch.allclose(v3, v_after, atol=1e-5, rtol=1e-4)
    for g, e in zip(params3, params_after):
        assert torch.allclose(g, e, atol=1e-5, rtol=1e-4)
