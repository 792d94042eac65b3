"""Odd settings and bad output locations, command by command.

A refused setting or location must give exit code 2 and one error line naming the
path (or option) and the problem, no traceback, before any computation (the
analysis and the evaluation are replaced by a function that fails the test), with
the input and every other file left as they were and no temporary file left over.
Successful runs must write outputs with the umask's mode, put their folder in place
whole (never half-written, also on Ctrl-C), and replace an old one only on
--overwrite. A new option or command gets its rows in the tables below.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import summary_fields

from core.cli import main
from core.io import demo
from core.io.meshio import write_obj


def snapshot(root: Path) -> dict:
    """Every path under ``root`` (folders included, hidden ones too) with its content hash."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
        for p in sorted(root.rglob("*"))
    }


def cli(argv: list[str], capsys) -> tuple[int, str, str]:
    rc = main(argv)
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err
    return rc, cap.out, cap.err


def assert_one_error(err: str, command: str, *named: str) -> str:
    lines = [ln for ln in err.splitlines() if not ln.startswith("warning:")]
    assert len(lines) == 1, err
    assert lines[0].startswith(f"aaquad {command}: error: "), err
    for text in named:
        assert text in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def no_compute(monkeypatch):
    """Refusals must come before the long stages: any analysis or evaluation fails the test."""
    import core.cli
    import core.pipeline

    def computed(*args, **kwargs):
        raise AssertionError("computation started before the refusal")

    # where the CLI and the Pipeline look them up
    monkeypatch.setattr(core.pipeline, "analyze_sequence", computed)
    monkeypatch.setattr(core.cli, "evaluate_frames", computed)


@pytest.fixture
def work(tmp_path):
    """tmp/seq: 4 OBJ frames of a small bending sheet; tmp/quad.obj: a quad mesh; tmp/afile: a plain file;
    tmp/anim.npz, tmp/anim.pc2 with tmp/cache/base.obj, tmp/proj/p.aaquad.json: other inputs."""
    V, F = demo.grid(6, 6)
    frames = np.stack([V + [0, 0, 0.2 * k] * V[:, :1] ** 2 for k in range(4)])
    for i, Vi in enumerate(frames):
        write_obj(tmp_path / "seq" / f"{i}.obj", Vi, F)
    (tmp_path / "quad.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n")
    (tmp_path / "afile").write_text("not a folder\n")
    np.savez(tmp_path / "anim.npz", V=frames, F=F)
    from core.io.caches import write_pc2

    write_obj(tmp_path / "cache" / "base.obj", frames[0], F)
    write_pc2(tmp_path / "anim.pc2", iter(frames), frames.shape[1], len(frames))
    from core.io.project import Project, save_project

    save_project(tmp_path / "proj" / "p.aaquad.json", Project(path=str(tmp_path / "seq")))
    return tmp_path


def _argv(template: list[str], tmp: Path) -> list[str]:
    return [a.format(tmp=tmp, seq=tmp / "seq") for a in template]


# ----------------------------------------------------------------------------- settings

