"""The Blender add-on (packaging/blender/aaquad_blender), headless through the ``bpy``
module from PyPI (the project's ``blender`` extra; skipped when it is not installed).

A capsule bent by a two-bone armature over 8 frames, built in code, is remeshed by
the add-on's operator; the result object's evaluated frames (through its Mesh Cache
modifier or its shape keys) are compared with the engine's output on the same frames
(the CLI's OBJ files, or core's Pipeline on the same arrays), its vertex group and
face attributes with values computed here, and the source object and the scene with
their state before the run.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "packaging" / "blender"))

import aaquad_blender  # noqa: E402
from aaquad_blender import ops as addon_ops  # noqa: E402
from aaquad_blender import result as addon_result  # noqa: E402

from core.evaluation.metrics import corner_angles  # noqa: E402
from core.io.corpus import capsule as corpus_capsule  # noqa: E402
from core.io.meshio import triangulate_polygons  # noqa: E402
from core.io.sequence import MeshSequence  # noqa: E402
from core.params import AnalysisParams, FieldParams, ParamParams, QuadParams, describe  # noqa: E402
from core.pipeline import Pipeline, PipelineParams  # noqa: E402

N_FRAMES = 8
QUADS = 200


@pytest.fixture(scope="module", autouse=True)
def addon():
    aaquad_blender.register()
    yield
    bpy.ops.wm.read_homefile(use_empty=True)
    aaquad_blender.unregister()


# ----------------------------------------------------------------------------- the scene


def capsule():
    """The corpus' closed capsule (quads, triangle fans at the poles) as lists for bpy."""
    V, P = corpus_capsule()
    return [tuple(map(float, v)) for v in V], P


def bending_capsule(blend: Path | None):
    """A new scene: the capsule skinned to a two-bone armature whose upper bone bends
    80 degrees over frames 1..8; saved as ``blend`` when given. Returns the object."""
    bpy.ops.wm.read_homefile(use_empty=True)
    V, F = capsule()
    me = bpy.data.meshes.new("Capsule")
    me.from_pydata(V, [], F)
    me.update()
    ob = bpy.data.objects.new("Capsule", me)
    col = bpy.data.collections.new("Characters")
    bpy.context.scene.collection.children.link(col)
    col.objects.link(ob)
    arm = bpy.data.armatures.new("Rig")
    rig = bpy.data.objects.new("Rig", arm)
    col.objects.link(rig)
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    lower = arm.edit_bones.new("lower")
    lower.head, lower.tail = (0, 0, 0), (0, 0, 1)
    upper = arm.edit_bones.new("upper")
    upper.head, upper.tail = (0, 0, 1), (0, 0, 2)
    upper.parent, upper.use_connect = lower, True
    bpy.ops.object.mode_set(mode="OBJECT")
    g1, g2 = ob.vertex_groups.new(name="lower"), ob.vertex_groups.new(name="upper")
    for v in me.vertices:
        w = min(max((v.co.z - 0.7) / 0.6, 0.0), 1.0)
        g1.add([v.index], 1 - w, "REPLACE")
        g2.add([v.index], w, "REPLACE")
    ob.modifiers.new("Armature", "ARMATURE").object = rig
    pb = rig.pose.bones["upper"]
    pb.rotation_mode = "XYZ"
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, N_FRAMES
    for f in range(1, N_FRAMES + 1):
        pb.rotation_euler = (math.radians(80 * (f - 1) / (N_FRAMES - 1)), 0, 0)
        pb.keyframe_insert("rotation_euler", frame=f)
    scene.frame_set(3)
    bpy.context.view_layer.objects.active = ob
    ob.select_set(True)
    s = scene.aaquad
    s.target_quads = QUADS
    if blend is not None:
        bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    return bpy.data.objects["Capsule"]


