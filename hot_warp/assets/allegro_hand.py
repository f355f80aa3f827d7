"""The Wonik Robotics Allegro Hand v4 (right) as a :class:`~hot_warp.assets.hand_spec.HandSpec`.

16 finger DoF (4 fingers × 4 revolute joints; no little finger) plus hot_warp's 6-DoF wrist = 22 DoF.
Finger DoF are named and ordered as on the real hand's command vector: ``joint_0``–``joint_3`` index,
``joint_4``–``joint_7`` middle, ``joint_8``–``joint_11`` ring, ``joint_12``–``joint_15`` thumb.

Sources (dimensions in metres, limits in radians, taken as published):

* Kinematics, joint axes and limits: Wonik Robotics / SimLab ``allegro_hand_description_right.urdf``
  (Allegro Hand v4, BSD-2-Clause; also in ``allegro_hand_ros``), identical to the MuJoCo Menagerie
  ``wonik_allegro/right_hand.xml`` derived from it: finger bases at y = ±43.5 mm (index/ring, rolled ∓5°)
  and 0 (middle), link lengths 16.4 / 54.0 / 38.4 / 26.7 mm (+ 12 mm tip sphere), thumb base at
  (-18.2, 19.333, -45.987) mm with links 17.7 / 51.4 / 42.3 mm; joint_0 [-0.47, 0.47], joint_1
  [-0.196, 1.61], joint_2 [-0.174, 1.709], joint_3 [-0.227, 1.618], joint_12 [0.263, 1.396], joint_13
  [-0.105, 1.163], joint_14 [-0.189, 1.644], joint_15 [-0.162, 1.719] (same limits for every finger).
* Colliders: the URDF/Menagerie collision boxes (links 19.6 × 27.5 mm; palm 40.8 × 113 × 95 mm), the
  12 mm-radius fingertip spheres as short capsules.
* Mass: 1.08 kg for the hand (Wonik Allegro Hand v4 datasheet). HandSpec has one collider density, so
  :data:`DENSITY` is chosen to give that total (the URDF's per-link masses, 0.4154 kg palm, cannot be
  represented separately).
* Gains: the Isaac Lab / IsaacGymEnvs Allegro configuration (stiffness 3 N·m/rad, damping 0.1 N·m·s/rad,
  effort 0.5 N·m) with the thumb's opposition and flexion joints at 0.7 N·m, armature 0.01 kg·m².

Frames: the manufacturer's palm frame has z towards the fingers, y towards the index/thumb side and x
palmar. hot_warp's convention (see :mod:`hot_warp.assets.hand_spec`) is x towards the fingers, y towards
the thumb, z dorsal, so every link frame is the URDF link frame rotated by :data:`URDF_TO_HAND` (joint angles
and their signs are unchanged: positive flexion curls the fingers towards the palm). The root origin is the
hand's mounting flange centre, 95 mm below the URDF ``palm_link`` origin (the v4 URDF's ``hand_root``).
"""

from __future__ import annotations

import numpy as np

from .hand_spec import Box, Capsule, DofSpec, HandSpec
from .import_hand import LinkDesc, reframe_links, table_spec

URDF_TO_HAND = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
"""Columns: hot_warp's x (fingers), y (thumb side), z (dorsal) axes in the URDF link frame."""
ROOT_OFFSET = (0.0, 0.0, -0.095)
"""The root origin (mounting flange centre) in the URDF ``palm_link`` frame [m]."""
TOTAL_MASS = 1.08
"""Hand mass [kg] (Wonik Allegro Hand v4 datasheet)."""
KE, KD = 3.0, 0.1
"""PD stiffness [N·m/rad] and damping [N·m·s/rad] of every finger joint (Isaac Lab Allegro config)."""
EFFORT = 0.5
"""Effort limit [N·m] of the finger joints (Isaac Lab); the thumb's joints 12, 14, 15 get :data:`THUMB_EFFORT`."""
THUMB_EFFORT = 0.7
ARMATURE = 1e-2
"""Joint armature [kg·m²]."""
TIP_RADIUS = 0.012
"""Fingertip sphere radius [m]."""