PARAMETER_CASES = [
    # (command line, what the one error line must say)
    (["param", "{seq}", "--quads", "0"], "--quads must be a positive number of quads, got 0"),
    (["param", "{seq}", "--quads", "-5"], "--quads must be a positive number of quads, got -5"),
    (["run", "{seq}", "--quads", "0", "--out", "{tmp}/o"], "--quads must be a positive"),
    (["compare", "{seq}", "--quads", "0"], "--quads must be a positive"),
    (["param", "{seq}", "--edge-length", "0"], "--edge-length must be a positive length, got 0"),
    (["run", "{seq}", "--edge-length", "-1", "--out", "{tmp}/o"], "--edge-length must be a positive length, got -1"),
    (["param", "{seq}", "--edge-length", "nan"], "--edge-length must be a positive length, got nan"),
    (["run", "{seq}", "--samples", "0", "--out", "{tmp}/o"], "--samples must be a number of surface samples"),
    (["run", "{seq}", "--samples", "-10", "--out", "{tmp}/o"], "got -10"),
    (["evaluate", "{seq}", "{tmp}/quad.obj", "--samples", "0"], "--samples must be"),
    (["compare", "{seq}", "--samples", "-10"], "--samples must be"),
    (["param", "{seq}", "--quads", "10000000"], "--quads 10000000: more than this input can carry (at most 100000"),
    (["run", "{seq}", "--quads", "10000000", "--out", "{tmp}/o"], "more than this input can carry"),
    (["compare", "{seq}", "--quads", "10000000"], "more than this input can carry"),
    (["param", "{seq}", "--edge-length", "1e-5"], "--edge-length 1e-05 asks for about"),
    (["analyze", "{seq}", "--reference", "9"], "Reference frame (reference) must be in [0, 3], got 9"),
    (["run", "{seq}", "--reference", "4", "--out", "{tmp}/o"], "must be in [0, 3], got 4"),
    (["run", "{seq}", "--formats", "obj,fbx", "--out", "{tmp}/o"], "unknown format(s) fbx"),
    (["analyze", "{seq}", "--out", ""], "--out is empty"),
    (["field", "{seq}", "--out", ""], "--out is empty"),
    (["param", "{seq}", "--out", ""], "--out is empty"),
    (["compare", "{seq}", "--out", " "], "--out is empty"),
    (["evaluate", "{seq}", "{tmp}/quad.obj", "--out", ""], "--out is empty"),
    (["run", "{seq}", "--out", ""], "--out is empty"),
    (["run", "{seq}", "--out", "{tmp}/o", "--save-project", ""], "--save-project is empty"),
    (["run", "--project", "", "--out", "{tmp}/o"], "--project is empty"),
    (["param", "{seq}", "--quads", "x"], "argument --quads: invalid int value: 'x'"),
    (["param", "{seq}", "--qauds", "5"], "unrecognized arguments: --qauds"),
]


@pytest.mark.parametrize("template, message", PARAMETER_CASES, ids=[" ".join(c[0]) for c in PARAMETER_CASES])
def test_bad_setting_is_refused_before_computing(template, message, work, capsys, no_compute):
    before = snapshot(work)
    rc, out, err = cli(_argv(template, work), capsys)
    assert rc == 2
    lines = [ln for ln in err.splitlines() if not ln.startswith("warning:")]
    assert len(lines) == 1 and message in lines[0], err
    assert out == ""
    assert snapshot(work) == before


PROJECT_CASES = [
    # (project file content, what the error says): read by run --project
    ("{", "not a project file: invalid JSON"),
    ("[1, 2]", "not an aaquad project file"),
    ('{"aaquad_project": 9, "version": "9.0"}', "written by a newer aaquad"),
    ('{"aaquad_project": "one"}', "invalid project format"),
    ('{"aaquad_project": 1, "input": "seq"}', "'input' must be an object"),
    ('{"aaquad_project": 1, "input": {"path": 5}}', "input 'path' must be text"),
    ('{"aaquad_project": 1, "input": {"path": "seq"}, "parameters": [1]}', "'parameters' must be an object"),
    (
        '{"aaquad_project": 1, "input": {"path": "seq"}, "parameters": {"field": {"alhpa": 1}}}',
        "unknown FieldParams parameter(s): alhpa",
    ),
    ('{"aaquad_project": 1, "input": {"path": "seq"}, "parameters": {"field": 3}}', "invalid parameters"),
    ('{"aaquad_project": 1, "input": {}}', "the project names no input sequence"),
]


@pytest.mark.parametrize("content, message", PROJECT_CASES, ids=[c[1] for c in PROJECT_CASES])
def test_bad_project_file_is_refused(content, message, work, capsys, no_compute):
    (work / "bad.aaquad.json").write_text(content)
    before = snapshot(work)
    rc, out, err = cli(["run", "--project", str(work / "bad.aaquad.json"), "--out", str(work / "o")], capsys)
    assert rc == 2
    assert_one_error(err, "run", "bad.aaquad.json", message)
    assert out == "" and snapshot(work) == before


@pytest.mark.parametrize("frames, expected", [("-2:", 2), ("-3:-1", 2), ("-4::2", 2), ("-1", 1), ("1:-1", 2)])
def test_negative_frame_slices_need_no_equals_sign(frames, expected, work, capsys):
    rc, out, _ = cli(["info", str(work / "seq"), "--frames", frames], capsys)
    assert rc == 0 and summary_fields(out)["frames"].split()[0] == str(expected)
    rc, out2, _ = cli(["info", str(work / "seq"), f"--frames={frames}"], capsys)
    assert rc == 0 and out2.splitlines()[:3] == out.splitlines()[:3]


