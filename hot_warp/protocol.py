"""The paper's evaluation protocol: one episode success rule per skill, computed from a recorded rollout trace.

The rules are those of the official release (``wyhuai/Hand-Object-Tracking``, ``hot/metric/*_metric.py``), which
decides success per episode, not per frame as :mod:`hot_warp.eval`'s SR does (docs/metrics.md, "The paper's
protocol"). A :class:`Trace` holds, per policy step ``n = 0 .. length - 1`` (the state after ``n + 1`` steps from the
episode's first frame, the release's ``progress``), the wrist and object positions, the object's linear velocity and
the paper's errors: ``e_op`` the mean absolute per-axis error over the object keypoints [cm] (:func:`paper_e_op`, not
our centre distance), ``e_or`` the object rotation error [deg], ``e_h`` the hand MPJPE [cm]. "Distance" is
‖object position − wrist position‖ [m]; heights are measured from the table (``table_height``).

Frame numbers: the release fixes them for its own clips (Grasp 180 frames, Place 220, the others as
:data:`PAPER_LENGTHS`). A paper frame ``f`` maps to our frame ``f · s`` (rounded half up) with ``s = length / PAPER_LENGTHS[skill]``
(``length`` the episode's step count), and frame-count thresholds scale by ``s``; at ``s = 1`` the rules are the
release's. Move's rule is already relative to the episode (20 frames after its start, 5 before its end) and is not
scaled. Rotate's scaled checks then move each to the last step of the reference's keyframe hold that contains it,
where the trace carries its clip's holds (:attr:`Trace.hold_ends`, :func:`hold_ends`): a HOP Rotate clip holds each
keyframe angle N_i frames and jumps 20-90 deg to the next, so a scaled check often lands 0-3 steps after a jump,
before any tracker can have turned (docs/metrics.md; the release's HOT passes 56% on its own clips). A clip without
held keyframes (ramped, external) keeps the scaled steps. A rollout that ended early (a trace shorter than
``length``) fails every check of a frame it did not reach.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .rotations import quat_rotate

SKILLS = ("grasp", "place", "move", "rotate", "regrasp", "catch", "throw")
"""Skills with a rule."""

PAPER_LENGTHS = {"grasp": 180, "place": 220, "rotate": 111, "regrasp": 117, "catch": 89, "throw": 35}
"""Episode length [steps] the release's frame numbers refer to: Grasp and Place from the release's per-frame arrays
(180, 220); the others give no length, so the frame after their last checked frame (Rotate 110, Regrasp 116, Catch 88,
Throw 34): the last check lands on our last frame."""


@dataclasses.dataclass
class Trace:
    """One rollout's per-step record (``T <= length`` rows; row n is the state after n + 1 policy steps)."""

    wrist_pos: np.ndarray
    """[T, 3] wrist (hand root) position, world [m]."""
    obj_pos: np.ndarray
    """[T, 3] object position, world [m]."""
    obj_vel: np.ndarray
    """[T, 3] object linear velocity, world [m/s]."""
    e_op: np.ndarray
    """[T] mean absolute per-axis error over the object keypoints [cm] (:func:`paper_e_op`)."""
    e_or: np.ndarray
    """[T] object rotation error [deg]."""
    e_h: np.ndarray
    """[T] hand MPJPE [cm]."""
    table_height: float | np.ndarray = 0.0
    """Height of the table (our ground plane: 0) [m], one value or [T]."""
    length: int | None = None
    """Steps of the full episode (None: T, the rollout ran to its end)."""
    hold_ends: np.ndarray | None = None
    """[K] ascending steps at which the clip's keyframe holds end (each hold's last step, the step before the
    reference's next jump; :func:`hold_ends`): Rotate checks there. None: the clip does not hold its keyframes (a
    ramped or an external clip) and Rotate checks at the scaled steps."""

    def __post_init__(self) -> None:
        for k in ("wrist_pos", "obj_pos", "obj_vel"):
            setattr(self, k, np.asarray(getattr(self, k), dtype=np.float64).reshape(-1, 3))
        for k in ("e_op", "e_or", "e_h"):
            setattr(self, k, np.asarray(getattr(self, k), dtype=np.float64).reshape(-1))
        t = len(self.wrist_pos)
        if any(len(getattr(self, k)) != t for k in ("obj_pos", "obj_vel", "e_op", "e_or", "e_h")):
            raise ValueError("Trace: every per-step array needs the same number of rows")
        if self.length is None:
            self.length = t
        if self.length < t:
            raise ValueError(f"Trace: {t} rows for an episode of {self.length} steps")
        if self.hold_ends is not None:
            self.hold_ends = np.asarray(self.hold_ends, dtype=np.int64).reshape(-1)
            e = self.hold_ends
            if np.any(np.diff(e) <= 0) or (len(e) and (e[0] < 0 or e[-1] >= self.length)):
                raise ValueError(f"Trace: hold_ends {e.tolist()} must ascend within the episode's {self.length} steps")

    @property
    def steps(self) -> int:
        """Rows recorded (T)."""
        return len(self.wrist_pos)


