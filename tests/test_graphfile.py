import json

import pytest

from modularhil import GraphError, graph_from_text, load_graph, save_graph


def test_json_and_yaml_give_the_same_graph(tmp_path):
    data = {
        "expert_confidence": 0.9,
        "modules": [
            {
                "name": "food_type",
                "parents": ["state"],
                "gate": "AND",
                "confidence": 0.9,
                "query_cost": 0.32,
            },
            {
                "name": "box",
                "parents": ["food_type"],
                "gate": "or",
                "confidence": 0.5,
                "query_cost": 0.1,
                "expert_confidence": 0.7,
            },
        ],
    }
    pj = tmp_path / "g.json"
    pj.write_text(json.dumps(data))
    import yaml

    py = tmp_path / "g.yml"
    py.write_text(yaml.safe_dump(data))
    gj, gy = load_graph(pj), load_graph(py)
    assert gj.to_dict() == gy.to_dict()
    assert gj.module("box").gate.value == "OR"
    assert gj.expert_confidences.tolist() == [0.9, 0.7]


def test_save_and_load_round_trip(tmp_path):
    g = graph_from_text(
        '{"name": "x", "modules": [{"name": "a", "parents": "state", "confidence": 0.25, "query_cost": 0.5}]}'
    )
    for suffix in (".json", ".yaml"):
        p = tmp_path / f"out{suffix}"
        save_graph(g, p)
        assert load_graph(p).to_dict() == g.to_dict()


def test_default_gate_is_and():
    g = graph_from_text(
        '{"modules": [{"name": "a", "parents": ["state"], "confidence": 1, "query_cost": 0}]}'
    )
    assert g.is_and.tolist() == [True]


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("[]", "must hold an object"),
        ('{"modules": [], "extra": 1}', "unknown top-level key 'extra'"),
        ('{"modules": [1]}', "module #1: expected an object"),
        (
            '{"modules": [{"name": "a", "parents": ["state"], "query_cost": 0}]}',
            "'a': missing 'confidence'",
        ),
        (
            '{"modules": [{"name": "a", "parents": ["state"], "confidence": 1}]}',
            "'a': missing 'query_cost'",
        ),
        (
            '{"modules": [{"name": "a", "parents": ["state"], "confidence": "high", "query_cost": 0}]}',
            "'a': confidence must be a number",
        ),
        (
            '{"modules": [{"name": "a", "parents": ["state"], "confidence": 1, "query_cost": null}]}',
            "'a': query_cost must be a number",
        ),
        (
            '{"expert_confidence": 2, "modules": [{"name": "a", "parents": ["state"], "confidence": 1, '
            '"query_cost": 0}]}',
            "expert_confidence must be in",
        ),
    ],
)
def test_errors(text, pattern):
    with pytest.raises(GraphError, match=pattern):
        graph_from_text(text)
