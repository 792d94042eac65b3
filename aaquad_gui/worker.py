"""Running pipeline work off the GUI thread.

A :class:`JobRunner` runs one job at a time on a worker thread; submitting a new job
cancels the running one through its cancel token (the engine checks it at every
progress report), and the new job starts once the old one has stopped. Several
runners (the pipeline's, the baseline's) cancel only their own jobs but share one
lock, because numba's parallel kernels must not run from two threads at once; a
runner whose jobs use no numba (the per-frame evaluation: numpy and libigl) is
created with ``exclusive=False`` and runs beside them. The GUI thread never waits.
Progress, results and errors reach the GUI thread as Qt signals.
"""

from __future__ import annotations

import threading
import traceback

from PySide6.QtCore import QObject, Signal

from core.errors import AaquadError, Cancelled
from core.progress import CancelToken, Progress

#: shared by every runner: numba's parallel kernels must not run from two threads
_RUN_LOCK = threading.Lock()


class JobRunner(QObject):
    """Signals: ``progress(job_id, stage, fraction)``, ``partial(job_id, result)`` (an
    intermediate result a job hands over early), ``finished(job_id, result)``,
    ``failed(job_id, message)``, ``cancelled(job_id)``."""

    progress = Signal(int, str, float)
    partial = Signal(int, object)
    finished = Signal(int, object)
    failed = Signal(int, str)
    cancelled = Signal(int)

    def __init__(self, parent=None, exclusive: bool = True):
        super().__init__(parent)
        self.exclusive = exclusive
        self._token: CancelToken | None = None
        self._thread: threading.Thread | None = None
        self._next = 0
        self.current = -1

    def submit(self, fn) -> int:
        """Run ``fn(progress)`` on a worker thread, cancelling the previous job.

        ``progress.partial(obj)`` inside the job emits :attr:`partial`."""
        self.cancel()
        self._next += 1
        job = self._next
        token = CancelToken()
        self._token = token
        self.current = job
        prog = Progress(lambda stage, f: self.progress.emit(job, stage, f), token)
        prog.partial = lambda obj: None if token.cancelled else self.partial.emit(job, obj)

        def run():
            if not self.exclusive:
                self._run(fn, prog, token, job)
                return
            with _RUN_LOCK:  # one job at a time; a stale one is cancelled already
                if token.cancelled:
                    self.cancelled.emit(job)
                    return
                self._run(fn, prog, token, job)

        self._thread = threading.Thread(target=run, name=f"aaquad-job-{job}", daemon=True)
        self._thread.start()
        return job

    def _run(self, fn, prog, token, job):
        try:
            if token.cancelled:
                raise Cancelled("cancelled")
            # leave a core to the renderer: Open3D's software (lavapipe) rendering on
            # the GUI thread stalled while numba's parallel kernels took both cores
            if self.exclusive:
                import numba

                numba.set_num_threads(max(1, numba.config.NUMBA_NUM_THREADS - 1))
            result = fn(prog)
        except Cancelled:
            self.cancelled.emit(job)
        except AaquadError as exc:
            self.failed.emit(job, str(exc))
        except Exception as exc:  # an engine bug must not take the app down
            self.failed.emit(job, f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=3)}")
        else:
            if token.cancelled:
                self.cancelled.emit(job)
            else:
                self.finished.emit(job, result)

    def cancel(self) -> None:
        if self._token is not None:
            self._token.cancel()

    @property
    def busy(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def wait(self, timeout: float | None = None) -> None:
        if self._thread is not None:
            self._thread.join(timeout)
