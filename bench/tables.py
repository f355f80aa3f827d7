"""The paper's result tables from eval reports: ours beside the paper's rows.

Each input is a ``hot_warp.eval`` report (``--json``; ``bench/gpu/teachers.sh`` and ``train.sh`` leave one per
teacher), optionally ``REPORT=LABEL``. Every table writes ``OUT.json`` (``{"table", "hand", "objects", "device",
"date", "command", "sources", "records": [...]}``, the paper tables also ``"paper"``: its caption and rows as
transcribed) and ``OUT.md``: per protocol (paper, then frame) a table in the paper's layout, the paper's rows first.
Our E_op under the frame protocol is the object centre's distance, under the paper protocol the paper's mean absolute
per-axis keypoint error (docs/metrics.md). SR in %, E_op and E_h in cm, E_or in degrees.

    python bench/tables.py meta-skills R1.json R2.json R3.json=skillmimic --out bench/results/table_meta_skills
    python bench/tables.py ablation-reward G.json P.json G2.json=no_contact P2.json=no_contact --out bench/results/ablation_reward
    python bench/tables.py ablation-model-data A.json=hot@10 B.json=no_local@100 C.json=no_aug@1000 --out bench/results/ablation_model_data
    python bench/tables.py ablation-ours A.json=residual B.json=absolute --skill move --out bench/results/ablation_ours
    python bench/tables.py hands mano.json shadow.json allegro.json --out bench/results/table_hands

``meta-skills`` (the paper's "HOI Tracking Performance on Meta Skills"): LABEL is a METHOD (``METHODS``): the report's
``hot`` records are then filed as METHOD (a SkillMimic- or DexGen-style baseline's own eval reports its policy as
``hot``), and its Open-Loop records are kept only where no earlier report gave them. Records repeated across reports
(same skill, method, protocol, object) keep the first. Records as the eval's (skill, method, protocol, sr, clip_sr,
e_op, e_or, e_h, episodes, under the paper protocol reference_sr); a row per method, four columns per skill (SR, E_op,
E_or, E_h), then the average over the skills present; under the paper protocol the clips' own reference last (a
perfect tracker's SR).

The other tables take each report's records of the skills they need (a report with none of them is refused) and
file them under the report's LABEL; records: skill, method, protocol, sr, clip_sr, e_op, e_or, e_h, episodes, label,
hand, object (and reference_sr under the paper protocol). One report per label and skill (and object).

``ablation-reward`` ("Ablation on Reward Design"; Grasp and Place; HOT records): LABEL one of ``full`` (the default:
HOT as trained), ``no_contact``, ``no_interact``, ``no_wrist``, ``no_object``, ``no_hand``: a run of
``hot_warp.train --reward-off TERM`` with TERM contact, interact, wrist (wp + wr), object (op + or), hand (p + r)
(``REWARD_ARMS``). A row per arm, four columns per skill; the paper has no average column.

``ablation-model-data`` ("Ablation on Model Design and Data Volume"; Grasp, Move, Place, SR only; HOT records):
LABEL required, ``ARM@CLIPS``: ARM ``hot`` (the teacher's setup), ``no_local`` (``--obs-mode world``: no
localisation) or ``no_aug`` (``--no-augmentation``), CLIPS the training clips per skill (``--max-clips CLIPS``; the
paper's 10, 100, 1000; any whole number > 0). A row per skill and the average over the skills shown, a column per
label.

``ablation-ours`` (the project's own choices, no paper rows; one skill, ``--skill`` or the one skill the reports
share): LABEL free-form (letters, digits, ``_ . + -``; default: the report's file name without ``.json``), e.g.
residual, absolute, hand_errors, squared_errors, wrist_obs, no_wrist_obs. A row per label and method: HOT and the
Open-Loop baselines of each report; SR, clip SR, E_op, E_or, E_h, episodes.

``hands`` ("Evaluation of Tracking Performance on Different Robotic Hands"; Grasp, Place, Move on the bottle; HOT
records): LABEL a hand (lower-case word; default: the report's ``hand``, which a label must match). A row per hand,
four columns per skill, then the average over the skills shown (the paper prints none; its rows' is computed).

A bad input (a missing or unreadable report, one without records or of other skills than the table needs, a label
outside the table's grammar, two reports for one label and skill) is one line ``error: FILE: FIELD ...``, exit 2,
and nothing is written.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from hot_warp.assets.atomic import atomic_write_text  # noqa: E402
from hot_warp.cli import UserError, run_cli  # noqa: E402

SKILLS = ("grasp", "place", "move", "rotate", "throw", "catch", "regrasp")
"""The meta-skill table's skills, in the paper's order."""

METHODS = ("open_loop_paper", "open_loop_squeezed", "skillmimic", "dexgen", "hot")
"""Methods in table order (ours); eval's Open-Loop names."""

