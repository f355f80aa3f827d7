"""How far the stored fingertips of a grasp set sit inside the object (CPU, seconds).

    python bench/diag/tip_penetration.py hop/data/grasps_mano_bottle_held5

Per fingertip: the signed distance [mm] from the tip collider's surface to the object's surface at the stored
``finger_q`` (negative = inside), its 10/50/90th percentiles over the grasps, and the share of grasps within the
6 mm contact-label threshold (``SkillConfig.contact_threshold``). For held grasps ``finger_q`` is the squeezed PD
target that held the object (hop/grasp_filter.py), not the angles the fingers reached, so a clip built from it
has a reference hand partly inside the object and labels every fingertip in contact.
"""

import sys

import numpy as np

from hot_warp.assets.library import load_hand_spec
from hot_warp.hop.grasp_set import GraspSet
from hot_warp.hop.skills import ObjectModel, SkillConfig, hand_geometry


def main(path: str) -> None:
    gs = GraspSet.load(path)
    spec = load_hand_spec(gs.hand)
    hg, obj = hand_geometry(spec), ObjectModel.load(gs.object)
    bp, br = hg.bodies(gs.wrist_pos.astype(np.float64), gs.wrist_quat.astype(np.float64), gs.finger_q.astype(np.float64))
    pts = bp[:, hg.tip_body, None, :] + np.einsum("gfij,fsj->gfsi", br[:, hg.tip_body], hg.tip_local)
    d = (obj.signed_distance(pts).min(axis=-1) - hg.tip_r) * 1e3  # [G, F] mm
    thr = SkillConfig().contact_threshold * 1e3
    print(f"{path}: {len(gs.wrist_pos)} grasps ({int(np.sum(gs.held))} held); tip surface to object surface [mm], negative = inside")
    print(f"{'tip':>10} {'p10':>7} {'median':>7} {'p90':>7} {'inside':>7} {'< %.0f mm' % thr:>8}")
    for k, tip in enumerate(spec.fingertips):
        p10, p50, p90 = np.percentile(d[:, k], [10, 50, 90])
        print(f"{tip:>10} {p10:7.1f} {p50:7.1f} {p90:7.1f} {np.mean(d[:, k] < 0):7.0%} {np.mean(d[:, k] < thr):8.0%}")


if __name__ == "__main__":
    main(sys.argv[1])
