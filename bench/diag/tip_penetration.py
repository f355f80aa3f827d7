"""How far the stored fingertips of a grasp set sit inside the object (CPU, seconds).

    python bench/diag/tip_penetration.py hop/data/grasps_mano_bottle_held5

Per fingertip and per configuration (``finger_q``, where a grasp's fingers are; ``finger_target``, the PD targets
that produce it): the signed distance [mm] from the tip collider's surface to the object's surface (negative =
inside), its 10/50/90th percentiles over the held grasps (all grasps when none is held), and the share within
the 6 mm contact-label threshold (``SkillConfig.contact_threshold``). Clips take keypoints and contact labels from
``finger_q``: in sets written before ``finger_target`` existed, a held grasp's ``finger_q`` was its squeezed target,
so the reference fingertips sat up to 3 cm inside the bottle and every tip was labelled in contact (docs/experiments/reference-hand.md).
"""

import sys

import numpy as np

from hot_warp.assets.library import load_hand_spec
from hot_warp.hop.grasp_set import GraspSet
from hot_warp.hop.skills import ObjectModel, SkillConfig, hand_geometry


def tip_distances(gs: GraspSet, finger) -> np.ndarray:
    """[G, F] tip-surface-to-object-surface distance [m] of the grasps with finger angles ``finger`` [G, D]."""
    hg, obj = hand_geometry(load_hand_spec(gs.hand)), ObjectModel.load(gs.object)
    bp, br = hg.bodies(gs.wrist_pos.astype(np.float64), gs.wrist_quat.astype(np.float64), np.asarray(finger, dtype=np.float64))
    g = len(gs)
    return hg.tip_distances(bp, br, obj, np.zeros((g, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (g, 1)))


def main(path: str) -> None:
    gs = GraspSet.load(path)
    sel = gs.held if gs.held.any() else np.ones(len(gs), dtype=bool)
    spec = load_hand_spec(gs.hand)
    thr = SkillConfig().contact_threshold * 1e3
    print(f"{path}: {len(gs)} grasps ({int(np.sum(gs.held))} held; rows over {int(sel.sum())}); tip surface to object surface [mm], negative = inside")
    for name in ("finger_q", "finger_target"):
        d = tip_distances(gs.subset(sel), getattr(gs, name)[sel]) * 1e3
        print(f"{name}:\n{'tip':>12} {'p10':>7} {'median':>7} {'p90':>7} {'inside':>7} {'< %.0f mm' % thr:>8}")
        for k, tip in enumerate(spec.fingertips):
            p10, p50, p90 = np.percentile(d[:, k], [10, 50, 90])
            print(f"{tip:>12} {p10:7.1f} {p50:7.1f} {p90:7.1f} {np.mean(d[:, k] < 0):7.0%} {np.mean(d[:, k] < thr):8.0%}")


if __name__ == "__main__":
    main(sys.argv[1])
