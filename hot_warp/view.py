"""A live browser view of eval worlds: Newton's ViewerViser serves the simulated hands and objects over WebGL.

Usage:
    python -m hot_warp.view --checkpoint runs/RUN/model_300.pt --data DATA --num-envs 16      # open http://localhost:8080
    python -m hot_warp.view --open-loop --data DATA --skills grasp --num-envs 4 --port 8090 --seconds 120

The worlds play the dataset's clips (test split if it has one) from their first frame, ``--num-envs`` at a time,
side by side in a grid, with the checkpoint's mean action or Open-Loop, at up to real time (the clip's 60 fps);
then the next clips. The reference's hand keypoints show as green points, its object keypoints as orange ones.
A failed rollout is not reset (the object is seen falling); the panel lists each world's clip, skill and whether
its frame succeeds by the eval's rule. Pause/Step in the panel; ``--seconds`` ends the view (default: run until
interrupted). Needs the ``view`` extra (``pip install -e '.[view]'``: viser; ``make venv`` installs it).
The server binds ``--host`` (default 127.0.0.1, this machine only; 0.0.0.0 serves other machines).
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np
import torch
import warp as wp

from .cli import ArgumentParser, UserError, run_cli
from .evaluation import env_obs
from .playback import add_asset_flags, add_source_flags, load_policy, playback_env, playback_setup
from .rotations import quat_to_matrix

HAND_POINTS_RGB = (0.1, 0.85, 0.25)
OBJECT_POINTS_RGB = (0.95, 0.55, 0.1)


def _parser() -> ArgumentParser:
    p = ArgumentParser(prog="python -m hot_warp.view", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_source_flags(p)
    p.add_argument("--data", required=True, help="clip dataset folder (its test split if it has one)")
    p.add_argument("--skills", default="", help="comma-separated skills to show (default: all)")
    p.add_argument("--num-envs", type=int, default=16, help="worlds shown at once (default: %(default)s)")
    p.add_argument("--spacing", type=float, default=0.6, help="distance between worlds in the grid [m] (default: %(default)s)")
    p.add_argument("--perturb-scale", type=float, default=0.0, help="initial-state perturbation, as the eval's (0.3 there) "
                   "(default: %(default)s)")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default: %(default)s)")
    p.add_argument("--port", type=int, default=8080, help="port (default: %(default)s)")
    p.add_argument("--seconds", type=float, default=0.0, help="stop after this long [s] (default: 0 = until interrupted)")
    p.add_argument("--no-ghost", action="store_true", help="do not show the reference's keypoints")
    add_asset_flags(p)
    return p


def _camera(viewer, centre: np.ndarray, extent: float) -> None:
    """Point the browser's camera at ``centre`` from the front-left, far enough to see ``extent`` [m]."""
    direction = np.array([1.0, 1.0, -0.8]) / np.linalg.norm([1.0, 1.0, -0.8])
    pos = centre - direction * max(0.5, 1.6 * extent)
    viewer.set_camera(wp.vec3(*pos.astype(float)), pitch=math.degrees(math.asin(direction[2])),
                      yaw=math.degrees(math.atan2(direction[1], direction[0])))


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.num_envs < 1 or args.spacing <= 0 or args.seconds < 0:
        raise UserError("--num-envs must be >= 1, --spacing > 0 and --seconds >= 0")
    cfg, ds = playback_setup(args.data, args.checkpoint, args.hand, args.object, [s for s in args.skills.split(",") if s])
    try:
        from newton.viewer import ViewerViser  # noqa: PLC0415  (viser: optional, the view extra)

        ViewerViser._get_viser()
    except ImportError as e:
        raise UserError(f"{e} (pip install -e '.[view]')") from None
    n_clips = len(ds.clip_start)
    n = min(args.num_envs, n_clips)
    viewer = None
    deadline = time.monotonic() + args.seconds if args.seconds else math.inf
    try:
        env = playback_env(cfg, ds, range(n_clips), device=args.device, perturb_scale=args.perturb_scale, num_envs=n, same_length=True)
        policy = load_policy(args.checkpoint, env) if args.checkpoint else None
        viewer = ViewerViser(host=args.host, port=args.port, verbose=False, label="hot_warp view")
        viewer.set_model(env.model)
        viewer.set_world_offsets((args.spacing, args.spacing, 0.0))
        offsets = viewer.world_offsets.numpy()[:n]
        status = viewer.server.gui.add_markdown("starting ...")
        first = 0
        shown = False
        while viewer.is_running() and time.monotonic() < deadline:
            clips = np.array([(first + w) % n_clips for w in range(n)], dtype=np.int32)
            env.reset(clips=clips, frames=0)
            if not shown:
                obj = env.state_0.body_q.numpy().reshape(n, env.bodies_per_world, 7)[:, -1, :3] + offsets
                _camera(viewer, obj.mean(axis=0), float(np.ptp(obj, axis=0).max()) + 0.3)
            steps = int(ds.clip_len[clips].max()) - 1
            names = [f"clip {c} ({ds.manifest['skills'][int(ds.skill_id[c])]})" for c in clips]
            ok = np.ones(n, dtype=bool)
            t = 0
            while t < steps and viewer.is_running() and time.monotonic() < deadline:
                tick = time.monotonic()
                _log(viewer, env, clips, offsets, t, ghost=not args.no_ghost)
                if not shown:
                    print(f"view: {viewer.url} ({n} worlds, {n_clips} clips; Ctrl-C ends)", flush=True)
                    shown = True
                if viewer.should_step():
                    with torch.inference_mode():
                        actions = policy(env_obs(env)) if policy is not None else None
                    _, _, _, info = env.step(actions, open_loop=policy is None)
                    ok &= info["frame_success"].cpu().numpy().astype(bool)
                    t += 1
                    status.content = f"**frame {t + 1}/{steps + 1}**\n\n" + "\n\n".join(
                        f"world {w}: {names[w]}: {'tracking' if ok[w] else 'off the reference'}" for w in range(n))
                time.sleep(max(0.0, 1.0 / env.fps - (time.monotonic() - tick)))
            first = (first + n) % n_clips
    except KeyboardInterrupt:
        pass
    finally:
        if viewer is not None:
            viewer.close()
    return 0


def _log(viewer, env, clips: np.ndarray, offsets: np.ndarray, t: int, ghost: bool) -> None:
    """Frame ``t`` of the view: the env's state and, with ``ghost``, the reference keypoints of every world's clip
    (``clips``, env clip indices) shifted by the viewer's world ``offsets`` [N, 3]."""
    viewer.begin_frame(t / env.fps)
    viewer.log_state(env.state_0)
    if ghost:
        host = env.ref.host
        frames = host["clip_start"][clips] + np.minimum(t, host["clip_len"][clips] - 1)
        kp = host["hand_keypoints"][frames] + offsets[:, None, :]
        r = quat_to_matrix(host["obj_quat"][frames])  # [N, 3, 3]
        okp = host["obj_pos"][frames][:, None, :] + np.einsum("kj,nij->nki", env.obj_kp_host, r) + offsets[:, None, :]
        viewer.log_points("/reference/hand_keypoints", wp.array(kp.reshape(-1, 3).astype(np.float32), dtype=wp.vec3), 0.005,
                          HAND_POINTS_RGB)
        viewer.log_points("/reference/object_keypoints", wp.array(okp.reshape(-1, 3).astype(np.float32), dtype=wp.vec3), 0.004,
                          OBJECT_POINTS_RGB)
    viewer.end_frame()


if __name__ == "__main__":
    sys.exit(run_cli(main))
