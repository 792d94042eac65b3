"""aaquad's evaluation stage."""
