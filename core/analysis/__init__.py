"""aaquad's analysis stage."""
