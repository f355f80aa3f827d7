"""Adaptive clip sampling and the two-stage domain-randomisation curriculum.

Adaptive sampling (paper appendix "Adaptive Sampling"): each clip keeps a running mean reward ``r̄_i``; clips
are drawn with ``p_i ∝ exp(-λ_s · r̄_i)`` (λ_s = 10), refreshed every ``refresh_every`` PPO iterations from the
per-clip reward sums the env accumulates on the device. A clip never seen keeps the optimistic prior r̄ = 0
(the hardest), so every clip is tried early.

Curriculum (paper appendix "Domain Randomization Settings"): stage 1 uses a low perturbation scale and no
physical-property randomisation; stage 2 (entered when the measured frame success rate over a window of
iterations reaches ``advance_success``) raises the perturbations to full strength and randomises the object's
friction and mass per world.
"""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass
class SamplingConfig:
    lambda_s: float = 10.0
    """Reweighting coefficient λ_s (paper: 10; 0 = uniform)."""
    refresh_every: int = 1
    """PPO iterations between refreshes of the sampling distribution."""
    ema: float = 0.3
    """Weight of the newest per-clip mean reward in the running mean."""


class AdaptiveSampler:
    def __init__(self, num_clips: int, cfg: SamplingConfig):
        self.cfg = cfg
        self.mean_reward = np.zeros(num_clips)
        self.seen = np.zeros(num_clips, dtype=bool)
        self.weights = np.full(num_clips, 1.0 / num_clips)
        self.iteration = 0

    def update(self, reward_sum: np.ndarray, reward_count: np.ndarray) -> np.ndarray | None:
        """Fold one iteration's per-clip sums in; return new weights on refresh iterations, else None."""
        has = reward_count > 0
        batch_mean = np.where(has, reward_sum / np.maximum(reward_count, 1.0), 0.0)
        fresh = has & ~self.seen
        self.mean_reward[fresh] = batch_mean[fresh]
        old = has & self.seen
        self.mean_reward[old] = (1 - self.cfg.ema) * self.mean_reward[old] + self.cfg.ema * batch_mean[old]
        self.seen |= has
        self.iteration += 1
        if self.iteration % self.cfg.refresh_every:
            return None
        logits = -self.cfg.lambda_s * self.mean_reward
        w = np.exp(logits - logits.max())
        self.weights = w / w.sum()
        return self.weights

    def entropy(self) -> float:
        """Entropy of the sampling distribution normalised by log(N) (1 = uniform)."""
        w = self.weights[self.weights > 0]
        n = len(self.weights)
        return float(-(w * np.log(w)).sum() / np.log(n)) if n > 1 else 1.0

    def state_dict(self) -> dict:
        return {"mean_reward": self.mean_reward.tolist(), "seen": self.seen.tolist(), "weights": self.weights.tolist(), "iteration": self.iteration}

    def load_state_dict(self, d: dict) -> None:
        if len(d["mean_reward"]) != len(self.mean_reward):
            # a resume continues the same curves: on another dataset the per-clip state would mean other clips
            raise ValueError(f"the saved clip sampler covers {len(d['mean_reward'])} training clips, this dataset has "
                             f"{len(self.mean_reward)}")
        self.mean_reward = np.asarray(d["mean_reward"], dtype=np.float64)
        self.seen = np.asarray(d["seen"], dtype=bool)
        self.weights = np.asarray(d["weights"], dtype=np.float64)
        self.iteration = int(d["iteration"])


