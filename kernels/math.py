"""Small Warp functions shared by the MDP kernels (quaternions are xyzw, Warp's order)."""

from typing import Any

import warp as wp

from .types import DataStruct

wp.set_module_options({"enable_backward": False})

PER_WORLD_BLOCK_DIM = 64
"""Threads per block of the one-thread-per-world MDP kernels: 16,384 worlds in blocks of 256 fill only 64 blocks,
fewer than an H100's 132 SMs; blocks of 64 give every SM work (not yet measured on a GPU)."""


@wp.func
def quat_to_6d(q: wp.quat):
    """The first two columns of the rotation matrix (a continuous rotation encoding, Zhou et al. 2019)."""
    c0 = wp.quat_rotate(q, wp.vec3(1.0, 0.0, 0.0))
    c1 = wp.quat_rotate(q, wp.vec3(0.0, 1.0, 0.0))
    return c0, c1


@wp.func
def quat_angle(q: wp.quat) -> float:
    """Rotation angle of a unit quaternion in [0, pi] [rad] (atan2 form: exact near the identity in float32)."""
    return 2.0 * wp.atan2(wp.length(wp.vec3(q[0], q[1], q[2])), wp.abs(q[3]))


@wp.func
def quat_from_rotvec(v: wp.vec3) -> wp.quat:
    """Quaternion of the rotation vector ``v`` (axis * angle [rad])."""
    angle = wp.length(v)
    if angle < 1.0e-9:
        return wp.quat_identity()
    return wp.quat_from_axis_angle(v / angle, angle)


@wp.func
def quat_to_rotvec(q: wp.quat) -> wp.vec3:
    """Rotation vector (axis * angle, angle in [0, pi]) of a unit quaternion."""
    v = wp.vec3(q[0], q[1], q[2])
    s = wp.length(v)
    if s < 1.0e-9:
        return v * 2.0
    w = q[3]
    if w < 0.0:
        v = -v
        w = -w
    return v * (2.0 * wp.atan2(s, w) / s)


@wp.func
def wrap_near(angle: float, ref: float) -> float:
    """``angle`` shifted by a multiple of 2*pi to lie within pi of ``ref``."""
    two_pi = 6.283185307179586
    return angle + two_pi * wp.round((ref - angle) / two_pi)


@wp.func
def euler_xyz_from_quat(q: wp.quat) -> wp.vec3:
    """Intrinsic X-Y-Z angles (a, b, c) with R = Rx(a) Ry(b) Rz(c) — the wrist D6 joint's coordinates."""
    m = wp.quat_to_matrix(q)
    sb = wp.clamp(m[0, 2], -1.0, 1.0)
    b = wp.asin(sb)
    a = wp.atan2(-m[1, 2], m[2, 2])
    c = wp.atan2(-m[0, 1], m[0, 0])
    return wp.vec3(a, b, c)


@wp.func
def euler_xyz_rates(q0: wp.quat, q1: wp.quat, fps: float) -> wp.vec3:
    """Finite-difference rates of the intrinsic X-Y-Z angles from q0 to q1 over 1/fps [rad/s]; a and c unwrapped
    (b lies in [-pi/2, pi/2])."""
    e0 = euler_xyz_from_quat(q0)
    e1 = euler_xyz_from_quat(q1)
    return wp.vec3(wrap_near(e1[0], e0[0]) - e0[0], e1[1] - e0[1], wrap_near(e1[2], e0[2]) - e0[2]) * fps


@wp.func
def quat_from_euler_xyz(e: wp.vec3) -> wp.quat:
    qx = wp.quat_from_axis_angle(wp.vec3(1.0, 0.0, 0.0), e[0])
    qy = wp.quat_from_axis_angle(wp.vec3(0.0, 1.0, 0.0), e[1])
    qz = wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), e[2])
    return qx * qy * qz


@wp.func
def frame_and_next(d: DataStruct, w: int):
    """World ``w``'s reference frame and the next one, held at the episode's last frame."""
    t = d.env_frame[w]
    return t, wp.min(t + 1, d.env_last[w])


def make_slot_readers(multi_object: bool):
    """Readers of a per-object table, so that a kernel and its multi-object twin share one code path: the table is
    [P, M] with one row per slot of the world pattern (``multi_object``: world ``w`` reads row ``w % P``) or [M],
    shared by every world (one object). Returns ``(slot_row, row_len, row_item)``: ``slot_row(a, w)`` is world
    ``w``'s row (0 when shared), ``row_len(a)`` is M and ``row_item(a, row, m)`` is entry ``m`` of that row."""
    Rows = wp.array2d[Any] if multi_object else wp.array[Any]

    @wp.func
    def slot_row(a: Rows, w: int) -> int:
        if wp.static(multi_object):
            return w % a.shape[0]
        else:
            return 0

    @wp.func
    def row_len(a: Rows) -> int:
        if wp.static(multi_object):
            return a.shape[1]
        else:
            return a.shape[0]

    @wp.func
    def row_item(a: Rows, row: int, m: int):
        if wp.static(multi_object):
            return a[row, m]
        else:
            return a[m]

    return slot_row, row_len, row_item
