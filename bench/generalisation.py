"""Issue 36's reports from eval reports: object generalisation, long-horizon sequences, multi-task distillation.

Each input is a ``hot_warp.eval`` report (``--json``) or a distillation run's ``eval.json``; a report's policy records
are its ``hot`` ones (a distillation's: ``student``, or ``teachers`` for a ``teacher`` label).

    python bench/generalisation.py objects s15.json=distill_rl s5.json=distill_rl5:5 sword.json=sword:sword --out OUT
    python bench/generalisation.py long-horizon gmp_student.json=student15 gmp_teacher.json=teacher --out OUT
    python bench/generalisation.py multitask T.json=teacher@train S.json=student@test N.json=naive@test --out OUT

``objects``: ``REPORT=POLICY[:TRAIN_OBJECTS]``, TRAIN_OBJECTS a count N (the first N of
``hot_warp.assets.split.TRAIN_OBJECTS``) or ``+``-joined names; without it the report's ``train_objects`` (which
``hot_warp.eval`` writes for a checkpoint). Writes ``OUT.json`` (records ``{"policy", "train_objects", "object",
"seen", "skill", "protocol", "sr", "clip_sr", "e_op", "e_or", "e_h", "episodes"}``), ``OUT.md`` (per protocol a row per
policy and object, skills as columns, then per policy the averages over its seen and its unseen objects; the paper's
"Multi-Object Distillation Performance Comparison" after them) and ``OUT.png`` (SR against the number of training
objects, seen and unseen, a line per protocol; skipped with a note without matplotlib).

``long-horizon``: ``REPORT=POLICY``, the reports' Grasp-Move-Place composite records (``hop synth --compositions
grasp-move-place``: the skill is the composition string) per object, beside the paper's "HOI Tracking Performance on
Long-Horizon Task" (bottle, box, hammer, sword, average; SR, E_op, E_or, E_h).

``multitask``: ``REPORT=ROLE@SPLIT`` (ROLE teacher, student or naive; SPLIT train or test clips), Grasp, Move, Place,
Rotate, beside the paper's "Multi-Task Distillation Performance Comparison". A multi-object report's records are
pooled over its objects, weighted by episodes.

A bad input is a one-line error naming the file and the field; exit status 2 and nothing written.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if REPO not in sys.path:
    sys.path.insert(0, REPO)

from bench.figures import save_png  # noqa: E402
from bench.tables import read_report  # noqa: E402
from hot_warp.assets.split import TRAIN_OBJECTS  # noqa: E402
from hot_warp.cli import UserError  # noqa: E402

PROTOCOLS = ("paper", "frame")
"""Protocols in table order."""
SKILLS = ("grasp", "move", "place", "rotate")
"""Skill columns, in the paper's order (only those present are shown)."""
COMPOSITION = "grasp-move-place"
"""The long-horizon table's composition (its records' skill)."""
LONG_OBJECTS = ("bottle", "box", "hammer", "sword")
"""The long-horizon table's objects."""
ROLES = ("teacher", "student", "naive")
"""The multi-task table's policies: per-skill teachers, the distilled student, naive multi-task PPO."""
SPLITS = ("train", "test")
FIELDS = ("skill", "method", "protocol", "sr", "e_op", "e_or", "e_h", "episodes")
"""What every record of an eval report must have."""
METRICS = ("sr", "clip_sr", "e_op", "e_or", "e_h", "episodes")

