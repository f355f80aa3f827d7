"""Action → PD targets.

The policy action per world is ``[δ_wrist (6), a_finger (D)]`` in [-1, 1]:

* wrist (residual, accumulated): ``p*_t = p*_{t-1} + s_p · δ_pos``, ``R*_t = exp(s_r · δ_rot) · R*_{t-1}`` (world-frame
  rotation vector) — the paper's ``a^wrist_t = a^wrist_{t-1} + δ^wrist_t``; with ``feedforward`` (off by default,
  not in the paper) the reference's own step ``ref_{t+1} ⊖ ref_t`` is added as well; with ``wrist_around_reference``
  (off by default, not in the paper) the target is the reference's next pose plus this step's offset,
  ``p*_t = p̂_{t+1} + s_p · δ_pos``, ``R*_t = exp(s_r · δ_rot) · R̂_{t+1}``, nothing accumulated;
* fingers (absolute): ``q*_i = lower_i + (a_i + 1) / 2 · (upper_i - lower_i)``, clamped to the limits; with
  ``finger_residual`` s > 0 (off by default, not in the paper) a residual around the reference's next PD target
  instead, ``q*_i = q̂*_i(t+1) + s · a_i``. With that and ``feedforward``, the zero action is the Open-Loop controller.

The targets go to the solver's joint targets (MuJoCo position actuators, integrated implicitly); the wrist's
rotation target is converted to the D6 joint's intrinsic X-Y-Z angles, unwrapped next to the current angles.
In open-loop mode (the baseline) the targets are the reference's next frame instead of the action.

:func:`open_loop_actions` inverts this map: the action that makes the policy-mode targets equal the open-loop
ones (clamped to [-1, 1] where the reference moves faster than the residual allows). It labels states for the
behaviour-cloning warm start (:mod:`hot_warp.warmstart`).
"""

import warp as wp

from .math import euler_xyz_from_quat, euler_xyz_rates, frame_and_next, quat_from_rotvec, quat_to_rotvec, wrap_near
from .types import DataStruct, MdpData, MdpModel, ModelStruct, PhysicsStruct, Reference, ReferenceStruct, physics

wp.set_module_options({"enable_backward": False})


@wp.func
def _clamped3(actions: wp.array2d[float], worldid: int, k: int) -> wp.vec3:
    """Entries ``k``..``k + 2`` of world ``worldid``'s action, each clamped to [-1, 1]."""
    return wp.vec3(wp.clamp(actions[worldid, k], -1.0, 1.0), wp.clamp(actions[worldid, k + 1], -1.0, 1.0), wp.clamp(actions[worldid, k + 2], -1.0, 1.0))


@wp.kernel
def apply_actions_kernel(m: ModelStruct, ref: ReferenceStruct, sim: PhysicsStruct, d: DataStruct, open_loop: int):
    # reads d.actions (``open_loop`` 0; 1: the reference's finger_target instead, 2: its finger_q), the episode, the
    # wrist's current angles in sim.joint_q; writes d's wrist target and sim.joint_target_q
    # launched over (world, 6 + D): consecutive threads write consecutive targets of one world's row (coalesced).
    # The 6 wrist coordinates come from one rotation and a read-modify-write of the wrist target, so dof 0 does
    # all of them and dofs 1..5 idle; each finger dof is independent.
    worldid, dofid = wp.tid()
    qo = worldid * m.coords_per_world  # joint_target_q has the coordinate layout of joint_q
    cur, nxt = frame_and_next(d, worldid)
    if dofid >= 6:
        i = dofid - 6
        lo = m.finger_lower[i]
        hi = m.finger_upper[i]
        if open_loop == 2:
            t = ref.finger_q[nxt, i]
        elif open_loop != 0:
            t = ref.finger_target[nxt, i]
        else:
            a = wp.clamp(d.actions[worldid, dofid], -1.0, 1.0)
            if m.finger_residual > 0.0:
                t = ref.finger_target[nxt, i] + m.finger_residual * a
            else:
                t = lo + 0.5 * (a + 1.0) * (hi - lo)
        sim.joint_target_q[qo + dofid] = wp.clamp(t, lo, hi)
        return
    if dofid != 0:
        return
    if open_loop != 0:
        p = ref.wrist_pos[nxt]
        r = ref.wrist_quat[nxt]
    else:
        dp = _clamped3(d.actions, worldid, 0) * m.wrist_pos_scale
        dr = _clamped3(d.actions, worldid, 3) * m.wrist_rot_scale
        if m.wrist_mode == 2:
            # around the reference: the offset is not accumulated
            p = ref.wrist_pos[nxt] + dp
            r = wp.normalize(quat_from_rotvec(dr) * ref.wrist_quat[nxt])
        else:
            p = d.wrist_target_pos[worldid] + dp
            r = wp.normalize(quat_from_rotvec(dr) * d.wrist_target_quat[worldid])
        if m.wrist_mode == 1:
            # optional: the reference's own frame-to-frame motion is added, the policy learns the residual
            p = p + (ref.wrist_pos[nxt] - ref.wrist_pos[cur])
            r = wp.normalize(ref.wrist_quat[nxt] * wp.quat_inverse(ref.wrist_quat[cur]) * r)
    d.wrist_target_pos[worldid] = p
    d.wrist_target_quat[worldid] = r
    e = euler_xyz_from_quat(r)
    sim.joint_target_q[qo + 0] = p[0]
    sim.joint_target_q[qo + 1] = p[1]
    sim.joint_target_q[qo + 2] = p[2]
    sim.joint_target_q[qo + 3] = wrap_near(e[0], sim.joint_q[qo + 3])
    sim.joint_target_q[qo + 4] = e[1]
    sim.joint_target_q[qo + 5] = wrap_near(e[2], sim.joint_q[qo + 5])


