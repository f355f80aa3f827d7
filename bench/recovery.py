"""Closed-loop recovery after a drop: task completion with and without recovery, per push strength (issue 40 item 3).

Usage:
    python -m hot_warp.hop synth --compositions grasp-move-place --clips 64 --grasps hop/data/grasps_mano_bottle --out data/gmp
    python bench/recovery.py --data data/gmp --checkpoint runs/RUN/model_300.pt --push-scales 0,2,4,6 \\
        --json bench/results/recovery.json
    python bench/recovery.py --data data/gmp --open-loop-only --push-scales 0,4 --device cpu --num-envs 4 --seeds 1

Each push scale S (the JSON and markdown are rewritten after each) runs :func:`hot_warp.recovery.evaluate_recovery` (the eval's ``--recover``): the test clips rolled
out to their ends in the paper protocol's env with pushes up to S × ``PerturbConfig.push_force``, once without and
once with recovery, the same clips and seeds. The JSON holds one record per (push scale, skill), with the device;
the markdown twin a table. The issue's target: completion with recovery at least 20 points above without at a push
scale where without is below 70% (``meets_target``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from hot_warp.assets.atomic import atomic_write_text  # noqa: E402
from hot_warp.config import EnvConfig  # noqa: E402
from hot_warp.evaluation import checkpoint_config, outcome_lines  # noqa: E402
from hot_warp.recovery import evaluate_recovery, load_grasps  # noqa: E402
from hot_warp.runs import default_device, eval_split, select_skills  # noqa: E402


def run(args, on_scale=None) -> dict:
    """The report over ``args.push_scales``; ``on_scale`` (if given) gets the report so far after each scale."""
    ds = select_skills(eval_split(args.data), [s for s in args.skills.split(",") if s])
    grasps = load_grasps(args.grasps, ds)
    if args.checkpoint:
        # the checkpoint's run env on the clips' object (a multi-object teacher on one of its objects)
        base = lambda: checkpoint_config(args.checkpoint, args.device, (ds.manifest["object"],))  # noqa: E731
    else:
        base = lambda: EnvConfig(hand=ds.manifest["hand"], obj=ds.manifest["object"], device=args.device or default_device())  # noqa: E731
    records = []
    device = None
    for s in (float(x) for x in args.push_scales.split(",")):
        rec = evaluate_recovery(base(), ds, args.seeds, args.num_envs, grasps, args.checkpoint, s, args.max_recoveries)
        device = device or rec["device"]
        for skill, v in rec["per_skill"].items():
            gain = v["completion_recover"] - v["completion"]
            records.append({"push_scale": s, "skill": skill, "method": rec["method"], **v, "gain": gain,
                            "meets_target": bool(v["completion"] < 0.7 and gain >= 0.2), "wall_s": rec["wall_s"]})
        report = {"date": time.strftime("%Y-%m-%d"), "device": device, "data": args.data, "checkpoint": args.checkpoint,
                  "seeds": args.seeds, "max_recoveries": args.max_recoveries, "definition": rec["definition"], "records": records}
        if on_scale is not None:
            on_scale(report)
    return report


def write(report: dict, path: str) -> str:
    """``report`` as ``path`` (JSON) and its markdown twin; the markdown."""
    atomic_write_text(path, json.dumps(report, indent=1) + "\n")
    md = markdown(report)
    atomic_write_text(os.path.splitext(path)[0] + ".md", md)
    return md


def markdown(report: dict) -> str:
    lines = ["# Recovery after a drop: task completion with and without recovery", "",
             f"device: {report['device']} · data: `{report['data']}` · checkpoint: `{report['checkpoint']}` · seeds: {report['seeds']} · "
             f"at most {report['max_recoveries']} recoveries per episode · date: {report['date']}", "",
             "| push scale | skill | method | completion | with recovery | gain [points] | drops | drops with recovery | recoveries | episodes |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in report["records"]:
        lines.append(f"| {r['push_scale']:g} | {r['skill']} | {r['method']} | {100 * r['completion']:.1f}% | {100 * r['completion_recover']:.1f}% | "
                     f"{100 * r['gain']:+.1f} | {r['drops']} | {r['drops_recover']} | {r['recoveries']} | {r['episodes']} |")
    lines += ["", "How the episodes ended (hot_warp.evaluation.OUTCOMES):", ""]
    lines += outcome_lines([(f"scale {r['push_scale']:g}, {r['skill']}", r) for r in report["records"]])
    lines += ["", report["definition"], ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="test clips (a dataset dir with a test split, or the split itself)")
    p.add_argument("--checkpoint", default=None, help="model_<it>.pt of a hot_warp.train run")
    p.add_argument("--open-loop-only", action="store_true", help="the squeezed Open-Loop instead of a policy")
    p.add_argument("--skills", default="", help="comma-separated skills (default: all)")
    p.add_argument("--grasps", default=None, help="the clips' grasp set (default: their manifest's grasp_source)")
    p.add_argument("--push-scales", default="0,2,4,6", help="comma-separated push scales (default: %(default)s)")
    p.add_argument("--max-recoveries", type=int, default=2, help="recoveries per episode (default: %(default)s)")
    p.add_argument("--seeds", type=int, default=3, help="rollouts per clip (default: %(default)s)")
    p.add_argument("--num-envs", type=int, default=256, help="parallel worlds (default: %(default)s)")
    p.add_argument("--device", default=None, help="cpu or cuda (default: the run's, else the best present)")
    p.add_argument("--json", default="bench/results/recovery.json", help="output JSON (+ a markdown twin) (default: %(default)s)")
    args = p.parse_args(argv)
    if not args.checkpoint and not args.open_loop_only:
        p.error("give --checkpoint or --open-loop-only")
    if not args.push_scales.strip():
        p.error("--push-scales: give at least one scale")
    # written after every scale: a run stopped by a time limit keeps the scales it finished
    print(write(run(args, on_scale=lambda r: write(r, args.json)), args.json))
    return 0


if __name__ == "__main__":
    sys.exit(main())
