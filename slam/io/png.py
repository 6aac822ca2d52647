"""PNG files checked by their structure, without decoding them: whether one is there, whole, and of
the size expected.

Why not just decode: a simulated sequence's colour images are never decoded by the pipeline (the
simulated detector reads the instance ids), so a missing, truncated or resized one would go
unnoticed until something draws it; and OpenCV's libpng prints lines of its own on stderr for a
broken file before returning None, so a broken file must be caught before OpenCV sees it.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

from slam.core.errors import InputError

SIGNATURE = b"\x89PNG\r\n\x1a\n"
# The IHDR chunk comes first: its length, type, then width and height (big-endian).
_HEADER = len(SIGNATURE) + 8 + 8
_IEND = struct.pack(">I", 0) + b"IEND" + struct.pack(">I", zlib.crc32(b"IEND"))


def _check_header(head: bytes, name: str, size: tuple[int, int] | None, what: str) -> None:
    if len(head) < _HEADER or not head.startswith(SIGNATURE) or head[12:16] != b"IHDR":
        raise InputError(f"{name}: not a PNG file; expected a PNG {what}")
    width, height = struct.unpack(">II", head[16:24])
    if size is not None and (width, height) != tuple(size):
        raise InputError(f"{name}: the {what} is {width}x{height}; expected {size[0]}x{size[1]} (the camera's)")


def _truncated(name: str, what: str) -> InputError:
    return InputError(f"{name}: truncated PNG (it ends before its IEND chunk); expected a whole {what}")


def check_png_file(path: Path, size: tuple[int, int] | None = None, what: str = "image") -> None:
    """Cheap enough for every frame (two small reads): `path` exists, starts as a PNG of `size`
    (width, height) and ends with the IEND chunk, so it is not cut short."""
    name = str(path)
    try:
        with open(path, "rb") as f:
            head = f.read(_HEADER)
            end = f.seek(0, 2)
            f.seek(max(0, end - len(_IEND)))
            tail = f.read()
    except FileNotFoundError:
        raise InputError(f"{name}: file not found; expected the {what}") from None
    except IsADirectoryError:
        raise InputError(f"{name}: is a folder; expected the {what}") from None
    except OSError as e:
        raise InputError(f"{name}: cannot read the {what} ({e.strerror})") from None
    _check_header(head, name, size, what)
    if tail != _IEND:
        raise _truncated(name, what)


def check_png_bytes(data: bytes, name: str, size: tuple[int, int] | None = None, what: str = "image") -> None:
    """Thorough, for bytes about to be decoded: a PNG of `size`, every chunk whole with the right CRC,
    up to its IEND chunk."""
    _check_header(data, name, size, what)
    pos = len(SIGNATURE)
    while pos + 8 <= len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        end = pos + 8 + length + 4
        if end > len(data):
            raise _truncated(name, what)
        (crc,) = struct.unpack(">I", data[end - 4:end])
        if zlib.crc32(data[pos + 4:end - 4]) != crc:
            shown = kind.decode("ascii", "replace")
            raise InputError(f"{name}: damaged PNG (its {shown!r} chunk at byte {pos} fails its checksum); "
                             f"expected a whole {what}")
        if kind == b"IEND":
            return
        pos = end
    raise _truncated(name, what)
