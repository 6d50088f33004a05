"""The paper's claims as data, their verdicts, the sensitivity of the modelled ones, and
`feeding study --power --out` writing report.md and the claims into summary.json."""

from __future__ import annotations

import csv
import json
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from modularhil.cli import app
from modularhil.feeding.analysis.claims import (
    CLAIMS,
    STUDIES,
    VERDICTS,
    applicable,
    claims_markdown,
    evaluate_claims,
    participant_values,
    verdict,
)
from modularhil.feeding.analysis.sensitivity import sensitivity, sensitivity_markdown
from modularhil.feeding.analysis.statistics import METRICS, SUBJECTIVE, wilcoxon
from modularhil.feeding.likert import LikertModel
from modularhil.feeding.study import METHODS

LAB = {
    "plates": ["savory-salad", "thanksgiving"],
    "methods": ["ours", "never", "always"],
    "participants": 10,
    "heterogeneity": False,
}


def test_the_claims_are_well_formed_data():
    assert len({c.id for c in CLAIMS}) == len(CLAIMS)
    for c in CLAIMS:
        study = STUDIES[c.study]
        assert c.a == "ours" and c.b in study.methods and c.b in METHODS
        assert c.metric in METRICS or c.metric in SUBJECTIVE
        assert c.direction in ("lower", "higher") and c.wording
    # the paper says "significantly" in the first in-lab study (workload) and the
    # heterogeneity study only; two in-home participants cannot be significant
    assert {c.id for c in CLAIMS if c.significant} == {
        "lab-demand-always",
        "het-bites-confidence",
        "het-demand-confidence",
        "het-queries-confidence",
        "het-satisfaction-confidence",
    }


def test_every_verdict_is_reachable_by_the_rules():
    assert verdict("lower", -0.5, 0.01, True) == "supported"
    assert verdict("higher", 0.5, 0.40, False) == "supported"  # no significance claimed
    assert verdict("lower", -0.5, 0.20, True) == "direction only"
    assert verdict("higher", -0.5, 0.01, False) == "contradicted"
    assert verdict("higher", -0.5, 0.30, True) == "not supported"
    assert verdict("lower", 0.0, None, False) == "not supported"
    assert verdict("lower", None, None, True) == "not measured"
    assert verdict("lower", -0.5, 0.05, True) == "direction only"  # p < alpha, strictly
    reached = {
        verdict(d, diff, p, s)
        for d in ("lower", "higher")
        for diff in (-1.0, 0.0, 1.0, None)
        for p in (0.01, 0.5, None)
        for s in (True, False)
    }
    assert reached == set(VERDICTS)


def test_which_claims_apply_to_a_design():
    lab = applicable(LAB["plates"], LAB["methods"], False)
    assert {c.study for c in lab} == {"in-lab"} and len(lab) == 6
    het = applicable(["savory-salad"], ["ours", "confidence"], True)
    assert {c.study for c in het} == {"heterogeneity"} and len(het) == 4
    home = applicable(["mixed-salad"], ["ours", "never", "always"], False)
    assert {c.study for c in home} == {"in-home"} and len(home) == 5
    # a plate of both, two methods: only the claims comparing those two
    part = applicable(["savory-salad", "mixed-salad"], ["ours", "never"], False)
    assert {c.b for c in part} == {"never"} and {c.study for c in part} == {"in-lab", "in-home"}
    assert applicable(["savory-salad"], ["ours", "confidence"], False) == []  # no heterogeneity
    assert applicable(["fruit-bowl"], LAB["methods"], False) == []


def _summary(
    means: dict[str, dict[str, float]], tests: list[tuple[str, str, str, float | None]]
) -> dict[str, Any]:
    modelled = set(SUBJECTIVE)
    return {
        "methods": {
            m: {x: {"mean": v, "sd": 0.1, "n": 10, "modelled": x in modelled} for x, v in d.items()}
            for m, d in means.items()
        },
        "tests": [
            {"a": a, "b": b, "metric": x, "n": 10, "statistic": 1.0, "p": p} for a, b, x, p in tests
        ],
    }


def test_verdicts_on_a_constructed_summary():
    means = {
        "ours": {"queries_per_plate": 1.0, "successful_bites_per_plate": 0.5},
        "never": {"queries_per_plate": 0.0, "successful_bites_per_plate": 0.9},
        "always": {"queries_per_plate": 4.0, "successful_bites_per_plate": 0.9},
    }
    for m, item in (("ours", 2.0), ("never", 3.0), ("always", 3.5)):
        means[m]["mental_physical_demand"] = item
        means[m]["satisfaction"] = 4.0 if m == "ours" else 3.0
    tests = [
        ("ours", "always", "queries_per_plate", 0.002),
        ("ours", "never", "successful_bites_per_plate", 0.004),  # ours lower: contradicted
        ("always", "ours", "mental_physical_demand", 0.20),  # the order does not matter
        ("ours", "never", "satisfaction", 0.30),
    ]
    out = {r.claim.id: r for r in evaluate_claims(_summary(means, tests), LAB)}
    assert out["lab-queries-always"].verdict == "supported"
    assert out["lab-bites-never"].verdict == "contradicted"
    assert out["lab-demand-always"].verdict == "direction only"  # paper: significantly
    assert out["lab-demand-always"].p == pytest.approx(0.20) and out["lab-demand-always"].modelled
    assert out["lab-satisfaction-never"].verdict == "supported"  # no significance claimed
    assert out["lab-success-never"].verdict == "not measured"  # no subjective_success
    assert "not in the summary" in out["lab-success-never"].note
    sat = out["lab-satisfaction-always"]
    assert sat.verdict == "supported" and sat.p is None and "no test" in sat.note
    assert out["lab-queries-always"].difference == pytest.approx(-3.0)
    assert out["lab-queries-always"].design == "same design"
    table = claims_markdown(list(out.values()))
    assert "paper's wording" in table and table.count("\n| lab-") == 6
    assert "(MODELLED)" in table and "**contradicted**" in table


