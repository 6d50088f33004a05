"""``modularhil calibrate fit | apply | report``."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from modularhil.calibration import (
    CALIBRATORS,
    CalibrationDataError,
    IntervalCalibrator,
    ModuleData,
    brier_score,
    expected_calibration_error,
    load_calibration,
    load_calibrator,
    reliability_bins,
)
from modularhil.calibration.base import Calibrator
from modularhil.cli.common import app, fail, out, output_file, output_folder
from modularhil.cli.options import JsonOpt, finite

calibrate_app = typer.Typer(
    help="Calibrate module confidences: fit a calibrator, apply it, report its reliability.",
    no_args_is_help=True,
)
app.add_typer(calibrate_app, name="calibrate")


def _read_error(path: Path, e: Exception) -> typer.Exit:
    """One line for a data file that cannot be read at all (binary, a folder, ...)."""
    if isinstance(e, UnicodeDecodeError):
        return fail(f"{path}: not a text (UTF-8) CSV file")
    if isinstance(e, csv.Error):
        return fail(f"{path}: not a readable CSV file ({e})")
    if isinstance(e, IsADirectoryError):
        return fail(f"{path}: is a folder, not a file")
    if path.suffix.lower() == ".parquet":
        return fail(f"{path}: not a readable Parquet file")
    if isinstance(e, OSError):
        return fail(f"{path}: cannot read ({e.strerror or e.__class__.__name__})")
    return fail(f"{path}: cannot read ({e.__class__.__name__})")


def _module_data(path: Path, module: str | None) -> ModuleData:
    try:
        data = load_calibration(path)
    except CalibrationDataError as e:
        raise fail(str(e)) from None
    except (OSError, ValueError, csv.Error) as e:  # binary, garbage, a folder, ...
        raise _read_error(path, e) from None
    if module is None:
        if len(data) > 1:
            raise fail(
                f"{path} holds several modules ({', '.join(data)}): choose one with --module"
            )
        return next(iter(data.values()))
    if module not in data:
        raise fail(f"{path}: no module {module!r} (modules: {', '.join(data)})")
    return data[module]


def _load_cal(path: Path) -> Calibrator:
    if not path.exists():
        raise fail(f"{path}: no such file")
    try:
        return load_calibrator(path)
    except UnicodeDecodeError:
        raise fail(f"{path}: not a calibrator file (not UTF-8 text)") from None
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        raise fail(f"{path}: not a calibrator file ({e.__class__.__name__}: {e})") from None


@calibrate_app.command("fit")
def fit(
    data: Annotated[Path, typer.Argument(help="Calibration data (CSV/Parquet; see the docs).")],
    out_file: Annotated[
        Path,
        typer.Option(
            "--out", help="Where to write the calibrator (JSON; missing folders are created)."
        ),
    ],
    method: Annotated[
        str, typer.Option(help=f"Calibration method: {', '.join(CALIBRATORS)}.")
    ] = "intervals",
    module: Annotated[
        str | None, typer.Option(help="Module to fit (if the file has several).")
    ] = None,
    direction: Annotated[
        str, typer.Option(help="higher: larger scores are more confident; lower: e.g. variance.")
    ] = "higher",
    alpha: Annotated[
        float,
        typer.Option(
            help="Conformal miscoverage level, in (0, 1).",
            callback=finite(0, 1, lo_open=True, hi_open=True),
        ),
    ] = 0.1,
) -> None:
    """Fit a calibrator to a module's calibration data and save it as JSON."""
    if method not in CALIBRATORS:
        raise fail(f"unknown method {method!r} (choose from {', '.join(CALIBRATORS)})")
    if out_file.is_dir():
        raise fail(f"--out {out_file}: is a folder, not a file")
    md = _module_data(data, module)
    try:
        cls = CALIBRATORS[method]
        cal = cls(direction, alpha) if method == "conformal" else cls(direction)  # type: ignore[call-arg]
        cal.fit(md)
    except ValueError as e:
        raise fail(str(e)) from None
    output_file(out_file, "--out")
    try:
        cal.save(out_file)
    except OSError as e:
        raise fail(f"--out {out_file}: cannot write ({e.strerror or e})") from None
    out.print(
        f"fitted {method} on {len(md.instances)} instances of {md.module!r} -> {out_file}\n"
        f"{json.dumps(cal.params())}",
        highlight=False,
    )


