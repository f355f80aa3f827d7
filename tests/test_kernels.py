"""MDP kernels (``hot_warp.kernels``) against independent NumPy references of the documented formulas.

Every kernel is launched directly on arrays built from seeded random NumPy inputs, on every device present
(CPU, plus ``cuda:0`` when Warp sees a GPU). The references below are written from the module docstrings and
the task conventions (quaternions xyzw, transforms (p, q), spatial vectors linear-first, per-world flat layouts,
wrist coordinates (tx, ty, tz, a, b, c) with R = Rx(a) Ry(b) Rz(c), fingers next, then the object's free joint),
not from the kernel code; rotations use SciPy (also xyzw).
"""

import dataclasses
import math

import numpy as np
import pytest
import warp as wp
from scipy.spatial.transform import Rotation as Rot

from hot_warp.kernels import math as kmath
from hot_warp.kernels.action import apply_actions_kernel, open_loop_actions_kernel, wrist_velocity_targets_kernel
from hot_warp.kernels.contacts import count_overflow_kernel, fingertip_contacts_kernel
from bench.obs_rows import compute_observations_rows_kernel, obs_items
from hot_warp.kernels.observations import FORCE_SCALE, compute_observations_kernel, obs_layout
from hot_warp.kernels.reset import (
    advance_and_terminate_kernel,
    advance_frame_kernel,
    articulation_mask_kernel,
    reset_fingers_kernel,
    reset_worlds_kernel,
)
from hot_warp.kernels.reward import METRIC_NAMES, NUM_TERMS, TERM_NAMES, launch_reward
from hot_warp.kernels.types import DataStruct, MdpModel, ModelStruct, PhysicsStruct, Reference, ReferenceStruct, make_struct

wp.config.quiet = True
wp.init()

DEVICES = ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])
TWO_PI = 2.0 * math.pi


@pytest.fixture(params=DEVICES)
def device(request):
    return request.param


# ---------------------------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------------------------
def f32(x):
    return np.ascontiguousarray(np.asarray(x, dtype=np.float32))


def i32(x):
    return np.ascontiguousarray(np.asarray(x, dtype=np.int32))


def warr(x, dtype, device):
    if dtype in (float, wp.float32):
        return wp.array(f32(x), dtype=wp.float32, device=device)
    if dtype in (int, wp.int32):
        return wp.array(i32(x), dtype=wp.int32, device=device)
    return wp.array(f32(x), dtype=dtype, device=device)


def rand_quats(rng, n):
    q = Rot.random(n, random_state=rng).as_quat()
    return f32(q / np.linalg.norm(q, axis=1, keepdims=True))


def same_rotation(q1, q2, atol=1e-5):
    """Quaternions equal up to sign (rows)."""
    q1 = np.atleast_2d(q1).astype(np.float64)
    q2 = np.atleast_2d(q2).astype(np.float64)
    d = np.minimum(np.abs(q1 - q2).max(axis=1), np.abs(q1 + q2).max(axis=1))
    return bool(np.all(d < atol)), d


def rot_xyz(e):
    """R = Rx(a) Ry(b) Rz(c), written out explicitly (independent of SciPy's Euler code)."""
    a, b, c = e
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    rz = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    return rx @ ry @ rz


def sixd(q):
    m = Rot.from_quat(np.asarray(q, dtype=np.float64)).as_matrix()
    return np.concatenate([m[:, 0], m[:, 1]])


def tpoint(tf, p):
    """Transform point(s) p by the 7-float transform tf = (p, q)."""
    tf = np.asarray(tf, dtype=np.float64)
    return Rot.from_quat(tf[3:]).apply(np.asarray(p, dtype=np.float64)) + tf[:3]


def rel_angle(qa, qb):
    """Angle [rad] of the rotation taking qa to qb (in [0, pi])."""
    return float((Rot.from_quat(np.asarray(qa, np.float64)).inv() * Rot.from_quat(np.asarray(qb, np.float64))).magnitude())


def wrap_near_np(angle, ref):
    return angle + TWO_PI * np.round((ref - angle) / TWO_PI)


# "Nice" unit quaternions (components in {0, ±0.5, ±1}): their float32 products are exact, so q^-1 q is exactly
# the identity. Used where a test needs a bit-exact zero rotation error.
NICE_QUATS = f32(
    [[0, 0, 0, 1], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]
    + [[sx * 0.5, sy * 0.5, sz * 0.5, 0.5] for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)]
)


# ---------------------------------------------------------------------------------------------------------------
# 1. math
# ---------------------------------------------------------------------------------------------------------------
@wp.kernel
def _math_probe_kernel(
    e_in: wp.array[wp.vec3],
    q_in: wp.array[wp.quat],
    ang: wp.array[float],
    ref: wp.array[float],
    rv: wp.array[wp.vec3],
    q_from_e: wp.array[wp.quat],
    e_round: wp.array[wp.vec3],
    e_from_q: wp.array[wp.vec3],
    wrapped: wp.array[float],
    q_rv: wp.array[wp.quat],
    angle: wp.array[float],
    c0_out: wp.array[wp.vec3],
    c1_out: wp.array[wp.vec3],
    self_angle: wp.array[float],
):
    i = wp.tid()
    q = kmath.quat_from_euler_xyz(e_in[i])
    q_from_e[i] = q
    e_round[i] = kmath.euler_xyz_from_quat(q)
    e_from_q[i] = kmath.euler_xyz_from_quat(q_in[i])
    wrapped[i] = kmath.wrap_near(ang[i], ref[i])
    q_rv[i] = kmath.quat_from_rotvec(rv[i])
    angle[i] = kmath.quat_angle(q_in[i])
    c0, c1 = kmath.quat_to_6d(q_in[i])
    c0_out[i] = c0
    c1_out[i] = c1
    self_angle[i] = kmath.quat_angle(wp.quat_inverse(q_in[i]) * q_in[i])


def _run_math(device, e_in, q_in, ang, ref, rv):
    n = len(e_in)
    ins = [
        warr(e_in, wp.vec3, device),
        warr(q_in, wp.quat, device),
        warr(ang, float, device),
        warr(ref, float, device),
        warr(rv, wp.vec3, device),
    ]
    outs = [
        wp.zeros(n, dtype=wp.quat, device=device),
        wp.zeros(n, dtype=wp.vec3, device=device),
        wp.zeros(n, dtype=wp.vec3, device=device),
        wp.zeros(n, dtype=float, device=device),
        wp.zeros(n, dtype=wp.quat, device=device),
        wp.zeros(n, dtype=float, device=device),
        wp.zeros(n, dtype=wp.vec3, device=device),
        wp.zeros(n, dtype=wp.vec3, device=device),
        wp.zeros(n, dtype=float, device=device),
    ]
    wp.launch(_math_probe_kernel, dim=n, inputs=ins, outputs=outs, device=device)
    keys = ("q_from_e", "e_round", "e_from_q", "wrapped", "q_rv", "angle", "c0", "c1", "self_angle")
    return {k: a.numpy().astype(np.float64) for k, a in zip(keys, outs)}