def test_effect_sizes_come_from_the_rows_and_the_modelled_answers():
    rows = []
    for k, (o, n) in enumerate([(3, 1), (2, 1), (3, 3), (1, 2)]):  # queries per bite
        for method, q in (("ours", o), ("never", n)):
            rows += [
                {"participant": f"P{k}", "method": method, "plate": "savory-salad", "bite": b,
                 "success": b == 0, "queries": q, "executions": 1}
                for b in range(2)
            ]  # fmt: skip
    answers = [
        {"participant": f"P{k}", "method": m, "satisfaction": s}
        for k, (a, b) in enumerate([(5, 2), (4, 4), (3, 1), (4, 2)])
        for m, s in (("ours", a), ("never", b))
    ]
    summary = {"questionnaire": {"answers": answers}}
    values = participant_values(summary, rows)
    assert values["queries_per_plate"]["ours"] == {"P0": 3.0, "P1": 2.0, "P2": 3.0, "P3": 1.0}
    assert values["satisfaction"]["never"]["P2"] == 1.0
    means = {
        m: {x: float(np.mean(list(values[x][m].values()))) for x in values}
        for m in ("ours", "never")
    }
    tests = []
    for x in values:
        parts = sorted(values[x]["ours"])
        _, p = wilcoxon(
            [values[x]["ours"][q] for q in parts], [values[x]["never"][q] for q in parts]
        )
        tests.append(("ours", "never", x, p))
    cfg = {**LAB, "methods": ["ours", "never"], "participants": 4}
    summary = {**_summary(means, tests), "questionnaire": {"answers": answers}}
    out = {r.claim.id: r for r in evaluate_claims(summary, cfg, rows)}
    sat = out["lab-satisfaction-never"].effect
    assert sat is not None and sat.n == 4
    assert sat.rank_biserial == pytest.approx(1.0)  # nobody less satisfied with ours
    d = np.array([3, 0, 2, 2], float)
    assert sat.d_z == pytest.approx(d.mean() / d.std(ddof=1))
    bites = out["lab-bites-never"]
    assert bites.effect is not None and bites.effect.rank_biserial is None  # all equal
    assert bites.verdict == "not supported" and "zero" in bites.note
    assert "4 participants (paper: 10)" in bites.design


class _StubResult:
    """A study whose modelled satisfaction of ours follows satisfaction_per_success."""

    likert = LikertModel()


def _stub_summary(result: Any, likert: LikertModel | None = None) -> dict[str, Any]:
    model = likert or result.likert
    ours = model.satisfaction_per_success - 1.0  # 3 at baseline; 1 at x0.5; 5 at x1.5
    answers = []
    for k in range(6):
        answers.append({"participant": f"P{k}", "method": "ours", "satisfaction": ours})
        answers.append({"participant": f"P{k}", "method": "never", "satisfaction": 2.0})
    _, p = wilcoxon([ours] * 6, [2.0] * 6)
    return {
        "methods": {
            "ours": {"satisfaction": {"mean": ours, "modelled": True}},
            "never": {"satisfaction": {"mean": 2.0, "modelled": True}},
        },
        "tests": [{"a": "ours", "b": "never", "metric": "satisfaction", "n": 6, "p": p}],
        "questionnaire": {"answers": answers},
    }


def test_sensitivity_finds_the_parameter_a_verdict_hangs_on():
    cfg = {**LAB, "methods": ["ours", "never"], "participants": 6}
    base = evaluate_claims(_stub_summary(_StubResult()), cfg)
    assert [c.claim.id for c in base] == [
        "lab-satisfaction-never",
        "lab-success-never",
        "lab-bites-never",
    ]
    rows = sensitivity(_StubResult(), base, summarise=_stub_summary)
    assert {r.claim.id for r in rows} == {"lab-satisfaction-never", "lab-success-never"}
    sat = next(r for r in rows if r.claim.id == "lab-satisfaction-never")
    assert sat.baseline == "supported" and not sat.robust
    assert sat.verdicts["satisfaction_per_success"] == ("contradicted", "supported")
    assert sat.changes() == ["satisfaction_per_success x0.5: contradicted"]
    assert set(sat.verdicts) == set(LikertModel.parameter_names())
    other = next(r for r in rows if r.claim.id == "lab-success-never")
    assert other.robust and other.baseline == "not measured"
    text = sensitivity_markdown(rows)
    assert "NOT robust" in text and "| satisfaction_per_success | C / S |" in text
    assert "lab-success-never: robust" in text