def evaluated(obj, frame: int, subframe: float = 0.0) -> np.ndarray:
    """Vertex positions (n, 3) of ``obj`` on ``frame`` as Blender evaluates them (read
    vertex by vertex, independently of the add-on's reading)."""
    bpy.context.scene.frame_set(frame, subframe=subframe)
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    me = ev.to_mesh()
    try:
        return np.array([v.co[:] for v in me.vertices], dtype=np.float64)
    finally:
        ev.to_mesh_clear()


def source_frames(obj, frames):
    """The frames (k, n, 3) and triangles of ``obj`` for the reference computation."""
    V = np.stack([evaluated(obj, f) for f in frames])
    F, _ = triangulate_polygons([list(p.vertices) for p in obj.data.polygons])
    return V, F


def snapshot(obj) -> dict:
    """What must not change on the source object and in the scene."""
    me = obj.data
    scene = bpy.context.scene
    return {
        "co": np.array([v.co[:] for v in me.vertices]),
        "polys": [tuple(p.vertices) for p in me.polygons],
        "mesh": me.name,
        "data_users": me.users,
        "modifiers": [(m.name, m.type, m.show_viewport, m.show_render) for m in obj.modifiers],
        "groups": [g.name for g in obj.vertex_groups],
        "weights": [[(g.group, round(g.weight, 6)) for g in v.groups] for v in me.vertices],
        "attributes": sorted(a.name for a in me.attributes),
        "shape_keys": me.shape_keys is not None,
        "matrix": np.array(obj.matrix_world),
        "collections": [c.name for c in obj.users_collection],
        "objects": sorted(o.name for o in scene.objects),
        "frame": (scene.frame_current, scene.frame_start, scene.frame_end),
    }


def assert_unchanged(before: dict, after: dict, new_objects=()):
    assert np.array_equal(before["co"], after["co"])
    for key in (
        "polys",
        "mesh",
        "data_users",
        "modifiers",
        "groups",
        "weights",
        "attributes",
        "shape_keys",
        "collections",
        "frame",
    ):
        assert before[key] == after[key], key
    assert np.array_equal(before["matrix"], after["matrix"])
    assert after["objects"] == sorted(before["objects"] + list(new_objects))


def result_polys(obj) -> np.ndarray:
    return np.array([tuple(p.vertices) for p in obj.data.polygons], dtype=np.int64)


def irregular(Q: np.ndarray, n: int) -> set[int]:
    """Quad vertices of valence != 4 inside, != 3 on the boundary (computed here)."""
    edges: dict[tuple[int, int], int] = {}
    for q in Q.tolist():
        for a, b in zip(q, q[1:] + q[:1]):
            key = (min(a, b), max(a, b))
            edges[key] = edges.get(key, 0) + 1
    val = np.zeros(n, int)
    bnd = np.zeros(n, bool)
    for (a, b), c in edges.items():
        val[a] += 1
        val[b] += 1
        if c == 1:
            bnd[a] = bnd[b] = True
    return {i for i in range(n) if val[i] and (val[i] != (3 if bnd[i] else 4))}


def check_attributes(obj, frames):
    """The vertex group and the face attributes against values computed here from
    the result's own evaluated frames."""
    me = obj.data
    Q = result_polys(obj)
    n = len(me.vertices)
    vg = obj.vertex_groups[addon_result.SINGULAR_GROUP]
    members = {v.index for v in me.vertices for g in v.groups if g.group == vg.index and g.weight == 1.0}
    expected = irregular(Q, n)
    assert members == expected and len(expected) > 0
    val = me.attributes[addon_result.VALENCE_ATTR]
    assert val.domain == "POINT" and len(val.data) == n
    dev = me.attributes[addon_result.ANGLE_ATTR]
    dmax = me.attributes[addon_result.ANGLE_MAX_ATTR]
    assert dev.domain == dmax.domain == "FACE" and dev.data_type == "FLOAT"
    assert len(dev.data) == len(dmax.data) == Q.shape[0]
    got = np.array([d.value for d in dev.data])
    got_max = np.array([d.value for d in dmax.data])
    per = np.stack([np.abs(corner_angles(evaluated(obj, f), Q) - 90.0) for f in frames])  # (k, f, 4)
    np.testing.assert_allclose(got, per.mean(axis=(0, 2)), atol=2e-3)
    np.testing.assert_allclose(got_max, per.max(axis=(0, 2)), atol=2e-3)
    col = me.color_attributes[addon_result.COLOR_ATTR]
    assert col.domain == "CORNER" and len(col.data) == 4 * Q.shape[0]
    assert me.color_attributes.active_color_name == addon_result.COLOR_ATTR


