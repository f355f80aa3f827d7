"""Render a rollout as a video: the simulated hand and object, the reference as a translucent green ghost.

Usage:
    python -m hot_warp.render --checkpoint runs/RUN/model_300.pt --data DATA --clip 0 --out rollout.mp4
    python -m hot_warp.render --checkpoint runs/RUN/model_300.pt --data DATA --clip 0 --side-by-side --out hot_vs_ol.mp4
    python -m hot_warp.render --open-loop --data DATA --clip 0 --skills grasp --out ol.gif
    python -m hot_warp.render --clips DATA/test --clip 3 --out clip3.gif        # HOP clips alone (kinematic playback)

The env (``hot_warp.env.TrackingEnv``, one world, the checkpoint's run configuration) plays the clip from its first
frame (``--seed``/``--perturb-scale`` draw the initial-state perturbation, none by default) with the checkpoint's
mean action, or Open-Loop; every frame shows the skill, the frame, whether it succeeds by the eval's rule
(``hot_warp.eval``; after a failure the rollout goes on, unreset, and its frames count as failed) and E_op / E_h.
``--side-by-side`` puts HOT and Open-Loop of the same clip and seed next to each other. The camera is fixed for
the clip, framing the paths of the object and the hand. Frames are drawn by MuJoCo's offscreen renderer through EGL: no display is
needed (Mesa's software EGL on a CPU machine; ``MUJOCO_GL=osmesa`` is the other headless choice). ``.mp4`` or
``.gif`` by the ``--out`` suffix; ``--stride``/``--frames``/``--width`` keep a gif small. Needs the ``render``
extra (``pip install -e '.[render]'``; ``make venv`` installs it).
"""

from __future__ import annotations

import argparse
import os
import sys

from .cli import ArgumentParser, UserError, run_cli
from .playback import add_asset_flags, add_source_flags, first_frames, load_policy, playback_env, playback_setup, record, reference_trajectory
from .rendering import render_video, scene_model


def _parser() -> ArgumentParser:
    p = ArgumentParser(prog="python -m hot_warp.render", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = add_source_flags(p)
    src.add_argument("--clips", default=None, help="a HOP clip dataset folder to play kinematically (no simulation, no ghost)")
    p.add_argument("--data", default=None, help="clip dataset folder for --checkpoint / --open-loop (its test split if it has one)")
    p.add_argument("--clip", type=int, default=0, help="clip index (after --skills) (default: %(default)s)")
    p.add_argument("--skills", default="", help="comma-separated skills to pick clips from (default: all)")
    p.add_argument("--side-by-side", action="store_true", help="with --checkpoint: HOT and Open-Loop of the same clip and seed")
    p.add_argument("--out", required=True, help="output .mp4 or .gif")
    p.add_argument("--width", type=int, default=640, help="picture width [px] (default: %(default)s; side by side: each)")
    p.add_argument("--height", type=int, default=480, help="picture height [px] (default: %(default)s)")
    p.add_argument("--frames", type=int, default=None, help="play only the clip's first N frames (default: all)")
    p.add_argument("--stride", type=int, default=1, help="keep every k-th frame; the video's fps is the clip's / k, so it "
                   "still plays in real time (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="reset seed: the initial-state perturbation draw (default: %(default)s)")
    p.add_argument("--perturb-scale", type=float, default=0.0, help="initial-state perturbation, as the eval's (0.3 there) "
                   "(default: %(default)s: the clip's first frame exactly)")
    p.add_argument("--azimuth", type=float, default=None, help="camera azimuth [deg] (default: side-on to the hand's approach)")
    p.add_argument("--no-ghost", action="store_true", help="do not draw the reference")
    add_asset_flags(p)
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)

    if not args.out.lower().endswith((".mp4", ".gif")):
        raise UserError(f"--out {args.out}: expected a .mp4 or .gif path")
    if args.width < 16 or args.height < 16 or args.stride < 1 or (args.frames is not None and args.frames < 2):
        raise UserError("--width/--height must be >= 16, --stride >= 1 and --frames >= 2")
    if args.side_by_side and not args.checkpoint:
        raise UserError("--side-by-side compares a checkpoint's rollout with Open-Loop: give --checkpoint")
    data = args.clips if args.clips else args.data
    if not data:
        raise UserError("give --data (the clips to play) with --checkpoint or --open-loop")
    skills = [s for s in args.skills.split(",") if s]
    cfg, ds = playback_setup(data, args.checkpoint, args.hand, args.object, skills)
    if not 0 <= args.clip < len(ds.clip_start):
        raise UserError(f"--clip {args.clip} out of range (the dataset has {len(ds.clip_start)} clips{' of ' + ', '.join(skills) if skills else ''})")
    ds = ds.subset([args.clip])
    if args.frames is not None and args.frames < int(ds.clip_len[0]):
        ds = first_frames(ds, args.frames)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    if args.clips:
        model, bodies, coords = scene_model(cfg.hand, cfg.obj, args.device)
        trajs = [reference_trajectory(model, bodies, coords, ds, 0, fps=int(ds.manifest.get("fps", 60)))]
        ghost = False
    else:
        env = playback_env(cfg, ds, [0], device=args.device, perturb_scale=args.perturb_scale)
        model, bodies = env.model, env.bodies_per_world
        policy = load_policy(args.checkpoint, env) if args.checkpoint else None
        trajs = [record(env, 0, policy, seed=args.seed, termination=cfg.termination, progress_desc="HOT" if policy else "Open-Loop")]
        if args.side_by_side:
            trajs.append(record(env, 0, None, seed=args.seed, termination=cfg.termination, progress_desc="Open-Loop"))
        ghost = not args.no_ghost
    n, w, h = render_video(trajs, model, bodies, args.out, args.width, args.height, args.stride, ghost, args.azimuth)
    summary = ", ".join(f"{t.method}: {100 * t.success.mean():.0f}% frames succeed" + (f", failed at frame {t.failed_at}" if t.failed_at is not None else "")
                        for t in trajs if t.method != "reference")
    print(f"wrote {args.out} ({n} frames, {w}x{h} px, {trajs[0].fps / args.stride:g} fps){'; ' + summary if summary else ''}")
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
