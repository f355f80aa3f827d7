"""Where a residual teacher's actions push, over a clip: the finger residual along the clip's squeeze and the wrist's.

Rolls out a checkpoint of a residual policy (``--residual-to-reference``, the ``gpu`` and ``cpu`` presets: finger PD
target = the clip's ``finger_target`` + ``finger_residual`` × action, the wrist target moved by the wrist actions) on
one skill's test clips in the paper protocol's env (no perturbation, every episode to its end), and bins every step by
its share of the clip (``--bins``). Per bin, over the episodes' steps (markdown to stdout):

* ``added squeeze`` [rad]: the finger residual projected on the clip's squeeze, ``finger_target - finger_q`` of the
  frame the PD drives towards, averaged over the DoFs the clip squeezes (|squeeze| > 1e-3 rad): > 0 closes the hand
  further on the object, < 0 opens it towards the settled pose;
* ``|finger residual|`` [rad]: the mean absolute residual over every finger DoF;
* ``wrist action`` [mm, deg]: the mean length of the wrist actions' translation and rotation (``wrist_pos_scale``,
  ``wrist_rot_scale`` × the clamped action): the step of the accumulated wrist target, or, with
  ``--wrist-around-reference``, the target's offset from the reference;
* the share of the episodes' objects within 5 cm of the reference at the bin's steps (``E_op < 5 cm``).

The zero action is the squeezed Open-Loop, so every column is 0 for the run's start.

Usage:
    python bench/diag/residuals.py --checkpoint CK --data DIR --skill catch [--clips 28] [--seeds 1] [--bins 10]

28 Catch clips × 1 seed take about a minute on 2 CPU cores.
"""

from __future__ import annotations

import json

import numpy as np
import torch

from hot_warp.cli import markdown_stdout, rollout_parser, run_cli
from hot_warp.evaluation import env_obs, diag_paper_env, rollout_batches

SQUEEZED = 1e-3
"""A DoF the clip squeezes at a frame: |finger_target - finger_q| above this [rad]."""


def measure(args) -> dict:
    """Per bin: summed added squeeze, |finger residual|, wrist step lengths, objects within 5 cm, and step counts."""
    ds, env, policy = diag_paper_env(args.checkpoint, args.data, args.skill, args.clips, args.seeds, args.num_envs, args.device,
                                     residual=True)
    clip_ids = list(range(len(ds.clip_start)))
    m = env.cfg.action
    sums = {k: np.zeros(args.bins) for k in ("squeeze", "squeeze_steps", "finger", "wrist_mm", "wrist_deg", "near", "steps")}
    sign = np.sign(ds.finger_target - ds.finger_q) * (np.abs(ds.finger_target - ds.finger_q) > SQUEEZED)  # [frames, D]
    for batch, clips, steps in rollout_batches(env, clip_ids, args.seeds):
        jobs = np.arange(len(clips)) < len(batch)  # the worlds after the batch's jobs idle (they repeat its last)
        start, last = ds.clip_start[clips], ds.clip_start[clips] + ds.clip_len[clips] - 1
        for t in range(int(steps.max())):
            with torch.inference_mode():
                actions = policy(env_obs(env)).clamp(-1.0, 1.0)
            a = actions.cpu().numpy()
            _, _, _, info = env.step(actions, open_loop=False)
            e_op = info["metrics"].cpu().numpy()[:, 0]
            on = jobs & (t < steps)
            sq = sign[np.minimum(start + t + 1, last)]  # the squeeze of the frame each world's PD drives towards
            res = m.finger_residual * a[:, 6:]
            squeezed = on & (np.abs(sq).sum(axis=1) > 0)
            b = np.minimum(args.bins * t // np.maximum(steps, 1), args.bins - 1)
            np.add.at(sums["squeeze"], b[squeezed], (res * sq).sum(axis=1)[squeezed] / np.abs(sq).sum(axis=1)[squeezed])
            np.add.at(sums["squeeze_steps"], b[squeezed], 1)
            np.add.at(sums["finger"], b[on], np.abs(res).mean(axis=1)[on])
            np.add.at(sums["wrist_mm"], b[on], 1000.0 * m.wrist_pos_scale * np.linalg.norm(a[on, :3], axis=1))
            np.add.at(sums["wrist_deg"], b[on], np.degrees(m.wrist_rot_scale * np.linalg.norm(a[on, 3:6], axis=1)))
            np.add.at(sums["near"], b[on], (e_op < 0.05)[on])
            np.add.at(sums["steps"], b[on], 1)
    return sums


def report(args, sums: dict) -> None:
    """Print the table (module docstring) and write ``--json`` (the per-bin sums)."""
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"checkpoint": args.checkpoint, "data": args.data, "skill": args.skill, "clips": args.clips,
                       "seeds": args.seeds, "bins": {k: v.tolist() for k, v in sums.items()}}, f, indent=1)
    steps = np.maximum(sums["steps"], 1)
    print(f"## {args.skill}: residual actions of `{args.checkpoint}` over the clip ({args.data}, {args.clips} clips × "
          f"{args.seeds} seed(s), paper protocol)\n")
    print("| share of the clip | steps | added squeeze [rad] | abs finger residual [rad] | wrist action [mm] | wrist action [deg] | E_op < 5 cm |")
    print("|---|---|---|---|---|---|---|")
    for b in range(args.bins):
        sq = sums["squeeze"][b] / max(sums["squeeze_steps"][b], 1)
        print(f"| {b / args.bins:.1f}–{(b + 1) / args.bins:.1f} | {int(sums['steps'][b])} | {sq:+.4f} | "
              f"{sums['finger'][b] / steps[b]:.4f} | {sums['wrist_mm'][b] / steps[b]:.2f} | {sums['wrist_deg'][b] / steps[b]:.3f} | "
              f"{100 * sums['near'][b] / steps[b]:.0f}% |")


def main(argv=None) -> int:
    p = rollout_parser(__doc__, "the skill's", clips=28, num_envs=28)
    p.add_argument("--skill", default="catch", help="the clips' skill")
    p.add_argument("--bins", type=int, default=10, help="bins over the clip's length")
    args = p.parse_args(argv)
    with markdown_stdout():
        sums = measure(args)
    report(args, sums)
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
