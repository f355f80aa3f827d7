"""Host-side rotations: quaternions xyzw (Warp's and Newton's order), z-up, angles in radians.

Every function broadcasts over leading dimensions. Most take NumPy arrays (or anything ``np.asarray`` accepts,
computed in float64) or torch tensors (dtype and device kept) and return the same kind; ``quat_from_matrix``,
``quat_between``, ``random_quat`` and ``slerp`` are NumPy only. The kernel-side versions are in ``kernels/math.py``.
"""

from __future__ import annotations

import math
import sys
from types import SimpleNamespace

import numpy as np

# elementwise functions: namespace name -> (NumPy name, torch name)
_ELEMENTWISE = {
    "where": ("where", "where"),
    "sin": ("sin", "sin"),
    "cos": ("cos", "cos"),
    "atan2": ("arctan2", "atan2"),
    "asin": ("arcsin", "asin"),
    "abs": ("abs", "abs"),
    "clip": ("clip", "clamp"),
    "zeros_like": ("zeros_like", "zeros_like"),
}

_NUMPY = SimpleNamespace(
    stack=lambda xs, axis=-1: np.stack(xs, axis=axis),
    cat=lambda xs: np.concatenate(xs, axis=-1),
    cross=lambda a, b: np.cross(a, b),
    norm=lambda x: np.linalg.norm(x, axis=-1, keepdims=True),
    clamp_min=lambda x, lo: np.maximum(x, lo),
    **{k: getattr(np, n) for k, (n, _) in _ELEMENTWISE.items()},
)


def _torch_ns(torch):
    return SimpleNamespace(
        stack=lambda xs, axis=-1: torch.stack(xs, dim=axis),
        cat=lambda xs: torch.cat(xs, dim=-1),
        cross=lambda a, b: torch.linalg.cross(*torch.broadcast_tensors(a, b), dim=-1),
        norm=lambda x: torch.linalg.vector_norm(x, dim=-1, keepdim=True),
        clamp_min=lambda x, lo: torch.clamp_min(x, lo),
        **{k: getattr(torch, n) for k, (_, n) in _ELEMENTWISE.items()},
    )


def _lib(*xs):
    """The array namespace for ``xs`` and ``xs`` converted to it: torch if any is a tensor, else NumPy float64."""
    torch = sys.modules.get("torch")  # a tensor implies torch is imported; NumPy callers never import it
    ref = next((x for x in xs if torch is not None and isinstance(x, torch.Tensor)), None)
    if ref is None:
        return _NUMPY, [np.asarray(x, dtype=np.float64) for x in xs]
    return _torch_ns(torch), [torch.as_tensor(x, dtype=ref.dtype, device=ref.device) for x in xs]


def quat_mul(a, b):
    """Hamilton product a ⊗ b of quaternions [..., 4] (rotation b first, then a)."""
    xp, (a, b) = _lib(a, b)
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return xp.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def quat_conj(q):
    """Conjugate [..., 4] (the inverse of a unit quaternion)."""
    xp, (q,) = _lib(q)
    return xp.cat([-q[..., :3], q[..., 3:]])


def quat_normalize(q):
    """Unit quaternions [..., 4]."""
    xp, (q,) = _lib(q)
    return q / xp.clamp_min(xp.norm(q), 1e-30)


def quat_rotate(q, v):
    """Vectors v [..., 3] rotated by unit quaternions q [..., 4]."""
    xp, (q, v) = _lib(q, v)
    u, w = q[..., :3], q[..., 3:]
    t = 2.0 * xp.cross(u, v)
    return v + w * t + xp.cross(u, t)


def quat_to_matrix(q):
    """Rotation matrices [..., 3, 3] of unit quaternions [..., 4] (columns: the rotated basis vectors)."""
    xp, (q,) = _lib(q)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return xp.stack(
        [
            xp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)]),
            xp.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)]),
            xp.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]),
        ],
        axis=-2,
    )


