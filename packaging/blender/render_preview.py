"""Render the add-on's result headless (Cycles on the CPU) for the README.

    .venv/bin/python packaging/blender/render_preview.py resources/blender_result.png

Builds a capsule bent by a two-bone armature, runs the add-on's operator on it (from
this checkout), and renders the result object on three frames: quads coloured by
the ``aaquad_angle_dev_color`` attribute (blue 0 deg, white 15, red 30+), quad edges,
singular vertices (green: valence 3, red: valence 5, grey: other) and the source mesh
faintly behind. Blender's UI itself cannot be drawn without a window, so this shows
the result, not the panel.
"""

from __future__ import annotations

import math
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "packaging" / "blender"))
sys.path.insert(0, str(ROOT))

import aaquad_blender  # noqa: E402
import bpy  # noqa: E402

FRAMES = (1, 12, 24)


def capsule():
    """The corpus' capsule, finer than the tests' one, as lists for bpy."""
    from core.io.corpus import capsule as corpus_capsule

    V, F = corpus_capsule(seg=32, body=14, cap=7)
    return [tuple(map(float, v)) for v in V], F


def scene_with_bending_capsule(n_frames=24):
    bpy.ops.wm.read_homefile(use_empty=True)
    V, F = capsule()
    me = bpy.data.meshes.new("Arm")
    me.from_pydata(V, [], F)
    ob = bpy.data.objects.new("Arm", me)
    bpy.context.scene.collection.objects.link(ob)
    arm = bpy.data.armatures.new("Rig")
    rig = bpy.data.objects.new("Rig", arm)
    bpy.context.scene.collection.objects.link(rig)
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    lo = arm.edit_bones.new("lower")
    lo.head, lo.tail = (0, 0, 0), (0, 0, 1)
    up = arm.edit_bones.new("upper")
    up.head, up.tail, up.parent, up.use_connect = (0, 0, 1), (0, 0, 2), lo, True
    bpy.ops.object.mode_set(mode="OBJECT")
    g1, g2 = ob.vertex_groups.new(name="lower"), ob.vertex_groups.new(name="upper")
    for v in me.vertices:
        w = min(max((v.co.z - 0.75) / 0.5, 0.0), 1.0)
        g1.add([v.index], 1 - w, "REPLACE")
        g2.add([v.index], w, "REPLACE")
    ob.modifiers.new("Armature", "ARMATURE").object = rig
    pb = rig.pose.bones["upper"]
    pb.rotation_mode = "XYZ"
    sc = bpy.context.scene
    sc.frame_start, sc.frame_end = 1, n_frames
    for f in range(1, n_frames + 1):
        pb.rotation_euler = (math.radians(-95 * (f - 1) / (n_frames - 1)), 0, 0)
        pb.keyframe_insert("rotation_euler", frame=f)
    sc.frame_set(1)
    bpy.context.view_layer.objects.active = ob
    ob.select_set(True)
    return ob


def material(name, color=None, attribute=None, alpha=1.0):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    bsdf = nt.nodes["Principled BSDF"]
    bsdf.inputs["Roughness"].default_value = 0.6
    if attribute:
        node = nt.nodes.new("ShaderNodeAttribute")
        node.attribute_name = attribute
        nt.links.new(node.outputs["Color"], bsdf.inputs["Base Color"])
    else:
        bsdf.inputs["Base Color"].default_value = (*color, 1.0)
    if alpha < 1.0:
        bsdf.inputs["Alpha"].default_value = alpha
    return mat


def main(out: Path) -> None:
    aaquad_blender.register()
    src = scene_with_bending_capsule()
    s = bpy.context.scene.aaquad
    s.target_quads = 500
    with tempfile.TemporaryDirectory() as tmp:
        bpy.ops.wm.save_as_mainfile(filepath=str(Path(tmp) / "preview.blend"))
        bpy.ops.aaquad.remesh("EXEC_DEFAULT")
        res = bpy.data.objects["Arm_quads"]
        _render(src, res, out, Path(tmp))


