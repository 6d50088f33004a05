"""The error a real backend raises when its model server fails, and the one JSON POST
the HTTP backends share (so every transport failure reads the same way).

A :class:`BackendError` means "the model could not answer" (server down, HTTP error,
a reply without the fields we need), as opposed to a ``ValueError`` for a bad call;
the message always names the URL, so a lab running several servers sees which one.
"""

from __future__ import annotations

import json
import urllib.error
import urllib.request
from typing import Any


class BackendError(RuntimeError):
    """A real backend's server was unreachable or answered something unusable."""


def _snippet(raw: bytes, limit: int = 300) -> str:
    text = raw.decode("utf-8", errors="replace").strip()
    return text if len(text) <= limit else text[:limit] + "..."


def post_json(
    url: str, payload: dict[str, Any], timeout_s: float, headers: dict[str, str] | None = None
) -> dict[str, Any]:
    """POST ``payload`` as JSON and return the decoded JSON object; any failure (no
    connection, timeout, HTTP status >= 400, not a JSON object) is a BackendError."""
    request = urllib.request.Request(
        url,
        data=json.dumps(payload).encode("utf-8"),
        headers={"Content-Type": "application/json", "Accept": "application/json"}
        | (headers or {}),
        method="POST",
    )
    try:
        with urllib.request.urlopen(request, timeout=timeout_s) as response:
            raw = response.read()
    except urllib.error.HTTPError as e:
        body = _snippet(e.read() or b"")
        raise BackendError(
            f"{url}: HTTP {e.code} {e.reason}" + (f": {body}" if body else "")
        ) from None
    except urllib.error.URLError as e:
        raise BackendError(f"{url}: server unreachable ({e.reason})") from None
    except TimeoutError:
        raise BackendError(f"{url}: no answer within {timeout_s:g} s") from None
    except OSError as e:
        raise BackendError(f"{url}: connection failed ({e})") from None
    try:
        data = json.loads(raw)
    except ValueError:
        raise BackendError(f"{url}: reply is not JSON: {_snippet(raw)!r}") from None
    if not isinstance(data, dict):
        raise BackendError(f"{url}: reply is not a JSON object: {_snippet(raw)!r}")
    return data