def quat_from_matrix(m) -> np.ndarray:
    """Unit quaternions [..., 4] with w >= 0 of rotation matrices [..., 3, 3] (NumPy)."""
    m = np.asarray(m, dtype=np.float64)
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    tr = m00 + m11 + m22
    # one branch per largest component: w if the trace is positive, else that of the largest diagonal entry
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.sqrt(tr + 1.0) * 2
        qw = np.stack([(m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s], -1)
        s = np.sqrt(1.0 + m00 - m11 - m22) * 2
        qx = np.stack([0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s], -1)
        s = np.sqrt(1.0 + m11 - m00 - m22) * 2
        qy = np.stack([(m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s], -1)
        s = np.sqrt(1.0 + m22 - m00 - m11) * 2
        qz = np.stack([(m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s], -1)
    x_max = (m00 > m11) & (m00 > m22)
    q = np.where((tr > 0)[..., None], qw, np.where(x_max[..., None], qx, np.where((m11 > m22)[..., None], qy, qz)))
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:] < 0.0, -q, q)


def quat_from_axis_angle(axis, angle):
    """Rotation by ``angle`` [rad] [...] about ``axis`` [..., 3] (normalised here)."""
    xp, (axis, angle) = _lib(axis, angle)
    axis = axis / xp.norm(axis)
    half = 0.5 * angle[..., None]
    return xp.cat([axis * xp.sin(half), xp.cos(half)])


def quat_from_rotvec(r):
    """Quaternions [..., 4] of rotation vectors r [..., 3] (axis · angle [rad])."""
    xp, (r,) = _lib(r)
    angle = xp.norm(r)
    half = 0.5 * angle
    k = xp.where(angle > 1e-12, xp.sin(half) / xp.clamp_min(angle, 1e-12), 0.5)  # sin(x/2)/x -> 1/2 at 0
    return xp.cat([r * k, xp.cos(half)])


def quat_to_rotvec(q):
    """Rotation vectors [..., 3] (axis · angle, angle in [0, π]) of quaternions [..., 4]."""
    xp, (q,) = _lib(q)
    q = xp.where(q[..., 3:] < 0.0, -q, q)
    s = xp.norm(q[..., :3])
    angle = 2.0 * xp.atan2(s, q[..., 3:])
    return q[..., :3] * xp.where(s > 1e-12, angle / xp.clamp_min(s, 1e-12), 2.0)


def quat_angle(q0, q1=None):
    """Rotation angle [rad] in [0, π] of q0 [..., 4], or the geodesic angle between q0 and q1 (any norm)."""
    r = q0 if q1 is None else quat_mul(quat_conj(q0), q1)
    xp, (r,) = _lib(r)
    # atan2 stays accurate near zero, where arccos of the dot product does not
    return 2.0 * xp.atan2(xp.norm(r[..., :3])[..., 0], xp.abs(r[..., 3]))


def quat_from_euler_xyz(e):
    """Quaternions [..., 4] of the intrinsic rotation Rx(a)·Ry(b)·Rz(c), e = (a, b, c) [..., 3] [rad] (the wrist
    D6 joint's coordinates)."""
    xp, (e,) = _lib(e)
    s, c = xp.sin(0.5 * e), xp.cos(0.5 * e)
    zero = xp.zeros_like(s[..., 0])
    qx = xp.stack([s[..., 0], zero, zero, c[..., 0]])
    qy = xp.stack([zero, s[..., 1], zero, c[..., 1]])
    qz = xp.stack([zero, zero, s[..., 2], c[..., 2]])
    return quat_mul(quat_mul(qx, qy), qz)


def euler_xyz_from_quat(q):
    """Intrinsic X-Y-Z angles (a, b, c) [..., 3] [rad] with R = Rx(a)·Ry(b)·Rz(c) of unit quaternions [..., 4];
    b in [-π/2, π/2]."""
    xp, (q,) = _lib(q)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    m00 = 1 - 2 * (y * y + z * z)
    m01 = 2 * (x * y - w * z)
    m02 = 2 * (x * z + w * y)
    m12 = 2 * (y * z - w * x)
    m22 = 1 - 2 * (x * x + y * y)
    return xp.stack([xp.atan2(-m12, m22), xp.asin(xp.clip(m02, -1.0, 1.0)), xp.atan2(-m01, m00)])


def yaw_quat(yaw):
    """Rotations about the world z axis by ``yaw`` [rad] [...]."""
    xp, (yaw,) = _lib(yaw)
    zero = xp.zeros_like(yaw)
    return xp.stack([zero, zero, xp.sin(0.5 * yaw), xp.cos(0.5 * yaw)])


def quat_between(a, b) -> np.ndarray:
    """Shortest-arc rotation [4] taking direction ``a`` [3] to direction ``b`` [3] (NumPy); for opposite
    directions, π about an axis perpendicular to ``a``."""
    a = np.asarray(a, dtype=np.float64) / np.linalg.norm(a)
    b = np.asarray(b, dtype=np.float64) / np.linalg.norm(b)
    c = float(np.dot(a, b))
    if c < -1.0 + 1e-9:
        perp = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        return np.concatenate([perp / np.linalg.norm(perp), [0.0]])
    q = np.concatenate([np.cross(a, b), [1.0 + c]])
    return q / np.linalg.norm(q)


def random_quat(rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Uniformly distributed rotations (Shoemake) with w >= 0: [4], or [n, 4] (NumPy)."""
    u = rng.random((1 if n is None else n, 3))
    a, b = np.sqrt(1.0 - u[:, 0]), np.sqrt(u[:, 0])
    q = np.stack(
        [a * np.sin(2 * np.pi * u[:, 1]), a * np.cos(2 * np.pi * u[:, 1]), b * np.sin(2 * np.pi * u[:, 2]), b * np.cos(2 * np.pi * u[:, 2])],
        axis=-1,
    )
    q = np.where(q[:, 3:] < 0, -q, q)
    return q[0] if n is None else q


def slerp(q0, q1, s) -> np.ndarray:
    """Spherical linear interpolation along the shorter arc (NumPy).

    Args:
        q0: start quaternion [4].
        q1: end quaternion [4].
        s: interpolation parameters [N] in [0, 1].

    Returns:
        [N, 4] unit quaternions; ``s = 0`` gives ``q0`` exactly, ``s = 1`` gives ``±q1`` (the sign of ``q0``'s
        hemisphere), so consecutive outputs never flip sign.
    """
    q0 = quat_normalize(q0)
    q1 = quat_normalize(q1)
    s = np.asarray(s, dtype=np.float64)[:, None]
    d = float(np.dot(q0, q1))
    if d < 0.0:
        q1, d = -q1, -d
    if d > 0.9995:
        return quat_normalize(q0 + s * (q1 - q0))
    theta = math.acos(min(d, 1.0))
    st = math.sin(theta)
    return (np.sin((1.0 - s) * theta) / st) * q0 + (np.sin(s * theta) / st) * q1


def pose_mul(pa, qa, pb, qb):
    """Composed pose a ∘ b (b's frame mapped into a's parent frame): (position [..., 3] [m], quaternion [..., 4])."""
    _, (pa, qa, pb, qb) = _lib(pa, qa, pb, qb)
    return pa + quat_rotate(qa, pb), quat_mul(qa, qb)


def pose_inv(p, q):
    """Inverse pose: (position [..., 3] [m], quaternion [..., 4])."""
    _, (p, q) = _lib(p, q)
    qi = quat_conj(q)
    return -quat_rotate(qi, p), qi
