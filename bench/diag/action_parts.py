"""Which part of a residual teacher's action costs (or earns) its paper SR: its wrist actions, its finger actions, both.

Rolls out a checkpoint of a residual policy (the zero action is the squeezed Open-Loop: the ``gpu`` and ``cpu``
presets) on one skill's test clips in the paper protocol's env (no perturbation, every episode to its end) four ways,
on the same episodes (markdown to stdout):

* ``full``: the policy's mean action;
* ``wrist only``: its wrist actions, the finger actions zeroed (the fingers driven by the clip's squeezed targets);
* ``fingers only``: its finger residuals, the wrist actions zeroed (the wrist target the reference's, as Open-Loop's);
* ``neither``: both zeroed, the squeezed Open-Loop.

Per way: the paper SR (the skill's rule, ``hot_warp.protocol``) and the episodes' mean E_op [cm] (the paper's
keypoint form), E_or [deg], E_h [cm]. A teacher below its start whose ``fingers only`` row recovers the start's SR
loses through its wrist actions (an accumulated wrist target drifts), and the other way round.

Usage:
    python bench/diag/action_parts.py --checkpoint CK --data DIR --skill catch [--clips 28] [--seeds 1]

28 Catch clips × 1 seed × 4 ways take about two minutes on 2 CPU cores.
"""

from __future__ import annotations

import json

import numpy as np
import torch

from hot_warp.cli import markdown_stdout, rollout_parser, run_cli
from hot_warp.constants import WRIST_ACTIONS as WRIST
from hot_warp.evaluation import paper_rollout, diag_paper_env

WAYS = {"full": (True, True), "wrist only": (True, False), "fingers only": (False, True), "neither": (False, False)}
"""Each way's (keep the wrist actions, keep the finger actions)."""


def masked(policy, wrist: bool, fingers: bool):
    """``policy`` with its wrist and/or finger actions zeroed (the zero action: the squeezed Open-Loop's)."""

    def act(obs):
        with torch.inference_mode():
            a = policy(obs).clone()
        if not wrist:
            a[:, :WRIST] = 0.0
        if not fingers:
            a[:, WRIST:] = 0.0
        return a

    return act


def measure(args) -> dict:
    """Per way: ``{"sr", "e_op", "e_or", "e_h", "episodes"}`` over the same episodes."""
    ds, env, policy = diag_paper_env(args.checkpoint, args.data, args.skill, args.clips, args.seeds, args.num_envs, args.device,
                                     residual=True)
    clip_ids = list(range(len(ds.clip_start)))
    out = {}
    for name, (wrist, fingers) in WAYS.items():
        rolls = [r for rs in paper_rollout(env, clip_ids, args.seeds, masked(policy, wrist, fingers), desc=name).values() for r in rs]
        out[name] = {"sr": float(np.mean([r["success"] for r in rolls])), "episodes": len(rolls),
                     **{k: float(np.mean([r[k] for r in rolls])) for k in ("e_op", "e_or", "e_h")}}
    return out


def main(argv=None) -> int:
    p = rollout_parser(__doc__, "residual teacher", 28, 28)
    p.add_argument("--skill", required=True, help="the skill whose test clips are rolled out")
    a = p.parse_args(argv)
    with markdown_stdout():
        res = measure(a)
    print(f"# {a.checkpoint}: its action parts, paper protocol, {a.skill}\n")
    print("| way | paper SR | E_op [cm] | E_or [deg] | E_h [cm] | episodes |\n|---|---|---|---|---|---|")
    for name, r in res.items():
        print(f"| {name} | {100 * r['sr']:.1f}% | {r['e_op']:.2f} | {r['e_or']:.2f} | {r['e_h']:.2f} | {r['episodes']} |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"checkpoint": a.checkpoint, "data": a.data, "skill": a.skill, "ways": res}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
