import numpy as np
import pytest

from modularhil import STATE, Gate, GraphError, Module, ModuleGraph, PastQuery, chain


def m(name, parents, gate="AND", c=1.0, q=0.32, **kw):
    return Module(name, tuple(parents), Gate(gate), c, q, **kw)


def test_topological_order_is_breadth_first_fifo_in_file_order():
    # state -> a, b ; a -> c ; b -> d ; c,d -> e.  DFS would give a, c, ...; BFS gives a, b, c, d.
    g = ModuleGraph(
        (
            m("a", [STATE]),
            m("c", ["a"]),
            m("b", [STATE]),
            m("d", ["b"]),
            m("e", ["c", "d"]),
        )
    )
    assert g.order == ("a", "b", "c", "d", "e")
    assert g.action == "e"


def test_module_waits_for_its_last_parent():
    # x needs a and z; z comes late, so x must follow z.
    g = ModuleGraph((m("a", [STATE]), m("x", ["a", "z"]), m("z", ["a"]), m("y", ["x"])))
    assert g.order == ("a", "z", "x", "y")


def test_children_visited_in_file_order():
    g = ModuleGraph((m("a", [STATE]), m("q", ["a"]), m("p", ["a"]), m("r", ["p", "q"])))
    assert g.order == ("a", "q", "p", "r")


def test_descendants_and_children():
    g = ModuleGraph((m("a", [STATE]), m("b", ["a"]), m("c", ["a"]), m("d", ["b", "c"])))
    assert g.descendants("a") == {"b", "c", "d"}
    assert g.descendants("b") == {"d"}
    assert g.descendants("d") == frozenset()
    assert g.children("a") == ("b", "c")
    assert g.parents("d") == ("b", "c")


def test_arrays_follow_topological_order():
    g = ModuleGraph(
        (
            m("a", [STATE], c=0.5),
            m("c", ["a"], "OR", c=0.3, expert_confidence=0.7),
            m("b", [STATE], c=0.2),
            m("d", ["b", "c"]),
        ),
        expert_confidence=0.9,
    )
    assert g.order == ("a", "b", "c", "d")
    np.testing.assert_array_equal(g.prior_confidence, [0.5, 0.2, 0.3, 1.0])
    np.testing.assert_array_equal(g.is_and, [True, True, False, True])
    np.testing.assert_array_equal(g.expert_confidences, [0.9, 0.9, 0.7, 0.9])


def test_query_cost_may_depend_on_time_and_history():
    seen = []

    def cost(t, history):
        seen.append((t, tuple(history)))
        return 0.1 + 0.05 * len(history) + 0.01 * t

    g = chain(["a", "b"], query_cost=[cost, 0.3])
    h = [PastQuery("a", 0, 0.1)]
    np.testing.assert_allclose(g.costs(2, h), [0.1 + 0.05 + 0.02, 0.3])
    assert seen[-1] == (2, (PastQuery("a", 0, 0.1),))


def test_cost_function_returning_negative_is_an_error():
    g = chain(["a"], query_cost=[lambda t, h: -1.0])
    with pytest.raises(GraphError, match=r"'a'.*query_cost"):
        g.costs(0)


def test_evaluate_gates_with_faults_and_answers():
    g = ModuleGraph(
        (
            m("a", [STATE]),
            m("b", [STATE]),
            m("o", ["a", "b"], "OR"),
            m("x", ["o"]),
        )
    )
    ok = {"a": True, "b": True, "o": True, "x": True}
    assert g.evaluate_gates(ok)["x"] is True
    out = g.evaluate_gates({**ok, "a": False})
    assert out["a"] is False and out["o"] is True and out["x"] is True
    out = g.evaluate_gates({**ok, "a": False, "b": False})
    assert out["o"] is False and out["x"] is False
    # an answer replaces the output, even for a faulty module
    out = g.evaluate_gates({**ok, "a": False, "b": False}, answers={"o": True})
    assert out["x"] is True
    # faulty downstream module outputs False whatever its inputs
    assert g.evaluate_gates({**ok, "x": False})["x"] is False


def _hybrid_graphs():
    from modularhil.sim.generator import STRUCTURES, WorldSetting, sample_trial

    for structure in STRUCTURES:
        for k in range(6):
            yield sample_trial(WorldSetting(modules=12, structure=structure), 0, k).graph


