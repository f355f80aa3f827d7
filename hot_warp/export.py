"""Export a simulated rollout (hand + object) as time-sampled USD, to scrub in any USD viewer.

Usage:
    python -m hot_warp.export --checkpoint runs/RUN/model_300.pt --data DATA/test --clip 0 --out rollout.usda
    python -m hot_warp.export --open-loop --hand mano --object bottle --data DATA/test --clip 0 --out ol.usda

The stage is written by Newton's ``ViewerUSD`` (one time sample per policy step, 60 fps); with ``--ghost`` (on
by default) the reference's hand keypoints and object keypoints are added as point instancers so the tracked
and the demonstrated motion can be compared frame by frame. The rollout is the one ``hot_warp.render`` draws
(``hot_warp.playback``): from the clip's first frame, unperturbed, and a failed rollout goes on unreset. The library
function is ``hot_warp.rollout_export.export_rollout``.
"""

from __future__ import annotations

import argparse
import sys

from .cli import ArgumentParser, UserError, run_cli
from .playback import add_asset_flags, add_source_flags, load_policy, playback_env, playback_setup
from .rollout_export import export_rollout


def main(argv: list[str] | None = None) -> int:
    p = ArgumentParser(prog="python -m hot_warp.export", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_source_flags(p)
    p.add_argument("--data", required=True, help="clip dataset dir")
    p.add_argument("--clip", type=int, default=0, help="clip index (default: %(default)s)")
    p.add_argument("--out", required=True, help="output .usda")
    add_asset_flags(p)
    p.add_argument("--no-ghost", action="store_true", help="do not add the reference as points")
    args = p.parse_args(argv)
    if not args.out.endswith((".usda", ".usd")):
        raise UserError(f"--out {args.out}: expected a .usda or .usd path (the stage is written as text)")
    cfg, ds = playback_setup(args.data, args.checkpoint, args.hand, args.object)
    if not 0 <= args.clip < len(ds.clip_start):
        raise UserError(f"--clip {args.clip} out of range (dataset has {len(ds.clip_start)} clips)")
    env = playback_env(cfg, ds, [args.clip], device=args.device)
    policy = load_policy(args.checkpoint, env) if args.checkpoint else None
    n = export_rollout(env, 0, args.out, policy, ghost=not args.no_ghost)
    print(f"wrote {args.out} ({n} frames at {env.fps} fps)")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
