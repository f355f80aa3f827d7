"""The tracking env on the CPU device (and CUDA when present): zero-copy views, physics sanity, open-loop replay,
overflow and non-finite handling."""

import numpy as np
import pytest
import warp as wp

from hot_warp.assets.library import load_hand_spec
from hot_warp.config import EnvConfig, SolverConfig
from hot_warp.env import TrackingEnv

from .envutil import hover_clips

DEVICES = ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])


@pytest.fixture(scope="module", params=DEVICES)
def env(request):
    return TrackingEnv(EnvConfig(num_envs=4, device=request.param, perturb_scale=0.0), hover_clips())


def test_zero_copy_views(env):
    t = env.torch
    assert t["obs"].data_ptr() == env.obs.ptr
    assert t["reward"].data_ptr() == env.reward.ptr
    assert t["actions"].data_ptr() == env.actions.ptr
    obs_before = t["obs"]
    env.reset(frames=0)
    obs, rew, done, info = env.step(open_loop=True)
    assert obs is obs_before and obs.data_ptr() == env.obs.ptr  # the env writes in place, no copies
    assert rew.data_ptr() == env.reward.ptr and info["privileged"].data_ptr() == env.privileged.ptr
    assert obs.shape == (4, env.num_obs) and info["privileged"].shape == (4, env.num_privileged)
    assert env.num_obs == sum(s for _, s in env.obs_layout)


def test_zero_action_object_rests(env):
    import torch

    env.reset(clips=0, frames=0)
    obj0 = env.state_0.body_q.numpy().reshape(4, -1, 7)[:, env.obj_body, :3].copy()
    q0 = env.state_0.joint_q.numpy().reshape(4, -1)[:, 6 : 6 + env.num_fingers].copy()
    zeros = torch.zeros((4, env.num_actions), device=env.torch["actions"].device)
    for _ in range(30):
        env.step(zeros)
    bq = env.state_0.body_q.numpy().reshape(4, -1, 7)
    qd = env.state_0.body_qd.numpy().reshape(4, -1, 6)
    q1 = env.state_0.joint_q.numpy().reshape(4, -1)[:, 6 : 6 + env.num_fingers]
    assert np.abs(bq[:, env.obj_body, :3] - obj0).max() < 2e-3  # the object stays where it rests
    assert np.linalg.norm(qd[:, env.obj_body, :3], axis=-1).max() < 0.02
    # zero finger action = mid-range targets: the fingers did move there (the system is alive)
    assert np.abs(q1 - q0).max() > 0.1


def test_open_loop_hover_tracks_reference(env):
    env.reset(clips=1, frames=0)
    rewards = []
    for _ in range(20):
        _, rew, done, info = env.step(open_loop=True)
        rewards.append(rew.cpu().numpy().copy())
        m = info["metrics"].cpu().numpy()
        # hand MPJPE and wrist error below 3 mm when PD follows the reference (the PD lag of a hover: ~2 mm)
        assert m[:, 2].max() < 0.003 and m[:, 3].max() < 0.003
    # the hand-scale reward (RMS metres × λ) of errors under 3 mm: the three position terms (p, wp, interact, λ 20
    # each) stay above exp(-20 · 0.003); rotations and contacts are exact on a hover
    assert env.cfg.reward.error_form == "hand"
    assert np.mean(rewards) > np.exp(-3 * 20.0 * 0.003)
    assert not done.cpu().numpy().any()


def test_nonfinite_world_is_reset_and_counted():
    env = TrackingEnv(EnvConfig(num_envs=3, perturb_scale=0.0), hover_clips())
    env.reset(frames=0)
    before = env.counters()["nonfinite_resets"]
    q = env.state_0.joint_q.numpy()
    q[env.coords_per_world + 1] = np.nan  # world 1's wrist y
    env.state_0.joint_q.assign(q)
    _, _, done, info = env.step(open_loop=True)
    assert env.counters()["nonfinite_resets"] == before + 1
    assert done.cpu().numpy()[1] == 1 and info["nonfinite"].cpu().numpy()[1] == 1
    assert np.isfinite(env.state_0.joint_q.numpy()).all()
    env.step(open_loop=True)
    assert np.isfinite(env.state_0.body_q.numpy()).all()