_PAPER_OBJECTS = """
policy: Pure Distill Policy (15 obj) | Distill&RL Policy (15 obj) | Distill&RL Policy (5 obj) | Sword Policy (1 obj)
Airplane        | 0.39 0.60 0.50 0.50 | 0.62 0.84 0.89 0.78 | 0.59 0.66 0.54 0.60 | 0.44 0.46 0.32 0.41
Ball            | 0.60 0.91 0.90 0.80 | 0.79 0.88 1.00 0.89 | 0.96 0.85 1.00 0.94 | 0.46 0.99 0.72 0.72
Basket          | 0.56 0.91 0.99 0.82 | 0.76 0.98 0.93 0.89 | 0.87 0.82 0.98 0.89 | 0.38 0.57 0.36 0.43
Book            | 0.14 0.59 0.41 0.38 | 0.51 0.83 0.74 0.70 | 0.33 0.53 0.61 0.49 | 0.15 0.45 0.30 0.30
Bottle          | 0.65 0.94 0.96 0.85 | 0.78 0.95 0.98 0.90 | 0.89 1.00 1.00 0.96 | 0.75 0.95 0.93 0.88
Bowl            | 0.38 0.78 0.74 0.63 | 0.76 0.79 0.80 0.78 | 0.62 0.76 0.62 0.67 | 0.22 0.56 0.11 0.30
Bowlround       | 0.64 0.88 0.84 0.78 | 0.86 0.89 0.85 0.87 | 0.84 0.91 0.85 0.86 | 0.38 0.43 0.08 0.30
Box             | 0.55 0.97 0.95 0.82 | 0.78 0.98 1.00 0.92 | 0.77 1.00 1.00 0.92 | 0.57 1.00 0.89 0.82
Eagle           | 0.28 0.67 0.42 0.46 | 0.45 0.51 0.73 0.56 | 0.46 0.67 0.52 0.55 | 0.28 0.53 0.27 0.36
Flower          | 0.22 0.62 0.53 0.46 | 0.44 0.65 0.66 0.59 | 0.35 0.56 0.49 0.46 | 0.26 0.58 0.38 0.41
Hammer          | 0.20 0.88 0.20 0.43 | 0.67 0.85 0.91 0.81 | 0.70 0.90 0.94 0.85 | 0.17 0.87 0.06 0.37
Hand            | 0.37 0.81 0.73 0.63 | 0.66 0.83 0.87 0.79 | 0.62 0.74 0.67 0.67 | 0.34 0.64 0.51 0.50
Headphones      | 0.53 0.93 0.89 0.78 | 0.71 0.97 0.94 0.87 | 0.68 0.87 0.84 0.80 | 0.64 0.86 0.75 0.75
Pencil          | 0.37 0.67 0.79 0.61 | 0.67 0.94 0.80 0.80 | 0.37 0.58 0.31 0.42 | 0.23 0.50 0.45 0.39
Pillow          | 0.11 0.52 0.44 0.35 | 0.30 0.61 0.67 0.53 | 0.14 0.45 0.43 0.34 | 0.09 0.42 0.50 0.34
Pizza           | 0.48 0.70 0.75 0.64 | 0.44 1.00 0.79 0.74 | 0.46 0.74 0.94 0.71 | 0.48 0.54 0.65 0.56
Spidermanfigure | 0.31 0.69 0.45 0.48 | 0.59 0.53 0.71 0.61 | 0.40 0.70 0.46 0.52 | 0.29 0.61 0.30 0.40
Stapler         | 0.37 0.78 0.80 0.65 | 0.62 0.86 0.78 0.75 | 0.60 0.72 0.76 0.70 | 0.41 0.72 0.71 0.61
Sterilite       | 0.46 0.91 0.84 0.74 | 0.73 0.88 0.95 0.85 | 0.79 0.94 0.81 0.85 | 0.35 0.65 0.15 0.38
Sword           | 0.71 0.96 0.94 0.87 | 0.68 1.00 0.98 0.88 | 0.76 0.98 1.00 0.91 | 0.79 0.99 0.88 0.88
Wineglass       | 0.65 0.74 0.82 0.74 | 0.90 0.89 0.84 0.87 | 0.80 0.71 0.78 0.77 | 0.70 0.80 0.79 0.76
Average         | 0.43 0.78 0.71 0.64 | 0.65 0.89 0.85 0.80 | 0.62 0.77 0.74 0.71 | 0.40 0.67 0.48 0.52
"""

_PAPER_LONG = """
Bottle  | 58.54 9.00 34.77 4.94
Box     | 84.21 5.69 34.45 4.69
Hammer  | 57.91 9.40 38.33 5.37
Sword   | 68.42 10.40 33.31 4.80
Average | 67.27 8.62 35.22 4.95
"""

