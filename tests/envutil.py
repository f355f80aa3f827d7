"""Small reference clips built by construction, for env tests that must not depend on grasp synthesis."""

import os

import numpy as np

from hot_warp.assets.hand_spec import keypoint_positions
from hot_warp.assets.library import load_hand_spec, object_meta
from hot_warp.hop.clips import ClipDataset

CLIP_KEYS = ("wrist_pos", "wrist_quat", "finger_q", "hand_keypoints", "obj_pos", "obj_quat", "contact")
"""The per-frame arrays of a clip."""


def hover_clips(hand: str = "mano", obj: str = "bottle", frames: int = 40, num_clips: int = 2, skill: str = "freemove") -> dict:
    """Clips of an open hand moving 5 cm in the air beside an object that rests on the ground (no contact)."""
    spec = load_hand_spec(hand)
    meta = object_meta(obj)
    d = spec.num_finger_dofs
    rest_z = float(meta["rest_height"]) if "rest_height" in meta else -float(meta["bounding_box"]["min"][2])
    arrays = {k: [] for k in CLIP_KEYS}
    for c in range(num_clips):
        wp_ = np.zeros((frames, 3))
        wp_[:, 0] = -0.35 + np.linspace(0.0, 0.05, frames)
        wp_[:, 1] = 0.05 * c
        wp_[:, 2] = 0.20
        wq = np.tile([0.0, 0.0, 0.0, 1.0], (frames, 1))
        lo = np.array([x.lower for x in spec.finger_dofs])
        hi = np.array([x.upper for x in spec.finger_dofs])
        fq = np.clip(np.zeros((frames, d)), lo, hi)
        arrays["wrist_pos"].append(wp_)
        arrays["wrist_quat"].append(wq)
        arrays["finger_q"].append(fq)
        arrays["hand_keypoints"].append(keypoint_positions(spec, wp_, wq, fq))
        arrays["obj_pos"].append(np.tile([0.0, 0.0, rest_z], (frames, 1)))
        arrays["obj_quat"].append(np.tile([0.0, 0.0, 0.0, 1.0], (frames, 1)))
        arrays["contact"].append(np.zeros((frames, len(spec.fingertips)), dtype=bool))
    out = {k: np.concatenate(v).astype(np.float32 if k != "contact" else bool) for k, v in arrays.items()}
    out["clip_start"] = np.arange(num_clips, dtype=np.int64) * frames
    out["clip_len"] = np.full(num_clips, frames, dtype=np.int64)
    out["skill_id"] = np.zeros(num_clips, dtype=np.int32)
    out["skills"] = [skill]
    return out


def clip_list(d: dict, skill: str) -> list[dict]:
    """The clips of :func:`hover_clips`' output, one dict each (copies), as ``ClipDataset.from_clips`` takes them."""
    return [{k: d[k][s : s + n].copy() for k in CLIP_KEYS} | {"skill": skill} for s, n in zip(d["clip_start"], d["clip_len"])]


def mano_dataset(per: list[dict], split: str, hand: str = "mano", obj: str = "bottle") -> ClipDataset:
    """MANO clips ``per`` as a dataset whose manifest names ``hand`` and ``obj``."""
    spec = load_hand_spec("mano")
    return ClipDataset.from_clips(per, hand=hand, dof_names=[x.name for x in spec.finger_dofs], object_name=obj, split=split,
                                  fingertips=spec.fingertips)


def save_hover_dataset(root: str, split: str, obj: str = "bottle", frames: int = 40, clips: int = 2, skill: str = "freemove",
                       hand: str = "mano") -> ClipDataset:
    """:func:`hover_clips` of ``obj`` saved as ``root/split`` with a manifest naming ``hand``; returns the dataset."""
    ds = mano_dataset(clip_list(hover_clips(obj=obj, frames=frames, num_clips=clips, skill=skill), skill), split, hand, obj)
    ds.save(os.path.join(root, split))
    return ds


def tiny_residual_run(tmp_path, *flags: str, save=save_hover_dataset) -> tuple[str, str]:
    """(data, run): a one-iteration ``tiny`` Grasp run of a residual policy on hover clips (3 train, 2 test, saved by
    ``save(root, split, clips=, skill=)``) with one clip held out, so its folder has ``start.pt`` (the zero action)
    beside ``model_0.pt`` (one update at learning rate 0.01: non-zero actions); ``flags`` go to ``hot_warp.train``."""
    from hot_warp.train import main

    data, runs = str(tmp_path / "data"), str(tmp_path / "runs")
    save(data, "train", clips=3, skill="grasp")
    save(data, "test", clips=2, skill="grasp")
    assert main(["--data", data, "--skills", "grasp", "--preset", "tiny", "--device", "cpu", "--max-iterations", "1",
                 "--runs", runs, "--run-name", "r", "--no-eval", "--residual-to-reference", "--validation-clips", "1",
                 "--learning-rate", "0.01", *flags]) == 0
    return data, os.path.join(runs, "r")