def paper_e_op(obj_pos, obj_quat, ref_pos, ref_quat, keypoints, scale: float = 1.0) -> np.ndarray:
    """The paper's E_op [cm] per frame: the mean over the object keypoints and the three axes of |simulated −
    reference keypoint coordinate| (the release's ``mean(sqrt((ref - cur)**2)) * 100``).

    Args:
        obj_pos, ref_pos: [T, 3] simulated and reference object positions [m].
        obj_quat, ref_quat: [T, 4] orientations, xyzw.
        keypoints: [M, 3] the object's keypoints in its body frame at nominal size [m].
        scale: the object's scale (keypoints scale with it).
    """
    kp = np.asarray(keypoints, dtype=np.float64)[None] * float(scale)
    obj_quat, ref_quat = np.asarray(obj_quat, np.float64), np.asarray(ref_quat, np.float64)
    cur = quat_rotate(obj_quat[:, None], kp) + np.asarray(obj_pos, np.float64)[:, None]
    ref = quat_rotate(ref_quat[:, None], kp) + np.asarray(ref_pos, np.float64)[:, None]
    return np.abs(cur - ref).mean(axis=(1, 2)) * 100.0


def reference_trace(wrist_pos, obj_pos, fps: float = 60.0, table_height: float = 0.0, hold_ends=None) -> Trace:
    """The trace of a perfect tracker of a clip of L + 1 frames (an episode of L steps from frame 0): the reference's
    own wrist and object positions at frames 1..L, the object's velocity by finite differences, zero errors, the
    clip's ``hold_ends`` (:func:`hold_ends`). Its :func:`episode_success` says whether the rule can pass on the clip
    at all."""
    wrist_pos, obj_pos = np.asarray(wrist_pos, np.float64), np.asarray(obj_pos, np.float64)
    zeros = np.zeros(len(obj_pos) - 1)
    return Trace(wrist_pos=wrist_pos[1:], obj_pos=obj_pos[1:], obj_vel=np.diff(obj_pos, axis=0) * fps,
                 e_op=zeros, e_or=zeros, e_h=zeros, table_height=table_height, hold_ends=hold_ends)


