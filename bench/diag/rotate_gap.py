"""Why a Rotate teacher scores 0% under the paper's rule: per frame, where the object's orientation error comes from.

Rolls out a checkpoint's policy (``hot``) and the squeezed Open-Loop (``open_loop_squeezed``) on Rotate test clips in
the paper protocol's env (``hot_warp.evaluation.make_paper_env``: no perturbation, every episode to its end,
deterministic actions), records the object and wrist pose after every step, and splits the object's orientation
error E_or (the angle of q̂⁻¹q) by swing-twist about the object's declared rotation axis (the bottle's symmetry axis):

* **twist** — the signed rotation about that axis, which a body of revolution cannot show (only its keypoints, which
  lie on the surface, move);
* **tilt** — the angle between the simulated and the reference axis directions (the swing part): the orientation error
  of a symmetric object, the one a shape-based E_or would measure.

It also reports the turn: the reference's signed angle about the axis from the clip's first frame (θ_ref) and the
simulated object's (θ_sim, from the same first reference frame), E_op as the paper's (mean absolute per-axis keypoint
error [cm], ``protocol.paper_e_op``) and the wrist-object distance [m]; and, at the rule's checks of frames 20, 50, 110
on each clip (``protocol.frame_conditions``: scaled to its length, then moved to the end of the keyframe hold that holds
each where the clip holds its keyframes, ``protocol.hold_ends``), which condition fails.

Prints markdown tables:

1. the clips: length L, keyframe lengths and angles, the scaled frames and the rule's checks on this clip, θ_ref at
   the checks and how many steps before each the reference last jumped;
2. per method, per check (of frame 20, 50, 110): means of E_or, |twist|, tilt, E_op, distance, |θ_ref|, |θ_sim| and
   the share of rollouts that pass each condition (distance < 0.3, E_op < 20, E_or < 20, tilt < 20);
3. per method: paper SR (``protocol.episode_success``) with the plain E_or, with the symmetry-aware one (tilt in place
   of E_or) and with the checks at the scaled frames (no hold ends: the rule before session 31), the share of the
   reference's turn achieved, the policy's finger offsets from Open-Loop, and the kernel's E_or against the one
   recomputed here from the recorded poses (a frame-alignment check);
4. the SR a tracker would get that reaches every keyframe's angle d steps late (:func:`lagged_sr`, no simulation),
   which says how much time the rule's checks leave after a jump, at the scaled frames and at the hold ends;
5. per frame of the first ``--show`` clips: θ_ref, θ_sim, E_or, twist, tilt, E_op, distance per method (every
   ``--every`` frames, plus the keyframe jumps and the checked frames, marked *).

Usage:
    python bench/diag/rotate_gap.py --checkpoint CK --data DIR [--clips 12] [--seeds 1] [--num-envs 12]
                                    [--show 2] [--every 10] [--device cpu] [--json OUT]

Defaults take about half a minute on 2 CPU cores (12 clips × 1 seed × 2 methods of ~100 steps).
"""

from __future__ import annotations

import json
import math

import numpy as np
import torch

from hot_warp.cli import markdown_stdout, rollout_parser, run_cli
from hot_warp.evaluation import diag_paper_env, env_obs, rollout_batches
from hot_warp.protocol import PAPER_LENGTHS, Trace, episode_success, hold_end_steps, hold_ends, paper_e_op, paper_frame, time_scale
from hot_warp.rotations import quat_angle, quat_conj, quat_mul, quat_rotate

RULE_FRAMES = (20, 50, 110)
"""The paper's Rotate checks (release frames, for an episode of ``PAPER_LENGTHS['rotate']`` steps)."""
METHODS = ("hot", "open_loop_squeezed")


def twist_tilt(q_ref, q_sim, axis):
    """(signed twist about ``axis`` [rad], tilt of the axis [rad]) of the rotation from ``q_ref`` to ``q_sim``.

    Args:
        q_ref, q_sim: [..., 4] xyzw orientations (world from object).
        axis: [3] unit axis in the object frame.
    """
    r = quat_mul(quat_conj(q_ref), q_sim)  # object-frame relative rotation
    r = np.where(r[..., 3:] < 0.0, -r, r)
    twist = 2.0 * np.arctan2(r[..., :3] @ axis, r[..., 3])
    twist = (twist + math.pi) % (2.0 * math.pi) - math.pi
    moved = quat_rotate(r, np.broadcast_to(axis, r.shape[:-1] + (3,)))
    tilt = np.arccos(np.clip(moved @ axis, -1.0, 1.0))
    return twist, tilt