def _math_inputs(rng, n=512):
    e = np.stack([rng.uniform(-3.1, 3.1, n), rng.uniform(-1.45, 1.45, n), rng.uniform(-3.1, 3.1, n)], axis=1)
    q = rand_quats(rng, n)
    q[: n // 2] *= np.where(q[: n // 2, 3:4] > 0, -1.0, 1.0)  # half with w < 0: angle must still be in [0, pi]
    ang = rng.uniform(-30.0, 30.0, n)
    ref = rng.uniform(-30.0, 30.0, n)
    rv = rng.normal(size=(n, 3)) * rng.uniform(0.0, 3.0, (n, 1))
    rv[0] = 0.0
    rv[1] = [1e-12, 0.0, 0.0]
    rv[2] = [0.0, 0.0, math.pi - 1e-3]
    return f32(e), q, f32(ang), f32(ref), f32(rv)


def test_math_euler_round_trip_and_convention(device):
    rng = np.random.default_rng(0)
    e, q, ang, ref, rv = _math_inputs(rng)
    out = _run_math(device, e, q, ang, ref, rv)
    # quat_from_euler_xyz is R = Rx(a) Ry(b) Rz(c) (intrinsic X-Y-Z), compared with the explicit matrix product
    for k in range(len(e)):
        m = Rot.from_quat(out["q_from_e"][k]).as_matrix()
        np.testing.assert_allclose(m, rot_xyz(e[k].astype(np.float64)), atol=2e-6)
    ok, _ = same_rotation(out["q_from_e"], Rot.from_euler("XYZ", e.astype(np.float64)).as_quat(), atol=2e-6)
    assert ok
    np.testing.assert_allclose(np.linalg.norm(out["q_from_e"], axis=1), 1.0, atol=1e-6)
    # round trip away from b = ±90°: angles come back (a, c in (-pi, pi], b in [-pi/2, pi/2])
    np.testing.assert_allclose(out["e_round"], e, atol=2e-4)
    # euler_xyz_from_quat of arbitrary rotations: the angles rebuild the same matrix, b within [-pi/2, pi/2]
    eq = out["e_from_q"]
    assert np.all(np.abs(eq[:, 1]) <= math.pi / 2 + 1e-6)
    assert np.all(np.abs(eq[:, [0, 2]]) <= math.pi + 1e-6)
    cb = np.cos(eq[:, 1])
    for k in np.nonzero(cb > 0.05)[0]:  # skip the gimbal-lock neighbourhood where a, c are ill-conditioned
        np.testing.assert_allclose(rot_xyz(eq[k]), Rot.from_quat(q[k]).as_matrix(), atol=2e-5)
    ref_e = Rot.from_quat(q.astype(np.float64)).as_euler("XYZ")
    good = cb > 0.05
    np.testing.assert_allclose(eq[good, 1], ref_e[good, 1], atol=1e-4)
    da = np.abs(np.angle(np.exp(1j * (eq[good][:, [0, 2]] - ref_e[good][:, [0, 2]]))))
    assert da.max() < 2e-3


def test_math_wrap_near(device):
    rng = np.random.default_rng(1)
    e, q, ang, ref, rv = _math_inputs(rng)
    out = _run_math(device, e, q, ang, ref, rv)
    w = out["wrapped"]
    k = (w - ang.astype(np.float64)) / TWO_PI
    np.testing.assert_allclose(k, np.round(k), atol=1e-5)  # shifted by a whole number of turns
    assert np.all(np.abs(w - ref) <= math.pi + 1e-4)  # ... to lie within pi of ref
    np.testing.assert_allclose(w, wrap_near_np(ang.astype(np.float64), ref.astype(np.float64)), atol=1e-4)
    # an angle already within pi of ref is unchanged
    small = np.abs(ang - ref) < math.pi - 1e-3
    np.testing.assert_allclose(w[small], ang[small], atol=1e-5)


def test_math_quat_from_rotvec(device):
    rng = np.random.default_rng(2)
    e, q, ang, ref, rv = _math_inputs(rng)
    out = _run_math(device, e, q, ang, ref, rv)
    expect = Rot.from_rotvec(rv.astype(np.float64)).as_quat()
    ok, d = same_rotation(out["q_rv"], expect, atol=2e-6)
    assert ok, d.max()
    np.testing.assert_allclose(out["q_rv"][0], [0, 0, 0, 1], atol=0)  # zero vector -> identity
    np.testing.assert_allclose(out["q_rv"][1], [0, 0, 0, 1], atol=1e-9)  # below the 1e-9 cut-off
    np.testing.assert_allclose(np.linalg.norm(out["q_rv"], axis=1), 1.0, atol=1e-6)


def test_math_quat_angle_and_6d(device):
    rng = np.random.default_rng(3)
    e, q, ang, ref, rv = _math_inputs(rng)
    out = _run_math(device, e, q, ang, ref, rv)
    expect = Rot.from_quat(q.astype(np.float64)).magnitude()
    assert np.all(out["angle"] >= 0.0) and np.all(out["angle"] <= math.pi + 1e-6)
    np.testing.assert_allclose(out["angle"], expect, atol=1e-4)
    assert np.any(q[:, 3] < 0)  # the sign of w does not matter
    m = Rot.from_quat(q.astype(np.float64)).as_matrix()
    np.testing.assert_allclose(out["c0"], m[:, :, 0], atol=2e-6)
    np.testing.assert_allclose(out["c1"], m[:, :, 1], atol=2e-6)


def test_math_quat_angle_of_identity_product_is_zero(device):
    """q^-1 q is the identity; its angle should be ~0, but 2 acos(|w|) with |w| one float32 ulp below 1 gives
    2 acos(1 - 6e-8) = 6.9e-4 rad (this is what makes a perfectly tracked world score < 1, see the reward tests)."""
    rng = np.random.default_rng(4)
    e, q, ang, ref, rv = _math_inputs(rng)
    out = _run_math(device, e, q, ang, ref, rv)
    assert out["self_angle"].max() < 1e-5, f"max angle of q^-1 q = {out['self_angle'].max():.3g} rad"


@wp.kernel
def _ref_probe_kernel(ref: ReferenceStruct, m: ModelStruct, out: wp.array[float]):
    out[0] = ref.wrist_pos[ref.wrist_pos.shape[0] - 1][0]
    out[1] = float(m.seed)
    out[2] = m.push_prob


def test_structs_follow_assigned_fields(device):
    """A structure's ``.struct`` (what the kernels get) follows its fields: a replaced array (``TrackingEnv.reserve_frames``
    replaces the reference's frame arrays) and a new scalar (``TrackingEnv.seed``, recovery's ``push_prob``) reach the
    next launch, so a CUDA graph captured after the assignment reads them."""
    ref = Reference(**{name: wp.zeros((3, 2)[: var.type.ndim], dtype=var.type.dtype, device=device) for name, var in ReferenceStruct.vars.items()})
    model = MdpModel(**{f.name: 0 if f.type in (int, float) else None for f in dataclasses.fields(MdpModel)})
    out = wp.zeros(3, dtype=float, device=device)
    wp.launch(_ref_probe_kernel, dim=1, inputs=[ref.struct, model.struct, out], device=device)
    np.testing.assert_array_equal(out.numpy(), [0.0, 0.0, 0.0])
    ref.wrist_pos = warr(np.arange(15.0).reshape(5, 3), wp.vec3, device)  # two spare frames, as reserve_frames appends
    model.seed = 7
    model.push_prob = 0.25
    wp.launch(_ref_probe_kernel, dim=1, inputs=[ref.struct, model.struct, out], device=device)
    np.testing.assert_array_equal(out.numpy(), [12.0, 7.0, 0.25])
    assert ref.struct.wrist_pos.ptr == ref.wrist_pos.ptr


# ---------------------------------------------------------------------------------------------------------------
# 2. action kernel
# ---------------------------------------------------------------------------------------------------------------
def _action_setup(rng, n=6, d=5, t=12):
    lower = f32(rng.uniform(-1.0, 0.0, d))
    upper = f32(lower + rng.uniform(0.3, 2.0, d))
    cpw = 6 + d + 7
    e_prev = np.stack([rng.uniform(-3.0, 3.0, n), rng.uniform(-0.9, 0.9, n), rng.uniform(-3.0, 3.0, n)], 1)
    P = dict(
        n=n, d=d, cpw=cpw, dpw=6 + d + 6, lower=lower, upper=upper, pos_scale=0.02, rot_scale=0.1,
        actions=f32(np.concatenate([rng.uniform(-1, 1, (n, 6)), rng.uniform(-1.6, 1.6, (n, d))], 1)),
        joint_q=f32(rng.normal(size=n * cpw)),
        env_frame=i32(rng.integers(0, t, n)),
        ref_wrist_pos=f32(rng.normal(size=(t, 3))),
        ref_wrist_quat=f32(Rot.from_euler("XYZ", np.stack([rng.uniform(-3, 3, t), rng.uniform(-1.2, 1.2, t), rng.uniform(-3, 3, t)], 1)).as_quat()),
        ref_finger_q=f32(rng.uniform(-1.5, 2.5, (t, d))),  # partly outside the limits
        wrist_target_pos=f32(rng.normal(size=(n, 3))),
        wrist_target_quat=f32(Rot.from_euler("XYZ", e_prev).as_quat()),
    )
    P["env_last"] = i32(np.minimum(P["env_frame"] + rng.integers(0, 3, n), t - 1))
    P["env_last"][0] = P["env_frame"][0]  # a world at its window's end: next frame clamped
    return P


def _action_structs(device, P, feedforward=0, finger_residual=0.0):
    """The action kernels' (model, reference, data) structs from :func:`_action_setup`'s ``P`` (its ``ref_finger_q``
    as the reference's finger targets)."""
    m = make_struct(ModelStruct, device, finger_lower=P["lower"], finger_upper=P["upper"], coords_per_world=P["cpw"], dofs_per_world=P["dpw"],
                    wrist_pos_scale=float(P["pos_scale"]), wrist_rot_scale=float(P["rot_scale"]), wrist_mode=int(feedforward),
                    finger_residual=float(finger_residual))
    ref = make_struct(ReferenceStruct, device, wrist_pos=P["ref_wrist_pos"], wrist_quat=P["ref_wrist_quat"], finger_target=P["ref_finger_q"])
    d = make_struct(DataStruct, device, actions=P["actions"], env_frame=P["env_frame"], env_last=P["env_last"],
                    wrist_target_pos=P["wrist_target_pos"], wrist_target_quat=P["wrist_target_quat"])
    return m, ref, d


def _run_action(device, P, open_loop, repeats=1, feedforward=0, finger_residual=0.0):
    n = P["n"]
    wtp = warr(P["wrist_target_pos"], wp.vec3, device)
    wtq = warr(P["wrist_target_quat"], wp.quat, device)
    jt = wp.array(np.full(n * P["cpw"], -999.0, np.float32), dtype=float, device=device)
    m, ref, d = _action_structs(device, P, feedforward, finger_residual)
    d.wrist_target_pos, d.wrist_target_quat = wtp, wtq
    sim = make_struct(PhysicsStruct, device, joint_q=P["joint_q"], joint_target_q=jt)
    for _ in range(repeats):
        wp.launch(apply_actions_kernel, dim=(n, 6 + P["d"]), inputs=[m, ref, sim, d, int(open_loop)], device=device)
    return wtp.numpy().astype(np.float64), wtq.numpy().astype(np.float64), jt.numpy().astype(np.float64)


def _check_wrist_targets(P, jt, p_exp, r_exp):
    n, cpw = P["n"], P["cpw"]
    for w in range(n):
        o = w * cpw
        np.testing.assert_allclose(jt[o : o + 3], p_exp[w], atol=1e-5)
        # Euler targets: rebuild R = Rx(a) Ry(b) Rz(c), unwrapped next to the current joint angles
        np.testing.assert_allclose(rot_xyz(jt[o + 3 : o + 6]), Rot.from_quat(r_exp[w]).as_matrix(), atol=5e-5)
        e_np = Rot.from_quat(r_exp[w]).as_euler("XYZ")
        cur = P["joint_q"][o + 3 : o + 6].astype(np.float64)
        np.testing.assert_allclose(jt[o + 3], wrap_near_np(e_np[0], cur[0]), atol=1e-4)
        np.testing.assert_allclose(jt[o + 4], e_np[1], atol=1e-4)
        np.testing.assert_allclose(jt[o + 5], wrap_near_np(e_np[2], cur[2]), atol=1e-4)
        assert abs(jt[o + 3] - cur[0]) <= math.pi + 1e-4 and abs(jt[o + 5] - cur[2]) <= math.pi + 1e-4
        # the object's 7 coordinates are not targets and stay untouched
        np.testing.assert_array_equal(jt[o + 6 + P["d"] : o + cpw], -999.0)


def test_action_policy_mode(device):
    rng = np.random.default_rng(10)
    P = _action_setup(rng)
    n, d, cpw = P["n"], P["d"], P["cpw"]
    # current joint angles several turns away from the principal branch, so unwrapping matters
    for w in range(n):
        r_next = Rot.from_rotvec(P["rot_scale"] * P["actions"][w, 3:6].astype(np.float64)) * Rot.from_quat(P["wrist_target_quat"][w].astype(np.float64))
        e_next = r_next.as_euler("XYZ")
        P["joint_q"][w * cpw + 3] = e_next[0] + TWO_PI * rng.integers(-3, 4) + rng.uniform(-2.5, 2.5)
        P["joint_q"][w * cpw + 5] = e_next[2] + TWO_PI * rng.integers(-3, 4) + rng.uniform(-2.5, 2.5)
    wtp, wtq, jt = _run_action(device, P, open_loop=False)
    a = P["actions"].astype(np.float64)
    a[:, :6] = np.clip(a[:, :6], -1.0, 1.0)  # the wrist residual is clamped like the fingers
    p_exp = P["wrist_target_pos"] + P["pos_scale"] * a[:, 0:3]
    r_exp = (Rot.from_rotvec(P["rot_scale"] * a[:, 3:6]) * Rot.from_quat(P["wrist_target_quat"].astype(np.float64))).as_quat()
    np.testing.assert_allclose(wtp, p_exp, atol=1e-6)
    ok, dd = same_rotation(wtq, r_exp, atol=2e-6)
    assert ok, dd.max()
    _check_wrist_targets(P, jt, p_exp, r_exp)
    # fingers: lower + (a + 1)/2 (upper - lower), a clamped to [-1, 1]
    assert np.any(np.abs(a[:, 6:]) > 1.0)
    ac = np.clip(a[:, 6:], -1.0, 1.0)
    f_exp = P["lower"][None] + 0.5 * (ac + 1.0) * (P["upper"] - P["lower"])[None]
    for w in range(n):
        np.testing.assert_allclose(jt[w * cpw + 6 : w * cpw + 6 + d], f_exp[w], atol=1e-6)


def test_wrist_velocity_targets_are_the_reference_rates(device):
    rng = np.random.default_rng(17)
    P = _action_setup(rng)
    n, dpw, fps = P["n"], P["dpw"], 60.0
    qd = wp.array(np.full(n * dpw, -999.0, np.float32), dtype=float, device=device)
    # random reference frames are all jumps: no jump limit here (tested below)
    m = make_struct(ModelStruct, dofs_per_world=dpw, fps=fps, wrist_velocity_max_accel=1.0e30, wrist_velocity_max_ang_accel=1.0e30)
    ref = make_struct(ReferenceStruct, device, wrist_pos=P["ref_wrist_pos"], wrist_quat=P["ref_wrist_quat"])
    d = make_struct(DataStruct, device, env_first=P["env_frame"], env_frame=P["env_frame"], env_last=P["env_last"])
    wp.launch(wrist_velocity_targets_kernel, dim=n, inputs=[m, ref, make_struct(PhysicsStruct, joint_target_qd=qd), d], device=device)
    qd = qd.numpy().astype(np.float64).reshape(n, dpw)
    for w in range(n):
        cur, nxt = P["env_frame"][w], min(P["env_frame"][w] + 1, P["env_last"][w])
        np.testing.assert_allclose(qd[w, :3], (P["ref_wrist_pos"][nxt] - P["ref_wrist_pos"][cur]).astype(np.float64) * fps, rtol=1e-5, atol=1e-4)
        e0 = Rot.from_quat(P["ref_wrist_quat"][cur].astype(np.float64)).as_euler("XYZ")
        e1 = Rot.from_quat(P["ref_wrist_quat"][nxt].astype(np.float64)).as_euler("XYZ")
        rates = np.array([wrap_near_np(e1[0], e0[0]) - e0[0], e1[1] - e0[1], wrap_near_np(e1[2], e0[2]) - e0[2]]) * fps
        np.testing.assert_allclose(qd[w, 3:6], rates, atol=2e-2)  # float32 angles x 60
        np.testing.assert_array_equal(qd[w, 6:], -999.0)  # fingers and object: untouched
    assert np.any(P["env_frame"] != np.minimum(P["env_frame"] + 1, P["env_last"]))  # some worlds move
    assert P["env_frame"][0] == P["env_last"][0] and np.all(qd[0, :6] == 0.0)  # at the window's end: at rest


def _velocity_jump_reference():
    """One 40-frame clip: 20 frames of smooth motion (0.3 m/s on a circle, turning at 2 rad/s), then two replicated
    keyframes 10 frames each, 3 cm and 0.5 rad apart (a Regrasp chain's jump between frames 29 and 30)."""
    fps = 60.0
    t = np.arange(20) / fps
    pos = np.stack([0.1 * np.cos(3.0 * t), 0.1 * np.sin(3.0 * t), 0.2 + 0.1 * t], 1)
    rot = Rot.from_rotvec(np.outer(2.0 * t, [0.3, 0.4, np.sqrt(0.75)]))
    a_pos, b_pos = pos[-1] + [0.0, 0.0, 0.01], pos[-1] + [0.03, 0.0, 0.01]
    a_rot = rot[-1]
    b_rot = Rot.from_rotvec([0.5, 0.0, 0.0]) * a_rot
    pos = np.concatenate([pos, np.repeat(a_pos[None], 10, 0), np.repeat(b_pos[None], 10, 0)])
    quat = np.concatenate([rot.as_quat(), np.repeat(a_rot.as_quat()[None], 10, 0), np.repeat(b_rot.as_quat()[None], 10, 0)])
    return fps, pos, quat


def _velocity_targets_np(fps, pos, quat, first, cur, last, max_lin, max_ang):
    """NumPy twin of wrist_velocity_targets_kernel: (linear velocity, euler rates) of the step cur -> cur + 1, zero where
    the step's velocity differs from an in-episode neighbour's by more than the limits."""
    nxt, nx2, prv = min(cur + 1, last), min(cur + 2, last), max(cur - 1, first)
    r = Rot.from_quat(quat)

    def vel(i, j):
        return (pos[j] - pos[i]) * fps, (r[j] * r[i].inv()).as_rotvec() * fps

    v, w = vel(cur, nxt)
    dv = dw = 0.0
    for i, j, cond in ((prv, cur, cur > prv), (nxt, nx2, nx2 > nxt)):
        if cond:
            vn, wn = vel(i, j)
            dv, dw = max(dv, np.linalg.norm(v - vn) * fps), max(dw, np.linalg.norm(w - wn) * fps)
    if dv > max_lin or dw > max_ang:
        return np.zeros(3), np.zeros(3)
    e0, e1 = r[cur].as_euler("XYZ"), r[nxt].as_euler("XYZ")
    return v, np.array([wrap_near_np(e1[0], e0[0]) - e0[0], e1[1] - e0[1], wrap_near_np(e1[2], e0[2]) - e0[2]]) * fps


def test_wrist_velocity_targets_skip_keyframe_jumps(device):
    """ActionConfig.wrist_velocity_max_accel / _max_ang_accel: smooth reference motion gets its velocity as the target,
    the step that jumps between replicated keyframes gets none (no kick), and an episode's first step compares only
    forward; without limits the jump step's target is its full one-step velocity."""
    fps, pos, quat = _velocity_jump_reference()
    n, dpw = 39, 8
    cur = np.arange(n)
    first = np.zeros(n, int)
    first[5] = 5  # an episode that starts mid-motion
    last = np.full(n, 39)
    ref = make_struct(ReferenceStruct, device, wrist_pos=pos, wrist_quat=quat)
    d = make_struct(DataStruct, device, env_first=first, env_frame=cur, env_last=last)
    out = {}
    for lim in ((20.0, 50.0), (1.0e30, 1.0e30)):
        qd = wp.array(np.full(n * dpw, -999.0, np.float32), dtype=float, device=device)
        m = make_struct(ModelStruct, dofs_per_world=dpw, fps=fps, wrist_velocity_max_accel=lim[0], wrist_velocity_max_ang_accel=lim[1])
        wp.launch(wrist_velocity_targets_kernel, dim=n, inputs=[m, ref, make_struct(PhysicsStruct, joint_target_qd=qd), d], device=device)
        out[lim] = qd = qd.numpy().astype(np.float64).reshape(n, dpw)
        for wid in range(n):
            v, e = _velocity_targets_np(fps, pos, quat, first[wid], cur[wid], last[wid], *lim)
            np.testing.assert_allclose(qd[wid, :3], v, atol=2e-3)
            np.testing.assert_allclose(qd[wid, 3:6], e, atol=2e-2)
            np.testing.assert_array_equal(qd[wid, 6:], -999.0)
    on, off = out[(20.0, 50.0)], out[(1.0e30, 1.0e30)]
    speed = np.linalg.norm(on[:, :3], axis=1)
    assert np.all(speed[1:18] > 0.25) and np.all(np.linalg.norm(on[1:18, 3:6], axis=1) > 1.0)  # smooth motion: tracked
    assert speed[5] > 0.25  # the mid-motion episode start is not taken for a jump
    np.testing.assert_array_equal(on[29, :6], 0.0)  # the keyframe jump: no velocity target
    assert np.linalg.norm(off[29, :3]) > 1.5 and np.linalg.norm(off[29, 3:6]) > 20.0  # which would have been a kick
    np.testing.assert_array_equal(on[20:29, :6], 0.0)  # replicated keyframes: at rest either way
    np.testing.assert_array_equal(on[30:, :6], 0.0)


def test_action_feedforward_adds_reference_step(device):
    """With feedforward the target also moves by the reference's own step ref[t+1] - ref[t] (rotation on the left)."""
    rng = np.random.default_rng(12)
    P = _action_setup(rng)
    wtp, wtq, jt = _run_action(device, P, open_loop=False, feedforward=1)
    a = np.clip(P["actions"].astype(np.float64), -1.0, 1.0)
    cur = P["env_frame"]
    nxt = np.minimum(cur + 1, P["env_last"])
    rp = P["ref_wrist_pos"].astype(np.float64)
    rq = P["ref_wrist_quat"].astype(np.float64)
    p_exp = P["wrist_target_pos"] + P["pos_scale"] * a[:, 0:3] + rp[nxt] - rp[cur]
    r_exp = (Rot.from_quat(rq[nxt]) * Rot.from_quat(rq[cur]).inv() * Rot.from_rotvec(P["rot_scale"] * a[:, 3:6])
             * Rot.from_quat(P["wrist_target_quat"].astype(np.float64))).as_quat()
    np.testing.assert_allclose(wtp, p_exp, atol=1e-5)
    ok, dd = same_rotation(wtq, r_exp, atol=5e-6)
    assert ok, dd.max()
    assert np.abs(rp[nxt] - rp[cur]).max() > 0.1  # the reference step was not trivially zero


def test_action_around_reference_does_not_accumulate(device):
    """feedforward 2 (ActionConfig.wrist_around_reference): the target is the reference's next pose plus this step's
    clamped offset, whatever the previous target was, and the same action twice gives the same target; its label is 0."""
    rng = np.random.default_rng(13)
    P = _action_setup(rng)
    wtp, wtq, jt = _run_action(device, P, open_loop=False, feedforward=2, repeats=2)
    a = np.clip(P["actions"].astype(np.float64), -1.0, 1.0)
    nxt = np.minimum(P["env_frame"] + 1, P["env_last"])
    p_exp = P["ref_wrist_pos"][nxt].astype(np.float64) + P["pos_scale"] * a[:, 0:3]
    r_exp = (Rot.from_rotvec(P["rot_scale"] * a[:, 3:6]) * Rot.from_quat(P["ref_wrist_quat"][nxt].astype(np.float64))).as_quat()
    np.testing.assert_allclose(wtp, p_exp, atol=1e-5)
    ok, dd = same_rotation(wtq, r_exp, atol=5e-6)
    assert ok, dd.max()
    _check_wrist_targets(P, jt, p_exp, r_exp)
    assert np.abs(P["wrist_target_pos"] - P["ref_wrist_pos"][nxt]).max() > 0.1  # the previous target was elsewhere
    labels = _run_open_loop_actions(device, P, feedforward=2)
    np.testing.assert_array_equal(labels[:, :6], 0.0)


def test_action_policy_mode_accumulates(device):
    """The wrist target is a running sum: two steps with the same residual move twice as far (world-frame rotation
    vectors compose on the left)."""
    rng = np.random.default_rng(11)
    P = _action_setup(rng)
    wtp, wtq, jt = _run_action(device, P, open_loop=False, repeats=2)
    a = np.clip(P["actions"].astype(np.float64), -1.0, 1.0)
    p_exp = P["wrist_target_pos"] + 2 * P["pos_scale"] * a[:, 0:3]
    step = Rot.from_rotvec(P["rot_scale"] * a[:, 3:6])
    r_exp = (step * step * Rot.from_quat(P["wrist_target_quat"].astype(np.float64))).as_quat()
    np.testing.assert_allclose(wtp, p_exp, atol=1e-6)
    ok, dd = same_rotation(wtq, r_exp, atol=3e-6)
    assert ok, dd.max()
    _check_wrist_targets(P, jt, p_exp, r_exp)
    # the rotation is applied in the world frame (left multiplication), not the body frame
    r_body = (Rot.from_quat(P["wrist_target_quat"].astype(np.float64)) * step * step).as_quat()
    assert not same_rotation(wtq, r_body, atol=1e-3)[0]


def test_action_open_loop_mode(device):
    rng = np.random.default_rng(12)
    P = _action_setup(rng)
    P["actions"][:] = np.nan  # ignored in open-loop mode
    n, d, cpw = P["n"], P["d"], P["cpw"]
    nxt = np.minimum(P["env_frame"] + 1, P["env_last"])
    assert nxt[0] == P["env_frame"][0]  # one world clamped at env_last
    for w in range(n):
        e_next = Rot.from_quat(P["ref_wrist_quat"][nxt[w]].astype(np.float64)).as_euler("XYZ")
        P["joint_q"][w * cpw + 3] = e_next[0] + TWO_PI * rng.integers(-2, 3) + rng.uniform(-2.5, 2.5)
        P["joint_q"][w * cpw + 5] = e_next[2] + TWO_PI * rng.integers(-2, 3) + rng.uniform(-2.5, 2.5)
    wtp, wtq, jt = _run_action(device, P, open_loop=True)
    p_exp = P["ref_wrist_pos"][nxt].astype(np.float64)
    r_exp = P["ref_wrist_quat"][nxt].astype(np.float64)
    np.testing.assert_allclose(wtp, p_exp, atol=0)
    assert same_rotation(wtq, r_exp, atol=1e-6)[0]
    _check_wrist_targets(P, jt, p_exp, r_exp)
    f_exp = np.clip(P["ref_finger_q"][nxt], P["lower"][None], P["upper"][None])
    assert np.any(f_exp != P["ref_finger_q"][nxt])  # clamping exercised
    for w in range(n):
        np.testing.assert_allclose(jt[w * cpw + 6 : w * cpw + 6 + d], f_exp[w], atol=0)



def _run_open_loop_actions(device, P, feedforward=0, finger_residual=0.0):
    out = wp.array(np.full((P["n"], 6 + P["d"]), np.nan, np.float32), dtype=float, device=device)
    wp.launch(open_loop_actions_kernel, dim=(P["n"], 6 + P["d"]), inputs=[*_action_structs(device, P, feedforward, finger_residual), out],
              device=device)
    return out.numpy().astype(np.float64)


def _near_reference_targets(rng, P, feedforward):
    """Previous wrist targets one small step away from where the action must take them (no clamping needed)."""
    cur = P["env_frame"]
    nxt = np.minimum(cur + 1, P["env_last"])
    rp = P["ref_wrist_pos"].astype(np.float64)
    rq = Rot.from_quat(P["ref_wrist_quat"].astype(np.float64))
    goal_p, goal_r = rp[nxt], rq[nxt]
    if feedforward:  # the kernel adds the reference step after the residual
        goal_p = goal_p - (rp[nxt] - rp[cur])
        goal_r = rq[cur] * rq[nxt].inv() * goal_r
    a = rng.uniform(-0.9, 0.9, (P["n"], 6))
    P["wrist_target_pos"] = f32(goal_p - P["pos_scale"] * a[:, :3])
    P["wrist_target_quat"] = f32((Rot.from_rotvec(P["rot_scale"] * a[:, 3:6]).inv() * goal_r).as_quat())
    P["ref_finger_q"] = f32(P["lower"][None] + rng.uniform(0.0, 1.0, P["ref_finger_q"].shape) * (P["upper"] - P["lower"])[None])
    return a


@pytest.mark.parametrize("feedforward", [0, 1])
def test_open_loop_actions_reproduce_open_loop_targets(device, feedforward):
    """Fed back through the policy-mode action kernel, the labelled action gives the Open-Loop targets."""
    rng = np.random.default_rng(20 + feedforward)
    P = _action_setup(rng)
    a_true = _near_reference_targets(rng, P, feedforward)
    a = _run_open_loop_actions(device, P, feedforward)
    np.testing.assert_allclose(a[:, :6], a_true, atol=2e-4)
    assert np.all(np.abs(a) <= 1.0)
    P_pol = dict(P, actions=f32(a))
    wtp, wtq, jt = _run_action(device, P_pol, open_loop=False, feedforward=feedforward)
    P_ol = dict(P, actions=f32(np.full_like(a, np.nan)))
    wtp_ol, wtq_ol, jt_ol = _run_action(device, P_ol, open_loop=True)
    np.testing.assert_allclose(wtp, wtp_ol, atol=2e-5)
    ok, dd = same_rotation(wtq, wtq_ol, atol=2e-5)
    assert ok, dd.max()
    d, cpw = P["d"], P["cpw"]
    for w in range(P["n"]):
        np.testing.assert_allclose(jt[w * cpw + 6 : w * cpw + 6 + d], jt_ol[w * cpw + 6 : w * cpw + 6 + d], atol=2e-5)


def test_open_loop_actions_saturate_towards_far_targets(device):
    """Far from the reference the label is the clamped step in the right direction."""
    rng = np.random.default_rng(22)
    P = _action_setup(rng)
    nxt = np.minimum(P["env_frame"] + 1, P["env_last"])
    off = rng.choice([-1.0, 1.0], (P["n"], 3)) * rng.uniform(0.2, 0.5, (P["n"], 3))
    P["wrist_target_pos"] = f32(P["ref_wrist_pos"][nxt].astype(np.float64) - off)
    P["ref_finger_q"][:] = P["upper"][None] + 1.0  # beyond the upper limit
    a = _run_open_loop_actions(device, P)
    np.testing.assert_array_equal(a[:, :3], np.sign(off))
    np.testing.assert_array_equal(a[:, 6:], 1.0)
    # rotation: the label is the clamped rotation vector of ref * target^-1
    dr = (Rot.from_quat(P["ref_wrist_quat"][nxt].astype(np.float64)) * Rot.from_quat(P["wrist_target_quat"].astype(np.float64)).inv()).as_rotvec()
    np.testing.assert_allclose(a[:, 3:6], np.clip(dr / P["rot_scale"], -1.0, 1.0), atol=2e-4)


def test_action_finger_residual_is_around_the_reference_target(device):
    """finger_residual s > 0: q* = clamp(q̂*(t+1) + s · clamp(a), lower, upper); the label of that mode is 0."""
    rng = np.random.default_rng(23)
    P = _action_setup(rng)
    s = 0.4
    wtp, wtq, jt = _run_action(device, P, open_loop=False, finger_residual=s)
    nxt = np.minimum(P["env_frame"] + 1, P["env_last"])
    a = np.clip(P["actions"][:, 6:].astype(np.float64), -1.0, 1.0)
    f_exp = np.clip(P["ref_finger_q"][nxt].astype(np.float64) + s * a, P["lower"][None], P["upper"][None])
    d, cpw = P["d"], P["cpw"]
    for w in range(P["n"]):
        np.testing.assert_allclose(jt[w * cpw + 6 : w * cpw + 6 + d], f_exp[w], atol=1e-6)
    assert np.any(np.abs(P["actions"][:, 6:]) > 1.0)  # the action clamp was exercised
    labels = _run_open_loop_actions(device, P, finger_residual=s)
    np.testing.assert_array_equal(labels[:, 6:], 0.0)


def test_zero_action_with_feedforward_and_finger_residual_is_open_loop(device):
    """From a reset (wrist target = reference frame), zero actions under feedforward + finger residual give the
    Open-Loop targets step after step: the zero-initialised residual actor starts as the Open-Loop controller."""
    rng = np.random.default_rng(24)
    P = _action_setup(rng)
    t = P["ref_wrist_pos"].shape[0]
    P["env_frame"] = i32(np.minimum(P["env_frame"], t - 7))
    P["env_last"] = i32(P["env_frame"] + 5)
    cur = P["env_frame"]
    P["wrist_target_pos"] = f32(P["ref_wrist_pos"][cur])
    P["wrist_target_quat"] = f32(P["ref_wrist_quat"][cur])
    P["actions"][:] = 0.0
    P_ol = dict(P, actions=f32(np.full_like(P["actions"], np.nan)))
    d, cpw = P["d"], P["cpw"]
    for step in range(4):
        wtp, wtq, jt = _run_action(device, P, open_loop=False, feedforward=1, finger_residual=0.3)
        wtp_ol, wtq_ol, jt_ol = _run_action(device, P_ol, open_loop=True)
        np.testing.assert_allclose(wtp, wtp_ol, atol=1e-5)
        ok, dd = same_rotation(wtq, wtq_ol, atol=1e-5)
        assert ok, (step, dd.max())
        for w in range(P["n"]):
            np.testing.assert_allclose(jt[w * cpw : w * cpw + 6 + d], jt_ol[w * cpw : w * cpw + 6 + d], atol=2e-5)
        # advance one frame, carrying the policy's wrist target (the Open-Loop one is the reference itself)
        P["wrist_target_pos"], P["wrist_target_quat"] = f32(wtp), f32(wtq)
        P["env_frame"] = i32(P["env_frame"] + 1)
        P_ol = dict(P, actions=P_ol["actions"])

# ---------------------------------------------------------------------------------------------------------------
# 3. observations kernel
# ---------------------------------------------------------------------------------------------------------------
OBS_DIMS = dict(n=4, d=5, nfb=4, k=6, tips=3, m=4, t=9)


def _obs_setup(rng):
    c = OBS_DIMS
    n, d, t = c["n"], c["d"], c["t"]
    obj_body = c["nfb"] + 1
    bpw = obj_body + 1
    cpw, dpw = 6 + d + 7, 6 + d + 6
    body_q = np.concatenate([rng.normal(scale=0.5, size=(n * bpw, 3)), rand_quats(rng, n * bpw)], 1)
    P = dict(
        n=n, d=d, t=t, bpw=bpw, cpw=cpw, dpw=dpw, obj_body=obj_body, tips=c["tips"], fps=30.0,
        kp_body=i32(rng.integers(0, obj_body, c["k"])),
        kp_offset=f32(rng.normal(scale=0.05, size=(c["k"], 3))),
        obj_kp=f32(rng.normal(scale=0.05, size=(c["m"], 3))),
        body_q=f32(body_q),
        body_qd=f32(rng.normal(size=(n * bpw, 6))),
        joint_q=f32(rng.normal(size=n * cpw)),
        joint_qd=f32(rng.normal(size=n * dpw)),
        tip_force=f32(rng.normal(scale=5.0, size=(n, c["tips"], 3))),
        tip_contact=i32(rng.integers(0, 2, (n, c["tips"]))),
        env_frame=i32(rng.integers(0, t, n)),
        env_phase=f32(rng.uniform(0, 1, n)),
        obj_scale=f32(rng.uniform(0.8, 1.2, n)),
        obj_mass=f32([0.37]),  # one value broadcast to every world (indexed w % len)
        obj_friction=f32(rng.uniform(0.5, 1.5, n)),
        ref_wrist_pos=f32(rng.normal(scale=0.5, size=(t, 3))),
        ref_wrist_quat=rand_quats(rng, t),
        ref_finger_q=f32(rng.normal(size=(t, d))),
        ref_obj_pos=f32(rng.normal(scale=0.5, size=(t, 3))),
        ref_obj_quat=rand_quats(rng, t),
        ref_contact=i32(rng.integers(0, 2, (t, c["tips"]))),
        ref_keypoints=f32(rng.normal(scale=0.5, size=(t, c["k"], 3))),
        wrist_target_pos=f32(body_q[::bpw, :3] + rng.normal(scale=0.02, size=(n, 3))),
        wrist_target_quat=rand_quats(rng, n),
    )
    P["env_last"] = i32(np.minimum(P["env_frame"] + rng.integers(0, 3, n), t - 1))
    P["env_last"][0] = P["env_frame"][0]
    return P


def _layout(P):
    return obs_layout(P["d"], len(P["kp_body"]), P["obj_body"] - 1, P["tips"], len(P["obj_kp"]))


def _obs_inputs(device, P, obs, privileged, joint_target_q=None):
    """The observation kernels' inputs from :func:`_obs_setup`'s ``P``, writing ``obs`` and ``privileged``;
    ``joint_target_q`` (read by mode "dexgen" only) when given."""
    m = make_struct(ModelStruct, device, bodies_per_world=P["bpw"], coords_per_world=P["cpw"], dofs_per_world=P["dpw"],
                    num_fingers=P["d"], kp_body=P["kp_body"], kp_offset=P["kp_offset"], num_tips=P["tips"],
                    obj_body=P["obj_body"], fps=float(P["fps"]), obj_scale=P["obj_scale"], obj_mass=P["obj_mass"],
                    obj_friction=P["obj_friction"])
    ref = make_struct(ReferenceStruct, device, wrist_pos=P["ref_wrist_pos"], wrist_quat=P["ref_wrist_quat"],
                      finger_target=P["ref_finger_q"], obj_pos=P["ref_obj_pos"], obj_quat=P["ref_obj_quat"], contact=P["ref_contact"])
    d = make_struct(DataStruct, device, tip_force=P["tip_force"], tip_contact=P["tip_contact"], env_frame=P["env_frame"],
                    env_last=P["env_last"], env_phase=P["env_phase"], wrist_target_pos=P["wrist_target_pos"],
                    wrist_target_quat=P["wrist_target_quat"], obs=obs, privileged=privileged)
    sim = make_struct(PhysicsStruct, device, body_q=P["body_q"], body_qd=P["body_qd"], joint_q=P["joint_q"], joint_qd=P["joint_qd"],
                      joint_target_q=joint_target_q)
    return [m, warr(P["obj_kp"], wp.vec3, device), ref, sim, d]


def _run_obs(device, P, rows=False):
    """(obs [N, O], critic input [N, O + P]) from the env's feature-major kernel or (``rows``) the row-major one."""
    policy, extra = _layout(P)
    no = sum(s for _, s in policy)
    npv = sum(s for _, s in extra)
    n = P["n"]
    shape = (lambda k: (n, k)) if rows else (lambda k: (k, n))
    obs = wp.array(np.full(shape(no), np.nan, np.float32), dtype=float, device=device)
    privileged = wp.array(np.full(shape(npv), np.nan, np.float32), dtype=float, device=device)
    ins = _obs_inputs(device, P, obs, privileged)
    if rows:
        items = obs_items(P["d"], len(P["kp_body"]), P["obj_body"] - 1, P["tips"], len(P["obj_kp"]))
        wp.launch(compute_observations_rows_kernel, dim=(n, items), inputs=ins, device=device)
        o, pv = obs.numpy(), privileged.numpy()
    else:
        wp.launch(compute_observations_kernel, dim=n, inputs=ins, device=device)
        o, pv = obs.numpy().T, privileged.numpy().T
    # what the critic sees: the policy observation followed by the privileged terms (rsl-rl concatenates the groups)
    o = o.astype(np.float64)
    return o, np.concatenate([o, pv.astype(np.float64)], 1)


def _obs_reference(P):
    """Per world, a dict name -> values written from the module docstring and obs_layout's names."""
    out = []
    d, bpw, ob = P["d"], P["bpw"], P["obj_body"]
    for w in range(P["n"]):
        bq = P["body_q"][w * bpw : (w + 1) * bpw].astype(np.float64)
        bqd = P["body_qd"][w * bpw : (w + 1) * bpw].astype(np.float64)
        wpos, rinv = bq[0, :3], Rot.from_quat(bq[0, 3:]).inv()
        loc = lambda x: rinv.apply(np.asarray(x) - wpos)  # noqa: E731  point in the wrist frame
        t = int(P["env_frame"][w])
        nx = min(t + 1, int(P["env_last"][w]))
        s = float(P["obj_scale"][w % len(P["obj_scale"])])
        obj = bq[ob]
        r = {}
        r["wrist_pos"] = wpos
        r["wrist_rot"] = sixd(bq[0, 3:])
        r["finger_q"] = P["joint_q"][w * P["cpw"] + 6 : w * P["cpw"] + 6 + d]
        r["finger_qd"] = P["joint_qd"][w * P["dpw"] + 6 : w * P["dpw"] + 6 + d]
        r["hand_keypoints"] = np.concatenate([loc(tpoint(bq[b], o)) for b, o in zip(P["kp_body"], P["kp_offset"])])
        r["finger_body_vel"] = rinv.apply(bqd[1:ob, :3]).ravel()
        r["tip_force"] = (rinv.apply(P["tip_force"][w].astype(np.float64)) * 0.1).ravel()  # units of 10 N
        r["obj_pos"] = loc(obj[:3])
        r["obj_rot"] = sixd((rinv * Rot.from_quat(obj[3:])).as_quat())
        r["obj_linvel"] = rinv.apply(bqd[ob, :3])
        r["obj_angvel"] = rinv.apply(bqd[ob, 3:])
        r["obj_keypoints"] = loc(tpoint(obj, P["obj_kp"].astype(np.float64) * s)).ravel()
        r["goal_wrist_rot"] = sixd((rinv * Rot.from_quat(P["ref_wrist_quat"][nx])).as_quat())
        r["goal_wrist_pos"] = loc(P["ref_wrist_pos"][nx])
        r["goal_wrist_vel"] = rinv.apply((P["ref_wrist_pos"][nx].astype(np.float64) - P["ref_wrist_pos"][t]) * P["fps"])
        r["goal_finger_q"] = P["ref_finger_q"][nx]
        r["goal_obj_pos"] = loc(P["ref_obj_pos"][nx])
        r["goal_obj_rot"] = sixd((rinv * Rot.from_quat(P["ref_obj_quat"][nx])).as_quat())
        r["wrist_target_pos"] = loc(P["wrist_target_pos"][w])
        r["wrist_target_rot"] = sixd((rinv * Rot.from_quat(P["wrist_target_quat"][w].astype(np.float64))).as_quat())
        r["ref_contact"] = P["ref_contact"][nx].astype(np.float64)
        r["sim_contact"] = P["tip_contact"][w].astype(np.float64)
        r["obj_scale"] = [s]
        r["obj_mass"] = [P["obj_mass"][w % len(P["obj_mass"])]]
        r["obj_friction"] = [P["obj_friction"][w % len(P["obj_friction"])]]
        r["phase"] = [P["env_phase"][w]]
        out.append({k: np.asarray(v, dtype=np.float64).ravel() for k, v in r.items()})
    return out


def _slices(layout):
    sl, i = {}, 0
    for name, size in layout:
        sl[name] = slice(i, i + size)
        i += size
    return sl, i


def test_obs_layout_names_and_sizes():
    c = OBS_DIMS
    policy, extra = obs_layout(c["d"], c["k"], c["nfb"], c["tips"], c["m"])
    names = [k for k, _ in policy]
    assert names[:2] == ["wrist_pos", "wrist_rot"]
    assert [k for k, _ in extra] == ["ref_contact", "sim_contact", "obj_scale", "obj_mass", "obj_friction", "phase"]
    sizes = dict(policy + extra)
    assert sizes["finger_q"] == sizes["finger_qd"] == sizes["goal_finger_q"] == c["d"]
    assert sizes["hand_keypoints"] == 3 * c["k"] and sizes["finger_body_vel"] == 3 * c["nfb"]
    assert sizes["tip_force"] == 3 * c["tips"] and sizes["obj_keypoints"] == 3 * c["m"]
    assert names[-2:] == ["wrist_target_pos", "wrist_target_rot"] and sizes["wrist_target_pos"] == 3
    for k in ("wrist_rot", "obj_rot", "goal_wrist_rot", "goal_obj_rot", "wrist_target_rot"):
        assert sizes[k] == 6
    assert FORCE_SCALE == pytest.approx(0.1)


@pytest.mark.parametrize("rows", [False, True], ids=["feature_major", "rows"])
def test_obs_matches_reference(device, rows):
    rng = np.random.default_rng(20)
    P = _obs_setup(rng)
    obs, critic = _run_obs(device, P, rows)
    policy, extra = _layout(P)
    sl_p, no = _slices(policy)
    sl_c, nc = _slices(policy + extra)
    assert obs.shape == (P["n"], no) and critic.shape == (P["n"], nc)
    ref = _obs_reference(P)
    for w in range(P["n"]):
        for name, s in sl_p.items():
            assert ref[w][name].size == s.stop - s.start, name
            np.testing.assert_allclose(obs[w, s], ref[w][name], rtol=1e-5, atol=1e-4, err_msg=f"world {w} {name}")
        for name, _ in extra:
            np.testing.assert_allclose(critic[w, sl_c[name]], ref[w][name], atol=1e-6, err_msg=f"world {w} {name}")
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(critic))


