"""``modularhil feeding study | demo | calibrate | train | plate``: robot-assisted bite
acquisition on the simulated plate world."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated, Any

import typer

from modularhil.cli.common import fail, out, output_file, output_folder
from modularhil.cli.feeding_common import (
    check_interval_rule,
    feeding_app,
    load_backends,
    load_confidences,
    need_feeding_extra,
)
from modularhil.cli.options import (
    CalibrationOpt,
    IntervalRuleOpt,
    JsonOpt,
    SeedOpt,
    WeightsOpt,
)

MIN_REPLICATES = 200
"""Fewest bootstrap replicates per n of ``--power`` (the estimate's sd is then at most
0.035 around 0.8)."""
POWER_MAX_N = 200
"""Default of --power-max-n."""

PlatesOpt = Annotated[
    str, typer.Option(help="Comma-separated plates (savory-salad, thanksgiving, mixed-salad, ...).")
]


def _split(text: str, what: str, allowed: Any) -> tuple[str, ...]:
    items = tuple(s.strip() for s in text.split(",") if s.strip())
    if not items:
        raise fail(f"give at least one {what}")
    for s in items:
        if s not in allowed:
            raise fail(f"unknown {what} {s!r} (choose from {', '.join(allowed)})")
    return items


@feeding_app.command("study")
def study(
    ctx: typer.Context,
    plates: PlatesOpt = "savory-salad,thanksgiving",
    methods: Annotated[
        str,
        typer.Option(
            help="Comma-separated methods: ours, never, always, confidence (the paper's), "
            "planner (beyond the paper: plans each bite exactly over the chain belief)."
        ),
    ] = "ours,never,always",
    participants: Annotated[int, typer.Option(help="Number of simulated participants.")] = 10,
    seed: SeedOpt = 0,
    heterogeneity: Annotated[
        bool,
        typer.Option(
            "--heterogeneity",
            help="The faulty food detector (p=0.9 a random label, confidence 0.65) and "
            "c*/c_max confidences for M1-M3, as in the paper's second in-lab study.",
        ),
    ] = False,
    feedback: Annotated[
        bool, typer.Option(help="M1 and M3 reuse corrections from the feedback store.")
    ] = True,
    evidence: Annotated[
        bool,
        typer.Option(
            "--evidence",
            help="Beyond the paper: posterior confidences from corrections and outcomes, "
            "and never repeat an attempt the evidence says must fail.",
        ),
    ] = False,
    out_dir: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Write summary.json, bites.csv, charts, sessions.sqlite and report.md "
            "(the paper's claims beside the measured findings, the sensitivity of the "
            "modelled ones, and with --power the participants each finding needs).",
        ),
    ] = None,
    weights: WeightsOpt = None,
    calibration: CalibrationOpt = None,
    interval_rule: IntervalRuleOpt = "paper",
    power: Annotated[
        bool,
        typer.Option(
            "--power",
            help="Also estimate, per finding, the effect size and the smallest number of "
            "participants giving 80% power (bootstrap over participants, two-sided "
            "Wilcoxon, alpha 0.05): into report.md with --out, summary['power'] with "
            "--json, else a table. Needs at least 2 participants.",
        ),
    ] = False,
    power_replicates: Annotated[
        int,
        typer.Option(help=f"With --power: bootstrap replicates per n (at least {MIN_REPLICATES})."),
    ] = MIN_REPLICATES,
    power_max_n: Annotated[
        int,
        typer.Option(
            help="With --power: the largest number of participants searched (a finding "
            "that needs more reads '> N').",
        ),
    ] = POWER_MAX_N,
    workers: Annotated[
        int | None,
        typer.Option(
            help="Worker processes, each playing whole participants (default: all "
            "cores, at most one per participant; 1: serial, in this process). The "
            "results and the session log are the same for any number.",
        ),
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """The simulated user study: objective metrics and modelled questionnaires per
    method, Wilcoxon tests, the paper's claims with verdicts, charts."""
    check_interval_rule(interval_rule)
    if workers is not None and workers < 1:
        raise fail(f"--workers must be >= 1, got {workers}")
    power_config = _power_options(ctx, power, participants, seed, power_replicates, power_max_n)
    need_feeding_extra()
    from modularhil.feeding.analysis.statistics import METRICS
    from modularhil.feeding.foods import PLATES
    from modularhil.feeding.study import (
        METHOD_LABELS,
        METHODS,
        StudyConfig,
        default_workers,
        run_study,
        study_summary,
    )
    from modularhil.interfaces.sessionlog import SessionLog
    from modularhil.sqlitefiles import remove_database

    try:
        config = StudyConfig(
            plates=_split(plates, "plate", PLATES),
            methods=_split(methods, "method", METHODS),
            participants=participants,
            seed=seed,
            heterogeneity=heterogeneity,
            feedback=feedback,
            evidence=evidence,
            interval_rule=interval_rule,
        )
    except ValueError as e:
        raise fail(str(e)) from None
    backends = load_backends(weights)
    confidences = load_confidences(calibration, interval_rule)
    log = None
    if out_dir is not None:
        output_folder(out_dir, "--out")
        db = out_dir / "sessions.sqlite"
        remove_database(db)
        log = SessionLog(db)
    from rich.progress import Progress

    total = config.participants * len(config.methods) * len(config.plates)
    try:
        with Progress(console=out, transient=True, disable=as_json) as bar:
            task = bar.add_task("plates", total=total)
            result = run_study(
                config,
                backends,
                confidences,
                log=log,
                workdir=out_dir,
                progress=lambda done, _t: bar.update(task, completed=done),
                workers=workers or default_workers(config.participants),
            )
    finally:
        if log is not None:
            log.close()
    rows = [r.__dict__ for r in result.rows]
    summary = study_summary(result)
    claims, sens, powers = _claims_and_power(result, summary, rows, power_config)
    if out_dir is not None:
        _write_outputs(out_dir, summary, rows, config.methods, METRICS, METHOD_LABELS)
        report = _study_report(config, claims, sens, powers)
        (out_dir / "report.md").write_text(report, encoding="utf-8")
    if as_json:
        sys.stdout.write(json.dumps(summary, indent=2) + "\n")
        return
    _print_summary(summary, config.methods, METHOD_LABELS)
    _print_claims(claims)
    if powers is not None:
        _print_power(powers)
    if out_dir is not None:
        out.print(
            f"wrote {out_dir}/summary.json, bites.csv, objective.png, sessions.sqlite, report.md"
        )


