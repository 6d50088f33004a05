"""The study report: everything the paper's user-study figure and tables need, read
from one session database (real or simulated sessions alike).

A database may hold several studies (the ``study`` column; real sessions may leave it
NULL, which is one group, "sessions"); heterogeneity sessions are a different study
(the paper's second in-lab study) and get their own analysis. Only finished bites
(the ``bites`` table) count, so a session still running contributes the bites it
finished, and the report says how many sessions are incomplete. A questionnaire row
belongs to the group whose sessions that participant ran with that method.

Questionnaires a simulated study logged with ``modelled`` = 1 come from a response
model, not from people: they are analysed apart from real answers (``subjective`` holds
real answers only, ``modelled_subjective`` the modelled ones) and labelled
"modelled (simulated participants), not data" in every table, chart and file.
"""

from __future__ import annotations

import csv
import json
import re
import sqlite3
from collections import Counter, defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from modularhil.feeding.analysis.statistics import (
    ALPHA,
    METRICS,
    MODELLED_LABEL,
    SUBJECTIVE,
    per_plate,
    subjective,
    summarise,
)
from modularhil.interfaces.sessionlog import SchemaVersionError, check_schema_version

SESSION_COLUMNS = ("id", "study", "participant", "method", "plate", "heterogeneity", "status")
BITE_COLUMNS = ("session", "bite", "success", "queries", "executions")
METRIC_NAMES = {
    "queries_per_plate": "Queries / plate",
    "executions_per_plate": "Executions / plate",
    "successful_bites_per_plate": "Successful bites / plate",
    "mental_physical_demand": "Mental/physical demand",
    "effort": "Effort",
    "subjective_success": "Subjective success",
    "satisfaction": "Satisfaction",
}
LIKERT_MAX = 5


class ReportError(ValueError):
    """The database cannot be reported on: missing, not a session log, or no bites."""


@dataclass
class Group:
    """The sessions of one analysis: one study id (and heterogeneity flag)."""

    name: str
    study: str | None
    heterogeneity: bool
    sessions: list[dict[str, Any]] = field(default_factory=list)
    bites: list[dict[str, Any]] = field(default_factory=list)
    questionnaires: list[dict[str, Any]] = field(default_factory=list)


def _connect(path: Path) -> sqlite3.Connection:
    """Read-only, so a report never changes (or locks out) a study being logged."""
    if not path.exists():
        raise ReportError(f"{path}: no such file")
    if not path.is_file():
        raise ReportError(f"{path}: not a file")
    try:
        con = sqlite3.connect(path.resolve().as_uri() + "?mode=ro", uri=True)
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        check_schema_version(con, path)
    except sqlite3.DatabaseError as e:
        raise ReportError(f"{path}: not a session database ({e})") from None
    except SchemaVersionError as e:
        con.close()
        raise ReportError(str(e)) from None
    missing = {"sessions", "bites"} - tables
    if missing:
        raise ReportError(
            f"{path}: not a session database (no {' or '.join(sorted(missing))} table)"
        )
    for table, cols in (("sessions", SESSION_COLUMNS), ("bites", BITE_COLUMNS)):
        have = {r[1] for r in con.execute(f"PRAGMA table_info({table})")}
        lacking = [c for c in cols if c not in have]
        if lacking:
            raise ReportError(
                f"{path}: not a session database ({table} has no column {lacking[0]!r})"
            )
    return con


def _rows(con: sqlite3.Connection, sql: str) -> list[dict[str, Any]]:
    cur = con.execute(sql)
    cols = [c[0] for c in cur.description]
    return [dict(zip(cols, row, strict=True)) for row in cur]


