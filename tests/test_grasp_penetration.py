"""Hand–object penetration (``hot_warp.penetration``): depth and volume of hand-built shapes at known depths inside a
box and a cylinder, the union of overlapping shapes, frame invariance, the Newton model's hand shapes against the
hand spec, and the report's arithmetic (per sequence max / mean, then mean ± std over sequences).

Tolerances. Depth: the deepest point of a round shape pressed into a face lies between surface samples ``s`` apart;
the nearest one is within an arc of ``s`` of it, so it reads shallower by at most r(1 − cos(s / r)) ≈ s² / (2r) (5e-5 m
for s = 1 mm, r = 1 cm); the object's grid SDF is exact on a flat face (trilinear interpolation of a linear function)
and off by ~h² / (8R) on a cylinder of radius R (4e-6 m here): 1e-4 m covers both. Volume: N interior points
(one per s³) estimate the penetrating share p of a shape's volume V; independent uniform points would have a standard
error V·sqrt(p(1 − p) / N), and Halton points do better; the tolerance is 3 of those standard errors.
"""

import math

import numpy as np
import pytest
import trimesh
import warp as wp

from hot_warp.penetration import (
    BOX,
    CAPSULE,
    CYLINDER,
    SPHERE,
    HandShapes,
    PenetrationMeter,
    hand_shapes,
    inside_shape_np,
    interior_points,
    mean_std,
    sequence_stats,
    shape_volume,
    table_row,
)

wp.config.quiet = True
DEVICES = ["cpu"] + (["cuda:0"] if wp.is_cuda_available() else [])
S = 1.0e-3  # surface and volume spacing [m]
DEPTH_TOL = 1.0e-4
BOX_HALF = 0.03  # the object: a 6 cm cube at the origin (top face z = 0.03)
IDENTITY = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
Y90 = (0.0, math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4))  # +90° about y: the shape's z axis onto the body's x


def _meter(kinds, sizes, xforms=None, mesh=None, device="cpu"):
    n = len(kinds)
    shapes = HandShapes(body=np.zeros(n, dtype=np.int32), kind=np.asarray(kinds, dtype=np.int32), size=np.asarray(sizes, dtype=np.float64),
                        xform=np.asarray(xforms if xforms is not None else [IDENTITY] * n, dtype=np.float64))
    mesh = mesh if mesh is not None else trimesh.creation.box(extents=(2 * BOX_HALF,) * 3)
    return PenetrationMeter(shapes, mesh.vertices, mesh.faces, surface_spacing=S, volume_spacing=S, device=device)


def _poses(positions, quat=(0.0, 0.0, 0.0, 1.0)):
    hb = np.zeros((len(positions), 1, 7))
    hb[:, 0, :3] = positions
    hb[:, 0, 3:] = quat
    oq = np.tile(np.asarray(IDENTITY), (len(positions), 1))
    return hb, oq


def _volume_tol(shape_vol, v):
    n = shape_vol / S**3
    p = min(max(v / shape_vol, 1e-3), 1.0 - 1e-3)
    return 3.0 * shape_vol * math.sqrt(p * (1.0 - p) / n)


def _cap(r, d):
    return math.pi * d * d * (3.0 * r - d) / 3.0


def _segment_area(r, d):
    return r * r * math.acos((r - d) / r) - (r - d) * math.sqrt(2.0 * r * d - d * d)


@pytest.mark.parametrize("device", DEVICES)
def test_sphere_into_box_face(device):
    r = 0.01
    m = _meter([SPHERE], [(r, 0.0, 0.0)], device=device)
    depths = np.array([0.0, 0.001, 0.003, 0.006, 0.012])
    depth, vol = m.measure(*_poses([(0.0, 0.0, BOX_HALF + r - d) for d in depths]))
    np.testing.assert_allclose(depth, depths, atol=DEPTH_TOL)
    assert vol[0] == 0.0
    for d, v in zip(depths[1:], vol[1:]):
        assert abs(v - _cap(r, d)) < _volume_tol(shape_volume(SPHERE, (r, 0, 0)), _cap(r, d)), (d, v, _cap(r, d))
    # far away: no penetration, nothing sampled
    far, vfar = m.measure(*_poses([(0.0, 0.0, 0.2)]))
    assert far[0] == 0.0 and vfar[0] == 0.0