def hold_ends(keyframe_frames, obj_pos, obj_quat, tol: float = 1e-6) -> np.ndarray | None:
    """The steps at which a clip's keyframe holds end (:attr:`Trace.hold_ends`), from its keyframe timing: keyframe i,
    held N_i frames (HOP's ``meta["keyframe_frames"]``), covers frames c_i .. c_i + N_i - 1 (c_i = N_0 + ... + N_{i-1}),
    and step n of an episode from frame 0 reaches frame n + 1, so the hold's last step is c_i + N_i - 2 (a first hold
    of one frame ends before step 0 and is left out). None where the clip does not hold its keyframes: no timing,
    counts that do not sum to its frames, or an object that moves within a hold (a ``rotate_ramp`` clip).

    Args:
        keyframe_frames: [K] frames each keyframe is held, or None.
        obj_pos: [L + 1, 3] the clip's reference object positions [m] (frames 0..L).
        obj_quat: [L + 1, 4] its reference object orientations, xyzw.
        tol: largest change of a coordinate within a hold [m, quaternion units].
    """
    if keyframe_frames is None:
        return None
    counts = np.asarray(keyframe_frames, dtype=np.int64).reshape(-1)
    pose = np.concatenate([np.asarray(obj_pos, np.float64), np.asarray(obj_quat, np.float64)], axis=1)
    if not len(counts) or np.any(counts < 1) or counts.sum() != len(pose):
        return None
    ends = np.cumsum(counts) - 1  # the last frame of each hold
    if any(np.abs(pose[e - n + 1 : e + 1] - pose[e]).max() > tol for e, n in zip(ends, counts)):
        return None
    steps = ends - 1
    return steps[steps >= 0]


def hold_end_steps(steps, ends, length: int) -> list[int]:
    """Each of ``steps`` moved to the end of the keyframe hold that holds it: the first of ``ends`` (ascending) at or
    after it, else the episode's last step (``length - 1``)."""
    ends = np.asarray(ends, dtype=np.int64)
    at = np.searchsorted(ends, np.asarray(steps, dtype=np.int64), side="left")
    return [int(ends[i]) if i < len(ends) else length - 1 for i in at]


def time_scale(skill: str, length: int) -> float:
    """``s``: our steps per paper frame for an episode of ``length`` steps (1 for Move, whose rule is relative)."""
    return 1.0 if skill == "move" else float(length) / PAPER_LENGTHS[skill]


def paper_frame(f: float, s: float, length: int) -> int:
    """Our step index of paper frame ``f`` at scale ``s``: ``f · s`` rounded half up, within the episode."""
    return int(min(max(np.floor(f * s + 0.5), 0), length - 1))


def _padded(x: np.ndarray, length: int) -> np.ndarray:
    """``x`` [T, ...] extended to ``length`` rows with NaN (a step the rollout did not reach fails every test)."""
    out = np.full((length,) + x.shape[1:], np.nan)
    out[: len(x)] = x
    return out


@dataclasses.dataclass
class Condition:
    """One condition of a skill's rule over an episode's steps (:func:`frame_conditions`)."""

    name: str
    """The test, e.g. ``"dist < 0.3"``."""
    value: np.ndarray
    """[length] the tested quantity per step (NaN at a step the rollout did not reach)."""
    passed: np.ndarray
    """[length] bool: the test passes at the step (False where not reached)."""
    applies: np.ndarray
    """[length] bool: the rule tests this condition at the step (Grasp and Place switch tests at a frame)."""


