"""Observation modes (kernels/observations.py OBS_MODES): each mode's observation set against HOT's, on every device;
the env's num_obs, its dispatch and the default mode's kernel."""

import numpy as np
import pytest
import warp as wp
from scipy.spatial.transform import Rotation as Rot

from hot_warp.config import EnvConfig
from hot_warp.env import TrackingEnv
from hot_warp.kernels.observations import DEXGEN_DROPPED, OBS_KERNELS, OBS_MODES, compute_observations_kernel, obs_layout
from hot_warp.kernels.types import DataStruct, make_struct, physics

from .envutil import hover_clips
from .test_kernels import DEVICES, OBS_DIMS, _layout, _obs_inputs, _obs_reference, _obs_setup, _run_obs, _slices, f32

POINTS = ("hand_keypoints", "obj_pos", "obj_keypoints", "goal_wrist_pos", "goal_obj_pos", "wrist_target_pos")
VECTORS = ("finger_body_vel", "tip_force", "obj_linvel", "obj_angvel", "goal_wrist_vel")
ROTATIONS = ("obj_rot", "goal_wrist_rot", "goal_obj_rot", "wrist_target_rot")


@pytest.fixture(params=DEVICES)
def device(request):
    return request.param


def _run_mode(device, P, mode, joint_target_q=None):
    """obs [N, O] and privileged [N, P] of ``mode``'s kernel (feature-major, as the env launches it)."""
    policy, extra = obs_layout(P["d"], len(P["kp_body"]), P["obj_body"] - 1, P["tips"], len(P["obj_kp"]), mode)
    no, npv, n = sum(s for _, s in policy), sum(s for _, s in extra), P["n"]
    obs = wp.array(np.full((no, n), np.nan, np.float32), dtype=float, device=device)
    privileged = wp.array(np.full((npv, n), np.nan, np.float32), dtype=float, device=device)
    ins = _obs_inputs(device, P, obs, privileged, P["joint_q"] if joint_target_q is None else joint_target_q)
    wp.launch(OBS_KERNELS[(mode, False)], dim=n, inputs=ins, device=device)
    return obs.numpy().T.astype(np.float64), privileged.numpy().T.astype(np.float64), policy


def _hot(device, P):
    obs, critic = _run_obs(device, P)
    policy, _ = _layout(P)
    sl, no = _slices(policy)
    return {name: obs[:, s] for name, s in sl.items()}, critic[:, no:]


def _by_name(obs, layout):
    sl, _ = _slices(layout)
    return {name: obs[:, s] for name, s in sl.items()}


def _against_hot(device, P, mode, joint_target_q=None):
    """HOT's and ``mode``'s observation terms by name, ``mode``'s obs [N, O] and layout; its privileged part is HOT's."""
    hot, hot_priv = _hot(device, P)
    obs, priv, layout = _run_mode(device, P, mode, joint_target_q)
    np.testing.assert_allclose(priv, hot_priv, atol=1e-6)
    return hot, _by_name(obs, layout), obs, layout


def test_mode_layouts():
    c = OBS_DIMS
    hot = [k for k, _ in obs_layout(c["d"], c["k"], c["nfb"], c["tips"], c["m"])[0]]
    assert [k for k, _ in obs_layout(c["d"], c["k"], c["nfb"], c["tips"], c["m"], "world")[0]] == hot
    sm = dict(obs_layout(c["d"], c["k"], c["nfb"], c["tips"], c["m"], "skillmimic")[0])
    assert "obj_keypoints" not in sm and sm["obj_pos"] == 3 and sm["obj_rot"] == 6 and list(sm) == [k for k in hot if k != "obj_keypoints"]
    dg = dict(obs_layout(c["d"], c["k"], c["nfb"], c["tips"], c["m"], "dexgen")[0])
    assert not any(k.startswith("obj_") or k.startswith("goal_obj") for k in dg) and "tip_force" not in dg
    assert dg["finger_pd_error"] == c["d"] and set(dg) == (set(hot) - set(DEXGEN_DROPPED)) | {"finger_pd_error"}
    extras = {m: obs_layout(c["d"], c["k"], c["nfb"], c["tips"], c["m"], m)[1] for m in OBS_MODES}
    assert all(e == extras["hot"] for e in extras.values())
    with pytest.raises(ValueError, match="observation mode"):
        obs_layout(c["d"], c["k"], c["nfb"], c["tips"], c["m"], "nope")


