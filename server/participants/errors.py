"""What the participant side refuses, and how: :class:`ProtocolError` (an HTTP status and a
human-readable detail, which the API turns into a JSON error), the 404 of an unknown token, study
or throw, and the check of text that can never be a token, slug or id."""

from __future__ import annotations


class ProtocolError(Exception):
    """A request the protocol refuses: HTTP ``status`` with a human-readable ``detail``."""

    def __init__(self, status: int, detail: str) -> None:
        super().__init__(detail)
        self.status = status
        self.detail = detail


def not_found(what: str) -> ProtocolError:
    """404 for an unknown token, study or throw."""
    return ProtocolError(404, what)


def has_control_chars(text: str) -> bool:
    """Whether ``text`` holds a control character (NUL cannot even be stored by PostgreSQL)."""
    return any(ord(ch) < 32 or ord(ch) == 127 for ch in text)


__all__ = ["ProtocolError", "has_control_chars", "not_found"]
