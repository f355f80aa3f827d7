"""Open-Loop on the Move clips of /tmp/synth90/train (see oracle_label_check.py) without perturbations or failure
resets: the object error per frame, and the final error per (grasp, move mode). CPU."""
import numpy as np
from hot_warp.env import TrackingEnv
from hot_warp.config import EnvConfig
from hot_warp.hop.clips import ClipDataset
from hot_warp.train import select_skills
ds = select_skills(ClipDataset.load("/tmp/synth90/train"), ["move"])
n = len(ds.clip_start)

cfg = EnvConfig(num_envs=n, device="cpu", perturb_scale=0.0, episode_length=10000); cfg.perturb.push_prob = 0.0
cfg.termination.fail_obj_pos = 1e3; cfg.termination.fail_hand = 1e3
env = TrackingEnv(cfg, ds); t = env.torch
env.reset(clips=np.arange(n), frames=0)
T = int(ds.clip_len.min()) - 1
eop = np.zeros((T, n)); eh = np.zeros((T, n)); z = np.zeros((T, n))
for s in range(T):
    env.step(open_loop=True)
    m = t["metrics"]
    eop[s] = m[:, 0].numpy(); eh[s] = m[:, 2].numpy()
print("T", T)
for s in list(range(0, 10)) + list(range(10, T, 10)):
    print(s, "e_op cm mean %.2f median %.2f  >5cm share %.2f  e_h %.2f" % (100*eop[s].mean(), 100*np.median(eop[s]), (eop[s] > 0.05).mean(), 100*eh[s].mean()))
import json, collections
m = json.load(open("/tmp/synth90/train/manifest.json"))["clips"]
mv = [c for c in m if c["composition"] == "move"]
assert len(mv) == n, (len(mv), n)
final = eop[-1]
by = collections.defaultdict(list)
for c, e in zip(mv, final):
    by[(c["grasps"][0], c.get("move_mode"))].append(round(100 * float(e), 1))
for k in sorted(by):
    print("grasp", k, "final e_op cm", by[k])