# half sizes [m] of the finger link boxes (x: palmar-dorsal, y: lateral) in the URDF link frame
_HX, _HY = 0.0098, 0.01375
FINGER_LENGTHS = (0.0164, 0.054, 0.0384, 0.0267)
"""Base, proximal, medial, distal link lengths [m] (joint_0→1→2→3→tip-sphere centre)."""
THUMB_LENGTHS = (0.0177, 0.0514, 0.0423)
"""Thumb proximal, medial, distal lengths [m] (joint_13→14→15→tip-sphere centre)."""
FINGER_LIMITS = ((-0.47, 0.47), (-0.196, 1.61), (-0.174, 1.709), (-0.227, 1.618))
THUMB_LIMITS = ((0.263, 1.396), (-0.105, 1.163), (-0.189, 1.644), (-0.162, 1.719))
# finger base frames in palm_link: (name, xyz, quat xyzw)
FINGER_BASES = (
    ("index", (0.0, 0.0435, -0.001542), (-0.0436194, 0.0, 0.0, 0.999048)),
    ("middle", (0.0, 0.0, 0.0007), (0.0, 0.0, 0.0, 1.0)),
    ("ring", (0.0, -0.0435, -0.001542), (0.0436194, 0.0, 0.0, 0.999048)),
)
THUMB_BASE = ((-0.0182, 0.019333, -0.045987), (-0.521334, -0.521334, -0.477714, 0.477714))
"""Thumb base frame in palm_link (URDF rpy = (0, -1.65806, -1.5708)), xyzw."""


def _zbox(length: float, start: float = 0.0) -> Box:
    """A finger link box from z = start to z = start + length (URDF link frame)."""
    return Box((0.0, 0.0, start + 0.5 * length), (_HX, _HY, 0.5 * length))


def _tip(length: float) -> Capsule:
    """The fingertip sphere (centre at z = length) as a short capsule reaching back one radius."""
    return Capsule((0.0, 0.0, length - TIP_RADIUS), (0.0, 0.0, length), TIP_RADIUS)


def _dof(k: int, axis, limits, effort: float) -> DofSpec:
    return DofSpec(f"joint_{k}", tuple(float(a) for a in axis), float(limits[0]), float(limits[1]), KE, KD, effort)


def allegro_links() -> list[LinkDesc]:
    """The Allegro tree in the URDF's link frames (no fixed links; tip spheres on the distal links)."""
    links = [LinkDesc("palm", None, boxes=[Box((-0.0093, 0.0, -0.0475), (0.0204, 0.0565, 0.0475))])]
    for f, (finger, xyz, quat) in enumerate(FINGER_BASES):
        names = (f"{finger}_base", f"{finger}_proximal", f"{finger}_medial", f"{finger}_distal")
        axes = ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (0.0, 1.0, 0.0), (0.0, 1.0, 0.0))
        parent = "palm"
        for level in range(4):
            pos, q = (xyz, quat) if level == 0 else ((0.0, 0.0, FINGER_LENGTHS[level - 1]), (0.0, 0.0, 0.0, 1.0))
            box_len = 0.016 if level == 3 else FINGER_LENGTHS[level]
            caps = [_tip(FINGER_LENGTHS[3])] if level == 3 else []
            dof = _dof(4 * f + level, axes[level], FINGER_LIMITS[level], EFFORT)
            links.append(LinkDesc(names[level], parent, pos, q, [dof], caps, [_zbox(box_len)], ARMATURE))
            parent = names[level]
    xyz, quat = THUMB_BASE
    links.append(
        LinkDesc(
            "thumb_base", "palm", xyz, quat, [_dof(12, (-1.0, 0.0, 0.0), THUMB_LIMITS[0], THUMB_EFFORT)],
            boxes=[Box((-0.0179, 0.009, 0.0145), (0.0179, 0.017, 0.02275))], armature=ARMATURE,
        )
    )
    links.append(
        LinkDesc(
            "thumb_proximal", "thumb_base", (-0.027, 0.005, 0.0399), (0.0, 0.0, 0.0, 1.0),
            [_dof(13, (0.0, 0.0, 1.0), THUMB_LIMITS[1], EFFORT)], boxes=[_zbox(THUMB_LENGTHS[0])], armature=ARMATURE,
        )
    )
    links.append(
        LinkDesc(
            "thumb_medial", "thumb_proximal", (0.0, 0.0, THUMB_LENGTHS[0]), (0.0, 0.0, 0.0, 1.0),
            [_dof(14, (0.0, 1.0, 0.0), THUMB_LIMITS[2], THUMB_EFFORT)], boxes=[_zbox(THUMB_LENGTHS[1])], armature=ARMATURE,
        )
    )
    links.append(
        LinkDesc(
            "thumb_distal", "thumb_medial", (0.0, 0.0, THUMB_LENGTHS[1]), (0.0, 0.0, 0.0, 1.0),
            [_dof(15, (0.0, 1.0, 0.0), THUMB_LIMITS[3], THUMB_EFFORT)],
            [_tip(THUMB_LENGTHS[2])], [_zbox(0.0314)], ARMATURE,
        )
    )
    return links


