"""Output files of the command-line tools: checked before anything is touched, staged, committed.

The rules, for every tool:

- An output that is one of the command's inputs (the same file, also through symbolic or hard
  links), or a folder that holds an input, is refused before anything is written.
- An existing output file is replaced only with ``--force``.
- Bytes go to a hidden temporary file (``.NAME.*.tmp``) beside the output, renamed over it when
  complete. An OBJ folder that does not exist yet is staged whole beside it and renamed.
- An existing folder for OBJ frames: an empty one is written into; a non-empty one is refused
  unless ``--force``, and then only the frame files of the names being written
  (``frame_0001.obj`` ...) are replaced. A folder that holds other files of that name pattern
  (frames left from a longer sequence, say) is refused, since they would read as part of the
  sequence. Nothing else in the folder is ever moved, replaced or deleted.
- On an error or a signal before the commit (the renames), the temporary files are removed and
  the folder holds what it held; from the commit on, signals wait until the command ends
  (:mod:`.signals`).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import BinaryIO

from ..errors import OutputFileError, describe
from ..io import atomic_write, give_default_mode
from ..io.obj import FRAME_FILE_PATTERN
from .signals import committing, held

__all__ = [
    "STDIO",
    "UsageError",
    "refuse_inputs",
    "refuse_stray_frames",
    "check_output_free",
    "is_folder_name",
    "staged_file",
    "staged_path",
    "staged_frames_folder",
]

STDIO = "-"


class UsageError(Exception):
    """A command line that parses but asks for something impossible (exit 2)."""


def is_folder_name(path: str) -> bool:
    """True for an existing folder or a name ending in a path separator."""
    return path.endswith(("/", os.sep)) or os.path.isdir(path)


def _inside(child: str, folder: str) -> bool:
    return os.path.commonpath([child, folder]) == folder


def refuse_inputs(output: str, inputs: Iterable[str | os.PathLike], *, flag: str = "-o") -> None:
    """Raise :class:`UsageError` if ``output`` is one of ``inputs`` or a folder holding one."""
    if output == STDIO:
        return
    target = os.path.realpath(output)
    for given in inputs:
        source = os.fspath(given)
        if source == STDIO or not os.path.exists(source):
            continue
        if os.path.exists(output) and os.path.samefile(output, source):
            raise UsageError(f"{flag} {output} is the input {source}: choose another output name")
        real_source = os.path.realpath(source)
        if os.path.isdir(target) and _inside(real_source, target):
            raise UsageError(f"{flag} {output} is a folder that holds the input {source}: choose another output")


def check_output_free(path: str, force: bool) -> None:
    """Raise :class:`UsageError` if ``path`` exists (a folder: and is not empty) and ``force`` is off,
    or if ``path`` is ``-`` and standard output is a terminal (binary data would garble it)."""
    if path == STDIO:
        if sys.stdout.isatty():
            raise UsageError("refusing to write binary data to a terminal: redirect standard output or give -o FILE")
        return
    if force or not os.path.lexists(path):
        return
    if not os.path.isdir(path):
        raise UsageError(f"output file {path} exists (use --force to replace it)")
    if any(os.scandir(path)):
        raise UsageError(f"output folder {path} exists and is not empty (use --force to write frame files into it)")


def _parent(path: Path) -> Path:
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise OutputFileError(describe("the output's folder does not exist", path=parent))
    return parent


@contextlib.contextmanager
def _output_errors(path: Path) -> Iterator[None]:
    """OS errors while writing name the user's output, not a temporary path."""
    try:
        yield
    except OutputFileError:
        raise
    except OSError as error:
        reason = error.strerror or type(error).__name__
        raise OutputFileError(describe(f"cannot write the output ({reason})", path=path)) from error


@contextlib.contextmanager
def staged_file(path: str) -> Iterator[BinaryIO]:
    """A binary file that becomes ``path`` only when the block ends without an exception;
    ``-``: standard output, written as it comes."""
    if path == STDIO:
        yield sys.stdout.buffer
        sys.stdout.buffer.flush()
        return
    target = Path(path)
    _parent(target)
    with _output_errors(target), atomic_write(target, creating=held, committing=committing) as stream:
        yield stream


@contextlib.contextmanager
def _temporary_folder(target: Path, prefix: str, inside: Path) -> Iterator[Path]:
    """A new folder in ``inside``, removed with what it holds when the block ends (a signal cannot
    fall between its creation and the removal becoming due)."""
    temp_dir = None
    try:
        with held(), _output_errors(target):
            temp_dir = Path(tempfile.mkdtemp(prefix=prefix, suffix=".tmp", dir=inside))
        yield temp_dir
    finally:
        if temp_dir is not None:
            shutil.rmtree(temp_dir, ignore_errors=True)


@contextlib.contextmanager
def staged_path(path: str) -> Iterator[Path]:
    """A path to write one file at (``<temporary folder>/<name>``) that becomes ``path`` on success."""
    target = Path(path)
    with _temporary_folder(target, f".{target.name}.", _parent(target)) as temp_dir:
        staged = temp_dir / target.name
        with _output_errors(target):
            yield staged
            give_default_mode(staged)
        with committing(), _output_errors(target):
            os.replace(staged, target)


def _stray_frames(folder: Path, names: set[str]) -> list[str]:
    """Files in ``folder`` named like OBJ frames but not among ``names``."""
    return sorted(
        entry.name
        for entry in os.scandir(folder)
        if FRAME_FILE_PATTERN.fullmatch(entry.name) and entry.name not in names
    )


def refuse_stray_frames(folder: str, names: Iterable[str]) -> None:
    """Raise :class:`UsageError` if the existing ``folder`` holds frame files that would not be
    replaced by ``names`` (they would read as part of the new sequence)."""
    if not os.path.isdir(folder):
        return
    stray = _stray_frames(Path(folder), set(names))
    if stray:
        shown = ", ".join(stray[:3]) + (f" and {len(stray) - 3} more" if len(stray) > 3 else "")
        raise UsageError(
            f"output folder {folder} holds frame files that this decode would not replace ({shown}): "
            "remove them or choose another folder"
        )


@contextlib.contextmanager
def staged_frames_folder(path: str) -> Iterator[Path]:
    """A folder to write OBJ frames into (a path that does not exist yet: the writer creates it),
    committed to ``path`` by the rules of this module's docstring."""
    target = Path(path.rstrip("/" + os.sep) or path)
    if not target.is_dir():
        with staged_path(str(target)) as staged:
            yield staged
        return
    # an existing folder: stage inside it (same file system), then move the frame files in
    with _temporary_folder(target, ".rtdec-", target) as temp_dir:
        staged = temp_dir / "frames"
        with _output_errors(target):
            yield staged
            names = sorted(os.listdir(staged))
            refuse_stray_frames(str(target), names)
            clashes = [name for name in names if (target / name).is_dir() and not (target / name).is_symlink()]
            if clashes:
                raise UsageError(
                    f"output folder {target} holds a folder named {clashes[0]}, which a frame file would replace"
                )
            give_default_mode(staged)
        with committing(), _output_errors(target):
            for name in names:
                os.replace(staged / name, target / name)
