"""Progress inside the encoder, for a caller that shows it: named stages of a window's search, a
detail within the stage, and the frames whose windows are written. Any layer may report (this
module imports nothing of rtcodec).

::

    class Show:
        def stage(self, text): print(text)            # "frames 0-203: fitting 32 bones", ...
        def detail(self, text, share): print(text)    # "1200/2904 vertices in pieces", 0.41
        def finished(self, frames): print(frames)     # frames written so far

    with reporting(Show()):
        rtcodec.encode(animation, tol=0.01)

Stages are reported by the process that encodes the window: with an executor's worker processes
the caller sees only whole windows finish. The reporter's methods must return quickly.
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Iterator
from typing import Protocol

__all__ = ["Reporter", "reporting", "report", "report_detail", "report_finished"]


class Reporter(Protocol):
    def stage(self, text: str) -> None: ...

    def detail(self, text: str, share: float | None) -> None: ...

    def finished(self, frames: int) -> None: ...


_reporter: contextvars.ContextVar[Reporter | None] = contextvars.ContextVar("rtcodec_progress", default=None)


def report(stage: str) -> None:
    """Tell the current reporter (if any) that ``stage`` begins."""
    reporter = _reporter.get()
    if reporter is not None:
        reporter.stage(stage)


def report_detail(text: str, share: float | None = None) -> None:
    """Tell the current reporter (if any) how far the current stage is (called often: cheap);
    ``share``: the part of the stage's work done, 0 to 1, where the stage can measure it."""
    reporter = _reporter.get()
    if reporter is not None:
        reporter.detail(text, share)


def report_finished(frames: int) -> None:
    """Tell the current reporter (if any) that the first ``frames`` frames are written."""
    reporter = _reporter.get()
    if reporter is not None:
        reporter.finished(frames)


@contextlib.contextmanager
def reporting(reporter: Reporter) -> Iterator[None]:
    """Send the progress reported in this block (this thread, this process) to ``reporter``."""
    token = _reporter.set(reporter)
    try:
        yield
    finally:
        _reporter.reset(token)
