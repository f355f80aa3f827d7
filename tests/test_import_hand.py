"""import_hand: URDF, MJCF and USD round trips, the MANO pickle builder, and bad inputs.

Every fixture file is generated here in ``tmp_path``: a small two-finger hand (palm box, two fingers of
three revolute links with cylinder/box/mesh colliders and a fixed tip link) written as URDF and as MJCF,
and a synthetic MANO pickle built around the procedural MANO hand's skeleton (never a real MANO file).
"""

from __future__ import annotations

import math
import os
import pickle
import sys
import types

import numpy as np
import pytest

newton = pytest.importorskip("newton")
wp = pytest.importorskip("warp")
mujoco = pytest.importorskip("mujoco")

from hot_warp.assets.errors import AssetError  # noqa: E402
from hot_warp.assets.hand_spec import forward_kinematics, keypoint_positions  # noqa: E402
from hot_warp.assets.hand_usd import write_hand_usd  # noqa: E402
from hot_warp.assets.import_hand import import_hand, load_hand_spec  # noqa: E402
from hot_warp.assets.mano_hand import FINGER_RADII, build_mano_spec  # noqa: E402
from hot_warp.assets.mano_pkl import TIP_VERTICES, build_mano_from_pkl  # noqa: E402
from hot_warp.rotations import quat_from_euler_xyz  # noqa: E402

wp.config.quiet = True

# ---- the two-finger test hand ------------------------------------------------------------------------------
# finger: (name, base xyz, base rpy, [(joint, type, axis, lower, upper, next-joint offset along x)])
FINGERS = (
    ("a", (0.08, 0.02, 0.0), (0.0, 0.0, 0.1), [
        ("a1", "revolute", (0, 0, 1), -0.3, 0.3, 0.04),
        ("a2", "revolute", (0, 1, 0), 0.0, 1.5, 0.03),
        ("a3", "revolute", (0, 1, 0), -0.1, 1.2, 0.025),
    ]),
    ("b", (0.02, 0.045, -0.01), (0.3, 0.2, 0.9), [
        ("b1", "revolute", (0, 0.6, 0.8), -0.5, 0.8, 0.035),
        ("b2", "revolute", (0, 1, 0), 0.0, 1.0, 0.03),
        ("b3", "continuous", (0, 1, 0), -math.pi, math.pi, 0.022),
    ]),
)
LIMITS = {j[0]: (j[3], j[4]) for _, _, _, js in FINGERS for j in js}
DOF_NAMES = [j[0] for _, _, _, js in FINGERS for j in js]


def _v(x) -> str:
    return " ".join(f"{float(c):.9g}" for c in x)


def write_urdf(tmp_path, mesh: str | None = "present", world_link: bool = True) -> str:
    """The test hand as URDF; link a3 has a mesh collider (``present``: an STL written next to it,
    ``missing``: a file that does not exist, ``None``: a box instead)."""
    import trimesh

    if mesh == "present":
        box = trimesh.creation.box(extents=(0.025, 0.014, 0.015))
        box.apply_translation((0.0125, 0.0, 0.0))
        os.makedirs(tmp_path / "meshes", exist_ok=True)
        box.export(str(tmp_path / "meshes" / "a3.stl"))
    parts = ['<?xml version="1.0"?>', '<robot name="testhand">']
    if world_link:
        parts += ['<link name="world"/>', '<joint name="world_fix" type="fixed"><parent link="world"/><child link="palm"/></joint>']
    parts.append(
        '<link name="palm"><inertial><mass value="0.3"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>'
        '<collision><origin xyz="0.04 0 0"/><geometry><box size="0.08 0.08 0.02"/></geometry></collision></link>'
    )
    for finger, xyz, rpy, joints in FINGERS:
        parent = "palm"
        origin = f'<origin xyz="{_v(xyz)}" rpy="{_v(rpy)}"/>'
        for k, (jn, jt, axis, lo, hi, length) in enumerate(joints):
            link = f"{jn}.link"
            limit = f'<limit lower="{lo}" upper="{hi}" effort="2.0" velocity="5"/>' if jt == "revolute" else '<limit effort="0.5" velocity="5"/>'
            parts.append(
                f'<joint name="{jn}" type="{jt}">{origin}<parent link="{parent}"/><child link="{link}"/>'
                f'<axis xyz="{_v(axis)}"/>{limit}</joint>'
            )
            if k == 0:
                geom = f'<origin xyz="{length / 2} 0 0" rpy="0 1.5707963 0"/><geometry><cylinder radius="0.009" length="{length}"/></geometry>'
            elif jn == "a3" and mesh == "present":
                geom = '<geometry><mesh filename="meshes/a3.stl"/></geometry>'
            elif jn == "a3" and mesh == "missing":
                geom = '<geometry><mesh filename="package://testhand/meshes/nope.stl"/></geometry>'
            else:
                geom = f'<origin xyz="{length / 2} 0 0"/><geometry><box size="{length} 0.016 0.016"/></geometry>'
            parts.append(f'<link name="{link}"><inertial><mass value="0.02"/></inertial><collision>{geom}</collision></link>')
            parent, origin = link, f'<origin xyz="{length} 0 0"/>'
        parts.append(f'<joint name="{finger}_tip_fix" type="fixed">{origin}<parent link="{parent}"/><child link="{finger}_tip"/></joint>')
        parts.append(f'<link name="{finger}_tip"><collision><geometry><sphere radius="0.008"/></geometry></collision></link>')
    parts.append("</robot>")
    path = tmp_path / "testhand.urdf"
    path.write_text("\n".join(parts))
    return str(path)


