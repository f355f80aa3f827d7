"""The paper's per-skill episode rules (hot_warp.protocol) on hand-built traces: each rule passes and fails at its
boundaries, on failing rollouts as well as succeeding ones, at the release's episode lengths and scaled ones."""

import math

import numpy as np
import pytest

from hot_warp.protocol import (PAPER_LENGTHS, SKILLS, Trace, episode_success, frame_checks, frame_conditions, hold_ends, paper_e_op,
                               paper_frame, reference_trace, success_rate)


def trace(length: int, steps: int | None = None, holds=None, **rows) -> Trace:
    """A rollout that passes every rule: the object 0.1 m from the wrist, both 0.45 m and more above the table, at
    rest, no error; ``holds`` its clip's ``hold_ends``. ``rows``: ``name=[(first, last, value), ...]`` overrides
    (inclusive step ranges)."""
    t = length if steps is None else steps
    d = dict(wrist_pos=np.tile([0.0, 0.0, 0.55], (t, 1)), obj_pos=np.tile([0.1, 0.0, 0.55], (t, 1)),
             obj_vel=np.zeros((t, 3)), e_op=np.zeros(t), e_or=np.zeros(t), e_h=np.zeros(t), table_height=np.zeros(t))
    for name, spans in rows.items():
        key, _, axis = name.partition("__")
        for first, last, value in spans:
            if axis:
                d[key][first : last + 1, "xyz".index(axis)] = value
            else:
                d[key][first : last + 1] = value
    return Trace(length=length, hold_ends=holds, **d)


@pytest.mark.parametrize("skill", SKILLS)
def test_a_perfect_rollout_succeeds_under_every_rule(skill):
    length = PAPER_LENGTHS.get(skill, 100)
    assert episode_success(skill, trace(length))
    assert episode_success(skill, trace(3 * length))  # scaled frames


def test_every_skill_record_names_a_rule():
    """The eval scores a skill by its record's ``paper_rule``; each rule is its own skill's (Move's for the others)."""
    from hot_warp.hop.skills import SKILL_TABLE

    assert {r.paper_rule for r in SKILL_TABLE.values()} <= set(SKILLS)
    assert all(SKILL_TABLE[s].paper_rule == s for s in SKILLS)


def test_grasp_counts_more_than_120_of_180_passing_steps():
    # slow (|v| <= 0.2) before step 50, then near, lifted >= 0.1 m, not sliding (vz is free then)
    assert episode_success("grasp", trace(180, obj_vel__z=[(0, 179, 0.5)], obj_pos__x=[(50, 58, 0.4)]))  # 121 pass
    assert not episode_success("grasp", trace(180, obj_vel__z=[(0, 49, 0.5)], obj_pos__x=[(50, 59, 0.4)]))  # 120


def test_grasp_speed_bound_before_step_50_and_lift_after():
    assert episode_success("grasp", trace(180, obj_vel__z=[(0, 49, 0.2)]))  # |v| <= 0.2 passes
    # 0.2001 m/s on 60 early steps: 120 pass
    assert not episode_success("grasp", trace(180, obj_vel__z=[(0, 49, 0.2001), (50, 59, 0.2001)], obj_pos__z=[(50, 59, 0.05)]))
    # resting on the table (0.05 m up) is fine before step 50 and fails from it: 50 + 0 passing steps
    assert not episode_success("grasp", trace(180, obj_pos__z=[(0, 179, 0.05)]))
    assert episode_success("grasp", trace(180, obj_pos__z=[(0, 49, 0.05)]))
    passed, _ = frame_checks("grasp", trace(180, obj_pos__z=[(0, 179, 0.1)], wrist_pos__z=[(0, 179, 0.1)]))
    assert passed.all()  # >= 0.1 m above the table passes
    passed, _ = frame_checks("grasp", trace(180, obj_pos__z=[(0, 179, 0.0999)], wrist_pos__z=[(0, 179, 0.1)]))
    assert passed[:50].all() and not passed[50:].any()


def test_grasp_heights_are_from_the_table_and_velocities_signed():
    lifted = trace(180, table_height=[(0, 179, 0.25)], obj_pos__z=[(0, 179, 0.375)], wrist_pos__z=[(0, 179, 0.375)])
    assert episode_success("grasp", lifted)
    low = trace(180, table_height=[(0, 179, 0.25)], obj_pos__z=[(0, 179, 0.3499)], wrist_pos__z=[(0, 179, 0.375)])
    assert not episode_success("grasp", low)
    # the release tests vx < 0.1 and vy < 0.1 signed: moving fast in -x passes after step 50, +0.1 does not
    assert frame_checks("grasp", trace(180, obj_vel__x=[(50, 179, -2.0)]))[0][50:].all()
    assert not frame_checks("grasp", trace(180, obj_vel__x=[(50, 179, 0.1)]))[0][50:].any()
    assert not frame_checks("grasp", trace(180, obj_pos__x=[(50, 179, 0.3)]))[0][50:].any()  # distance 0.3 m


