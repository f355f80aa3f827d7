"""Build a MANO-topology hand from a user-supplied ``MANO_RIGHT.pkl`` (the MANO model is not shipped).

The pickle is the dict that MANO distributes (Romero, Tzionas & Black, "Embodied Hands", SIGGRAPH Asia
2017, https://mano.is.tue.mpg.de): ``v_template`` (778, 3) mean-shape vertices [m], ``J_regressor``
(16, 778) dense or ``scipy.sparse``, ``kintree_table`` (2, 16), ``f`` (1538, 3) faces, ``weights``
(778, 16) skinning weights (``posedirs``/``shapedirs`` are not needed: the template is used in its rest pose
with the mean shape). Files saved with ``chumpy`` objects must first be converted to plain NumPy (load them
once with chumpy installed and re-pickle every value with ``np.asarray``).

Construction:

* joints J = J_regressor · v_template, MANO's order (0 wrist, 1–3 index, 4–6 middle, 7–9 pinky, 10–12 ring,
  13–15 thumb); fingertips are the template vertices :data:`TIP_VERTICES` (the ids commonly used with
  MANO: thumb 744, index 320, middle 443, ring 554, pinky 671);
* MANO's frame (y up-ish, the flat template's fingers along x) is rotated into hot_warp's wrist frame by
  :func:`mano_to_wrist_frame`: origin at the wrist joint, x along wrist → middle1, z the dorsal palm
  normal z ∝ (pinky1 − wrist) × (index1 − wrist) orthogonalised against x, y = z × x (towards the thumb);
* each finger body sits at its joint with x along the bone to the next joint (or the fingertip vertex), the
  dorsal hint of :mod:`hot_warp.assets.mano_hand` (z for fingers, ``THUMB_UP_HINT`` for the thumb);
* capsule radii are the median distance from the bone of the template vertices skinned (weights argmax) to
  that joint, clamped to [4, 20] mm; the palm is a box around the wrist-skinned vertices (2nd–98th
  percentiles) plus the procedural wrist capsule;
* joints, limits, gains and armature are those of the procedural MANO hand
  (:mod:`hot_warp.assets.mano_hand`): three DoF (abduction, flexion, twist) per finger joint, 45 finger DoF
  + 6 wrist = 51; keypoints are MANO's 21 (``hot_warp.constants.MANO_KEYPOINT_NAMES``).
"""

from __future__ import annotations

import os
import pickle

import numpy as np

from ..constants import MANO_KEYPOINT_NAMES
from .errors import AssetError
from ..rotations import quat_mul, quat_to_matrix
from .hand_spec import BodySpec, Box, Capsule, HandSpec, Keypoint, frame_from_x
from .mano_hand import wrist_body
from .mano_hand import FINGER_ARMATURE, FINGER_ORDER, THUMB_UP_HINT, _dofs

NUM_VERTICES = 778
NUM_JOINTS = 16
NUM_FACES = 1538
TIP_VERTICES = {"thumb": 744, "index": 320, "middle": 443, "ring": 554, "pinky": 671}
"""Template vertex id of each fingertip."""
MANO_PARENTS = (-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14)
"""Parent of each MANO joint (``kintree_table[0]``; the wrist's parent is MANO's 2**32 - 1)."""
FINGER_JOINTS = {"index": (1, 2, 3), "middle": (4, 5, 6), "pinky": (7, 8, 9), "ring": (10, 11, 12), "thumb": (13, 14, 15)}
RADIUS_RANGE = (0.004, 0.020)
"""Clamp [m] of the fitted finger capsule radii."""
REQUIRED_KEYS = {
    "v_template": (NUM_VERTICES, 3),
    "J_regressor": (NUM_JOINTS, NUM_VERTICES),
    "kintree_table": (2, NUM_JOINTS),
    "f": (None, 3),
    "weights": (NUM_VERTICES, NUM_JOINTS),
}
"""Keys read from the pickle and their shapes (``None``: any length)."""


def _err(path: str, problem: str) -> AssetError:
    return AssetError(f"{path}: {' '.join(str(problem).split())}")