def _quat_wxyz_from_rpy(rpy) -> str:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_euler("xyz", rpy).as_quat()
    return _v((w, x, y, z))


def write_mjcf(tmp_path) -> str:
    """The same hand as MJCF: degrees, defaults classes, a position actuator, an offset joint anchor and a
    2-hinge body at the base of finger b (b1 + an orthogonal extra hinge ``b1x``)."""
    parts = [
        '<mujoco model="testhand">',
        '<compiler angle="degree"/>',
        "<default>",
        '  <joint damping="0.05" armature="0.002"/>',
        '  <default class="phal"><geom type="box" size="0.01 0.008 0.008"/></default>',
        '  <default class="visual"><geom contype="0" conaffinity="0" type="sphere" size="0.05"/></default>',
        "</default>",
        "<worldbody>",
        '<geom name="floor" type="plane" size="1 1 0.1"/>',
        '<body name="palm" pos="0 0 0.3"><freejoint/>',
        '<geom type="box" pos="0.04 0 0" size="0.04 0.04 0.01" mass="0.3"/>',
        '<geom class="visual"/>',
    ]
    closers = []
    for finger, xyz, rpy, joints in FINGERS:
        pos, quat = xyz, _quat_wxyz_from_rpy(rpy)
        for k, (jn, jt, axis, lo, hi, length) in enumerate(joints):
            rng = "" if jt == "continuous" else f' range="{math.degrees(lo)} {math.degrees(hi)}"'
            attrs = f'name="{jn}_body" pos="{_v(pos)}"' + (f' quat="{quat}"' if k == 0 else "")
            parts.append(f"<body {attrs}>")
            if jn == "a2":
                # joint anchor 5 mm along the bone: the body frame sits 5 mm before the joint
                parts.append(f'<joint name="{jn}" axis="{_v(axis)}" pos="0.005 0 0"{rng}/>')
                parts.append(f'<geom class="phal" pos="{length / 2 + 0.005} 0 0" size="{length / 2} 0.008 0.008"/>')
            else:
                parts.append(f'<joint name="{jn}" axis="{_v(axis)}"{rng}/>')
                if jn == "b1":
                    parts.append('<joint name="b1x" axis="1 0 0" range="-10 10"/>')
                if k == 0:
                    parts.append(f'<geom type="capsule" fromto="0 0 0 {length - 0.009} 0 0" size="0.009"/>')
                else:
                    parts.append(f'<geom class="phal" pos="{length / 2} 0 0" size="{length / 2} 0.008 0.008"/>')
            pos = (length + (0.005 if jn == "a2" else 0.0), 0.0, 0.0)
            closers.append("</body>")
        parts.append(f'<body name="{finger}_tip" pos="{_v(pos)}"><geom type="sphere" size="0.008"/></body>')
        parts += closers
        closers = []
    parts += ["</body>", "</worldbody>", "<actuator>", '<position joint="a2" kp="4" kv="0.2" forcerange="-1.5 1.5"/>', "</actuator>", "</mujoco>"]
    path = tmp_path / "testhand.xml"
    path.write_text("\n".join(parts))
    return str(path)


def _load_newton(usd_path: str):
    b = newton.ModelBuilder()
    newton.solvers.SolverMuJoCo.register_custom_attributes(b)
    b.add_usd(usd_path, enable_self_collisions=False)
    return b, b.finalize(device="cpu")


def _check_round_trip(usd_path: str, n_finger: int, limits: dict[str, tuple[float, float]]):
    """The written USD loads in Newton with the right DoF count and limits; returns (spec, model)."""
    import json

    with open(os.path.splitext(usd_path)[0] + ".json") as f:
        meta = json.load(f)
    from hot_warp.assets.hand_usd import spec_from_dict

    spec = spec_from_dict(meta["spec"])
    b, model = _load_newton(usd_path)
    assert b.joint_dof_count == 6 + n_finger == len(spec.dof_names)
    lo, hi = model.joint_limit_lower.numpy()[6:], model.joint_limit_upper.numpy()[6:]
    for i, d in enumerate(spec.finger_dofs):
        if d.name in limits:
            np.testing.assert_allclose((lo[i], hi[i]), limits[d.name], atol=1e-5)
    assert sorted(spec.fingertips) == sorted(spec.leaf_bodies())
    labels = [lbl.rsplit("/", 1)[-1].split("_", 1)[1] for lbl in model.joint_label]  # joints/jNN_<body>
    assert labels == [bd.name for bd in spec.bodies]
    return spec, model


