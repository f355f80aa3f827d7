"""Is a Rotate clip trackable at all in this simulation? A sampling search for open-loop finger offsets (CPU).

    python bench/diag/rotate_search.py DATA_SPLIT [--clips 0,1] [--block 10] [--samples 64] [--sigma 0.5]
        [--residual 0.5] [--lookahead 1] [--passes 1] [--out BEST.npz]

PPO at CPU scale does not learn Rotate (docs/status.md, sessions 17-20), and Open-Loop barely turns the bottle. That
leaves two readings: the sample budget is too small, or no finger motion of this hand turns this object the way the
clip asks. This probe tells them apart without RL. For each clip it searches, block by block (``--block`` frames), for
finger PD offsets around the reference's targets (offset = ``--residual`` × a, a in [-1, 1] per finger DoF, held over
the block; wrist on the reference, as ``wrist_around_reference``). All ``--samples`` worlds start from the clip's frame
0 with no perturbation, replay the best offsets found so far, then try one candidate each for the next block (world 0
keeps the previous block's offsets, the others add Gaussian steps of std ``--sigma``), held for ``--lookahead`` more
blocks; the candidate with the least cost wins. Cost per frame: E_or [deg] while held (E_op < 5 cm), 180 per frame
once dropped. ``--passes`` > 1 repeats the sweep, starting each block from the last pass's offsets.

It prints, per clip, Open-Loop (zero offsets) against the found offsets replayed: mean E_or, frame SR by the eval's
per-frame rule (docs/metrics.md), and the max turn about the object's axis while held; the first rollout also checks
that identical actions give identical worlds (the search relies on it). Found offsets can be saved (``--out``): they
are an existence proof and a demonstration, not a policy (they are open-loop, for one initial state).
"""

import argparse
import time

import numpy as np
import torch

from hot_warp.config import EnvConfig
from hot_warp.eval import make_eval_env
from hot_warp.hop.clips import ClipDataset
from hot_warp.hop.skills import ObjectModel, quat_conj, quat_mul
from hot_warp.train import select_skills

DROP_COST = 180.0
"""Cost per frame [deg-equivalent] once the object is not held (E_op >= 5 cm) or the rollout failed."""


