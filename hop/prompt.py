"""The language-model planner loop: the planner prompt, a user-configured model command, the reply -> clips.

:func:`build_prompt` writes what the paper's LLM planner is given (appendix "LLM-based Trajectory Planning"):
the scene (z-up world in metres, the table top at z = 0, 60 fps clips, xyzw quaternions, the hand's wrist
frame), the object with its size and resting start pose (from the asset library), the task, the grasp
candidates (ids into the grasp set with their wrist poses for the object where it rests and a short
description), the keyframe JSON schema (``hop/keyframe_schema.json``) with the rules :mod:`.keyframes` enforces,
and a worked example that passes them. The model must pick one candidate and put its grasp keypoint at that
candidate's wrist pose.

A model endpoint is any shell command that reads the prompt on stdin and writes the reply on stdout
(:func:`run_client`), e.g. ``--client "llm -m gpt-4o"`` or a script around a local server. :func:`parse_reply`
takes the JSON object out of the reply (bare, or in a fenced code block), :func:`plan_loop` sends the reply
through ``attempt`` (for the CLI: :func:`~hot_warp.hop.keyframes.plan_dataset` and :func:`check_scene`, the path
of ``hop keyframes``) and, with retries left, asks again with the rejection appended.
"""

from __future__ import annotations

import json
import math
import re
import subprocess

import numpy as np

from hot_warp.rotations import pose_mul, quat_angle, quat_normalize, quat_rotate

from .keyframes import DEFAULT_SAMPLES_PER_KEYPOINT, QUAT_NORM_TOL, SUPPORT_TOL, PlanError, load_schema
from .skills import GraspPose, SkillConfig, hand_geometry

SCENE_TOL = 0.01
"""The grasp keypoint may take the object this far (horizontally) from where it rests [m]."""
SCENE_ANGLE_TOL = math.radians(10.0)
"""... and turned by at most this [rad]."""
DEFAULT_MAX_GRASPS = 8
EXAMPLE_MOVE = (0.0, 0.15, 0.0)
"""The worked example moves the object by this [m]."""


class ClientError(ValueError):
    """The model command failed (exit code, timeout, no output)."""


def _fmt(v, digits: int = 4) -> str:
    return "[" + ", ".join(f"{float(x):.{digits}f}" for x in np.asarray(v).reshape(-1)) + "]"


