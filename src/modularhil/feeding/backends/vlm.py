"""M1 and M3 as a vision-language model behind any OpenAI-compatible chat server.

The paper uses GPT-4o for the food type (M1) and the skill (M3), and takes its
confidence from the log-probabilities of the answer's first token; any server that
speaks the chat-completions API with ``logprobs``/``top_logprobs`` (OpenAI, vLLM,
llama.cpp's server, ...) works the same way. Only the standard library is used for
HTTP; the picture goes as a PNG made by :mod:`modularhil.images` (Pillow).

From the first generated token (a leading quote or space is skipped) the
``top_logprobs`` alternatives are exponentiated and mapped onto the label vocabulary:
case-insensitive, surrounding whitespace and punctuation stripped; a token that is a
candidate, or a prefix of exactly one candidate ("cherry" -> "cherry tomato", "sk" ->
"skewer"), or failing that extends exactly one candidate ("grapes" -> "grape"), maps
onto it; anything else ("c", "s", "fork") is dropped. Tokens mapping onto the same
label are summed, then :func:`~modularhil.feeding.backends.base.percentages` turns the
result into percentages rounded to two decimals, best first. A reply none of whose
tokens map onto the vocabulary gives an empty list (the model answered outside it).
"""

from __future__ import annotations

import base64
import math
import os
import string
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from modularhil.feeding.backends.base import U8, Ranked, percentages
from modularhil.feeding.backends.errors import BackendError, post_json
from modularhil.feeding.foods import FOODS, SKILLS
from modularhil.images import encode_png

_STRIP = string.whitespace + string.punctuation


def normalise_token(token: str) -> str:
    """Lower case, surrounding whitespace/punctuation gone, inner runs of spaces one."""
    return " ".join(token.strip(_STRIP).lower().split())


def map_token(token: str, candidates: Sequence[str]) -> str | None:
    """The candidate a generated token stands for, or None if it is not unambiguous."""
    t = normalise_token(token)
    if not t:
        return None
    normalised = {normalise_token(c): c for c in candidates}
    if t in normalised:
        return normalised[t]
    for matches in (
        [c for n, c in normalised.items() if n.startswith(t)],
        [c for n, c in normalised.items() if t.startswith(n)],
    ):
        if len(matches) == 1:
            return matches[0]
        if matches:
            return None
    return None


def ranked_from_top_logprobs(
    top_logprobs: Sequence[tuple[str, float]], candidates: Sequence[str], k: int
) -> list[Ranked]:
    """The paper's processing: exp, map onto candidates, merge, percent, top ``k``."""
    merged: dict[str, float] = {}
    for token, logprob in top_logprobs:
        label = map_token(token, candidates)
        if label is not None:
            merged[label] = merged.get(label, 0.0) + math.exp(min(logprob, 0.0))
    return percentages(merged, k)


def png_data_url(image: U8) -> str:
    """The image as a base64 PNG data URL (the OpenAI vision message format)."""
    return "data:image/png;base64," + base64.b64encode(encode_png(image)).decode("ascii")


