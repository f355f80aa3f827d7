"""Keyframe plans (the paper's LLM-based trajectory planning) -> dense hand-object clips.

A plan (JSON, schema :data:`SCHEMA_PATH`, draft 2020-12) lists wrist keypoints, each with a unique ``index``,
a ``position`` [x, y, z] [m], a ``quaternion`` [x, y, z, w] and an ``action`` label, plus the top-level
``grasp_index`` and ``release_index`` (keypoint indices with actions ``grasp``/``release``) and the chosen
``grasp_candidate`` (an index into the grasp set). Example::

    {"task": "move the bottle 20 cm to the left", "object": "bottle", "grasp_candidate": 3,
     "grasp_index": 3, "release_index": 5,
     "keypoints": [
       {"index": 1, "position": [0.0, -0.2, 0.25], "quaternion": [0, 0, 0, 1], "action": "start"},
       {"index": 2, "position": [0.0, -0.1, 0.15], "quaternion": [0, 0, 0, 1], "action": "approach"},
       {"index": 3, "position": [0.0, -0.05, 0.1], "quaternion": [0, 0, 0, 1], "action": "grasp"},
       {"index": 4, "position": [0.1, -0.05, 0.2], "quaternion": [0, 0, 0, 1], "action": "transport"},
       {"index": 5, "position": [0.2, -0.05, 0.1], "quaternion": [0, 0, 0, 1], "action": "release"},
       {"index": 6, "position": [0.2, -0.15, 0.2], "quaternion": [0, 0, 0, 1], "action": "end"}]}

Interpolation (paper appendix "Keyframe-Based Piecewise Bezier Interpolation"): the grasp and release
keypoints split the sorted keypoints into three segments, start->grasp, grasp->release, release->end, each
interpolated independently. Within a segment every keypoint is an anchor; between consecutive anchors A_j,
A_{j+1} a cubic Bezier has inner control points A_j + m_j / 3 and A_{j+1} - m_{j+1} / 3, with tangents m_j from
finite differences of the neighbouring anchors ((A_{j+1} - A_{j-1}) / 2 inside a segment, one-sided at its
ends), so the curve passes through every keypoint and follows the directions the planner proposed.
``samples_per_keypoint`` frames are sampled per keypoint interval and the duplicated boundary samples are
removed, so keypoint j lands exactly on frame j · samples_per_keypoint. Orientations are made
sign-continuous along the sequence and SLERPed per interval with the same parameter (constant when the
rotation is negligible). The trajectory is C0 at the grasp and release boundaries and C1 inside segments.

Fingers and object (HOP replaces the planner's hand with the chosen grasp): the fingers are open (zero)
at the start, close (minimum-jerk) onto the grasp's angles over the last ``close_fraction`` of the
approach, hold until the release, and open over the first ``open_fraction`` of the retreat. The object
sits still at wrist(grasp frame) ∘ grasp⁻¹ until the grasp, moves rigidly with the wrist until the release,
and stays where it was released.

Table support (:func:`check_table`): while it waits to be grasped and after the release the object must rest on
the table (its lowest collider point within :data:`SUPPORT_TOL` of z = 0), and while held it must not pass
through it. ``table="error"`` (the default) rejects a plan that breaks this, naming the keypoint to move;
``table="repair"`` moves the wrist and object vertically instead (by the start's error until the grasp, ramping
linearly to the release's error at the release, that error after it) and records the change in the clip's meta.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np

from hot_warp.rotations import pose_inv, pose_mul, quat_normalize, slerp

from .clips import ClipDataset
from .skills import GraspPose, SkillConfig, finish_clip, hand_geometry, min_jerk

SCHEMA_PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "keyframe_schema.json")
"""The published JSON Schema of a keyframe plan."""
DEFAULT_SAMPLES_PER_KEYPOINT = 20
QUAT_NORM_TOL = 0.05
"""Allowed deviation of a plan quaternion's norm from 1 (it is normalised)."""
SUPPORT_TOL = 0.005
"""The object resting before the grasp and after the release may sit this far below or above the table [m]."""
TABLE_CHECKS = ("error", "repair")