def new_result(before: dict) -> bpy.types.Object:
    names = set(o.name for o in bpy.context.scene.objects) - set(before["objects"])
    assert len(names) == 1, names
    return bpy.data.objects[names.pop()]


def read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    V, Q = [], []
    for line in path.read_text().splitlines():
        if line.startswith("v "):
            V.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("f "):
            Q.append([int(x.split("/")[0]) - 1 for x in line.split()[1:]])
    return np.array(V), np.array(Q, dtype=np.int64)


# ----------------------------------------------------------------------------- tests


def test_panel_settings_come_from_core_params():
    props = bpy.types.Scene.bl_rna.properties["aaquad"].fixed_type.bl_rna.properties
    specs = {s.name: s for s in describe(FieldParams) + describe(ParamParams) + describe(QuadParams)}
    for name in ("alpha", "anisotropy_threshold", "target_quads"):
        p, s = props[name], specs[name]
        assert p.name == s.title and p.description.startswith(s.doc)
        assert p.hard_min == pytest.approx(s.lo) and p.hard_max == pytest.approx(s.hi)
        assert p.default == pytest.approx(s.default)
    assert props["hard_constraints"].default is specs["hard_constraints"].default is False
    assert {i.identifier for i in props["solver"].enum_items} == set(specs["solver"].choices)
    ref = next(s for s in describe(AnalysisParams) if s.name == "reference")
    assert props["reference_frame"].description.startswith(ref.doc)


def test_point_cache_result_matches_cli(tmp_path):
    """Scene range, Mesh Cache on a PC2 next to the .blend; frames equal to `aaquad run`'s OBJs."""
    from core import cli

    src = bending_capsule(tmp_path / "shot.blend")
    before = snapshot(src)
    src_frames_before = [evaluated(src, f) for f in (1, 5)]
    bpy.context.scene.frame_set(3)
    assert bpy.ops.aaquad.remesh("EXEC_DEFAULT") == {"FINISHED"}
    res = new_result(before)
    assert res.name == "Capsule_quads"
    assert res.users_collection[0].name == "Characters"
    assert_unchanged(before, snapshot(src), [res.name])
    assert all(np.array_equal(a, evaluated(src, f)) for a, f in zip(src_frames_before, (1, 5)))
    mod = res.modifiers[0]
    assert (mod.type, mod.cache_format, len(res.modifiers)) == ("MESH_CACHE", "PC2", 1)
    pc2 = Path(bpy.path.abspath(mod.filepath))
    assert mod.filepath.startswith("//") and pc2.parent == tmp_path and pc2.is_file()
    info = json.loads(res["aaquad"])
    assert info["frames"] == [1, N_FRAMES, 1] and info["params"]["field"]["alpha"] == 0.4

    # the engine's command line on the same frames
    frames = list(range(1, N_FRAMES + 1))
    V, F = source_frames(src, frames)
    np.savez(tmp_path / "capsule.npz", V=V, F=F)
    out = tmp_path / "cli"
    assert (
        cli.main(
            [
                "run",
                str(tmp_path / "capsule.npz"),
                "--quads",
                str(QUADS),
                "--alpha",
                "0.4",
                "--out",
                str(out),
                "--formats",
                "obj",
                "--no-evaluate",
                "--no-report",
            ]
        )
        == 0
    )
    Q = result_polys(res)
    for i, f in enumerate(frames):
        Vc, Qc = read_obj(out / "quads" / f"frame_{i + 1:04d}.obj")
        assert np.array_equal(Qc, Q)
        np.testing.assert_allclose(evaluated(res, f), Vc, atol=1e-5)
    # the mesh itself is the reference frame (edit mode shows the rest pose)
    np.testing.assert_allclose(
        np.array([v.co[:] for v in res.data.vertices]), read_obj(out / "quads" / "frame_0001.obj")[0], atol=1e-5
    )
    check_attributes(res, frames)


