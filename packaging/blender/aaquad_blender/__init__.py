"""aaquad for Blender: quad-remesh the active animated mesh object so that its quads
follow how the surface deforms over the animation (Marcias et al., SGP 2013).

View3D > Sidebar > aaquad. See aaquad's README, section "Blender add-on".
"""

from __future__ import annotations

from . import ops, props, ui

_modules = (props, ops, ui)


def register():
    for m in _modules:
        m.register()


def unregister():
    for m in reversed(_modules):
        m.unregister()
