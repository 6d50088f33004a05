"""One small protocol every human interface implements, and its adapter to the core.

An :class:`Interface` shows a :class:`~modularhil.interfaces.questions.Question`
and returns the validated answer (``question.parse(raw)``), shows the robot's
status, and asks the questionnaire. :class:`InterfaceHuman` is the core's
:class:`~modularhil.recovery.Human` over any interface: it turns each
:class:`~modularhil.recovery.Query` into a question with the application's
:data:`QuestionMaker` for the current episode (e.g. bite acquisition's questions
about the plate as it is now) and applies the timeout policy, the same for every
interface:

- ``act``: after ``seconds`` without an answer the robot acts on its own outputs
  (:class:`~modularhil.recovery.NoAnswer`; the loop executes, nothing is learned);
- ``ask-again``: the question is withdrawn, and put again after ``retry_after_s``.

Either way the person is told what happens (the status line).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, Protocol, runtime_checkable

from modularhil.interfaces.questions import Question
from modularhil.recovery import NoAnswer, Query

Status = Literal["idle", "thinking", "waiting", "executing", "succeeded", "failed", "done"]
STATUSES: tuple[str, ...] = (
    "idle",
    "thinking",
    "waiting",
    "executing",
    "succeeded",
    "failed",
    "done",
)
"""The robot's states a person sees; ``waiting`` means waiting for you."""
TimeoutAction = Literal["act", "ask-again"]
TIMEOUT_ACTIONS: tuple[TimeoutAction, ...] = ("act", "ask-again")
QuestionMaker = Callable[[Query, str], Question]
"""(query, question id) -> the question to show for it."""


def timeout_action(name: str) -> TimeoutAction:
    """``name`` as a :data:`TimeoutAction`, or :class:`ValueError`."""
    for action in TIMEOUT_ACTIONS:
        if name == action:
            return action
    raise ValueError(f"timeout action must be 'act' or 'ask-again', got {name!r}")


@runtime_checkable
class Interface(Protocol):
    """Shows questions and the robot's status to a person; returns their answers."""

    def ask(self, question: Question, timeout_s: float | None) -> dict[str, Any]:
        """Show ``question`` until answered; return ``question.parse(raw)``. Raise
        :class:`TimeoutError` when no valid answer came within ``timeout_s``."""
        ...

    def status(self, state: Status, detail: str = "") -> None:
        """Show what the robot is doing (``detail``: one short sentence)."""
        ...

    def questionnaire(self, method: str, timeout_s: float | None) -> dict[str, int]:
        """The four Likert answers (1-5) for the block just finished."""
        ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class TimeoutPolicy:
    """What happens to a question nobody answers (see the module docstring)."""

    seconds: float | None = None
    """None: wait as long as it takes."""
    action: TimeoutAction = "act"
    retry_after_s: float = 30.0

    def __post_init__(self) -> None:
        if self.seconds is not None and not self.seconds > 0:
            raise ValueError(f"timeout must be > 0 seconds, got {self.seconds}")
        timeout_action(self.action)
        if not self.retry_after_s >= 0:
            raise ValueError(f"retry_after_s must be >= 0, got {self.retry_after_s}")

    @classmethod
    def of(cls, seconds: float | None, action: str, retry_after_s: float = 30.0) -> TimeoutPolicy:
        """The policy from plain values (a command line's, a stored spec's); a bad
        action is a :class:`ValueError`."""
        return cls(seconds, timeout_action(action), retry_after_s)


class InterfaceHuman:
    """The core's ``Human`` over an :class:`Interface`, for one episode at a time.

    Call :meth:`new_episode` at the start of each episode with what makes its
    questions; :attr:`episode` and the question count make question ids (``b2-q3``:
    episode 2's third question; ``b`` for bite, the bite-acquisition study's episodes), the
    same on a resumed run. ``on_answer(question, answer)`` is called the moment a
    valid answer arrives (the session log keeps it).
    """

    def __init__(
        self,
        interface: Interface,
        policy: TimeoutPolicy | None = None,
        *,
        sleep: Callable[[float], None] = time.sleep,
        on_answer: Callable[[Question, dict[str, Any]], None] | None = None,
    ) -> None:
        self.interface = interface
        self.on_answer = on_answer
        self.policy = policy or TimeoutPolicy()
        self.sleep = sleep
        self.questions: QuestionMaker | None = None
        self.episode = 0
        self.asked = 0

    def new_episode(self, episode: int, questions: QuestionMaker) -> None:
        """Episode ``episode`` (counted from 1) starts; ``questions`` makes its questions."""
        self.episode, self.questions, self.asked = episode, questions, 0

    @property
    def next_id(self) -> str:
        """The id the next question of this episode gets."""
        return f"b{self.episode}-q{self.asked + 1}"

    def skip(self) -> None:
        """Count a question answered elsewhere (from a log), so later ids stay put."""
        self.asked += 1

    def question(self, query: Query) -> Question:
        if self.questions is None:
            raise RuntimeError("InterfaceHuman: call new_episode() before the first query")
        return self.questions(query, self.next_id)

    def answer(self, query: Query) -> Any:
        q = self.question(query)
        self.asked += 1
        policy = self.policy
        tic = time.monotonic()
        while True:
            try:
                answer = self.interface.ask(q, policy.seconds)
            except TimeoutError:
                if policy.action == "act":
                    self.interface.status("thinking", "No answer in time: I will try on my own.")
                    raise NoAnswer("timeout", time.monotonic() - tic) from None
                self.interface.status(
                    "idle", f"No answer in time: I will ask again in {policy.retry_after_s:g} s."
                )
                self.sleep(policy.retry_after_s)
                continue
            if self.on_answer is not None:
                self.on_answer(q, answer)  # kept before anything else can go wrong
            self.interface.status("thinking", "Thank you! Let me think.")
            return answer
