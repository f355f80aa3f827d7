"""Several objects in one TrackingEnv: each world tracks its own object (geometry, keypoints, mass, clips), and a
one-object set is the one-object env."""

import dataclasses

import numpy as np
import pytest
import warp as wp

from hot_warp.assets.library import object_meta
from hot_warp.config import EnvConfig, from_dict, to_dict
from hot_warp.env import TrackingEnv
from hot_warp.rotations import quat_rotate

from .envutil import hover_clips

DEVICES = ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])
OBJECTS = ("bottle", "cube")


def object_clips(obj: str, num_clips: int, dx: float) -> dict:
    """Hover clips whose object rests at x = ``dx`` + 0.03 · clip (so a world's object pose names its clip)."""
    clips = hover_clips(obj=obj, num_clips=num_clips)
    frames = len(clips["obj_pos"]) // num_clips
    clips["obj_pos"][:, 0] = dx + 0.03 * np.repeat(np.arange(num_clips), frames)
    clips["object"] = obj
    return clips


@pytest.fixture(scope="module", params=DEVICES)
def env(request):
    cfg = EnvConfig(num_envs=4, device=request.param, perturb_scale=0.0, objects=OBJECTS)
    cube = object_clips("cube", 3, 0.12)
    cube["clips"] = [{"keyframe_frames": [10, 30]}, {}, {"grasps": [2]}]  # per-clip metadata (the bottle's: none)
    return TrackingEnv(cfg, [object_clips("bottle", 2, 0.0), cube])


