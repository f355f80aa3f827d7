"""Closed-loop recovery after a drop (hot_warp/recovery.py, hot_warp/hop/recovery.py): a forced drop mid-clip is
detected, a recovery clip is planned from the world's current state and the world tracks it without a reset."""

import glob
import json
import os

import numpy as np
import pytest
from hot_warp.hop.compose import compose
from hot_warp.hop.grasp_set import GraspSet
from hot_warp.hop.recovery import RecoveryConfig
from hot_warp.hop.rest_poses import RestPoses
from hot_warp.hop.skills import ObjectModel, SkillConfig

from hot_warp.assets.library import load_hand_spec
from hot_warp.cli import run_cli
from hot_warp.config import EnvConfig
from hot_warp.recovery import (
    Recovery,
    holding_skills,
    make_recovery_env,
    recovery_rollout,
    world_state,
)

from .envutil import mano_dataset

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GRASPS = os.path.join(ROOT, "hop", "data", "grasps_mano_bottle")


@pytest.fixture(scope="module")
def hop_world():
    spec = load_hand_spec("mano")
    rest = RestPoses.load(sorted(glob.glob(os.path.join(ROOT, "bench", "gpu", "rest_poses_bottle_*.npz")))[0])
    return spec, GraspSet.load(GRASPS), rest, ObjectModel.load("bottle")


@pytest.fixture(scope="module")
def gmp(hop_world, tmp_path_factory):
    """One short grasp-move-place clip of the bottle (30-frame segments), saved as a test split."""
    spec, grasps, rest, obj = hop_world
    clip = compose(np.random.default_rng(0), spec, grasps, rest, obj, SkillConfig(frames=(30, 30)), "grasp-move-place")
    ds = mano_dataset([clip], "test")
    root = tmp_path_factory.mktemp("recovery")
    ds.save(str(root / "test"))
    return ds, str(root / "test")


def _teleport_object(env, w: int, pos, quat, qd_obj=None) -> None:
    """The test hook: put world ``w``'s object at (pos, quat), at rest or with joint velocity ``qd_obj`` [6], in the
    physics state."""
    import newton

    n, d = env.num_envs, env.num_fingers
    q = env.state_0.joint_q.numpy().reshape(n, -1)
    qd = env.state_0.joint_qd.numpy().reshape(n, -1)
    q[w, 6 + d : 9 + d] = pos
    q[w, 9 + d : 13 + d] = quat
    qd[w, 6 + d :] = 0.0 if qd_obj is None else qd_obj
    env.state_0.joint_q.assign(q.reshape(-1))
    env.state_0.joint_qd.assign(qd.reshape(-1))
    newton.eval_fk(env.model, env.state_0.joint_q, env.state_0.joint_qd, env.state_0)


def test_holding_skills():
    assert holding_skills(["grasp-move-place", "freemove", "move"]) == ["grasp-move-place", "move"]
    assert holding_skills(["freemove"]) == []


