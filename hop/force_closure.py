"""Ferrari–Canny grasp quality: an independent force-closure check for synthesised grasps.

The optimiser in :mod:`.grasp_synthesis` minimises DexGraspNet's relaxed residual ``||G c||²`` (unit normal
forces summing to a zero wrench). That is a proxy; this module checks the real property. Each contact i at
point ``p_i`` with inward unit normal ``n_i`` can push with any force inside its Coulomb friction cone,
linearised as a pyramid of ``edges`` unit-normal-force generators ``f_ij = n_i + mu (cos a_j t1 + sin a_j t2)``.
Each generator gives a primitive wrench ``w_ij = [f_ij, (p_i - com) x f_ij / L]`` (torque divided by a
characteristic length ``L`` so both halves are in newtons). The grasp wrench space is the convex hull of all
``w_ij`` (Ferrari & Canny 1992, the L∞ / "sum of normal forces ≤ 1" variant); the grasp is in force closure
iff the origin lies strictly inside, and ε is the radius of the largest origin-centred ball inside the hull.
"""

from __future__ import annotations

import numpy as np


def friction_cone_wrenches(points, normals, mu: float = 0.8, edges: int = 8, com=(0.0, 0.0, 0.0), torque_scale: float | None = None) -> np.ndarray:
    """Primitive contact wrenches of linearised friction cones.

    Args:
        points: contact points [C, 3] [m] (object frame).
        normals: inward unit normals [C, 3].
        mu: Coulomb friction coefficient.
        edges: pyramid edges per cone.
        com: object centre of mass [3] [m], the torque reference.
        torque_scale: characteristic length L [m] dividing the torques; defaults to the largest contact
            distance from ``com`` (so ε does not depend on the object's size).

    Returns:
        [C * edges, 6] wrenches (force [N], torque / L [N]) for unit normal force.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    r = p - np.asarray(com, dtype=np.float64)
    length = float(torque_scale) if torque_scale else float(max(np.linalg.norm(r, axis=-1).max(), 1e-6))
    helper = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
    t2 = np.cross(n, t1)
    ang = 2.0 * np.pi * np.arange(edges) / edges
    f = n[:, None, :] + mu * (np.cos(ang)[None, :, None] * t1[:, None, :] + np.sin(ang)[None, :, None] * t2[:, None, :])
    tau = np.cross(r[:, None, :], f) / length
    return np.concatenate([f, tau], axis=-1).reshape(-1, 6)


def ferrari_canny(points, normals, mu: float = 0.8, edges: int = 8, com=(0.0, 0.0, 0.0), torque_scale: float | None = None) -> float:
    """Ferrari–Canny ε of a grasp (0 when not in force closure).

    Args:
        points: contact points [C, 3] [m] in the object frame.
        normals: inward unit normals [C, 3] at the contacts.
        mu: friction coefficient (default 0.8).
        edges: friction-pyramid edges per contact (default 8).
        com: torque reference point [3] [m] (the object's centre of mass; the origin of the object frame).
        torque_scale: characteristic length [m] dividing torques; see :func:`friction_cone_wrenches`.

    Returns:
        ε [N per unit total normal force]: the distance from the origin to the nearest facet of the convex hull
        of the primitive wrenches, or 0.0 if the origin is outside (or on) the hull or the hull is degenerate
        (fewer than 6 independent wrench directions).
    """
    from scipy.spatial import ConvexHull, QhullError  # noqa: PLC0415

    w = friction_cone_wrenches(points, normals, mu, edges, com, torque_scale)
    if w.shape[0] < 7 or np.linalg.matrix_rank(w - w.mean(0), tol=1e-9) < 6:
        return 0.0
    try:
        hull = ConvexHull(w)
    except QhullError:
        return 0.0
    # facets: normal · x + offset <= 0 inside, |normal| = 1; the origin's signed distance is offset
    offsets = hull.equations[:, -1]
    if np.any(offsets >= 0.0):
        return 0.0
    return float(-offsets.max())