# ----------------------------------------------------------------------------- output locations


def _make_nonempty(tmp: Path) -> None:
    (tmp / "out" / "nonempty").mkdir(parents=True)
    (tmp / "out" / "nonempty" / "keep.txt").write_text("mine\n")


OUTPUT_CASES = [
    # (id, setup, command line, the path the message names, what it says)
    (
        "analyze into a folder",
        _make_nonempty,
        ["analyze", "{seq}", "--out", "{tmp}/out/nonempty"],
        "out/nonempty",
        "is a folder, expected a file name",
    ),
    (
        "analyze below a file",
        None,
        ["analyze", "{seq}", "--out", "{tmp}/afile/x.npz"],
        "afile/x.npz",
        "afile is a file, not a folder",
    ),
    ("field below a file", None, ["field", "{seq}", "--out", "{tmp}/afile/f.npz"], "afile/f.npz", "is a file"),
    ("param below a file", None, ["param", "{seq}", "--out", "{tmp}/afile/p.npz"], "afile/p.npz", "is a file"),
    (
        "evaluate below a file",
        None,
        ["evaluate", "{seq}", "{tmp}/quad.obj", "--out", "{tmp}/afile/e.json"],
        "afile/e.json",
        "is a file",
    ),
    ("compare below a file", None, ["compare", "{seq}", "--out", "{tmp}/afile/c.json"], "afile/c.json", "is a file"),
    ("analyze in /proc", None, ["analyze", "{seq}", "--out", "/proc/x.npz"], "/proc/x.npz", "cannot be written"),
    ("compare in /proc", None, ["compare", "{seq}", "--out", "/proc/c.json"], "/proc/c.json", "cannot be written"),
    ("run in /proc", None, ["run", "{seq}", "--out", "/proc/x"], "/proc/x", "cannot be written"),
    ("run onto a file", None, ["run", "{seq}", "--out", "{tmp}/afile"], "afile", "exists and is not a folder"),
    ("run below a file", None, ["run", "{seq}", "--out", "{tmp}/afile/sub"], "afile/sub", "is a file, not a folder"),
    (
        "run into a non-empty folder",
        _make_nonempty,
        ["run", "{seq}", "--out", "{tmp}/out/nonempty"],
        "out/nonempty",
        "not empty (use --overwrite",
    ),
    (
        "project file in /proc",
        None,
        ["run", "{seq}", "--out", "{tmp}/o", "--save-project", "/proc/p.json"],
        "/proc/p.json",
        "cannot be written",
    ),
    (
        "project file below a file",
        None,
        ["run", "{seq}", "--out", "{tmp}/o", "--save-project", "{tmp}/afile/p.json"],
        "afile/p.json",
        "is a file",
    ),
    (
        "run into the input folder",
        None,
        ["run", "{seq}", "--out", "{seq}", "--overwrite"],
        "seq",
        "is the input folder",
    ),
    ("run inside the input folder", None, ["run", "{seq}", "--out", "{seq}/out"], "seq/out", "inside the input folder"),
    (
        "run --overwrite over the input",
        None,
        ["run", "{seq}", "--out", "{tmp}", "--overwrite"],
        str(Path("seq")),
        "--overwrite would delete",
    ),
    ("run over the input", None, ["run", "{seq}", "--out", "{tmp}"], "seq", "holds the input"),
    (
        "run over a cache's base mesh",
        None,
        ["run", "{tmp}/anim.pc2", "--base", "{tmp}/cache/base.obj", "--out", "{tmp}/cache", "--overwrite"],
        "base.obj",
        "holds the input",
    ),
    (
        "run over the project file",
        None,
        ["run", "--project", "{tmp}/proj/p.aaquad.json", "--out", "{tmp}/proj", "--overwrite"],
        "p.aaquad.json",
        "--overwrite would delete",
    ),
    (
        "analyze onto the input",
        None,
        ["analyze", "{tmp}/anim.npz", "--out", "{tmp}/anim.npz"],
        "anim.npz",
        "is an input file",
    ),
    (
        "analyze inside the input folder",
        None,
        ["analyze", "{seq}", "--out", "{seq}/a.npz"],
        "seq/a.npz",
        "inside the input folder",
    ),
    (
        "evaluate onto the quad mesh",
        None,
        ["evaluate", "{seq}", "{tmp}/quad.obj", "--out", "{tmp}/quad.obj"],
        "quad.obj",
        "is an input file",
    ),
    (
        "project file onto the input",
        None,
        ["run", "{tmp}/anim.npz", "--out", "{tmp}/o", "--save-project", "{tmp}/anim.npz"],
        "anim.npz",
        "is an input file",
    ),
    (
        "project file in the input folder",
        None,
        ["run", "{seq}", "--out", "{tmp}/o", "--save-project", "{seq}/p.json"],
        "seq/p.json",
        "inside the input folder",
    ),
]


