"""One small protocol every human interface implements, and its adapter to the core.

An :class:`Interface` shows a :class:`~modularhil.interfaces.questions.Question`
and returns the validated answer (``question.parse(raw)``), shows the robot's
status, and asks the questionnaire. :class:`InterfaceHuman` is the core's
:class:`~modularhil.recovery.Human` over any interface: it turns each
:class:`~modularhil.recovery.Query` into a question on the current plate and applies
the timeout policy, the same for every interface:

- ``act``: after ``seconds`` without an answer the robot acts on its own outputs
  (:class:`~modularhil.recovery.NoAnswer`; the loop executes, nothing is learned);
- ``ask-again``: the question is withdrawn, and put again after ``retry_after_s``.

Either way the person is told what happens (the status line).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np

from modularhil.interfaces.questions import Question, make_question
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
    action: Literal["act", "ask-again"] = "act"
    retry_after_s: float = 30.0

    def __post_init__(self) -> None:
        if self.seconds is not None and not self.seconds > 0:
            raise ValueError(f"timeout must be > 0 seconds, got {self.seconds}")
        if self.action not in ("act", "ask-again"):
            raise ValueError(f"timeout action must be 'act' or 'ask-again', got {self.action!r}")
        if not self.retry_after_s >= 0:
            raise ValueError(f"retry_after_s must be >= 0, got {self.retry_after_s}")


class InterfaceHuman:
    """The core's ``Human`` over an :class:`Interface`, for one plate at a time.

    Set :attr:`image` and :attr:`foods` when the plate changes (each bite);
    :attr:`bite` and the question count make question ids (``b2-q3``: bite 2's
    third question), the same on a resumed run. ``on_answer(question, answer)`` is
    called the moment a valid answer arrives (the session log keeps it).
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
        self.image: np.ndarray | None = None
        self.foods: Sequence[str] = ()
        self.bite = 0
        self.asked = 0

    def new_bite(self, bite: int, image: np.ndarray, foods: Sequence[str]) -> None:
        self.bite, self.image, self.foods, self.asked = bite, image, tuple(foods), 0

    @property
    def next_id(self) -> str:
        """The id the next question of this bite gets."""
        return f"b{self.bite}-q{self.asked + 1}"

    def skip(self) -> None:
        """Count a question answered elsewhere (from a log), so later ids stay put."""
        self.asked += 1

    def question(self, query: Query) -> Question:
        if self.image is None:
            raise RuntimeError("InterfaceHuman: call new_bite() before the first query")
        return make_question(query, self.image, self.foods, self.next_id)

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