def _power_options(
    ctx: typer.Context,
    power: bool,
    participants: int,
    seed: int,
    replicates: int,
    max_n: int,
) -> Any:
    """The power analysis's settings, checked before the study runs (None without
    --power)."""
    if not power:
        for name in ("power_replicates", "power_max_n"):
            if _given(ctx, name):
                raise fail(f"--{name.replace('_', '-')} needs --power")
        return None
    from modularhil.feeding.analysis.power import MIN_N, PowerConfig

    if participants < 2:
        raise fail(
            f"--power needs at least 2 participants (it resamples the participants' paired "
            f"values), got --participants {participants}"
        )
    if replicates < MIN_REPLICATES:
        raise fail(f"--power-replicates must be >= {MIN_REPLICATES}, got {replicates}")
    if max_n < MIN_N:
        raise fail(f"--power-max-n must be >= {MIN_N}, got {max_n}")
    return PowerConfig(seed=seed, replicates=replicates, max_n=max_n)


def _claims_and_power(
    result: Any, summary: dict[str, Any], rows: list[dict[str, Any]], power_config: Any
) -> tuple[list[Any], list[Any], list[Any] | None]:
    """The paper's claims measured on the study (into summary["claims"]), the
    sensitivity of the modelled ones (summary["sensitivity"]) and, with a power
    config, the power analysis (summary["power"])."""
    from modularhil.feeding.analysis.claims import (
        claims_json,
        evaluate_claims,
        paired,
        participant_values,
    )
    from modularhil.feeding.analysis.power import required_participants
    from modularhil.feeding.analysis.sensitivity import FACTORS, sensitivity

    config = result.config
    claims = evaluate_claims(summary, config, rows)
    summary["claims"] = claims_json(claims, config)
    sens = sensitivity(result, claims) if hasattr(result, "likert") else []
    summary["sensitivity"] = {
        "factors": list(FACTORS),
        "modelled": True,
        "findings": [r.to_dict() for r in sens],
    }
    if power_config is None:
        return claims, sens, None
    values = participant_values(summary, rows)
    findings = [
        (c.claim.id, c.claim.metric, c.claim.a, c.claim.b, c.claim.sign, c.p)
        for c in claims
        if c.verdict != "not measured"
    ]
    basis = "claims"
    if not findings:  # no claim applies: every overall test, in its observed direction
        basis = "tests"
        for t in summary["tests"]:
            a, b = paired(values, t["metric"], t["a"], t["b"])
            diff = sum(a) - sum(b)
            if a and diff != 0:
                name = f"{t['a']}-vs-{t['b']}-{t['metric']}"
                findings.append((name, t["metric"], t["a"], t["b"], 1 if diff > 0 else -1, t["p"]))
    powers = []
    for name, metric, a_name, b_name, sign, p in findings:
        a, b = paired(values, metric, a_name, b_name)
        if len(a) >= 2:
            powers.append(required_participants(name, a, b, sign, power_config, p))
    summary["power"] = {
        "config": power_config.to_dict(),
        "basis": basis,
        "method": "bootstrap over participants (paired values resampled with replacement), "
        "two-sided Wilcoxon signed-rank (scipy's choice of exact, permutation or normal "
        "approximation), power = share of replicates with p < alpha in the expected "
        "direction; effect sizes: matched-pairs rank-biserial r and Cohen's d_z",
        "findings": [r.to_dict() for r in powers],
    }
    return claims, sens, powers