def test_forced_drop_is_detected_and_recovered_without_reset(hop_world, gmp):
    _, grasps, rest, obj = hop_world
    ds, _ = gmp
    env = make_recovery_env(EnvConfig(device="cpu"), ds, 2, 0.0)
    env.set_open_loop_fingers("target")
    rec = Recovery(env, grasps, obj, RecoveryConfig(), {0: ds.manifest["clips"][0]["grasps"]})
    env.reset(clips=[0, 0], frames=[0, 0])
    mid = ds.manifest["clips"][0]["segments"][1]["start"] + 10  # 10 frames into the Move
    for _ in range(mid):
        env.step(open_loop=True)
    alive = np.ones(2, dtype=bool)
    assert not rec.detect(alive).any()  # held: no drop
    # the drop: the bottle stands on the table 25 cm away from where the hand carries it
    here = env.state_0.body_q.numpy().reshape(2, -1, 7)[0, env.obj_body]
    _teleport_object(env, 0, [here[0] + 0.25, here[1], float(rest.pos[0, 2]) + 1e-3], rest.quat[0])
    env.step(open_loop=True)
    hit = rec.detect(alive)
    assert hit.tolist() == [True, False]
    frame0, step0 = env.env_frame.numpy().copy(), env.env_step.numpy().copy()
    state = world_state(env, 0)[0]
    body = env.state_0.body_q.numpy().reshape(2, -1, 7)[0]  # the state read is the simulated bodies' poses
    np.testing.assert_allclose(state.wrist_pos, body[0, :3], atol=1e-5)
    np.testing.assert_allclose(state.obj_pos, body[env.obj_body, :3], atol=1e-5)
    assert abs(abs(float(np.dot(state.wrist_quat, body[0, 3:]))) - 1.0) < 1e-5
    assert rec.recover(0)
    clip = rec.last_clip
    # its first frame is the world's state now
    np.testing.assert_allclose(clip["wrist_pos"][0], state.wrist_pos, atol=1e-5)
    np.testing.assert_allclose(clip["finger_q"][0], state.finger_q, atol=1e-5)
    np.testing.assert_allclose(clip["obj_pos"][0], state.obj_pos, atol=1e-5)
    assert abs(abs(float(np.dot(clip["wrist_quat"][0], state.wrist_quat))) - 1.0) < 1e-5
    assert abs(abs(float(np.dot(clip["obj_quat"][0], state.obj_quat))) - 1.0) < 1e-5
    # its end is the rest of the original clip from the resume frame (a frame where the reference holds the object)
    resume = clip["meta"]["resume"]
    tail = len(clip["wrist_pos"]) - resume
    start, length = int(ds.clip_start[0]), int(ds.clip_len[0]) + 1  # the recovery env pads each clip by one frame
    orig = {k: env.ref.host[k][start : start + length] for k in ("wrist_pos", "obj_pos", "finger_q")}
    # held in another grasp than the clip's (where its own does not fit the bottle standing there) until the
    # clip lets go: the object's path is the clip's throughout, the hand's after the regripped frames
    k0 = resume + clip["meta"]["regripped_frames"]
    np.testing.assert_allclose(clip["obj_pos"][resume:], orig["obj_pos"][length - tail :], atol=1e-6)
    for k, v in orig.items():
        np.testing.assert_allclose(clip[k][k0:], v[length - (len(clip["wrist_pos"]) - k0) :], atol=1e-6)
    assert np.abs(clip["wrist_pos"][resume] - clip["wrist_pos"][resume - 1]).max() < 0.01  # no jump onto the rest
    assert np.abs(np.diff(clip["wrist_pos"][: k0 - 1], axis=0)).max() < 0.03
    assert env.ref.host["contact"][start + length - tail].sum() >= 2
    np.testing.assert_allclose(clip["obj_pos"][resume - 1], orig["obj_pos"][length - tail], atol=1e-4)  # the Move ends there
    # the world tracks it: frame pointer in its slot, episode end at the clip's end, no reset (the step count goes on)
    slot = rec.slot(0)
    assert env.env_frame.numpy()[0] == slot and env.env_last.numpy()[0] == slot + len(clip["wrist_pos"]) - 1
    np.testing.assert_allclose(env.ref.obj_pos.numpy()[slot : slot + len(clip["wrist_pos"])], clip["obj_pos"], atol=1e-6)
    before = env.state_0.body_q.numpy().reshape(2, -1, 7)[0, env.obj_body, :3].copy()
    for k in range(1, 6):
        _, _, done, _ = env.step(open_loop=True)
        assert not done.numpy().any()
    assert env.env_frame.numpy()[0] == slot + 5 and env.env_frame.numpy()[1] == frame0[1] + 5
    assert (env.env_step.numpy() == step0 + 5).all()
    after = env.state_0.body_q.numpy().reshape(2, -1, 7)[0, env.obj_body, :3]
    assert np.linalg.norm(after - before) < 0.02  # the object stays where it was dropped (no reset to the reference)
    assert np.linalg.norm(env.state_0.body_q.numpy().reshape(2, -1, 7)[0, 0, :3] - state.wrist_pos) > 1e-4  # the hand moves


