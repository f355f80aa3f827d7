"""Fault test: ``python -m hot_warp.train`` killed with SIGKILL at a random point after its first checkpoints, then
``--resume``: at most one save interval of iterations is lost, the run's config.json is unchanged and the resumed run
keeps the run's save interval."""

import json
import os
import random
import re
import subprocess
import sys
import time

from .test_train import _dataset

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SAVE_INTERVAL = 3


def _logged_iterations(path: str) -> list[int]:
    with open(path, errors="replace") as f:
        return [int(m) for m in re.findall(r"Learning iteration (\d+)/", f.read())]


def test_kill_9_then_resume_loses_at_most_one_save_interval(tmp_path):
    import torch

    from hot_warp.checkpoint import checkpoints
    from hot_warp.train import main

    data = str(tmp_path / "data")
    _dataset(data, "train")
    runs, log = str(tmp_path / "runs"), str(tmp_path / "train.log")
    cmd = [sys.executable, "-m", "hot_warp.train", "--data", data, "--skills", "freemove", "--preset", "tiny", "--device", "cpu",
           "--max-iterations", "1000", "--save-interval", str(SAVE_INTERVAL), "--runs", runs, "--run-name", "fault", "--no-eval"]
    kill_after = SAVE_INTERVAL + 1 + random.randrange(2 * SAVE_INTERVAL)  # past model_0 and model_3
    delay = random.uniform(0.0, 1.0)  # then into the middle of an iteration (or of a save)
    with open(log, "w") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, cwd=ROOT, env=dict(os.environ, PYTHONUNBUFFERED="1"))
        try:
            t0 = time.time()
            while max(_logged_iterations(log), default=-1) < kill_after:
                assert proc.poll() is None, open(log).read()[-3000:]
                assert time.time() - t0 < 300, "no training progress in 300 s"
                time.sleep(0.05)
            time.sleep(delay)
        finally:
            proc.kill()  # SIGKILL: no handler runs, no final checkpoint
            proc.wait()
    run = os.path.join(runs, "fault")
    last = max(_logged_iterations(log))
    found = checkpoints(run)
    assert found, os.listdir(run)
    newest = int(re.search(r"model_(\d+)\.pt$", found[0]).group(1))
    assert 0 <= last - newest <= SAVE_INTERVAL, (last, newest, kill_after, delay)
    with open(os.path.join(run, "config.json"), "rb") as f:
        config = f.read()
    assert json.loads(config)["save_interval"] == SAVE_INTERVAL

    assert main(["--resume", run, "--max-iterations", str(SAVE_INTERVAL + 1), "--no-eval"]) == 0
    with open(os.path.join(run, "config.json"), "rb") as f:
        assert f.read() == config  # the resumed run reproduces the same config
    # it continued from the newest checkpoint with the run's save interval: one checkpoint on the way, one at the end
    assert torch.load(os.path.join(run, f"model_{newest + SAVE_INTERVAL}.pt"), weights_only=True)["iter"] == newest + SAVE_INTERVAL
    end = newest + SAVE_INTERVAL + 1
    assert torch.load(os.path.join(run, f"model_{end}.pt"), weights_only=True)["iter"] == end
    assert not [n for n in os.listdir(run) if n.endswith(".tmp")]  # a save cut short by the kill is cleaned up
    with open(os.path.join(run, "train_summary.json")) as f:
        assert json.loads(f.readlines()[-1])["iterations"] == end


def test_resume_from_a_packed_teacher_without_optimizer_state(tmp_path, capsys):
    """A checkpoint packed without its optimizer state (bench/gpu/teachers.sh) resumes: the networks and iteration
    are the checkpoint's, the optimizer starts afresh, and the run says so."""
    import torch

    from hot_warp.train import main

    data = str(tmp_path / "data")
    _dataset(data, "train")
    runs = str(tmp_path / "runs")
    assert main(["--data", data, "--skills", "freemove", "--preset", "tiny", "--device", "cpu", "--max-iterations", "2",
                 "--runs", runs, "--run-name", "packed", "--no-eval"]) == 0
    run = os.path.join(runs, "packed")
    saved = torch.load(os.path.join(run, "model_1.pt"), weights_only=True)
    torch.save({k: v for k, v in saved.items() if k != "optimizer_state_dict"}, os.path.join(run, "model_1.pt"))
    os.remove(os.path.join(run, "model_0.pt"))
    capsys.readouterr()
    assert main(["--resume", run, "--max-iterations", "1", "--no-eval"]) == 0
    assert "no optimizer state in the checkpoint" in capsys.readouterr().out
    resumed = torch.load(os.path.join(run, "model_2.pt"), weights_only=True)
    assert resumed["iter"] == 2 and "optimizer_state_dict" in resumed