OPEN_LOOPS = ("open_loop_paper", "open_loop_squeezed")
"""The eval's Open-Loop baselines."""

RECORD_KEYS = ("skill", "method", "protocol", "sr", "clip_sr", "e_op", "e_or", "e_h", "episodes")
"""An eval record's keys that the tables keep."""

_PAPER_ROWS = """
method         | grasp                     | place                    | move                     | rotate                    | throw                       | catch                      | regrasp
Open-Loop      | 34.22  6.05  27.26  2.50  | 91.45  1.93  22.78  1.99 | 82.04  4.33  24.88  4.84 | 0.00   1.31  72.62  0.99  | 9.22   20.20  91.64  2.56   | 27.88  13.04  89.30  1.51  | 0.00   21.89  71.84  1.31
SkillMimic     | 56.98  6.15  21.99  5.69  | 87.92  2.42  14.92  4.61 | 88.04  4.56  17.46  5.70 | 17.52  8.41  86.51  36.36 | 0.40   45.41  97.86  46.43  | 64.79  6.96   53.65  4.31  | 0.00   7.54   64.28  4.18
DexGen-var     | 4.77   7.81  13.15  5.83  | 78.98  3.00  19.91  4.44 | 78.73  8.06  28.63  5.10 | 0.00   2.23  72.50  2.83  | 0.62   41.19  90.00  44.72  | 35.94  12.13  85.61  4.35  | 0.00   10.47  58.29  4.92
HOT (Teacher)  | 85.97  3.80  11.76  4.32  | 94.33  1.24  9.88   3.14 | 98.87  2.01  9.83   4.50 | 56.23  2.38  44.96  2.57  | 91.94  15.04  35.27  8.34   | 83.59  3.34   45.00  2.67  | 81.92  1.56   14.05  2.90
"""

_PAPER_REWARD = """
arm         | grasp                    | place
no_contact  | 0.00   6.73  1.75  9.11  | 95.99  1.68  9.83   4.86
no_interact | 72.29  3.13  20.61 7.15  | 96.06  1.83  13.03  4.57
no_wrist    | 77.93  2.07  14.48 5.55  | 55.61  1.20  12.75  3.04
no_object   | 91.25  2.20  38.99 5.98  | 99.79  1.72  14.43  3.23
no_hand     | 74.70  2.96  20.32 4.73  | 98.02  1.72  8.85   3.35
full        | 94.44  2.10  10.27 3.63  | 98.18  1.04  9.05   2.65
"""

_PAPER_MODEL_DATA = """
skill | hot@10 | no_local@10 | no_aug@10 | hot@100 | no_local@100 | no_aug@100 | hot@1000 | no_local@1000 | no_aug@1000
grasp | 31.49  | 19.41       | 31.60     | 73.24   | 71.38        | 60.22      | 94.44    | 64.97         | 70.79
move  | 79.85  | 62.04       | 79.75     | 97.67   | 94.66        | 90.89      | 99.14    | 95.18         | 95.20
place | 84.73  | 28.12       | 84.99     | 100     | 92.29        | 100        | 98.18    | 100           | 99.63
avg   | 65.36  | 36.52       | 65.45     | 90.30   | 86.11        | 83.37      | 93.22    | 86.72         | 88.54
"""

_PAPER_HANDS = """
hand    | grasp                    | place                    | move
shadow  | 92.58  1.31  8.39   3.16 | 86.28  1.15  6.73   2.85 | 95.82  2.48  16.02  4.23
allegro | 84.80  2.01  19.50  6.60 | 78.78  1.66  13.72  5.23 | 89.78  3.44  23.78  6.43
mano    | 94.44  2.10  10.27  3.63 | 98.18  1.04  9.05   2.65 | 99.14  1.55  7.38   3.62
"""


