"""aaquad's field stage."""
