"""Bearer tokens, the one way both sides check them: the experimenter token
(:mod:`server.experimenter.auth`) and the robot bridge's (:mod:`server.participants.robot_auth`).

A token travels as ``Authorization: Bearer <token>`` and is compared in constant time on SHA-256
hashes, so neither its characters nor its length leak through timing.
"""

from __future__ import annotations

import hashlib
import hmac

from fastapi import Request


def token_hash(token: str) -> str:
    """SHA-256 of a token, hex."""
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def token_matches(token: str, hash_hex: str) -> bool:
    """Whether ``token`` hashes to ``hash_hex`` (constant-time)."""
    return hmac.compare_digest(token_hash(token), hash_hex)


def bearer_token(request: Request) -> str | None:
    """The token of an ``Authorization: Bearer`` header, if any."""
    header = request.headers.get("authorization", "")
    scheme, _, value = header.partition(" ")
    if scheme.lower() != "bearer" or not value.strip():
        return None
    return value.strip()


__all__ = ["bearer_token", "token_hash", "token_matches"]
