"""The result object: the quad mesh, animated over the frames read.

- mesh: the quads on the reference frame (what edit mode shows);
- animation: a Mesh Cache modifier playing a PC2 file written next to the .blend, or
  one shape key per frame read, each keyed to 1 on its frame and 0 on its neighbours';
- vertex group ``aaquad_singular``: the irregular quad vertices (interior valence
  other than 4, boundary valence other than 3); point attribute ``aaquad_valence``;
- face attributes ``aaquad_angle_dev`` (per quad, mean over the frames and its corners
  of |corner angle - 90 deg|) and ``aaquad_angle_dev_max`` (worst corner, worst frame),
  and the colour attribute ``aaquad_angle_dev_color`` (blue 0 deg, white 15, red 30 and
  more), which the viewport's Solid mode shows with Color: Attribute.
"""

from __future__ import annotations

import json
import os

import bpy
import numpy as np

SINGULAR_GROUP = "aaquad_singular"
ANGLE_ATTR = "aaquad_angle_dev"
ANGLE_MAX_ATTR = "aaquad_angle_dev_max"
VALENCE_ATTR = "aaquad_valence"
COLOR_ATTR = "aaquad_angle_dev_color"
CACHE_MODIFIER = "aaquad animation"
#: degrees of deviation shown as full red
COLOR_RANGE = 30.0


def deviation_colors(dev: np.ndarray) -> np.ndarray:
    """RGBA (f, 4) in linear colour: blue (0 deg) - white (15) - red (30 and more)."""
    t = np.clip(np.asarray(dev, np.float64) / COLOR_RANGE, 0.0, 1.0)[:, None]
    blue, white, red = np.array([0.05, 0.15, 0.8]), np.array([0.9, 0.9, 0.9]), np.array([0.8, 0.03, 0.02])
    rgb = np.where(t < 0.5, blue + (white - blue) * (2 * t), white + (red - white) * (2 * t - 1))
    return np.concatenate([rgb, np.ones((rgb.shape[0], 1))], axis=1)


def cache_path(result_name: str) -> str:
    """An unused PC2 path next to the saved .blend (absolute): ``<blend>_<name>.pc2``."""
    blend = bpy.data.filepath
    folder, stem = os.path.dirname(blend), os.path.splitext(os.path.basename(blend))[0]
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in result_name)
    path = os.path.join(folder, f"{stem}_{safe}.pc2")
    n = 1
    while os.path.exists(path):  # never overwrite a cache another object (or an undone one) plays
        path = os.path.join(folder, f"{stem}_{safe}.{n:03d}.pc2")
        n += 1
    return path


def _fcurves_of(id_data):
    """The F-curves of an ID's action, on Blender 4.2-4.3 (action.fcurves) and on
    layered actions (4.4 and later: layers > strips > channelbags)."""
    ad = id_data.animation_data
    act = ad.action if ad else None
    if act is None:
        return []
    curves = []
    for layer in getattr(act, "layers", ()):
        for strip in layer.strips:
            for bag in getattr(strip, "channelbags", ()):
                curves.extend(bag.fcurves)
    if not curves and hasattr(act, "fcurves"):
        curves = list(act.fcurves)
    return curves


def add_shape_keys(obj, positions: np.ndarray, frames: list[int]) -> None:
    """One shape key per frame, value 1 on its frame and 0 on the neighbouring frames
    read (linear in between, held before the first and after the last)."""
    obj.shape_key_add(name="Basis", from_mix=False)
    k = len(frames)
    for i, f in enumerate(frames):
        kb = obj.shape_key_add(name=f"frame {f}", from_mix=False)
        kb.data.foreach_set("co", np.ascontiguousarray(positions[i], np.float32).ravel())
        if k == 1:
            kb.value = 1.0
            continue
        for j in (i - 1, i, i + 1):
            if 0 <= j < k:
                kb.value = 1.0 if j == i else 0.0
                kb.keyframe_insert("value", frame=frames[j])
    for fc in _fcurves_of(obj.data.shape_keys):
        for kp in fc.keyframe_points:
            kp.interpolation = "LINEAR"
        fc.update()


def write_cache(name: str, positions: np.ndarray, frames: list[int], write_pc2) -> str:
    """Write the frames to a new PC2 file next to the .blend; returns its path."""
    path = cache_path(name)
    step = frames[1] - frames[0] if len(frames) > 1 else 1
    k, q = positions.shape[:2]
    write_pc2(path, iter(positions), q, k, start=float(frames[0]), rate=float(step))
    return path


