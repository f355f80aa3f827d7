"""rsl-rl's PPO with an update that does not wait on the device after every minibatch.

rsl-rl's ``PPO.update`` reads three losses back to the host after each minibatch (``.item()``), so the CPU stops
queueing the next minibatch's launches until the device has finished the current one. :class:`HotPPO` keeps the
losses on the device and reads them once per update; the arithmetic (clipped surrogate, clipped value loss,
entropy bonus, gradient clipping per network, the KL-adaptive learning rate) is rsl-rl's. Recurrent models, RND
and symmetry augmentation, which the project does not use, take rsl-rl's own update.
"""

from __future__ import annotations

import torch
from rsl_rl.algorithms import PPO


class HotPPO(PPO):
    """PPO (rsl-rl 5.x) whose feed-forward update synchronises with the device once, at its end."""

    def update(self) -> dict[str, float]:
        if self.actor.is_recurrent or self.critic.is_recurrent or self.rnd or self.symmetry:
            return super().update()
        sums = torch.zeros(3, device=self.device)  # value, surrogate, entropy
        n = 0
        for batch in self.storage.mini_batch_generator(self.num_mini_batches, self.num_learning_epochs):
            if self.normalize_advantage_per_mini_batch:
                with torch.no_grad():
                    batch.advantages = (batch.advantages - batch.advantages.mean()) / (batch.advantages.std() + 1e-8)
            with torch.amp.autocast(device_type=torch.device(self.device).type, enabled=self.use_mixed_precision,
                                    dtype=torch.bfloat16):
                self.actor(batch.observations, stochastic_output=True)
                log_prob = self.actor.get_output_log_prob(batch.actions)
                values = self.critic(batch.observations)
                entropy = self.actor.output_entropy
                if self.desired_kl is not None and self.schedule == "adaptive":
                    self._adapt_learning_rate(batch.old_distribution_params, self.actor.output_distribution_params)
                advantages = torch.squeeze(batch.advantages)
                ratio = torch.exp(log_prob - torch.squeeze(batch.old_actions_log_prob))
                surrogate = torch.max(-advantages * ratio,
                                      -advantages * torch.clamp(ratio, 1.0 - self.clip_param, 1.0 + self.clip_param)).mean()
                if self.use_clipped_value_loss:
                    clipped = batch.values + (values - batch.values).clamp(-self.clip_param, self.clip_param)
                    value_loss = torch.max((values - batch.returns).pow(2), (clipped - batch.returns).pow(2)).mean()
                else:
                    value_loss = (batch.returns - values).pow(2).mean()
                loss = surrogate + self.value_loss_coef * value_loss - self.entropy_coef * entropy.mean()
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if self.is_multi_gpu:
                self.reduce_parameters()
            torch.nn.utils.clip_grad_norm_(self.actor.parameters(), self.max_grad_norm)
            torch.nn.utils.clip_grad_norm_(self.critic.parameters(), self.max_grad_norm)
            self.optimizer.step()
            sums += torch.stack([value_loss.detach(), surrogate.detach(), entropy.mean().detach()]).float()
            n += 1
        obs = self.storage.observations.flatten(0, 1)
        self.actor.update_normalization(obs)
        self.critic.update_normalization(obs)
        value, surrogate, entropy = (sums / max(n, 1)).tolist()
        self.storage.clear()
        return {"value": value, "surrogate": surrogate, "entropy": entropy}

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
