"""External hand-object motion (MANO-based motion capture: GRAB, OakInk, ARCTIC-style arrays) -> clips.

A motion file holds one right-hand sequence of T frames as plain arrays, in ``.npz`` (read with
``np.load(allow_pickle=False)``) or ``.json`` (the same keys, arrays as nested lists):

=================  ==================  ==========================================================================
key                shape               meaning
=================  ==================  ==========================================================================
``global_orient``  [T, 3]              MANO root (wrist) orientation in the world, axis-angle [rad]
``hand_pose``      [T, 45] | [T,15,3]  MANO joint rotations relative to their parents, axis-angle [rad], MANO's
                                       joint order (index1-3, middle1-3, pinky1-3, ring1-3, thumb1-3), absolute
                                       (``flat_hand_mean=True``: add ``hands_mean`` to a mean-relative pose)
``transl``         [T, 3]              wrist translation [m]: the wrist joint is at ``transl + wrist_offset``
``obj_transl``     [T, 3]              object position [m]: the origin of the object asset's frame
``obj_orient``     [T, 3] | [T, 4]     object orientation: axis-angle [rad] (3) or a unit quaternion (4, xyzw;
                                       ``quat_order`` says otherwise)
``fps``            scalar              frame rate of the arrays [1/s]
``wrist_offset``   [3], optional       added to ``transl`` (default 0): for MANO's own ``transl`` the subject's
                                       wrist joint J0 (J_regressor · v_shaped, row 0; ≈ (0.0957, 0.0064, 0.0062) m
                                       for the mean right hand)
``object``         string, optional    object asset name; must equal ``--object``
``quat_order``     string, optional    ``xyzw`` (default, this project's order) or ``wxyz``
``side``           string, optional    ``right`` (default); left hands are refused (mirror them first)
=================  ==================  ==========================================================================

World frame: z-up (``up_axis="y"`` rotates a y-up capture by +90° about x), metres, the table top is z = 0.
MANO's canonical frame (its flat template, right hand) has the fingers along -x, the back of the hand along +y
and the thumb side along +z; hot_warp's wrist frame (x fingers, y thumb side, z dorsal) is its (-x, +z, +y)
(:data:`MANO_TO_WRIST`). Every MANO joint frame is that canonical frame at rest, so a MANO joint rotation R
(about the joint, in canonical axes) is ``F_c^T R F_c`` in the joint frame of body c of a MANO-topology hand
(F_c: the body's rest orientation in MANO's axes) and splits into that joint's abduction (z), flexion (y) and
twist (-x) angles exactly; angles beyond the hand's limits are clipped (and counted). Other hands are retargeted
from the MANO-topology hand's keypoints (:mod:`.retarget`).

Import (:func:`import_motion`): read and check -> resample to 60 fps (positions linearly, rotations by SLERP)
-> repair table support (:func:`repair_support`) -> joint angles / retargeting -> contact labels (fingertip
collider within ``contact_threshold`` of the object's colliders) -> a clip; every step reports what it did.
"""

from __future__ import annotations

import io
import json
import math
import os
import zipfile

import numpy as np

from hot_warp.assets.atomic import atomic_write_bytes, atomic_write_text
from hot_warp.assets.library import load_hand_spec
from hot_warp.rotations import (
    quat_conj,
    quat_from_matrix,
    quat_from_rotvec,
    quat_mul,
    quat_normalize,
    quat_rotate,
    quat_to_matrix,
    quat_to_rotvec,
)

from .clips import FPS
from .retarget import RetargetConfig, retarget_from_mano
from .skills import SkillConfig, finish_clip, hand_geometry

MOTION_FORMATS = (".npz", ".json")
REQUIRED_KEYS = ("global_orient", "hand_pose", "transl", "obj_transl", "obj_orient", "fps")
OPTIONAL_KEYS = ("wrist_offset", "object", "quat_order", "side")
MANO_JOINTS = 15
QUAT_TOL = 1e-3
"""Allowed deviation of a stored quaternion's norm from 1 (quaternions within it are normalised)."""
MANO_TO_WRIST = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
"""Columns: hot_warp's wrist axes x (fingers), y (thumb side), z (dorsal) in MANO's canonical frame."""
MANO_FINGERS = ("index", "middle", "pinky", "ring", "thumb")
"""MANO's finger order (joints 1-15, three per finger)."""
SUPPORT_TOL = 0.002
"""Object below the table or resting above it by more than this is repaired [m]."""
REST_SPEED = 0.02
"""An object moving slower than this [m/s] (and turning slower than :data:`REST_SPIN`) is at rest."""
REST_SPIN = 0.2
"""[rad/s]."""
UP_AXES = ("z", "y")


