"""Input and output: animated mesh sequences in, quad meshes and results out.

Sequences are read from folders of OBJ / PLY / OFF / STL frames, ``.npz``, USD and
point caches (PC2, MDD) on a base mesh; the quad mesh goes out as OBJ frames, USD
and point caches. Every write is atomic (no partial file is left behind).
"""

from .caches import read_mdd, read_pc2, write_mdd, write_pc2
from .demo import DEMOS, demo_sequence
from .export import (
    EXPORT_FORMATS,
    StagedFolder,
    check_output_file,
    check_output_folder,
    export_animation,
    save_analysis,
    save_field,
    save_json,
    save_param,
)
from .meshio import MESH_EXTENSIONS, read_mesh, write_obj
from .project import Project, load_project, save_project
from .sequence import MeshSequence, open_sequence, parse_frame_range
from .validation import MeshInfo, check_mesh

__all__ = [
    "DEMOS",
    "EXPORT_FORMATS",
    "MESH_EXTENSIONS",
    "MeshInfo",
    "MeshSequence",
    "Project",
    "StagedFolder",
    "check_mesh",
    "check_output_file",
    "check_output_folder",
    "demo_sequence",
    "export_animation",
    "load_project",
    "open_sequence",
    "parse_frame_range",
    "read_mdd",
    "read_mesh",
    "read_pc2",
    "save_analysis",
    "save_field",
    "save_json",
    "save_param",
    "save_project",
    "write_mdd",
    "write_obj",
    "write_pc2",
]
