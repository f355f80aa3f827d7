"""Probe: do observations come back non-finite after a step (open loop and random actions), and where?"""
import torch
from hot_warp.env import TrackingEnv
from hot_warp.config import EnvConfig
from hot_warp.runs import load_split, select_skills
ds = select_skills(load_split("data/bottle", "train"), ["move"])
env = TrackingEnv(EnvConfig(num_envs=8192, device="cuda", scale_prob=0.2), ds)
names = [n for n, s in env.obs_layout for _ in range(s)]
env.reset(); t = env.torch
for mode in ("open_loop", "noisy"):
    bad_steps, worlds = 0, 0
    for s in range(120):
        if mode == "open_loop":
            env.step(open_loop=True)
        else:
            env.step(torch.clamp(torch.randn(8192, env.num_actions, device="cuda") * 0.5, -1, 1))
        bad = ~torch.isfinite(t["obs"])
        if bad.any():
            bad_steps += 1; worlds += int(bad.any(1).sum())
            cols = torch.nonzero(bad.any(0)).flatten().tolist()
            if bad_steps <= 2:
                print(mode, "step", s, "worlds", int(bad.any(1).sum()), "fields", sorted({names[c] for c in cols}), "nonfinite_now", int(t["nonfinite"].sum()), flush=True)
    print(mode, "steps with non-finite obs", bad_steps, "world-steps", worlds, env.counters(), flush=True)
