"""Force closure (hop/force_closure.py): the Ferrari–Canny check on grasps with known answers, against an independent
LP criterion, and on the held grasps of every embedded grasp set (at least 80% in force closure at the contacts the
hold test recorded, with the object's friction). No simulation: the hold contacts are the ones stored in the sets."""

import json
import os

import numpy as np
import pytest
import torch
from scipy.optimize import linprog

from hot_warp.hop.force_closure import (
    ferrari_canny,
    force_closure_summary,
    friction_cone_wrenches,
    grasp_epsilons,
    in_force_closure,
    object_friction,
)
from hot_warp.hop.grasp_set import GraspSet
from hot_warp.hop.grasp_synthesis import ConvexSDF, object_geometry

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EMBEDDED = sorted(n for n in os.listdir(os.path.join(ROOT, "hop", "data")) if n.startswith("grasps_"))
"""Every grasp set shipped in hop/data."""
R = 0.03
"""Radius of the test sphere [m]."""


def _sphere(directions):
    """Contacts on a sphere of radius R at unit ``directions`` [C, 3], inward normals."""
    d = np.asarray(directions, dtype=np.float64)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    return R * d, -d


def _lp_force_closure(points, normals, mu, edges=8) -> bool:
    """Independent criterion: the origin is interior to the convex hull of the primitive wrenches iff they span R^6
    and some convex combination with every weight >= t > 0 is zero (the relative interior of a hull is its strictly
    positive combinations)."""
    w = friction_cone_wrenches(points, normals, mu, edges)
    if np.linalg.matrix_rank(w, tol=1e-9) < 6:
        return False
    n = len(w)
    # variables: lambda [n], t; maximise t s.t. sum lambda = 1, W^T lambda = 0, lambda_i - t >= 0, t <= 1/n
    c = np.r_[np.zeros(n), -1.0]
    a_eq = np.vstack([np.r_[np.ones(n), 0.0], np.c_[w.T, np.zeros(6)]])
    b_eq = np.r_[1.0, np.zeros(6)]
    a_ub = np.c_[-np.eye(n), np.ones(n)]
    res = linprog(c, A_ub=a_ub, b_ub=np.zeros(n), A_eq=a_eq, b_eq=b_eq, bounds=[(0, None)] * n + [(None, 1.0 / n)])
    return bool(res.status == 0 and -res.fun > 1e-9)


def test_two_antipodal_contacts_are_never_3d_force_closure():
    """Two point contacts with friction (Nguyen 1988: force closure in the plane when the line between them lies in both
    cones) cannot resist a torque about the line through them in 3D, whatever the friction."""
    p, n = _sphere([[1, 0, 0], [-1, 0, 0]])
    for mu in (0.3, 1.0, 3.0):
        assert ferrari_canny(p, n, mu) == 0.0
        assert not _lp_force_closure(p, n, mu) and not in_force_closure(p, n, mu)


def test_frictionless_contacts_on_a_sphere_never_hold():
    """Without friction every normal passes through the sphere's centre: no contact set resists a torque."""
    d = np.random.default_rng(0).normal(size=(12, 3))
    p, n = _sphere(d)
    assert ferrari_canny(p, n, mu=0.0) == 0.0
    assert ferrari_canny(p, n, mu=0.5) > 0.0  # the same contacts with friction do


def test_three_contacts_on_a_great_circle_hold_with_any_friction():
    """Three frictional point contacts 120° apart on a sphere's equator are in force closure for every μ > 0 (friction
    supplies the vertical forces and the torques about the vertical axis), not for μ = 0."""
    a = np.radians([0.0, 120.0, 240.0])
    p, n = _sphere(np.stack([np.cos(a), np.sin(a), np.zeros(3)], axis=1))
    assert ferrari_canny(p, n, mu=0.0) == 0.0
    eps = [ferrari_canny(p, n, mu) for mu in (0.05, 0.2, 0.5, 1.0)]
    assert all(e > 0.0 for e in eps) and eps == sorted(eps)