_PAPER_MULTITASK = """
skill: grasp train | grasp test | move train | move test | place train | place test | rotate train | rotate test
Teacher          | 98.19 1.03 6.20 3.74 | 73.89 3.21 22.93 5.66 | 99.29 2.31 10.57 4.12 | 99.14 2.50 10.85 5.16 | 98.41 1.04 6.02 3.04 | 98.13 1.09 8.42 2.85 | 97.30 0.98 7.75 1.71 | 56.23 2.38 44.96 2.57
Student          | 97.88 0.86 4.85 3.06 | 79.72 2.50 20.76 4.81 | 98.25 1.97 10.45 4.43 | 97.71 2.27 10.68 3.95 | 97.29 1.15 7.39 3.03 | 97.32 1.04 8.67 2.66 | 83.76 1.49 11.23 2.28 | 45.44 2.42 56.61 2.71
Naive Multi-Task | 66.01 4.57 16.61 7.82 | 68.38 5.32 17.39 7.59 | 81.40 4.57 16.61 7.82 | 89.45 3.17 11.76 5.56 | 82.63 3.49 29.02 5.77 | 84.88 3.47 27.83 5.84 | 2.42 2.27 27.67 4.75 | 0.39 3.00 27.97 5.06
"""


def _rows(text: str) -> list[tuple[str, list[tuple[float, ...]]]]:
    """(name, [number groups]) of each ``name | a b c d | ...`` line (a ``key:`` header line skipped)."""
    out = []
    for line in text.strip().splitlines():
        if ":" in line.split("|")[0]:
            continue
        cells = [c.strip() for c in line.split("|")]
        out.append((cells[0], [tuple(float(x) for x in c.split()) for c in cells[1:]]))
    return out


PAPER_OBJECT_POLICIES = tuple(c.strip() for c in _PAPER_OBJECTS.strip().splitlines()[0].split(":", 1)[1].split("|"))
"""The paper's multi-object table's four policies, in its column order."""
PAPER_OBJECTS = {name: dict(zip(PAPER_OBJECT_POLICIES, groups)) for name, groups in _rows(_PAPER_OBJECTS)}
"""hot-hop-paper.tex "Multi-Object Distillation Performance Comparison": object (and ``Average``) -> policy ->
(Grasp, Move, Place, Avg) SR as fractions."""
PAPER_LONG_HORIZON = {name: groups[0] for name, groups in _rows(_PAPER_LONG)}
"""hot-hop-paper.tex "HOI Tracking Performance on Long-Horizon Task": object -> (SR [%], E_op [cm], E_or [deg], E_k [cm])."""
PAPER_MULTITASK = {name: {(s.split()[0], s.split()[1]): g for s, g in zip(_PAPER_MULTITASK.strip().splitlines()[0].split(":", 1)[1].split("|"), groups)}
                   for name, groups in _rows(_PAPER_MULTITASK)}
"""hot-hop-paper.tex "Multi-Task Distillation Performance Comparison": method -> (skill, split) -> (SR [%], E_op, E_or, E_h)."""
PAPER_ROLE = {"teacher": "Teacher", "student": "Student", "naive": "Naive Multi-Task"}
"""Our multi-task roles' rows of the paper."""
PROTOCOL_TITLES = {"paper": "Paper protocol (per-episode rules, hot_warp/protocol.py)",
                   "frame": "Frame protocol (ours: per-frame success, perturbed starts, a rollout ends at failure)"}


class InputError(Exception):
    """A bad input: the message names the file and the field."""


def _read(path: str) -> dict:
    try:
        report = read_report(path)
    except UserError as e:
        raise InputError(str(e)) from None
    if not isinstance(report.get("records"), list):
        raise InputError(f"{path}: records: missing (an eval report from before they existed: re-run hot_warp.eval)")
    for i, rec in enumerate(report["records"]):
        missing = [k for k in FIELDS if not isinstance(rec, dict) or k not in rec]
        if missing:
            raise InputError(f"{path}: records[{i}]: no {', '.join(repr(k) for k in missing)}")
        if not isinstance(rec["sr"], (int, float)) or not 0.0 <= rec["sr"] <= 1.0:
            raise InputError(f"{path}: records[{i}].sr: {rec['sr']!r} is not a fraction in [0, 1]")
    return report


