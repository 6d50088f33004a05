"""The declared observation model (docs/semantics.md#observation-models): graph files,
the graph itself, the synthetic generator, and the belief the synthetic world picks."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from modularhil.belief import ExactBelief, SampledBelief
from modularhil.belief.filtered import FilteredBelief
from modularhil.graph import OBSERVATION_MODELS, GraphError, ModuleGraph, chain
from modularhil.graphfile import graph_from_dict, graph_from_text, load_graph, save_graph
from modularhil.sim.episode import LogicTrial
from modularhil.sim.evidence_episode import EXACT_UP_TO, gate_belief
from modularhil.sim.generator import STRUCTURES, WorldSetting, sample_trial


def data(**top: object) -> dict[str, object]:
    return {
        "modules": [
            {"name": "a", "parents": ["state"], "confidence": 0.9, "query_cost": 0.3},
            {"name": "b", "parents": ["a"], "gate": "OR", "confidence": 0.6, "query_cost": 0.1},
        ],
        **top,
    }


def test_the_default_is_changed_only() -> None:
    assert OBSERVATION_MODELS[0] == "changed-only"
    assert graph_from_dict(data()).observations == "changed-only"
    assert chain(["a", "b"]).observations == "changed-only"


@pytest.mark.parametrize("model", OBSERVATION_MODELS)
@pytest.mark.parametrize("suffix", [".json", ".yaml", ".yml"])
def test_the_key_survives_a_file_round_trip(tmp_path: Path, model: str, suffix: str) -> None:
    g = graph_from_dict(data(observations=model))
    assert g.observations == model
    path = tmp_path / f"g{suffix}"
    save_graph(g, path)
    back = load_graph(path)
    assert back.observations == model
    assert back.order == g.order
    assert back.to_dict() == g.to_dict()
    text = path.read_text(encoding="utf-8")
    assert ("observations" in text) == (model != "changed-only")


@pytest.mark.parametrize("model", OBSERVATION_MODELS)
def test_the_key_reads_from_json_and_yaml_text(model: str) -> None:
    as_json = graph_from_text(json.dumps(data(observations=model)), fmt="json")
    yaml_text = (
        f"observations: {model}\n"
        "modules:\n"
        "  - {name: a, parents: [state], confidence: 0.9, query_cost: 0.3}\n"
        "  - {name: b, parents: [a], gate: OR, confidence: 0.6, query_cost: 0.1}\n"
    )
    as_yaml = graph_from_text(yaml_text, fmt="yaml")
    assert as_json.observations == as_yaml.observations == model


@pytest.mark.parametrize("bad", ["x", "Changed-Only", "", 3, None, True, ["changed-only"]])
def test_bad_values_are_refused_naming_the_key(bad: object) -> None:
    with pytest.raises(GraphError, match="observations"):
        graph_from_dict(data(observations=bad))
    with pytest.raises(GraphError, match="observations"):
        graph_from_text(json.dumps(data(observations=bad)), fmt="json", source="g.json")


def test_the_graph_refuses_an_unknown_model() -> None:
    good = chain(["a", "b"])
    with pytest.raises(GraphError, match="observations"):
        ModuleGraph(good.modules, observations="x")
    with pytest.raises(GraphError, match="observations"):
        good.replace(observations="x")


def test_to_dict_omits_the_default_and_keeps_the_other() -> None:
    g = chain(["a", "b"], confidence=0.5)
    assert "observations" not in g.to_dict()
    revealed = g.replace(observations="answers-reveal-inputs")
    assert revealed.to_dict()["observations"] == "answers-reveal-inputs"
    assert revealed.order == g.order
    assert list(revealed.prior_confidence) == list(g.prior_confidence)
    assert g.observations == "changed-only"  # replace made a copy
    assert revealed.replace(observations="changed-only").to_dict() == g.to_dict()
    assert revealed.replace(confidence={"a": 0.2}).observations == "answers-reveal-inputs"


@pytest.mark.parametrize("structure", STRUCTURES)
def test_synthetic_graphs_declare_revealed_answers(structure: str) -> None:
    for k in range(3):
        trial = sample_trial(WorldSetting(modules=6, structure=structure), seed=1, trial=k)
        assert trial.graph.observations == "answers-reveal-inputs"


def trial_with(uncertain: int) -> LogicTrial:
    """A synthetic trial whose modules are all uncertain (``uncertain`` of them)."""
    setting = WorldSetting(modules=uncertain + 1, c_high=0.9, c_low=0.2, low=2)
    return LogicTrial(sample_trial(setting, seed=3, trial=0))


def test_gate_belief_follows_the_declared_model() -> None:
    lt = trial_with(5)
    assert isinstance(gate_belief(lt), ExactBelief)
    fb = gate_belief(lt, observations="changed-only")
    assert isinstance(fb, FilteredBelief)
    assert fb.observations == "changed-only"
    planned = gate_belief(lt, filtered=True)
    assert isinstance(planned, FilteredBelief)
    assert planned.observations == "answers-reveal-inputs"


def test_gate_belief_changed_only_refuses_beyond_the_limit() -> None:
    assert isinstance(
        gate_belief(trial_with(EXACT_UP_TO), observations="changed-only"), FilteredBelief
    )
    big = trial_with(EXACT_UP_TO + 1)
    with pytest.raises(ValueError, match=str(EXACT_UP_TO)):
        gate_belief(big, observations="changed-only")
    with pytest.raises(ValueError, match=str(EXACT_UP_TO)):
        gate_belief(big, filtered=True)
    assert isinstance(gate_belief(big, particles=64), SampledBelief)
