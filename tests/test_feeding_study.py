"""The simulated study's protocol, determinism, log and command line."""

from __future__ import annotations

import json
import sqlite3
from collections import Counter

import pytest
from feeding_fakes import FixedFood, fake_backends, fake_confidences
from typer.testing import CliRunner

from modularhil.cli import app
from modularhil.feeding.likert import LikertModel, modelled_questionnaires
from modularhil.feeding.study import StudyConfig, counterbalanced, run_study, study_summary
from modularhil.interfaces.sessionlog import LIKERT, SessionLog


def small(**kw):
    base = dict(
        plates=("savory-salad", "thanksgiving"),
        methods=("ours", "never", "always"),
        participants=3,
        seed=0,
    )
    return StudyConfig(**{**base, **kw})


@pytest.fixture(scope="module")
def small_study(tmp_path_factory):
    """The small design played once with a log, read by the protocol and block tests:
    (the result, the logged sessions, the logged questionnaires)."""
    tmp_path = tmp_path_factory.mktemp("small_study")
    with SessionLog(tmp_path / "s.sqlite") as log:
        res = run_study(small(), fake_backends(), fake_confidences(), log=log, workdir=tmp_path)
        return res, log.sessions(), log.questionnaires()


def test_protocol_counts_and_counterbalancing(small_study):
    cfg = small()
    res, sessions, questionnaires = small_study
    assert len(sessions) == 3 * 3 * 2
    per = Counter((r.participant, r.method, r.plate) for r in res.rows)
    assert set(per.values()) == {5}  # 5 bites per plate
    assert all(1 <= r.executions <= 3 for r in res.rows if r.queries < 10)
    assert all(r.executions <= 3 for r in res.rows)
    # each method is in each block position once over 3 participants (Latin square)
    blocks = Counter(
        (r.method, r.block) for r in res.rows if r.bite == 1 and r.plate == "savory-salad"
    )
    assert set(blocks.values()) == {1} and len(blocks) == 9
    assert counterbalanced(["a", "b", "c"], 1) == ["b", "c", "a"]
    assert all(r.queries == 0 for r in res.rows if r.method == "never")
    assert all(r.queries >= 4 for r in res.rows if r.method == "always")
    assert all(s["status"] == "completed" and s["interface"] == "simulated" for s in sessions)
    # the questionnaires are modelled from each block's experience, and logged so
    assert len(questionnaires) == 9 and all(q["modelled"] == 1 for q in questionnaires)
    expected = modelled_questionnaires(res.blocks, LikertModel(), seed=cfg.seed)
    logged = {(q["participant"], q["method"]): [q[x] for x in LIKERT] for q in questionnaires}
    assert logged == {(r["participant"], r["method"]): [r[x] for x in LIKERT] for r in expected}
    assert all(1 <= v <= 5 for scores in logged.values() for v in scores)


def test_blocks_hold_what_each_participant_experienced(small_study):
    res = small_study[0]
    assert [(b.participant, b.method) for b in res.blocks] == [
        (p.id, m) for k, p in enumerate(res.profiles) for m in counterbalanced(small().methods, k)
    ]
    for b in res.blocks:
        rows = [r for r in res.rows if (r.participant, r.method) == (b.participant, b.method)]
        assert b.bites == len(rows) == 10 and b.successes == sum(r.success for r in rows)
        assert b.executions == sum(r.executions for r in rows)
        assert b.answered == sum(r.queries for r in rows)
        assert b.asked == b.answered + b.unanswered
        answered_cost = sum(r.query_cost for r in rows)
        assert b.query_cost >= answered_cost - 1e-9
        assert b.failed_attempts == b.executions - b.successes
        assert set(b.plates) == set(small().plates)
        if b.answered:
            assert b.response_times["n"] == b.answered and b.response_times["median_s"] > 1.0
    never = [b for b in res.blocks if b.method == "never"]
    assert all(b.asked == 0 and b.query_cost == 0 for b in never)


def test_same_seed_same_rows_and_the_log_matches(tmp_path):
    cfg = small(participants=2, methods=("ours", "always"))
    a = run_study(cfg, fake_backends(), fake_confidences())
    # a second run of the same seed, this one logged: the same rows (logging changes
    # nothing), and the log holds them
    with SessionLog(tmp_path / "s.sqlite") as log:
        c = run_study(cfg, fake_backends(), fake_confidences(), log=log)
        logged = log.bites()
    assert [r.__dict__ for r in a.rows] == [r.__dict__ for r in c.rows]
    assert a.blocks == c.blocks and study_summary(a) == study_summary(c)
    assert [(r.success, r.queries, r.executions) for r in c.rows] == [
        (bool(x["success"]), x["queries"], x["executions"]) for x in logged
    ]
    con = sqlite3.connect(tmp_path / "s.sqlite")
    kinds = {k for (k,) in con.execute("SELECT DISTINCT kind FROM events")}
    assert {"start", "forward", "query", "execution", "end"} <= kinds


