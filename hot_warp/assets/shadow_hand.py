"""The Shadow Dexterous Hand (E series, right) as a :class:`~hot_warp.assets.hand_spec.HandSpec`.

The real hand has 24 joints: WRJ2/WRJ1 at the wrist, J4–J1 on the first/middle/ring fingers (FF/MF/RF),
J5–J1 on the little finger (LF, J5 is the palm's metacarpal cup) and THJ5–THJ1 on the thumb; 20 actuators,
because each finger's J1 and J2 are driven together by one tendon (the hand's "J0" = J1 + J2).

Modelled here: **22 independent finger DoF** + hot_warp's 6-DoF wrist = 28 DoF.

* The root body is the palm (its origin is the WRJ1 centre). WRJ2/WRJ1 are dropped: the 6-DoF wrist drives
  the palm directly and subsumes them (a mounted Shadow hand gets its WRJ2/WRJ1 range
  [-30°, 10°] / [-40°, 28°] from the arm side; see :data:`WRIST_JOINT_LIMITS`).
* J1 and J2 of FF/MF/RF/LF are **independent** DoF (each with its own limit and PD drive). The real
  coupling is recorded in :data:`COUPLINGS` and in ``spec.notes`` (``couplings: ...``): a controller that
  mimics the real hand commands J0 and splits it as J2 = min(J0, 90°), J1 = J0 − J2 (J1 ≤ J2 in practice).
* Joints whose axes meet at one point become one body with two orthonormal DoF: the knuckle J4 (ab/adduction)
  + J3 (flexion) of each finger, THJ5 + THJ4 and THJ3 + THJ2 of the thumb. Kinematics are identical to the
  serial knuckle → proximal chain of the URDF (the tiny knuckle/hub links' spherical colliders ride along).
  Bodies: palm; ff{proximal,middle,distal}; lfmetacarpal, lf{proximal,middle,distal};
  {mf,rf}{proximal,middle,distal}; th{proximal,middle,distal} (17), in Newton's DoF order
  (:data:`BODY_ORDER`).

Sources: Shadow Robot Company ``sr_description`` / ``sr_common`` (``shadowhand`` E-series URDF, GPL) and its
MuJoCo export in MuJoCo Menagerie ``shadow_hand/right_hand.xml`` (Apache-2.0, contributed by Shadow Robot
Company); the Shadow Dexterous Hand technical specification for the joint ranges. Values used:

* knuckles at x = 33 / 11 / -11 mm (FF/MF/RF), z = 95 / 99 / 95 mm from WRJ1; LF metacarpal at
  (-33, 0, 20.71) mm with its knuckle 65.79 mm further; proximal 45 mm, middle 25 mm, distal 26 mm (to
  the tip); thumb base at (34, -8.58, 29) mm rolled 45° about the palm's y, thumb proximal 38 mm, middle
  32 mm, distal 27.5 mm;
* ranges: J4 [-20°, 20°], J3 [-15°, 90°], J2 and J1 [0°, 90°], LFJ5 [0°, 45°] (axis 35° from the palm's
  z), THJ5 [-60°, 60°], THJ4 [0°, 70°], THJ3 [-12°, 12°], THJ2 [-40°, 40°] (``sr_description``; older
  E-series models and the OpenAI Gym hand use ±30°), THJ1 [-15°, 90°];
* colliders: the Menagerie palm boxes, finger capsules of radius 9 mm (distal 8.5 mm, thumb 9–10.5 mm) and
  the knuckle/hub spheres; the distal mesh pads become capsules ending at the published tip points;
* mass: 0.69 kg for palm + digits (the sr_description link masses beyond WRJ1; the 3.6 kg forearm with the
  motors is not part of the model), reached with one collider density (:data:`TOTAL_MASS`).

Gains are this project's choice for tracking (Shadow publishes no joint-space PD gains): see :data:`GAINS`.

Frames: Shadow's palm frame has z towards the fingers, x towards the first finger/thumb and -y palmar.
hot_warp's convention is x towards the fingers, y towards the thumb, z dorsal, so every link frame is the
URDF frame rotated by :data:`URDF_TO_HAND`; joint angles and signs are Shadow's (positive J3/J2/J1 flex).
"""

from __future__ import annotations

import math

import numpy as np

from .hand_spec import Box, Capsule, DofSpec, HandSpec
from .import_hand import LinkDesc, reframe_links, table_spec