@wp.kernel
def wrist_velocity_targets_kernel(m: ModelStruct, ref: ReferenceStruct, sim: PhysicsStruct, d: DataStruct):
    # the reference wrist's velocity over this step, as the D6 joint's rates (linear, then intrinsic X-Y-Z angle
    # rates, the reset kernel's convention): the wrist's damping then acts on the velocity error, not on the velocity
    worldid = wp.tid()
    cur = d.env_frame[worldid]
    last = d.env_last[worldid]
    prv = wp.max(cur - 1, d.env_first[worldid])
    nxt = wp.min(cur + 1, last)
    nx2 = wp.min(cur + 2, last)
    do = worldid * m.dofs_per_world
    qc = ref.wrist_quat[cur]
    qn = ref.wrist_quat[nxt]
    v = (ref.wrist_pos[nxt] - ref.wrist_pos[cur]) * m.fps
    w = euler_xyz_rates(qc, qn, m.fps)
    # a step whose velocity differs from a neighbour's by more than the limits is a jump between keyframes (Regrasp
    # and Rotate chains replicate keyframes), not motion: its one-step velocity would kick the wrist, so the drive
    # damps towards rest there, as without velocity targets. Angular velocities compare in the world frame; a
    # neighbour outside the episode (before its first frame, past the clip's last) is not compared.
    w1 = quat_to_rotvec(qn * wp.quat_inverse(qc)) * m.fps
    dv = float(0.0)
    dw = float(0.0)
    if cur > prv:
        v0 = (ref.wrist_pos[cur] - ref.wrist_pos[prv]) * m.fps
        w0 = quat_to_rotvec(qc * wp.quat_inverse(ref.wrist_quat[prv])) * m.fps
        dv = wp.length(v - v0) * m.fps
        dw = wp.length(w1 - w0) * m.fps
    if nx2 > nxt:
        v2 = (ref.wrist_pos[nx2] - ref.wrist_pos[nxt]) * m.fps
        w2 = quat_to_rotvec(ref.wrist_quat[nx2] * wp.quat_inverse(qn)) * m.fps
        dv = wp.max(dv, wp.length(v - v2) * m.fps)
        dw = wp.max(dw, wp.length(w1 - w2) * m.fps)
    if dv > m.wrist_velocity_max_accel or dw > m.wrist_velocity_max_ang_accel:
        v = wp.vec3(0.0)
        w = wp.vec3(0.0)
    for k in range(3):
        sim.joint_target_qd[do + k] = v[k]
        sim.joint_target_qd[do + 3 + k] = w[k]


def wrist_mode(action_cfg) -> int:
    """``MdpModel.wrist_mode``: 0 incremental (the paper), 1 incremental plus the reference's step
    (``wrist_feedforward``), 2 around the reference's next pose (``wrist_around_reference``)."""
    if action_cfg.wrist_around_reference:
        return 2
    return int(action_cfg.wrist_feedforward)