class PlanError(ValueError):
    """A malformed keyframe plan; the message starts with the offending field (e.g. ``keypoints[3].quaternion``)."""


class TableError(PlanError):
    """The object below the table or floating above it; ``phase`` is ``grasp`` (resting before the grasp),
    ``release`` (after it) or ``held`` (carried through the table at ``frame``), ``dz`` the vertical move that
    would fix it [m]."""

    def __init__(self, message: str, phase: str, frame: int, dz: float):
        super().__init__(message)
        self.phase, self.frame, self.dz = phase, frame, dz


# ==========================================================================================================
# validation
# ==========================================================================================================
_SCHEMA_CACHE: dict = {}


def load_schema() -> dict:
    """The keyframe plan JSON Schema (from :data:`SCHEMA_PATH`)."""
    if "schema" not in _SCHEMA_CACHE:
        with open(SCHEMA_PATH) as f:
            _SCHEMA_CACHE["schema"] = json.load(f)
    return _SCHEMA_CACHE["schema"]


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _type_ok(x, t: str) -> bool:
    if t == "object":
        return isinstance(x, dict)
    if t == "array":
        return isinstance(x, list)
    if t == "string":
        return isinstance(x, str)
    if t == "integer":
        return isinstance(x, int) and not isinstance(x, bool)
    if t == "number":
        return _is_number(x)
    if t == "boolean":
        return isinstance(x, bool)
    return True


def _check(x, schema: dict, path: str) -> None:
    """Validate ``x`` against the JSON Schema subset used by the plan schema (type, required, properties,
    items, minItems/maxItems, enum, minimum/maximum); raise :class:`PlanError` naming ``path``."""
    where = path or "plan"
    t = schema.get("type")
    fixed_numbers = t == "array" and schema.get("items", {}).get("type") == "number" and schema.get("minItems") == schema.get("maxItems") is not None
    if fixed_numbers:
        n = schema["minItems"]
        if not isinstance(x, list):
            raise PlanError(f"{where}: expected {n} numbers, got {type(x).__name__}")
        if len(x) != n:
            raise PlanError(f"{where}: expected {n} numbers, got {len(x)} items")
        bad = [i for i, v in enumerate(x) if not _is_number(v)]
        if bad:
            raise PlanError(f"{where}: expected {n} numbers, item {bad[0]} is {x[bad[0]]!r}")
        return
    if t is not None and not _type_ok(x, t):
        raise PlanError(f"{where}: expected {'an' if t[0] in 'aeiou' else 'a'} {t}, got {type(x).__name__}")
    if "enum" in schema and x not in schema["enum"]:
        raise PlanError(f"{where}: {x!r} is not one of {', '.join(map(str, schema['enum']))}")
    if "minimum" in schema and x < schema["minimum"]:
        raise PlanError(f"{where}: {x} is below the minimum {schema['minimum']}")
    if "maximum" in schema and x > schema["maximum"]:
        raise PlanError(f"{where}: {x} is above the maximum {schema['maximum']}")
    if t == "object":
        for key in schema.get("required", []):
            if key not in x:
                raise PlanError(f"{path + '.' if path else ''}{key}: required field is missing")
        for key, sub in schema.get("properties", {}).items():
            if key in x:
                _check(x[key], sub, f"{path + '.' if path else ''}{key}")
    if t == "array":
        if "minItems" in schema and len(x) < schema["minItems"]:
            raise PlanError(f"{where}: expected at least {schema['minItems']} items, got {len(x)}")
        if "maxItems" in schema and len(x) > schema["maxItems"]:
            raise PlanError(f"{where}: expected at most {schema['maxItems']} items, got {len(x)}")
        if "items" in schema:
            for i, v in enumerate(x):
                _check(v, schema["items"], f"{where}[{i}]")


