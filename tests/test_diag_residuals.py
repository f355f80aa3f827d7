"""bench/diag/residuals.py on the CPU: a residual run's start (the zeroed output layer, the squeezed Open-Loop) adds
nothing anywhere, and a trained policy's finger residual is measured along the clips' squeeze."""

import argparse
import os
import sys

import numpy as np

from hot_warp.hop.clips import ClipDataset

from .envutil import save_hover_dataset, tiny_residual_run

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

from bench.diag import residuals  # noqa: E402


def _squeezed(root: str, split: str, clips: int, skill: str = "grasp") -> None:
    """Hover clips whose finger PD command closes every DoF 0.1 rad beyond the pose (a squeeze on every frame)."""
    save_hover_dataset(root, split, clips=clips, skill=skill)
    path = os.path.join(root, split)
    ds = ClipDataset.load(path)
    ds.finger_target[:] = ds.finger_q + 0.1
    ds.save(path)


def test_the_start_adds_nothing_and_a_trained_policy_is_measured_along_the_squeeze(tmp_path):
    data, run = tiny_residual_run(tmp_path, save=_squeezed)

    def measure(checkpoint):
        args = argparse.Namespace(checkpoint=os.path.join(run, checkpoint), data=data, skill="grasp", clips=2, seeds=1,
                                  num_envs=2, device="cpu", bins=4, json="")
        return residuals.measure(args)

    start, trained = measure("start.pt"), measure("model_0.pt")
    for sums in (start, trained):
        # two 40-frame clips, each padded by a frame (the paper protocol steps into its last frame)
        assert sums["steps"].sum() == 2 * 40 and np.array_equal(sums["squeeze_steps"], sums["steps"])
    for key in ("squeeze", "finger", "wrist_mm", "wrist_deg"):
        assert np.all(start[key] == 0.0), key  # the zero action: the squeezed Open-Loop
    assert np.all(trained["finger"] > 0.0) and np.all(np.abs(trained["squeeze"]) <= trained["finger"] + 1e-12)
