"""Open-Loop on the test clips with more physics substeps per 60 fps policy step (``EnvConfig.substeps``, the
paper's 2 = 120 Hz): same env, seeds and perturbations as ``hot_warp.eval``, one line per substep count. If the drops
fall with the step size, they are a property of the simulation's time step, not of the grasps or the clips.

Usage: python bench/diag/substeps_ol.py CHECKPOINT TEST_DIR [--substeps 2,4,8] [--skills move] [--seeds 2]
"""
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from move_failures import eval_env, probe_args, saved_env_config, summary, trace  # noqa: E402

from hot_warp.hop.clips import ClipDataset  # noqa: E402
from hot_warp.train import select_skills  # noqa: E402


def main():
    ap = probe_args(__doc__)
    ap.add_argument("--substeps", default="2,4")
    a = ap.parse_args()
    ds = select_skills(ClipDataset.load(a.data), a.skills.split(","))
    n = len(ds.clip_start)
    for s in [int(x) for x in a.substeps.split(",")]:
        cfg = saved_env_config(a.checkpoint, a.device)
        cfg.substeps = s
        env = eval_env(cfg, ds, a)
        t0 = time.time()
        rolls = trace(env, list(range(n)), a.seeds, None)
        print(f"substeps {s}: Open-Loop {summary(rolls)} ({time.time() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
