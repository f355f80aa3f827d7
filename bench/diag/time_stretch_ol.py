"""Open-Loop on test clips played slower: every clip resampled to ``factor`` × its frames (positions and finger
angles linear, orientations by SLERP, contact labels from the nearest frame), same env, seeds and perturbations as
``hot_warp.eval``. If the slowed clips keep the object, the drops come from the motion's dynamics (the grasp
cannot carry the object at the clip's speed) rather than from a grasp that cannot hold at all.

Usage: python bench/diag/time_stretch_ol.py CHECKPOINT TEST_DIR [--factors 1,2] [--skills move] [--seeds 2]
"""
import dataclasses
import os
import sys

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from move_failures import eval_env, probe_args, saved_env_config, summary, trace  # noqa: E402

from hot_warp.hop.clips import ClipDataset  # noqa: E402
from hot_warp.train import select_skills  # noqa: E402

LINEAR = ("wrist_pos", "finger_q", "finger_target", "hand_keypoints", "obj_pos")


def stretch(ds: ClipDataset, factor: float) -> ClipDataset:
    parts = {k: [] for k in LINEAR + ("wrist_quat", "obj_quat", "contact")}
    starts, lens = [], []
    at = 0
    for c in range(len(ds.clip_start)):
        s, L = int(ds.clip_start[c]), int(ds.clip_len[c])
        M = int(round((L - 1) * factor)) + 1
        u = np.linspace(0.0, L - 1, M)
        for k in LINEAR:
            a = getattr(ds, k)[s:s + L].astype(np.float64)
            lo = np.floor(u).astype(int).clip(0, L - 1)
            hi = np.minimum(lo + 1, L - 1)
            w = (u - lo).reshape((-1,) + (1,) * (a.ndim - 1))
            parts[k].append((1 - w) * a[lo] + w * a[hi])
        for k in ("wrist_quat", "obj_quat"):
            parts[k].append(Slerp(np.arange(L), Rotation.from_quat(getattr(ds, k)[s:s + L]))(u).as_quat())
        parts["contact"].append(ds.contact[s:s + L][np.rint(u).astype(int)])
        starts.append(at)
        lens.append(M)
        at += M
    arrays = {k: np.concatenate(v) for k, v in parts.items()}
    return dataclasses.replace(ds, **arrays, clip_start=np.asarray(starts), clip_len=np.asarray(lens))


def main():
    ap = probe_args(__doc__)
    ap.add_argument("--factors", default="1,2")
    a = ap.parse_args()
    base = select_skills(ClipDataset.load(a.data), a.skills.split(","))
    n = len(base.clip_start)
    for f in [float(x) for x in a.factors.split(",")]:
        env = eval_env(saved_env_config(a.checkpoint, a.device), stretch(base, f), a)
        rolls = trace(env, list(range(n)), a.seeds, None)
        lost = sorted({r[0] for r in rolls if r[6] >= 0})
        print(f"slowed x{f:g}: Open-Loop {summary(rolls)} (clips {lost})", flush=True)


if __name__ == "__main__":
    main()