def _study_report(config: Any, claims: list[Any], sens: list[Any], powers: list[Any] | None) -> str:
    """report.md: the design, the claims table, the sensitivity and the power lines."""
    from modularhil.feeding.analysis.claims import STUDIES, claims_markdown, design_note
    from modularhil.feeding.analysis.power import power_markdown
    from modularhil.feeding.analysis.sensitivity import sensitivity_markdown
    from modularhil.feeding.analysis.statistics import MODELLED_LABEL

    c = config
    studies = sorted({r.claim.study for r in claims}, key=list(STUDIES).index)
    lines = [
        "# Simulated user study against the paper's claims",
        "",
        f"> **MODELLED QUESTIONNAIRE: the questionnaire scores are {MODELLED_LABEL}.** "
        "Mental/physical "
        "demand, effort, subjective success and satisfaction come from the Likert response "
        "model applied to what each simulated participant experienced; a verdict on them "
        "says what that model implies, not what people would answer. The model, its "
        "parameters and their sources: docs/participant-model.md (in the modularhil "
        "repository). The objective metrics are measured in the simulated plate world.",
        "",
        "## Design",
        "",
        f"- plates: {', '.join(c.plates)}; methods: {', '.join(c.methods)}",
        f"- participants: {c.participants} (simulated); seed {c.seed}; heterogeneity: "
        f"{'yes' if c.heterogeneity else 'no'}; feedback: {'on' if c.feedback else 'off'}; "
        f"evidence-aware: {'on' if c.evidence else 'off'}",
        f"- {c.bites_per_plate} bites per plate, at most {c.attempts_per_bite} attempts per "
        f"bite; interval rule: {c.interval_rule}",
    ]
    if studies:
        for s in studies:
            note = design_note(STUDIES[s], c.plates, c.participants)
            lines.append(f"- compared with the paper's {STUDIES[s].title} ({s}): {note}")
    else:
        lines.append("- no study of the paper has this design (heterogeneity, plates, methods)")
    lines += [
        "",
        "## Findings beside the paper's claims",
        "",
        "a is ours, b the baseline; means over participants; p: two-sided Wilcoxon "
        "signed-rank over participants (* p < 0.05); effect size: r = matched-pairs "
        "rank-biserial correlation, d_z = mean / sd of the paired differences (a - b). "
        "Verdicts: supported (expected direction, and significant where the paper says "
        "so), direction only (expected direction, not significant where the paper says "
        "significant), contradicted (opposite direction, significant), not supported "
        "(otherwise), not measured (metric absent). Rules: docs/study-report.md.",
        "",
        claims_markdown(claims),
        "## Sensitivity of the modelled findings",
        "",
        sensitivity_markdown(sens),
        "## Power",
        "",
    ]
    if powers is None:
        lines.append("Not computed (run with --power).\n")
    else:
        lines.append(power_markdown(powers))
    return "\n".join(lines)


