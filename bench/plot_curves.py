"""Learning curves (PNG) from a run's TensorBoard scalars.

Usage:
    python bench/plot_curves.py RUN_DIR_OR_EVENTS_DIR --out bench/results/curves_<hand>_<object>_<skill>.png [--title T]
"""

import argparse
import glob
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench.figures import save_png  # noqa: E402

TAGS = ("Train/mean_reward", "/reward/total", "/metrics/frame_success", "/metrics/e_h_cm", "/metrics/e_op_cm", "/curriculum/stage")


def load_scalars(path: str) -> dict:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator  # noqa: PLC0415  (tensorboard: optional, the dev extra)

    files = sorted(glob.glob(os.path.join(path, "**", "events.out.tfevents.*"), recursive=True))
    if not files:
        raise SystemExit(f"error: {path}: no TensorBoard event files")
    out: dict = {}
    for f in files:
        acc = EventAccumulator(f, size_guidance={"scalars": 0})
        acc.Reload()
        for tag in acc.Tags()["scalars"]:
            out.setdefault(tag, {}).update({e.step: e.value for e in acc.Scalars(tag)})
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("path")
    p.add_argument("--out", required=True)
    p.add_argument("--title", default="")
    args = p.parse_args(argv)
    import matplotlib  # noqa: PLC0415  (matplotlib: optional, the dev extra)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415  (matplotlib: optional, the dev extra)

    sc = load_scalars(args.path)
    tags = [t for t in TAGS if t in sc] or sorted(sc)[:4]
    fig, axes = plt.subplots(1, len(tags), figsize=(4 * len(tags), 3.2))
    for ax, tag in zip(axes if len(tags) > 1 else [axes], tags):
        steps = sorted(sc[tag])
        ax.plot(steps, [sc[tag][s] for s in steps])
        ax.set_title(tag.split("/", 1)[-1], fontsize=9)
        ax.set_xlabel("PPO iteration")
        ax.grid(alpha=0.3)
    fig.suptitle(args.title, fontsize=10)
    fig.tight_layout()
    save_png(fig, args.out, dpi=110)
    print(f"wrote {args.out} ({', '.join(tags)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
