"""Every reliance of the 3D view on viser's internals, in one place: viser is pinned to exactly
:data:`VISER_VERSION` (``pyproject.toml``), and :func:`missing_internals` names each internal a
release has changed (``tests/server/core/test_viser_seam.py`` runs it, in well under a second).

What we rely on, and who does:

- **Python, for the recordings** (:mod:`server.participants.recording`,
  :mod:`server.participants.recording_format`): ``viser._messages`` (the pose and camera
  messages, ``Message``), ``viser.infra._infra``'s ``StateSerializer`` (its ``_insert_message``
  and the ``_messages``, ``_time`` and ``_binary_buffers`` it records into),
  ``_append_aligned_buffers`` and ``_remap_binary_placeholder_indices`` (the ``.viser`` layout),
  and the live server's broadcast buffer (``ViserServer._websock_server._broadcast_buffer``, its
  ``message_from_id`` and ``buffer_lock``): :func:`python_internals`, :func:`buffered_messages`.
- **The client's ``index.html``**: one inline loader script whose ``data-p`` attribute holds the
  style sheet and the application zstd-compressed and base-88 encoded (:mod:`server.core.csp`
  hashes the code it holds: :func:`inline_code`), and a ``<head>`` where our feed script goes
  first (:func:`viewer_index_html`; ``server/app.py`` serves it at ``/viser/``).
- **The client's code, for ``web/static/viewer_feed.js``** (:data:`CLIENT_NAMES`): the client's
  connection is a module ``Worker`` whose first message is ``zstd_wasm`` or ``set_server``, which
  answers ``connected`` and ``message_batch``; the loader publishes its compiled zstd module as
  ``globalThis.__viserZstdWasm``. The server writes these names into the feed script as it serves
  it (:func:`feed_js`), so they are written here only.
- **The fallback**: viser's own file playback (``?playbackPath=``, its slider's ``aria-valuenow``
  and ``aria-valuemax``), which the participant page uses when the feed cannot take over the
  client (``web/static/participant.viewer.js``).
"""

from __future__ import annotations

import html
import inspect
import json
import re
from dataclasses import dataclass
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

import zstandard

VISER_VERSION = "1.1.1"
"""The viser release the 3D view is written against (``pyproject.toml`` pins exactly this)."""

CLIENT_NAMES: dict[str, str] = {
    "zstd": "zstd_wasm",
    "connect": "set_server",
    "connected": "connected",
    "batch": "message_batch",
    "zstdGlobal": "__viserZstdWasm",
}
"""The client's names ``viewer_feed.js`` uses: the two messages one of which the client posts
first to its connection worker (the zstd module; connect to a server), the worker's answers
(connected; a batch of scene messages), and the loader's global holding the zstd module."""

PLAYBACK_PARAM = "playbackPath"
"""The client's query parameter for its own file playback (the fallback)."""


# ----------------------------------------------------------------------------- the client


@lru_cache(maxsize=1)
def client_dir() -> Path:
    """The built viser web client shipped inside the viser wheel."""
    import viser

    return Path(viser.__file__).resolve().parent / "client" / "build"


def index_path() -> Path:
    """The client's ``index.html``."""
    return client_dir() / "index.html"


FEED_TAG = '<script src="/static/viewer_feed.js"></script>'
"""Put first in the client's ``<head>``: started without a recording, the client plays the
recordings the participant page gives it, throw after throw, in the scene it has built."""

FEED_JS = Path(__file__).resolve().parents[2] / "web" / "static" / "viewer_feed.js"
NAMES_MARKER = "/* CLIENT_NAMES: server/core/viser_seam.py writes them here */ null"
"""Where ``viewer_feed.js`` gets :data:`CLIENT_NAMES` (served as is, it has none and the page
falls back to viser's own player)."""


@lru_cache(maxsize=1)
def feed_js() -> str:
    """``web/static/viewer_feed.js`` as served: :data:`CLIENT_NAMES` in place of
    :data:`NAMES_MARKER`."""
    text = FEED_JS.read_text("utf-8")
    if text.count(NAMES_MARKER) != 1:
        raise RuntimeError(f"{FEED_JS} must hold {NAMES_MARKER!r} once")
    return text.replace(NAMES_MARKER, json.dumps(CLIENT_NAMES, separators=(",", ":")))


