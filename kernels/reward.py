"""The unified hand-object imitation reward, tracking errors, frame success and failure.

``r = r_p · r_r · r_wp · r_wr · r_op · r_or · r_interact · r_contact`` with ``r_α = exp(-λ_α e_α)`` and, as in
SkillMimic (the same authors' public code), squared errors in SI units:

* ``e_p``: mean over the hand keypoints of the squared position error [m²] (world frame);
* ``e_r``: mean over the finger DoF of the squared angle error [rad²];
* ``e_wp``, ``e_op``: squared wrist / object position error [m²];
* ``e_wr``, ``e_or``: squared wrist / object rotation angle [rad²];
* ``e_interact``: mean over (hand keypoint, object keypoint) pairs of the squared difference between the
  simulated and the reference hand→object vectors [m²];
* ``e_contact``: fraction of fingertips whose simulated contact flag differs from the reference label.

``error_form`` 1 (``RewardConfig.error_form = "hand"``, the env's default; the kernel's own default, 0, is the form
above) measures the same errors at hand scale instead: ``e_p``, ``e_wp``, ``e_op`` and
``e_interact`` as root-mean-square distances [m] (not squared), ``e_wr`` and ``e_or`` as the mean squared difference
of the sign-aligned quaternion components, ``(1 - |q̂·q|) / 2`` (≈ θ²/16, the form in the same authors'
SkillMimic-V2 code); ``e_r`` and ``e_contact`` as above. Why: with squared metres a 2 cm hand error costs
``exp(-20 · 4e-4)`` = 0.992, so PPO is free to let the hand drift, while a 20° object rotation costs
``exp(-50 · 0.12)`` = 0.002 and decides the reward alone (docs/experiments/reward.md).

``contact_form`` 1 (``RewardConfig.contact_form = "hand"``, not the default) reads the labels frame-wise, as
SkillMimic's contact-graph node for the object does: ``e_contact = |c - ĉ|`` with ``c`` = any hand shape touches the
object and ``ĉ`` = any fingertip is labelled in contact, instead of the per-fingertip mismatch share (with which
one more tip on the object is worth a factor e however the hand gets there). It tracked worse, so it is off
(docs/experiments/reward.md).

``λ_interact`` is raised as the reference hand-object distance ``d`` shrinks:
``λ = λ_interact · (1 + boost · clamp(1 - d / d0, 0, 1))`` (d = the closest reference keypoint pair).

The env launches two kernels (:func:`launch_reward`): :data:`reward_keypoints_kernel` per (world, hand keypoint),
which holds the O(K·M) closest-pair search, then :data:`compute_reward_kernel` per world, which reduces its rows. With
several objects (one per slot of the env's world pattern) their ``*_multi_object_kernel`` twins read each world's
object keypoints and moments from row ``w % P`` instead.
"""

import numpy as np
import warp as wp

from .math import PER_WORLD_BLOCK_DIM, make_slot_readers, quat_angle
from .types import DataStruct, MdpData, MdpModel, ModelStruct, PhysicsStruct, Reference, ReferenceStruct, physics

wp.set_module_options({"enable_backward": False})

TERM_NAMES = ("p", "r", "wp", "wr", "op", "or", "interact", "contact")
"""The reward's terms by name, in the order of ``reward_terms``' columns and of the λ array: term ``t``'s weight is
``RewardConfig.lam_<t>`` (:func:`term_weights`)."""
NUM_TERMS = len(TERM_NAMES)
TERM = {name: i for i, name in enumerate(TERM_NAMES)}
"""Column (and λ index) of each term."""
ERROR_FORMS = ("squared", "hand")
"""``RewardConfig.error_form`` values, in the kernel's integer order."""
CONTACT_FORMS = ("tips", "hand")
"""``RewardConfig.contact_form`` values, in the kernel's integer order."""
METRIC_NAMES = ("e_op", "e_or", "e_h", "e_wp", "contact_acc")
"""Per-frame metrics: object position error [m], object rotation error [rad], hand MPJPE [m], wrist error [m], share
of fingertips whose simulated contact matches the reference label."""