def test_shape_keys_step_and_reference_frame(tmp_path):
    """A chosen range and step, another rest pose, hard constraints, shape keys:
    frames equal to core's Pipeline on the same arrays, linear in between."""
    src = bending_capsule(None)
    s = bpy.context.scene.aaquad
    s.use_scene_range, s.frame_start, s.frame_end, s.frame_step = False, 2, 8, 2
    s.use_reference_first, s.reference_frame = False, 4
    s.hard_constraints, s.anisotropy_threshold = True, 0.75
    s.storage = "SHAPE_KEYS"
    before = snapshot(src)
    assert bpy.ops.aaquad.remesh("EXEC_DEFAULT") == {"FINISHED"}
    res = new_result(before)
    assert_unchanged(before, snapshot(src), [res.name])
    keys = res.data.shape_keys.key_blocks
    assert [k.name for k in keys] == ["Basis", "frame 2", "frame 4", "frame 6", "frame 8"]
    assert not res.modifiers

    frames = [2, 4, 6, 8]
    V, F = source_frames(src, frames)
    params = PipelineParams(
        analysis=AnalysisParams(reference=1),
        field=FieldParams(alpha=0.4, hard_constraints=True, anisotropy_threshold=0.75),
        param=ParamParams(target_quads=QUADS),
    )
    pipe = Pipeline(MeshSequence.from_arrays(V, F), params)
    qm = pipe.run()
    assert np.array_equal(result_polys(res), qm.Q)
    for i, f in enumerate(frames):
        np.testing.assert_allclose(evaluated(res, f), pipe.quad_frame(i), atol=1e-5)
    np.testing.assert_allclose(np.array([v.co[:] for v in res.data.vertices]), pipe.quad_frame(1), atol=1e-5)
    # linear in between (a quarter of the way from frame 2 to 4: not what Bezier keys give)
    np.testing.assert_allclose(evaluated(res, 2, 0.5), 0.75 * pipe.quad_frame(0) + 0.25 * pipe.quad_frame(1), atol=1e-5)
    np.testing.assert_allclose(evaluated(res, 20), pipe.quad_frame(3), atol=1e-5)  # held after the last
    check_attributes(res, frames)


