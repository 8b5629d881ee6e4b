"""The ``.viser`` format of a throw's recording: :class:`Recording` holds one recording's
messages and writes the file, :class:`PoseWriter` appends the per-frame pose and camera messages
to it (or to viser's own ``StateSerializer``), :func:`read_recording` decodes a file.

What viser 1.1 writes, byte for byte, through its internals (:mod:`server.core.viser_seam`);
:mod:`server.participants.recording` builds the scene and the timeline.
"""

from __future__ import annotations

import hashlib
from collections import Counter
from typing import Any

import msgspec
import viser
import zstandard

from server.core import viser_seam

_V = viser_seam.python_internals()


class PoseWriter:
    """Appends per-frame pose messages to a recording.

    ``StateSerializer._insert_message`` turns each message into a dict through viser's generic,
    type-hint driven encoder (per message, more than all the rest of a recording costs). For
    the two message types sent per frame the dict is fixed; this writes a copy of the dict viser
    makes for a prototype message with ``name`` and the pose replaced, when the prototype has
    exactly the expected fields (else it falls back to ``_insert_message``). A test checks that
    both paths give identical recordings.
    """

    _ORIENTATION = _V.messages.SetOrientationMessage("", (1.0, 0.0, 0.0, 0.0))
    _POSITION = _V.messages.SetPositionMessage("", (0.0, 0.0, 0.0))
    _orientation_dict = _ORIENTATION.as_serializable_dict([])
    _position_dict = _POSITION.as_serializable_dict([])
    _camera_position_dict = _V.messages.SetCameraPositionMessage(
        (0.0, 0.0, 0.0)).as_serializable_dict([])
    _camera_look_at_dict = _V.messages.SetCameraLookAtMessage(
        (0.0, 0.0, 0.0)).as_serializable_dict([])
    _layout_ok = (
        set(_orientation_dict) == {"type", "name", "wxyz", "owner"}
        and set(_position_dict) == {"type", "name", "position", "owner"}
        and isinstance(_orientation_dict["wxyz"], tuple)
        and isinstance(_position_dict["position"], tuple)
        and set(_camera_position_dict) == {"type", "position", "initial"}
        and set(_camera_look_at_dict) == {"type", "look_at", "initial"}
        and _camera_position_dict["initial"] is False
    )

    def __init__(self, serializer: Any, *, fast: bool = True) -> None:
        self._serializer = serializer
        messages = getattr(serializer, "_messages", None)
        self._fast = (fast and self._layout_ok and isinstance(messages, list)
                      and isinstance(getattr(serializer, "_time", None), float))
        self._messages: list[Any] = messages if self._fast else []  # type: ignore[assignment]

    def orientation(self, name: str, wxyz: tuple[float, ...]) -> None:
        """Set a node's orientation (wxyz) at the recording's current time."""
        if self._fast:
            self._messages.append(
                (self._serializer._time, {**self._orientation_dict, "name": name, "wxyz": wxyz}))
        else:
            self._serializer._insert_message(
                _V.messages.SetOrientationMessage(name, wxyz))

    def position(self, name: str, xyz: tuple[float, ...]) -> None:
        """Set a node's position at the recording's current time."""
        if self._fast:
            self._messages.append(
                (self._serializer._time, {**self._position_dict, "name": name, "position": xyz}))
        else:
            self._serializer._insert_message(
                _V.messages.SetPositionMessage(name, xyz))

    def camera(self, position: tuple[float, ...], look_at: tuple[float, ...]) -> None:
        """Move the viewer's camera (not the initial camera: every viewer applies it)."""
        if self._fast:
            time = self._serializer._time
            self._messages.append((time, {**self._camera_position_dict, "position": position}))
            self._messages.append((time, {**self._camera_look_at_dict, "look_at": look_at}))
        else:
            self._serializer._insert_message(
                _V.messages.SetCameraPositionMessage(position))
            self._serializer._insert_message(
                _V.messages.SetCameraLookAtMessage(look_at))


