"""Re-test the held grasps of a set as stored (``retest_stored``, as the env starts a clip) under the 6 axis loads
and under the 6 axes + 8 diagonals (``HoldTestConfig.diagonals``), one perturbation draw each, and print which held
grasps fail only the diagonals (and at which diagonal). Compare with the grasps whose Move clips Open-Loop drops
(`bench/diag/move_failures.py`). CPU: ~2-4 min for 66 grasps.

Usage: python bench/diag/diagonal_hold_check.py [GRASP_SET] [--draws 1]
"""
import argparse
import dataclasses

import numpy as np

from hot_warp.hop.grasp_filter import HoldTestConfig, load_directions, retest_stored
from hot_warp.hop.grasp_set import GraspSet


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("grasps", nargs="?", default="hop/data/grasps_mano_bottle")
    ap.add_argument("--draws", type=int, default=1)
    ap.add_argument("--device", default="cpu")
    a = ap.parse_args()
    gs = GraspSet.load(a.grasps)
    idx = np.flatnonzero(gs.held)
    sub = gs.subset(idx)
    out = {}
    for diag in (False, True):
        cfg = dataclasses.replace(HoldTestConfig(), diagonals=diag, verify_draws=a.draws)
        out[diag] = retest_stored(sub, a.device, cfg)
        print(f"diagonals={diag}: {int(out[diag]['held'].sum())} of {len(idx)} held grasps hold again", flush=True)
    dirs = load_directions(True)
    only = np.flatnonzero(out[False]["held"] & ~out[True]["held"])
    print("grasps (index in the set) failing only with the diagonals:", [int(idx[i]) for i in only])
    both = np.flatnonzero(out[False]["held"] & out[True]["held"])
    print("grasps (index in the set) holding in all 14 directions:", [int(idx[i]) for i in both])
    print("max shift [cm] with diagonals, per held grasp:", np.round(100 * out[True]["max_shift"], 1).tolist())
    _ = dirs


if __name__ == "__main__":
    main()