def _policy_records(path: str, report: dict, role: str = "") -> list[dict]:
    """The report's policy records (``hot``; a distillation's ``student``, or ``teachers`` for ``role`` teacher), each
    with its object (a one-object report's ``object``)."""
    methods = {r["method"] for r in report["records"]}
    want = ("hot", "teachers") if role == "teacher" else ("hot", "student")
    method = next((m for m in want if m in methods), None)
    if method is None:
        raise InputError(f"{path}: records: no method {' or '.join(want)} (methods: {', '.join(sorted(methods)) or 'none'})")
    out = []
    for r in report["records"]:
        if r["method"] == method:
            obj = r.get("object") or report.get("object")
            if not obj or "+" in obj:
                raise InputError(f"{path}: object: a record of {r['skill']} names no object")
            out.append(dict(r, object=obj))
    return out


def _split_arg(arg: str, what: str) -> tuple[str, str]:
    path, _, label = arg.rpartition("=")
    if not path or not label:
        raise InputError(f"{arg}: expected REPORT={what}")
    return path, label


def _train_objects(path: str, report: dict, spec: str | None) -> list[str]:
    """The policy's training objects: ``spec`` (a count of the split's first training objects, or ``+``-joined names),
    else the report's ``train_objects``; both given must agree."""
    recorded = report.get("train_objects")
    if spec is None:
        if not recorded:
            raise InputError(f"{path}: train_objects: not in the report; give REPORT=POLICY:TRAIN_OBJECTS")
        return list(recorded)
    if spec.isdigit():
        n = int(spec)
        if not 1 <= n <= len(TRAIN_OBJECTS):
            raise InputError(f"{path}: train_objects: {n} is not a count of 1..{len(TRAIN_OBJECTS)} training objects")
        objects = list(TRAIN_OBJECTS[:n])
    else:
        objects = [o for o in spec.split("+") if o]
    if recorded and sorted(recorded) != sorted(objects):
        raise InputError(f"{path}: train_objects: the report's {'+'.join(recorded)}, not {'+'.join(objects)}")
    return objects


def _metrics(r: dict) -> dict:
    return {k: r.get(k) for k in METRICS}


def object_records(sources: list[str]) -> list[dict]:
    """The generalisation records of ``REPORT=POLICY[:TRAIN_OBJECTS]`` sources (repeats of a policy, object, skill
    and protocol keep the first)."""
    out, seen = [], set()
    for arg in sources:
        path, label = _split_arg(arg, "POLICY[:TRAIN_OBJECTS]")
        policy, _, spec = label.partition(":")
        report = _read(path)
        train = _train_objects(path, report, spec or None)
        for r in _policy_records(path, report):
            key = (policy, r["object"], r["skill"], r["protocol"])
            if key in seen:
                continue
            seen.add(key)
            out.append({"policy": policy, "train_objects": train, "object": r["object"], "seen": r["object"] in train,
                        "skill": r["skill"], "protocol": r["protocol"], **_metrics(r)})
    return out


def _mean(xs: list[float]) -> float | None:
    return sum(xs) / len(xs) if xs else None


def object_summary(records: list[dict], protocol: str) -> dict:
    """Per policy: per object its SR per skill and ``avg`` (the mean over its skills), and under ``seen`` / ``unseen``
    the mean over those objects of each skill's SR and of ``avg`` (None where no object of that kind has it)."""
    out: dict = {}
    for r in records:
        if r["protocol"] != protocol:
            continue
        p = out.setdefault(r["policy"], {"train_objects": r["train_objects"], "objects": {}})
        p["objects"].setdefault(r["object"], {"seen": r["seen"], "sr": {}})["sr"][r["skill"]] = r["sr"]
    for p in out.values():
        for o in p["objects"].values():
            o["avg"] = _mean(list(o["sr"].values()))
        for kind, flag in (("seen", True), ("unseen", False)):
            objs = [o for o in p["objects"].values() if o["seen"] is flag]
            skills = sorted({s for o in objs for s in o["sr"]})
            p[kind] = {"objects": len(objs), "sr": {s: _mean([o["sr"][s] for o in objs if s in o["sr"]]) for s in skills},
                       "avg": _mean([o["avg"] for o in objs])}
    return out