def test_obs_localisation(device):
    """One rigid transform of the whole world changes wrist_pos/wrist_rot only."""
    rng = np.random.default_rng(21)
    P = _obs_setup(rng)
    obs0, critic0 = _run_obs(device, P)
    g = Rot.random(random_state=rng)
    tg = rng.normal(scale=1.0, size=3)
    Q = dict(P)

    def tf_poses(arr7):
        arr7 = arr7.astype(np.float64)
        return f32(np.concatenate([g.apply(arr7[:, :3]) + tg, (g * Rot.from_quat(arr7[:, 3:])).as_quat()], 1))

    Q["body_q"] = tf_poses(P["body_q"])
    qd = P["body_qd"].astype(np.float64)
    Q["body_qd"] = f32(np.concatenate([g.apply(qd[:, :3]), g.apply(qd[:, 3:])], 1))
    Q["tip_force"] = f32(g.apply(P["tip_force"].reshape(-1, 3).astype(np.float64)).reshape(P["tip_force"].shape))
    Q["ref_wrist_pos"] = f32(g.apply(P["ref_wrist_pos"].astype(np.float64)) + tg)
    Q["ref_wrist_quat"] = f32((g * Rot.from_quat(P["ref_wrist_quat"].astype(np.float64))).as_quat())
    Q["ref_obj_pos"] = f32(g.apply(P["ref_obj_pos"].astype(np.float64)) + tg)
    Q["ref_obj_quat"] = f32((g * Rot.from_quat(P["ref_obj_quat"].astype(np.float64))).as_quat())
    Q["ref_keypoints"] = f32(g.apply(P["ref_keypoints"].reshape(-1, 3).astype(np.float64)).reshape(P["ref_keypoints"].shape) + tg)
    Q["wrist_target_pos"] = f32(g.apply(P["wrist_target_pos"].astype(np.float64)) + tg)
    Q["wrist_target_quat"] = f32((g * Rot.from_quat(P["wrist_target_quat"].astype(np.float64))).as_quat())
    obs1, critic1 = _run_obs(device, Q)
    policy, extra = _layout(P)
    sl, _ = _slices(policy + extra)
    for name, s in sl.items():
        if name in ("wrist_pos", "wrist_rot"):
            continue
        np.testing.assert_allclose(critic1[:, s], critic0[:, s], rtol=1e-4, atol=3e-4, err_msg=name)
    # the global wrist entries did move, as the transform says
    wq = P["body_q"][:: P["bpw"]].astype(np.float64)
    np.testing.assert_allclose(obs1[:, sl["wrist_pos"]], g.apply(wq[:, :3]) + tg, atol=1e-5)
    for w in range(P["n"]):
        np.testing.assert_allclose(obs1[w, sl["wrist_rot"]], sixd((g * Rot.from_quat(wq[w, 3:])).as_quat()), atol=1e-5)
    assert np.abs(obs1[:, sl["wrist_pos"]] - obs0[:, sl["wrist_pos"]]).max() > 1e-2


