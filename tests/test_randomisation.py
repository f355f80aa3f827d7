"""Domain randomisation: per-world object scale (stage-2 mass multipliers keep s³ / s⁵, a scaled object resting on
the table starts on it) and the wrist's reset noise on the skills that have it (``PerturbConfig.wrist_skills``).

Kernel tests run on every device present; env tests build a few CPU worlds each.
"""

import json
import math

import numpy as np
import pytest
import warp as wp
from scipy.spatial.transform import Rotation as Rot

from hot_warp.assets.library import object_meta
from hot_warp.config import EnvConfig, SkillOverride, from_dict, to_dict
from hot_warp.env import TrackingEnv

from .envutil import hover_clips
from .test_kernels import DEVICES, _fd_euler_rate, _reset_setup, _reset_views, _run_reset, f32, i32

AMP_POS, AMP_ROT = 0.02, math.pi / 12
WRIST_CLIPS = np.array([False, True, False, True])  # of _reset_setup's four clips


@pytest.fixture(params=DEVICES)
def device(request):
    return request.param


def _wrist_run(device, n, scale, prob=1.0, wrist=True, seed=61):
    rng = np.random.default_rng(seed)
    P = _reset_setup(rng, n, wide_limits=True)
    P["perturb_scale"] = f32([scale])
    P["clip_perturb_prob"] = f32([prob] * 4)
    P["clip_wrist_amp_pos"] = f32(np.where(WRIST_CLIPS & wrist, AMP_POS, 0.0))
    P["clip_wrist_amp_rot"] = f32(np.where(WRIST_CLIPS & wrist, AMP_ROT, 0.0))
    P["force_clip"] = i32(rng.integers(0, 4, n))
    P["force_frame"] = i32(rng.integers(0, 30, n))
    out, _ = _run_reset(device, P)
    return P, out, out["env_frame"].astype(int)


def _wrist_offsets(P, out, frames):
    """Start wrist minus reference: position [m], and the rotation R_ref⁻¹ R_start (wrist frame)."""
    wq = _reset_views(P, out)[0]
    dp = wq[:, :3] - P["ref_wrist_pos"][frames]
    dr = Rot.from_quat(P["ref_wrist_quat"][frames].astype(np.float64)).inv() * Rot.from_euler("XYZ", wq[:, 3:6])
    return dp, dr


def test_reset_wrist_noise_only_on_wrist_clips(device):
    """Perturbed resets on clips with wrist amplitudes move the wrist by U(±amp_pos) per axis and rotate it by at most
    amp_rot about a wrist-frame axis, with the PD target on the start pose and the reference's velocities; the other
    clips start on the reference wrist, and every other draw is the same as without wrist noise."""
    n = 4000
    P, out, frames = _wrist_run(device, n, scale=1.0)
    on = WRIST_CLIPS[out["env_clip"]]
    assert on.sum() > 0.3 * n and (~on).sum() > 0.3 * n
    wq, fq, oq, wqd, fqd, oqd = _reset_views(P, out)
    dp, dr = _wrist_offsets(P, out, frames)
    ang = dr.magnitude()
    # off: the reference exactly
    np.testing.assert_array_equal(dp[~on], 0.0)
    assert ang[~on].max() < 1e-3
    # on: bounded, filling the range, independent per axis
    assert np.abs(dp[on]).max() <= AMP_POS + 1e-6
    assert np.all(np.abs(dp[on]).max(axis=0) > 0.95 * AMP_POS)
    assert abs(np.std(dp[on]) - AMP_POS / math.sqrt(3)) < 0.05 * AMP_POS
    assert np.mean(np.abs(dp[on, 0] - dp[on, 1]) > 1e-6) > 0.99
    assert ang[on].max() <= AMP_ROT + 1e-3 and np.quantile(ang[on], 0.99) > 0.9 * AMP_ROT
    # the accumulated wrist target starts on the perturbed wrist
    np.testing.assert_allclose(out["wrist_target_pos"], wq[:, :3], atol=1e-6)
    tq = Rot.from_quat(out["wrist_target_quat"].astype(np.float64))
    assert (tq.inv() * Rot.from_euler("XYZ", wq[:, 3:6])).magnitude().max() < 1e-3
    # velocities: the reference's linear velocity; Euler rates of the same world angular velocity at the start pose
    clips = out["env_clip"]
    nx = np.minimum(frames + 1, P["clip_start"][clips] + P["clip_len"][clips] - 1)
    np.testing.assert_allclose(wqd[:, :3], (P["ref_wrist_pos"][nx].astype(np.float64) - P["ref_wrist_pos"][frames]) * P["fps"], rtol=1e-5, atol=1e-4)
    ok = np.flatnonzero(on & (np.abs(wq[:, 4]) < 1.2))  # away from the Euler chain's singular middle angle
    for w in ok[:200]:
        q = Rot.from_quat(P["ref_wrist_quat"][frames[w]].astype(np.float64)) * dr[w]
        q_next = Rot.from_quat(P["ref_wrist_quat"][nx[w]].astype(np.float64)) * dr[w]
        np.testing.assert_allclose(wqd[w, 3:], _fd_euler_rate(q_next.as_quat(), q.as_quat(), P["fps"]), rtol=2e-3, atol=2e-2)
    # the fingers' and the object's noise do not depend on the wrist's (its draws are the stream's last)
    P0, out0, _ = _wrist_run(device, n, scale=1.0, wrist=False)
    v0 = _reset_views(P0, out0)
    for a, b in zip((fq, oq, fqd, oqd), (v0[1], v0[2], v0[4], v0[5])):
        np.testing.assert_array_equal(a, b)


