"""Open-Loop wrist error of a hand moving at a steady speed, with and without ActionConfig.wrist_velocity_target
(session 15: at 1.5 m/s the position-only drive lags 4.2 cm, the velocity target leads by 1.8 cm, CPU).

Usage: python bench/diag/wrist_lag_probe.py [--speed 1.5] [--device cpu]
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))
from hot_warp.assets.hand_spec import keypoint_positions  # noqa: E402
from hot_warp.assets.library import load_hand_spec  # noqa: E402
from hot_warp.config import EnvConfig  # noqa: E402
from hot_warp.env import TrackingEnv  # noqa: E402
from tests.envutil import hover_clips  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--speed", type=float, default=1.5, help="wrist speed along x [m/s] (default: %(default)s)")
    p.add_argument("--device", default="cpu")
    args = p.parse_args()
    spec = load_hand_spec("mano")
    clips = hover_clips(frames=40, num_clips=1)
    wp_ = clips["wrist_pos"].astype(np.float64)
    wp_[:, 0] = -0.35 + args.speed / 60.0 * np.arange(40)
    wp_[:, 1] = 0.3  # beside the object
    clips["wrist_pos"] = wp_.astype(np.float32)
    clips["hand_keypoints"] = keypoint_positions(spec, wp_, clips["wrist_quat"].astype(np.float64), clips["finger_q"].astype(np.float64)).astype(np.float32)
    for on in (False, True):
        cfg = EnvConfig(num_envs=1, device=args.device, perturb_scale=0.0)
        cfg.action.wrist_velocity_target = on
        env = TrackingEnv(cfg, clips)
        env.reset(clips=0, frames=0)
        for t in range(20):
            env.step(open_loop=True)
        x = float(env.state_0.joint_q.numpy()[0])
        print(f"wrist_velocity_target={on}: wrist x minus reference after 20 steps {100 * (x - wp_[20, 0]):+.2f} cm")


if __name__ == "__main__":
    main()