def test_capacity_overflow_is_reported(tmp_path):
    import trimesh

    from hot_warp.assets.import_object import import_object

    # a many-sided convex cylinder makes many MuJoCo contacts; the hand driven into it overflows the minimum nconmax
    mesh_path = str(tmp_path / "cyl.obj")
    trimesh.creation.cylinder(radius=0.035, height=0.2, sections=48).export(mesh_path)
    obj = import_object(mesh_path, "cyl48", out_dir=str(tmp_path), use_coacd=False)
    cfg = EnvConfig(num_envs=2, perturb_scale=0.0, obj=obj)
    cfg.solver.nconmax = 1  # MuJoCo-Warp raises this to its minimum for the model
    cfg.solver.contact_gap = 0.1  # Newton's default band: its inactive contacts fill the buffer too
    clips = hover_clips(obj=obj)
    clips["wrist_pos"][:, 0] += 0.30
    clips["wrist_pos"][:, 2] = 0.09
    env = TrackingEnv(cfg, clips)
    env.reset(frames=0)
    for _ in range(3):
        env.step(open_loop=True)
    c = env.counters()
    assert c["overflow_worlds"] > 0
    assert c["overflow_by_kind"] and max(c["overflow_by_kind"].values()) <= c["overflow_worlds"]
    assert sum(c["overflow_by_kind"].values()) >= c["overflow_worlds"]  # every overflowing world-step sets a bit


def test_reference_state_initialisation_picks_frames_inside_clips(env):
    env.reset()
    frame = env.torch["env_frame"].cpu().numpy()
    clip = env.torch["env_clip"].cpu().numpy()
    start = env.ref.host["clip_start"][clip]
    length = env.ref.host["clip_len"][clip]
    assert ((frame >= start) & (frame <= start + length - 2)).all()


def test_first_frame_prob_starts_that_share_of_drawn_resets_at_the_clip_start():
    """``first_frame_prob`` 1 starts every drawn reset at its clip's first frame, 0 spreads them over the clip, 0.5 does
    both; a forced frame is kept whatever the share. The unperturbed fingers are the start frame's (their kernel replays
    the world's draws: one frame draw either way)."""
    n = 64
    starts = {}
    for p in (0.0, 0.5, 1.0):
        env = TrackingEnv(EnvConfig(num_envs=n, perturb_scale=0.0, first_frame_prob=p), hover_clips())
        env.reset()
        frame, clip = env.torch["env_frame"].cpu().numpy(), env.torch["env_clip"].cpu().numpy()
        starts[p] = frame - env.ref.host["clip_start"][clip]
        q = env.state_0.joint_q.numpy().reshape(n, -1)[:, 6:6 + env.num_fingers]
        np.testing.assert_allclose(q, env.ref.host["finger_q"][frame], atol=1e-6)
        env.reset(frames=3)
        assert (env.torch["env_frame"].cpu().numpy() - env.ref.host["clip_start"][env.torch["env_clip"].cpu().numpy()] == 3).all()
    assert (starts[1.0] == 0).all()
    assert (starts[0.0] == 0).mean() < 0.1 and len(np.unique(starts[0.0])) > 10
    assert 0.3 < (starts[0.5] == 0).mean() < 0.7 and (starts[0.5] > 0).any()


