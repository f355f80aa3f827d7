"""A hand-object motion generator that is not HOP, writing the motion-capture file format of hop/motion_import.py.

It moves the project's MANO-topology hand kinematically around a 5.5 cm cube on the table with known joint
angles: the palm-down hand approaches from above and behind while the index and middle fingers flex onto the
cube's top face (their fingertip pads 0.5 mm into it), lifts it 8 cm while turning 30° about the vertical,
puts it back and lets go, opening the fingers and rising. Ring, pinky and thumb stay clear of the cube. Every
finger joint also moves its abduction and twist a little (known sinusoids) so that all 45 angles change.

The MANO arrays come from the hand's own forward kinematics (``hot_warp.assets.hand_spec.forward_kinematics``,
quaternions) and the file format's stated convention only: MANO's canonical frame has the fingers along -x, the
back of the hand along +y and the thumb side along +z, every MANO joint frame equals it at rest, so a body's
world orientation B_c and its rest orientation W_c (in the wrist frame) give the MANO joint's world rotation
A_c = B_c W_c^T C^T (C: hot_warp's wrist axes in MANO's frame), the root's global_orient = B_wrist C^T and
each joint's local rotation A_parent^T A_c. Contact truth comes from an exact box distance, not from HOP.

Usage:
    python tests/motion_generator.py OUT.npz|OUT.json [--fps 60] [--axis-angle] [--scene-dz 0.0] [--object-dz 0.0]
"""

from __future__ import annotations

import argparse
import json
import math
import os

import numpy as np

from hot_warp import rotations as R
from hot_warp.assets.hand_spec import forward_kinematics
from hot_warp.assets.library import load_hand_spec

FINGERS = ("index", "middle", "pinky", "ring", "thumb")
C = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
"""Columns: the wrist frame's x, y, z in MANO's canonical frame (fingers -x, dorsal +y, thumb side +z)."""
CUBE_HALF = 0.0275
OBJ_XY = (0.03, -0.02)
DURATION = 2.4
"""[s]."""
GRASP_T, LIFT_T, PLACE_T, RELEASE_T = 0.6, 0.8, 1.4, 1.8
"""Phase boundaries [s]: approach until GRASP_T, hold, lift until PLACE_T, down until RELEASE_T, release after."""
LIFT, YAW = 0.08, math.radians(30.0)
WRIST_OFFSET = np.array([0.0957, 0.0064, 0.0062])
"""Written as the file's ``wrist_offset``: the file's ``transl`` is the wrist minus this."""
PENETRATION = 0.0005
"""Index/middle fingertip pads sit this far inside the cube's top face at the grasp [m]."""


def _ease(s):
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def _dof(name: str) -> int:
    return [d.name for d in SPEC.finger_dofs].index(name)


SPEC = load_hand_spec("mano")
D = SPEC.num_finger_dofs


def _pose(flex: dict) -> np.ndarray:
    q = np.zeros(D)
    for (finger, level), deg in flex.items():
        q[_dof(f"{finger}{level}_flex")] = math.radians(deg)
    return q


Q_OPEN = _pose({(f, lv): 8.0 for f in FINGERS[:4] for lv in (1, 2, 3)} | {("thumb", 1): 10.0, ("thumb", 2): 5.0, ("thumb", 3): 5.0})
_GRASP = {("index", 1): 45.0, ("index", 2): 60.0, ("index", 3): 30.0, ("middle", 2): 60.0, ("middle", 3): 30.0,
          ("ring", 1): 20.0, ("ring", 2): 20.0, ("ring", 3): 10.0, ("pinky", 1): 15.0, ("pinky", 2): 15.0, ("pinky", 3): 10.0,
          ("thumb", 1): 0.0, ("thumb", 2): 0.0, ("thumb", 3): 0.0}


def _tip_bottom(q, finger: str, wrist_pos=np.zeros(3), wrist_quat=np.array([0.0, 0.0, 0.0, 1.0])) -> float:
    """Lowest point z [m] of a finger's distal capsule."""
    p, cz = _capsule_axis(q[None], finger, wrist_pos[None], wrist_quat[None])
    return float((p[0, :, 2]).min() - cz)


def _capsule_axis(q, finger: str, wrist_pos, wrist_quat, n: int = 50):
    """World points [T, n, 3] along a finger's distal capsule axis and its radius."""
    bp, bq = forward_kinematics(SPEC, wrist_pos, wrist_quat, q)
    names = [b.name for b in SPEC.bodies]
    i = names.index(f"{finger}3")
    cap = SPEC.bodies[i].capsules[0]
    s = np.linspace(0.0, 1.0, n)[:, None]
    local = np.asarray(cap.p0) + s * (np.asarray(cap.p1) - np.asarray(cap.p0))
    pts = bp[:, i, None, :] + R.quat_rotate(bq[:, i, None, :], local[None])
    return pts, cap.radius