def test_place_counts_more_than_190_of_220_and_switches_after_step_160():
    assert episode_success("place", trace(220, obj_pos__x=[(0, 28, 0.4)]))  # 29 far: 191 pass
    assert not episode_success("place", trace(220, obj_pos__x=[(0, 29, 0.4)]))  # 190 pass
    passed, _ = frame_checks("place", trace(220, obj_vel__z=[(0, 219, 0.1)]))
    assert passed.all()  # vz <= 0.1 passes while carried, |v| = 0.1 after
    passed, _ = frame_checks("place", trace(220, obj_vel__y=[(0, 219, 0.1)]))
    assert not passed[:161].any() and passed[161:].all()  # vy < 0.1 while carried (through step 160)
    passed, _ = frame_checks("place", trace(220, obj_vel__z=[(0, 219, -0.4)], obj_pos__x=[(0, 219, 0.5)]))
    assert not passed[:161].any() and passed[161:].all()  # released: far from the wrist, |v| <= 0.4
    passed, _ = frame_checks("place", trace(220, obj_vel__z=[(161, 219, -0.4001)]))
    assert not passed[161:].any()


def test_move_bounds_every_step_between_20_and_length_minus_5():
    L = 100
    assert episode_success("move", trace(L, e_op=[(0, 20, 50.0), (95, 99, 50.0)]))  # unchecked steps
    assert not episode_success("move", trace(L, e_op=[(21, 21, 12.0)]))
    assert not episode_success("move", trace(L, e_op=[(94, 94, 12.0)]))
    assert episode_success("move", trace(L, e_op=[(21, 94, 11.99)], e_or=[(21, 94, 89.9)], e_h=[(21, 94, 24.9)]))
    assert not episode_success("move", trace(L, e_or=[(50, 50, 90.0)]))
    assert not episode_success("move", trace(L, e_h=[(50, 50, 25.0)]))


def test_rotate_checks_steps_20_50_110():
    assert episode_success("rotate", trace(111, e_or=[(0, 19, 180.0), (21, 49, 180.0), (51, 109, 180.0)]))
    for n in (20, 50, 110):
        assert not episode_success("rotate", trace(111, e_or=[(n, n, 20.0)]))
        assert not episode_success("rotate", trace(111, e_op=[(n, n, 20.0)]))
        assert not episode_success("rotate", trace(111, obj_pos__x=[(n, n, 0.3)]))
    assert episode_success("rotate", trace(111, e_or=[(50, 50, 19.9)], e_op=[(50, 50, 19.9)]))
    # twice as long a clip: the checks move to steps 40, 100, 220
    assert not episode_success("rotate", trace(222, e_or=[(100, 100, 25.0)]))
    assert episode_success("rotate", trace(222, e_or=[(50, 50, 25.0)]))


HOLDS = [18, 30, 30, 23]
"""A Rotate clip's keyframe frames (101 frames, an episode of 100 steps): the reference jumps at steps 17, 47 and 77
(frames 18, 48, 78), and the scaled checks (s = 100 / 111) land on steps 18, 45 and 99, the first 1 step after a jump."""
ANGLES = [0.0, 40.0, -10.0, 50.0]
"""Its keyframe angles about z [deg]."""


def rotate_clip(counts=HOLDS, angles=ANGLES, ramp: bool = False):
    """(obj_pos [L + 1, 3], obj_quat [L + 1, 4], the angle of each frame [deg]) of a Rotate clip about z: keyframe i
    held ``counts[i]`` frames, or (``ramp``) moving linearly to it over them as ``rotate_ramp`` does."""
    if ramp:
        theta = np.concatenate([np.full(counts[0], angles[0])] + [
            angles[i - 1] + (angles[i] - angles[i - 1]) * np.arange(1, counts[i] + 1) / counts[i] for i in range(1, len(counts))])
    else:
        theta = np.repeat(angles, counts)
    half = np.radians(theta) / 2.0
    quat = np.stack([np.zeros_like(half), np.zeros_like(half), np.sin(half), np.cos(half)], axis=1)
    return np.tile([0.3, 0.0, 0.4], (len(theta), 1)), quat, theta


