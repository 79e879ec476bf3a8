"""Every exception rtcodec raises about data or arguments.

One base, :class:`RtcodecError`, and subclasses by cause. Each subclass also
derives from the builtin that fits (``ValueError``, ``EOFError``, ``OSError``)
so callers that already catch those keep working. A fuzz harness catches
exactly :class:`RtcodecError`; anything else escaping the library is a bug.

Messages say what was expected, what was found, and where. Build them with
:func:`describe` so the wording stays uniform::

    raise TruncatedError(describe("chunk payload", expected="120 bytes",
                                  found="37 bytes", chunk="RTTB", offset=4096))
"""

from __future__ import annotations

__all__ = [
    "RtcodecError",
    "InvalidAnimationError",
    "InvalidArgumentError",
    "FrameIndexError",
    "InputFileError",
    "OutputFileError",
    "UnsupportedInputError",
    "RtbFormatError",
    "TruncatedError",
    "ChecksumError",
    "UnsupportedVersionError",
    "LimitExceededError",
    "CorruptDataError",
    "describe",
]


def describe(
    what: str,
    *,
    expected: object = None,
    found: object = None,
    chunk: str | None = None,
    field: str | None = None,
    offset: int | None = None,
    path: object = None,
) -> str:
    """Return ``"<what>: expected X, found Y (in chunk 'T', field 'F', at byte N, file P)"``.

    Parts that are ``None`` are left out.
    """
    parts = [what]
    detail = []
    if expected is not None:
        detail.append(f"expected {expected}")
    if found is not None:
        detail.append(f"found {found}")
    if detail:
        parts.append(": " + ", ".join(detail))
    where = []
    if chunk is not None:
        where.append(f"chunk {chunk!r}")
    if field is not None:
        where.append(f"field {field!r}")
    if offset is not None:
        where.append(f"byte offset {offset}")
    if path is not None:
        where.append(f"file {str(path)!r}")
    if where:
        parts.append(" (" + ", ".join(where) + ")")
    return "".join(parts)


class RtcodecError(Exception):
    """Base of every error rtcodec raises on purpose."""


# --- bad input from the user: animations, arguments, animation files ---------


class InvalidAnimationError(RtcodecError, ValueError):
    """An animation (vertices, faces, fps) breaks the model's rules."""


class InvalidArgumentError(RtcodecError, ValueError):
    """An argument is out of its documented range (tol < 0, window 0, ...)."""


class FrameIndexError(InvalidArgumentError, IndexError):
    """A frame number outside the animation (``reader[i]``, ``reader.frame(i)``)."""


class InputFileError(RtcodecError, OSError):
    """An animation or mesh file is missing, unreadable or malformed."""


class OutputFileError(RtcodecError, OSError):
    """An output file or folder cannot be written (its folder is missing or read-only, the disk is full)."""


class UnsupportedInputError(InputFileError):
    """The file is well formed but uses a feature rtcodec does not read."""


# --- bad .rtb data ------------------------------------------------------------


class RtbFormatError(RtcodecError, ValueError):
    """The bytes are not a valid .rtb stream."""


class TruncatedError(RtbFormatError, EOFError):
    """The stream ended before a complete structure (or before the end chunk)."""


class ChecksumError(RtbFormatError):
    """A chunk's CRC32 does not match its bytes."""


class UnsupportedVersionError(RtbFormatError):
    """The file's major version, a critical chunk or a codec id is unknown."""


class LimitExceededError(RtbFormatError):
    """A size the file declares exceeds the reader's limits; nothing was allocated."""


class CorruptDataError(RtbFormatError):
    """Bytes were read in full and pass their checksum but make no sense."""
