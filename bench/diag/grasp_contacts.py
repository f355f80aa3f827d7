"""How the contact count and per-finger contact pools change how many MANO bottle grasps hold (and stay held).

Usage: OMP_NUM_THREADS=1 python bench/diag/grasp_contacts.py CONTACTS SPREAD [COUNT] [SEED] [OUT]
    CONTACTS: contacts per grasp (SynthesisConfig.num_contacts, default 4)
    SPREAD: 1 draws each contact slot from its own finger's pool (SynthesisConfig.spread_contacts), 0 does not
    COUNT: candidates (default 128), SEED: seed (default 0), OUT: save the verified set here (optional)

Prints one JSON line: candidates, threshold-passing, held (hold test), verified (held in every verification draw).
"""

import dataclasses
import json
import sys
import time

import torch

from hot_warp.hop.grasp_filter import filter_grasps, verify_grasps
from hot_warp.hop.grasp_synthesis import SynthesisConfig, passes_thresholds, synthesize_grasps


def main() -> None:
    contacts, spread = int(sys.argv[1]), bool(int(sys.argv[2]))
    count = int(sys.argv[3]) if len(sys.argv) > 3 else 128
    seed = int(sys.argv[4]) if len(sys.argv) > 4 else 0
    torch.set_num_threads(1)
    cfg = dataclasses.replace(SynthesisConfig(), num_contacts=contacts, spread_contacts=spread)
    t0 = time.time()
    grasps = synthesize_grasps("mano", "bottle", count, seed=seed, device="cpu", steps=3000, config=cfg)
    t_syn = time.time() - t0
    ok = grasps.subset(passes_thresholds(grasps))
    held = filter_grasps(ok, device="cpu", seed=seed)
    verified = verify_grasps(held, device="cpu", seed=seed)
    if len(sys.argv) > 5:
        verified.save(sys.argv[5])
    print(json.dumps({"contacts": contacts, "spread": spread, "seed": seed, "candidates": count,
                      "thresholds": len(ok), "held": int(held.held.sum()), "verified": int(verified.held.sum()),
                      "synthesis_s": round(t_syn, 1), "wall_s": round(time.time() - t0, 1)}))


if __name__ == "__main__":
    main()
