"""Like oracle_label_check.py, but the executed label squeezes: SQUEEZE [rad] (argv[1]) is added to every flexion DoF
(hand_spec.flexion_mask) while the reference frame has any fingertip contact. Open-Loop vs label vs squeezed label on
the Move clips of /tmp/synth90/train, CPU, pushes off."""
import sys

import numpy as np
import torch
import warp as wp

from hot_warp.assets.hand_spec import flexion_mask
from hot_warp.config import EnvConfig
from hot_warp.env import TrackingEnv
from hot_warp.hop.clips import ClipDataset
from hot_warp.kernels.action import open_loop_actions
from hot_warp.train import select_skills

squeeze = float(sys.argv[1])
ds = select_skills(ClipDataset.load("/tmp/synth90/train"), ["move"])
n = len(ds.clip_start)
for mode in ("open_loop", "squeezed"):
    cfg = EnvConfig(num_envs=n, device="cpu", perturb_scale=0.3)
    cfg.perturb.push_prob = 0.0
    env = TrackingEnv(cfg, ds)
    t = env.torch
    env.reset(clips=np.arange(n), frames=0)
    lab = wp.zeros((n, env.num_actions), dtype=float, device="cpu")
    lt = wp.to_torch(lab)
    lo, hi = env.finger_lower.numpy(), env.finger_upper.numpy()
    da = torch.tensor(flexion_mask(env.spec) * 2.0 * squeeze / (hi - lo), dtype=torch.float32)
    contact = torch.tensor(np.asarray(env.ref.contact.numpy()).any(axis=1))
    frame = wp.to_torch(env.env_frame)
    last = wp.to_torch(env.env_last)
    succ, eop = [], []
    for s in range(59):
        if mode == "open_loop":
            env.step(open_loop=True)
        else:
            open_loop_actions(env, lab)
            nxt = torch.minimum(frame + 1, last).long()
            a = lt.clone()
            a[:, 6:] += contact[nxt].float()[:, None] * da
            env.step(a.clamp(-1, 1))
        succ.append(t["frame_success"].float().mean().item())
        m = t["metrics"][:, 0]
        eop.append(float(m[torch.isfinite(m)].mean()))
    print(mode, "squeeze", squeeze, "frame success", round(np.mean(succ), 3), "e_op cm", round(100 * np.mean(eop), 2), flush=True)
