"""hot_warp.rotations against SciPy's Rotation (xyzw, the same order), with NumPy arrays and torch tensors."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation as Rot
from scipy.spatial.transform import Slerp

from hot_warp import rotations as R

TORCH_DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def quats(n, seed=0):
    return Rot.random(n, random_state=seed).as_quat()


def same_rotation(q1, q2, atol=1e-9):
    """Rows equal up to sign."""
    d = np.minimum(np.abs(q1 - q2).max(axis=-1), np.abs(q1 + q2).max(axis=-1))
    return bool(np.all(d < atol))


def test_product_rotate_matrix_conj_against_scipy():
    a, b = quats(64, 1), quats(64, 2)
    v = np.random.default_rng(0).normal(size=(64, 3))
    assert same_rotation(R.quat_mul(a, b), (Rot.from_quat(a) * Rot.from_quat(b)).as_quat())
    np.testing.assert_allclose(R.quat_rotate(a, v), Rot.from_quat(a).apply(v), atol=1e-12)
    np.testing.assert_allclose(R.quat_to_matrix(a), Rot.from_quat(a).as_matrix(), atol=1e-12)
    assert same_rotation(R.quat_conj(a), Rot.from_quat(a).inv().as_quat())
    np.testing.assert_allclose(np.linalg.norm(R.quat_normalize(3.0 * a), axis=-1), 1.0, atol=1e-12)


def test_broadcasting_and_single_quaternions():
    a, b = quats(5, 3), quats(1, 4)[0]
    np.testing.assert_allclose(R.quat_mul(a, b), np.stack([R.quat_mul(q, b) for q in a]), atol=1e-15)
    np.testing.assert_allclose(R.quat_rotate(b, np.eye(3)), Rot.from_quat(b).apply(np.eye(3)), atol=1e-12)
    assert R.quat_to_matrix([0.0, 0.0, 0.0, 1.0]).shape == (3, 3)


def test_from_matrix_covers_every_branch():
    # near 180° about each axis and near identity: each branch of Shepperd's method
    rots = Rot.from_rotvec(np.array([[3.1, 0.0, 0.0], [0.0, 3.1, 0.0], [0.0, 0.0, 3.1], [0.01, 0.02, 0.0]]))
    q = np.concatenate([quats(64, 5), rots.as_quat()])
    m = Rot.from_quat(q).as_matrix()
    out = R.quat_from_matrix(m)
    assert np.all(out[:, 3] >= 0.0)
    assert same_rotation(out, q)
    assert same_rotation(R.quat_from_matrix(m[0]), q[0])


def test_rotvec_axis_angle_and_angles_against_scipy():
    q = quats(64, 6)
    rv = Rot.from_quat(q).as_rotvec()
    assert same_rotation(R.quat_from_rotvec(rv), q)
    np.testing.assert_allclose(R.quat_to_rotvec(q), rv, atol=1e-10)
    np.testing.assert_allclose(R.quat_to_rotvec(-q), rv, atol=1e-10)
    np.testing.assert_allclose(R.quat_from_rotvec(np.zeros(3)), [0.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(R.quat_to_rotvec([0.0, 0.0, 0.0, 1.0]), np.zeros(3))
    axis, angle = np.array([1.0, 2.0, -0.5]), 0.7
    assert same_rotation(R.quat_from_axis_angle(axis, angle), Rot.from_rotvec(axis / np.linalg.norm(axis) * angle).as_quat())
    np.testing.assert_allclose(R.quat_angle(q), Rot.from_quat(q).magnitude(), atol=1e-10)
    p = quats(64, 7)
    np.testing.assert_allclose(R.quat_angle(q, p), (Rot.from_quat(q).inv() * Rot.from_quat(p)).magnitude(), atol=1e-10)
    np.testing.assert_allclose(R.quat_angle(q, 2.0 * q), 0.0, atol=1e-7)


def test_euler_xyz_is_intrinsic_xyz():
    e = np.random.default_rng(1).uniform([-3.0, -1.5, -3.0], [3.0, 1.5, 3.0], size=(64, 3))
    q = R.quat_from_euler_xyz(e)
    assert same_rotation(q, Rot.from_euler("XYZ", e).as_quat())
    np.testing.assert_allclose(R.euler_xyz_from_quat(q), e, atol=1e-9)
    assert same_rotation(R.yaw_quat(e[:, 0]), Rot.from_euler("z", e[:, :1]).as_quat())


def test_between_random_slerp_and_poses():
    rng = np.random.default_rng(2)
    for a, b in [rng.normal(size=(2, 3)) for _ in range(8)] + [(np.array([0, 0, 1.0]), np.array([0, 0, -2.0]))]:
        np.testing.assert_allclose(R.quat_rotate(R.quat_between(a, b), a / np.linalg.norm(a)), b / np.linalg.norm(b), atol=1e-12)
    q = R.random_quat(rng, 256)
    assert q.shape == (256, 4) and np.all(q[:, 3] >= 0.0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)
    assert R.random_quat(rng).shape == (4,)
    q0, q1 = quats(2, 8)
    s = np.linspace(0.0, 1.0, 11)
    assert same_rotation(R.slerp(q0, q1, s), Slerp([0.0, 1.0], Rot.from_quat([q0, q1]))(s).as_quat())
    p, qa = rng.normal(size=3), quats(1, 9)[0]
    pi, qi = R.pose_inv(p, qa)
    pp, qq = R.pose_mul(p, qa, pi, qi)
    np.testing.assert_allclose(pp, 0.0, atol=1e-12)
    assert same_rotation(qq, np.array([0.0, 0.0, 0.0, 1.0]))


@pytest.mark.parametrize("device", TORCH_DEVICES)
def test_torch_tensors_give_the_numpy_results(device):
    q, p = quats(32, 10), quats(32, 11)
    v = np.random.default_rng(3).normal(size=(32, 3))
    t = lambda x: torch.tensor(x, dtype=torch.float64, device=device)  # noqa: E731
    cases = [
        (R.quat_mul, (q, p)), (R.quat_conj, (q,)), (R.quat_normalize, (2.0 * q,)), (R.quat_rotate, (q, v)),
        (R.quat_to_matrix, (q,)), (R.quat_from_rotvec, (v,)), (R.quat_to_rotvec, (q,)), (R.quat_angle, (q,)),
        (R.quat_angle, (q, p)), (R.quat_from_euler_xyz, (v,)), (R.euler_xyz_from_quat, (q,)), (R.yaw_quat, (v[:, 0],)),
        (R.quat_from_axis_angle, (v, v[:, 0])),
    ]
    for fn, args in cases:
        out = fn(*(t(a) for a in args))
        assert isinstance(out, torch.Tensor) and out.device.type == device and out.dtype == torch.float64, fn.__name__
        np.testing.assert_allclose(out.cpu().numpy(), fn(*args), atol=1e-12, err_msg=fn.__name__)
    qb = t(quats(12, 12).reshape(4, 3, 4))
    np.testing.assert_allclose(R.quat_rotate(qb, t(v[:3])).cpu().numpy(), R.quat_rotate(qb.cpu().numpy(), v[:3]), atol=1e-12)
    f32 = R.quat_mul(torch.tensor(q, dtype=torch.float32, device=device), torch.tensor(p, dtype=torch.float32, device=device))
    assert f32.dtype == torch.float32