def test_world_mode_is_hot_in_the_world_frame(device):
    """Every wrist-local term of "world" is HOT's rotated/translated back by the wrist pose; the rest is equal."""
    P = _obs_setup(np.random.default_rng(31))
    hot, world, _, layout = _against_hot(device, P, "world")
    for w in range(P["n"]):
        bq = P["body_q"][w * P["bpw"]].astype(np.float64)
        R, p = Rot.from_quat(bq[3:]), bq[:3]
        for name, v in hot.items():
            h = v[w]
            if name in POINTS:
                expect = (R.apply(h.reshape(-1, 3)) + p).ravel()
            elif name in VECTORS or name in ROTATIONS:  # 6D = two matrix columns, rotated as two vectors
                expect = R.apply(h.reshape(-1, 3)).ravel()
            else:
                expect = h
            np.testing.assert_allclose(world[name][w], expect, rtol=1e-5, atol=1e-4, err_msg=f"world {w} {name}")
    # against the numpy reference too: the object keypoints in the world frame
    ref = _obs_reference(P)
    np.testing.assert_allclose(world["wrist_pos"], np.stack([r["wrist_pos"] for r in ref]), atol=1e-6)
    moved = dict(P, body_q=P["body_q"].copy())
    moved["body_q"][:, :3] += f32([0.3, -0.2, 0.1])  # a translated world: "world" entries move, HOT's do not
    obs2, _, _ = _run_mode(device, moved, "world")
    assert not np.allclose(_by_name(obs2, layout)["obj_pos"], world["obj_pos"], atol=1e-3)


def test_skillmimic_mode_sees_pose_not_keypoints(device):
    rng = np.random.default_rng(32)
    P = _obs_setup(rng)
    hot, sm, obs, layout = _against_hot(device, P, "skillmimic")
    assert "obj_keypoints" not in sm
    for name, v in sm.items():
        np.testing.assert_allclose(v, hot[name], rtol=1e-6, atol=1e-6, err_msg=name)
    # other object keypoints (another shape): nothing changes
    P2 = dict(P, obj_kp=f32(rng.normal(scale=0.08, size=P["obj_kp"].shape)))
    obs2, _, _ = _run_mode(device, P2, "skillmimic")
    np.testing.assert_array_equal(obs2, obs)
    assert not np.allclose(_hot(device, P2)[0]["obj_keypoints"], hot["obj_keypoints"])
    # a rotated object: its 6D pose does change
    P3 = dict(P, body_q=P["body_q"].copy())
    ob = P["obj_body"]
    P3["body_q"][ob :: P["bpw"], 3:] = f32(Rot.random(P["n"], random_state=1).as_quat())
    obs3, _, _ = _run_mode(device, P3, "skillmimic")
    assert not np.allclose(_by_name(obs3, layout)["obj_rot"], sm["obj_rot"], atol=1e-3)


def test_dexgen_mode_sees_no_object(device):
    rng = np.random.default_rng(33)
    P = _obs_setup(rng)
    target = f32(P["joint_q"] + rng.normal(scale=0.3, size=P["joint_q"].shape))
    hot, dg, obs, _ = _against_hot(device, P, "dexgen", target)
    d, cpw = P["d"], P["cpw"]
    for w in range(P["n"]):
        q = slice(w * cpw + 6, w * cpw + 6 + d)
        np.testing.assert_allclose(dg["finger_pd_error"][w], target[q].astype(np.float64) - P["joint_q"][q], atol=1e-6)
    for name, v in dg.items():
        if name != "finger_pd_error":
            np.testing.assert_allclose(v, hot[name], rtol=1e-6, atol=1e-6, err_msg=name)
    # everything about the object moved, rescaled, reshaped, its goal and its contact forces changed: identical
    P2 = dict(P, body_q=P["body_q"].copy(), body_qd=P["body_qd"].copy())
    ob = P["obj_body"]
    P2["body_q"][ob :: P["bpw"]] = f32(np.concatenate([rng.normal(size=(P["n"], 3)), Rot.random(P["n"], random_state=2).as_quat()], 1))
    P2["body_qd"][ob :: P["bpw"]] = f32(rng.normal(size=(P["n"], 6)))
    P2.update(obj_kp=f32(rng.normal(scale=0.08, size=P["obj_kp"].shape)), tip_force=f32(rng.normal(size=P["tip_force"].shape)),
              ref_obj_pos=f32(rng.normal(size=P["ref_obj_pos"].shape)), ref_obj_quat=f32(Rot.random(P["t"], random_state=3).as_quat()))
    obs2, _, _ = _run_mode(device, P2, "dexgen", target)
    np.testing.assert_array_equal(obs2, obs)
    # a different PD target does change it
    obs3, _, _ = _run_mode(device, P, "dexgen", f32(target + 0.1))
    assert not np.allclose(obs3, obs)


