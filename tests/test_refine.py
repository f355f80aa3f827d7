"""hot_warp.refinement (and its CLI, hot_warp.refine): the sampling search over finger PD offsets writes a command that Open-Loop replays (CPU)."""

import os

import numpy as np
import pytest
import torch

from hot_warp.config import EnvConfig
from hot_warp.hop.clips import ClipDataset


@pytest.fixture(scope="module")
def rotate_data(tmp_path_factory):
    """A short Rotate clip and a Free Move clip of the embedded bottle grasps (one split)."""
    from hot_warp.hop.__main__ import main as hop_main

    tmp = str(tmp_path_factory.mktemp("refine"))
    assert hop_main(["synth", "--skills", "rotate,freemove", "--clips", "8", "--grasps", "hop/data/grasps_mano_bottle",
                     "--out", tmp, "--device", "cpu", "--test-fraction", "0"]) == 0
    ds = ClipDataset.load(os.path.join(tmp, "train"))
    names = ds.manifest["skills"]
    rot = [i for i in range(len(ds.clip_start)) if names[ds.skill_id[i]] == "rotate"]
    free = [i for i in range(len(ds.clip_start)) if names[ds.skill_id[i]] == "freemove"]
    shortest = min(rot, key=lambda i: ds.clip_len[i])
    return ds.subset([shortest, free[0]])


def test_refined_command_is_what_open_loop_replays(rotate_data):
    """Only the Rotate clip's finger_target changes (frames 1..T, within the joint limits); the reference is untouched;
    the manifest records both costs; Open-Loop on the refined clip reproduces the search's cost exactly (the simulation
    is deterministic and step t drives towards the command of frame t + 1), and is below Open-Loop on the original."""
    from hot_warp.refinement import RefineConfig, _rollout, make_search_env, refine_dataset

    ds = rotate_data
    env_cfg = EnvConfig(hand="mano", obj="bottle", device="cpu")
    cfg = RefineConfig(samples=6, block=20, lookahead=0)
    out = refine_dataset(ds, env_cfg, cfg, skills=("rotate",))
    for key in ("finger_q", "hand_keypoints", "obj_pos", "obj_quat", "wrist_pos", "wrist_quat", "contact"):
        assert np.array_equal(getattr(out, key), getattr(ds, key)), key
    rec = out.manifest["clips"][0]["refine"]
    assert "refine" not in out.manifest["clips"][1]
    assert out.manifest["refine"]["samples"] == 6 and out.manifest["refine"]["skills"] == ["rotate"]
    s0, n = int(ds.clip_start[0]), int(ds.clip_len[0])
    changed = np.any(out.finger_target != ds.finger_target, axis=1)
    assert not changed[s0] and not changed[s0 + n:].any()  # frame 0 and the Free Move clip keep their commands
    assert rec["accepted"] and rec["cost_refined"] < rec["cost_open_loop"], rec
    assert changed[s0 + 1 : s0 + n].any()
    from hot_warp.assets.library import load_hand_spec

    spec = load_hand_spec("mano")
    lo = np.array([d.lower for d in spec.finger_dofs])
    hi = np.array([d.upper for d in spec.finger_dofs])
    assert np.all(out.finger_target >= lo - 1e-6) and np.all(out.finger_target <= hi + 1e-6)
    assert np.abs(out.finger_target - ds.finger_target).max() <= cfg.residual + 1e-5

    def open_loop_cost(d, n):
        env = make_search_env(d, env_cfg, n, cfg.residual)
        steps = np.full(n, env.ref.host["clip_len"][0] - 1)
        T = int(steps[0])
        c = _rollout(env, np.zeros(n, np.int32), steps, np.zeros((n, T, env.num_fingers), np.float32), T, cfg.drop_cost)
        return c.sum(axis=1).mean() / T

    # in the search's layout (samples worlds, all on the clip) the replay is exact
    assert open_loop_cost(ds, cfg.samples) == pytest.approx(rec["cost_open_loop"], rel=1e-9)
    assert open_loop_cost(out, cfg.samples) == pytest.approx(rec["cost_refined"], rel=1e-9)
    # MuJoCo-Warp's result for a world depends slightly on the batch it runs in (one world vs six: 12.47 vs 12.50
    # mean cost on the original), so another layout replays the refined command closely, not bit for bit
    assert open_loop_cost(out, 1) == pytest.approx(rec["cost_refined"], rel=0.05)