def _middle_flex() -> float:
    """The middle MCP flexion [deg] that puts the middle fingertip as low as the index one (bisection)."""
    target = _tip_bottom(_pose(_GRASP), "index")
    lo, hi = 0.0, 89.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if _tip_bottom(_pose(_GRASP | {("middle", 1): mid}), "middle") > target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


Q_GRASP = _pose(_GRASP | {("middle", 1): _middle_flex()})


def finger_angles(t) -> np.ndarray:
    """[T, 45] the known finger angles [rad] at times t [s]."""
    t = np.asarray(t, dtype=np.float64)
    close = _ease(t / GRASP_T) - _ease((t - RELEASE_T) / (DURATION - RELEASE_T))
    q = Q_OPEN + close[:, None] * (Q_GRASP - Q_OPEN)
    # known small abduction / twist motions: ±2° on the touching fingers, ±6° (within limits) on the others
    for j, finger in enumerate(FINGERS):
        amp = math.radians(2.0 if finger in ("index", "middle") else 6.0)
        for level in (1, 2, 3):
            for k, kind in enumerate(("abd", "twist")):
                d = SPEC.finger_dofs[_dof(f"{finger}{level}_{kind}")]
                a = min(amp, 0.8 * min(-d.lower, d.upper))
                q[:, _dof(d.name)] += a * np.sin(2.0 * math.pi * t / DURATION * (1 + k) + 0.7 * j + 0.3 * level)
    return q


def _grasp_wrist() -> np.ndarray:
    """Wrist position at the grasp: identity orientation (palm down), the index/middle tips over the cube centre,
    their pads :data:`PENETRATION` into its top face."""
    q = finger_angles(np.array([GRASP_T]))[0]
    eye = np.array([0.0, 0.0, 0.0, 1.0])
    tips = [_capsule_axis(q[None], f, np.zeros((1, 3)), eye[None])[0][0, -1] for f in ("index", "middle")]
    mid = 0.5 * (tips[0] + tips[1])
    bottom = min(_tip_bottom(q, f) for f in ("index", "middle"))
    top = 2.0 * CUBE_HALF
    return np.array([OBJ_XY[0] - mid[0], OBJ_XY[1] - mid[1], top - PENETRATION - bottom])


P_GRASP = _grasp_wrist()
P_START = P_GRASP + np.array([-0.06, 0.0, 0.10])
P_END = P_GRASP + np.array([-0.04, 0.02, 0.12])
OBJ_START = np.array([OBJ_XY[0], OBJ_XY[1], CUBE_HALF])


def wrist_pose(t):
    """(wrist_pos [T, 3], wrist_quat [T, 4]) at times t [s]."""
    t = np.asarray(t, dtype=np.float64)
    a = _ease(t / GRASP_T)[:, None]
    pos = P_START + a * (P_GRASP - P_START)
    up = (_ease((t - LIFT_T) / (PLACE_T - LIFT_T)) - _ease((t - PLACE_T) / (RELEASE_T - PLACE_T)))[:, None]
    yaw = YAW * _ease((t - LIFT_T) / (PLACE_T - LIFT_T))
    # while held, the wrist turns about the cube's vertical axis (so the cube turns in place) and rises
    qz = R.yaw_quat(yaw)
    pos = np.where((t >= LIFT_T)[:, None], OBJ_START + R.quat_rotate(qz, P_GRASP - OBJ_START) + np.array([0.0, 0.0, LIFT]) * up, pos)
    leave = _ease((t - RELEASE_T) / (DURATION - RELEASE_T))[:, None]
    placed = OBJ_START + R.quat_rotate(R.yaw_quat(np.array(YAW)), P_GRASP - OBJ_START)
    pos = np.where((t >= RELEASE_T)[:, None], placed + leave * (P_END - P_GRASP), pos)
    return pos, qz


def object_pose(t):
    """(obj_pos [T, 3], obj_quat [T, 4]): at rest until the lift, carried (turning in place) until the release,
    at rest after."""
    t = np.asarray(t, dtype=np.float64)
    up = (_ease((t - LIFT_T) / (PLACE_T - LIFT_T)) - _ease((t - PLACE_T) / (RELEASE_T - PLACE_T)))[:, None]
    pos = OBJ_START + np.array([0.0, 0.0, LIFT]) * up
    return pos, R.yaw_quat(YAW * _ease((t - LIFT_T) / (PLACE_T - LIFT_T)))