def test_same_plate_for_every_method_of_a_participant():
    cfg = small(participants=2, methods=("ours", "never"))
    with SessionLog(":memory:") as log:
        run_study(cfg, fake_backends(), fake_confidences(), log=log)
        seeds = {
            (s["participant"], s["plate"], s["method"]): s["plate_seed"] for s in log.sessions()
        }
    for p in ("P01", "P02"):
        for plate in cfg.plates:
            assert seeds[(p, plate, "ours")] == seeds[(p, plate, "never")]
    assert seeds[("P01", "savory-salad", "ours")] != seeds[("P02", "savory-salad", "ours")]


def test_feedback_carries_over_plates_within_a_block():
    low = FixedFood([("strawberry", 55.0), ("cherry tomato", 40.0)])
    cfg = small(participants=1, methods=("ours",), plates=("savory-salad",), feedback=True)
    with_fb = run_study(cfg, fake_backends(food=low), fake_confidences())
    without = run_study(
        StudyConfig(**{**cfg.to_dict(), "feedback": False}),
        fake_backends(food=low),
        fake_confidences(),
    )
    assert sum(r.queries for r in with_fb.rows) < sum(r.queries for r in without.rows)


def test_bad_configs_are_refused():
    with pytest.raises(ValueError, match="unknown plate"):
        StudyConfig(plates=("moon-cheese",))
    with pytest.raises(ValueError, match="unknown method"):
        StudyConfig(methods=("psychic",))
    with pytest.raises(ValueError, match="twice"):
        StudyConfig(methods=("ours", "ours"))
    with pytest.raises(ValueError, match="participant"):
        StudyConfig(participants=0)


def test_cli_study_json_shape(tmp_path):
    r = CliRunner().invoke(
        app,
        [
            "feeding",
            "study",
            "--plates",
            "savory-salad",
            "--methods",
            "ours,never",
            "--participants",
            "2",
            "--seed",
            "1",
            "--json",
            "--out",
            str(tmp_path),
        ],
    )
    assert r.exit_code == 0, r.output
    d = json.loads(r.stdout)
    assert set(d["methods"]) == {"ours", "never"}
    for m in d["methods"].values():
        for x in ("queries_per_plate", "executions_per_plate", "successful_bites_per_plate"):
            assert set(m[x]) >= {"mean", "sd"}
    assert set(d["plates"]) == {"savory-salad"}
    # the four questionnaire items per method: modelled, never null
    for m in d["methods"].values():
        for x in LIKERT:
            assert m[x]["modelled"] is True and m[x]["n"] == 2
            assert 1 <= m[x]["mean"] <= 5 and m[x]["sd"] is not None
    q = d["questionnaire"]
    assert q["modelled"] is True and q["label"] == "modelled (simulated participants), not data"
    assert set(q["model"]) == set(LikertModel.parameter_names()) and len(q["answers"]) == 4
    item_tests = [t for t in d["tests"] if t["metric"] in LIKERT]
    assert len(item_tests) == 4 and all(t["modelled"] is True for t in item_tests)
    assert {(t["a"], t["b"]) for t in d["tests"]} == {("ours", "never")}
    assert all(set(t) >= {"a", "b", "metric", "statistic", "p"} for t in d["tests"])
    for f in ("summary.json", "bites.csv", "objective.png", "sessions.sqlite"):
        assert (tmp_path / f).exists()
    with SessionLog(tmp_path / "sessions.sqlite") as log:
        rows = log.questionnaires()
    assert len(rows) == 4 and all(r["modelled"] == 1 and r["effort"] for r in rows)
    bad = CliRunner().invoke(app, ["feeding", "study", "--methods", "ours,psychic"])
    assert bad.exit_code != 0 and "unknown method 'psychic'" in bad.output


def test_cli_demo_prints_the_steps_and_writes_images(tmp_path):
    r = CliRunner().invoke(
        app,
        [
            "feeding",
            "demo",
            "--plate",
            "thanksgiving",
            "--seed",
            "3",
            "--bites",
            "2",
            "--out",
            str(tmp_path),
        ],
    )
    assert r.exit_code == 0, r.output
    assert "bite 1" in r.output and "forward:" in r.output and "[c=" in r.output
    assert "execute ->" in r.output and "bites acquired" in r.output
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert "plate.png" in pngs and any(p.startswith("demo-bite1-") for p in pngs)
    bad = CliRunner().invoke(app, ["feeding", "demo", "--plate", "moon"])
    assert bad.exit_code != 0 and "unknown plate 'moon'" in bad.output