@pytest.mark.parametrize("device", DEVICES)
def test_capsule_lying_on_box_face_rotated_and_offset(device):
    """A capsule along the body's x (the shape frame turned by 90° about y, as Newton's finger capsules), offset in the
    body frame, sunk by d: depth d; volume = circular segment × axis length + the two end caps' spherical caps."""
    r, hh, off = 0.008, 0.012, np.array([0.004, -0.003, 0.0])
    m = _meter([CAPSULE], [(r, hh, 0.0)], [(*off, *Y90)], device=device)
    depths = np.array([0.001, 0.004, 0.01])
    depth, vol = m.measure(*_poses([np.array([0.0, 0.0, BOX_HALF + r - d]) - off for d in depths]))
    np.testing.assert_allclose(depth, depths, atol=DEPTH_TOL)
    for d, v in zip(depths, vol):
        want = _segment_area(r, d) * 2 * hh + _cap(r, d)
        assert abs(v - want) < _volume_tol(shape_volume(CAPSULE, (r, hh, 0)), want), (d, v, want)


@pytest.mark.parametrize("device", DEVICES)
def test_box_corner_and_cylinder_flat(device):
    """A hand box tipped onto an edge (depth = the edge's sinking) and a cylinder standing on its flat end
    (volume = πr²d)."""
    h = np.array([0.01, 0.005, 0.004])
    tilt = (math.sin(math.pi / 8), 0.0, 0.0, math.cos(math.pi / 8))  # 45° about x: the lowest edge is at -(h_y + h_z)/√2
    low = (h[1] + h[2]) / math.sqrt(2.0)
    m = _meter([BOX], [h], device=device)
    depth, _ = m.measure(*_poses([(0.0, 0.0, BOX_HALF + low - 0.002)], tilt))
    assert abs(depth[0] - 0.002) < DEPTH_TOL
    r, hh = 0.006, 0.01
    m = _meter([CYLINDER], [(r, hh, 0.0)], device=device)
    depths = np.array([0.0005, 0.003])
    depth, vol = m.measure(*_poses([(0.0, 0.0, BOX_HALF + hh - d) for d in depths]))
    np.testing.assert_allclose(depth, depths, atol=DEPTH_TOL)
    for d, v in zip(depths, vol):
        want = math.pi * r * r * d
        assert abs(v - want) < _volume_tol(shape_volume(CYLINDER, (r, hh, 0)), want)


def test_sphere_into_cylinder_side():
    """A sphere against the curved side of a cylinder (R = 3 cm), its centre R + r − d from the axis: depth d; volume
    against an independent estimate (2·10⁵ Halton points of the sphere tested against the cylinder analytically)."""
    big_r, r, d = 0.03, 0.01, 0.004
    cyl = trimesh.creation.cylinder(radius=big_r, height=0.08, sections=256)
    m = _meter([SPHERE], [(r, 0.0, 0.0)], mesh=cyl)
    c = np.array([big_r + r - d, 0.0, 0.0])
    depth, vol = m.measure(*_poses([c]))
    # the polygonal cylinder's faces lie up to R(1 − cos(π/256)) = 2.3e-6 m inside the circle
    assert abs(depth[0] - d) < DEPTH_TOL
    p = c + interior_points(SPHERE, (r, 0.0, 0.0), 0.2 * S) 
    want = shape_volume(SPHERE, (r, 0, 0)) * np.mean(np.hypot(p[:, 0], p[:, 1]) < big_r)
    assert abs(vol[0] - want) < _volume_tol(shape_volume(SPHERE, (r, 0, 0)), want), (vol[0], want)


