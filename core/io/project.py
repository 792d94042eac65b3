"""Project files: the input, how it is read, every parameter, view settings, a version.

A project is a small JSON file::

    {"aaquad_project": 1, "version": "0.3.0",
     "input": {"path": "../shots/run", "pattern": null, "frames": null, "base": null, "prim": null,
               "demo": null},
     "parameters": {"analysis": {...}, "field": {...}, "param": {...}},
     "view": {...}}

``path`` is stored relative to the project file's folder when it lies below it, so a
project travels with its data. Files written by a newer format are refused with a
clear message rather than half-read.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from .. import __version__
from ..errors import InputError
from ..params import PipelineParams
from .demo import demo_sequence
from .meshio import atomic_write_bytes
from .sequence import MeshSequence, open_sequence, parse_frame_range

PROJECT_FORMAT = 1


@dataclass(frozen=True)
class Project:
    """What a project file holds.

    Attributes
    ----------
    path : str or None
        The sequence (absolute once loaded); None with ``demo``.
    demo : str or None
        Name of a generated demo sequence.
    pattern, frames, base, prim : str or None
        How the sequence is read (see :func:`core.io.sequence.open_sequence`).
    params : PipelineParams
    view : dict
        GUI settings (layers, camera, frame), kept as given.
    """

    path: str | None = None
    demo: str | None = None
    pattern: str | None = None
    frames: str | None = None
    base: str | None = None
    prim: str | None = None
    params: PipelineParams = field(default_factory=PipelineParams)
    view: dict = field(default_factory=dict)

    def open_sequence(self) -> MeshSequence:
        """The sequence this project names (a demo, or the file or folder)."""
        if self.demo:
            try:
                return demo_sequence(self.demo).select(parse_frame_range(self.frames))
            except KeyError as exc:
                raise InputError(str(exc.args[0])) from None
        if not self.path:
            raise InputError("the project names no input sequence")
        return open_sequence(self.path, pattern=self.pattern, frames=self.frames, base=self.base, prim=self.prim)


def save_project(path: str | Path, project: Project) -> None:
    """Write a project file atomically."""
    path = Path(path)
    src = project.path
    if src:
        src_abs = Path(src).resolve()
        try:
            rel = os.path.relpath(src_abs, path.resolve().parent)
            src = rel if not rel.startswith("..") else str(src_abs)
        except ValueError:  # another drive
            src = str(src_abs)
    data = {
        "aaquad_project": PROJECT_FORMAT,
        "version": __version__,
        "input": {
            "path": src,
            "demo": project.demo,
            "pattern": project.pattern,
            "frames": project.frames,
            "base": project.base,
            "prim": project.prim,
        },
        "parameters": project.params.to_dict(),
        "view": project.view,
    }
    atomic_write_bytes(path, (json.dumps(data, indent=2) + "\n").encode())


def load_project(path: str | Path) -> Project:
    """Read a project file; errors name the file and the problem."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError("project file not found", path) from None
    except IsADirectoryError:
        raise InputError("is a folder, expected a project file", path) from None
    except OSError as exc:
        raise InputError(f"cannot read project file ({exc.strerror or exc})", path) from None
    except UnicodeDecodeError:
        raise InputError("not a project file: not UTF-8 text", path) from None
    except json.JSONDecodeError as exc:
        raise InputError(f"not a project file: invalid JSON at line {exc.lineno}", path) from None
    if not isinstance(data, dict) or "aaquad_project" not in data:
        raise InputError("not an aaquad project file (no 'aaquad_project' key)", path)
    fmt = data["aaquad_project"]
    if not isinstance(fmt, int) or fmt < 1:
        raise InputError(f"invalid project format {fmt!r}", path)
    if fmt > PROJECT_FORMAT:
        raise InputError(
            f"written by a newer aaquad (project format {fmt}, version {data.get('version', '?')}); "
            f"this is aaquad {__version__}, which reads format {PROJECT_FORMAT}: please update",
            path,
        )
    inp = data.get("input") or {}
    if not isinstance(inp, dict):
        raise InputError(f"'input' must be an object, got {type(inp).__name__}", path)
    for key in ("path", "demo", "pattern", "frames", "base", "prim"):
        if inp.get(key) is not None and not isinstance(inp[key], str):
            raise InputError(f"input '{key}' must be text, got {inp[key]!r}", path)
    src = inp.get("path")
    if not src and not inp.get("demo"):
        raise InputError("the project names no input sequence (neither 'input.path' nor 'input.demo')", path)
    if src and not Path(src).is_absolute():
        src = str((path.resolve().parent / src).resolve())
    for key in ("parameters", "view"):
        if not isinstance(data.get(key) or {}, dict):
            raise InputError(f"'{key}' must be an object, got {type(data[key]).__name__}", path)
    try:
        params = PipelineParams.from_dict(data.get("parameters") or {})
    except (TypeError, ValueError, AttributeError) as exc:
        raise InputError(f"invalid parameters ({exc})", path) from None
    return Project(
        path=src,
        demo=inp.get("demo"),
        pattern=inp.get("pattern"),
        frames=inp.get("frames"),
        base=inp.get("base"),
        prim=inp.get("prim"),
        params=params,
        view=data.get("view") or {},
    )