def _newton_fk(model, q):
    state = model.state()
    state.joint_q.assign(np.asarray(q, dtype=np.float32))
    newton.eval_fk(model, state.joint_q, state.joint_qd, state)
    return state.body_q.numpy()


# ---- URDF ------------------------------------------------------------------------------------------------------
def test_urdf_round_trip(tmp_path):
    urdf = write_urdf(tmp_path, mesh="present")
    out = str(tmp_path / "out")
    usd = import_hand(urdf, "testhand", out_dir=out)
    assert usd == os.path.join(out, "testhand.usda") and os.path.isfile(usd)
    spec, model = _check_round_trip(usd, 6, LIMITS)
    assert [d.name for d in spec.finger_dofs] == DOF_NAMES
    assert sorted(spec.fingertips) == ["a3_link", "b3_link"]
    # fixed tip spheres merged into the distal links; the mesh became a fitted primitive
    a3 = spec.body("a3_link")
    assert len(a3.capsules) + len(a3.boxes) == 2
    assert [k.name for k in spec.keypoints][0] == "wrist" and {"a3_link_tip", "b3_link_tip"} <= {k.name for k in spec.keypoints}
    # defaults by effort: ke = 10 x effort, kd = ke / 20
    d = spec.finger_dofs[0]
    assert (d.ke, d.kd, d.effort) == pytest.approx((20.0, 1.0, 2.0))
    # density from the file's masses: total collider mass = file's total mass
    meta_mass = sum(model.body_mass.numpy())
    assert meta_mass == pytest.approx(0.3 + 6 * 0.02, rel=1e-4)


def _rigid_fit(src, dst):
    """(R [3, 3], t [3]) minimising |R src + t - dst| over matched points [N, 3] (Kabsch)."""
    cs, cd = src.mean(0), dst.mean(0)
    u, _, vt = np.linalg.svd((dst - cd).T @ (src - cs))
    r = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    return r, cd - r @ cs


def test_urdf_frames_match_newton_urdf_importer(tmp_path):
    """Our imported spec's body poses equal Newton's own URDF import of the same file, up to the derived
    frames: one rigid turn of the whole hand about the root origin (the root's derived axes) and a constant
    rotation per body (each body's derived axes), the same at every joint configuration."""
    from hot_warp.rotations import quat_to_matrix

    urdf = write_urdf(tmp_path, mesh=None, world_link=False)
    spec = load_hand_spec(urdf, "testhand")
    b = newton.ModelBuilder()
    b.add_urdf(urdf, floating=False, enable_self_collisions=False)
    model = b.finalize(device="cpu")
    rng = np.random.default_rng(3)
    offsets = []
    for _ in range(2):
        q_named = {n: rng.uniform(*LIMITS[n]) for n in DOF_NAMES}
        q = np.zeros(model.joint_coord_count)
        for j, label in enumerate(model.joint_label):
            name = label.rsplit("/", 1)[-1]
            if name in q_named:
                q[model.joint_q_start.numpy()[j]] = q_named[name]
        body_q = _newton_fk(model, q)
        ref = {lbl.rsplit("/", 1)[-1]: body_q[i].astype(np.float64) for i, lbl in enumerate(model.body_label)}
        qf = np.array([q_named[d.name] for d in spec.finger_dofs])
        pos, quat = forward_kinematics(spec, np.zeros(3), np.array([0.0, 0, 0, 1]), qf)
        names = [bd.name.replace("_link", ".link") for bd in spec.bodies]
        ref_pos = np.array([ref[n][:3] for n in names])
        r, t = _rigid_fit(pos, ref_pos)
        assert np.abs(t).max() < 1e-5  # the root origin is the file's
        assert np.abs(pos @ r.T + t - ref_pos).max() < 1e-5
        offsets.append([quat_to_matrix(ref[n][3:]).T @ r @ quat_to_matrix(quat[i]) for i, n in enumerate(names)])
    np.testing.assert_allclose(offsets[0], offsets[1], atol=1e-5)


def test_urdf_missing_mesh_uses_link_length(tmp_path):
    spec = load_hand_spec(write_urdf(tmp_path, mesh="missing"), "testhand")
    a3 = spec.body("a3_link")
    caps = [c for c in a3.capsules if np.linalg.norm(np.subtract(c.p1, c.p0)) > 1e-3]
    assert caps, "a capsule along the link is expected"
    assert "unreadable" in spec.notes or "not found" in spec.notes