def held_move_clips(frames: int = 90, max_grasps: int = 8):
    """(clip arrays, number of clips): a 12 cm Move of the bottle per held grasp of the embedded MANO set (the first
    ``max_grasps``), every fingertip labelled in contact; the fingers start where the grasp settled and are driven to
    its squeezed targets (``finger_target``)."""
    import os

    import hot_warp
    from hot_warp.assets.hand_spec import keypoint_positions
    from hot_warp.assets.library import load_hand_spec
    from hot_warp.hop.grasp_set import GraspSet
    from hot_warp.rotations import quat_mul, quat_to_matrix

    root = os.path.dirname(os.path.dirname(os.path.abspath(hot_warp.__file__)))
    grasps = GraspSet.load(os.path.join(root, "hop", "data", "grasps_mano_bottle"))
    assert grasps.held.any()
    spec = load_hand_spec("mano")
    s = 0.5 - 0.5 * np.cos(np.linspace(0.0, np.pi, frames))  # smooth start and stop
    obj_pos = np.stack([0.12 * s, np.zeros(frames), 0.30 + 0.0 * s], axis=1)
    obj_quat = np.tile([0.0, 0.0, 0.0, 1.0], (frames, 1))
    clips = []
    for g in np.nonzero(grasps.held)[0][:max_grasps]:
        r = quat_to_matrix(obj_quat)
        wrist_pos = obj_pos + np.einsum("tij,j->ti", r, grasps.wrist_pos[g])
        wrist_quat = quat_mul(obj_quat, np.broadcast_to(grasps.wrist_quat[g], (frames, 4)))
        fq = np.broadcast_to(grasps.finger_q[g], (frames, spec.num_finger_dofs))
        ft = np.broadcast_to(grasps.finger_target[g], (frames, spec.num_finger_dofs))
        clips.append(dict(wrist_pos=wrist_pos, wrist_quat=wrist_quat, finger_q=fq, finger_target=ft, obj_pos=obj_pos, obj_quat=obj_quat,
                          hand_keypoints=keypoint_positions(spec, wrist_pos, wrist_quat, fq),
                          contact=np.ones((frames, len(spec.fingertips)), dtype=bool)))
    ds = {k: np.concatenate([c[k] for c in clips]).astype(np.float32 if k != "contact" else bool) for k in clips[0]}
    ds.update(clip_start=np.arange(len(clips)) * frames, clip_len=np.full(len(clips), frames), skill_id=np.zeros(len(clips), dtype=np.int32),
              skills=["move"])
    return ds, len(clips)


def test_open_loop_replay_of_a_move_keeps_the_object_in_hand():
    """Drive the PD with the reference's own targets (open loop) on a Move clip built from a held grasp: the bottle
    travels 12 cm with the hand and stays in it."""
    from hot_warp.rotations import quat_to_matrix

    frames = 90
    ds, num = held_move_clips(frames)
    clips = range(num)
    cfg = EnvConfig(num_envs=len(clips), perturb_scale=0.0, episode_length=frames)
    env = TrackingEnv(cfg, ds)
    env.reset(clips=np.arange(len(clips)), frames=0)
    def object_in_wrist(bq):
        w, o = bq[:, 0], bq[:, env.obj_body]
        return np.einsum("nji,nj->ni", quat_to_matrix(w[:, 3:]), o[:, :3] - w[:, :3])

    bq = env.state_0.body_q.numpy().reshape(len(clips), -1, 7)
    start, rel0 = bq[:, env.obj_body, :3].copy(), object_in_wrist(bq)
    slip = np.zeros(len(clips))
    alive = np.ones(len(clips), dtype=bool)
    for t in range(frames - 1):
        bq = env.state_0.body_q.numpy().reshape(len(clips), -1, 7)
        slip = np.where(alive, np.maximum(slip, np.linalg.norm(object_in_wrist(bq) - rel0, axis=1)), slip)
        end = bq[:, env.obj_body, :3].copy()  # the window's last step resets the world: keep the pose before it
        _, _, done, _ = env.step(open_loop=True)
        if t < frames - 2:
            alive &= done.cpu().numpy() == 0  # a world that terminated early lost the object
    # in the hand = the object moved less than 2 cm relative to the simulated wrist (the hold test's criterion)
    kept = alive & (slip < 0.02)
    print(f"replay: {kept.sum()}/{len(kept)} held grasps kept the bottle; max slip in the hand {slip} m")
    # measured 2026-12-14 on the first 8 of the 66 verified grasps (fingers starting where they settled, driven to
    # the squeezed targets): 8 of 8 keep the bottle, max slip 2.1-4.5 mm. Before finger_target, on the 6 held
    # grasps of the older set, 4 of 6 did (slips up to 3.2 cm)
    assert kept.sum() >= len(kept) - 1, f"object slipped in the hand by {slip} m"
    assert (end[kept, 0] - start[kept, 0] > 0.09).all()  # and it really travelled with the hand


