"""Multi-process training on the CPU (gloo): two ranks, one env shard each, all-reduced PPO updates."""

import json
import os
import socket

import torch.multiprocessing as mp


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rank_main(rank, world, port, data, runs):
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world), LOCAL_RANK=str(rank))
    from hot_warp.train import main

    main(["--distributed", "--device", "cpu", "--data", data, "--skills", "freemove", "--preset", "tiny", "--max-iterations", "2",
          "--save-interval", "1", "--runs", runs, "--run-name", "dist", "--no-eval"])


def test_two_rank_gloo_training_keeps_parameters_identical(tmp_path):
    import torch

    from .test_train import _dataset

    data = str(tmp_path / "data")
    _dataset(data, "train")
    runs = str(tmp_path / "runs")
    mp.start_processes(_rank_main, args=(2, _free_port(), data, runs), nprocs=2, join=True, start_method="spawn")
    run = os.path.join(runs, "dist")
    with open(os.path.join(run, "train_summary.json")) as f:
        summary = json.loads(f.readline())
    sums = summary["rank_actor_checksums"]
    assert summary["ranks"] == 2 and len(sums) == 2 and sums[0] == sums[1]
    # only rank 0 writes the run folder; an update did happen between the two checkpoints
    a = torch.load(os.path.join(run, "model_0.pt"), weights_only=True)["actor_state_dict"]
    b = torch.load(os.path.join(run, "model_1.pt"), weights_only=True)["actor_state_dict"]
    assert any(not torch.equal(a[k], b[k]) for k in a)
