"""aaquad's engine: animation-aware quad meshing on numpy arrays.

No Qt and no viewer is imported here or in any submodule: the engine runs in a
batch job, a test or the GUI's worker thread alike.
"""

__version__ = "0.1.0"