def test_blown_up_worlds_recover_after_their_reset():
    """A reset must clear the solver's step-to-step state too: MuJoCo-Warp starts each constraint solve from the
    previous step's accelerations (``qacc_warmstart``), and a world whose warm start went NaN stayed NaN on every
    step after its reset (session 6: one world reset 15 times in a row, each first step non-finite). The worlds hold
    the bottle: without contacts the warm start is not used."""
    ds, n = held_move_clips(30)
    env = TrackingEnv(EnvConfig(num_envs=n, perturb_scale=0.0, episode_length=30), ds)
    env.reset(clips=np.arange(n), frames=0)
    for _ in range(2):
        env.step(open_loop=True)
    q = env.state_0.joint_q.numpy()
    q[np.arange(n) * env.coords_per_world + 1] = np.nan  # every world's wrist y
    env.state_0.joint_q.assign(q)
    ws = env.solver.mjw_data.qacc_warmstart
    ws.assign(np.full(ws.shape, np.nan, dtype=np.float32))  # what a blow-up leaves behind
    _, _, done, info = env.step(open_loop=True)
    assert info["nonfinite"].cpu().numpy().tolist() == [1] * n and done.cpu().numpy().all()
    for _ in range(3):
        _, _, _, info = env.step(open_loop=True)
        assert info["nonfinite"].cpu().numpy().tolist() == [0] * n
    assert np.isfinite(env.solver.mjw_data.qacc_warmstart.numpy()).all()


@pytest.mark.parametrize("hand", ["mano", "allegro", "shadow"])
def test_every_hand_simulates_on_the_sparse_jacobian_path(hand):
    """MuJoCo-Warp's ``auto`` layout is dense at <= 32 DoF: Allegro (28 with the object) alone took the dense path,
    whose elliptic-cone Hessian kernel visits every detected contact of every world per DoF pair and Newton iteration
    (docs/experiments/allegro-physics.md). The env and the hold test now ask for sparse for every hand, and the line
    search gets MuJoCo's 50 iterations (at 20 it was the env's only overflow kind)."""
    from hot_warp.hop.grasp_filter import build_hold_scene

    env = TrackingEnv(EnvConfig(hand=hand, obj="bottle", num_envs=1, perturb_scale=0.0), hover_clips(hand=hand))
    if hand == "allegro":
        assert env.solver.mj_model.nv <= 32  # where auto would be dense
    assert env.solver.mjw_model.is_sparse and env.solver.mjw_model.opt.ls_iterations == 50
    _, solver, _ = build_hold_scene(hand, "bottle", 1)
    assert solver.mjw_model.is_sparse


def test_sparse_and_dense_jacobians_step_allegro_alike():
    """The layout changes how the constraint Jacobian is stored, not the physics: the Allegro env on the sparse path
    steps as on the former dense one (hand moving 5 cm, cube resting on the ground: elliptic contact rows)."""
    q = {}
    for jac in ("dense", "sparse"):
        cfg = EnvConfig(hand="allegro", obj="cube", num_envs=2, perturb_scale=0.0)
        cfg.solver.jacobian = jac
        env = TrackingEnv(cfg, hover_clips(hand="allegro", obj="cube"))
        assert env.solver.mjw_model.is_sparse == (jac == "sparse")
        env.reset(frames=0)
        q0 = env.state_0.joint_q.numpy().copy()
        for _ in range(15):
            env.step(open_loop=True)
        assert env.solver.mjw_data.nefc.numpy().min() > 0  # the cube's ground contacts are constraint rows
        q[jac] = env.state_0.joint_q.numpy().copy()
    assert np.abs(q["sparse"] - q0).max() > 0.01  # the hand moved
    np.testing.assert_allclose(q["sparse"], q["dense"], atol=1e-5)


@pytest.mark.parametrize("hand,obj", [("allegro", "cube"), ("shadow", "mug")])
def test_env_works_for_every_hand(hand, obj):
    """The env is generic over hand assets: robot hands (other DoF, fingertip and keypoint counts) and other objects."""
    env = TrackingEnv(EnvConfig(hand=hand, obj=obj, num_envs=2, perturb_scale=0.0), hover_clips(hand=hand, obj=obj))
    spec = env.spec
    assert env.num_actions == 6 + spec.num_finger_dofs and env.num_tips == len(spec.fingertips)
    env.reset(frames=0)
    for _ in range(10):
        obs, rew, done, info = env.step(open_loop=True)
    assert np.isfinite(obs.cpu().numpy()).all()
    assert info["metrics"].cpu().numpy()[:, 2].max() < 0.01 and rew.cpu().numpy().min() > 0.8