class _ChatLogprobsClient:
    """One question + image to a chat-completions server; the first token's ranking."""

    default_candidates: ClassVar[tuple[str, ...]] = ()
    default_top_logprobs: ClassVar[int] = 5
    default_max_tokens: ClassVar[int] = 8

    def __init__(
        self,
        base_url: str,
        model: str,
        api_key: str | None = None,
        candidates: Sequence[str] | None = None,
        timeout_s: float = 60.0,
        top_logprobs: int | None = None,
        max_tokens: int | None = None,
    ) -> None:
        if candidates is None:
            candidates = self.default_candidates
        top_logprobs = self.default_top_logprobs if top_logprobs is None else top_logprobs
        max_tokens = self.default_max_tokens if max_tokens is None else max_tokens
        if not 1 <= top_logprobs <= 20:
            raise ValueError(f"top_logprobs must be in 1..20, got {top_logprobs}")
        if not candidates:
            raise ValueError("candidates must not be empty")
        self.base_url = base_url.rstrip("/")
        self.url = self.base_url + "/chat/completions"
        self.model = model
        self.api_key = os.environ.get("OPENAI_API_KEY") if api_key is None else api_key
        self.candidates = list(candidates)
        self.timeout_s = timeout_s
        self.top_logprobs = top_logprobs
        self.max_tokens = max_tokens

    def request_body(self, question: str, image: U8) -> dict[str, Any]:
        """The JSON sent: one user message with the question and the PNG image."""
        return {
            "model": self.model,
            "messages": [
                {
                    "role": "user",
                    "content": [
                        {"type": "text", "text": question},
                        {"type": "image_url", "image_url": {"url": png_data_url(image)}},
                    ],
                }
            ],
            "logprobs": True,
            "top_logprobs": self.top_logprobs,
            "max_tokens": self.max_tokens,
            "temperature": 0,
        }

    def ask(self, question: str, image: U8) -> list[Ranked]:
        a = np.asarray(image)
        if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] < 1 or a.shape[1] < 1:
            raise ValueError(f"expected an (H, W, 3) image, got shape {a.shape}")
        headers = {"Authorization": f"Bearer {self.api_key}"} if self.api_key else {}
        reply = post_json(self.url, self.request_body(question, a), self.timeout_s, headers)
        return ranked_from_top_logprobs(
            self._first_token_alternatives(reply), self.candidates, self.top_logprobs
        )

    def _first_token_alternatives(self, reply: dict[str, Any]) -> list[tuple[str, float]]:
        try:
            content = reply["choices"][0]["logprobs"]["content"]
        except (KeyError, IndexError, TypeError):
            content = None
        if not isinstance(content, list) or not content:
            raise BackendError(
                f"{self.url}: reply has no logprobs (choices[0].logprobs.content); "
                "does the server support logprobs/top_logprobs?"
            )
        chosen = next(
            (
                p
                for p in content
                if isinstance(p, dict) and normalise_token(str(p.get("token") or ""))
            ),
            content[0],
        )
        top = chosen.get("top_logprobs") if isinstance(chosen, dict) else None
        if not isinstance(top, list) or not top:
            raise BackendError(f"{self.url}: reply has no top_logprobs for its first token")
        out: list[tuple[str, float]] = []
        for alt in top:
            token = alt.get("token") if isinstance(alt, dict) else None
            logprob = alt.get("logprob") if isinstance(alt, dict) else None
            if (
                not isinstance(token, str)
                or isinstance(logprob, bool)
                or not isinstance(logprob, int | float)
                or math.isnan(logprob)
                or logprob > 1e-6
            ):
                raise BackendError(f"{self.url}: malformed top_logprobs entry {alt!r}")
            out.append((token, float(logprob)))
        return out


class VLMFoodTypeBackend(_ChatLogprobsClient):
    """M1: which food on the plate to pick up next, ranked from the token logprobs."""

    default_candidates = tuple(FOODS)
    default_top_logprobs = 5
    default_max_tokens = 8

    def question(self) -> str:
        return (
            "This is a photo of a plate of food, seen from above. Which single food item "
            "on the plate should a feeding robot pick up next? Answer with the food name "
            f"only, one of: {', '.join(self.candidates)}."
        )

    def identify(self, image: U8) -> list[Ranked]:
        return self.ask(self.question(), image)


class VLMSkillBackend(_ChatLogprobsClient):
    """M3: which skill to acquire this food with, ranked from the token logprobs."""

    default_candidates = SKILLS
    default_top_logprobs = 3
    default_max_tokens = 4

    def question(self, label: str) -> str:
        return (
            f"The image is a close-up of {label} on a plate. Which skill should a feeding "
            f"robot use to pick it up with a fork: {', '.join(self.candidates)}? "
            "Answer with one word."
        )

    def choose(self, label: str, crop: U8) -> list[Ranked]:
        return self.ask(self.question(label), crop)