def frame_conditions(skill: str, trace: Trace) -> tuple[list[Condition], np.ndarray]:
    """(conditions, checked [length] bool): the skill's rule split into its conditions, each tested per step, and the
    steps the rule reads. A step passes the rule when every condition that applies there passes (:func:`frame_checks`)."""
    if skill not in SKILLS:
        raise ValueError(f"no paper rule for skill '{skill}' (rules: {', '.join(SKILLS)})")
    L = int(trace.length)
    s = time_scale(skill, L)
    n = np.arange(L)
    wrist, obj, vel = _padded(trace.wrist_pos, L), _padded(trace.obj_pos, L), _padded(trace.obj_vel, L)
    e_op, e_or, e_h = _padded(trace.e_op, L), _padded(trace.e_or, L), _padded(trace.e_h, L)
    table = _padded(np.broadcast_to(np.asarray(trace.table_height, np.float64), (trace.steps,)), L)
    dist = np.linalg.norm(obj - wrist, axis=1)
    speed = np.linalg.norm(vel, axis=1)
    always = np.ones(L, dtype=bool)

    def cond(name, value, test, applies=always):
        with np.errstate(invalid="ignore"):
            return Condition(name, value, np.asarray(test(value), dtype=bool), applies)

    def lt(t):
        return lambda x: x < t

    near = cond("dist < 0.3", dist, lt(0.3))
    if skill == "grasp":
        # from frame 50: near the wrist, not sliding (signed vx, vy: as the release), 0.1 m up; before: slow
        late = n >= paper_frame(50, s, L)
        return [cond("speed <= 0.2", speed, lambda x: x <= 0.2, ~late), dataclasses.replace(near, applies=late),
                cond("vx < 0.1", vel[:, 0], lt(0.1), late), cond("vy < 0.1", vel[:, 1], lt(0.1), late),
                cond("height >= 0.1", obj[:, 2] - table, lambda x: x >= 0.1, late)], always
    if skill == "place":
        early = n <= paper_frame(160, s, L)
        return [dataclasses.replace(near, applies=early), cond("vx < 0.1", vel[:, 0], lt(0.1), early),
                cond("vy < 0.1", vel[:, 1], lt(0.1), early), cond("vz <= 0.1", vel[:, 2], lambda x: x <= 0.1, early),
                cond("speed <= 0.4", speed, lambda x: x <= 0.4, ~early)], always
    if skill == "move":
        return [cond("E_op < 12", e_op, lt(12.0)), cond("E_or < 90", e_or, lt(90.0)), cond("E_h < 25", e_h, lt(25.0))], (n > 20) & (n < L - 5)
    if skill == "rotate":
        # at the scaled steps, or each at the end of the keyframe hold that holds it (module docstring)
        steps = [paper_frame(f, s, L) for f in (20, 50, 110)]
        checked = np.isin(n, steps if trace.hold_ends is None else hold_end_steps(steps, trace.hold_ends, L))
        return [near, cond("E_op < 20", e_op, lt(20.0)), cond("E_or < 20", e_or, lt(20.0))], checked
    if skill == "regrasp":
        checked = np.isin(n, [paper_frame(f, s, L) for f in (30, 116)])
        return [near, cond("E_h < 5", e_h, lt(5.0)), cond("E_op < 5", e_op, lt(5.0)), cond("E_or < 20", e_or, lt(20.0))], checked
    if skill == "catch":
        # every step after frame 50 up to frame 88 (where the release reads the result): near, both 0.3 m up
        checked = (n > paper_frame(50, s, L)) & (n <= paper_frame(88, s, L))
        return [near, cond("object height > 0.3", obj[:, 2] - table, lambda x: x > 0.3),
                cond("wrist height > 0.3", wrist[:, 2] - table, lambda x: x > 0.3)], checked
    # throw: frames 30 to 34
    checked = (n >= paper_frame(30, s, L)) & (n <= paper_frame(34, s, L))
    return [cond("E_h < 40", e_h, lt(40.0)), cond("E_op < 40", e_op, lt(40.0)), cond("E_or < 90", e_or, lt(90.0))], checked


def frame_checks(skill: str, trace: Trace) -> tuple[np.ndarray, np.ndarray]:
    """(passed [length] bool, checked [length] bool): each step's test under the skill's rule (every condition of
    :func:`frame_conditions` that applies there passes) and whether the rule reads it. :func:`episode_success`
    combines them (a count for Grasp and Place, all checked steps otherwise)."""
    conds, checked = frame_conditions(skill, trace)
    return np.logical_and.reduce([c.passed | ~c.applies for c in conds]), checked


COUNT_RULES = {"grasp": 120, "place": 190}
"""Skills whose episode succeeds when more than this many (paper) frames pass, scaled by ``s``."""


def episode_success(skill: str, trace: Trace) -> bool:
    """The episode's success under the skill's paper rule (module docstring)."""
    passed, checked = frame_checks(skill, trace)
    if skill in COUNT_RULES:
        return bool(passed.sum() > COUNT_RULES[skill] * time_scale(skill, int(trace.length)))
    return bool(np.all(passed[checked]))


def success_rate(skill: str, traces) -> float:
    """Share of the traces whose episode succeeds (the paper's SR of a skill)."""
    traces = list(traces)
    if not traces:
        raise ValueError("success_rate: no traces")
    return float(np.mean([episode_success(skill, t) for t in traces]))
