"""Which phase of the hold test do threshold-passing grasps fail in? (A yield diagnostic for issue 4.)

Usage: OMP_NUM_THREADS=1 python bench/diag/hold_fail_phases.py GRASP_SET [COUNT] [SEED]

Runs the hold test (no verification) on COUNT of the set's grasps that are not held (their synthesised poses) and
prints how many fail in the settle phase and in each load phase, and for the load phases the failing load's
direction in the wrist frame: MANO's palm faces the wrist frame's -z, so a load with wrist-frame z < 0 pulls the
object away from the palm, one with z > 0 presses it into the palm. The phases run in the order +x, -x, +y, -y,
+z, -z, so a grasp weak in several directions counts under the first of them.

Session 5 (`hop/data/grasps_mano_bottle_verified5 96`, CPU, armature 1e-2, about 3 minutes on 2 cores): 3 of the 96
not-held grasps hold now; 9 fail in the settle phase, 84 under a load (+x 34, -x 24, +y 14, -y 9, +z 2, -z 1);
the failing load pulls the object away from the palm in 41, sideways in 34, into the palm in 9.
"""
import sys
from collections import Counter

import numpy as np

from hot_warp.assets.hand_spec import quat_to_matrix
from hot_warp.hop.grasp_filter import filter_grasps
from hot_warp.hop.grasp_set import GraspSet

path = sys.argv[1]
count = int(sys.argv[2]) if len(sys.argv) > 2 else 64
seed = int(sys.argv[3]) if len(sys.argv) > 3 else 0
gs = GraspSet.load(path)
idx = np.flatnonzero(~gs.held)[:count]
sub = gs.subset(idx)
out = filter_grasps(sub, device="cpu", seed=seed)
phase = np.array(out.extra["hold_test"]["first_failed_phase"])
names = {-1: "none (held or non-finite)", 0: "settle", 1: "+x", 2: "-x", 3: "+y", 4: "-y", 5: "+z", 6: "-z"}
c = Counter(phase.tolist())
print(f"{len(sub)} grasps, {int(out.held.sum())} held")
for k in sorted(c):
    print(f"  first failed phase {names[k]:26s} {c[k]}")
load = phase >= 1
dirs = np.zeros((len(sub), 3))
for i in np.flatnonzero(load):
    dirs[i, (phase[i] - 1) // 2] = 1.0 if phase[i] % 2 == 1 else -1.0
rot = quat_to_matrix(sub.wrist_quat)  # wrist -> object frame
d_wrist = np.einsum("gji,gj->gi", rot, dirs)  # R^T d
z = d_wrist[load, 2]
print(f"load-phase failures: {int(load.sum())}; failing load's wrist-frame z: away from the palm (z < -0.5) {(z < -0.5).sum()}, "
      f"sideways {((z >= -0.5) & (z <= 0.5)).sum()}, into the palm (z > 0.5) {(z > 0.5).sum()}")
