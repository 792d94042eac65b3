"""The panel's settings, stored on the scene (``scene.aaquad``).

The engine's parameters are built from their definitions in ``core.params`` (title,
default, bounds, tooltip via ``core.params.describe``), so they state the same bounds
and help as the command line and the desktop app.
"""

from __future__ import annotations

import bpy

from .engine import load_core

#: (property name, parameter group in PipelineParams, dataclass name, field name)
ENGINE_SETTINGS = (
    ("alpha", "field", "FieldParams", "alpha"),
    ("solver", "field", "FieldParams", "solver"),
    ("hard_constraints", "field", "FieldParams", "hard_constraints"),
    ("anisotropy_threshold", "field", "FieldParams", "anisotropy_threshold"),
    ("boundary_alignment", "field", "FieldParams", "boundary_alignment"),
    ("target_quads", "param", "ParamParams", "target_quads"),
    ("optimize", "quads", "QuadParams", "optimize"),
)

INT_MAX = 2**31 - 1


def _specs():
    import importlib

    core = load_core()
    params = importlib.import_module(core.__name__ + ".params")
    out = {}
    for prop, group, cls_name, field in ENGINE_SETTINGS:
        spec = next(s for s in params.describe(getattr(params, cls_name)) if s.name == field)
        out[prop] = (group, spec)
    ref = next(s for s in params.describe(params.AnalysisParams) if s.name == "reference")
    return out, ref


def _prop(spec):
    """A bpy property for one ParamSpec."""
    doc = spec.doc
    if spec.suggested:
        doc += f" Suggested: {spec.suggested[0]:g}-{spec.suggested[1]:g}."
    if spec.type is bool:
        return bpy.props.BoolProperty(name=spec.title, description=doc, default=bool(spec.default))
    if spec.choices:
        items = [(str(c), str(c).upper() if len(str(c)) <= 3 else str(c).capitalize(), "") for c in spec.choices]
        return bpy.props.EnumProperty(name=spec.title, description=doc, items=items, default=str(spec.default))
    kw = {}
    if spec.type is int:
        kw["min"] = int(spec.lo) if spec.lo is not None else -INT_MAX
        kw["max"] = min(int(spec.hi), INT_MAX) if spec.hi is not None else INT_MAX
        if kw["max"] > 100_000:
            kw["soft_max"] = 100_000
        return bpy.props.IntProperty(name=spec.title, description=doc, default=int(spec.default), **kw)
    if spec.lo is not None:
        kw["min"] = float(spec.lo)
    if spec.hi is not None:
        kw["max"] = float(spec.hi)
    if spec.step:
        kw["step"] = max(1, int(round(spec.step * 100)))  # Blender's float step is in hundredths
        kw["precision"] = 3 if spec.step < 0.01 else 2
    return bpy.props.FloatProperty(name=spec.title, description=doc, default=float(spec.default), **kw)


def _build_settings_class():
    specs, ref = _specs()
    ann = {prop: _prop(spec) for prop, (_, spec) in specs.items()}
    ann["use_reference_first"] = bpy.props.BoolProperty(
        name="Rest pose on the first frame",
        default=True,
        description=ref.doc + " On: the first frame read. Off: the frame given below.",
    )
    ann["reference_frame"] = bpy.props.IntProperty(
        name=ref.title, default=1, description=ref.doc + " A scene frame, one of the frames read."
    )
    ann["use_scene_range"] = bpy.props.BoolProperty(
        name="Scene frame range", default=True, description="Read the scene's frame range; off: the range given below"
    )
    ann["frame_start"] = bpy.props.IntProperty(name="Start", default=1, description="First frame to read")
    ann["frame_end"] = bpy.props.IntProperty(name="End", default=250, description="Last frame to read")
    ann["frame_step"] = bpy.props.IntProperty(
        name="Step",
        default=1,
        min=1,
        max=10_000,
        description="Read every n-th frame; the result interpolates linearly in between",
    )
    ann["storage"] = bpy.props.EnumProperty(
        name="Animation",
        default="PC2",
        description="How the result object is animated over the frames",
        items=[
            (
                "PC2",
                "Point cache (PC2)",
                "A PC2 file next to the .blend, played by a Mesh Cache modifier: compact, streamed from disk, "
                "the format aaquad's command line exports (needs a saved .blend; undo keeps the file)",
            ),
            (
                "SHAPE_KEYS",
                "Shape keys",
                "One shape key per frame read, keyed in turn: everything inside the .blend "
                "(grows with frames x vertices)",
            ),
        ],
    )
    return type("AAQUAD_PG_settings", (bpy.types.PropertyGroup,), {"__annotations__": ann})


AAQUAD_PG_settings = _build_settings_class()


def engine_settings(settings) -> dict:
    """``{"field.alpha": 0.4, ...}`` from the scene's settings (for engine.make_params)."""
    specs, _ = _specs()
    out = {}
    for prop, (group, spec) in specs.items():
        value = getattr(settings, prop)
        if spec.type is int:
            value = int(value)
        elif spec.type is float:
            value = float(f"{value:.7g}")  # Blender keeps floats in single precision: 0.4, not 0.4000000059604645
        out[f"{group}.{spec.name}"] = value
    return out


def frame_list(settings, scene) -> list[int]:
    """The scene frames to read."""
    if settings.use_scene_range:
        start, end = scene.frame_start, scene.frame_end
    else:
        start, end = settings.frame_start, settings.frame_end
    return list(range(start, end + 1, max(1, settings.frame_step)))


def reference_index(settings, frames: list[int]) -> int:
    """Index of the rest-pose frame among ``frames``; ValueError when it is not read."""
    if settings.use_reference_first:
        return 0
    f = settings.reference_frame
    if f not in frames:
        step = frames[1] - frames[0] if len(frames) > 1 else 1
        raise ValueError(
            f"reference frame {f} is not among the frames read ({frames[0]}-{frames[-1]}"
            + (f", step {step}" if step > 1 else "")
            + ")"
        )
    return frames.index(f)


classes = (AAQUAD_PG_settings,)


def register():
    for c in classes:
        bpy.utils.register_class(c)
    bpy.types.Scene.aaquad = bpy.props.PointerProperty(type=AAQUAD_PG_settings)


def unregister():
    del bpy.types.Scene.aaquad
    for c in reversed(classes):
        bpy.utils.unregister_class(c)
