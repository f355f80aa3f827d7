"""Grasp synthesis (torch), the force-closure check, the grasp-set format and the in-simulation hold test."""

import dataclasses
import json
import os

import numpy as np
import pytest

from hot_warp.assets.hand_spec import forward_kinematics, keypoint_positions
from hot_warp.assets.library import load_hand_spec, load_object_geometry
from hot_warp.hop.force_closure import ferrari_canny
from hot_warp.hop.grasp_set import GRASPS_FILE, GraspSet
from hot_warp.hop.grasp_synthesis import GEOMETRY_TERMS, ConvexSDF, TorchHand, passes_thresholds, quality_thresholds, synthesize_grasps
from hot_warp.rotations import quat_angle, quat_from_euler_xyz, quat_to_matrix

torch = pytest.importorskip("torch")

COUNT = 16
STEPS = {"cube": 1000, "bottle": 1500}
MIN_PASS = {"cube": 0.5, "bottle": 0.25}
"""Documented minimum fraction of candidates meeting :func:`quality_thresholds` (measured with seed 0 on
CPU: cube 14/16 at 1000 steps, bottle 4/16 at 1000 and 10/16 at 1500 steps)."""
MIN_FC_EPSILON = {"cube": 0.75, "bottle": 0.5}
"""Minimum fraction of threshold-passing grasps with a positive Ferrari–Canny epsilon."""


def _devices():
    return ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


@pytest.fixture(scope="module")
def grasps():
    """16 MANO grasps on the cube and on the bottle (seed 0, CPU)."""
    return {obj: synthesize_grasps("mano", obj, COUNT, seed=0, steps=STEPS[obj]) for obj in ("cube", "bottle")}


@pytest.mark.parametrize("device", _devices())
def test_torch_fk_matches_numpy(device):
    spec = load_hand_spec("mano")
    rng = np.random.default_rng(3)
    lo = np.array([d.lower for d in spec.finger_dofs])
    hi = np.array([d.upper for d in spec.finger_dofs])
    q = rng.uniform(lo, hi, size=(8, len(lo)))
    wp = rng.normal(size=(8, 3)) * 0.2
    wq = quat_from_euler_xyz(rng.uniform(-3.0, 3.0, size=(8, 3)))
    bp, bq = forward_kinematics(spec, wp, wq, q)
    th = TorchHand(spec, device, torch.float64)
    tp, tr = th.forward_kinematics(torch.tensor(wp, device=device), torch.tensor(quat_to_matrix(wq), device=device), torch.tensor(q, device=device))
    assert np.abs(tp.cpu().numpy() - bp).max() < 1e-12
    assert np.abs(tr.cpu().numpy() - quat_to_matrix(bq)).max() < 1e-12
    assert np.abs(bp[:, 1:] - bp[:, :1]).max() > 0.05  # the fingers did move away from the wrist


