"""The eval's two protocols (hot_warp.evaluation): the frame protocol ends a rollout at the failure thresholds, the
paper's second pass runs every episode to its clip's end and scores it by the skill's rule (hot_warp.protocol) with
the paper's keypoint E_op; reports list every (method, protocol, skill) as a record and read old ones."""

import numpy as np

from hot_warp.config import EnvConfig
from hot_warp.evaluation import evaluate, make_eval_env, make_paper_env, markdown, paired_gain, paper_rollout, paper_traces, report_dict, rollout
from hot_warp.hop.clips import ClipDataset

from .envutil import clip_list, hover_clips, mano_dataset

FRAMES = 40
SHIFT, JUMP = 0.45, 5
"""Clip 0's reference object jumps this far [m] in x at this frame (at rest before: no velocity at the reset) while
the simulated one rests."""


def _dataset(skill: str = "move") -> ClipDataset:
    per = clip_list(hover_clips(frames=FRAMES, num_clips=2, skill=skill), skill)
    per[0]["obj_pos"][JUMP:, 0] += SHIFT
    return mano_dataset(per, "test")


def test_the_paper_pass_runs_past_the_failure_threshold_and_scores_by_the_rule():
    ds = _dataset()
    frame_env = make_eval_env(EnvConfig(), ds, 2, 0.0)
    frame = rollout(frame_env, [0, 1], 1)
    assert frame[0][0]["tracked"] < frame[0][0]["frames"]  # the frame protocol's rollout of clip 0 failed and ended
    assert frame[1][0]["tracked"] == frame[1][0]["frames"] == FRAMES - 1
    env = make_paper_env(EnvConfig(), ds, 2)
    assert env.cfg.perturb_scale == 0.0 and np.isinf(env.cfg.termination.fail_obj_pos)
    paper = paper_rollout(env, [0, 1], 1)
    slid, still = paper[0][0], paper[1][0]
    assert slid["steps"] == slid["length"] == still["steps"] == FRAMES - 1  # every episode to its clip's end
    assert slid["rule"] == "move" and slid["reference"] and still["reference"]
    assert not slid["success"] and still["success"]
    # the paper's E_op: every keypoint is off by the jump in x alone, a third of it per axis, on the steps into frames
    # JUMP.. (step n lands on frame n + 1)
    dx = SHIFT * (np.arange(1, FRAMES) >= JUMP)
    np.testing.assert_allclose(slid["e_op"], 100.0 * np.mean(dx) / 3.0, atol=0.3)
    assert still["e_op"] < 0.3


def test_the_paper_traces_carry_the_clips_keyframe_holds():
    """A clip's ``keyframe_frames`` (its manifest entry) reach its traces as ``hold_ends``, where Rotate checks; a clip
    without them keeps the scaled steps (None)."""
    per = clip_list(hover_clips(frames=FRAMES, num_clips=2, skill="rotate"), "rotate")
    per[0]["meta"] = {"keyframe_frames": [10, 15, 15]}  # the hover object holds still: every hold holds
    env = make_paper_env(EnvConfig(), mano_dataset(per, "test"), 2)
    got = {c: (trace, rule, ref) for c, trace, rule, ref in paper_traces(env, [0, 1], 1)}
    trace, rule, ref = got[0]
    assert rule == "rotate" and trace.length == FRAMES - 1
    assert trace.hold_ends.tolist() == ref.hold_ends.tolist() == [8, 23, 38]  # the steps into frames 9, 24, 39
    assert got[1][0].hold_ends is None and got[1][2].hold_ends is None


def test_a_report_holds_both_protocols_and_both_open_loops_as_records():
    ds = _dataset(skill="freemove")  # no paper rule: scored by Move's
    env = make_eval_env(EnvConfig(), ds, 2, 0.0)
    paper_env = make_paper_env(EnvConfig(), ds, 2)
    res = evaluate(env, None, 1, ("open_loop_squeezed", "open_loop_paper"), paper_env)
    rep = report_dict(env, res, ds, 1, None, 0.0)
    assert rep["protocols"] == ["frame", "paper"]
    keys = {(r["method"], r["protocol"]) for r in rep["records"]}
    assert keys == {(m, p) for m in ("open_loop_squeezed", "open_loop_paper") for p in ("frame", "paper")}
    paper = {r["method"]: r for r in rep["records"] if r["protocol"] == "paper"}
    assert paper["open_loop_squeezed"]["sr"] == 0.5 and paper["open_loop_squeezed"]["episodes"] == 2  # clip 0 slides away
    assert res["open_loop_squeezed"]["paper"]["per_skill"]["freemove"]["rule"] == "move"
    md = markdown(rep)
    assert "## Paper protocol" in md and "| open_loop_paper | freemove | move |" in md
    # a report from before the paper protocol (one frame table, the old method name) still renders
    old = {k: v for k, v in rep.items() if k not in ("protocols", "records")}
    old["methods"] = {"open_loop": {"per_skill": res["open_loop_squeezed"]["per_skill"]}}
    assert "| open_loop | freemove |" in markdown(old) and "Paper protocol" not in markdown(old)


def test_paired_gain_is_the_pooled_frame_sr_difference_with_its_paired_standard_error():
    old = {"success_frames": [50, 50, 20], "frames": [100, 100, 50], "paper_success": [False, True, False]}
    new = {"success_frames": [60, 40, 35], "frames": [100, 100, 50], "paper_success": [True, True, False]}
    c = paired_gain(new, old)
    assert np.isclose(c["new"]["frame_sr"], 135 / 250) and np.isclose(c["old"]["frame_sr"], 120 / 250)
    assert np.isclose(c["gain"], 15 / 250) and c["rollouts"] == 3
    assert np.isclose(c["gain_se"], np.std([10, -10, 15], ddof=1) * np.sqrt(3) / 250)
    assert np.isclose(c["new"]["paper_sr"], 2 / 3) and np.isclose(c["old"]["paper_sr"], 1 / 3)


def test_two_passes_over_one_env_draw_the_same_perturbed_starts():
    """The frame protocol perturbs its starts; a second pass over the same env (the Validator's start and checkpoint,
    the eval's methods) must draw the same perturbations, though the first pass stepped the env (its step counter keys
    the reset streams)."""
    cfg = EnvConfig()
    cfg.perturb.prob = 1.0  # every start perturbed
    env = make_eval_env(cfg, _dataset(), 2, 1.0)
    first = rollout(env, [0, 1], 2)
    assert first[1][0] != first[1][1]  # the two seeds' starts differ: the perturbation is on
    assert rollout(env, [0, 1], 2) == first