@pytest.fixture(scope="module")
def held_move(hop_world, tmp_path_factory):
    """A Move clip that Open-Loop tracks without a drop (tests/test_env.py's held Move of the bottle), saved as a test
    split."""
    from .test_env import held_move_clips

    arrays, _ = held_move_clips(60, max_grasps=1)
    g = int(np.nonzero(hop_world[1].held)[0][0])
    clip = {k: arrays[k] for k in ("wrist_pos", "wrist_quat", "finger_q", "finger_target", "hand_keypoints", "obj_pos", "obj_quat", "contact")}
    root = tmp_path_factory.mktemp("held_move")
    mano_dataset([clip | {"skill": "move", "meta": {"grasps": [g]}}], "test").save(str(root / "test"))
    return str(root / "test")


def _numbers(x):
    """The report without its timings."""
    if isinstance(x, dict):
        return {k: _numbers(v) for k, v in x.items() if k != "wall_s"}
    return x


def _eval(data: str, out: str, *extra) -> dict:
    from hot_warp.eval import main

    assert run_cli(main, ["--open-loop-only", "--data", data, "--device", "cpu", "--seeds", "1", "--protocol", "paper", "--json", out, *extra]) == 0
    with open(out) as f:
        return json.load(f)


def test_eval_recover_leaves_the_eval_unchanged(held_move, tmp_path):
    """A clip without drops: the eval's numbers are bitwise those without --recover, and completion is the same
    with and without recovery (no drop, no recovery)."""
    plain = _eval(held_move, str(tmp_path / "plain.json"))
    rec = _eval(held_move, str(tmp_path / "rec.json"), "--recover", "--grasps", GRASPS)
    assert "recovery" not in plain
    assert _numbers(rec["methods"]) == _numbers(plain["methods"]) and rec["records"] == plain["records"]
    row = rec["recovery"]["per_skill"]["move"]
    assert row["drops"] == row["drops_recover"] == row["recoveries"] == 0
    assert row["completion"] == row["completion_recover"]
    with open(tmp_path / "rec.md") as f:
        assert "Recovery after a drop" in f.read()


def test_recovery_rollout_after_a_forced_drop(hop_world, gmp):
    """The rollout loop: a drop forced at the first step of the Move is counted in both passes and recovered in the
    second; every episode ends (the recovery clip's time-out)."""
    _, grasps, rest, obj = hop_world
    ds, _ = gmp
    env = make_recovery_env(EnvConfig(device="cpu"), ds, 1, 0.0)
    env.set_open_loop_fingers("target")
    rec = Recovery(env, grasps, obj, RecoveryConfig(max_recoveries=1), {0: ds.manifest["clips"][0]["grasps"]})
    at = ds.manifest["clips"][0]["segments"][1]["start"] + 10
    step = env.step

    def pushed_step(*a, **k):  # the test hook: the object teleported away once, at frame `at` of the clip
        out = step(*a, **k)
        if env.env_frame.numpy()[0] == at:
            here = env.state_0.body_q.numpy().reshape(1, -1, 7)[0, env.obj_body]
            _teleport_object(env, 0, [here[0] + 0.25, here[1], float(rest.pos[0, 2]) + 1e-3], rest.quat[0])
        return out

    env.step = pushed_step
    without = recovery_rollout(env, [0], 1, None, detector=rec)[0][0]
    assert env.push_off.numpy().tolist() == [1]  # no pushes after a world's first drop
    with_ = recovery_rollout(env, [0], 1, None, recovery=rec)[0][0]
    assert without["drops"] == 1 and without["recoveries"] == 0 and not without["complete"]
    assert with_["drops"] >= 1 and with_["recoveries"] == 1
    assert with_["steps"] > without["steps"]  # the recovery clip was tracked to its end


