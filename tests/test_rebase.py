"""hot_warp.rebase: the reference hand of chosen clips becomes the hand the squeezed Open-Loop simulates (CPU)."""

import json
import os

import numpy as np
import pytest

from hot_warp.config import EnvConfig
from hot_warp.hop.clips import ClipDataset


@pytest.fixture(scope="module")
def catch_data(tmp_path_factory):
    """A Catch clip and a Grasp clip of the embedded bottle grasps, in a train/test folder (one clip each)."""
    from hot_warp.hop.__main__ import main as hop_main

    tmp = str(tmp_path_factory.mktemp("rebase"))
    assert hop_main(["synth", "--skills", "catch,grasp", "--clips", "6", "--grasps", "hop/data/grasps_mano_bottle",
                     "--out", tmp, "--device", "cpu", "--test-fraction", "0"]) == 0
    ds = ClipDataset.load(os.path.join(tmp, "train"))
    names = ds.manifest["skills"]
    pick = [min((i for i in range(len(ds.clip_start)) if names[ds.skill_id[i]] == s), key=lambda i: ds.clip_len[i])
            for s in ("catch", "grasp")]
    return ds.subset(pick)


def test_rebased_fingers_follow_the_simulation_while_the_object_is_tracked():
    from hot_warp.rebase import rebased_fingers

    T, D = 20, 3
    orig = np.zeros((T, D))
    sim = np.ones((T, D))
    err = np.zeros(T)
    new, lost = rebased_fingers(orig, sim, err, 0.05, blend=4)
    assert lost is None and np.array_equal(new, sim)
    err[1] = 1.0  # before min_steps: not a loss
    err[10] = 0.05  # at the threshold: lost (success is strictly below)
    new, lost = rebased_fingers(orig, sim, err, 0.05, blend=4, min_steps=2)
    assert lost == 10
    assert np.array_equal(new[:10], sim[:10])
    assert np.allclose(new[10:15, 0], [0.8, 0.6, 0.4, 0.2, 0.0]) and np.array_equal(new[15:], orig[15:])
    new, _ = rebased_fingers(orig, sim, err, 0.05, blend=0)
    assert np.array_equal(new[10:], orig[10:])


def test_rebase_makes_the_reference_the_open_loop_hand(catch_data):
    """The Catch clip's finger_q becomes the squeezed Open-Loop's simulated fingers (exactly, up to the first untracked
    frame), its keypoints and contact labels the reference geometry of them; its commands, wrist and object and the
    Grasp clip stay; Open-Loop replays the rebased clip as before, now with a zero finger gap where rebased."""
    from hot_warp.assets.library import load_hand_spec
    from hot_warp.hop.skills import ObjectModel, SkillConfig, hand_geometry
    from hot_warp.playback import open_loop_fingers
    from hot_warp.rebase import rebase_dataset

    ds = catch_data
    env_cfg = EnvConfig(hand="mano", obj="bottle", device="cpu")
    out = rebase_dataset(ds, env_cfg, skills=("catch",), blend=5)
    for key in ("finger_target", "wrist_pos", "wrist_quat", "obj_pos", "obj_quat"):
        assert np.array_equal(getattr(out, key), getattr(ds, key)), key
    s1 = int(ds.clip_start[1])
    for key in ("finger_q", "hand_keypoints", "contact"):
        assert np.array_equal(getattr(out, key)[s1:], getattr(ds, key)[s1:]), key  # the Grasp clip
    assert "rebase" not in out.manifest["clips"][1]
    rec = out.manifest["clips"][0]["rebase"]
    assert out.manifest["rebase"]["skills"] == ["catch"] and out.manifest["rebase"]["blend"] == 5
    n = int(ds.clip_len[0])
    (sim,), _ = open_loop_fingers(ds, env_cfg, np.array([0]))
    k = rec["frames"]
    assert k == (n if rec["lost_at"] is None else rec["lost_at"]) and k > 10
    assert np.array_equal(out.finger_q[:k], sim[:k].astype(np.float32))
    assert np.allclose(sim[0], ds.finger_q[0], atol=1e-6)  # the reset is the reference's first frame
    assert rec["gap_after"] < rec["gap_before"] and rec["gap_before"] > 0.01, rec
    # the same geometry as HOP's: it reproduces the original keypoints and labels from the original finger_q
    hg = hand_geometry(load_hand_spec("mano"))
    wp, wq = ds.wrist_pos[:n].astype(np.float64), ds.wrist_quat[:n].astype(np.float64)
    bp, br = hg.bodies(wp, wq, ds.finger_q[:n].astype(np.float64))
    assert np.allclose(hg.keypoints(bp, br), ds.hand_keypoints[:n], atol=1e-5)
    thr = SkillConfig().contact_threshold
    assert np.array_equal(hg.contacts(bp, br, ObjectModel.load("bottle"), ds.obj_pos[:n], ds.obj_quat[:n], thr), ds.contact[:n])
    assert np.allclose(hg.keypoints_of(wp, wq, out.finger_q[:n].astype(np.float64)), out.hand_keypoints[:n], atol=1e-5)
    (replay,), _ = open_loop_fingers(out, env_cfg, np.array([0]))
    assert np.array_equal(replay, sim)  # the commands did not change, so neither does Open-Loop
    assert np.sqrt(np.mean((replay[:k] - out.finger_q[:k]) ** 2)) == pytest.approx(0.0, abs=1e-6)


def test_rebase_cli_writes_every_split_and_refuses_bad_input(catch_data, tmp_path):
    from hot_warp.rebase import main

    data = tmp_path / "data"
    catch_data.subset([0]).save(str(data / "train"))
    catch_data.subset([1]).save(str(data / "test"))
    out = tmp_path / "out"
    assert main([str(data), "--out", str(out), "--skills", "catch", "--blend", "3"]) == 0
    train = json.loads((out / "train" / "manifest.json").read_text())
    test = json.loads((out / "test" / "manifest.json").read_text())
    assert "rebase" in train["clips"][0] and "rebase" not in test["clips"][0]
    assert train["rebase"]["blend"] == 3 and test["rebase"]["skills"] == ["catch"]
    assert np.array_equal(ClipDataset.load(str(out / "test")).finger_q, catch_data.subset([1]).finger_q)
    with pytest.raises(SystemExit, match="rotate"):
        main([str(data), "--out", str(tmp_path / "o1"), "--skills", "rotate"])
    with pytest.raises(SystemExit, match="--blend"):
        main([str(data), "--out", str(tmp_path / "o2"), "--blend", "-1"])
    with pytest.raises(SystemExit, match="neither a dataset"):
        main([str(tmp_path / "nothing"), "--out", str(tmp_path / "o3")])
    assert not (tmp_path / "o1").exists()
