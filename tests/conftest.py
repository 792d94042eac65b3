"""Shared fixtures: small sequences written to temporary folders by the project's own code."""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import numpy as np
import pytest

from core.io import demo
from core.io.meshio import write_obj


def write_frames(folder: Path, V: np.ndarray, F, names=None, ext: str = ".obj") -> list[Path]:
    """Write frames (k, n, 3) as OBJ files; returns the paths."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, Vi in enumerate(V):
        p = folder / ((names[i] if names else f"{i}") + ext)
        write_obj(p, Vi, F)
        paths.append(p)
    return paths


def tree_digest(folder: Path) -> dict:
    """Content hash of every file under ``folder`` (to prove inputs are left alone)."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def summary_fields(text: str) -> dict[str, str]:
    """The CLI's summary lines ``label   value`` as {label: value}, whatever the column widths."""
    out = {}
    for line in text.splitlines():
        parts = re.split(r"\s{2,}", line.strip(), maxsplit=1)
        if len(parts) == 2:
            out[parts[0]] = parts[1]
    return out


@pytest.fixture
def tube():
    return demo.bending_tube(n_around=12, n_along=16, n_frames=6)


@pytest.fixture
def tube_folder(tmp_path, tube):
    V = tube.load_all()
    write_frames(tmp_path / "tube", V, tube.faces, names=[f"{i + 1}" for i in range(len(V))])
    return tmp_path / "tube"
