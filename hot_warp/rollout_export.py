"""A simulated rollout (hand + object) as time-sampled USD, to scrub in any USD viewer (CLI: ``hot_warp.export``).

The stage is written by Newton's ``ViewerUSD`` (one time sample per policy step, 60 fps); with ``ghost`` the
reference's hand keypoints and object keypoints are added as point instancers so the tracked and the demonstrated
motion can be compared frame by frame. The rollout is the one ``hot_warp.render`` draws (``hot_warp.playback``): from
the clip's first frame, unperturbed, and a failed rollout goes on unreset.
"""

from __future__ import annotations

import os

import numpy as np

import warp as wp
from newton.viewer import ViewerUSD

from .playback import play
from .progress import progress
from .rotations import quat_to_matrix


def export_rollout(env, clip: int, out: str, policy=None, ghost: bool = True) -> int:
    """Roll out ``clip`` from frame 0 in world 0 of ``env`` (a :func:`~hot_warp.playback.playback_env`) and write
    ``out``; return the number of frames. The stage is written to ``out + ".tmp.usda"`` first: a failure leaves
    nothing behind."""
    tmp = out + ".tmp.usda"
    if os.path.exists(tmp):
        os.unlink(tmp)
    try:
        n_frames = _write_stage(env, clip, tmp, policy, ghost)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    os.replace(tmp, out)
    return n_frames


def _write_stage(env, clip: int, path: str, policy, ghost: bool) -> int:
    n_frames = int(env.ref.host["clip_len"][clip]) - 1  # the playback env's padded last frame is not played
    start = int(env.ref.host["clip_start"][clip])
    viewer = ViewerUSD(path, fps=env.fps, up_axis="Z", num_frames=n_frames)
    viewer.set_model(env.model)
    kp_ref = env.ref.host["hand_keypoints"]
    obj_kp = env.obj_kp_host
    for t, _ in progress(play(env, clip, policy), total=n_frames, desc="export", unit="frame"):
        viewer.begin_frame(t / env.fps)
        viewer.log_state(env.state_0)
        if ghost:
            f = start + t
            viewer.log_points("/reference/hand_keypoints", wp.array(kp_ref[f].astype(np.float32), dtype=wp.vec3),
                              0.006, wp.array(np.tile([0.2, 0.8, 0.2], (len(kp_ref[f]), 1)).astype(np.float32), dtype=wp.vec3))
            r = quat_to_matrix(env.ref.host["obj_quat"][f])
            okp = env.ref.host["obj_pos"][f] + obj_kp @ r.T
            viewer.log_points("/reference/object_keypoints", wp.array(okp.astype(np.float32), dtype=wp.vec3),
                              0.004, wp.array(np.tile([0.9, 0.5, 0.1], (len(okp), 1)).astype(np.float32), dtype=wp.vec3))
        viewer.end_frame()
    viewer.close()
    return n_frames
