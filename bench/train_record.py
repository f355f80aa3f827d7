"""A training record (JSON + markdown) from a run's TensorBoard scalars, for runs whose own train_summary.json was
not written (a call's time guard stopped them) or stayed on the GPU machine.

Usage:
    python bench/train_record.py RUN_OR_EVENTS_DIR --device "NVIDIA H100 80GB HBM3" --label mano_bottle_move \
        [--config RUN/config.json] [--warm-start RUN/warm_start.json] --json bench/results/train_mano_bottle_move.json

Records: iterations logged, env-steps (iterations x envs x steps per env, from the config), PPO wall time
(first to last logged iteration), median and last ``Perf/total_fps`` (env-steps/s including learning), the
first and last training frame success and reward, and the warm start's wall time when given.
"""

import argparse
import datetime
import glob
import json
import os
import statistics
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from plot_curves import load_scalars  # noqa: E402


def _wall(path: str) -> tuple[float, int]:
    """(PPO wall time [s], number of event files): the spans of the ``Perf/total_fps`` events summed per event file.

    A resumed run writes one event file per process; summing per file leaves out the gaps between calls (machine
    staging, env build, warm start) that the span from the first to the last event would count.
    """
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator  # noqa: PLC0415  (tensorboard: optional, the dev extra)

    total, files = 0.0, 0
    for f in glob.glob(os.path.join(path, "**", "events.out.tfevents.*"), recursive=True):
        acc = EventAccumulator(f, size_guidance={"scalars": 0})
        acc.Reload()
        if "Perf/total_fps" in acc.Tags()["scalars"]:
            ev = acc.Scalars("Perf/total_fps")
            total += ev[-1].wall_time - ev[0].wall_time
            files += 1
    return total, files


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("path")
    p.add_argument("--device", required=True, help="the device the run trained on, as a name")
    p.add_argument("--label", required=True, help="<hand>_<object>_<skill>")
    p.add_argument("--config", default=None)
    p.add_argument("--warm-start", default=None)
    p.add_argument("--json", required=True)
    args = p.parse_args(argv)
    sc = load_scalars(args.path)
    if "Perf/total_fps" not in sc:
        raise SystemExit(f"error: {args.path}: no Perf/total_fps scalars (not an rsl-rl training run?)")
    fps = sc["Perf/total_fps"]
    its = sorted(fps)
    rec = {"label": args.label, "device": args.device, "iterations_logged": len(its), "first_iteration": its[0],
           "last_iteration": its[-1], "env_steps_per_s_incl_learning_median": statistics.median(fps.values()),
           "env_steps_per_s_incl_learning_last": fps[its[-1]]}
    wall, files = _wall(args.path)
    rec["ppo_wall_s"], rec["processes"] = round(wall, 1), files
    if args.config:
        with open(args.config) as f:
            cfg = json.load(f)
        envs, steps = cfg["env"]["num_envs"], cfg["preset"]["num_steps_per_env"]
        rec.update(num_envs=envs, steps_per_env=steps, env_steps=len(its) * envs * steps)
    for tag, key in (("/metrics/frame_success", "frame_success"), ("/reward/total", "reward_total")):
        if tag in sc:
            rec[f"{key}_first"], rec[f"{key}_last"] = sc[tag][min(sc[tag])], sc[tag][max(sc[tag])]
    if args.warm_start:
        with open(args.warm_start) as f:
            ws = json.load(f)
        rec["warm_start_wall_s"], rec["warm_start_samples"] = ws.get("wall_s"), ws.get("samples")
    rec["date"] = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    with open(args.json, "w") as f:
        json.dump(rec, f, indent=1)
        f.write("\n")
    with open(os.path.splitext(args.json)[0] + ".md", "w") as f:
        f.write(f"# Training record — {args.label}\n\n`python bench/train_record.py` from the run's TensorBoard scalars.\n\n")
        f.write("| key | value |\n|---|---|\n" + "".join(f"| {k} | {v} |\n" for k, v in rec.items()))
    print(json.dumps(rec, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
