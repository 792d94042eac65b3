"""Progress reporting and cooperative cancellation for long stages.

A stage receives a :class:`Progress` and calls :meth:`Progress.update` now and then;
``update`` raises :class:`~core.errors.Cancelled` once the token has been cancelled,
which is how a newer request in the GUI stops a stale one.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable

from .errors import Cancelled

#: ``callback(stage, fraction)`` with ``fraction`` in [0, 1].
ProgressCallback = Callable[[str, float], None]


class CancelToken:
    """A thread-safe flag that a caller sets to ask a running stage to stop."""

    def __init__(self) -> None:
        self._event = threading.Event()

    def cancel(self) -> None:
        self._event.set()

    @property
    def cancelled(self) -> bool:
        return self._event.is_set()


class Progress:
    """Reports a stage's progress to a callback and checks for cancellation.

    Parameters
    ----------
    callback : callable, optional
        Called as ``callback(stage, fraction)``; throttled to about 20 calls a second
        except for the first and the last.
    token : CancelToken, optional
        When cancelled, the next :meth:`update` or :meth:`check` raises ``Cancelled``.
    """

    def __init__(self, callback: ProgressCallback | None = None, token: CancelToken | None = None):
        self.callback = callback
        self.token = token
        self._last = 0.0

    def check(self) -> None:
        """Raise :class:`Cancelled` if the token was cancelled."""
        if self.token is not None and self.token.cancelled:
            raise Cancelled("cancelled")

    def update(self, stage: str, fraction: float) -> None:
        """Report ``fraction`` (0..1) of ``stage`` done, then check for cancellation."""
        self.check()
        if self.callback is None:
            return
        now = time.monotonic()
        if fraction <= 0.0 or fraction >= 1.0 or now - self._last >= 0.05:
            self._last = now
            self.callback(stage, min(max(float(fraction), 0.0), 1.0))


NO_PROGRESS = Progress()


def as_progress(progress: Progress | ProgressCallback | None) -> Progress:
    """Accept a Progress, a bare callback or None."""
    if progress is None:
        return NO_PROGRESS
    if isinstance(progress, Progress):
        return progress
    return Progress(progress)


class TerminalBar:
    """A minimal progress bar on stderr for the CLI (no dependency).

    Draws only when stderr is a terminal, so logs and pipes stay clean.
    """

    def __init__(self, stream=None, width: int = 30):
        self.stream = stream or sys.stderr
        self.width = width
        self.enabled = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._stage = None

    def __call__(self, stage: str, fraction: float) -> None:
        if not self.enabled:
            return
        filled = int(round(fraction * self.width))
        bar = "#" * filled + "-" * (self.width - filled)
        self.stream.write(f"\r{stage:<18} [{bar}] {fraction * 100:5.1f}%")
        if fraction >= 1.0:
            self.stream.write("\n")
        self.stream.flush()