@lru_cache(maxsize=1)
def viewer_index_html() -> str:
    """The client's ``index.html`` with :data:`FEED_TAG` before the client's own code (the
    client's inline code, which the viewer policy allows by hash, is unchanged)."""
    text = index_path().read_text("utf-8")
    if "<head>" not in text:  # a viser release laid out differently: say so, serve nothing
        raise RuntimeError(f"{index_path()} has no <head>: the 3D view needs the viser client "
                           f"of the pinned release (viser {VISER_VERSION})")
    return text.replace("<head>", "<head>" + FEED_TAG, 1)


_LOADER = re.compile(r"<script([^>]*)>(.*?)</script>", re.S)
_DATA = re.compile(r'\s(data-[a-z]+)="([^"]*)"')
_BASE88 = ("!#$%()*+,-./0123456789:;=?@ABCDEFGHIJKLMNOPQRSTUVWXYZ[\\]^_"
           "abcdefghijklmnopqrstuvwxyz{|}~")
_BASE88_VALUE = {c: i for i, c in enumerate(_BASE88)}


def _base88(text: str) -> bytes:
    """Decode the viser loader's base-88 text (5 characters per 4 bytes, as its ``de()``)."""
    out = bytearray()
    whole = len(text) // 5 * 5
    for i in range(0, whole, 5):
        value = 0
        for c in text[i:i + 5]:
            value = value * 88 + _BASE88_VALUE[c]
        out += value.to_bytes(4, "big")
    rest = len(text) - whole
    if rest:
        value = 0
        for c in text[whole:]:
            value = value * 88 + _BASE88_VALUE[c]
        out += value.to_bytes(rest - 1, "big")
    return bytes(out)


@lru_cache(maxsize=4)
def inline_code(index_html: Path) -> tuple[str, str, str]:
    """(loader script, module script, style sheet) of the viser client's ``index.html``.

    viser 1.1 ships its client as one HTML file: one inline loader script whose ``data-p``
    attribute holds the style sheet and the application (an ES module) zstd-compressed and
    base-88 encoded; the loader decompresses them with a WebAssembly zstd build and inserts
    them as an inline ``<style>`` and an inline ``<script type="module">``. We decode them the
    same way to hash them. Raises ``ValueError`` if the file is not of that form.
    """
    text = index_html.read_text(encoding="utf-8")
    loaders = _LOADER.findall(text)
    if len(loaders) != 1:
        raise ValueError(f"{index_html}: expected one inline loader script, found "
                         f"{len(loaders)}")
    attrs, loader = loaders[0]
    data = {name: html.unescape(value) for name, value in _DATA.findall(attrs)}
    try:
        sizes = int(data["data-ss"]), int(data["data-cs"])
        packed = _base88(data["data-p"])
    except (KeyError, ValueError) as exc:
        raise ValueError(f"{index_html}: the loader's data attributes are not viser 1.1's") \
            from exc
    raw = zstandard.ZstdDecompressor().decompress(packed, max_output_size=sum(sizes))
    if len(raw) != sum(sizes):
        raise ValueError(f"{index_html}: the packed client is {len(raw)} bytes, not "
                         f"{sum(sizes)}")
    style, module = raw[:sizes[0]].decode("utf-8"), raw[sizes[0]:].decode("utf-8")
    return loader, module, style


# ----------------------------------------------------------------------------- Python


@dataclass(frozen=True)
class PythonInternals:
    """The parts of viser's Python package the recordings use."""

    messages: Any  # the module viser._messages
    state_serializer: type
    append_aligned_buffers: Any
    remap_binary_placeholder_indices: Any


@lru_cache(maxsize=1)
def python_internals() -> PythonInternals:
    """viser's Python internals (imported on first use: importing viser takes a while)."""
    from viser import _messages
    from viser.infra import _infra

    return PythonInternals(_messages, _infra.StateSerializer, _infra._append_aligned_buffers,
                           _infra._remap_binary_placeholder_indices)


