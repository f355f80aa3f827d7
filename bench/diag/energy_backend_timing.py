"""Time the grasp-synthesis energy per backend: the object distance, the sphere pairs of E_spen, and the whole energy
with its gradient (one optimisation step's forward and backward), Warp kernels against torch ops, same poses.

Usage:
    python bench/diag/energy_backend_timing.py [--device cpu] [--grasps 512] [--repeats 10] [--threads N] [--json OUT]

Prints one line per measurement and the speed-up; on CUDA each time is a median of synchronised repeats (eager,
no CUDA graph: ``bench/grasp_bench.py --energy-backend`` times the captured optimisation).
"""

import argparse
import json
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu")
    p.add_argument("--hand", default="mano")
    p.add_argument("--object", default="bottle")
    p.add_argument("--grasps", type=int, default=512)
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)

    import numpy as np
    import torch

    from hot_warp.assets.library import load_hand_spec
    from hot_warp.hop.grasp_synthesis import (ConvexSDF, GraspEnergy, SynthesisConfig, TorchHand, initial_contacts,
                                              initial_poses, object_geometry)

    if args.threads:
        torch.set_num_threads(args.threads)
    spec = load_hand_spec(args.hand)
    visual, pieces = object_geometry(args.object)
    cfg = SynthesisConfig()
    rng = np.random.default_rng(0)
    x0 = torch.as_tensor(initial_poses(spec, visual.convex_hull, args.grasps, rng, cfg), dtype=torch.float32, device=args.device)
    hand = TorchHand(spec, args.device)
    pool, size = (a.cpu().numpy() for a in hand.contact_pools(cfg.num_contacts))
    c0 = torch.as_tensor(initial_contacts(pool, size, args.grasps, rng), device=args.device)
    sync = torch.cuda.synchronize if args.device.startswith("cuda") else (lambda: None)

    def timed(fn) -> float:
        fn()
        sync()
        times = []
        for _ in range(args.repeats):
            t = time.perf_counter()
            fn()
            sync()
            times.append(time.perf_counter() - t)
        return 1e3 * statistics.median(times)

    out = {"device": args.device if not args.device.startswith("cuda") else torch.cuda.get_device_name(), "grasps": args.grasps,
           "threads": torch.get_num_threads(), "ms": {}}
    for backend in ("warp", "torch"):
        hand.spen_backend = backend
        sdf = ConvexSDF(pieces, args.device, backend=backend)
        energy = GraspEnergy(hand, sdf, cfg)
        wp_, wr, q = energy.unpack(x0)
        bp, br = hand.forward_kinematics(wp_, wr, q)
        centres = hand.points_on_bodies(bp, br, hand.sphere_body, hand.sphere_local).detach().requires_grad_(True)

        def sdf_step():
            (g,) = torch.autograd.grad(sdf(centres).sum(), centres)
            return g

        def spen_step():
            (g,) = torch.autograd.grad(hand.self_penetration(bp, br, centres).sum(), centres)
            return g

        def energy_step():
            x = x0.clone().requires_grad_(True)
            e, _ = energy(x, c0)
            (g,) = torch.autograd.grad(e.sum(), x)
            return g

        out["ms"][backend] = {"object_distance": timed(sdf_step), "self_penetration": timed(spen_step), "energy_and_gradient": timed(energy_step)}
    for term in out["ms"]["warp"]:
        w, t = out["ms"]["warp"][term], out["ms"]["torch"][term]
        print(f"{term:22s} warp {w:9.2f} ms   torch {t:9.2f} ms   speed-up {t / w:5.2f}x  ({out['device']}, {args.grasps} grasps)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