@dataclasses.dataclass
class CurriculumConfig:
    stage1_perturb_scale: float = 0.3
    """Perturbation probability/amplitude multiplier in stage 1."""
    stage2_perturb_scale: float = 1.0
    advance_success: float = 0.8
    """Stage 2 starts once the mean frame success rate over ``window`` iterations reaches this."""
    window: int = 5
    friction_range: tuple[float, float] = (0.7, 1.3)
    """Stage-2 multiplier range on the object's friction."""
    mass_range: tuple[float, float] = (0.7, 1.3)
    """Stage-2 multiplier range on the object's mass (density)."""
    randomize_every: int = 10
    """Stage-2 friction and mass multipliers are redrawn every this many iterations (each redraw re-derives the
    solver's mass-dependent constants over all worlds: about 65 ms at 8,192 worlds on an H200)."""
    randomize_objects: bool = True
    """Stage 2 randomises the object's friction and mass (False: never; ``hot_warp.train --no-augmentation``)."""


NO_AUGMENTATION = {"stage1_perturb_scale": 0.0, "stage2_perturb_scale": 0.0, "randomize_objects": False}
"""The :class:`CurriculumConfig` fields of a run without data augmentation (``--no-augmentation``): perturbation scale
0 in both stages (resets at the reference state exactly, no pushes) and no stage-2 friction / mass randomisation."""


def _skill_permutation(ds, skill: str, seed: int) -> np.ndarray:
    """The clips of ``skill`` in ``ds`` (indices) in the order drawn from ``(seed, skill index)``."""
    k = list(ds.manifest["skills"]).index(skill)
    own = np.flatnonzero(np.asarray(ds.skill_id) == k)
    return own[np.random.default_rng([seed, k]).permutation(len(own))]


def clip_budget(ds, skills, max_clips: int | None, seed: int, held_out: int = 0) -> list[int]:
    """Indices (ascending) of ``max_clips`` clips of each skill of ``skills`` in the dataset ``ds``, the data-volume
    ablation's training set: the first ``max_clips`` of a permutation of each skill's clips drawn from ``(seed, skill
    index)``, so one seed's 10 clips are among its 100 and those among its 1,000. The last ``held_out`` clips of each
    permutation are never drawn (:func:`held_out_clips`, the validation clips); ``max_clips`` None: all the others.

    Raises:
        ValueError: a skill has fewer than ``max_clips`` clips besides its ``held_out`` ones.
    """
    keep = []
    for skill in skills:
        order = _skill_permutation(ds, skill, seed)
        usable = len(order) - held_out
        count = usable if max_clips is None else max_clips
        if usable < max(count, 1):
            held = f" besides {held_out} validation clips" if held_out else ""
            raise ValueError(f"--max-clips {count}: the dataset has {usable} training clips of {skill}{held}")
        keep += order[:count].tolist()
    return sorted(int(i) for i in keep)


def held_out_clips(ds, skills, count: int, seed: int) -> list[int]:
    """Indices (ascending) of ``count`` clips of each skill of ``skills`` in ``ds`` held out of training to validate
    the trained policy against its start: the last ``count`` of :func:`clip_budget`'s permutation of each skill."""
    keep = []
    for skill in skills:
        order = _skill_permutation(ds, skill, seed)
        if count >= len(order):
            raise ValueError(f"{count} validation clips: the dataset has {len(order)} training clips of {skill}")
        keep += order[len(order) - count:].tolist()
    return sorted(int(i) for i in keep)


class Curriculum:
    def __init__(self, cfg: CurriculumConfig):
        self.cfg = cfg
        self.stage = 1
        self.history: list[float] = []

    @property
    def perturb_scale(self) -> float:
        return self.cfg.stage1_perturb_scale if self.stage == 1 else self.cfg.stage2_perturb_scale

    def update(self, frame_success: float) -> bool:
        """Record one iteration's frame success rate; return True when the stage advanced."""
        self.history.append(float(frame_success))
        self.history = self.history[-self.cfg.window :]
        if self.stage == 1 and len(self.history) == self.cfg.window and np.mean(self.history) >= self.cfg.advance_success:
            self.stage = 2
            return True
        return False

    def state_dict(self) -> dict:
        return {"stage": self.stage, "history": list(self.history)}

    def load_state_dict(self, d: dict) -> None:
        self.stage = int(d["stage"])
        self.history = list(d["history"])