def test_reset_wrist_noise_follows_probability_and_scale(device):
    """The curriculum scale multiplies the wrist noise's probability and amplitudes like the other perturbations;
    probability 0 leaves the wrist on the reference."""
    n = 4000
    P, out, frames = _wrist_run(device, n, scale=0.5, seed=62)
    on = WRIST_CLIPS[out["env_clip"]]
    dp, dr = _wrist_offsets(P, out, frames)
    moved = np.any(dp != 0.0, axis=1)
    assert not moved[~on].any()
    assert abs(moved[on].mean() - 0.5) < 5 * math.sqrt(0.25 / on.sum())
    assert np.abs(dp).max() <= 0.5 * AMP_POS + 1e-6 and np.abs(dp).max() > 0.45 * AMP_POS
    assert dr.magnitude().max() <= 0.5 * AMP_ROT + 1e-3 and dr.magnitude().max() > 0.4 * AMP_ROT
    P, out, frames = _wrist_run(device, n, scale=1.0, prob=0.0, seed=63)
    dp, dr = _wrist_offsets(P, out, frames)
    np.testing.assert_array_equal(dp, 0.0)
    assert dr.magnitude().max() < 1e-3


def _two_skill_clips(frames: int = 20) -> dict:
    """One hover clip labelled grasp, one regrasp (the default wrist-noise skill)."""
    a, b = hover_clips(frames=frames, num_clips=1, skill="grasp"), hover_clips(frames=frames, num_clips=1, skill="regrasp")
    keys = ("wrist_pos", "wrist_quat", "finger_q", "hand_keypoints", "obj_pos", "obj_quat", "contact")
    out = {k: np.concatenate([a[k], b[k]]) for k in keys}
    out.update(clip_start=np.array([0, frames]), clip_len=np.array([frames, frames]), skill_id=np.array([0, 1], dtype=np.int32),
               skills=["grasp", "regrasp"])
    return out