def test_refine_rejects_bad_input(rotate_data, tmp_path):
    from hot_warp.refine import main
    from hot_warp.refinement import RefineConfig, refine_dataset

    with pytest.raises(ValueError, match="samples"):
        RefineConfig(samples=0).validate()
    with pytest.raises(ValueError, match="sigma"):
        RefineConfig(sigma=0.0).validate()
    with pytest.raises(ValueError, match="restart_weight"):
        RefineConfig(restart_weight=-1.0).validate()
    with pytest.raises(ValueError, match="restart_horizon"):
        RefineConfig(restart_horizon=0).validate()
    with pytest.raises(ValueError, match="catch"):
        refine_dataset(rotate_data, EnvConfig(hand="mano", obj="bottle", device="cpu"), skills=("catch",))
    with pytest.raises(SystemExit, match="block"):
        main([str(tmp_path), "--out", str(tmp_path / "o"), "--block", "0"])
    with pytest.raises(SystemExit, match="neither a dataset"):
        main([str(tmp_path), "--out", str(tmp_path / "o")])


@pytest.fixture
def fake_search(monkeypatch):
    """search_offsets and the search env replaced: offsets drawn from the search's generator, Open-Loop cost 10 and
    refined cost 5 per clip; ``fake_search.fail_at`` = k raises on the k-th search (an interruption)."""
    import hot_warp.refinement as refinement

    class FakeEnv:
        def __init__(self, ds):
            d = ds.finger_target.shape[1]
            self.finger_lower, self.finger_upper = torch.full((d,), -10.0), torch.full((d,), 10.0)
            self.clip_len = ds.clip_len

    state = {"calls": 0, "fail_at": None}

    def search(env, chunk, cfg, rng, log=None):
        state["calls"] += 1
        if state["calls"] == state["fail_at"]:
            raise KeyboardInterrupt  # what a stop at a time limit looks like to the caller
        T = int(env.clip_len[chunk].max()) - 1
        offs = rng.uniform(-1.0, 1.0, (len(chunk), T, env.finger_lower.numpy().size)).astype(np.float32)
        return offs, np.full(len(chunk), 10.0), np.full(len(chunk), 5.0), None

    monkeypatch.setattr(refinement, "search_offsets", search)
    monkeypatch.setattr(refinement, "make_search_env", lambda ds, env_cfg, n, residual: FakeEnv(ds))
    return state


def test_refine_resumes_from_kept_batches(rotate_data, tmp_path, fake_search):
    """A run stopped in its second batch keeps the first; the same call again searches only the second and gives
    exactly what an uninterrupted run gives (the generator's state is kept too); other settings search anew."""
    from hot_warp.refinement import RefineConfig, refine_dataset

    env_cfg = EnvConfig(hand="mano", obj="bottle", device="cpu")
    cfg = RefineConfig(samples=2)
    skills = ("rotate", "freemove")
    whole = refine_dataset(rotate_data, env_cfg, cfg, skills, max_worlds=2)  # one clip a batch: two batches
    assert fake_search["calls"] == 2
    cache = str(tmp_path / "cache")
    fake_search.update(calls=0, fail_at=2)
    with pytest.raises(KeyboardInterrupt):
        refine_dataset(rotate_data, env_cfg, cfg, skills, max_worlds=2, cache=cache)
    assert sorted(os.listdir(cache)) == ["batch_000000.npz", "key.json"]
    fake_search.update(calls=0, fail_at=None)
    resumed = refine_dataset(rotate_data, env_cfg, cfg, skills, max_worlds=2, cache=cache)
    assert fake_search["calls"] == 1
    assert np.array_equal(resumed.finger_target, whole.finger_target)
    assert resumed.manifest["clips"] == whole.manifest["clips"]
    fake_search.update(calls=0)
    refine_dataset(rotate_data, env_cfg, RefineConfig(samples=2, seed=1), skills, max_worlds=2, cache=cache)
    assert fake_search["calls"] == 2  # another seed: the kept batches are not taken


