"""``modularhil advise`` and ``modularhil ros advisor``: the decision service any
modular robot can call, over HTTP, JSON Lines on stdio, or ROS 1 topics
(docs/advisor.md)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from modularhil.advisor.service import Advisor
from modularhil.cli.common import app, err, fail, load_or_fail
from modularhil.cli.options import AlgorithmOpt, EpsOpt, LambdaOpt, SelectorOpt, TauOpt
from modularhil.cli.ros_common import MasterWaitOpt, need_ros, ros_app
from modularhil.method import Method
from modularhil.ros.middleware import MASTER_WAIT_S

GraphOpt = Annotated[
    Path,
    typer.Option("--graph", help="Module-graph file (.json, .yaml, .yml) of the robot's policy."),
]
HorizonOpt = Annotated[
    int | None,
    typer.Option(
        min=1,
        help="Timesteps per episode, each query and each execution one (default 2(N+1); "
        "a start request may set its own).",
    ),
]
MaxExecutionsOpt = Annotated[
    int | None,
    typer.Option(min=1, help="Executions per episode at most (default: no limit but the horizon)."),
]


def _advisor(
    graph_file: Path,
    selector: str,
    algorithm: str,
    tau: float,
    lam: float,
    eps: float,
    horizon: int | None,
    max_executions: int | None,
) -> Advisor:
    """The advisor the options describe, or one error line."""
    graph = load_or_fail(graph_file)
    try:
        method = Method(selector, algorithm, tau=tau, lam=lam, eps=eps)
        return Advisor(graph, method, horizon=horizon, max_executions=max_executions)
    except ValueError as e:
        raise fail(str(e)) from None


@app.command()
def advise(
    graph_file: GraphOpt,
    selector: SelectorOpt = "graph",
    algorithm: AlgorithmOpt = "quc-wa",
    tau: TauOpt = 0.5,
    lam: LambdaOpt = 1.0,
    eps: EpsOpt = 1.0,
    horizon: HorizonOpt = None,
    max_executions: MaxExecutionsOpt = None,
    http: Annotated[
        bool,
        typer.Option(
            "--http",
            help="Serve POST /advise and GET /health over HTTP on --host:--port (needs the "
            "web extra). Without it: JSON Lines on stdin and stdout.",
        ),
    ] = False,
    host: Annotated[
        str,
        typer.Option(
            help="Interface the HTTP service listens on. The service has no "
            "authentication: expose it beyond 127.0.0.1 only on a trusted network."
        ),
    ] = "127.0.0.1",
    port: Annotated[int, typer.Option(min=1, max=65535, help="Port of the HTTP service.")] = 8770,
) -> None:
    """Serve recovery decisions to a robot: ask about a module, execute, or done.

    The robot sends JSON requests (start, state, decide, answer, unanswered,
    executed, end, status; docs/advisor.md) and gets one JSON reply each. With
    --http they are HTTP POSTs to /advise; otherwise one request per line on stdin,
    one reply per line on stdout, until stdin ends.
    """
    advisor = _advisor(graph_file, selector, algorithm, tau, lam, eps, horizon, max_executions)
    if not http:
        _stdio(advisor)
        return
    from modularhil.advisor.http import WebExtraMissing, serve

    err.print(
        f"advisor: {advisor.method.label} on {advisor.graph.name or graph_file.name} "
        f"({len(advisor.graph)} modules): POST http://{host}:{port}/advise",
        highlight=False,
        soft_wrap=True,
    )
    try:
        serve(advisor, host, port)
    except WebExtraMissing as e:
        raise fail(str(e)) from None


def _stdio(advisor: Advisor) -> None:
    """One reply line per request line, flushed at once (a pipe to a robot process)."""
    for line in sys.stdin:
        if not line.strip():
            continue
        sys.stdout.write(advisor.handle_json(line) + "\n")
        sys.stdout.flush()


@ros_app.command("advisor")
def ros_advisor(
    graph_file: GraphOpt,
    selector: SelectorOpt = "graph",
    algorithm: AlgorithmOpt = "quc-wa",
    tau: TauOpt = 0.5,
    lam: LambdaOpt = 1.0,
    eps: EpsOpt = 1.0,
    horizon: HorizonOpt = None,
    max_executions: MaxExecutionsOpt = None,
    namespace: Annotated[
        str,
        typer.Option(
            help="Topic namespace: requests on NS/request and NS/state, replies on NS/reply."
        ),
    ] = "/modularhil/advisor",
    node_name: Annotated[str, typer.Option(help="Name of the ROS node.")] = "modularhil_advisor",
    master_wait: MasterWaitOpt = MASTER_WAIT_S,
) -> None:
    """The advisor as a ROS 1 node: JSON requests in std_msgs/String on
    /modularhil/advisor/request (and streamed states on .../state), replies on
    .../reply. SIGINT or SIGTERM stops it (exit code 0); a lost ROS master is one
    error line and exit code 1."""
    need_ros()
    advisor = _advisor(graph_file, selector, algorithm, tau, lam, eps, horizon, max_executions)
    from modularhil.ros.advisor_node import AdvisorNode, run
    from modularhil.ros.middleware import MasterLost

    def ready(node: AdvisorNode) -> None:
        t = node.topics
        err.print(
            f"advisor: {advisor.method.label} on {advisor.graph.name or graph_file.name} "
            f"({len(advisor.graph)} modules): requests on {t['request']} and {t['state']}, "
            f"replies on {t['reply']}",
            highlight=False,
            soft_wrap=True,
        )

    try:
        why = run(
            advisor, namespace, node_name=node_name, on_ready=ready, master_wait_s=master_wait
        )
    except MasterLost as e:
        raise fail(str(e)) from None
    err.print(f"advisor: stopped by {why}", highlight=False, soft_wrap=True)