class Recording:
    """The messages of one recording and their ``.viser`` encoding.

    What viser 1.1's ``StateSerializer`` records and what its ``serialize()`` writes: the same
    container (8-byte little-endian size of the inner payload, then one zstd frame of it) and
    the same inner payload byte for byte (8-byte msgpack length, msgpack ``{durationSeconds,
    messages, viserVersion, binaryBufferLengths}``, the deduplicated binary buffers 8-byte
    aligned). Unlike viser's it is not registered with the live server (its messages come from
    ``ThrowRecorder._snapshot`` and :class:`PoseWriter` only), and it compresses in one
    single-threaded pass at ``recording.ZSTD_LEVEL`` instead of level 12 with a thread per core (the
    browser's libzstd decodes any level). ``tests/server/test_recording.py`` checks the payload
    against viser's ``serialize()``.
    """

    __slots__ = ("_compressor", "_time", "_messages", "_binary_buffers")

    def __init__(self, compressor: zstandard.ZstdCompressor) -> None:
        self._compressor = compressor  # not thread-safe: one recording at a time uses it
        self._time = 0.0
        self._messages: list[tuple[float, dict[str, Any]]] = []
        self._binary_buffers: list[memoryview] = []

    def _insert_message(self, message: Any) -> None:
        """Append a message at the current time (as ``StateSerializer._insert_message``)."""
        if message.include_in_scene_serialization:
            self._messages.append(
                (self._time, message.as_serializable_dict(self._binary_buffers)))

    def insert_sleep(self, duration: float) -> None:
        """Advance the recording's clock."""
        if duration < 0.0:
            raise ValueError(f"insert_sleep duration must be >= 0, got {duration}.")
        self._time += duration

    def serialize(self) -> bytes:
        """The ``.viser`` file (once per recording: it renumbers binary placeholders)."""
        buffers = self._binary_buffers
        # Identical binary buffers are stored once (viser 1.1 does this too).
        size_counts = Counter(buf.nbytes for buf in buffers)
        unique: list[memoryview] = []
        remap: list[int] = []
        index_from_digest: dict[bytes, int] = {}
        for buf in buffers:
            if size_counts[buf.nbytes] == 1:
                remap.append(len(unique))
                unique.append(buf)
                continue
            digest = hashlib.sha256(buf).digest()
            if digest not in index_from_digest:
                index_from_digest[digest] = len(unique)
                unique.append(buf)
            remap.append(index_from_digest[digest])
        if len(unique) != len(buffers):
            for _, message_dict in self._messages:
                _V.remap_binary_placeholder_indices(message_dict, remap)
        payload = msgspec.msgpack.encode({
            "durationSeconds": self._time,
            "messages": self._messages,
            "viserVersion": viser.__version__,
            "binaryBufferLengths": tuple(b.nbytes for b in unique),
        })
        parts: list[bytes | memoryview] = [len(payload).to_bytes(8, "little"), payload]
        _V.append_aligned_buffers(parts, unique, 8 + len(payload))
        inner = b"".join(parts)
        return len(inner).to_bytes(8, "little") + self._compressor.compress(inner)


def read_recording(data: bytes) -> dict[str, Any]:
    """Decode a ``.viser`` recording (for tests and tools; the browser client does this itself).

    Returns:
        ``{"durationSeconds": float, "messages": [[time, message_dict], ...], "viserVersion": str,
        "binaryBufferLengths": [...]}`` as viser's ``StateSerializer.serialize`` wrote it.
    """
    inner_size = int.from_bytes(data[:8], "little")
    inner = zstandard.ZstdDecompressor().decompress(data[8:], max_output_size=inner_size)
    msgpack_len = int.from_bytes(inner[:8], "little")
    decoded = msgspec.msgpack.decode(inner[8 : 8 + msgpack_len])
    assert isinstance(decoded, dict)
    return decoded


__all__ = ["PoseWriter", "Recording", "read_recording"]
