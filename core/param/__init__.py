"""aaquad's param stage."""
