"""MDP kernel microbenchmarks: each Warp kernel against its plain-torch twin, bytes moved, achieved bandwidth.

Usage:
    python bench/run.py --device cuda --worlds 1024,4096,16384,65536 --json bench/results/kernels.json
    python bench/run.py --device cpu --quick --json /tmp/kernels.json        # smoke run, well under a minute

For each kernel and world count the script builds realistic synthetic inputs (MANO sizes: 16 hand bodies + 1
object per world, 58 coordinates / 57 DoF, 45 finger DoF, 21 hand keypoints, 5 fingertips, 32 object keypoints,
~30 contact rows per world in a 64-row-per-world contact buffer, a reference bank of 64 smooth clips), runs the
Warp kernel and the torch twin (``bench/kernel_twins.py``) on the same data and fails loudly when they differ
beyond float32 tolerance, then times:

* ``compile_s``: loading the kernel's Warp module (``wp.load_module``), before any launch. With ``--cold-cache``
  (the default) Warp compiles into a fresh kernel cache, so this is a real compile; kernels of one module
  (``advance_frame``, ``advance_and_terminate`` and ``reset_worlds`` live in ``reset.py``) share one compile
  and report the same number;
* ``time_us``: median per launch over ``--repeats`` repeats, after a warm-up. CUDA: a CUDA graph of 10 launches
  (``wp.ScopedCapture``) replayed between Warp timing events, so Python launch overhead is not counted
  (``timing: "cuda-graph x10"``; ``time_us_launch`` is the same with plain ``wp.launch`` calls). CPU: wall clock
  around a loop of recorded launches (``wp.launch(..., record_cmd=True)``);
* ``torch_eager_us`` / ``torch_compile_us``: the twin, eager and ``torch.compile``-d (null where compiling
  fails or is off), timed the same way (CUDA events around a loop of calls; no graphs);
* ``bytes``: the bytes the kernel must move, each array element read or written counted once (reference-bank
  rows once per distinct frame actually indexed, model constants once); formulas below and in ``bytes_formula``;
* ``bandwidth_gbs = bytes / time``, ``bandwidth_fraction`` = that over ``peak_copy_gbs``, the device-to-device
  copy bandwidth measured in the same run (``wp.copy`` of a 256 MiB array on CUDA, ``np.copyto`` on CPU; read +
  write counted, 2 x 256 MiB per copy); ``speedup = torch_eager_us / time_us``; ``launch_bound = time_us <= 20``.

Byte counts (N worlds, B = 17 bodies, D = 45 finger DoF, K = 21 hand keypoints, M = 32 object keypoints,
F = 5 fingertips, Bq = bodies read for poses (wrist, object, keypoint bodies: 17), A = 6 + D actions,
cpw / dpw = 58 / 57, O / P = 399 / 14 policy observation / privileged (critic-only) floats, U(x) = number of distinct reference frames
x indexed; transform 28 B, spatial vector 24 B, vec3 12 B, quat 16 B, float/int 4 B):

* apply_actions (policy mode): N (4A actions + 2(12 + 16) wrist target r/w + 8 joint_q[3,5] + 4(6 + D)
  joint_target_q writes) + 8D limits;
* compute_observations (the env's: one thread per world into feature-major [O, N] / [P, N] buffers, so that a
  warp's stores are coalesced; compute_observations_rows, bench only, the same values from a (world, item) launch
  into row-major [N, O] / [N, P], the env's former layout): N (28 Bq body_q + 24 (B - 1) body_qd + 8D joint_q/qd + 16F tip force/contact + 12 env
  + 12 object props) + 12 U(t|n) wrist_pos + U(n) (16 + 4D + 12 + 16 + 4F) + 4N (O + P) writes + 16K + 12M (the critic's input is the two groups
  concatenated by rsl-rl, so the policy part is written once);
* compute_reward: N (28 Bq + 4D + 4F + 4 + 4 + 8) + U(t) (12 + 16 + 4D + 12K + 12 + 16 + 4F)
  + N (4 + 32 + 16 + 4 + 4) writes + 16K + 12M + 32;
* fingertip_contacts (the env stage: zero-fill then the kernel): 4N (3F + F + 1) zero-fill + 4 count + 8R shape
  ids of the R counted rows + 4 U(shapes looked up) roles + 24 R_ho forces of hand-object rows + 8 U(hand
  shapes above threshold) world/tip + 4 U(worlds hit) + 28 U(tips hit) (tip_force read-modify-write + flag);
* reset_worlds (M_r masked worlds): 4N mask + 8 M_r forced clip/frame + 24 #clips + 8D + 8
  + (12 + 16 + 12 + 16) U(frame|next) + (4D + 4F) U(frame) + M_r (4 cpw + 4 dpw + 28 + 32) writes;
* advance_and_terminate: N (28B + 24B + 4 cpw + 4 dpw + 24) + 12N writes + 16 U(clips hit) + 8;
* advance_frame: 16N reads + 12N writes.

Records are merged into the ``--json`` list (same kernel/worlds/device replaced), with a markdown table beside it
(``.md``) and a plot (``.png``: time vs worlds per kernel, log-log, Warp vs torch). Without ``--json``, GPU runs
write ``bench/results/kernels.json`` and CPU or ``--quick`` runs ``/tmp/hot_warp_bench/kernels.json`` (CPU numbers
do not belong in ``bench/results``).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import importlib.metadata
import json
import math
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from typing import Any, Callable

import numpy as np
import torch
import warp as wp

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from bench import kernel_twins as kt  # noqa: E402
from bench.figures import save_png  # noqa: E402
from bench.obs_rows import compute_observations_rows_kernel, obs_items  # noqa: E402
from hot_warp.assets.library import load_hand_spec, object_meta  # noqa: E402
from hot_warp.config import EnvConfig, skill_terms  # noqa: E402
from hot_warp.kernels.action import apply_actions_kernel  # noqa: E402
from hot_warp.kernels.contacts import fingertip_contacts_kernel  # noqa: E402
from hot_warp.kernels.observations import compute_observations_kernel, obs_layout  # noqa: E402
from hot_warp.kernels.reset import REST_CLEARANCE, advance_and_terminate_kernel, advance_frame_kernel, reset_fingers_kernel, reset_worlds_kernel  # noqa: E402
from hot_warp.kernels.reward import METRIC_NAMES, NUM_TERMS, compute_reward_kernel, launch_reward  # noqa: E402
from hot_warp.kernels.types import DataStruct, ModelStruct, PhysicsStruct, ReferenceStruct, make_struct  # noqa: E402
from hot_warp.progress import QuietAction, progress, write as write_line  # noqa: E402
from hot_warp.rotations import euler_xyz_from_quat, quat_from_euler_xyz, quat_from_rotvec, quat_mul, quat_normalize, quat_rotate  # noqa: E402

KERNELS = ("apply_actions", "compute_observations", "compute_observations_rows", "compute_reward", "fingertip_contacts",
           "reset_worlds", "advance_and_terminate", "advance_frame")
LAUNCH_BOUND_US = 20.0
GRAPH_LAUNCHES = 10
CONTACT_ROWS_PER_WORLD = 30
CONTACT_CAPACITY_PER_WORLD = 64
NUM_CLIPS = 64
RESET_MASK_FRACTION = 0.5


class CheckError(AssertionError):
    """The Warp kernel and its torch twin disagree."""


# ---------------------------------------------------------------------------------------------------------------
# model sizes and constants
# ---------------------------------------------------------------------------------------------------------------
@dataclasses.dataclass
class Model:
    bodies: int  # per world (hand + object)
    obj_body: int
    num_fingers: int
    coords: int
    dofs: int
    tips: int
    kp_body: np.ndarray
    kp_offset: np.ndarray
    obj_kp: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    tip_bodies: np.ndarray
    source: str
    cfg: Any

    @property
    def num_kp(self) -> int:
        return len(self.kp_body)

    @property
    def num_obj_kp(self) -> int:
        return len(self.obj_kp)

    @property
    def num_actions(self) -> int:
        return 6 + self.num_fingers

    @property
    def pose_bodies(self) -> int:
        return len(set(self.kp_body.tolist()) | {0, self.obj_body})


def load_model() -> Model:
    """MANO topology from the hand spec and the bottle's keypoints (synthetic stand-ins of the same sizes if the
    assets cannot be read)."""
    cfg = EnvConfig()
    try:
        spec = load_hand_spec("mano")
        names = [b.name for b in spec.bodies]
        idx = {b: i for i, b in enumerate(names)}
        kp_body = np.array([idx[k.body] for k in spec.keypoints], np.int32)
        kp_offset = np.array([k.offset for k in spec.keypoints], np.float32)
        lower = np.array([d.lower for d in spec.finger_dofs], np.float32)
        upper = np.array([d.upper for d in spec.finger_dofs], np.float32)
        tip_bodies = np.array([idx[t] for t in spec.fingertips], np.int32)
        obj_kp = np.asarray(object_meta("bottle")["keypoints"], np.float32)
        hand_bodies = len(names)
        source = "mano spec, bottle keypoints"
    except Exception as e:  # noqa: BLE001
        rng = np.random.default_rng(0)
        hand_bodies = 16
        kp_body = np.r_[0, np.repeat(np.arange(1, 16), 1), [3, 6, 9, 12, 15]].astype(np.int32)
        kp_offset = rng.normal(scale=0.01, size=(21, 3)).astype(np.float32)
        lower = rng.uniform(-0.5, 0.0, 45).astype(np.float32)
        upper = (lower + rng.uniform(0.2, 1.8, 45)).astype(np.float32)
        tip_bodies = np.array([3, 6, 9, 12, 15], np.int32)
        obj_kp = rng.normal(scale=0.04, size=(32, 3)).astype(np.float32)
        source = f"synthetic (assets unavailable: {type(e).__name__})"
    d = len(lower)
    return Model(bodies=hand_bodies + 1, obj_body=hand_bodies, num_fingers=d, coords=6 + d + 7, dofs=6 + d + 6,
                 tips=len(tip_bodies), kp_body=kp_body, kp_offset=kp_offset, obj_kp=obj_kp, lower=lower, upper=upper,
                 tip_bodies=tip_bodies, source=source, cfg=cfg)


# ---------------------------------------------------------------------------------------------------------------
# synthetic scene (host arrays, float32 / int32)
# ---------------------------------------------------------------------------------------------------------------
def build_scene(n: int, model: Model, seed: int) -> dict:
    """Reference bank (smooth random walks cut into clips) and N worlds tracking it with per-world error scales."""
    g = torch.Generator().manual_seed(seed * 1000003 + n)
    f64 = torch.float64

    def randn(*s):
        return torch.randn(*s, generator=g, dtype=f64)

    def rand(*s):
        return torch.rand(*s, generator=g, dtype=f64)

    def randint(lo, hi, s):
        return torch.randint(lo, hi, s, generator=g)

    B, ob, D, F = model.bodies, model.obj_body, model.num_fingers, model.tips
    cfg = model.cfg
    lens = randint(120, 400, (NUM_CLIPS,))
    starts = torch.cumsum(lens, 0) - lens
    T = int(lens.sum())

    def walk(scale, *shape):
        return torch.cumsum(randn(T, *shape) * scale, 0)

    wpos = walk(0.004, 3) + torch.tensor([0.0, 0.0, 0.3], dtype=f64)
    we = walk(0.03, 3)
    we[:, 1] = 1.2 * torch.sin(we[:, 1])  # the wrist D6 stays away from gimbal lock (|b| <= 1.2 rad)
    wq = quat_from_euler_xyz(we)
    oq = quat_from_euler_xyz(walk(0.03, 3))
    opos = wpos + quat_rotate(wq, torch.tensor([0.08, 0.0, 0.0], dtype=f64)) + 0.01 * randn(T, 3)
    base = randn(ob - 1, 3) * 0.05
    body = torch.zeros(T, B, 7, dtype=f64)
    body[:, 0, :3], body[:, 0, 3:] = wpos, wq
    body[:, 1:ob, :3] = wpos[:, None] + quat_rotate(wq[:, None], base[None] + 0.005 * randn(T, ob - 1, 3))
    body[:, 1:ob, 3:] = quat_normalize(quat_mul(wq[:, None], quat_from_rotvec(0.3 * randn(T, ob - 1, 3))))
    body[:, ob, :3], body[:, ob, 3:] = opos, oq
    kp_body = torch.from_numpy(model.kp_body).long()
    kp_off = torch.from_numpy(model.kp_offset).to(f64)
    lo = torch.from_numpy(model.lower).to(f64)
    hi = torch.from_numpy(model.upper).to(f64)
    ref_kp = kt.transform_point(body[:, kp_body], kp_off)
    ref_fq = lo + (hi - lo) * (rand(T, D) * 1.2 - 0.1)  # partly beyond the limits (clamped by the kernels)
    ref_contact = (rand(T, F) < 0.5).int()
    ref_contact[rand(T) < 0.4] = 0

    clip = randint(0, NUM_CLIPS, (n,))
    L, s0 = lens[clip], starts[clip]
    f0 = (rand(n) * (L - 1).to(f64)).long()
    first = s0 + torch.clamp_min(f0 - randint(0, 60, (n,)), 0)
    last = torch.minimum(first + cfg.episode_length, s0 + L - 1)
    frame = torch.minimum(s0 + f0, last)
    sig = torch.exp(rand(n) * (math.log(0.1) - math.log(0.002)) + math.log(0.002))  # 2 mm .. 10 cm tracking error
    bq = body[frame].clone()
    bq[..., :3] += randn(n, B, 3) * sig[:, None, None]
    bq[..., 3:] = quat_normalize(quat_mul(quat_from_rotvec(randn(n, B, 3) * 3 * sig[:, None, None]), bq[..., 3:]))
    jq = torch.zeros(n, model.coords, dtype=f64)
    jq[:, :3] = bq[:, 0, :3]
    jq[:, 3:6] = euler_xyz_from_quat(bq[:, 0, 3:])
    jq[:, 3] += 2 * math.pi * randint(-1, 2, (n,))  # unwrapped joint angles, several turns apart
    jq[:, 5] += 2 * math.pi * randint(-1, 2, (n,))
    jq[:, 6 : 6 + D] = torch.minimum(torch.maximum(ref_fq[frame] + randn(n, D) * 3 * sig[:, None], lo), hi)
    jq[:, 6 + D :] = bq[:, ob]
    wtq = quat_normalize(quat_mul(quat_from_rotvec(randn(n, 3) * 0.02), bq[:, 0, 3:]))
    weights = rand(NUM_CLIPS) + 0.1
    cdf = torch.cumsum(weights / weights.sum(), 0)
    cdf[-1] = 1.0
    regrasp = rand(NUM_CLIPS) < 0.25
    f32 = lambda x: np.ascontiguousarray(x.numpy().astype(np.float32))  # noqa: E731
    i32 = lambda x: np.ascontiguousarray(x.numpy().astype(np.int32))  # noqa: E731
    return dict(
        n=n, T=T,
        clip_start=i32(starts), clip_len=i32(lens), clip_cdf=f32(cdf),
        clip_lam_p=f32(torch.where(regrasp, 200.0, 20.0)), clip_lam_r=f32(torch.where(regrasp, 200.0, 20.0)),
        clip_perturb_prob=f32(torch.where(regrasp, skill_terms(cfg, "regrasp").perturb_prob, cfg.perturb.prob)),
        clip_wrist_amp_pos=f32(torch.where(regrasp, cfg.perturb.amp_wrist_pos, 0.0)),
        clip_wrist_amp_rot=f32(torch.where(regrasp, cfg.perturb.amp_wrist_rot, 0.0)),
        ref_wrist_pos=f32(wpos), ref_wrist_quat=f32(wq), ref_finger_q=f32(ref_fq), ref_keypoints=f32(ref_kp),
        ref_obj_pos=f32(opos), ref_obj_quat=f32(oq), ref_contact=i32(ref_contact),
        body_q=f32(bq.reshape(n * B, 7)), body_qd=f32(randn(n * B, 6) * 0.3),
        joint_q=f32(jq.reshape(-1)), joint_qd=f32(randn(n * model.dofs) * 0.5),
        tip_force=f32(randn(n, F, 3) * 2.0), tip_contact=i32((rand(n, F) < 0.5).int()),
        env_clip=i32(clip), env_frame=i32(frame), env_first=i32(first), env_last=i32(last),
        env_step=i32(randint(0, cfg.episode_length, (n,))), env_phase=f32(rand(n)),
        obj_scale=f32(0.9 + 0.2 * rand(n)), obj_mass=f32(0.1 + 0.4 * rand(n)), obj_friction=f32(0.5 + rand(n)),
        lam_p=f32(torch.where(rand(n) < 0.25, 200.0, 20.0)), lam_r=f32(torch.where(rand(n) < 0.25, 200.0, 20.0)),
        actions=f32(rand(n, model.num_actions) * 2.4 - 1.2),
        wrist_target_pos=f32(bq[:, 0, :3] + 0.01 * randn(n, 3)), wrist_target_quat=f32(wtq),
        failed=i32((rand(n) < 0.1).int()), reward=f32(rand(n)),
        _gen=g,
    )


def build_contacts(n: int, model: Model, seed: int) -> dict:
    """Shapes (ground, then per world one per hand body and 4 object shapes) and contact rows grouped by world."""
    rng = np.random.default_rng(seed * 7919 + n)
    hb = model.obj_body
    per = hb + 4
    role = np.zeros(1 + per * n, np.int32)
    tip = np.full(1 + per * n, -1, np.int32)
    world = np.full(1 + per * n, -1, np.int32)
    base = 1 + per * np.arange(n)
    tip_of_body = {int(b): i for i, b in enumerate(model.tip_bodies)}
    for k in range(per):
        role[base + k] = 1 if k < hb else 2
        world[base + k] = np.arange(n)
        if k in tip_of_body:
            tip[base + k] = tip_of_body[k]
    cap = CONTACT_CAPACITY_PER_WORLD * n
    rows_w = CONTACT_ROWS_PER_WORLD
    count = rows_w * n
    w = np.repeat(np.arange(n), rows_w)
    tip_shapes = base[w] + model.tip_bodies[rng.integers(0, model.tips, count)]
    any_hand = base[w] + rng.integers(0, hb, count)
    hand = np.where(rng.random(count) < 0.6, tip_shapes, any_hand)
    obj = base[w] + hb + rng.integers(0, 4, count)
    kind = rng.choice(7, size=count, p=[0.4, 0.2, 0.1, 0.1, 0.1, 0.05, 0.05])
    s0 = np.select([kind == 0, kind == 1, kind == 2, kind == 3, kind == 4, kind == 5], [hand, obj, hand, obj, hand, np.zeros_like(hand)], -1)
    other_hand = base[w] + rng.integers(0, hb, count)
    s1 = np.select([kind == 0, kind == 1, kind == 2, kind == 3, kind == 4, kind == 5], [obj, hand, np.zeros_like(hand), np.zeros_like(hand), other_hand, hand], obj)
    # magnitudes kept clear of the threshold (0.05 N), so float rounding cannot flip a row
    mag = np.where(rng.random(count) < 0.25, rng.uniform(0.0, 0.04, count), rng.uniform(0.06, 5.0, count))
    v = rng.normal(size=(count, 3))
    force = np.concatenate([v / np.linalg.norm(v, axis=1, keepdims=True) * mag[:, None], rng.normal(size=(count, 3))], 1)
    # rows beyond the count: stale data of earlier steps (valid pairs), which the kernel must ignore
    junk = cap - count
    jw = rng.integers(0, n, junk)
    S0 = np.r_[s0, base[jw] + model.tip_bodies[rng.integers(0, model.tips, junk)]].astype(np.int32)
    S1 = np.r_[s1, base[jw] + hb].astype(np.int32)
    FORCE = np.r_[force, np.tile([5.0, 5.0, 5.0, 0.0, 0.0, 0.0], (junk, 1))].astype(np.float32)
    return dict(shape_role=role, shape_tip=tip, shape_world=world, count=np.array([count], np.int32), shape0=S0, shape1=S1,
                force=FORCE, capacity=cap)


# ---------------------------------------------------------------------------------------------------------------
# comparison
# ---------------------------------------------------------------------------------------------------------------
def _np(x) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    elif hasattr(x, "numpy"):
        x = x.numpy()
    return np.asarray(x)


def compare(kernel: str, name: str, got, want, atol=2e-5, rtol: float = 2e-5, allow: np.ndarray | None = None) -> float:
    """Raise CheckError where |got - want| > atol + rtol |want| (NaN only equal to NaN); returns the max error.
    ``atol`` may be an array of the outputs' shape; ``allow`` marks entries that may differ (e.g. a flag whose
    metric sits on its threshold)."""
    g = _np(got).astype(np.float64).reshape(-1)
    w = _np(want).astype(np.float64).reshape(-1)
    if g.shape != w.shape:
        raise CheckError(f"{kernel}: output '{name}' has {g.size} entries, twin {w.size}")
    atol = np.asarray(atol, dtype=np.float64)
    atol = atol.reshape(-1) if atol.size == w.size else np.broadcast_to(atol, w.shape)
    both_nan = np.isnan(g) & np.isnan(w)
    err = np.where(both_nan, 0.0, np.abs(g - w))
    err = np.where(np.isnan(err), np.inf, err)
    bad = err > atol + rtol * np.abs(np.nan_to_num(w))
    if allow is not None:
        bad &= ~np.asarray(allow, dtype=bool).reshape(-1)
    if bad.any():
        i = int(np.argmax(np.where(bad, err, -1.0)))
        raise CheckError(f"{kernel}: output '{name}' differs from the torch twin in {int(bad.sum())} of {g.size} entries "
                         f"(worst at flat index {i}: warp {g[i]!r}, torch {w[i]!r}, tolerance atol={atol[i]:.3g} rtol={rtol})")
    finite = np.isfinite(err)
    return float(err[finite].max()) if finite.any() else 0.0


# ---------------------------------------------------------------------------------------------------------------
# benchmark cases
# ---------------------------------------------------------------------------------------------------------------
@dataclasses.dataclass
class Case:
    kernel: str
    wp_kernel: Any
    stage: Callable[[], None]  # one env stage on the Warp side (launch; zero-fill + launch for contacts)
    check: Callable[[], dict]  # run both from the initial state, compare; returns {output: max error}
    twin_fn: Callable  # the twin function (eager, or wrapped by torch.compile)
    make_call: Callable[[Callable], Callable[[], Any]]  # fn -> one timed twin call of fn on this case's inputs
    nbytes: int
    formula: str
    dim: Any  # launch shape: N (one thread per world), [N, k] (2D), or a list of shapes for a stage of several launches
    notes: str = ""


class Ctx:
    """Warp and torch copies of one scene on one device."""

    def __init__(self, wp, torch, device, tdev, model: Model, scene: dict, seed: int):
        self.wp, self.torch, self.device, self.tdev, self.model, self.S, self.seed = wp, torch, device, tdev, model, scene, seed

    def w(self, x, dtype=None):
        wp = self.wp
        x = np.ascontiguousarray(x)
        if dtype is None:
            dtype = wp.int32 if x.dtype == np.int32 else wp.float32
        return wp.array(x, dtype=dtype, device=self.device)

    def t(self, x):
        return self.torch.from_numpy(np.ascontiguousarray(x)).to(self.tdev)


def euler_atol(shape, cols, b, base: float) -> np.ndarray:
    """Per-entry tolerance for X-Y-Z Euler angles (columns ``cols`` = a, b, c; ``b`` per row): extracting them from
    a float32 rotation loses accuracy as 1 / cos(b) towards gimbal lock (asin / atan2 of near-degenerate entries)."""
    tol = np.full(shape, base, np.float64)
    tol[:, cols] = base / np.maximum(np.abs(np.cos(np.asarray(b, np.float64))), 1e-3)[:, None]
    return tol


def _call_with(args: tuple):
    def make_call(fn):
        return lambda: fn(*args)

    return make_call


def _uniq(*idx) -> int:
    return int(np.unique(np.concatenate([np.asarray(i).reshape(-1) for i in idx])).size)


def case_apply_actions(c: Ctx) -> Case:
    wp, m, S, n = c.wp, c.model, c.S, c.S["n"]
    ac = m.cfg.action
    D = m.num_fingers
    W = dict(lower=c.w(m.lower), upper=c.w(m.upper), actions=c.w(S["actions"].reshape(n, -1)), joint_q=c.w(S["joint_q"]),
             env_frame=c.w(S["env_frame"]), env_last=c.w(S["env_last"]), rwp=c.w(S["ref_wrist_pos"], wp.vec3),
             rwq=c.w(S["ref_wrist_quat"], wp.quat), rfq=c.w(S["ref_finger_q"]), wtp=c.w(S["wrist_target_pos"], wp.vec3),
             wtq=c.w(S["wrist_target_quat"], wp.quat), jt=wp.zeros(n * m.coords, dtype=float, device=c.device))

    ref = make_struct(ReferenceStruct, wrist_pos=W["rwp"], wrist_quat=W["rwq"], finger_target=W["rfq"])
    sim = make_struct(PhysicsStruct, joint_q=W["joint_q"], joint_target_q=W["jt"])
    ds = make_struct(DataStruct, actions=W["actions"], env_frame=W["env_frame"], env_last=W["env_last"], wrist_target_pos=W["wtp"],
                     wrist_target_quat=W["wtq"])

    def inputs(open_loop=0, feedforward=0):
        ms = make_struct(ModelStruct, finger_lower=W["lower"], finger_upper=W["upper"], coords_per_world=m.coords, dofs_per_world=m.dofs,
                         wrist_pos_scale=ac.wrist_pos_scale, wrist_rot_scale=ac.wrist_rot_scale, wrist_mode=feedforward, finger_residual=0.0)
        return [ms, ref, sim, ds, open_loop]

    dim = (n, 6 + D)  # (world, dof), as kernels.action.apply_actions launches it
    cmd = wp.launch(apply_actions_kernel, dim=dim, inputs=inputs(), device=c.device, record_cmd=True)
    T = dict(lower=c.t(m.lower), upper=c.t(m.upper), actions=c.t(S["actions"].reshape(n, -1)), joint_q=c.t(S["joint_q"]),
             env_frame=c.t(S["env_frame"]), env_last=c.t(S["env_last"]), rwp=c.t(S["ref_wrist_pos"]), rwq=c.t(S["ref_wrist_quat"]),
             rfq=c.t(S["ref_finger_q"]), wtp=c.t(S["wrist_target_pos"]), wtq=c.t(S["wrist_target_quat"]))

    def args(open_loop=0, feedforward=0):
        return (T["lower"], T["upper"], m.coords, ac.wrist_pos_scale, ac.wrist_rot_scale, open_loop, feedforward, T["actions"],
                T["joint_q"], T["env_frame"], T["env_last"], T["rwp"], T["rwq"], T["rfq"], T["wtp"], T["wtq"])

    def check():
        errs = {}
        for ol, ff in ((0, 0), (0, 1), (1, 0)):  # policy (timed), feedforward, open loop
            W["wtp"].assign(S["wrist_target_pos"])
            W["wtq"].assign(S["wrist_target_quat"])
            W["jt"].fill_(-999.0)
            wp.launch(apply_actions_kernel, dim=dim, inputs=inputs(ol, ff), device=c.device)
            p, r, tgt = kt.apply_actions(*args(ol, ff))
            jt = W["jt"].numpy().reshape(n, m.coords)
            tag = ["policy", "feedforward", "open_loop"][ol * 2 + ff]
            errs[f"{tag}.wrist_target_pos"] = compare("apply_actions", f"{tag}.wrist_target_pos", W["wtp"].numpy(), p, atol=1e-6)
            errs[f"{tag}.wrist_target_quat"] = compare("apply_actions", f"{tag}.wrist_target_quat", W["wtq"].numpy(), r, atol=1e-6)
            tol = euler_atol((n, 6 + D), [3, 4, 5], _np(tgt)[:, 4], 4e-6)
            errs[f"{tag}.joint_target_q"] = compare("apply_actions", f"{tag}.joint_target_q", jt[:, : 6 + D], tgt, atol=tol, rtol=2e-6)
            if not np.all(jt[:, 6 + D :] == -999.0):
                raise CheckError("apply_actions: the object's joint_target_q entries were written")
        W["wtp"].assign(S["wrist_target_pos"])
        W["wtq"].assign(S["wrist_target_quat"])
        return errs

    A = m.num_actions
    nbytes = n * (4 * A + 2 * (12 + 16) + 8 + 4 * (6 + D)) + 8 * D
    return Case("apply_actions", apply_actions_kernel, cmd.launch, check, kt.apply_actions, _call_with(args()), nbytes, "N(4A + 2(12+16) + 8 + 4(6+D)) + 8D", list(dim),
                "policy mode (residual wrist, absolute fingers), feedforward off; (world, dof) launch, dof 0 the whole wrist")


def case_compute_observations(c: Ctx, feature_major: bool = True) -> Case:
    """The env's kernel (one thread per world writing feature-major [O, N] / [P, N] columns), or (``feature_major``
    False) the bench-only row-major (world, item) kernel, the env's former layout."""
    name = "compute_observations" if feature_major else "compute_observations_rows"
    kernel = compute_observations_kernel if feature_major else compute_observations_rows_kernel

    wp, m, S, n = c.wp, c.model, c.S, c.S["n"]
    D, F = m.num_fingers, m.tips
    policy, extra = obs_layout(D, m.num_kp, m.obj_body - 1, F, m.num_obj_kp)
    O = sum(s for _, s in policy)
    P = sum(s for _, s in extra)
    fps = float(m.cfg.fps)
    keys = ["body_q", "body_qd", "joint_q", "joint_qd", "tip_force", "tip_contact", "env_frame", "env_last", "env_phase",
            "obj_scale", "obj_mass", "obj_friction", "ref_wrist_pos", "ref_wrist_quat", "ref_finger_q", "ref_obj_pos",
            "ref_obj_quat", "ref_contact", "wrist_target_pos", "wrist_target_quat"]
    types = dict(body_q=wp.transform, body_qd=wp.spatial_vector, tip_force=wp.vec3, ref_wrist_pos=wp.vec3, ref_wrist_quat=wp.quat,
                 ref_obj_pos=wp.vec3, ref_obj_quat=wp.quat, wrist_target_pos=wp.vec3, wrist_target_quat=wp.quat)
    W = {k: c.w(S[k], types.get(k)) for k in keys}
    obs = wp.zeros((O, n) if feature_major else (n, O), dtype=float, device=c.device)
    priv = wp.zeros((P, n) if feature_major else (n, P), dtype=float, device=c.device)
    ms = make_struct(ModelStruct, bodies_per_world=m.bodies, coords_per_world=m.coords, dofs_per_world=m.dofs, num_fingers=D,
                     kp_body=c.w(m.kp_body), kp_offset=c.w(m.kp_offset, wp.vec3), num_tips=F, obj_body=m.obj_body, fps=fps,
                     obj_scale=W["obj_scale"], obj_mass=W["obj_mass"], obj_friction=W["obj_friction"])
    ref = make_struct(ReferenceStruct, wrist_pos=W["ref_wrist_pos"], wrist_quat=W["ref_wrist_quat"], finger_target=W["ref_finger_q"],
                      obj_pos=W["ref_obj_pos"], obj_quat=W["ref_obj_quat"], contact=W["ref_contact"])
    ds = make_struct(DataStruct, tip_force=W["tip_force"], tip_contact=W["tip_contact"], env_frame=W["env_frame"], env_last=W["env_last"],
                     env_phase=W["env_phase"], wrist_target_pos=W["wrist_target_pos"], wrist_target_quat=W["wrist_target_quat"],
                     obs=obs, privileged=priv)
    # the env's kernel: one thread per world, as kernels.observations.compute_observations launches it; the rows
    # kernel: (world, item)
    dim = n if feature_major else (n, obs_items(D, m.num_kp, m.obj_body - 1, F, m.num_obj_kp))
    sim = make_struct(PhysicsStruct, body_q=W["body_q"], body_qd=W["body_qd"], joint_q=W["joint_q"], joint_qd=W["joint_qd"])
    cmd = wp.launch(kernel, dim=dim, inputs=[ms, c.w(m.obj_kp, wp.vec3), ref, sim, ds], device=c.device, record_cmd=True)
    T = {k: c.t(S[k]) for k in keys}
    targs = (m.bodies, m.coords, m.dofs, D, c.t(m.kp_body), c.t(m.kp_offset), F, m.obj_body, c.t(m.obj_kp), fps) + tuple(T[k] for k in keys)

    def check():
        obs.fill_(np.nan)
        priv.fill_(np.nan)
        cmd.launch()
        o, cr = kt.compute_observations(*targs)
        got_o, got_p = (obs.numpy().T, priv.numpy().T) if feature_major else (obs.numpy(), priv.numpy())
        return {"obs": compare(name, "obs", got_o, o, atol=3e-5), "privileged": compare(name, "privileged", got_p, cr, atol=3e-5)}

    t = S["env_frame"]
    nx = np.minimum(t + 1, S["env_last"])
    nbytes = (n * (28 * m.pose_bodies + 24 * (m.bodies - 1) + 8 * D + 16 * F + 12 + 12 + 28) + 12 * _uniq(t, nx)
              + _uniq(nx) * (16 + 4 * D + 12 + 16 + 4 * F) + 4 * n * (O + P) + 16 * m.num_kp + 12 * m.num_obj_kp)
    formula = "N(28Bq + 24(B-1) + 8D + 16F + 52) + 12U(t|n) + U(n)(16 + 4D + 28 + 4F) + 4N(O + P) + 16K + 12M"
    notes = f"O={O}, P={P}" + (", one thread per world, feature-major [O, N] / [P, N] outputs (coalesced stores; the twin returns row-major [N, O])"
                               if feature_major else ", bench only: row-major (world, item) launch: fingers, keypoints, bodies, tips, object keypoints, 4 per-world groups")
    return Case(name, kernel, cmd.launch, check, kt.compute_observations, _call_with(targs), nbytes, formula,
                dim if feature_major else list(dim), notes)


