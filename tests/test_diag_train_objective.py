"""bench/diag/train_objective.py on the CPU: a run's checkpoint and its start in the run's training env, from the same
first resets, with every world-step counted once in the steps-since-reset bins."""

import json
import os
import sys

import numpy as np

from hot_warp.evaluation import load_policy, run_config

from .envutil import tiny_residual_run

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

from bench.diag import train_objective  # noqa: E402


def test_arms_share_their_resets_and_every_step_lands_in_one_age_bin(tmp_path):
    from hot_warp.env import TrackingEnv
    from hot_warp.hop.clips import ClipDataset

    data, run = tiny_residual_run(tmp_path, "--episode-length", "12")
    cfg = run_config(os.path.join(run, "model_0.pt"), "cpu")
    assert cfg.episode_length == 12  # the flag reached the run's env
    cfg.num_envs = 3
    env = TrackingEnv(cfg, ClipDataset.load(os.path.join(data, "train")))
    start = load_policy(os.path.join(run, "start.pt"), env)[0]
    edges = [5, 12]
    a = train_objective.measure(env, start, 30, 0.0, 7, edges)
    b = train_objective.measure(env, start, 30, 0.0, 7, edges)  # the env has stepped 30 times since a's reset
    assert a == b
    assert sum(a["steps_by_age"]) == 30 * 3
    assert a["steps_by_age"][2] == 0 and a["steps_by_age"][1] > 0  # the 12-step cap: ages 0-11 only
    pooled = sum(sr * n for sr, n in zip(a["sr_by_age"], a["steps_by_age"]) if n) / (30 * 3)
    assert np.isclose(pooled, a["frame_sr"])
    assert a["episodes_ended"] >= 30 * 3 // 12  # every world ends an episode at least every 12 steps
    assert list(a["terms"]) == list(env.term_names) and all(0.0 < v <= 1.0 for v in a["terms"].values())
    noisy = train_objective.measure(env, start, 30, 0.5, 7, edges)
    assert noisy != a

    out = str(tmp_path / "out.json")
    assert train_objective.main(["--checkpoint", os.path.join(run, "model_0.pt"), "--data", data, "--skill", "grasp",
                                 "--steps", "6", "--num-envs", "2", "--noise", "0", "--json", out]) == 0
    arms = json.load(open(out))["arms"]
    assert list(arms) == ["baseline, noise 0", "checkpoint, noise 0"]


def test_default_noise_is_the_runs_own_std(tmp_path):
    """Without --noise the noisy arms use the run's exploration std per component, as its checkpoint holds it."""
    import torch

    data, run = tiny_residual_run(tmp_path, "--action-std", "0.02", "--wrist-action-std", "0.01")
    std, label = train_objective.run_std(os.path.join(run, "model_0.pt"), "cpu")
    assert label == "wrist 0.01, fingers 0.02"
    assert torch.allclose(std[:6], torch.tensor(0.01)) and torch.allclose(std[6:], torch.tensor(0.02))
    out = str(tmp_path / "out.json")
    assert train_objective.main(["--checkpoint", os.path.join(run, "model_0.pt"), "--data", data, "--skill", "grasp",
                                 "--steps", "4", "--num-envs", "2", "--json", out]) == 0
    assert list(json.load(open(out))["arms"]) == ["baseline, noise 0", "baseline, noise wrist 0.01, fingers 0.02",
                                                  "checkpoint, noise 0", "checkpoint, noise wrist 0.01, fingers 0.02"]
