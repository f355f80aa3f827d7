"""Open-Loop on test clips with MuJoCo's noslip post-solver at several iteration counts (``SolverConfig.
noslip_iterations``) and contact dimensionalities (``SolverConfig.condim``), same rollouts as ``hot_warp.eval`` (a checkpoint's saved env config, its seeds and
perturbations): does the object creep out of the grasp because MuJoCo's soft friction lets it (then noslip keeps
it), or does the grasp not hold at all? Also times the steps.

Usage: python bench/diag/noslip_probe.py CHECKPOINT TEST_DIR [--iterations 0,10] [--skills move] [--seeds 2]
"""
import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from move_failures import trace  # noqa: E402

from hot_warp.config import EnvConfig, from_dict  # noqa: E402
from hot_warp.eval import make_eval_env  # noqa: E402
from hot_warp.hop.clips import ClipDataset  # noqa: E402
from hot_warp.train import select_skills  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint", help="a run's checkpoint: only its saved env config is used")
    ap.add_argument("data")
    ap.add_argument("--skills", default="move")
    ap.add_argument("--iterations", default="0,10")
    ap.add_argument("--condim", default="3", help="comma-separated SolverConfig.condim values, crossed with --iterations")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--num-envs", type=int, default=120)
    a = ap.parse_args()
    ds = select_skills(ClipDataset.load(a.data), a.skills.split(","))
    n = len(ds.clip_start)
    for it, cd in [(i, c) for c in (int(x) for x in a.condim.split(",")) for i in (int(x) for x in a.iterations.split(","))]:
        with open(os.path.join(os.path.dirname(os.path.abspath(a.checkpoint)), "config.json")) as f:
            cfg = from_dict(EnvConfig, json.load(f)["env"])
        cfg.device = a.device
        cfg.solver.noslip_iterations = it
        cfg.solver.condim = cd
        env = make_eval_env(cfg, ds, min(a.num_envs, n * a.seeds), 0.3)
        t0 = time.time()
        rolls = trace(env, list(range(n)), a.seeds, None)
        wall = time.time() - t0
        frames = sum(r[2] for r in rolls)
        ok = sum(int(r[5].sum()) for r in rolls)
        failed = [r for r in rolls if r[6] >= 0]
        print(f"condim {cd} noslip {it:3d}: Open-Loop SR {100 * ok / frames:.1f}%, failed rollouts {len(failed)}/{len(rolls)}, "
              f"E_op {100 * np.nanmean(np.concatenate([r[3] for r in rolls])):.2f} cm, "
              f"E_h {100 * np.nanmean(np.concatenate([r[4] for r in rolls])):.2f} cm, {wall:.0f} s", flush=True)


if __name__ == "__main__":
    main()
