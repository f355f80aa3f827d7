"""Wall time of grasp synthesis' final evaluation (:func:`hot_warp.hop.grasp_synthesis.evaluate_grasps`) on CPU.

    python bench/diag/evaluate_timing.py --count 256 --threads 2

Evaluates ``--count`` initial MANO/bottle poses (seed 0, 5 contacts, no optimisation: the evaluation's cost does
not depend on the pose) and prints the time and a checksum of ``max_penetration`` so that two versions of the code
can be compared on the same input.
"""

import argparse
import time

import numpy as np
import torch

from hot_warp.assets.library import load_hand_spec
from hot_warp.hop.grasp_synthesis import ConvexSDF, SynthesisConfig, TorchHand, evaluate_grasps, initial_contacts, initial_poses, object_geometry


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--count", type=int, default=256, help="poses (default: %(default)s)")
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads (default: %(default)s)")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    cfg = SynthesisConfig(num_contacts=5)
    spec = load_hand_spec("mano")
    visual, pieces = object_geometry("bottle")
    hand, sdf = TorchHand(spec, "cpu"), ConvexSDF(pieces, "cpu")
    rng = np.random.default_rng(0)
    x0 = torch.as_tensor(initial_poses(spec, visual.convex_hull, args.count, rng, cfg), dtype=torch.float32)
    pool, size = (a.numpy() for a in hand.contact_pools(5, cfg.spread_contacts))
    c0 = torch.as_tensor(initial_contacts(pool, size, args.count, rng))
    t = time.perf_counter()
    res = evaluate_grasps(hand, sdf, visual, x0, c0)
    dt = time.perf_counter() - t
    pen = res["max_penetration"]
    print(f"evaluate_grasps: {args.count} poses in {dt:.2f} s; max_penetration sum {pen.sum():.12f} m, max {pen.max():.6f} m")


if __name__ == "__main__":
    main()
