"""Does a clip's command still track when a rollout starts mid-clip, as training's episodes do? (CPU or CUDA)

    python bench/diag/rsi_open_loop.py DATA_SPLIT [DATA_SPLIT ...] [--skills rotate] [--clips 20] [--every 10]
        [--horizon 60] [--seeds 2] [--perturb-scale 0.3] [--checkpoint CKPT] [--json OUT]

Training starts each episode at a random frame in the reference state (reference state initialisation) and runs it
for at most ``episode_length`` (60) steps; the eval starts every clip at frame 0 and runs it to the end. A command
that ``hot_warp.refine`` searched from frame 0 was searched for the states its own rollout reaches, not for the
reference state at frame t, so Open-Loop on a refined clip may track from frame 0 and not from mid-clip starts, and a
residual policy trained from those starts would learn around a command that does not work there. This probe rolls
Open-Loop out from every ``--every``-th frame of each clip for ``--horizon`` steps (``hot_warp.evaluation.rollout`` with
start frames; the eval's frame-success and failure rules, docs/metrics.md) on each dataset given, and prints SR per
start-frame bucket: give an original dataset and its refined copy to see where the refined command helps. With
``--checkpoint`` the env takes that run's settings and the policy (mean action) is rolled out beside Open-Loop.
"""

import argparse
import json
import os
import sys

import numpy as np
import warp as wp

from hot_warp.config import EnvConfig, from_dict
from hot_warp.evaluation import load_policy, make_eval_env, rollout
from hot_warp.runs import load_split, select_skills


def probe(data: str, skills: list[str], n_clips: int, every: int, horizon: int, seeds: int, perturb_scale: float,
          device: str, checkpoint: str | None = None) -> list[dict]:
    ds = load_split(data, "test") or load_split(data, "train")
    if ds is None:
        raise SystemExit(f"error: {data}: no clip dataset (clips.npz + manifest.json)")
    ds = select_skills(ds, skills)
    clip_ids = list(range(min(n_clips, len(ds.clip_start))))
    starts = list(range(0, int(np.max(ds.clip_len)) - 1, every))
    man = ds.manifest
    if checkpoint:
        with open(os.path.join(os.path.dirname(os.path.abspath(checkpoint)), "config.json")) as f:
            env_cfg = from_dict(EnvConfig, json.load(f)["env"])
        env_cfg.device = device
    else:
        env_cfg = EnvConfig(hand=man["hand"], obj=man["object"], device=device)
    env = make_eval_env(env_cfg, ds, 256, perturb_scale)
    methods = [("open_loop", None)] + ([("hot", load_policy(checkpoint, env)[0])] if checkpoint else [])
    label = os.path.basename(os.path.normpath(data))
    return [dict(summarise(rollout(env, clip_ids, seeds, pol, starts, horizon), clip_ids, starts),
                 data=data, method=m, label=f"{label} {m}" if checkpoint else label) for m, pol in methods]


def summarise(per_clip: dict, clip_ids: list[int], starts: list[int]) -> dict:
    rows = {}
    for f in starts:
        rolls = [r for c in clip_ids for r in per_clip[c] if r["start"] == f]
        if rolls:
            frames = sum(r["frames"] for r in rolls)
            rows[f] = {"sr": sum(r["success_frames"] for r in rolls) / max(frames, 1), "rollouts": len(rolls),
                       "e_or_deg": float(np.degrees(np.mean([r["e_or"] for r in rolls])))}
    rolls = [r for c in clip_ids for r in per_clip[c]]
    pooled = sum(r["success_frames"] for r in rolls) / max(sum(r["frames"] for r in rolls), 1)
    mid = [r for r in rolls if r["start"] > 0]
    pooled_mid = sum(r["success_frames"] for r in mid) / max(sum(r["frames"] for r in mid), 1)
    return {"clips": len(clip_ids), "per_start": rows, "sr_all_starts": pooled, "sr_mid_starts": pooled_mid}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("data", nargs="+", help="dataset split dirs (clips.npz + manifest.json), e.g. original and refined")
    p.add_argument("--skills", default="rotate", help="comma-separated skills (default: %(default)s)")
    p.add_argument("--clips", type=int, default=20, help="first N clips of each dataset (default: %(default)s)")
    p.add_argument("--every", type=int, default=10, help="start-frame spacing (default: %(default)s)")
    p.add_argument("--horizon", type=int, default=60, help="steps per rollout, training's episode length (default: %(default)s)")
    p.add_argument("--seeds", type=int, default=2, help="rollouts per clip and start (default: %(default)s)")
    p.add_argument("--perturb-scale", type=float, default=0.3, help="initial-state perturbation, as the eval's (default: %(default)s)")
    p.add_argument("--device", default=None, help="cpu or cuda (default: cuda when present)")
    p.add_argument("--checkpoint", default=None, help="also roll out this hot_warp.train checkpoint (its run's env settings)")
    p.add_argument("--json", default=None, help="also write the results here")
    a = p.parse_args(argv)
    device = a.device or ("cuda" if wp.is_cuda_available() else "cpu")
    skills = [s for s in a.skills.split(",") if s]
    res = [r for d in a.data for r in probe(d, skills, a.clips, a.every, a.horizon, a.seeds, a.perturb_scale, device, a.checkpoint)]
    if len({r["label"] for r in res}) < len(res):  # same folder names (e.g. three train/ splits): show the paths
        for r in res:
            r["label"] = r["data"] + (f" {r['method']}" if a.checkpoint else "")
    starts = sorted({f for r in res for f in r["per_start"]})
    print(f"SR (E_or) by start frame ({a.horizon}-step rollouts, {a.seeds} seeds, device {device})")
    print("| start | " + " | ".join(r["label"] for r in res) + " |")
    print("|---" * (len(res) + 1) + "|")
    for f in starts:
        cells = [f"{r['per_start'][f]['sr']:.1%} ({r['per_start'][f]['e_or_deg']:.1f}°)" if f in r["per_start"] else "–" for r in res]
        print(f"| {f} | " + " | ".join(cells) + " |")
    print("| all starts | " + " | ".join(f"{r['sr_all_starts']:.1%}" for r in res) + " |")
    print("| starts > 0 | " + " | ".join(f"{r['sr_mid_starts']:.1%}" for r in res) + " |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"device": device, "horizon": a.horizon, "every": a.every, "seeds": a.seeds, "results": res}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
