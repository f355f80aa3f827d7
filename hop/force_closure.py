"""Ferrari–Canny grasp quality: an independent force-closure check for synthesised grasps.

The optimiser in :mod:`.grasp_synthesis` minimises DexGraspNet's relaxed residual ``||G c||²`` (unit normal
forces summing to a zero wrench). That is a proxy; this module checks the real property. Each contact i at
point ``p_i`` with inward unit normal ``n_i`` can push with any force inside its Coulomb friction cone,
linearised as a pyramid of ``edges`` unit-normal-force generators ``f_ij = n_i + mu (cos a_j t1 + sin a_j t2)``.
Each generator gives a primitive wrench ``w_ij = [f_ij, (p_i - com) x f_ij / L]`` (torque divided by a
characteristic length ``L`` so both halves are in newtons). The grasp wrench space is the convex hull of all
``w_ij`` (Ferrari & Canny 1992, the L∞ / "sum of normal forces ≤ 1" variant); the grasp is in force closure
iff the origin lies strictly inside, and ε is the radius of the largest origin-centred ball inside the hull.

:func:`grasp_epsilons` and :func:`force_closure_summary` apply it to a grasp set: at the contacts the hold test
recorded (``hold_contact_*``, the force-carrying hand–object contacts of the simulation, palm and links included) or
at the synthesis' chosen contacts, with the object's friction (:func:`object_friction`).
"""

from __future__ import annotations

import numpy as np

from hot_warp.assets.errors import AssetError
from hot_warp.assets.library import object_meta
from hot_warp.assets.objects import build_object

CONTACT_SOURCES = ("stored", "hold", "synthesis")
"""Which contacts :func:`grasp_epsilons` checks: ``hold`` the hold test's recorded contacts (NaN where none are
recorded), ``synthesis`` the synthesised ``contact_points``/``contact_normals``, ``stored`` the hold contacts where a
grasp has them, else the synthesised ones."""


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
    from scipy.spatial import ConvexHull, QhullError  # noqa: PLC0415  (scipy: optional, the dev extra)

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


def in_force_closure(points, normals, mu: float = 0.8, edges: int = 8, com=(0.0, 0.0, 0.0), torque_scale: float | None = None) -> bool:
    """Whether a grasp is in force closure (the sign of :func:`ferrari_canny`'s ε), about 10× faster: the primitive
    wrenches span the 6D wrench space and some combination of them with every weight ≥ 1 is zero (an LP feasibility
    problem; the origin is interior to their hull iff a strictly positive combination vanishes). Arguments as for
    :func:`ferrari_canny`."""
    from scipy.optimize import linprog  # noqa: PLC0415  (scipy: optional, the dev extra)

    w = friction_cone_wrenches(points, normals, mu, edges, com, torque_scale)
    if w.shape[0] < 7 or np.linalg.matrix_rank(w, tol=1e-9) < 6:
        return False
    res = linprog(np.zeros(len(w)), A_eq=w.T, b_eq=np.zeros(6), bounds=[(1.0, None)] * len(w), method="highs")
    return bool(res.status == 0)


def object_friction(obj: str) -> float:
    """The Coulomb friction coefficient of an object asset (its metadata's ``friction``; a procedural object that is
    not installed: the library's value)."""
    try:
        return float(object_meta(obj)["friction"])
    except AssetError:
        return float(build_object(obj).friction)


def grasp_epsilons(grasps, mu: float | None = None, contacts: str = "stored", edges: int = 8) -> np.ndarray:
    """Ferrari–Canny ε [G] of every grasp of a :class:`~hot_warp.hop.grasp_set.GraspSet`.

    Args:
        grasps: the set (object frame; torques about its origin, the centre of mass).
        mu: friction coefficient (None: the object's, :func:`object_friction`).
        contacts: one of :data:`CONTACT_SOURCES`.
        edges: friction-pyramid edges per contact.

    Returns:
        ε per grasp (0 = not in force closure; NaN for ``contacts="hold"`` where no contact is recorded).
    """
    if contacts not in CONTACT_SOURCES:
        raise ValueError(f"grasp_epsilons: contacts must be one of {', '.join(CONTACT_SOURCES)}, got {contacts!r}")
    mu = object_friction(grasps.object) if mu is None else float(mu)
    on = (grasps.hold_contact_body >= 0) & (grasps.hold_contact_force > 0.0)  # [G, M]
    out = np.zeros(len(grasps))
    for i in range(len(grasps)):
        if contacts != "synthesis" and on[i].any():
            out[i] = ferrari_canny(grasps.hold_contact_points[i][on[i]], grasps.hold_contact_normals[i][on[i]], mu, edges)
        elif contacts == "hold":
            out[i] = np.nan
        else:
            out[i] = ferrari_canny(grasps.contact_points[i], grasps.contact_normals[i], mu, edges)
    return out


def force_closure_summary(grasps, mu: float | None = None, held_only: bool = True) -> dict:
    """Force-closure share and ε quantiles of a grasp set's (held) grasps, at the stored contacts (the hold test's where
    recorded) and at the synthesised ones.

    Returns:
        ``{"mu", "grasps", "with_hold_contacts", "stored": {...}, "synthesis": {...}}``, each part ``{"force_closure"
        (share with ε > 0), "epsilon_p10", "epsilon_median", "epsilon_p90"}`` (None for an empty set); ``grasps`` counts
        the grasps summarised (the held ones with ``held_only``).
    """
    sel = grasps.subset(np.flatnonzero(grasps.held)) if held_only else grasps
    mu = object_friction(grasps.object) if mu is None else float(mu)
    has = ((sel.hold_contact_body >= 0) & (sel.hold_contact_force > 0.0)).any(axis=1)
    out = {"mu": mu, "grasps": len(sel), "with_hold_contacts": int(has.sum())}
    for source in ("stored", "synthesis"):
        eps = grasp_epsilons(sel, mu, source)
        q = np.quantile(eps, [0.1, 0.5, 0.9]) if len(eps) else [None] * 3
        out[source] = {"force_closure": float(np.mean(eps > 0.0)) if len(eps) else None,
                       **{k: (float(v) if v is not None else None) for k, v in zip(("epsilon_p10", "epsilon_median", "epsilon_p90"), q, strict=True)}}
    return out


def format_force_closure(summary: dict) -> str:
    """Lines for ``hop stats GRASPS_DIR``: ``summary`` holds ``hand``, ``object``, ``count``, ``held`` and
    ``force_closure`` (:func:`force_closure_summary`)."""
    fc = summary["force_closure"]
    lines = [f"{summary['hand']} / {summary['object']}: {summary['count']} grasps, {summary['held']} held",
             f"force closure of the held grasps (Ferrari–Canny ε > 0, μ = {fc['mu']:g}):"]
    for source, what in (("stored", f"at the stored contacts (the hold test's for {fc['with_hold_contacts']} of {fc['grasps']})"),
                         ("synthesis", "at the synthesised contacts")):
        s = fc[source]
        if s["force_closure"] is None:
            lines.append(f"  {what}: no held grasps")
        else:
            lines.append(f"  {what}: {s['force_closure']:.1%}, ε p10 / median / p90 "
                         f"{s['epsilon_p10']:.3f} / {s['epsilon_median']:.3f} / {s['epsilon_p90']:.3f}")
    return "\n".join(lines)