def test_object_scale_randomisation_scales_geometry_and_mass():
    """With scale_prob 1 every world's object is scaled by U(0.75, 1.5): it rests at the scaled height, its mass
    scales with s³, and the observation's object keypoints use the scale."""
    env = TrackingEnv(EnvConfig(num_envs=4, perturb_scale=0.0, scale_prob=1.0), hover_clips())
    s = env.obj_scale.numpy()
    assert ((s >= 0.75) & (s <= 1.5)).all() and np.ptp(s) > 0.05
    mass = env.model.body_mass.numpy().reshape(4, -1)[:, env.obj_body]
    np.testing.assert_allclose(mass / mass.max(), (s / s[np.argmax(mass)]) ** 3, rtol=1e-4)
    env.reset(frames=0)
    for _ in range(30):
        env.step(open_loop=True)
    z = env.state_0.body_q.numpy().reshape(4, -1, 7)[:, env.obj_body, 2]
    np.testing.assert_allclose(z, env.obj_rest_height * s, atol=3e-3)  # resting on the ground, not in it


def test_pushes_move_a_pushed_object_and_not_a_grasped_one():
    """A resting object in a Move clip is displaced by pushes; pushes are off for other skills."""
    import torch

    from .envutil import hover_clips

    res = {}
    for skill in ("move", "freemove"):
        cfg = EnvConfig(num_envs=4, device="cpu", perturb_scale=1.0)
        cfg.perturb.prob = 0.0  # no initial-state noise: only the pushes differ
        cfg.perturb.push_prob = 1.0
        cfg.perturb.push_force = 6.0
        env = TrackingEnv(cfg, hover_clips(skill=skill))
        env.reset(clips=0, frames=0)
        p0 = env.state_0.body_q.numpy().reshape(4, -1, 7)[:, env.obj_body, :3].copy()
        for _ in range(20):
            env.step(torch.zeros(4, env.num_actions))
        p1 = env.state_0.body_q.numpy().reshape(4, -1, 7)[:, env.obj_body, :3]
        res[skill] = np.linalg.norm(p1 - p0, axis=1).max()
    assert res["move"] > 0.005, res
    assert res["freemove"] < 1e-3, res


@pytest.mark.parametrize("hand", ["allegro"])
def test_robot_hand_grasp_does_not_overflow_the_default_contact_capacity(hand):
    """Robot hands with mesh links make more narrowphase contacts than MANO's capsules: an Allegro hand closing on the
    bottle (Grasp clips from its embedded held grasps, tracked open-loop) made ~231 contacts per world and
    overflowed the former fixed nconmax of 200 in every world-step (the env throughput run of session 7). The default
    capacity (3 × the collision shape pairs) holds them. Most of those were inactive contacts in Newton's 0.1 m gap
    band; with the env's 0.01 m band (SolverConfig.contact_gap) there are far fewer, and the 0.1 m band with the
    former 200 still overflows (the session-7 case), so the clips do touch."""
    import math
    import os

    from hot_warp.assets.library import load_hand_spec
    from hot_warp.hop.synth import select_grasps
    from hot_warp.hop.clips import ClipDataset
    from hot_warp.hop.compose import generate_clips
    from hot_warp.hop.grasp_set import GraspSet
    from hot_warp.hop.rest_poses import RestPoses
    from hot_warp.hop.skills import ObjectModel

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    spec, obj = load_hand_spec(hand), ObjectModel.load("bottle")
    grasps, _ = select_grasps(GraspSet.load(os.path.join(root, "hop", "data", f"grasps_{hand}_bottle")))
    lying = [math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4)]  # on its side, radius 3.5 cm
    rest = RestPoses(pos=[[0.0, 0.0, 0.09006474], [0.0, 0.0, 0.035]], quat=[[0.0, 0.0, 0.0, 1.0], lying], frequency=[0.5, 0.5], object="bottle")
    clips = generate_clips(spec, grasps, rest, obj, 4, seed=0, skills=["grasp"], workers=1)
    ds = ClipDataset.from_clips(clips, hand=hand, dof_names=[d.name for d in spec.finger_dofs], object_name="bottle",
                                fingertips=list(spec.fingertips))
    overflow, touched = {}, {}
    for gap, nconmax in ((None, None), (0.1, 200)):
        cfg = EnvConfig(hand=hand, num_envs=4, perturb_scale=0.0, episode_length=200)
        cfg.solver.nconmax = nconmax
        if gap is not None:
            cfg.solver.contact_gap = gap
        env = TrackingEnv(cfg, ds)
        env.reset(clips=np.arange(4), frames=0)
        touched[gap] = 0
        for _ in range(int(ds.clip_len.min()) - 2):
            env.step(open_loop=True)
            touched[gap] = max(touched[gap], int(env.tip_contact.numpy().sum()))
        overflow[gap, nconmax] = env.counters()["overflow_worlds"]
    assert overflow[None, None] == 0 and overflow[0.1, 200] > 0, overflow
    assert touched[None] > 0, touched  # fingertips carry force on the object with the default band