class MotionError(ValueError):
    """A bad motion file; the message names the file and the key."""


# ==========================================================================================================
# the file format
# ==========================================================================================================
class MotionSequence:
    """One hand-object sequence as the file holds it (object orientation as xyzw quaternions)."""

    def __init__(self, global_orient, hand_pose, transl, obj_transl, obj_quat, fps, wrist_offset=None, object_name=None):
        self.global_orient = np.asarray(global_orient, dtype=np.float64).reshape(-1, 3)
        """[T, 3] MANO root orientation, axis-angle [rad]."""
        self.hand_pose = np.asarray(hand_pose, dtype=np.float64).reshape(len(self.global_orient), MANO_JOINTS, 3)
        """[T, 15, 3] MANO joint rotations, axis-angle [rad]."""
        self.transl = np.asarray(transl, dtype=np.float64).reshape(-1, 3)
        """[T, 3] wrist translation [m]."""
        self.obj_transl = np.asarray(obj_transl, dtype=np.float64).reshape(-1, 3)
        """[T, 3] object position [m]."""
        self.obj_quat = np.asarray(obj_quat, dtype=np.float64).reshape(-1, 4)
        """[T, 4] object orientation, xyzw."""
        self.fps = float(fps)
        """Frame rate [1/s]."""
        self.wrist_offset = np.zeros(3) if wrist_offset is None else np.asarray(wrist_offset, dtype=np.float64).reshape(3)
        """[3] added to ``transl`` to give the wrist joint position [m]."""
        self.object = object_name
        """Object asset name, or ``None``."""

    @property
    def num_frames(self) -> int:
        return len(self.global_orient)

    @property
    def wrist_pos(self) -> np.ndarray:
        """[T, 3] wrist joint position [m]."""
        return self.transl + self.wrist_offset

    def arrays(self, object_orientation: str = "quaternion") -> dict:
        """The file's keys: ``obj_orient`` as xyzw quaternions [T, 4] or axis-angle [T, 3]."""
        if object_orientation not in ("quaternion", "axis_angle"):
            raise ValueError(f"object_orientation must be 'quaternion' or 'axis_angle', got {object_orientation!r}")
        out = {
            "global_orient": self.global_orient, "hand_pose": self.hand_pose.reshape(-1, 3 * MANO_JOINTS), "transl": self.transl,
            "obj_transl": self.obj_transl,
            "obj_orient": self.obj_quat if object_orientation == "quaternion" else quat_to_rotvec(self.obj_quat),
            "fps": np.float64(self.fps), "wrist_offset": self.wrist_offset, "side": "right",
        }
        if object_orientation == "quaternion":
            out["quat_order"] = "xyzw"
        if self.object is not None:
            out["object"] = self.object
        return out


def write_motion(path: str, seq: MotionSequence, object_orientation: str = "quaternion") -> str:
    """Write ``seq`` as ``.npz`` (no pickles) or ``.json`` (by the extension), atomically; returns ``path``."""
    ext = os.path.splitext(path)[1].lower()
    arrays = seq.arrays(object_orientation)
    if ext == ".npz":
        buf = io.BytesIO()
        np.savez_compressed(buf, **{k: np.asarray(v) for k, v in arrays.items()})
        atomic_write_bytes(path, buf.getvalue())
    elif ext == ".json":
        atomic_write_text(path, json.dumps({k: (v.tolist() if isinstance(v, np.ndarray) else (float(v) if isinstance(v, np.floating) else v))
                                            for k, v in arrays.items()}) + "\n")
    else:
        raise MotionError(f"{path}: unknown motion format '{ext}' (expected {' or '.join(MOTION_FORMATS)})")
    return path


