"""aaquad's io stage."""
