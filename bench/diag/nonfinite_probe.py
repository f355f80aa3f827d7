"""Non-finite resets of a policy under training-time randomisation, per world (CPU).

    python bench/diag/nonfinite_probe.py DATA_SPLIT CHECKPOINT [SCALE_PROB] [NOISE] [STEPS]

Builds 2 worlds per Move clip of DATA_SPLIT with object-scale randomisation (``scale_prob``, default 0.2, as in
training), draws the stage-2 friction/mass randomisation (0.7–1.3), resets at random frames with perturbation
scale 1.0, then steps the checkpoint's mean action plus Gaussian noise (default 0.055, the training std) for STEPS
(default 120) steps, and prints the env's counters (non-finite resets, overflowing world-steps per kind) and the
non-finite resets per world (scaled / unscaled, and the worlds with more than one).

Session 6, `data/bottle/test` and the session-6 Move teacher (model_819): 19 resets in 222 × 120 world-steps, 16
of them one world (scale 0.88) that blew up once (over-speed) and then went NaN on the first step after each of its
15 resets, because the reset left the solver's NaN warm start in place; with the reset clearing it, 5.
"""

import sys

import numpy as np
import torch

from hot_warp.config import EnvConfig
from hot_warp.env import TrackingEnv
from hot_warp.eval import env_obs, load_policy
from hot_warp.hop.clips import ClipDataset
from hot_warp.train import select_skills


def main(argv):
    ds = select_skills(ClipDataset.load(argv[0]), ["move"])
    scale_prob = float(argv[2]) if len(argv) > 2 else 0.2
    noise = float(argv[3]) if len(argv) > 3 else 0.055
    steps = int(argv[4]) if len(argv) > 4 else 120
    env = TrackingEnv(EnvConfig(num_envs=2 * len(ds.clip_start), device="cpu", perturb_scale=1.0, scale_prob=scale_prob), ds)
    policy, _ = load_policy(argv[1], env)
    env.randomize_object(np.random.default_rng(0), (0.7, 1.3), (0.7, 1.3))
    env.reset()
    g = torch.Generator().manual_seed(0)
    bad = np.zeros(env.num_envs, dtype=int)
    for _ in range(steps):
        with torch.inference_mode():
            a = policy(env_obs(env))
            a = a + noise * torch.randn(a.shape, generator=g)
        env.step(a)
        bad += env.torch["nonfinite"].cpu().numpy() != 0
    s = env.obj_scale.numpy()
    print(f"{env.num_envs} worlds x {steps} steps, scale_prob {scale_prob}, noise {noise}: {env.counters()}")
    print(f"non-finite resets: {bad[s != 1].sum()} in {(s != 1).sum()} scaled worlds, {bad[s == 1].sum()} in {(s == 1).sum()} unscaled")
    many = np.flatnonzero(bad > 1)
    print("worlds with more than one (world, scale, resets):", [(int(w), round(float(s[w]), 2), int(bad[w])) for w in many])


if __name__ == "__main__":
    main(sys.argv[1:])