def _skills(records: list[dict], order=SKILLS) -> list[str]:
    present = {r["skill"] for r in records}
    return [s for s in order if s in present] + sorted(present - set(order))


def _f(x, pct=False) -> str:
    if x is None:
        return "–"
    return f"{100 * x:.1f}%" if pct else f"{x:.2f}"


def objects_markdown(table: dict) -> str:
    recs = table["records"]
    skills = _skills(recs)
    lines = ["# Object generalisation (issue 36)", "", f"date: {table['date']}", f"command: `{table['command']}`", ""]
    head = "| policy | train objects | object | seen | " + " | ".join(skills) + " | avg |"
    rule = "|---|---|---|---|" + "---|" * (len(skills) + 1)
    for protocol in PROTOCOLS:
        summary = object_summary(recs, protocol)
        if not summary:
            continue
        lines += [f"## {PROTOCOL_TITLES[protocol]}", "", "SR (fraction of episodes, as the paper's table) per policy and object:", "", head, rule]
        for policy, p in summary.items():
            n = len(p["train_objects"])
            for obj, o in p["objects"].items():
                lines.append(f"| {policy} | {n} | {obj} | {'yes' if o['seen'] else 'no'} | "
                             + " | ".join(_f(o["sr"].get(s)) for s in skills) + f" | {_f(o['avg'])} |")
        lines += ["", "Per policy, the mean over its seen and over its unseen objects:", "",
                  "| policy | train objects | objects | count | " + " | ".join(skills) + " | avg |", rule]
        for policy, p in summary.items():
            for kind in ("seen", "unseen"):
                k = p[kind]
                lines.append(f"| {policy} | {len(p['train_objects'])} | {kind} | {k['objects']} | "
                             + " | ".join(_f(k["sr"].get(s)) for s in skills) + f" | {_f(k['avg'])} |")
        lines.append("")
    lines += ["## The paper's \"Multi-Object Distillation Performance Comparison\" (hot-hop-paper.tex)", "",
              "Its own objects (GRAB's; which 15 its policies trained on is not stated); SR per skill and its average.", "",
              "| object | " + " | ".join(f"{p}: grasp | move | place | avg" for p in PAPER_OBJECT_POLICIES) + " |",
              "|---|" + "---|" * (4 * len(PAPER_OBJECT_POLICIES))]
    for name, by in PAPER_OBJECTS.items():
        lines.append(f"| {name} | " + " | ".join(" | ".join(f"{x:.2f}" for x in by[p]) for p in PAPER_OBJECT_POLICIES) + " |")
    lines += ["", "Ours: avg is the mean of an object's skills; a seen/unseen row averages each column over the objects "
              "that have it. seen: the object is among the policy's training objects (hot_warp/assets/split.py). "
              f"Plot: {table['plot']}", ""]
    return "\n".join(lines)


def plot_objects(records: list[dict], png: str) -> str:
    """SR against the number of training objects (the mean of the objects' averages, per N over its policies), seen
    solid and unseen dashed, a colour per protocol; a one-line note of what was done."""
    try:
        import matplotlib  # noqa: PLC0415  (matplotlib: optional, the dev extra)

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # noqa: PLC0415  (matplotlib: optional, the dev extra)
    except ImportError:
        return "matplotlib is not installed: no plot written."
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for color, protocol in zip(("C0", "C1"), PROTOCOLS):
        summary = object_summary(records, protocol)
        for kind, style in (("seen", "-o"), ("unseen", "--s")):
            by_n: dict[int, list[float]] = {}
            for p in summary.values():
                if p[kind]["avg"] is not None:
                    by_n.setdefault(len(p["train_objects"]), []).append(p[kind]["avg"])
            if by_n:
                xs = sorted(by_n)
                ax.plot(xs, [_mean(by_n[x]) for x in xs], style, color=color, label=f"{protocol}, {kind}")
    ax.set_xlabel("training objects")
    ax.set_ylabel("SR (mean over objects)")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_png(fig, png, dpi=120)
    plt.close(fig)
    return f"`{os.path.basename(png)}` (SR against the number of training objects; seen solid, unseen dashed)."