# ---- MJCF ------------------------------------------------------------------------------------------------------
def test_mjcf_round_trip_and_frames(tmp_path):
    xml = write_mjcf(tmp_path)
    limits = dict(LIMITS)
    limits["b1x"] = (-math.radians(10), math.radians(10))
    usd = import_hand(xml, "testhand_mj", out_dir=str(tmp_path / "out"))
    spec, model = _check_round_trip(usd, 7, limits)
    assert spec.body("b1_body").dofs[1].name == "b1x" and len(spec.body("b1_body").dofs) == 2
    assert sorted(spec.fingertips) == ["a3_body", "b3_body"]
    a2 = next(d for d in spec.finger_dofs if d.name == "a2")
    assert (a2.ke, a2.kd, a2.effort) == pytest.approx((4.0, 0.2, 1.5))
    a1 = next(d for d in spec.finger_dofs if d.name == "a1")
    assert a1.kd == pytest.approx(0.05)  # joint damping from the default class
    assert spec.body("a1_body").armature == pytest.approx(0.002)
    # kinematics equal MuJoCo's: our body origin is the joint anchor
    m = mujoco.MjModel.from_xml_path(xml)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(5)
    qf = []
    for dof in spec.finger_dofs:
        j = m.joint(dof.name)
        lo, hi = (dof.lower, dof.upper)
        val = rng.uniform(lo, hi)
        d.qpos[j.qposadr[0]] = val
        qf.append(val)
    mujoco.mj_kinematics(m, d)
    palm = m.body("palm").id
    p0, r0 = d.xpos[palm].copy(), d.xmat[palm].reshape(3, 3).copy()
    pos, _ = forward_kinematics(spec, np.zeros(3), np.array([0.0, 0, 0, 1]), np.array(qf))
    anchors = np.array([r0.T @ (d.xanchor[m.body_jntadr[m.body(bd.name).id]] - p0) for bd in spec.bodies[1:]])
    r, t = _rigid_fit(pos[1:], anchors)  # the root's derived axes turn the whole hand about its origin
    assert np.abs(t).max() < 1e-6
    assert np.abs(pos[1:] @ r.T + t - anchors).max() < 1e-6


def test_mjcf_without_worldbody(tmp_path):
    p = tmp_path / "empty.xml"
    p.write_text("<mujoco><option timestep='0.01'/></mujoco>")
    with pytest.raises(AssetError, match="worldbody") as e:
        load_hand_spec(str(p), "x")
    assert str(p) in str(e.value)


def test_mjcf_slide_joint_rejected(tmp_path):
    p = tmp_path / "slide.xml"
    p.write_text(
        "<mujoco><worldbody><body name='palm'><geom size='0.02'/>"
        "<body name='f' pos='0.05 0 0'><joint name='s' type='slide' range='0 0.02'/><geom size='0.01'/></body>"
        "</body></worldbody></mujoco>"
    )
    with pytest.raises(AssetError, match="prismatic finger joints are not supported"):
        load_hand_spec(str(p), "x")


# ---- USD -------------------------------------------------------------------------------------------------------
def test_usd_reimport_of_mano_hand(tmp_path):
    mano = build_mano_spec()
    usd = write_hand_usd(mano, str(tmp_path / "src"))
    spec = load_hand_spec(usd, "mano_again")
    assert spec.num_finger_dofs == 45
    assert sorted(spec.fingertips) == sorted(mano.fingertips)
    np.testing.assert_allclose([d.lower for d in spec.finger_dofs], [d.lower for d in mano.finger_dofs], atol=1e-6)
    np.testing.assert_allclose([d.upper for d in spec.finger_dofs], [d.upper for d in mano.finger_dofs], atol=1e-6)
    np.testing.assert_allclose([d.ke for d in spec.finger_dofs], [d.ke for d in mano.finger_dofs], rtol=1e-5)
    q = np.random.default_rng(2).uniform([d.lower for d in mano.finger_dofs], [d.upper for d in mano.finger_dofs])
    a, _ = forward_kinematics(mano, np.zeros(3), np.array([0.0, 0, 0, 1]), q)
    b, _ = forward_kinematics(spec, np.zeros(3), np.array([0.0, 0, 0, 1]), q)
    # MANO is in hot_warp's convention already: the derived root axes differ from its own (x along wrist ->
    # middle1) only by the mean finger direction's few degrees
    r, t = _rigid_fit(b, a)
    assert np.abs(t).max() < 1e-6 and np.abs(b @ r.T + t - a).max() < 1e-6
    assert math.degrees(math.acos(min(1.0, (np.trace(r) - 1.0) / 2.0))) < 5.0
    out = import_hand(usd, "mano_again", out_dir=str(tmp_path / "out"))
    _check_round_trip(out, 45, {})


