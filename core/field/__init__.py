"""The cross field: the discrete connection of the reference mesh and the smoothed field (paper Sec. 3.2)."""

from .connection import FaceConnection, face_connection
from .smoothing import FieldResult, singularities, smooth_field

__all__ = ["FaceConnection", "FieldResult", "face_connection", "singularities", "smooth_field"]