def long_records(sources: list[str]) -> list[dict]:
    """The Grasp-Move-Place records of ``REPORT=POLICY`` sources, per policy, object and protocol."""
    out, seen = [], set()
    for arg in sources:
        path, policy = _split_arg(arg, "POLICY")
        recs = [r for r in _policy_records(path, _read(path)) if r["skill"] == COMPOSITION]
        if not recs:
            raise InputError(f"{path}: records: no {COMPOSITION} record (hop synth --compositions {COMPOSITION} clips)")
        for r in recs:
            key = (policy, r["object"], r["protocol"])
            if key not in seen:
                seen.add(key)
                out.append({"policy": policy, "object": r["object"], "skill": COMPOSITION, "protocol": r["protocol"], **_metrics(r)})
    return out


def _cells(v) -> str:
    return " | ".join("–" for _ in range(4)) if v is None else f"{v[0]:.2f}% | {v[1]:.2f} | {v[2]:.2f} | {v[3]:.2f}"


def _ours(r: dict | None):
    return None if r is None else (100.0 * r["sr"], r["e_op"], r["e_or"], r["e_h"])


def _avg(vals: list) -> tuple | None:
    return tuple(sum(v[i] for v in vals) / len(vals) for i in range(4)) if vals and None not in vals else None


def long_markdown(table: dict) -> str:
    recs = table["records"]
    objects = [o for o in LONG_OBJECTS if any(r["object"] == o for r in recs)]
    objects += sorted({r["object"] for r in recs} - set(objects))
    lines = ["# Long-horizon Grasp-Move-Place (issue 36)", "", f"date: {table['date']}", f"command: `{table['command']}`", ""]
    for protocol in PROTOCOLS:
        mine = [r for r in recs if r["protocol"] == protocol]
        if not mine:
            continue
        lines += [f"## {PROTOCOL_TITLES[protocol]}", "", "| object | method | SR | E_op [cm] | E_or [deg] | E_h [cm] | episodes |",
                  "|---|---|---|---|---|---|---|"]
        policies = list(dict.fromkeys(r["policy"] for r in mine))
        for obj in objects + ["Average"]:
            paper = PAPER_LONG_HORIZON.get(obj.capitalize())
            if paper:
                lines.append(f"| {obj} | paper: HOT | {_cells(paper)} | |")
            for policy in policies:
                if obj == "Average":  # over the paper's four objects, where the policy has all of them
                    by = {r["object"]: r for r in mine if r["policy"] == policy}
                    v = _avg([_ours(by.get(o)) for o in LONG_OBJECTS])
                    lines.append(f"| Average | {policy} | {_cells(v)} | |")
                    continue
                r = next((r for r in mine if r["policy"] == policy and r["object"] == obj), None)
                if r is not None:
                    lines.append(f"| {obj} | {policy} | {_cells(_ours(r))} | {r['episodes']} |")
        lines.append("")
    lines += ["SR in %, errors in cm and degrees (the paper's E_k is the hand error, E_h here). Average: over bottle, box, "
              "hammer and sword, where a policy has all four. Paper rows: hot-hop-paper.tex, \"HOI Tracking Performance "
              "on Long-Horizon Task\".", ""]
    return "\n".join(lines)


