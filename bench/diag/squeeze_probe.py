"""Could a controller save the Move clips that Open-Loop drops by squeezing harder? Open-Loop plus a constant closing
offset on every finger-flexion PD target (through the residual action map of a ``--residual-to-reference``
checkpoint's env: action = offset / finger_residual on the flexion DoFs, 0 elsewhere), on the same rollouts as
``hot_warp.evaluation``. If a fixed squeeze saves most drops, the gap to the target is a learning problem; if no squeeze
does, the references are not trackable with their grasps.

With ``--noise`` the actions also get the training policy's Gaussian exploration noise (std in action units): how
often the exploring policy drops the bottle where Open-Loop does not.

Usage: python bench/diag/squeeze_probe.py CHECKPOINT TEST_DIR [--offsets 0,0.1,0.2,0.35] [--noise 0.055] [--seeds 2]
"""
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from move_failures import eval_env, probe_args, saved_env_config, summary, trace  # noqa: E402

from hot_warp.hop.clips import ClipDataset  # noqa: E402
from hot_warp.runs import select_skills  # noqa: E402


NOISE_ON = {"all": (0, None), "wrist": (0, 6), "wrist_pos": (0, 3), "wrist_rot": (3, 6), "fingers": (6, None)}
"""Action ranges [lo, hi) that get the noise (None: to the end): wrist translation 0..2, rotation 3..5, fingers 6..."""


def main():
    ap = probe_args(__doc__)
    ap.add_argument("--offsets", default="0,0.1,0.2,0.35", help="closing offsets [rad] on every flexion target")
    ap.add_argument("--noise", type=float, default=0.0,
                    help="Gaussian action noise std added every step (the training policy's is 0.055; 0 = none)")
    ap.add_argument("--noise-on", default="all", choices=sorted(NOISE_ON), help="which actions get the noise")
    ap.add_argument("--wrist-pos-scale", type=float, default=None, help="override ActionConfig.wrist_pos_scale [m]")
    ap.add_argument("--wrist-rot-scale", type=float, default=None, help="override ActionConfig.wrist_rot_scale [rad]")
    ap.add_argument("--wrist-around-reference", action="store_true", help="ActionConfig.wrist_around_reference on")
    a = ap.parse_args()
    ds = select_skills(ClipDataset.load(a.data), a.skills.split(","))
    cfg = saved_env_config(a.checkpoint, a.device)
    if a.wrist_pos_scale is not None:
        cfg.action.wrist_pos_scale = a.wrist_pos_scale
    if a.wrist_rot_scale is not None:
        cfg.action.wrist_rot_scale = a.wrist_rot_scale
    cfg.action.wrist_around_reference = a.wrist_around_reference or cfg.action.wrist_around_reference
    if not (cfg.action.wrist_feedforward and cfg.action.finger_residual > 0):
        raise SystemExit("the checkpoint's env must use the residual action map (--residual-to-reference)")
    n = len(ds.clip_start)
    env = eval_env(cfg, ds, a)
    flex = np.array([i for i, d in enumerate(env.spec.finger_dofs) if d.name.endswith("_flex")])
    print(f"{len(flex)} flexion DoFs of {env.num_fingers}; finger_residual {cfg.action.finger_residual} rad; wrist scales "
          f"{cfg.action.wrist_pos_scale} m, {cfg.action.wrist_rot_scale} rad; around the reference: {cfg.action.wrist_around_reference}")
    for off in [float(x) for x in a.offsets.split(",")]:
        act = torch.zeros(env.num_envs, env.num_actions, device=env.torch["obs"].device)
        act[:, 6 + flex] = off / cfg.action.finger_residual
        gen = torch.Generator(device=act.device).manual_seed(0)
        lo, hi = NOISE_ON[a.noise_on]
        mask = torch.zeros(env.num_actions, device=act.device)
        mask[lo:hi or env.num_actions] = 1.0

        def policy(obs, act=act):
            return act + a.noise * mask * torch.randn(act.shape, generator=gen, device=act.device) if a.noise else act

        rolls = trace(env, list(range(n)), a.seeds, policy)
        print(f"offset {off:.2f} rad, noise {a.noise:g} on {a.noise_on}: {summary(rolls)}", flush=True)


if __name__ == "__main__":
    main()