def roll(env, clip_ids, seeds, policy):
    """Per rollout (clip, seed): the recorded wrist position, object position and quaternion [T, ...], the kernel's
    E_or [rad] and the finger targets' offset from the clip's ``finger_target`` (the policy's clamped finger action ×
    ``finger_residual`` [rad], zero for Open-Loop), T the episode's steps (the clip's frames − 1); row t is the state
    after t + 1 steps."""
    n, nb, ob = env.num_envs, env.bodies_per_world, env.obj_body
    residual = float(env.cfg.action.finger_residual)
    out = []
    for batch, _, steps in rollout_batches(env, clip_ids, seeds):
        length = steps - 1  # clips padded by one frame
        horizon = int(max(length[i] for i, j in enumerate(batch) if j is not None))
        wrist, obj = np.zeros((horizon, n, 3)), np.zeros((horizon, n, 3))
        quat, e_or = np.zeros((horizon, n, 4)), np.zeros((horizon, n))
        finger = np.zeros((horizon, n, env.num_actions - 6))
        for t in range(horizon):
            with torch.inference_mode():
                actions = policy(env_obs(env)) if policy is not None else None
            if actions is not None:
                finger[t] = torch.clamp(actions[:, 6:], -1.0, 1.0).cpu().numpy() * residual
            _, _, _, info = env.step(actions, open_loop=policy is None)
            q = env.state_0.body_q.numpy().reshape(n, nb, 7)
            wrist[t], obj[t], quat[t] = q[:, 0, :3], q[:, ob, :3], q[:, ob, 3:]
            e_or[t] = info["metrics"][:, 1].cpu().numpy()
        for i, job in enumerate(batch):
            if job is not None:
                k = int(length[i])
                out.append({"clip": job[0], "seed": job[1], "wrist": wrist[:k, i], "obj": obj[:k, i], "quat": quat[:k, i], "e_or_kernel": e_or[:k, i],
                            "finger_offset": finger[:k, i]})
    return out


def analyse(r, host, kp, axis):
    """Per-step series of one rollout (degrees, cm, m) against its clip's reference."""
    first = int(host["clip_start"][r["clip"]])
    k = len(r["obj"])
    frames = first + 1 + np.arange(k)
    q_ref, p_ref = host["obj_quat"][frames].astype(np.float64), host["obj_pos"][frames].astype(np.float64)
    q0 = np.broadcast_to(host["obj_quat"][first].astype(np.float64), q_ref.shape)
    twist, tilt = twist_tilt(q_ref, r["quat"], axis)
    th_ref, _ = twist_tilt(q0, q_ref, axis)
    th_sim, _ = twist_tilt(q0, r["quat"], axis)
    return {
        "e_or": np.degrees(quat_angle(q_ref, r["quat"])),
        "e_or_kernel": np.degrees(r["e_or_kernel"]),
        "twist": np.degrees(twist), "tilt": np.degrees(tilt),
        "th_ref": np.degrees(np.unwrap(th_ref)),
        "th_sim": np.degrees(np.unwrap(th_sim)),
        "e_op": paper_e_op(r["obj"], r["quat"], p_ref, q_ref, kp),
        "dist": np.linalg.norm(r["obj"] - r["wrist"], axis=1),
        "wrist": r["wrist"], "obj": r["obj"],
        "finger_offset": np.abs(r["finger_offset"]),
    }


def jump_steps(th_ref) -> list[int]:
    """Steps at which the reference angle changes (row 0 compares with frame 0's angle, 0)."""
    prev = np.concatenate([[0.0], th_ref[:-1]])
    return [int(t) for t in np.flatnonzero(np.abs(th_ref - prev) > 1e-3)]


def rule_trace(a, holds, e_or: str = "e_or") -> Trace:
    """One rollout's :class:`~hot_warp.protocol.Trace` for the Rotate rule (:func:`analyse`'s series; ``e_or`` names
    the series scored as E_or, ``holds`` the clip's ``hold_ends``; the rule reads no velocity or E_h)."""
    k = len(a["e_or"])
    return Trace(wrist_pos=a["wrist"], obj_pos=a["obj"], obj_vel=np.zeros((k, 3)), e_op=a["e_op"], e_or=np.abs(a[e_or]), e_h=np.zeros(k),
                 hold_ends=holds)