# ---------------------------------------------------------------------------------------------------------------
# 4. reward kernel
# ---------------------------------------------------------------------------------------------------------------
LAM = f32([7.0, 7.0, 20.0, 20.0, 50.0, 50.0, 20.0, 5.0])  # lam[0], lam[1] must be ignored: λ_p/λ_r are per world
THR = dict(success_op=0.03, success_h=0.04, success_or=0.05, fail_op=0.07, fail_h=0.08, fail_or=0.14)


def _reward_setup(rng, n=10, noise=None, quats=None):
    """Reference frame t = world index (one distinct frame per world); sim = reference + per-world noise."""
    d, k, m, tips = 4, 5, 3, 3
    obj_body = 4
    bpw = obj_body + 1
    cpw = 6 + d + 7
    t_count = n + 2
    sig = np.geomspace(0.002, 0.12, n) if noise is None else np.asarray(noise, dtype=np.float64)
    if quats is None:
        body_quat = rand_quats(rng, n * bpw)
    else:
        body_quat = quats[rng.integers(0, len(quats), n * bpw)]
    body_q = f32(np.concatenate([rng.normal(scale=0.3, size=(n * bpw, 3)), body_quat], 1))
    P = dict(
        n=n, d=d, bpw=bpw, cpw=cpw, obj_body=obj_body, tips=tips,
        kp_body=i32(np.r_[0, rng.integers(0, obj_body, k - 1)]),
        kp_offset=f32(rng.normal(scale=0.04, size=(k, 3))),
        obj_kp=f32(rng.normal(scale=0.04, size=(m, 3))),
        lam=LAM.copy(),
        lam_p=f32(np.where(np.arange(n) % 2 == 0, 20.0, 200.0)),
        lam_r=f32(np.where(np.arange(n) % 3 == 0, 200.0, 20.0)),
        boost=4.0, d0=0.1, **THR,
        body_q=body_q,
        joint_q=f32(rng.normal(size=n * cpw)),
        tip_contact=i32(rng.integers(0, 2, (n, tips))),
        env_frame=i32(np.arange(n)),
        obj_scale=f32(rng.uniform(0.8, 1.2, n)),
        ref_wrist_pos=f32(rng.normal(size=(t_count, 3))),
        ref_wrist_quat=rand_quats(rng, t_count),
        ref_finger_q=f32(rng.normal(size=(t_count, d))),
        ref_keypoints=f32(rng.normal(size=(t_count, k, 3))),
        ref_obj_pos=f32(rng.normal(size=(t_count, 3))),
        ref_obj_quat=rand_quats(rng, t_count),
        ref_contact=i32(rng.integers(0, 2, (t_count, tips))),
    )
    for w in range(n):  # the reference of world w's frame: its own sim state plus noise of scale sig[w]
        s = sig[w]
        bq = body_q[w * bpw : (w + 1) * bpw].astype(np.float64)
        kp = np.array([tpoint(bq[b], o) for b, o in zip(P["kp_body"], P["kp_offset"])])
        P["ref_keypoints"][w] = kp + rng.normal(scale=s, size=kp.shape)
        P["ref_wrist_pos"][w] = bq[0, :3] + rng.normal(scale=s, size=3)
        P["ref_wrist_quat"][w] = (Rot.from_rotvec(rng.normal(scale=3 * s, size=3)) * Rot.from_quat(bq[0, 3:])).as_quat()
        P["ref_obj_pos"][w] = bq[obj_body, :3] + rng.normal(scale=s, size=3)
        P["ref_obj_quat"][w] = (Rot.from_rotvec(rng.normal(scale=3 * s, size=3)) * Rot.from_quat(bq[obj_body, 3:])).as_quat()
        P["ref_finger_q"][w] = P["joint_q"][w * cpw + 6 : w * cpw + 6 + d] + rng.normal(scale=3 * s, size=d)
    return P


def _make_exact(P):
    """Reference == simulation for every world (its own frame), contacts equal."""
    n, bpw, ob, cpw, d = P["n"], P["bpw"], P["obj_body"], P["cpw"], P["d"]
    for w in range(n):
        bq = P["body_q"][w * bpw : (w + 1) * bpw].astype(np.float64)
        P["ref_keypoints"][w] = np.array([tpoint(bq[b], o) for b, o in zip(P["kp_body"], P["kp_offset"])])
        P["ref_wrist_pos"][w] = P["body_q"][w * bpw, :3]
        P["ref_wrist_quat"][w] = P["body_q"][w * bpw, 3:]
        P["ref_obj_pos"][w] = P["body_q"][w * bpw + ob, :3]
        P["ref_obj_quat"][w] = P["body_q"][w * bpw + ob, 3:]
        P["ref_finger_q"][w] = P["joint_q"][w * cpw + 6 : w * cpw + 6 + d]
        P["ref_contact"][w] = P["tip_contact"][w]
    return P


def _run_reward(device, P, error_form=0, contact_form=0):
    n = P["n"]
    outs = [
        wp.full(n, np.nan, dtype=float, device=device),
        wp.array(np.full((n, NUM_TERMS), np.nan, np.float32), dtype=float, device=device),
        wp.array(np.full((n, len(METRIC_NAMES)), np.nan, np.float32), dtype=float, device=device),
        wp.full(n, -1, dtype=int, device=device),
        wp.full(n, -1, dtype=int, device=device),
    ]
    k = len(P["kp_body"])
    m = make_struct(ModelStruct, device, num_envs=n, bodies_per_world=P["bpw"], coords_per_world=P["cpw"], num_fingers=P["d"],
                    kp_body=P["kp_body"], kp_offset=P["kp_offset"], num_tips=P["tips"], obj_body=P["obj_body"],
                    obj_scale=P["obj_scale"], reward_lambda=P["lam"], interact_boost=float(P["boost"]), interact_d0=float(P["d0"]),
                    success_op=float(P["success_op"]), success_h=float(P["success_h"]), success_or=float(P["success_or"]),
                    fail_op=float(P["fail_op"]), fail_h=float(P["fail_h"]), fail_or=float(P["fail_or"]), error_form=error_form, contact_form=contact_form)
    ref = make_struct(ReferenceStruct, device, wrist_pos=P["ref_wrist_pos"], wrist_quat=P["ref_wrist_quat"], finger_q=P["ref_finger_q"],
                      keypoints=P["ref_keypoints"], obj_pos=P["ref_obj_pos"], obj_quat=P["ref_obj_quat"], contact=P["ref_contact"])
    d = make_struct(DataStruct, device, tip_contact=P["tip_contact"], hand_contact=P.get("hand_contact"), env_frame=P["env_frame"],
                    lam_p=P["lam_p"], lam_r=P["lam_r"], kp_err=wp.empty((n, k), dtype=wp.vec3, device=device),
                    kp_dmin2=wp.empty((n, k), dtype=float, device=device), reward=outs[0], reward_terms=outs[1], metrics=outs[2],
                    frame_success=outs[3], failed=outs[4])
    sim = make_struct(PhysicsStruct, device, body_q=P["body_q"], joint_q=P["joint_q"])
    launch_reward(m, d, ref, sim, warr(P["obj_kp"], wp.vec3, device))
    r, terms, metrics, succ, fail = (a.numpy() for a in outs)
    return r.astype(np.float64), terms.astype(np.float64), metrics.astype(np.float64), succ, fail