@pytest.mark.parametrize("mu", [0.3, 0.5, 1.0])
def test_three_contacts_on_a_cap_hold_iff_the_cap_is_wider_than_the_friction_angle(mu):
    """Three symmetric contacts at polar angle θ from the north pole: pulling the sphere down needs an upward force
    inside every cone, which exists iff θ > atan(1/μ) (the friction cone's edge leans past the horizontal). The
    8-edge pyramid is inscribed in the cone, so its threshold lies between atan(1/μ) and atan(1/(μ cos 22.5°))."""
    lo = np.degrees(np.arctan(1.0 / mu))
    hi = np.degrees(np.arctan(1.0 / (mu * np.cos(np.pi / 8))))
    a = np.radians([0.0, 120.0, 240.0])
    for theta, closed in ((lo - 6.0, False), (hi + 6.0, True)):
        t = np.radians(theta)
        p, n = _sphere(np.stack([np.sin(t) * np.cos(a), np.sin(t) * np.sin(a), np.full(3, np.cos(t))], axis=1))
        assert (ferrari_canny(p, n, mu) > 0.0) == closed, theta
        assert _lp_force_closure(p, n, mu) == closed, theta


def test_seven_frictionless_contacts_on_a_cube_hold_and_no_six_do():
    """Frictionless contacts need at least 7 (6 + 1) to positively span the 6D wrench space (Mishra, Schwartz & Sharir
    1987): this 7-contact cube grasp is in force closure, and dropping any one contact breaks it."""
    p = np.array([[0.9, 0.9, 1.0], [0.45, -1.0, -0.45], [-1.0, -0.45, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.9], [0.0, 1.0, 0.45],
                  [-0.9, -1.0, 0.45]])
    axis = np.argmax(np.abs(p), axis=1)
    n = np.zeros_like(p)
    n[np.arange(7), axis] = -np.sign(p[np.arange(7), axis])
    p = 0.03 * p
    assert ferrari_canny(p, n, mu=0.0) > 0.0 and _lp_force_closure(p, n, 0.0) and in_force_closure(p, n, 0.0)
    for k in range(7):
        keep = np.arange(7) != k
        assert ferrari_canny(p[keep], n[keep], mu=0.0) == 0.0 and not in_force_closure(p[keep], n[keep], 0.0), k


def test_hull_check_agrees_with_the_lp_on_random_grasps():
    """ε > 0 exactly where the LP criterion (and the gate's faster LP, ``in_force_closure``) says force closure, on
    random 3–6 contact grasps of a sphere and a box;
    ε grows with μ (the pyramids of a smaller μ lie inside those of a larger one: f(μ₁) mixes the normal, the mean of
    the generators, with f(μ₂)) and its sign does not depend on the torque scale."""
    rng = np.random.default_rng(1)
    agree, positive = 0, 0
    for trial in range(60):
        c = int(rng.integers(3, 7))
        if trial % 2:
            p, n = _sphere(rng.normal(size=(c, 3)))
        else:
            p = rng.uniform(-1.0, 1.0, size=(c, 3))
            axis = rng.integers(0, 3, size=c)
            p[np.arange(c), axis] = np.sign(p[np.arange(c), axis])
            n = np.zeros_like(p)
            n[np.arange(c), axis] = -p[np.arange(c), axis]
            p = 0.03 * p
        mu = float(rng.uniform(0.1, 1.0))
        eps = ferrari_canny(p, n, mu)
        agree += ((eps > 0.0) == _lp_force_closure(p, n, mu)) and ((eps > 0.0) == in_force_closure(p, n, mu))
        positive += eps > 0.0
        assert ferrari_canny(p, n, 1.5 * mu) >= eps - 1e-9
        assert (ferrari_canny(p, n, mu, torque_scale=0.2) > 0.0) == (eps > 0.0)
    assert agree == 60 and 10 <= positive <= 50


def _set_with_hold_contacts(contacts):
    """A MANO/bottle grasp set (the first grasps of the default set) whose grasps hold at ``contacts``: a list of
    (points [C, 3], normals [C, 3]) per grasp, padded to the longest."""
    base = GraspSet.load(os.path.join(ROOT, "hop", "data", "grasps_mano_bottle")).subset(np.arange(len(contacts)))
    m = max(len(p) for p, _ in contacts)
    g = len(contacts)
    pts, nrm, force, body = np.zeros((g, m, 3)), np.zeros((g, m, 3)), np.zeros((g, m)), np.full((g, m), -1)
    for i, (p, n) in enumerate(contacts):
        pts[i, : len(p)], nrm[i, : len(p)], force[i, : len(p)], body[i, : len(p)] = p, n, 5.0, np.arange(len(p))
    base.held[:] = True
    base.hold_contact_points, base.hold_contact_normals, base.hold_contact_force, base.hold_contact_body = pts, nrm, force, body
    base.__post_init__()
    return base


