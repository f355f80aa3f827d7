"""Evaluate a HOT checkpoint and the Open-Loop baseline on test clips, in the paper's metrics.

Usage:
    python -m hot_warp.eval --checkpoint runs/RUN/model_300.pt --data DATA/test [--seeds 3] [--json OUT.json]
    python -m hot_warp.eval --open-loop-only --hand mano --object bottle --data DATA/test

Every test clip is rolled out from its first frame once per seed (seeds vary the initial-state perturbation,
applied at ``--perturb-scale`` of the training strength). Per frame t ≥ 1 the metrics compare the simulated
state with the reference frame t:

* ``E_op`` object position error [cm]; ``E_or`` object rotation error [deg]; ``E_h`` hand MPJPE over the hand's
  keypoints (21 for MANO) [cm] — averaged over the frames tracked before a failure;
* a frame **succeeds** when E_op < 5 cm, E_or < 30° and E_h < 5 cm (``TerminationConfig.success_*``; the
  orientation bound since session 14, docs/metrics.md);
* a rollout **fails** at the first frame where E_op > 10 cm or E_h > 10 cm (``TerminationConfig.fail_*``, the
  training termination); the frames after a failure count as unsuccessful;
* **SR** (the paper's "average successful execution across all frames") = successful frames / all frames,
  pooled over the rollouts of a skill; ``clip_sr`` = fraction of rollouts whose every frame succeeded.

The Open-Loop baseline drives the PD controllers directly with the reference's next-frame wrist pose and
finger angles, in the same env, on the same clips and seeds.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

from .checkpoint import load_checkpoint
from .cli import ArgumentParser, UserError, require_file, run_cli
from .config import EnvConfig, from_dict

DEFINITIONS = {
    "frame_success": "E_op < 5 cm, E_or < 30 deg and E_h < 5 cm (TerminationConfig.success_*; E_or since session 14)",
    "failure": "E_op > 10 cm or E_h > 10 cm (rollout ends; remaining frames unsuccessful)",
    "sr": "successful frames / all frames (pooled per skill)",
    "clip_sr": "rollouts whose every frame succeeded / rollouts",
    "errors": "mean over tracked frames (before failure); E_op, E_h in cm, E_or in deg",
    "contact_acc": "mean over tracked frames of the share of fingertips whose simulated object contact matches the reference label",
}


def rollout_batches(env, clip_ids: list[int], seeds: int, starts=(0,), horizon: int | None = None):
    """Reset ``env`` to each batch of the ``seeds`` × ``clip_ids`` × ``starts`` rollouts in turn and yield
    ``(batch, clips, steps)``: the batch's (clip, seed, start frame) jobs, every world's clip [N] (idle worlds repeat
    the last job's) and its step count [N] (to the clip's end, at most ``horizon``). A start frame at or past a clip's
    last frame is skipped for that clip. The reset seed depends only on the batch's position, so every probe of a
    checkpoint sees the rollouts that :func:`rollout` scores. The eval rolls out from frame 0 only."""
    lens = env.ref.host["clip_len"]
    jobs = [(c, s, f) for s in range(seeds) for c in clip_ids for f in starts if f < lens[c] - 1]
    n = env.num_envs
    for b in range(0, len(jobs), n):
        batch = jobs[b : b + n]
        pad = [batch[-1]] * (n - len(batch))
        clips = np.array([c for c, _, _ in batch + pad], dtype=np.int32)
        frames = np.array([f for _, _, f in batch + pad], dtype=np.int32)
        env.seed = 1000 + b
        env.reset(clips=clips, frames=frames)
        steps = lens[clips] - 1 - frames
        yield batch, clips, steps if horizon is None else np.minimum(steps, horizon)


def rollout(env, clip_ids: list[int], seeds: int, policy=None, starts=(0,), horizon: int | None = None) -> dict[int, list[dict]]:
    """Roll out each clip ``seeds`` times from each of ``starts`` (default: frame 0) for at most ``horizon`` steps;
    return per-clip lists of per-rollout stats (``start`` names the rollout's first frame)."""
    import torch  # noqa: PLC0415

    n = env.num_envs
    out: dict[int, list[dict]] = {c: [] for c in clip_ids}
    for batch, _, steps in rollout_batches(env, clip_ids, seeds, starts, horizon):
        alive = np.ones(n, dtype=bool)
        alive[len(batch) :] = False
        acc = {k: np.zeros(n) for k in ("e_op", "e_or", "e_h", "success", "tracked", "contact")}
        for t in range(int(steps[: len(batch)].max())):
            with torch.inference_mode():
                actions = policy(env_obs(env)) if policy is not None else None
            obs, _, done, info = env.step(actions, open_loop=policy is None)
            m = info["metrics"].cpu().numpy()
            succ = info["frame_success"].cpu().numpy().astype(bool)
            d = done.cpu().numpy().astype(bool)
            to = info["time_outs"].cpu().numpy().astype(bool)
            bad = info["nonfinite"].cpu().numpy().astype(bool)
            active = alive & (t < steps) & ~bad
            alive &= ~bad  # a blown-up world is a failed rollout
            acc["e_op"][active] += m[active, 0]
            acc["e_or"][active] += m[active, 1]
            acc["e_h"][active] += m[active, 2]
            acc["success"][active] += succ[active]
            # share of fingertips whose simulated contact agrees with the reference label (the reward's metric)
            acc["contact"][active] += m[active, 4]
            acc["tracked"][active] += 1
            failed_now = active & d & ~to
            alive &= ~failed_now
            alive &= t + 1 < steps
        for i, (c, _, f) in enumerate(batch):
            tr = max(acc["tracked"][i], 1)
            out[c].append({"start": f, "frames": int(steps[i]), "tracked": int(acc["tracked"][i]), "success_frames": int(acc["success"][i]),
                           "e_op": acc["e_op"][i] / tr, "e_or": acc["e_or"][i] / tr, "e_h": acc["e_h"][i] / tr,
                           "contact_acc": acc["contact"][i] / tr})
    return out


def env_obs(env):
    from tensordict import TensorDict  # noqa: PLC0415

    t = env.torch
    return TensorDict({"policy": t["obs"], "privileged": t["privileged"]}, batch_size=[env.num_envs])


def summarise(per_clip: dict[int, list[dict]], skill_of: dict[int, str]) -> dict:
    per_skill: dict[str, dict] = {}
    for skill in sorted(set(skill_of.values())):
        rolls = [r for c, rs in per_clip.items() if skill_of[c] == skill for r in rs]
        frames = sum(r["frames"] for r in rolls)
        per_skill[skill] = {
            "sr": sum(r["success_frames"] for r in rolls) / max(frames, 1),
            "clip_sr": float(np.mean([r["success_frames"] == r["frames"] for r in rolls])),
            "e_op_cm": 100.0 * float(np.mean([r["e_op"] for r in rolls])),
            "e_or_deg": math.degrees(float(np.mean([r["e_or"] for r in rolls]))),
            "e_h_cm": 100.0 * float(np.mean([r["e_h"] for r in rolls])),
            "contact_acc": float(np.mean([r["contact_acc"] for r in rolls])),
            "rollouts": len(rolls),
            "frames": frames,
        }
    return {"per_skill": per_skill}


def evaluate(env, policy, seeds: int, methods=("hot", "open_loop")) -> dict:
    clip_ids = list(range(env.ref.num_clips))
    skill_of = {c: env.ref.skills[env.ref.skill_id[c]] for c in clip_ids}
    result = {}
    for m in methods:
        t0 = time.time()
        per_clip = rollout(env, clip_ids, seeds, policy if m == "hot" else None)
        result[m] = summarise(per_clip, skill_of)
        result[m]["wall_s"] = time.time() - t0
    return result


def load_policy(checkpoint: str, env):
    """The deterministic (mean-action) policy of a checkpoint written by ``hot_warp.train`` (or distill)."""
    from .train import load_actor, read_run_config  # noqa: PLC0415

    saved = read_run_config(os.path.dirname(os.path.abspath(checkpoint)))
    return load_actor(checkpoint, env, saved["preset"]), saved


def make_eval_env(env_cfg: EnvConfig, test_ds, num_envs: int, perturb_scale: float):
    from .env import TrackingEnv  # noqa: PLC0415

    env_cfg.num_envs = num_envs
    env_cfg.scale_prob = 0.0  # evaluate on the nominal object
    env_cfg.perturb.push_prob = 0.0  # and without pushes (training-time randomisation)
    env_cfg.episode_length = int(np.max(test_ds.clip_len))
    env_cfg.perturb_scale = perturb_scale
    return TrackingEnv(env_cfg, test_ds)


def evaluate_checkpoint(checkpoint: str, test_ds, seeds: int = 3, device: str | None = None, num_envs: int = 256,
                        perturb_scale: float = 0.3) -> dict:
    from .train import read_run_config  # noqa: PLC0415

    saved = read_run_config(os.path.dirname(os.path.abspath(checkpoint)))
    env_cfg = from_dict(EnvConfig, saved["env"])
    if device:
        env_cfg.device = device
    jobs = len(test_ds.clip_start) * seeds
    env = make_eval_env(env_cfg, test_ds, min(num_envs, jobs), perturb_scale)
    policy, _ = load_policy(checkpoint, env)
    res = evaluate(env, policy, seeds)
    return report_dict(env, res, test_ds, seeds, checkpoint, perturb_scale)


def report_dict(env, res, test_ds, seeds, checkpoint, perturb_scale) -> dict:
    from .train import device_name  # noqa: PLC0415

    return {"device": device_name(env), "hand": env.cfg.hand, "object": env.cfg.obj, "clips": int(len(test_ds.clip_start)),
            "seeds": seeds, "perturb_scale": perturb_scale, "checkpoint": checkpoint, "date": time.strftime("%Y-%m-%d"),
            "definitions": DEFINITIONS, "methods": res}


def markdown(report: dict) -> str:
    lines = [f"# HOT evaluation — {report['hand']} / {report['object']}", "",
             f"device: {report['device']} · clips: {report['clips']} · seeds: {report['seeds']} · perturbation scale: "
             f"{report['perturb_scale']} · date: {report['date']}", f"checkpoint: `{report.get('checkpoint')}`", "",
             "| method | skill | SR | clip SR | E_op [cm] | E_or [deg] | E_h [cm] | contact acc. | rollouts |", "|---|---|---|---|---|---|---|---|---|"]
    for m, r in report["methods"].items():
        for s, v in r["per_skill"].items():
            ca = f"{100 * v['contact_acc']:.1f}%" if "contact_acc" in v else "–"
            lines.append(f"| {m} | {s} | {100 * v['sr']:.1f}% | {100 * v['clip_sr']:.1f}% | {v['e_op_cm']:.2f} | {v['e_or_deg']:.2f} | "
                         f"{v['e_h_cm']:.2f} | {ca} | {v['rollouts']} |")
    lines += ["", "Definitions: " + "; ".join(f"{k}: {v}" for k, v in report["definitions"].items()), ""]
    return "\n".join(lines)


def write_report(report: dict, json_path: str) -> None:
    from .assets.atomic import atomic_write_text  # noqa: PLC0415

    atomic_write_text(json_path, json.dumps(report, indent=1) + "\n")
    md = markdown(report)
    atomic_write_text(os.path.splitext(json_path)[0] + ".md", md)
    print(md, flush=True)


def main(argv: list[str] | None = None) -> int:
    p = ArgumentParser(prog="python -m hot_warp.eval", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default=None, help="model_<it>.pt from a hot_warp.train run")
    p.add_argument("--data", required=True, help="test dataset dir (clips.npz + manifest.json)")
    p.add_argument("--skills", default="", help="comma-separated skills to evaluate (default: all)")
    p.add_argument("--seeds", type=int, default=3, help="rollouts per clip (default: %(default)s)")
    p.add_argument("--num-envs", type=int, default=256, help="parallel worlds (default: %(default)s)")
    p.add_argument("--device", default=None, help="cpu or cuda (default: the run's)")
    p.add_argument("--perturb-scale", type=float, default=0.3, help="initial-state perturbation scale (default: %(default)s)")
    p.add_argument("--open-loop-only", action="store_true", help="evaluate only the Open-Loop baseline")
    p.add_argument("--hand", default=None, help="hand (default: the dataset manifest's; must match it and the checkpoint's run)")
    p.add_argument("--object", default=None, help="object (default: the dataset manifest's; must match it and the checkpoint's run)")
    p.add_argument("--wrist-velocity-target", action="store_true",
                   help="with --open-loop-only: the wrist drive damps towards the reference's velocity (ActionConfig.wrist_velocity_target)")
    p.add_argument("--json", default=None, help="write the report here (+ a markdown twin)")
    args = p.parse_args(argv)
    from .train import dataset_assets, load_split, read_run_config, select_skills  # noqa: PLC0415

    if args.seeds < 1 or args.num_envs < 1:
        raise UserError(f"--seeds and --num-envs must be >= 1 (got {args.seeds}, {args.num_envs})")
    if not args.open_loop_only:  # the checkpoint and its run first: they fix hand and object
        if not args.checkpoint:
            raise UserError("give --checkpoint (or --open-loop-only)")
        if args.wrist_velocity_target:
            raise UserError("--wrist-velocity-target is for --open-loop-only; a checkpoint's evaluation uses its run's setting")
        require_file(args.checkpoint, "checkpoint", "--checkpoint")
        load_checkpoint(args.checkpoint, map_location="cpu")  # a bad checkpoint is named before any env is built
        run_dir = os.path.dirname(os.path.abspath(args.checkpoint))
        run_env = read_run_config(run_dir)["env"]
        for flag, given, kept in (("--hand", args.hand, run_env.get("hand")), ("--object", args.object, run_env.get("obj"))):
            if given is not None and given != kept:
                raise UserError(f"{flag} {given}: the checkpoint's run ({run_dir}/config.json) is for '{kept}'")
    if not os.path.isdir(args.data):
        raise UserError(f"--data {args.data}: no such dataset folder")
    ds = load_split(args.data, "test") or load_split(args.data, "train")
    if ds is None:
        raise UserError(f"--data {args.data}: no clip dataset (clips.npz + manifest.json, or test/ or train/ holding them)")
    if args.open_loop_only:
        hand, obj = dataset_assets(ds, args.data, args.hand, args.object)
    else:
        cfg_path = os.path.join(run_dir, "config.json")
        dataset_assets(ds, args.data, run_env.get("hand"), run_env.get("obj"), given=(cfg_path, cfg_path))
    ds = select_skills(ds, [s for s in args.skills.split(",") if s])
    if args.open_loop_only:
        import warp as wp  # noqa: PLC0415

        cfg = EnvConfig(hand=hand, obj=obj, device=args.device or ("cuda" if wp.is_cuda_available() else "cpu"))
        cfg.action.wrist_velocity_target = args.wrist_velocity_target
        env = make_eval_env(cfg, ds, min(args.num_envs, len(ds.clip_start) * args.seeds), args.perturb_scale)
        report = report_dict(env, evaluate(env, None, args.seeds, methods=("open_loop",)), ds, args.seeds, None, args.perturb_scale)
    else:
        report = evaluate_checkpoint(args.checkpoint, ds, args.seeds, args.device, args.num_envs, args.perturb_scale)
    if args.json:
        write_report(report, args.json)
    else:
        print(markdown(report))
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