def lagged_sr(refs, lags, at_hold_ends: bool = True) -> dict[int, float]:
    """The paper SR (``protocol.episode_success``, Rotate) of a tracker that reaches every reference angle ``d`` steps
    late, for each ``d`` of ``lags``: its E_or at step n is |θ_ref(n) − θ_ref(n − d)| (θ_ref before step 0: 0), the
    distance and E_op pass (the rule's E_or condition alone). ``refs``: per clip (θ_ref [L] [deg], its
    ``hold_ends``); ``at_hold_ends`` False: the checks at the scaled frames (the hold ends dropped)."""
    out = {}
    for d in lags:
        ok = []
        for th, holds in refs:
            late = np.concatenate([np.zeros(d), th])[: len(th)]
            e_or = np.abs(th - late)
            zeros = np.zeros((len(th), 3))
            tr = Trace(wrist_pos=zeros, obj_pos=zeros, obj_vel=zeros, e_op=zeros[:, 0], e_or=e_or, e_h=zeros[:, 0],
                       hold_ends=holds if at_hold_ends else None)
            ok.append(episode_success("rotate", tr))
        out[d] = float(np.mean(ok))
    return out


def checked_frames(length: int) -> list[int]:
    """The release's frames 20, 50, 110 scaled to an episode of ``length`` steps (``protocol.paper_frame``)."""
    s = time_scale("rotate", length)
    return [paper_frame(f, s, length) for f in RULE_FRAMES]


def rule_steps(length: int, holds) -> list[int]:
    """The steps the rule checks for frames 20, 50, 110: :func:`checked_frames`, each moved to the end of the keyframe
    hold that holds it where the clip holds its keyframes (``holds``, as ``protocol.frame_conditions`` does)."""
    cf = checked_frames(length)
    return cf if holds is None else hold_end_steps(cf, holds, length)


def fmt(x, d=1):
    return f"{x:.{d}f}"


def main(argv=None) -> int:
    p = rollout_parser(__doc__, "Rotate", clips=12, num_envs=12)
    p.add_argument("--show", type=int, default=2, help="clips shown frame by frame")
    p.add_argument("--every", type=int, default=10, help="row spacing of the per-frame table [frames]")
    args = p.parse_args(argv)
    with markdown_stdout():
        series, ds, clip_ids, axis, holds = measure(args)
    report(args, series, ds, clip_ids, axis, holds)
    return 0


def measure(args):
    """Both methods' per-rollout series on the chosen clips (:func:`analyse`), with the clips and the object's axis."""
    ds, env, policy = diag_paper_env(args.checkpoint, args.data, "rotate", args.clips, args.seeds, args.num_envs, args.device)
    clip_ids = list(range(len(ds.clip_start)))
    host = env.ref.host
    kp = np.asarray(env.obj_kp_host, dtype=np.float64)
    axis = np.asarray(env.obj_meta.get("rotation_axis", (0.0, 0.0, 1.0)), dtype=np.float64)
    axis /= np.linalg.norm(axis)

    series = {}
    for m in METHODS:
        rolls = roll(env, clip_ids, args.seeds, policy if m == "hot" else None)
        series[m] = [(r["clip"], analyse(r, host, kp, axis)) for r in rolls]
    return series, ds, clip_ids, axis, clip_holds(ds)


def clip_holds(ds) -> dict[int, np.ndarray | None]:
    """Each clip's ``hold_ends`` (``protocol.hold_ends`` of its manifest's ``keyframe_frames``), as the eval builds them."""
    meta = ds.manifest.get("clips") or [{}] * len(ds.clip_start)
    out = {}
    for c, (s, n) in enumerate(zip(ds.clip_start, ds.clip_len)):
        out[c] = hold_ends(meta[c].get("keyframe_frames"), ds.obj_pos[s : s + n], ds.obj_quat[s : s + n])
    return out


