"""Does a balanced squeeze (HoldTestConfig.squeeze_mode="balanced") hold grasps the uniform squeeze drops? (CPU.)

    python bench/diag/balanced_squeeze_ab.py hop/data/grasps_mano_bottle_verified5 --count 64 \\
        --arms uniform:0.3,balanced:30,balanced:60 [--held]

Draws ``--count`` grasps (seeded) that the set does *not* hold (or, with ``--held``, that it holds: does the arm keep
them?) and runs the full hold test with verification (:func:`hot_warp.hop.grasp_filter.filter_grasps`,
``verify=True``) once per arm: ``uniform:S`` is the default controller with squeeze S rad, ``balanced:F`` the balanced
one with F N of total grip force (:func:`hot_warp.hop.grasp_filter.balanced_squeeze`). Prints held in the first test
and verified per arm, and the union over the arms.
"""

import argparse
import time

import numpy as np

from hot_warp.hop.grasp_filter import HoldTestConfig, filter_grasps
from hot_warp.hop.grasp_set import GraspSet


def arm_config(arm: str) -> HoldTestConfig:
    mode, value = arm.split(":")
    if mode == "uniform":
        return HoldTestConfig(squeeze=float(value), verify=True)
    if mode == "balanced":
        return HoldTestConfig(squeeze_mode="balanced", grip_force=float(value), verify=True)
    raise ValueError(f"arm must be uniform:S or balanced:F, got {arm!r}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("grasps", help="grasp set folder")
    p.add_argument("--count", type=int, default=64, help="grasps to test (default: %(default)s)")
    p.add_argument("--arms", default="uniform:0.3,balanced:30,balanced:60", help="comma-separated arms (default: %(default)s)")
    p.add_argument("--held", action="store_true", help="draw from the held grasps instead of the rejected ones")
    p.add_argument("--seed", type=int, default=0, help="draw and perturbation seed (default: %(default)s)")
    p.add_argument("--device", default="cpu", help="Warp device (default: %(default)s)")
    args = p.parse_args()
    gs = GraspSet.load(args.grasps)
    pool = np.flatnonzero(gs.held if args.held else ~gs.held)
    rng = np.random.default_rng(args.seed)
    idx = np.sort(rng.choice(pool, size=min(args.count, pool.size), replace=False))
    cand = gs.subset(idx)
    if args.held:  # test them from their synthesised pose, as a fresh candidate would be
        cand = cand.subset(np.arange(len(cand)))
        cand.finger_target = cand.finger_q.copy()
    print(f"{args.grasps}: {len(gs)} grasps, {int(gs.held.sum())} held; testing {len(cand)} of the {pool.size} {'held' if args.held else 'not held'}")
    verdicts = []
    for arm in (a for a in args.arms.split(",") if a):
        t0 = time.time()
        out = filter_grasps(cand, device=args.device, seed=args.seed, config=arm_config(arm))
        first = int(np.sum(out.extra["hold_test"]["held_first_test"]))
        verdicts.append(out.held.copy())
        print(f"{arm}: held in the first test {first}, verified {int(out.held.sum())} ({time.time() - t0:.0f} s)", flush=True)
    print(f"union of the arms: {int(np.any(np.stack(verdicts), axis=0).sum())} verified of {len(cand)}")


if __name__ == "__main__":
    main()