def _read_scores(path: Path) -> list[float]:
    if not path.exists():
        raise fail(f"{path}: no such file")
    try:
        with path.open(newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            if "score" not in (reader.fieldnames or []):
                raise fail(f"{path}: needs a 'score' column")
            scores = []
            for n, row in enumerate(reader, start=2):
                try:
                    x = float(row["score"])
                except (TypeError, ValueError):
                    raise fail(f"{path}: row {n}: score {row['score']!r} is not a number") from None
                if not np.isfinite(x):
                    raise fail(f"{path}: row {n}: score must be finite")
                scores.append(x)
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise _read_error(path, e) from None
    return scores


@calibrate_app.command("apply")
def apply(
    calibrator: Annotated[Path, typer.Argument(help="A calibrator written by 'calibrate fit'.")],
    scores: Annotated[Path, typer.Argument(help="CSV with a 'score' column, one row per output.")],
    normalised: Annotated[
        bool, typer.Option(help="Intervals only: print c*/c_max instead of the 0/1 confidence.")
    ] = False,
    as_json: JsonOpt = False,
) -> None:
    """Calibrated confidences for raw scores, in row order."""
    cal = _load_cal(calibrator)
    raw = _read_scores(scores)
    if normalised:
        if not isinstance(cal, IntervalCalibrator):
            raise fail("--normalised needs an intervals calibrator")
        conf = cal.normalised(raw)
    else:
        conf = cal.transform(raw)
    values = [int(c) if cal.method == "intervals" and not normalised else float(c) for c in conf]
    if as_json:
        typer.echo(json.dumps(values))
        return
    from rich.table import Table

    table = Table(title=f"{cal.method} calibrator ({cal.module or 'module'})")
    table.add_column("row", justify="right")
    table.add_column("score", justify="right")
    table.add_column("confidence", justify="right")
    for i, (s, c) in enumerate(zip(raw, values, strict=True), 1):
        table.add_row(str(i), f"{s:g}", f"{c:g}")
    out.print(table)


@calibrate_app.command("report")
def report(
    data: Annotated[Path, typer.Argument(help="Calibration data to evaluate on.")],
    calibrator: Annotated[Path, typer.Argument(help="A calibrator written by 'calibrate fit'.")],
    out_dir: Annotated[
        Path, typer.Option("--out", help="Folder for the report (created if missing).")
    ] = Path("out/calibration"),
    module: Annotated[str | None, typer.Option(help="Module (if the file has several).")] = None,
    bins: Annotated[int, typer.Option(min=1, max=1000, help="Reliability bins (1 to 1000).")] = 10,
) -> None:
    """Reliability of a calibrator on data: ECE, Brier score, a table and a diagram."""
    if out_dir.exists() and not out_dir.is_dir():
        raise fail(f"--out {out_dir}: exists and is not a folder")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise fail("the diagram needs matplotlib: pip install 'modularhil[experiments]'") from None
    cal = _load_cal(calibrator)
    md = _module_data(data, module or (cal.module or None))
    conf = cal.transform(md.top)
    correct = md.correct
    ece = expected_calibration_error(conf, correct, bins)
    brier = brier_score(conf, correct)
    rows = reliability_bins(conf, correct, bins)
    output_folder(out_dir, "--out")  # after every check: a refused run writes nothing
    with (out_dir / "reliability.csv").open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    summary = {
        "module": md.module,
        "method": cal.method,
        "instances": len(md.instances),
        "accuracy": float(np.mean(correct)),
        "mean_confidence": float(np.mean(conf)),
        "ece": ece,
        "brier": brier,
    }
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    filled = [r for r in rows if r["count"]]
    ax.plot([0, 1], [0, 1], ls="--", color="grey", lw=1, label="perfect calibration")
    ax.bar(
        [(r["lo"] + r["hi"]) / 2 for r in filled],
        [r["accuracy"] for r in filled],
        width=1.0 / bins * 0.9,
        alpha=0.6,
        label="accuracy per bin",
    )
    ax.plot(
        [r["confidence"] for r in filled],
        [r["accuracy"] for r in filled],
        "o-",
        color="C3",
        label="mean confidence vs accuracy",
    )
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("calibrated confidence")
    ax.set_ylabel("fraction correct")
    ax.set_title(f"{md.module}: {cal.method}, ECE {ece:.3f}, Brier {brier:.3f}", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(out_dir / "reliability.png", dpi=130)
    plt.close(fig)
    from rich.table import Table

    table = Table(title=f"{md.module}: {cal.method} on {len(md.instances)} instances")
    for col in ("bin", "count", "mean confidence", "accuracy"):
        table.add_column(col, justify="right")
    for r in rows:
        if r["count"]:
            table.add_row(
                f"[{r['lo']:.1f}, {r['hi']:.1f})",
                f"{r['count']:.0f}",
                f"{r['confidence']:.3f}",
                f"{r['accuracy']:.3f}",
            )
    out.print(table)
    out.print(
        f"accuracy {summary['accuracy']:.3f}, mean confidence {summary['mean_confidence']:.3f}, "
        f"ECE {ece:.4f}, Brier {brier:.4f} -> {out_dir}",
        highlight=False,
    )