def _print_claims(claims: list[Any]) -> None:
    from rich.table import Table

    from modularhil.feeding.analysis.claims import format_p

    if not claims:
        out.print("No claim of the paper applies to this design.")
        return
    table = Table(title="The paper's claims (questionnaire items: MODELLED, not data)")
    for h in ("finding", "metric", "a vs b", "p", "verdict"):
        table.add_column(h)
    for r in claims:
        c = r.claim
        ma = "n/a" if r.mean_a is None else f"{r.mean_a:.2f}"
        mb = "n/a" if r.mean_b is None else f"{r.mean_b:.2f}"
        metric = c.metric + (" (modelled)" if r.modelled else "")
        table.add_row(c.id, metric, f"{ma} vs {mb} ({c.direction})", format_p(r.p), r.verdict)
    out.print(table)


def _print_power(powers: list[Any]) -> None:
    from rich.table import Table

    from modularhil.feeding.analysis.power import format_effect

    if not powers:
        out.print("No finding to analyse for power.")
        return
    cfg = powers[0].config
    table = Table(
        title=f"Participants for {cfg.target:.0%} power (bootstrap, {cfg.replicates} "
        f"replicates, alpha {cfg.alpha:g})"
    )
    for h in ("finding", "effect size", "p", "n needed", "power at study n"):
        table.add_column(h)
    for r in powers:
        p = "n/a" if r.p is None else f"{r.p:.4f}"
        at = "n/a" if r.power_at_observed is None else f"{r.power_at_observed:.2f}"
        table.add_row(r.finding, format_effect(r.effect), p, r.required_text, at)
    out.print(table)


