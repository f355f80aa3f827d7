"""bench/diag/action_noise.py on the CPU: σ = 0 is the policy's mean action (the start's rollout is its Open-Loop one),
a σ > 0 changes the episodes, each draw its own, and the same seed draws the same noise."""

import argparse
import os
import sys

import pytest

from .envutil import tiny_residual_run

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

from bench.diag import action_noise  # noqa: E402


def test_noise_arms_differ_from_the_mean_action_and_repeat_per_seed(tmp_path):
    data, run = tiny_residual_run(tmp_path)
    args = argparse.Namespace(checkpoint=os.path.join(run, "model_0.pt"), baseline=os.path.join(run, "start.pt"), data=data,
                              skill="grasp", clips=2, seeds=1, num_envs=2, device="cpu", sigmas=[0.0, 0.5], draws=2, kind="white",
                              parts="all")
    res = action_noise.measure(args)
    assert list(res) == ["checkpoint", "baseline"]
    for name in res:
        mean, noisy = res[name][0.0], res[name][0.5]
        assert len(mean["sr"]) == 1 and len(noisy["sr"]) == 2 and noisy["episodes"] == 2
        assert noisy["e_h"] != pytest.approx(mean["e_h"], rel=1e-6)  # σ = 0.5 moves the hand off the mean action's path
    again = action_noise.measure(argparse.Namespace(**{**vars(args), "sigmas": [0.5], "draws": 2}))
    assert again["baseline"][0.5] == res["baseline"][0.5]  # seeded draws: the same noise, the same episodes
    for kind, parts in (("constant", "all"), ("white", "wrist"), ("white", "fingers")):
        other = action_noise.measure(argparse.Namespace(**{**vars(args), "sigmas": [0.5], "kind": kind, "parts": parts}))
        assert other["baseline"][0.5]["e_h"] != pytest.approx(res["baseline"][0.5]["e_h"], rel=1e-6)


def test_bad_sigmas_are_one_line_errors(tmp_path):
    with pytest.raises(SystemExit, match="--sigmas x: not comma-separated numbers"):
        action_noise.main(["--checkpoint", str(tmp_path / "m.pt"), "--data", str(tmp_path), "--skill", "grasp", "--sigmas", "x"])


def test_noise_kinds_and_parts():
    """``constant`` holds one offset per world for the episode, ``white`` draws anew every step; ``parts`` leaves the
    other components at the mean action."""
    import torch

    def zero(obs):
        return torch.zeros(obs.shape[0], 10)

    obs = torch.zeros(3, 4)
    const = action_noise.noisy(zero, 0.1, 0, "constant", "wrist")
    a, b = const(obs), const(obs)
    assert torch.equal(a, b) and (a[:, :6] != 0).all() and (a[:, 6:] == 0).all()
    white = action_noise.noisy(zero, 0.1, 0, "white", "fingers")
    a, b = white(obs), white(obs)
    assert not torch.equal(a, b) and (a[:, :6] == 0).all() and (a[:, 6:] != 0).all()
    assert torch.equal(action_noise.noisy(zero, 0.1, 0, "white", "fingers")(obs), a)  # the same seed, the same draw
