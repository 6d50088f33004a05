"""The tablet web app (paper, Fig. 2): a broker the robot's thread blocks on, a
small token-guarded JSON API with server-sent events, and a plain HTML/JS page.
Needs the ``web`` extra (fastapi, uvicorn, segno)."""

from modularhil.interfaces.web.broker import Broker, InterfaceClosed, NotOpenError
from modularhil.interfaces.web.server import (
    WebInterface,
    create_app,
    is_loopback,
    new_token,
    pairing_banner,
)

__all__ = [
    "Broker",
    "InterfaceClosed",
    "NotOpenError",
    "WebInterface",
    "create_app",
    "is_loopback",
    "new_token",
    "pairing_banner",
]