def test_skill_terms_come_from_the_skill_records(monkeypatch):
    """``skill_terms`` reads each skill's record (``hot_warp.hop.skills.SKILL_TABLE``): the config's
    ``skill_overrides`` table (empty by default) overrides them; a name without a record (a composition) gets the config's."""
    import dataclasses

    import hot_warp.config as C
    from hot_warp.hop.skills import SKILL_TABLE

    rg = SKILL_TABLE["regrasp"]
    cfg = EnvConfig()
    assert cfg.skill_overrides == {} and (rg.lam_p, rg.lam_r, rg.perturb_prob) == (200.0, 200.0, 0.5)
    assert cfg.perturb.wrist_skills == ("regrasp",) and cfg.perturb.push_skills == ("move",)
    t = C.skill_terms(cfg, "regrasp")
    assert (t.lam_p, t.lam_r, t.perturb_prob, t.amp_wrist_pos, t.push_force) == (200.0, 200.0, 0.5, cfg.perturb.amp_wrist_pos, 0.0)
    assert C.skill_terms(cfg, "move").push_force == cfg.perturb.push_force
    assert C.skill_terms(cfg, "grasp-move-place") == C.skill_terms(cfg, "grasp")
    cfg.skill_overrides["regrasp"] = C.SkillOverride(lam_p=7.0)  # the config's table overrides the record
    assert C.skill_terms(cfg, "regrasp").lam_p == 7.0
    assert from_dict(EnvConfig, json.loads(json.dumps(to_dict(cfg)))).skill_overrides == cfg.skill_overrides
    monkeypatch.setattr(C, "SKILL_TABLE", dict(SKILL_TABLE, catch=dataclasses.replace(SKILL_TABLE["catch"], lam_r=3.0, perturb_prob=0.9)))
    t = C.skill_terms(cfg, "catch")
    assert (t.lam_p, t.lam_r, t.perturb_prob) == (cfg.reward.lam_p, 3.0, 0.9)


def test_old_config_regrasp_fields_load_as_skill_overrides():
    """A config.json from before ``skill_overrides`` (``regrasp_skill``, ``reward.lam_p_regrasp`` / ``lam_r_regrasp``,
    ``perturb.prob_regrasp``) loads with those values as its skill's entry, so the run keeps its terms."""
    import hot_warp.config as C

    old = to_dict(EnvConfig())
    del old["skill_overrides"]
    old["regrasp_skill"] = "regrasp"
    old["reward"].update(lam_p_regrasp=150.0, lam_r_regrasp=200.0)
    old["perturb"]["prob_regrasp"] = 0.4
    cfg = from_dict(EnvConfig, json.loads(json.dumps(old)))
    assert cfg.skill_overrides == {"regrasp": SkillOverride(lam_p=150.0, lam_r=200.0, perturb_prob=0.4)}
    t = C.skill_terms(cfg, "regrasp")
    assert (t.lam_p, t.lam_r, t.perturb_prob) == (150.0, 200.0, 0.4)
    old["regrasp_skill"] = "catch"  # the fields followed regrasp_skill
    assert C.skill_terms(from_dict(EnvConfig, old), "catch").lam_p == 150.0
    assert C.skill_terms(from_dict(EnvConfig, old), "regrasp").lam_p == 200.0  # back to its record
    assert from_dict(EnvConfig, {"num_envs": 4}).skill_overrides == {}


def test_env_wrist_noise_on_regrasp_by_default():
    """With the default config a perturbed reset offsets the wrist (and its PD target) on Regrasp clips only; a saved
    config from before ``wrist_skills`` existed loads without wrist noise."""
    cfg = EnvConfig(num_envs=8, perturb_scale=1.0)
    assert cfg.perturb.wrist_skills == ("regrasp",)
    old = to_dict(cfg)
    del old["perturb"]["wrist_skills"]
    assert from_dict(EnvConfig, old).perturb.wrist_skills == ()
    cfg.perturb.prob = 1.0
    cfg.skill_overrides["regrasp"] = SkillOverride(perturb_prob=1.0)
    env = TrackingEnv(cfg, _two_skill_clips())
    clips = np.array([0, 1] * 4)
    env.reset(clips=clips, frames=5)
    q = env.state_0.joint_q.numpy().reshape(8, -1)[:, :6]
    ref_p = env.ref.host["wrist_pos"][env.env_frame.numpy()]
    ref_r = Rot.from_quat(env.ref.host["wrist_quat"][env.env_frame.numpy()].astype(np.float64))
    dp = q[:, :3] - ref_p
    ang = (ref_r.inv() * Rot.from_euler("XYZ", q[:, 3:6].astype(np.float64))).magnitude()
    grasp, regrasp = clips == 0, clips == 1
    np.testing.assert_array_equal(dp[grasp], 0.0)
    assert ang[grasp].max() < 1e-3
    assert np.abs(dp[regrasp]).max() <= cfg.perturb.amp_wrist_pos + 1e-6 and np.all(np.linalg.norm(dp[regrasp], axis=1) > 1e-4)
    assert ang[regrasp].max() <= cfg.perturb.amp_wrist_rot + 1e-3 and np.all(ang[regrasp] > 1e-4)
    np.testing.assert_allclose(env.wrist_target_pos.numpy(), q[:, :3], atol=1e-6)
    # the hand body follows the perturbed wrist joint (forward kinematics ran on the new state)
    root = env.state_0.body_q.numpy().reshape(8, env.bodies_per_world, 7)[:, 0, :3]
    assert np.linalg.norm(root[regrasp] - root[grasp], axis=1).max() > 1e-3