@pytest.mark.parametrize("case", OUTPUT_CASES, ids=[c[0] for c in OUTPUT_CASES])
def test_bad_output_location_is_refused_before_computing(case, work, capsys, no_compute):
    _, setup, template, named, message = case
    if setup:
        setup(work)
    before = snapshot(work)
    argv = _argv(template, work)
    rc, out, err = cli(argv, capsys)
    assert rc == 2
    assert_one_error(err, argv[0], named, message)
    assert out == ""
    assert snapshot(work) == before  # nothing written, nothing removed, no temporary left


@pytest.mark.parametrize("out", [".", ".."])
def test_run_into_the_current_folder_is_refused(out, work, capsys, no_compute, monkeypatch):
    # the output folder is renamed into place: the current folder would be replaced under the shell
    (work / "here").mkdir()
    monkeypatch.chdir(work / "here")
    before = snapshot(work)
    rc, out_text, err = cli(["run", "--demo", "twisting-bar", "--out", out, "--overwrite"], capsys)
    assert rc == 2
    assert_one_error(err, "run", "current folder")
    assert out_text == "" and snapshot(work) == before


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders (the /proc cases cover it)")
def test_read_only_output_folder_is_refused(work, capsys, no_compute):
    ro = work / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        for argv in (
            ["analyze", str(work / "seq"), "--out", str(ro / "a.npz")],
            ["run", str(work / "seq"), "--out", str(ro / "run")],
        ):
            rc, out, err = cli(argv, capsys)
            assert rc == 2
            assert_one_error(err, argv[0], "ro", "cannot be written")
            assert list(ro.iterdir()) == []
    finally:
        ro.chmod(0o755)


# ----------------------------------------------------------------------------- successful runs


def _modes(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): stat.S_IMODE(p.stat().st_mode) for p in root.rglob("*")}


def test_outputs_get_the_umask_mode_and_no_temporary_is_left(work, capsys):
    before = snapshot(work / "seq")
    old = os.umask(0o027)
    try:
        rc, out, err = cli(
            [
                "run",
                str(work / "seq"),
                "--quads",
                "150",
                "--samples",
                "300",
                "--baseline",
                "--out",
                str(work / "runs" / "a"),
                "--save-project",
                str(work / "runs" / "a.json"),
            ],
            capsys,
        )
        assert rc == 0, err
        rc, _, err = cli(["analyze", str(work / "seq"), "--out", str(work / "runs" / "an.npz")], capsys)
        assert rc == 0, err
    finally:
        os.umask(old)
    modes = _modes(work / "runs")
    files = {k: m for k, m in modes.items() if (work / "runs" / k).is_file()}
    folders = {k: m for k, m in modes.items() if (work / "runs" / k).is_dir()}
    kinds = {Path(k).suffix for k in files}
    assert {".obj", ".usd", ".pc2", ".mdd", ".npz", ".json", ".md", ".html", ".png"} <= kinds
    assert set(files.values()) == {0o640}, files
    assert set(folders.values()) == {0o750}, folders
    assert sorted(p.name for p in (work / "runs").iterdir()) == ["a", "a.json", "an.npz"]  # no temporary beside
    assert not [k for k in modes if Path(k).name.startswith(".")]
    assert json.loads((work / "runs" / "a" / "report.json").read_text())["quads"]["quads"] > 0
    assert str(work / "runs" / "a") in summary_fields(out)["wrote"]
    assert snapshot(work / "seq") == before


