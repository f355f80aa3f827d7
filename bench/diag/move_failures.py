"""Where the unsuccessful frames of an evaluation come from, per method (HOT checkpoint and Open-Loop): rollouts that
fail (and whether the object or the hand crossed the failure threshold first, at which frame) against frames that
miss the success thresholds without a failure; and the failures by the clip's grasp, so that a grasp that drops the
object under every controller shows as a data problem rather than a policy problem. Same rollouts as
``hot_warp.evaluation`` (same env settings, seeds and perturbations).

Usage: python bench/diag/move_failures.py CHECKPOINT TEST_DIR [--skills move] [--seeds 2] [--device cpu]
"""
import argparse
import collections
import json
import os

import numpy as np
import torch

from hot_warp.config import EnvConfig, from_dict
from hot_warp.evaluation import env_obs, load_policy, make_eval_env, rollout_batches
from hot_warp.hop.clips import ClipDataset
from hot_warp.runs import select_skills


def trace(env, clip_ids, seeds, policy):
    """Per rollout: (clip, seed, frames, per-frame e_op [m], e_h [m], success flags, failure frame or -1, e_or [rad],
    e_wp [m])."""
    n = env.num_envs
    out = []
    for batch, _, steps in rollout_batches(env, clip_ids, seeds):
        T = int(steps[:len(batch)].max())
        err = np.full((4, T, n), np.nan)  # METRIC_NAMES order: e_op, e_or, e_h, e_wp
        ok = np.zeros((T, n), dtype=bool)
        fail = np.full(n, -1)
        alive = np.ones(n, dtype=bool)
        for t in range(T):
            with torch.inference_mode():
                a = policy(env_obs(env)) if policy is not None else None
            _, _, done, info = env.step(a, open_loop=policy is None)
            m = info["metrics"].cpu().numpy()
            d = done.cpu().numpy().astype(bool)
            to = info["time_outs"].cpu().numpy().astype(bool)
            bad = info["nonfinite"].cpu().numpy().astype(bool)
            act = alive & (t < steps)
            err[:, t, act] = m[act, :4].T
            ok[t, act] = info["frame_success"].cpu().numpy().astype(bool)[act] & ~bad[act]
            f = act & ((d & ~to) | bad)
            fail[f] = t
            alive &= ~f
        for i, (c, s) in enumerate(batch):
            k = int(steps[i])
            out.append((c, s, k, err[0, :k, i], err[2, :k, i], ok[:k, i], int(fail[i]), err[1, :k, i], err[3, :k, i]))
    return out


def probe_args(doc: str, **defaults) -> argparse.ArgumentParser:
    """The probes' common command line: CHECKPOINT (its run's saved env config), TEST_DIR, skills, seeds, device,
    worlds."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint", help="a run's checkpoint (its config.json gives the env)")
    ap.add_argument("data")
    ap.add_argument("--skills", default="move")
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--num-envs", type=int, default=120)
    ap.set_defaults(**defaults)
    return ap


def saved_env_config(checkpoint: str, device: str) -> EnvConfig:
    """The env config a checkpoint's run trained with, on ``device``."""
    with open(os.path.join(os.path.dirname(os.path.abspath(checkpoint)), "config.json")) as f:
        cfg = from_dict(EnvConfig, json.load(f)["env"])
    cfg.device = device
    return cfg


def eval_env(cfg: EnvConfig, ds, a, perturb_scale: float = 0.3):
    """``hot_warp.evaluation``'s env for the clips of ``ds``, as many worlds as rollouts (at most ``--num-envs``)."""
    return make_eval_env(cfg, ds, min(a.num_envs, len(ds.clip_start) * a.seeds), perturb_scale)


def checkpoint_probe(doc: str, **defaults):
    """Parse a probe's command line (:func:`probe_args` + ``--perturb-scale``) and build what it rolls out: the test
    clips of the chosen skills, ``hot_warp.evaluation``'s env for them and the checkpoint's policy. Returns (args, ds, env,
    policy)."""
    ap = probe_args(doc, **defaults)
    ap.add_argument("--perturb-scale", type=float, default=0.3)
    a = ap.parse_args()
    ds = select_skills(ClipDataset.load(a.data), a.skills.split(","))
    env = eval_env(saved_env_config(a.checkpoint, a.device), ds, a, a.perturb_scale)
    policy, _ = load_policy(a.checkpoint, env)
    return a, ds, env, policy


def summary(rolls) -> str:
    """SR, failed rollouts and the mean E_op / E_h over the tracked frames of a trace."""
    frames = sum(r[2] for r in rolls)
    ok = sum(int(r[5].sum()) for r in rolls)
    failed = sum(r[6] >= 0 for r in rolls)
    e_op = 100 * np.nanmean(np.concatenate([r[3] for r in rolls]))
    e_h = 100 * np.nanmean(np.concatenate([r[4] for r in rolls]))
    return f"SR {100 * ok / frames:.1f}%, failed rollouts {failed}/{len(rolls)}, E_op {e_op:.2f} cm, E_h {e_h:.2f} cm"