def load_mano_pkl(path: str) -> dict[str, np.ndarray]:
    """Read and check a MANO pickle.

    Args:
        path: ``MANO_RIGHT.pkl``.

    Returns:
        Dense float64/int arrays for the keys of :data:`REQUIRED_KEYS`.

    Raises:
        AssetError: missing file, unreadable pickle, chumpy objects, missing or malformed keys.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise _err(path, "file not found")
    try:
        with open(path, "rb") as f:
            data = pickle.load(f, encoding="latin1")
    except ModuleNotFoundError as e:
        if "chumpy" in str(e):
            raise _err(
                path,
                "the pickle holds chumpy objects; convert it to plain numpy "
                "(load it once with chumpy and re-pickle each value with np.asarray)",
            ) from None
        raise _err(path, f"the pickle needs a module that is not installed: {e.name}") from None
    except Exception as e:  # noqa: BLE001 - a broken pickle can raise almost anything
        raise _err(path, f"not a readable pickle: {type(e).__name__}: {e}") from None
    if not isinstance(data, dict):
        raise _err(path, f"expected a dict of arrays, got {type(data).__name__}")
    out = {}
    for key, shape in REQUIRED_KEYS.items():
        if key not in data:
            raise _err(path, f"missing key '{key}'")
        value = data[key]
        if type(value).__module__.startswith("chumpy"):
            raise _err(path, f"key '{key}' is a chumpy object; convert the pickle to plain numpy (np.asarray on each value)")
        if hasattr(value, "toarray"):
            value = value.toarray()
        try:
            arr = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise _err(path, f"key '{key}' is not a numeric array") from None
        if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape, strict=True)):
            want = "x".join("N" if s is None else str(s) for s in shape)
            raise _err(path, f"key '{key}' has shape {tuple(arr.shape)}, expected ({want})")
        if not np.all(np.isfinite(arr)):
            raise _err(path, f"key '{key}' has non-finite values")
        out[key] = arr
    parents = out["kintree_table"][0].astype(np.int64)
    parents[0] = -1
    if tuple(int(p) for p in parents) != MANO_PARENTS:
        raise _err(path, "key 'kintree_table' is not MANO's joint tree (wrist, index, middle, pinky, ring, thumb chains)")
    faces = out["f"]
    if faces.min() < 0 or faces.max() >= NUM_VERTICES:
        raise _err(path, "key 'f' has vertex indices outside [0, 778)")
    return out


def mano_to_wrist_frame(joints: np.ndarray) -> np.ndarray:
    """Rotation [3, 3] taking MANO-frame vectors to hot_warp's wrist frame (x fingers, y thumb, z dorsal).

    Args:
        joints: MANO joints [16, 3] in MANO's frame.

    Returns:
        R with rows = the wrist frame's x, y, z axes in MANO's frame (v_wrist = R · v_mano).
    """
    w = joints[0]
    x = joints[4] - w
    x = x / np.linalg.norm(x)
    z = np.cross(joints[7] - w, joints[1] - w)
    z = z - (z @ x) * x
    z = z / np.linalg.norm(z)
    y = np.cross(z, x)
    return np.stack([x, y, z])


def _segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip((points - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


def build_mano_from_pkl(path: str, name: str = "mano_user") -> HandSpec:
    """A MANO-topology :class:`HandSpec` from a user's ``MANO_RIGHT.pkl`` (see the module doc).

    Args:
        path: the pickle.
        name: hand name (default ``mano_user``).

    Returns:
        The validated spec (16 bodies, 45 finger DoF + 6 wrist = 51 DoF, MANO's 21 keypoints).

    Raises:
        AssetError: bad file (one line naming it and the problem).
    """
    data = load_mano_pkl(path)
    v_mano, jreg, weights = data["v_template"], data["J_regressor"], data["weights"]
    j_mano = jreg @ v_mano
    rot = mano_to_wrist_frame(j_mano)
    joints = (j_mano - j_mano[0]) @ rot.T
    verts = (v_mano - j_mano[0]) @ rot.T
    if joints[13, 1] <= 0.0:
        raise _err(path, "the thumb is not on the +y side of the derived wrist frame: not a right hand (MANO_RIGHT.pkl expected)")
    owner = np.argmax(weights, axis=1)
    tips = {f: verts[TIP_VERTICES[f]] for f in FINGER_ORDER}

    palm_v = verts[owner == 0]
    if len(palm_v) < 4:
        raise _err(path, "key 'weights' assigns fewer than 4 vertices to the wrist")
    lo, hi = np.percentile(palm_v, 2, axis=0), np.percentile(palm_v, 98, axis=0)
    palm = wrist_body(Box(tuple(float(v) for v in 0.5 * (lo + hi)), tuple(float(v) for v in np.maximum(0.5 * (hi - lo), 0.005))))
    bodies = [palm]
    world_quat = {"wrist": np.array([0.0, 0.0, 0.0, 1.0])}
    world_pos = {"wrist": np.zeros(3)}
    tip_length = {}
    for finger in FINGER_ORDER:
        ids = FINGER_JOINTS[finger]
        kinds = ("thumb_cmc", "thumb_mcp", "thumb_ip") if finger == "thumb" else ("mcp", "pip", "dip")
        up = THUMB_UP_HINT if finger == "thumb" else (0.0, 0.0, 1.0)
        parent = "wrist"
        for level, jid in enumerate(ids, start=1):
            body = f"{finger}{level}"
            start = joints[jid]
            end = joints[ids[level]] if level < 3 else tips[finger]
            bone = end - start
            length = float(np.linalg.norm(bone))
            if length < 1e-4:
                raise _err(path, f"joint '{body}' coincides with its child; the template or J_regressor is degenerate")
            q = frame_from_x(bone, up)
            pq = world_quat[parent]
            rp = quat_to_matrix(pq)
            origin_pos = rp.T @ (start - world_pos[parent])
            origin_quat = quat_mul(pq * np.array([-1.0, -1.0, -1.0, 1.0]), q)
            skinned = verts[owner == jid]
            if len(skinned):
                radius = float(np.median(_segment_distance(skinned, start, end)))
            else:
                radius = 0.25 * length
            radius = float(np.clip(radius, *RADIUS_RANGE))
            cap_end = max(length - radius, 0.0) if level == 3 else length - 0.2 * radius
            cap_start = min(0.2 * radius, cap_end) if level > 1 else 0.0
            bodies.append(
                BodySpec(
                    name=body,
                    parent=parent,
                    origin_pos=tuple(float(v) for v in origin_pos),
                    origin_quat=tuple(float(v) for v in origin_quat),
                    dofs=_dofs(body, kinds[level - 1], level),
                    capsules=[Capsule((cap_start, 0.0, 0.0), (cap_end, 0.0, 0.0), radius)],
                    armature=FINGER_ARMATURE,
                )
            )
            world_quat[body], world_pos[body] = q, start
            if level == 3:
                tip_length[finger] = length
            parent = body
    keypoints = [Keypoint("wrist", "wrist", (0.0, 0.0, 0.0))]
    keypoints += [Keypoint(f"{f}{k}", f"{f}{k}", (0.0, 0.0, 0.0)) for f in FINGER_ORDER for k in (1, 2, 3)]
    keypoints += [Keypoint(f"{f}_tip", f"{f}3", (tip_length[f], 0.0, 0.0)) for f in FINGER_ORDER]
    spec = HandSpec(
        name=name,
        bodies=bodies,
        keypoints=keypoints,
        fingertips=[f"{f}3" for f in FINGER_ORDER],
        density=1000.0,
        mano_keypoint_map={n: n for n in MANO_KEYPOINT_NAMES},
        source=f"MANO pickle {os.path.basename(os.fspath(path))} (user-supplied)",
        notes="Right hand from the MANO template (rest pose, mean shape); joints and limits of the procedural MANO hand.",
    )
    try:
        spec.validate()
    except ValueError as e:
        raise _err(path, str(e)) from None
    return spec
