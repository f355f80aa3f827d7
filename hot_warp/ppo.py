"""rsl-rl's PPO with an update that does not wait on the device after every minibatch.

rsl-rl's ``PPO.update`` reads three losses back to the host after each minibatch (``.item()``), so the CPU stops
queueing the next minibatch's launches until the device has finished the current one. :class:`HotPPO` keeps the
losses on the device and reads them once per update; the arithmetic (clipped surrogate, clipped value loss,
entropy bonus, gradient clipping per network, the KL-adaptive learning rate) is rsl-rl's. With ``cuda_graph`` on a
CUDA device and a fixed learning rate, one minibatch step (gather, forward, losses, backward, clipping, fused Adam)
is captured once as a CUDA graph and replayed for every minibatch, which removes the launch overhead that bounds the
update (docs/experiments/training-throughput.md). Recurrent models, RND and symmetry augmentation, which the project
does not use, take rsl-rl's own update.
"""

from __future__ import annotations

import warnings

import torch
from rsl_rl.algorithms import PPO
from rsl_rl.modules.distribution import GaussianDistribution
from tensordict import TensorDict


class HotPPO(PPO):
    """PPO (rsl-rl 5.x) whose feed-forward update synchronises with the device once, at its end."""

    cuda_graph = False
    """Replay one captured minibatch step per minibatch (CUDA, fixed learning rate, no autocast; else eager)."""
    _graph = None  # the captured minibatch step
    _graph_optimizer = None  # the optimizer it captured (a resume that re-fuses the optimizer captures again)
    _graph_warm = False  # the eager side-stream update before the capture has run
    _graph_trainable = None  # which parameters took gradients when the graph was captured
    cuda_graph_act = False
    """Replay policy inference (both networks' forward passes and the action sample) as one CUDA graph per step."""
    _act = None  # the captured inference: static inputs, outputs and the graph
    _act_warm = False  # the eager side-stream inference before the capture has run
    _pinned_std = None  # the normalisers' std tensors the graphs read (update_normalization rebinds them)

    def update(self) -> dict[str, float]:
        if self.actor.is_recurrent or self.critic.is_recurrent or self.rnd or self.symmetry:
            return super().update()
        if self._graphable():
            try:
                return self._graphed_update()
            except RuntimeError as e:  # a capture that failed: the eager update from now on
                warnings.warn(f"HotPPO: CUDA graph capture of the update failed ({e}); updating eagerly", stacklevel=2)
                self.cuda_graph = False
                self._graph = None
        return self._eager_update()

    # ---- policy inference ---------------------------------------------------------------------------------------
    def act(self, obs: TensorDict) -> torch.Tensor:
        """rsl-rl's ``act``; with ``cuda_graph_act`` on CUDA, a replay of its captured forward passes (the first call
        runs eagerly on a side stream, the second captures). The Gaussian's noise is drawn outside the graph into the
        buffer it reads (a random draw inside a capture fails), so the action is mean + std · N(0, 1), rsl-rl's draw.
        The transition holds the graph's output tensors: the storage copies them before the next step replays."""
        if not self._act_graphable(obs):
            return super().act(obs)
        a = self._act
        if a is None or a["keys"] != tuple(sorted(obs.keys())) or a["n"] != obs.batch_size[0]:
            if not self._act_warm:
                side = torch.cuda.Stream()
                side.wait_stream(torch.cuda.current_stream())
                with torch.cuda.stream(side):
                    out = super().act(obs)
                torch.cuda.current_stream().wait_stream(side)
                self._act_warm = True
                return out
            a = self._capture_act(obs)
            if a is None:
                return super().act(obs)
        for k, v in a["obs"].items():
            v.copy_(obs[k])
        a["noise"].normal_()
        a["graph"].replay()
        t = self.transition
        t.hidden_states = (None, None)
        t.actions, t.values, t.actions_log_prob, t.distribution_params = a["out"]
        t.observations = obs
        return t.actions

    def _act_graphable(self, obs) -> bool:
        return (self.cuda_graph_act and str(self.device).startswith("cuda") and not self.actor.is_recurrent
                and not self.critic.is_recurrent and all(v.is_cuda for v in obs.values())
                and isinstance(getattr(self.actor, "distribution", None), GaussianDistribution) and hasattr(self.actor, "get_latent"))

    def _capture_act(self, obs: TensorDict) -> dict:
        self._pin_normalizers()
        keys = tuple(sorted(obs.keys()))
        static = {k: obs[k].clone() for k in keys}
        sobs = TensorDict(static, batch_size=obs.batch_size, device=self.device)
        actor = self.actor
        noise = torch.zeros_like(actor.mlp(actor.get_latent(sobs)))  # the action's shape
        graph = torch.cuda.CUDAGraph()
        torch.cuda.synchronize()
        try:
            with torch.cuda.graph(graph):
                actor.distribution.update(actor.mlp(actor.get_latent(sobs)))
                mean, std = actor.output_distribution_params[:2]
                actions = mean + std * noise
                values = self.critic(sobs)
                log_prob = actor.get_output_log_prob(actions)
                params = tuple(p.detach() for p in actor.output_distribution_params)
        except RuntimeError as e:  # inference eagerly from now on
            torch.cuda.synchronize()
            warnings.warn(f"HotPPO: CUDA graph capture of the policy inference failed ({e}); acting eagerly", stacklevel=2)
            self.cuda_graph_act = False
            return None
        self._act = {"keys": keys, "n": obs.batch_size[0], "obs": static, "noise": noise, "graph": graph,
                     "out": (actions.detach(), values.detach(), log_prob.detach(), params)}
        return self._act

    def _pin_normalizers(self) -> None:
        """Keep each normaliser's std in one tensor from now on (a captured graph reads it by address)."""
        if self._pinned_std is None:
            self._pinned_std = [norm._std for norm in self._normalizers()]

    def _restore_pinned(self) -> None:
        """After ``update_normalization`` rebound the normalisers' std: its values into the pinned tensors."""
        for norm, std in zip(self._normalizers(), self._pinned_std or ()):
            if norm._std is not std:
                std.copy_(norm._std)
                norm._std = std

    # ---- the arithmetic of one minibatch --------------------------------------------------------------------------
    def _losses(self, obs, actions, values_old, advantages, returns, old_log_prob, old_params):
        """(loss, value loss, surrogate, mean entropy) of one minibatch, rsl-rl's formulas."""
        if self.normalize_advantage_per_mini_batch:
            with torch.no_grad():
                advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
        self._update_distribution(obs)
        log_prob = self.actor.get_output_log_prob(actions)
        values = self.critic(obs)
        entropy = self.actor.output_entropy.mean()
        if self.desired_kl is not None and self.schedule == "adaptive":
            self._adapt_learning_rate(old_params, self.actor.output_distribution_params)
        adv = torch.squeeze(advantages)
        ratio = torch.exp(log_prob - torch.squeeze(old_log_prob))
        surrogate = torch.max(-adv * ratio, -adv * torch.clamp(ratio, 1.0 - self.clip_param, 1.0 + self.clip_param)).mean()
        if self.use_clipped_value_loss:
            clipped = values_old + (values - values_old).clamp(-self.clip_param, self.clip_param)
            value_loss = torch.max((values - returns).pow(2), (clipped - returns).pow(2)).mean()
        else:
            value_loss = (returns - values).pow(2).mean()
        loss = surrogate + self.value_loss_coef * value_loss - self.entropy_coef * entropy
        return loss, value_loss, surrogate, entropy

    def _update_distribution(self, obs) -> None:
        """Set the actor's action distribution at ``obs``: rsl-rl's ``actor(obs, stochastic_output=True)`` without the
        sample it draws and the update discards (no random numbers inside a captured graph)."""
        actor = self.actor
        if getattr(actor, "distribution", None) is None or not hasattr(actor, "get_latent"):
            actor(obs, stochastic_output=True)
            return
        actor.distribution.update(actor.mlp(actor.get_latent(obs)))

    def _step(self, loss) -> None:
        loss.backward()
        if self.is_multi_gpu:
            self.reduce_parameters()
        torch.nn.utils.clip_grad_norm_(self.actor.parameters(), self.max_grad_norm)
        torch.nn.utils.clip_grad_norm_(self.critic.parameters(), self.max_grad_norm)
        self.optimizer.step()

    def _finish(self, sums: torch.Tensor, n: int) -> dict[str, float]:
        obs = self.storage.observations.flatten(0, 1)
        self.actor.update_normalization(obs)
        self.critic.update_normalization(obs)
        self._restore_pinned()
        value, surrogate, entropy = (sums / max(n, 1)).tolist()
        self.storage.clear()
        return {"value": value, "surrogate": surrogate, "entropy": entropy}

    # ---- eager --------------------------------------------------------------------------------------------------
    def _eager_update(self) -> dict[str, float]:
        sums = torch.zeros(3, device=self.device)  # value, surrogate, entropy
        n = 0
        for b in self.storage.mini_batch_generator(self.num_mini_batches, self.num_learning_epochs):
            with torch.amp.autocast(device_type=torch.device(self.device).type, enabled=self.use_mixed_precision,
                                    dtype=torch.bfloat16):
                loss, value_loss, surrogate, entropy = self._losses(b.observations, b.actions, b.values, b.advantages,
                                                                    b.returns, b.old_actions_log_prob, b.old_distribution_params)
            self.optimizer.zero_grad(set_to_none=True)
            self._step(loss)
            sums += torch.stack([value_loss.detach(), surrogate.detach(), entropy.detach()]).float()
            n += 1
        return self._finish(sums, n)

    # ---- CUDA graph ---------------------------------------------------------------------------------------------
    def _graphable(self) -> bool:
        return (self.cuda_graph and str(self.device).startswith("cuda") and not self.use_mixed_precision
                and not self.is_multi_gpu and not (self.desired_kl is not None and self.schedule == "adaptive")
                and type(self.optimizer) is torch.optim.Adam and all(g.get("fused") for g in self.optimizer.param_groups))

    def _normalizers(self):
        return [m.obs_normalizer for m in (self.actor, self.critic) if getattr(m, "obs_normalization", False)]

    def _graphed_update(self) -> dict[str, float]:
        st = self.storage
        total = st.num_envs * st.num_transitions_per_env
        mb = total // self.num_mini_batches
        self._drop_stale_graph()
        graph = self._graph if self._graph_optimizer is self.optimizer else None
        if graph is None and not self._graph_warm:
            # the first update runs eagerly on a side stream: cuBLAS handles, autograd and Adam's state exist before
            # the capture (PyTorch's whole-network capture recipe)
            side = torch.cuda.Stream()
            side.wait_stream(torch.cuda.current_stream())
            with torch.cuda.stream(side):
                out = self._eager_update()
            torch.cuda.current_stream().wait_stream(side)
            self._graph_warm = True
            return out
        if graph is None:
            self._capture(mb)
        g = self._g
        # the graph reads its own copies of the rollout: rsl-rl rebinds the advantages each update, and a storage
        # that is replaced (a resumed or re-created runner) would leave the graph reading freed memory
        for dst, src in zip(g["src"], self._sources()):
            dst.copy_(src)
        g["sums"].zero_()
        indices = torch.randperm(self.num_mini_batches * mb, device=self.device)
        for _ in range(self.num_learning_epochs):
            for i in range(self.num_mini_batches):
                g["idx"].copy_(indices[i * mb : (i + 1) * mb])
                self._graph.replay()
        return self._finish(g["sums"].clone(), self.num_learning_epochs * self.num_mini_batches)

    def _drop_stale_graph(self) -> None:
        """Forget the captured step if a parameter was frozen or unfrozen since its capture (the critic-only
        iterations ending): its backward and Adam step leave out whatever was frozen then, so the next update warms
        up eagerly and the one after captures again."""
        if self._graph is not None and self._graph_trainable != self._trainable():
            self._graph = None
            self._graph_warm = False

    def _trainable(self) -> tuple[bool, ...]:
        """Whether each parameter of the actor and the critic takes gradients (``requires_grad``)."""
        return tuple(p.requires_grad for m in (self.actor, self.critic) for p in m.parameters())

    def _sources(self) -> list[torch.Tensor]:
        """The flat rollout tensors one minibatch step reads: observations (by key), actions, values, advantages,
        returns, log-probabilities, distribution parameters."""
        st = self.storage
        obs = st.observations.flatten(0, 1)
        return ([obs[k] for k in sorted(obs.keys())] + [t.flatten(0, 1) for t in (st.actions, st.values, st.advantages,
                st.returns, st.actions_log_prob)] + [p.flatten(0, 1) for p in st.distribution_params])

    def _unpack(self, src: list[torch.Tensor]):
        """(observations, actions, values, advantages, returns, log-probabilities, distribution parameters) of the
        flat tensors ``src`` laid out as :meth:`_sources` lays them out."""
        keys = sorted(self.storage.observations.keys())
        n = len(keys)
        obs = TensorDict(dict(zip(keys, src[:n])), batch_size=[src[0].shape[0]], device=self.device)
        return (obs, *src[n : n + 5], tuple(src[n + 5 :]))

    def _capture(self, mb: int) -> None:
        g = {"idx": torch.zeros(mb, dtype=torch.long, device=self.device),
             "src": [t.clone() for t in self._sources()],
             "sums": torch.zeros(3, device=self.device)}
        self._pin_normalizers()
        obs, actions, values, adv, returns, log_prob, params = self._unpack(g["src"])
        for group in self.optimizer.param_groups:
            group["capturable"] = True
        self._g = g
        # The distribution of the last eager minibatch keeps its autograd graph, and with it every parameter's
        # AccumulateGrad node, alive: the captured backward would reuse those nodes, bound to the warm-up's stream, and
        # the cross-stream wait invalidates the capture. A no-grad distribution in its place frees them.
        with torch.no_grad():
            self._update_distribution(TensorDict({k: v[:1] for k, v in obs.items()}, batch_size=[1], device=self.device))
        torch.cuda.synchronize()
        self.optimizer.zero_grad(set_to_none=True)
        generator = torch.cuda.default_generators[torch.device(self.device).index or 0]
        before = generator.clone_state()  # a failed capture leaves the generator in capture mode; this undoes it
        graph = torch.cuda.CUDAGraph()
        try:
            with torch.cuda.graph(graph):
                idx = g["idx"]
                batch_obs = TensorDict({k: v[idx] for k, v in obs.items()}, batch_size=[mb], device=self.device)
                loss, value_loss, surrogate, entropy = self._losses(batch_obs, actions[idx], values[idx], adv[idx],
                                                                    returns[idx], log_prob[idx], tuple(p[idx] for p in params))
                self._step(loss)
                g["sums"] += torch.stack([value_loss.detach(), surrogate.detach(), entropy.detach()])
        except RuntimeError:
            generator.graphsafe_set_state(before)
            for group in self.optimizer.param_groups:
                group["capturable"] = False
            self.optimizer.zero_grad(set_to_none=True)
            raise
        self._graph = graph
        self._graph_optimizer = self.optimizer
        self._graph_trainable = self._trainable()

    def _adapt_learning_rate(self, old_params, new_params) -> None:
        """rsl-rl's KL-adaptive schedule (a host sync per minibatch, as there: the rule branches on the KL)."""
        with torch.inference_mode():
            kl_mean = torch.mean(self.actor.get_kl_divergence(old_params, new_params))
            if self.is_multi_gpu:
                torch.distributed.all_reduce(kl_mean, op=torch.distributed.ReduceOp.SUM)
                kl_mean /= self.gpu_world_size
            if self.gpu_global_rank == 0:
                if kl_mean > self.desired_kl * 2.0:
                    self.learning_rate = max(1e-5, self.learning_rate / 1.5)
                elif self.desired_kl / 2.0 > kl_mean > 0.0:
                    self.learning_rate = min(1e-2, self.learning_rate * 1.5)
            if self.is_multi_gpu:
                lr = torch.tensor(self.learning_rate, device=self.device)
                torch.distributed.broadcast(lr, src=0)
                self.learning_rate = lr.item()
            for group in self.optimizer.param_groups:
                group["lr"] = self.learning_rate