def late_tracker(theta, d: int, holds=None) -> Trace:
    """A Rotate rollout that reaches each reference angle ``d`` steps late (step n is at frame n + 1 - d's angle), its
    E_or the angle between the two, everything else on the reference."""
    ref = np.asarray(theta[1:], dtype=np.float64)
    sim = np.concatenate([np.full(d, theta[0]), ref])[: len(ref)]
    return trace(len(ref), holds=holds, e_or=[(n, n, abs(a - b)) for n, (a, b) in enumerate(zip(ref, sim))])


def test_hold_ends_are_each_keyframe_holds_last_step():
    pos, quat, _ = rotate_clip()
    ends = hold_ends(HOLDS, pos, quat)
    assert ends.tolist() == [16, 46, 76, 99]  # the steps before the jumps (17, 47, 77) and the episode's last
    assert hold_ends(None, pos, quat) is None  # a clip without keyframe timing
    assert hold_ends(HOLDS[:-1], pos, quat) is None  # counts that are not the clip's frames
    assert hold_ends(HOLDS, *rotate_clip(ramp=True)[:2]) is None  # a ramped clip moves within its holds
    assert hold_ends([1, 100], pos[:101], np.tile([0.0, 0.0, 0.0, 1.0], (101, 1))).tolist() == [99]  # a one-frame hold ends before step 0
    with pytest.raises(ValueError):
        trace(100, holds=[16, 100])


def test_rotate_checks_at_the_end_of_the_hold_holding_each_scaled_step():
    pos, quat, theta = rotate_clip()
    ends = hold_ends(HOLDS, pos, quat)
    s = 100 / PAPER_LENGTHS["rotate"]
    assert [paper_frame(f, s, 100) for f in (20, 50, 110)] == [18, 45, 99]
    assert np.flatnonzero(frame_checks("rotate", trace(100, holds=ends))[1]).tolist() == [46, 99]  # 18 and 45 share a hold
    # a tracker 3 steps late is still at 0 deg at step 18 (the scaled check, 1 step after the jump to 40 deg at 17) and
    # on 40 deg at the hold's end (46)
    assert not episode_success("rotate", late_tracker(theta, 3))
    assert episode_success("rotate", late_tracker(theta, 3, holds=ends))
    conds, checked = frame_conditions("rotate", late_tracker(theta, 3, holds=ends))
    assert all(c.passed[checked].all() for c in conds)
    # one that never turns fails either way (its E_or at a hold end is the hold's angle, 40 deg at step 46)
    assert not episode_success("rotate", late_tracker(theta, 200, holds=ends))
    # one 30 steps late, longer than the second hold (steps 17-46), fails at its end too
    assert not episode_success("rotate", late_tracker(theta, 30, holds=ends))
    # a clip without held keyframes (ramped, external: no hold_ends) keeps the scaled steps: the old result
    ramped = rotate_clip(ramp=True)
    assert hold_ends(HOLDS, *ramped[:2]) is None
    for d in (0, 3, 10):
        for th in (theta, ramped[2]):
            got = late_tracker(th, d)
            assert episode_success("rotate", got) == all(got.e_or[n] < 20.0 for n in (18, 45, 99))
    # the reference trace carries the holds and passes
    ref = reference_trace(pos - [0.1, 0.0, 0.0], pos, hold_ends=ends)
    assert ref.hold_ends.tolist() == ends.tolist() and episode_success("rotate", ref)


def test_regrasp_checks_steps_30_and_116():
    assert episode_success("regrasp", trace(117, e_h=[(31, 115, 100.0)], e_op=[(0, 29, 100.0)]))
    assert not episode_success("regrasp", trace(117, e_h=[(30, 30, 5.0)]))
    assert not episode_success("regrasp", trace(117, e_op=[(116, 116, 5.0)]))
    assert not episode_success("regrasp", trace(117, e_or=[(116, 116, 20.0)]))
    assert episode_success("regrasp", trace(117, e_h=[(30, 30, 4.99)], e_op=[(116, 116, 4.99)], e_or=[(30, 30, 19.9)]))


def test_catch_holds_both_above_0_3_m_and_near_from_step_51_to_88():
    assert episode_success("catch", trace(89, obj_pos__z=[(0, 50, 0.1)], obj_pos__x=[(0, 50, 2.0)]))  # the flight
    assert not episode_success("catch", trace(89, obj_pos__z=[(51, 51, 0.3)]))  # strictly above
    assert not episode_success("catch", trace(89, wrist_pos__z=[(88, 88, 0.3)]))
    assert not episode_success("catch", trace(89, obj_pos__x=[(60, 60, 0.3)]))
    assert episode_success("catch", trace(89, obj_pos__z=[(51, 88, 0.3001)], wrist_pos__z=[(51, 88, 0.3001)]))
    assert not episode_success("catch", trace(89, table_height=[(0, 88, 0.1)], obj_pos__z=[(51, 88, 0.35)]))