def report(name, rolls, grasp_of, tc):
    frames = sum(r[2] for r in rolls)
    bad_frames = sum(r[2] - r[5].sum() for r in rolls)
    after_fail = sum(r[2] - r[6] for r in rolls if r[6] >= 0)
    failed = [r for r in rolls if r[6] >= 0]
    cause = collections.Counter()
    for r in failed:
        t = r[6]
        cause["object" if r[3][t] > tc.fail_obj_pos else "hand" if r[4][t] > tc.fail_hand else "non-finite"] += 1
    miss = [r for r in rolls if r[6] < 0]
    miss_op = sum(int(((r[3] >= tc.success_obj_pos) & ~np.isnan(r[3])).sum()) for r in miss)
    miss_h = sum(int(((r[4] >= tc.success_hand) & ~np.isnan(r[4])).sum()) for r in miss)
    print(f"== {name}: SR {100 * (1 - bad_frames / frames):.1f}% over {len(rolls)} rollouts, {frames} frames")
    print(f"   unsuccessful frames {bad_frames}: {after_fail} after a failure ({len(failed)} rollouts failed: "
          f"{dict(cause)}; failure frame median {np.median([r[6] for r in failed]) if failed else float('nan'):.0f}), "
          f"{bad_frames - after_fail} before a failure or in rollouts that did not fail (of those, in rollouts that did not fail: "
          f"E_op >= thr {miss_op}, E_h >= thr {miss_h} frames)")
    by = collections.defaultdict(lambda: [0, 0])
    for r in rolls:
        g = grasp_of[r[0]]
        by[g][0] += 1
        by[g][1] += r[6] >= 0
    return {g: v for g, v in by.items()}


def main():
    ap = probe_args(__doc__)
    ap.add_argument("--perturb-scale", type=float, default=0.3)
    a = ap.parse_args()
    ds = select_skills(ClipDataset.load(a.data), a.skills.split(","))
    n = len(ds.clip_start)
    env = eval_env(saved_env_config(a.checkpoint, a.device), ds, a, a.perturb_scale)
    policy, _ = load_policy(a.checkpoint, env)
    with open(os.path.join(a.data, "manifest.json")) as f:
        clips = [c for c in json.load(f)["clips"] if c["composition"] in a.skills.split(",")]
    assert len(clips) == n, (len(clips), n)
    grasp_of = {i: c["grasps"][0] for i, c in enumerate(clips)}
    tc = env.cfg.termination
    res = {}
    for name, pol in (("hot", policy), ("open_loop", None)):
        rolls = trace(env, list(range(n)), a.seeds, pol)
        res[name] = (rolls, report(name, rolls, grasp_of, tc))
    fh = {(r[0], r[1]) for r in res["hot"][0] if r[6] >= 0}
    fo = {(r[0], r[1]) for r in res["open_loop"][0] if r[6] >= 0}
    print(f"== failed rollouts: both {len(fh & fo)}, HOT only {len(fh - fo)}, Open-Loop only {len(fo - fh)}")
    print("== failures by grasp (grasp: rollouts, HOT failed, Open-Loop failed); grasps with any failure:")
    for g in sorted(res["hot"][1]):
        n_, h = res["hot"][1][g]
        o = res["open_loop"][1][g][1]
        if h or o:
            print(f"   grasp {g}: {n_} rollouts, HOT {h}, Open-Loop {o}")
    ng = len(res["hot"][1])
    print(f"   ({ng} grasps in the test clips)")
    # the clips' motion: does a failing clip move faster or turn further than a passing one?
    feats = clip_motion(ds, float(ds.manifest["fps"]))
    lost = collections.Counter(r[0] for r in res["open_loop"][0] if r[6] >= 0)
    fail_c = [c for c in range(n) if lost[c] == a.seeds]
    pass_c = [c for c in range(n) if lost[c] == 0]
    print(f"== clip motion, Open-Loop failing in every seed ({len(fail_c)} clips) vs in none ({len(pass_c)}): median [p10, p90]")
    for k, v in feats.items():
        q = lambda idx: np.percentile(v[idx], [50, 10, 90]) if idx else [np.nan] * 3  # noqa: E731
        f, p = q(fail_c), q(pass_c)
        print(f"   {k:28s} failing {f[0]:8.3f} [{f[1]:.3f}, {f[2]:.3f}]   passing {p[0]:8.3f} [{p[1]:.3f}, {p[2]:.3f}]")
    modes = collections.Counter((clips[c].get("move_mode"), lost[c] == a.seeds) for c in range(n))
    print("   move_mode (mode, fails): " + ", ".join(f"{k}: {v}" for k, v in sorted(modes.items(), key=str)))


def clip_motion(ds, fps):
    """Per clip: object path length [m], total turn [deg], peak object speed [m/s], acceleration [m/s²] and angular
    speed [deg/s] (finite differences at the clip's frame rate), and the object's lift above its first frame [m]."""
    out = collections.defaultdict(list)
    for c in range(len(ds.clip_start)):
        s, L = int(ds.clip_start[c]), int(ds.clip_len[c])
        p = ds.obj_pos[s:s + L].astype(np.float64)
        q = ds.obj_quat[s:s + L].astype(np.float64)
        v = np.diff(p, axis=0) * fps
        acc = np.diff(v, axis=0) * fps
        dots = np.abs(np.sum(q[1:] * q[:-1], axis=1)).clip(0, 1)
        w = 2 * np.degrees(np.arccos(dots)) * fps
        turn = 2 * np.degrees(np.arccos(np.abs(np.sum(q[-1] * q[0])).clip(0, 1)))
        out["path_m"].append(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
        out["turn_deg"].append(turn)
        out["peak_speed_m_s"].append(np.linalg.norm(v, axis=1).max())
        out["peak_acc_m_s2"].append(np.linalg.norm(acc, axis=1).max() if len(acc) else 0.0)
        out["peak_ang_speed_deg_s"].append(w.max())
        out["lift_m"].append(p[:, 2].max() - p[0, 2])
    return {k: np.asarray(v) for k, v in out.items()}


if __name__ == "__main__":
    main()