def _load_raw(path: str) -> dict:
    ext = os.path.splitext(path)[1].lower()
    if ext not in MOTION_FORMATS:
        raise MotionError(f"{path}: unknown motion format '{ext or '(none)'}' (expected {' or '.join(MOTION_FORMATS)})")
    if not os.path.isfile(path):
        raise MotionError(f"{path}: no such motion file")
    if ext == ".json":
        try:
            with open(path) as f:
                data = json.load(f)
        except (OSError, UnicodeDecodeError) as e:
            raise MotionError(f"{path}: cannot read motion file: {e}") from None
        except json.JSONDecodeError as e:
            raise MotionError(f"{path}: invalid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
        if not isinstance(data, dict):
            raise MotionError(f"{path}: expected a JSON object of arrays, got a JSON {type(data).__name__}")
        return data
    try:
        z = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise MotionError(f"{path}: cannot read motion file: {str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
    out = {}
    with z:
        for key in z.files:
            try:
                out[key] = z[key]
            except ValueError:
                raise MotionError(f"{path}: key '{key}' holds Python objects (a pickle), which are not read: store plain numeric arrays and strings") from None
            except (OSError, EOFError, zipfile.BadZipFile) as e:
                raise MotionError(f"{path}: cannot read key '{key}': {e}") from None
    return out


def _string(data: dict, key: str, path: str, default: str | None) -> str | None:
    if key not in data:
        return default
    v = data[key]
    if isinstance(v, np.ndarray) and v.ndim == 0 and v.dtype.kind == "U":
        v = str(v)
    if not isinstance(v, str):
        raise MotionError(f"{path}: key '{key}' must be a string")
    return v


def _array(data: dict, key: str, path: str) -> np.ndarray:
    v = data[key]
    try:
        a = np.asarray(v)
    except ValueError:
        a = None
    if a is None or a.dtype.kind not in "fiu":
        raise MotionError(f"{path}: key '{key}' is not a numeric array")
    a = a.astype(np.float64)
    if not np.all(np.isfinite(a)):
        if a.ndim == 0:
            raise MotionError(f"{path}: key '{key}' is not finite")
        bad = int(np.flatnonzero(~np.isfinite(a).reshape(a.shape[0], -1).all(axis=1))[0])
        raise MotionError(f"{path}: key '{key}' holds non-finite values (first at frame {bad})")
    return a


def read_motion(path: str, expect_object: str | None = None) -> MotionSequence:
    """Read and check a motion file (see the module docstring for the keys).

    Args:
        path: ``.npz`` or ``.json``.
        expect_object: the object asset name the sequence must be for (its ``object`` key, when present).

    Raises:
        MotionError: naming the file and the key (unknown format, missing key, wrong shape, frame counts that
            differ, non-finite values, non-unit quaternions, fps not positive, object mismatch, a left hand,
            pickled objects).
    """
    data = _load_raw(path)
    for key in REQUIRED_KEYS:
        if key not in data:
            raise MotionError(f"{path}: missing key '{key}' (required: {', '.join(REQUIRED_KEYS)})")
    unknown = sorted(set(data) - set(REQUIRED_KEYS) - set(OPTIONAL_KEYS))
    if unknown:
        raise MotionError(f"{path}: unknown key '{unknown[0]}' (keys: {', '.join(REQUIRED_KEYS + OPTIONAL_KEYS)})")
    side = _string(data, "side", path, "right")
    if side != "right":
        raise MotionError(f"{path}: key 'side' is {side!r}: only right hands are read (mirror a left hand to a right one first)")
    order = _string(data, "quat_order", path, "xyzw")
    if order not in ("xyzw", "wxyz"):
        raise MotionError(f"{path}: key 'quat_order' is {order!r}, expected 'xyzw' or 'wxyz'")
    name = _string(data, "object", path, None)
    if expect_object is not None and name is not None and name != expect_object:
        raise MotionError(f"{path}: key 'object' is '{name}', not '{expect_object}' (--object)")
    fps = _array(data, "fps", path)
    if fps.size != 1:
        raise MotionError(f"{path}: key 'fps' has shape {fps.shape}, expected a scalar")
    fps = float(fps.reshape(()))
    if not fps > 0.0:
        raise MotionError(f"{path}: key 'fps' is {fps:g}, expected a positive frame rate")
    a = {k: _array(data, k, path) for k in ("global_orient", "hand_pose", "transl", "obj_transl", "obj_orient")}
    n = a["global_orient"].shape[0] if a["global_orient"].ndim >= 1 else 0
    expected = {"global_orient": ((3,),), "hand_pose": ((3 * MANO_JOINTS,), (MANO_JOINTS, 3)), "transl": ((3,),), "obj_transl": ((3,),),
                "obj_orient": ((3,), (4,))}
    for key, shapes in expected.items():
        v = a[key]
        if v.ndim < 1 or tuple(v.shape[1:]) not in shapes:
            want = " or ".join("(T, " + ", ".join(map(str, s)) + ")" for s in shapes)
            raise MotionError(f"{path}: key '{key}' has shape {tuple(v.shape)}, expected {want}")
        if v.shape[0] != n:
            raise MotionError(f"{path}: key '{key}' has {v.shape[0]} frames, but 'global_orient' has {n}")
    if n < 2:
        raise MotionError(f"{path}: key 'global_orient' has {n} frames, expected at least 2")
    orient = a["obj_orient"]
    if orient.shape[1] == 4:
        norm = np.linalg.norm(orient, axis=-1)
        bad = np.abs(norm - 1.0) > QUAT_TOL
        if bad.any():
            f = int(np.argmax(bad))
            raise MotionError(f"{path}: key 'obj_orient' holds non-unit quaternions (|q| = {norm[f]:.4f} at frame {f})")
        quat = orient / norm[:, None]
        if order == "wxyz":
            quat = quat[:, [1, 2, 3, 0]]
    else:
        if "quat_order" in data:
            raise MotionError(f"{path}: key 'quat_order' is given, but 'obj_orient' is axis-angle (T, 3)")
        quat = quat_from_rotvec(orient)
    offset = np.zeros(3)
    if "wrist_offset" in data:
        offset = _array(data, "wrist_offset", path)
        if offset.shape != (3,):
            raise MotionError(f"{path}: key 'wrist_offset' has shape {offset.shape}, expected (3,)")
    return MotionSequence(a["global_orient"], a["hand_pose"], a["transl"], a["obj_transl"], quat, fps, offset, name)


# ==========================================================================================================
# resampling
# ==========================================================================================================
def _slerp_rows(q0, q1, s):
    """Per-row SLERP along the shorter arc: q0 ⊗ exp(s · log(q0⁻¹ ⊗ q1)); q0, q1 [..., 4], s [..., 1]."""
    return quat_mul(q0, quat_from_rotvec(s * quat_to_rotvec(quat_mul(quat_conj(q0), q1))))


def resample(seq: MotionSequence, fps: float = FPS) -> MotionSequence:
    """``seq`` at ``fps`` over the same duration (frames k / fps for k = 0 .. floor((T - 1) · fps / fps_in)):
    positions linearly, the root, joint and object rotations by SLERP between the two nearest input frames (a
    frame on an input sample is that sample exactly)."""
    n = int(math.floor((seq.num_frames - 1) * fps / seq.fps + 1e-9)) + 1
    u = np.arange(n) * (seq.fps / fps)
    i0 = np.minimum(np.floor(u + 1e-9).astype(np.int64), seq.num_frames - 2)
    s = np.clip(u - i0, 0.0, 1.0)
    on = np.abs(s) < 1e-9
    i1 = i0 + 1

    def lin(x):
        return x[i0] + s.reshape((-1,) + (1,) * (x.ndim - 1)) * (x[i1] - x[i0])

    def rot(q):
        sq = s.reshape((-1,) + (1,) * (q.ndim - 1))
        out = _slerp_rows(q[i0], q[i1], sq)
        out[on] = q[i0][on]
        return quat_normalize(out)

    g = rot(quat_from_rotvec(seq.global_orient))
    j = rot(quat_from_rotvec(seq.hand_pose))
    o = rot(seq.obj_quat)
    out = MotionSequence(quat_to_rotvec(g), quat_to_rotvec(j), lin(seq.transl), lin(seq.obj_transl), o, fps, seq.wrist_offset, seq.object)
    out.global_orient[on] = seq.global_orient[i0][on]
    out.hand_pose[on] = seq.hand_pose[i0][on]
    return out


def to_z_up(seq: MotionSequence, up_axis: str) -> MotionSequence:
    """``seq`` in a z-up world: ``up_axis="y"`` rotates everything by +90° about x (y -> z); ``"z"`` is unchanged."""
    if up_axis not in UP_AXES:
        raise ValueError(f"up_axis must be one of {UP_AXES}, got {up_axis!r}")
    if up_axis == "z":
        return seq
    r = np.array([math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4)])
    g = quat_to_rotvec(quat_mul(r, quat_from_rotvec(seq.global_orient)))
    wrist = quat_rotate(r, seq.wrist_pos)
    return MotionSequence(g, seq.hand_pose, wrist - seq.wrist_offset, quat_rotate(r, seq.obj_transl), quat_mul(r, seq.obj_quat), seq.fps,
                          seq.wrist_offset, seq.object)


# ==========================================================================================================
# MANO rotations -> a MANO-topology hand's joint angles
# ==========================================================================================================
def mano_dof_names() -> list[str]:
    """The 45 finger DoF names of a MANO-topology hand (MANO's joint order, abduction/flexion/twist)."""
    return [f"{f}{level}_{k}" for f in MANO_FINGERS for level in (1, 2, 3) for k in ("abd", "flex", "twist")]


def is_mano_topology(spec) -> bool:
    """Whether ``spec`` has MANO's 15 finger joints with this project's abduction (z), flexion (y), twist (-x) axes."""
    dofs = spec.finger_dofs
    if [d.name for d in dofs] != mano_dof_names():
        return False
    axes = np.array([d.axis for d in dofs], dtype=np.float64).reshape(MANO_JOINTS, 3, 3)
    return bool(np.allclose(axes, np.broadcast_to(np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], dtype=np.float64), axes.shape)))


