"""The paper's result tables from eval reports: ours beside the paper's rows.

Each input is a ``hot_warp.eval`` report (``--json``; ``bench/gpu/teachers.sh`` and ``train.sh`` leave one per
teacher), optionally ``REPORT=METHOD``: the report's ``hot`` records are then filed as METHOD (a SkillMimic- or
DexGen-style baseline's own eval reports its policy as ``hot``), and its Open-Loop records are kept only where no
earlier report gave them. Records repeated across reports (same skill, method, protocol, object) keep the first.

    python bench/tables.py meta-skills R1.json R2.json R3.json=skillmimic --out bench/results/table_meta_skills

writes ``OUT.json`` (``{"hand", "objects", "device", "date", "command", "sources", "records": [...]}``, records as the
eval's: skill, method, protocol, sr, clip_sr, e_op, e_or, e_h, episodes, and under the paper protocol reference_sr) and
``OUT.md``: per protocol a table in the paper's layout (a row per method, four columns per skill: SR, E_op, E_or, E_h,
then the average over the skills present), the paper's rows first and, under the paper protocol, the clips' own
reference last (a perfect tracker's SR). Our E_op under the frame protocol is the object centre's distance, under the paper
protocol the paper's mean absolute per-axis keypoint error (docs/metrics.md).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

SKILLS = ("grasp", "place", "move", "rotate", "throw", "catch", "regrasp")
"""The meta-skill table's skills, in the paper's order."""

METHODS = ("open_loop_paper", "open_loop_squeezed", "skillmimic", "dexgen", "hot")
"""Methods in table order (ours); eval's Open-Loop names."""

_PAPER_ROWS = """
method         | grasp                     | place                    | move                     | rotate                    | throw                       | catch                      | regrasp
Open-Loop      | 34.22  6.05  27.26  2.50  | 91.45  1.93  22.78  1.99 | 82.04  4.33  24.88  4.84 | 0.00   1.31  72.62  0.99  | 9.22   20.20  91.64  2.56   | 27.88  13.04  89.30  1.51  | 0.00   21.89  71.84  1.31
SkillMimic     | 56.98  6.15  21.99  5.69  | 87.92  2.42  14.92  4.61 | 88.04  4.56  17.46  5.70 | 17.52  8.41  86.51  36.36 | 0.40   45.41  97.86  46.43  | 64.79  6.96   53.65  4.31  | 0.00   7.54   64.28  4.18
DexGen-var     | 4.77   7.81  13.15  5.83  | 78.98  3.00  19.91  4.44 | 78.73  8.06  28.63  5.10 | 0.00   2.23  72.50  2.83  | 0.62   41.19  90.00  44.72  | 35.94  12.13  85.61  4.35  | 0.00   10.47  58.29  4.92
HOT (Teacher)  | 85.97  3.80  11.76  4.32  | 94.33  1.24  9.88   3.14 | 98.87  2.01  9.83   4.50 | 56.23  2.38  44.96  2.57  | 91.94  15.04  35.27  8.34   | 83.59  3.34   45.00  2.67  | 81.92  1.56   14.05  2.90
"""


def _parse_rows(text: str) -> dict:
    lines = [line.split("|") for line in text.strip().splitlines()]
    skills = [c.strip() for c in lines[0][1:]]
    return {row[0].strip(): {s: tuple(float(x) for x in c.split()) for s, c in zip(skills, row[1:])} for row in lines[1:]}


PAPER_META_SKILLS = _parse_rows(_PAPER_ROWS)
"""The paper's meta-skill table (hot-hop-paper.tex): per method and skill (SR [%], E_op [cm], E_or [deg], E_h [cm]); its
own averages are left out (recomputed over the skills shown)."""

PROTOCOL_TITLES = {"paper": "Paper protocol (per-episode rules, hot_warp/protocol.py)",
                   "frame": "Frame protocol (ours: per-frame success, perturbed starts, a rollout ends at failure)"}


def _source(arg: str) -> tuple[str, str | None]:
    path, _, method = arg.partition("=")
    if method and method not in METHODS:
        raise SystemExit(f"error: {arg}: method must be one of {', '.join(METHODS)}")
    return path, method or None


def load_records(sources: list[str]) -> tuple[list[dict], list[dict]]:
    """(records, reports): the merged records of the reports ``sources`` (``PATH`` or ``PATH=METHOD``)."""
    seen, records, reports = set(), [], []
    for arg in sources:
        path, method = _source(arg)
        try:
            with open(path) as f:
                report = json.load(f)
        except (OSError, json.JSONDecodeError) as e:
            raise SystemExit(f"error: {path}: not a readable eval report ({e})") from None
        if "records" not in report:
            raise SystemExit(f"error: {path}: no 'records' (an eval report from before they existed: re-run hot_warp.eval)")
        reports.append(report)
        for rec in report["records"]:
            rec = dict(rec)
            if rec["protocol"] == "paper" and "reference_sr" not in rec and rec.get("object") is None:
                # reports from before the records carried it: the method's paper summary has it
                row = report.get("methods", {}).get(rec["method"], {}).get("paper", {}).get("per_skill", {}).get(rec["skill"], {})
                if "reference_sr" in row:
                    rec["reference_sr"] = row["reference_sr"]
            if method is not None and rec["method"] == "hot":
                rec["method"] = method
            key = (rec["skill"], rec["method"], rec["protocol"], rec.get("object"))
            if key in seen:
                continue
            seen.add(key)
            records.append(rec)
    return records, reports