def test_env_modes_cpu():
    """The env's num_obs follows the mode; the default mode runs HOT's kernel unchanged (bit-identical to a direct
    launch on the env's state); "dexgen"'s PD errors are the env's joint targets minus its joint angles."""
    assert EnvConfig().obs_mode == "hot"
    envs = {m: TrackingEnv(EnvConfig(num_envs=2, perturb_scale=0.0, obs_mode=m), hover_clips()) for m in ("hot", "dexgen")}
    for m, env in envs.items():
        assert env.num_obs == sum(s for _, s in env.obs_layout) and env.torch["obs"].shape == (2, env.num_obs)
        assert env.num_critic_obs == env.num_obs + env.num_privileged
        env.reset()
        env.torch["actions"].uniform_(-0.5, 0.5)
        env.step()
    assert envs["dexgen"].num_obs < envs["hot"].num_obs
    hot = envs["hot"]
    m, d, ref, st = hot.mdp_model, hot.mdp_data, hot.ref, hot.state_0
    obs = wp.zeros_like(hot.obs)
    priv = wp.zeros_like(hot.privileged)
    out = make_struct(DataStruct, **{**{k: getattr(d.struct, k) for k in DataStruct.vars}, "obs": obs, "privileged": priv})
    wp.launch(compute_observations_kernel, dim=m.num_envs, inputs=[m.struct, m.obj_kp, ref.struct, physics(st), out], device=obs.device)
    np.testing.assert_array_equal(obs.numpy(), hot.obs.numpy())
    np.testing.assert_array_equal(priv.numpy(), hot.privileged.numpy())
    dg = envs["dexgen"]
    sl, _ = _slices(dg.obs_layout)
    cpw, nf = dg.coords_per_world, dg.num_fingers
    q, tq = dg.state_0.joint_q.numpy(), dg.control.joint_target_q.numpy()
    err = np.stack([tq[w * cpw + 6 : w * cpw + 6 + nf] - q[w * cpw + 6 : w * cpw + 6 + nf] for w in range(2)])
    np.testing.assert_allclose(dg.torch["obs"].numpy()[:, sl["finger_pd_error"]], err, atol=1e-6)
    assert np.abs(err).max() > 1e-4  # the targets moved away from the joints


def test_baseline_flags():
    """--baseline sets the obs mode, absolute actions, uniform sampling, no augmentation; a contradicting flag fails."""
    from hot_warp.policy import env_config
    from hot_warp.train import env_overrides, parse_args, training_preset

    for name in ("skillmimic", "dexgen"):
        args = parse_args(["--baseline", name, "--preset", "cpu"])
        assert args.obs_mode == name and args.residual_to_reference is False and args.no_augmentation
        preset = training_preset(args, "cpu")
        assert preset["baseline"] == name and not preset["adaptive_sampling"] and preset["warm_start"] == 0 and preset["anchor_weight"] == 0.0
        cfg = env_config(preset, "mano", "bottle", "cpu", 0, env_overrides(args))
        assert cfg.obs_mode == name and cfg.action.finger_residual == 0.0 and not cfg.action.wrist_feedforward
    assert parse_args(["--obs-mode", "world"]).obs_mode == "world" and parse_args([]).obs_mode is None
    with pytest.raises(SystemExit):
        parse_args(["--baseline", "dexgen", "--obs-mode", "hot"])
    with pytest.raises(SystemExit):
        parse_args(["--baseline", "skillmimic", "--residual-to-reference"])