def _reward_reference(P):
    """(reward, terms, metrics, success, failed, errors) from the reward module docstring."""
    n, bpw, ob, cpw, d = P["n"], P["bpw"], P["obj_body"], P["cpw"], P["d"]
    lam = P["lam"].astype(np.float64)
    R, T, M, S, F, E = [], [], [], [], [], []
    for w in range(n):
        t = int(P["env_frame"][w])
        s = float(P["obj_scale"][w % len(P["obj_scale"])])
        bq = P["body_q"][w * bpw : (w + 1) * bpw].astype(np.float64)
        h = np.array([tpoint(bq[b], o) for b, o in zip(P["kp_body"], P["kp_offset"])])
        hr = P["ref_keypoints"][t].astype(np.float64)
        e_p = np.mean(np.sum((h - hr) ** 2, 1))
        e_h = np.mean(np.linalg.norm(h - hr, axis=1))
        okp = P["obj_kp"].astype(np.float64) * s
        o = tpoint(bq[ob], okp)
        ref_obj = np.r_[P["ref_obj_pos"][t], P["ref_obj_quat"][t]]
        orf = tpoint(ref_obj, okp)
        dv = (o[None] - h[:, None]) - (orf[None] - hr[:, None])
        e_int = np.mean(np.sum(dv**2, -1))
        d_min = np.min(np.linalg.norm(orf[None] - hr[:, None], axis=-1))
        e_r = np.mean((P["joint_q"][w * cpw + 6 : w * cpw + 6 + d].astype(np.float64) - P["ref_finger_q"][t]) ** 2)
        e_wp = np.sum((bq[0, :3] - P["ref_wrist_pos"][t]) ** 2)
        a_w = rel_angle(P["ref_wrist_quat"][t], bq[0, 3:])
        e_op = np.sum((bq[ob, :3] - P["ref_obj_pos"][t]) ** 2)
        a_o = rel_angle(P["ref_obj_quat"][t], bq[ob, 3:])
        e_c = np.mean(P["tip_contact"][w] != P["ref_contact"][t])
        li = lam[6] * (1.0 + P["boost"] * np.clip(1.0 - d_min / P["d0"], 0.0, 1.0))
        terms = np.exp(-np.array([P["lam_p"][w] * e_p, P["lam_r"][w] * e_r, lam[2] * e_wp, lam[3] * a_w**2,
                                  lam[4] * e_op, lam[5] * a_o**2, li * e_int, lam[7] * e_c]))
        R.append(np.prod(terms))
        T.append(terms)
        M.append([math.sqrt(e_op), a_o, e_h, math.sqrt(e_wp), 1.0 - e_c])
        S.append(int(math.sqrt(e_op) < P["success_op"] and e_h < P["success_h"] and a_o < P["success_or"]))
        F.append(int(math.sqrt(e_op) > P["fail_op"] or e_h > P["fail_h"] or a_o > P["fail_or"]))
        E.append(dict(e_p=e_p, e_r=e_r, e_wp=e_wp, a_w=a_w, e_op=e_op, a_o=a_o, e_int=e_int, e_c=e_c, li=li, d_min=d_min))
    return np.array(R), np.array(T), np.array(M), np.array(S), np.array(F), E


def test_reward_hand_error_form_matches_reference(device):
    """error_form 1: RMS distances [m] for p / wp / op / interact, (1 - |q̂·q|) / 2 for wr / or; r and contact,
    the metrics, success and failure as in form 0."""
    rng = np.random.default_rng(36)
    P = _reward_setup(rng, n=16, noise=np.geomspace(0.003, 0.12, 16))
    r, terms, metrics, succ, fail = _run_reward(device, P, error_form=1)
    r0, t0, m0, s0, f0, E = _reward_reference(P)
    lam = P["lam"].astype(np.float64)
    want = []
    for w, e in enumerate(E):
        def qerr(a):
            return 0.5 * (1.0 - math.cos(0.5 * a))
        want.append(np.exp(-np.array([P["lam_p"][w] * math.sqrt(e["e_p"]), P["lam_r"][w] * e["e_r"], lam[2] * math.sqrt(e["e_wp"]),
                                      lam[3] * qerr(e["a_w"]), lam[4] * math.sqrt(e["e_op"]), lam[5] * qerr(e["a_o"]),
                                      e["li"] * math.sqrt(e["e_int"]), lam[7] * e["e_c"]])))
    want = np.array(want)
    np.testing.assert_allclose(terms, want, rtol=5e-4, atol=1e-6)
    np.testing.assert_allclose(r, np.prod(want, axis=1), rtol=1e-3, atol=1e-7)
    np.testing.assert_allclose(metrics, m0, rtol=1e-4, atol=2e-5)
    np.testing.assert_array_equal(succ, s0)
    np.testing.assert_array_equal(fail, f0)
    # the forms differ where the errors are small: a cm-scale position error is visible only in form 1
    small = np.array([math.sqrt(e["e_p"]) for e in E]) < 0.02
    assert small.any() and np.all(want[small, 0] < t0[small, 0])


def test_reward_hand_contact_form(device):
    """contact_form 1: e_contact = 1 where "the hand touches the object" differs from "some tip is labelled in
    contact", else 0 (whatever the single tips do); the contact_acc metric stays per tip."""
    rng = np.random.default_rng(37)
    n = 8
    P = _make_exact(_reward_setup(rng, n=n, quats=NICE_QUATS))
    tips = P["tips"]
    labels = np.zeros((n, tips), np.int32)
    labels[[1, 3, 5, 7], 0] = 1  # worlds 1, 3, 5, 7: a tip labelled in contact
    labels[7, :] = 1
    P["ref_contact"][:n] = labels
    P["hand_contact"] = i32([0, 0, 1, 1, 0, 1, 1, 0])
    P["tip_contact"][:] = 0
    P["tip_contact"][3, 1] = 1  # hand touches with another tip than labelled: frame-wise agreement
    r, terms, metrics, _, _ = _run_reward(device, P, contact_form=1)
    labelled = labels.any(1)
    want = np.where(P["hand_contact"].astype(bool) != labelled, math.exp(-P["lam"][7]), 1.0)
    np.testing.assert_allclose(terms[:, 7], want, rtol=1e-5)
    np.testing.assert_allclose(metrics[:, 4], 1.0 - np.mean(P["tip_contact"] != labels, axis=1), atol=1e-6)
    assert want[3] == 1.0 and metrics[3, 4] < 1.0  # the per-tip view disagrees where the frame-wise one agrees
    with pytest.raises(ValueError, match="hand_contact"):
        del P["hand_contact"]
        _run_reward(device, P, contact_form=1)


def test_reward_names():
    assert TERM_NAMES == ("p", "r", "wp", "wr", "op", "or", "interact", "contact") and NUM_TERMS == 8
    assert METRIC_NAMES == ("e_op", "e_or", "e_h", "e_wp", "contact_acc")


def test_reward_matches_reference(device):
    rng = np.random.default_rng(30)
    P = _reward_setup(rng, n=16, noise=np.geomspace(0.003, 0.12, 16))
    r, terms, metrics, succ, fail = _run_reward(device, P)
    r_ref, t_ref, m_ref, s_ref, f_ref, _ = _reward_reference(P)
    np.testing.assert_allclose(terms, t_ref, rtol=2e-4, atol=1e-6)
    np.testing.assert_allclose(r, r_ref, rtol=5e-4, atol=1e-7)
    np.testing.assert_allclose(r, np.prod(terms, axis=1), rtol=1e-5, atol=1e-9)  # total = product of the terms
    np.testing.assert_allclose(metrics, m_ref, rtol=1e-4, atol=2e-5)
    np.testing.assert_array_equal(succ, s_ref)
    np.testing.assert_array_equal(fail, f_ref)
    assert 0 < s_ref.sum() < P["n"] and 0 < f_ref.sum() < P["n"]  # both outcomes exercised
    only_rot = (m_ref[:, 0] < P["success_op"]) & (m_ref[:, 2] < P["success_h"]) & (m_ref[:, 1] >= P["success_or"])
    assert only_rot.any() and np.all(succ[only_rot] == 0)  # the orientation threshold alone fails a frame
    rot_fail = (m_ref[:, 0] <= P["fail_op"]) & (m_ref[:, 2] <= P["fail_h"]) & (m_ref[:, 1] > P["fail_or"])
    assert rot_fail.any() and np.all(fail[rot_fail] == 1)  # and the rotation failure threshold alone ends an episode
    assert np.all((terms > 0) & (terms <= 1))


def test_reward_perfect_tracking_exact_quaternions(device):
    """sim == reference, contacts equal: every term and the reward are 1 (poses with bit-exact q^-1 q)."""
    rng = np.random.default_rng(31)
    P = _make_exact(_reward_setup(rng, n=12, quats=NICE_QUATS))
    r, terms, metrics, succ, fail = _run_reward(device, P)
    np.testing.assert_allclose(terms, 1.0, atol=1e-6)
    np.testing.assert_allclose(r, 1.0, atol=1e-6)
    np.testing.assert_allclose(metrics[:, :4], 0.0, atol=1e-6)
    np.testing.assert_array_equal(metrics[:, 4], 1.0)  # every tip's contact matches its label
    assert np.all(succ == 1) and np.all(fail == 0)


def test_reward_perfect_tracking_generic_quaternions(device):
    """Same with generic float32 unit quaternions (what the simulator produces): still exactly 1 within 1e-6."""
    rng = np.random.default_rng(32)
    P = _make_exact(_reward_setup(rng, n=32))
    r, terms, metrics, succ, fail = _run_reward(device, P)
    assert np.all(succ == 1) and np.all(fail == 0)
    assert np.abs(metrics[:, [0, 2, 3]]).max() < 1e-6
    worst = TERM_NAMES[np.unravel_index(terms.argmin(), terms.shape)[1]]
    assert np.abs(r - 1.0).max() < 1e-6 and np.abs(terms - 1.0).max() < 1e-6, (
        f"perfect tracking: min reward {r.min():.7f}, worst term r_{worst} = {terms.min():.7f}, "
        f"max E_or {metrics[:, 1].max():.3g} rad"
    )
    assert metrics[:, 1].max() < 1e-5


def test_reward_each_error_alone(device):
    """Starting from perfect tracking, one error at a time lowers its own term as exp(-λ e). The interaction term is
    by definition coupled to the hand-keypoint and object errors (e_int = |(o - h) - (o_ref - h_ref)|²); where it
    moves, it is checked against its exact value; every other term stays 1."""
    rng = np.random.default_rng(33)
    n = 8
    P = _make_exact(_reward_setup(rng, n=n, quats=NICE_QUATS))
    lam = P["lam"].astype(np.float64)
    cpw, d = P["cpw"], P["d"]
    P["lam_p"][:] = 20.0
    P["lam_r"][:] = 20.0
    expect = {}  # world -> {term index: expected value}
    # w1: finger angles
    dq = np.array([0.1, -0.2, 0.05, 0.15])
    P["joint_q"][1 * cpw + 6 : 1 * cpw + 6 + d] = P["ref_finger_q"][1] + dq
    e_r = np.mean((P["joint_q"][cpw + 6 : cpw + 6 + d].astype(np.float64) - P["ref_finger_q"][1]) ** 2)
    expect[1] = {1: math.exp(-20.0 * e_r)}
    # w2: wrist position
    P["ref_wrist_pos"][2] += f32([0.03, -0.02, 0.01])
    e = np.sum((P["body_q"][2 * P["bpw"], :3].astype(np.float64) - P["ref_wrist_pos"][2]) ** 2)
    expect[2] = {2: math.exp(-lam[2] * e)}
    # w3: wrist rotation (0.1 rad)
    P["ref_wrist_quat"][3] = (Rot.from_rotvec([0.0, 0.1, 0.0]) * Rot.from_quat(P["ref_wrist_quat"][3])).as_quat()
    a = rel_angle(P["ref_wrist_quat"][3], P["body_q"][3 * P["bpw"], 3:])
    expect[3] = {3: math.exp(-lam[3] * a * a)}
    # w4: one fingertip contact differs
    P["tip_contact"][4, 1] = 1 - P["tip_contact"][4, 1]
    expect[4] = {7: math.exp(-lam[7] / P["tips"])}
    # w5: object rotation (0.08 rad) -> r_or, and the object keypoints move (interaction)
    P["ref_obj_quat"][5] = (Rot.from_rotvec([0.08, 0.0, 0.0]) * Rot.from_quat(P["ref_obj_quat"][5])).as_quat()
    # w6: object position -> r_op and interaction with e_int = |δ|²
    P["ref_obj_pos"][6] += f32([0.02, 0.01, -0.03])
    # w7: hand keypoints -> r_p and interaction with e_int = e_p (object exact)
    P["ref_keypoints"][7] += f32(rng.normal(scale=0.02, size=P["ref_keypoints"][7].shape))
    _, _, _, _, _, E = _reward_reference(P)
    expect[5] = {5: math.exp(-lam[5] * E[5]["a_o"] ** 2), 6: math.exp(-E[5]["li"] * E[5]["e_int"])}
    e_op = np.sum((P["body_q"][6 * P["bpw"] + P["obj_body"], :3].astype(np.float64) - P["ref_obj_pos"][6]) ** 2)
    expect[6] = {4: math.exp(-lam[4] * e_op), 6: math.exp(-E[6]["li"] * e_op)}
    bq = P["body_q"][7 * P["bpw"] : 8 * P["bpw"]].astype(np.float64)
    h = np.array([tpoint(bq[b], o) for b, o in zip(P["kp_body"], P["kp_offset"])])
    e_p = np.mean(np.sum((h - P["ref_keypoints"][7]) ** 2, 1))
    expect[7] = {0: math.exp(-20.0 * e_p), 6: math.exp(-E[7]["li"] * e_p)}
    assert abs(E[5]["a_o"] - 0.08) < 1e-5 and abs(a - 0.1) < 1e-5
    r, terms, _, _, _ = _run_reward(device, P)
    np.testing.assert_allclose(terms[0], 1.0, atol=1e-6)
    for w, ex in expect.items():
        for j in range(NUM_TERMS):
            want = ex.get(j, 1.0)
            assert j == 6 or want == 1.0 or want < 0.999  # the imposed error is visible in its own term
            np.testing.assert_allclose(terms[w, j], want, rtol=2e-4, atol=1e-6, err_msg=f"world {w} term {TERM_NAMES[j]}")
        np.testing.assert_allclose(r[w], np.prod(list(ex.values())), rtol=3e-4)


def test_reward_interact_boost(device):
    """λ_interact · (1 + boost · clamp(1 - d/d0, 0, 1)), d = closest reference hand-object keypoint pair: the same
    interaction error is punished harder as the reference hand gets closer to the object."""
    rng = np.random.default_rng(34)
    dist = np.array([0.0, 0.01, 0.03, 0.05, 0.08, 0.1, 0.15, 0.4])
    n = len(dist)
    P = _reward_setup(rng, n=n, quats=NICE_QUATS)
    P["kp_body"] = i32([0])
    P["kp_offset"] = f32([[0.0, 0.0, 0.0]])
    P["obj_kp"] = f32([[0.0, 0.0, 0.0]])
    P["obj_scale"][:] = 1.0
    P = _make_exact(P)
    ob, bpw = P["obj_body"], P["bpw"]
    delta = f32([0.0, 0.0, 0.04])
    for w in range(n):  # reference object at distance d from the (only) reference keypoint = wrist origin
        P["ref_obj_pos"][w] = P["ref_keypoints"][w, 0] + f32([dist[w], 0.0, 0.0])
        P["body_q"][w * bpw + ob, :3] = P["ref_obj_pos"][w] + delta  # sim object off by δ: e_int = |δ|²
    r, terms, _, _, _ = _run_reward(device, P)
    e_int = float(np.sum(delta.astype(np.float64) ** 2))
    lam_eff = -np.log(terms[:, 6]) / e_int
    lam_exp = P["lam"][6] * (1.0 + P["boost"] * np.clip(1.0 - dist / P["d0"], 0.0, 1.0))
    np.testing.assert_allclose(lam_eff, lam_exp, rtol=2e-3)
    assert np.all(np.diff(lam_eff) <= 1e-3)  # rises as d shrinks
    assert lam_eff[0] == pytest.approx(P["lam"][6] * (1 + P["boost"]), rel=2e-3)
    np.testing.assert_allclose(lam_eff[dist >= P["d0"]], P["lam"][6], rtol=2e-3)