def test_usd_reimport_of_urdf_import(tmp_path):
    first = load_hand_spec(write_urdf(tmp_path, mesh="present"), "testhand")
    usd = write_hand_usd(first, str(tmp_path / "a"))
    again = import_hand(usd, "testhand2", out_dir=str(tmp_path / "b"))
    spec, model = _check_round_trip(again, 6, LIMITS)
    assert sorted(spec.fingertips) == sorted(first.fingertips)
    rng = np.random.default_rng(4)
    qf = np.array([rng.uniform(*LIMITS[d.name]) for d in first.finger_dofs])
    wpos, wang = np.array([0.1, 0.0, 0.2]), np.array([0.2, -0.3, 0.1])
    body_q = _newton_fk(model, np.concatenate([wpos, wang, qf]))
    pos, _ = forward_kinematics(first, wpos, quat_from_euler_xyz(wang), qf)
    assert np.abs(body_q[:, :3] - pos).max() < 1e-5
    assert model.body_mass.numpy().sum() == pytest.approx(0.42, rel=1e-3)


# ---- MANO pickle ------------------------------------------------------------------------------------------------
def synthetic_mano(sparse: bool = True, seed: int = 0, drop: str | None = None) -> dict:
    """A MANO-like dict (778 vertices around the procedural MANO skeleton, in a rotated 'MANO' frame)."""
    import scipy.sparse
    from scipy.spatial.transform import Rotation

    spec = build_mano_spec()
    kp = keypoint_positions(spec, np.zeros(3), np.array([0.0, 0, 0, 1]), np.zeros(spec.num_finger_dofs))
    joints, tips = kp[:16], kp[16:]
    tip_of = dict(zip(("index", "middle", "pinky", "ring", "thumb"), tips, strict=True))
    fingers = {"index": (1, 2, 3), "middle": (4, 5, 6), "pinky": (7, 8, 9), "ring": (10, 11, 12), "thumb": (13, 14, 15)}
    child = {}
    radius = {0: 0.02}
    for f, ids in fingers.items():
        for level, j in enumerate(ids):
            child[j] = joints[ids[level + 1]] if level < 2 else tip_of[f]
            radius[j] = FINGER_RADII[f][level]
    rng = np.random.default_rng(seed)
    verts = np.zeros((778, 3))
    owner = np.zeros(778, dtype=np.int64)
    free = [i for i in range(778) if i not in TIP_VERTICES.values()]
    for f, vid in TIP_VERTICES.items():
        verts[vid] = tip_of[f]
        owner[vid] = fingers[f][2]
    reg = np.zeros((16, 778))
    k = 0

    def frame(d):
        d = d / np.linalg.norm(d)
        u = np.cross(d, (0.0, 0.0, 1.0) if abs(d[2]) < 0.9 else (1.0, 0.0, 0.0))
        u /= np.linalg.norm(u)
        return u, np.cross(d, u)

    for j in range(16):  # regressor rings: 6 vertices around each joint whose mean is the joint
        d = child[j] - joints[j] if j else np.array([1.0, 0.0, 0.0])
        u, v = frame(d)
        for a in np.arange(6) * (2 * np.pi / 6):
            i = free[k]
            k += 1
            verts[i] = joints[j] + radius[j] * (np.cos(a) * u + np.sin(a) * v)
            owner[i] = j
            reg[j, i] = 1.0 / 6.0
    rest = free[k:]
    per_finger = (len(rest) - 100) // 15
    for n, j in enumerate(range(1, 16)):
        d = child[j] - joints[j]
        u, v = frame(d)
        for i in rest[n * per_finger:(n + 1) * per_finger]:
            a, t = rng.uniform(0, 2 * np.pi), rng.uniform(0.0, 1.0)
            verts[i] = joints[j] + t * d + radius[j] * (np.cos(a) * u + np.sin(a) * v)
            owner[i] = j
    for i in rest[15 * per_finger:]:
        verts[i] = rng.uniform((0.0, -0.04, -0.012), (0.085, 0.04, 0.012))
        owner[i] = 0
    rot = Rotation.from_euler("xyz", [80.0, 15.0, -30.0], degrees=True).as_matrix()
    offset = np.array([0.095, 0.006, 0.006])
    data = {
        "v_template": verts @ rot.T + offset,
        "J_regressor": scipy.sparse.csc_matrix(reg) if sparse else reg,
        "kintree_table": np.array([[4294967295, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14], list(range(16))], dtype=np.int64),
        "f": rng.integers(0, 778, size=(1538, 3)),
        "weights": np.eye(16)[owner],
        "posedirs": np.zeros((778, 3, 135)),
        "shapedirs": np.zeros((778, 3, 10)),
    }
    if drop:
        data.pop(drop)
    return data


def _write_pkl(tmp_path, data, name="MANO_RIGHT.pkl") -> str:
    p = tmp_path / name
    with open(p, "wb") as f:
        pickle.dump(data, f, protocol=2)
    return str(p)