def _cells(values) -> str:
    sr, e_op, e_or, e_h = values
    return f"{sr:.1f}% | {e_op:.2f} | {e_or:.2f} | {e_h:.2f}"


def _mean(rows: list[tuple]) -> tuple:
    return tuple(sum(r[i] for r in rows) / len(rows) for i in range(4))


def markdown(table: dict) -> str:
    """The table's markdown: per protocol, the paper's rows, then ours, over the skills present (paper order)."""
    recs = table["records"]
    skills = [s for s in SKILLS if any(r["skill"] == s for r in recs)]
    lines = [f"# Meta-skill table — {table['hand']} / {', '.join(table['objects'])}", "",
             f"device: {table['device']} · date: {table['date']}", f"command: `{table['command']}`", ""]
    head = "| method | " + " | ".join(f"{s} SR | E_op | E_or | E_h" for s in skills) + " | avg SR | E_op | E_or | E_h |"
    rule = "|---|" + "---|" * (4 * len(skills) + 4)
    for protocol in ("paper", "frame"):
        mine = [r for r in recs if r["protocol"] == protocol and r.get("object") is None]
        if not mine:
            continue
        lines += [f"## {PROTOCOL_TITLES[protocol]}", "", head, rule]
        for name, rows in PAPER_META_SKILLS.items():
            vals = [rows[s] for s in skills]
            lines.append(f"| paper: {name} | " + " | ".join(_cells(v) for v in vals) + f" | {_cells(_mean(vals))} |")
        for m in METHODS:
            by_skill = {r["skill"]: r for r in mine if r["method"] == m}
            if not by_skill:
                continue
            cells, vals = [], []
            for s in skills:
                r = by_skill.get(s)
                if r is None:
                    cells.append("– | – | – | –")
                    continue
                v = (100.0 * r["sr"], r["e_op"], r["e_or"], r["e_h"])
                vals.append(v)
                cells.append(_cells(v))
            avg = _cells(_mean(vals)) if len(vals) == len(skills) else "– | – | – | –"
            lines.append(f"| {m} | " + " | ".join(cells) + f" | {avg} |")
        ref = {r["skill"]: r["reference_sr"] for r in mine if r.get("reference_sr") is not None}
        if ref:  # the clips' own reference under the rule: a perfect tracker's SR
            cells = [f"{100.0 * ref[s]:.1f}% | – | – | –" if s in ref else "– | – | – | –" for s in skills]
            avg = f"{100.0 * sum(ref.values()) / len(ref):.1f}% | – | – | –" if len(ref) == len(skills) else "– | – | – | –"
            lines.append("| reference | " + " | ".join(cells) + f" | {avg} |")
        lines.append("")
    lines += ["SR in %, E_op and E_h in cm, E_or in degrees. The average is over the skills shown (ours only where every "
              "skill has a record). Paper rows: hot-hop-paper.tex, \"HOI Tracking Performance on Meta Skills\".", ""]
    return "\n".join(lines)


def build(sources: list[str], command: str) -> dict:
    """The meta-skill table of the eval reports ``sources``."""
    records, reports = load_records(sources)
    hands = sorted({r.get("hand", "?") for r in reports})
    objects = sorted({o for r in reports for o in (r.get("objects") or str(r.get("object", "?")).split("+"))})
    devices = sorted({r.get("device", "?") for r in reports})
    return {"hand": "+".join(hands), "objects": objects, "device": "; ".join(devices), "date": time.strftime("%Y-%m-%d"),
            "command": command, "sources": [_source(a)[0] for a in sources], "records": records}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("table", choices=("meta-skills",), help="which table")
    p.add_argument("reports", nargs="+", help="eval report JSONs, each optionally =METHOD (" + ", ".join(METHODS) + ")")
    p.add_argument("--out", required=True, help="output path without extension (writes OUT.json and OUT.md)")
    args = p.parse_args(argv)
    command = "python bench/tables.py " + " ".join(sys.argv[1:] if argv is None else argv)
    table = build(args.reports, command)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out + ".json", "w") as f:
        json.dump(table, f, indent=1)
        f.write("\n")
    md = markdown(table)
    with open(args.out + ".md", "w") as f:
        f.write(md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