DEG = math.pi / 180.0
URDF_TO_HAND = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
"""Columns: hot_warp's x (fingers), y (thumb side), z (dorsal) axes in the Shadow link frame."""
TOTAL_MASS = 0.69
"""Mass of palm + digits [kg] (sr_description link masses beyond WRJ1)."""
ARMATURE = 2e-3
"""Joint armature [kg·m²] (motor + tendon reflected inertia, rounded up for stable 120 Hz contact)."""
WRIST_JOINT_LIMITS = {"WRJ2": (-30.0 * DEG, 10.0 * DEG), "WRJ1": (-40.0 * DEG, 28.0 * DEG)}
"""The dropped wrist joints' ranges [rad] (for a consumer that limits the 6-DoF wrist like the real hand)."""
COUPLINGS = {f"{f}J1": (f"{f}J2", 1.0) for f in ("FF", "MF", "RF", "LF")}
"""Tendon couplings of the real hand: follower DoF → (leader DoF, ratio). One actuator drives J0 = J1 + J2;
modelled as independent DoF."""

GAINS = {
    "J5": (4.0, 0.15, 2.0),
    "J4": (3.0, 0.1, 1.0),
    "J3": (4.0, 0.15, 2.0),
    "J2": (3.0, 0.1, 1.0),
    "J1": (2.0, 0.08, 0.7),
    "THJ5": (4.0, 0.15, 2.0),
    "THJ4": (4.0, 0.15, 2.0),
    "THJ3": (3.0, 0.1, 1.0),
    "THJ2": (3.0, 0.1, 1.0),
    "THJ1": (2.0, 0.08, 0.7),
}
"""(ke [N·m/rad], kd [N·m·s/rad], effort [N·m]) per joint kind (finger joints by level, thumb joints by name)."""

LIMITS = {
    "J5": (0.0, 45.0),
    "J4": (-20.0, 20.0),
    "J3": (-15.0, 90.0),
    "J2": (0.0, 90.0),
    "J1": (0.0, 90.0),
    "THJ5": (-60.0, 60.0),
    "THJ4": (0.0, 70.0),
    "THJ3": (-12.0, 12.0),
    "THJ2": (-40.0, 40.0),
    "THJ1": (-15.0, 90.0),
}
"""Joint ranges [deg] (sr_description / Shadow technical specification)."""

PROXIMAL, MIDDLE, DISTAL = 0.045, 0.025, 0.026
"""Finger phalanx lengths [m] (joint to joint; distal: J1 to the tip)."""
FINGER_RADIUS, DISTAL_RADIUS = 0.009, 0.0085
KNUCKLES = {"ff": (0.033, 0.0, 0.095), "mf": (0.011, 0.0, 0.099), "rf": (-0.011, 0.0, 0.095)}
"""Knuckle (J4/J3) centres in the palm frame [m]."""
J4_AXIS = {"ff": (0.0, -1.0, 0.0), "mf": (0.0, -1.0, 0.0), "rf": (0.0, 1.0, 0.0), "lf": (0.0, 1.0, 0.0)}
LF_METACARPAL = (-0.033, 0.0, 0.02071)
LF_KNUCKLE = 0.06579
LFJ5_AXIS = (0.573576, 0.0, 0.819152)
THUMB_BASE = ((0.034, -0.00858, 0.029), (0.0, 0.382683, 0.0, 0.92388))
"""THJ5/THJ4 centre [m] and frame (xyzw) in the palm frame."""
THUMB_PROXIMAL, THUMB_MIDDLE, THUMB_DISTAL = 0.038, 0.032, 0.0275

PALM_BOXES = (
    ((0.011, 0.0085, 0.038), (0.031, 0.0035, 0.049), (0.0, 0.0, 0.0, 1.0)),
    ((-0.002, -0.0035, 0.038), (0.018, 0.0085, 0.049), (0.0, 0.0, 0.0, 1.0)),
    ((0.029, -0.0035, 0.082), (0.013, 0.0085, 0.005), (0.0, 0.0, 0.0, 1.0)),
    ((0.0265, -0.001, 0.07), (0.013, 0.007, 0.009), (0.0990545, 0.0124467, 0.124052, 0.987241)),
    ((0.0315, -0.0085, 0.001), (0.0105, 0.0135, 0.012), (0.0, 0.0, 0.0, 1.0)),
    ((0.0125, -0.015, 0.004), (0.011, 0.0025, 0.015), (0.0, 0.0, -0.237703, 0.971338)),
    ((0.011, 0.0, 0.089), (0.009, 0.012, 0.002), (0.0, 0.0, 0.0, 1.0)),
    ((-0.03, 0.0, 0.009), (0.01, 0.012, 0.02), (0.0, 0.0, 0.0, 1.0)),
)
"""Palm collision boxes in the palm frame: (centre [m], half extents [m], quat xyzw) (Menagerie)."""