def test_solver_contact_options_reach_mujoco_warp():
    cfg = EnvConfig(num_envs=2, perturb_scale=0.0)
    cfg.solver.condim = 4
    cfg.solver.noslip_iterations = 5
    env = TrackingEnv(cfg, hover_clips())
    assert set(np.unique(env.solver.mjw_model.geom_condim.numpy())) == {4}
    assert env.solver.mjw_model.opt.noslip_iterations == 5
    env.reset(frames=0)
    q0 = env.state_0.joint_q.numpy().copy()
    for _ in range(2):
        env.step(open_loop=True)
    q1 = env.state_0.joint_q.numpy()
    assert np.isfinite(q1).all() and np.abs(q1 - q0).max() > 1e-4  # the hover moved with both options on
    bad = EnvConfig(num_envs=1)
    bad.solver.condim = 5
    with pytest.raises(ValueError, match="condim"):
        TrackingEnv(bad, hover_clips())


def test_wrist_armature_reaches_the_wrist_rotation_dofs_only():
    """SolverConfig.wrist_armature (default hot_warp.constants.WRIST_ARMATURE) is the armature MuJoCo-Warp uses on
    the three rotational wrist DoFs of every world; the linear wrist DoFs and the fingers keep the asset's values
    (fingers 0.01, wrist 0), ``None`` keeps the asset's everywhere, and a negative value is refused by name."""
    from hot_warp.constants import WRIST_ARMATURE

    spec = load_hand_spec("mano")
    dofs = {}
    for value in (WRIST_ARMATURE, None, 0.05):
        cfg = EnvConfig(num_envs=2, perturb_scale=0.0)
        cfg.solver.wrist_armature = value
        env = TrackingEnv(cfg, hover_clips())
        dofs[value] = env.solver.mjw_model.dof_armature.numpy().reshape(-1, env.dofs_per_world)[:, :6 + spec.num_finger_dofs]
    assert SolverConfig().wrist_armature == WRIST_ARMATURE > 0
    for value, arm in dofs.items():
        assert arm.shape[0] in (1, 2)
        np.testing.assert_allclose(arm[:, 3:6], 0.0 if value is None else value, atol=1e-7)
        np.testing.assert_allclose(arm[:, :3], 0.0, atol=1e-7)
        np.testing.assert_allclose(arm[:, 6:], dofs[None][:, 6:], atol=1e-7)
    assert dofs[None][:, 6:].min() > 0
    bad = EnvConfig(num_envs=1)
    bad.solver.wrist_armature = -1.0
    with pytest.raises(ValueError, match="wrist_armature"):
        TrackingEnv(bad, hover_clips())