def test_a_falling_drop_waits_for_the_object_to_rest(hop_world, gmp):
    """A drop while the object still moves: the hand holds its pose (fingers opening) until the object rests, and the
    recovery is planned from where it came to rest onto the rest of the clip it dropped."""
    _, grasps, rest, obj = hop_world
    ds, _ = gmp
    env = make_recovery_env(EnvConfig(device="cpu"), ds, 1, 0.0)
    env.set_open_loop_fingers("target")
    cfg = RecoveryConfig(max_recoveries=1)
    rec = Recovery(env, grasps, obj, cfg, {0: ds.manifest["clips"][0]["grasps"]})
    at = ds.manifest["clips"][0]["segments"][1]["start"] + 10
    step, dropped = env.step, []

    def dropping_step(*a, **k):  # once, at frame `at`: the bottle 25 cm away, 2 cm above the table, falling
        out = step(*a, **k)
        if not dropped and env.env_frame.numpy()[0] == at:
            here = env.state_0.body_q.numpy().reshape(1, -1, 7)[0, env.obj_body]
            _teleport_object(env, 0, [here[0] + 0.25, here[1], float(rest.pos[0, 2]) + 0.02], rest.quat[0], [0, 0, -0.3, 0, 0, 0])
            dropped.append(True)
        return out

    env.step = dropping_step
    calls = []
    wait, recover = rec.wait, rec.recover

    def obj_now():
        bq = env.state_0.body_q.numpy().reshape(1, -1, 7)[0, env.obj_body]
        return bq[:3].copy(), bool(rec.moving()[0])

    rec.wait = lambda w: (calls.append(("wait", int(env.env_step.numpy()[w]), *obj_now())), wait(w))[1]
    rec.recover = lambda w: (calls.append(("recover", int(env.env_step.numpy()[w]), *obj_now())), recover(w))[1]
    out = recovery_rollout(env, [0], 1, None, recovery=rec)[0][0]
    assert [c[0] for c in calls] == ["wait", "recover"] and out["recoveries"] == 1
    (_, t_wait, p_drop, moving_drop), (_, t_plan, p_rest, moving_plan) = calls
    assert moving_drop and not moving_plan and 0 < t_plan - t_wait < cfg.max_wait_frames
    assert p_rest[2] < p_drop[2] - 0.01  # it fell onto the table before the plan
    clip = rec.last_clip
    np.testing.assert_allclose(clip["obj_pos"][0], p_rest, atol=1e-5)  # planned from where it rests
    start, length = int(ds.clip_start[0]), int(ds.clip_len[0]) + 1
    np.testing.assert_allclose(clip["obj_pos"][-1], env.ref.host["obj_pos"][start + length - 1], atol=1e-6)  # onto the dropped clip's rest


def test_eval_recover_with_unseen_objects_runs_in_the_test_objects_env(hop_world, tmp_path):
    """``--recover`` with ``--unseen-objects``: the recovery pass runs the checkpoint in the env of the test clips'
    objects (``evaluation.checkpoint_config``), as the eval itself does; here a one-object run on its own object."""
    from hot_warp.eval import main as eval_main
    from hot_warp.train import main as train_main

    from .test_env import held_move_clips

    arrays, _ = held_move_clips(40, max_grasps=1)
    g = int(np.nonzero(hop_world[1].held)[0][0])
    clip = {k: arrays[k] for k in ("wrist_pos", "wrist_quat", "finger_q", "finger_target", "hand_keypoints", "obj_pos", "obj_quat", "contact")}
    root = tmp_path / "data"
    for split in ("train", "test"):
        mano_dataset([clip | {"skill": "move", "meta": {"grasps": [g]}}], split).save(str(root / split))
    runs = str(tmp_path / "runs")
    assert train_main(["--data", str(root), "--skills", "move", "--preset", "tiny", "--device", "cpu", "--max-iterations", "1",
                       "--runs", runs, "--run-name", "r", "--no-eval"]) == 0
    out = str(tmp_path / "rec.json")
    assert run_cli(eval_main, ["--checkpoint", os.path.join(runs, "r", "model_0.pt"), "--data", str(root / "test"), "--device", "cpu",
                               "--seeds", "1", "--protocol", "paper", "--recover", "--grasps", GRASPS, "--unseen-objects",
                               "--json", out]) == 0
    with open(out) as f:
        rep = json.load(f)
    row = rep["recovery"]["per_skill"]["move"]
    assert rep["recovery"]["method"] == "hot" and row["episodes"] == 1 and 0.0 <= row["completion"] <= 1.0