def test_modal_operator_steps_progress_and_cancel(tmp_path):
    """The modal path: the job the operator's invoke starts, then the timer's steps
    (driven here: headless, Blender runs no event loop and invoke falls back to
    execute); Esc's cancel; a step of 3 through the Mesh Cache modifier."""
    src = bending_capsule(tmp_path / "modal.blend")
    s = bpy.context.scene.aaquad
    s.frame_step = 3
    before = snapshot(src)

    # cancelled while the engine runs: nothing created, the frame back where it was
    addon_ops.start(bpy.context)
    assert addon_ops.running() is not None and not bpy.ops.aaquad.remesh.poll()
    with pytest.raises(addon_ops.JobError, match="already"):
        addon_ops.start(bpy.context)
    states = []
    for _ in range(20):
        states.append(addon_ops.tick(bpy.context, budget=0.0))
        if states[-1] != "read":
            break
    assert states[-1] == "engine", states
    addon_ops.cancel_running(bpy.context)
    assert states[0] == "read" and len(states) >= 3  # one frame per tick when out of time
    deadline = time.time() + 30
    while addon_ops.running() is not None and time.time() < deadline:
        addon_ops.tick(bpy.context)
        time.sleep(0.01)
    assert addon_ops.running() is None
    assert_unchanged(before, snapshot(src))

    # cancelled while reading frames
    job = addon_ops.start(bpy.context)
    addon_ops.tick(bpy.context, budget=0.0)
    addon_ops.cancel_running(bpy.context)
    assert addon_ops.tick(bpy.context) == "cancelled" and job.state == "cancelled"
    assert_unchanged(before, snapshot(src))

    # run to the end
    job = addon_ops.start(bpy.context)
    progress = []
    deadline = time.time() + 60
    while addon_ops.running() is not None and time.time() < deadline:
        addon_ops.tick(bpy.context)
        progress.append(job.progress())
        time.sleep(0.01)
    assert job.state == "done", job.message
    assert progress == sorted(progress) and progress[-1] == 1.0
    res = new_result(before)
    assert_unchanged(before, snapshot(src), [res.name])

    frames = [1, 4, 7]
    V, F = source_frames(src, frames)
    pipe = Pipeline(MeshSequence.from_arrays(V, F), PipelineParams(param=ParamParams(target_quads=QUADS)))
    pipe.run()
    for i, f in enumerate(frames):
        np.testing.assert_allclose(evaluated(res, f), pipe.quad_frame(i), atol=1e-5)
    # between the frames read, the cache interpolates linearly
    np.testing.assert_allclose(evaluated(res, 5), (2 * pipe.quad_frame(1) + pipe.quad_frame(2)) / 3, atol=1e-5)


def test_topology_changing_modifier_is_refused():
    src = bending_capsule(None)
    mod = src.modifiers.new("Remesh", "REMESH")
    mod.mode, mod.voxel_size = "VOXEL", 0.08
    before = snapshot(src)
    with pytest.raises(RuntimeError) as err:
        bpy.ops.aaquad.remesh("EXEC_DEFAULT")
    msg = str(err.value)
    assert "connectivity" in msg and 'Remesh modifier "Remesh"' in msg and "Armature" not in msg
    assert_unchanged(before, snapshot(src))


def test_constant_topology_modifier_is_accepted():
    """A Subdivision Surface keeps the same connectivity on every frame: the evaluated
    (subdivided) mesh is read, not refused."""
    from aaquad_blender.capture import FrameCapture

    src = bending_capsule(None)
    src.modifiers.new("Subdivision", "SUBSURF").levels = 1
    cap = FrameCapture(src, list(range(1, N_FRAMES + 1)))
    while not cap.done:
        cap.read_next(bpy.context)
    V, F, _, world = cap.arrays()
    assert V.shape == (N_FRAMES, len(evaluated(src, 1)), 3) and not world
    # a k-gon becomes k quads, each quad 2 triangles
    assert F.shape[0] == 2 * len(src.data.loops)


def test_moving_object_and_unsaved_blend():
    """An object whose transform is animated is read in world space (the result gets
    the identity); an unsaved .blend has no folder for a cache: shape keys instead."""
    src = bending_capsule(None)
    rig = bpy.data.objects["Rig"]
    for ob in (src, rig):  # the skinned mesh and its rig move together
        for f, x in ((1, 0.0), (N_FRAMES, 2.0)):
            ob.location = (x, 0.0, 0.0)
            ob.keyframe_insert("location", frame=f)
    bpy.context.scene.frame_set(3)
    before = snapshot(src)
    assert bpy.ops.aaquad.remesh("EXEC_DEFAULT") == {"FINISHED"}
    res = new_result(before)
    assert_unchanged(before, snapshot(src), [res.name])
    info = json.loads(res["aaquad"])
    assert info["world_space"] and info["storage"] == "SHAPE_KEYS" and res.data.shape_keys is not None
    assert np.allclose(np.array(res.matrix_world), np.eye(4))
    frames = list(range(1, N_FRAMES + 1))
    world = []
    for f in frames:
        local = evaluated(src, f)
        M = np.array(src.matrix_world)
        world.append(local @ M[:3, :3].T + M[:3, 3])
    F, _ = triangulate_polygons([list(p.vertices) for p in src.data.polygons])
    pipe = Pipeline(MeshSequence.from_arrays(np.stack(world), F), PipelineParams(param=ParamParams(target_quads=QUADS)))
    pipe.run()
    for i in (0, 4, 7):
        np.testing.assert_allclose(evaluated(res, frames[i]), pipe.quad_frame(i), atol=1e-5)


