"""rsl-rl ``VecEnv`` adapter over :class:`~hot_warp.env.TrackingEnv`, with adaptive sampling and the curriculum.

Observations are a ``TensorDict`` with ``policy`` and ``critic`` groups that wrap the env's device buffers;
``extras["time_outs"]`` marks window ends (bootstrapped), ``extras["log"]`` carries every reward term's mean,
the tracking errors, the frame success rate, the curriculum stage and the sampling entropy. Sampling weights
and the curriculum update at PPO-iteration boundaries (every ``steps_per_iteration`` steps), the only place
where the adapter reads device values back to the host.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from .env import TrackingEnv
from .sampling import AdaptiveSampler, Curriculum, CurriculumConfig, SamplingConfig


def _finite_mean(x: torch.Tensor, keep: torch.Tensor | None = None) -> torch.Tensor:
    """Mean over the finite entries (those also in ``keep``, if given; 0 when there are none), without a host sync."""
    ok = torch.isfinite(x) if keep is None else torch.isfinite(x) & keep
    return torch.where(ok, x, torch.zeros_like(x)).sum() / ok.sum().clamp(min=1)


class TimeBudgetReached(Exception):
    """Raised at a PPO-iteration boundary once the wall-clock budget (``HotVecEnv.deadline``) is spent."""


def snapshot_observations(td, views: dict):
    """Copy the env's observation views (``views["obs"]`` [N, O], ``views["privileged"]`` [N, P]: transposed views of
    its feature-major buffers) into the contiguous ``td["policy"]`` / ``td["privileged"]``, zero their non-finite
    entries and return the number of worlds whose policy observation had one (a 0-d tensor, not synchronised).

    The last line of defence (the env resets blown-up worlds and skips non-finite contact rows): a non-finite entry
    would poison the observation normaliser, so it is zeroed here and counted in ``/sim/nonfinite_obs``.
    ``bench/env_throughput.py`` times this copy (``obs_snapshot_ms``), where the observation's transpose lands.
    """
    td["policy"].copy_(views["obs"])
    td["privileged"].copy_(views["privileged"])
    count = (~torch.isfinite(td["policy"])).any(dim=1).sum()
    torch.nan_to_num_(td["policy"], nan=0.0, posinf=0.0, neginf=0.0)
    torch.nan_to_num_(td["privileged"], nan=0.0, posinf=0.0, neginf=0.0)
    return count


class HotVecEnv(VecEnv):
    def __init__(self, env: TrackingEnv, steps_per_iteration: int, sampling: SamplingConfig | None = None,
                 curriculum: CurriculumConfig | None = None, seed: int = 0):
        self.env = env
        self.num_envs = env.num_envs
        self.num_actions = env.num_actions
        self.max_episode_length = env.cfg.episode_length
        self.device = str(env.torch["obs"].device)
        self.cfg = env.cfg
        self.steps_per_iteration = steps_per_iteration
        self.sampler = AdaptiveSampler(env.ref.num_clips, sampling or SamplingConfig())
        self.curriculum = Curriculum(curriculum or CurriculumConfig())
        self.rng = np.random.default_rng(seed)
        self._steps = 0
        self.rollouts = 0
        """PPO rollouts collected (each ends at an iteration boundary)."""
        self.deadline: float | None = None
        """Wall-clock time (``time.time()``) after which the next iteration boundary raises TimeBudgetReached."""
        self.deadline_min_rollouts = 0
        """The deadline is not enforced before this many rollouts (so a run always finishes an update)."""
        self._success_sum = torch.zeros((), device=self.device)
        self._success_n = 0
        self.last_iteration_log: dict = {}
        self._randomized_at: int | None = None
        """``rollouts`` at the last stage-2 object randomisation (None: not yet in this process)."""
        self.iteration_hooks: list = []
        """Callables ``hook(rollouts)`` run at each iteration boundary (before that iteration's update)."""
        env.set_perturb_scale(self.curriculum.perturb_scale)
        env.reset()
        t = env.torch
        # rsl-rl keeps a reference to the observation of step k and copies it into its storage only after step
        # k+1 has run, so the adapter hands out two alternating snapshots of the env's (zero-copy) buffers.
        self._pingpong = [TensorDict({"policy": t["obs"].clone(memory_format=torch.contiguous_format),
                                      "privileged": t["privileged"].clone(memory_format=torch.contiguous_format)},
                                     batch_size=[self.num_envs]) for _ in range(2)]
        self._obs = self._snapshot()
        self.episode_length_buf = t["env_step"]

    def _snapshot(self) -> TensorDict:
        td = self._pingpong[self._steps % 2]
        self._nonfinite_obs = snapshot_observations(td, self.env.torch)
        return td

    def get_observations(self) -> TensorDict:
        return self._obs

    def step(self, actions: torch.Tensor):
        obs, reward, done, info = self.env.step(actions)
        terms = info["reward_terms"]
        metrics = info["metrics"]
        self._success_sum += info["frame_success"].float().mean()
        self._success_n += 1
        # blown-up worlds (reset this step, counted in /metrics/nonfinite_resets) carry NaN, inf or, when only too
        # fast, huge finite errors: skip them all (their reward terms too: one NaN world made the term's mean NaN)
        sane = info["nonfinite"] == 0
        log = {f"/reward/{name}": _finite_mean(terms[:, i], sane) for i, name in enumerate(self.env.term_names)}
        log["/reward/total"] = reward.mean()
        log["/metrics/e_op_cm"] = _finite_mean(metrics[:, 0], sane) * 100.0
        log["/metrics/e_or_deg"] = torch.rad2deg(_finite_mean(metrics[:, 1], sane))
        log["/metrics/e_h_cm"] = _finite_mean(metrics[:, 2], sane) * 100.0
        log["/metrics/contact_acc"] = _finite_mean(metrics[:, 4], sane)
        log["/metrics/frame_success"] = info["frame_success"].float().mean()
        log["/metrics/nonfinite_resets"] = (~sane).float().sum()
        log["/metrics/overspeed_resets"] = (info["nonfinite"] == 2).float().sum()  # finite, a body over max_body_speed
        log["/sim/nonfinite_obs"] = self._nonfinite_obs.float()
        self._steps += 1
        if self._steps % self.steps_per_iteration == 0:
            self._end_of_iteration()
            self.rollouts += 1
            for hook in self.iteration_hooks:
                hook(self.rollouts)
            if self.deadline is not None and self.rollouts >= self.deadline_min_rollouts and time.time() > self.deadline:
                raise TimeBudgetReached
        log.update(self.last_iteration_log)
        self._obs = self._snapshot()
        extras = {"time_outs": info["time_outs"].bool(), "log": log}
        return self._obs, reward, done.long(), extras

    def _end_of_iteration(self) -> None:
        env = self.env
        t = env.torch
        weights = self.sampler.update(t["clip_reward_sum"].cpu().numpy().astype(np.float64), t["clip_reward_count"].cpu().numpy().astype(np.float64))
        t["clip_reward_sum"].zero_()
        t["clip_reward_count"].zero_()
        if weights is not None:
            env.set_clip_weights(weights)
        success = float(self._success_sum.item() / max(self._success_n, 1))
        self._success_sum.zero_()
        self._success_n = 0
        advanced = self.curriculum.update(success)
        if advanced:
            env.set_perturb_scale(self.curriculum.perturb_scale)
        c = self.curriculum.cfg
        if c.randomize_objects and self.curriculum.stage == 2 and (self._randomized_at is None or self.rollouts - self._randomized_at >= max(c.randomize_every, 1)):
            env.randomize_object(self.rng, c.friction_range, c.mass_range)
            self._randomized_at = self.rollouts
        counters = env.counters()
        self.last_iteration_log = {
            "/curriculum/stage": float(self.curriculum.stage),
            "/curriculum/perturb_scale": float(self.curriculum.perturb_scale),
            "/sampling/entropy": self.sampler.entropy(),
            "/sampling/max_weight": float(self.sampler.weights.max()),
            "/sim/overflow_world_steps": float(counters["overflow_worlds"]),
            "/sim/nonfinite_resets_total": float(counters["nonfinite_resets"]),
            "/metrics/iteration_frame_success": success,
        }
        # which limit overflowed (world-steps so far, per kind: nefc = njmax, solver_nconmax, iterations, ...)
        self.last_iteration_log.update({f"/sim/overflow_{k}": float(v) for k, v in counters["overflow_by_kind"].items()})

    def resync(self) -> None:
        """Take a fresh observation snapshot after the env was stepped or reset outside this adapter."""
        self._obs = self._snapshot()

    def state_dict(self) -> dict:
        return {"sampler": self.sampler.state_dict(), "curriculum": self.curriculum.state_dict(), "steps": self._steps,
                "rng": self.rng.bit_generator.state}

    def load_state_dict(self, d: dict) -> None:
        self.sampler.load_state_dict(d["sampler"])
        self.curriculum.load_state_dict(d["curriculum"])
        self._steps = int(d.get("steps", 0))
        if "rng" in d:
            self.rng.bit_generator.state = d["rng"]
        self.env.set_clip_weights(self.sampler.weights)
        self.env.set_perturb_scale(self.curriculum.perturb_scale)
        self.env.reset()
        self._obs = self._snapshot()
