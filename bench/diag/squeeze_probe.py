"""Could a controller save the Move clips that Open-Loop drops by squeezing harder? Open-Loop plus a constant closing
offset on every finger-flexion PD target (through the residual action map of a ``--residual-to-reference``
checkpoint's env: action = offset / finger_residual on the flexion DoFs, 0 elsewhere), on the same rollouts as
``hot_warp.eval``. If a fixed squeeze saves most drops, the gap to the target is a learning problem; if no squeeze
does, the references are not trackable with their grasps.

With ``--noise`` the actions also get the training policy's Gaussian exploration noise (std in action units): how
often the exploring policy drops the bottle where Open-Loop does not.

Usage: python bench/diag/squeeze_probe.py CHECKPOINT TEST_DIR [--offsets 0,0.1,0.2,0.35] [--noise 0.055] [--seeds 2]
"""
import argparse
import json
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from move_failures import trace  # noqa: E402

from hot_warp.config import EnvConfig, from_dict  # noqa: E402
from hot_warp.eval import make_eval_env  # noqa: E402
from hot_warp.hop.clips import ClipDataset  # noqa: E402
from hot_warp.train import select_skills  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint", help="a run's checkpoint: only its saved env config is used (residual action map)")
    ap.add_argument("data")
    ap.add_argument("--skills", default="move")
    ap.add_argument("--offsets", default="0,0.1,0.2,0.35", help="closing offsets [rad] on every flexion target")
    ap.add_argument("--noise", type=float, default=0.0,
                    help="Gaussian action noise std added every step (the training policy's is 0.055; 0 = none)")
    ap.add_argument("--noise-on", default="all", choices=("all", "wrist", "wrist_pos", "wrist_rot", "fingers"), help="which actions get the noise")
    ap.add_argument("--wrist-pos-scale", type=float, default=None, help="override ActionConfig.wrist_pos_scale [m]")
    ap.add_argument("--wrist-rot-scale", type=float, default=None, help="override ActionConfig.wrist_rot_scale [rad]")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--num-envs", type=int, default=120)
    a = ap.parse_args()
    ds = select_skills(ClipDataset.load(a.data), a.skills.split(","))
    with open(os.path.join(os.path.dirname(os.path.abspath(a.checkpoint)), "config.json")) as f:
        cfg = from_dict(EnvConfig, json.load(f)["env"])
    cfg.device = a.device
    if a.wrist_pos_scale is not None:
        cfg.action.wrist_pos_scale = a.wrist_pos_scale
    if a.wrist_rot_scale is not None:
        cfg.action.wrist_rot_scale = a.wrist_rot_scale
    if not (cfg.action.wrist_feedforward and cfg.action.finger_residual > 0):
        raise SystemExit("the checkpoint's env must use the residual action map (--residual-to-reference)")
    n = len(ds.clip_start)
    env = make_eval_env(cfg, ds, min(a.num_envs, n * a.seeds), 0.3)
    flex = np.array([i for i, d in enumerate(env.spec.finger_dofs) if d.name.endswith("_flex")])
    print(f"{len(flex)} flexion DoFs of {env.num_fingers}; finger_residual {cfg.action.finger_residual} rad; wrist scales "
          f"{cfg.action.wrist_pos_scale} m, {cfg.action.wrist_rot_scale} rad")
    for off in [float(x) for x in a.offsets.split(",")]:
        act = torch.zeros(env.num_envs, env.num_actions, device=env.torch["obs"].device)
        act[:, 6 + flex] = off / cfg.action.finger_residual
        gen = torch.Generator(device=act.device).manual_seed(0)
        mask = torch.ones(env.num_actions, device=act.device)
        if a.noise_on == "wrist":
            mask[6:] = 0.0
        elif a.noise_on == "wrist_pos":
            mask[3:] = 0.0
        elif a.noise_on == "wrist_rot":
            mask[:3] = 0.0
            mask[6:] = 0.0
        elif a.noise_on == "fingers":
            mask[:6] = 0.0

        def policy(obs, act=act):
            return act + a.noise * mask * torch.randn(act.shape, generator=gen, device=act.device) if a.noise else act

        rolls = trace(env, list(range(n)), a.seeds, policy)
        frames = sum(r[2] for r in rolls)
        ok = sum(int(r[5].sum()) for r in rolls)
        failed = [r for r in rolls if r[6] >= 0]
        print(f"offset {off:.2f} rad, noise {a.noise:g} on {a.noise_on}: SR {100 * ok / frames:.1f}%, failed rollouts {len(failed)}/{len(rolls)}, "
              f"E_h {100 * np.nanmean(np.concatenate([r[4] for r in rolls])):.2f} cm")


if __name__ == "__main__":
    main()