def test_worlds_alternate_objects_and_resets_draw_only_their_objects_clips(env):
    assert env.multi_object and env.world_object.tolist() == [0, 1, 0, 1]
    assert env.clip_object.tolist() == [0, 0, 1, 1, 1]
    assert env.ref.clip_meta == [{}, {}, {"keyframe_frames": [10, 30]}, {}, {"grasps": [2]}]  # merged in the clips' order
    seen = set()
    for _ in range(40):
        env.reset()
        clip = env.torch["env_clip"].cpu().numpy()
        assert (env.clip_object[clip] == env.world_object).all()
        seen.update(clip.tolist())
    assert seen == set(range(5))  # every clip of each object is drawn
    # reweighting keeps each object's draws on its own clips
    env.set_clip_weights(np.array([0.0, 1.0, 0.0, 0.0, 5.0]))
    for _ in range(10):
        env.reset()
        assert env.torch["env_clip"].cpu().numpy().tolist() == [1, 4, 1, 4]
    env.set_clip_weights(np.ones(5))
    with pytest.raises(ValueError, match="sum to zero"):
        env.set_clip_weights(np.array([1.0, 1.0, 0.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="world 1 holds 'cube'"):
        env.reset(clips=[0, 1, 0, 1])


def test_each_world_tracks_its_own_object(env):
    env.reset(clips=[1, 4, 0, 2], frames=0)
    q = env.state_0.body_q.numpy().reshape(4, -1, 7)
    ref = env.ref.host
    for w, c in enumerate([1, 4, 0, 2]):
        meta = object_meta(OBJECTS[env.world_object[w]])
        # the object starts at its own clip's pose, resting at its own height
        np.testing.assert_allclose(q[w, env.obj_body, :3], ref["obj_pos"][ref["clip_start"][c]], atol=1e-6)
        assert abs(q[w, env.obj_body, 2] - meta["rest_height"]) < 1e-6
    for _ in range(20):
        obs, _, done, info = env.step(open_loop=True)
    assert not done.cpu().numpy().any()
    m = info["metrics"].cpu().numpy()
    assert m[:, 0].max() < 2e-3 and m[:, 2].max() < 3e-3  # each object stays on its clip's pose, the hand on the hand's
    q = env.state_0.body_q.numpy().reshape(4, -1, 7)
    np.testing.assert_allclose(q[[0, 2], env.obj_body, 2], object_meta("bottle")["rest_height"], atol=2e-3)
    np.testing.assert_allclose(q[[1, 3], env.obj_body, 2], object_meta("cube")["rest_height"], atol=2e-3)
    # the shape features: each world observes its own object's keypoints, in the wrist frame
    obs = obs.cpu().numpy()
    names = [n for n, _ in env.obs_layout]
    off = sum(s for n, s in env.obs_layout[: names.index("obj_keypoints")])
    for w in range(4):
        kp = np.asarray(object_meta(OBJECTS[env.world_object[w]])["keypoints"], dtype=np.float64)
        wrist, obj = q[w, 0], q[w, env.obj_body]
        world_kp = quat_rotate(np.broadcast_to(obj[3:], (len(kp), 4)), kp) + obj[:3]
        inv = np.array([-wrist[3], -wrist[4], -wrist[5], wrist[6]])  # xyzw conjugate
        local = quat_rotate(np.broadcast_to(inv, (len(kp), 4)), world_kp - wrist[:3])
        np.testing.assert_allclose(obs[w, off : off + 3 * len(kp)], local.ravel(), atol=2e-5)
    assert not np.allclose(obs[0, off : off + 3 * len(kp)], obs[1, off : off + 3 * len(kp)], atol=1e-2)
    # the critic's mass is each world's object's
    extra = env.critic_layout[len(env.obs_layout):]
    at = sum(size for _, size in extra[: [n for n, _ in extra].index("obj_mass")])
    mass = info["privileged"].cpu().numpy()[:, at]
    np.testing.assert_allclose(mass, [object_meta(OBJECTS[o])["mass"] for o in env.world_object], rtol=1e-5)


def test_worlds_step_as_the_one_object_envs_do():
    """The bottle worlds of a bottle + cube env step as a bottle env does, the cube worlds as a cube env (up to the
    cube's box collider, which the multi-object env makes a convex mesh of its corners)."""
    clips = {o: object_clips(o, 2, 0.0) for o in OBJECTS}
    multi = TrackingEnv(EnvConfig(num_envs=4, perturb_scale=0.0, objects=OBJECTS), [clips["bottle"], clips["cube"]])
    assert multi.converted_colliders and all(o == "cube" for o, _ in multi.converted_colliders)
    single = {o: TrackingEnv(EnvConfig(num_envs=2, perturb_scale=0.0, obj=o), clips[o]) for o in OBJECTS}
    multi.reset(clips=[1, 3, 0, 2], frames=0)
    single["bottle"].reset(clips=[1, 0], frames=0)
    single["cube"].reset(clips=[1, 0], frames=0)
    for _ in range(15):
        obs, rew, _, info = multi.step(open_loop=True)
        outs = {o: e.step(open_loop=True) for o, e in single.items()}
    for o, worlds in (("bottle", [0, 2]), ("cube", [1, 3])):
        s_obs, s_rew, _, s_info = outs[o]
        np.testing.assert_allclose(obs.cpu().numpy()[worlds], s_obs.cpu().numpy(), atol=1e-5)
        np.testing.assert_allclose(rew.cpu().numpy()[worlds], s_rew.cpu().numpy(), atol=1e-5)
        np.testing.assert_allclose(info["reward_terms"].cpu().numpy()[worlds], s_info["reward_terms"].cpu().numpy(), atol=1e-5)
        np.testing.assert_allclose(info["privileged"].cpu().numpy()[worlds], s_info["privileged"].cpu().numpy(), atol=1e-5)


def test_object_split_and_per_object_scaling():
    cfg = EnvConfig(num_envs=8, perturb_scale=0.0, objects=OBJECTS, object_split=(3, 1), scale_prob=1.0, scale_range=(1.2, 1.4))
    env = TrackingEnv(cfg, [object_clips("bottle", 2, 0.0), object_clips("cube", 2, 0.1)])
    assert env.world_object.tolist() == [0, 0, 0, 1, 0, 0, 0, 1]
    assert env.obj_kp.shape == (4, 32) and env.obj_support.shape[0] == 4
    env.reset(frames=0)
    s = env.obj_scale.numpy()
    z = env.state_0.body_q.numpy().reshape(8, -1, 7)[:, env.obj_body, 2]
    # each scaled object starts resting on the table by its own geometry (upright: its rest height x its scale)
    np.testing.assert_allclose(z, env.obj_rest_height * s, atol=3e-3)
    mass = env.obj_mass.numpy()
    np.testing.assert_allclose(mass, [object_meta(OBJECTS[o])["mass"] for o in env.world_object] * s**3, rtol=1e-4)
    for _ in range(5):
        env.step(open_loop=True)
    assert np.isfinite(env.state_0.body_q.numpy()).all()
    with pytest.raises(ValueError, match="object_split"):
        dataclasses.replace(cfg, object_split=(1,)).world_pattern()


def test_stage2_randomisation_keeps_each_worlds_object():
    env = TrackingEnv(EnvConfig(num_envs=4, perturb_scale=0.0, objects=OBJECTS), [object_clips("bottle", 1, 0.0), object_clips("cube", 1, 0.1)])
    base_mu = env.obj_friction.numpy().copy()
    env.randomize_object(np.random.default_rng(0), friction_range=(0.5, 0.5), mass_range=(2.0, 2.0))
    np.testing.assert_allclose(env.obj_friction.numpy(), 0.5 * base_mu, rtol=1e-5)
    np.testing.assert_allclose(env.obj_mass.numpy(), [2.0 * object_meta(OBJECTS[o])["mass"] for o in env.world_object], rtol=1e-4)


def test_datasets_name_their_objects_and_every_object_needs_clips():
    with pytest.raises(ValueError, match="not one of the env's objects"):
        TrackingEnv(EnvConfig(num_envs=2, objects=OBJECTS), [object_clips("bottle", 1, 0.0), object_clips("box", 1, 0.0)])
    with pytest.raises(ValueError, match=r"no clips for object\(s\) \['cube'\]"):
        TrackingEnv(EnvConfig(num_envs=2, objects=OBJECTS), [object_clips("bottle", 1, 0.0)])
    with pytest.raises(ValueError, match="must not repeat"):
        TrackingEnv(EnvConfig(num_envs=2, objects=("bottle", "bottle")), [object_clips("bottle", 1, 0.0)])
    # skills merge by name: the cube's "move" and the bottle's "freemove" keep their own ids
    bottle, cube = object_clips("bottle", 1, 0.0), object_clips("cube", 1, 0.1)
    cube["skills"] = ["move"]
    env = TrackingEnv(EnvConfig(num_envs=2, perturb_scale=0.0, objects=OBJECTS), [cube, bottle])
    assert env.ref.skills == ["move", "freemove"] and env.ref.skill_id.tolist() == [0, 1]
    assert env.clip_object.tolist() == [1, 0]


def test_the_one_object_env_is_unchanged():
    """``objects`` with one object, or a list of one dataset, build the one-object env: the same arrays, kernels and
    steps as ``obj`` with a dataset."""
    clips = hover_clips()
    a = TrackingEnv(EnvConfig(num_envs=2, perturb_scale=0.3), clips)
    b = TrackingEnv(EnvConfig(num_envs=2, perturb_scale=0.3, objects=("bottle",)), [clips])
    for e in (a, b):
        assert not e.multi_object and e.obj_kp.ndim == 1 and e.clip_cdf.ndim == 1 and e.obj_support.ndim == 1
        assert isinstance(e.obj_rest_height, float) and e.obj_meta is not None
        e.reset()
    for _ in range(10):
        oa, ra, _, _ = a.step(open_loop=True)
        ob, rb, _, _ = b.step(open_loop=True)
    np.testing.assert_array_equal(oa.cpu().numpy(), ob.cpu().numpy())
    np.testing.assert_array_equal(ra.cpu().numpy(), rb.cpu().numpy())


def test_saved_configs_without_objects_load_as_one_object_runs():
    old = to_dict(EnvConfig(obj="cube"))
    del old["objects"], old["object_split"]
    cfg = from_dict(EnvConfig, old)
    assert cfg.object_set() == ("cube",) and cfg.world_pattern() == (0,)
    cfg = from_dict(EnvConfig, {**to_dict(EnvConfig()), "objects": ["bottle", "cube"], "object_split": [2, 1]})  # JSON lists
    assert cfg.objects == ("bottle", "cube") and cfg.world_pattern() == (0, 0, 1)
