"""bench/train_throughput.py on the CPU: the stages of a training iteration add up to the iteration."""

import json
import os

import pytest

from .test_train import _dataset


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    tmp = str(tmp_path_factory.mktemp("data"))
    _dataset(tmp, "train")
    return tmp


def test_stage_breakdown_adds_up_to_the_iteration(data, tmp_path):
    from bench.train_throughput import main

    out = str(tmp_path / "tt")
    assert main(["--data", data, "--skill", "freemove", "--worlds", "4", "--device", "cpu", "--preset", "tiny",
                 "--variants", "hot,rsl_rl", "--iterations", "3", "--warmup", "1", "--physics-steps", "2", "--out", out]) == 0
    (rec,) = json.load(open(out + ".json"))
    assert rec["worlds"] == 4 and rec["physics_only_env_steps_per_s"] > 0 and rec["env_only_env_steps_per_s"] > 0
    hot, base = rec["variants"]
    assert hot["variant"] == "hot" and base["variant"] == "rsl_rl" and "stages_ms" not in base
    stages = hot["stages_ms"]
    # every stage of the loop was seen, the env step split into its physics and its MDP kernels
    for name in ("policy", "adapter", "mdp", "physics", "sampling", "storage", "logging", "returns", "ppo_update", "normalisation"):
        assert stages.get(name, 0.0) > 0.0, name
    # the stages tile the iteration: their sum is the host's clock around the same iterations
    assert hot["stages_sum_ms"] == pytest.approx(hot["stages_wall_ms"], rel=0.02)
    assert stages["physics"] > stages["mdp"]
    for v in (hot, base):
        assert v["env_steps_per_s"] == pytest.approx(4 * 4 / (v["iteration_ms"] / 1e3))
        assert v["ratio"] == pytest.approx(v["env_steps_per_s"] / rec["physics_only_env_steps_per_s"])
    md = open(out + ".md").read()
    assert "| hot |" in md and "| rsl_rl |" in md and "physics" in md


def test_hot_loop_logs_what_the_rsl_rl_loop_logs(data, tmp_path):
    """The project's loop writes the same TensorBoard scalars as rsl-rl's (same keys, same step mean)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from hot_warp.train import main

    keys = {}
    for loop in ("hot", "rsl_rl"):
        runs = str(tmp_path / loop)
        assert main(["--data", data, "--skills", "freemove", "--preset", "tiny", "--device", "cpu", "--max-iterations", "2",
                     "--runs", runs, "--no-eval", "--run-name", "r"] + ["--loop", loop]) == 0
        acc = EventAccumulator(os.path.join(runs, "r"))
        acc.Reload()
        keys[loop] = set(acc.Tags()["scalars"])
        if loop == "hot":
            hot_acc = acc
        else:
            base_acc = acc
    assert keys["hot"] == keys["rsl_rl"]
    # same seed, same env, same algorithm: the first iteration's logged means agree
    for key in ("/reward/total", "/metrics/e_h_cm", "Train/mean_reward"):
        if key in keys["hot"]:
            a = hot_acc.Scalars(key)[0].value
            b = base_acc.Scalars(key)[0].value
            assert a == pytest.approx(b, rel=1e-4, abs=1e-6), key