def _parse_rows(text: str) -> dict:
    lines = [line.split("|") for line in text.strip().splitlines()]
    skills = [c.strip() for c in lines[0][1:]]
    return {row[0].strip(): {s: tuple(float(x) for x in c.split()) for s, c in zip(skills, row[1:])} for row in lines[1:]}


PAPER_META_SKILLS = _parse_rows(_PAPER_ROWS)
"""The paper's meta-skill table (hot-hop-paper.tex): per method and skill (SR [%], E_op [cm], E_or [deg], E_h [cm]); its
own averages are left out (recomputed over the skills shown)."""

PAPER_REWARD = _parse_rows(_PAPER_REWARD)
"""The paper's reward ablation, per arm (our label) and skill: (SR [%], E_op [cm], E_or [deg], E_h [cm])."""

PAPER_MODEL_DATA = _parse_rows(_PAPER_MODEL_DATA)
"""The paper's model/data ablation, per skill (and ``avg``, its Avg. row as printed) and label: (SR [%],)."""

PAPER_HANDS = _parse_rows(_PAPER_HANDS)
"""The paper's hands table, per hand and skill: (SR [%], E_op [cm], E_or [deg], E_h [cm])."""

CAPTIONS = {"meta-skills": "HOI Tracking Performance on Meta Skills", "ablation-reward": "Ablation on Reward Design",
            "ablation-model-data": "Ablation on Model Design and Data Volume",
            "hands": "Evaluation of Tracking Performance on Different Robotic Hands"}
"""Each paper table's caption in hot-hop-paper.tex."""

REWARD_ARMS = {"no_contact": ("w/o r_contact", "contact"), "no_interact": ("w/o r_interact", "interact"),
               "no_wrist": ("w/o r_wrist", "wrist"), "no_object": ("w/o r_object", "object"),
               "no_hand": ("w/o r_hand", "hand"), "full": ("HOT (full)", None)}
"""Reward-ablation labels in the paper's row order: (the paper's row, the ``hot_warp.train --reward-off`` argument)."""

MODEL_DATA_ARMS = {"hot": ("HOT", "the teacher's setup"), "no_local": ("HOT w/o LR", "--obs-mode world"),
                   "no_aug": ("HOT w/o DA", "--no-augmentation")}
"""Model/data-ablation arms in the paper's column order: (the paper's column, the ``hot_warp.train`` switch)."""

PROTOCOL_TITLES = {"paper": "Paper protocol (per-episode rules, hot_warp/protocol.py)",
                   "frame": "Frame protocol (ours: per-frame success, perturbed starts, a rollout ends at failure)"}

_NONE = "– | – | – | –"


def read_report(path: str) -> dict:
    """The eval report at ``path``, or a one-line error naming it."""
    try:
        with open(path) as f:
            report = json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        raise UserError(f"{path}: not a readable eval report ({e})") from None
    if not isinstance(report, dict) or "records" not in report:
        raise UserError(f"{path}: no 'records' (an eval report from before they existed: re-run hot_warp.eval)")
    return report


def _records(report: dict):
    """The report's records, copied; a paper record from before records carried ``reference_sr`` gets its method's."""
    for rec in report["records"]:
        rec = dict(rec)
        if rec["protocol"] == "paper" and "reference_sr" not in rec and rec.get("object") is None:
            row = report.get("methods", {}).get(rec["method"], {}).get("paper", {}).get("per_skill", {}).get(rec["skill"], {})
            if "reference_sr" in row:
                rec["reference_sr"] = row["reference_sr"]
        yield rec


def _source(arg: str) -> tuple[str, str | None]:
    path, _, method = arg.partition("=")
    if method and method not in METHODS:
        raise UserError(f"{arg}: method must be one of {', '.join(METHODS)}")
    return path, method or None


def load_records(sources: list[str]) -> tuple[list[dict], list[dict]]:
    """(records, reports): the merged records of the reports ``sources`` (``PATH`` or ``PATH=METHOD``)."""
    seen, records, reports = set(), [], []
    for arg in sources:
        path, method = _source(arg)
        report = read_report(path)
        reports.append(report)
        for rec in _records(report):
            if method is not None and rec["method"] == "hot":
                rec["method"] = method
            key = (rec["skill"], rec["method"], rec["protocol"], rec.get("object"))
            if key in seen:
                continue
            seen.add(key)
            records.append(rec)
    return records, reports