def test_reward_per_world_lambdas(device):
    """λ_p / λ_r come from the per-world arrays (regrasp clips use 200), not from lam[0] / lam[1]."""
    rng = np.random.default_rng(35)
    n = 4
    P = _make_exact(_reward_setup(rng, n=n, quats=NICE_QUATS))
    # the same body poses and errors in every world: copy world 0's state and reference frame
    for w in range(1, n):
        P["body_q"][w * P["bpw"] : (w + 1) * P["bpw"]] = P["body_q"][: P["bpw"]]
        P["joint_q"][w * P["cpw"] : (w + 1) * P["cpw"]] = P["joint_q"][: P["cpw"]]
        P["tip_contact"][w] = P["tip_contact"][0]
    P["env_frame"][:] = 0
    P["obj_scale"][:] = 1.0
    P = _make_exact(P)
    P["ref_keypoints"][0] += f32(rng.normal(scale=0.01, size=P["ref_keypoints"][0].shape))
    P["ref_finger_q"][0] += f32(rng.normal(scale=0.05, size=P["d"]))
    P["lam_p"] = f32([20.0, 200.0, 20.0, 200.0])
    P["lam_r"] = f32([20.0, 20.0, 200.0, 200.0])
    _, terms, _, _, _ = _run_reward(device, P)
    _, t_ref, _, _, _, E = _reward_reference(P)
    np.testing.assert_allclose(terms, t_ref, rtol=2e-4, atol=1e-7)
    np.testing.assert_allclose(terms[:, 0], np.exp(-P["lam_p"] * E[0]["e_p"]), rtol=2e-4)
    np.testing.assert_allclose(terms[:, 1], np.exp(-P["lam_r"] * E[0]["e_r"]), rtol=2e-4)
    np.testing.assert_allclose(terms[1, 0], terms[0, 0] ** 10, rtol=1e-3)
    np.testing.assert_allclose(terms[2, 1], terms[0, 1] ** 10, rtol=1e-3)
    np.testing.assert_allclose(terms[:, 2:], terms[0:1, 2:].repeat(n, 0), rtol=1e-6)


# ---------------------------------------------------------------------------------------------------------------
# 5. contacts kernel
# ---------------------------------------------------------------------------------------------------------------
def _contact_model(n_worlds=3, tips=3):
    """Shape 0: ground (world -1); per world: palm, tip 0..tips-1, two object shapes."""
    role, tip, world, idx = [0], [-1], [-1], {}
    for w in range(n_worlds):
        idx[(w, "palm")] = len(role)
        role.append(1), tip.append(-1), world.append(w)
        for f in range(tips):
            idx[(w, f)] = len(role)
            role.append(1), tip.append(f), world.append(w)
        for k in range(2):
            idx[(w, f"obj{k}")] = len(role)
            role.append(2), tip.append(-1), world.append(w)
    return i32(role), i32(tip), i32(world), idx


def _run_contacts(device, role, tip, world, thr, count, s0, s1, force, n_worlds, tips):
    tf = wp.zeros((n_worlds, tips), dtype=wp.vec3, device=device)
    tc = wp.zeros((n_worlds, tips), dtype=int, device=device)
    hc = wp.zeros(n_worlds, dtype=int, device=device)
    m = make_struct(ModelStruct, device, shape_tip=tip, shape_role=role, shape_world=world, contact_force_threshold=float(thr))
    rows = [warr([count], int, device), warr(s0, int, device), warr(s1, int, device), warr(force, wp.spatial_vector, device)]
    d = make_struct(DataStruct, tip_force=tf, tip_contact=tc, hand_contact=hc)
    wp.launch(fingertip_contacts_kernel, dim=len(s0), inputs=[m, *rows, d], device=device)
    return tf.numpy().astype(np.float64), tc.numpy(), hc.numpy()


def test_contacts_hand_crafted(device):
    role, tip, world, idx = _contact_model()
    thr = 0.05
    rows = [
        # world 0, tip 1: (tip, object) adds +f; (object, tip) is the force on the object -> flipped
        (idx[(0, 1)], idx[(0, "obj0")], [1.0, 2.0, 3.0]),
        (idx[(0, "obj1")], idx[(0, 1)], [0.5, -1.0, 4.0]),
        # world 0, tip 2 below the threshold (ignored entirely)
        (idx[(0, 2)], idx[(0, "obj0")], [0.01, 0.02, 0.0]),
        # world 1: palm on object (hand contact, no tip), tip 0 on the ground and on the palm (ignored)
        (idx[(1, "palm")], idx[(1, "obj0")], [0.0, 0.0, 2.0]),
        (idx[(1, 0)], 0, [0.0, 0.0, 9.0]),
        (0, idx[(1, 0)], [0.0, 0.0, 9.0]),
        (idx[(1, 0)], idx[(1, "palm")], [0.0, 9.0, 0.0]),
        # world 2: object on the ground, a below-threshold palm contact, invalid shapes: nothing
        (idx[(2, "obj0")], 0, [0.0, 0.0, 9.0]),
        (idx[(2, "obj1")], idx[(2, "palm")], [0.0, 0.03, 0.0]),
        (-1, idx[(2, 0)], [5.0, 0.0, 0.0]),
        (idx[(2, 0)], -1, [5.0, 0.0, 0.0]),
        # beyond contact_count: ignored
        (idx[(2, 0)], idx[(2, "obj0")], [7.0, 7.0, 7.0]),
        (idx[(0, 0)], idx[(0, "obj0")], [7.0, 7.0, 7.0]),
    ]
    count = len(rows) - 2
    rng = np.random.default_rng(40)
    s0 = [r[0] for r in rows]
    s1 = [r[1] for r in rows]
    force = np.concatenate([np.array([r[2] for r in rows]), rng.normal(size=(len(rows), 3))], 1)  # torque ignored
    tf, tc, hc = _run_contacts(device, role, tip, world, thr, count, s0, s1, force, 3, 3)
    expect_f = np.zeros((3, 3, 3))
    expect_f[0, 1] = np.array([1.0, 2.0, 3.0]) - np.array([0.5, -1.0, 4.0])
    np.testing.assert_allclose(tf, expect_f, atol=1e-6)
    np.testing.assert_array_equal(tc, [[0, 1, 0], [0, 0, 0], [0, 0, 0]])
    np.testing.assert_array_equal(hc, [1, 1, 0])



def test_contacts_skip_nonfinite_forces(device):
    """A blowing-up world's NaN/inf contact rows never reach tip_force (and so the observations)."""
    role, tip, world, idx = _contact_model()
    rows = [
        (idx[(0, 1)], idx[(0, "obj0")], [np.nan, 0.0, 1.0]),
        (idx[(0, 1)], idx[(0, "obj1")], [1.0, 2.0, 3.0]),
        (idx[(1, 0)], idx[(1, "obj0")], [np.inf, 0.0, 0.0]),
        (idx[(2, "obj0")], idx[(2, 2)], [0.0, -np.inf, 0.0]),
    ]
    force = np.concatenate([np.array([r[2] for r in rows]), np.zeros((len(rows), 3))], 1)
    tf, tc, hc = _run_contacts(device, role, tip, world, 0.05, len(rows), [r[0] for r in rows], [r[1] for r in rows], force, 3, 3)
    assert np.all(np.isfinite(tf))
    expect_f = np.zeros((3, 3, 3))
    expect_f[0, 1] = [1.0, 2.0, 3.0]
    np.testing.assert_allclose(tf, expect_f, atol=1e-6)
    np.testing.assert_array_equal(tc, [[0, 1, 0], [0, 0, 0], [0, 0, 0]])
    np.testing.assert_array_equal(hc, [1, 0, 0])

def test_contacts_random_rows(device):
    rng = np.random.default_rng(41)
    nw, tips = 4, 3
    role, tip, world, idx = _contact_model(nw, tips)
    thr = 0.05
    nrows, count = 300, 240
    s0, s1, forces = [], [], []
    hand = lambda w: idx[(w, "palm")] if rng.random() < 0.3 else idx[(w, int(rng.integers(0, tips)))]  # noqa: E731
    obj = lambda w: idx[(w, f"obj{rng.integers(0, 2)}")]  # noqa: E731
    for _ in range(nrows):
        w = int(rng.integers(0, nw))
        kind = rng.integers(0, 6)
        a, b = [(hand(w), obj(w)), (obj(w), hand(w)), (hand(w), 0), (obj(w), 0), (hand(w), hand(w)), (-1, obj(w))][kind]
        if kind in (2, 3, 4) and rng.random() < 0.5:  # kinds 0 / 1 already cover both hand-object orders
            a, b = b, a
        s0.append(a), s1.append(b)
        mag = rng.uniform(0.0, 0.1) if rng.random() < 0.3 else rng.uniform(0.1, 5.0)
        v = rng.normal(size=3)
        forces.append(np.r_[v / np.linalg.norm(v) * mag, rng.normal(size=3)])
    forces = f32(forces)
    tf, tc, hc = _run_contacts(device, role, tip, world, thr, count, s0, s1, forces, nw, tips)
    # reference: the module docstring, row by row
    ef, ec, eh = np.zeros((nw, tips, 3)), np.zeros((nw, tips), int), np.zeros(nw, int)
    used = 0
    for c in range(count):
        a, b = s0[c], s1[c]
        if a < 0 or b < 0:
            continue
        if role[a] == 1 and role[b] == 2:
            h, f = a, forces[c, :3].astype(np.float64)  # force on shape0 = on the hand
        elif role[a] == 2 and role[b] == 1:
            h, f = b, -forces[c, :3].astype(np.float64)  # force on the object: flip for the hand
        else:
            continue
        if np.linalg.norm(f) < thr:
            continue
        w = world[h]
        eh[w] = 1
        if tip[h] >= 0:
            ef[w, tip[h]] += f
            ec[w, tip[h]] = 1
            used += 1
    assert used > 20
    np.testing.assert_allclose(tf, ef, atol=2e-5)
    np.testing.assert_array_equal(tc, ec)
    np.testing.assert_array_equal(hc, eh)


def test_count_overflow(device):
    ov = i32([0, 1, 0, 3, -2, 0, 0, 7, 0, 1])
    count = wp.array(i32([0]), dtype=int, device=device)
    bits = wp.zeros(32, dtype=int, device=device)
    wp.launch(count_overflow_kernel, dim=len(ov), inputs=[warr(ov, wp.int32, device)], outputs=[count, bits], device=device)
    assert count.numpy()[0] == 5
    expect = np.array([sum((int(v) >> b) & 1 for v in ov) for b in range(32)])  # -2: every bit but bit 0
    np.testing.assert_array_equal(bits.numpy(), expect)
    assert expect[0] == 4 and expect[1] == 3 and expect[31] == 1
    wp.launch(count_overflow_kernel, dim=len(ov), inputs=[warr(ov, wp.int32, device)], outputs=[count, bits], device=device)
    assert count.numpy()[0] == 10  # accumulates across calls (world-steps)
    np.testing.assert_array_equal(bits.numpy(), 2 * expect)
    wp.launch(count_overflow_kernel, dim=4, inputs=[warr(np.zeros(4), wp.int32, device)], outputs=[count, bits], device=device)
    assert count.numpy()[0] == 10


def test_overflow_bit_names():
    from hot_warp.env import overflow_bit_names

    names = overflow_bit_names()
    assert names[0] == "nefc" and names[16] == "contact_pipeline" and names[17] == "solver_nconmax"
    assert "iterations" in names.values()


# ---------------------------------------------------------------------------------------------------------------
# 6. reset kernels
# ---------------------------------------------------------------------------------------------------------------
CLIP_START = i32([0, 10, 25, 31])
CLIP_LEN = i32([10, 15, 6, 20])
AMP = dict(amp_dof=math.pi / 8, amp_dof_vel=0.1, amp_obj_vel=0.02, amp_obj_rot=0.02, amp_obj_pos_free=0.02, amp_obj_pos_contact=0.003)


def _reset_setup(rng, n, d=4, tips=3, wide_limits=False):
    t = int(CLIP_START[-1] + CLIP_LEN[-1])
    lower = f32(rng.uniform(-1.0, -0.3, d))
    upper = f32(lower + rng.uniform(0.6, 1.5, d))
    if wide_limits:
        lower, upper = f32(np.full(d, -10.0)), f32(np.full(d, 10.0))
    contact = i32(rng.integers(0, 2, (t, tips)))
    contact[rng.random(t) < 0.4] = 0  # frames with no contact at all
    P = dict(
        n=n, d=d, tips=tips, cpw=6 + d + 7, dpw=6 + d + 6, lower=lower, upper=upper, episode_len=8, fps=30.0, seed=7,
        clip_cdf=f32(np.cumsum([0.1, 0.2, 0.3, 0.4])),
        clip_start=CLIP_START, clip_len=CLIP_LEN,
        clip_lam_p=f32([20.0, 200.0, 20.0, 20.0]), clip_lam_r=f32([20.0, 200.0, 25.0, 20.0]),
        clip_perturb_prob=f32([1.0, 1.0, 1.0, 1.0]), perturb_scale=f32([0.0]), **AMP,
        force_clip=i32(np.full(n, -1)), force_frame=i32(np.full(n, -1)),
        mask=i32(np.ones(n)), step_counter=i32([3]),
        ref_wrist_pos=f32(rng.normal(size=(t, 3))),
        ref_wrist_quat=f32(Rot.from_euler("XYZ", np.stack([rng.uniform(-3, 3, t), rng.uniform(-1.2, 1.2, t), rng.uniform(-3, 3, t)], 1)).as_quat()),
        ref_finger_q=f32(rng.uniform(-1.5, 1.5, (t, d))),
        ref_obj_pos=f32(rng.normal(size=(t, 3))),
        ref_obj_quat=rand_quats(rng, t),
        ref_contact=contact,
    )
    return P


RESET_OUT = ("joint_q", "joint_qd", "wrist_target_pos", "wrist_target_quat", "env_clip", "env_frame", "env_first",
             "env_last", "env_step", "env_phase", "lam_p", "lam_r")


def _reset_sentinels(P):
    n = P["n"]
    return dict(
        joint_q=f32(np.full(n * P["cpw"], 123.0)), joint_qd=f32(np.full(n * P["dpw"], -77.0)),
        wrist_target_pos=f32(np.full((n, 3), 55.0)), wrist_target_quat=f32(np.tile([0.5, 0.5, 0.5, 0.5], (n, 1))),
        env_clip=i32(np.full(n, -5)), env_frame=i32(np.full(n, -5)), env_first=i32(np.full(n, -5)),
        env_last=i32(np.full(n, -5)), env_step=i32(np.full(n, 99)), env_phase=f32(np.full(n, 0.77)),
        lam_p=f32(np.full(n, -1.0)), lam_r=f32(np.full(n, -1.0)),
    )


def _run_reset(device, P):
    S = _reset_sentinels(P)
    types = dict(joint_q=float, joint_qd=float, wrist_target_pos=wp.vec3, wrist_target_quat=wp.quat, env_clip=int,
                 env_frame=int, env_first=int, env_last=int, env_step=int, env_phase=float, lam_p=float, lam_r=float)
    outs = [warr(S[k], types[k], device) for k in RESET_OUT]
    out = dict(zip(RESET_OUT, outs))
    m = make_struct(ModelStruct, device, coords_per_world=P["cpw"], dofs_per_world=P["dpw"], num_fingers=P["d"], num_tips=P["tips"],
                    finger_lower=P["lower"], finger_upper=P["upper"], episode_length=int(P["episode_len"]), fps=float(P["fps"]),
                    seed=int(P["seed"]), clip_lam_p=P["clip_lam_p"], clip_lam_r=P["clip_lam_r"], clip_perturb_prob=P["clip_perturb_prob"],
                    clip_wrist_amp_pos=P.get("clip_wrist_amp_pos", np.zeros(4)), clip_wrist_amp_rot=P.get("clip_wrist_amp_rot", np.zeros(4)),
                    amp_dof=float(P["amp_dof"]), amp_dof_vel=float(P["amp_dof_vel"]), amp_obj_vel=float(P["amp_obj_vel"]),
                    amp_obj_rot=float(P["amp_obj_rot"]), amp_obj_pos_free=float(P["amp_obj_pos_free"]),
                    amp_obj_pos_contact=float(P["amp_obj_pos_contact"]), obj_scale=P.get("obj_scale", f32([1.0])),
                    substeps=int(P.get("substeps", 1)))
    ref = make_struct(ReferenceStruct, device, wrist_pos=P["ref_wrist_pos"], wrist_quat=P["ref_wrist_quat"], finger_q=P["ref_finger_q"],
                      obj_pos=P["ref_obj_pos"], obj_quat=P["ref_obj_quat"], contact=P["ref_contact"], clip_start=P["clip_start"],
                      clip_len=P["clip_len"])
    d = make_struct(DataStruct, device, perturb_scale=P["perturb_scale"], force_clip=P["force_clip"], force_frame=P["force_frame"],
                    step_counter=P["step_counter"], **{k: a for k, a in out.items() if k not in ("joint_q", "joint_qd")})
    sim = make_struct(PhysicsStruct, joint_q=out["joint_q"], joint_qd=out["joint_qd"])
    mask = warr(P["mask"], int, device)
    support = warr(P.get("obj_support", np.zeros((0, 4))), wp.vec4, device)
    wp.launch(reset_worlds_kernel, dim=P["n"], inputs=[m, warr(P["clip_cdf"], float, device), support, ref, mask, sim, d], device=device)
    # the unperturbed worlds' fingers: (world, finger), after the per-world kernel has written the clip and frame
    wp.launch(reset_fingers_kernel, dim=(P["n"], P["d"]), inputs=[m, ref, mask, sim, d], device=device)
    return {k: a.numpy() for k, a in zip(RESET_OUT, outs)}, S