TERM_GROUPS = {"hand": ("p", "r"), "wrist": ("wp", "wr"), "object": ("op", "or")}
"""The paper's r_hand, r_wrist and r_object as products of our terms (its r_interact, r_contact are ours)."""


def term_weights(reward_cfg) -> list[float]:
    """The λ array of :data:`compute_reward_kernel`, one weight per :data:`TERM_NAMES` entry (``reward_cfg.lam_<term>``;
    λ_p and λ_r are also per clip, ``MdpModel.clip_lam_p`` / ``clip_lam_r``); 0 for a term in ``reward_cfg.off``, whose
    factor exp(-0·e) is then 1 exactly for every finite error.

    Raises:
        ValueError: ``reward_cfg.off`` names something that is not a term.
    """
    off = tuple(getattr(reward_cfg, "off", ()))
    unknown = [t for t in off if t not in TERM]
    if unknown:
        raise ValueError(f"RewardConfig.off: {', '.join(map(str, unknown))} not a reward term (one of {', '.join(TERM_NAMES)})")
    return [0.0 if t in off else float(getattr(reward_cfg, f"lam_{t}")) for t in TERM_NAMES]


def _object_types(multi_object: bool):
    """The types of the object-dependent inputs: shared by every world (one object), or one row per slot of the world
    pattern (``multi_object``: world ``w`` reads row ``w % rows``, the batched-or-shared rule)."""
    if multi_object:
        return wp.array2d[wp.vec3], wp.array[wp.vec3], wp.array[wp.mat33]
    return wp.array[wp.vec3], wp.vec3, wp.mat33


def _make_reward_keypoints_kernel(multi_object: bool):
    """:data:`reward_keypoints_kernel` (one object: ``obj_kp`` [M]) or its multi-object twin (``obj_kp`` [P, M])."""
    ObjKp, _, _ = _object_types(multi_object)
    slot_row, row_len, row_item = make_slot_readers(multi_object)

    @wp.kernel(module="unique")
    def reward_keypoints_kernel(m: ModelStruct, obj_kp: ObjKp, ref: ReferenceStruct, sim: PhysicsStruct, d: DataStruct):
        """Per (world, hand keypoint): the keypoint's error ``h_k - ĥ_k`` and its squared distance to the closest
        reference object keypoint. The O(K·M) part of the reward, spread over K threads a world so that it does not
        serialise in one (latency-bound) thread; ``compute_reward_kernel`` reduces the rows. Reads ``d.env_frame``,
        writes ``d.kp_err``, ``d.kp_dmin2``."""
        w, k = wp.tid()
        t = d.env_frame[w]
        s = m.obj_scale[w % m.obj_scale.shape[0]]
        hr = ref.keypoints[t, k]
        h = wp.transform_point(sim.body_q[w * m.bodies_per_world + m.kp_body[k]], m.kp_offset[k])
        d.kp_err[w, k] = h - hr
        # in the reference object's frame: |R (s p_m) + x - ĥ| = |s p_m - R^T (ĥ - x)|
        q = wp.quat_rotate_inv(ref.obj_quat[t], hr - ref.obj_pos[t])
        d2 = float(1.0e12)
        row = slot_row(obj_kp, w)
        for j in range(row_len(obj_kp)):
            e = row_item(obj_kp, row, j) * s - q
            d2 = wp.min(d2, wp.dot(e, e))
        d.kp_dmin2[w, k] = d2

    return reward_keypoints_kernel


