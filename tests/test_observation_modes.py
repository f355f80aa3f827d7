"""Observation modes (kernels/observations.py OBS_MODES): each mode's observation set against HOT's, on every device;
the env's num_obs, its dispatch and the default mode's kernel; the runs that record a mode and read it back."""

import numpy as np
import pytest
import warp as wp
from scipy.spatial.transform import Rotation as Rot

from hot_warp.config import EnvConfig
from hot_warp.env import TrackingEnv
from hot_warp.kernels.observations import DEXGEN_DROPPED, OBS_KERNELS, OBS_MODES, WRIST_TARGET, compute_observations_kernel, obs_layout
from hot_warp.kernels.types import DataStruct, make_struct, physics

from .envutil import hover_clips
from .test_kernels import DEVICES, OBS_DIMS, _layout, _obs_inputs, _obs_reference, _obs_setup, _run_obs, _slices, f32
from .test_train import data as hover_data  # noqa: F401 (the fixture: 3 train, 2 test hover clips)

POINTS = ("hand_keypoints", "obj_pos", "obj_keypoints", "goal_wrist_pos", "goal_obj_pos", "wrist_target_pos")
VECTORS = ("finger_body_vel", "tip_force", "obj_linvel", "obj_angvel", "goal_wrist_vel")
ROTATIONS = ("obj_rot", "goal_wrist_rot", "goal_obj_rot", "wrist_target_rot")


@pytest.fixture(params=DEVICES)
def device(request):
    return request.param


def _train_once(data, runs, *flags):
    """A 1-iteration tiny CPU run with ``flags`` (no evaluation, a checkpoint); its run folder and config.json."""
    import glob
    import json
    import os

    from hot_warp.train import main

    assert main(["--data", data, "--skills", "freemove", "--preset", "tiny", "--device", "cpu", "--max-iterations", "1",
                 "--runs", runs, "--no-eval", "--save-interval", "1", *flags]) == 0
    (run_dir,) = glob.glob(os.path.join(runs, "freemove__*"))
    with open(os.path.join(run_dir, "config.json")) as f:
        return run_dir, json.load(f)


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


def test_no_wrist_target_mode_is_hot_less_the_wrist_target(device):
    """"hot_no_wrist_target": HOT's layout less exactly ``wrist_target_pos`` (3) and ``wrist_target_rot`` (6), every
    other entry HOT's, the privileged part HOT's (``_against_hot``); the wrist target no longer reaches the policy."""
    c = OBS_DIMS
    hot_policy, hot_extra = obs_layout(c["d"], c["k"], c["nfb"], c["tips"], c["m"])
    policy, extra = obs_layout(c["d"], c["k"], c["nfb"], c["tips"], c["m"], "hot_no_wrist_target")
    assert [e for e in hot_policy if e[0] in WRIST_TARGET] == [("wrist_target_pos", 3), ("wrist_target_rot", 6)]
    assert policy == [e for e in hot_policy if e[0] not in WRIST_TARGET] and extra == hot_extra
    rng = np.random.default_rng(34)
    P = _obs_setup(rng)
    hot, nw, obs, layout = _against_hot(device, P, "hot_no_wrist_target")
    assert layout == policy and obs.shape == (P["n"], sum(s for _, s in hot_policy) - 9) and not np.isnan(obs).any()
    for name, v in nw.items():
        np.testing.assert_allclose(v, hot[name], rtol=1e-6, atol=1e-6, err_msg=name)
    # another wrist target: HOT's observation changes, this mode's is identical
    P2 = dict(P, wrist_target_pos=f32(P["wrist_target_pos"] + rng.normal(scale=0.05, size=P["wrist_target_pos"].shape)),
              wrist_target_quat=f32(Rot.random(P["n"], random_state=4).as_quat()))
    obs2, _, _ = _run_mode(device, P2, "hot_no_wrist_target")
    np.testing.assert_array_equal(obs2, obs)
    hot2 = _hot(device, P2)[0]
    for name in WRIST_TARGET:
        assert not np.allclose(hot2[name], hot[name]), name


def test_no_wrist_target_env_is_hot_less_the_wrist_target_step_by_step():
    """Two envs of one config but the mode, driven by the same actions: after the reset and each of 4 steps every
    policy entry of "hot_no_wrist_target" is HOT's bit for bit, and so are the privileged part, the reward and the
    physics state; the dropped wrist target did move (it carried information)."""
    import torch

    envs = {m: TrackingEnv(EnvConfig(num_envs=3, obs_mode=m), hover_clips()) for m in ("hot", "hot_no_wrist_target")}
    hot, nw = envs["hot"], envs["hot_no_wrist_target"]
    assert nw.num_obs == hot.num_obs - 9 and nw.num_privileged == hot.num_privileged
    assert nw.critic_layout[len(nw.obs_layout) :] == hot.critic_layout[len(hot.obs_layout) :]
    sl_hot, sl_nw = _slices(hot.obs_layout)[0], _slices(nw.obs_layout)[0]
    assert set(sl_hot) - set(sl_nw) == set(WRIST_TARGET)
    gen = torch.Generator().manual_seed(0)
    targets = []
    for step in range(5):
        if step == 0:
            for env in envs.values():
                env.reset()
        else:
            a = 0.5 * torch.randn(hot.num_envs, hot.num_actions, generator=gen)
            for env in envs.values():
                env.step(a.clone())
        h, n = hot.torch["obs"].numpy(), nw.torch["obs"].numpy()
        for name, s in sl_nw.items():
            np.testing.assert_array_equal(n[:, s], h[:, sl_hot[name]], err_msg=f"step {step} {name}")
        for key in ("privileged", "reward"):
            np.testing.assert_array_equal(nw.torch[key].numpy(), hot.torch[key].numpy(), err_msg=f"step {step} {key}")
        np.testing.assert_array_equal(nw.state_0.body_q.numpy(), hot.state_0.body_q.numpy())
        targets.append(h[:, sl_hot["wrist_target_pos"]].copy())
    assert np.abs(targets[-1] - targets[0]).max() > 1e-3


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
        assert preset["validation_clips"] == 0  # no Open-Loop start to fall back to
        cfg = env_config(preset, "mano", "bottle", "cpu", 0, env_overrides(args))
        assert cfg.obs_mode == name and cfg.action.finger_residual == 0.0 and not cfg.action.wrist_feedforward
    assert parse_args(["--obs-mode", "world"]).obs_mode == "world" and parse_args([]).obs_mode is None
    with pytest.raises(SystemExit):
        parse_args(["--baseline", "dexgen", "--obs-mode", "hot"])
    with pytest.raises(SystemExit):
        parse_args(["--baseline", "skillmimic", "--residual-to-reference"])


