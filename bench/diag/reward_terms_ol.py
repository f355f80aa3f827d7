"""Which reward term decides the reward, and does the reward rank frames the way SR does? (CPU, Open-Loop)

    python bench/diag/reward_terms_ol.py DATA_SPLIT [--skills move] [--seeds 2] [--num-envs 120] [--reward-errors hand] [--reward-contact hand] [CHECKPOINT]

Rolls out every clip of ``DATA_SPLIT`` (e.g. ``data/bottle/test``) ``--seeds`` times from frame 0 with the eval's
settings (initial-state perturbation 0.3, no pushes), Open-Loop (or the CHECKPOINT's policy), and over the tracked
frames prints per reward term ``r_α = exp(-λ_α e_α)``:

* its mean ``-log r_α``: the term's share of ``-log r`` (the product's exponent), so the term that sets the reward;
* the same split by frame success (E_op < 5 cm and E_h < 5 cm): a term whose ``-log`` is about the same on failed
  and successful frames does not see what SR measures;
* the ROC AUC with which the term (and the whole reward) ranks successful frames above failed ones (0.5: blind).

The question it answers: does PPO, climbing this reward, climb SR?
"""

import argparse

import numpy as np

from hot_warp.config import EnvConfig
from hot_warp.eval import env_obs, make_eval_env, rollout_batches
from hot_warp.hop.clips import ClipDataset
from hot_warp.train import select_skills
from hot_warp.kernels.reward import TERM_NAMES


def auc(score: np.ndarray, label: np.ndarray) -> float:
    """P(score of a positive > score of a negative), ties counted half (Mann-Whitney U)."""
    from scipy.stats import rankdata  # noqa: PLC0415

    pos = int(label.sum())
    neg = len(label) - pos
    if pos == 0 or neg == 0:
        return float("nan")
    ranks = rankdata(score)  # average ranks over ties
    return float((ranks[label].sum() - pos * (pos + 1) / 2) / (pos * neg))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("data")
    p.add_argument("checkpoint", nargs="?", default=None)
    p.add_argument("--skills", default="move")
    p.add_argument("--hand", default="mano")
    p.add_argument("--object", default="bottle")
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--num-envs", type=int, default=120)
    p.add_argument("--perturb-scale", type=float, default=0.3)
    p.add_argument("--reward-errors", default="hand", choices=("squared", "hand"), help="RewardConfig.error_form")
    p.add_argument("--reward-contact", default="tips", choices=("tips", "hand"), help="RewardConfig.contact_form")
    a = p.parse_args()
    import torch  # noqa: PLC0415

    ds = select_skills(ClipDataset.load(a.data), a.skills.split(","))
    cfg = EnvConfig(hand=a.hand, obj=a.object, device="cpu")
    cfg.reward.error_form = a.reward_errors
    cfg.reward.contact_form = a.reward_contact
    n_clips = len(ds.clip_start)
    jobs = [(c, s) for s in range(a.seeds) for c in range(n_clips)]
    env = make_eval_env(cfg, ds, min(a.num_envs, len(jobs)), a.perturb_scale)
    policy = None
    if a.checkpoint:
        from hot_warp.eval import load_policy  # noqa: PLC0415

        policy, _ = load_policy(a.checkpoint, env)
    logs, succ, rew = [], [], []
    n = env.num_envs
    for batch, _, steps in rollout_batches(env, list(range(n_clips)), a.seeds):
        alive = np.zeros(n, dtype=bool)
        alive[: len(batch)] = True
        for t in range(int(steps[: len(batch)].max())):
            with torch.inference_mode():
                actions = policy(env_obs(env)) if policy is not None else None
            _, r, done, info = env.step(actions, open_loop=policy is None)
            terms = info["reward_terms"].cpu().numpy()
            ok = info["frame_success"].cpu().numpy().astype(bool)
            d = done.cpu().numpy().astype(bool)
            to = info["time_outs"].cpu().numpy().astype(bool)
            bad = info["nonfinite"].cpu().numpy().astype(bool)
            active = alive & (t < steps) & ~bad
            logs.append(-np.log(np.maximum(terms[active], 1e-30)))
            succ.append(ok[active])
            rew.append(r.cpu().numpy()[active])
            alive &= ~bad & ~(d & ~to) & (t + 1 < steps)
    L, S, R = np.concatenate(logs), np.concatenate(succ), np.concatenate(rew)
    total = L.sum(axis=1)
    print(f"{'Open-Loop' if policy is None else a.checkpoint}: {len(S)} tracked frames, {100 * S.mean():.1f}% successful; "
          f"mean reward {R.mean():.4f} (successful {R[S].mean():.4f}, failed {R[~S].mean() if (~S).any() else float('nan'):.4f})")
    print(f"mean -log r = {total.mean():.3f}; AUC(reward, success) = {auc(R, S):.3f}")
    print("| term | mean -log r_a | share of -log r | on successful | on failed | AUC(r_a, success) |")
    print("|---|---|---|---|---|---|")
    for i, name in enumerate(TERM_NAMES):
        li = L[:, i]
        fail = li[~S].mean() if (~S).any() else float("nan")
        print(f"| {name} | {li.mean():.3f} | {100 * li.mean() / max(total.mean(), 1e-12):.1f}% | {li[S].mean():.3f} | {fail:.3f} | "
              f"{auc(-li, S):.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
