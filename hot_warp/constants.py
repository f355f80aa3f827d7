"""Conventions shared by every part of hot_warp.

* World frame: z-up, metres, seconds, radians internally; metrics are reported in cm and degrees.
* Quaternions are **xyzw** (Warp/Newton order) everywhere: in clips, grasp sets, kernels and metadata.
* Clips are sampled at 60 fps; physics runs at 120 Hz (2 substeps per policy step).
"""

import os

QUAT_ORDER = "xyzw"
CLIP_FPS = 60
PHYSICS_HZ = 120
SUBSTEPS = PHYSICS_HZ // CLIP_FPS
GRAVITY = (0.0, 0.0, -9.81)
WRIST_ACTIONS = 6
"""The wrist's share of an action (3 translation + 3 rotation components); the finger actions follow it."""
WRIST_ARMATURE = 0.01
"""Armature of the wrist's three rotational DoFs [kg·m²] in every simulation of a hand (tracking env, hold test):
without it a turning wrist spins a held object out of the grip at 120 Hz (docs/design.md, "Wrist armature")."""
MUJOCO_JACOBIAN = "sparse"
"""MuJoCo constraint-Jacobian layout in every simulation of a hand (tracking env, hold test). MuJoCo-Warp's ``auto``
is dense at 32 DoF or fewer, which put Allegro (28 with the object) alone on the dense path, whose elliptic-cone
Hessian kernel loops over every detected contact of every world for each DoF pair at every solver iteration: on CPU
Allegro's solve took 2.3× the sparse one's time at the 0.01 m gap, 8.6× at 0.1 m (docs/experiments/allegro-physics.md)."""

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ASSETS_DIR = os.environ.get("HOT_WARP_ASSETS", os.path.join(REPO_ROOT, "assets_usd"))

MANO_KEYPOINT_NAMES = (
    "wrist",
    "index1", "index2", "index3",
    "middle1", "middle2", "middle3",
    "pinky1", "pinky2", "pinky3",
    "ring1", "ring2", "ring3",
    "thumb1", "thumb2", "thumb3",
    "index_tip", "middle_tip", "pinky_tip", "ring_tip", "thumb_tip",
)
"""The 21 MANO keypoints in MANO's joint order (wrist, 15 joints index/middle/pinky/ring/thumb, 5 tips)."""
