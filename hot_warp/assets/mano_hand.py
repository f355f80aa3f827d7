"""A MANO-topology right hand built from published adult-hand anthropometrics (no MANO data or licence).

Topology follows MANO: a wrist (palm) body and 15 finger bodies in MANO's joint order
(index1-3, middle1-3, pinky1-3, ring1-3, thumb1-3); each finger joint has three rotational DoF
(abduction, flexion, twist) with anatomical limits, so 45 finger DoF plus the 6-DoF wrist = 51 DoF.
Keypoints are MANO's 21: the wrist, the 15 joint centres and 5 fingertips.

Dimensions (adult, mid-size; sources documented in docs/assets.md):

* phalanx lengths from Buryanov & Kotiuk (2010), "Proportions of hand segments", Int. J. Morphol. 28(3),
  mean adult values rounded to mm;
* metacarpal lengths / MCP positions relative to the wrist crease from Alexander & Viktor (2010) and the
  MANO mean template's proportions (wrist→middle MCP ≈ 9 cm; palm width across the index–pinky MCPs
  ≈ 6.3 cm, hand breadth incl. soft tissue ≈ 8.5 cm, ANSUR II mean 8.4–8.8 cm for adults);
* finger radii from finger breadth at the joints (index PIP breadth ≈ 1.8–2.0 cm).

Frame: origin at the wrist joint centre, x towards the fingers (along the middle metacarpal), y towards the
thumb, z dorsal (back of the hand); the palm faces -z.
"""

from __future__ import annotations

import math

import numpy as np

from ..constants import MANO_KEYPOINT_NAMES
from .hand_spec import BodySpec, Box, Capsule, DofSpec, HandSpec, Keypoint, frame_from_x, keypoint_positions

# Phalanx lengths (proximal, middle, distal) [m] and radii [m] per finger.
FINGER_LENGTHS = {
    "index": (0.0398, 0.0225, 0.0175),
    "middle": (0.0445, 0.0265, 0.0185),
    "ring": (0.0415, 0.0255, 0.0180),
    "pinky": (0.0330, 0.0180, 0.0165),
    "thumb": (0.0460, 0.0320, 0.0270),  # metacarpal (CMC→MCP), proximal, distal
}
FINGER_RADII = {
    "index": (0.0095, 0.0085, 0.0078),
    "middle": (0.0098, 0.0088, 0.0080),
    "ring": (0.0092, 0.0083, 0.0076),
    "pinky": (0.0082, 0.0075, 0.0068),
    "thumb": (0.0150, 0.0105, 0.0095),
}
# Joint centre of the first joint (MCP; CMC for the thumb) in the wrist frame [m] and its pointing direction.
FINGER_BASES = {
    "index": ((0.0880, 0.0270, 0.0000), (1.0, 0.09, 0.0)),
    "middle": ((0.0920, 0.0050, 0.0000), (1.0, 0.0, 0.0)),
    "ring": ((0.0860, -0.0150, -0.0015), (1.0, -0.08, 0.0)),
    "pinky": ((0.0770, -0.0330, -0.0040), (1.0, -0.17, 0.0)),
    "thumb": ((0.0260, 0.0230, -0.0120), (0.72, 0.62, -0.32)),
}
# Dorsal direction hint for the thumb's frame: the thumb's palmar side faces the fingers.
THUMB_UP_HINT = (-0.25, 0.55, 0.80)

# Anatomical limits [deg] per joint: (abduction lo, hi), (flexion lo, hi), (twist lo, hi).
LIMITS_DEG = {
    "mcp": ((-20.0, 20.0), (-20.0, 90.0), (-10.0, 10.0)),
    "pip": ((-5.0, 5.0), (0.0, 110.0), (-5.0, 5.0)),
    "dip": ((-5.0, 5.0), (0.0, 80.0), (-5.0, 5.0)),
    "thumb_cmc": ((-35.0, 35.0), (-20.0, 55.0), (-35.0, 35.0)),
    "thumb_mcp": ((-10.0, 10.0), (-10.0, 60.0), (-10.0, 10.0)),
    "thumb_ip": ((-5.0, 5.0), (-15.0, 80.0), (-5.0, 5.0)),
}
# PD gains per joint level: (ke [N·m/rad], kd [N·m·s/rad], effort [N·m]).
GAINS = {1: (5.0, 0.30, 5.0), 2: (3.0, 0.18, 3.0), 3: (2.0, 0.12, 2.0)}
FINGER_ARMATURE = 1e-2
"""[kg·m²] a little armature keeps light finger bodies stiff in contact (armature 0 makes contacts soft)."""

FINGER_ORDER = ("index", "middle", "pinky", "ring", "thumb")
"""MANO's finger order."""