def report(args, series, ds, clip_ids, axis, holds) -> None:
    """Print the markdown tables (module docstring) and write ``--json``."""
    # 1. the clips
    print(f"## Rotate clips ({args.data}, first {len(clip_ids)}; rotation axis {axis.tolist()} in the object frame)\n")
    print("| clip | L [steps] | keyframe frames | keyframe angles [deg] | frames 20/50/110 scaled | the rule's checks | θ_ref there [deg] | steps since θ_ref last changed | first jump at |")
    print("|---|---|---|---|---|---|---|---|---|")
    meta = ds.manifest.get("clips", [{}] * len(clip_ids))
    clip_rows = []
    for c in clip_ids:
        length = int(ds.clip_len[c]) - 1
        cf = rule_steps(length, holds[c])
        a = next(s for cc, s in series["hot"] if cc == c)
        info = meta[c].get("meta", meta[c]) if isinstance(meta[c], dict) else {}
        counts, angles = info.get("keyframe_frames", []), info.get("angles", [])
        jumps = jump_steps(a["th_ref"])
        jump = jumps[0] if jumps else -1
        since = [f - max([j for j in jumps if j <= f], default=0) for f in cf]
        clip_rows.append({"clip": c, "length": length, "scaled": checked_frames(length), "checked": cf, "th_ref": [float(a["th_ref"][f]) for f in cf],
                          "first_jump_step": jump, "steps_since_jump": since})
        print(f"| {c} | {length} | {counts} | {[round(math.degrees(x)) for x in angles]} | {checked_frames(length)} | {cf} | "
              f"{[round(float(a['th_ref'][f])) for f in cf]} | {since} | step {jump} |")
    print()

    # 2. per checked frame
    summary = {}
    print("## At the rule's checks (paper protocol env; means over rollouts; pass = share of rollouts)\n")
    print("| method | check | E_or [deg] | \\|twist\\| [deg] | tilt [deg] | E_op [cm] | dist [m] | \\|θ_ref\\| [deg] | \\|θ_sim\\| [deg] | pass dist<0.3 | pass E_op<20 | pass E_or<20 | pass tilt<20 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for m in METHODS:
        rows = []
        for j in range(len(RULE_FRAMES)):
            vals = {k: [] for k in ("e_or", "twist", "tilt", "e_op", "dist", "th_ref", "th_sim")}
            for c, a in series[m]:
                f = rule_steps(len(a["e_or"]), holds[c])[j]
                for k, got in vals.items():
                    got.append(abs(float(a[k][f])) if k in ("twist", "th_ref", "th_sim") else float(a[k][f]))
            v = {k: np.asarray(x) for k, x in vals.items()}
            row = {"check": RULE_FRAMES[j], **{k: float(v[k].mean()) for k in v},
                   "pass_dist": float(np.mean(v["dist"] < 0.3)), "pass_e_op": float(np.mean(v["e_op"] < 20.0)),
                   "pass_e_or": float(np.mean(v["e_or"] < 20.0)), "pass_tilt": float(np.mean(v["tilt"] < 20.0))}
            rows.append(row)
            print(f"| {m} | {RULE_FRAMES[j]} | {fmt(row['e_or'])} | {fmt(row['twist'])} | {fmt(row['tilt'])} | {fmt(row['e_op'], 2)} | {fmt(row['dist'], 3)} | "
                  f"{fmt(row['th_ref'])} | {fmt(row['th_sim'])} | {row['pass_dist']:.0%} | {row['pass_e_op']:.0%} | {row['pass_e_or']:.0%} | {row['pass_tilt']:.0%} |")
        summary[m] = {"checks": rows}
    print()

    # 3. SR, plain and symmetry-aware; kernel vs recomputed E_or
    print("## Paper SR with the plain and the symmetry-aware E_or, whole episodes\n")
    print("| method | episodes | SR (E_or < 20) | SR (tilt < 20) | SR (E_or < 20, checks at the scaled frames) | mean E_or [deg] | mean \\|twist\\| [deg] | mean tilt [deg] | mean E_op [cm] | turn achieved: median θ_sim/θ_ref at the last step | finger offset from Open-Loop: mean / p99 / max [rad] | max \\|E_or kernel − recomputed\\| [deg] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for m in METHODS:
        ok_plain, ok_sym, ok_scaled, ratio, dk = [], [], [], [], []
        for c, a in series[m]:
            ok_plain.append(episode_success("rotate", rule_trace(a, holds[c])))
            ok_sym.append(episode_success("rotate", rule_trace(a, holds[c], e_or="tilt")))
            ok_scaled.append(episode_success("rotate", rule_trace(a, None)))
            if abs(a["th_ref"][-1]) > 5.0:
                ratio.append(float(a["th_sim"][-1] / a["th_ref"][-1]))
            dk.append(float(np.max(np.abs(a["e_or_kernel"] - a["e_or"]))))
        e = {k: float(np.mean([np.mean(np.abs(a[k])) for _, a in series[m]])) for k in ("e_or", "twist", "tilt", "e_op")}
        off = np.concatenate([a["finger_offset"].reshape(-1) for _, a in series[m]])
        fo = (float(off.mean()), float(np.percentile(off, 99)), float(off.max()))
        summary[m].update(sr_plain=float(np.mean(ok_plain)), sr_tilt=float(np.mean(ok_sym)), sr_scaled=float(np.mean(ok_scaled)), episodes=len(ok_plain),
                          turn_ratio_median=float(np.median(ratio)) if ratio else math.nan, kernel_dev_deg=float(max(dk)),
                          finger_offset_rad={"mean": fo[0], "p99": fo[1], "max": fo[2]}, **e)
        print(f"| {m} | {len(ok_plain)} | {np.mean(ok_plain):.1%} | {np.mean(ok_sym):.1%} | {np.mean(ok_scaled):.1%} | {fmt(e['e_or'])} | {fmt(e['twist'])} | {fmt(e['tilt'])} | {fmt(e['e_op'], 2)} | "
              f"{summary[m]['turn_ratio_median']:.2f} | {fo[0]:.3f} / {fo[1]:.3f} / {fo[2]:.3f} | {max(dk):.2f} |")
    print()

    lags = (0, 1, 3, 5, 10, 20)
    refs = [(a["th_ref"], holds[c]) for c, a in series["open_loop_squeezed"]]
    lag, lag_end = lagged_sr(refs, lags, at_hold_ends=False), lagged_sr(refs, lags)
    summary["lagged_reference_sr"] = {str(d): v for d, v in lag.items()}
    summary["lagged_reference_sr_keyframe_end"] = {str(d): v for d, v in lag_end.items()}
    print("## A tracker that reaches each keyframe's angle d steps late: the rule's SR (E_or condition only)\n")
    print("| checks at | " + " | ".join(f"d = {d}" for d in lags) + " |")
    print("|---|" + "---|" * len(lags))
    print("| the scaled frames (protocol.py before session 31) | " + " | ".join(f"{lag[d]:.0%}" for d in lags) + " |")
    print("| the end of the keyframe hold that holds each (protocol.py) | " + " | ".join(f"{lag_end[d]:.0%}" for d in lags) + " |")
    print()

    # 4. per frame of a few clips
    for c in clip_ids[: args.show]:
        a = {m: next(s for cc, s in series[m] if cc == c) for m in METHODS}
        length = len(a["hot"]["e_or"])
        cf = rule_steps(length, holds[c])
        jumps = [int(t) for t in np.flatnonzero(np.abs(np.diff(a["hot"]["th_ref"])) > 1e-3) + 1]
        shown = sorted(set(range(0, length, args.every)) | set(cf) | set(jumps) | {length - 1})
        print(f"## Clip {c} frame by frame (L = {length}; * = a rule frame; steps after a jump of θ_ref listed)\n")
        print("| step | θ_ref | θ_sim hot | θ_sim OL | E_or hot | twist hot | tilt hot | E_or OL | tilt OL | E_op hot [cm] | dist hot [m] |")
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        h, o = a["hot"], a["open_loop_squeezed"]
        for t in shown:
            mark = "*" if t in cf else ""
            print(f"| {t}{mark} | {fmt(h['th_ref'][t])} | {fmt(h['th_sim'][t])} | {fmt(o['th_sim'][t])} | {fmt(h['e_or'][t])} | {fmt(h['twist'][t])} | "
                  f"{fmt(h['tilt'][t])} | {fmt(o['e_or'][t])} | {fmt(o['tilt'][t])} | {fmt(h['e_op'][t], 2)} | {fmt(h['dist'][t], 3)} |")
        print()

    if args.json:
        with open(args.json, "w") as f:
            json.dump({"checkpoint": args.checkpoint, "data": args.data, "clips": clip_rows, "paper_length": PAPER_LENGTHS["rotate"],
                       "device": args.device, "methods": summary}, f, indent=1)


if __name__ == "__main__":
    raise SystemExit(run_cli(main))