def add_mesh_cache(obj, path: str, frames: list[int]) -> None:
    """A Mesh Cache modifier playing the PC2 at ``path``, sample i on frame frames[i]."""
    step = frames[1] - frames[0] if len(frames) > 1 else 1
    mod = obj.modifiers.new(CACHE_MODIFIER, "MESH_CACHE")
    mod.cache_format = "PC2"
    mod.filepath = bpy.path.relpath(path)
    mod.play_mode = "SCENE"
    mod.time_mode = "FRAME"
    mod.interpolation = "LINEAR"
    mod.deform_mode = "OVERWRITE"
    # the modifier reads sample (frame_scale * scene frame - frame_start): sample i on
    # scene frame frames[0] + i * step
    mod.frame_scale = 1.0 / step
    mod.frame_start = frames[0] / step


def unique_name(base: str) -> str:
    if base not in bpy.data.objects and base not in bpy.data.meshes:
        return base
    n = 1
    while f"{base}.{n:03d}" in bpy.data.objects or f"{base}.{n:03d}" in bpy.data.meshes:
        n += 1
    return f"{base}.{n:03d}"


def build_result(
    scene, source_name: str, collection, res, frames: list[int], matrix, storage: str, write_pc2, info: dict
) -> tuple[object, str | None]:
    """Create the result object in ``collection``; returns (object, PC2 path or None).

    ``res`` is an :class:`~.engine.EngineResult`; ``matrix`` the result's world
    matrix (4, 4); ``storage`` "PC2" or "SHAPE_KEYS"; ``info`` goes, as JSON, into
    the object's custom property ``aaquad``.
    """
    name = unique_name(f"{source_name}_quads")
    # the file first: when it cannot be written, nothing has been added to the .blend
    path = write_cache(name, res.positions, frames, write_pc2) if storage == "PC2" else None
    me = obj = None
    try:
        me = bpy.data.meshes.new(name)
        _fill_mesh(me, res)
        obj = bpy.data.objects.new(name, me)
        collection.objects.link(obj)
        obj.matrix_world = [list(r) for r in np.asarray(matrix, dtype=np.float64)]
        vg = obj.vertex_groups.new(name=SINGULAR_GROUP)
        if res.singular.size:
            vg.add(res.singular.tolist(), 1.0, "REPLACE")
        if path is not None:
            add_mesh_cache(obj, path, frames)
        elif len(frames) > 1:
            add_shape_keys(obj, res.positions, frames)
        obj["aaquad"] = json.dumps(info)
    except Exception:
        if obj is not None:
            bpy.data.objects.remove(obj, do_unlink=True)
        if me is not None:
            bpy.data.meshes.remove(me)
        if path is not None and os.path.exists(path):
            os.remove(path)
        raise
    return obj, path


def _fill_mesh(me, res) -> None:
    """The quads on the reference frame, their valence, angle deviation and its colours."""
    Q = res.Q
    ref = res.positions[res.reference]
    me.from_pydata(ref.astype(np.float64).tolist(), [], Q.tolist())
    me.validate(clean_customdata=False)
    me.update()
    f = len(me.polygons)
    if f != Q.shape[0] or len(me.vertices) != ref.shape[0]:
        raise RuntimeError(f"Blender changed the quad mesh while building it ({Q.shape[0]} quads -> {f})")
    a = me.attributes.new(ANGLE_ATTR, "FLOAT", "FACE")
    a.data.foreach_set("value", res.angle_dev.astype(np.float32))
    a = me.attributes.new(ANGLE_MAX_ATTR, "FLOAT", "FACE")
    a.data.foreach_set("value", res.angle_dev_max.astype(np.float32))
    a = me.attributes.new(VALENCE_ATTR, "INT", "POINT")
    a.data.foreach_set("value", res.valence.astype(np.int32))
    col = me.color_attributes.new(COLOR_ATTR, "BYTE_COLOR", "CORNER")
    col.data.foreach_set("color", np.repeat(deviation_colors(res.angle_dev), 4, axis=0).astype(np.float32).ravel())
    me.color_attributes.active_color = col
    me.color_attributes.render_color_index = me.color_attributes.active_color_index