@pytest.fixture(scope="module")
def study_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    args = ["feeding", "study", "--plates", "savory-salad", "--methods", "ours,never"]
    args += ["--participants", "3", "--seed", "2", "--power", "--out", str(out)]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    return out, r.output


def test_the_study_writes_report_md_with_claims_sensitivity_and_power(study_out):
    out, printed = study_out
    report = (out / "report.md").read_text()
    assert "MODELLED QUESTIONNAIRE" in report and "docs/participant-model.md" in report
    assert "| finding | study | paper's wording |" in report
    for cid in ("lab-satisfaction-never", "lab-success-never", "lab-bites-never"):
        assert f"| {cid} |" in report and f"- {cid}:" in report  # table row, power line
    assert "## Sensitivity of the modelled findings" in report
    assert "| satisfaction_per_demand |" in report
    assert "3 participants (paper: 10)" in report
    assert "report.md" in printed and "Participants for 80% power" in printed


def test_summary_json_has_the_claims_and_the_power(study_out):
    out, _ = study_out
    s = json.loads((out / "summary.json").read_text())
    claims = {r["id"]: r for r in s["claims"]["results"]}
    assert set(claims) == {"lab-satisfaction-never", "lab-success-never", "lab-bites-never"}
    for r in claims.values():
        assert r["verdict"] in VERDICTS
        assert r["modelled"] == (r["kind"] == "questionnaire")
        test = next(
            t
            for t in s["tests"]
            if t["metric"] == r["metric"] and {t["a"], t["b"]} == {"ours", "never"}
        )
        assert r["p"] == test["p"]
    assert sum(s["claims"]["verdicts"].values()) == 3
    power = s["power"]
    assert power["config"]["replicates"] >= 200 and power["basis"] == "claims"
    assert {f["finding"] for f in power["findings"]} == set(claims)
    for f in power["findings"]:
        assert f["n_required"] is None or 5 <= f["n_required"] <= 200
    assert len(s["sensitivity"]["findings"]) == 2
    # the effect sizes' pairs are the tests' pairs: the same p from them
    with (out / "bites.csv").open() as fh:
        rows = [{**r, "success": r["success"] == "True"} for r in csv.DictReader(fh)]
    values = participant_values(s, rows)
    for r in claims.values():
        parts = sorted(values[r["metric"]]["ours"])
        a = [values[r["metric"]]["ours"][p] for p in parts]
        b = [values[r["metric"]]["never"][p] for p in parts]
        assert r["effect"]["n"] == len(parts) == 3
        assert wilcoxon(a, b)[1] == r["p"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--participants", "1", "--power"], "--power needs at least 2 participants"),
        (["--power", "--power-replicates", "100"], "--power-replicates must be >= 200"),
        (["--power", "--power-max-n", "3"], "--power-max-n must be >= 5"),
        (["--power-max-n", "50"], "--power-max-n needs --power"),
    ],
)
def test_bad_power_options_are_one_line_before_any_work(tmp_path, args, message):
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["feeding", "study", *args, "--out", str(out)])
    assert r.exit_code == 1 and message in r.output, r.output
    assert len(r.output.strip().splitlines()) == 1 and not out.exists()


def test_without_an_applicable_claim_the_power_covers_every_test():
    from modularhil.cli.feeding import _claims_and_power
    from modularhil.feeding.analysis.power import PowerConfig
    from modularhil.feeding.study import StudyConfig

    class Result:
        config = StudyConfig(
            plates=("savory-salad",), methods=("ours", "confidence"), participants=6
        )
        likert = LikertModel()

    rows = [
        {"participant": f"P{k}", "method": m, "plate": "savory-salad", "bite": 1,
         "success": True, "queries": k + (3 if m == "ours" else 0), "executions": 1}
        for k in range(6)
        for m in ("ours", "confidence")
    ]  # fmt: skip
    values = participant_values({}, rows)
    tests = []
    for x in METRICS:
        parts = sorted(values[x]["ours"])
        a = [values[x]["ours"][p] for p in parts]
        b = [values[x]["confidence"][p] for p in parts]
        tests.append({"a": "ours", "b": "confidence", "metric": x, "n": 6, "p": wilcoxon(a, b)[1]})
    summary: dict[str, Any] = {"methods": {}, "tests": tests}
    claims, sens, powers = _claims_and_power(Result(), summary, rows, PowerConfig(seed=1))
    assert claims == [] and sens == [] and summary["claims"]["results"] == []
    assert summary["power"]["basis"] == "tests"
    # only queries differ (ours asks 3 more each time): the one finding, and it is easy
    assert [p.finding for p in powers] == ["ours-vs-confidence-queries_per_plate"]
    assert powers[0].sign == 1 and powers[0].n_required is not None
    assert powers[0].n_required <= 7