def test_a_cache_that_cannot_be_written_leaves_nothing(tmp_path, monkeypatch):
    import core.io.caches

    def refuse(path, *args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(core.io.caches, "write_pc2", refuse)
    src = bending_capsule(tmp_path / "full.blend")
    before = snapshot(src)
    meshes = set(bpy.data.meshes.keys())
    with pytest.raises(RuntimeError, match="No space left"):
        bpy.ops.aaquad.remesh("EXEC_DEFAULT")
    assert_unchanged(before, snapshot(src))
    assert set(bpy.data.meshes.keys()) == meshes and not list(tmp_path.glob("*.pc2"))


def test_undo_removes_the_result():
    src = bending_capsule(None)
    bpy.context.scene.aaquad.storage = "SHAPE_KEYS"
    before = snapshot(src)
    meshes = set(bpy.data.meshes.keys())
    bpy.ops.ed.undo_push(message="before aaquad")
    # undo=True: push the operator's undo step, as Blender does when the button runs it
    assert bpy.ops.aaquad.remesh("EXEC_DEFAULT", True) == {"FINISHED"}
    assert "Capsule_quads" in bpy.data.objects
    bpy.ops.ed.undo()
    assert "Capsule_quads" not in bpy.data.objects
    assert set(bpy.data.meshes.keys()) == meshes
    assert_unchanged(before, snapshot(bpy.data.objects["Capsule"]))


def test_zip_builds_validates_and_installs(tmp_path):
    """The build script's zip (without wheels: this Python has the engine's
    dependencies) passes Blender's own manifest validation and installs and enables
    as an extension in a fresh user folder."""
    out = subprocess.run(
        [sys.executable, str(ROOT / "packaging" / "build_blender_addon.py"), "--no-wheels", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    zips = list(tmp_path.glob("aaquad-blender-*-noarch.zip"))
    assert len(zips) == 1
    import zipfile

    names = set(zipfile.ZipFile(zips[0]).namelist())
    assert {"blender_manifest.toml", "__init__.py", "ops.py", "core/pipeline.py", "core/io/caches.py"} <= names
    checker = list(Path(bpy.__file__).parent.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if checker:
        val = subprocess.run(
            [sys.executable, str(checker[0]), "validate", str(zips[0])], capture_output=True, text=True, timeout=60
        )
        assert val.returncode == 0, val.stdout + val.stderr
    script = textwrap.dedent("""
        import json, sys, bpy
        r = bpy.ops.extensions.package_install_files(filepath=sys.argv[1], repo="user_default",
                                                     enable_on_install=True)
        import importlib
        mod = importlib.import_module("bl_ext.user_default.aaquad.engine")
        core = mod.load_core()
        enabled = "bl_ext.user_default.aaquad" in bpy.context.preferences.addons
        print(json.dumps({"result": sorted(r), "enabled": enabled,
                          "operator": hasattr(bpy.types, "AAQUAD_OT_remesh"), "core": core.__file__,
                          "settings": hasattr(bpy.types.Scene, "aaquad")}))
        """)
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "user"))
    run = subprocess.run(
        [sys.executable, "-c", script, str(zips[0])], capture_output=True, text=True, timeout=120, env=env
    )
    assert run.returncode == 0, run.stderr[-2000:]
    got = json.loads(run.stdout.strip().splitlines()[-1])
    assert got["result"] == ["FINISHED"] and got["enabled"] and got["operator"] and got["settings"]
    assert Path(got["core"]).is_relative_to(tmp_path / "user")  # the vendored engine, not this checkout's


class _Layout:
    """Records what a panel draws, checking every property, operator and icon exists
    (headless Blender draws no UI, so the panel's draw is called on this)."""

    ICONS = set(bpy.types.UILayout.bl_rna.functions["label"].parameters["icon"].enum_items.keys())

    def __init__(self, log):
        self.log = log
        self.active = True

    def _sub(self, *args, **kw):
        return _Layout(self.log)

    box = column = row = _sub

    def prop(self, data, name, **kw):
        assert name in data.bl_rna.properties, name
        self.log.append(("prop", name))

    def label(self, text="", icon="NONE"):
        assert icon in self.ICONS, icon
        self.log.append(("label", text))

    def operator(self, idname, text="", icon="NONE"):
        assert icon in self.ICONS, icon
        mod, name = idname.split(".")
        assert hasattr(getattr(bpy.ops, mod), name), idname
        self.log.append(("operator", idname))

    def progress(self, factor=0.0, text=""):
        assert 0.0 <= factor <= 1.0
        self.log.append(("progress", text))


def test_panel_draws_and_modal_handles_esc_and_timer(tmp_path):
    """The panel's draw and the operator's modal method, called as Blender would."""
    from types import SimpleNamespace

    from aaquad_blender.ui import AAQUAD_PT_remesh

    src = bending_capsule(tmp_path / "panel.blend")
    log = []
    AAQUAD_PT_remesh.draw(SimpleNamespace(layout=_Layout(log)), bpy.context)
    drawn = {n for k, n in log if k == "prop"}
    assert {
        "alpha",
        "target_quads",
        "hard_constraints",
        "anisotropy_threshold",
        "reference_frame",
        "frame_step",
        "storage",
    } <= drawn
    assert ("operator", "aaquad.remesh") in log and ("label", "8 frames read") in log

    class Op:  # the operator's own methods on a stand-in for the instance
        modal = addon_ops.AAQUAD_OT_remesh.modal
        _stop = addon_ops.AAQUAD_OT_remesh._stop

        def __init__(self, job):
            self._job, self.reports = job, []
            self._timer = bpy.context.window_manager.event_timer_add(0.1, window=bpy.context.window)

        def report(self, kind, text):
            self.reports.append((set(kind).pop(), text))

    before = snapshot(src)
    op = Op(addon_ops.start(bpy.context))
    timer = SimpleNamespace(type="TIMER", value="NOTHING", timer=op._timer)
    assert op.modal(bpy.context, SimpleNamespace(type="MOUSEMOVE", value="NOTHING", timer=None)) == {"PASS_THROUGH"}
    assert op.modal(bpy.context, timer) == {"RUNNING_MODAL"}
    log.clear()
    AAQUAD_PT_remesh.draw(SimpleNamespace(layout=_Layout(log)), bpy.context)
    assert ("operator", "aaquad.cancel") in log and any(k == "progress" for k, _ in log)
    assert op.modal(bpy.context, SimpleNamespace(type="ESC", value="PRESS", timer=None)) == {"RUNNING_MODAL"}
    deadline = time.time() + 30  # the engine stops at its next progress report
    while (ret := op.modal(bpy.context, timer)) == {"RUNNING_MODAL"} and time.time() < deadline:
        time.sleep(0.01)
    assert ret == {"CANCELLED"}
    assert op.reports[-1][0] == "WARNING" and "cancelled" in op.reports[-1][1]
    assert addon_ops.running() is None and op._timer is None
    assert_unchanged(before, snapshot(src))

    op = Op(addon_ops.start(bpy.context))
    timer.timer = op._timer
    deadline = time.time() + 60
    while (ret := op.modal(bpy.context, timer)) == {"RUNNING_MODAL"} and time.time() < deadline:
        time.sleep(0.01)
    assert ret == {"FINISHED"} and op.reports[-1][0] == "INFO" and "Capsule_quads" in op.reports[-1][1]
    assert_unchanged(before, snapshot(src), ["Capsule_quads"])