def test_gate_value_scalar_and_packed_forms_agree_with_evaluate_gates():
    """One AND/OR rule: its scalar form (one world) and its packed forms (many worlds
    at once, as Python-int bit sets and as numpy Boolean arrays) give the same outputs."""
    from modularhil.graph import gate_value

    rng = np.random.default_rng(3)
    worlds = 64
    full = (1 << worlds) - 1
    for g in _hybrid_graphs():
        n = len(g.order)
        ok = rng.random((worlds, n)) < 0.7  # correctness, one row per world
        expected = [list(g.evaluate_gates(row).values()) for row in ok]
        bits = [0] * n
        arrays = [np.zeros(worlds, dtype=bool)] * n
        ok_bits = [sum(1 << p for p in range(worlds) if ok[p, i]) for i in range(n)]
        true_row = np.ones(worlds, dtype=bool)
        for i in range(n):
            args = (bool(g.is_and[i]), g.takes_state(i), g.parent_indices(i))
            bits[i] = gate_value(*args, bits, full) & ok_bits[i]
            arrays[i] = gate_value(*args, arrays, true_row) & ok[:, i]
        for p in range(worlds):
            assert [bool(bits[i] >> p & 1) for i in range(n)] == expected[p]
            assert [bool(arrays[i][p]) for i in range(n)] == expected[p]
        assert true_row.all()  # the packed form never changes its inputs
        # the graph's own form and the scalar form on one world
        out = expected[0]
        for i in range(n):
            scalar = gate_value(bool(g.is_and[i]), g.takes_state(i), g.parent_indices(i), out)
            assert scalar is g.gate_value(i, out)
            assert isinstance(scalar, bool)


def test_gate_value_reads_the_state_value():
    from modularhil.graph import gate_value

    outs = [True, False]
    assert gate_value(True, True, [0], outs) is True
    assert gate_value(True, True, [0], outs, state=False) is False
    assert gate_value(True, False, [0], outs, state=False) is True
    assert gate_value(False, True, [1], outs) is True
    assert gate_value(False, True, [1], outs, state=False) is False
    assert gate_value(False, False, [0, 1], outs) is True
    assert gate_value(False, False, [1], outs) is False
    assert gate_value(False, True, [1], [0, 0], state=0b111) == 0b111  # packed: all-true row
    assert gate_value(False, False, [0, 1], [0b001, 0b100], state=0b111) == 0b101
    assert gate_value(True, True, [0, 1], [0b011, 0b110], state=0b111) == 0b010


def test_round_trip_to_dict():
    g = ModuleGraph((m("a", [STATE], c=0.4, q=0.1), m("b", ["a"], "OR", expert_confidence=0.8)))
    from modularhil import graph_from_dict

    g2 = graph_from_dict(g.to_dict())
    assert g2.to_dict() == g.to_dict()


@pytest.mark.parametrize(
    ("mods", "pattern"),
    [
        ((), "empty graph"),
        ((m("a", [STATE]), m("a", [STATE])), "'a': duplicate"),
        ((m("a", ["ghost"]),), "'a': unknown parent 'ghost'"),
        ((m("a", [STATE]), m("b", [STATE])), "more than one leaf"),
        ((m("a", [STATE, "c"]), m("b", ["a"]), m("c", ["b"]), m("d", ["c"])), "cycle"),
    ],
)
def test_invalid_graphs(mods, pattern):
    with pytest.raises(GraphError, match=pattern):
        ModuleGraph(mods)


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"parents": ()}, "missing parents"),
        ({"confidence": 1.5}, r"confidence must be in \[0, 1\]"),
        ({"confidence": float("nan")}, "confidence"),
        ({"query_cost": -0.1}, "query_cost must be >= 0"),
        ({"query_cost": float("nan")}, "query_cost"),
        ({"gate": "XOR"}, "unknown gate 'XOR'"),
        ({"parents": ("bad",), "name": "bad"}, "own parent"),
        ({"name": "state"}, "reserved"),
    ],
)
def test_invalid_modules(kwargs, pattern):
    base = {"name": "a", "parents": (STATE,), "gate": "AND", "confidence": 0.5, "query_cost": 0.3}
    with pytest.raises(GraphError, match=pattern):
        Module(**{**base, **kwargs})


def test_cycle_message_names_the_cycle():
    with pytest.raises(GraphError) as e:
        ModuleGraph(
            (m("a", [STATE]), m("b", ["a", "d"]), m("c", ["b"]), m("d", ["c"]), m("z", ["d"]))
        )
    msg = str(e.value)
    assert "cycle" in msg and "b" in msg and "c" in msg and "d" in msg


def test_replace_changes_numbers_only():
    g = chain(["a", "b"], confidence=[0.5, 0.6], query_cost=0.3)
    h = g.replace(confidence={"a": 0.9}, expert_confidence=0.7)
    assert h.order == g.order
    assert h.module("a").confidence == 0.9 and h.expert_confidence == 0.7
    with pytest.raises(KeyError):
        g.replace(confidence={"nope": 0.1})
