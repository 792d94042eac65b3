"""aaquad's desktop application: a thin Qt shell over :mod:`core`'s Pipeline."""