def test_throw_bounds_steps_30_to_34():
    assert episode_success("throw", trace(35, e_op=[(0, 29, 100.0)]))
    for n in (30, 34):
        assert not episode_success("throw", trace(35, e_op=[(n, n, 40.0)]))
        assert not episode_success("throw", trace(35, e_h=[(n, n, 40.0)]))
        assert not episode_success("throw", trace(35, e_or=[(n, n, 90.0)]))
    assert episode_success("throw", trace(35, e_op=[(30, 34, 39.9)], e_h=[(30, 34, 39.9)], e_or=[(30, 34, 89.9)]))


def test_frames_and_counts_scale_with_the_episode_length():
    # a 90-step Grasp (s = 0.5): the lift rule from step 25, more than 60 passing steps
    assert paper_frame(50, 0.5, 90) == 25
    assert not episode_success("grasp", trace(90, obj_vel__z=[(0, 24, 0.5)], obj_pos__x=[(25, 29, 0.4)]))  # 60 pass
    assert episode_success("grasp", trace(90, obj_vel__z=[(0, 24, 0.5)], obj_pos__x=[(25, 28, 0.4)]))  # 61 pass
    passed, _ = frame_checks("grasp", trace(90, obj_pos__z=[(0, 89, 0.05)]))
    assert passed[:25].all() and not passed[25:].any()
    # a 70-step Throw (s = 2): steps 60 to 68
    _, checked = frame_checks("throw", trace(70))
    assert np.nonzero(checked)[0].tolist() == list(range(60, 69))


def test_a_rollout_that_ended_early_fails_the_steps_it_did_not_reach():
    assert not episode_success("grasp", trace(180, steps=120))  # 120 passing steps of 180
    assert episode_success("grasp", trace(180, steps=121))
    assert not episode_success("move", trace(100, steps=60))
    assert episode_success("move", trace(100, steps=95))  # steps 95.. are not checked
    assert not episode_success("catch", trace(89, steps=80))
    assert not episode_success("rotate", trace(111, steps=110))
    with pytest.raises(ValueError):
        trace(50, steps=60)


def test_success_rate_is_the_share_of_successful_episodes():
    ok, bad = trace(111), trace(111, e_or=[(50, 50, 45.0)])
    assert success_rate("rotate", [ok, bad, ok, ok]) == 0.75
    with pytest.raises(ValueError):
        success_rate("spin", [ok])


def test_paper_e_op_is_the_mean_absolute_axis_error_over_keypoints_in_cm():
    kp = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.5]])
    q = np.array([[0.0, 0.0, 0.0, 1.0]])
    e = paper_e_op(np.array([[0.01, -0.02, 0.03]]), q, np.zeros((1, 3)), q, kp)
    np.testing.assert_allclose(e, [2.0])  # (1 + 2 + 3) cm / 3 axes, the same at every keypoint
    turn = np.array([[0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)]])  # 90 deg about z
    # (1, 0, 0) -> (0, 1, 0): |d| = (1, 1, 0) m; (0, 0, 0.5) stays: mean over 6 coordinates = 2/6 m
    np.testing.assert_allclose(paper_e_op(np.zeros((1, 3)), turn, np.zeros((1, 3)), q, kp), [100.0 / 3.0])
    np.testing.assert_allclose(paper_e_op(np.zeros((1, 3)), turn, np.zeros((1, 3)), q, kp, scale=2.0), [200.0 / 3.0])


def test_the_reference_trace_says_whether_a_clip_can_pass():
    # a Catch whose object comes in from 1 m away and is caught 0.25 m up: even perfect tracking fails the paper's rule
    n = 90
    s = np.linspace(0.0, 1.0, n)[:, None]
    wrist = np.tile([0.0, 0.0, 0.25], (n, 1))
    low = reference_trace(wrist, np.array([1.0, 0.0, 0.25]) * (1.0 - s) + np.array([0.05, 0.0, 0.25]) * s)
    assert low.length == n - 1 and not episode_success("catch", low)
    np.testing.assert_allclose(low.obj_vel[:, 0], -0.95 / (n - 1) * 60.0)
    high = reference_trace(wrist + [0.0, 0.0, 0.2], np.tile([0.05, 0.0, 0.45], (n, 1)))
    assert episode_success("catch", high)