def test_baseline_run_records_and_eval_honours_obs_mode(tmp_path, hover_data):
    """A 1-iteration --baseline dexgen run writes its mode to config.json; eval and export build its env from that config
    (the actor's input size is the mode's num_obs)."""
    import glob
    import os

    from hot_warp.eval import main as eval_main

    run_dir, cfg = _train_once(hover_data, str(tmp_path / "runs"), "--baseline", "dexgen")
    assert cfg["env"]["obs_mode"] == "dexgen" and cfg["preset"]["baseline"] == "dexgen" and cfg["sampling"]["lambda_s"] == 0.0
    # --no-augmentation's switch and the paper's DexGen reward (object pose and finger terms)
    assert cfg["augmentation"] is False and cfg["env"]["scale_prob"] == 0.0 and cfg["curriculum"]["stage2_perturb_scale"] == 0.0
    assert cfg["env"]["reward"]["off"] == ["p", "wp", "wr", "interact", "contact"]
    assert cfg["env"]["action"]["finger_residual"] == 0.0 and not cfg["env"]["action"]["wrist_feedforward"]
    out = str(tmp_path / "eval.json")
    ckpt = sorted(glob.glob(os.path.join(run_dir, "model_*.pt")))[-1]
    assert eval_main(["--checkpoint", ckpt, "--data", hover_data, "--seeds", "1", "--device", "cpu", "--json", out]) == 0
    from hot_warp.export import main as export_main

    assert export_main(["--checkpoint", ckpt, "--data", hover_data, "--clip", "0", "--out", str(tmp_path / "rollout.usda")]) == 0


def test_multi_object_env_modes_cpu():
    """The multi-object twins: in "world" each world's object keypoints (its own object's) are HOT's moved back to the
    world frame; "skillmimic", "dexgen" and "hot_no_wrist_target" are HOT's observation less their dropped terms."""
    from .test_multi_object import OBJECTS, object_clips

    envs = {}
    for m in OBS_MODES:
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
    for m in ("skillmimic", "dexgen", "hot_no_wrist_target"):
        for name, v in envs[m].items():
            if name != "finger_pd_error":
                np.testing.assert_allclose(v, hot[name], atol=1e-6, err_msg=f"{m} {name}")
    assert "obj_keypoints" not in envs["skillmimic"] and "obj_pos" not in envs["dexgen"]
    assert set(envs["hot"]) - set(envs["hot_no_wrist_target"]) == set(WRIST_TARGET)


def test_no_wrist_target_run_records_resumes_and_evaluates_with_its_mode(tmp_path, hover_data):
    """A 1-iteration ``--obs-mode hot_no_wrist_target`` run writes the mode to config.json (nothing else of it differs
    from a HOT run's but the env's obs_mode); its actor takes the mode's num_obs; --resume and eval build the env
    from that config; a resume given another mode is refused."""
    import os

    import torch

    from hot_warp.eval import main as eval_main
    from hot_warp.train import main

    run_dir, cfg = _train_once(hover_data, str(tmp_path / "runs"), "--obs-mode", "hot_no_wrist_target")
    hot_dir, plain = _train_once(hover_data, str(tmp_path / "hot"))
    assert cfg["env"]["obs_mode"] == "hot_no_wrist_target" and plain["env"]["obs_mode"] == "hot"
    assert {k for k in cfg if cfg[k] != plain[k]} == {"env"}
    assert {k for k in cfg["env"] if cfg["env"][k] != plain["env"][k]} == {"obs_mode"}
    actor, hot_actor = (torch.load(os.path.join(d, "model_0.pt"), weights_only=False)["actor_state_dict"] for d in (run_dir, hot_dir))
    assert actor["mlp.0.weight"].shape[1] == actor["obs_normalizer._mean"].shape[1] == hot_actor["mlp.0.weight"].shape[1] - 9
    assert main(["--resume", run_dir, "--max-iterations", "1", "--no-eval"]) == 0
    with pytest.raises(SystemExit, match="--obs-mode hot: .*has env.obs_mode hot_no_wrist_target"):
        main(["--resume", run_dir, "--max-iterations", "1", "--no-eval", "--obs-mode", "hot"])
    out = str(tmp_path / "eval.json")
    assert eval_main(["--checkpoint", os.path.join(run_dir, "model_1.pt"), "--data", hover_data, "--seeds", "1", "--device", "cpu",
                      "--json", out]) == 0
