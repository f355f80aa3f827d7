"""Reference wrist accelerations per skill: what separates smooth motion from keyframe jumps.

The wrist velocity target (``ActionConfig.wrist_velocity_target``) feeds the reference's one-step velocity to the
wrist drive. Where the reference jumps between replicated keyframes (Regrasp, Rotate chains) that velocity is a kick;
a clip's smooth motion changes its velocity far more slowly. This prints, per skill, percentiles of the per-step
change of the reference wrist's velocity (linear [m/s^2], angular [rad/s^2]: the larger of the change from the
previous and to the next step, the quantity ``wrist_velocity_targets_kernel`` tests against its limits).

Usage: python bench/diag/ref_wrist_accel.py DATA_SPLIT [DATA_SPLIT ...]
"""

from __future__ import annotations

import sys

import numpy as np
from scipy.spatial.transform import Rotation

from hot_warp.hop.clips import ClipDataset


def clip_accels(pos: np.ndarray, quat: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-step linear and angular velocity change [T-1] of one clip's wrist (step t: frame t -> t+1)."""
    v = np.diff(pos, axis=0) * fps
    r = Rotation.from_quat(quat)
    w = (r[:-1].inv() * r[1:]).as_rotvec() * fps  # body-frame angular velocity per step
    w = r[:-1].apply(w)  # world frame, so that consecutive steps compare
    z = np.zeros((1, 3))
    dv = np.maximum(np.linalg.norm(v - np.vstack([z, v[:-1]]), axis=1), np.linalg.norm(v - np.vstack([v[1:], z]), axis=1))
    dw = np.maximum(np.linalg.norm(w - np.vstack([z, w[:-1]]), axis=1), np.linalg.norm(w - np.vstack([w[1:], z]), axis=1))
    return dv * fps, dw * fps


def main(paths: list[str]) -> None:
    per = {}
    for path in paths:
        ds = ClipDataset.load(path)
        fps = float(ds.manifest["fps"])
        for c in range(len(ds.clip_start)):
            s, n = int(ds.clip_start[c]), int(ds.clip_len[c])
            skill = ds.manifest["skills"][int(ds.skill_id[c])]
            a, b = clip_accels(ds.wrist_pos[s : s + n].astype(float), ds.wrist_quat[s : s + n].astype(float), fps)
            # interior steps only: the first and last compare against rest
            d = per.setdefault(skill, ([], []))
            d[0].append(a[1:-1])
            d[1].append(b[1:-1])
    qs = (50, 90, 99, 99.9, 100)
    print("| skill | steps | lin. accel p50/p90/p99/p99.9/max [m/s^2] | ang. accel p50/p90/p99/p99.9/max [rad/s^2] |")
    print("|---|---|---|---|")
    for skill, (a, b) in sorted(per.items()):
        a, b = np.concatenate(a), np.concatenate(b)
        fa = " / ".join(f"{x:.1f}" for x in np.percentile(a, qs))
        fb = " / ".join(f"{x:.1f}" for x in np.percentile(b, qs))
        print(f"| {skill} | {len(a)} | {fa} | {fb} |")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