def case_compute_reward(c: Ctx) -> Case:
    wp, m, S, n = c.wp, c.model, c.S, c.S["n"]
    D, F = m.num_fingers, m.tips
    rc, tc = m.cfg.reward, m.cfg.termination
    lam = np.array([rc.lam_p, rc.lam_r, rc.lam_wp, rc.lam_wr, rc.lam_op, rc.lam_or, rc.lam_interact, rc.lam_contact], np.float32)
    keys = ["body_q", "joint_q", "tip_contact", "env_frame", "obj_scale", "ref_wrist_pos", "ref_wrist_quat", "ref_finger_q",
            "ref_keypoints", "ref_obj_pos", "ref_obj_quat", "ref_contact"]
    types = dict(body_q=wp.transform, ref_wrist_pos=wp.vec3, ref_wrist_quat=wp.quat, ref_keypoints=wp.vec3, ref_obj_pos=wp.vec3,
                 ref_obj_quat=wp.quat)
    W = {k: c.w(S[k], types.get(k)) for k in keys}
    outs = [wp.zeros(n, dtype=float, device=c.device), wp.zeros((n, NUM_TERMS), dtype=float, device=c.device),
            wp.zeros((n, len(METRIC_NAMES)), dtype=float, device=c.device), wp.zeros(n, dtype=int, device=c.device),
            wp.zeros(n, dtype=int, device=c.device)]
    scal = [float(rc.interact_boost), float(rc.interact_d0), float(tc.success_obj_pos), float(tc.success_hand),
            float(tc.success_obj_rot), float(tc.fail_obj_pos), float(tc.fail_hand), float(tc.fail_obj_rot)]
    ms = make_struct(ModelStruct, num_envs=n, bodies_per_world=m.bodies, coords_per_world=m.coords, num_fingers=D, kp_body=c.w(m.kp_body),
                     kp_offset=c.w(m.kp_offset, wp.vec3), num_tips=F, obj_body=m.obj_body, obj_scale=W["obj_scale"], reward_lambda=c.w(lam),
                     interact_boost=scal[0], interact_d0=scal[1], success_op=scal[2], success_h=scal[3], success_or=scal[4],
                     fail_op=scal[5], fail_h=scal[6], fail_or=scal[7])
    ref = make_struct(ReferenceStruct, wrist_pos=W["ref_wrist_pos"], wrist_quat=W["ref_wrist_quat"], finger_q=W["ref_finger_q"],
                      keypoints=W["ref_keypoints"], obj_pos=W["ref_obj_pos"], obj_quat=W["ref_obj_quat"], contact=W["ref_contact"])
    ds = make_struct(DataStruct, tip_contact=W["tip_contact"], env_frame=W["env_frame"], lam_p=c.w(S["lam_p"]), lam_r=c.w(S["lam_r"]),
                     kp_err=wp.empty((n, m.num_kp), dtype=wp.vec3, device=c.device),
                     kp_dmin2=wp.empty((n, m.num_kp), dtype=float, device=c.device), reward=outs[0], reward_terms=outs[1],
                     metrics=outs[2], frame_success=outs[3], failed=outs[4])
    sim = make_struct(PhysicsStruct, body_q=W["body_q"], joint_q=W["joint_q"])
    cmds = launch_reward(ms, ds, ref, sim, c.w(m.obj_kp, wp.vec3), record_cmd=True)

    def launch():
        for k in cmds:
            k.launch()

    targs = ((m.bodies, m.coords, D, c.t(m.kp_body), c.t(m.kp_offset), F, m.obj_body, c.t(m.obj_kp), c.t(lam), c.t(S["lam_p"]),
              c.t(S["lam_r"])) + tuple(scal) + tuple(c.t(S[k]) for k in keys))

    def check():
        for a in outs:
            a.fill_(-1)
        launch()
        r, terms, metrics, ok, bad = kt.compute_reward(*targs)
        e = {"reward": compare("compute_reward", "reward", outs[0].numpy(), r, atol=1e-6, rtol=2e-4),
             "terms": compare("compute_reward", "terms", outs[1].numpy(), terms, atol=1e-6, rtol=2e-4),
             "metrics": compare("compute_reward", "metrics", outs[2].numpy(), metrics, atol=2e-6, rtol=2e-5)}
        mt = _np(metrics)
        near = lambda x, thr: np.abs(x - thr) < 1e-5  # noqa: E731  a flag may flip where its metric sits on the threshold
        e["frame_success"] = compare("compute_reward", "frame_success", outs[3].numpy(), ok, atol=0, rtol=0,
                                     allow=near(mt[:, 0], tc.success_obj_pos) | near(mt[:, 2], tc.success_hand)
                                     | near(mt[:, 1], tc.success_obj_rot))
        e["failed"] = compare("compute_reward", "failed", outs[4].numpy(), bad, atol=0, rtol=0,
                              allow=near(mt[:, 0], tc.fail_obj_pos) | near(mt[:, 2], tc.fail_hand) | near(mt[:, 1], tc.fail_obj_rot))
        ok_np, bad_np = _np(ok), _np(bad)
        if not (0 < ok_np.sum() < n or n < 16) or not (0 < bad_np.sum() < n or n < 16):
            raise CheckError("compute_reward: synthetic inputs did not exercise both success and failure")
        return e

    t = S["env_frame"]
    K, M = m.num_kp, m.num_obj_kp
    nbytes = (n * (28 * m.pose_bodies + 4 * D + 4 * F + 4 + 4 + 8) + _uniq(t) * (12 + 16 + 4 * D + 12 * K + 12 + 16 + 4 * F)
              + n * (4 + 4 * NUM_TERMS + 4 * len(METRIC_NAMES) + 4 + 4) + 16 * K + 12 * M + 32)
    formula = "N(28Bq + 4D + 4F + 16) + U(t)(56 + 4D + 12K + 4F) + 60N + 16K + 12M + 32"
    notes = (f"2 launches: (world, keypoint) errors and closest object keypoint, then per world; their {32 * K} B a world "
             "of intermediate rows (written once, read once) are not counted")
    return Case("compute_reward", compute_reward_kernel, launch, check, kt.compute_reward, _call_with(targs), nbytes, formula,
                [[n, K], n], notes)