def test_refine_cli_splits_together_and_back(rotate_data, tmp_path, fake_search):
    """The CLI refines train and test as one dataset and writes each split back with its own clips; a stopped run
    writes no OUT and keeps its searched batches beside it, the next run takes them and removes them."""
    from hot_warp.refine import main
    from hot_warp.refinement import RefineConfig, refine_dataset

    data = tmp_path / "data"
    train = rotate_data.subset([0], split="train")
    test = rotate_data.subset([1, 0], split="test")
    train.save(str(data / "train"))
    test.save(str(data / "test"))
    out = tmp_path / "out"
    args = [str(data), "--out", str(out), "--skills", "rotate,freemove", "--samples", "2", "--max-worlds", "2"]
    fake_search.update(fail_at=2)
    with pytest.raises(KeyboardInterrupt):
        main(args)
    assert not out.exists() and os.path.isdir(tmp_path / ".out.partial")
    fake_search.update(calls=0, fail_at=None)
    assert main(args) == 0
    assert fake_search["calls"] == 2  # three clips, one a batch, the first kept
    assert not (tmp_path / ".out.partial").exists()
    from hop.clips import concat

    joint = refine_dataset(concat([train, test]), EnvConfig(hand="mano", obj="bottle", device="cpu"),
                           RefineConfig(samples=2), ("rotate", "freemove"), max_worlds=2)
    got = [ClipDataset.load(str(out / s)) for s in ("train", "test")]
    assert np.array_equal(np.concatenate([g.finger_target for g in got]), joint.finger_target)
    for g, src in zip(got, (train, test), strict=True):
        assert len(g.clip_start) == len(src.clip_start) and g.manifest["split"] == src.manifest["split"]
        assert np.array_equal(g.finger_q, src.finger_q)
        assert all(c["refine"]["accepted"] for c in g.manifest["clips"])
        assert not np.array_equal(g.finger_target, src.finger_target)


def test_rollout_from_a_start_frame_reads_the_offsets_of_its_frames(rotate_data):
    """``_rollout(starts=...)``: a world started at frame f takes ``offsets[f + t]`` at step t, so offsets before f do
    not touch it, while from frame 0 they do (the restart lane of the search relies on this indexing)."""
    from hot_warp.refinement import _rollout, make_search_env

    env = make_search_env(rotate_data, EnvConfig(hand="mano", obj="bottle", device="cpu"), 2, 0.5)
    f, steps = 12, 8
    offs = np.zeros((2, f + steps, env.num_fingers), np.float32)
    offs[1, :f] = 1.0  # world 1: full offsets, but only on the frames before f
    clips = np.zeros(2, np.int32)
    late = _rollout(env, clips, np.full(2, steps), offs, steps, 180.0, starts=np.full(2, f))
    np.testing.assert_array_equal(late[0], late[1])
    early = _rollout(env, clips, np.full(2, f), offs, f, 180.0)
    assert not np.array_equal(early[0], early[1])


def test_refine_with_restarts_scores_rsi_starts_and_replays(rotate_data):
    """With ``restart_weight`` > 0 the search runs twice the worlds (frame-0 and restart lanes); the stored command still
    replays to the recorded frame-0 cost in the search's layout; it is kept only if frame-0 cost + weight × restart
    cost is below Open-Loop's."""
    from hot_warp.refinement import RefineConfig, _rollout, make_search_env, refine_dataset

    ds = rotate_data.subset([0])
    env_cfg = EnvConfig(hand="mano", obj="bottle", device="cpu")
    cfg = RefineConfig(samples=6, block=20, lookahead=0, restart_weight=1.0, restart_horizon=30)
    out = refine_dataset(ds, env_cfg, cfg, skills=("rotate",))
    rec = out.manifest["clips"][0]["refine"]
    assert out.manifest["refine"]["restart_weight"] == 1.0
    n = 2 * cfg.samples
    costs = []
    for d in (ds, out):
        env = make_search_env(d, env_cfg, n, cfg.residual)
        T = int(env.ref.host["clip_len"][0] - 1)
        c = _rollout(env, np.zeros(n, np.int32), np.full(n, T), np.zeros((n, T, env.num_fingers), np.float32), T, cfg.drop_cost)
        costs.append(c.sum(axis=1).mean() / T)
    assert costs[0] == pytest.approx(rec["cost_open_loop"], rel=1e-9)
    mix = {k: rec[f"cost_{k}"] + cfg.restart_weight * rec[f"restart_cost_{k}"] for k in ("open_loop", "refined")}
    # here the search trades frame-0 cost (12.50 -> 12.60) for restart cost (19.06 -> 15.39), and the mix decides
    assert rec["accepted"] and mix["refined"] < mix["open_loop"], rec
    assert rec["restart_cost_refined"] < rec["restart_cost_open_loop"], rec
    assert costs[1] == pytest.approx(rec["cost_refined"], rel=1e-9)
