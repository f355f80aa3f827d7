"""Behaviour-cloning warm start of the actor from the Open-Loop controller (DAgger), before PPO.

Not in the paper (its teachers start from a random actor). The Open-Loop baseline already tracks clean
references well (docs/experiments/policy-init.md), and a random actor must first rediscover it, which costs most of a short GPU
budget. The warm start regresses the actor's mean action onto the action that reproduces the Open-Loop PD targets
(:func:`hot_warp.kernels.action.open_loop_actions`; the residual wrist step towards the reference's next wrist
pose and the reference's finger angles), in the states the actor itself visits:

* rollout ``k`` of ``iterations`` executes the label in a share ``beta_k`` of the worlds (1 → 0, linearly) and
  the actor's mean action in the others (DAgger); every visited state is labelled;
* after each rollout the actor's observation normaliser is updated with the new states and the actor is fitted
  (MSE on the mean action, Adam, ``updates`` minibatches drawn from everything collected so far; at least
  ``epochs`` passes' worth of the newest rollout).

PPO then starts from (about) the baseline and learns what the Open-Loop controller cannot: squeezing harder than
the reference, catching slips, recovering from perturbations. ``freeze_iterations`` PPO iterations first train
only the critic, so early advantages from an untrained value function do not undo the warm start.
"""

from __future__ import annotations

import time

import torch
import warp as wp
from tensordict import TensorDict


@torch.no_grad()
def _rollout(env, actor, label_wp, label_t, beta: float, steps: int, gen: torch.Generator, obs_buf, lab_buf, k0: int) -> None:
    t = env.torch
    n = env.num_envs
    use_label = (torch.rand(n, generator=gen, device=gen.device) < beta).unsqueeze(1)
    for s in range(steps):
        obs = t["obs"]
        env.open_loop_actions(label_wp)
        obs_buf[k0 + s].copy_(obs)
        lab_buf[k0 + s].copy_(label_t)
        act = actor(TensorDict({"policy": obs}, batch_size=[n]))
        env.step(torch.where(use_label, label_t, act))


def warm_start_actor(env, actor, iterations: int = 8, steps: int = 16, epochs: int = 4, minibatch: int = 16384,
                     lr: float = 1e-3, seed: int = 0, updates: int = 250, finger_weight: float = 1.0, log=print) -> dict:
    """Fit ``actor`` (an rsl-rl ``MLPModel`` with a Gaussian head, observation group ``policy``) to the Open-Loop
    action by DAgger on ``env`` (a :class:`~hot_warp.env.TrackingEnv`); returns a summary for the run folder.

    The env is reset at the start and at the end, and its per-clip reward sums are cleared, so the sampler and
    curriculum see only PPO's rollouts.
    """
    if iterations < 1:
        raise ValueError(f"warm start needs at least one iteration (got {iterations})")
    n, na = env.num_envs, env.num_actions
    dev = env.torch["obs"].device
    label_wp = wp.zeros((n, na), dtype=float, device=env.device)
    label_t = wp.to_torch(label_wp)
    total = iterations * steps
    obs_buf = torch.empty((total, n, env.num_obs), device=dev)
    lab_buf = torch.empty((total, n, na), device=dev)
    gen = torch.Generator(device=dev)
    gen.manual_seed(seed)
    opt = torch.optim.Adam(actor.parameters(), lr=lr)
    # per-action loss weights: the 6 wrist residuals, then the fingers (grip is sensitive to finger-target error)
    weight = torch.ones(na, device=dev)
    weight[6:] = finger_weight
    weight = weight / weight.mean()
    was_training = actor.training
    actor.train()  # the observation normaliser only updates in training mode
    env.reset()
    t0 = time.time()
    history = []
    for k in range(iterations):
        beta = 1.0 - k / max(iterations - 1, 1)
        k0 = k * steps
        # executed actions: the label (beta) or the actor's mean action
        actor.eval()
        _rollout(env, actor, label_wp, label_t, beta, steps, gen, obs_buf, lab_buf, k0)
        actor.train()
        actor.update_normalization(TensorDict({"policy": obs_buf[k0 : k0 + steps].reshape(-1, env.num_obs)}, batch_size=[steps * n]))
        x = obs_buf[: k0 + steps].reshape(-1, env.num_obs)
        y = lab_buf[: k0 + steps].reshape(-1, na)
        m = x.shape[0]
        loss_sum, batches = torch.zeros((), device=dev), 0
        # a fixed number of Adam steps per rollout (at least `epochs` passes over the newest rollout's size):
        # passes over the whole growing set under-fit the first rollouts' states and over-spend on the last
        for _ in range(max(updates, epochs * -(-steps * n // minibatch))):
            idx = torch.randint(0, m, (min(minibatch, m),), generator=gen, device=dev)
            pred = actor(TensorDict({"policy": x[idx]}, batch_size=[idx.shape[0]]))
            loss = torch.mean(weight * (pred - y[idx]) ** 2)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(actor.parameters(), 1.0)
            opt.step()
            loss_sum += loss.detach()
            batches += 1
        history.append({"iteration": k, "beta": beta, "samples": m, "mse": float(loss_sum) / max(batches, 1)})
        log(f"[hot_warp.warmstart] {k + 1}/{iterations}: beta {beta:.2f}, {m} samples, action mse {history[-1]['mse']:.4f}")
    # how close the fitted actor is to the label on the newest states (its own, beta = 0)
    with torch.no_grad():
        actor.eval()
        x = obs_buf[total - steps :].reshape(-1, env.num_obs)
        y = lab_buf[total - steps :].reshape(-1, na)
        final = float(torch.mean((actor(TensorDict({"policy": x}, batch_size=[x.shape[0]])) - y) ** 2))
    actor.train(was_training)
    env.reset()
    env.torch["clip_reward_sum"].zero_()
    env.torch["clip_reward_count"].zero_()
    return {"iterations": iterations, "steps": steps, "epochs": epochs, "updates": updates, "minibatch": minibatch, "lr": lr, "samples": total * n,
            "final_mse": final, "wall_s": time.time() - t0, "history": history}


def freeze(module: torch.nn.Module, frozen: bool) -> None:
    """Stop (or restart) gradient updates of ``module``'s trainable parameters (Adam skips parameters without a
    gradient). Parameters that were not trainable before freezing (e.g. a fixed action std) stay untrainable."""
    if frozen:
        trainable = [p for p in module.parameters() if p.requires_grad]
        module._hot_frozen = trainable  # noqa: SLF001
        for p in trainable:
            p.requires_grad_(False)
    else:
        for p in getattr(module, "_hot_frozen", []):
            p.requires_grad_(True)
        module._hot_frozen = []  # noqa: SLF001
