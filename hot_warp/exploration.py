"""Exploration noise correlated in time for PPO's fixed-std Gaussian policy (an option; white noise is the paper's).

rsl-rl's ``GaussianDistribution`` draws a fresh ``N(0, 1)`` per action dimension every step, which barely turns a
held object on Rotate where offsets held for several frames do (docs/experiments/rotate.md). This distribution keeps
the Gaussian marginal and changes only how consecutive samples relate: per world and action dimension the unit noise
is an AR(1) (discrete Ornstein–Uhlenbeck) process

    ε_t = a · ε_{t-1} + sqrt(1 - a²) · n_t,   n_t ~ N(0, 1),   a = exp(-1 / correlation_frames),

so each ε_t is still ``N(0, 1)`` and the action ``mean + std · ε_t`` has the marginal density that ``log_prob`` scores
(PPO's ratio uses that marginal, as colored-noise PPO does; Hollenstein et al., AAAI 2024). Only the dimensions from
``correlated_from`` on are correlated (the fingers: the wrist's accumulated residual target would random-walk farther
under correlated noise); the others stay white. Mean actions at test time are unaffected. A world that resets starts
its next episode with fresh stationary noise (``NoiseResettingMLPModel`` passes PPO's per-step ``dones`` on), so no
episode inherits the previous one's offsets.
"""

import math

import torch
from rsl_rl.models import MLPModel
from rsl_rl.modules.distribution import GaussianDistribution


class CorrelatedGaussianDistribution(GaussianDistribution):
    """``GaussianDistribution`` whose samples are AR(1)-correlated in time over the dimensions ``[correlated_from:]``."""

    def __init__(self, output_dim: int, correlation_frames: float = 10.0, correlated_from: int = 0, **kwargs) -> None:
        """Args:
        output_dim: action dimensions.
        correlation_frames: e-folding time of the noise's autocorrelation [policy steps], > 0.
        correlated_from: first correlated dimension (0 ≤ it ≤ output_dim); the ones before it get white noise.
        **kwargs: ``GaussianDistribution``'s (``init_std``, ``std_range``, ``std_type``, ``learn_std``).
        """
        super().__init__(output_dim, **kwargs)
        if not correlation_frames > 0.0:
            raise ValueError(f"correlation_frames must be > 0 (got {correlation_frames})")
        if not 0 <= correlated_from <= output_dim:
            raise ValueError(f"correlated_from must be in [0, {output_dim}] (got {correlated_from})")
        self.correlation_frames = float(correlation_frames)
        self.correlated_from = int(correlated_from)
        self.coef = math.exp(-1.0 / self.correlation_frames)
        # plain attribute, not a buffer: checkpoints stay those of GaussianDistribution
        self._eps: torch.Tensor | None = None

    def sample(self) -> torch.Tensor:
        """``mean + std · ε`` with ε white on the first dimensions and AR(1) on the rest; ε persists across calls."""
        mean, std = self._distribution.mean, self._distribution.stddev  # type: ignore[union-attr]
        n = torch.randn_like(mean)
        if self._eps is None or self._eps.shape != mean.shape or self._eps.device != mean.device:
            eps = n  # first draw, or another batch (an eval env): start stationary
        else:
            eps = n.clone()
            c = self.correlated_from
            eps[..., c:] = self.coef * self._eps[..., c:] + math.sqrt(1.0 - self.coef**2) * n[..., c:]
        self._eps = eps
        return mean + std * eps

    def reset_noise(self, dones: torch.Tensor) -> None:
        """Redraw ε from the stationary N(0, 1) for the worlds whose ``dones`` entry is set ([N], bool or 0/1)."""
        if self._eps is None:
            return
        mask = dones.reshape(-1).to(device=self._eps.device, dtype=torch.bool)
        if mask.shape[0] != self._eps.shape[0]:
            raise ValueError(f"dones has {mask.shape[0]} worlds, the noise {self._eps.shape[0]}")
        # a fixed-size select, not a boolean index: PPO calls this every env step, and this keeps it free of host syncs
        self._eps = torch.where(mask[:, None], torch.randn_like(self._eps), self._eps)


class NoiseResettingMLPModel(MLPModel):
    """rsl-rl's ``MLPModel`` whose ``reset(dones)`` (PPO calls it after every env step) redraws the correlated noise of
    the worlds that just reset. Same parameters and state dict as ``MLPModel``: checkpoints load into either."""

    def reset(self, dones: torch.Tensor | None = None, hidden_state=None) -> None:
        """Forward ``dones`` to the distribution's ``reset_noise`` (no-op without dones or for a white distribution)."""
        if dones is not None and hasattr(self.distribution, "reset_noise"):
            self.distribution.reset_noise(dones)