@pytest.mark.parametrize("sparse", [True, False])
def test_mano_pkl_builds_51_dof_hand(tmp_path, sparse):
    pkl = _write_pkl(tmp_path, synthetic_mano(sparse=sparse))
    spec = build_mano_from_pkl(pkl)
    assert spec.name == "mano_user"
    assert len(spec.dof_names) == 51
    ref = build_mano_spec()
    kp = keypoint_positions(spec, np.zeros(3), np.array([0.0, 0, 0, 1]), np.zeros(45))
    kr = keypoint_positions(ref, np.zeros(3), np.array([0.0, 0, 0, 1]), np.zeros(45))
    # the skeleton is recovered up to the wrist-frame choice (a small rotation about the palm normal)
    dist = lambda k: np.linalg.norm(k[:, None] - k[None], axis=-1)  # noqa: E731
    np.testing.assert_allclose(dist(kp), dist(kr), atol=1e-6)
    assert np.abs(kp - kr).max() < 0.01
    for f, radii in FINGER_RADII.items():
        for level in (1, 2, 3):
            assert spec.body(f"{f}{level}").capsules[0].radius == pytest.approx(radii[level - 1], abs=5e-4)
    np.testing.assert_allclose([d.lower for d in spec.finger_dofs], [d.lower for d in ref.finger_dofs])


def test_import_hand_routes_mano_pkl(tmp_path):
    pkl = _write_pkl(tmp_path, synthetic_mano())
    usd = import_hand(None, "mano_user", out_dir=str(tmp_path / "out"), mano=pkl)
    _check_round_trip(usd, 45, {})


def test_mano_pkl_chumpy_gives_clear_error(tmp_path, monkeypatch):
    fake = types.ModuleType("chumpy")

    class Ch:
        pass

    Ch.__module__, Ch.__qualname__ = "chumpy", "Ch"
    fake.Ch = Ch
    monkeypatch.setitem(sys.modules, "chumpy", fake)
    data = synthetic_mano()
    data["v_template"] = Ch()
    pkl = _write_pkl(tmp_path, data)
    monkeypatch.delitem(sys.modules, "chumpy")
    with pytest.raises(AssetError, match="chumpy") as e:
        build_mano_from_pkl(pkl)
    assert pkl in str(e.value) and "\n" not in str(e.value)


# ---- bad inputs --------------------------------------------------------------------------------------------------
def _bad(tmp_path, name: str, text: str) -> str:
    p = tmp_path / name
    p.write_text(text)
    return str(p)


BAD_URDF_JOINT = '<joint name="{n}" type="{t}"><parent link="palm"/><child link="f"/>{extra}</joint>'
URDF_TWO_LINKS = '<robot name="r"><link name="palm"><collision><geometry><box size="0.1 0.1 0.02"/></geometry></collision></link><link name="f"/>{joints}</robot>'


@pytest.mark.parametrize(
    "case, match",
    [
        ("missing", "file not found"),
        ("extension", "unknown extension"),
        ("malformed", "malformed XML"),
        ("no_joints", "no joints"),
        ("all_fixed", "no movable joints"),
        ("no_limit", "no lower/upper <limit>"),
        ("prismatic", "prismatic finger joints are not supported yet"),
        ("loop", "two parent joints"),
        ("pkl_missing_key", "'J_regressor'"),
        ("pkl_not_dict", "expected a dict"),
        ("bad_name", "not a valid identifier"),
        ("xml_root", "expected <robot>"),
    ],
)
def test_bad_inputs(tmp_path, case, match):
    out = tmp_path / "out"
    if case == "missing":
        path = str(tmp_path / "nothere.urdf")
    elif case == "extension":
        path = _bad(tmp_path, "hand.foo", "x")
    elif case == "malformed":
        path = _bad(tmp_path, "bad.urdf", "<robot><link name='a'></robot>")
    elif case == "no_joints":
        path = _bad(tmp_path, "nj.urdf", "<robot name='r'><link name='palm'/></robot>")
    elif case == "all_fixed":
        path = _bad(tmp_path, "fx.urdf", URDF_TWO_LINKS.format(joints=BAD_URDF_JOINT.format(n="j", t="fixed", extra="")))
    elif case == "no_limit":
        path = _bad(tmp_path, "nl.urdf", URDF_TWO_LINKS.format(joints=BAD_URDF_JOINT.format(n="j", t="revolute", extra='<axis xyz="0 1 0"/>')))
    elif case == "prismatic":
        path = _bad(tmp_path, "pr.urdf", URDF_TWO_LINKS.format(joints=BAD_URDF_JOINT.format(n="j", t="prismatic", extra='<limit lower="0" upper="0.01" effort="1" velocity="1"/>')))
    elif case == "loop":
        j1 = BAD_URDF_JOINT.format(n="j1", t="revolute", extra='<limit lower="0" upper="1" effort="1" velocity="1"/>')
        j2 = j1.replace('name="j1"', 'name="j2"')
        path = _bad(tmp_path, "loop.urdf", URDF_TWO_LINKS.format(joints=j1 + j2))
    elif case == "pkl_missing_key":
        path = _write_pkl(tmp_path, synthetic_mano(drop="J_regressor"))
    elif case == "pkl_not_dict":
        path = _write_pkl(tmp_path, [1, 2, 3])
    elif case == "bad_name":
        path = write_urdf(tmp_path, mesh=None)
    elif case == "xml_root":
        path = _bad(tmp_path, "odd.xml", "<sdf version='1.7'/>")
    name = "9bad name" if case == "bad_name" else "hand"
    with pytest.raises(AssetError, match=match) as e:
        import_hand(path, name, out_dir=str(out))
    msg = str(e.value)
    assert path in msg and "\n" not in msg
    assert not out.exists() or not os.listdir(out), "nothing may be written for a bad input"


