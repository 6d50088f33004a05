"""How a person answers the robot: the four questions as data, and the interfaces
that show them (tablet web app, voice, terminal). Applications of the core: the
session runner hands each :class:`~modularhil.recovery.Query` to an
:class:`Interface` through :class:`InterfaceHuman`."""

from modularhil.feeding.session import (
    ResumeError,
    SessionResult,
    SessionSpec,
    load_spec,
    run_session,
)
from modularhil.interfaces.base import (
    STATUSES,
    Interface,
    InterfaceHuman,
    TimeoutPolicy,
)
from modularhil.interfaces.questionnaire import QUESTIONS, parse_questionnaire
from modularhil.interfaces.questions import (
    AnswerError,
    Question,
    make_question,
    normalise_food,
)
from modularhil.interfaces.terminal import TerminalInterface

__all__ = [
    "QUESTIONS",
    "STATUSES",
    "AnswerError",
    "Interface",
    "InterfaceHuman",
    "Question",
    "ResumeError",
    "SessionResult",
    "SessionSpec",
    "TerminalInterface",
    "TimeoutPolicy",
    "load_spec",
    "make_question",
    "normalise_food",
    "parse_questionnaire",
    "run_session",
]
