"""modularhil: human-in-the-loop failure recovery for modular robot policies.

A policy is a :class:`ModuleGraph` of modules with confidences and query costs. At
every recovery step a module selector (:mod:`modularhil.selectors`) names the
module to ask about and a querying algorithm (:mod:`modularhil.querying`) decides
whether to ask or to act; :class:`RecoveryLoop` runs the episode against a
:class:`Human` and an :class:`Executor` and returns an :class:`EpisodeRecord`.
"""

from modularhil.answers import Answer, AnswerCache
from modularhil.driver import (
    EndReason,
    EpisodeWorld,
    Outcome,
    RecoveryPolicy,
    SelectThenAsk,
    drive,
    drive_policy,
)
from modularhil.events import (
    EpisodeEnd,
    EpisodeRecord,
    EpisodeStart,
    Event,
    ExecutionEvent,
    ForwardPass,
    JsonlEventWriter,
    NewState,
    QueryEvent,
    UnansweredQuery,
)
from modularhil.evidence_aware import Belief, EvidenceAware
from modularhil.graph import (
    OBSERVATION_MODELS,
    STATE,
    Gate,
    GraphError,
    Module,
    ModuleGraph,
    PastQuery,
    chain,
)
from modularhil.graphfile import graph_from_dict, graph_from_text, load_graph, save_graph
from modularhil.method import Method
from modularhil.objectives import (
    episode_objective,
    product_of_confidences,
    proxy_objective,
    redundancy_dependent,
    reward_estimate,
    sum_of_uncertainties,
)
from modularhil.querying import (
    ALGORITHMS,
    ExecuteFirst,
    QueryForAll,
    QueryingAlgorithm,
    QueryThenExecute,
    QueryUntilConfident,
    QueryUntilConfidentWorkloadAware,
    RoundState,
    make_algorithm,
)
from modularhil.recovery import (
    Executor,
    Human,
    ModuleOutput,
    ModulePolicy,
    NoAnswer,
    Query,
    RecoveryLoop,
)
from modularhil.selectors import (
    MIP,
    SELECTORS,
    BinaryTreeQuery,
    BruteForce,
    ConfidenceQuery,
    GraphQuery,
    ModuleSelector,
    NeverQuery,
    TopoQuery,
    earliest_min,
    make_selector,
)
from modularhil.view import SelectionView

__version__ = "0.1.0"

__all__ = [
    "ALGORITHMS",
    "MIP",
    "OBSERVATION_MODELS",
    "SELECTORS",
    "STATE",
    "Answer",
    "AnswerCache",
    "Belief",
    "BinaryTreeQuery",
    "BruteForce",
    "ConfidenceQuery",
    "EndReason",
    "EpisodeEnd",
    "EpisodeRecord",
    "EpisodeStart",
    "EpisodeWorld",
    "Event",
    "EvidenceAware",
    "ExecuteFirst",
    "ExecutionEvent",
    "Executor",
    "ForwardPass",
    "Gate",
    "GraphError",
    "GraphQuery",
    "Human",
    "JsonlEventWriter",
    "Method",
    "Module",
    "ModuleGraph",
    "ModuleOutput",
    "ModulePolicy",
    "ModuleSelector",
    "NeverQuery",
    "NewState",
    "NoAnswer",
    "Outcome",
    "PastQuery",
    "Query",
    "QueryEvent",
    "QueryForAll",
    "QueryThenExecute",
    "QueryUntilConfident",
    "QueryUntilConfidentWorkloadAware",
    "QueryingAlgorithm",
    "RecoveryLoop",
    "RecoveryPolicy",
    "RoundState",
    "SelectThenAsk",
    "SelectionView",
    "TopoQuery",
    "UnansweredQuery",
    "chain",
    "drive",
    "drive_policy",
    "earliest_min",
    "episode_objective",
    "graph_from_dict",
    "graph_from_text",
    "load_graph",
    "make_algorithm",
    "make_selector",
    "product_of_confidences",
    "proxy_objective",
    "redundancy_dependent",
    "reward_estimate",
    "save_graph",
    "sum_of_uncertainties",
]
