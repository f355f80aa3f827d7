"""PPO anchored to the Open-Loop label: a decaying behaviour-cloning term after each PPO update (not in the paper).

A warm-started actor (:mod:`hot_warp.warmstart`) is close to the Open-Loop controller; PPO may drift away from it
before the critic's advantages carry signal. As in demo-augmented policy gradients (DAPG), each update is followed
by one pass of
``weight · MSE(μ(s), a_OL(s))`` over the rollout's states, where ``a_OL`` is the action that reproduces the
Open-Loop PD targets in that state (:func:`hot_warp.kernels.action.open_loop_actions`, recorded when the action is
drawn). ``weight`` decays by ``decay`` per update down to ``min_weight`` (0 = the anchor ends), so PPO has the
last word. The pass is skipped while the actor is frozen (the critic-only iterations after the warm start).
Off by default: on a CPU check it made no measurable difference (docs/experiments/policy-init.md).
"""

from __future__ import annotations

import torch
import warp as wp

from .ppo import HotPPO


class AnchoredPPO(HotPPO):
    """PPO plus a decaying behaviour-cloning pass towards the Open-Loop label of the visited states."""

    def configure(self, env, weight: float, decay: float, min_weight: float = 0.0) -> None:
        """Attach the tracking env (its state labels the actions) and the anchor schedule."""
        if weight < 0.0 or not 0.0 < decay <= 1.0 or min_weight < 0.0:
            raise ValueError(f"anchor: need weight >= 0, 0 < decay <= 1, min_weight >= 0 (got {weight}, {decay}, {min_weight})")
        self.env = env
        self.anchor_weight = float(weight)
        self.anchor_decay = float(decay)
        self.anchor_min = float(min_weight)
        st = self.storage
        self._label_wp = wp.zeros((env.num_envs, env.num_actions), dtype=float, device=env.device)
        self._label_t = wp.to_torch(self._label_wp)
        self.labels = torch.zeros(st.num_transitions_per_env, st.num_envs, env.num_actions, device=self.device)

    def act(self, obs):
        if self.anchor_weight > 0.0:  # once the anchor has ended, the labels are not needed any more
            # the env is in the state `obs` describes: label it before the action is applied
            self.env.open_loop_actions(self._label_wp)
            self.labels[self.storage.step].copy_(self._label_t)
        return super().act(obs)

    def _actor_trainable(self) -> bool:
        return any(p.requires_grad for p in self.actor.parameters())

    def update(self):
        st = self.storage
        obs = st.observations.flatten(0, 1)  # still valid after PPO's update: clear() only rewinds the cursor
        losses = super().update()
        mse_sum, n = torch.zeros((), device=self.device), 0
        if self.anchor_weight > 0.0 and self._actor_trainable():
            target = self.labels.flatten(0, 1)
            total = target.shape[0]
            mb = max(1, total // self.num_mini_batches)
            perm = torch.randperm(total, device=target.device)
            for s in range(0, total, mb):
                ids = perm[s : s + mb]
                mse = torch.mean((self.actor(obs[ids]) - target[ids]) ** 2)
                self.optimizer.zero_grad()
                (self.anchor_weight * mse).backward()
                if self.is_multi_gpu:
                    self.reduce_parameters()
                torch.nn.utils.clip_grad_norm_(self.actor.parameters(), self.max_grad_norm)
                self.optimizer.step()
                mse_sum += mse.detach()  # summed on the device: one host sync per update, not per minibatch
                n += 1
            self.anchor_weight = max(self.anchor_min, self.anchor_weight * self.anchor_decay)
            if self.anchor_weight < 1e-4:
                self.anchor_weight = 0.0
        losses.update({"anchor_mse": float(mse_sum) / max(n, 1), "anchor_weight": self.anchor_weight})
        return losses

    def save(self) -> dict:
        d = super().save()
        d["anchor_state"] = {"weight": self.anchor_weight}
        return d

    def load(self, loaded_dict, load_cfg, strict):
        r = super().load(loaded_dict, load_cfg, strict)
        s = loaded_dict.get("anchor_state")
        if s:  # configure() runs before a checkpoint is loaded
            self.anchor_weight = float(s["weight"])
        return r
