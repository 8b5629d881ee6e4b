"""The robot bridge's token: ``THROWLAB_ROBOT_TOKEN``, the only key to ``/api/robot/...``.

As the experimenter token (:mod:`server.experimenter.auth`), through :mod:`server.core.tokens`:
``Authorization: Bearer <token>``, compared in constant time on SHA-256 hashes (the length of the
token leaks nothing either). The
robot token opens nothing else, and no other token opens the robot API: the experimenter's
dependency checks only the experimenter token, participant routes look a token up among
participants, and the settings refuse a robot token equal to the experimenter token. Without
``THROWLAB_ROBOT_TOKEN`` the robot API answers 503 (no bridge is configured).
"""

from __future__ import annotations

from fastapi import HTTPException, Request, status

from server.core.settings import Settings
from server.core.tokens import bearer_token, token_hash, token_matches

UNAUTHORIZED_HEADERS = {"WWW-Authenticate": 'Bearer realm="throwlab-robot"',
                        "Cache-Control": "no-store"}


def require_robot(request: Request) -> None:
    """Dependency of every robot bridge endpoint: 503 if no robot token is configured, 401
    unless the request carries it."""
    settings: Settings = request.app.state.settings
    if settings.robot_token is None:
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE,
                            "the robot bridge API is off: the server has no THROWLAB_ROBOT_TOKEN")
    token = bearer_token(request)
    expected = token_hash(settings.robot_token.get_secret_value())
    if token is None or not token_matches(token, expected):
        raise HTTPException(status.HTTP_401_UNAUTHORIZED,
                            "the robot token is required (Authorization: Bearer <token>)",
                            headers=UNAUTHORIZED_HEADERS)
