"""The panel: View3D > Sidebar (N) > aaquad."""

from __future__ import annotations

import bpy

from . import ops
from .props import frame_list


class AAQUAD_PT_remesh(bpy.types.Panel):
    bl_label = "aaquad remesh"
    bl_idname = "AAQUAD_PT_remesh"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "aaquad"

    def draw(self, context):
        layout = self.layout
        s = context.scene.aaquad
        obj = context.active_object
        job = ops.running()

        box = layout.box()
        if obj is not None and obj.type == "MESH":
            box.label(text=obj.name, icon="MESH_DATA")
        else:
            box.label(text="Select an animated mesh object", icon="INFO")

        col = layout.column(heading="Frames")
        col.prop(s, "use_scene_range")
        sub = col.column(align=True)
        sub.active = not s.use_scene_range
        sub.prop(s, "frame_start")
        sub.prop(s, "frame_end")
        col.prop(s, "frame_step")
        frames = frame_list(s, context.scene)
        col.label(
            text=f"{len(frames)} frames read" if frames else "empty frame range", icon="NONE" if frames else "ERROR"
        )
        col.prop(s, "use_reference_first")
        row = col.row()
        row.active = not s.use_reference_first
        row.prop(s, "reference_frame")

        col = layout.column(heading="Field")
        col.prop(s, "alpha", slider=True)
        col.prop(s, "solver")
        col.prop(s, "hard_constraints")
        row = col.row()
        row.active = s.hard_constraints
        row.prop(s, "anisotropy_threshold", slider=True)
        col.prop(s, "boundary_alignment")

        col = layout.column(heading="Quads")
        col.prop(s, "target_quads")
        col.prop(s, "optimize")
        col.prop(s, "storage")

        if job is None:
            layout.operator("aaquad.remesh", icon="MOD_REMESH")
        else:
            if hasattr(layout, "progress"):
                layout.progress(factor=job.progress(), text=job.status().removeprefix("aaquad: "))
            else:
                layout.label(text=job.status())
            layout.operator("aaquad.cancel", icon="CANCEL", text="Cancel (Esc)")


classes = (AAQUAD_PT_remesh,)


def register():
    for c in classes:
        bpy.utils.register_class(c)


def unregister():
    for c in reversed(classes):
        bpy.utils.unregister_class(c)
