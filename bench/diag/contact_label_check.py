"""Reference contact labels vs simulated fingertip contacts, per fingertip, on the Move clips of a dataset (CPU).

    python bench/diag/contact_label_check.py DATA_SPLIT [CHECKPOINT]

Rolls out every Move clip of ``DATA_SPLIT`` (e.g. ``data/bottle/test``) once from frame 0, Open-Loop (and, with
CHECKPOINT, the policy too), without perturbations, pushes or failure resets, and prints per fingertip the share
of frames labelled in contact, P(simulated contact | label 1), P(simulated contact | label 0) and the agreement
(the quantity behind ``r_contact`` and the eval's "contact acc."), over all frames and over the frames where the
object is still within 5 cm of its reference. The question it answers: does ``r_contact`` reward pressing a tip
that the reference labels in contact but that does not press in a grip that holds (label 1, sim 0), or lifting a
tip off the object that the labels call free (label 0, sim 1)?
"""

import sys

import numpy as np

from hot_warp.config import EnvConfig
from hot_warp.env import TrackingEnv
from hot_warp.hop.clips import ClipDataset
from hot_warp.train import select_skills


def run(env, ds, policy=None):
    import torch  # noqa: PLC0415

    from hot_warp.eval import env_obs  # noqa: PLC0415

    n = len(ds.clip_start)
    env.reset(clips=np.arange(n), frames=0)
    t = env.torch
    labels = env.ref.host["contact"].astype(bool)
    T = int(ds.clip_len.min()) - 1
    lab, sim, held = [], [], []
    for _ in range(T):
        with torch.inference_mode():
            actions = policy(env_obs(env)) if policy is not None else None
        env.step(actions, open_loop=policy is None)
        frame = t["env_frame"].cpu().numpy()
        lab.append(labels[frame])
        sim.append(t["tip_contact"].cpu().numpy().astype(bool))
        held.append(t["metrics"][:, 0].cpu().numpy() < 0.05)
    return np.array(lab), np.array(sim), np.array(held)  # [T, N, F], [T, N, F], [T, N]


def report(name, lab, sim, held, tips):
    print(f"== {name}: {lab.shape[1]} clips x {lab.shape[0]} frames; object within 5 cm in {held.mean():.1%} of frames")
    print(f"{'tip':>10} {'label=1':>8} {'P(sim|1)':>9} {'P(sim|0)':>9} {'agree':>7} | same, object held: {'P(sim|1)':>9} {'P(sim|0)':>9} {'agree':>7}")
    for k, tip in enumerate(tips):
        row = []
        for mask in (np.ones_like(held), held):
            lk, sk = lab[..., k][mask], sim[..., k][mask]
            row.append((sk[lk].mean() if lk.any() else float("nan"), sk[~lk].mean() if (~lk).any() else float("nan"), (lk == sk).mean()))
        print(f"{tip:>10} {lab[..., k].mean():8.1%} {row[0][0]:9.1%} {row[0][1]:9.1%} {row[0][2]:7.1%} | {'':>18} {row[1][0]:9.1%} {row[1][1]:9.1%} {row[1][2]:7.1%}")
    print(f"{'all':>10} {lab.mean():8.1%} {sim[lab].mean():9.1%} {sim[~lab].mean():9.1%} {(lab == sim).mean():7.1%} | "
          f"{'':>18} {sim[lab & held[..., None]].mean():9.1%} {sim[~lab & held[..., None]].mean():9.1%} {(lab == sim)[held].mean():7.1%}")


def main(argv):
    ds = select_skills(ClipDataset.load(argv[0]), ["move"])
    cfg = EnvConfig(num_envs=len(ds.clip_start), device="cpu", perturb_scale=0.0, episode_length=10000)
    cfg.perturb.push_prob = 0.0
    cfg.termination.fail_obj_pos = 1e3
    cfg.termination.fail_hand = 1e3
    env = TrackingEnv(cfg, ds)
    tips = list(env.spec.fingertips)
    report("Open-Loop", *run(env, ds), tips)
    if len(argv) > 1:
        from hot_warp.eval import load_policy  # noqa: PLC0415

        policy, _ = load_policy(argv[1], env)
        report(f"policy {argv[1]}", *run(env, ds, policy), tips)


if __name__ == "__main__":
    main(sys.argv[1:])