def test_wrist_velocity_target_removes_the_wrist_pd_lag():
    """ActionConfig.wrist_velocity_target: the six wrist DoFs get velocity actuators fed with the reference's
    velocity, so a wrist moving at 1.5 m/s is tracked open-loop without the position-only PD's steady lag (kd/ke · v)."""
    from hot_warp.assets.hand_spec import keypoint_positions

    spec = load_hand_spec("mano")
    clips = hover_clips(frames=40, num_clips=1)
    wp_ = clips["wrist_pos"].astype(np.float64)
    wp_[:, 0] = -0.35 + 0.025 * np.arange(40)  # 1.5 m/s along x, beside the object
    wp_[:, 1] = 0.3
    clips["wrist_pos"] = wp_.astype(np.float32)
    clips["hand_keypoints"] = keypoint_positions(spec, wp_, clips["wrist_quat"].astype(np.float64), clips["finger_q"].astype(np.float64)).astype(np.float32)
    err = {}
    for on in (False, True):
        cfg = EnvConfig(num_envs=1, perturb_scale=0.0)
        cfg.action.wrist_velocity_target = on
        env = TrackingEnv(cfg, clips)
        mode = env.model.joint_target_mode.numpy().reshape(1, -1)
        assert (mode[0, :6] == (3 if on else 1)).all() and (mode[0, 6:6 + spec.num_finger_dofs] == 1).all()
        env.reset(clips=0, frames=0)
        x0 = env.state_0.joint_q.numpy()[0]
        for _ in range(20):
            _, _, _, info = env.step(open_loop=True)
        err[on] = float(info["metrics"].cpu().numpy()[0, 3])  # wrist position error [m]
        assert env.state_0.joint_q.numpy()[0] - x0 > 0.3  # the wrist really moved (0.5 m in the reference)
    # without: lags by about kd/ke · v less the half frame the step's target leads by (6 - 1.25 cm); with: leads by
    # about that half frame (the target is the next frame's pose, held over the step)
    lag = 1.5 * spec.wrist_kd[0] / spec.wrist_ke[0] - 1.5 / 60.0 / 2.0
    assert err[False] > 0.7 * lag, err
    assert err[True] < 0.5 * err[False] and err[True] < 1.5 / 60.0, err


def test_the_two_open_loops_differ_exactly_in_the_finger_targets():
    """ActionConfig.open_loop_fingers: Open-Loop's PD targets follow the clip's squeezed ``finger_target`` ("target")
    or its kinematic ``finger_q`` ("kinematic", the paper's Open-Loop); the wrist targets are the same."""
    clips = hover_clips(frames=12)
    spec = load_hand_spec("mano")
    lo = np.array([d.lower for d in spec.finger_dofs])
    hi = np.array([d.upper for d in spec.finger_dofs])
    q = clips["finger_q"][0]
    clips["finger_target"] = (clips["finger_q"] + np.where(hi - q >= q - lo, 0.05, -0.05)).astype(np.float32)  # towards the roomier side
    squeeze = np.clip(clips["finger_target"][4], lo, hi) - np.clip(clips["finger_q"][4], lo, hi)
    env = TrackingEnv(EnvConfig(num_envs=2, perturb_scale=0.0), clips)
    targets = {}
    for source in ("target", "kinematic"):
        env.set_open_loop_fingers(source)
        env.reset(clips=0, frames=3)
        env.step(open_loop=True)
        targets[source] = env.control.joint_target_q.numpy().reshape(2, -1)[:, : 6 + env.num_fingers].copy()
    d = env.num_fingers
    np.testing.assert_array_equal(targets["target"][:, :6], targets["kinematic"][:, :6])
    np.testing.assert_allclose(targets["kinematic"][:, 6:], np.clip(clips["finger_q"][4], lo, hi)[None].repeat(2, 0), atol=1e-6)
    np.testing.assert_allclose(targets["target"][:, 6:] - targets["kinematic"][:, 6:], squeeze[None].repeat(2, 0), atol=1e-6)
    assert d == len(squeeze) and np.abs(squeeze).min() > 0.01  # every finger target differs
    with pytest.raises(ValueError, match="open_loop_fingers"):
        env.set_open_loop_fingers("squeezed")
        env.step(open_loop=True)
    env.set_open_loop_fingers("target")


class _FakeCapture:
    """``wp.ScopedCapture`` stand-in on the CPU: records the launches made inside it instead of running them."""

    recording = False

    def __init__(self, device=None):
        self.graph = "graph"

    def __enter__(self):
        _FakeCapture.recording = True
        return self

    def __exit__(self, *exc):
        _FakeCapture.recording = False


def test_every_graphed_step_advances_one_step(monkeypatch):
    """The graphed step (CUDA) advances the worlds by exactly one step per call, on the call that captures its graph
    too (plain run, then a capture that records without running) and after a recapture (``reserve_frames``)."""
    env = TrackingEnv(EnvConfig(num_envs=2, device="cpu", perturb_scale=0.0), hover_clips())
    runs = {"run": 0, "recorded": 0}
    monkeypatch.setattr(env, "_uses_graph", lambda: True)

    def simulate(open_loop):
        runs["recorded" if _FakeCapture.recording else "run"] += 1

    def replay(graph):
        runs["run"] += 1

    monkeypatch.setattr(env, "_simulate", simulate)
    monkeypatch.setattr(wp, "ScopedCapture", _FakeCapture)
    monkeypatch.setattr(wp, "capture_launch", replay)
    for k in range(1, 4):
        env.step(open_loop=True)
        assert runs == {"run": k, "recorded": 1}
    env.reserve_frames(4)  # new reference arrays: the next step captures again
    env.step(open_loop=True)
    env.step(open_loop=True)
    assert runs == {"run": 5, "recorded": 2}