def case_fingertip_contacts(c: Ctx) -> Case:
    wp, m, n = c.wp, c.model, c.S["n"]
    F = m.tips
    thr = float(m.cfg.contact_force_threshold)
    X = build_contacts(n, m, c.seed)
    W = dict(tip=c.w(X["shape_tip"]), role=c.w(X["shape_role"]), world=c.w(X["shape_world"]), count=c.w(X["count"]),
             s0=c.w(X["shape0"]), s1=c.w(X["shape1"]), force=c.w(X["force"], wp.spatial_vector))
    tf = wp.zeros((n, F), dtype=wp.vec3, device=c.device)
    tcon = wp.zeros((n, F), dtype=int, device=c.device)
    hc = wp.zeros(n, dtype=int, device=c.device)
    ms = make_struct(ModelStruct, shape_tip=W["tip"], shape_role=W["role"], shape_world=W["world"], contact_force_threshold=thr)
    ds = make_struct(DataStruct, tip_force=tf, tip_contact=tcon, hand_contact=hc)
    cmd = wp.launch(fingertip_contacts_kernel, dim=X["capacity"], inputs=[ms, W["count"], W["s0"], W["s1"], W["force"], ds], device=c.device,
                    record_cmd=True)

    def stage():  # fingertip_contacts(env): zero the outputs, then the kernel over the whole contact buffer
        tf.zero_()
        tcon.zero_()
        hc.zero_()
        cmd.launch()

    targs = (c.t(X["shape_tip"]), c.t(X["shape_role"]), c.t(X["shape_world"]), thr, c.t(X["count"]), c.t(X["shape0"]),
             c.t(X["shape1"]), c.t(X["force"]), n, F)

    def check():
        tf.fill_(wp.vec3(7.0, 7.0, 7.0))
        tcon.fill_(7)
        hc.fill_(7)
        stage()
        f, tc_, h = kt.fingertip_contacts(*targs)
        e = {"tip_force": compare("fingertip_contacts", "tip_force", tf.numpy(), f, atol=2e-5, rtol=2e-5),
             "tip_contact": compare("fingertip_contacts", "tip_contact", tcon.numpy(), tc_, atol=0, rtol=0),
             "hand_contact": compare("fingertip_contacts", "hand_contact", hc.numpy(), h, atol=0, rtol=0)}
        if _np(tc_).sum() == 0 or _np(h).sum() == 0:
            raise CheckError("fingertip_contacts: synthetic rows produced no contacts")
        return e

    # data-dependent compulsory bytes (numpy replay of which rows pass which test)
    R = int(X["count"][0])
    s0, s1, role, fz = X["shape0"][:R].astype(np.int64), X["shape1"][:R].astype(np.int64), X["shape_role"], X["force"][:R]
    valid = (s0 >= 0) & (s1 >= 0)
    r0, r1 = role[np.maximum(s0, 0)], role[np.maximum(s1, 0)]
    flip = (r0 == 2) & (r1 == 1)
    ho = valid & (flip | ((r0 == 1) & (r1 == 2)))
    hand = np.where(flip, s1, s0)
    keep = ho & (np.linalg.norm(fz[:, :3], axis=1) >= thr)
    wk, tk = X["shape_world"][hand[keep]], X["shape_tip"][hand[keep]]
    tips_hit = np.unique(wk[tk >= 0].astype(np.int64) * F + tk[tk >= 0]).size
    nbytes = (4 * n * (3 * F + F + 1) + 4 + 8 * R + 4 * _uniq(s0[valid], s1[valid]) + 24 * int(ho.sum()) + 8 * _uniq(hand[keep])
              + 4 * _uniq(wk) + 28 * tips_hit)
    formula = "4N(4F + 1) zero-fill + 4 + 8R + 4U(shapes) + 24R_ho + 8U(hand shapes kept) + 4U(worlds hit) + 28U(tips hit)"
    return Case("fingertip_contacts", fingertip_contacts_kernel, stage, check, kt.fingertip_contacts, _call_with(targs), nbytes, formula,
                X["capacity"],
                f"{CONTACT_ROWS_PER_WORLD} rows/world counted of {CONTACT_CAPACITY_PER_WORLD}/world launched; includes the 3 zero-fills")


