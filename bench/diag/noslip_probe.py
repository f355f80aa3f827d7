"""Open-Loop on test clips with MuJoCo's noslip post-solver at several iteration counts (``SolverConfig.
noslip_iterations``) and contact dimensionalities (``SolverConfig.condim``), same rollouts as ``hot_warp.eval`` (a checkpoint's saved env config, its seeds and
perturbations): does the object creep out of the grasp because MuJoCo's soft friction lets it (then noslip keeps
it), or does the grasp not hold at all? ``--substeps`` crosses both with the physics substeps per 60 fps step
(``EnvConfig.substeps``, the paper's 2 = 120 Hz): if the drops fall with the step size, they are a property of the
simulation's time step (docs/experiments/move-drops.md). Also times the steps.

``--wrist-armature`` crosses everything with ``SolverConfig.wrist_armature``.

Usage: python bench/diag/noslip_probe.py CHECKPOINT TEST_DIR [--iterations 0,10] [--condim 3] [--substeps 2]
       [--wrist-armature none,0.01] [--skills move] [--seeds 2]
"""
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from move_failures import eval_env, probe_args, saved_env_config, summary, trace  # noqa: E402

from hot_warp.hop.clips import ClipDataset  # noqa: E402
from hot_warp.runs import select_skills  # noqa: E402


def main():
    ap = probe_args(__doc__)
    ap.add_argument("--iterations", default="0,10")
    ap.add_argument("--condim", default="3", help="comma-separated SolverConfig.condim values, crossed with --iterations")
    ap.add_argument("--substeps", default="2", help="comma-separated EnvConfig.substeps values, crossed with both")
    ap.add_argument("--wrist-armature", default="0.01",
                    help="comma-separated SolverConfig.wrist_armature values [kg·m²] ('none': the asset's, 0), crossed with all")
    a = ap.parse_args()
    ds = select_skills(ClipDataset.load(a.data), a.skills.split(","))
    n = len(ds.clip_start)
    arms = [None if x == "none" else float(x) for x in a.wrist_armature.split(",")]
    for arm in arms:
        for sub in (int(x) for x in a.substeps.split(",")):
            for cd in (int(x) for x in a.condim.split(",")):
                for it in (int(x) for x in a.iterations.split(",")):
                    cfg = saved_env_config(a.checkpoint, a.device)
                    cfg.substeps = sub
                    cfg.solver.noslip_iterations = it
                    cfg.solver.condim = cd
                    cfg.solver.wrist_armature = arm
                    env = eval_env(cfg, ds, a)
                    t0 = time.time()
                    rolls = trace(env, list(range(n)), a.seeds, None)
                    print(f"wrist armature {cfg.solver.wrist_armature} substeps {sub} condim {cd} noslip {it:3d}: Open-Loop "
                          f"{summary(rolls)}, {time.time() - t0:.0f} s", flush=True)

if __name__ == "__main__":
    main()