def test_stage2_mass_randomisation_keeps_each_worlds_scale():
    """Stage-2 multipliers apply to each world's own (scaled) object: mass / (m₀ s³) and inertia / (I₀ s⁵) are the same
    multiplier, within the range, not compounded over calls; the solver sees the new values; the hands are untouched."""
    n = 4
    env = TrackingEnv(EnvConfig(num_envs=n, perturb_scale=0.0, scale_prob=1.0), hover_clips())
    s = env.obj_scale.numpy().astype(np.float64)
    assert np.ptp(s) > 0.05
    meta = object_meta(env.cfg.obj)
    m0, i0 = float(meta["mass"]), np.asarray(meta["inertia"], dtype=np.float64)
    b = np.arange(n) * env.bodies_per_world + env.obj_body
    hand = np.setdiff1d(np.arange(n * env.bodies_per_world), b)
    hand_mass = env.model.body_mass.numpy()[hand].copy()

    def ratios():
        mass = env.model.body_mass.numpy()[b].astype(np.float64)
        inertia = env.model.body_inertia.numpy()[b].astype(np.float64)
        rm = mass / (m0 * s**3)
        diag = np.arange(3)
        ri = inertia[:, diag, diag] / (i0[diag, diag][None] * (s**5)[:, None])
        np.testing.assert_allclose(ri, np.repeat(rm[:, None], 3, axis=1), rtol=2e-4)
        np.testing.assert_allclose(env.model.body_inv_mass.numpy()[b], 1.0 / mass, rtol=1e-5)
        np.testing.assert_allclose(env.model.body_inv_inertia.numpy()[b], np.linalg.inv(inertia), rtol=1e-4)
        mj = env.solver.mjw_model
        np.testing.assert_allclose(mj.body_mass.numpy()[:, -1], mass, rtol=1e-5)
        np.testing.assert_allclose(mj.body_inertia.numpy()[:, -1].sum(axis=1), np.trace(inertia, axis1=1, axis2=2), rtol=1e-4)
        np.testing.assert_array_equal(env.model.body_mass.numpy()[hand], hand_mass)
        np.testing.assert_allclose(env.obj_mass.numpy(), mass, rtol=1e-6)
        return rm

    np.testing.assert_allclose(ratios(), 1.0, rtol=2e-4)  # as built: m₀ s³, I₀ s⁵
    rng = np.random.default_rng(3)
    for _ in range(2):
        env.randomize_object(rng, (0.7, 1.3), (0.7, 1.3))
        rm = ratios()
        assert np.all((rm >= 0.7 - 1e-5) & (rm <= 1.3 + 1e-5)) and np.ptp(rm) > 0.01
    env.randomize_object(rng, (1.0, 1.0), (1.0, 1.0))
    np.testing.assert_allclose(ratios(), 1.0, rtol=2e-4)


class _FixedScaleEnv(TrackingEnv):
    """TrackingEnv whose worlds get the given object scales (cycled)."""

    scales = (1.0,)

    def _object_scales(self, n: int) -> np.ndarray:
        return np.resize(np.asarray(self.scales, dtype=np.float64), n)


