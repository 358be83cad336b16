"""Long STATUSTEXT as MAVLink 2 chunks: ``text`` holds 50 bytes, a longer message goes out as several
STATUSTEXTs sharing a non-zero ``id`` with ``chunk_seq`` 0, 1, ...; a NUL in a chunk's text marks the
last one (common.xml, STATUSTEXT). A text that fits is one STATUSTEXT with ``id`` 0.
"""

from __future__ import annotations

TEXT_BYTES = 50


def statustext_chunks(text: str) -> list[bytes]:
    """The texts of one message's STATUSTEXTs: the text itself when it fits, else chunks of at most 50
    bytes cut between characters (UTF-8), and an empty last chunk when the last one is full."""
    data = text.encode()
    if len(data) <= TEXT_BYTES:
        return [data]
    chunks: list[bytes] = []
    chunk = b""
    for ch in text:
        b = ch.encode()
        if len(chunk) + len(b) > TEXT_BYTES:
            chunks.append(chunk)
            chunk = b""
        chunk += b
    chunks.append(chunk)
    if len(chunks[-1]) == TEXT_BYTES:
        chunks.append(b"")
    return chunks


def reassemble(chunks: list[tuple[int, bytes]]) -> str:
    """The message of ``(chunk_seq, text)`` pairs of one ``id``, as a GCS puts it together."""
    return b"".join(t for _, t in sorted(chunks)).decode()
