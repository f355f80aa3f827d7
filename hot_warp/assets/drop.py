"""Drop test: release objects above a ground plane and check that they settle without sinking through it.

Each object is imported from its USD with ``newton.ModelBuilder.add_usd`` (a free rigid body), placed in its
``rest_orientation`` tilted by ``tilt`` (0.15 rad) with its lowest collider point ``height`` (0.3 m) above the
ground, and simulated with ``newton.solvers.SolverMuJoCo`` (MuJoCo-Warp; implicitfast, elliptic cones,
impratio 10, Newton solver, 50 iterations, dt 1/120 s). Several objects are simulated together in one world,
spaced apart on a grid so they never touch, which amortises the per-step kernel launches on the CPU.

Usage::

    from hot_warp.assets.drop import drop_test
    drop_test("mug")   # {'at_rest': True, 'lin_speed': ..., 'min_height': ..., ...}
"""

from __future__ import annotations

import math
import os
import time

import numpy as np
from pxr import Usd, UsdGeom, UsdPhysics

from ..rotations import quat_from_axis_angle, quat_mul, quat_to_matrix
from .errors import AssetError
from .object_usd import object_usd_path, read_object_meta

LIN_REST_TOL = 0.02
"""Linear speed [m/s] below which an object counts as at rest (a settled body in MuJoCo's soft contact creeps
at < 1 mm/s; a body still sliding, rocking or rolling after the drop moves at > 5 cm/s)."""
ANG_REST_TOL = 0.3
"""Angular speed [rad/s] below which an object counts as at rest (rocking or rolling objects spin at > 1 rad/s)."""
REST_WINDOW = 0.25
"""The speeds are the maxima over the last ``REST_WINDOW`` seconds of the run [s]."""