TIP_BODIES = ("index_distal", "middle_distal", "ring_distal", "thumb_distal")
"""Bodies carrying the fingertip spheres (the URDF's ``link_3.0_tip`` … ``link_15.0_tip`` are fixed to them)."""
JOINT_BODIES = (
    "index_base", "index_proximal", "index_medial", "index_distal",
    "middle_base", "middle_proximal", "middle_medial", "middle_distal",
    "ring_base", "ring_proximal", "ring_medial", "ring_distal",
    "thumb_base", "thumb_proximal", "thumb_medial", "thumb_distal",
)
"""The body whose origin is ``joint_k``'s centre, for k = 0..15."""


def build_allegro_spec() -> HandSpec:
    """The Allegro Hand v4 (right) as a :class:`HandSpec` (22 DoF: 6 wrist + 16 finger).

    Returns:
        The validated spec: 17 bodies (palm + 16 links), 21 keypoints (``wrist``, ``joint_0``–``joint_15``
        at the joint centres, ``index_tip``/``middle_tip``/``ring_tip``/``thumb_tip`` at the fingertip
        sphere apexes), fingertips = the four distal bodies, total mass :data:`TOTAL_MASS`.
    """
    links = reframe_links(allegro_links(), URDF_TO_HAND, ROOT_OFFSET)
    mano_map = {"wrist": "wrist"}
    for finger, first in (("index", 0), ("middle", 4), ("ring", 8)):
        for level in (1, 2, 3):
            mano_map[f"{finger}{level}"] = f"joint_{first + level}"
        mano_map[f"{finger}_tip"] = f"{finger}_tip"
    mano_map.update({"thumb1": "joint_12", "thumb2": "joint_14", "thumb3": "joint_15", "thumb_tip": "thumb_tip"})
    return table_spec(
        "allegro",
        links,
        [(f"joint_{k}", b) for k, b in enumerate(JOINT_BODIES)],
        [(f"{b.split('_')[0]}_tip", b) for b in TIP_BODIES],
        total_mass=TOTAL_MASS,
        mano_keypoint_map=mano_map,
        source="Wonik Allegro Hand v4 right (allegro_hand_description_right.urdf kinematics and limits)",
        notes=(
            "Right hand, 16 revolute joints named joint_0..joint_15 as on the real hand. Frames rotated from the "
            "URDF's (z to fingers, x palmar) to hot_warp's (x to fingers, z dorsal); joint angles unchanged. "
            "Colliders: URDF collision boxes, 12 mm tip spheres as capsules. One density gives the 1.08 kg "
            "datasheet mass (fingers lighter, palm heavier than the URDF's per-link masses). MANO map: finger "
            "MCP/PIP/DIP -> joint_1/2/3 (joint_0, the finger's base rotation, sits 16.4 mm proximal of "
            "joint_1), thumb CMC/MCP/IP -> joint_12/14/15; no little finger."
        ),
    )
