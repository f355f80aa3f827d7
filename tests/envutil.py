"""Small reference clips built by construction, for env tests that must not depend on grasp synthesis."""

import numpy as np

from hot_warp.assets.hand_spec import keypoint_positions
from hot_warp.assets.library import load_hand_spec, object_meta


def hover_clips(hand: str = "mano", obj: str = "bottle", frames: int = 40, num_clips: int = 2, skill: str = "freemove") -> dict:
    """Clips of an open hand moving 5 cm in the air beside an object that rests on the ground (no contact)."""
    spec = load_hand_spec(hand)
    meta = object_meta(obj)
    d = spec.num_finger_dofs
    rest_z = float(meta["rest_height"]) if "rest_height" in meta else -float(meta["bounding_box"]["min"][2])
    arrays = {k: [] for k in ("wrist_pos", "wrist_quat", "finger_q", "hand_keypoints", "obj_pos", "obj_quat", "contact")}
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