def test_cli_plate_renders_a_png(tmp_path):
    r = CliRunner().invoke(
        app, ["feeding", "plate", "savory-salad", "--out", str(tmp_path / "p.png")]
    )
    assert r.exit_code == 0 and (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"
    assert "cherry tomato" in r.output


class RecordingBites:
    """BiteHooks that record what play_plate asks of them (a simulated person answers)."""

    def __init__(self):
        from modularhil.feeding.participant import sample_profiles
        from modularhil.feeding.study import SimulatedBites, bite_rng

        self.inner = SimulatedBites(
            sample_profiles(1, 0)[0], lambda b, s: bite_rng(0, 0, "savory-salad", b, s), "R"
        )
        self.session = "R"
        self.calls: list[tuple[str, int]] = []
        self.events: list[tuple[int, str]] = []

    def rng(self, bite, stream):
        self.calls.append((f"rng{stream}", bite))
        return self.inner.rng(bite, stream)

    def human(self, world, frame, bite):
        self.calls.append(("human", bite))
        return self.inner.human(world, frame, bite)

    def on_event(self, bite, event):
        self.events.append((bite, event.kind))

    def executor(self, bite, executor):
        self.calls.append(("executor", bite))
        return executor


def test_play_plate_asks_its_hooks_for_each_bite():
    from modularhil.feeding.pipeline import BiteAcquisition
    from modularhil.feeding.plate import generate_plate
    from modularhil.feeding.study import build_method, play_plate

    hooks = RecordingBites()
    pipeline = BiteAcquisition(fake_backends(), fake_confidences())
    rows = play_plate(
        pipeline, generate_plate("savory-salad", 3), hooks, *build_method("always"), bites=2
    )
    assert [r["bite"] for r in rows] == [1, 2]
    for b in (0, 1):
        assert [c for c in hooks.calls if c[1] == b] == [
            ("rng1", b),
            ("human", b),
            ("rng3", b),
            ("executor", b),
        ]
        kinds = [k for bite, k in hooks.events if bite == b]
        assert kinds[0] == "start" and kinds[-1] == "end" and "query" in kinds


def test_the_module_names_are_one_enum_equal_to_the_strings_on_disk():
    from modularhil.feeding.confidence import MODULES
    from modularhil.feeding.modules import MODULE_NAMES, FeedingModule
    from modularhil.feeding.pipeline import BiteAcquisition

    assert MODULE_NAMES == ("food_type", "bounding_box", "skill", "skill_parameters")
    assert tuple(FeedingModule) == MODULES and list(MODULES) == list(MODULE_NAMES)
    assert json.dumps({FeedingModule.SKILL: FeedingModule.FOOD_TYPE}) == '{"skill": "food_type"}'
    graph = BiteAcquisition(fake_backends(), fake_confidences()).graph()
    assert all(type(n) is str for n in graph.order) and tuple(graph.order) == MODULE_NAMES


def test_a_participant_answers_by_module_and_refuses_others():
    import numpy as np

    from modularhil.feeding.participant import ParticipantProfile, SimulatedParticipant
    from modularhil.feeding.plate import generate_plate
    from modularhil.recovery import Query

    p = SimulatedParticipant(
        ParticipantProfile("P1"), generate_plate("savory-salad", 3), np.random.default_rng(0)
    )
    answer = p.answer(Query("food_type", 0, 0.3, {}, {"food": "chicken"}, 0.0))
    assert answer["food"] == "chicken"
    with pytest.raises(ValueError, match="cannot answer about module 'gripper'"):
        p.answer(Query("gripper", 0, 0.3, {}, {}, 0.0))


def test_the_summary_follows_the_likert_model_it_is_given():
    res = run_study(small(participants=4, methods=("ours", "always")), fake_backends(),
                    fake_confidences())  # fmt: skip
    base = study_summary(res)
    assert base["questionnaire"]["model"] == LikertModel().to_dict()
    steep = LikertModel().scaled("demand_per_cost", 3.0)
    summary = study_summary(res, steep)
    assert summary["questionnaire"]["model"]["demand_per_cost"] == pytest.approx(
        3 * LikertModel().demand_per_cost
    )
    demand = "mental_physical_demand"
    for m in ("ours", "always"):  # more weight on workload: never less demand
        assert summary["methods"][m][demand]["mean"] >= base["methods"][m][demand]["mean"]
    assert summary["methods"]["always"][demand]["mean"] > base["methods"]["always"][demand]["mean"]
    # the objective metrics do not depend on the questionnaire model
    for x in ("queries_per_plate", "successful_bites_per_plate"):
        assert summary["methods"]["ours"][x] == base["methods"]["ours"][x]