def truth(t) -> dict:
    """Everything the generator knows at times t [s]: wrist, finger angles, object, fingertip-cube distances [T, 5]."""
    wp, wq = wrist_pose(t)
    q = finger_angles(t)
    op, oq = object_pose(t)
    dist = np.stack([_box_distance(*_capsule_axis(q, f, wp, wq), op, oq) for f in FINGERS], axis=1)
    return {"wrist_pos": wp, "wrist_quat": wq, "finger_q": q, "obj_pos": op, "obj_quat": oq, "tip_distance": dist}


def _box_distance(pts, radius, op, oq):
    """[T] exact distance [m] from a capsule (axis points [T, n, 3], radius) to the cube (negative inside)."""
    local = R.quat_rotate(R.quat_conj(oq)[:, None, :], pts - op[:, None, :])
    d = np.abs(local) - CUBE_HALF
    outside = np.linalg.norm(np.maximum(d, 0.0), axis=-1)
    inside = np.minimum(d.max(axis=-1), 0.0)
    return (outside + inside).min(axis=-1) - radius


def mano_arrays(wrist_quat, finger_q):
    """(global_orient [T, 3], hand_pose [T, 15, 3]) axis-angles of the hand's poses, by forward kinematics."""
    n = len(finger_q)
    names = [b.name for b in SPEC.bodies]
    _, rest = forward_kinematics(SPEC, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(D))
    _, bq = forward_kinematics(SPEC, np.zeros((n, 3)), wrist_quat, finger_q)
    cq = R.quat_from_matrix(C)
    # A_c = B_c W_c^T C^T (quaternions: B ⊗ W⁻¹ ⊗ C⁻¹)
    world = R.quat_mul(R.quat_mul(bq, R.quat_conj(rest)[None]), R.quat_conj(cq)[None, None])
    joints = []
    for f in FINGERS:
        for level in (1, 2, 3):
            i = names.index(f"{f}{level}")
            p = names.index(SPEC.bodies[i].parent)
            joints.append(R.quat_to_rotvec(R.quat_mul(R.quat_conj(world[:, p]), world[:, i])))
    return R.quat_to_rotvec(world[:, 0]), np.stack(joints, axis=1)


def sequence(fps: float) -> tuple[np.ndarray, dict]:
    """(times [T], truth dict) sampled at ``fps`` over :data:`DURATION`."""
    t = np.arange(int(math.floor(DURATION * fps + 1e-9)) + 1) / fps
    return t, truth(t)


def write(path: str, fps: float = 60.0, axis_angle: bool = False, scene_dz: float = 0.0, object_dz: float = 0.0, overrides: dict | None = None) -> dict:
    """Write the sequence at ``fps`` to ``path`` (``.npz`` or ``.json``), float32 like capture data.

    Args:
        path: output file.
        fps: frame rate.
        axis_angle: object orientation as axis-angle [T, 3] instead of xyzw quaternions [T, 4].
        scene_dz: added to every z (hand and object) [m]: a table that is not at z = 0.
        object_dz: added to the object's z only [m].
        overrides: keys replaced (or removed when None) in the written arrays (bad-input tests).

    Returns:
        The arrays written.
    """
    _, tr = sequence(fps)
    g, hp = mano_arrays(tr["wrist_quat"], tr["finger_q"])
    dz = np.array([0.0, 0.0, scene_dz])
    arrays = {
        "global_orient": g.astype(np.float32), "hand_pose": hp.reshape(len(g), 45).astype(np.float32),
        "transl": (tr["wrist_pos"] + dz - WRIST_OFFSET).astype(np.float32),
        "obj_transl": (tr["obj_pos"] + dz + np.array([0.0, 0.0, object_dz])).astype(np.float32),
        "obj_orient": (R.quat_to_rotvec(tr["obj_quat"]) if axis_angle else tr["obj_quat"]).astype(np.float32),
        "fps": np.float32(fps), "wrist_offset": WRIST_OFFSET.astype(np.float32), "object": "cube",
    }
    for k, v in (overrides or {}).items():
        if v is None:
            arrays.pop(k, None)
        else:
            arrays[k] = v
    if path.endswith(".json"):
        with open(path, "w") as f:
            json.dump({k: (np.asarray(v).tolist() if not isinstance(v, str) else v) for k, v in arrays.items()}, f)
    else:
        np.savez(path, **arrays)
    return arrays


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python tests/motion_generator.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("out", help="output .npz or .json")
    p.add_argument("--fps", type=float, default=60.0, help="frame rate")
    p.add_argument("--axis-angle", action="store_true", help="object orientation as axis-angle")
    p.add_argument("--scene-dz", type=float, default=0.0, help="offset of every z [m]")
    p.add_argument("--object-dz", type=float, default=0.0, help="offset of the object's z [m]")
    args = p.parse_args(argv)
    write(args.out, args.fps, args.axis_angle, args.scene_dz, args.object_dz)
    print(f"wrote {os.path.abspath(args.out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