def test_baseline_run_records_and_eval_honours_obs_mode(tmp_path):
    """A 1-iteration --baseline dexgen run writes its mode to config.json; eval and export build its env from that config
    (the actor's input size is the mode's num_obs)."""
    import glob
    import json
    import os

    from hot_warp.eval import main as eval_main
    from hot_warp.train import main

    from .test_train import _dataset

    data = str(tmp_path / "data")
    _dataset(data, "train")
    _dataset(data, "test", clips=1)
    runs = str(tmp_path / "runs")
    assert main(["--data", data, "--skills", "freemove", "--preset", "tiny", "--device", "cpu", "--max-iterations", "1",
                 "--runs", runs, "--no-eval", "--save-interval", "1", "--baseline", "dexgen"]) == 0
    (run_dir,) = glob.glob(os.path.join(runs, "freemove__*"))
    with open(os.path.join(run_dir, "config.json")) as f:
        cfg = json.load(f)
    assert cfg["env"]["obs_mode"] == "dexgen" and cfg["preset"]["baseline"] == "dexgen" and cfg["sampling"]["lambda_s"] == 0.0
    # --no-augmentation's switch and the paper's DexGen reward (object pose and finger terms)
    assert cfg["augmentation"] is False and cfg["env"]["scale_prob"] == 0.0 and cfg["curriculum"]["stage2_perturb_scale"] == 0.0
    assert cfg["env"]["reward"]["off"] == ["p", "wp", "wr", "interact", "contact"]
    assert cfg["env"]["action"]["finger_residual"] == 0.0 and not cfg["env"]["action"]["wrist_feedforward"]
    out = str(tmp_path / "eval.json")
    ckpt = sorted(glob.glob(os.path.join(run_dir, "model_*.pt")))[-1]
    assert eval_main(["--checkpoint", ckpt, "--data", data, "--seeds", "1", "--device", "cpu", "--json", out]) == 0
    from hot_warp.export import main as export_main

    assert export_main(["--checkpoint", ckpt, "--data", data, "--clip", "0", "--out", str(tmp_path / "rollout.usda")]) == 0


def test_multi_object_env_modes_cpu():
    """The multi-object twins: in "world" each world's object keypoints (its own object's) are HOT's moved back to the
    world frame; "skillmimic" and "dexgen" are HOT's observation less their dropped terms."""
    from .test_multi_object import OBJECTS, object_clips

    envs = {}
    for m in ("hot", "world", "skillmimic", "dexgen"):
        env = TrackingEnv(EnvConfig(num_envs=4, perturb_scale=0.0, objects=OBJECTS, obs_mode=m),
                          [object_clips("bottle", 2, 0.0), object_clips("cube", 2, 0.12)])
        env.reset()
        envs[m] = {name: env.torch["obs"].numpy()[:, s].astype(np.float64) for name, s in _slices(env.obs_layout)[0].items()}
        if m == "hot":
            wrist = env.state_0.body_q.numpy()[:: env.bodies_per_world].astype(np.float64)
    hot = envs["hot"]
    for w in range(4):
        R, p = Rot.from_quat(wrist[w, 3:]), wrist[w, :3]
        np.testing.assert_allclose(envs["world"]["obj_keypoints"][w], (R.apply(hot["obj_keypoints"][w].reshape(-1, 3)) + p).ravel(), atol=1e-5)
        np.testing.assert_allclose(envs["world"]["obj_pos"][w], R.apply(hot["obj_pos"][w]) + p, atol=1e-5)
    assert not np.allclose(hot["obj_keypoints"][0], hot["obj_keypoints"][1])  # the two objects' keypoints differ
    for m in ("skillmimic", "dexgen"):
        for name, v in envs[m].items():
            if name != "finger_pd_error":
                np.testing.assert_allclose(v, hot[name], atol=1e-6, err_msg=f"{m} {name}")
    assert "obj_keypoints" not in envs["skillmimic"] and "obj_pos" not in envs["dexgen"]