def _rest_frames(spec) -> np.ndarray:
    """[15, 3, 3] F_c: each finger body's rest orientation in MANO's canonical axes, MANO's joint order."""
    hg = hand_geometry(spec)
    _, rot = hg.bodies(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(spec.num_finger_dofs))
    bodies = [hg.body_index[f"{f}{level}"] for f in MANO_FINGERS for level in (1, 2, 3)]
    return MANO_TO_WRIST @ rot[bodies]


def _joint_angles(m: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Angles (abd, flex, twist) [..., 3] of joint rotations m [..., 3, 3] = Rz(abd)·Ry(flex)·Rx(-twist): of the two
    solutions, the one closer to the limits [3] (the one with |flex| <= π/2 on a tie)."""
    flex = np.arcsin(np.clip(-m[..., 2, 0], -1.0, 1.0))
    c = np.cos(flex)
    near = np.abs(c) < 1e-9  # gimbal lock: flex ±90°, put everything into abduction
    abd = np.where(near, np.arctan2(-m[..., 0, 1], m[..., 1, 1]), np.arctan2(m[..., 1, 0], m[..., 0, 0]))
    twist = np.where(near, 0.0, -np.arctan2(m[..., 2, 1], m[..., 2, 2]))
    a = np.stack([abd, flex, twist], axis=-1)

    def wrap(x):
        return (x + np.pi) % (2.0 * np.pi) - np.pi

    b = np.stack([wrap(abd + np.pi), wrap(np.pi - flex), wrap(twist + np.pi)], axis=-1)

    def violation(x):
        return (np.maximum(lower - x, 0.0) + np.maximum(x - upper, 0.0)).sum(axis=-1)

    return np.where((violation(b) < violation(a) - 1e-12)[..., None], b, a)


def mano_to_hand(spec, global_orient, hand_pose) -> tuple[np.ndarray, np.ndarray]:
    """A MANO-topology hand's wrist orientation and (unclipped) finger angles from MANO rotations.

    Args:
        spec: a hand with :func:`is_mano_topology`.
        global_orient: [T, 3] MANO root orientation, axis-angle [rad].
        hand_pose: [T, 15, 3] MANO joint rotations, axis-angle [rad].

    Returns:
        (wrist_quat [T, 4] xyzw, finger_q [T, 45] [rad] in ``spec``'s DoF order).
    """
    f = _rest_frames(spec)
    a = quat_to_matrix(quat_from_rotvec(global_orient))
    wrist = quat_from_matrix(a @ MANO_TO_WRIST)
    r = quat_to_matrix(quat_from_rotvec(np.asarray(hand_pose, dtype=np.float64)))  # [T, 15, 3, 3]
    local = np.einsum("jba,tjbc,jcd->tjad", f, r, f)  # F^T R F
    hg = hand_geometry(spec)
    lo, hi = hg.q_lower.reshape(MANO_JOINTS, 3), hg.q_upper.reshape(MANO_JOINTS, 3)
    q = _joint_angles(local, lo, hi)
    return wrist, q.reshape(len(q), 3 * MANO_JOINTS)


def hand_to_mano(spec, wrist_quat, finger_q) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of :func:`mano_to_hand`: MANO (global_orient [T, 3], hand_pose [T, 15, 3]) axis-angles of a
    MANO-topology hand's wrist orientations [T, 4] and finger angles [T, 45]."""
    f = _rest_frames(spec)
    hg = hand_geometry(spec)
    q = np.asarray(finger_q, dtype=np.float64)
    mats = hg.bodies(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), q)[1]
    bodies = [hg.body_index[f"{n}{level}"] for n in MANO_FINGERS for level in (1, 2, 3)]
    # joint rotation in the body's joint frame: (rest orientation)^T · (posed orientation) relative to the parent
    parent = np.array([hg.parent[b] for b in bodies])
    rest = hg.bodies(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(spec.num_finger_dofs))[1]
    rel = np.einsum("tjba,tjbc->tjac", mats[:, parent], mats[:, bodies])
    rel_rest = np.einsum("jba,jbc->jac", rest[parent], rest[bodies])
    joint = np.einsum("jba,tjbc->tjac", rel_rest, rel)
    r = np.einsum("jab,tjbc,jdc->tjad", f, joint, f)  # F Q F^T
    g = quat_to_matrix(quat_normalize(wrist_quat)) @ MANO_TO_WRIST.T
    return quat_to_rotvec(quat_from_matrix(g)), quat_to_rotvec(quat_from_matrix(r))


# ==========================================================================================================
# table support
# ==========================================================================================================
def _at_rest(obj_pos, obj_quat, fps: float) -> np.ndarray:
    """[T] bool: the object moves slower than :data:`REST_SPEED` and turns slower than :data:`REST_SPIN`."""
    v = np.linalg.norm(np.gradient(obj_pos, axis=0), axis=-1) * fps
    dq = quat_mul(quat_conj(obj_quat[:-1]), obj_quat[1:])
    w = np.linalg.norm(quat_to_rotvec(dq), axis=-1) * fps
    w = np.concatenate([w[:1], np.maximum(w[:-1], w[1:]), w[-1:]])  # per frame: the faster of its two intervals
    return (v < REST_SPEED) & (w < REST_SPIN)


def repair_support(obj, spec, wrist_pos, wrist_quat, finger_q, obj_pos, obj_quat, fps: float, contact_threshold: float,
                   tol: float = SUPPORT_TOL, repair: bool = True) -> tuple[np.ndarray, np.ndarray, dict]:
    """Put the object on the table where the motion leaves it below or above it, and say what changed.

    1. Offset: where the object is at rest and not touched by a fingertip, its lowest collider point should be on
       the table (z = 0). If its median height there is off by more than ``tol``, hand and object move together by
       that much (a capture whose table is not at z = 0), or the object alone when that leaves fewer frames where
       it moves with no fingertip touching it or the hand is inside it (an object whose pose is off, the hand's
       being right).
    2. Penetration: a frame whose object still dips more than ``tol`` below the table lifts the object out; when
       the hand touches it in that frame, the hand moves with it.
    3. Floating: a frame where the object rests untouched more than ``tol`` above the table lowers it onto it.
    What cannot be repaired is reported: the object moving untouched above the table (in flight, or the data
    lost the hand), hand keypoints below the table, hand-object interpenetration.

    Args:
        obj: :class:`~hot_warp.hop.skills.ObjectModel`.
        spec: the (MANO-topology) hand of ``finger_q``, for the contact test.
        wrist_pos, wrist_quat, finger_q: [T, 3], [T, 4], [T, D] the hand.
        obj_pos, obj_quat: [T, 3], [T, 4] the object.
        fps: frame rate [1/s].
        contact_threshold: fingertip-object distance that counts as touching [m].
        tol: tolerance [m].
        repair: False reports the problems without changing anything.

    Returns:
        (wrist_pos, obj_pos, report): the repaired positions and ``{"changes": [...], "unrepaired": [...]}``, each
        entry a dict with ``kind``, ``frames`` (count), a size [m] and a one-line ``text``.
    """
    hg = hand_geometry(spec)
    wrist_pos = np.array(wrist_pos, dtype=np.float64)
    obj_pos = np.array(obj_pos, dtype=np.float64)
    bp, br = hg.bodies(wrist_pos, wrist_quat, finger_q)

    def touching(op):
        return hg.contacts(bp, br, obj, op, obj_quat, contact_threshold).any(axis=-1)

    touched = touching(obj_pos)
    still = _at_rest(obj_pos, obj_quat, fps)
    rest = still & ~touched
    changes, unrepaired = [], []
    low = obj.lowest_z(obj_pos, obj_quat)
    if rest.any():
        z = float(np.median(low[rest]))
        if abs(z) > tol:
            # the table is off (move hand and object) or the object is (move it alone): the choice that leaves fewer
            # frames where the object moves with no fingertip on it or the hand is inside it; the table on a tie
            shifted = obj_pos - np.array([0.0, 0.0, z])
            touched_obj = touching(shifted)

            def bad_frames(op, tch):
                return int((~still & ~tch).sum()) + int((hg.clearance(bp, br, obj, op, obj_quat) < -tol).sum())

            alone = bad_frames(shifted, touched_obj) < bad_frames(obj_pos, touched)
            where = "below" if z < 0 else "above"
            verb = "lifted" if z < 0 else "lowered"
            what = "the object alone (the hand then holds it where it moves)" if alone else "hand and object"
            changes.append({"kind": "object_offset" if alone else "scene_offset", "frames": int(len(low)), "dz": -z,
                            "text": f"the object rests {100 * abs(z):.1f} cm {where} the table in {int(rest.sum())} frames: {verb} {what} by {100 * abs(z):.1f} cm"})
            if repair:
                obj_pos = shifted
                if alone:
                    touched = touched_obj
                    rest = still & ~touched
                else:
                    wrist_pos[:, 2] -= z
                low = low - z
    below = low < -tol
    if below.any():
        depth = -low
        text = (f"the object dips up to {100 * depth[below].max():.1f} cm into the table in {int(below.sum())} frames: lifted it there"
                f"{f' (with the hand in the {int((below & touched).sum())} frames it touches it)' if (below & touched).any() else ''}")
        changes.append({"kind": "lift", "frames": int(below.sum()), "dz_max": float(depth[below].max()), "text": text})
        if repair:
            obj_pos[below, 2] += depth[below]
            hold = below & touched
            wrist_pos[hold, 2] += depth[hold]
            low = np.where(below, 0.0, low)
    floating = rest & (low > tol)
    if floating.any():
        text = f"the object rests untouched up to {100 * low[floating].max():.1f} cm above the table in {int(floating.sum())} frames: lowered it there"
        changes.append({"kind": "lower", "frames": int(floating.sum()), "dz_max": float(low[floating].max()), "text": text})
        if repair:
            obj_pos[floating, 2] -= low[floating]
            low = np.where(floating, 0.0, low)
    flying = ~touched & ~rest & (low > tol)
    if flying.any():
        unrepaired.append({"kind": "unsupported", "frames": int(flying.sum()), "z_max": float(low[flying].max()),
                           "text": f"the object moves untouched above the table in {int(flying.sum())} frames (in flight, or no hand holds it)"})
    bp, br = hg.bodies(wrist_pos, wrist_quat, finger_q)
    kp_low = hg.keypoints(bp, br)[..., 2].min(axis=-1)
    if (kp_low < -tol).any():
        bad = kp_low < -tol
        unrepaired.append({"kind": "hand_below_table", "frames": int(bad.sum()), "depth_max": float(-kp_low[bad].min()),
                           "text": f"hand keypoints are up to {100 * -kp_low[bad].min():.1f} cm below the table in {int(bad.sum())} frames"})
    clearance = hg.clearance(bp, br, obj, obj_pos, obj_quat)
    if (clearance < -tol).any():
        bad = clearance < -tol
        unrepaired.append({"kind": "hand_in_object", "frames": int(bad.sum()), "depth_max": float(-clearance.min()),
                           "text": f"the hand is up to {100 * -clearance.min():.1f} cm inside the object in {int(bad.sum())} frames"})
    return wrist_pos, obj_pos, {"changes": changes, "unrepaired": unrepaired}


# ==========================================================================================================
# the whole import
# ==========================================================================================================
def import_motion(path: str, spec, obj, *, mano_spec=None, contact_threshold: float | None = None, keypoint_map: dict | None = None,
                  up_axis: str = "z", repair: bool = True, skill: str = "motion", retarget_cfg: RetargetConfig | None = None) -> tuple[dict, dict]:
    """A clip of hand ``spec`` from a motion file (see the module docstring).

    Args:
        path: the motion file.
        spec: the hand of the clip (MANO topology: joint angles converted; any other: retargeted).
        obj: :class:`~hot_warp.hop.skills.ObjectModel` (its name must match the file's ``object``).
        mano_spec: the MANO-topology hand that carries the MANO rotations when ``spec`` is another hand
            (default: the installed ``mano``).
        contact_threshold: fingertip-object distance labelled as contact [m] (default ``SkillConfig``'s 6 mm).
        keypoint_map: MANO keypoint name -> ``spec`` keypoint name (default ``spec.mano_keypoint_map``).
        up_axis: the file's up axis (``z`` or ``y``).
        repair: repair the table support (:func:`repair_support`); False only reports.
        skill: the clip's skill name.
        retarget_cfg: retargeting weights.

    Returns:
        (clip dict, report dict: ``file``, ``fps_in``, ``frames_in``, ``frames``, ``seconds``, ``up_axis``, ``hand``,
        ``mode`` (``mano`` or ``retarget``), ``joint_limits``, ``retarget`` (residuals [m]) or ``None``, ``support``,
        ``contact_fraction``, ``contact_threshold``).

    Raises:
        MotionError: a bad file.
        ValueError: no keypoint map for a retargeted hand.
    """
    cfg = SkillConfig() if contact_threshold is None else SkillConfig(contact_threshold=float(contact_threshold))
    raw = read_motion(path, expect_object=obj.name)
    seq = resample(to_z_up(raw, up_axis), FPS)
    source = spec if is_mano_topology(spec) else mano_spec
    if source is None:
        source = load_hand_spec("mano")
    if not is_mano_topology(source):
        raise ValueError(f"hand '{source.name}' is not a MANO-topology hand: it cannot carry MANO rotations")
    wrist_quat, q_raw = mano_to_hand(source, seq.global_orient, seq.hand_pose)
    hg = hand_geometry(source)
    q_src = np.clip(q_raw, hg.q_lower, hg.q_upper)
    wrist_pos, obj_pos, support = repair_support(obj, source, seq.wrist_pos, wrist_quat, q_src, seq.obj_transl, seq.obj_quat, FPS,
                                                 cfg.contact_threshold, repair=repair)
    beyond = np.maximum(q_raw - hg.q_upper, hg.q_lower - q_raw)
    clipped = beyond > 1e-9
    names = [d.name for d in source.finger_dofs]
    worst = int(np.argmax(beyond.max(axis=0))) if clipped.any() else None
    limits = {"clipped": int(clipped.sum()), "values": int(clipped.size), "max_beyond": float(max(beyond.max(), 0.0)),
              "worst_dof": names[worst] if worst is not None else None}
    report = {"file": os.path.abspath(path), "fps_in": raw.fps, "frames_in": raw.num_frames, "frames": seq.num_frames,
              "seconds": (seq.num_frames - 1) / FPS, "up_axis": up_axis, "hand": spec.name, "joint_limits": limits, "support": support,
              "contact_threshold": cfg.contact_threshold}
    if source is spec:
        report.update(mode="mano", retarget=None)
        out_pos, out_quat, out_q = wrist_pos, wrist_quat, q_src
    else:
        rt = retarget_from_mano(spec, source, wrist_pos, wrist_quat, q_src, keypoint_map, retarget_cfg)
        tips = [i for i, nm in enumerate(rt["names"]) if nm.endswith("_tip")]
        res = rt["residual"]
        report.update(mode="retarget", retarget={
            "source_hand": source.name, "keypoints": rt["names"],
            "tip_error_mean": float(res[:, tips].mean()), "tip_error_max": float(res[:, tips].max()),
            "per_keypoint_mean": {nm: float(res[:, i].mean()) for i, nm in enumerate(rt["names"])},
            "per_keypoint_max": {nm: float(res[:, i].max()) for i, nm in enumerate(rt["names"])},
            "wrist_offset_mean": float(rt["wrist_offset"].mean()), "wrist_offset_max": float(rt["wrist_offset"].max()),
            "iterations_mean": float(rt["iterations"].mean())})
        out_pos, out_quat, out_q = rt["wrist_pos"], rt["wrist_quat"], rt["finger_q"]
    clip = finish_clip(spec, obj, cfg, skill, out_pos, out_quat, out_q, obj_pos, seq.obj_quat,
                       meta={"composition": skill, "source": os.path.basename(path)})
    report["contact_fraction"] = {t: float(clip["contact"][:, i].mean()) for i, t in enumerate(spec.fingertips)}
    return clip, report


def format_report(report: dict) -> list[str]:
    """One line per finding of :func:`import_motion`'s report (lengths in cm, angles in degrees)."""
    r = report
    lines = [f"{os.path.basename(r['file'])}: {r['frames_in']} frames at {r['fps_in']:g} fps -> {r['frames']} frames at {FPS} fps "
             f"({r['seconds']:.2f} s), hand {r['hand']} ({'MANO joint angles' if r['mode'] == 'mano' else 'retargeted'})"]
    lim = r["joint_limits"]
    if lim["clipped"]:
        lines.append(f"joint limits: clipped {lim['clipped']} of {lim['values']} angles, up to {math.degrees(lim['max_beyond']):.1f}° beyond "
                     f"({lim['worst_dof']})")
    rt = r.get("retarget")
    if rt:
        per = ", ".join(f"{k} {100 * v:.2f}" for k, v in rt["per_keypoint_mean"].items() if k.endswith("_tip"))
        lines.append(f"retarget from {rt['source_hand']}: fingertip error mean {100 * rt['tip_error_mean']:.2f} cm, max "
                     f"{100 * rt['tip_error_max']:.2f} cm ({per}); wrist moved {100 * rt['wrist_offset_mean']:.2f} cm on average")
    for c in r["support"]["changes"]:
        lines.append(f"repaired: {c['text']}")
    for c in r["support"]["unrepaired"]:
        lines.append(f"not repaired: {c['text']}")
    tips = ", ".join(f"{k} {v:.2f}" for k, v in r["contact_fraction"].items())
    lines.append(f"contact (within {1000 * r['contact_threshold']:.0f} mm): share of frames per fingertip {tips}")
    return lines
