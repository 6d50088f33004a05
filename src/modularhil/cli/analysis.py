"""``modularhil study report``: the paper's user-study analysis of a session database
(real or simulated sessions)."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from modularhil.cli.common import app, fail, out
from modularhil.cli.options import JsonOpt

study_app = typer.Typer(
    help="Analyse logged feeding-study sessions (real or simulated): objective and "
    "subjective metrics, Wilcoxon tests, Fig. 5-style charts.",
    no_args_is_help=True,
)
app.add_typer(study_app, name="study")


@study_app.command("report")
def report(
    db: Annotated[
        Path,
        typer.Argument(
            help="Session database (SQLite) written by the session log, e.g. the "
            "sessions.sqlite of 'modularhil feeding study --out DIR'.",
            show_default=False,
        ),
    ],
    out_dir: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Directory for per_plate.csv, questionnaires.csv, summary.csv, tests.csv, "
            "summary.json, the charts and report.md; default: the DB's folder / report.",
            show_default=False,
        ),
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """Report on every study in a session database: per method (and plate) the mean
    queries, executions and successful bites per plate, the four Likert scores, the
    Wilcoxon tests between methods, charts and a readable report.md."""
    try:
        import matplotlib  # noqa: F401
        import scipy  # noqa: F401
    except ImportError:
        raise fail(
            "the study report needs scipy and matplotlib: pip install 'modularhil[feeding]'"
        ) from None
    from modularhil.feeding.analysis.report import ReportError, study_report

    target = out_dir if out_dir is not None else db.parent / "report"
    try:
        summary = study_report(db, target)
    except ReportError as e:
        raise fail(str(e)) from None
    except OSError as e:
        raise fail(f"cannot write the report to {target}: {e}") from None
    if as_json:
        sys.stdout.write(json.dumps(summary, indent=2) + "\n")
        return
    _print(summary)


def _print(summary: dict[str, Any]) -> None:
    from rich.markup import escape
    from rich.table import Table

    from modularhil.feeding.analysis.report import METRIC_NAMES, method_labels, p_text
    from modularhil.feeding.analysis.statistics import METRICS, SUBJECTIVE

    for w in summary["warnings"]:
        out.print(f"[yellow]warning:[/yellow] {escape(w)}")
    for name, skip in summary["skipped"].items():
        out.print(f"{escape(name)}: {skip['sessions']} sessions, {skip['reason']}; not reported")
    for name, g in summary["groups"].items():
        labels = method_labels(g["methods"])
        items = list(METRICS) + (list(SUBJECTIVE) if g["answered_questionnaires"] else [])
        table = Table(
            title=f"{escape(name)}: {g['participants']} participants, {g['bites']} bites "
            "(mean ± sd over participants)"
        )
        table.add_column("metric")
        for m in g["methods"]:
            table.add_column(escape(labels[m]), justify="right")
        for x in items:
            block = g["objective"] if x in METRICS else g["subjective"]
            table.add_row(
                METRIC_NAMES[x],
                *(_cell(block["methods"][m][x], g["participants"]) for m in g["methods"]),
            )
        out.print(table)
        tests = list(g["objective"]["tests"]) + list(g["subjective"]["tests"])
        sig = [t for t in tests if t["significant"]]
        if sig:
            out.print("significant (Wilcoxon, p < 0.05, all plates):")
            for t in sig:
                out.print(
                    f"  {METRIC_NAMES[t['metric']]}: {escape(labels[t['a']])} vs "
                    f"{escape(labels[t['b']])} (n={t['n']}, p={p_text(t)})",
                    highlight=False,
                )
        else:
            out.print(f"no significant difference at p < 0.05 ({len(tests)} tests, all plates)")
        if g["incomplete_sessions"]:
            out.print(
                f"{g['incomplete_sessions']} of {g['sessions']} sessions incomplete "
                "(their finished bites count)"
            )
        if not g["answered_questionnaires"]:
            out.print("no questionnaire answers: subjective metrics left out")
    files = ", ".join(
        [*summary["files"].values()]
        + [c for g in summary["groups"].values() for c in g["charts"].values()]
    )
    out.print(f"wrote {escape(files)} (charts also as PDF) to {escape(summary['out'])}")


def _cell(d: dict[str, Any], participants: int) -> str:
    """mean ± sd, with n only where fewer than all participants have a value."""
    if d["mean"] is None:
        return "–"
    text = f"{d['mean']:.2f}" + ("" if d["sd"] is None else f" ± {d['sd']:.2f}")
    return text if d["n"] == participants else f"{text} (n={d['n']})"