def buffered_messages(server: Any) -> list[Any]:
    """The messages in a live ``ViserServer``'s broadcast buffer, in buffer order (what
    ``get_scene_serializer()`` snapshots)."""
    buffer = server._websock_server._broadcast_buffer
    with buffer.buffer_lock:
        return list(buffer.message_from_id.values())


# ----------------------------------------------------------------------------- the check


POSE_MESSAGES = ("Message", "SetOrientationMessage", "SetPositionMessage",
                 "SetCameraPositionMessage", "SetCameraLookAtMessage")
"""The classes of ``viser._messages`` the recordings make."""


def _source(obj: Any) -> str:
    try:
        return inspect.getsource(obj)
    except (OSError, TypeError):
        return ""


def missing_internals() -> list[str]:
    """Each internal the 3D view relies on that the installed viser lacks, in words (empty when
    all are there)."""
    problems: list[str] = []
    version = metadata.version("viser")
    if version != VISER_VERSION:
        problems.append(f"viser {version} is installed; the 3D view is written against "
                        f"{VISER_VERSION} (pyproject.toml pins it)")
    try:
        internals = python_internals()
    except (ImportError, AttributeError) as exc:
        return [*problems, f"viser's Python internals: {exc}"]
    for name in POSE_MESSAGES:
        if not hasattr(internals.messages, name):
            problems.append(f"viser._messages.{name} is gone")
    serializer = internals.state_serializer
    if not hasattr(serializer, "_insert_message"):
        problems.append("viser.infra._infra.StateSerializer._insert_message is gone")
    init = _source(serializer.__init__)  # type: ignore[misc]
    for attr in ("_messages", "_time", "_binary_buffers"):
        if f"self.{attr}" not in init:
            problems.append(f"viser.infra._infra.StateSerializer no longer records into "
                            f"self.{attr}")
    import viser
    from viser.infra import _infra

    if "self._websock_server" not in _source(viser.ViserServer.__init__):
        problems.append("viser.ViserServer._websock_server is gone")
    server_src = _source(_infra.WebsockServer)
    if "self._broadcast_buffer" not in server_src:
        problems.append("viser.infra._infra.WebsockServer._broadcast_buffer is gone")
    from viser.infra import _async_message_buffer

    fields = getattr(_async_message_buffer.AsyncMessageBuffer, "__dataclass_fields__", {})
    for attr in ("message_from_id", "buffer_lock"):
        if attr not in fields:
            problems.append(f"the broadcast buffer (viser.infra._async_message_buffer."
                            f"AsyncMessageBuffer) has no {attr} any more")
    path = index_path()
    if not path.is_file():
        return [*problems, f"the viser client's {path} is missing"]
    if "<head>" not in path.read_text("utf-8"):
        problems.append(f"{path} has no <head> for the feed script")
    try:
        loader, module, _style = inline_code(path)
    except ValueError as exc:
        return [*problems, f"the client's loader: {exc}"]
    for key in ("zstd", "connect", "connected", "batch"):  # message types: `name` in the bundle
        name = CLIENT_NAMES[key]
        if f"`{name}`" not in module:
            problems.append(f"the client's code has no message {name!r} any more "
                            f"(viewer_feed.js gets it as CLIENT_NAMES[{key!r}])")
    if CLIENT_NAMES["zstdGlobal"] not in loader:
        problems.append(f"the client's loader no longer publishes {CLIENT_NAMES['zstdGlobal']}")
    if f"`{PLAYBACK_PARAM}`" not in module:
        problems.append(f"the client no longer reads ?{PLAYBACK_PARAM}= (the fallback player)")
    if "aria-valuemax" not in module:
        problems.append("the client's playback slider has no aria-valuemax (the fallback's clock)")
    return problems


__all__ = [
    "CLIENT_NAMES",
    "PLAYBACK_PARAM",
    "VISER_VERSION",
    "PythonInternals",
    "FEED_TAG",
    "buffered_messages",
    "client_dir",
    "feed_js",
    "index_path",
    "inline_code",
    "missing_internals",
    "python_internals",
    "viewer_index_html",
]