def _lowest_points(env) -> np.ndarray:
    """[N] lowest z of each world's object collision geometry [m], from the finalised model's (scaled) shapes and the
    state's body poses: vertices for meshes and boxes, centre - radius for spheres."""
    import newton

    m = env.model
    body_q = env.state_0.body_q.numpy().astype(np.float64)
    body, flags, kind = m.shape_body.numpy(), m.shape_flags.numpy(), m.shape_type.numpy()
    scale, xform = m.shape_scale.numpy().astype(np.float64), m.shape_transform.numpy().astype(np.float64)
    low = np.full(env.num_envs, np.inf)
    for si in np.flatnonzero((body >= 0) & (body % env.bodies_per_world == env.obj_body) & (flags & int(newton.ShapeFlags.COLLIDE_SHAPES) != 0)):
        if kind[si] in (int(newton.GeoType.MESH), int(newton.GeoType.CONVEX_MESH)):
            pts, r = np.asarray(m.shape_source[si].vertices, dtype=np.float64) * scale[si], 0.0
        elif kind[si] == int(newton.GeoType.BOX):
            pts, r = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)]) * scale[si], 0.0
        elif kind[si] == int(newton.GeoType.SPHERE):
            pts, r = np.zeros((1, 3)), scale[si, 0]
        else:
            raise AssertionError(f"shape type {kind[si]} not handled by the test")
        local = Rot.from_quat(xform[si, 3:]).apply(pts) + xform[si, :3]
        x = body_q[body[si]]
        z = Rot.from_quat(x[3:]).apply(local)[:, 2] + x[2] - r
        w = body[si] // env.bodies_per_world
        low[w] = min(low[w], z.min())
    return low


def test_scaled_resting_object_starts_on_the_table():
    """A bottle lying (and one standing) on the table in the reference starts on it at scales 0.75, 1 and 1.5: the
    lowest point of its collision geometry within 2 mm of the table top, and it stays there; 5 cm in the air the
    reference height is kept."""
    frames = 12
    lying = Rot.from_euler("x", 90, degrees=True).as_quat()
    clips = {k: [] for k in ("wrist_pos", "wrist_quat", "finger_q", "hand_keypoints", "obj_pos", "obj_quat", "contact")}
    for quat in (lying, np.array([0.0, 0.0, 0.0, 1.0])):
        c = hover_clips(frames=frames, num_clips=1)
        c["obj_quat"][:] = quat
        for k in clips:
            clips[k].append(c[k])
    ds = {k: np.concatenate(v) for k, v in clips.items()}
    ds.update(clip_start=np.array([0, frames]), clip_len=np.array([frames, frames]), skill_id=np.zeros(2, dtype=np.int32), skills=["freemove"])
    env_cls = type("Env", (_FixedScaleEnv,), {"scales": (0.75, 1.0, 1.5)})
    n = 6
    env = env_cls(EnvConfig(num_envs=n, perturb_scale=0.0, scale_prob=1.0, episode_length=frames), ds)
    np.testing.assert_allclose(env.obj_scale.numpy(), [0.75, 1.0, 1.5] * 2)
    world_clip = np.array([0, 0, 0, 1, 1, 1])
    # the reference heights: each pose resting on the table at nominal scale (the s = 1 worlds' geometry)
    env.reset(clips=world_clip, frames=0)
    ref_z = env.state_0.body_q.numpy().reshape(n, -1, 7)[:, env.obj_body, 2] - _lowest_points(env)
    for c, w in ((0, 1), (1, 4)):
        sl = slice(c * frames, (c + 1) * frames)
        ds["obj_pos"][sl, 2] = ref_z[w]
        ds["obj_pos"][sl.start + 8 : sl.stop, 2] = ref_z[w] + 0.05  # frames 8+: 5 cm in the air
    env.ref = type(env.ref).from_dataset(ds, env.device)
    env.reset(clips=world_clip, frames=0)
    low = _lowest_points(env)
    assert np.abs(low).max() < 0.002, low
    z0 = env.state_0.body_q.numpy().reshape(n, -1, 7)[:, env.obj_body, 2].copy()
    np.testing.assert_allclose(z0[[1, 4]], ref_z[[1, 4]], atol=1e-6)  # nominal scale: the reference itself
    for _ in range(10):
        env.step(open_loop=True)
    z = env.state_0.body_q.numpy().reshape(n, -1, 7)[:, env.obj_body, 2]
    assert np.abs(z - z0).max() < 0.002, z - z0  # neither sinks out of the table nor drops onto it
    env.reset(clips=world_clip, frames=9)
    z = env.state_0.body_q.numpy().reshape(n, -1, 7)[:, env.obj_body, 2]
    np.testing.assert_allclose(z, ref_z[[1, 1, 1, 4, 4, 4]] + 0.05, atol=1e-6)
