"""Teacher-student distillation's algorithm: several per-skill teachers routed by each world's clip, and the student's
PPO with behaviour cloning onto them under the paper's DAgger schedule (``python -m hot_warp.distill`` runs it).

This extends rsl-rl's PPO (the algorithm, storage, runner and logging are rsl-rl's); rsl-rl's own single-teacher
``Distillation`` does not route several teachers or mix in RL, which the paper needs.
"""

from __future__ import annotations

import torch

from .cli import UserError
from .policy import load_actor
from .ppo import HotPPO
from .runs import latest_checkpoint, read_run_config


def routed_actions(actors, idx, obs):
    """Actions [N, A] where world i takes ``actors[idx[i]](obs)`` (every actor sees the whole batch)."""
    out = None
    for k, actor in enumerate(actors):
        a = actor(obs).detach()
        out = a if out is None else torch.where((idx == k).unsqueeze(1), a, out)
    return out


def teacher_index(env, skill_to_teacher: dict, device: str):
    """A function returning each world's teacher index [N] from the skill of the clip it currently tracks."""
    per_clip = torch.tensor([skill_to_teacher.get(env.ref.skills[s], 0) for s in env.ref.skill_id], device=device, dtype=torch.long)
    env_clip = env.torch["env_clip"]
    return lambda: per_clip[env_clip.long()]


class TeacherStudentPPO(HotPPO):
    """PPO whose actor (the student) is also cloned onto routed teachers, with a DAgger schedule."""

    def configure(self, teachers, teacher_of_env, stage1: int, stage2: int, ev_threshold: float = 0.6,
                  ev_window: int = 3, bc_decay: float = 0.99, bc_min: float = 0.1) -> None:
        self.teachers = teachers
        self.teacher_of_env = teacher_of_env
        self.stage1, self.stage2 = stage1, stage2
        self.ev_threshold, self.ev_window = ev_threshold, ev_window
        self.bc_decay, self.bc_min = bc_decay, bc_min
        self.iteration = 0
        self.ev_history: list[float] = []
        self.rl_enabled = False
        self.bc_weight = 1.0
        st = self.storage
        self.teacher_actions = torch.zeros(st.num_transitions_per_env, st.num_envs, st.actions.shape[-1], device=self.device)

    @property
    def teacher_prob(self) -> float:
        if self.iteration < self.stage1:
            return 1.0
        if self.iteration < self.stage2:
            return 1.0 - (self.iteration - self.stage1) / max(self.stage2 - self.stage1, 1)
        return 0.0

    def act(self, obs):
        student = super().act(obs)
        teacher = routed_actions(self.teachers, self.teacher_of_env(), obs)
        self.teacher_actions[self.storage.step].copy_(teacher)
        p = self.teacher_prob
        if p <= 0.0:
            return student
        mask = torch.rand(student.shape[0], device=student.device) < p
        executed = torch.where(mask.unsqueeze(1), teacher, student)
        self.transition.actions = executed
        self.transition.actions_log_prob = self.actor.get_output_log_prob(executed).detach()
        return executed

    def explained_variance(self) -> float:
        st = self.storage
        var = torch.var(st.returns)
        return float(1.0 - torch.var(st.returns - st.values) / (var + 1e-8))

    def update(self):
        ev = self.explained_variance()
        self.ev_history = (self.ev_history + [ev])[-self.ev_window :]
        if (not self.rl_enabled and self.iteration >= self.stage2 and len(self.ev_history) == self.ev_window
                and min(self.ev_history) > self.ev_threshold):
            self.rl_enabled = True
        if self.rl_enabled:
            self.bc_weight = max(self.bc_min, self.bc_weight * self.bc_decay)
        st = self.storage
        # views into the rollout: PPO's update() only rewinds the storage's write cursor, the data stays
        obs = st.observations.flatten(0, 1)
        target = self.teacher_actions.flatten(0, 1)
        returns = st.returns.flatten(0, 1)
        losses = {}
        if self.rl_enabled:
            # PPO first: its ratios divide by the log-probs of the policy that acted, so no behaviour-cloning step
            # may move the actor before it (with BC first, the log-prob at PPO's entry was 6.6 nats off in the test)
            losses = super().update()
        total = target.shape[0]
        mb = max(1, total // self.num_mini_batches)
        bc_sum = torch.zeros((), device=target.device)  # on the device: one host sync per update, not per minibatch
        v_sum = torch.zeros((), device=target.device)
        n = 0
        for _ in range(self.num_learning_epochs):
            perm = torch.randperm(total, device=target.device)
            for s in range(0, total, mb):
                ids = perm[s : s + mb]
                o = obs[ids]
                bc = torch.nn.functional.mse_loss(self.actor(o), target[ids])
                loss = self.bc_weight * bc
                if not self.rl_enabled:
                    v = torch.nn.functional.mse_loss(self.critic(o), returns[ids])
                    loss = loss + self.value_loss_coef * v
                    v_sum += v.detach()
                self.optimizer.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(list(self.actor.parameters()) + list(self.critic.parameters()), self.max_grad_norm)
                self.optimizer.step()
                bc_sum += bc.detach()
                n += 1
        if not self.rl_enabled:
            self.actor.update_normalization(obs)
            self.critic.update_normalization(obs)
            st.clear()
            losses = {"value": float(v_sum) / max(n, 1)}
        losses.update({"behavior": float(bc_sum) / max(n, 1), "explained_variance": ev, "teacher_prob": self.teacher_prob,
                       "rl_enabled": float(self.rl_enabled), "bc_weight": self.bc_weight})
        self.iteration += 1
        return losses

    def save(self) -> dict:
        d = super().save()
        d["distill_state"] = {"iteration": self.iteration, "ev_history": self.ev_history, "rl_enabled": self.rl_enabled,
                              "bc_weight": self.bc_weight}
        return d

    def load(self, loaded_dict, load_cfg, strict):
        r = super().load(loaded_dict, load_cfg, strict)
        s = loaded_dict.get("distill_state")
        if s:
            self.iteration, self.ev_history = s["iteration"], s["ev_history"]
            self.rl_enabled, self.bc_weight = s["rl_enabled"], s["bc_weight"]
        return r


def load_teacher_actor(run_dir: str, env):
    """(actor, skills) of a teacher run's newest checkpoint."""
    saved = read_run_config(run_dir)
    ckpt = latest_checkpoint(run_dir)
    if ckpt is None:
        raise UserError(f"teacher {run_dir} has no checkpoint")
    return load_actor(ckpt, env, saved["preset"]), saved["skills"]
