"""Experimenter access: the experimenter token, dashboard sessions, the ``require_admin`` guard.

The experimenter token
    Comes from ``THROWLAB_ADMIN_TOKEN`` if set. Otherwise the first start of the server generates
    one (``secrets.token_urlsafe(32)``: 256 bits), prints it **once** on standard output (never to
    a log) and stores only its SHA-256 hash, in ``THROWLAB_DATA_DIR/admin-token.sha256`` (file
    mode 0600). Later starts read the hash; the token itself is kept nowhere. A fast hash is
    enough because a generated token carries 256 bits of randomness (nothing to guess; no
    dictionary). Lost it? Delete that file and restart: a new token is printed, and every
    dashboard session of the old one stops working. Several workers starting at once agree on
    one token: the hash file is created with an atomic hard link, the first one wins and the
    others read its hash.

Checking it
    API clients send ``Authorization: Bearer <token>``. The dashboard logs in at ``/admin/login``
    with the token and receives a session cookie (:data:`COOKIE_NAME`): ``HttpOnly``,
    ``SameSite=Strict``, ``Secure`` when the request came over https, ``Path=/``; its value is
    ``v1.<expiry>.<nonce>.<mac>``, an HMAC-SHA256 signed with a key derived from the token's hash,
    valid :data:`SESSION_SECONDS`. Changing the token therefore ends every session. Comparisons
    are constant-time (:func:`hmac.compare_digest`). A participant token is not the experimenter
    token, so it opens nothing here: 401.

    Cookie-authenticated requests that change something (POST, PUT, PATCH, DELETE) must also come
    from our own origin when the browser says where they come from (``Origin``): together with
    ``SameSite=Strict`` this keeps other sites from making a logged-in browser act.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import logging
import os
import secrets
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, TextIO

from fastapi import Depends, HTTPException, Request, Response, status

from server.core.ratelimit import client_address, get_rate_limits
from server.core.settings import Settings
from server.core.tokens import bearer_token, token_hash, token_matches

log = logging.getLogger(__name__)

TOKEN_HASH_FILE = "admin-token.sha256"
"""Name of the file, in the data directory, holding the generated token's SHA-256 (hex)."""

COOKIE_NAME = "throwlab_admin"
"""The dashboard's session cookie."""

SESSION_SECONDS = 12 * 3600
"""How long a dashboard login lasts."""

MIN_TOKEN_CHARS = 16
"""A ``THROWLAB_ADMIN_TOKEN`` shorter than this is refused (too easy to guess)."""

UNSAFE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})


@dataclass(frozen=True)
class AdminAuth:
    """What the process knows of the experimenter token: its hash, never the token.

    Attributes:
        hash_hex: SHA-256 (hex) of the experimenter token.
        source: ``"env"`` (``THROWLAB_ADMIN_TOKEN``) or ``"file"`` (generated, hash on disk).
    """

    hash_hex: str
    source: str

    def check_token(self, token: str) -> bool:
        """Whether ``token`` is the experimenter token (constant-time)."""
        return token_matches(token, self.hash_hex)

    @property
    def _session_key(self) -> bytes:
        return hmac.new(bytes.fromhex(self.hash_hex), b"throwlab-admin-session-v1",
                        hashlib.sha256).digest()

    def _mac(self, payload: str) -> str:
        return hmac.new(self._session_key, payload.encode(), hashlib.sha256).hexdigest()

    def new_session(self, now: float | None = None) -> str:
        """A signed session value for the cookie, valid :data:`SESSION_SECONDS`."""
        expires = int((time.time() if now is None else now) + SESSION_SECONDS)
        payload = f"v1.{expires}.{secrets.token_urlsafe(12)}"
        return f"{payload}.{self._mac(payload)}"

    def check_session(self, value: str, now: float | None = None) -> bool:
        """Whether a cookie value is a valid, unexpired session of this token."""
        parts = value.split(".")
        if len(parts) != 4 or parts[0] != "v1" or not parts[1].isdigit():
            return False
        payload = ".".join(parts[:3])
        if not hmac.compare_digest(self._mac(payload), parts[3]):
            return False
        return int(parts[1]) > (time.time() if now is None else now)


def hash_file(settings: Settings) -> Path:
    """Where a generated token's hash is kept."""
    return settings.data_dir / TOKEN_HASH_FILE


def _read_hash(path: Path) -> str | None:
    try:
        text = path.read_text(encoding="ascii").strip()
    except FileNotFoundError:
        return None
    if len(text) != 64 or any(c not in "0123456789abcdef" for c in text):
        raise RuntimeError(f"{path} does not hold a SHA-256 hex digest; delete it to make a new "
                           "experimenter token")
    return text