def start_pose(obj, xy=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """The object's start pose: its asset's rest orientation (``rest_orientation``, else identity) at table
    position ``xy`` [m], its lowest collider point on the table: (pos [3], quat [4])."""
    q = quat_normalize(np.asarray(obj.meta.get("rest_orientation", (0.0, 0.0, 0.0, 1.0)), dtype=np.float64))
    z = -float(obj.lowest_z(np.zeros((1, 3)), q[None])[0])
    return np.array([float(xy[0]), float(xy[1]), z]), q


def _direction(v) -> str:
    v = np.asarray(v, dtype=np.float64)
    v = v / max(np.linalg.norm(v), 1e-12)
    if v[2] > 0.7:
        return "from above"
    if v[2] < -0.7:
        return "from below"
    axis = int(np.argmax(np.abs(v[:2])))
    side = f"{'+' if v[axis] > 0 else '-'}{'xy'[axis]}"
    tilt = " and above" if v[2] > 0.3 else (" and below" if v[2] < -0.3 else "")
    return f"from the {side} side{tilt}"


def _facing(v) -> str:
    v = np.asarray(v, dtype=np.float64)
    axis = int(np.argmax(np.abs(v)))
    return f"{'+' if v[axis] > 0 else '-'}{'xyz'[axis]}"


def grasp_candidates(grasps, spec, obj, obj_pos, obj_quat, max_count: int = DEFAULT_MAX_GRASPS, cfg: SkillConfig | None = None) -> list[dict]:
    """The grasps of a set the planner may choose, for the object at (``obj_pos``, ``obj_quat``).

    Held grasps (all, when none is held) whose hand stays above the table (every keypoint at z >=
    ``cfg.ground_margin``), best force-closure residual first, at most ``max_count``.

    Returns:
        One dict per candidate: ``id`` (index into the grasp set: the plan's ``grasp_candidate``), ``wrist_pos``
        [3], ``wrist_quat`` [4] (world, for the object at the given pose), ``approach``, ``palm`` (the palm normal's
        main direction), ``fingers`` (fingertips within the contact threshold), ``lowest_hand_z`` [m], ``held``.
    """
    cfg = cfg or SkillConfig()
    hg = hand_geometry(spec)
    pool = np.flatnonzero(grasps.held) if grasps.held.any() else np.arange(len(grasps))
    pool = pool[np.argsort(np.asarray(grasps.fc_residual)[pool], kind="stable")]
    centre = pose_mul(obj_pos, obj_quat, obj.center, np.array([0.0, 0.0, 0.0, 1.0]))[0]
    out = []
    for i in pool:
        g = GraspPose.from_set(grasps, int(i))
        wp, wq = g.wrist_in_world(obj_pos, obj_quat)
        bp, br = hg.bodies(wp[None], wq[None], g.q[None])
        lowest = float(hg.keypoints(bp, br)[..., 2].min())
        if lowest < cfg.ground_margin:
            continue
        touching = hg.contacts(bp, br, obj, np.asarray(obj_pos)[None], np.asarray(obj_quat)[None], cfg.contact_threshold)[0]
        out.append({"id": int(i), "wrist_pos": wp, "wrist_quat": wq, "approach": _direction(wp - centre),
                    "palm": _facing(quat_rotate(wq, np.array([0.0, 0.0, -1.0]))),
                    "fingers": [t for t, c in zip(spec.fingertips, touching, strict=True) if c], "lowest_hand_z": lowest,
                    "held": bool(grasps.held[i])})
        if len(out) >= max_count:
            break
    return out


def example_plan(candidate: dict, obj_name: str, centre, move=EXAMPLE_MOVE) -> dict:
    """A plan that takes ``candidate`` and moves the object by ``move`` [m], releasing it on the table (the
    wrist keeps the grasp's orientation and returns to the grasp's height)."""
    wg = np.asarray(candidate["wrist_pos"], dtype=np.float64)
    q = [round(float(v), 6) for v in candidate["wrist_quat"]]
    away = wg - np.asarray(centre, dtype=np.float64)
    away = away / max(np.linalg.norm(away), 1e-9)
    d = np.asarray(move, dtype=np.float64)
    up = np.array([0.0, 0.0, 0.1])
    points = [("start", wg + 0.12 * away + 0.5 * up), ("approach", wg + 0.05 * away), ("grasp", wg), ("lift", wg + up),
              ("transport", wg + d + up), ("release", wg + d), ("retreat", wg + d + 0.05 * away + 0.3 * up), ("end", wg + d + 0.12 * away + 0.5 * up)]
    return {"task": f"move the {obj_name} {100 * np.linalg.norm(d):.0f} cm along {_facing(d)}", "object": obj_name, "grasp_candidate": candidate["id"],
            "grasp_index": 3, "release_index": 6, "samples_per_keypoint": DEFAULT_SAMPLES_PER_KEYPOINT,
            "keypoints": [{"index": k + 1, "position": [round(float(v), 4) for v in p], "quaternion": q, "action": a} for k, (a, p) in enumerate(points)]}


def build_prompt(task: str, spec, obj, grasps, object_xy=(0.0, 0.0), max_grasps: int = DEFAULT_MAX_GRASPS) -> str:
    """The planner prompt (see the module docstring).

    Args:
        task: the instruction, free text.
        spec: the hand.
        obj: :class:`~hot_warp.hop.skills.ObjectModel`.
        grasps: the grasp set whose indices the plan's ``grasp_candidate`` uses.
        object_xy: where the object rests on the table [m].
        max_grasps: most candidates listed.

    Raises:
        ValueError: no grasp of the set keeps the hand above the table with the object at its start pose.
    """
    pos, quat = start_pose(obj, object_xy)
    cands = grasp_candidates(grasps, spec, obj, pos, quat, max_grasps)
    if not cands:
        raise ValueError(f"none of the {len(grasps)} grasps keeps the hand above the table with the {obj.name} at its start pose")
    lo_local, hi_local = obj.vertices.min(axis=0), obj.vertices.max(axis=0)
    world = pose_mul(pos, quat, obj.vertices, np.array([0.0, 0.0, 0.0, 1.0]))[0]
    lo, hi = world.min(axis=0), world.max(axis=0)
    centre = pose_mul(pos, quat, obj.center, np.array([0.0, 0.0, 0.0, 1.0]))[0]
    size = " x ".join(f"{100 * v:.1f}" for v in hi_local - lo_local)
    lines = [
        "You plan the wrist motion of a robot hand that manipulates one object on a table. Reply with one JSON object: sparse "
        "wrist keyframes that a program interpolates (cubic Bezier positions, SLERP orientations) into a 60 fps trajectory.",
        "",
        f"TASK: {task}",
        "",
        "SCENE",
        "- World frame: z up, x and y horizontal, lengths in metres. The table top is the plane z = 0: no part of the hand or the "
        "object may go below it.",
        "- Rotations are unit quaternions [x, y, z, w] (scalar last) taking the wrist frame to the world. If you think in Euler "
        "angles, convert intrinsic X-Y-Z angles (a, b, c) to q = qx(a) * qy(b) * qz(c).",
        f"- Hand: '{spec.name}' ({spec.num_finger_dofs} finger joints, fingertips {', '.join(spec.fingertips)}). Wrist frame: x points "
        "towards the fingers, y towards the thumb, z out of the back of the hand (the palm faces -z). The identity [0, 0, 0, 1] "
        "puts the palm down with the fingers along +x. Positions in the plan are the wrist's.",
        f"- Object: '{obj.name}', {size} cm along its own x, y, z axes, {obj.mass:.3f} kg. It rests on the table at position "
        f"{_fmt(pos)} with orientation {_fmt(quat)}; there it occupies x in [{lo[0]:.3f}, {hi[0]:.3f}], y in [{lo[1]:.3f}, {hi[1]:.3f}], "
        f"z in [{lo[2]:.3f}, {hi[2]:.3f}] m (centre {_fmt(centre, 3)}).",
        "",
        "GRASP CANDIDATES (choose exactly one; its id is grasp_candidate; the wrist pose is for the object where it rests now)",
    ]
    for c in cands:
        fingers = ", ".join(c["fingers"]) or "none within 6 mm"
        lines.append(f"- id {c['id']}: wrist position {_fmt(c['wrist_pos'])}, quaternion {_fmt(c['wrist_quat'])}; approach {c['approach']}, "
                     f"palm facing {c['palm']}; fingertips on the object: {fingers}; lowest hand point z = {c['lowest_hand_z']:.3f} m")
    spk = DEFAULT_SAMPLES_PER_KEYPOINT
    lines += [
        "",
        "RULES (a plan that breaks one is rejected with the field it breaks)",
        "- keypoints: at least 2, each with a unique integer 'index' (the order of the motion), 'position' [x, y, z] of the wrist, "
        f"'quaternion' [x, y, z, w] of norm 1 (within {QUAT_NORM_TOL}), and an 'action' from the schema's list; the first should be "
        "'start' and the last 'end'.",
        "- grasp_index is the index of the keypoint whose action is 'grasp', release_index that of the keypoint whose action is "
        "'release', and grasp_index < release_index. These two split the motion into start->grasp, grasp->release and "
        "release->end, each interpolated on its own.",
        f"- grasp_candidate is one of the ids above. Put the grasp keypoint exactly at that candidate's wrist position and quaternion: "
        f"the hand closes there on the object where it rests (a grasp keypoint more than {100 * SCENE_TOL:.0f} cm or "
        f"{math.degrees(SCENE_ANGLE_TOL):.0f} degrees off is rejected).",
        "- The fingers are open at the start, close over the second half of the approach to the grasp, hold until the release "
        "and open over the first half of the retreat. Between grasp and release the object moves rigidly with the wrist; after "
        "the release it stays where it was let go.",
        f"- The object must rest on the table before the grasp and after the release (its lowest point within {1000 * SUPPORT_TOL:.0f} mm of "
        "z = 0) and must not pass through the table while held. Releasing with the wrist at the grasp's height and "
        "orientation puts the object down at the height it started at.",
        f"- samples_per_keypoint frames lie between consecutive keypoints (default {spk}, i.e. {spk / 60:.2f} s at 60 fps). Keep the motion "
        "smooth: consecutive keypoints at most about 10 cm and 45 degrees apart, the wrist at least 5 cm above the table "
        "except near the grasp and the release, and the approach coming from the candidate's approach side.",
        f"- object, if given, is '{obj.name}'.",
        "",
        "JSON SCHEMA (draft 2020-12)",
        json.dumps(load_schema(), indent=1),
        "",
        "EXAMPLE (for a different task, with candidate id {}):".format(cands[0]["id"]),
        json.dumps(example_plan(cands[0], obj.name, centre), indent=1),
        "",
        "Reply with the JSON object for the TASK only, no other text.",
    ]
    return "\n".join(lines) + "\n"


def parse_reply(text: str) -> dict:
    """The keyframe plan in a model's reply: the first fenced code block if there is one, else the whole reply,
    else the text from its first ``{`` to its last ``}``.

    Raises:
        PlanError: ``reply: ...`` when no JSON object can be read.
    """
    fence = re.search(r"```[A-Za-z]*[ \t]*\n(.*?)```", text, re.S)
    if fence:
        body = fence.group(1).strip()
    elif "{" in text and "}" in text[text.index("{"):]:
        body = text.strip()
        try:
            json.loads(body)
        except json.JSONDecodeError:
            body = text[text.index("{") : text.rindex("}") + 1]
    else:
        raise PlanError("reply: no JSON object found (expected one keyframe plan)")
    try:
        value = json.loads(body)
    except json.JSONDecodeError as e:
        raise PlanError(f"reply: invalid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
    if not isinstance(value, dict):
        raise PlanError(f"reply: expected a JSON object, got a JSON {type(value).__name__}")
    return value


def check_scene(plan: dict, clip: dict, obj_pos, obj_quat) -> None:
    """Raise :class:`PlanError` naming the grasp keypoint when the plan takes the object away from where it rests
    (more than :data:`SCENE_TOL` horizontally or :data:`SCENE_ANGLE_TOL`; the height is the table check's)."""
    g = clip["meta"]["grasp_frame"]
    p = np.asarray(clip["obj_pos"][g], dtype=np.float64)
    q = np.asarray(clip["obj_quat"][g], dtype=np.float64)
    off = float(np.linalg.norm(p[:2] - np.asarray(obj_pos)[:2]))
    ang = float(quat_angle(q, obj_quat))
    if off > SCENE_TOL or ang > SCENE_ANGLE_TOL:
        i = next(i for i, k in enumerate(plan["keypoints"]) if k["index"] == plan["grasp_index"])
        field = "position" if off > SCENE_TOL else "quaternion"
        raise PlanError(f"keypoints[{i}].{field}: the grasp takes the object at {_fmt(p, 3)} turned {math.degrees(ang):.0f} degrees, but it rests at "
                        f"{_fmt(obj_pos, 3)} ({100 * off:.1f} cm away): put the grasp keypoint at candidate {plan['grasp_candidate']}'s wrist pose")


def run_client(command: str, prompt: str, timeout: float = 600.0) -> str:
    """Run a model command: ``command`` (a shell command line) gets ``prompt`` on stdin; its stdout is the reply.

    Raises:
        ClientError: the command fails to start, exits non-zero, runs past ``timeout`` [s] or writes nothing.
    """
    try:
        proc = subprocess.run(command, shell=True, input=prompt, capture_output=True, text=True, timeout=timeout, check=False)
    except subprocess.TimeoutExpired:
        raise ClientError(f"'{command}' wrote no reply within {timeout:g} s") from None
    except OSError as e:
        raise ClientError(f"'{command}' could not run: {e}") from None
    if proc.returncode != 0:
        last = [s for s in proc.stderr.strip().splitlines() if s.strip()]
        raise ClientError(f"'{command}' exited with code {proc.returncode}{': ' + last[-1].strip() if last else ''}")
    if not proc.stdout.strip():
        raise ClientError(f"'{command}' wrote no reply")
    return proc.stdout


def feedback(reply: str, error: Exception) -> str:
    """What is appended to the prompt after a rejected reply."""
    return (f"\nYOUR PREVIOUS REPLY WAS REJECTED\nReply:\n{reply.strip()}\nError: {error}\n"
            "Reply again with the corrected JSON object only.\n")


def plan_loop(prompt: str, ask, attempt, retries: int = 0):
    """Ask for a plan until ``attempt`` accepts one.

    Args:
        prompt: the planner prompt.
        ask: ``ask(text) -> reply`` (e.g. :func:`run_client` bound to a command).
        attempt: ``attempt(plan) -> result``; raises :class:`PlanError` to reject the plan.
        retries: how many times to ask again (the rejection appended to the prompt) after a rejected reply.

    Returns:
        (plan, result, transcript: one ``{"prompt", "reply"[, "error"]}`` per call).

    Raises:
        PlanError: the last reply's rejection (``reply: `` prefixed to the field it names).
    """
    transcript = []
    text = prompt
    k = 0
    while True:
        reply = ask(text)
        transcript.append({"prompt": text, "reply": reply})
        try:
            plan = parse_reply(reply)
            return plan, attempt(plan), transcript
        except PlanError as e:
            transcript[-1]["error"] = str(e)
            if k == retries:
                msg = str(e)
                raise PlanError(msg if msg.startswith("reply") else f"reply: {msg}") from None
            text = prompt + feedback(reply, e)
            k += 1