def _reset_views(P, out):
    """Per-world slices of the flat joint arrays: wrist (6), fingers (D), object (7 coords / 6 DoF)."""
    n, d, cpw, dpw = P["n"], P["d"], P["cpw"], P["dpw"]
    q = out["joint_q"].reshape(n, cpw).astype(np.float64)
    qd = out["joint_qd"].reshape(n, dpw).astype(np.float64)
    return q[:, :6], q[:, 6 : 6 + d], q[:, 6 + d :], qd[:, :6], qd[:, 6 : 6 + d], qd[:, 6 + d :]


def _fd_angvel(q_next, q, fps):
    """World-frame angular velocity [rad/s] taking orientation q to q_next in one frame."""
    return (Rot.from_quat(np.asarray(q_next, np.float64)) * Rot.from_quat(np.asarray(q, np.float64)).inv()).as_rotvec() * fps


def _fd_euler_rate(q_next, q, fps):
    """Rates of the wrist D6's intrinsic X-Y-Z angles, a and c unwrapped next to the current angles."""
    e0 = Rot.from_quat(np.asarray(q, np.float64)).as_euler("XYZ")
    e1 = Rot.from_quat(np.asarray(q_next, np.float64)).as_euler("XYZ")
    d = e1 - e0
    d[[0, 2]] = (d[[0, 2]] + np.pi) % (2 * np.pi) - np.pi
    return d * fps


def _ref_obj_velocity(P, fr, start, length, substeps=1):
    """The reset's object start velocity (kernels/reset.py): the reference's to second order, less a·h/2 on a flight
    frame (no reference contact, |a| below FREE_FLIGHT_MAX_ACCEL)."""
    p, fps = P["ref_obj_pos"].astype(np.float64), float(P["fps"])
    last = start + length - 1
    if fr > start:
        v, a = (p[fr + 1] - p[fr - 1]) * fps / 2, (p[fr + 1] - 2 * p[fr] + p[fr - 1]) * fps**2
    elif fr + 2 <= last:
        v, a = (4 * p[fr + 1] - 3 * p[fr] - p[fr + 2]) * fps / 2, (p[fr] - 2 * p[fr + 1] + p[fr + 2]) * fps**2
    else:
        v, a = (p[fr + 1] - p[fr]) * fps, np.zeros(3)
    if not np.any(P["ref_contact"][fr]) and np.linalg.norm(a) < 20.0:
        v = v - a * 0.5 / (fps * substeps)
    return v


def _check_reset_exact(P, out, worlds, clip, frame_in_clip):
    """Masked worlds hold the reference frame exactly (no noise)."""
    wq, fq, oq, wqd, fqd, oqd = _reset_views(P, out)
    for w, c, f0 in zip(worlds, clip, frame_in_clip):
        start, length = int(P["clip_start"][c]), int(P["clip_len"][c])
        fr = start + f0
        nx = min(fr + 1, start + length - 1)
        assert out["env_clip"][w] == c and out["env_frame"][w] == fr and out["env_first"][w] == fr
        assert out["env_last"][w] == min(fr + P["episode_len"], start + length - 1)
        assert out["env_step"][w] == 0 and out["env_phase"][w] == 0.0
        assert out["lam_p"][w] == P["clip_lam_p"][c] and out["lam_r"][w] == P["clip_lam_r"][c]
        np.testing.assert_allclose(wq[w, :3], P["ref_wrist_pos"][fr], atol=0)
        np.testing.assert_allclose(rot_xyz(wq[w, 3:6]), Rot.from_quat(P["ref_wrist_quat"][fr]).as_matrix(), atol=3e-5)
        np.testing.assert_allclose(wq[w, 3:6], Rot.from_quat(P["ref_wrist_quat"][fr].astype(np.float64)).as_euler("XYZ"), atol=2e-4)
        np.testing.assert_allclose(wqd[w, :3], (P["ref_wrist_pos"][nx].astype(np.float64) - P["ref_wrist_pos"][fr]) * P["fps"], rtol=1e-5, atol=1e-4)
        np.testing.assert_allclose(wqd[w, 3:], _fd_euler_rate(P["ref_wrist_quat"][nx], P["ref_wrist_quat"][fr], P["fps"]), rtol=2e-3, atol=2e-2)
        np.testing.assert_allclose(fq[w], np.clip(P["ref_finger_q"][fr], P["lower"], P["upper"]), atol=0)
        np.testing.assert_array_equal(fqd[w], 0.0)
        np.testing.assert_allclose(oq[w, :3], P["ref_obj_pos"][fr], atol=0)
        assert same_rotation(oq[w, 3:], P["ref_obj_quat"][fr], atol=1e-6)[0]
        np.testing.assert_allclose(oqd[w, :3], _ref_obj_velocity(P, fr, start, length), rtol=1e-5, atol=1e-4)
        np.testing.assert_allclose(oqd[w, 3:], _fd_angvel(P["ref_obj_quat"][nx], P["ref_obj_quat"][fr], P["fps"]), rtol=2e-3, atol=2e-2)
        np.testing.assert_allclose(out["wrist_target_pos"][w], P["ref_wrist_pos"][fr], atol=0)
        assert same_rotation(out["wrist_target_quat"][w], P["ref_wrist_quat"][fr], atol=1e-6)[0]


def _check_unmasked(P, out, S, worlds):
    n = P["n"]
    for k in RESET_OUT:
        a, s = out[k], S[k]
        per = a.reshape(n, -1)
        np.testing.assert_array_equal(per[worlds], s.reshape(n, -1)[worlds], err_msg=k)


@pytest.mark.parametrize("perturb", ["scale0", "prob0"])
def test_reset_forced_masked_no_noise(device, perturb):
    rng = np.random.default_rng(50)
    n = 10
    P = _reset_setup(rng, n)
    if perturb == "scale0":
        P["perturb_scale"] = f32([0.0])  # probability 1 but scale 0: no noise
    else:
        P["perturb_scale"], P["clip_perturb_prob"] = f32([1.0]), f32([0.0, 0.0, 0.0, 0.0])
    P["mask"] = i32([1, 0, 1, 1, 0, 1, 1, 1, 0, 1])
    P["force_clip"] = i32([0, 1, 1, 2, 3, 3, 3, 0, 2, 1])
    # in-clip frames: the first, a middle one, past the clip end (clamped to len-2), the last valid start
    P["force_frame"] = i32([0, 4, 3, 100, 2, 18, 5, 8, 0, 13])
    P["ref_finger_q"][:] = f32(rng.uniform(-2.0, 2.0, P["ref_finger_q"].shape))  # beyond the limits: clamped
    out, S = _run_reset(device, P)
    worlds = np.nonzero(P["mask"])[0]
    clip = P["force_clip"][worlds]
    f0 = np.minimum(P["force_frame"][worlds], P["clip_len"][clip] - 2)
    _check_reset_exact(P, out, worlds, clip, f0)
    _check_unmasked(P, out, S, np.nonzero(P["mask"] == 0)[0])
    # the episode window both ends by episode_len (world 0) and by the clip end (world 3 / 5)
    assert out["env_last"][0] == out["env_frame"][0] + P["episode_len"]
    assert out["env_last"][3] == P["clip_start"][2] + P["clip_len"][2] - 1
    assert out["env_last"][5] == P["clip_start"][3] + P["clip_len"][3] - 1


def _noise_run(device, n, scale, prob, seed=51):
    rng = np.random.default_rng(seed)
    P = _reset_setup(rng, n, wide_limits=True)
    P["perturb_scale"] = f32([scale])
    P["clip_perturb_prob"] = f32([prob] * 4)
    P["force_clip"] = i32(rng.integers(0, 4, n))
    P["force_frame"] = i32(rng.integers(0, 30, n))
    out, _ = _run_reset(device, P)
    frames = out["env_frame"].astype(int)
    return P, out, frames


def test_reset_starts_a_flight_on_the_reference_parabola(device):
    """On a clip whose object flies on a parabola, a reset at its first frame and at a later one starts the object
    with the parabola's exact velocity less a·h/2 (h = 1 / (fps · substeps)), which the integrator's x += h·v after
    v += h·a adds back; a frame with a reference contact, or an impact (a jump in velocity), gets no correction."""
    rng = np.random.default_rng(52)
    P = _reset_setup(rng, 4)
    P["substeps"], fps = 3, float(P["fps"])
    s0, n0 = int(P["clip_start"][0]), int(P["clip_len"][0])
    t = np.arange(n0) / fps
    v0, g = np.array([3.0, -2.0, 2.5]), np.array([0.0, 0.0, -9.81])
    P["ref_obj_pos"][s0 : s0 + n0] = f32(np.array([0.1, 0.2, 0.5]) + t[:, None] * v0 + 0.5 * t[:, None] ** 2 * g)
    P["ref_contact"][s0 : s0 + n0] = 0
    P["ref_contact"][s0 + 5] = 1
    P["mask"] = i32([1, 1, 1, 1])
    P["force_clip"] = i32([0, 0, 0, 0])
    P["force_frame"] = i32([0, 3, 5, n0 - 2])
    P["ref_obj_pos"][s0 + n0 - 1] = P["ref_obj_pos"][s0 + n0 - 2]  # the clip ends in an impact: the object stops
    out, _ = _run_reset(device, P)
    oqd = _reset_views(P, out)[5][:, :3]
    h = 1.0 / (fps * P["substeps"])
    for w, f0 in enumerate(P["force_frame"]):
        exact = v0 + g * (f0 / fps)
        if f0 == 5:  # a contact frame
            np.testing.assert_allclose(oqd[w], exact, atol=2e-3)
        elif f0 == n0 - 2:  # the impact's acceleration is no flight
            np.testing.assert_allclose(oqd[w], _ref_obj_velocity(P, s0 + f0, s0, n0, P["substeps"]), atol=1e-4)
            assert np.linalg.norm(oqd[w] - exact) > 1.0
        else:
            np.testing.assert_allclose(oqd[w], exact - g * h / 2, atol=2e-3)
        np.testing.assert_allclose(oqd[w], _ref_obj_velocity(P, s0 + f0, s0, n0, P["substeps"]), rtol=1e-5, atol=1e-4)


def test_reset_lifts_scaled_resting_objects(device):
    """A world whose object is scaled by s starts a ground-resting reference frame with the object raised by
    (s - 1) · h, h the height of its origin above its lowest point in the frame's orientation (support points with
    radii), so it rests on the ground instead of starting inside (or above) it."""
    rng = np.random.default_rng(51)
    n = 4
    P = _reset_setup(rng, n)
    P["perturb_scale"] = f32([0.0])
    support = np.array([[i * 0.03, j * 0.02, k * 0.09, 0.0] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)] + [[0.0, 0.0, 0.05, 0.04]])
    P["obj_support"] = f32(support)
    P["obj_scale"] = f32([1.0, 1.5, 0.75, 1.2])
    rots = Rot.from_quat(P["ref_obj_quat"].astype(np.float64))
    h = np.array([np.max(support[:, 3] - q.apply(support[:, :3])[:, 2]) for q in rots])
    P["ref_obj_pos"][:, 2] = f32(h)  # every frame rests on the ground at nominal scale
    P["ref_obj_pos"][5:, 2] = f32(h[5:] + 0.01)  # ... except from frame 5 on, 1 cm in the air
    P["force_clip"] = i32([0, 0, 0, 0])
    P["force_frame"] = i32([0, 0, 0, 0])
    out, _ = _run_reset(device, P)
    oq = _reset_views(P, out)[2]
    np.testing.assert_allclose(oq[:, 2], h[0] * P["obj_scale"], atol=1e-6)
    start = int(P["clip_start"][0])
    if P["clip_len"][0] > 7:
        P["force_frame"] = i32([6, 6, 6, 6])
        out, _ = _run_reset(device, P)
        np.testing.assert_allclose(_reset_views(P, out)[2][:, 2], P["ref_obj_pos"][start + 6, 2], atol=1e-6)  # in the air: untouched


def test_reset_perturbation_bounds(device):
    n = 4000
    P, out, frames = _noise_run(device, n, scale=1.0, prob=1.0)
    wq, fq, oq, wqd, fqd, oqd = _reset_views(P, out)
    clips = out["env_clip"]
    nx = np.minimum(frames + 1, P["clip_start"][clips] + P["clip_len"][clips] - 1)
    # the wrist is not perturbed on clips without wrist noise (test_randomisation.py: on clips with it)
    np.testing.assert_allclose(wq[:, :3], P["ref_wrist_pos"][frames], atol=0)
    # fingers: within ±amp_dof of the reference, velocities within ±amp_dof_vel, spread over the whole range
    dq = fq - P["ref_finger_q"][frames]
    assert np.abs(dq).max() <= P["amp_dof"] + 1e-5 and np.abs(dq).max() > 0.95 * P["amp_dof"]
    assert abs(np.std(dq) - P["amp_dof"] / math.sqrt(3)) < 0.05 * P["amp_dof"]
    # independent draws within a world (a wp.func taking the RNG state by value would repeat one number)
    free = (fq - P["ref_finger_q"][frames] != 0).all(axis=1)
    assert np.mean(np.abs(dq[free, 0] - dq[free, 1]) > 1e-6) > 0.99
    assert np.abs(fqd).max() <= P["amp_dof_vel"] + 1e-6 and np.abs(fqd).max() > 0.95 * P["amp_dof_vel"]
    # object position: xy offset, amplitude by contact state of the start frame, z untouched
    contact = P["ref_contact"][frames].sum(1) > 0
    assert contact.any() and (~contact).any()
    dp = oq[:, :3] - P["ref_obj_pos"][frames]
    np.testing.assert_array_equal(dp[:, 2], 0.0)
    assert np.abs(dp[contact, :2]).max() <= P["amp_obj_pos_contact"] + 1e-6
    assert np.abs(dp[~contact, :2]).max() <= P["amp_obj_pos_free"] + 1e-6
    assert np.abs(dp[~contact, :2]).max() > 0.9 * P["amp_obj_pos_free"]
    assert np.mean(np.abs(dp[:, 0] - dp[:, 1]) > 1e-7) > 0.99
    # object velocity: the reference's plus ±amp_obj_vel
    starts = P["clip_start"][clips]
    fd = np.stack([_ref_obj_velocity(P, f, s, n) for f, s, n in zip(frames, starts, P["clip_len"][clips])])
    dv = oqd[:, :3] - fd
    assert np.abs(dv).max() <= P["amp_obj_vel"] + 2e-4 and np.abs(dv).max() > 0.9 * P["amp_obj_vel"]
    np.testing.assert_allclose(oqd[:, 3:], _fd_angvel(P["ref_obj_quat"][nx], P["ref_obj_quat"][frames], P["fps"]), rtol=2e-3, atol=2e-2)
    # object rotation: a world-frame rotation of angle within ±amp_obj_rot about a random unit axis (z only in contact)
    np.testing.assert_allclose(np.linalg.norm(oq[:, 3:], axis=1), 1.0, atol=1e-5)
    rv = (Rot.from_quat(oq[:, 3:]) * Rot.from_quat(P["ref_obj_quat"][frames].astype(np.float64)).inv()).as_rotvec()
    assert np.abs(rv).max() <= P["amp_obj_rot"] + 1e-5
    assert np.abs(rv[contact, :2]).max() < 1e-5
    assert np.abs(rv[~contact, :2]).max() > 0.8 * P["amp_obj_rot"]  # unit axis x uniform angle: xy reaches near amp


