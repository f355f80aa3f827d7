"""Feed the exact Open-Loop label (kernels/action.py: open_loop_actions) as the policy action vs Open-Loop, on the Move clips of
/tmp/synth90/train (python -m hot_warp.hop synth --hand mano --object bottle --skills grasp,move,place --clips 90
--grasps hop/data/grasps_mano_bottle --out /tmp/synth90 --workers 2). CPU."""
import numpy as np, torch, warp as wp
from hot_warp.env import TrackingEnv
from hot_warp.config import EnvConfig
from hot_warp.hop.clips import ClipDataset
from hot_warp.kernels.action import open_loop_actions
from hot_warp.train import select_skills
ds = select_skills(ClipDataset.load("/tmp/synth90/train"), ["move"])
n = len(ds.clip_start)
for mode in ("open_loop", "label"):
    cfg = EnvConfig(num_envs=n, device="cpu", perturb_scale=0.3); cfg.perturb.push_prob = 0.0
    env = TrackingEnv(cfg, ds); t = env.torch
    env.reset(clips=np.arange(n), frames=0)
    lab = wp.zeros((n, env.num_actions), dtype=float, device="cpu"); lt = wp.to_torch(lab)
    succ = []; eh = []; sat = []
    for s in range(59):
        if mode == "open_loop":
            env.step(open_loop=True)
        else:
            open_loop_actions(env, lab); sat.append(float((lt.abs() >= 0.999).float().mean()))
            env.step(lt.clone())
        succ.append(t["frame_success"].float().mean().item()); m = t["metrics"][:, 2]; eh.append(float(m[torch.isfinite(m)].mean()))
    print(mode, "frame success", round(np.mean(succ), 3), "e_h cm", round(100 * np.mean(eh), 2), "saturated", round(np.mean(sat), 3) if sat else None, flush=True)
