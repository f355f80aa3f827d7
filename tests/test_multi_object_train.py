"""Training, resume and evaluation over several objects (``--data A B``, one dataset per object) on the CPU (tiny
preset), and the one-line errors of datasets that do not go together."""

import glob
import json
import os

import pytest

from hot_warp.cli import UserError

from .envutil import save_hover_dataset

OBJECTS = ("bottle", "cube")


def _dataset(root: str, obj: str, split: str, clips: int, hand: str = "mano") -> str:
    """Hover clips of ``obj`` saved as ``root/split`` with a manifest naming ``hand`` and ``obj``; returns ``root``."""
    save_hover_dataset(root, split, obj=obj, clips=clips, hand=hand)
    return root


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    tmp = str(tmp_path_factory.mktemp("data"))
    out = []
    for obj, clips in zip(OBJECTS, (3, 2)):
        root = os.path.join(tmp, obj)
        _dataset(root, obj, "train", clips)
        out.append(_dataset(root, obj, "test", 2))
    return out


@pytest.fixture(scope="module")
def run(data, tmp_path_factory):
    from hot_warp.train import main

    runs = str(tmp_path_factory.mktemp("runs"))
    assert main(["--data", *data, "--skills", "freemove", "--preset", "tiny", "--device", "cpu", "--max-iterations", "2",
                 "--runs", runs, "--no-eval", "--save-interval", "1"]) == 0
    (run_dir,) = glob.glob(os.path.join(runs, "freemove__mano__bottle+cube__0__*"))
    return run_dir


def test_two_object_training_writes_checkpoint_and_config_with_both_objects(run, data):
    assert os.path.exists(os.path.join(run, "model_1.pt"))
    with open(os.path.join(run, "config.json")) as f:
        cfg = json.load(f)
    assert cfg["env"]["objects"] == list(OBJECTS) and cfg["env"]["hand"] == "mano"
    assert cfg["data"] == [os.path.abspath(d) for d in data]


def test_resume_continues_the_multi_object_run_and_evaluates_per_object(run):
    import torch

    from hot_warp.train import main

    assert main(["--resume", run, "--max-iterations", "1"]) == 0
    state = torch.load(os.path.join(run, "model_2.pt"), weights_only=True)
    assert state["iter"] == 2
    with open(os.path.join(run, "eval.json")) as f:  # the run's own evaluation: each object's test split
        rep = json.load(f)
    assert rep["checkpoint"].endswith("model_2.pt") and {r["object"] for r in rep["records"]} == set(OBJECTS)


def test_eval_reports_per_object_and_skill(run, data, tmp_path):
    from hot_warp.eval import main

    out = str(tmp_path / "eval.json")
    # the datasets in another order than the run's: each is matched to its object by its manifest
    assert main(["--checkpoint", os.path.join(run, "model_1.pt"), "--data", *data[::-1], "--seeds", "1", "--device", "cpu",
                 "--json", out]) == 0
    with open(out) as f:
        rep = json.load(f)
    assert rep["objects"] == list(OBJECTS) and rep["clips"] == 4
    for protocol in ("frame", "paper"):
        rows = {(r["method"], r["object"]): r for r in rep["records"] if r["protocol"] == protocol}
        assert set(rows) == {(m, o) for m in ("hot", "open_loop_squeezed", "open_loop_paper") for o in OBJECTS}
        assert all(r["skill"] == "freemove" and r["episodes"] == 2 and 0.0 <= r["sr"] <= 1.0 for r in rows.values())
    # hover clips: the Open-Loop tracks each object's own resting pose (each clip ran in a world of its object)
    for o in OBJECTS:
        assert rep["methods"]["open_loop_squeezed"]["per_object"][o]["freemove"]["e_op_cm"] < 1.0
    with pytest.raises(UserError, match="trains on bottle, cube"):
        main(["--checkpoint", os.path.join(run, "model_1.pt"), "--data", data[0], "--device", "cpu"])


def test_datasets_of_different_hands_or_the_same_object_are_one_line_errors(data, tmp_path):
    from hot_warp.train import main

    other = _dataset(str(tmp_path / "allegro_cube"), "cube", "train", 2, hand="allegro")
    args = ["--skills", "freemove", "--preset", "tiny", "--device", "cpu", "--runs", str(tmp_path / "runs"), "--no-eval"]
    with pytest.raises(UserError) as e:
        main(["--data", data[0], other, *args])
    assert str(e.value) == f"--data {other}: manifest.json has hand 'allegro', not 'mano' (--data {data[0]}'s)"
    with pytest.raises(UserError, match="object 'bottle' again"):
        main(["--data", data[0], data[0], *args])
    assert not os.path.exists(tmp_path / "runs")  # a bad input leaves no run folder


def test_distillation_from_a_multi_object_teacher(run, data, tmp_path):
    from hot_warp.distill import main

    runs = str(tmp_path / "druns")
    assert main(["--teachers", run, "--data", *data, "--max-iterations", "2", "--stage1-iters", "1", "--stage2-iters", "2",
                 "--runs", runs, "--eval-seeds", "1", "--device", "cpu"]) == 0
    (d,) = glob.glob(os.path.join(runs, "distill-freemove__mano__bottle+cube__0__*"))
    with open(os.path.join(d, "config.json")) as f:
        cfg = json.load(f)
    assert cfg["env"]["objects"] == list(OBJECTS) and cfg["data"] == [os.path.abspath(p) for p in data]
    with open(os.path.join(d, "eval.json")) as f:
        rep = json.load(f)
    assert {(r["method"], r["object"]) for r in rep["records"]} == {(m, o) for m in ("student", "teachers", "open_loop_squeezed") for o in OBJECTS}
    assert main(["--resume", d, "--max-iterations", "1", "--device", "cpu", "--eval-seeds", "1"]) == 0
    with pytest.raises(UserError, match="has object 'cube', not 'bottle'"):  # one dataset per object, in the teachers' order
        main(["--teachers", run, "--data", data[1], data[0], "--runs", runs, "--device", "cpu"])


def test_paper_env_of_a_multi_object_checkpoint_on_one_of_its_objects(run, data):
    """The diagnostics' env (``checkpoint_paper_env`` with the clips' object): a two-object policy on the cube's clips
    alone, every world the cube's; without ``objects`` the run's two objects need clips of both."""
    from hot_warp.evaluation import checkpoint_paper_env
    from hot_warp.runs import eval_split

    ck = os.path.join(run, "model_1.pt")
    ds = eval_split(data[1])
    env, policy = checkpoint_paper_env(ck, ds, 2, "cpu", ("cube",))
    assert env.cfg.object_set() == ("cube",) and policy is not None
    with pytest.raises(ValueError, match=r"no clips for object\(s\) \['bottle'\]"):
        checkpoint_paper_env(ck, ds, 2, "cpu")
