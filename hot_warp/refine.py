"""Refine a clip dataset's finger PD commands in simulation (a HOP step; not in the paper).

Usage:
    python -m hot_warp.refine DATA --out OUT [--skills rotate] [--samples 32] [--block 10] [--device cpu]

HOP's Rotate clips turn the object by re-grasping it at each keyframe's angle: the PD commands that Open-Loop replays
(``finger_target``) barely turn it, while finger offsets held over short blocks, found by a sampling search, do
(docs/experiments/rotate.md, clip-refinement.md). For every clip of the chosen skills the search
(``hot_warp.refinement``) writes the found offsets into the clip's PD commands, keeping them only where Open-Loop's
replayed cost falls; the reference hand and object are not changed.

On a GPU the batch is thousands of worlds; on 2 CPU cores 32 samples cost about 1–4 min per clip.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import sys

from .cli import ArgumentParser, DocFormatter, output_dir, run_cli
from .config import EnvConfig
from .hop.clips import concat
from .progress import write
from .runs import load_splits, split_back
from .refinement import RefineConfig, refine_dataset


def main(argv=None) -> int:
    p = ArgumentParser(prog="python -m hot_warp.refine", description=__doc__, formatter_class=DocFormatter)
    p.add_argument("data", help="dataset folder: one split (has manifest.json) or a folder with train/ and test/")
    p.add_argument("--out", required=True, help="output folder (same layout as DATA)")
    p.add_argument("--skills", default="rotate", help="comma-separated skills whose clips are refined")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument("--max-worlds", type=int, default=1024, help="worlds per batch (clips x samples)")
    d = RefineConfig()
    helps = {"samples": "candidates per clip and block", "block": "frames each offset is held",
             "sigma": "std of a candidate's step (units of --residual)", "residual": "finger offset at |a| = 1 [rad]",
             "lookahead": "further blocks a candidate also covers", "passes": "sweeps over the blocks",
             "drop_cost": "cost per frame once dropped [deg-equivalent]", "seed": "seed of the candidates",
             "restart_weight": "weight of the cost from the reference state at each block's first frame (RSI; 0: off)",
             "restart_horizon": "frames a restart rollout runs"}
    for f in dataclasses.fields(RefineConfig):
        p.add_argument("--" + f.name.replace("_", "-"), type=type(getattr(d, f.name)), default=getattr(d, f.name),
                       help=helps[f.name])
    a = p.parse_args(argv)
    cfg = RefineConfig(**{f.name: getattr(a, f.name) for f in dataclasses.fields(RefineConfig)})
    try:
        cfg.validate()
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None
    splits, datasets = load_splits(a.data)  # every split is read (and checked) before the first is refined
    skills = [s for s in a.skills.split(",") if s]
    # the splits are refined together (one batch holds clips of every split, so the search's fixed cost, a rollout
    # per block, is paid once); OUT is written as a whole once all are done, and a batch searched before an
    # interruption (a call's time limit) is kept in a hidden folder beside OUT, where the same command run again finds it
    joint = datasets[0] if len(datasets) == 1 else concat(datasets)
    out_abs = os.path.abspath(a.out)
    cache = os.path.join(os.path.dirname(out_abs), f".{os.path.basename(out_abs)}.partial")
    env_cfg = EnvConfig(hand=joint.manifest["hand"], obj=joint.manifest["object"], device=a.device)
    print(f"{a.data}: {len(joint.clip_start)} clips", file=sys.stderr)
    try:
        refined = refine_dataset(joint, env_cfg, cfg, skills, a.max_worlds, log=write, cache=cache)
    except ValueError as e:
        raise SystemExit(f"error: {a.data}: {e}") from None
    with output_dir(a.out) as tmp:
        for (name, _), out in zip(splits, split_back(refined, datasets, ("finger_target",), "refine"), strict=True):
            out.save(os.path.join(tmp, name) if name else tmp)
            acc = [c["refine"]["accepted"] for c in out.manifest["clips"] if "refine" in c]
            print(f"{os.path.join(a.out, name) if name else a.out}: {sum(acc)} of {len(acc)} clips refined")
    shutil.rmtree(cache, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
