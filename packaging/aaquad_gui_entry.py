"""Entry point of the standalone bundle (PyInstaller runs this file)."""

import sys

from aaquad_gui.app import main

if __name__ == "__main__":
    sys.exit(main())