def multitask_records(sources: list[str]) -> list[dict]:
    """The records of ``REPORT=ROLE@SPLIT`` sources per role, split, skill and protocol: a multi-object report's
    pooled over its objects (weighted by episodes); repeats keep the first."""
    out, seen = [], set()
    for arg in sources:
        path, label = _split_arg(arg, "ROLE@SPLIT")
        role, _, split = label.partition("@")
        if role not in ROLES or split not in SPLITS:
            raise InputError(f"{path}: label {label!r}: ROLE@SPLIT with ROLE one of {', '.join(ROLES)} and SPLIT one of {', '.join(SPLITS)}")
        groups: dict = {}
        for r in _policy_records(path, _read(path), role):
            groups.setdefault((r["skill"], r["protocol"]), []).append(r)
        for (skill, protocol), rs in groups.items():
            key = (role, split, skill, protocol)
            if key in seen:
                continue
            seen.add(key)
            w = [max(int(r["episodes"]), 1) for r in rs]

            def pooled(k, rs=rs, w=w):
                vals = [r.get(k) for r in rs]
                return None if None in vals else sum(v * x for v, x in zip(vals, w)) / sum(w)

            out.append({"role": role, "split": split, "skill": skill, "protocol": protocol, "objects": sorted({r["object"] for r in rs}),
                        **{k: pooled(k) for k in METRICS if k != "episodes"}, "episodes": sum(int(r["episodes"]) for r in rs)})
    return out


def multitask_markdown(table: dict) -> str:
    recs = table["records"]
    skills = list(SKILLS)  # the paper's four, present or not
    lines = ["# Multi-task distillation (issue 36)", "", f"date: {table['date']}", f"command: `{table['command']}`", ""]
    head = "| method | " + " | ".join(f"{s} {sp} SR | E_op | E_or | E_h" for s in skills for sp in SPLITS) + " |"
    rule = "|---|" + "---|" * (8 * len(skills))
    for protocol in PROTOCOLS:
        mine = {(r["role"], r["split"], r["skill"]): r for r in recs if r["protocol"] == protocol}
        if not mine:
            continue
        lines += [f"## {PROTOCOL_TITLES[protocol]}", "", head, rule]
        for role in ROLES:
            paper = PAPER_MULTITASK[PAPER_ROLE[role]]
            lines.append(f"| paper: {PAPER_ROLE[role]} | " + " | ".join(_cells(paper.get((s, sp))) for s in skills for sp in SPLITS) + " |")
        for role in ROLES:
            if any(k[0] == role for k in mine):
                lines.append(f"| {role} | " + " | ".join(_cells(_ours(mine.get((role, sp, s)))) for s in skills for sp in SPLITS) + " |")
        lines.append("")
    lines += ["SR in %, errors in cm and degrees; train/test: the policies evaluated on training and on test clips. Paper "
              "rows: hot-hop-paper.tex, \"Multi-Task Distillation Performance Comparison\".", ""]
    return "\n".join(lines)


def _write(out: str, table: dict, md: str) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with open(out + ".json", "w") as f:
        json.dump(table, f, indent=1)
        f.write("\n")
    with open(out + ".md", "w") as f:
        f.write(md)
    print(md)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("table", choices=("objects", "long-horizon", "multitask"), help="which report")
    p.add_argument("reports", nargs="+", help="eval report JSONs with their labels (see the module docstring)")
    p.add_argument("--out", required=True, help="output path without extension (OUT.json, OUT.md; objects: OUT.png)")
    args = p.parse_args(argv)
    command = "python bench/generalisation.py " + " ".join(sys.argv[1:] if argv is None else argv)
    head = {"date": time.strftime("%Y-%m-%d"), "command": command, "sources": [a.rpartition("=")[0] for a in args.reports]}
    try:
        if args.table == "objects":
            table = dict(head, records=object_records(args.reports))
        elif args.table == "long-horizon":
            table = dict(head, records=long_records(args.reports))
        else:
            table = dict(head, records=multitask_records(args.reports))
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.table == "objects":
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        table["plot"] = plot_objects(table["records"], args.out + ".png")
        _write(args.out, table, objects_markdown(table))
    elif args.table == "long-horizon":
        _write(args.out, table, long_markdown(table))
    else:
        _write(args.out, table, multitask_markdown(table))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