def _store_hash_once(path: Path, digest: str) -> bool:
    """Create ``path`` holding ``digest`` unless it exists (atomic); True if we created it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".admin-token-")
    try:
        with os.fdopen(fd, "w", encoding="ascii") as fh:
            fh.write(digest + "\n")
        os.chmod(tmp, 0o600)
        try:
            os.link(tmp, path)  # fails if another process stored a token first
        except FileExistsError:
            return False
        return True
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def load_or_create(settings: Settings, out: TextIO | None = None) -> AdminAuth:
    """The experimenter token of this server: from the environment, the hash file, or new.

    A new token is written to ``out`` (standard output by default) once, with how to use it;
    nothing else ever shows it.
    """
    if settings.admin_token is not None:
        token = settings.admin_token.get_secret_value()
        if len(token) < MIN_TOKEN_CHARS:
            raise RuntimeError(
                f"THROWLAB_ADMIN_TOKEN must be at least {MIN_TOKEN_CHARS} characters long"
            )
        return AdminAuth(hash_hex=token_hash(token), source="env")
    path = hash_file(settings)
    existing = _read_hash(path)
    if existing is not None:
        return AdminAuth(hash_hex=existing, source="file")
    token = secrets.token_urlsafe(32)
    digest = token_hash(token)
    if not _store_hash_once(path, digest):
        stored = _read_hash(path)
        assert stored is not None
        return AdminAuth(hash_hex=stored, source="file")
    stream = out if out is not None else sys.stdout
    print(
        "\n  Experimenter token (shown only this once; only its hash is stored, in "
        f"{path}):\n\n      {token}\n\n"
        "  Log in to the dashboard with it. Lost it? Delete that file and restart for a new one.\n",
        file=stream,
        flush=True,
    )
    log.info("generated a new experimenter token; its hash is in %s", path)
    return AdminAuth(hash_hex=digest, source="file")


# --------------------------------------------------------------------------------- requests


def get_auth(request: Request) -> AdminAuth:
    """The app's :class:`AdminAuth` (set by :func:`install`)."""
    auth: AdminAuth = request.app.state.admin_auth
    return auth


def _same_origin(request: Request) -> bool:
    origin = request.headers.get("origin")
    if origin is None:
        return True  # not a browser, or a browser that does not say (SameSite covers those)
    host = request.headers.get("host", "")
    return origin.split("://", 1)[-1].rstrip("/") == host


def check_presented_token(request: Request, token: str) -> bool:
    """Whether ``token`` (a bearer token or the log-in form's) is the experimenter token.

    Rate-limited per client address (:mod:`server.core.ratelimit`): raises
    :class:`~server.core.ratelimit.RateLimited` (429) while the address has to wait after too
    many wrong tokens, before this token is compared; notes a wrong one, forgets them on the
    right one.
    """
    limits = get_rate_limits(request)
    address = client_address(request)
    limits.check_token_wait(address)
    if get_auth(request).check_token(token):
        limits.token_succeeded(address)
        return True
    limits.token_failed(address, token)
    return False


def is_admin(request: Request) -> bool:
    """Whether the request carries the experimenter token or a valid dashboard session."""
    auth = get_auth(request)
    token = bearer_token(request)
    if token is not None:
        return check_presented_token(request, token)
    cookie = request.cookies.get(COOKIE_NAME)
    if cookie is None or not auth.check_session(cookie):
        return False
    return request.method not in UNSAFE_METHODS or _same_origin(request)


UNAUTHORIZED_HEADERS = {"WWW-Authenticate": 'Bearer realm="throwlab-admin"',
                        "Cache-Control": "no-store"}


def require_admin(request: Request) -> None:
    """Dependency of every experimenter endpoint: 401 without the experimenter token."""
    if not is_admin(request):
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "the experimenter token is required (Authorization: Bearer <token>, or log in at "
            "/admin/login)",
            headers=UNAUTHORIZED_HEADERS,
        )


AdminDep = Annotated[None, Depends(require_admin)]


def is_https(request: Request) -> bool:
    """Whether the client reached us over https (directly or through a proxy uvicorn trusts)."""
    return request.url.scheme == "https"


def set_session_cookie(response: Response, request: Request, auth: AdminAuth) -> None:
    """Log the browser in: the signed session cookie, HttpOnly and SameSite=Strict."""
    response.set_cookie(
        COOKIE_NAME,
        auth.new_session(),
        max_age=SESSION_SECONDS,
        path="/",
        httponly=True,
        samesite="strict",
        secure=is_https(request),
    )


def clear_session_cookie(response: Response, request: Request) -> None:
    """Log the browser out."""
    response.delete_cookie(COOKIE_NAME, path="/", httponly=True, samesite="strict",
                           secure=is_https(request))


def install(app: object, settings: Settings) -> AdminAuth:
    """Load (or make) the experimenter token and attach it to ``app.state.admin_auth``."""
    auth = load_or_create(settings)
    app.state.admin_auth = auth  # type: ignore[attr-defined]
    return auth


__all__ = [
    "COOKIE_NAME",
    "AdminAuth",
    "AdminDep",
    "bearer_token",
    "check_presented_token",
    "clear_session_cookie",
    "install",
    "is_admin",
    "load_or_create",
    "require_admin",
    "set_session_cookie",
    "token_hash",
]