# ---- frame conventions: a built-in hand written with rotated link frames ------------------------------------------
def _origin(p, m) -> str:
    from scipy.spatial.transform import Rotation

    return f'<origin xyz="{_v(p)}" rpy="{_v(Rotation.from_matrix(m).as_euler("xyz"))}"/>'


def write_links_urdf(links, density: float, path) -> str:
    """A tree of one-DoF links (:class:`LinkDesc`, in its own frames) as URDF: boxes, capsules, spheres, masses
    from ``density`` [kg/m³], revolute joints with the links' limits and efforts."""
    from hot_warp.assets.import_hand import collider_volume
    from hot_warp.rotations import quat_to_matrix

    parts = ['<?xml version="1.0"?>', '<robot name="rotated">']
    for lk in links:
        geo = []
        for c in lk.capsules:
            p0, p1 = np.asarray(c.p0), np.asarray(c.p1)
            length = float(np.linalg.norm(p1 - p0))
            if length < 1e-9:
                geo.append(f'<collision>{_origin(p0, np.eye(3))}<geometry><sphere radius="{c.radius}"/></geometry></collision>')
                continue
            z = (p1 - p0) / length
            x = np.cross((1.0, 0.0, 0.0) if abs(z[0]) < 0.9 else (0.0, 1.0, 0.0), z)
            x /= np.linalg.norm(x)
            rot = np.stack([x, np.cross(z, x), z], axis=1)
            geo.append(f'<collision>{_origin(0.5 * (p0 + p1), rot)}<geometry><capsule radius="{c.radius}" length="{length}"/></geometry></collision>')
        for b in lk.boxes:
            size = _v(2.0 * np.asarray(b.half_extents))
            geo.append(f'<collision>{_origin(b.center, quat_to_matrix(np.asarray(b.quat)))}<geometry><box size="{size}"/></geometry></collision>')
        mass = density * collider_volume(lk.capsules, lk.boxes)
        parts.append(f'<link name="{lk.name}"><inertial><mass value="{mass:.12g}"/></inertial>{"".join(geo)}</link>')
    for lk in links[1:]:
        (d,) = lk.dofs
        parts.append(
            f'<joint name="{d.name}" type="revolute">{_origin(lk.pos, quat_to_matrix(np.asarray(lk.quat)))}'
            f'<parent link="{lk.parent}"/><child link="{lk.name}"/><axis xyz="{_v(d.axis)}"/>'
            f'<limit lower="{d.lower!r}" upper="{d.upper!r}" effort="{d.effort}" velocity="5"/></joint>'
        )
    parts.append("</robot>")
    path.write_text("\n".join(parts))
    return str(path)


def rotated_allegro_urdf(tmp_path, seed: int = 0, negate=("joint_2",)) -> str:
    """The built-in Allegro's URDF-frame tree with every link frame turned by a random rotation (joint origins,
    axes and colliders compensated: the same kinematics and geometry) and the DoF in ``negate`` written with
    their axis and limits negated (the same joint, positive extending), as URDF."""
    import dataclasses

    from scipy.spatial.transform import Rotation

    from hot_warp.assets.allegro_hand import allegro_links, build_allegro_spec
    from hot_warp.assets.import_hand import reframe_links

    links = allegro_links()
    rng = np.random.default_rng(seed)
    turned = reframe_links(links, {lk.name: Rotation.random(random_state=rng).as_matrix() for lk in links})
    for lk in turned:
        lk.dofs = [dataclasses.replace(d, axis=tuple(-a for a in d.axis), lower=-d.upper, upper=-d.lower) if d.name in negate else d
                   for d in lk.dofs]
    return write_links_urdf(turned, build_allegro_spec().density, tmp_path / "rotated_allegro.urdf")