def _make_compute_reward_kernel(multi_object: bool):
    """:data:`compute_reward_kernel` (one object: ``obj_kp`` [M], the moments ``kp_sum``/``kp_m2`` as values) or its
    multi-object twin (``obj_kp`` [P, M], ``kp_sum`` [P], ``kp_m2`` [P])."""
    ObjKp, KpSum, KpM2 = _object_types(multi_object)
    _, row_len, _ = make_slot_readers(multi_object)

    @wp.kernel(module="unique")
    def compute_reward_kernel(m: ModelStruct, obj_kp: ObjKp, kp_sum: KpSum, kp_m2: KpM2, ref: ReferenceStruct, sim: PhysicsStruct, d: DataStruct):
        # reads d's keypoint rows, contacts, frame, λ_p and λ_r; writes its reward, terms, metrics, success and failure
        w = wp.tid()
        b0 = w * m.bodies_per_world
        qo = w * m.coords_per_world
        t = d.env_frame[w]
        s = m.obj_scale[w % m.obj_scale.shape[0]]
        nk = d.kp_err.shape[1]
        nm = row_len(obj_kp)
        if wp.static(multi_object):
            sum_p = kp_sum[w % kp_sum.shape[0]]
            m2_p = kp_m2[w % kp_m2.shape[0]]
        else:
            sum_p = kp_sum
            m2_p = kp_m2

        wrist = sim.body_q[b0]
        obj = sim.body_q[b0 + m.obj_body]

        # sums over the hand keypoints (from the (world, keypoint) rows), object keypoints, finger DoF, fingertips
        e_p = float(0.0)
        e_h = float(0.0)
        sum_b = wp.vec3(0.0)
        d2_min = float(1.0e12)
        for k in range(nk):
            dk = d.kp_err[w, k]
            e_p += wp.dot(dk, dk)
            e_h += wp.length(dk)
            sum_b += dk
            d2_min = wp.min(d2_min, d.kp_dmin2[w, k])
        # object keypoint errors a_m = o_m - ô_m = A p_m + c with A = s (R - R̂), c = x - x̂, summed in closed form from the
        # keypoints' first and second moments (kp_sum = Σ p_m, kp_m2 = Σ p_m p_mᵀ): O(1) instead of O(M) transforms
        amat = s * (wp.quat_to_matrix(wp.transform_get_rotation(obj)) - wp.quat_to_matrix(ref.obj_quat[t]))
        c = wp.transform_get_translation(obj) - ref.obj_pos[t]
        ap = amat * sum_p
        sum_a = ap + float(nm) * c
        sum_aa = wp.trace(amat * m2_p * wp.transpose(amat)) + 2.0 * wp.dot(c, ap) + float(nm) * wp.dot(c, c)
        e_r = float(0.0)
        for i in range(m.num_fingers):
            dq = sim.joint_q[qo + 6 + i] - ref.finger_q[t, i]
            e_r += dq * dq
        mismatch = float(0.0)
        labelled = int(0)
        for f in range(m.num_tips):
            if d.tip_contact[w, f] != ref.contact[t, f]:
                mismatch += 1.0
            if ref.contact[t, f] != 0:
                labelled = 1
        # e_interact = mean_{k,m} |a_m - b_k|^2 with a_m = o_m - ô_m, b_k = h_k - ĥ_k
        #            = mean|a|^2 + mean|b|^2 - 2 mean(a)·mean(b): O(K + M) instead of O(K·M)
        mean_a = sum_a / float(nm)
        mean_b = sum_b / float(nk)
        e_int = wp.max(sum_aa / float(nm) + e_p / float(nk) - 2.0 * wp.dot(mean_a, mean_b), 0.0)
        e_p /= float(nk)
        e_h /= float(nk)
        e_r /= float(m.num_fingers)
        d_min = wp.sqrt(d2_min)

        dwp = wp.transform_get_translation(wrist) - ref.wrist_pos[t]
        e_wp = wp.dot(dwp, dwp)
        a_w = quat_angle(wp.quat_inverse(ref.wrist_quat[t]) * wp.transform_get_rotation(wrist))
        dop = wp.transform_get_translation(obj) - ref.obj_pos[t]
        e_op = wp.dot(dop, dop)
        a_o = quat_angle(wp.quat_inverse(ref.obj_quat[t]) * wp.transform_get_rotation(obj))
        e_c = mismatch / float(wp.max(m.num_tips, 1))
        if m.contact_form == 1:
            e_c = float(0.0)
            if (d.hand_contact[w] != 0) != (labelled != 0):
                e_c = 1.0

        lam = m.reward_lambda
        li = lam[wp.static(TERM["interact"])] * (1.0 + m.interact_boost * wp.clamp(1.0 - d_min / m.interact_d0, 0.0, 1.0))
        # the errors the terms see: squared SI units (form 0), or hand scale (form 1, see the module docstring)
        x_p = e_p
        x_wp = e_wp
        x_op = e_op
        x_int = e_int
        x_wr = a_w * a_w
        x_or = a_o * a_o
        if m.error_form == 1:
            x_p = wp.sqrt(e_p)
            x_wp = wp.sqrt(e_wp)
            x_op = wp.sqrt(e_op)
            x_int = wp.sqrt(e_int)
            x_wr = 0.5 * (1.0 - wp.cos(0.5 * a_w))
            x_or = 0.5 * (1.0 - wp.cos(0.5 * a_o))
        r_p = wp.exp(-d.lam_p[w] * x_p)
        r_r = wp.exp(-d.lam_r[w] * e_r)
        r_wp = wp.exp(-lam[wp.static(TERM["wp"])] * x_wp)
        r_wr = wp.exp(-lam[wp.static(TERM["wr"])] * x_wr)
        r_op = wp.exp(-lam[wp.static(TERM["op"])] * x_op)
        r_or = wp.exp(-lam[wp.static(TERM["or"])] * x_or)
        r_int = wp.exp(-li * x_int)
        r_c = wp.exp(-lam[wp.static(TERM["contact"])] * e_c)
        d.reward_terms[w, wp.static(TERM["p"])] = r_p
        d.reward_terms[w, wp.static(TERM["r"])] = r_r
        d.reward_terms[w, wp.static(TERM["wp"])] = r_wp
        d.reward_terms[w, wp.static(TERM["wr"])] = r_wr
        d.reward_terms[w, wp.static(TERM["op"])] = r_op
        d.reward_terms[w, wp.static(TERM["or"])] = r_or
        d.reward_terms[w, wp.static(TERM["interact"])] = r_int
        d.reward_terms[w, wp.static(TERM["contact"])] = r_c
        d.reward[w] = r_p * r_r * r_wp * r_wr * r_op * r_or * r_int * r_c

        e_op_m = wp.sqrt(e_op)
        d.metrics[w, 0] = e_op_m
        d.metrics[w, 1] = a_o
        d.metrics[w, 2] = e_h
        d.metrics[w, 3] = wp.sqrt(e_wp)
        d.metrics[w, 4] = 1.0 - mismatch / float(wp.max(m.num_tips, 1))
        ok = int(0)
        if e_op_m < m.success_op and e_h < m.success_h and a_o < m.success_or:
            ok = 1
        d.frame_success[w] = ok
        bad = int(0)
        if e_op_m > m.fail_op or e_h > m.fail_h or a_o > m.fail_or:
            bad = 1
        d.failed[w] = bad

    return compute_reward_kernel