def test_overlapping_shapes_count_once_and_frames_do_not_matter():
    """Two coincident spheres penetrate as one; moving hand and object together changes nothing."""
    r, d = 0.01, 0.005
    one = _meter([SPHERE], [(r, 0, 0)])
    two = _meter([SPHERE, SPHERE], [(r, 0, 0), (r, 0, 0)])
    hb, oq = _poses([(0.0, 0.0, BOX_HALF + r - d)])
    d1, v1 = one.measure(hb, oq)
    d2, v2 = two.measure(hb, oq)
    assert d1[0] == pytest.approx(d2[0]) and v1[0] == pytest.approx(v2[0], rel=1e-6)
    # a world transform applied to both bodies
    t = np.array([0.3, -0.2, 0.5])
    q = np.array([0.2, -0.4, 0.1, 0.8]) / np.linalg.norm([0.2, -0.4, 0.1, 0.8])
    from hot_warp.rotations import quat_mul, quat_to_matrix

    R = quat_to_matrix(q)
    hb2, oq2 = hb.copy(), oq.copy()
    hb2[0, 0, :3] = t + R @ hb[0, 0, :3]
    hb2[0, 0, 3:] = quat_mul(q, hb[0, 0, 3:])
    oq2[0, :3] = t
    oq2[0, 3:] = q
    d3, v3 = one.measure(hb2, oq2)
    assert d3[0] == pytest.approx(d1[0], abs=2e-6) and v3[0] == pytest.approx(v1[0], rel=1e-3)


def test_interior_points_fill_the_shape():
    for kind, size in ((SPHERE, (0.01, 0, 0)), (CAPSULE, (0.008, 0.012, 0)), (BOX, (0.01, 0.005, 0.004)), (CYLINDER, (0.006, 0.01, 0))):
        p = interior_points(kind, size, S)
        assert np.all(inside_shape_np(kind, size, p))
        assert len(p) == pytest.approx(shape_volume(kind, size) / S**3, rel=0.05)


def test_newton_hand_shapes_match_the_hand_spec():
    """The MANO hand's colliders as the env's Newton model holds them: one capsule per spec capsule (radius, half
    segment length) and the palm box (half extents)."""
    import newton
    from newton.solvers import SolverMuJoCo

    from hot_warp.assets.library import hand_usd_path, load_hand_spec

    b = newton.ModelBuilder()
    SolverMuJoCo.register_custom_attributes(b)
    b.add_usd(hand_usd_path("mano"), enable_self_collisions=False)
    model = b.finalize(device="cpu")
    spec = load_hand_spec("mano")
    shapes = hand_shapes(model, len(spec.bodies))
    want = sorted([(i, CAPSULE, round(c.radius, 5), round(float(np.linalg.norm(np.subtract(c.p1, c.p0))) / 2, 5)) for i, bd in enumerate(spec.bodies)
                   for c in bd.capsules] + [(i, BOX, *np.round(bx.half_extents, 5)[:2]) for i, bd in enumerate(spec.bodies) for bx in bd.boxes])
    got = sorted((int(bo), int(k), round(float(s[0]), 5), round(float(s[1]), 5)) for bo, k, s in zip(shapes.body, shapes.kind, shapes.size))
    assert got == want


def test_report_arithmetic():
    seqs = [np.array([0.0, 0.002, 0.004]), np.array([0.001, 0.001]), np.array([0.0, 0.0, 0.0, 0.006])]
    assert sequence_stats(seqs[0]) == pytest.approx((0.004, 0.002))
    assert mean_std([1.0, 3.0]) == pytest.approx((2.0, 1.0))  # population std
    row = table_row(seqs, [1e-6 * s for s in seqs])
    maxes, means = np.array([0.004, 0.001, 0.006]), np.array([0.002, 0.001, 0.0015])
    assert row["sequences"] == 3 and row["frames"] == 9
    assert row["max_cm"] == pytest.approx([-100 * maxes.mean(), 100 * maxes.std()])
    assert row["avg_cm"] == pytest.approx([-100 * means.mean(), 100 * means.std()])
    assert row["max_volume_cm3"] == pytest.approx([1e6 * 1e-6 * maxes.mean(), 1e6 * 1e-6 * maxes.std()])
    assert row["max_cm"][0] < 0 < row["max_cm"][1]  # signed as the paper: negative inside, the spread positive