def _dofs(body: str, kind: str, level: int) -> list[DofSpec]:
    (alo, ahi), (flo, fhi), (tlo, thi) = LIMITS_DEG[kind]
    ke, kd, eff = GAINS[level]
    r = math.radians
    # abduction about the dorsal axis z, flexion about lateral y, twist about the bone (-x keeps the frame
    # right-handed): R = R_abd · R_flex · R_twist, the anatomical order.
    return [
        DofSpec(f"{body}_abd", (0.0, 0.0, 1.0), r(alo), r(ahi), ke, kd, eff),
        DofSpec(f"{body}_flex", (0.0, 1.0, 0.0), r(flo), r(fhi), ke, kd, eff),
        DofSpec(f"{body}_twist", (-1.0, 0.0, 0.0), r(tlo), r(thi), ke, kd, eff),
    ]


def wrist_body(palm: Box) -> BodySpec:
    """The MANO root body ``wrist`` at the origin: the ``palm`` box and a capsule across the wrist crease / carpals."""
    return BodySpec(
        name="wrist",
        parent=None,
        origin_pos=(0.0, 0.0, 0.0),
        origin_quat=(0.0, 0.0, 0.0, 1.0),
        dofs=[],
        boxes=[palm],
        capsules=[Capsule((0.0, -0.018, -0.002), (0.0, 0.018, -0.002), 0.016)],
    )


def build_mano_spec() -> HandSpec:
    """The MANO-topology hand as a :class:`HandSpec` (51 DoF: 6 wrist + 45 finger)."""
    palm = wrist_body(Box(center=(0.0480, -0.0030, -0.0010), half_extents=(0.0400, 0.0390, 0.0120)))
    bodies = [palm]
    keypoints = [Keypoint("wrist", "wrist", (0.0, 0.0, 0.0))]
    tips = []
    for finger in FINGER_ORDER:
        base, direction = FINGER_BASES[finger]
        up = THUMB_UP_HINT if finger == "thumb" else (0.0, 0.0, 1.0)
        q0 = tuple(float(v) for v in frame_from_x(direction, up))
        lengths = FINGER_LENGTHS[finger]
        radii = FINGER_RADII[finger]
        kinds = ("thumb_cmc", "thumb_mcp", "thumb_ip") if finger == "thumb" else ("mcp", "pip", "dip")
        parent = "wrist"
        for level in (1, 2, 3):
            name = f"{finger}{level}"
            length, radius = lengths[level - 1], radii[level - 1]
            if level == 1:
                origin_pos, origin_quat = tuple(float(v) for v in base), q0
            else:
                origin_pos, origin_quat = (lengths[level - 2], 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)
            # the distal capsule ends exactly at the fingertip; inner segments span joint to joint
            end = length - radius if level == 3 else length - 0.2 * radius
            start = 0.2 * radius if level > 1 else 0.0
            bodies.append(
                BodySpec(
                    name=name,
                    parent=parent,
                    origin_pos=origin_pos,
                    origin_quat=origin_quat,
                    dofs=_dofs(name, kinds[level - 1], level),
                    capsules=[Capsule((start, 0.0, 0.0), (end, 0.0, 0.0), radius)],
                    armature=FINGER_ARMATURE,
                )
            )
            parent = name
        tips.append(f"{finger}3")
    # keypoints in MANO order: 15 joint centres, then the 5 tips
    for finger in FINGER_ORDER:
        for level in (1, 2, 3):
            keypoints.append(Keypoint(f"{finger}{level}", f"{finger}{level}", (0.0, 0.0, 0.0)))
    for finger in FINGER_ORDER:
        keypoints.append(Keypoint(f"{finger}_tip", f"{finger}3", (FINGER_LENGTHS[finger][2], 0.0, 0.0)))
    assert tuple(k.name for k in keypoints) == MANO_KEYPOINT_NAMES
    spec = HandSpec(
        name="mano",
        bodies=bodies,
        keypoints=keypoints,
        fingertips=tips,
        density=1000.0,
        mano_keypoint_map={n: n for n in MANO_KEYPOINT_NAMES},
        source="procedural (anthropometric, MANO topology)",
        notes="Right hand. Capsule/box colliders sized from adult anthropometrics; no MANO data used.",
    )
    spec.validate()
    return spec


def anthropometrics(spec: HandSpec | None = None) -> dict[str, float]:
    """Zero-pose measurements [m] of a MANO-topology hand, for checking against published ranges."""
    spec = spec or build_mano_spec()
    kp = keypoint_positions(spec, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(spec.num_finger_dofs))
    idx = {n: i for i, n in enumerate(MANO_KEYPOINT_NAMES)}

    def dist(a, b):
        return float(np.linalg.norm(kp[idx[a]] - kp[idx[b]]))

    def finger_len(f):
        return dist(f"{f}1", f"{f}2") + dist(f"{f}2", f"{f}3") + dist(f"{f}3", f"{f}_tip")

    out = {
        "hand_length": dist("wrist", "middle_tip"),
        "palm_length": dist("wrist", "middle1"),
        "palm_width_mcp": dist("index1", "pinky1"),
        "hand_breadth": dist("index1", "pinky1") + FINGER_RADII["index"][0] + FINGER_RADII["pinky"][0],
    }
    for f in ("index", "middle", "ring", "pinky"):
        out[f"{f}_length"] = finger_len(f)
    out["thumb_length"] = dist("thumb2", "thumb3") + dist("thumb3", "thumb_tip")
    return out