def test_overwrite_replaces_the_old_folder_whole(work, capsys):
    out = work / "out"
    (out / "quads").mkdir(parents=True)
    (out / "quads" / "frame_9999.obj").write_text("stale\n")
    (out / "old.txt").write_text("stale\n")
    argv = [
        "run",
        str(work / "seq"),
        "--quads",
        "150",
        "--no-evaluate",
        "--no-report",
        "--formats",
        "obj",
        "--out",
        str(out),
    ]
    rc, _, err = cli(argv, capsys)
    assert rc == 2 and "--overwrite" in err and (out / "old.txt").exists()
    rc, _, err = cli(argv + ["--overwrite"], capsys)
    assert rc == 0, err
    assert not (out / "old.txt").exists() and not (out / "quads" / "frame_9999.obj").exists()
    assert len(list((out / "quads").glob("frame_*.obj"))) == 4 and (out / "report.json").exists()
    assert sorted(p.name for p in work.iterdir() if p.name.startswith(".")) == []


def test_failure_while_writing_leaves_no_partial_folder(work, capsys, monkeypatch):
    import errno

    import core.cli

    def disk_full(path, *args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(core.cli, "save_param", disk_full)
    before = snapshot(work)
    rc, out, err = cli(
        ["run", str(work / "seq"), "--quads", "150", "--no-evaluate", "--no-report", "--out", str(work / "o")], capsys
    )
    assert rc == 2
    line = assert_one_error(err, "run", str(work / "o" / "param.npz"), "No space left on device")
    assert "aaquad-" not in line  # the final path is named, not the temporary one
    assert snapshot(work) == before  # the quads written before the failure went with the temporary folder


@pytest.mark.parametrize(
    "mesh",
    [
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n",
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n",
    ],
    ids=["one triangle", "two triangles", "one quad"],
)
def test_tiny_valid_meshes_give_a_valid_result(mesh, tmp_path, capsys):
    (tmp_path / "m.obj").write_text(mesh)
    rc, _, err = cli(
        [
            "run",
            str(tmp_path / "m.obj"),
            "--quads",
            "50",
            "--samples",
            "200",
            "--no-report",
            "--formats",
            "obj",
            "--out",
            str(tmp_path / "o"),
        ],
        capsys,
    )
    assert rc == 0, err
    report = json.loads((tmp_path / "o" / "report.json").read_text())
    assert report["quads"]["quads"] > 0 and report["quads"]["validity"]["valid"]


def test_ctrl_c_during_run_leaves_no_partial_output(tmp_path):
    out = tmp_path / "out"
    cmd = [
        sys.executable,
        "-m",
        "core.cli",
        "run",
        "--demo",
        "--quads",
        "200",
        "--baseline",
        "--no-report",
        "--out",
        str(out),
    ]
    # A process started in the background by a shell without job control (a CI runner,
    # `cmd &`) inherits SIGINT ignored, and Python then never raises KeyboardInterrupt:
    # the child gets the default disposition back whatever launched the tests.
    proc = subprocess.Popen(
        cmd,
        cwd=Path(__file__).resolve().parents[1],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        # interrupt once the first output files exist (the export has begun)
        t0 = time.monotonic()
        while not any(p.is_file() for p in tmp_path.rglob("*")):
            assert proc.poll() is None, "run ended before it could be interrupted"
            assert time.monotonic() - t0 < 120
            time.sleep(0.02)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err and str(out) in err
    assert list(tmp_path.iterdir()) == []  # neither OUT nor its temporary folder


# ----------------------------------------------------------------------------- the writers themselves


@pytest.mark.parametrize("writer", ["atomic_write_bytes", "atomic_path"])
def test_atomic_writers_clean_up_and_honour_the_umask(writer, tmp_path):
    from core.io.meshio import atomic_path, atomic_write_bytes

    def write(path):
        if writer == "atomic_write_bytes":
            atomic_write_bytes(path, b"data")
        else:
            with atomic_path(path) as tmp:
                tmp.write_bytes(b"data")

    (tmp_path / "folder").mkdir()
    with pytest.raises(OSError):  # a folder in the way: the rename fails, the temporary goes
        write(tmp_path / "folder")
    assert [p.name for p in tmp_path.iterdir()] == ["folder"]
    old = os.umask(0o002)
    try:
        write(tmp_path / "f.bin")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "f.bin").stat().st_mode) == 0o664
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.bin", "folder"]