def load_groups(db_path: str | Path) -> tuple[list[Group], list[str]]:
    """The database's analyses (in order of their first session) and warnings about
    rows that belong to none."""
    path = Path(db_path)
    con = _connect(path)
    try:
        sessions = _rows(con, "SELECT * FROM sessions ORDER BY started, id")
        bites = _rows(con, "SELECT * FROM bites ORDER BY session, bite")
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        questionnaires = (
            _rows(con, "SELECT * FROM questionnaires ORDER BY study, participant, method")
            if "questionnaires" in tables
            else []
        )
    except sqlite3.DatabaseError as e:
        raise ReportError(f"{path}: cannot read the session database ({e})") from None
    finally:
        con.close()
    if not bites:
        raise ReportError(
            f"{path}: no finished bites to report on ({len(sessions)} sessions logged)"
        )
    hetero_of: dict[str | None, set[bool]] = defaultdict(set)
    for s in sessions:
        hetero_of[s["study"]].add(bool(s["heterogeneity"]))
    groups: dict[tuple[str | None, bool], Group] = {}
    by_session: dict[str, tuple[Group, dict[str, Any]]] = {}
    for s in sessions:
        key = (s["study"], bool(s["heterogeneity"]))
        if key not in groups:
            name = s["study"] or "sessions"
            if key[1] and (s["study"] is None or len(hetero_of[s["study"]]) > 1):
                name += "-heterogeneity"
            groups[key] = Group(name, key[0], key[1])
        groups[key].sessions.append(s)
        by_session[s["id"]] = (groups[key], s)
    warnings = []
    orphans = 0
    for b in bites:
        found = by_session.get(b["session"])
        if found is None:
            orphans += 1
            continue
        g, s = found
        g.bites.append(
            {**b, "participant": s["participant"], "method": s["method"], "plate": s["plate"]}
        )
    if orphans:
        warnings.append(f"{orphans} bites belong to no logged session and are left out")
    unassigned = _assign_questionnaires(list(groups.values()), questionnaires)
    if unassigned:
        warnings.append(
            f"{unassigned} questionnaire rows match no participant and method of any "
            "study's sessions and are left out"
        )
    return list(groups.values()), warnings


def _assign_questionnaires(groups: Sequence[Group], rows: Iterable[dict[str, Any]]) -> int:
    """Put each questionnaire row into its group; the number that fit none.

    The row's study ('' for none) and its participant and method pick the groups with
    such sessions; if both halves of a study split by heterogeneity qualify, the
    block answered last before the questionnaire wins."""
    unassigned = 0
    for q in rows:
        study = q.get("study") or None
        candidates = []
        for g in groups:
            if g.study != study:
                continue
            started = [
                float(s["started"] or 0.0)
                for s in g.sessions
                if s["participant"] == q["participant"] and s["method"] == q["method"]
            ]
            if started:
                before = [t for t in started if t <= float(q.get("at") or 0.0)]
                candidates.append((max(before) if before else -1.0, max(started), g))
        if not candidates:
            same = [g for g in groups if g.study == study]
            if len(same) == 1:
                same[0].questionnaires.append(q)
            else:
                unassigned += 1
            continue
        max(candidates, key=lambda c: (c[0], c[1]))[2].questionnaires.append(q)
    return unassigned


def method_order(names: Iterable[str]) -> list[str]:
    """The paper's methods first in their usual order, then any others by name."""
    from modularhil.feeding.study import METHODS

    known = list(METHODS)
    present = set(names)
    return [m for m in known if m in present] + sorted(present - set(known))


def method_labels(methods: Iterable[str]) -> dict[str, str]:
    from modularhil.feeding.study import METHOD_LABELS

    return {m: METHOD_LABELS.get(m, m).split(" (")[0] for m in methods}


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "-", name).strip("-") or "study"


def analyse(group: Group) -> dict[str, Any]:
    """The group's objective and subjective summaries and its bookkeeping."""
    methods = method_order(
        [b["method"] for b in group.bites] + [q["method"] for q in group.questionnaires]
    )
    objective = summarise(group.bites, methods=methods)
    real = [q for q in group.questionnaires if not q.get("modelled")]
    modelled = [q for q in group.questionnaires if q.get("modelled")]
    answers = [q for q in real if any(q.get(x) is not None for x in SUBJECTIVE)]
    subj = subjective(real, methods=methods)
    modelled_subj = None
    if modelled:
        modelled_subj = {
            **subjective(modelled, methods=methods),
            "modelled": True,
            "label": MODELLED_LABEL,
        }
    with_bites = {b["session"] for b in group.bites}
    incomplete = [s for s in group.sessions if s["status"] != "completed"]
    return {
        "study": group.study,
        "heterogeneity": group.heterogeneity,
        "methods": methods,
        "plates": sorted({b["plate"] for b in group.bites}),
        "participants": len({b["participant"] for b in group.bites}),
        "sessions": len(group.sessions),
        "incomplete_sessions": len(incomplete),
        "incomplete": [
            {
                "session": s["id"],
                "status": s["status"],
                "bites": sum(b["session"] == s["id"] for b in group.bites),
            }
            for s in incomplete
        ],
        "sessions_without_bites": sum(s["id"] not in with_bites for s in group.sessions),
        "bites": len(group.bites),
        "questionnaires": len(group.questionnaires),
        "answered_questionnaires": len(answers),
        "modelled_questionnaires": len(modelled),
        "objective": objective,
        "subjective": subj,
        "modelled_subjective": modelled_subj,
    }


