"""Builders of crafted inputs shared by the input-safety tests: state files
resealed with a recomputed checksum, PNGs with arbitrary headers."""

import struct
import zlib


def fnv1a64(data: bytes) -> int:
    """The state files' checksum (FNV-1a, 64 bit; `src/persist.rs`)."""
    h = 0xCBF29CE484222325
    for b in data:
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def split(state: bytes) -> tuple[bytes, bytes]:
    """(header before the length field, payload) of a state file."""
    (n,) = struct.unpack_from("<I", state, 8)
    head = 12 + n + 4 + 8
    (length,) = struct.unpack_from("<Q", state, head - 8)
    return state[: head - 8], state[head : head + length]


def reseal(head: bytes, payload: bytes) -> bytes:
    """A state file with `payload` behind `head`, length and checksum fixed."""
    return head + struct.pack("<Q", len(payload)) + payload + struct.pack("<Q", fnv1a64(payload))


def png(width: int, height: int, depth: int = 8, colour: int = 0, idat: bytes = b"") -> bytes:
    """A PNG whose IHDR declares `width x height` over the given IDAT bytes."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, height, depth, colour, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")
