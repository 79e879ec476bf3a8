"""Signals of the command-line tools: SIGINT, SIGTERM and SIGHUP end a command cleanly.

While a command runs (:func:`handled`), each of the three signals raises an exception where the
program is: :class:`KeyboardInterrupt` for SIGINT, :class:`Terminated` for SIGTERM and SIGHUP.
Both derive from :class:`BaseException` only, so every ``with`` block and ``except BaseException``
on the way out removes its temporary files. The tool then exits with ``128 + signal``.

An output becomes the user's file at one rename, the *commit* (:func:`committing`). From the
moment a commit starts, a signal no longer interrupts: it is noted and the command completes
(exit 0). So after any signal the output either was not touched or is complete.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

__all__ = ["Terminated", "handled", "held", "committing", "received", "HANDLED_SIGNALS"]

HANDLED_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))


class Terminated(BaseException):
    """SIGTERM or SIGHUP arrived while a command ran (``signum`` says which)."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum

    def __str__(self) -> str:
        return f"terminated by {signal.Signals(self.signum).name}"


class _State:
    deferring = False
    deferred: int | None = None
    raised = False
    signum: int | None = None  # the signal that raised, once one has


_state = _State()


def _handler(signum: int, _frame) -> None:
    if _state.deferring or _state.raised:
        # committing, or already on the way out: cleanup must not be interrupted a second time
        _state.deferred = _state.deferred or signum
        return
    _state.raised, _state.signum = True, signum
    if signum == signal.SIGINT:
        raise KeyboardInterrupt
    raise Terminated(signum)


def received() -> int | None:
    """The signal that has interrupted the current command, if any. A library that catches the
    exception a signal raised inside its own code may raise another in its place (numpy can):
    the command is still ending because of the signal."""
    return _state.signum


@contextlib.contextmanager
def handled() -> Iterator[None]:
    """Install the handlers for the duration of one command (main thread only; elsewhere a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {signum: signal.signal(signum, _handler) for signum in HANDLED_SIGNALS}
    _state.deferring, _state.deferred, _state.raised, _state.signum = False, None, False, None
    try:
        yield
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)
        _state.deferring, _state.deferred, _state.raised, _state.signum = False, None, False, None


@contextlib.contextmanager
def held() -> Iterator[None]:
    """A short step that a signal must not cut in two (creating a temporary file and keeping its
    name, so that it is removed on the way out): a signal that arrives in the block acts at its end."""
    if _state.deferring:  # committing already: signals stay held
        yield
        return
    _state.deferring = True
    try:
        yield
    finally:
        _state.deferring = False
    signum, _state.deferred = _state.deferred, None
    if signum is not None and not _state.raised:
        _state.raised, _state.signum = True, signum
        raise KeyboardInterrupt if signum == signal.SIGINT else Terminated(signum)


@contextlib.contextmanager
def committing() -> Iterator[None]:
    """The commit of an output: signals are held from here to the end of the command."""
    _state.deferring = True
    yield


def worker_initializer() -> None:
    """For worker processes of a tool: SIGINT and SIGHUP are the parent's to handle; SIGTERM (the
    parent's way to stop a worker) ends the worker at once."""
    for signum in HANDLED_SIGNALS:
        signal.signal(signum, signal.SIG_DFL if signum == getattr(signal, "SIGTERM", None) else signal.SIG_IGN)
