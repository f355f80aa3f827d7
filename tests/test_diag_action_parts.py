"""bench/diag/action_parts.py on the CPU: zeroing both parts of a residual policy's action is its start (the squeezed
Open-Loop) on the same episodes, and a trained policy's parts are rolled out apart."""

import argparse
import os
import sys

from .envutil import tiny_residual_run

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

from bench.diag import action_parts  # noqa: E402


def test_the_zeroed_action_is_the_start_and_the_parts_are_rolled_out_apart(tmp_path):
    data, run = tiny_residual_run(tmp_path)

    def measure(checkpoint):
        return action_parts.measure(argparse.Namespace(checkpoint=os.path.join(run, checkpoint), data=data, skill="grasp",
                                                       clips=2, seeds=1, num_envs=2, device="cpu"))

    start, trained = measure("start.pt"), measure("model_0.pt")
    assert list(trained) == list(action_parts.WAYS)
    assert all(r == start["full"] for r in start.values())  # the start's action is zero: every way is the same
    assert trained["neither"] == start["full"]  # both parts zeroed: the start, on the same episodes
    assert trained["full"] != trained["neither"]
    assert trained["wrist only"] != trained["neither"] and trained["fingers only"] != trained["neither"]
    assert all(r["episodes"] == 2 for r in trained.values())