reward_keypoints_kernel = _make_reward_keypoints_kernel(False)
"""Per (world, hand keypoint) rows of the reward, one object shared by every world."""
reward_keypoints_multi_object_kernel = _make_reward_keypoints_kernel(True)
"""The same with one object per slot of the world pattern (``obj_kp`` [P, M])."""
compute_reward_kernel = _make_compute_reward_kernel(False)
"""The per-world reward, errors, success and failure, one object shared by every world."""
compute_reward_multi_object_kernel = _make_compute_reward_kernel(True)
"""The same with one object per slot of the world pattern (``obj_kp`` [P, M], moments [P])."""


def object_keypoint_moments(obj_kp) -> tuple:
    """The first and second moments of the object keypoints, ``(Σ p_m, Σ p_m p_mᵀ)`` as ``(wp.vec3, wp.mat33)``, summed
    in float64: :data:`compute_reward_kernel` sums the object-keypoint errors from them in closed form."""
    p = np.asarray(obj_kp, dtype=np.float64).reshape(-1, 3)
    return wp.vec3(*p.sum(axis=0).tolist()), wp.mat33(*(p.T @ p).ravel().tolist())


def object_keypoint_moment_rows(obj_kp, device) -> tuple:
    """:func:`object_keypoint_moments` of each row of ``obj_kp`` [P, M, 3] (one object per slot of the world pattern),
    as device arrays ``(wp.array[wp.vec3] [P], wp.array[wp.mat33] [P])``."""
    p = np.asarray(obj_kp, dtype=np.float64).reshape(len(obj_kp), -1, 3)
    m2 = np.einsum("pmi,pmj->pij", p, p)
    return (wp.array(p.sum(axis=1).astype(np.float32), dtype=wp.vec3, device=device),
            wp.array(m2.astype(np.float32), dtype=wp.mat33, device=device))