@pytest.mark.skipif(not wp.is_cuda_available(), reason="needs CUDA")
def test_graphed_and_plain_steps_agree_on_cuda():
    """A CUDA-graphed env and a plain one step alike, also after a world is switched onto frames made at run time."""
    envs = [TrackingEnv(EnvConfig(num_envs=8, device="cuda:0", use_cuda_graph=g, perturb_scale=0.0), hover_clips())
            for g in (True, False)]
    keys = ("wrist_pos", "wrist_quat", "finger_q", "finger_target", "hand_keypoints", "obj_pos", "obj_quat", "contact")
    for e in envs:
        e.reset(clips=0, frames=0)

    def steps(k):
        for _ in range(k):
            for e in envs:
                e.torch["actions"].fill_(0.05)
                e.step()
        np.testing.assert_array_equal(envs[0].env_frame.numpy(), envs[1].env_frame.numpy())
        np.testing.assert_allclose(envs[0].obs.numpy(), envs[1].obs.numpy(), atol=1e-4)

    steps(4)
    for e in envs:
        first = e.reserve_frames(20)
        clip = {k: np.asarray(e.ref.host[k][:20]) for k in keys}
        clip["wrist_pos"] = clip["wrist_pos"] + 0.01
        e.switch_reference([0, 1], first, e.write_frames(first, clip))
    steps(4)
    assert envs[0]._graph is not None


@pytest.mark.parametrize("device", DEVICES)
def test_clip_weights_steer_the_resets(device):
    """set_clip_weights (adaptive sampling) takes effect at the next resets: a clip of weight 0 is never drawn."""
    env = TrackingEnv(EnvConfig(num_envs=8, device=device, perturb_scale=0.0), hover_clips(num_clips=3))
    for weights, only in (([0.0, 0.0, 1.0], 2), ([1.0, 0.0, 0.0], 0), ([0.0, 3.0, 0.0], 1)):
        env.set_clip_weights(np.array(weights))
        for _ in range(5):
            env.reset()
            assert env.torch["env_clip"].cpu().numpy().tolist() == [only] * 8
    env.set_clip_weights(np.ones(3))
    seen = set()
    for _ in range(10):
        env.reset()
        seen.update(env.torch["env_clip"].cpu().numpy().tolist())
    assert seen == {0, 1, 2}


def test_object_rotation_failure_threshold_ends_the_episode():
    """``TerminationConfig.fail_obj_rot`` ends an episode at the first step whose object rotation error exceeds it
    (a failure, not a time-out); the default (π) never does. The reference turns the resting bottle 90° about z."""
    import math

    from hot_warp.config import TerminationConfig

    clips = hover_clips(frames=40, num_clips=1)
    yaw = np.linspace(0.0, math.pi / 2, 40)
    clips["obj_quat"] = np.stack([np.zeros(40), np.zeros(40), np.sin(yaw / 2), np.cos(yaw / 2)], 1).astype(np.float32)
    ended = {}
    for fail in (TerminationConfig.fail_obj_rot, math.radians(30.0)):
        env = TrackingEnv(EnvConfig(num_envs=2, perturb_scale=0.0, termination=TerminationConfig(fail_obj_rot=fail)), clips)
        env.reset(clips=0, frames=0)
        for t in range(30):
            _, _, done, info = env.step(open_loop=True)
            a_o = info["metrics"].cpu().numpy()[:, 1]
            if done.cpu().numpy().any():
                assert done.cpu().numpy().all() and not info["time_outs"].cpu().numpy().any()
                assert (a_o > fail).all()
                ended[fail] = t
                break
            assert (a_o <= fail).all()
    assert TerminationConfig.fail_obj_rot not in ended  # 90° of error at most: π is never exceeded
    assert 10 <= ended[math.radians(30.0)] <= 16  # the reference passes 30° at frame 13.3