def validate_plan(plan) -> None:
    """Check a plan against the schema and its cross-field rules.

    Raises:
        PlanError: naming the offending field, e.g. ``keypoints[3].quaternion: expected 4 numbers``.
    """
    _check(plan, load_schema(), "")
    kps = plan["keypoints"]
    seen: dict[int, int] = {}
    for i, kp in enumerate(kps):
        if kp["index"] in seen:
            raise PlanError(f"keypoints[{i}].index: duplicate index {kp['index']} (also keypoints[{seen[kp['index']]}])")
        seen[kp["index"]] = i
        n = math.sqrt(sum(v * v for v in kp["quaternion"]))
        if abs(n - 1.0) > QUAT_NORM_TOL:
            raise PlanError(f"keypoints[{i}].quaternion: norm {n:.3f} is not 1 (xyzw unit quaternion expected)")
    for field, action in (("grasp_index", "grasp"), ("release_index", "release")):
        idx = plan[field]
        if idx not in seen:
            raise PlanError(f"{field}: no keypoint has index {idx}")
        got = kps[seen[idx]]["action"]
        if got != action:
            raise PlanError(f"{field}: keypoint {idx} has action '{got}', expected '{action}'")
    if not plan["grasp_index"] < plan["release_index"]:
        raise PlanError(f"release_index: {plan['release_index']} must be greater than grasp_index {plan['grasp_index']}")