def _render(src, res, out: Path, tmp: Path) -> None:
    from aaquad_blender.result import COLOR_ATTR, SINGULAR_GROUP, VALENCE_ATTR

    sc = bpy.context.scene
    res.data.materials.append(material("deviation", attribute=COLOR_ATTR))
    wire = res.copy()  # the same mesh and Mesh Cache, drawn as its quad edges
    sc.collection.objects.link(wire)
    w = wire.modifiers.new("edges", "WIREFRAME")
    w.thickness, w.use_replace, w.use_even_offset = 0.006, True, True
    wire.data = res.data
    wire.material_slots[0].link = "OBJECT"
    wire.material_slots[0].material = material("edges", color=(0.02, 0.02, 0.02))
    src.data.materials.append(material("source", color=(0.3, 0.3, 0.3)))
    for ob in (src, bpy.data.objects["Rig"]):  # the input mesh beside it, with its rig
        ob.location.y = -1.6
    src.hide_render = False

    singular = [
        v.index for v in res.data.vertices for g in v.groups if g.group == res.vertex_groups[SINGULAR_GROUP].index
    ]
    valence = np.array([d.value for d in res.data.attributes[VALENCE_ATTR].data])
    mats = {
        3: material("v3", color=(0.0, 0.7, 0.1)),
        5: material("v5", color=(0.85, 0.0, 0.0)),
        0: material("vx", color=(0.4, 0.4, 0.4)),
    }

    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    sc.collection.objects.link(cam)
    cam.location = (5.2, -0.9, 2.0)
    target = bpy.data.objects.new("Target", None)
    target.location = (0.0, -0.6, 0.95)
    sc.collection.objects.link(target)
    track = cam.constraints.new("TRACK_TO")
    track.target, track.track_axis, track.up_axis = target, "TRACK_NEGATIVE_Z", "UP_Y"
    cam.data.lens = 50
    sc.camera = cam
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy = 2.2
    sun.rotation_euler = (math.radians(40), math.radians(10), math.radians(30))
    sc.collection.objects.link(sun)
    sc.world = bpy.data.worlds.new("World")
    sc.world.use_nodes = True
    sc.world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.9, 0.9, 0.92, 1.0)
    sc.world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.6
    sc.render.engine = "CYCLES"
    sc.cycles.device = "CPU"
    sc.cycles.samples = 24
    sc.cycles.use_denoising = False
    sc.render.resolution_x, sc.render.resolution_y = 560, 560
    sc.render.film_transparent = False
    sc.view_settings.view_transform = "Standard"

    images = []
    for f in FRAMES:
        sc.frame_set(f)
        ev = res.evaluated_get(bpy.context.evaluated_depsgraph_get())
        me = ev.to_mesh()
        co = np.array([me.vertices[i].co[:] for i in singular])
        ev.to_mesh_clear()
        dots = []
        for i, p in zip(singular, co):
            bpy.ops.mesh.primitive_uv_sphere_add(radius=0.03, location=tuple(p), segments=12, ring_count=6)
            dot = bpy.context.active_object
            dot.data.materials.append(mats.get(int(valence[i]), mats[0]))
            dots.append(dot)
        path = tmp / f"frame_{f}.png"
        sc.render.filepath = str(path)
        bpy.ops.render.render(write_still=True)
        images.append(path)
        for dot in dots:
            bpy.data.objects.remove(dot, do_unlink=True)
    _compose(images, out, len(res.data.polygons))


def _compose(images, out: Path, n_quads: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image as mpimg
    from aaquad_blender.result import COLOR_RANGE, deviation_colors
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import LinearSegmentedColormap, Normalize
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 5.0), dpi=100)
    fig.suptitle(
        f"The add-on's result object ({n_quads} quads, animated by a Mesh Cache modifier) beside the "
        "source mesh (grey)",
        fontsize=11,
        y=0.985,
    )
    for k, (f, p) in enumerate(zip(FRAMES, images)):
        ax = fig.add_axes([k / 3 + 0.005, 0.13, 1 / 3 - 0.01, 0.78])
        ax.imshow(mpimg.imread(str(p)))
        ax.set_axis_off()
        ax.set_title(f"frame {f}", fontsize=10)
    t = np.linspace(0, 1, 64)
    lin = deviation_colors(t * COLOR_RANGE)[:, :3]
    srgb = np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * lin ** (1 / 2.4) - 0.055)
    cmap = LinearSegmentedColormap.from_list("dev", srgb)
    cax = fig.add_axes([0.3, 0.095, 0.4, 0.025])
    fig.colorbar(ScalarMappable(Normalize(0, COLOR_RANGE), cmap), cax=cax, orientation="horizontal")
    cax.set_xlabel(
        "aaquad_angle_dev: mean |corner angle - 90°| of each quad over the frames (degrees); "
        "singular vertices: green valence 3, red valence 5",
        fontsize=9,
    )
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig).print_png(str(out))
    print(f"render_preview: wrote {out}")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else ROOT / "resources" / "blender_result.png"))