def launch_reward(m: ModelStruct, d: DataStruct, ref: ReferenceStruct, sim: PhysicsStruct, obj_kp: wp.array, obj_kp_sum=None,
                  obj_kp_m2=None, record_cmd: bool = False) -> list:
    """Launch the reward's two kernels (per (world, keypoint), then per world) over ``m.num_envs`` worlds on the
    structures' kernel sides: they read the model, the reference, the body poses and joints in ``sim``, ``d``'s contacts, frames, λ_p, λ_r and scratch rows
    (``kp_err`` [N, K] vec3, ``kp_dmin2`` [N, K]) and write ``d``'s reward, reward_terms, metrics, frame_success and
    failed. ``obj_kp`` is [M], or [P, M] with one object per slot of the world pattern (world w reads row w % P, and
    the multi-object kernels run); ``obj_kp_sum``, ``obj_kp_m2``: its :func:`object_keypoint_moments` (with [P, M]
    keypoints :func:`object_keypoint_moment_rows`), computed here if None (a device-to-host copy: callers that launch
    often pass them). ``d.hand_contact`` may be null unless ``m.contact_form`` is 1. Returns the launches
    (``wp.Launch`` objects with ``record_cmd``).

    A one-launch variant with tile reductions, one 32-thread block per world, was no faster and was removed
    (docs/experiments/kernel-microbenchmarks.md).

    Raises:
        ValueError: ``m.contact_form`` is 1 and ``d.hand_contact`` is null.
    """
    if m.contact_form == 1 and d.hand_contact is None:
        raise ValueError("launch_reward: contact_form 1 needs d.hand_contact")
    multi = obj_kp.ndim == 2
    device = d.reward.device
    if obj_kp_sum is None or obj_kp_m2 is None:  # a device-to-host copy
        kp = obj_kp.numpy()
        obj_kp_sum, obj_kp_m2 = object_keypoint_moment_rows(kp, device) if multi else object_keypoint_moments(kp)
    first = wp.launch(
        reward_keypoints_multi_object_kernel if multi else reward_keypoints_kernel,
        dim=(m.num_envs, m.kp_body.shape[0]),
        inputs=[m, obj_kp, ref, sim, d],
        device=device,
        record_cmd=record_cmd,
    )
    second = wp.launch(
        compute_reward_multi_object_kernel if multi else compute_reward_kernel,
        dim=m.num_envs,
        block_dim=PER_WORLD_BLOCK_DIM,
        inputs=[m, obj_kp, obj_kp_sum, obj_kp_m2, ref, sim, d],
        device=device,
        record_cmd=record_cmd,
    )
    return [first, second]


def compute_reward(m: MdpModel, d: MdpData, ref: Reference, state) -> None:
    """Fill ``d.reward``, ``d.reward_terms``, ``d.metrics``, ``d.frame_success``, ``d.failed`` from ``state`` (a
    Newton ``State``)."""
    launch_reward(m.struct, d.struct, ref.struct, physics(state), m.obj_kp, m.obj_kp_sum, m.obj_kp_m2)