def test_rotated_allegro_import_derives_builtin_conventions(tmp_path):
    """An Allegro URDF whose link frames follow no convention imports into the built-in Allegro's frames: the
    same palm normal and finger direction, body axes (x bone, y flexion, z dorsal; the thumb base, whose one
    joint is neither about its bone nor across it, takes x along its bone), fingertip keypoints, flexion DoF,
    palm reference and fingertip contact candidates, in the world frame at random joint angles."""
    torch = pytest.importorskip("torch")
    from hot_warp.assets.allegro_hand import ROOT_OFFSET, URDF_TO_HAND, build_allegro_spec
    from hot_warp.assets.hand_spec import flexion_mask
    from hot_warp.hop.grasp_synthesis import TorchHand, _palm_reference
    from hot_warp.rotations import quat_to_matrix

    report: list[str] = []
    imp = load_hand_spec(rotated_allegro_urdf(tmp_path), "rotated_allegro", report=report)
    ref = build_allegro_spec()
    assert any(line.startswith("palm normal") for line in report) and any("sign flipped" in line and "joint_2" in line for line in report)
    assert [b.name for b in imp.bodies] == [b.name for b in ref.bodies]
    assert [(d.name, round(d.lower, 9), round(d.upper, 9)) for d in imp.finger_dofs] == [(d.name, round(d.lower, 9), round(d.upper, 9)) for d in ref.finger_dofs]
    np.testing.assert_array_equal(flexion_mask(imp), flexion_mask(ref))
    q = np.random.default_rng(1).uniform([d.lower for d in ref.finger_dofs], [d.upper for d in ref.finger_dofs])
    ident = np.array([0.0, 0.0, 0.0, 1.0])
    pi, qi = forward_kinematics(imp, np.zeros(3), ident, q)
    pr, qr = forward_kinematics(ref, np.zeros(3), ident, q)
    r, t = _rigid_fit(pi[1:], pr[1:])  # imported root frame -> built-in root frame, from the joint centres
    assert math.degrees(math.acos(min(1.0, (np.trace(r) - 1.0) / 2.0))) < 0.01  # palm normal and finger direction
    np.testing.assert_allclose(t, URDF_TO_HAND.T @ -np.asarray(ROOT_OFFSET), atol=1e-7)  # root origin: the file's
    np.testing.assert_allclose(pi[1:] @ r.T + t, pr[1:], atol=1e-7)
    for i, b in enumerate(imp.bodies):
        if b.name != "thumb_base":
            np.testing.assert_allclose(r @ quat_to_matrix(qi[i]), quat_to_matrix(qr[i]), atol=1e-6, err_msg=b.name)
    kpi = keypoint_positions(imp, np.zeros(3), ident, q) @ r.T + t
    kpr = keypoint_positions(ref, np.zeros(3), ident, q)
    names_i, names_r = [k.name for k in imp.keypoints], [k.name for k in ref.keypoints]
    for f in ("index", "middle", "ring", "thumb"):
        np.testing.assert_allclose(kpi[names_i.index(f"{f}_distal_tip")], kpr[names_r.index(f"{f}_tip")], atol=1e-7)
    np.testing.assert_allclose(r @ _palm_reference(imp) + t, _palm_reference(ref), atol=1e-7)
    # the fingertip bodies' contact candidates, in the world at q
    tq = torch.as_tensor(q[None])
    cands = []
    for spec, rot, shift in ((imp, r, t), (ref, np.eye(3), np.zeros(3))):
        hand = TorchHand(spec, "cpu", torch.float64)
        bp, br = hand.forward_kinematics(torch.zeros(1, 3, dtype=torch.float64), torch.eye(3, dtype=torch.float64)[None], tq)
        pts = hand.points_on_bodies(bp, br, hand.cand_body, hand.cand_local)[0].numpy() @ rot.T + shift
        tips = np.isin(hand.cand_body.numpy(), [i for i, b in enumerate(spec.bodies) if b.name.endswith("_distal")])
        cands.append(np.array(sorted(map(tuple, np.round(pts[tips], 6)))))
    assert len(cands[0]) == len(cands[1]) > 0
    np.testing.assert_allclose(cands[0], cands[1], atol=2e-6)


def test_import_palm_normal_option(tmp_path):
    """``palm_normal`` replaces the derived palm normal and is checked against the finger direction."""
    urdf = write_urdf(tmp_path, mesh=None)
    derived = load_hand_spec(urdf, "testhand")
    report: list[str] = []
    given = load_hand_spec(urdf, "testhand", palm_normal=(0.222, -0.192, 0.956), report=report)
    assert any("as given" in line for line in report)
    pd, _ = forward_kinematics(derived, np.zeros(3), np.array([0.0, 0, 0, 1]), np.zeros(derived.num_finger_dofs))
    pg, _ = forward_kinematics(given, np.zeros(3), np.array([0.0, 0, 0, 1]), np.zeros(given.num_finger_dofs))
    assert np.abs(pd - pg).max() < 2e-3  # the derived normal, to three decimals
    with pytest.raises(AssetError, match="within 45 deg of the finger direction"):
        load_hand_spec(urdf, "testhand", palm_normal=(1.0, 0.5, 0.0))
