"""Does a second squeeze level rescue grasps that the default hold test rejects? (CPU, minutes per level.)

    python bench/diag/squeeze_union.py hop/data/grasps_mano_bottle_verified5 --count 128 --squeeze 0.15,0.3,0.45

Takes ``--count`` grasps (seeded draw) that are *not* held in the set (they failed the hold test or its
verification at the default squeeze of 0.3 rad) and runs the full hold test with verification
(:func:`hot_warp.hop.grasp_filter.filter_grasps`, ``verify=True``) at each squeeze level. Prints, per level, how many
hold (first test and verified) and how many verified grasps the union of the levels gives. At 0.3 the count measures
how often a re-drawn perturbation flips a rejected grasp; the other levels' excess over it is what a per-candidate
search over squeeze levels (one world per level, the hold test is ~10% of the pipeline's time) would add to the
yield. With ``--json`` the per-grasp verdicts are written too.
"""

import argparse
import json
import time

import numpy as np

from hot_warp.hop.grasp_filter import HoldTestConfig, filter_grasps
from hot_warp.hop.grasp_set import GraspSet


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("grasps", help="grasp set folder")
    p.add_argument("--count", type=int, default=128, help="rejected grasps to re-test (default: %(default)s)")
    p.add_argument("--squeeze", default="0.15,0.3,0.45", help="squeeze levels [rad] (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="draw and perturbation seed (default: %(default)s)")
    p.add_argument("--device", default="cpu", help="Warp device (default: %(default)s)")
    p.add_argument("--json", default=None, help="write the verdicts here")
    args = p.parse_args()
    gs = GraspSet.load(args.grasps)
    pool = np.flatnonzero(~gs.held)
    rng = np.random.default_rng(args.seed)
    idx = np.sort(rng.choice(pool, size=min(args.count, pool.size), replace=False))
    cand = gs.subset(idx)
    print(f"{args.grasps}: {len(gs)} grasps, {int(gs.held.sum())} held; re-testing {len(cand)} of the {pool.size} not held")
    verdicts = {}
    for s in (float(x) for x in args.squeeze.split(",") if x):
        t0 = time.time()
        out = filter_grasps(cand, device=args.device, seed=args.seed, config=HoldTestConfig(squeeze=s, verify=True))
        first = int(np.sum(out.extra["hold_test"]["held_first_test"]))
        verdicts[s] = out.held.copy()
        print(f"squeeze {s:.2f}: held in the first test {first}, verified {int(out.held.sum())} ({time.time() - t0:.0f} s)", flush=True)
    union = np.any(np.stack(list(verdicts.values())), axis=0)
    print(f"union of the levels: {int(union.sum())} verified of {len(cand)}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"grasps": args.grasps, "indices": idx.tolist(), "verified": {str(k): v.tolist() for k, v in verdicts.items()}}, f)


if __name__ == "__main__":
    main()