def test_recovery_bench_writes_each_push_scale(held_move, tmp_path, monkeypatch):
    """bench/recovery.py: one record per push scale, the JSON rewritten after each (a run stopped by a call's limit
    keeps the scales it finished), and a markdown twin; no scale at all is a one-line error."""
    import bench.recovery as bench_recovery

    out = str(tmp_path / "rec.json")
    seen = []
    write = bench_recovery.write
    monkeypatch.setattr(bench_recovery, "write", lambda r, p: (seen.append([x["push_scale"] for x in r["records"]]), write(r, p))[1])
    assert bench_recovery.main(["--data", held_move, "--open-loop-only", "--grasps", GRASPS, "--push-scales", "0,1", "--seeds", "1",
                                "--num-envs", "1", "--device", "cpu", "--json", out]) == 0
    assert seen[:2] == [[0.0], [0.0, 1.0]]
    with open(out) as f:
        report = json.load(f)
    assert [r["push_scale"] for r in report["records"]] == [0.0, 1.0] and report["device"].startswith("cpu (")
    assert all(r["method"] == "open_loop_squeezed" and r["episodes"] == 1 for r in report["records"])
    with open(str(tmp_path / "rec.md")) as f:
        md = f.read()
    assert "| 1 | move |" in md and "How the episodes ended" in md and "| scale 1, move | with recovery |" in md
    with pytest.raises(SystemExit):
        bench_recovery.main(["--data", held_move, "--open-loop-only", "--push-scales", " ", "--json", out])


def test_episode_outcomes_split_what_completion_counts():
    """Each episode of a recovery rollout ends in exactly one outcome, and the complete ones are what completion counts."""
    from hot_warp.hop.recovery import RecoveryConfig
    from hot_warp.recovery import OUTCOMES, episode_outcome, summarise_recovery

    cfg = RecoveryConfig()
    ep = lambda complete, drops, recoveries, pos=0.0: {"complete": complete, "drops": drops, "recoveries": recoveries,  # noqa: E731
                                                      "steps": 10, "pos_err": pos, "rot_err": 0.0}
    cases = [(ep(True, 0, 0), "complete"), (ep(True, 1, 1), "recovered_complete"),
             (ep(False, 0, 0, pos=cfg.done_pos + 0.01), "off_position"), (ep(False, 0, 0), "off_orientation"),
             (ep(False, 1, 0), "dropped"), (ep(False, 2, 1), "recovered_dropped_again"), (ep(False, 1, 1), "recovered_off_pose")]
    for r, want in cases:
        assert episode_outcome(r, cfg) == want
    assert sorted(w for _, w in cases) == sorted(OUTCOMES)
    without = {0: [r for r, _ in cases[:4]], 1: [ep(False, 1, 0)] * 3}
    with_ = {0: [r for r, _ in cases[:4]], 1: [r for r, _ in cases[4:]]}
    row = summarise_recovery(without, with_, {0: "move", 1: "move"}, cfg)["move"]
    assert sum(row["outcomes"].values()) == sum(row["outcomes_recover"].values()) == row["episodes"] == 7
    assert row["outcomes"]["dropped"] == 3 and row["outcomes_recover"]["recovered_dropped_again"] == 1
    for key, comp in (("outcomes", "completion"), ("outcomes_recover", "completion_recover")):
        assert (row[key]["complete"] + row[key]["recovered_complete"]) / 7 == pytest.approx(row[comp])