def case_reset_worlds(c: Ctx) -> Case:
    wp, torch, m, S, n = c.wp, c.torch, c.model, c.S, c.S["n"]
    D, F = m.num_fingers, m.tips
    pc = m.cfg.perturb
    fps = float(m.cfg.fps)
    seed, step = 7, 3
    g = S["_gen"]
    mask = (torch.rand(n, generator=g) < RESET_MASK_FRACTION).int().numpy().astype(np.int32)
    lens = S["clip_len"]
    # state before the reset: sentinels, so unmasked worlds visibly keep theirs
    state0 = dict(joint_q=S["joint_q"], joint_qd=S["joint_qd"], wrist_target_pos=S["wrist_target_pos"],
                  wrist_target_quat=S["wrist_target_quat"], env_clip=np.full(n, -5, np.int32), env_frame=np.full(n, -5, np.int32),
                  env_first=np.full(n, -5, np.int32), env_last=np.full(n, -5, np.int32), env_step=np.full(n, 99, np.int32),
                  env_phase=np.full(n, 0.77, np.float32), lam_p=np.full(n, -1.0, np.float32), lam_r=np.full(n, -1.0, np.float32))
    types = dict(wrist_target_pos=wp.vec3, wrist_target_quat=wp.quat)
    OUT = {k: c.w(state0[k], types.get(k)) for k in kt.RESET_OUT}
    clip_arrays = [c.w(S["clip_cdf"]), c.w(S["clip_start"]), c.w(S["clip_len"]), c.w(S["clip_lam_p"]), c.w(S["clip_lam_r"])]
    ref = make_struct(ReferenceStruct, wrist_pos=c.w(S["ref_wrist_pos"], wp.vec3), wrist_quat=c.w(S["ref_wrist_quat"], wp.quat),
                      finger_q=c.w(S["ref_finger_q"]), obj_pos=c.w(S["ref_obj_pos"], wp.vec3), obj_quat=c.w(S["ref_obj_quat"], wp.quat),
                      contact=c.w(S["ref_contact"]), clip_start=clip_arrays[1], clip_len=clip_arrays[2])
    wrist_amps = [S["clip_wrist_amp_pos"], S["clip_wrist_amp_rot"]]
    lower, upper = c.w(m.lower), c.w(m.upper)
    amps = [float(pc.amp_dof), float(pc.amp_dof_vel), float(pc.amp_obj_vel), float(pc.amp_obj_rot), float(pc.amp_obj_pos_free),
            float(pc.amp_obj_pos_contact)]
    mask_w, step_w = c.w(mask), c.w(np.array([step], np.int32))

    def configure(kind):
        """'timed': sampled clips/frames, the paper's perturbation probabilities at scale 1 (training resets);
        'noise_off': forced clip/frame (some frames past the clip end), scale 0; 'noise_on': half forced, probability 0.5."""
        rng = np.random.default_rng(n + 11)
        prob = S["clip_perturb_prob"].copy()
        if kind == "timed":
            fc, ff, scale = np.full(n, -1), np.full(n, -1), 1.0
        elif kind == "noise_off":
            fc = rng.integers(0, NUM_CLIPS, n)
            ff = rng.integers(0, 450, n)
            scale = 0.0
        else:
            fc = np.where(rng.random(n) < 0.5, -1, rng.integers(0, NUM_CLIPS, n))
            ff = np.where(rng.random(n) < 0.5, -1, rng.integers(0, 450, n))
            scale, prob = 1.0, np.full(NUM_CLIPS, 0.5, np.float32)
        return fc.astype(np.int32), ff.astype(np.int32), np.float32(scale), prob.astype(np.float32)

    # per-world object scales and a box-with-a-sphere support, so the scaled-object lift on ground-resting frames is exercised
    SUPPORT = np.array([[i * 0.03, j * 0.02, k * 0.09, 0.0] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)] + [[0.0, 0.0, 0.05, 0.04]], np.float32)
    srng = np.random.default_rng(n + 13)
    obj_scale = np.where(srng.random(n) < 0.2, srng.uniform(0.75, 1.5, n), 1.0).astype(np.float32)

    def build(kind):
        """The stage as kernels.reset.reset_worlds launches it: per world (perturbed worlds' fingers included), then
        (world, finger) for the other worlds' fingers."""
        fc, ff, scale, prob = configure(kind)
        prob_w, scale_w, fc_w, ff_w = c.w(prob), c.w(np.array([scale], np.float32)), c.w(fc), c.w(ff)
        ms = make_struct(ModelStruct, coords_per_world=m.coords, dofs_per_world=m.dofs, num_fingers=D, num_tips=F, finger_lower=lower,
                         finger_upper=upper, episode_length=int(m.cfg.episode_length), fps=fps, seed=seed, clip_lam_p=clip_arrays[3],
                         clip_lam_r=clip_arrays[4], clip_perturb_prob=prob_w, clip_wrist_amp_pos=c.w(wrist_amps[0]),
                         clip_wrist_amp_rot=c.w(wrist_amps[1]), obj_scale=c.w(obj_scale), substeps=int(m.cfg.substeps),
                         **dict(zip(("amp_dof", "amp_dof_vel", "amp_obj_vel", "amp_obj_rot", "amp_obj_pos_free", "amp_obj_pos_contact"), amps)))
        ds = make_struct(DataStruct, perturb_scale=scale_w, force_clip=fc_w, force_frame=ff_w, step_counter=step_w,
                         **{k: a for k, a in OUT.items() if k not in ("joint_q", "joint_qd")})
        sim = make_struct(PhysicsStruct, joint_q=OUT["joint_q"], joint_qd=OUT["joint_qd"])
        cmds = [wp.launch(reset_worlds_kernel, dim=n, inputs=[ms, clip_arrays[0], c.w(SUPPORT, wp.vec4), ref, mask_w, sim, ds], device=c.device,
                          record_cmd=True),
                wp.launch(reset_fingers_kernel, dim=(n, D), inputs=[ms, ref, mask_w, sim, ds], device=c.device, record_cmd=True)]

        def cmd():
            for k in cmds:
                k.launch()

        tstate = {k: c.t(v) for k, v in state0.items()}
        targs = (m.coords, m.dofs, D, F, c.t(m.lower), c.t(m.upper), int(m.cfg.episode_length), fps, c.t(S["clip_cdf"]),
                 c.t(S["clip_start"]), c.t(S["clip_len"]), c.t(S["clip_lam_p"]), c.t(S["clip_lam_r"]), c.t(prob), *(c.t(a) for a in wrist_amps),
                 c.t(np.array([scale], np.float32)), *amps, c.t(fc), c.t(ff), c.t(SUPPORT), REST_CLEARANCE, c.t(obj_scale), c.t(mask))
        refs = tuple(c.t(S[k]) for k in ("ref_wrist_pos", "ref_wrist_quat", "ref_finger_q", "ref_obj_pos", "ref_obj_quat", "ref_contact"))
        return cmd, targs, refs, tstate

    K = kt.reset_noise_columns(D)

    def check():
        errs = {}
        for kind in ("noise_off", "noise_on", "timed"):
            for k in kt.RESET_OUT:
                OUT[k].assign(state0[k])
            cmd, targs, refs, tstate = build(kind)
            cmd()
            noise = kt.warp_rand_stream(seed, torch.arange(n) + step * n, K).to(c.tdev)
            out = kt.reset_worlds(*targs, noise, *refs, tstate, substeps=int(m.cfg.substeps))
            tol = dict(atol=0.0, rtol=0.0) if kind == "noise_off" else dict(atol=4e-6, rtol=4e-6)
            b = _np(out["joint_q"]).reshape(n, -1)[:, 4]
            for k in kt.RESET_OUT:
                # Euler angles / rates and the angular velocity come from float32 trig: float32 tolerance even without
                # noise; rates are finite differences x fps of angles up to pi (fps x a few float32 ulps of pi)
                tk = tol
                if k == "joint_q":
                    tk = dict(atol=euler_atol((n, m.coords), [3, 4, 5], b, 4e-6), rtol=4e-6)
                elif k == "joint_qd":
                    tk = dict(atol=euler_atol((n, m.dofs), [3, 4, 5], b, fps * 1e-6), rtol=4e-6)
                elif k == "wrist_target_quat":
                    tk = dict(atol=4e-6, rtol=0.0)
                errs[f"{kind}.{k}"] = compare("reset_worlds", f"{kind}.{k}", OUT[k].numpy(), out[k], **tk)
            if kind == "noise_off":  # masked worlds hold the reference frame bit-exactly where no trig is involved
                fr = OUT["env_frame"].numpy()[mask != 0]
                jq = OUT["joint_q"].numpy().reshape(n, -1)[mask != 0]
                ref_op = S["ref_obj_pos"][fr].copy()
                rq = S["ref_obj_quat"][fr].astype(np.float64)
                t = 2.0 * np.cross(rq[:, None, :3], SUPPORT[None, :, :3])
                z = (SUPPORT[None, :, :3] + rq[:, None, 3:] * t + np.cross(rq[:, None, :3], t))[..., 2]
                h = (SUPPORT[None, :, 3] - z).max(1)
                sm = obj_scale[mask != 0]
                on_ground = (sm != 1.0) & (ref_op[:, 2] - h < REST_CLEARANCE)
                ref_op[:, 2] += np.where(on_ground, (sm - 1.0) * h, 0.0).astype(np.float32)
                if not np.array_equal(jq[:, :3], S["ref_wrist_pos"][fr]) or not np.allclose(jq[:, 6 + D : 9 + D], ref_op, atol=1e-6, rtol=0):
                    raise CheckError("reset_worlds: noise-off positions are not the reference frame")
        for k in kt.RESET_OUT:
            OUT[k].assign(state0[k])
        return errs

    cmd, targs, refs, tstate = build("timed")
    # compulsory bytes of the timed configuration: replay the draws (the noise-on twin reproduces the kernel's frames)
    noise = kt.warp_rand_stream(seed, torch.arange(n) + step * n, K).to(c.tdev)
    out = kt.reset_worlds(*targs, noise, *refs, tstate, substeps=int(m.cfg.substeps))
    sel = mask != 0
    fr = _np(out["env_frame"])[sel].astype(np.int64)
    cl = _np(out["env_clip"])[sel].astype(np.int64)
    nx = np.minimum(fr + 1, S["clip_start"][cl] + lens[cl] - 1)
    # the object's start velocity also reads the frame before (or, at a clip's first frame, the one after next)
    end = S["clip_start"][cl] + lens[cl] - 1
    third = np.where(fr > S["clip_start"][cl], fr - 1, np.where(fr + 2 <= end, fr + 2, nx))
    mr = int(sel.sum())
    nbytes = (4 * n + 8 * mr + 32 * NUM_CLIPS + 8 * D + 8 + 16 * len(SUPPORT) + (12 + 16 + 12 + 16) * _uniq(fr, nx)
              + 12 * (_uniq(fr, nx, third) - _uniq(fr, nx))
              + (4 * D + 4 * F) * _uniq(fr) + mr * (4 * m.coords + 4 * m.dofs + 28 + 32))
    formula = "4N + 8Mr + 32C + 8D + 8 + 16K + 56U(frame|next) + (4D + 4F)U(frame) + Mr(4cpw + 4dpw + 60)"

    def make_call(fn):
        def call():  # the twin draws its noise with torch.rand (counted in its time)
            return fn(*targs, torch.rand(n, K, device=c.tdev), *refs, tstate)

        return call

    return Case("reset_worlds", reset_worlds_kernel, cmd, check, kt.reset_worlds, make_call, nbytes, formula, [[n], [n, D]],
                f"mask {RESET_MASK_FRACTION:.0%} of worlds, sampled clip/frame, perturbation prob 0.3/0.5 scale 1; twin draws torch.rand; "
                "two launches: per world (noisy fingers too), then (world, finger) for the unperturbed worlds' fingers; its re-reads (mask, "
                "forced and new clip/frame, 4N + 16Mr B) are not counted")