def _provenance(name: str, reports: list[dict], paths: list[str], command: str) -> dict:
    hands = sorted({r.get("hand", "?") for r in reports})
    objects = sorted({o for r in reports for o in (r.get("objects") or str(r.get("object", "?")).split("+"))})
    devices = sorted({r.get("device", "?") for r in reports})
    return {"table": name, "hand": "+".join(hands), "objects": objects, "device": "; ".join(devices),
            "date": time.strftime("%Y-%m-%d"), "command": command, "sources": paths}


def _fmt(x, digits: int = 2) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def _cells(values, sr_digits: int = 1) -> str:
    """``SR% | E_op | E_or | E_h`` of (SR [%], E_op, E_or, E_h); a None is shown as –."""
    sr, *errors = values
    return " | ".join([_fmt(sr, sr_digits) + ("%" if sr is not None else "")] + [_fmt(e) for e in errors])


def _mean(rows: list[tuple]) -> tuple:
    """The column means of ``rows`` (a column with a None: None)."""
    cols = zip(*rows)
    return tuple(None if any(v is None for v in c) else sum(c) / len(c) for c in cols)


def _values(rec: dict) -> tuple:
    return (100.0 * rec["sr"], rec["e_op"], rec["e_or"], rec["e_h"])


def _row(name: str, by_skill: dict, skills: list[str], average: bool = True, sr_digits: int = 1) -> str:
    """A markdown row: four cells per skill of ``by_skill`` (skill -> values), then the average over ``skills`` where
    every one has values."""
    vals = [by_skill.get(s) for s in skills]
    cells = [_cells(v, sr_digits) if v is not None else _NONE for v in vals]
    if average:
        cells.append(_cells(_mean(vals), sr_digits) if all(v is not None for v in vals) else _NONE)
    return f"| {name} | " + " | ".join(cells) + " |"


def _head(title: str, table: dict) -> list[str]:
    """The markdown title and provenance lines."""
    return [f"# {title} — {table['hand']} / {', '.join(table['objects'])}", "",
            f"device: {table['device']} · date: {table['date']}", f"command: `{table['command']}`", ""]


