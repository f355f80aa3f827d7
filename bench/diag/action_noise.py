"""How much action noise a checkpoint's paper SR survives: a start fitted to the nominal episode sits on a knife's edge.

Rolls out each checkpoint (``--checkpoint``, and ``--baseline``: by default the run's ``start.pt``, the policy before any
update) on one skill's test clips in the paper protocol's env (no perturbation, every episode to its end) with
Gaussian noise of std σ added to its mean action at every step, for each σ of ``--sigmas`` and ``--draws`` noise
draws each (σ = 0: the mean action, one draw), on every action component or on the wrist's or the fingers' only
(``--parts``), drawn afresh every step or once per episode (``--kind constant``: a systematic offset). Markdown to stdout: per checkpoint and σ the paper SR (mean over the
draws, and the lowest and highest draw) and the mean E_op [cm] / E_or [deg] / E_h [cm].

Refined clips (``python -m hot_warp.refine``) are fitted to the squeezed Open-Loop's nominal episode, the residual
start's zero action. A start whose SR falls at a σ well below the training's exploration (``Policy/mean_std``, 0.055
in the presets) has its nominal success on a knife's edge: a training run that makes the policy more robust in the
perturbed training distribution can still end below it on the nominal episodes, and the trained policy's row at
σ > 0 shows whether it traded nominal success for robustness.

Usage:
    python bench/diag/action_noise.py --checkpoint RUN/model_N.pt --data DIR --skill catch [--baseline RUN/start.pt]
        [--sigmas 0,0.01,0.02,0.055] [--draws 2] [--clips 28]

28 Catch clips × 2 checkpoints × 7 rollouts (σ = 0 once, three σ twice) take about 8 minutes on 2 CPU cores.
"""

from __future__ import annotations

import json
import os

import numpy as np
import torch

from hot_warp.cli import UserError, markdown_stdout, rollout_parser, run_cli
from hot_warp.constants import WRIST_ACTIONS
from hot_warp.evaluation import diag_paper_env, load_policy, paper_rollout


PARTS = {"all": slice(None), "wrist": slice(0, WRIST_ACTIONS), "fingers": slice(WRIST_ACTIONS, None)}
"""The action components ``--parts`` puts the noise on."""


def noisy(policy, sigma: float, seed: int, kind: str = "white", parts: str = "all"):
    """``policy``'s mean action plus N(0, σ²) on the components of ``parts``, drawn from its own generator seeded
    ``seed``: a fresh draw every step (``white``) or one draw per world held for the whole episode (``constant``: a
    systematic offset, which an accumulated wrist target integrates)."""
    gen = offset = None

    def act(obs):
        nonlocal gen, offset
        with torch.inference_mode():
            a = policy(obs).clone()
            if sigma > 0.0:
                if gen is None:
                    gen = torch.Generator(device=a.device).manual_seed(seed)
                if kind == "white" or offset is None:
                    offset = sigma * torch.randn(a.shape, generator=gen, device=a.device)
                a[:, PARTS[parts]] += offset[:, PARTS[parts]]
        return a

    return act


def measure(args) -> dict:
    """Per checkpoint name, per σ: ``{"sr": [per draw], "e_op", "e_or", "e_h", "episodes"}``."""
    ds, env, policy = diag_paper_env(args.checkpoint, args.data, args.skill, args.clips, args.seeds, args.num_envs, args.device)
    clip_ids = list(range(len(ds.clip_start)))
    policies = {"checkpoint": policy, "baseline": load_policy(args.baseline, env)[0]}
    out: dict = {}
    for name, pol in policies.items():
        for sigma in args.sigmas:
            draws = 1 if sigma == 0.0 else args.draws
            rolls, srs = [], []
            for d in range(draws):
                rs = [r for v in paper_rollout(env, clip_ids, args.seeds, noisy(pol, sigma, 1000 * d + 7, args.kind, args.parts),
                                               desc=f"{name} σ={sigma} #{d}").values() for r in v]
                srs.append(float(np.mean([r["success"] for r in rs])))
                rolls += rs
            out.setdefault(name, {})[sigma] = {"sr": srs, "episodes": len(rolls) // draws,
                                               **{k: float(np.mean([r[k] for r in rolls])) for k in ("e_op", "e_or", "e_h")}}
    return out


def main(argv=None) -> int:
    p = rollout_parser(__doc__, "residual teacher", 28, 28)
    p.add_argument("--skill", required=True, help="the skill whose test clips are rolled out")
    p.add_argument("--baseline", default="", help="the checkpoint to compare with (default: start.pt beside --checkpoint)")
    p.add_argument("--sigmas", default="0,0.01,0.02,0.055", help="comma-separated std of the action noise")
    p.add_argument("--draws", type=int, default=2, help="noise draws per σ > 0")
    p.add_argument("--kind", default="white", choices=("white", "constant"),
                   help="a fresh draw every step, or one offset per episode")
    p.add_argument("--parts", default="all", choices=sorted(PARTS), help="the action components the noise is on")
    a = p.parse_args(argv)
    try:
        a.sigmas = [float(s) for s in a.sigmas.split(",")]
    except ValueError:
        raise UserError(f"--sigmas {a.sigmas}: not comma-separated numbers") from None
    if any(not s >= 0.0 for s in a.sigmas) or a.draws < 1:
        raise UserError("--sigmas must be >= 0 and --draws >= 1")
    a.baseline = a.baseline or os.path.join(os.path.dirname(a.checkpoint), "start.pt")
    if not os.path.isfile(a.baseline):
        raise UserError(f"{a.baseline}: no such checkpoint (pass --baseline)")
    with markdown_stdout():
        res = measure(a)
    print(f"# {a.checkpoint} against {a.baseline}: paper SR under {a.kind} action noise on {a.parts}, {a.skill}\n")
    print("| policy | σ | paper SR (mean; min–max of the draws) | E_op [cm] | E_or [deg] | E_h [cm] | episodes × draws |")
    print("|---|---|---|---|---|---|---|")
    for name, by_sigma in res.items():
        for sigma, r in by_sigma.items():
            sr = r["sr"]
            spread = f" ({100 * min(sr):.1f}–{100 * max(sr):.1f})" if len(sr) > 1 else ""
            print(f"| {name} | {sigma:g} | {100 * np.mean(sr):.1f}%{spread} | {r['e_op']:.2f} | {r['e_or']:.2f} | {r['e_h']:.2f} | "
                  f"{r['episodes']} × {len(sr)} |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"checkpoint": a.checkpoint, "baseline": a.baseline, "data": a.data, "skill": a.skill, "kind": a.kind, "parts": a.parts,
                       "results": {n: {str(s): r for s, r in v.items()} for n, v in res.items()}}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
