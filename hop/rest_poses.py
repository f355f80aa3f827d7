"""Stable rest poses of an object on the ground, found by dropping it in simulation (HOP's set H).

Many copies of the object (one per world, ``ModelBuilder.replicate``) are released above a ground plane
from uniformly random orientations and simulated with Newton's ``SolverMuJoCo`` until they settle. The
settled orientations are clustered up to rotations about the world z axis (a rest pose is the same at any
yaw): two orientations are in one cluster when their "down" directions in the object frame are within
``cluster_angle`` (the geodesic distance between the two rotations modulo world yaw). Clusters with at least
``min_fraction`` of the settled drops are kept; each gives the minimal-tilt orientation that points its
medoid's down direction at -z, the medoid's resting height, and the cluster's share of the drops.

Results can be cached (``cache_dir``): the key hashes the object geometry and every parameter.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import math
import os

import numpy as np

from hot_warp.assets.atomic import atomic_write_bytes, read_npz
from hot_warp.assets.library import object_usd_path
from hot_warp.progress import progress
from hot_warp.rotations import quat_to_matrix, random_quat


# Version of the drop-and-cluster procedure, part of the cache key: bump it when a change to this module alters the
# poses it finds, not with HOP_VERSION (clip generation changes must not invalidate cached rest poses).
REST_POSES_VERSION = "0.1.0"
SOLVER_KWARGS = {"solver": "newton", "integrator": "implicitfast", "cone": "elliptic", "impratio": 10, "iterations": 50}
"""SolverMuJoCo options used for the drops."""
SOLVER_CAPACITY = {"nconmax": 64, "njmax": 400}
"""Contacts and constraint rows per world, at least: room for an object of many convex pieces lying on the ground."""
CONTACTS_PER_COLLIDER = 8
"""Contacts per world per collider of the object beyond :data:`SOLVER_CAPACITY` (with 64 a world, the 28-piece wineglass
and the 25-piece bowl overflowed MuJoCo-Warp's narrowphase, dropping contacts); constraint rows grow in proportion."""


def solver_capacity(colliders: int) -> dict:
    """``nconmax`` / ``njmax`` per world for an object of ``colliders`` collision shapes (unchanged up to 8 shapes, so
    the drops of smaller objects, and their cached results, stay as they were)."""
    ncon = max(SOLVER_CAPACITY["nconmax"], CONTACTS_PER_COLLIDER * int(colliders))
    return {"nconmax": ncon, "njmax": max(SOLVER_CAPACITY["njmax"], -(-SOLVER_CAPACITY["njmax"] * ncon // SOLVER_CAPACITY["nconmax"]))}


@dataclasses.dataclass
class RestPoses:
    """K stable object poses on the ground (z-up, object origin above (0, 0))."""

    pos: np.ndarray
    """[K, 3] object position [m]; x = y = 0, z = resting height of the object origin."""
    quat: np.ndarray
    """[K, 4] object orientation, xyzw (the minimal tilt; any yaw about world z is equally stable)."""
    frequency: np.ndarray
    """[K] share of the settled drops that ended in each pose (sums to 1)."""
    object: str = ""
    """Object name."""
    info: dict = dataclasses.field(default_factory=dict)
    """Drop statistics (drops, settled, clusters before filtering, parameters)."""

    def __post_init__(self) -> None:
        self.pos = np.asarray(self.pos, dtype=np.float64).reshape(-1, 3)
        self.quat = np.asarray(self.quat, dtype=np.float64).reshape(-1, 4)
        self.frequency = np.asarray(self.frequency, dtype=np.float64).reshape(-1)
        if not (len(self.pos) == len(self.quat) == len(self.frequency)) or len(self.pos) == 0:
            raise ValueError(f"RestPoses: inconsistent or empty arrays (pos {self.pos.shape}, quat {self.quat.shape}, frequency {self.frequency.shape})")

    def __len__(self) -> int:
        return len(self.frequency)

    def ground_plane(self, k: int | None = None) -> tuple[np.ndarray, float]:
        """The table under rest pose ``k`` (None: the most frequent) in the object frame: (up [3], height [m]), so that
        an object-frame point p is above the table when ``up · p >= height``."""
        k = int(np.argmax(self.frequency)) if k is None else int(k)
        if not 0 <= k < len(self):
            raise ValueError(f"rest pose {k}: there are {len(self)} (0..{len(self) - 1})")
        up = quat_to_matrix(self.quat[k]).T @ np.array([0.0, 0.0, 1.0])
        return up, -float(self.pos[k, 2])

    def save(self, path: str) -> str:
        """Write an ``.npz`` atomically; return ``path``."""
        buf = io.BytesIO()
        np.savez(buf, pos=self.pos, quat=self.quat, frequency=self.frequency, object=np.array(self.object), info=np.array(_json_dumps(self.info)))
        atomic_write_bytes(path, buf.getvalue())
        return path

    @classmethod
    def load(cls, path: str) -> RestPoses:
        """Read an ``.npz`` written by :meth:`save`.

        Raises:
            ValueError: unreadable file or missing key (named).
        """
        z = read_npz(path, "rest poses")
        missing = [k for k in ("pos", "quat", "frequency") if k not in z]
        if missing:
            raise ValueError(f"{path}: missing key '{missing[0]}'")
        return cls(z["pos"], z["quat"], z["frequency"], str(z["object"]) if "object" in z else "", json.loads(str(z["info"])) if "info" in z else {})


def _json_dumps(x) -> str:
    return json.dumps(x, sort_keys=True, default=float)


def minimal_tilt(down) -> np.ndarray:
    """xyzw quaternion of the smallest rotation taking the object-frame direction ``down`` [3] to world -z."""
    d = np.asarray(down, dtype=np.float64)
    d = d / np.linalg.norm(d)
    target = np.array([0.0, 0.0, -1.0])
    c = float(np.dot(d, target))
    if c < -1.0 + 1e-9:  # opposite: any horizontal axis, 180°
        return np.array([1.0, 0.0, 0.0, 0.0])
    axis = np.cross(d, target)
    q = np.array([axis[0], axis[1], axis[2], 1.0 + c])
    return q / np.linalg.norm(q)


def cluster_orientations(quats, heights, cluster_angle: float, min_fraction: float):
    """Cluster settled orientations modulo world yaw.

    Args:
        quats: [N, 4] settled orientations (xyzw).
        heights: [N] settled origin heights [m].
        cluster_angle: largest angle between down directions within a cluster [rad].
        min_fraction: clusters with fewer than this share of the N samples are dropped.

    Returns:
        (pos [K, 3], quat [K, 4], frequency [K], number of clusters before filtering), ordered by frequency.
    """
    r = quat_to_matrix(np.asarray(quats, dtype=np.float64))
    down = -r[:, 2, :]  # R^T (-z): world down seen in the object frame
    cos_thr = math.cos(cluster_angle)
    labels = -np.ones(len(down), dtype=np.int64)
    centres: list[np.ndarray] = []
    for i, d in enumerate(down):
        if centres:
            sims = np.array([float(np.dot(d, c)) for c in centres])
            j = int(np.argmax(sims))
            if sims[j] >= cos_thr:
                labels[i] = j
                continue
        labels[i] = len(centres)
        centres.append(d)
    out = []
    for j in range(len(centres)):
        members = np.flatnonzero(labels == j)
        if len(members) < max(1, math.ceil(min_fraction * len(down))):
            continue
        dm = down[members]
        medoid = members[int(np.argmax((dm @ dm.T).sum(axis=1)))]
        out.append((len(members), minimal_tilt(down[medoid]), float(heights[medoid])))
    out.sort(key=lambda x: -x[0])
    if not out:
        return np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0), len(centres)
    counts = np.array([o[0] for o in out], dtype=np.float64)
    pos = np.array([[0.0, 0.0, o[2]] for o in out])
    quat = np.array([o[1] for o in out])
    return pos, quat, counts / counts.sum(), len(centres)


def _geometry_key(obj) -> tuple[str, bytes]:
    """(name, bytes identifying the geometry) of an object given by name, USD path or ObjectModel."""
    if isinstance(obj, str):
        path = object_usd_path(obj)
        with open(path, "rb") as f:
            return os.path.splitext(os.path.basename(path))[0], f.read()
    if getattr(obj, "usd_path", None):
        with open(obj.usd_path, "rb") as f:
            return obj.name, f.read()
    return obj.name, b"".join(np.ascontiguousarray(c.vertices, dtype=np.float64).tobytes() + np.ascontiguousarray(c.faces).tobytes() for c in obj.colliders) + str(obj.mass).encode()


def _object_builder(obj):
    """A ModelBuilder holding one free-floating copy of the object (its body is the first body)."""
    import newton  # noqa: PLC0415  (Newton: 2 s to import, only the settling simulates)
    import warp as wp  # noqa: PLC0415  (Warp: `python -m hot_warp.hop --help` imports this module)

    b = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(b)
    usd = None
    if isinstance(obj, str):
        usd = object_usd_path(obj)
    elif getattr(obj, "usd_path", None):
        usd = obj.usd_path
    if usd is not None:
        b.add_usd(usd)
    else:
        hulls = [c.convex_hull for c in obj.colliders]
        density = float(obj.mass) / max(sum(abs(h.volume) for h in hulls), 1e-12)
        masses = np.array([abs(h.volume) * density for h in hulls])
        coms = np.array([h.center_mass for h in hulls])
        com = (masses[:, None] * coms).sum(axis=0) / masses.sum()
        inertia = np.zeros((3, 3))
        for h, m, c in zip(hulls, masses, coms, strict=True):
            d = c - com
            inertia += h.moment_inertia * (m / max(h.mass, 1e-12)) + m * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
        body = b.add_body(label=obj.name, mass=float(masses.sum()), com=wp.vec3(*com.tolist()), inertia=wp.mat33(*inertia.reshape(-1).tolist()), lock_inertia=True)
        cfg = newton.ModelBuilder.ShapeConfig(density=0.0)
        for h in hulls:
            mesh = newton.Mesh(np.asarray(h.vertices, dtype=np.float32), np.asarray(h.faces, dtype=np.int32).reshape(-1), compute_inertia=False)
            b.add_shape_convex_hull(body, mesh=mesh, cfg=cfg)
    if b.body_count < 1:
        raise ValueError(f"object {getattr(obj, 'name', obj)!r}: its USD has no rigid body")
    return b


def _bounding_radius(builder) -> float:
    """Largest distance of any collider vertex (or primitive extent) from the body origin [m] (upper bound)."""
    r = 0.0
    for i in range(builder.shape_count):
        src = builder.shape_source[i]
        xf = np.asarray(builder.shape_transform[i], dtype=np.float64)
        scale = np.asarray(builder.shape_scale[i], dtype=np.float64)
        if src is not None and hasattr(src, "vertices"):
            v = np.asarray(src.vertices, dtype=np.float64) * scale
            r = max(r, float(np.linalg.norm(xf[:3])) + float(np.linalg.norm(v, axis=1).max()))
        else:
            r = max(r, float(np.linalg.norm(xf[:3])) + float(np.linalg.norm(scale)) * 2.0)
    return r


def find_rest_poses(
    obj,
    count: int = 64,
    seed: int = 0,
    device: str = "cpu",
    *,
    cache_dir: str | None = None,
    sim_time: float = 2.0,
    dt: float = 1.0 / 120.0,
    drop_height: float = 0.02,
    cluster_angle: float = math.radians(10.0),
    min_fraction: float = 0.05,
    settle_speed: float = 0.02,
) -> RestPoses:
    """Drop the object ``count`` times from random orientations and cluster where it comes to rest.

    Args:
        obj: object asset name, path of its USD, or an :class:`~hot_warp.hop.skills.ObjectModel` (its USD
            when it has one, else its convex colliders with its mass).
        count: number of drops (worlds simulated together).
        seed: orientation seed.
        device: Warp device (``"cpu"``, ``"cuda:0"``).
        cache_dir: folder for a cached result (``rest_poses_<name>_<hash>.npz``); ``None`` disables caching.
        sim_time: simulated time per drop [s].
        dt: physics step [s].
        drop_height: gap between the object's bounding sphere and the ground at release [m].
        cluster_angle: clustering radius on the down direction [rad].
        min_fraction: smallest share of settled drops a kept pose needs.
        settle_speed: a drop counts as settled when its linear speed [m/s] and angular speed [rad/s] / 10 are
            below this at the end.

    Returns:
        The rest poses, most frequent first.

    Raises:
        ValueError: no drop settled into a pose with enough members.
    """
    name, geom = _geometry_key(obj)
    params = dict(count=count, seed=seed, sim_time=sim_time, dt=dt, drop_height=drop_height, cluster_angle=cluster_angle, min_fraction=min_fraction, settle_speed=settle_speed, solver=SOLVER_KWARGS, hop=REST_POSES_VERSION)
    key = hashlib.sha1(geom + _json_dumps(params).encode()).hexdigest()[:12]
    cache_path = os.path.join(cache_dir, f"rest_poses_{name}_{key}.npz") if cache_dir else None
    if cache_path and os.path.exists(cache_path):
        return RestPoses.load(cache_path)

    import newton  # noqa: PLC0415  (Newton: 2 s to import, only the settling simulates)
    import warp as wp  # noqa: PLC0415  (Warp: `python -m hot_warp.hop --help` imports this module)

    with wp.ScopedDevice(device):
        single = _object_builder(obj)
        radius = _bounding_radius(single)
        builder = newton.ModelBuilder()
        newton.solvers.SolverMuJoCo.register_custom_attributes(builder)
        builder.replicate(single, count, spacing=(0.0, 0.0, 0.0))
        builder.add_ground_plane()
        model = builder.finalize(device=device)
        solver = newton.solvers.SolverMuJoCo(model, **SOLVER_KWARGS, **solver_capacity(single.shape_count))
        s0, s1 = model.state(), model.state()
        control = model.control()
        bodies_per_world = model.body_count // count
        coords = model.joint_coord_count // count
        q = s0.joint_q.numpy().reshape(count, coords)
        rng = np.random.default_rng(seed)
        q[:, 0:2] = 0.0
        q[:, 2] = radius + drop_height
        q[:, 3:7] = random_quat(rng, count)
        s0.joint_q.assign(q.reshape(-1))
        newton.eval_fk(model, s0.joint_q, s0.joint_qd, s0)
        for _ in progress(range(int(round(sim_time / dt))), desc=f"rest poses ({count} drops)", unit="step"):
            solver.step(s0, s1, control, None, dt)
            s0, s1 = s1, s0
        body_q = s0.body_q.numpy().reshape(count, bodies_per_world, 7)[:, 0]
        body_qd = s0.body_qd.numpy().reshape(count, bodies_per_world, 6)[:, 0]
    speed = np.linalg.norm(body_qd[:, :3], axis=1)
    spin = np.linalg.norm(body_qd[:, 3:], axis=1)
    ok = np.isfinite(body_q).all(axis=1) & (speed < settle_speed) & (spin < 10 * settle_speed)
    ok &= (body_q[:, 2] > -0.01) & (body_q[:, 2] < radius + 0.01)
    quats = body_q[ok, 3:7] / np.linalg.norm(body_q[ok, 3:7], axis=1, keepdims=True)
    pos, quat, freq, n_clusters = cluster_orientations(quats, body_q[ok, 2], cluster_angle, min_fraction)
    if len(freq) == 0:
        raise ValueError(f"object '{name}': none of {count} drops settled into a stable pose with enough members ({int(ok.sum())} settled)")
    rest = RestPoses(pos, quat, freq, object=name, info={"drops": count, "settled": int(ok.sum()), "clusters": n_clusters, **{k: v for k, v in params.items() if k != "solver"}, "device": device})
    if cache_path:
        rest.save(cache_path)
    return rest
