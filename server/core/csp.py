"""The content security policies of the app's HTML: participant and public pages, the viser
client (the 3D viewer under ``/viser/``) and the API documentation.

Every asset is our own (no CDN), so every policy starts from ``default-src 'self'`` and adds
only what a page is seen to need (``tests/browser/test_page_policies.py`` loads each page in
headless Chromium under its policy and fails on any violation):

- pages (``/``, ``/join/...``, ``/p/...``, error pages): scripts and styles from files of ours,
  plus the hashes of the few inline scripts and style attributes a route names
  (:func:`page_policy`); the viewer in a frame of our own; no one may frame a page
  (``frame-ancestors 'none'``: no click-jacking of the rating buttons).
- the viser client (:func:`viewer_policy`): see there; only our own pages may frame it
  (``frame-ancestors 'self'``). The code it hashes comes out of the client's loader
  (:func:`server.core.viser_seam.inline_code`).
"""

from __future__ import annotations

import base64
import hashlib
from collections.abc import Iterable
from functools import lru_cache
from pathlib import Path

BASE = {
    "default-src": "'self'",
    "img-src": "'self' data:",
    "frame-src": "'self'",
    "object-src": "'none'",
    "base-uri": "'none'",
    "form-action": "'self'",
    "frame-ancestors": "'none'",
}
"""What every page may do: everything from our own origin, data: images (the favicon),
frames of our own (the viewer); no plug-ins, no ``<base>``, forms post to us only, and no one
frames the page."""


def source_hash(text: str) -> str:
    """The CSP source expression of an inline script, style or style attribute: its SHA-256."""
    digest = base64.b64encode(hashlib.sha256(text.encode("utf-8")).digest()).decode("ascii")
    return f"'sha256-{digest}'"


def render(directives: dict[str, str]) -> str:
    """A policy header value from ``{directive: sources}``."""
    return "; ".join(f"{name} {value}" for name, value in directives.items())


def page_policy(scripts: Iterable[str] = (), style_attributes: Iterable[str] = ()) -> str:
    """The policy of a page of ours that runs the given inline ``scripts`` and has the given
    inline ``style="..."`` attribute values (allowed by hash, nothing else inline)."""
    directives = dict(BASE)
    scripts = [source_hash(s) for s in scripts]
    if scripts:
        directives["script-src"] = " ".join(["'self'", *scripts])
    styles = [source_hash(s) for s in style_attributes]
    if styles:
        directives["style-src"] = " ".join(["'self'", "'unsafe-hashes'", *styles])
    return render(directives)


@lru_cache(maxsize=4)
def viewer_policy(index_html: Path) -> str:
    """The policy of the viser client (``/viser/``), from its ``index.html``.

    What the client needs, and why (found by reading the client and by playing throws in
    headless Chromium under this policy, ``tests/browser/test_page_policies.py``):

    - ``script-src``: its inline loader and the module the loader inserts, each by hash (no
      ``'unsafe-inline'``), and ``'wasm-unsafe-eval'``: the loader decompresses the client
      with a WebAssembly zstd decoder, and the client decodes the ``.viser`` recordings with it;
    - ``worker-src blob:``: the client starts Web Workers from ``blob:`` URLs it makes from
      code in its bundle (mesh and splat processing).
    - ``style-src 'unsafe-inline'``: besides the inserted style sheet, its UI library writes
      ``<style>`` elements at run time (theme variables) whose text is not known in advance.
    - ``img-src data: blob:`` and ``font-src data:``: icons, textures and fonts inside the
      bundle.
    - ``connect-src 'self' data:``: the recording it plays is fetched from our API, and the
      environment map that lights the scene (an HDR JPEG inside the bundle) is fetched from a
      ``data:`` URL (which goes nowhere).
    - ``frame-ancestors 'self'``: only our own pages (participant page, dashboard replay) may
      frame it.

    - ``'unsafe-eval'`` as well: at start the client instantiates two embedded WebAssembly
      modules (Gaussian-splat sorting, mesh batching) whose Emscripten bindings build functions
      with ``Function(...)``; refused, that throws an uncaught error in every viewer. The risk
      is small here: every script source is a hash or our origin, and the viewer shows only
      recordings our server made.
    """
    from server.core.viser_seam import inline_code

    loader, module, _style = inline_code(index_html)
    directives = dict(BASE)
    directives.update({
        "script-src": f"'self' {source_hash(loader)} {source_hash(module)} 'wasm-unsafe-eval' "
                      "'unsafe-eval'",
        "worker-src": "'self' blob:",
        "style-src": "'self' 'unsafe-inline'",
        "img-src": "'self' data: blob:",
        "font-src": "'self' data:",
        "connect-src": "'self' data:",
        "form-action": "'none'",
        "frame-ancestors": "'self'",
    })
    return render(directives)
