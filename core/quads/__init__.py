"""aaquad's quads stage."""