def test_grasp_set_epsilons_use_the_hold_contacts_and_survive_save_load(tmp_path):
    """grasp_epsilons checks a grasp at its recorded hold contacts (``stored``/``hold``) or at the synthesis' contacts;
    a set saves its hold contacts trimmed to the most any grasp has and loads them back; a file without them loads
    with none (``hold``: NaN, ``stored``: the synthesis' contacts); sets with different contact counts concatenate."""
    pinch = _sphere([[1, 0, 0], [-1, 0, 0]])
    a = np.radians([0.0, 120.0, 240.0])
    tri = _sphere(np.stack([np.cos(a), np.sin(a), np.zeros(3)], axis=1))
    g = _set_with_hold_contacts([pinch, tri])
    eps = grasp_epsilons(g, mu=0.8, contacts="hold")
    assert eps[0] == 0.0 and eps[1] > 0.0
    np.testing.assert_array_equal(grasp_epsilons(g, mu=0.8), eps)
    synth = grasp_epsilons(g, mu=0.8, contacts="synthesis")
    assert synth[1] == pytest.approx(ferrari_canny(g.contact_points[1], g.contact_normals[1], 0.8))
    wide = g.subset(np.arange(2))
    wide.hold_contact_points = np.concatenate([g.hold_contact_points, np.zeros((2, 5, 3))], axis=1)
    wide.hold_contact_normals = np.concatenate([g.hold_contact_normals, np.zeros((2, 5, 3))], axis=1)
    wide.hold_contact_force = np.concatenate([g.hold_contact_force, np.zeros((2, 5))], axis=1)
    wide.hold_contact_body = np.concatenate([g.hold_contact_body, np.full((2, 5), -1)], axis=1)
    wide.save(str(tmp_path / "s"))
    back = GraspSet.load(str(tmp_path / "s"))
    assert back.hold_contact_force.shape == (2, 3) and back.hold_contact_body.dtype == np.int32
    np.testing.assert_allclose(back.hold_contact_points, g.hold_contact_points, atol=1e-7)
    np.testing.assert_array_equal(grasp_epsilons(back, mu=0.8), eps)
    old = str(tmp_path / "old")
    os.makedirs(old)
    with np.load(os.path.join(str(tmp_path / "s"), "grasps.npz")) as z:
        np.savez(os.path.join(old, "grasps.npz"), **{k: z[k] for k in z.files if not k.startswith("hold_contact")})
    with open(os.path.join(str(tmp_path / "s"), "manifest.json")) as f, open(os.path.join(old, "manifest.json"), "w") as o:
        o.write(f.read())
    legacy = GraspSet.load(old)
    assert legacy.hold_contact_force.shape == (2, 0)
    assert np.isnan(grasp_epsilons(legacy, mu=0.8, contacts="hold")).all()
    np.testing.assert_array_equal(grasp_epsilons(legacy, mu=0.8), synth)
    both = GraspSet.concat([legacy, back])
    assert both.hold_contact_force.shape == (4, 3) and (both.hold_contact_body[:2] == -1).all()
    np.testing.assert_array_equal(grasp_epsilons(both, mu=0.8, contacts="hold")[2:], eps)