def study_report(db_path: str | Path, out_dir: str | Path) -> dict[str, Any]:
    """Analyse every study in the database and write the CSVs, summary.json, the
    Fig. 5-style charts (PNG and PDF) and report.md into ``out_dir``; returns what
    summary.json holds."""
    groups, warnings = load_groups(db_path)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    before = _files_of(out / "summary.json")
    summary: dict[str, Any] = {
        "db": str(db_path),
        "out": str(out),
        "alpha": ALPHA,
        "groups": {},
        "skipped": {},
        "warnings": warnings,
    }
    reported = [g for g in groups if g.bites]
    for g in groups:
        if not g.bites:
            summary["skipped"][g.name] = {
                "sessions": len(g.sessions),
                "reason": "no finished bites",
            }
    single = len(reported) == 1
    for g in reported:
        result = analyse(g)
        result["charts"] = _charts(out, g.name, result, single)
        summary["groups"][g.name] = result
    summary["files"] = {
        **_write_tables(out, reported, summary["groups"]),
        "summary": "summary.json",
        "report": "report.md",
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    (out / "report.md").write_text(_markdown(summary))
    for stale in before - _written(summary):  # groups that are gone since the last run
        (out / stale).unlink(missing_ok=True)
    return summary


def _written(summary: Mapping[str, Any]) -> set[str]:
    """The file names a report wrote (charts with their PDF twins)."""
    names = {str(f) for f in summary.get("files", {}).values()}
    for g in summary.get("groups", {}).values():
        for chart in g.get("charts", {}).values():
            names |= {str(chart), str(Path(str(chart)).with_suffix(".pdf"))}
    return names


def _files_of(previous: Path) -> set[str]:
    """What an earlier report in the same folder wrote, read from its summary.json: only
    plain file names are trusted, so nothing outside the folder is ever removed."""
    try:
        summary = json.loads(previous.read_text(encoding="utf-8"))
        names = _written(summary)
    except (OSError, ValueError, AttributeError, TypeError):
        return set()
    return {n for n in names if n and Path(n).name == n and n not in (".", "..")}


def _charts(out: Path, name: str, result: Mapping[str, Any], single: bool) -> dict[str, str]:
    """Objective and (if anyone answered) subjective charts; file names -> kind."""
    from modularhil.feeding.analysis.charts import bar_chart

    labels = method_labels(result["methods"])
    suffix = "" if single else "-" + _slug(name)
    people = f"{result['participants']} participants"
    charts = {}
    path = bar_chart(
        result["objective"],
        METRICS,
        out / f"objective{suffix}.png",
        f"{name}: objective metrics, all plates ({people}; mean ± sd, * p < {ALPHA})",
        labels,
        formats=("pdf",),
    )
    charts["objective"] = path.name
    if result["answered_questionnaires"]:
        path = bar_chart(
            result["subjective"],
            SUBJECTIVE,
            out / f"subjective{suffix}.png",
            f"{name}: subjective metrics (Likert 1-5; mean ± sd, * p < {ALPHA})",
            labels,
            ymax=LIKERT_MAX,
            ylabel="Likert score (1-5)",
            show_n=True,
            formats=("pdf",),
        )
        charts["subjective"] = path.name
    if result.get("modelled_subjective"):
        path = bar_chart(
            result["modelled_subjective"],
            SUBJECTIVE,
            out / f"subjective-modelled{suffix}.png",
            f"{name}: subjective metrics, {MODELLED_LABEL} (Likert 1-5; mean ± sd, * p < {ALPHA})",
            labels,
            ymax=LIKERT_MAX,
            ylabel="modelled Likert score (1-5)",
            show_n=True,
            formats=("pdf",),
        )
        charts["subjective_modelled"] = path.name
    return charts


def _write_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for r in rows:
            w.writerow(["" if v is None else v for v in r])


def _write_tables(
    out: Path, groups: Sequence[Group], results: Mapping[str, Mapping[str, Any]]
) -> dict[str, str]:
    per_rows, q_rows, s_rows, t_rows = [], [], [], []
    for g in groups:
        res = results[g.name]
        order = {m: i for i, m in enumerate(res["methods"])}
        status: dict[tuple[str, str, str], set[str]] = defaultdict(set)
        for s in g.sessions:
            status[(s["participant"], s["method"], s["plate"])].add(s["status"])
        counts = Counter((b["participant"], b["method"], b["plate"]) for b in g.bites)
        cells = per_plate(g.bites)
        for key in sorted(cells, key=lambda k: (k[0], order[k[1]], k[2])):
            m = cells[key]
            done = status.get(key, set()) == {"completed"}
            per_rows.append([g.name, *key, counts[key], *(m[x] for x in METRICS), done])
        for q in sorted(
            g.questionnaires,
            key=lambda q: (bool(q.get("modelled")), q["participant"], order[q["method"]]),
        ):
            q_rows.append(
                [
                    g.name,
                    q["participant"],
                    q["method"],
                    *(q.get(x) for x in SUBJECTIVE),
                    bool(q.get("modelled")),
                ]
            )
        obj, subj = res["objective"], res["subjective"]
        scopes = [("all", obj), *obj["plates"].items()]
        for plate, block in scopes:
            for m in res["methods"]:
                for x in METRICS:
                    d = block["methods"][m][x]
                    s_rows.append([g.name, m, plate, x, d["mean"], d["sd"], d["n"], False])
        subjectives = [(subj, False)]
        if res.get("modelled_subjective"):
            subjectives.append((res["modelled_subjective"], True))
        for block, modelled in subjectives:
            for m in res["methods"]:
                for x in SUBJECTIVE:
                    d = block["methods"][m][x]
                    s_rows.append([g.name, m, "all", x, d["mean"], d["sd"], d["n"], modelled])
        tested = [(p, b, False) for p, b in scopes] + [("all", b, m) for b, m in subjectives]
        for plate, block, modelled in tested:
            for t in block["tests"]:
                t_rows.append(
                    [
                        g.name,
                        plate,
                        t["metric"],
                        t["a"],
                        t["b"],
                        t["n"],
                        t["statistic"],
                        t["p"],
                        t["significant"],
                        modelled,
                    ]
                )
    _write_csv(
        out / "per_plate.csv",
        ["study", "participant", "method", "plate", "bites", *METRICS, "complete"],
        per_rows,
    )
    _write_csv(
        out / "questionnaires.csv",
        ["study", "participant", "method", *SUBJECTIVE, "modelled"],
        q_rows,
    )
    _write_csv(
        out / "summary.csv",
        ["study", "method", "plate", "metric", "mean", "sd", "n", "modelled"],
        s_rows,
    )
    _write_csv(
        out / "tests.csv",
        [
            "study",
            "plate",
            "metric",
            "method_a",
            "method_b",
            "n_pairs",
            "statistic",
            "p",
            "significant",
            "modelled",
        ],
        t_rows,
    )
    return {
        "per_plate": "per_plate.csv",
        "questionnaires": "questionnaires.csv",
        "summary_csv": "summary.csv",
        "tests": "tests.csv",
    }


def cell(d: Mapping[str, Any]) -> str:
    """mean ± sd (n) for a table; a dash when nobody has a value."""
    if d["mean"] is None:
        return "–"
    sd = "" if d["sd"] is None else f" ± {d['sd']:.2f}"
    return f"{d['mean']:.2f}{sd} (n={d['n']})"


def p_text(t: Mapping[str, Any]) -> str:
    if t["p"] is None:
        return "n/a (no differences)"
    return f"{t['p']:.3g}" + (" *" if t["significant"] else "")


def _table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return [*lines, ""]


def _markdown(summary: Mapping[str, Any]) -> str:
    lines = [f"# Study report: {Path(summary['db']).name}", ""]
    lines += [
        f"Source: `{summary['db']}`. Means ± sd over participants (n: those with a value); a "
        "participant's value is the mean over their plates of (1/B) sum over the plate's "
        f"B bites. Tests: two-sided Wilcoxon signed-rank between methods, pairing "
        f"participants, * p < {summary['alpha']}. Full tables: `summary.csv`, "
        "`per_plate.csv`, `questionnaires.csv`, `tests.csv`, `summary.json` (their "
        f"`modelled` column marks rows {MODELLED_LABEL}).",
        "",
    ]
    for w in summary["warnings"]:
        lines += [f"> Warning: {w}", ""]
    for name, skip in summary["skipped"].items():
        lines += [f"> {name}: {skip['sessions']} sessions, {skip['reason']}; not reported.", ""]
    for name, g in summary["groups"].items():
        labels = method_labels(g["methods"])
        lines += [f"## {name}", ""]
        kind = "with module heterogeneity" if g["heterogeneity"] else "standard modules"
        incomplete = ""
        if g["incomplete_sessions"]:
            states = Counter(s["status"] for s in g["incomplete"])
            incomplete = (
                f", {g['incomplete_sessions']} incomplete ("
                + ", ".join(f"{n} {st}" for st, n in sorted(states.items()))
                + "; their finished bites count)"
            )
        lines += [
            f"- Study id: `{g['study']}` ({kind})",
            f"- {g['participants']} participants; methods: "
            + ", ".join(labels[m] for m in g["methods"])
            + "; plates: "
            + ", ".join(g["plates"]),
            f"- {g['sessions']} sessions{incomplete}; {g['bites']} finished bites",
            f"- Questionnaires: {g['answered_questionnaires']} answered of "
            f"{g['questionnaires']} logged"
            + (
                f"; {g['modelled_questionnaires']} of them {MODELLED_LABEL}"
                if g.get("modelled_questionnaires")
                else ""
            ),
            "",
            "### Objective metrics (all plates)",
            "",
        ]
        obj = g["objective"]
        lines += _table(
            ["Method", *(METRIC_NAMES[x] for x in METRICS)],
            ([labels[m], *(cell(obj["methods"][m][x]) for x in METRICS)] for m in g["methods"]),
        )
        if len(obj["plates"]) > 1:
            lines += ["### Objective metrics per plate", ""]
            lines += _table(
                ["Plate", "Method", *(METRIC_NAMES[x] for x in METRICS)],
                (
                    [plate, labels[m], *(cell(block["methods"][m][x]) for x in METRICS)]
                    for plate, block in obj["plates"].items()
                    for m in g["methods"]
                ),
            )
        lines += ["### Subjective metrics (Likert 1-5)", ""]
        if g["answered_questionnaires"]:
            subj = g["subjective"]
            lines += _table(
                ["Method", *(METRIC_NAMES[x] for x in SUBJECTIVE)],
                (
                    [labels[m], *(cell(subj["methods"][m][x]) for x in SUBJECTIVE)]
                    for m in g["methods"]
                ),
            )
        else:
            lines += ["No questionnaire answers from people in this study.", ""]
        msubj = g.get("modelled_subjective")
        if msubj:
            lines += [f"### Subjective metrics (Likert 1-5): {MODELLED_LABEL}", ""]
            lines += [
                "These scores come from the Likert response model of the simulated "
                "participants (docs/participant-model.md), not from people"
                + (
                    "; this study also holds real answers, analysed apart above"
                    if g["answered_questionnaires"]
                    else ""
                )
                + ".",
                "",
            ]
            lines += _table(
                ["Method", *(f"{METRIC_NAMES[x]} (modelled)" for x in SUBJECTIVE)],
                (
                    [labels[m], *(cell(msubj["methods"][m][x]) for x in SUBJECTIVE)]
                    for m in g["methods"]
                ),
            )
        tests = list(obj["tests"]) + (
            list(g["subjective"]["tests"]) if g["answered_questionnaires"] else []
        )
        tests += [{**t, "modelled": True} for t in (msubj["tests"] if msubj else [])]
        if tests:
            lines += ["### Tests (all plates; per plate in `tests.csv`)", ""]
            lines += _table(
                ["Metric", "Methods", "n", "W", "p"],
                (
                    [
                        METRIC_NAMES[t["metric"]]
                        + (f", {MODELLED_LABEL}" if t.get("modelled") else ""),
                        f"{labels[t['a']]} vs {labels[t['b']]}",
                        str(t["n"]),
                        "" if t["statistic"] is None else f"{t['statistic']:g}",
                        p_text(t),
                    ]
                    for t in tests
                ),
            )
        for kind_name, png in g["charts"].items():
            pdf = Path(png).with_suffix(".pdf").name
            alt = (
                f"subjective metrics, {MODELLED_LABEL}"
                if kind_name == "subjective_modelled"
                else f"{kind_name} metrics"
            )
            lines += [f"![{alt}]({png})", "", f"[{pdf}]({pdf})", ""]
    return "\n".join(lines)