def _dof(name: str, kind: str, axis) -> DofSpec:
    lo, hi = LIMITS[kind]
    ke, kd, eff = GAINS[kind]
    n = np.asarray(axis, dtype=np.float64)
    n = n / np.linalg.norm(n)
    return DofSpec(name, tuple(float(v) for v in n), lo * DEG, hi * DEG, ke, kd, eff)


def _zcap(z0: float, z1: float, r: float) -> Capsule:
    return Capsule((0.0, 0.0, z0), (0.0, 0.0, z1), r)


def _ball(r: float, z: float = 0.0) -> Capsule:
    return Capsule((0.0, 0.0, z), (0.0, 0.0, z), r)


def _finger(f: str, parent: str, pos) -> list[LinkDesc]:
    """Proximal (J4+J3), middle (J2) and distal (J1) links of finger ``f`` (Shadow link frames)."""
    F = f.upper()
    x_axis = (1.0, 0.0, 0.0)
    return [
        LinkDesc(
            f"{f}proximal", parent, pos, (0.0, 0.0, 0.0, 1.0),
            [_dof(f"{F}J4", "J4", J4_AXIS[f]), _dof(f"{F}J3", "J3", x_axis)],
            [_ball(FINGER_RADIUS), _zcap(0.005, PROXIMAL, FINGER_RADIUS)], armature=ARMATURE,
        ),
        LinkDesc(
            f"{f}middle", f"{f}proximal", (0.0, 0.0, PROXIMAL), (0.0, 0.0, 0.0, 1.0),
            [_dof(f"{F}J2", "J2", x_axis)], [_zcap(0.0, MIDDLE, FINGER_RADIUS)], armature=ARMATURE,
        ),
        LinkDesc(
            f"{f}distal", f"{f}middle", (0.0, 0.0, MIDDLE), (0.0, 0.0, 0.0, 1.0),
            [_dof(f"{F}J1", "J1", x_axis)], [_zcap(0.002, DISTAL - DISTAL_RADIUS, DISTAL_RADIUS)], armature=ARMATURE,
        ),
    ]


def shadow_links() -> list[LinkDesc]:
    """The Shadow tree in Shadow's link frames (palm root, 16 moving links), in :data:`BODY_ORDER`."""
    palm = LinkDesc("palm", None, boxes=[Box(c, h, q) for c, h, q in PALM_BOXES])
    links = [palm] + _finger("ff", "palm", KNUCKLES["ff"])
    links.append(
        LinkDesc(
            "lfmetacarpal", "palm", LF_METACARPAL, (0.0, 0.0, 0.0, 1.0), [_dof("LFJ5", "J5", LFJ5_AXIS)],
            boxes=[Box((0.002, 0.0, 0.033), (0.011, 0.012, 0.025))], armature=ARMATURE,
        )
    )
    links += _finger("lf", "lfmetacarpal", (0.0, 0.0, LF_KNUCKLE))
    for f in ("mf", "rf"):
        links += _finger(f, "palm", KNUCKLES[f])
    pos, quat = THUMB_BASE
    links.append(
        LinkDesc(
            "thproximal", "palm", pos, quat,
            [_dof("THJ5", "THJ5", (0.0, 0.0, -1.0)), _dof("THJ4", "THJ4", (1.0, 0.0, 0.0))],
            [_ball(0.013), _zcap(0.011, 0.029, 0.0105)], armature=ARMATURE,
        )
    )
    links.append(
        LinkDesc(
            "thmiddle", "thproximal", (0.0, 0.0, THUMB_PROXIMAL), (0.0, 0.0, 0.0, 1.0),
            [_dof("THJ3", "THJ3", (1.0, 0.0, 0.0)), _dof("THJ2", "THJ2", (0.0, -1.0, 0.0))],
            [_ball(0.011), _zcap(0.003, 0.021, 0.009), _ball(0.01, 0.03)], armature=ARMATURE,
        )
    )
    links.append(
        LinkDesc(
            "thdistal", "thmiddle", (0.0, 0.0, THUMB_MIDDLE), (0.0, 0.0, -math.sqrt(0.5), math.sqrt(0.5)),
            [_dof("THJ1", "THJ1", (1.0, 0.0, 0.0))], [_zcap(0.002, THUMB_DISTAL - 0.0095, 0.0095)], armature=ARMATURE,
        )
    )
    return links


