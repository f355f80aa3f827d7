"""Hold test with verification (``HoldTestConfig(verify=True)``) on every candidate of a grasp set, without and with
the wrist armature (``HoldTestConfig.wrist_armature`` = None, i.e. the asset's 0, and 0.01 kg·m²): how much of the
hold test's low yield was the wrist drive? Prints one JSON line per arm: candidates, those passing the quality
thresholds, held in the first test and verified, over all candidates and over the threshold-passing ones, and for
the verified grasps that fail the thresholds, how many miss each of them.

Session 13 (CPU, 2 cores; candidates from ``OMP_NUM_THREADS=1 python -m hot_warp.hop grasps --hand mano --object bottle
--count 256 --contacts 5 --seed S --out DIR``, ~150 s each): see docs/status.md, session 13.

Usage: python bench/diag/wrist_armature_yield.py GRASP_SET [--device cpu] [--values none,0.01] [--save VERDICTS.npz]
"""
import argparse
import json
import time

import numpy as np

from hot_warp.hop.grasp_filter import HoldTestConfig, filter_grasps
from hot_warp.hop.grasp_set import GraspSet
from hot_warp.hop.grasp_synthesis import passes_thresholds, quality_thresholds


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("grasps")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--values", default="none,0.01", help="wrist armature values [kg·m²] ('none': the asset's)")
    ap.add_argument("--save", default=None, help="write the per-grasp verdicts (held, held_first_test per value) to this .npz")
    a = ap.parse_args()
    gs = GraspSet.load(a.grasps)
    ok = passes_thresholds(gs)
    t = quality_thresholds()
    saved = {}
    for v in a.values.split(","):
        arm = None if v == "none" else float(v)
        t0 = time.time()
        out = filter_grasps(gs, device=a.device, seed=0, config=HoldTestConfig(verify=True, wrist_armature=arm))
        first = np.asarray(out.extra["hold_test"]["held_first_test"], dtype=bool)
        # the verified grasps that fail the quality thresholds: which threshold each one misses (a grasp can miss several)
        lost = out.held & ~ok
        misses = {k: int((lost & ~(np.asarray(getattr(gs, k)) < t[k])).sum()) for k in ("fc_residual", "max_penetration", "contact_distance")}
        print(json.dumps({"grasps": a.grasps, "wrist_armature": arm, "candidates": len(gs), "pass_thresholds": int(ok.sum()),
                          "held_first_test": int(first.sum()), "verified": int(out.held.sum()),
                          "held_first_test_of_passing": int((first & ok).sum()), "verified_of_passing": int((out.held & ok).sum()),
                          "verified_failing_threshold": misses, "thresholds": t, "hold_test_s": round(time.time() - t0)}), flush=True)
        saved[f"held_{v}"], saved[f"held_first_test_{v}"] = out.held, first
    if a.save:
        np.savez(a.save, **saved)


if __name__ == "__main__":
    main()