def twist_deg(q0: np.ndarray, q: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Signed rotation [deg] of ``q0⁻¹ q`` about ``axis`` (swing-twist), xyzw, batched."""
    r = quat_mul(quat_conj(q0), q)
    return np.degrees(2.0 * np.arctan2(r[..., :3] @ axis, r[..., 3]))


def run(env, clip: int, offsets: np.ndarray, frames: int, axis: np.ndarray):
    """Roll every world out from ``clip``'s frame 0 for ``frames`` frames with finger actions ``offsets`` [N, T, D].

    Returns per world and frame the cost [N, frames], frame success [N, frames], E_or [deg] and whether the rollout is
    still tracked (not failed) [N, frames], and per world the max |twist| held [N]."""
    n, D = env.num_envs, env.num_fingers
    env.seed = 1000
    env.reset(clips=np.full(n, clip, dtype=np.int32), frames=0)
    bpw, ob = env.bodies_per_world, env.obj_body
    act = torch.zeros(n, 6 + D)
    cost = np.zeros((n, frames))
    succ = np.zeros((n, frames), dtype=bool)
    e_or = np.zeros((n, frames))
    tracked = np.zeros((n, frames), dtype=bool)
    alive = np.ones(n, dtype=bool)
    tw = np.zeros(n)
    q0 = env.state_0.body_q.numpy().reshape(n, bpw, 7)[:, ob, 3:].astype(np.float64)
    held_r = env.cfg.termination.success_obj_pos
    for t in range(frames):
        act[:, 6:] = torch.from_numpy(offsets[:, t].astype(np.float32))
        _, _, done, info = env.step(act, open_loop=False)
        m = info["metrics"].cpu().numpy()
        d = done.cpu().numpy().astype(bool)
        to = info["time_outs"].cpu().numpy().astype(bool)
        bad = info["nonfinite"].cpu().numpy().astype(bool)
        fail = (d & ~to) | bad
        held = alive & ~fail & (m[:, 0] < held_r)
        cost[:, t] = np.where(held, np.degrees(m[:, 1]), DROP_COST)
        succ[:, t] = alive & ~bad & info["frame_success"].cpu().numpy().astype(bool)
        e_or[:, t] = np.degrees(m[:, 1])
        tracked[:, t] = alive & ~bad
        q = env.state_0.body_q.numpy().reshape(n, bpw, 7)[:, ob, 3:].astype(np.float64)
        live = held & ~d  # a done world was reset inside the step: its body_q is the next episode's
        tw[live] = np.maximum(tw[live], np.abs(twist_deg(q0[live], q[live], axis)))
        alive &= ~fail
        cost[~alive, t] = DROP_COST
    return cost, succ, e_or, tracked, tw


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("data")
    p.add_argument("--clips", default="0", help="comma-separated Rotate clip indices (within the split's Rotate clips)")
    p.add_argument("--block", type=int, default=10, help="frames each offset is held")
    p.add_argument("--samples", type=int, default=64, help="worlds = candidates per block")
    p.add_argument("--sigma", type=float, default=0.5, help="std of a candidate's step from the previous block's offsets")
    p.add_argument("--residual", type=float, default=0.5, help="finger offset at |a| = 1 [rad]")
    p.add_argument("--lookahead", type=int, default=1, help="blocks a candidate is also held for when scored")
    p.add_argument("--passes", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--hand", default="mano")
    p.add_argument("--object", default="bottle")
    p.add_argument("--eval-perturb", type=float, default=0.3,
                   help="then replay Open-Loop and the found offsets in every world under the eval's initial-state "
                        "perturbation of this scale (one draw per world): is the open-loop solution robust? 0: skip")
    p.add_argument("--out", default="", help="save the found offsets per clip (npz)")
    a = p.parse_args()
    ds = select_skills(ClipDataset.load(a.data), ["rotate"])
    axis = np.asarray(ObjectModel.load(a.object).rotation_axis[1], dtype=np.float64)
    axis /= np.linalg.norm(axis)
    cfg = EnvConfig(hand=a.hand, obj=a.object, device="cpu")
    cfg.action.wrist_around_reference = True
    cfg.action.finger_residual = a.residual
    env = make_eval_env(cfg, ds, a.samples, 0.0)
    n, D, H = env.num_envs, env.num_fingers, a.block
    rng = np.random.default_rng(a.seed)
    saved = {}
    print(f"{n} worlds, block {H} frames, sigma {a.sigma}, residual {a.residual} rad, lookahead {a.lookahead}, "
          f"passes {a.passes}")
    print("| clip | frames | method | E_or [deg] | SR | max turn held [deg] | ref max turn [deg] |")
    print("|---|---|---|---|---|---|---|")
    for clip in (int(c) for c in a.clips.split(",")):
        s0, T = int(ds.clip_start[clip]), int(ds.clip_len[clip]) - 1  # the eval tracks clip_len - 1 frames
        ref_tw = np.abs(twist_deg(ds.obj_quat[s0][None].astype(np.float64), ds.obj_quat[s0:s0 + T + 1].astype(np.float64),
                                  axis)).max()
        t0 = time.time()
        zero = np.zeros((n, T, D))
        c_ol, s_ol, e_ol, k_ol, tw_ol = run(env, clip, zero, T, axis)
        spread = float(np.abs(c_ol - c_ol[:1]).max())
        best = np.zeros((T, D))  # offsets a per frame
        blocks = (T + H - 1) // H
        for _ in range(a.passes):
            for k in range(blocks):
                lo, hi = k * H, min((k + 1) * H, T)
                end = min(hi + a.lookahead * H, T)
                prev = best[lo - 1] if lo > 0 else np.zeros(D)
                cand = np.clip(prev[None] + a.sigma * rng.standard_normal((n, D)), -1.0, 1.0)
                cand[0] = best[lo] if a.passes > 1 and np.any(best[lo]) else prev
                offs = np.repeat(best[None], n, axis=0)
                offs[:, lo:end] = cand[:, None]
                cost = run(env, clip, offs, end, axis)[0]
                w = int(np.argmin(cost[:, lo:end].sum(axis=1)))
                best[lo:hi] = cand[w]
        c_b, s_b, e_b, k_b, tw_b = run(env, clip, np.repeat(best[None], n, axis=0), T, axis)
        saved[f"clip{clip}"] = best
        for name, s_, e_, k_, tw_ in (("Open-Loop", s_ol, e_ol, k_ol, tw_ol), ("search", s_b, e_b, k_b, tw_b)):
            e = e_[0][k_[0]].mean() if k_[0].any() else float("nan")  # mean over tracked frames, as the eval
            print(f"| {clip} | {T} | {name} | {e:.1f} | {100 * s_[0].mean():.1f}% | {tw_[0]:.1f} | {ref_tw:.1f} |")
        if a.eval_perturb > 0.0:
            env.set_perturb_scale(a.eval_perturb)
            for name, offs in (("Open-Loop", zero), ("search", np.repeat(best[None], n, axis=0))):
                _, s_, e_, k_, tw_ = run(env, clip, offs, T, axis)
                e = float((e_ * k_).sum() / max(k_.sum(), 1))
                print(f"| {clip} | {T} | {name}, perturbed {a.eval_perturb:g} × {n} | {e:.1f} | {100 * s_.mean():.1f}% | "
                      f"{np.median(tw_):.1f} (median) | {ref_tw:.1f} |")
            env.set_perturb_scale(0.0)
        print(f"  ({time.time() - t0:.0f} s; identical worlds under identical actions: max cost spread {spread:.3g}; "
              f"replayed best in all worlds: cost spread {float(np.abs(c_b - c_b[:1]).max()):.3g})")
    if a.out:
        np.savez(a.out, **saved)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