OPEN_LOOP_FINGERS = ("target", "kinematic")
"""``MdpModel.open_loop_fingers`` values: Open-Loop's finger targets are the reference's ``finger_target`` (the
squeezed targets) or its ``finger_q`` (the kinematic angles, the paper's Open-Loop); :data:`apply_actions_kernel`'s
``open_loop`` is 1 + the index here (0: the policy)."""


def open_loop_mode(open_loop_fingers: str) -> int:
    """:data:`apply_actions_kernel`'s ``open_loop`` for Open-Loop with ``open_loop_fingers``.

    Raises:
        ValueError: not one of :data:`OPEN_LOOP_FINGERS`.
    """
    if open_loop_fingers not in OPEN_LOOP_FINGERS:
        raise ValueError(f"ActionConfig.open_loop_fingers must be 'target' or 'kinematic', got {open_loop_fingers!r}")
    return 1 + OPEN_LOOP_FINGERS.index(open_loop_fingers)


def apply_actions(m: MdpModel, d: MdpData, ref: Reference, state, control, open_loop: bool = False) -> None:
    """Write ``control``'s PD targets (a Newton ``Control``) for every world from ``d.actions`` [N, 6 + D] (or the
    reference, ``open_loop``) and the wrist's current angles in ``state`` (a Newton ``State``)."""
    # Open-Loop's finger targets: the squeezed targets or the kinematic angles; the policy's residuals stay around
    # the squeezed targets
    mode = open_loop_mode(m.open_loop_fingers) if open_loop else 0
    sim = physics(state, control)
    dev = d.actions.device
    wp.launch(apply_actions_kernel, dim=(m.num_envs, 6 + m.num_fingers), inputs=[m.struct, ref.struct, sim, d.struct, mode], device=dev)
    if m.wrist_velocity_target:
        wp.launch(wrist_velocity_targets_kernel, dim=m.num_envs, inputs=[m.struct, ref.struct, sim, d.struct], device=dev)


@wp.kernel
def open_loop_actions_kernel(m: ModelStruct, ref: ReferenceStruct, d: DataStruct, actions: wp.array2d[float]):
    # launched over (world, 6 + D) like apply_actions_kernel: dof 0 writes the 6 wrist entries, dofs 1..5 idle
    worldid, dofid = wp.tid()
    cur, nxt = frame_and_next(d, worldid)
    if dofid >= 6:
        i = dofid - 6
        lo = m.finger_lower[i]
        hi = m.finger_upper[i]
        if m.finger_residual > 0.0:
            actions[worldid, dofid] = 0.0  # the residual around the reference's target (both modes clamp to the limits)
        else:
            actions[worldid, dofid] = wp.clamp(2.0 * (ref.finger_target[nxt, i] - lo) / (hi - lo) - 1.0, -1.0, 1.0)
        return
    if dofid != 0:
        return
    if m.wrist_mode == 2:  # around the reference: the zero action is the reference's next pose
        for k in range(6):
            actions[worldid, k] = 0.0
        return
    dp = ref.wrist_pos[nxt] - d.wrist_target_pos[worldid]
    dq = ref.wrist_quat[nxt] * wp.quat_inverse(d.wrist_target_quat[worldid])
    if m.wrist_mode != 0:
        # the kernel above adds the reference's own step after the residual: take it out again
        dp = dp - (ref.wrist_pos[nxt] - ref.wrist_pos[cur])
        dq = ref.wrist_quat[cur] * wp.quat_inverse(ref.wrist_quat[nxt]) * dq
    dr = quat_to_rotvec(wp.normalize(dq))
    for k in range(3):
        actions[worldid, k] = wp.clamp(dp[k] / m.wrist_pos_scale, -1.0, 1.0)
        actions[worldid, 3 + k] = wp.clamp(dr[k] / m.wrist_rot_scale, -1.0, 1.0)


def open_loop_actions(m: MdpModel, d: MdpData, ref: Reference, out: wp.array) -> None:
    """Write into ``out`` [N, 6 + D] the policy action that reproduces the Open-Loop targets of the next step."""
    wp.launch(open_loop_actions_kernel, dim=(m.num_envs, 6 + m.num_fingers), inputs=[m.struct, ref.struct, d.struct, out], device=d.actions.device)
