"""Where do training worlds blow up (non-finite or over-speed resets)? Open-loop Move on CPU.

Usage:
    OMP_NUM_THREADS=1 python bench/diag/blowup_probe.py DATA_DIR [WORLDS] [STEPS] [SCALE_PROB] [NOISE]

Environment: ``HAND`` and ``SKILL`` (default mano, move: the dataset's hand and the skill to replay); ``PERTURB`` (reset perturbation scale, default 1.0 = curriculum stage 2); ``ARM`` overrides the
finger joints' armature [kg m^2]; ``SPEED_PROBE=1`` switches the env's over-speed reset off and lists instead
every world step in which a body moves faster than 50 m/s (which body, its angular speed, steps since reset).
``NOISE`` adds N(0, NOISE) to the open-loop action (the policy's std is 0.055). Prints blow-ups by code
(1 non-finite, 2 over-speed), the worlds and clips involved, and steps since reset.

Session 5 (128 worlds, 100 steps, scale_prob 0.2, stage-2 friction/mass draw, /tmp/bottle_v Move clips):
20 over-speed resets at finger armature 5e-3, 0 at 1e-2 and 2e-2; with SPEED_PROBE=1 the fast bodies are the
distal phalanges (mostly the thumb's), whose first (abduction) DoF grows exponentially past its +-5 deg limit.
"""
import os
import sys
from collections import Counter

import numpy as np
import torch
import warp as wp

from hot_warp.config import EnvConfig
from hot_warp.env import TrackingEnv
from hot_warp.kernels.action import open_loop_actions
from hot_warp.train import load_split, select_skills

data = sys.argv[1]
n = int(sys.argv[2]) if len(sys.argv) > 2 else 128
steps = int(sys.argv[3]) if len(sys.argv) > 3 else 200
scale_prob = float(sys.argv[4]) if len(sys.argv) > 4 else 0.2
noise = float(sys.argv[5]) if len(sys.argv) > 5 else 0.0
probe = os.environ.get("SPEED_PROBE") == "1"

ds = select_skills(load_split(data, "train"), [os.environ.get("SKILL", "move")])
cfg = EnvConfig(hand=os.environ.get("HAND", "mano"), num_envs=n, device="cpu", scale_prob=scale_prob, perturb_scale=float(os.environ.get("PERTURB", "1.0")))
if probe:
    cfg.termination.max_body_speed = 1e9
env = TrackingEnv(cfg, ds)
dofs_per_world = env.model.joint_dof_count // n
num_hand_dofs = env.num_actions  # 6 wrist + finger DoFs
if os.environ.get("ARM"):
    import newton

    arm = env.model.joint_armature.numpy().reshape(n, dofs_per_world)
    print("finger armature was", np.unique(arm[:, 6:num_hand_dofs]))
    arm[:, 6:num_hand_dofs] = float(os.environ["ARM"])
    env.model.joint_armature.assign(arm.reshape(-1))
    env.solver.notify_model_changed(newton.ModelFlags.JOINT_DOF_INERTIAL_PROPERTIES | newton.ModelFlags.JOINT_DOF_PROPERTIES)
env.randomize_object(np.random.default_rng(0), (0.7, 1.3), (0.7, 1.3))  # the curriculum's stage-2 ranges
t = env.torch
env.reset()
codes, by_world, by_age, by_clip = Counter(), Counter(), Counter(), Counter()
fast = []
ol = wp.zeros_like(env.actions)
for s in range(steps):
    clip_before = t["env_clip"].clone()
    age_before = t["env_step"].clone()
    if noise > 0:
        open_loop_actions(env, ol)
        env.step(torch.clamp(wp.to_torch(ol) + noise * torch.randn(n, env.num_actions), -1, 1))
    else:
        env.step(open_loop=True)
    nf = t["nonfinite"].clone()
    for w in torch.nonzero(nf).flatten().tolist():
        codes[int(nf[w])] += 1
        by_world[w] += 1
        by_age[int(age_before[w])] += 1
        by_clip[int(clip_before[w])] += 1
    if probe:
        qd = wp.to_torch(env.state_0.body_qd).view(n, env.bodies_per_world, 6)
        top, body = qd[..., :3].norm(dim=-1).max(dim=1)
        for w in torch.nonzero(top > 50).flatten().tolist():
            fast.append((s, w, int(body[w]), round(float(top[w]), 1), int(age_before[w]), int(clip_before[w]),
                         round(float(qd[w, body[w], 3:].norm()), 1)))
    if s % 50 == 49:
        print(f"step {s + 1}: blow-ups so far {sum(codes.values())} {dict(codes)}", flush=True)

total = sum(codes.values())
print(f"worlds {n}, steps {steps}, scale_prob {scale_prob}, noise {noise}: {total} blow-ups = "
      f"{total / (n * steps) * 8192:.1f} per step at 8192 worlds; codes {dict(codes)}")
scales = env.obj_scale.numpy()
print("worlds with blow-ups:", len(by_world), "top:", by_world.most_common(10))
for w, k in by_world.most_common(10):
    print(f"  world {w}: {k} blow-ups, object scale {scales[w]:.2f}")
bad = np.array(list(by_world.keys()), dtype=int)
print("scaled worlds among blow-up worlds:", int((scales[bad] != 1.0).sum()) if len(bad) else 0, "/", len(bad),
      "; scaled worlds overall", int((scales != 1.0).sum()), "/", n)
print("steps since reset at blow-up:", sorted(by_age.items())[:20])
print("clips:", by_clip.most_common(10))
print(env.counters())
if probe:
    print("over-speed events (step, world, body, |v| m/s, steps since reset, clip, |w| rad/s):")
    for f in fast[:40]:
        print("  ", f)
    print("bodies:", Counter(f[2] for f in fast), "object body index", env.obj_body)