def _write_outputs(
    out_dir: Path,
    summary: dict[str, Any],
    rows: list[dict[str, Any]],
    methods: tuple[str, ...],
    metrics: tuple[str, ...],
    labels: dict[str, str],
) -> None:
    import csv

    from modularhil.feeding.analysis.charts import bar_chart

    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    with (out_dir / "bites.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["participant"])
        w.writeheader()
        w.writerows(rows)
    short = {m: labels[m].split(" (")[0] for m in methods}
    bar_chart(summary, metrics, out_dir / "objective.png", "Objective metrics (all plates)", short)
    for plate, block in summary["plates"].items():
        bar_chart(block, metrics, out_dir / f"objective-{plate}.png", plate, short)


def _print_summary(
    summary: dict[str, Any], methods: tuple[str, ...], labels: dict[str, str]
) -> None:
    from rich.table import Table

    table = Table(title="Simulated user study (mean ± sd over participants)")
    table.add_column("method")
    for h in ("queries / plate", "executions / plate", "successful bites / plate"):
        table.add_column(h, justify="right")
    for m in methods:
        cells = []
        for x in ("queries_per_plate", "executions_per_plate", "successful_bites_per_plate"):
            d = summary["methods"][m][x]
            sd = "" if d["sd"] is None else f" ± {d['sd']:.2f}"
            cells.append(f"{d['mean']:.2f}{sd}")
        table.add_row(labels[m], *cells)
    out.print(table)
    tests = Table(title="Wilcoxon signed-rank tests (two-sided, alpha 0.05)")
    for h in ("a", "b", "metric", "W", "p"):
        tests.add_column(h)
    for t in summary["tests"]:
        p = (
            "n/a (no differences)"
            if t["p"] is None
            else f"{t['p']:.4f}{' *' if t['significant'] else ''}"
        )
        w = "" if t["statistic"] is None else f"{t['statistic']:.1f}"
        tests.add_row(t["a"], t["b"], t["metric"], w, p)
    out.print(tests)


def _brief(module: str, value: dict[str, Any]) -> str:
    """A module's own part of an output or answer, rounded for reading."""
    from modularhil.feeding.modules import OUTPUT_KEY, FeedingModule

    key = OUTPUT_KEY[FeedingModule(module)]
    v = value.get(key)
    text = "(" + ", ".join(f"{x:.0f}" for x in v) + ")" if isinstance(v, list) else str(v)
    if module == FeedingModule.BOUNDING_BOX and value.get("food"):
        text += f" around {value['food']}"
    return text


@feeding_app.command("demo")
def demo(
    plate: Annotated[str, typer.Option(help="Plate to eat from.")] = "savory-salad",
    seed: SeedOpt = 0,
    method: Annotated[str, typer.Option(help="ours, never, always or confidence.")] = "ours",
    bites: Annotated[int, typer.Option(help="Items to acquire.")] = 5,
    heterogeneity: Annotated[
        bool, typer.Option("--heterogeneity", help="Use the faulty food detector.")
    ] = False,
    out_dir: Annotated[
        Path | None, typer.Option("--out", help="Write the annotated attempt images here.")
    ] = None,
    weights: WeightsOpt = None,
    calibration: CalibrationOpt = None,
) -> None:
    """One plate with a simulated user, step by step: confidences, choices, queries,
    answers, executions and outcomes (and the annotated images with --out)."""
    need_feeding_extra()
    from rich.markup import escape

    from modularhil.events import ExecutionEvent, ForwardPass, QueryEvent
    from modularhil.feeding.foods import PLATES
    from modularhil.feeding.participant import sample_profiles
    from modularhil.feeding.pipeline import BiteAcquisition
    from modularhil.feeding.plate import generate_plate
    from modularhil.feeding.study import (
        METHOD_LABELS,
        METHODS,
        PLANNER,
        SimulatedBites,
        build_method,
        play_plate,
    )
    from modularhil.images import write_png

    if plate not in PLATES:
        raise fail(f"unknown plate {plate!r} (choose from {', '.join(PLATES)})")
    if method not in METHODS:
        raise fail(f"unknown method {method!r} (choose from {', '.join(METHODS)})")
    if bites < 1:
        raise fail("--bites must be >= 1")
    import tempfile

    import numpy as np

    from modularhil.feedback import FeedbackStore

    tmp = tempfile.TemporaryDirectory()
    store = FeedbackStore(Path(tmp.name) / "feedback.sqlite")
    pipeline = BiteAcquisition(
        load_backends(weights),
        load_confidences(calibration),
        heterogeneity=heterogeneity,
        feedback=store,
    )
    selector, algorithm = build_method(method)
    world = generate_plate(plate, seed)
    profile = sample_profiles(1, seed)[0]
    if out_dir is not None:
        output_folder(out_dir, "--out")
        write_png(out_dir / "plate.png", world.image)
    out.print(
        f"[bold]{plate}[/bold] (seed {seed}): {len(world.visible_items())} items of "
        f"{', '.join(world.foods)}; method {METHOD_LABELS[method]}"
    )

    def show(b: int, e: Any) -> None:
        if isinstance(e, ForwardPass):
            parts = []
            for name in e.recomputed:
                v = e.outputs[name] or {}
                mark = " (retrieved)" if v.get("retrieved") else ""
                c = e.confidences[name]
                parts.append(f"{name}={escape(_brief(name, v))}{mark} \\[c={c:.2f}]")
            out.print(f"  t={e.t} forward: " + "; ".join(parts))
        elif isinstance(e, QueryEvent):
            a = e.answer or {}
            out.print(
                f"  t={e.t} [yellow]ask[/yellow] {e.module} (cost {e.cost:.2f}) -> "
                + escape(_brief(e.module, a))
            )
        elif isinstance(e, ExecutionEvent):
            ok = "[green]success[/green]" if e.success else "[red]failure[/red]"
            out.print(f"  t={e.t} [cyan]execute[/cyan] -> {ok}")

    def rng_for(b: int, stream: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence([seed, b, stream]))

    def on_event(b: int, e: Any) -> None:
        if isinstance(e, ForwardPass) and e.t == 0 and len(e.recomputed) == 4:
            out.print(f"[bold]bite {b + 1}[/bold]")
        show(b, e)

    rows = play_plate(
        pipeline,
        world,
        SimulatedBites(profile, rng_for, session="demo", listener=on_event),
        selector,
        algorithm,
        bites=bites,
        images=out_dir,
        planner=method == PLANNER,
    )
    store.close()
    tmp.cleanup()
    n = len(rows)
    ok = sum(r["success"] for r in rows)
    q = sum(r["queries"] for r in rows)
    x = sum(r["executions"] for r in rows)
    out.print(
        f"[bold]{ok}/{n} bites acquired[/bold]; {q} queries, {x} executions "
        f"({q / n:.2f} queries and {x / n:.2f} executions per bite)"
    )
    if out_dir is not None:
        out.print(f"annotated attempt images in {out_dir}")


SESSION_ONLY = ("min_instances", "calibrator", "methods")
"""``feeding calibrate`` options that only apply with --from-sessions."""
PLATE_ONLY = ("plates_per_kind", "seed", "weights")
"""``feeding calibrate`` options that only apply to the plate world."""
MIN_INSTANCES = 10
"""Default of --min-instances (:data:`modularhil.feeding.session_labels.MIN_INSTANCES`)."""


@feeding_app.command("calibrate")
def calibrate(
    ctx: typer.Context,
    out_dir: Annotated[Path, typer.Option("--out", help="Directory for the data and fit.")],
    plates_per_kind: Annotated[
        int, typer.Option(help="Arrangements of each plate kind (each at 2 eating stages).")
    ] = 10,
    seed: SeedOpt = 0,
    weights: WeightsOpt = None,
    from_sessions: Annotated[
        Path | None,
        typer.Option(
            "--from-sessions",
            help="Calibrate from a session log instead of the plate world: every answered "
            "question labels the module's output at that moment (the raw scores must be in "
            "the log; real and simulated sessions alike).",
        ),
    ] = None,
    min_instances: Annotated[
        int,
        typer.Option(
            min=1,
            help="With --from-sessions: refuse when a module has fewer labelled instances.",
        ),
    ] = MIN_INSTANCES,
    calibrator: Annotated[
        str,
        typer.Option(
            help="With --from-sessions: also fit this calibrator per module (intervals, "
            "conformal, isotonic, temperature) into DIR/calibrators/; "
            "feeding_calibration.json always holds the interval rule, the form "
            "'feeding run --calibration' reads.",
        ),
    ] = "intervals",
    methods: Annotated[
        str | None,
        typer.Option(
            help="With --from-sessions: only sessions of these methods (comma-separated), "
            "e.g. always, whose questions the confidences did not choose.",
        ),
    ] = None,
    interval_rule: IntervalRuleOpt = "paper",
) -> None:
    """Build the four calibration datasets from the plate world and fit the paper's
    interval rule (saved with the reading --interval-rule names): writes
    calibration.csv and feeding_calibration.json. With --from-sessions, the datasets
    come from a session log's answered questions."""
    check_interval_rule(interval_rule)
    need_feeding_extra()
    given = {name for name in (*SESSION_ONLY, *PLATE_ONLY) if _given(ctx, name)}
    if from_sessions is not None:
        wrong = sorted(given & set(PLATE_ONLY))
        if wrong:
            raise fail(
                f"--{wrong[0].replace('_', '-')} applies to the plate world, not to --from-sessions"
            )
        _calibrate_from_sessions(
            out_dir, from_sessions, min_instances, calibrator, methods, interval_rule
        )
        return
    wrong = sorted(given & set(SESSION_ONLY))
    if wrong:
        raise fail(f"--{wrong[0].replace('_', '-')} needs --from-sessions")
    from rich.progress import Progress

    from modularhil.feeding.calibration_data import (
        build_rows,
        calibration_plates,
        fit_confidences,
        reading_counts,
        readings_markdown,
        write_rows,
    )
    from modularhil.feeding.foods import PLATES

    if plates_per_kind < 2:
        raise fail("--plates-per-kind must be >= 2")
    backends = load_backends(weights)
    output_folder(out_dir, "--out")
    total = plates_per_kind * len(PLATES) * 2
    with Progress(console=out, transient=True) as bar:
        task = bar.add_task("calibration plates", total=total)
        rows = build_rows(
            backends,
            calibration_plates(plates_per_kind, seed=seed),
            progress=lambda n: bar.update(task, completed=n),
        )
    write_rows(rows, out_dir / "calibration.csv")
    conf = fit_confidences(rows, rule=interval_rule)
    conf.save(out_dir / "feeding_calibration.json")
    counts: dict[str, int] = {}
    for r in rows:
        if r["rank"] == 1:
            counts[r["module"]] = counts.get(r["module"], 0) + 1

    for m, params in conf.describe().items():
        top, second = params["top_interval"], params["second_interval"]
        out.print(
            f"{m}: {counts.get(m, 0)} instances; I_top {_fmt_interval(top)}, "
            f"I_second {_fmt_interval(second)}"
        )
    readings = reading_counts(rows, conf)
    _print_readings(readings)
    report = (
        "# Calibration from the plate world\n\n"
        f"{plates_per_kind} arrangements of each plate kind, seed {seed}; "
        f"{len(rows)} rows in calibration.csv.\n\n" + readings_markdown(readings)
    )
    (out_dir / "calibration_report.md").write_text(report, encoding="utf-8")
    out.print(
        f"wrote {out_dir}/calibration.csv, {out_dir}/feeding_calibration.json and "
        f"{out_dir}/calibration_report.md"
    )


def _print_readings(counts: dict[str, dict[str, int]]) -> None:
    """The interval rule's two readings on the calibration instances, as a table."""
    from rich import box
    from rich.table import Table

    from modularhil.feeding.calibration_data import reading_rows

    table = Table(
        title="The interval rule's two readings (calibration instances)",
        box=box.SIMPLE,
        pad_edge=False,
    )
    heads = ("module", "dir", "n", "beyond", "paper 1", "paper 0", "1-sided 1", "1-sided 0")
    for h in heads:
        table.add_column(h, justify="left" if h in ("module", "dir") else "right", no_wrap=True)
    for r in reading_rows(counts):
        table.add_row(*r)
    out.print(table)
    out.print(
        "n: calibration instances; beyond: beyond I_top's confident end (above it; below "
        "it for a lower-is-better score), which the paper's reading gives 0 and the "
        "one-sided reading 1 (unless inside I_second); 1/0: marked confident / not",
        highlight=False,
    )


def _given(ctx: typer.Context, name: str) -> bool:
    """Whether option ``name`` was given (not left at its default). By the source's
    name: typer vendors its own click, whose enum is not click's."""
    source = ctx.get_parameter_source(name)
    return source is not None and source.name != "DEFAULT"


def _fmt_interval(iv: list[float] | None) -> str:
    return "none" if iv is None else f"[{iv[0]:.3g}, {iv[1]:.3g}]"


def _check_out_dir(path: Path) -> None:
    """The checks of :func:`output_folder`, without creating anything (a refused run
    writes nothing)."""
    if path.exists() and not path.is_dir():
        raise fail(f"--out {path}: exists and is not a folder")
    blocking = next((p for p in path.parents if p.exists()), None)
    if blocking is not None and not blocking.is_dir():
        raise fail(f"--out {path}: {blocking} is a file, not a folder")


def _calibrate_from_sessions(
    out_dir: Path,
    log: Path,
    min_instances: int,
    calibrator: str,
    methods: str | None,
    interval_rule: str = "paper",
) -> None:
    """``feeding calibrate --from-sessions``: labels from the log, the interval rule per
    module (and ``calibrator`` beside it), the report with the selection bias."""
    from modularhil.calibration import (
        CALIBRATORS,
        brier_score,
        expected_calibration_error,
        parse_rows,
    )
    from modularhil.feeding.calibration_data import (
        reading_counts,
        readings_markdown,
        write_rows,
    )
    from modularhil.feeding.confidence import DIRECTIONS
    from modularhil.feeding.modules import MODULES
    from modularhil.feeding.session_labels import (
        SELECTION_BIAS,
        SessionLabelError,
        calibration_report,
        fit_session_confidences,
        read_session_labels,
    )
    from modularhil.feeding.study import METHODS

    method = "intervals" if calibrator == "interval" else calibrator
    if method not in CALIBRATORS:
        raise fail(f"unknown --calibrator {calibrator!r} (choose from {', '.join(CALIBRATORS)})")
    chosen = None if methods is None else _split(methods, "method", METHODS)
    _check_out_dir(out_dir)
    try:
        labels = read_session_labels(log, chosen)
    except SessionLabelError as e:
        raise fail(str(e)) from None
    few = labels.below(min_instances)
    if few:
        listed = ", ".join(f"{m} has {n}" for m, n in few.items())
        raise fail(
            f"too few labelled instances in {log}: {listed} (below --min-instances "
            f"{min_instances}); log more answered questions, e.g. always-query sessions"
        )
    hopeless = labels.without_successes()
    if hopeless:
        m = hopeless[0]
        raise fail(
            f"{m}: none of its {len(labels.of(m))} labelled outputs in {log} agreed with "
            "the answer; the interval rule needs at least one"
        )
    try:
        conf = fit_session_confidences(labels, rule=interval_rule)
    except ValueError as e:
        raise fail(f"{log}: cannot fit the interval rule ({e})") from None
    rows = labels.rows()
    extra: dict[str, dict[str, Any]] = {}
    fitted: dict[str, Any] = {}
    if method != "intervals":
        data = parse_rows(rows)
        for m in MODULES:
            try:
                cls = CALIBRATORS[method]
                cal = cls(DIRECTIONS[m]).fit(data[m])
            except ValueError as e:  # temperature scaling needs probability-like scores
                extra[m.value] = {"skipped": str(e)}
                continue
            cal.module = m.value
            fitted[m.value] = cal
            scores, ok = data[m].top, data[m].correct
            c = cal.transform(scores)
            extra[m.value] = {
                "method": method,
                "ECE": f"{expected_calibration_error(c, ok):.4g}",
                "Brier": f"{brier_score(c, ok):.4g}",
                "file": f"calibrators/{m.value}.json",
            }
    output_folder(out_dir, "--out")
    conf.save(out_dir / "feeding_calibration.json")
    write_rows(rows, out_dir / "calibration.csv")
    labels.write_csv(out_dir / "session_labels.csv")
    if fitted:
        (out_dir / "calibrators").mkdir(exist_ok=True)
        for name, cal in fitted.items():
            cal.save(out_dir / "calibrators" / f"{name}.json")
    report = calibration_report(
        labels, conf, source=str(log), minimum=min_instances, extra=extra or None
    )
    readings = reading_counts(rows, conf)
    report += "\n" + readings_markdown(readings)
    (out_dir / "calibration_report.md").write_text(report, encoding="utf-8")
    _print_session_calibration(labels, conf, SELECTION_BIAS)
    _print_readings(readings)
    out.print(
        f"wrote {out_dir}/feeding_calibration.json, calibration.csv, session_labels.csv, "
        "calibration_report.md" + (", calibrators/" if fitted else ""),
        highlight=False,
    )


def _print_session_calibration(labels: Any, conf: Any, bias: str) -> None:
    from rich import box
    from rich.table import Table

    from modularhil.feeding.modules import MODULES

    def pct(x: float | None) -> str:
        return "n/a" if x is None else f"{100 * x:.0f}%"

    table = Table(title="Labels from the session log", box=box.SIMPLE, pad_edge=False)
    for h in ("module", "labels", "agreed", "always", "unsure", "unsure (all)"):
        table.add_column(h, justify="left" if h == "module" else "right", no_wrap=True)
    for m in MODULES:
        b = labels.bias(m)
        mine = labels.of(m)
        table.add_row(
            m.value,
            str(len(mine)),
            str(sum(x.agreed for x in mine)),
            str(b.from_always),
            pct(b.unsure_labelled),
            pct(b.unsure_all),
        )
    out.print(table)
    out.print(
        "labels: answered questions; agreed: the answer confirmed the output; always: "
        "labels from always-query sessions; unsure: calibrated confidence below 0.5 when "
        "asked (labelled outputs, and all logged outputs)",
        highlight=False,
    )
    for m, params in conf.describe().items():
        top, second = params["top_interval"], params["second_interval"]
        out.print(f"{m}: I_top {_fmt_interval(top)}, I_second {_fmt_interval(second)}")
    out.print(f"Selection bias: {bias}", highlight=False)


@feeding_app.command("train")
def train(
    out_path: Annotated[Path, typer.Option("--out", help="Where to write the weights (.npz).")],
    seed: SeedOpt = 0,
) -> None:
    """Train the four offline models on generated plates (reproducible from the seed)."""
    need_feeding_extra()
    from modularhil.feeding.train import train_offline_backends

    path = train_offline_backends(seed=seed, out=output_file(out_path, "--out"))
    out.print(f"wrote {path}")


@feeding_app.command("plate")
def plate_image(
    name: Annotated[str, typer.Argument(help="Plate name.")],
    out_path: Annotated[Path, typer.Option("--out", help="PNG file to write.")],
    seed: SeedOpt = 0,
) -> None:
    """Render one plate of the simulated world as a PNG (with its items listed)."""
    from modularhil.feeding.foods import PLATES
    from modularhil.feeding.plate import generate_plate
    from modularhil.images import write_png

    if name not in PLATES:
        raise fail(f"unknown plate {name!r} (choose from {', '.join(PLATES)})")
    p = generate_plate(name, seed)
    write_png(output_file(out_path, "--out"), p.image)
    for it in p.visible_items():
        out.print(f"item {it.index}: {it.food} at ({it.center[0]:.0f}, {it.center[1]:.0f})")
    out.print(f"wrote {out_path}")