def test_convex_sdf_on_cube():
    _, pieces = load_object_geometry("cube")
    half = float(np.abs(pieces[0].vertices).max())
    sdf = ConvexSDF(pieces, "cpu", torch.float64)
    pts = torch.tensor([[0.0, 0.0, 0.0], [half + 0.01, 0.0, 0.0], [0.0, -half + 0.004, 0.0]], dtype=torch.float64)
    d, n = sdf(pts, with_normal=True)
    np.testing.assert_allclose(d.numpy(), [-half, 0.01, -0.004], atol=1e-9)
    np.testing.assert_allclose(n[1].numpy(), [1.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(n[2].numpy(), [0.0, -1.0, 0.0], atol=1e-9)


def test_convex_sdf_warp_kernel_matches_the_torch_route():
    # the float32 default (one Warp thread per point) against the GEMM route: same distance up to float32 rounding,
    # the same selected face (so the same normal and gradient), NaN for a non-finite point
    _, pieces = load_object_geometry("bottle")
    fast, ref = ConvexSDF(pieces, "cpu"), ConvexSDF(pieces, "cpu", backend="torch")
    assert (fast.backend, ref.backend) == ("warp", "torch")
    gen = torch.Generator().manual_seed(3)
    x = 0.3 * torch.rand(2000, 3, generator=gen) - 0.15
    x[7] = float("nan")
    x = x.requires_grad_(True)
    w = torch.rand(2000, generator=gen)
    out = {}
    for sdf in (fast, ref):
        d, n = sdf(x, with_normal=True)
        ok = torch.isfinite(d)
        (g,) = torch.autograd.grad((w * d)[ok].sum(), x)
        out[sdf.backend] = (d.detach().numpy(), n.numpy(), g.numpy())
    (d, n, g), (rd, rn, rg) = out["warp"], out["torch"]
    assert np.isnan(d[7]) and np.isnan(rd[7])
    keep = np.arange(2000) != 7
    assert (rd[keep] < 0).any() and (rd[keep] > 0).any()  # inside and outside points both tested
    np.testing.assert_allclose(d[keep], rd[keep], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(n[keep], rn[keep])
    np.testing.assert_array_equal(g, rg)


def test_self_penetration_warp_kernels_match_the_torch_route():
    # float32 hands sum the sphere pairs in a Warp kernel with a hand-written adjoint: same energy and gradient as
    # torch's gather / norm / relu route, on poses with the fingers bent into each other
    from hot_warp.hop.grasp_synthesis import GraspEnergy, SynthesisConfig, initial_poses, object_geometry

    spec = load_hand_spec("mano")
    hand = TorchHand(spec, "cpu")
    assert hand.spen_backend == "warp" and TorchHand(spec, "cpu", torch.float64).spen_backend == "torch"
    visual, pieces = object_geometry("bottle")
    cfg = SynthesisConfig()
    rng = np.random.default_rng(1)
    x = torch.as_tensor(initial_poses(spec, visual.convex_hull, 64, rng, cfg), dtype=torch.float32)
    x[:, 9:] += torch.as_tensor(rng.normal(0.0, 0.4, size=x[:, 9:].shape), dtype=torch.float32)
    wp_, wr, q = GraspEnergy(hand, ConvexSDF(pieces, "cpu"), cfg).unpack(x)
    bp, br = hand.forward_kinematics(wp_, wr, q)
    centres = hand.points_on_bodies(bp, br, hand.sphere_body, hand.sphere_local).detach().requires_grad_(True)
    w = torch.rand(64, generator=torch.Generator().manual_seed(0))
    out = {}
    for backend in ("warp", "torch"):
        hand.spen_backend = backend
        e = hand.self_penetration(bp, br, centres)
        (g,) = torch.autograd.grad((w * e).sum(), centres)
        out[backend] = (e.detach().numpy(), g.numpy())
    (e, g), (re, rg) = out["warp"], out["torch"]
    assert (re > 0).sum() > 10  # overlapping pairs exercised
    np.testing.assert_allclose(e, re, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(g, rg, rtol=1e-5, atol=1e-6)


def test_convex_sdf_rejects_a_bad_backend():
    _, pieces = load_object_geometry("cube")
    with pytest.raises(ValueError, match="backend must be"):
        ConvexSDF(pieces, "cpu", backend="numpy")
    with pytest.raises(ValueError, match="float32 only"):
        ConvexSDF(pieces, "cpu", torch.float64, backend="warp")
    assert ConvexSDF(pieces, "cpu", torch.float64).backend == "torch"


def test_convex_sdf_gradient_is_the_selected_face_normal():
    # the custom backward must equal autograd through the plane distances (max over faces, min over pieces)
    _, pieces = load_object_geometry("bottle")
    sdf = ConvexSDF(pieces, "cpu", torch.float64)
    gen = torch.Generator().manual_seed(0)
    x = (0.2 * torch.rand(400, 3, 3, generator=gen, dtype=torch.float64) - 0.1).requires_grad_(True)
    w = torch.rand(400, 3, generator=gen, dtype=torch.float64)
    d, n = sdf(x, with_normal=True)
    (g,) = torch.autograd.grad((w * d).sum(), x)
    ref_x = x.detach().reshape(-1, 3).requires_grad_(True)
    s = torch.einsum("nk,pfk->npf", ref_x, sdf.normals) - sdf.offsets
    ref_d = s.max(dim=-1).values.min(dim=-1).values
    (ref_g,) = torch.autograd.grad((w.reshape(-1) * ref_d).sum(), ref_x)
    np.testing.assert_allclose(d.detach().numpy().reshape(-1), ref_d.detach().numpy(), rtol=0, atol=1e-15)
    np.testing.assert_allclose(g.numpy().reshape(-1, 3), ref_g.numpy(), rtol=0, atol=1e-15)
    np.testing.assert_allclose(g.numpy(), w.numpy()[..., None] * n.numpy(), rtol=0, atol=1e-15)
    assert (d < 0).any() and (d > 0).any()  # points inside and outside


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_energy_backends_agree():
    # the Warp kernels on torch's CUDA stream against the torch ops: same energy and gradient
    from hot_warp.hop.grasp_synthesis import GraspEnergy, SynthesisConfig, initial_contacts, initial_poses, object_geometry

    cfg = SynthesisConfig()
    spec = load_hand_spec("mano")
    visual, pieces = object_geometry("bottle")
    hand = TorchHand(spec, "cuda")
    rng = np.random.default_rng(0)
    x0 = torch.as_tensor(initial_poses(spec, visual.convex_hull, 256, rng, cfg), dtype=torch.float32, device="cuda")
    pool, size = (a.cpu().numpy() for a in hand.contact_pools(4))
    c0 = torch.as_tensor(initial_contacts(pool, size, 256, rng), device="cuda")
    out = {}
    for backend in ("warp", "torch"):
        hand.spen_backend = backend
        x = x0.clone().requires_grad_(True)
        e, _ = GraspEnergy(hand, ConvexSDF(pieces, "cuda", backend=backend), cfg)(x, c0)
        (g,) = torch.autograd.grad(e.sum(), x)
        out[backend] = (e.detach().cpu().numpy(), g.cpu().numpy())
    np.testing.assert_allclose(out["warp"][0], out["torch"][0], rtol=1e-4, atol=1e-5)
    # a point within float32 rounding of two faces may select the other face's normal (the distance is the same):
    # allow that in a few grasps' gradients, not more
    close = np.isclose(out["warp"][1], out["torch"][1], rtol=1e-3, atol=1e-3).all(axis=1)
    assert close.mean() >= 0.98, f"{int((~close).sum())} of 256 grasps' gradients differ"


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_graph_optimisation_replays_the_eager_chain():
    # with no Langevin noise, no contact switches and a near-zero temperature the chain does not depend on the
    # random draws (a proposal is accepted iff it lowers the energy), so graph replay and eager stepping must agree
    from hot_warp.hop.grasp_synthesis import GraspEnergy, SynthesisConfig, initial_contacts, initial_poses, object_geometry, optimize

    cfg = SynthesisConfig(num_contacts=4, langevin_noise=0.0, switch_prob=0.0, init_temperature=1e-30)
    spec = load_hand_spec("mano")
    visual, pieces = object_geometry("bottle")
    hand = TorchHand(spec, "cuda")
    energy = GraspEnergy(hand, ConvexSDF(pieces, "cuda"), cfg)
    rng = np.random.default_rng(0)
    x0 = torch.as_tensor(initial_poses(spec, visual.convex_hull, 32, rng, cfg), dtype=torch.float32, device="cuda")
    pool, size = (a.cpu().numpy() for a in hand.contact_pools(4))
    c0 = torch.as_tensor(initial_contacts(pool, size, 32, rng), device="cuda")
    runs = {}
    for graph in (False, True):
        info = {}
        x, c, e, _ = optimize(energy, x0, c0, 60, torch.Generator(device="cuda").manual_seed(1), cfg, cuda_graph=graph, info=info)
        assert info["cuda_graph"] is graph
        runs[graph] = (x.cpu().numpy(), c.cpu().numpy(), e.cpu().numpy())
    np.testing.assert_array_equal(runs[False][1], runs[True][1])
    np.testing.assert_allclose(runs[False][0], runs[True][0], atol=1e-5)
    np.testing.assert_allclose(runs[False][2], runs[True][2], rtol=1e-4, atol=1e-6)
    assert (runs[True][2] < energy(x0, c0)[0].detach().cpu().numpy()).mean() > 0.9  # the chain did descend


def test_ferrari_canny_cases():
    a = 0.025
    # two fingers on +x against two on -x, spread along y and z: force closure
    pts = np.array([[a, 0.01, 0.01], [a, -0.01, -0.01], [-a, 0.01, -0.01], [-a, -0.01, 0.01]])
    nrm = np.array([[-1.0, 0, 0], [-1.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0]])
    eps = ferrari_canny(pts, nrm)
    assert eps > 0.05
    # all contacts on one face cannot hold anything
    assert ferrari_canny(pts[:2], nrm[:2]) == 0.0
    assert ferrari_canny(np.array([[a, 0.01, 0.0], [a, -0.01, 0.0], [a, 0.0, 0.01], [a, 0.0, -0.01]]), np.tile([-1.0, 0, 0], (4, 1))) == 0.0
    # a two-point antipodal pinch cannot resist a torque about its axis (point contacts)
    assert ferrari_canny(np.array([[a, 0, 0], [-a, 0, 0]]), np.array([[-1.0, 0, 0], [1.0, 0, 0]])) == 0.0
    # less friction, smaller epsilon
    assert 0.0 < ferrari_canny(pts, nrm, mu=0.3) < eps


def test_ferrari_canny_estimate_tracks_epsilon_and_has_finite_gradients():
    """E_eps's ε estimate (torch, differentiable) is close to the exact Ferrari–Canny ε where the grasp is in force
    closure, not positive where it is not (all contacts on one face, a collinear pinch), and its gradient with respect
    to the contact points is finite; E_eps = relu(target − ε̂) is then 0 for a grasp above the target and positive
    for the one-face grasp."""
    from hot_warp.hop.grasp_synthesis import ferrari_canny_estimate  # noqa: PLC0415

    a = 0.025
    good = np.array([[a, 0.01, 0.01], [a, -0.01, -0.01], [-a, 0.01, -0.01], [-a, -0.01, 0.01]])
    good_n = np.array([[-1.0, 0, 0], [-1.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0]])
    one_face = np.array([[a, 0.01, 0.0], [a, -0.01, 0.0], [a, 0.0, 0.01], [a, 0.0, -0.01]])
    one_face_n = np.tile([-1.0, 0, 0], (4, 1))
    pinch = np.array([[a, 0, 0], [-a, 0, 0], [a, 0, 0], [-a, 0, 0]])
    pinch_n = np.array([[-1.0, 0, 0], [1.0, 0, 0], [-1.0, 0, 0], [1.0, 0, 0]])
    p4 = torch.tensor(np.stack([good, one_face, pinch]), requires_grad=True)
    n4 = torch.tensor(np.stack([good_n, one_face_n, pinch_n]))
    est = ferrari_canny_estimate(p4, n4)
    e_eps = torch.relu(0.05 - est)
    est = est.detach().numpy()
    exact = [ferrari_canny(good, good_n), ferrari_canny(one_face, one_face_n), ferrari_canny(pinch, pinch_n)]
    assert exact[0] > 0.05 and exact[1] == 0.0 and exact[2] == 0.0
    assert exact[0] - 1e-9 <= est[0] < 1.1 * exact[0]  # min over the directions found: an upper bound of ε
    assert est[1] <= 1e-6 and est[2] <= 1e-6
    assert float(e_eps[0].detach()) == 0.0 and float(e_eps[1].detach()) > 0.04
    e_eps.sum().backward()
    assert torch.isfinite(p4.grad).all()
    # 24 grasps of 5 random contacts on a sphere of radius 3 cm, inward normals: a spread of epsilons
    d = np.random.default_rng(0).normal(size=(24, 5, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    p5 = torch.tensor(0.03 * d, requires_grad=True)
    est5 = ferrari_canny_estimate(p5, torch.tensor(-d))
    exact5 = np.array([ferrari_canny(0.03 * d[i], -d[i]) for i in range(len(d))])
    pos = exact5 > 0
    assert pos.sum() >= 5 and np.all(est5.detach().numpy()[~pos] < 0.02)
    assert np.corrcoef(exact5, est5.detach().numpy())[0, 1] > 0.9
    est5.sum().backward()
    assert torch.isfinite(p5.grad).all() and p5.grad.abs().max() > 0


@pytest.mark.parametrize("obj", ["cube", "bottle"])
def test_synthesis_meets_thresholds(grasps, obj):
    g = grasps[obj]
    spec = load_hand_spec("mano")
    assert len(g) == COUNT and g.hand == "mano" and g.object == obj
    assert g.hand_keypoints.shape == (COUNT, 21, 3) and g.contact_points.shape == (COUNT, 4, 3)
    assert not g.held.any()
    np.testing.assert_allclose(np.linalg.norm(g.wrist_quat, axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(g.contact_normals, axis=-1), 1.0, atol=1e-5)
    kp = keypoint_positions(spec, g.wrist_pos, g.wrist_quat, g.finger_q)
    np.testing.assert_allclose(g.hand_keypoints, kp, atol=1e-5)
    lo = np.array([d.lower for d in spec.finger_dofs])
    hi = np.array([d.upper for d in spec.finger_dofs])
    assert np.all(g.finger_q >= lo - 1e-6) and np.all(g.finger_q <= hi + 1e-6)
    ok = passes_thresholds(g)
    t = quality_thresholds()
    assert ok.mean() >= MIN_PASS[obj], f"{obj}: {ok.sum()}/{COUNT} meet {t}"
    geometry = passes_thresholds(g, terms=GEOMETRY_TERMS)  # the hold-test gate of bench/grasp_bench.py
    np.testing.assert_array_equal(ok, geometry & (g.fc_residual < t["fc_residual"]))
    np.testing.assert_array_equal(geometry, (g.max_penetration < t["max_penetration"]) & (g.contact_distance < t["contact_distance"]))
    with pytest.raises(ValueError, match="unknown terms"):
        passes_thresholds(g, terms=("penetration",))
    # the hand is at the object, not just anywhere: every good grasp's wrist is within a palm length
    # (10 cm) of the object's bounding sphere
    visual, _ = load_object_geometry(obj)
    radius = float(np.linalg.norm(visual.vertices, axis=1).max())
    assert np.linalg.norm(g.wrist_pos[ok], axis=1).max() < radius + 0.10
    assert np.all(g.max_penetration[ok] < t["max_penetration"])
    assert np.all(g.contact_distance[ok] < t["contact_distance"])
    # independent check: Ferrari–Canny epsilon of the chosen contacts (point contacts, mu = 0.8). E_fc is
    # also zero for a collinear two-finger pinch, which point contacts cannot close against a torque about
    # the pinch line, so not every grasp passes (measured: cube 13/14, bottle 6/10)
    eps = np.array([ferrari_canny(g.contact_points[i], g.contact_normals[i]) for i in np.nonzero(ok)[0]])
    assert (eps > 0).mean() >= MIN_FC_EPSILON[obj], f"{obj}: epsilon {eps}"


def test_synthesis_is_deterministic():
    a = synthesize_grasps("mano", "cube", 3, seed=5, steps=40)
    b = synthesize_grasps("mano", "cube", 3, seed=5, steps=40)
    c = synthesize_grasps("mano", "cube", 3, seed=6, steps=40)
    np.testing.assert_array_equal(a.wrist_pos, b.wrist_pos)
    np.testing.assert_array_equal(a.finger_q, b.finger_q)
    assert np.abs(a.wrist_pos - c.wrist_pos).max() > 1e-3


def test_grasp_set_round_trip_and_rejection(grasps, tmp_path):
    g = grasps["cube"]
    g.save(str(tmp_path / "ok"))
    back = GraspSet.load(str(tmp_path / "ok"))
    assert back.hand == "mano" and back.object == "cube" and back.dof_names == g.dof_names
    for key in ("wrist_pos", "wrist_quat", "finger_q", "hand_keypoints", "contact_points", "fc_residual", "held"):
        np.testing.assert_array_equal(getattr(back, key), getattr(g, key))
    sub = back.subset(np.arange(len(back)) < 3)
    assert len(sub) == 3 and sub.finger_q.shape == (3, g.finger_q.shape[1])
    # a subset drops the hold test's per-grasp lists (they would be misaligned), keeps its settings; a copy keeps all
    back.extra["parts"] = [{"extra": {"hold_test": {"squeeze": 0.3, "max_shift": [0.01] * len(back)}}}]
    part = back.subset(np.arange(len(back)) < 3).extra["parts"][0]["extra"]["hold_test"]
    assert part == {"squeeze": 0.3}
    assert back.subset(np.arange(len(back))).extra["parts"][0]["extra"]["hold_test"]["max_shift"] == [0.01] * len(back)
    with open(tmp_path / "ok" / "manifest.json") as f:
        assert json.load(f)["schema"] == "hot_warp.grasps/1"

    def corrupt(name, key, fn):
        d = tmp_path / name
        g.save(str(d))
        with np.load(d / GRASPS_FILE) as z:
            arrays = {k: z[k] for k in z.files}
        arrays[key] = fn(arrays[key])
        np.savez(d / GRASPS_FILE, **arrays)
        with pytest.raises(ValueError) as err:
            GraspSet.load(str(d))
        assert key in str(err.value) and GRASPS_FILE in str(err.value)

    corrupt("shape", "finger_q", lambda a: a[:, :-1])
    corrupt("target_shape", "finger_target", lambda a: a[:, :-1])
    # finger_target (the squeezed PD targets of a held grasp) round-trips; a file written before it existed loads
    # it as finger_q
    g2 = g.subset(np.arange(len(g)))
    g2.finger_target[:2] += 0.3
    g2.save(str(tmp_path / "target"))
    np.testing.assert_array_equal(GraspSet.load(str(tmp_path / "target")).finger_target, g2.finger_target)
    with np.load(tmp_path / "target" / GRASPS_FILE) as z:
        arrays = {k: z[k] for k in z.files if k != "finger_target"}
    np.savez(tmp_path / "target" / GRASPS_FILE, **arrays)
    np.testing.assert_array_equal(GraspSet.load(str(tmp_path / "target")).finger_target, g2.finger_q)
    corrupt("nan", "wrist_pos", lambda a: np.where(np.arange(a.size).reshape(a.shape) == 4, np.nan, a))
    corrupt("quat", "wrist_quat", lambda a: a * 1.5)
    corrupt("dtype", "held", lambda a: a.astype(np.float32))
    os.remove(tmp_path / "ok" / GRASPS_FILE)
    with pytest.raises(ValueError, match=GRASPS_FILE):
        GraspSet.load(str(tmp_path / "ok"))


def test_merge_concatenates_sets_and_rejects_mismatches(grasps, tmp_path, capsys):
    from hot_warp.hop.__main__ import main

    cube = grasps["cube"]
    a = cube.subset(np.arange(len(cube)) < 5)
    b = cube.subset(np.arange(len(cube)) >= 5)
    b.held[:] = np.arange(len(b)) % 2 == 0
    a.save(str(tmp_path / "a"))
    b.save(str(tmp_path / "b"))
    grasps["bottle"].save(str(tmp_path / "bottle"))
    assert main(["merge", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "ab")]) == 0
    ab = GraspSet.load(str(tmp_path / "ab"))
    np.testing.assert_array_equal(ab.finger_q, np.concatenate([a.finger_q, b.finger_q]))
    np.testing.assert_array_equal(ab.held, np.concatenate([a.held, b.held]))
    assert [p["count"] for p in ab.extra["parts"]] == [5, len(cube) - 5]
    assert ab.extra["parts"][1]["source"] == str(tmp_path / "b")
    assert main(["merge", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "held"), "--held-only"]) == 0
    held = GraspSet.load(str(tmp_path / "held"))
    assert len(held) == int(a.held.sum() + b.held.sum()) and held.held.all()
    # --keep: N held grasps spread over the set, the subset the farthest-point rule picks
    assert main(["merge", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "kept"), "--held-only", "--keep", "2"]) == 0
    kept = GraspSet.load(str(tmp_path / "kept"))
    np.testing.assert_array_equal(kept.finger_q, held.subset(held.diverse(2)).finger_q)
    assert len(kept) == min(2, len(held)) and kept.held.all()
    assert main(["merge", str(tmp_path / "a"), "--out", str(tmp_path / "bad"), "--keep", "0"]) == 2
    assert "--keep" in capsys.readouterr().err
    # a different object is refused, naming the offending set and key
    assert main(["merge", str(tmp_path / "a"), str(tmp_path / "bottle"), "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err
    assert "bottle" in err and "object" in err
    assert not os.path.exists(tmp_path / "bad")


def test_diverse_grasps_are_spread_over_the_set():
    """GraspSet.diverse: farthest-point sampling on the hand keypoints. On a set of two tight clusters of hands (3 and
    7 grasps, 1 m apart) two picks take one grasp of each cluster, the first the one nearest the set's mean hand;
    n at or above the set's size keeps every grasp in order; the result does not depend on the call."""
    base = GraspSet.load(os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "hop", "data",
                                      "grasps_mano_bottle")).subset(np.arange(10))
    rng = np.random.default_rng(0)
    kp = base.hand_keypoints[:1].repeat(10, axis=0) + rng.normal(scale=1e-3, size=base.hand_keypoints.shape)
    kp[7:] += 1.0  # cluster B: grasps 7, 8, 9
    base.hand_keypoints = kp.astype(np.float32)
    two = base.diverse(2)
    assert len(two) == 2 and (two < 7).sum() == 1 and (two >= 7).sum() == 1
    mean_hand = np.linalg.norm(kp - kp.mean(axis=0), axis=-1).mean(axis=-1)
    assert int(np.argmin(mean_hand)) in two.tolist()
    np.testing.assert_array_equal(base.diverse(2), two)
    np.testing.assert_array_equal(base.diverse(10), np.arange(10))
    np.testing.assert_array_equal(base.diverse(50), np.arange(10))
    assert len(set(base.diverse(5).tolist())) == 5
    with pytest.raises(ValueError, match="at least 1"):
        base.diverse(0)


def test_hold_filter_keeps_good_and_rejects_far_grasps(grasps):
    from hot_warp.hop.grasp_filter import filter_grasps  # noqa: PLC0415

    g = grasps["cube"]
    ok = np.nonzero(passes_thresholds(g))[0]
    eps = np.array([ferrari_canny(g.contact_points[i], g.contact_normals[i]) for i in ok])
    good = ok[np.argsort(-eps)[:6]]
    cand = g.subset(np.concatenate([good, good[:1]]))
    far = len(cand) - 1
    cand.wrist_pos[far] += np.array([0.0, 0.0, 0.5])  # a hand half a metre above the object holds nothing
    out = filter_grasps(cand, device="cpu", seed=0)
    assert len(out) == len(cand)
    assert not out.held[far]
    assert out.extra["hold_test"]["max_shift"][far] > 0.5  # the free object was pushed far away by the loads
    assert out.held[:far].any(), f"no good grasp held: shifts {out.extra['hold_test']['max_shift']}"
    h = np.nonzero(out.held)[0]
    # held grasps are re-expressed at their settled pose: close to the synthesised one, FK-consistent
    assert np.linalg.norm(out.wrist_pos[h] - cand.wrist_pos[h], axis=1).max() < 0.05
    spec = load_hand_spec("mano")
    np.testing.assert_allclose(out.hand_keypoints[h], keypoint_positions(spec, out.wrist_pos[h], out.wrist_quat[h], out.finger_q[h]), atol=1e-5)
    # finger_q is where the fingers settled, finger_target the squeezed targets (synthesised angles + squeeze on the
    # touching chains) that held the object; a grasp that is not held keeps target = pose
    np.testing.assert_allclose(out.finger_q[h], np.array(out.extra["hold_test"]["settled_finger_q"])[h], atol=1e-6)
    squeeze = out.finger_target[h] - cand.finger_q[h]
    assert squeeze.min() > -1e-6 and squeeze.max() > 0.1
    np.testing.assert_array_equal(out.finger_target[far], out.finger_q[far])
    assert max(out.extra["hold_test"]["max_shift"][i] for i in h) < 0.02
    # the free object stays put while nothing pushes (settle), then the first load (+x) carries it away
    phases = out.extra["hold_test"]["first_failed_phase"]
    assert phases[far] == 1 and all(phases[i] == -1 for i in h)


def test_diagonal_loads_append_phases_without_changing_the_axis_verdicts(grasps):
    """``HoldTestConfig.diagonals`` loads along the 8 cube diagonals after the 6 axes: the axis phases (and their
    perturbation draws) are unchanged, so a grasp held with diagonals was held without, and fails no earlier."""
    from hot_warp.hop.grasp_filter import HoldTestConfig, filter_grasps, load_directions  # noqa: PLC0415

    axes, both = load_directions(False), load_directions(True)
    np.testing.assert_array_equal(both[:6], axes)
    np.testing.assert_allclose(np.linalg.norm(both, axis=1), 1.0)
    np.testing.assert_allclose(np.abs(both[6:]), 1.0 / np.sqrt(3.0))
    assert len({tuple(np.sign(d)) for d in both[6:]}) == 8
    g = grasps["cube"]
    ok = np.nonzero(passes_thresholds(g))[0][:4]
    cand = g.subset(ok)
    plain = filter_grasps(cand, device="cpu", seed=0)
    diag = filter_grasps(cand, device="cpu", seed=0, config=HoldTestConfig(diagonals=True))
    p0, p1 = (np.asarray(o.extra["hold_test"]["first_failed_phase"]) for o in (plain, diag))
    fail0 = p0 >= 0
    np.testing.assert_array_equal(p1[fail0], p0[fail0])
    assert np.all((p1[~fail0] == -1) | (p1[~fail0] >= 7))
    assert not np.any(diag.held & ~plain.held)
    s0, s1 = (np.asarray(o.extra["hold_test"]["max_shift"], dtype=float) for o in (plain, diag))
    assert np.all(s1[~fail0] >= s0[~fail0] - 1e-9)


def test_reused_hold_scene_gives_the_verdicts_of_a_new_one(grasps):
    """filter_grasps keeps its last scene (hold_scene): a second test of the same size reuses it, resetting the
    solver's warm start, and must give exactly what a newly built scene gives; chunks of a batched call share one
    scene (the short last chunk is padded)."""
    from hot_warp.hop import grasp_filter as gf  # noqa: PLC0415

    cfg = gf.HoldTestConfig(settle_s=0.1, phase_s=0.1)  # 84 steps: the verdicts matter here, not their strictness
    g = grasps["cube"]
    a, b = g.subset(np.arange(0, 3)), g.subset(np.arange(3, 6))
    gf.clear_scene_cache()
    fresh = gf.filter_grasps(b, device="cpu", seed=1, config=cfg)
    gf.filter_grasps(a, device="cpu", seed=0, config=cfg)  # leaves its scene, mid-contact, in the cache
    again = gf.filter_grasps(b, device="cpu", seed=1, config=cfg)
    assert (fresh.extra["hold_test"]["scenes_built"], again.extra["hold_test"]["scenes_reused"]) == (1, 1)
    assert again.extra["hold_test"]["build_s"] < fresh.extra["hold_test"]["build_s"]
    for key in ("max_shift", "max_rotation", "settle_shift", "first_failed_phase", "settled_finger_q"):
        np.testing.assert_array_equal(np.asarray(again.extra["hold_test"][key]), np.asarray(fresh.extra["hold_test"][key]), err_msg=key)
    np.testing.assert_array_equal(again.held, fresh.held)
    assert np.max(fresh.extra["hold_test"]["settle_shift"]) > 0.0  # the objects did move: the comparison is not of zeros
    # 5 grasps in chunks of 2: one scene of 2 worlds for all three chunks, results in order, the padding dropped
    c = g.subset(np.arange(0, 5))
    gf.clear_scene_cache()
    chunked = gf.filter_grasps(c, device="cpu", seed=0, config=cfg, batch=2)
    ht = chunked.extra["hold_test"]
    assert (ht["scenes_built"], ht["scenes_reused"]) == (1, 2) and len(ht["max_shift"]) == 5
    gf.clear_scene_cache()


def test_hold_scene_has_room_for_three_contacts_per_shape_pair():
    """A many-piece object gets 3 contacts per hand-object shape pair (the bowl's 425 pairs overflowed 421); a small one
    keeps HoldTestConfig.nconmax (the bottle's verdicts and contacts are unchanged)."""
    from hot_warp.hop.grasp_filter import HoldTestConfig, build_hold_scene, scene_nconmax

    cfg = HoldTestConfig()
    model, _, _ = build_hold_scene("mano", "bowl", 2, "cpu", cfg)
    pairs = int(model.shape_contact_pair_count) // 2
    assert pairs > cfg.nconmax and scene_nconmax(model, 2, cfg) == 3 * pairs
    cube, _, _ = build_hold_scene("mano", "cube", 2, "cpu", cfg)
    assert scene_nconmax(cube, 2, cfg) == cfg.nconmax

def test_hold_test_rejects_phase_lengths_off_its_step_chunks():
    """The hold test steps in chunks of gcd(perturbation period, check_every) steps (one CUDA graph each): a phase
    that is not a whole number of chunks is refused up front, naming the setting."""
    from hot_warp.hop.grasp_filter import HoldTestConfig, run_hold_test  # noqa: PLC0415

    q0 = np.zeros((1, 51))
    with pytest.raises(ValueError, match="settle_s"):
        run_hold_test(None, None, None, q0, q0, HoldTestConfig(settle_s=0.51))
    with pytest.raises(ValueError, match="phase_s"):
        run_hold_test(None, None, None, q0, q0, HoldTestConfig(phase_s=0.52))


def test_carry_targets_turn_the_grasp_rigidly_about_the_object():
    """The carry phase's wrist targets are the reference object frame composed with the starting wrist pose: the wrist
    pose in that frame stays the start pose at every target, each motion ends turned by ``carry_angle`` about its
    axis and moved by ``carry_distance``, and the Euler angles the D6 joint reads stay continuous (no 2π jumps)."""
    from hot_warp.hop.grasp_filter import HoldTestConfig, carry_targets

    rng = np.random.default_rng(3)
    wrist0 = np.concatenate([rng.uniform(-0.1, 0.1, (5, 3)), rng.uniform(-3.0, 3.0, (5, 3)) * [1, 0.4, 1]], axis=1)
    cfg = HoldTestConfig(carry_moves=3, carry_angle=np.radians(120.0), carry_distance=0.3)
    tgt, weight = carry_targets(wrist0, cfg, 1.0 / 60.0, np.random.default_rng(0))
    assert tgt.shape == (180, 5, 6) and weight.shape == (5, 3)
    np.testing.assert_allclose(np.linalg.norm(weight, axis=1), 1.0, atol=1e-12)
    q0 = quat_from_euler_xyz(wrist0[:, 3:])
    r0 = quat_to_matrix(q0)
    # the reference frame implied by each target: R = R_wrist(t) R_wrist(0)^T, p = x_wrist(t) - R x_wrist(0)
    rt = quat_to_matrix(quat_from_euler_xyz(tgt[..., 3:]))
    ref_r = rt @ np.swapaxes(r0, -1, -2)[None]
    ref_p = tgt[..., :3] - np.einsum("tgij,gj->tgi", ref_r, wrist0[:, :3])
    for m in range(3):
        end = ref_r[60 * m + 59]
        start = ref_r[60 * m - 1] if m else np.broadcast_to(np.eye(3), end.shape)
        turn = np.degrees(np.arccos(np.clip((np.trace(end @ np.swapaxes(start, -1, -2), axis1=-2, axis2=-1) - 1) / 2, -1, 1)))
        np.testing.assert_allclose(turn, 120.0, atol=1e-6)
        p_start = ref_p[60 * m - 1] if m else np.zeros((5, 3))
        np.testing.assert_allclose(np.linalg.norm(ref_p[60 * m + 59] - p_start, axis=-1), 0.3, atol=1e-9)
    # mid-motion the reference moved only part of the way (minimum-jerk timing, not a jump)
    assert 0.05 < np.linalg.norm(ref_p[29], axis=-1).min() and np.linalg.norm(ref_p[29], axis=-1).max() < 0.25
    steps = np.abs(np.diff(np.concatenate([wrist0[None], tgt]), axis=0))
    assert steps[..., 3].max() < 0.5 and steps[..., 5].max() < 0.5 and steps[..., :3].max() < 0.02
    assert quat_angle(quat_from_euler_xyz(tgt[0, :, 3:]), q0).max() < np.radians(1.0)


def test_carry_phase_translation_holds_and_moves_the_wrist():
    """With a carry phase that only translates (0.1 m per motion, 2 motions), an embedded held bottle grasp keeps the
    bottle (the verdict includes the carry) while the wrist really travels; the load phases before it see the same
    draws as without a carry, so their verdict is unchanged. With turns of 120° per motion instead, a grasp is held iff
    it held without a carry and the bottle stayed within the carry bounds, and a grasp that lost it there fails in a
    phase after the loads."""
    from hot_warp.hop.grasp_filter import HoldTestConfig, build_hold_scene, grasp_joint_targets, load_directions, run_hold_test
    from hot_warp.hop.grasp_set import GraspSet

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    full = GraspSet.load(os.path.join(root, "hop", "data", "grasps_mano_bottle"))
    sub = full.subset(np.flatnonzero(full.held)[[2, 4]])
    q0, tg = grasp_joint_targets(load_hand_spec("mano"), sub, 0.0)
    res = {}
    for name, kw in (("none", {}), ("move", dict(carry_moves=2, carry_angle=0.0, carry_distance=0.1)),
                     ("turn", dict(carry_moves=2, carry_angle=np.radians(120.0), carry_distance=0.0))):
        cfg = HoldTestConfig(**kw)
        model, solver, layout = build_hold_scene("mano", "bottle", len(sub), "cpu", cfg)
        res[name] = run_hold_test(model, solver, layout, q0, tg, cfg, seed=0)
    none, move, turn = res["none"], res["move"], res["turn"]
    assert none["held"].all() and np.all(none["carry_shift"] == 0)
    np.testing.assert_allclose(move["max_shift"], none["max_shift"], atol=1e-6)
    assert move["held"].all() and np.all(move["carry_shift"] < 0.03), move["carry_shift"]
    # two 0.1 m moves along independent random directions: the wrist ends 0-0.2 m away, and the bottle went with it
    assert np.all(move["carry_travel"] > 0.02) and np.all(move["carry_travel"] < 0.21), move["carry_travel"]
    carried = (turn["carry_shift"] < 0.03) & (turn["carry_rotation"] < np.radians(30.0))
    np.testing.assert_array_equal(turn["held"], none["held"] & carried)
    assert np.all(turn["first_failed_phase"][~carried] > len(load_directions()))


def test_flexion_mask_names_or_dominant_axis():
    """MANO squeezes its ``*_flex`` DoF; robot hands without such names squeeze the DoF about their most common
    axis (Allegro/Shadow: +y flexion), never the abduction joints."""
    from hot_warp.assets.library import load_hand_spec
    from hot_warp.hop.grasp_filter import flexion_mask

    mano = load_hand_spec("mano")
    m = flexion_mask(mano)
    assert [d.name for d, f in zip(mano.finger_dofs, m) if f] == [d.name for d in mano.finger_dofs if d.name.endswith("_flex")]
    allegro = load_hand_spec("allegro")
    m = flexion_mask(allegro)
    names = [d.name for d in allegro.finger_dofs]
    assert m.sum() == 11 and not m[names.index("joint_0")] and m[names.index("joint_1")] and m[names.index("joint_15")]
    shadow = load_hand_spec("shadow")
    m = dict(zip([d.name for d in shadow.finger_dofs], flexion_mask(shadow)))
    assert all(m[f"{f}J{j}"] for f in ("FF", "MF", "RF", "LF") for j in (1, 2, 3))
    assert not any(m[f"{f}J4"] for f in ("FF", "MF", "RF", "LF")) and not m["LFJ5"]


def test_initial_poses_relax_flexion_of_robot_hands():
    """The relaxed initial pose bends every flexion DoF (flexion_mask) to relaxed_flex of its range, for robot
    hands too (their DoF have no ``*_flex`` names); the other DoF start at 0 (clipped to the limits)."""
    import trimesh

    from hot_warp.assets.library import load_hand_spec
    from hot_warp.hop.grasp_filter import flexion_mask
    from hot_warp.hop.grasp_synthesis import SynthesisConfig, initial_poses

    cfg = dataclasses.replace(SynthesisConfig(), init_joint_noise=0.0)
    for hand in ("mano", "allegro"):
        spec = load_hand_spec(hand)
        u = initial_poses(spec, trimesh.creation.box((0.05, 0.05, 0.05)), 3, np.random.default_rng(0), cfg)[:, 9:]
        lo = np.array([d.lower for d in spec.finger_dofs])
        hi = np.array([d.upper for d in spec.finger_dofs])
        flex = flexion_mask(spec)
        assert flex.any()
        np.testing.assert_allclose(u[:, flex], cfg.relaxed_flex, atol=1e-9, err_msg=hand)
        rest = np.clip(-lo[~flex] / (hi[~flex] - lo[~flex]), 0, 1)
        np.testing.assert_allclose(u[:, ~flex], np.broadcast_to(rest, u[:, ~flex].shape), atol=1e-9, err_msg=hand)


def test_verify_only_retests_held_grasps_as_stored():
    """Verification (hold test step 6) on embedded MANO/bottle grasps: only held grasps are re-tested, held can only
    be lost, each re-tested grasp's shift is recorded, the re-test is deterministic for a seed, and a set in the
    current format keeps what it stores. A set written before ``finger_target`` existed (its held grasps store their
    squeezed targets as ``finger_q``, rebuilt here from the embedded grasps) adopts the settled pose of the grasps
    that hold again, with the old ``finger_q`` as their targets, and their fingertips come out of the bottle."""
    from hot_warp.hop.grasp_filter import verify_grasps
    from hot_warp.hop.grasp_set import GraspSet
    from hot_warp.hop.skills import ObjectModel, hand_geometry

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    full = GraspSet.load(os.path.join(root, "hop", "data", "grasps_mano_bottle"))
    grasps = full.subset(np.concatenate([np.flatnonzero(full.held)[:3], np.flatnonzero(~full.held)[:1]]))
    spec = load_hand_spec("mano")
    legacy = grasps.subset(np.arange(len(grasps)))
    legacy.finger_q[:] = legacy.finger_target
    legacy.hand_keypoints[:] = keypoint_positions(spec, legacy.wrist_pos, legacy.wrist_quat, legacy.finger_q)

    now = verify_grasps(grasps, device="cpu", seed=0)
    assert now.extra["hold_test"]["adopted_settled"] == 0
    for name in ("wrist_pos", "wrist_quat", "finger_q", "finger_target", "hand_keypoints"):
        np.testing.assert_array_equal(getattr(now, name), getattr(grasps, name), err_msg=name)

    out = verify_grasps(legacy, device="cpu", seed=0)
    assert not (out.held & ~legacy.held).any() and out.held.sum() >= 1
    shift = out.extra["hold_test"]["verify_max_shift"]
    assert all((s is None) == (not h) for s, h in zip(shift, legacy.held))
    assert all(s < 0.02 for s, h in zip(shift, out.held) if h)
    kept, moved = ~out.held, out.held
    assert out.extra["hold_test"]["adopted_settled"] == int(moved.sum())
    for name in ("wrist_pos", "wrist_quat", "finger_q", "finger_target", "hand_keypoints"):
        np.testing.assert_array_equal(getattr(out, name)[kept], getattr(legacy, name)[kept], err_msg=name)
    np.testing.assert_array_equal(out.finger_target[moved], legacy.finger_q[moved])
    assert np.abs(out.finger_q[moved] - out.finger_target[moved]).max() > 0.05  # the squeeze the fingers did not reach
    np.testing.assert_allclose(out.hand_keypoints[moved], keypoint_positions(spec, out.wrist_pos[moved], out.wrist_quat[moved], out.finger_q[moved]), atol=1e-5)
    hg, obj = hand_geometry(spec), ObjectModel.load("bottle")

    def deepest_tip(gs):  # [G] most negative tip-surface distance [m]
        bp, br = hg.bodies(gs.wrist_pos.astype(np.float64), gs.wrist_quat.astype(np.float64), gs.finger_q.astype(np.float64))
        return hg.tip_distances(bp, br, obj, np.zeros((len(gs), 3)), np.tile([0.0, 0, 0, 1], (len(gs), 1))).min(axis=1)

    before, after = deepest_tip(legacy.subset(moved)), deepest_tip(out.subset(moved))
    assert np.all(after > before) and np.median(after) > -0.005, (before, after)
    assert verify_grasps(legacy, device="cpu", seed=0).held.tolist() == out.held.tolist()


def test_filter_verification_bookkeeping(monkeypatch):
    """filter_grasps with verify: a grasp is held only if it passes the first test and the re-test from its stored
    configuration; one that fails the re-test goes back to its synthesised pose. The simulator is replaced by a
    scripted verdict (the physics is covered by the tests above), so this checks the bookkeeping alone."""
    from hot_warp.hop import grasp_filter as gf
    from hot_warp.hop.grasp_set import GraspSet

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    grasps = GraspSet.load(os.path.join(root, "hop", "data", "grasps_mano_bottle")).subset(np.arange(4))
    d = grasps.finger_q.shape[1]
    calls = []

    a = np.radians([0.0, 120.0, 240.0])
    ring = 0.035 * np.stack([np.cos(a), np.sin(a), np.zeros(3)], axis=1)  # three contacts around the bottle: force closure

    def fake_run(model, solver, layout, q0, targets, cfg, seed=0, settle_only=False):
        g = q0.shape[0]
        calls.append((q0.copy(), targets.copy()))
        # first test (4 worlds): grasps 0, 1, 2 pass; re-test (3 grasps x 3 draws, no squeeze): the second of them
        # fails in one draw
        held = np.array([True, True, True, False]) if g == 4 else np.array([True] * 4 + [False] + [True] * 4)
        contacts = {"settled_contact_points": np.tile(ring, (g, 1, 1)), "settled_contact_normals": np.tile(-ring / 0.035, (g, 1, 1)),
                    "settled_contact_force": np.full((g, 3), 4.0), "settled_contact_dist": np.full((g, 3), -1e-3),
                    "settled_contact_body": np.tile([3, 6, 9], (g, 1)), "settled_contact_friction": np.ones((g, 3))}
        return {"held": held[:g], "settled_rel_pos": np.tile([0.0, 0.0, 0.1], (g, 1)), "settled_rel_quat": np.tile([0.0, 0.0, 0.0, 1.0], (g, 1)),
                "settled_finger_q": np.zeros((g, d)), "max_shift": np.full(g, 0.005), "max_rotation": np.zeros(g),
                "settle_shift": np.zeros(g), "settle_rotation": np.zeros(g), "overflow": np.zeros(g, dtype=bool),
                "first_failed_phase": np.where(held[:g], -1, 3), "carry_shift": np.zeros(g), "carry_rotation": np.zeros(g),
                "carry_travel": np.zeros(g), **contacts}

    monkeypatch.setattr(gf, "build_hold_scene", lambda *a, **k: (None, None, None))
    monkeypatch.setattr(gf, "run_hold_test", fake_run)
    out = gf.filter_grasps(grasps, config=gf.HoldTestConfig(verify=True))
    assert out.held.tolist() == [True, False, True, False]
    assert len(calls) == 2 and calls[1][0].shape[0] == 9
    # the re-test starts from what is stored: the settled angles (the scripted zeros), driven to the squeezed targets
    first = gf.filter_grasps(grasps, config=gf.HoldTestConfig(verify=False))
    np.testing.assert_array_equal(first.finger_q[:3], 0.0)
    np.testing.assert_allclose(calls[1][0][:, 6:], np.repeat(first.finger_q[:3], 3, axis=0), atol=1e-6)
    np.testing.assert_allclose(calls[1][1][:, 6:], np.repeat(first.finger_target[:3], 3, axis=0), atol=1e-6)
    np.testing.assert_allclose(first.finger_target[:3], calls[0][1][:3, 6:], atol=1e-6)  # the first test's targets
    # grasp 1 failed the re-test: synthesised pose back, grasps 0 and 2 keep the settled one
    for name in ("wrist_pos", "wrist_quat", "finger_q", "finger_target"):
        np.testing.assert_array_equal(getattr(out, name)[1], getattr(grasps, name)[1])
        np.testing.assert_array_equal(getattr(out, name)[[0, 2]], getattr(first, name)[[0, 2]])
    assert out.extra["hold_test"]["held_first_test"] == [True, True, True, False]
    assert out.extra["hold_test"]["first_failed_phase"] == [-1, -1, -1, 3]
    # step 8: the held grasps carry the re-test's contacts and passed the force-closure gate; the others carry none
    fc = out.extra["hold_test"]["force_closure"]
    assert fc["on"] and fc["mu"] == pytest.approx(0.8) and fc["tested"] == 3 and fc["passed"] == 3
    np.testing.assert_allclose(out.hold_contact_points[[0, 2], :3], np.tile(ring, (2, 1, 1)), atol=1e-6)
    assert (out.hold_contact_body[[1, 3]] == -1).all() and (out.hold_contact_force[[0, 2], :3] == 4.0).all()
    # a pinch (two antipodal contacts, the third on the first) is not in force closure: the grasps lose held and go back
    # to their synthesised pose
    ring[1], ring[2] = -ring[0], ring[0]
    pinched = gf.filter_grasps(grasps, config=gf.HoldTestConfig(verify=False))
    assert not pinched.held.any() and pinched.extra["hold_test"]["force_closure"]["passed"] == 0
    np.testing.assert_array_equal(pinched.finger_q, grasps.finger_q)
    assert pinched.extra["hold_test"]["held_first_test"] == [True, True, True, False]
    assert gf.filter_grasps(grasps, config=gf.HoldTestConfig(verify=False, force_closure=False)).held.tolist() == [True, True, True, False]


def test_hold_contacts_are_recorded_where_the_hand_touches():
    """The settle phase alone from two embedded held MANO grasps as stored (``record_hold_contacts``) reproduces the
    hold contacts the set stores (the settle is deterministic; another batch size moves MuJoCo-Warp's result a little),
    on the bottle's surface, pushing inwards, on hand bodies, in force closure; ``gate_force_closure`` keeps them held."""
    from hot_warp.hop.grasp_filter import gate_force_closure, record_hold_contacts
    from hot_warp.hop.grasp_synthesis import object_geometry

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    full = GraspSet.load(os.path.join(root, "hop", "data", "grasps_mano_bottle"))
    sub = full.subset(np.flatnonzero(full.held)[[0, 5]])
    res = record_hold_contacts(sub)
    assert res["held"].all()
    on = (res["settled_contact_body"] >= 0) & (res["settled_contact_force"] > 0)
    assert (on.sum(axis=1) >= 3).all()
    p, n = res["settled_contact_points"][on], res["settled_contact_normals"][on]
    sdf = ConvexSDF(object_geometry("bottle")[1], "cpu", torch.float64)
    dist, outward = sdf(torch.as_tensor(p), with_normal=True)
    assert np.abs(dist.numpy()).max() < 0.005
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    assert np.median(np.sum(n * -outward.numpy(), axis=1)) > 0.9  # inward, along the surface normal on faces
    assert set(res["settled_contact_body"][on]) <= set(range(1, len(load_hand_spec("mano").bodies)))
    assert np.allclose(res["settled_contact_friction"][on], 1.0)  # MuJoCo's max of the hand's 1.0 and the bottle's 0.8
    for i in range(2):
        stored = sub.hold_contact_points[i][sub.hold_contact_body[i] >= 0]
        near = np.linalg.norm(stored[:, None] - res["settled_contact_points"][i][on[i]][None], axis=-1).min(axis=1)
        assert np.median(near) < 0.001, near
        assert ferrari_canny(res["settled_contact_points"][i][on[i]], res["settled_contact_normals"][i][on[i]], 0.8) > 0.0
    gated = gate_force_closure(sub)
    assert gated.held.all() and gated.extra["hold_test"]["force_closure"]["passed"] == 2


def test_cli_verify_flags_reach_the_hold_test(monkeypatch, tmp_path, capsys):
    """`hop filter --verify` runs the hold test with verification on, `--carry-moves`/`--physics-hz` reach its config;
    contradictory or invalid flags are refused by name."""
    from hot_warp.hop import grasp_filter as gf
    from hot_warp.hop.__main__ import main

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    src = os.path.join(root, "hop", "data", "grasps_mano_bottle")
    seen = []

    def fake_filter(grasps, device="cpu", seed=0, config=None, batch=None):
        seen.append((config.verify, config.diagonals))
        return grasps

    monkeypatch.setattr(gf, "filter_grasps", fake_filter)
    assert main(["filter", src, "--out", str(tmp_path / "v"), "--verify"]) == 0
    assert main(["filter", src, "--out", str(tmp_path / "p")]) == 0
    assert main(["filter", src, "--out", str(tmp_path / "d"), "--diagonal-loads"]) == 0
    assert seen == [(True, False), (False, False), (False, True)]
    assert main(["filter", src, "--out", str(tmp_path / "x"), "--verify", "--verify-only"]) == 2
    assert "--verify-only" in capsys.readouterr().err
    assert main(["grasps", "--out", str(tmp_path / "g"), "--contacts", "1"]) == 2
    assert "--contacts 1" in capsys.readouterr().err
    # the carry phase and the physics rate: check_every keeps its 0.05 s at the finer step
    configs = []
    monkeypatch.setattr(gf, "filter_grasps", lambda grasps, device="cpu", seed=0, config=None, batch=None: configs.append(config) or grasps)
    assert main(["filter", src, "--out", str(tmp_path / "c"), "--carry-moves", "2", "--physics-hz", "240"]) == 0
    (cfg,) = configs
    assert cfg.carry_moves == 2 and cfg.dt == pytest.approx(1.0 / 240.0) and cfg.check_every == 12
    assert main(["filter", src, "--out", str(tmp_path / "h"), "--physics-hz", "200"]) == 2
    assert "--physics-hz 200" in capsys.readouterr().err
    assert main(["filter", src, "--out", str(tmp_path / "n"), "--carry-moves", "-1"]) == 2
    assert "--carry-moves -1" in capsys.readouterr().err
    # the force-closure gate: on by default, --no-force-closure turns it off, --contacts-only runs it alone
    assert cfg.force_closure
    assert main(["filter", src, "--out", str(tmp_path / "nf"), "--no-force-closure"]) == 0
    assert not configs[-1].force_closure
    gated = []
    monkeypatch.setattr(gf, "gate_force_closure", lambda grasps, device="cpu", config=None, batch=None: gated.append(config) or grasps)
    assert main(["filter", src, "--out", str(tmp_path / "fc"), "--contacts-only"]) == 0
    assert len(gated) == 1 and gated[0].force_closure and len(configs) == 2
    for extra, word in ((["--verify-only"], "--contacts-only"), (["--no-force-closure"], "--no-force-closure"), (["--gate", "geometry"], "--gate")):
        assert main(["filter", src, "--out", str(tmp_path / "bad"), "--contacts-only", *extra]) == 2
        assert word in capsys.readouterr().err


def test_cli_gate_chooses_the_hold_test_candidates(monkeypatch, tmp_path, capsys):
    """`hop filter --gate/--gate-threshold`: the hold test sees exactly the candidates meeting the gate's thresholds, the
    output records the gate; the parser's choices match the library's gates; bad items are refused by name."""
    from hot_warp.hop import grasp_filter as gf
    from hot_warp.hop.__main__ import main
    from hot_warp.hop.grasp_synthesis import GATES, gate_thresholds, passes_thresholds
    from hot_warp.hop.synth import GATE_CHOICES

    assert GATE_CHOICES == GATES
    # a set with known quality terms: 12 grasps of the embedded set, every third with a far contact
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    base = GraspSet.load(os.path.join(root, "hop", "data", "grasps_mano_bottle"))
    g = base.subset(np.arange(12))
    g.contact_distance = np.where(np.arange(12) % 3 == 0, 0.004, 0.001).astype(g.contact_distance.dtype)
    g.fc_residual = np.where(np.arange(12) % 4 == 0, 5.0, 0.2).astype(g.fc_residual.dtype)
    g.max_penetration = np.full(12, 0.001, dtype=g.max_penetration.dtype)
    src = str(tmp_path / "src")
    g.save(src)
    seen = []

    def fake_filter(grasps, device="cpu", seed=0, config=None, batch=None):
        seen.append(np.asarray(grasps.contact_distance).copy())
        return grasps

    monkeypatch.setattr(gf, "filter_grasps", fake_filter)
    assert main(["filter", src, "--out", str(tmp_path / "all")]) == 0
    assert main(["filter", src, "--out", str(tmp_path / "geo"), "--gate", "geometry"]) == 0
    assert main(["filter", src, "--out", str(tmp_path / "tight"), "--gate", "geometry", "--gate-threshold", "contact_distance=0.003",
                 "--gate-threshold", "fc_residual=3"]) == 0
    assert [len(s) for s in seen] == [12, 12, 12 - 4 - 3 + 1]  # 4 far contacts, 3 high residuals, 1 both
    t, terms = gate_thresholds("geometry", ["contact_distance=0.003", "fc_residual=3"])
    assert int(passes_thresholds(g, thresholds=t, terms=terms).sum()) == 6
    tight = GraspSet.load(str(tmp_path / "tight"))
    assert len(tight) == 6 and tight.extra["gate"]["candidates"] == 12
    assert tight.extra["gate"]["thresholds"] == {"max_penetration": 0.005, "contact_distance": 0.003, "fc_residual": 3.0}
    assert "gate" not in GraspSet.load(str(tmp_path / "all")).extra
    for args, word in ((["--gate-threshold", "contact=1"], "contact"), (["--gate-threshold", "fc_residual=-1"], "> 0"),
                       (["--gate", "all", "--verify-only"], "--verify-only")):
        assert main(["filter", src, "--out", str(tmp_path / "bad"), *args]) == 2
        assert word in capsys.readouterr().err
    assert main(["grasps", "--out", str(tmp_path / "nf"), "--gate", "geometry"]) == 2  # no hold test to gate
    assert "need the hold test" in capsys.readouterr().err


def test_manifest_rounds_metadata_floats():
    from hot_warp.hop.grasp_set import _round_floats

    out = _round_floats({"a": 0.18443463742733002, "b": [1.0 / 3.0, (2.0 / 3.0, 7)], "c": float("inf"), "d": "x"})
    assert out == {"a": 0.1844346, "b": [0.3333333, [0.6666667, 7]], "c": float("inf"), "d": "x"}


def test_balanced_normal_forces_sum_to_the_total_and_cancel_better_than_uniform():
    from hot_warp.hop.grasp_filter import balanced_normal_forces

    # an antipodal pinch plus a third contact: the best normal forces put (almost) nothing extra on the third
    pts = np.array([[0.03, 0.0, 0.0], [-0.03, 0.0, 0.0], [0.0, 0.03, 0.0]])
    nrm = -pts / np.linalg.norm(pts, axis=1, keepdims=True)
    lam = balanced_normal_forces(pts, nrm, total=30.0, min_share=0.2)
    assert abs(lam.sum() - 30.0) < 1e-3 and (lam >= 0.2 * 10.0 - 1e-9).all()
    wrench = lambda f: np.linalg.norm(np.concatenate([nrm.T @ f, np.cross(pts, nrm).T @ f / 0.03]))  # noqa: E731
    assert wrench(lam) < 0.5 * wrench(np.full(3, 10.0))
    assert lam[2] < lam[0] and lam[2] < lam[1]


def test_contact_jacobians_match_forward_kinematics(grasps):
    from hot_warp.hop.grasp_filter import contact_jacobians

    spec = load_hand_spec("mano")
    g = grasps["bottle"].subset(np.arange(3))
    body, jac = contact_jacobians(spec, g)
    assert body.shape == g.contact_points.shape[:2] and jac.shape == (*g.contact_points.shape, len(spec.finger_dofs))
    # a small joint step moves each contact point (rigid with its body, numpy FK) by J · step
    step = np.random.default_rng(0).normal(size=g.finger_q.shape) * 1e-4
    bp0, bq0 = forward_kinematics(spec, g.wrist_pos, g.wrist_quat, g.finger_q)
    bp1, bq1 = forward_kinematics(spec, g.wrist_pos, g.wrist_quat, g.finger_q + step)
    for i in range(len(g)):
        for c in range(g.contact_points.shape[1]):
            b = body[i, c]
            r0, r1 = quat_to_matrix(bq0[i, b]), quat_to_matrix(bq1[i, b])
            moved = bp1[i, b] + r1 @ (r0.T @ (g.contact_points[i, c] - bp0[i, b]))
            np.testing.assert_allclose(moved - g.contact_points[i, c], jac[i, c] @ step[i], atol=2e-7)
    assert np.abs(jac).max() > 0.01  # the fingers' contacts do move with their joints


def test_ground_term_makes_bowl_grasps_a_grasp_can_reach_on_the_table():
    # the bowl's held grasps clamp rim and base, under the table in both rest poses (docs/objects.md): the ground
    # term of its upright rest pose (hop grasps --ground-rest-pose 0) keeps every candidate's hand keypoints above
    # the table there (seed 0, CPU, 400 steps: lowest keypoint 0.6-3.0 cm; without the term 4 of the 8 dip below it)
    from hot_warp.hop import skills as S
    from hot_warp.hop.grasp_synthesis import SynthesisConfig
    from hot_warp.hop.rest_poses import RestPoses

    folder = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "bench", "gpu", "rest_poses")
    rest = RestPoses.load(next(os.path.join(folder, f) for f in sorted(os.listdir(folder)) if f.startswith("rest_poses_bowl_")))
    up, height = rest.ground_plane(0)
    np.testing.assert_allclose(up, [0.0, 0.0, 1.0], atol=1e-6)  # upright: the base's plane
    cfg = SynthesisConfig(w_ground=100.0, ground_z=height, ground_normal=tuple(up))
    grasps = synthesize_grasps("mano", "bowl", 8, seed=0, steps=400, config=cfg)
    assert S.ground_feasible(load_hand_spec("mano"), grasps, rest, S.SkillConfig())[:, 0].all()


def test_cli_ground_rest_pose_reaches_the_synthesis(monkeypatch, tmp_path, capsys):
    """`hop grasps --ground-rest-pose K` synthesises with the ground term of rest pose K (from the rest-pose cache);
    a rest pose the object lacks is refused by name."""
    from hot_warp.hop import grasp_synthesis as gs
    from hot_warp.hop.__main__ import main

    seen = []
    real = gs.synthesize_grasps
    monkeypatch.setattr(gs, "synthesize_grasps", lambda hand, obj, count, config=None, **kw: seen.append(config) or real(hand, "cube", 1, steps=1))
    folder = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "bench", "gpu", "rest_poses")
    out = str(tmp_path / "g")
    assert main(["grasps", "--object", "bowl", "--count", "1", "--out", out, "--ground-rest-pose", "1", "--rest-poses", folder]) == 0
    (cfg,) = seen
    assert cfg.w_ground == 100.0 and cfg.ground_z == pytest.approx(-0.0357, abs=5e-4)  # upside down: -z · p >= -3.57 cm, the rim
    np.testing.assert_allclose(cfg.ground_normal, [0.0, 0.0, -1.0], atol=1e-6)
    assert main(["grasps", "--object", "bowl", "--count", "1", "--out", out, "--ground-rest-pose", "2", "--rest-poses", folder]) == 2
    assert "--ground-rest-pose: bowl: rest pose 2" in capsys.readouterr().err