def _terminate_inputs(c: Ctx):
    m, S, n = c.model, c.S, c.S["n"]
    rng = np.random.default_rng(n + 5)
    B = m.bodies
    bq = S["body_q"].copy()
    bqd = S["body_qd"].copy()
    jq = S["joint_q"].copy()
    jqd = S["joint_qd"].copy()
    reward = S["reward"].copy()
    k = max(1, n // 200)
    for arr, pick in ((bq, lambda: rng.integers(0, 3)), (bqd, lambda: rng.integers(0, 6))):  # position / velocity
        for w in rng.choice(n, k, replace=False):
            arr[w * B + rng.integers(0, B), pick()] = rng.choice([np.nan, np.inf, -np.inf])
    for w in rng.choice(n, k, replace=False):
        jq[w * m.coords + rng.integers(0, m.coords)] = np.nan
    for w in rng.choice(n, k, replace=False):
        jqd[w * m.dofs + rng.integers(0, m.dofs)] = np.inf
    for w in rng.choice(n, k, replace=False):  # blown-up speed
        bqd[w * B + rng.integers(0, B), :3] = [40.0, 30.0, 10.0]
    return bq, bqd, jq, jqd, reward


def case_advance_and_terminate(c: Ctx) -> Case:
    wp, m, S, n = c.wp, c.model, c.S, c.S["n"]
    tc = m.cfg.termination
    bq, bqd, jq, jqd, reward = _terminate_inputs(c)
    reward[~np.isfinite(bq.reshape(n, -1)).all(1)] = np.nan
    sums0 = np.linspace(0.0, 1.0, NUM_CLIPS).astype(np.float32)
    cnts0 = np.arange(NUM_CLIPS).astype(np.float32)
    outs = [wp.zeros(n, dtype=int, device=c.device), wp.zeros(n, dtype=int, device=c.device), wp.zeros(n, dtype=int, device=c.device),
            wp.zeros(1, dtype=int, device=c.device), c.w(sums0), c.w(cnts0)]
    ms = make_struct(ModelStruct, bodies_per_world=m.bodies, coords_per_world=m.coords, dofs_per_world=m.dofs,
                     min_steps_before_fail=int(tc.min_steps_before_fail), max_body_speed=float(tc.max_body_speed))
    sim = make_struct(PhysicsStruct, body_q=c.w(bq, wp.transform), body_qd=c.w(bqd, wp.spatial_vector), joint_q=c.w(jq), joint_qd=c.w(jqd))
    ds = make_struct(DataStruct, failed=c.w(S["failed"]), reward=c.w(reward), env_frame=c.w(S["env_frame"]), env_last=c.w(S["env_last"]),
                     env_step=c.w(S["env_step"]), env_clip=c.w(S["env_clip"]),
                     **dict(zip(("done", "time_out", "nonfinite", "nonfinite_count", "clip_reward_sum", "clip_reward_count"), outs)))
    cmd = wp.launch(advance_and_terminate_kernel, dim=n, inputs=[ms, sim, ds], device=c.device, record_cmd=True)
    targs = (m.bodies, m.coords, int(tc.min_steps_before_fail), float(tc.max_body_speed), c.t(bq), c.t(bqd), c.t(jq), c.t(jqd), m.dofs,
             c.t(S["failed"]), c.t(reward), c.t(S["env_frame"]), c.t(S["env_last"]), c.t(S["env_step"]), c.t(S["env_clip"]),
             c.t(np.zeros(1, np.int32)), c.t(sums0), c.t(cnts0))

    def check():
        outs[3].zero_()
        outs[4].assign(sums0)
        outs[5].assign(cnts0)
        cmd.launch()
        res = kt.advance_and_terminate(*targs)
        names = ("done", "time_out", "nonfinite", "nonfinite_count", "clip_reward_sum", "clip_reward_count")
        e = {}
        for name, a, b in zip(names, outs, res):
            tol = dict(atol=1e-4, rtol=1e-5) if name == "clip_reward_sum" else dict(atol=0, rtol=0)  # float atomics: any order
            e[name] = compare("advance_and_terminate", name, a.numpy(), b, **tol)
        nb = _np(res[2]).sum()
        if nb == 0 or nb == n:
            raise CheckError("advance_and_terminate: no world (or every world) flagged non-finite")
        return e

    clips_hit = np.unique(S["env_clip"]).size
    nbytes = n * (28 * m.bodies + 24 * m.bodies + 4 * m.coords + 4 * m.dofs + 24) + 12 * n + 16 * clips_hit + 8
    formula = "N(28B + 24B + 4cpw + 4dpw + 24) + 12N + 16U(clips) + 8"
    return Case("advance_and_terminate", advance_and_terminate_kernel, cmd.launch, check, kt.advance_and_terminate, _call_with(targs),
                nbytes, formula, n, "~0.5% of worlds per failure kind injected")


def case_advance_frame(c: Ctx) -> Case:
    wp, S, n = c.wp, c.S, c.S["n"]
    W = dict(frame=c.w(S["env_frame"]), step=c.w(S["env_step"]), last=c.w(S["env_last"]), first=c.w(S["env_first"]),
             phase=wp.zeros(n, dtype=float, device=c.device))
    ds = make_struct(DataStruct, env_frame=W["frame"], env_step=W["step"], env_last=W["last"], env_first=W["first"], env_phase=W["phase"])
    cmd = wp.launch(advance_frame_kernel, dim=n, inputs=[ds], device=c.device, record_cmd=True)
    targs = (c.t(S["env_frame"]), c.t(S["env_step"]), c.t(S["env_last"]), c.t(S["env_first"]))

    def check():
        W["frame"].assign(S["env_frame"])
        W["step"].assign(S["env_step"])
        cmd.launch()
        f, s, p = kt.advance_frame(*targs)
        e = {"env_frame": compare("advance_frame", "env_frame", W["frame"].numpy(), f, atol=0, rtol=0),
             "env_step": compare("advance_frame", "env_step", W["step"].numpy(), s, atol=0, rtol=0),
             "env_phase": compare("advance_frame", "env_phase", W["phase"].numpy(), p, atol=1e-7, rtol=1e-6)}
        W["frame"].assign(S["env_frame"])
        W["step"].assign(S["env_step"])
        return e

    return Case("advance_frame", advance_frame_kernel, cmd.launch, check, kt.advance_frame, _call_with(targs), 28 * n, "16N + 12N", n, "the frame counter saturates at env_last under repeated launches")


KERNEL_SYMBOLS = dict(apply_actions=("hot_warp.kernels.action", "apply_actions_kernel"),
                      compute_observations=("hot_warp.kernels.observations", "compute_observations_kernel"),
                      compute_observations_rows=("bench.obs_rows", "compute_observations_rows_kernel"),
                      compute_reward=("hot_warp.kernels.reward", "compute_reward_kernel"),
                      fingertip_contacts=("hot_warp.kernels.contacts", "fingertip_contacts_kernel"),
                      reset_worlds=("hot_warp.kernels.reset", "reset_worlds_kernel"),
                      advance_and_terminate=("hot_warp.kernels.reset", "advance_and_terminate_kernel"),
                      advance_frame=("hot_warp.kernels.reset", "advance_frame_kernel"))
CASES = dict(apply_actions=case_apply_actions, compute_observations=case_compute_observations,
             compute_observations_rows=lambda c: case_compute_observations(c, feature_major=False), compute_reward=case_compute_reward,
             fingertip_contacts=case_fingertip_contacts, reset_worlds=case_reset_worlds, advance_and_terminate=case_advance_and_terminate,
             advance_frame=case_advance_frame)


# ---------------------------------------------------------------------------------------------------------------
# timing
# ---------------------------------------------------------------------------------------------------------------
@dataclasses.dataclass
class Budget:
    repeats: int
    seconds: float  # wall-clock cap per measurement (CPU)


def _cpu_time(fn: Callable[[], Any], budget: Budget, sync: Callable[[], None]) -> float:
    """Median seconds per call: warm-up, then repeats of a loop of calls sized to ~2 ms."""
    fn()
    sync()
    t0 = time.perf_counter()
    fn()
    sync()
    t1 = max(time.perf_counter() - t0, 1e-7)
    inner = int(min(max(2e-3 / t1, 1), 1000))
    repeats = int(min(max(budget.seconds / (inner * t1), 3), budget.repeats))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        sync()
        times.append((time.perf_counter() - t0) / inner)
    return statistics.median(times)


def time_warp(wp, device, stage: Callable[[], None], budget: Budget) -> tuple[float, float | None, str]:
    """(seconds per launch, seconds per launch without a graph or None, timing method)."""
    if not device.is_cuda:
        return _cpu_time(stage, budget, lambda: None), None, "cpu wall clock"
    for _ in range(3):
        stage()
    wp.synchronize_device(device)
    try:
        with wp.ScopedCapture(device=device) as cap:
            for _ in range(GRAPH_LAUNCHES):
                stage()
        graph = cap.graph
    except Exception as e:  # noqa: BLE001  (no graph support: plain launches between events)
        print(f"note: CUDA graph capture failed ({type(e).__name__}: {e}); timing plain launches", file=sys.stderr)
        graph = None

    def events(run, reps):
        ev = [(wp.Event(device, enable_timing=True), wp.Event(device, enable_timing=True)) for _ in range(reps)]
        run()
        stream = wp.get_stream(device)
        for a, b in ev:
            stream.record_event(a)
            run()
            stream.record_event(b)
        wp.synchronize_device(device)
        return statistics.median(wp.get_event_elapsed_time(a, b) for a, b in ev) * 1e-3 / GRAPH_LAUNCHES

    def plain():
        for _ in range(GRAPH_LAUNCHES):
            stage()

    t_plain = events(plain, max(3, budget.repeats // 2))
    if graph is None:
        return t_plain, t_plain, f"cuda events, plain launches x{GRAPH_LAUNCHES}"
    t_graph = events(lambda: wp.capture_launch(graph), budget.repeats)
    return t_graph, t_plain, f"cuda-graph x{GRAPH_LAUNCHES}"


def time_torch(torch, tdev, fn: Callable[[], Any], budget: Budget) -> float:
    if tdev.type != "cuda":
        return _cpu_time(fn, budget, lambda: None)
    for _ in range(3):
        fn()
    torch.cuda.synchronize(tdev)
    ev = [(torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)) for _ in range(budget.repeats)]
    for a, b in ev:
        a.record()
        for _ in range(GRAPH_LAUNCHES):
            fn()
        b.record()
    torch.cuda.synchronize(tdev)
    return statistics.median(a.elapsed_time(b) for a, b in ev) * 1e-3 / GRAPH_LAUNCHES


def peak_copy_gbs(wp, device, torch, quick: bool) -> float:
    """Device-to-device copy bandwidth (read + write) of a 256 MiB array, GB/s."""
    size = 256 * 2**20
    count = size // 4
    reps = 3 if quick else 10
    if device.is_cuda:
        a = wp.ones(count, dtype=wp.float32, device=device)
        b = wp.zeros(count, dtype=wp.float32, device=device)
        wp.copy(b, a)
        wp.synchronize_device(device)
        ts = []
        for _ in range(reps):
            e0, e1 = wp.Event(device, enable_timing=True), wp.Event(device, enable_timing=True)
            stream = wp.get_stream(device)
            stream.record_event(e0)
            wp.copy(b, a)
            stream.record_event(e1)
            wp.synchronize_device(device)
            ts.append(wp.get_event_elapsed_time(e0, e1) * 1e-3)
        del a, b
        return 2 * size / statistics.median(ts) / 1e9
    a = np.ones(count, np.float32)
    b = np.zeros(count, np.float32)
    np.copyto(b, a)
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        np.copyto(b, a)
        ts.append(time.perf_counter() - t0)
    return 2 * size / statistics.median(ts) / 1e9


# ---------------------------------------------------------------------------------------------------------------
# output
# ---------------------------------------------------------------------------------------------------------------
def device_label(wp, torch, device) -> str:
    if device.is_cuda:
        try:
            return torch.cuda.get_device_name(device.ordinal)
        except Exception:  # noqa: BLE001
            return device.name
    return f"cpu ({platform.processor() or platform.machine()}, {os.cpu_count()} cores)"


def _write_text(path: str, text: str) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def _fmt(x, spec: str, none: str = "—") -> str:
    return none if x is None else format(x, spec)


def write_outputs(records: list[dict], path: str, command: str) -> list[dict]:
    old = []
    if os.path.exists(path):
        with open(path) as f:
            old = json.load(f)
    key = lambda r: (r["kernel"], r["worlds"], r["device"])  # noqa: E731
    new_keys = {key(r) for r in records}
    order = {k: i for i, k in enumerate(KERNELS)}
    merged = [r for r in old if key(r) not in new_keys] + records
    merged.sort(key=lambda r: (r["device"], order.get(r["kernel"], 99), r["worlds"]))
    _write_text(path, json.dumps(merged, indent=1) + "\n")
    lines = [
        "# MDP kernel microbenchmarks", "",
        f"Command: `{command}` (see `bench/README.md`). Warp kernel vs its plain-torch twin (`bench/kernel_twins.py`), "
        "outputs checked equal before timing. time = median per launch (CUDA: graph of 10 launches); bytes = compulsory "
        "traffic (formulas in `bench/run.py`); bandwidth fraction = achieved / measured device copy bandwidth; "
        f"launch-bound = time <= {LAUNCH_BOUND_US:.0f} µs; speed-up = torch eager / Warp.", "",
        "| device | kernel | worlds | Warp [µs] | no graph [µs] | launch-bound | compile [s] | bytes | GB/s | of copy BW | copy GB/s "
        "| torch eager [µs] | torch.compile [µs] | speed-up | checked | date |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in merged:
        lines.append(
            f"| {r['device']} | {r['kernel']} | {r['worlds']} | {r['time_us']:.2f} | {_fmt(r.get('time_us_launch'), '.2f')} | "
            f"{'yes' if r['launch_bound'] else 'no'} | {r['compile_s']:.2f} | {r['bytes']:,} | {r['bandwidth_gbs']:.2f} | "
            f"{100 * r['bandwidth_fraction']:.1f}% | {r['peak_copy_gbs']:.1f} | {_fmt(r['torch_eager_us'], '.1f')} | "
            f"{_fmt(r['torch_compile_us'], '.1f')} | {_fmt(r['speedup'], '.2f')}× | {'yes' if r.get('checked') else 'NO'} | {r['date']} |")
    _write_text(os.path.splitext(path)[0] + ".md", "\n".join(lines) + "\n")
    plot(merged, os.path.splitext(path)[0] + ".png")
    return merged


def plot(records: list[dict], path: str) -> None:
    import matplotlib  # noqa: PLC0415  (matplotlib: optional, the dev extra)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415  (matplotlib: optional, the dev extra)
    from matplotlib.ticker import FuncFormatter, NullFormatter  # noqa: PLC0415  (matplotlib: optional, the dev extra)

    kernels = [k for k in KERNELS if any(r["kernel"] == k for r in records)]
    devices = sorted({r["device"] for r in records})
    cols = 4
    rows = max(1, math.ceil(len(kernels) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, k in zip(axes.flat, kernels):
        for di, dev in enumerate(devices):
            rs = sorted((r for r in records if r["kernel"] == k and r["device"] == dev), key=lambda r: r["worlds"])
            if not rs:
                continue
            x = [r["worlds"] for r in rs]
            col = colors[di % len(colors)]
            short = dev if len(dev) < 28 else dev[:26] + "…"
            ax.plot(x, [r["time_us"] for r in rs], "o-", color=col, label=f"Warp · {short}")
            ax.plot(x, [r["torch_eager_us"] for r in rs], "s--", color=col, alpha=0.7, label=f"torch eager · {short}")
            tc = [(r["worlds"], r["torch_compile_us"]) for r in rs if r.get("torch_compile_us")]
            if tc:
                ax.plot(*zip(*tc), "^:", color=col, alpha=0.7, label=f"torch.compile · {short}")
        ax.axhline(LAUNCH_BOUND_US, color="gray", lw=0.8, ls=":")
        ax.set_xscale("log")
        ax.set_yscale("log")
        xs = sorted({r["worlds"] for r in records if r["kernel"] == k})
        ax.set_xticks(xs)
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{int(v):,}"))
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_title(k, fontsize=10)
        ax.set_xlabel("worlds")
        ax.set_ylabel("time per call [µs]")
        ax.grid(True, which="both", alpha=0.3)
    for ax in list(axes.flat)[len(kernels):]:
        ax.axis("off")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="lower right", fontsize=8)
    fig.suptitle("MDP kernels: Warp vs torch twin (dotted line: 20 µs launch-bound)")
    fig.tight_layout()
    save_png(fig, path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------------------------------------------------
# main
# ---------------------------------------------------------------------------------------------------------------
def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cuda", choices=("cuda", "cpu"), help="device (default: %(default)s)")
    p.add_argument("--quiet", action=QuietAction, help="no progress bar (it is drawn only on a terminal)")
    p.add_argument("--worlds", default="1024,4096,16384,65536", help="comma-separated world counts (default: %(default)s)")
    p.add_argument("--json", default=None, help="merge records into this JSON file (+ .md and .png beside it); default: "
                   "bench/results/kernels.json for full GPU runs, /tmp/hot_warp_bench/kernels.json otherwise")
    p.add_argument("--quick", action="store_true", help="tiny world counts (64, 256), few repeats, no torch.compile: a smoke run")
    p.add_argument("--repeats", type=int, default=None, help="timing repeats per measurement (default: 50, --quick: 5)")
    p.add_argument("--kernels", default=",".join(KERNELS), help="subset to run (default: all)")
    p.add_argument("--torch-compile", action=argparse.BooleanOptionalAction, default=None,
                   help="also time torch.compile-d twins (default: on, off with --quick)")
    p.add_argument("--cold-cache", action=argparse.BooleanOptionalAction, default=True,
                   help="compile Warp modules into a fresh kernel cache so compile_s is a real compile (default: on)")
    p.add_argument("--torch-threads", type=int, default=None,
                   help="torch intra-op threads (default on CPU: 1, like Warp's single-threaded CPU launches)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    if args.quick and args.worlds == p.get_default("worlds"):
        args.worlds = "64,256"
    if args.repeats is None:
        args.repeats = 5 if args.quick else 50
    if args.torch_compile is None:
        args.torch_compile = not args.quick
    if args.json is None:
        args.json = ("bench/results/kernels.json" if args.device == "cuda" and not args.quick
                     else os.path.join(tempfile.gettempdir(), "hot_warp_bench", "kernels.json"))
    args.kernels = [k.strip() for k in args.kernels.split(",") if k.strip()]
    unknown = [k for k in args.kernels if k not in CASES]
    if unknown:
        p.error(f"unknown kernels {unknown}; choose from {list(CASES)}")
    return args


def _warp_initialised() -> bool:
    try:
        from warp._src import context  # noqa: PLC0415  (Warp's private layout: missing means not initialised)

        return context.runtime is not None
    except Exception:  # noqa: BLE001
        return False


def _versions(wp, torch) -> dict:
    def ver(pkg):
        try:
            return importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            return None

    return {"warp": wp.config.version, "torch": torch.__version__, "newton": ver("newton")}


def main(argv=None) -> list[dict]:
    """Run the benchmark; returns the new records. Raises CheckError where a kernel and its twin disagree."""
    args = parse_args(argv)
    try:
        return _run(args, argv)
    finally:
        if getattr(args, "_cache_dir", None):
            shutil.rmtree(args._cache_dir, ignore_errors=True)


def _run(args, argv) -> list[dict]:
    wp.config.quiet = True  # Warp < 1.19
    if hasattr(wp, "LOG_WARNING"):
        wp.config.log_level = wp.LOG_WARNING  # no init banner / per-module load lines (compile is timed here)
    cache_dir = None
    if args.cold_cache:
        if _warp_initialised():
            print("note: Warp already initialised in this process; --cold-cache has no effect", file=sys.stderr)
        else:
            cache_dir = args._cache_dir = tempfile.mkdtemp(prefix="hot_warp_bench_kcache_")
            wp.config.kernel_cache_dir = cache_dir
    wp.init()

    if args.device == "cuda":
        if not wp.is_cuda_available():
            raise SystemExit("bench/run.py: --device cuda but Warp sees no CUDA device")
        if not torch.cuda.is_available():
            raise SystemExit("bench/run.py: --device cuda but this torch build has no CUDA")
        device, tdev = wp.get_device("cuda:0"), torch.device("cuda:0")
    else:
        device, tdev = wp.get_device("cpu"), torch.device("cpu")
    if tdev.type == "cuda":  # the twins are checked in float32: no TF32 in matmuls
        torch.backends.cuda.matmul.allow_tf32 = False
        torch.backends.cudnn.allow_tf32 = False
    if args.torch_threads is None:
        args.torch_threads = 1 if args.device == "cpu" else torch.get_num_threads()
    torch.set_num_threads(args.torch_threads)
    if args.torch_compile:
        try:  # one compiled twin serves every world count (a recompile per new shape, then dynamic shapes)
            from torch import _dynamo  # noqa: PLC0415  (torch._dynamo: only --torch-compile, and it may be missing)

            _dynamo.config.cache_size_limit = max(_dynamo.config.cache_size_limit, 64)
        except (ImportError, AttributeError):
            pass
    model = load_model()
    worlds = [int(x) for x in args.worlds.split(",") if x]
    budget = Budget(repeats=args.repeats, seconds=0.25 if args.quick else 3.0)
    dev_label = device_label(wp, torch, device)
    date = datetime.date.today().isoformat()
    versions = _versions(wp, torch)
    command = "python bench/run.py " + " ".join(argv if argv is not None else sys.argv[1:])
    peak = peak_copy_gbs(wp, device, torch, args.quick)
    print(f"device {dev_label}; measured copy bandwidth {peak:.1f} GB/s; model: {model.source}; "
          f"Warp kernel cache: {cache_dir or 'default'}", flush=True)
    module_compile: dict[str, float] = {}
    compiled: dict[str, Any] = {}
    records = []
    bar = progress(total=len(worlds) * len(args.kernels), desc="kernel bench", unit="case")
    for n in worlds:
        scene = build_scene(n, model, args.seed)
        ctx = Ctx(wp, torch, device, tdev, model, scene, args.seed)
        for name in args.kernels:
            # compile apart: load the kernel's module before anything touches it (one compile per module)
            py_module, sym = KERNEL_SYMBOLS[name]
            kobj = getattr(importlib.import_module(py_module), sym)
            mod_name = kobj.module.name
            if mod_name not in module_compile:
                t0 = time.perf_counter()
                wp.load_module(kobj.module, device=device)
                wp.synchronize_device(device)
                module_compile[mod_name] = time.perf_counter() - t0
            case = CASES[name](ctx)
            t0 = time.perf_counter()
            case.stage()
            wp.synchronize_device(device)
            first_launch_s = time.perf_counter() - t0
            errs = case.check()  # raises CheckError on any mismatch
            if tdev.type == "cuda":
                torch.cuda.synchronize(tdev)
            t_wp, t_plain, method = time_warp(wp, device, case.stage, budget)
            t_eager = time_torch(torch, tdev, case.make_call(case.twin_fn), budget)
            t_comp, comp_s, comp_err = None, None, None
            if args.torch_compile:
                try:
                    if name not in compiled:
                        compiled[name] = torch.compile(case.twin_fn)
                    call = case.make_call(compiled[name])
                    t0 = time.perf_counter()
                    call()
                    if tdev.type == "cuda":
                        torch.cuda.synchronize(tdev)
                    comp_s = time.perf_counter() - t0
                    t_comp = time_torch(torch, tdev, call, budget)
                except Exception as e:  # noqa: BLE001  (recorded as null with the reason)
                    msg = str(e).strip().splitlines()
                    comp_err = f"{type(e).__name__}: {msg[0][:200] if msg else ''}"
                    t_comp = None
            time_us = t_wp * 1e6
            bw = case.nbytes / t_wp / 1e9
            rec = {
                "kernel": name, "worlds": n, "device": dev_label, "time_us": time_us, "compile_s": module_compile[mod_name],
                "bytes": int(case.nbytes), "bandwidth_gbs": bw, "bandwidth_fraction": bw / peak, "peak_copy_gbs": peak,
                "torch_eager_us": t_eager * 1e6, "torch_compile_us": None if t_comp is None else t_comp * 1e6,
                "speedup": t_eager / t_wp, "launch_bound": bool(time_us <= LAUNCH_BOUND_US), "date": date, "versions": versions,
                "checked": True, "max_abs_err": max(errs.values()) if errs else 0.0, "checked_outputs": sorted(errs),
                "timing": method, "time_us_launch": None if t_plain is None else t_plain * 1e6, "first_launch_s": first_launch_s,
                "module": mod_name, "cold_cache": bool(cache_dir), "launch_dim": case.dim, "bytes_formula": case.formula,
                "torch_compile_s": comp_s, "torch_compile_error": comp_err, "notes": case.notes, "model": model.source,
                "speedup_vs_compile": None if t_comp is None else t_comp / t_wp, "torch_threads": args.torch_threads,
            }
            records.append(rec)
            write_line(f"{name:22s} N={n:6d}  warp {time_us:10.2f} µs  {bw:8.2f} GB/s ({100 * bw / peak:5.1f}% of copy)  "
                       f"torch {t_eager * 1e6:10.1f} µs  compile {_fmt(rec['torch_compile_us'], '10.1f', '      null')} µs  "
                       f"×{rec['speedup']:.2f}  check ok (max err {rec['max_abs_err']:.2e})", file=sys.stdout)
            bar.update(1)
        write_outputs(records, args.json, command)
    bar.close()
    print(f"wrote {args.json} (+ .md, .png)")
    return records


if __name__ == "__main__":
    main()
    sys.exit(0)