BODY_ORDER = "depth-first, siblings by name: FF, LF, MF, RF, TH"
"""Bodies (and so DoF) are listed in the order Newton's USD importer gives them (``add_usd``'s default
``joint_ordering="dfs"`` visits sibling joints by path name), so ``spec.dof_names`` is Newton's
``joint_q`` order: FFJ4..FFJ1, LFJ5..LFJ1, MFJ4..MFJ1, RFJ4..RFJ1, THJ5..THJ1."""
TIP_BODIES = ("ffdistal", "lfdistal", "mfdistal", "rfdistal", "thdistal")
JOINT_KEYPOINTS = (
    ("ffknuckle", "ffproximal"), ("ffmiddle", "ffmiddle"), ("ffdistal", "ffdistal"),
    ("lfmetacarpal", "lfmetacarpal"), ("lfknuckle", "lfproximal"), ("lfmiddle", "lfmiddle"), ("lfdistal", "lfdistal"),
    ("mfknuckle", "mfproximal"), ("mfmiddle", "mfmiddle"), ("mfdistal", "mfdistal"),
    ("rfknuckle", "rfproximal"), ("rfmiddle", "rfmiddle"), ("rfdistal", "rfdistal"),
    ("thbase", "thproximal"), ("thhub", "thmiddle"), ("thdistal", "thdistal"),
)
"""(keypoint, body): joint centres, named after the sr_description link whose origin they are
(``ffknuckle`` = FFJ4/FFJ3, ``ffmiddle`` = FFJ2, ``ffdistal`` = FFJ1, ``thbase`` = THJ5/THJ4, ``thhub`` =
THJ3/THJ2, ``thdistal`` = THJ1)."""


def build_shadow_spec() -> HandSpec:
    """The Shadow Dexterous Hand (E series, right) as a :class:`HandSpec` (28 DoF: 6 wrist + 22 finger).

    Returns:
        The validated spec: 17 bodies, 22 keypoints (``wrist`` at the WRJ1 centre, 16 joint centres, 5 tips
        ``fftip`` … ``thtip``), fingertips = the five distal bodies, total mass :data:`TOTAL_MASS`.
    """
    links = reframe_links(shadow_links(), URDF_TO_HAND)
    mano_map = {"wrist": "wrist"}
    for mano, f in (("index", "ff"), ("middle", "mf"), ("ring", "rf"), ("pinky", "lf")):
        mano_map.update({f"{mano}1": f"{f}knuckle", f"{mano}2": f"{f}middle", f"{mano}3": f"{f}distal", f"{mano}_tip": f"{f}tip"})
    mano_map.update({"thumb1": "thbase", "thumb2": "thhub", "thumb3": "thdistal", "thumb_tip": "thtip"})
    couplings = ", ".join(f"{k} = {r:g} x {v}" for k, (v, r) in COUPLINGS.items())
    return table_spec(
        "shadow",
        links,
        JOINT_KEYPOINTS,
        [(f"{b[:2]}tip", b) for b in TIP_BODIES],
        total_mass=TOTAL_MASS,
        mano_keypoint_map=mano_map,
        source="Shadow Dexterous Hand E series right (sr_description kinematics, Shadow technical specification ranges)",
        notes=(
            "Right hand, 22 independent finger DoF named as Shadow's (FFJ4..THJ1); WRJ2/WRJ1 dropped (the 6-DoF "
            f"wrist drives the palm, whose origin is the WRJ1 centre). couplings: {couplings} (tendon-coupled on "
            "the real hand, one actuator per J0 = J1 + J2; independent here). J4+J3 and THJ5+THJ4, THJ3+THJ2 are "
            "2-DoF bodies (axes meet). Frames rotated from Shadow's (z to fingers, -y palmar) to hot_warp's; "
            "joint angles unchanged. One density gives 0.69 kg for palm + digits."
        ),
    )
