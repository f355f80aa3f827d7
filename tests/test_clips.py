"""The clip dataset format (``hot_warp.clips/1``): round trip, validation, views, split, concat, stats."""

from __future__ import annotations

import io
import json
import os

import numpy as np
import pytest

from hot_warp.hop.clips import CLIP_SCHEMA, CLIPS_FILE, MANIFEST_FILE, ClipDataset, concat, format_stats
from hot_warp.hop.version import HOP_VERSION

D, K, F = 6, 4, 3


def _unit(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def toy_clip(rng, skill: str, n: int) -> dict:
    kp = rng.uniform(0.05, 0.4, size=(n, K, 3))
    return {
        "wrist_pos": rng.uniform(-0.3, 0.3, size=(n, 3)).astype(np.float32),
        "wrist_quat": _unit(rng, n).astype(np.float32),
        "finger_q": rng.uniform(-0.5, 1.5, size=(n, D)).astype(np.float32),
        "hand_keypoints": kp.astype(np.float32),
        "obj_pos": rng.uniform(-0.3, 0.3, size=(n, 3)).astype(np.float32),
        "obj_quat": _unit(rng, n).astype(np.float32),
        "contact": rng.random((n, F)) < 0.3,
        "skill": skill,
        "meta": {"composition": skill, "grasps": [int(rng.integers(10))]},
    }


def toy_dataset(seed: int = 0, clips_per_skill: int = 5) -> ClipDataset:
    rng = np.random.default_rng(seed)
    clips = [toy_clip(rng, s, int(rng.integers(5, 30))) for s in ("grasp", "move", "place") for _ in range(clips_per_skill)]
    return ClipDataset.from_clips(
        clips, hand="toyhand", dof_names=[f"j{i}" for i in range(D)], object_name="cube", seed=seed,
        fingertips=[f"tip{i}" for i in range(F)], keypoint_names=[f"kp{i}" for i in range(K)],
    )


def _rewrite(directory: str, **changes) -> None:
    """Re-save clips.npz with some arrays replaced (bypassing validation)."""
    path = os.path.join(directory, CLIPS_FILE)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    for key, value in changes.items():
        if value is None:
            del arrays[key]
        else:
            arrays[key] = value
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    with open(path, "wb") as f:
        f.write(buf.getvalue())


def _edit_manifest(directory: str, **changes) -> None:
    path = os.path.join(directory, MANIFEST_FILE)
    with open(path) as f:
        m = json.load(f)
    m.update(changes)
    with open(path, "w") as f:
        json.dump(m, f)


def test_round_trip(tmp_path):
    ds = toy_dataset()
    ds.save(str(tmp_path))
    assert sorted(os.listdir(tmp_path)) == [CLIPS_FILE, MANIFEST_FILE]
    back = ClipDataset.load(str(tmp_path))
    for key in ("wrist_pos", "wrist_quat", "finger_q", "hand_keypoints", "obj_pos", "obj_quat", "contact", "clip_start", "clip_len", "skill_id"):
        a, b = getattr(ds, key), getattr(back, key)
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(a, b)
    assert back.manifest == ds.manifest
    m = back.manifest
    assert m["schema"] == CLIP_SCHEMA and m["fps"] == 60 and m["hop_version"] == HOP_VERSION and m["split"] == "all"
    assert m["skills"] == ["grasp", "move", "place"] and len(m["clips"]) == len(ds) == 15


def test_finger_target_round_trips_and_defaults_to_finger_q(tmp_path):
    """``finger_target`` (the PD targets, beyond ``finger_q`` where a held grasp squeezes) is saved, sliced and
    concatenated with the other frame arrays; a clip dict or a file without it (written before it existed) gets
    ``finger_q``; a wrong shape is refused naming the key."""
    rng = np.random.default_rng(1)
    clips = [toy_clip(rng, "move", 12), toy_clip(rng, "move", 7)]
    clips[0]["finger_target"] = clips[0]["finger_q"] + 0.3
    ds = ClipDataset.from_clips(clips, hand="toyhand", dof_names=[f"j{i}" for i in range(D)], object_name="cube")
    np.testing.assert_array_equal(ds.finger_target[:12], clips[0]["finger_q"] + 0.3)
    np.testing.assert_array_equal(ds.finger_target[12:], clips[1]["finger_q"])  # the dict without it
    ds.save(str(tmp_path / "a"))
    back = ClipDataset.load(str(tmp_path / "a"))
    np.testing.assert_array_equal(back.finger_target, ds.finger_target)
    np.testing.assert_array_equal(back.clip(0)["finger_target"], ds.finger_target[:12])
    np.testing.assert_array_equal(back.subset([1]).finger_target, ds.finger_target[12:])
    np.testing.assert_array_equal(concat([back, back]).finger_target, np.concatenate([ds.finger_target] * 2))
    _rewrite(str(tmp_path / "a"), finger_target=None)
    np.testing.assert_array_equal(ClipDataset.load(str(tmp_path / "a")).finger_target, ds.finger_q)
    _rewrite(str(tmp_path / "a"), finger_target=ds.finger_q[:, :-1])
    with pytest.raises(ValueError, match="finger_target"):
        ClipDataset.load(str(tmp_path / "a"))


def test_save_is_deterministic(tmp_path):
    toy_dataset(3).save(str(tmp_path / "a"))
    toy_dataset(3).save(str(tmp_path / "b"))
    for name in (CLIPS_FILE, MANIFEST_FILE):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


def _set(a, index, value):
    """A copy of ``a`` with ``a[index] = value``."""
    v = a.copy()
    v[index] = value
    return v


CORRUPTIONS = {
    "nan_obj_pos": ("obj_pos", lambda ds: _set(ds.obj_pos, (7, 1), np.nan)),
    "finger_q_shape": ("finger_q", lambda ds: ds.finger_q[:, :-1]),
    "wrist_quat_norm": ("wrist_quat", lambda ds: _set(ds.wrist_quat, 3, ds.wrist_quat[3] * 1.1)),
    "obj_quat_norm": ("obj_quat", lambda ds: _set(ds.obj_quat, 0, 0.0)),
    "contact_dtype": ("contact", lambda ds: ds.contact.astype(np.uint8)),
    "missing_skill_id": ("skill_id", lambda ds: None),
    "clip_len_sum": ("clip_len", lambda ds: _set(ds.clip_len, -1, ds.clip_len[-1] + 1)),
    "clip_start_gap": ("clip_start", lambda ds: _set(ds.clip_start, 2, ds.clip_start[2] + 1)),
    "skill_id_range": ("skill_id", lambda ds: _set(ds.skill_id, 0, 3)),
    "keypoints_k": ("hand_keypoints", lambda ds: ds.hand_keypoints[:, :2]),
    "float64_wrist": ("wrist_pos", lambda ds: ds.wrist_pos.astype(np.float64)),
}
"""change -> (the key it rewrites, its new array from the saved dataset; None: the key removed)."""


@pytest.mark.parametrize("change", list(CORRUPTIONS))
def test_corrupt_arrays_are_rejected_naming_the_key(tmp_path, change):
    key, corrupt = CORRUPTIONS[change]
    ds = toy_dataset()
    d = str(tmp_path)
    ds.save(d)
    _rewrite(d, **{key: corrupt(ds)})
    with pytest.raises(ValueError) as e:
        ClipDataset.load(d)
    msg = str(e.value)
    assert f"'{key}'" in msg and CLIPS_FILE in msg, msg


@pytest.mark.parametrize(
    "changes, key",
    [
        ({"schema": "hot_warp.clips/0"}, "schema"),
        ({"fps": 30}, "fps"),
        ({"split": "validation"}, "split"),
        ({"dof_names": "j0,j1"}, "dof_names"),
        ({"skills": []}, "skills"),
        ({"object_scale": -1.0}, "object_scale"),
        ({"seed": "zero"}, "seed"),
        ({"clips": [{}]}, "clips"),
    ],
)
def test_bad_manifest_is_rejected_naming_the_key(tmp_path, changes, key):
    d = str(tmp_path)
    toy_dataset().save(d)
    _edit_manifest(d, **changes)
    with pytest.raises(ValueError) as e:
        ClipDataset.load(d)
    assert f"'{key}'" in str(e.value)


def test_missing_manifest_key_and_unreadable_files(tmp_path):
    d = str(tmp_path)
    toy_dataset().save(d)
    with open(os.path.join(d, MANIFEST_FILE)) as f:
        m = json.load(f)
    del m["hop_version"]
    with open(os.path.join(d, MANIFEST_FILE), "w") as f:
        json.dump(m, f)
    with pytest.raises(ValueError, match="'hop_version'"):
        ClipDataset.load(d)
    with open(os.path.join(d, MANIFEST_FILE), "w") as f:
        f.write("{not json")
    with pytest.raises(ValueError, match="cannot read manifest"):
        ClipDataset.load(d)
    with pytest.raises(ValueError, match="cannot read manifest"):
        ClipDataset.load(str(tmp_path / "nowhere"))


def test_save_refuses_invalid_data(tmp_path):
    ds = toy_dataset()
    ds.obj_quat[0] = [0.0, 0.0, 0.0, 2.0]
    with pytest.raises(ValueError, match="'obj_quat'"):
        ds.save(str(tmp_path))
    assert not os.path.exists(tmp_path / CLIPS_FILE)


def test_clip_views(tmp_path):
    ds = toy_dataset()
    c = ds.clip(4)
    s, n = int(ds.clip_start[4]), int(ds.clip_len[4])
    assert np.shares_memory(c["wrist_pos"], ds.wrist_pos)
    np.testing.assert_array_equal(c["obj_pos"], ds.obj_pos[s : s + n])
    assert c["skill"] == "grasp" and c["meta"] == ds.manifest["clips"][4]
    assert ds.clip(-1)["skill"] == "place"
    with pytest.raises(IndexError):
        ds.clip(len(ds))


def test_split_is_deterministic_and_stratified():
    ds = toy_dataset(clips_per_skill=10)
    train, test = ds.split(0.2, seed=1)
    train2, test2 = ds.split(0.2, seed=1)
    np.testing.assert_array_equal(test.wrist_pos, test2.wrist_pos)
    np.testing.assert_array_equal(train.wrist_pos, train2.wrist_pos)
    assert len(train) + len(test) == len(ds) and len(test) == 6
    assert sorted(np.bincount(test.skill_id).tolist()) == [2, 2, 2]
    assert train.manifest["split"] == "train" and test.manifest["split"] == "test"
    # the two splits partition the clips (match them by their first wrist position)
    key = lambda d: {tuple(d.clip(i)["wrist_pos"][0]) for i in range(len(d))}  # noqa: E731
    assert key(train) | key(test) == key(ds) and not key(train) & key(test)
    other = ds.split(0.2, seed=2)[1]
    assert key(other) != key(test)
    assert ds.split(0.0)[1] is None


def test_concat_merges_skills():
    a = toy_dataset(0)
    rng = np.random.default_rng(9)
    b = ClipDataset.from_clips(
        [toy_clip(rng, "catch", 8), toy_clip(rng, "move", 5)], hand="toyhand", dof_names=[f"j{i}" for i in range(D)], object_name="cube",
        fingertips=[f"tip{i}" for i in range(F)], keypoint_names=[f"kp{i}" for i in range(K)],
    )
    c = concat([a, b], split="train")
    assert len(c) == len(a) + 2 and c.num_frames == a.num_frames + 13
    assert c.manifest["skills"] == ["grasp", "move", "place", "catch"]
    assert c.clip(len(a))["skill"] == "catch" and c.clip(len(a) + 1)["skill"] == "move"
    np.testing.assert_array_equal(c.clip(len(a) + 1)["wrist_pos"], b.clip(1)["wrist_pos"])
    other = ClipDataset.from_clips([toy_clip(rng, "move", 5)], hand="otherhand", dof_names=[f"j{i}" for i in range(D)], object_name="cube")
    with pytest.raises(ValueError, match="'hand'"):
        concat([a, other])


def test_stats():
    rng = np.random.default_rng(0)
    clips = [toy_clip(rng, "grasp", 10), toy_clip(rng, "move", 10)]
    clips[0]["hand_keypoints"][3, 1, 2] = -0.02  # 2 cm below the ground in one frame
    clips[1]["contact"][:] = True
    clips[0]["contact"][:] = False
    ds = ClipDataset.from_clips(clips, hand="toyhand", dof_names=[f"j{i}" for i in range(D)], object_name="cube", fingertips=["a", "b", "c"])
    s = ds.stats()
    assert s["clips"] == 2 and s["frames"] == 20 and s["seconds"] == pytest.approx(20 / 60)
    assert s["keypoint_ground_penetration_max"] == pytest.approx(0.02)
    assert s["keypoint_ground_penetration_mean"] == pytest.approx(0.02 / 20)
    assert s["contact_fraction"] == pytest.approx(0.5)
    assert s["per_skill"]["move"]["contact_fraction"] == 1.0 and s["per_skill"]["grasp"]["clips"] == 1
    assert s["contact_fraction_per_fingertip"] == {"a": 0.5, "b": 0.5, "c": 0.5}
    json.dumps(s)
    text = format_stats(s)
    assert "2 clips" in text and "grasp" in text and "move" in text