def load_plan(path: str) -> dict:
    """Read and validate a plan file.

    Raises:
        PlanError: unreadable JSON (with the file name) or an invalid plan.
    """
    try:
        with open(path) as f:
            plan = json.load(f)
    except OSError as e:
        raise PlanError(f"{path}: cannot read plan: {e.strerror}") from None
    except json.JSONDecodeError as e:
        raise PlanError(f"{path}: invalid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
    try:
        validate_plan(plan)
    except PlanError as e:
        raise PlanError(f"{path}: {e}") from None
    return plan


# ==========================================================================================================
# interpolation
# ==========================================================================================================
def sign_continuous(quats) -> np.ndarray:
    """Flip quaternion signs [N, 4] so that consecutive ones have a non-negative dot product."""
    q = quat_normalize(quats).copy()
    for i in range(1, len(q)):
        if np.dot(q[i], q[i - 1]) < 0.0:
            q[i] = -q[i]
    return q


def _tangents(anchors: np.ndarray) -> np.ndarray:
    m = np.zeros_like(anchors)
    if len(anchors) < 2:
        return m
    m[0] = anchors[1] - anchors[0]
    m[-1] = anchors[-1] - anchors[-2]
    if len(anchors) > 2:
        m[1:-1] = 0.5 * (anchors[2:] - anchors[:-2])
    return m


def bezier_segment(anchors, samples: int) -> np.ndarray:
    """Piecewise cubic Bezier through ``anchors`` [M, 3]: [(M - 1) · samples + 1, 3] points.

    Control points of interval j: A_j, A_j + m_j / 3, A_{j+1} - m_{j+1} / 3, A_{j+1}, with finite-difference
    tangents m (central inside, one-sided at the ends); ``samples`` points per interval, shared ends once.
    """
    a = np.asarray(anchors, dtype=np.float64)
    m = _tangents(a)
    s = np.arange(samples + 1, dtype=np.float64) / samples
    b0, b1, b2, b3 = (1 - s) ** 3, 3 * (1 - s) ** 2 * s, 3 * (1 - s) * s**2, s**3
    out = [a[:1]]
    for j in range(len(a) - 1):
        p0, p1, p2, p3 = a[j], a[j] + m[j] / 3.0, a[j + 1] - m[j + 1] / 3.0, a[j + 1]
        curve = b0[:, None] * p0 + b1[:, None] * p1 + b2[:, None] * p2 + b3[:, None] * p3
        curve[0], curve[-1] = p0, p3  # exact at the anchors
        out.append(curve[1:])
    return np.concatenate(out, axis=0)


def slerp_segment(quats, samples: int, static_angle: float = 1e-4) -> np.ndarray:
    """SLERP through sign-continuous quaternions [M, 4]: [(M - 1) · samples + 1, 4], same parameter as
    :func:`bezier_segment`; intervals rotating less than ``static_angle`` [rad] stay constant."""
    q = sign_continuous(quats)
    s = np.arange(samples + 1, dtype=np.float64) / samples
    out = [q[:1]]
    for j in range(len(q) - 1):
        if 2.0 * math.acos(min(1.0, abs(float(np.dot(q[j], q[j + 1]))))) < static_angle:
            seg = np.repeat(q[j][None], samples + 1, axis=0)
            seg[-1] = q[j + 1]
        else:
            seg = slerp(q[j], q[j + 1], s)
            seg[0], seg[-1] = q[j], q[j + 1]
        out.append(seg[1:])
    return np.concatenate(out, axis=0)


def interpolate_keyframes(positions, quaternions, boundaries, samples_per_keypoint: int = DEFAULT_SAMPLES_PER_KEYPOINT):
    """Dense wrist trajectory from sorted keyframes, segments split at ``boundaries``.

    Args:
        positions: [M, 3] keyframe positions [m].
        quaternions: [M, 4] keyframe orientations (xyzw).
        boundaries: keyframe positions (0-based, in the sorted sequence) where segments meet, e.g. the grasp
            and release keyframes; each segment is interpolated independently.
        samples_per_keypoint: frames per keyframe interval.

    Returns:
        (pos [T, 3], quat [T, 4], keyframe_frames [M]) with T = (M - 1) · samples_per_keypoint + 1; keyframe j is
        frame ``keyframe_frames[j] = j · samples_per_keypoint`` exactly.
    """
    p = np.asarray(positions, dtype=np.float64)
    q = sign_continuous(quaternions)
    cuts = sorted({0, len(p) - 1, *[int(b) for b in boundaries]})
    pos, quat = [p[:1]], [q[:1]]
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        if b <= a:
            continue
        pos.append(bezier_segment(p[a : b + 1], samples_per_keypoint)[1:])
        quat.append(slerp_segment(q[a : b + 1], samples_per_keypoint)[1:])
    return np.concatenate(pos), np.concatenate(quat), np.arange(len(p)) * samples_per_keypoint


# ==========================================================================================================
# plans -> clips
# ==========================================================================================================
def plan_from_arrays(
    spec,
    obj,
    wrist_pos,
    wrist_quat,
    grasp_frame: int,
    release_frame: int,
    grasp: GraspPose,
    cfg: SkillConfig | None = None,
    close_fraction: float = 0.5,
    open_fraction: float = 0.5,
    skill: str = "plan",
    meta: dict | None = None,
    table: str = "error",
) -> dict:
    """A clip from a dense wrist trajectory (from a keyframe plan, Text2HOI, a retargeted demonstration, ...).

    Args:
        spec: the hand.
        obj: :class:`~hot_warp.hop.skills.ObjectModel`.
        wrist_pos: [T, 3] wrist positions [m], 60 fps.
        wrist_quat: [T, 4] wrist orientations (xyzw; made sign-continuous).
        grasp_frame: frame where the hand holds the object (0 <= grasp_frame < release_frame).
        release_frame: frame where the hand lets go (< T).
        grasp: the grasp (wrist pose in the object frame, finger angles) applied between the two frames.
        cfg: skill configuration (contact threshold, ground margin).
        close_fraction: share of the frames before ``grasp_frame`` over which the fingers close.
        open_fraction: share of the frames after ``release_frame`` over which they open.
        skill: the clip's skill name.
        meta: extra clip metadata.
        table: ``error`` or ``repair`` (:func:`check_table`).

    Returns:
        A clip dict; ``meta`` records ``grasp_frame``, ``release_frame``, the grasp index,
        ``min_keypoint_z`` [m] (negative: the plan puts the hand below the ground) and ``table`` (:func:`check_table`).

    Raises:
        ValueError: inconsistent shapes or frames.
        TableError: the object below the table or floating above it (``table="error"``), or carried through it.
    """
    cfg = cfg or SkillConfig()
    wp = np.asarray(wrist_pos, dtype=np.float64)
    wq = sign_continuous(np.asarray(wrist_quat, dtype=np.float64))
    n = len(wp)
    if wp.ndim != 2 or wp.shape[1] != 3 or wq.shape != (n, 4):
        raise ValueError(f"plan_from_arrays: wrist_pos must be [T, 3] and wrist_quat [T, 4], got {wp.shape} and {wq.shape}")
    if not np.all(np.isfinite(wp)) or not np.all(np.isfinite(wq)):
        raise ValueError("plan_from_arrays: non-finite wrist trajectory")
    if not 0 <= grasp_frame < release_frame < n:
        raise ValueError(f"plan_from_arrays: need 0 <= grasp_frame ({grasp_frame}) < release_frame ({release_frame}) < T ({n})")
    t = np.arange(n)
    close = max(1, int(round(close_fraction * grasp_frame)))
    opening = max(1, int(round(open_fraction * (n - 1 - release_frame))))
    ramp_in = min_jerk((t - (grasp_frame - close)) / close)
    ramp_out = 1.0 - min_jerk((t - release_frame) / opening)
    level = np.where(t <= release_frame, ramp_in, ramp_out)
    if grasp_frame == 0:
        level[: release_frame + 1] = 1.0
    fq = level[:, None] * grasp.q[None]
    inv_p, inv_q = pose_inv(grasp.pos, grasp.quat)
    op, oq = pose_mul(wp, wq, inv_p, inv_q)
    op[:grasp_frame] = op[grasp_frame]
    oq[:grasp_frame] = oq[grasp_frame]
    op[release_frame + 1 :] = op[release_frame]
    oq[release_frame + 1 :] = oq[release_frame]
    wp, op, support = check_table(obj, wp, op, oq, grasp_frame, release_frame, table)
    kp_min = float(hand_geometry(spec).keypoints_of(wp, wq, fq)[..., 2].min())
    info = {"grasps": [grasp.index], "grasp_frame": int(grasp_frame), "release_frame": int(release_frame), "min_keypoint_z": kp_min,
            "table": support, **(meta or {})}
    return finish_clip(spec, obj, cfg, skill, wp, wq, fq, op, oq, info, start_grasp=None, end_grasp=None, finger_target=level[:, None] * grasp.target[None])


def check_table(obj, wrist_pos, obj_pos, obj_quat, grasp_frame: int, release_frame: int, table: str = "error", tol: float = SUPPORT_TOL):
    """Check (and with ``table="repair"`` fix) that the object rests on the table before the grasp and after the
    release and stays above it while held (see the module docstring).

    Args:
        obj: :class:`~hot_warp.hop.skills.ObjectModel`.
        wrist_pos: [T, 3] wrist positions [m].
        obj_pos: [T, 3] object positions [m] (still before ``grasp_frame`` and after ``release_frame``).
        obj_quat: [T, 4] object orientations (xyzw).
        grasp_frame, release_frame: where the hand takes and lets go of the object.
        table: ``error`` or ``repair``.
        tol: allowed distance of the resting object from the table [m].

    Returns:
        (wrist_pos, obj_pos, info): the positions (moved when repaired) and ``{"before", "after", "held_min"}`` (the
        object's lowest point z [m] while it waits, after the release, lowest while held) plus ``repair``:
        ``None`` or ``{"dz_grasp", "dz_release"}`` [m].

    Raises:
        ValueError: an unknown ``table``.
        TableError: see the module docstring.
    """
    if table not in TABLE_CHECKS:
        raise ValueError(f"table must be one of {TABLE_CHECKS}, got {table!r}")
    wp = np.array(wrist_pos, dtype=np.float64)
    op = np.array(obj_pos, dtype=np.float64)
    low = obj.lowest_z(op, obj_quat)
    g, r = int(grasp_frame), int(release_frame)
    before, after = float(low[g]), float(low[r])
    repair = None
    if table == "repair" and (abs(before) > tol or abs(after) > tol):
        d0 = -before if abs(before) > tol else 0.0
        d1 = -after if abs(after) > tol else 0.0
        t = np.arange(len(op))
        dz = np.interp(t, [g, r], [d0, d1])
        wp[:, 2] += dz
        op[:, 2] += dz
        low = low + dz
        repair = {"dz_grasp": d0, "dz_release": d1}
        before, after = float(low[g]), float(low[r])
    for phase, z, frame, what in (("grasp", before, g, "until the grasp"), ("release", after, r, "after the release")):
        if z < -tol:
            raise TableError(f"the {phase} (frame {frame}) puts the object {100 * -z:.1f} cm below the table (its lowest point at z = {z:.3f} m "
                             f"{what}); raise it by {100 * -z:.1f} cm", phase, frame, -z)
        if z > tol:
            raise TableError(f"the {phase} (frame {frame}) leaves the object floating {100 * z:.1f} cm above the table (its lowest point at "
                             f"z = {z:.3f} m {what}); lower it by {100 * z:.1f} cm", phase, frame, -z)
    held = low[g : r + 1]
    f = int(np.argmin(held))
    if held[f] < -tol:
        raise TableError(f"the hand carries the object {100 * -held[f]:.1f} cm through the table at frame {g + f}; raise it by "
                         f"{100 * -held[f]:.1f} cm", "held", g + f, -float(held[f]))
    return wp, op, {"before": before, "after": after, "held_min": float(held.min()), "repair": repair}


def build_plan(plan: dict, spec, grasps, obj, cfg: SkillConfig | None = None, samples_per_keypoint: int | None = None,
               table: str = "error") -> dict:
    """Interpolate a validated plan and fill in the fingers and the object (see the module docstring).

    Args:
        plan: plan dict (validated here).
        spec: the hand.
        grasps: the grasp set ``grasp_candidate`` indexes.
        obj: :class:`~hot_warp.hop.skills.ObjectModel`.
        cfg: skill configuration.
        samples_per_keypoint: overrides the plan's ``samples_per_keypoint`` (default 20).
        table: ``error`` or ``repair`` (:func:`check_table`).

    Returns:
        A clip dict with ``meta["keyframe_frames"]`` (frame of each sorted keypoint).

    Raises:
        PlanError: invalid plan, ``grasp_candidate`` out of range or ``object`` not the grasp set's.
        TableError: the object below or above the table, named by the keypoint to move (``keypoints[i].position``).
    """
    validate_plan(plan)
    if not plan["grasp_candidate"] < len(grasps):
        raise PlanError(f"grasp_candidate: {plan['grasp_candidate']} is out of range (the grasp set has {len(grasps)} grasps)")
    if "object" in plan and getattr(grasps, "object", plan["object"]) != plan["object"]:
        raise PlanError(f"object: plan is for '{plan['object']}' but the grasp set is for '{grasps.object}'")
    n = int(samples_per_keypoint or plan.get("samples_per_keypoint", DEFAULT_SAMPLES_PER_KEYPOINT))
    kps = sorted(plan["keypoints"], key=lambda k: k["index"])
    order = [k["index"] for k in kps]
    jg, jr = order.index(plan["grasp_index"]), order.index(plan["release_index"])
    pos, quat, frames = interpolate_keyframes([k["position"] for k in kps], [k["quaternion"] for k in kps], [jg, jr], n)
    g = GraspPose.from_set(grasps, int(plan["grasp_candidate"]))
    meta = {"keyframe_frames": frames.tolist(), "keyframe_actions": [k["action"] for k in kps], "task": plan.get("task", "")}
    try:
        return plan_from_arrays(spec, obj, pos, quat, int(frames[jg]), int(frames[jr]), g, cfg, meta=meta, table=table)
    except TableError as e:
        position = {k["index"]: i for i, k in enumerate(plan["keypoints"])}
        nearest = {"grasp": jg, "release": jr}.get(e.phase, int(np.argmin(np.abs(frames - e.frame))))
        raise TableError(f"keypoints[{position[order[nearest]]}].position: {e}", e.phase, e.frame, e.dz) from None


def plan_dataset(plan: dict, spec, grasps, obj, samples_per_keypoint: int | None = None, table: str = "error", extra: dict | None = None):
    """A one-clip dataset of a plan (:func:`build_plan`), as ``hop keyframes`` writes it.

    Returns:
        (:class:`~hot_warp.hop.clips.ClipDataset` with skill ``plan``, the clip dict).
    """
    clip = build_plan(plan, spec, grasps, obj, samples_per_keypoint=samples_per_keypoint, table=table)
    ds = ClipDataset.from_clips(
        [clip], hand=spec.name, dof_names=[d.name for d in spec.finger_dofs], object_name=obj.name, skills=["plan"], object_scale=obj.scale,
        fingertips=list(spec.fingertips), keypoint_names=[k.name for k in spec.keypoints], extra=extra,
    )
    return ds, clip