def test_force_closure_gate_rejects_a_pinch():
    """The hold test's step 8 on recorded contacts: a grasp whose contacts are a two-point pinch is not held, one
    with three contacts around the object is; with the gate off both pass."""
    import dataclasses

    from hot_warp.hop.grasp_filter import HoldTestConfig, force_closure_gate

    a = np.radians([0.0, 120.0, 240.0])
    g = _set_with_hold_contacts([_sphere([[1, 0, 0], [-1, 0, 0]]), _sphere(np.stack([np.cos(a), np.sin(a), np.zeros(3)], axis=1))])
    cfg = HoldTestConfig()
    assert cfg.force_closure and cfg.fc_mu is None
    closed, passed = force_closure_gate(g, [0, 1], cfg)
    assert closed.tolist() == [False, True] and passed.tolist() == [False, True]
    closed, passed = force_closure_gate(g, [0, 1], dataclasses.replace(cfg, force_closure=False))
    assert closed.tolist() == [False, True] and passed.tolist() == [True, True]
    eps = grasp_epsilons(g, mu=0.8)[1]
    for bar, ok in ((0.5 * eps, True), (2.0 * eps, False)):
        assert force_closure_gate(g, [1], dataclasses.replace(cfg, min_epsilon=bar))[1].tolist() == [ok]
    g.hold_contact_body[1] = -1  # no recorded contact: not in force closure
    assert force_closure_gate(g, [1], cfg)[0].tolist() == [False]


def _hold_test_record(extra: dict) -> dict:
    """The hold test's settings of a set's ``extra``: its own, or (a set made by ``hop merge``) its only part's."""
    while "hold_test" not in extra and len(extra.get("parts", [])) == 1:
        extra = extra["parts"][0]["extra"]
    return extra["hold_test"]


@pytest.mark.parametrize("name", EMBEDDED)
def test_embedded_sets_hold_in_force_closure(name):
    """Every held grasp of every embedded set carries the contacts its hold test recorded, and at least 80% of them are
    in force closure there (Ferrari–Canny ε > 0 with the object's friction: the bottle's 0.8, the box's 0.9, ...)."""
    g = GraspSet.load(os.path.join(ROOT, "hop", "data", name))
    held = g.subset(np.flatnonzero(g.held))
    assert len(held) > 0
    has = ((held.hold_contact_body >= 0) & (held.hold_contact_force > 0)).any(axis=1)
    assert has.all(), f"{name}: {int((~has).sum())} held grasps without recorded hold contacts"
    mu = object_friction(g.object)
    summary = force_closure_summary(g)
    assert summary["mu"] == pytest.approx(mu) and summary["grasps"] == len(held) and summary["with_hold_contacts"] == len(held)
    assert summary["stored"]["force_closure"] >= 0.8, summary
    # where the gate's per-grasp record was kept (a set written by the hold test itself), it lines up with the grasps;
    # a subset (the held grasps bench/gpu/objects.py keeps) drops it
    rec = _hold_test_record(g.extra)["force_closure"]
    assert rec["on"] and rec["mu"] == pytest.approx(mu)
    if "in_force_closure" in rec:
        assert len(rec["in_force_closure"]) == len(g) and all(rec["in_force_closure"][i] for i in np.flatnonzero(g.held))
    else:
        assert "subset_of" in json.dumps(g.extra), f"{name}: no per-grasp force-closure record and not a subset"
    sub = _hold_test_record(g.subset(np.arange(2)).extra)["force_closure"]
    assert "in_force_closure" not in sub and sub["mu"] == pytest.approx(mu)
    # the recorded contacts lie on the object's surface (MuJoCo's midpoints: half the penetration inside)
    sdf = ConvexSDF(object_geometry(g.object)[1], "cpu", torch.float64)
    d = sdf(torch.as_tensor(held.hold_contact_points[held.hold_contact_body >= 0].astype(np.float64))).numpy()
    assert np.all(np.abs(d) < 0.01) and np.median(np.abs(d)) < 0.001, np.quantile(d, [0, 0.5, 1])


def test_hop_stats_reports_a_grasp_sets_force_closure(capsys):
    from hot_warp.hop.__main__ import main

    path = os.path.join(ROOT, "hop", "data", "grasps_shadow_bottle")
    assert main(["stats", path]) == 0
    out = capsys.readouterr().out
    assert "8 held" in out and "μ = 0.8" in out and "at the stored contacts (the hold test's for 8 of 8): 100.0%" in out
    assert main(["stats", path, "--json", "--mu", "0.5"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["held"] == 8 and s["force_closure"]["mu"] == 0.5 and 0.0 <= s["force_closure"]["synthesis"]["force_closure"] <= 1.0