def test_reset_object_rotation_noise_angle_within_amp(device):
    """amp_obj_rot is documented as the object rotation noise (±0.02 rad): the rotation angle must not exceed it.
    (A rotation vector with independent components in ±amp reaches sqrt(3)·amp.)"""
    n = 4000
    P, out, frames = _noise_run(device, n, scale=1.0, prob=1.0)
    oq = _reset_views(P, out)[2]
    ang = (Rot.from_quat(oq[:, 3:]) * Rot.from_quat(P["ref_obj_quat"][frames].astype(np.float64)).inv()).magnitude()
    assert ang.max() <= P["amp_obj_rot"] * (1 + 1e-3), f"max object rotation noise {ang.max():.4f} rad > amp {P['amp_obj_rot']}"


def test_reset_perturbation_probability_and_scale(device):
    n = 6000
    # scale 0.5 with probability 1: half the worlds perturbed, amplitudes halved
    P, out, frames = _noise_run(device, n, scale=0.5, prob=1.0, seed=52)
    fq, fqd = _reset_views(P, out)[1], _reset_views(P, out)[4]
    pert = np.any(fqd != 0.0, axis=1)
    sigma = math.sqrt(0.25 / n)
    assert abs(pert.mean() - 0.5) < 5 * sigma
    dq = fq - P["ref_finger_q"][frames]
    np.testing.assert_array_equal(dq[~pert], 0.0)
    assert np.abs(dq).max() <= 0.5 * P["amp_dof"] + 1e-5 and np.abs(dq).max() > 0.45 * P["amp_dof"]
    assert np.abs(fqd).max() <= 0.5 * P["amp_dof_vel"] + 1e-6
    # scale 1 with probability 0.3
    P, out, frames = _noise_run(device, n, scale=1.0, prob=0.3, seed=53)
    pert = np.any(_reset_views(P, out)[4] != 0.0, axis=1)
    assert abs(pert.mean() - 0.3) < 5 * math.sqrt(0.21 / n)


def test_reset_sampled_clips_follow_cdf(device):
    """20000 worlds, clip weights (0.1, 0.2, 0.3, 0.4): Pearson chi-square with 3 dof below 16.27 (p = 0.001), so a
    correct sampler fails this seeded test with probability 1e-3; a wrong CDF lookup (off by one, uniform) gives
    chi-square in the thousands. A zero-weight clip is never drawn."""
    rng = np.random.default_rng(54)
    n = 20000
    P = _reset_setup(rng, n)
    out, _ = _run_reset(device, P)
    w = np.diff(np.r_[0.0, P["clip_cdf"].astype(np.float64)])
    counts = np.bincount(out["env_clip"], minlength=4)
    chi2 = np.sum((counts - n * w) ** 2 / (n * w))
    assert chi2 < 16.27, (counts, chi2)
    # start frames: uniform over [0, len - 2] inside the sampled clip, window = min(frame + L, clip end)
    c = out["env_clip"]
    start, length = P["clip_start"][c], P["clip_len"][c]
    f0 = out["env_frame"] - start
    assert np.all(f0 >= 0) and np.all(f0 <= length - 2)
    for k in range(4):
        hist = np.bincount(f0[c == k], minlength=int(P["clip_len"][k]) - 1)
        assert len(hist) == P["clip_len"][k] - 1 and np.all(hist > 0)
        exp = (c == k).sum() / len(hist)
        chi2_f = np.sum((hist - exp) ** 2 / exp)
        assert chi2_f < len(hist) - 1 + 6 * math.sqrt(2 * (len(hist) - 1))  # mean + 6 sd of chi-square
    np.testing.assert_array_equal(out["env_last"], np.minimum(out["env_frame"] + P["episode_len"], start + length - 1))
    np.testing.assert_array_equal(out["env_first"], out["env_frame"])
    np.testing.assert_array_equal(out["lam_p"], P["clip_lam_p"][c])
    # a clip of weight zero is never drawn
    P["clip_cdf"] = f32(np.cumsum([0.3, 0.0, 0.3, 0.4]))
    out, _ = _run_reset(device, P)
    counts = np.bincount(out["env_clip"], minlength=4)
    assert counts[1] == 0 and counts.sum() == n and np.all(counts[[0, 2, 3]] > 0.25 * n)


def test_reset_rng_streams_do_not_repeat_across_steps(device):
    """Each (world, reset call) should get its own random stream. The kernel seeds rand_init(seed, w + 7919·step):
    with more than 7919 worlds, world w + 7919 at step k replays world w's draws at step k + 1."""
    rng = np.random.default_rng(55)
    n = 8192
    P = _reset_setup(rng, n, wide_limits=True)
    P["perturb_scale"] = f32([1.0])
    P["step_counter"] = i32([5])
    out_a, _ = _run_reset(device, P)
    P["step_counter"] = i32([6])
    out_b, _ = _run_reset(device, P)
    shift = 7919
    qd_a = _reset_views(P, out_a)[4][shift:]
    qd_b = _reset_views(P, out_b)[4][: n - shift]
    same = np.all(qd_a == qd_b, axis=1) & np.all(qd_a != 0, axis=1)
    assert same.mean() < 0.05, f"{same.sum()} of {len(same)} world pairs drew identical noise one step apart"


def test_advance_frame(device):
    frame = i32([0, 5, 9, 10, 3])
    last = i32([10, 6, 9, 10, 3])
    first = i32([0, 2, 4, 10, 3])
    step = i32([0, 1, 2, 3, 4])
    a = [warr(frame, int, device), warr(step, int, device), warr(last, int, device), warr(first, int, device), wp.zeros(5, dtype=float, device=device)]
    d = make_struct(DataStruct, env_frame=a[0], env_step=a[1], env_last=a[2], env_first=a[3], env_phase=a[4])
    wp.launch(advance_frame_kernel, dim=5, inputs=[d], device=device)
    f_exp = np.minimum(frame + 1, last)
    np.testing.assert_array_equal(a[0].numpy(), f_exp)
    np.testing.assert_array_equal(a[1].numpy(), step + 1)
    np.testing.assert_allclose(a[4].numpy(), (f_exp - first) / np.maximum(last - first, 1), atol=1e-7)


def test_advance_and_terminate(device):
    rng = np.random.default_rng(60)
    n, bpw, cpw, n_clips = 12, 3, 8, 3
    min_steps, max_speed = 2, 50.0
    body_q = np.concatenate([rng.normal(size=(n * bpw, 3)), rand_quats(rng, n * bpw)], 1)
    body_qd = rng.normal(size=(n * bpw, 6))
    joint_q = rng.normal(size=n * cpw)
    body_q[2 * bpw + 1, 1] = np.nan  # world 2: NaN body position
    body_qd[3 * bpw + 2, 4] = np.inf  # world 3: inf angular velocity
    joint_q[4 * cpw + 7] = np.nan  # world 4: NaN joint coordinate
    dpw = 7
    joint_qd = rng.normal(size=n * dpw)
    joint_qd[10 * dpw + 3] = np.nan  # world 10: NaN joint velocity
    body_qd[5 * bpw + 0, :3] = [40.0, 30.0, 10.0]  # world 5: |v| = 51 m/s > 50
    body_qd[6 * bpw + 1, :3] = [30.0, 30.0, 10.0]  # world 6: |v| = 43.6 m/s, fine
    failed = i32([0, 1, 0, 0, 0, 0, 0, 1, 1, 0, 1, 0])
    env_step = i32([5, 5, 0, 0, 0, 0, 0, 1, 2, 0, 0, 9])
    env_frame = i32([3, 3, 3, 3, 3, 3, 3, 3, 3, 9, 3, 12])
    env_last = i32([9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 12])
    env_clip = i32(rng.integers(0, n_clips, n))
    reward = rng.uniform(0, 1, n)
    reward[[2, 3, 4, 5, 10]] = np.nan  # non-finite worlds' rewards must not reach the sums
    sum0, cnt0 = f32([0.5, 1.0, 2.0]), f32([1.0, 2.0, 3.0])
    outs = [wp.full(n, -1, dtype=int, device=device), wp.full(n, -1, dtype=int, device=device),
            wp.full(n, -1, dtype=int, device=device), warr([4], int, device),
            warr(sum0, float, device), warr(cnt0, float, device)]
    m = make_struct(ModelStruct, bodies_per_world=bpw, coords_per_world=cpw, dofs_per_world=dpw, min_steps_before_fail=min_steps,
                    max_body_speed=max_speed)
    sim = make_struct(PhysicsStruct, device, body_q=body_q, body_qd=body_qd, joint_q=joint_q, joint_qd=joint_qd)
    d = make_struct(DataStruct, device, failed=failed, reward=reward, env_frame=env_frame, env_last=env_last, env_step=env_step,
                    env_clip=env_clip, **dict(zip(("done", "time_out", "nonfinite", "nonfinite_count", "clip_reward_sum", "clip_reward_count"), outs)))
    wp.launch(advance_and_terminate_kernel, dim=n, inputs=[m, sim, d], device=device)
    done, time_out, nonfinite, nf_count, rsum, rcnt = (a.numpy() for a in outs)
    bad = np.zeros(n, int)
    bad[[2, 3, 4, 5, 10]] = 1
    to = (env_frame >= env_last).astype(int)
    fail = ((failed != 0) & (env_step >= min_steps)).astype(int)
    np.testing.assert_array_equal(nonfinite, bad * np.where(np.arange(n) == 5, 2, 1))  # world 5: finite, too fast
    np.testing.assert_array_equal(time_out, to)
    np.testing.assert_array_equal(done, (to | fail | bad))
    np.testing.assert_array_equal(done, [0, 1, 1, 1, 1, 1, 0, 0, 1, 1, 1, 1])
    assert nf_count[0] == 4 + 5
    ok = bad == 0
    np.testing.assert_allclose(rsum, sum0 + np.bincount(env_clip[ok], weights=reward[ok], minlength=n_clips), rtol=1e-6)
    np.testing.assert_allclose(rcnt, cnt0 + np.bincount(env_clip[ok], minlength=n_clips), atol=0)
    assert np.all(np.isfinite(rsum))


def test_articulation_mask(device):
    world_mask = i32([1, 0, 1])
    art_world = i32([0, 0, 1, 2, -1, 2, 1])
    out = wp.zeros(len(art_world), dtype=bool, device=device)
    wp.launch(articulation_mask_kernel, dim=len(art_world), inputs=[warr(world_mask, int, device), warr(art_world, int, device), out], device=device)
    np.testing.assert_array_equal(out.numpy(), [True, True, False, True, False, True, False])


# ---------------------------------------------------------------------------------------------------------------
# pushes (domain randomisation on Move)
# ---------------------------------------------------------------------------------------------------------------
def _draw_pushes(device, n, clip_force, env_clip, prob, scale, counter=3, seed=5, held_only=0, contact=None, env_frame=None,
                 push_off=None):
    from hot_warp.kernels.push import draw_pushes_kernel

    out = wp.zeros(n, dtype=wp.vec3, device=device)
    m = make_struct(ModelStruct, device, seed=seed, push_prob=float(prob), clip_push_force=f32(clip_force), push_held_only=held_only)
    contact = np.zeros((1, 5), dtype=np.int32) if contact is None else contact
    ref = make_struct(ReferenceStruct, device, contact=wp.array(contact, dtype=int, device=device))
    frames = np.zeros(n, dtype=np.int32) if env_frame is None else env_frame
    d = make_struct(DataStruct, device, perturb_scale=f32([scale]), step_counter=[counter], env_clip=i32(env_clip), push_force=out,
                    env_frame=i32(frames), push_off=i32(np.zeros(n) if push_off is None else push_off))
    wp.launch(draw_pushes_kernel, dim=n, inputs=[m, ref, d], device=device)
    return out.numpy().astype(np.float64)


def test_pushes_only_on_pushed_clips_within_bounds(device):
    n = 4000
    env_clip = np.arange(n) % 2  # clip 0 is pushed (2 N), clip 1 is not
    f = _draw_pushes(device, n, [2.0, 0.0], env_clip, prob=0.3, scale=0.5)
    mag = np.linalg.norm(f, axis=1)
    assert np.all(mag[env_clip == 1] == 0.0)
    pushed = mag[env_clip == 0]
    assert np.all(pushed <= 2.0 * 0.5 + 1e-6)
    rate = np.mean(pushed > 0)
    assert abs(rate - 0.3 * 0.5) < 0.03, rate  # probability x curriculum scale
    # directions are spread over the sphere: the mean force is small compared with the mean magnitude
    assert np.linalg.norm(f[env_clip == 0].mean(0)) < 0.1 * pushed[pushed > 0].mean()
    # scale 0 switches them off; another step counter draws other pushes
    assert np.all(_draw_pushes(device, n, [2.0, 0.0], env_clip, prob=0.3, scale=0.0) == 0.0)
    assert not np.array_equal(f, _draw_pushes(device, n, [2.0, 0.0], env_clip, prob=0.3, scale=0.5, counter=4))


def test_held_only_pushes_wait_for_the_reference_to_hold_the_object(device):
    """With push_held_only the pushes of frames with fewer than two fingertip contact labels are zero and the others
    are the pushes drawn without it (the same stream); worlds with push_off get none."""
    n = 3000
    contact = np.array([[0, 0, 0, 0, 0], [1, 0, 0, 0, 0], [1, 0, 1, 0, 0], [1, 1, 1, 1, 1]], dtype=np.int32)
    frames = np.arange(n) % 4
    env_clip = np.zeros(n, dtype=np.int64)
    every = _draw_pushes(device, n, [2.0], env_clip, prob=0.5, scale=1.0, contact=contact, env_frame=frames)
    held = _draw_pushes(device, n, [2.0], env_clip, prob=0.5, scale=1.0, held_only=1, contact=contact, env_frame=frames)
    assert np.all(held[frames < 2] == 0.0) and np.any(every[frames < 2] != 0.0)
    np.testing.assert_array_equal(held[frames >= 2], every[frames >= 2])
    assert np.mean(np.linalg.norm(held[frames >= 2], axis=1) > 0) > 0.4
    off = np.arange(n) % 3 == 0  # push_off: those worlds get none, the others theirs
    some = _draw_pushes(device, n, [2.0], env_clip, prob=0.5, scale=1.0, contact=contact, env_frame=frames, push_off=off)
    assert np.all(some[off] == 0.0) and np.array_equal(some[~off], every[~off])


def test_apply_pushes_writes_the_object_body_force(device):
    from hot_warp.kernels.push import apply_pushes_kernel

    n, bpw, obj = 3, 5, 4
    f = f32(np.random.default_rng(0).normal(size=(n, 3)))
    body_f = wp.zeros(n * bpw, dtype=wp.spatial_vector, device=device)
    m = make_struct(ModelStruct, bodies_per_world=bpw, obj_body=obj)
    d = make_struct(DataStruct, device, push_force=f)
    wp.launch(apply_pushes_kernel, dim=n, inputs=[m, d, make_struct(PhysicsStruct, body_f=body_f)], device=device)
    bf = body_f.numpy().reshape(n, bpw, 6)
    np.testing.assert_allclose(bf[:, obj, :3], f, atol=0)
    assert np.all(bf[:, obj, 3:] == 0.0) and np.all(bf[:, :obj] == 0.0)
