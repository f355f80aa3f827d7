"""The 6 held embedded MANO/bottle grasps (index = the `grasps` index of HOP clips) re-tested with their stored PD
targets (squeeze 0: they already include it) under longer or harder hold phases; max object shift per grasp. CPU.
Compare with the per-grasp Move drops of ol_move_profile.py."""
import dataclasses

import numpy as np

from hot_warp.hop.__main__ import _load_grasps
from hot_warp.hop.grasp_filter import HoldTestConfig, filter_grasps

g = _load_grasps("hop/data/grasps_mano_bottle")
held = g.subset(np.flatnonzero(g.held))
for name, kw in [("default phases", {}), ("phase 1.5 s", {"phase_s": 1.5}), ("perturb 1.0", {"perturb": 1.0}),
                 ("load 2 g", {"perturb": 1.0, "phase_s": 1.0})]:
    cfg = dataclasses.replace(HoldTestConfig(), squeeze=0.0, **kw)
    out = filter_grasps(held, device="cpu", config=cfg)
    print(f"{name:15s} held {out.held.astype(int).tolist()} max shift cm "
          f"{[round(100 * s, 1) for s in out.extra['hold_test']['max_shift']]}", flush=True)

# the same re-test, but the fingers start at the angles they settled at in the original test (not at the stored
# squeezed targets, which penetrate the object), targets = the stored finger_q
from hot_warp.assets.library import load_hand_spec  # noqa: E402
from hot_warp.hop.grasp_filter import build_hold_scene, grasp_joint_targets, run_hold_test  # noqa: E402

spec = load_hand_spec("mano")
settled = np.asarray(g.extra["hold_test"]["settled_finger_q"])[np.flatnonzero(g.held)]
q0, tg = grasp_joint_targets(spec, held, 0.0)
q0[:, 6:] = settled
cfg = HoldTestConfig(squeeze=0.0)
model, solver, layout = build_hold_scene("mano", "bottle", len(held), "cpu", cfg)
res = run_hold_test(model, solver, layout, q0, tg, cfg)
print(f"{'settled start':15s} held {res['held'].astype(int).tolist()} max shift cm {[round(100 * float(s), 1) for s in res['max_shift']]}")
