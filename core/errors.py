"""Exception and warning types of the engine.

Every problem with user input is raised as an :class:`InputError` (or a subclass)
whose message names the file, the frame and the problem, so that the CLI and the
GUI can show it as is, without a traceback.
"""

from __future__ import annotations

from pathlib import Path


class AaquadError(Exception):
    """Base class of every error the engine raises on purpose."""


class InputError(AaquadError):
    """Bad input: an unreadable file, an inconsistent sequence, an invalid mesh.

    Parameters
    ----------
    problem : str
        What is wrong, in one sentence.
    path : str or Path, optional
        The file concerned.
    frame : int, optional
        The frame index (0-based, in the sequence as loaded) concerned.
    """

    def __init__(self, problem: str, path: str | Path | None = None, frame: int | None = None):
        self.problem = problem
        self.path = None if path is None else str(path)
        self.frame = frame
        super().__init__(self._format())

    def _format(self) -> str:
        where = []
        if self.path is not None:
            where.append(self.path)
        if self.frame is not None:
            where.append(f"frame {self.frame}")
        return ": ".join([", ".join(where), self.problem]) if where else self.problem


class UnsupportedFormatError(InputError):
    """A file whose extension or content is not a supported mesh or sequence format."""


class MeshValidationError(InputError):
    """A mesh that is read correctly but cannot be processed (non-manifold, NaN, ...)."""


class SequenceMismatchError(InputError):
    """Frames of a sequence that do not share vertex count or connectivity."""


class OutputError(InputError):
    """An output location that cannot or must not be written: a folder where a file is
    expected, a path below a file, no permission, or a place that would overwrite,
    delete or mix with the input. Raised before any computation where possible."""


class ParameterError(AaquadError, ValueError):
    """A parameter outside its documented bounds."""


class StageError(AaquadError):
    """A pipeline stage that failed on valid input (e.g. a solver that did not converge)."""

    def __init__(self, stage: str, problem: str):
        self.stage = stage
        self.problem = problem
        super().__init__(f"{stage}: {problem}")


class Cancelled(AaquadError):
    """Raised inside a long stage when its cancel token was set."""


class InputWarning(UserWarning):
    """A problem with the input that the engine can work around (degenerate faces, ...)."""