def _table_lines(protocol: str, columns: list[str]) -> list[str]:
    return [f"## {PROTOCOL_TITLES[protocol]}", "", "| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]


def _skill_columns(skills: list[str], average: bool) -> list[str]:
    cols = [f"{s} SR | E_op | E_or | E_h" for s in skills] + (["avg SR | E_op | E_or | E_h"] if average else [])
    return [c for col in cols for c in col.split(" | ")]


def markdown(table: dict) -> str:
    """The meta-skill table's markdown: per protocol, the paper's rows, then ours, over the skills present (paper order)."""
    recs = table["records"]
    skills = [s for s in SKILLS if any(r["skill"] == s for r in recs)]
    lines = _head("Meta-skill table", table)
    objects = sorted({r["object"] for r in recs if r.get("object") is not None})
    for protocol in ("paper", "frame"):
        # a report over several objects carries per-object records only: its rows are their mean over the objects
        mine = [r for r in recs if r["protocol"] == protocol and r.get("object") is None]
        mine += pool_objects([r for r in recs if r["protocol"] == protocol and r.get("object") is not None],
                             {(r["skill"], r["method"]) for r in mine})
        if not mine:
            continue
        lines += _table_lines(protocol, ["method"] + _skill_columns(skills, True))
        lines += [_row(f"paper: {name}", rows, skills) for name, rows in PAPER_META_SKILLS.items()]
        for m in METHODS:
            by_skill = {r["skill"]: _values(r) for r in mine if r["method"] == m}
            if by_skill:
                lines.append(_row(m, by_skill, skills))
        ref = {r["skill"]: (100.0 * r["reference_sr"], None, None, None) for r in mine if r.get("reference_sr") is not None}
        if ref:  # the clips' own reference under the rule: a perfect tracker's SR
            lines.append(_row("reference", ref, skills))
        lines.append("")
        if len(objects) > 1:
            lines += [f"Per object ({PROTOCOL_TITLES[protocol].split(' (')[0].lower()}):", "",
                      "| method | object | " + " | ".join(_skill_columns(skills, False)) + " |",
                      "|" + "---|" * (2 + 4 * len(skills))]
            for m in METHODS:
                for obj in objects:
                    by_skill = {r["skill"]: _values(r) for r in recs
                                if r["protocol"] == protocol and r["method"] == m and r.get("object") == obj}
                    if by_skill:
                        lines.append(_row(f"{m} | {obj}", by_skill, skills, average=False))
            lines.append("")
    lines += ["SR in %, E_op and E_h in cm, E_or in degrees. The average is over the skills shown (ours only where every "
              "skill has a record); a skill measured on several objects shows the mean over them, weighted by episodes "
              f"(per object below it). Paper rows: hot-hop-paper.tex, \"{CAPTIONS['meta-skills']}\".", ""]
    return "\n".join(lines)


def pool_objects(recs: list[dict], skip: set = frozenset()) -> list[dict]:
    """One record per (skill, method) of the per-object records ``recs``: SR, clip SR, errors and reference SR
    averaged over the objects weighted by episodes, episodes summed; pairs in ``skip`` (pooled already) left out."""
    groups: dict[tuple, list[dict]] = {}
    for r in recs:
        if (r["skill"], r["method"]) not in skip:
            groups.setdefault((r["skill"], r["method"]), []).append(r)
    out = []
    for (skill, method), rs in groups.items():
        n = sum(r["episodes"] for r in rs)
        rec = {"skill": skill, "method": method, "protocol": rs[0]["protocol"], "episodes": n, "object": None,
               "objects": sorted(r["object"] for r in rs)}
        for k in ("sr", "clip_sr", "e_op", "e_or", "e_h", "reference_sr"):
            vals = [r.get(k) for r in rs]
            rec[k] = None if any(v is None for v in vals) else sum(v * r["episodes"] for v, r in zip(vals, rs)) / n
        out.append(rec)
    return out


def build(sources: list[str], command: str) -> dict:
    """The meta-skill table of the eval reports ``sources``."""
    records, reports = load_records(sources)
    return _provenance("meta-skills", reports, [_source(a)[0] for a in sources], command) | {"records": records}


_FREE_LABEL = re.compile(r"[A-Za-z0-9_.+-]+")
_HAND_LABEL = re.compile(r"[a-z][a-z0-9_]*")
_MODEL_DATA_LABEL = re.compile(r"(" + "|".join(MODEL_DATA_ARMS) + r")@([1-9][0-9]*)")


def _labelled(arg: str) -> tuple[str, str | None]:
    path, eq, label = arg.partition("=")
    if eq and not label:
        raise UserError(f"{arg}: label: empty after '='")
    return path, label or None


def _reward_label(path: str, label: str | None, report: dict) -> str:
    label = label or "full"
    if label not in REWARD_ARMS:
        raise UserError(f"{path}={label}: label must be one of {', '.join(REWARD_ARMS)}")
    return label


def _model_data_label(path: str, label: str | None, report: dict) -> str:
    if label is None or not _MODEL_DATA_LABEL.fullmatch(label):
        raise UserError(f"{path}{'' if label is None else '=' + label}: label must be ARM@CLIPS, ARM one of "
                        f"{', '.join(MODEL_DATA_ARMS)} and CLIPS a whole number > 0 (e.g. {path}=hot@100)")
    return label


def _free_label(path: str, label: str | None, report: dict) -> str:
    label = label or os.path.basename(path).removesuffix(".json")
    if not _FREE_LABEL.fullmatch(label):
        raise UserError(f"{path}={label}: label must be letters, digits and _ . + - only")
    return label


def _hand_label(path: str, label: str | None, report: dict) -> str:
    hand = report.get("hand")
    if label is None:
        if not hand:
            raise UserError(f"{path}: hand: the report names none (give {path}=HAND)")
        return hand
    if not _HAND_LABEL.fullmatch(label):
        raise UserError(f"{path}={label}: label must be a hand's name (lower-case letters, digits, _)")
    if hand and hand != label:
        raise UserError(f"{path}: hand: the report's is {hand!r}, the label says {label!r}")
    return label


def load_labelled(sources: list[str], skills: tuple[str, ...], label_of, methods: tuple[str, ...] = ("hot",)):
    """(records, reports): the records of ``methods`` on ``skills`` of the reports ``sources`` (``PATH`` or
    ``PATH=LABEL``), each with its report's ``label`` (``label_of(path, label or None, report)``, which checks the
    table's grammar), ``hand`` and ``object``. A report with no such record, or a second report for a label, skill and
    object, is a :class:`UserError`."""
    records, reports, first = [], [], {}
    for i, arg in enumerate(sources):
        path, given = _labelled(arg)
        report = read_report(path)
        label = label_of(path, given, report)
        recs = [r for r in _records(report) if r["method"] in methods and r["skill"] in skills]
        if not recs:
            has = sorted({f"{r['method']} {r['skill']}" for r in report["records"]})
            raise UserError(f"{path}: records: no {' or '.join(methods)} record of {' or '.join(skills)} "
                            f"(it has {', '.join(has) or 'none'})")
        for r in recs:
            obj = r.get("object") or report.get("object")
            j, earlier = first.setdefault((label, r["skill"], obj), (i, path))
            if j != i:
                raise UserError(f"{path}: label {label!r}: a second report of {r['skill']}"
                                f"{'' if obj is None else ' on ' + obj} (the first: {earlier})")
            records.append({k: r.get(k) for k in RECORD_KEYS} | {"label": label, "hand": report.get("hand"), "object": obj}
                           | ({"reference_sr": r["reference_sr"]} if "reference_sr" in r else {}))
        reports.append(report)
    return records, reports


def _build_labelled(name: str, sources: list[str], command: str, skills: tuple[str, ...], label_of,
                    methods: tuple[str, ...] = ("hot",), paper: dict | None = None) -> dict:
    records, reports = load_labelled(sources, skills, label_of, methods)
    table = _provenance(name, reports, [_labelled(a)[0] for a in sources], command)
    if paper is not None:
        table["paper"] = {"caption": CAPTIONS[name], "rows": paper}
    return table | {"records": records}


def build_reward(sources: list[str], command: str) -> dict:
    """The reward-ablation table (Grasp, Place) of the eval reports ``sources`` (``PATH[=ARM]``, ``REWARD_ARMS``)."""
    return _build_labelled("ablation-reward", sources, command, ("grasp", "place"), _reward_label, paper=PAPER_REWARD)


def build_model_data(sources: list[str], command: str) -> dict:
    """The model/data-ablation table (Grasp, Move, Place) of the eval reports ``sources`` (``PATH=ARM@CLIPS``)."""
    return _build_labelled("ablation-model-data", sources, command, ("grasp", "move", "place"), _model_data_label,
                           paper=PAPER_MODEL_DATA)


def build_hands(sources: list[str], command: str) -> dict:
    """The hands table (Grasp, Place, Move) of the eval reports ``sources`` (``PATH[=HAND]``)."""
    return _build_labelled("hands", sources, command, ("grasp", "place", "move"), _hand_label, paper=PAPER_HANDS)


def build_ours(sources: list[str], command: str, skill: str | None = None) -> dict:
    """Our own ablations on one skill (``skill``, or the one skill of every report): HOT and the Open-Loop baselines of
    each report ``PATH[=LABEL]``."""
    if skill is None:
        have = sorted({r["skill"] for a in sources for r in read_report(_labelled(a)[0])["records"]})
        if len(have) != 1:
            raise UserError(f"--skill: the reports have {', '.join(have) or 'no records'}: name one")
        skill = have[0]
    return _build_labelled("ablation-ours", sources, command, (skill,), _free_label, ("hot",) + OPEN_LOOPS) | {"skill": skill}


def _ordered_keys(recs: list[dict], order) -> list[tuple]:
    """The (label, object) of ``recs``: labels in ``order`` first (in its order), the others as they come."""
    keys = dict.fromkeys((r["label"], r["object"]) for r in recs)
    return sorted(keys, key=lambda k: order.index(k[0]) if k[0] in order else len(order))


def _key_name(key: tuple, multi: bool) -> str:
    return f"{key[0]} ({key[1]})" if multi else key[0]


def _rows_markdown(table: dict, title: str, first: str, skills_all: tuple[str, ...], order, paper_names: dict,
                   average: bool, footer: str) -> str:
    """Per protocol a row per paper row, then per our (label, object): four cells per skill (+ the average)."""
    recs = table["records"]
    skills = [s for s in skills_all if any(r["skill"] == s for r in recs)]
    multi = len({r["object"] for r in recs}) > 1
    lines = _head(title, table)
    for protocol in ("paper", "frame"):
        mine = [r for r in recs if r["protocol"] == protocol]
        if not mine:
            continue
        lines += _table_lines(protocol, [first] + _skill_columns(skills, average))
        lines += [_row(f"paper: {paper_names[k]}", v, skills, average, 2) for k, v in table["paper"]["rows"].items()]
        for key in _ordered_keys(mine, order):
            by_skill = {r["skill"]: _values(r) for r in mine if (r["label"], r["object"]) == key}
            lines.append(_row(_key_name(key, multi), by_skill, skills, average, 2))
        lines.append("")
    lines += [footer + f" Paper rows: hot-hop-paper.tex, \"{table['paper']['caption']}\".", ""]
    return "\n".join(lines)


def markdown_reward(table: dict) -> str:
    """The reward-ablation table's markdown: the paper's rows, then ours, arms in the paper's order."""
    arms = "; ".join(f"{k}: --reward-off {v[1]}" for k, v in REWARD_ARMS.items() if v[1])
    return _rows_markdown(table, "Ablation on reward design", "reward", ("grasp", "place"), list(REWARD_ARMS),
                          {k: v[0] for k, v in REWARD_ARMS.items()}, False,
                          "SR in %, E_op and E_h in cm, E_or in degrees. Arms: full = HOT as trained; "
                          f"{arms} (hot_warp.train; wrist = wp + wr, object = op + or, hand = p + r).")


def markdown_hands(table: dict) -> str:
    """The hands table's markdown: the paper's rows (Shadow, Allegro, MANO), then ours, with the average."""
    return _rows_markdown(table, "Tracking on different robotic hands", "hand", ("grasp", "place", "move"), list(PAPER_HANDS),
                          {"shadow": "Shadow", "allegro": "Allegro", "mano": "MANO"}, True,
                          "SR in %, E_op and E_h in cm, E_or in degrees. The average is over the skills shown (ours only "
                          "where every skill has a record); the paper prints none, so its rows' is computed here.")


def _model_data_order(label: str) -> tuple:
    arm, _, clips = label.partition("@")
    return int(clips), list(MODEL_DATA_ARMS).index(arm)


def _paper_avg_mismatches() -> list[str]:
    """The paper's Avg. cells that are not the mean of its rows (to two decimals), with that mean."""
    rows = [v for k, v in PAPER_MODEL_DATA.items() if k != "avg"]
    out = []
    for label, (avg,) in PAPER_MODEL_DATA["avg"].items():
        mean = sum(r[label][0] for r in rows) / len(rows)
        if round(mean, 2) != avg:
            out.append(f"{label} {avg:.2f} (mean {mean:.2f})")
    return out


def _sr(v) -> str:
    return "–" if v is None else f"{v:.2f}%"


def markdown_model_data(table: dict) -> str:
    """The model/data-ablation table's markdown: a row per skill (the paper's, then ours; per object for several),
    a column per label (the paper's nine, then any of ours), SR only, and the average over the skills shown."""
    recs, paper = table["records"], table["paper"]["rows"]
    skills = [s for s in ("grasp", "move", "place") if any(r["skill"] == s for r in recs)]
    labels = sorted(dict.fromkeys(list(paper["grasp"]) + [r["label"] for r in recs]), key=_model_data_order)
    objects = sorted({r["object"] for r in recs}, key=str)
    multi = len(objects) > 1
    lines = _head("Ablation on model design and data volume", table)
    columns = ["skill"] + [f"{c} clips: {MODEL_DATA_ARMS[a][0]}" for a, _, c in (lb.partition("@") for lb in labels)]
    for protocol in ("paper", "frame"):
        mine = [r for r in recs if r["protocol"] == protocol]
        if not mine:
            continue
        lines += _table_lines(protocol, columns)
        grid = {s: [paper[s].get(lb, (None,))[0] for lb in labels] for s in skills}
        for s in skills:
            lines.append(f"| paper: {s.title()} | " + " | ".join(_sr(v) for v in grid[s]) + " |")
        avg = ([paper["avg"].get(lb, (None,))[0] for lb in labels] if len(skills) == 3
               else [_mean([(grid[s][i],) for s in skills])[0] for i in range(len(labels))])
        lines.append("| paper: Avg. | " + " | ".join(_sr(v) for v in avg) + " |")
        for obj in objects:
            at = {(r["label"], r["skill"]): 100.0 * r["sr"] for r in mine if r["object"] == obj}
            if not at:
                continue
            ours = {s: [at.get((lb, s)) for lb in labels] for s in skills}
            suffix = f" ({obj})" if multi else ""
            lines += [f"| {s.title()}{suffix} | " + " | ".join(_sr(v) for v in ours[s]) + " |" for s in skills]
            means = [_mean([(ours[s][i],) for s in skills])[0] for i in range(len(labels))]
            lines.append(f"| Avg.{suffix} | " + " | ".join(_sr(v) for v in means) + " |")
        lines.append("")
    arms = "; ".join(f"{k}: {v[1]} (the paper's {v[0]})" for k, v in MODEL_DATA_ARMS.items())
    wrong = _paper_avg_mismatches()
    lines += [f"SR in %. Labels ARM@CLIPS: {arms}; CLIPS training clips per skill (hot_warp.train --max-clips). The "
              "average is over the skills shown (ours only where every skill has a record); over all three the paper's "
              "Avg. row as printed" + (f", which is not the mean of its rows at {', '.join(wrong)}" if wrong else "")
              + f". Paper rows: hot-hop-paper.tex, \"{table['paper']['caption']}\".", ""]
    return "\n".join(lines)


def markdown_ours(table: dict) -> str:
    """Our ablations' markdown: per protocol a row per label and method (HOT, then the Open-Loop baselines)."""
    recs = table["records"]
    multi = len({r["object"] for r in recs}) > 1
    lines = _head(f"Ablations of our own choices — {table['skill']}", table)
    for protocol in ("paper", "frame"):
        mine = [r for r in recs if r["protocol"] == protocol]
        if not mine:
            continue
        lines += _table_lines(protocol, ["arm", "method", "SR", "clip SR", "E_op", "E_or", "E_h", "episodes"])
        for key in _ordered_keys(mine, []):
            for m in ("hot",) + OPEN_LOOPS:
                r = next((r for r in mine if (r["label"], r["object"]) == key and r["method"] == m), None)
                if r is not None:
                    clip = "–" if r["clip_sr"] is None else f"{100.0 * r['clip_sr']:.2f}%"
                    lines.append(f"| {_key_name(key, multi)} | {m} | {100.0 * r['sr']:.2f}% | {clip} | {_fmt(r['e_op'])} | "
                                 f"{_fmt(r['e_or'])} | {_fmt(r['e_h'])} | {r['episodes']} |")
        lines.append("")
    lines += [("SR in %, E_op and E_h in cm, E_or in degrees; no paper rows (the paper has no such table). Each arm's "
               "Open-Loop rows are its own report's, on its env settings."), ""]
    return "\n".join(lines)


TABLES = ("meta-skills", "ablation-reward", "ablation-model-data", "ablation-ours", "hands")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python bench/tables.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("table", choices=TABLES, help="which table")
    p.add_argument("reports", nargs="+", help="eval report JSONs, each optionally =LABEL (the table's grammar: above)")
    p.add_argument("--skill", default=None, help="ablation-ours: the skill (default: the one skill of every report)")
    p.add_argument("--out", required=True, help="output path without extension (writes OUT.json and OUT.md)")
    args = p.parse_args(argv)
    if args.skill is not None and args.table != "ablation-ours":
        raise UserError(f"--skill {args.skill}: only ablation-ours takes a skill")
    command = "python bench/tables.py " + " ".join(sys.argv[1:] if argv is None else argv)
    if args.table == "meta-skills":
        table = build(args.reports, command)
        md = markdown(table)
    elif args.table == "ablation-reward":
        table = build_reward(args.reports, command)
        md = markdown_reward(table)
    elif args.table == "ablation-model-data":
        table = build_model_data(args.reports, command)
        md = markdown_model_data(table)
    elif args.table == "ablation-ours":
        table = build_ours(args.reports, command, args.skill)
        md = markdown_ours(table)
    else:
        table = build_hands(args.reports, command)
        md = markdown_hands(table)
    atomic_write_text(args.out + ".json", json.dumps(table, indent=1) + "\n")
    atomic_write_text(args.out + ".md", md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(run_cli(main))