def collider_support(path: str) -> tuple[np.ndarray, np.ndarray]:
    """Support geometry of a USD object's colliders in its body frame, for lowest-point queries.

    Args:
        path: Object USD path (the default prim is the rigid body).

    Returns:
        ``(points (P, 3) [m], radii (P,) [m])``: the collider surface is bounded below by
        ``min_i (R p_i + t)_z - r_i`` for a body pose ``(R, t)`` (exact for meshes, boxes and spheres).
    """
    stage = Usd.Stage.Open(path)
    root = stage.GetDefaultPrim() if stage else None
    if not root:
        raise AssetError(f"{path}: no default prim")
    cache = UsdGeom.XformCache()
    root_inv = np.linalg.inv(np.array(cache.GetLocalToWorldTransform(root)).T)
    points, radii = [], []
    for prim in Usd.PrimRange(root):
        if not prim.HasAPI(UsdPhysics.CollisionAPI):
            continue
        m = root_inv @ np.array(cache.GetLocalToWorldTransform(prim)).T
        rad = 0.0
        if prim.IsA(UsdGeom.Mesh):
            local = np.asarray(UsdGeom.Mesh(prim).GetPointsAttr().Get(), dtype=np.float64)
        elif prim.IsA(UsdGeom.Cube):
            h = 0.5 * UsdGeom.Cube(prim).GetSizeAttr().Get()
            local = np.array([[sx * h, sy * h, sz * h] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        elif prim.IsA(UsdGeom.Sphere):
            local = np.zeros((1, 3))
            rad = UsdGeom.Sphere(prim).GetRadiusAttr().Get() * float(np.linalg.norm(m[:3, 0]))
        else:
            extent = UsdGeom.Boundable(prim).ComputeExtent(Usd.TimeCode.Default()) if prim.IsA(UsdGeom.Boundable) else None
            if extent is None or len(extent) != 2:
                continue
            lo, hi = np.asarray(extent[0]), np.asarray(extent[1])
            local = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        points.append(local @ m[:3, :3].T + m[:3, 3])
        radii.append(np.full(len(local), rad))
    if not points:
        raise AssetError(f"{path}: no collision prims under {root.GetPath()}")
    return np.concatenate(points), np.concatenate(radii)


def _lowest(points, radii, pos, quat) -> float:
    rot = quat_to_matrix(quat)
    return float(((points @ rot.T)[:, 2] + pos[2] - radii).min())


def drop_test_many(
    names_or_paths,
    seconds: float = 2.0,
    device: str = "cpu",
    height: float = 0.3,
    tilt: float = 0.15,
    dt: float = 1.0 / 120.0,
) -> dict[str, dict]:
    """Drop several objects (one world, spaced on a grid) and report how each one ended up.

    Args:
        names_or_paths: Installed object names or USD paths.
        seconds: Simulated time [s].
        device: Warp device (``"cpu"`` or ``"cuda:0"``).
        height: Initial height [m] of each object's lowest collider point above the ground.
        tilt: Initial tilt [rad] away from the rest orientation, about the world axis (1, 1, 0)/sqrt(2).
        dt: Time step [s].

    Returns:
        ``{key: result}`` with ``key`` the name or path given and ``result`` a dict: ``name``, ``path``,
        ``mass`` [kg] (as Newton has it), ``lin_speed`` [m/s] and ``ang_speed`` [rad/s] (maxima over the last
        :data:`REST_WINDOW` s), ``min_height`` [m] (lowest collider point over the whole run, relative to the
        ground; negative = penetration; includes the impact, where MuJoCo's soft contact lets a body arriving
        at v = 2.4 m/s sink about v * timeconst / e ~ 17 mm for a moment whatever the time step),
        ``settled_min_height`` [m] (the same over the second half of the run), ``final_height`` [m] (lowest
        collider point at the end), ``final_position`` (3,) [m] (relative to the drop point's xy),
        ``final_quat`` (4,) xyzw, ``at_rest`` (speeds below :data:`LIN_REST_TOL` and :data:`ANG_REST_TOL`),
        ``seconds``, ``steps``, ``wall_time`` [s] (of the whole batch).
    """
    import newton  # noqa: PLC0415  (Newton: 2 s to import, only the drop simulates)
    import warp as wp  # noqa: PLC0415  (Warp: with Newton, only the drop simulates)

    keys = list(names_or_paths)
    if not keys:
        return {}
    paths = [object_usd_path(k) for k in keys]
    supports = [collider_support(p) for p in paths]
    metas = [read_object_meta(p) for p in paths]
    span = max(2.0 * float(np.linalg.norm(s[0], axis=1).max() + s[1].max()) for s in supports) + 0.2
    cols = int(math.ceil(math.sqrt(len(keys))))
    q_tilt = quat_from_axis_angle((1.0, 1.0, 0.0), tilt)

    builder = newton.ModelBuilder()
    builder.add_ground_plane()
    bodies, starts = [], []
    for i, (path, (pts, rad), meta) in enumerate(zip(paths, supports, metas)):
        quat = quat_mul(q_tilt, np.asarray(meta.get("rest_orientation", [0.0, 0.0, 0.0, 1.0]), dtype=np.float64))
        quat /= np.linalg.norm(quat)
        pos = np.array([span * (i % cols), span * (i // cols), 0.0])
        pos[2] = height - _lowest(pts, rad, pos, quat)
        before = builder.body_count
        builder.add_usd(path, xform=wp.transform(wp.vec3(*pos), wp.quat(*quat)))
        if builder.body_count != before + 1:
            raise AssetError(f"{path}: expected one rigid body, Newton imported {builder.body_count - before}")
        bodies.append(before)
        starts.append(pos)
    model = builder.finalize(device=device)
    nconmax = 96 * len(keys)
    solver = newton.solvers.SolverMuJoCo(
        model, integrator="implicitfast", cone="elliptic", impratio=10.0, solver="newton", iterations=50,
        ls_iterations=50, nconmax=nconmax, njmax=4 * nconmax,
    )
    state_a, state_b, control = model.state(), model.state(), model.control()
    steps = int(round(seconds / dt))
    window = max(1, int(round(REST_WINDOW / dt)))
    min_h = np.full(len(keys), np.inf)
    settled_h = np.full(len(keys), np.inf)
    lin_max, ang_max = np.zeros(len(keys)), np.zeros(len(keys))
    t0 = time.perf_counter()
    for step in range(steps):
        solver.step(state_a, state_b, control, None, dt)
        state_a, state_b = state_b, state_a
        q = state_a.body_q.numpy()
        for k, (body, (pts, rad)) in enumerate(zip(bodies, supports)):
            low = _lowest(pts, rad, q[body, :3], q[body, 3:])
            min_h[k] = min(min_h[k], low)
            if 2 * step >= steps:
                settled_h[k] = min(settled_h[k], low)
        if step >= steps - window:
            qd = state_a.body_qd.numpy()[bodies]
            lin_max = np.maximum(lin_max, np.linalg.norm(qd[:, :3], axis=1))
            ang_max = np.maximum(ang_max, np.linalg.norm(qd[:, 3:], axis=1))
    wall = time.perf_counter() - t0
    q = state_a.body_q.numpy()
    masses = model.body_mass.numpy()
    results = {}
    for k, (key, path, body, (pts, rad)) in enumerate(zip(keys, paths, bodies, supports)):
        results[key] = {
            "name": metas[k].get("name", os.path.splitext(os.path.basename(path))[0]),
            "path": path,
            "mass": float(masses[body]),
            "lin_speed": float(lin_max[k]),
            "ang_speed": float(ang_max[k]),
            "min_height": float(min_h[k]),
            "settled_min_height": float(settled_h[k]),
            "final_height": _lowest(pts, rad, q[body, :3], q[body, 3:]),
            "final_position": (q[body, :3] - np.array([starts[k][0], starts[k][1], 0.0])).tolist(),
            "final_quat": q[body, 3:].tolist(),
            "at_rest": bool(lin_max[k] < LIN_REST_TOL and ang_max[k] < ANG_REST_TOL),
            "seconds": steps * dt,
            "steps": steps,
            "wall_time": wall,
        }
    return results


def drop_test(name_or_path: str, seconds: float = 2.0, device: str = "cpu", **kwargs) -> dict:
    """Drop one object from 0.3 m, tilted 0.15 rad, onto a ground plane; see :func:`drop_test_many`.

    Returns:
        The result dict of :func:`drop_test_many` for this object.
    """
    return drop_test_many([name_or_path], seconds=seconds, device=device, **kwargs)[name_or_path]
