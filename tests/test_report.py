"""run --baseline with its report, and project files."""

import json

import numpy as np
import pytest

from core.cli import main
from core.errors import InputError
from core.io.project import PROJECT_FORMAT, Project, load_project, save_project
from core.params import FieldParams, ParamParams
from core.pipeline import PipelineParams

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_run_with_baseline_writes_the_comparison_report(tmp_path, tube_folder):
    out = tmp_path / "run"
    assert (
        main(
            [
                "run",
                str(tube_folder),
                "--quads",
                "200",
                "--out",
                str(out),
                "--baseline",
                "--samples",
                "2000",
                "--formats",
                "obj",
            ]
        )
        == 0
    )
    rep = json.loads((out / "report.json").read_text())
    n = len(list(tube_folder.glob("*.obj")))
    for key in ("ours", "baseline"):
        frames = rep[key]["frames"]
        assert [f["frame"] for f in frames] == list(range(n))
        assert all(0 < f["hausdorff_rel"] < 0.1 and 0 <= f["angle_dev_deg"] < 45 for f in frames)
        s = rep[key]["summary"]
        assert s["hausdorff_rel_mean"] == pytest.approx(np.mean([f["hausdorff_rel"] for f in frames]))
    assert abs(rep["baseline"]["quads"] / rep["quads"]["quads"] - 1) <= 0.05
    assert "baseline" in rep["timings"] and "evaluation" in rep["timings"]
    md = (out / "report.md").read_text()
    html = (out / "report.html").read_text()
    assert "| ours |" in md and "| baseline |" in md
    # every image the report shows exists and is a PNG
    import re

    names = set(re.findall(r"\]\(([^)]+\.png)\)", md)) | set(re.findall(r"src='([^']+\.png)'", html))
    assert {"per_frame.png", "stretch.png"} <= names and any(x.startswith("baseline_") for x in names)
    for name in names:
        data = (out / name).read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 2000


def test_report_can_be_skipped(tmp_path, tube_folder):
    out = tmp_path / "run"
    assert (
        main(
            [
                "run",
                str(tube_folder),
                "--quads",
                "200",
                "--out",
                str(out),
                "--no-evaluate",
                "--no-report",
                "--formats",
                "obj",
            ]
        )
        == 0
    )
    rep = json.loads((out / "report.json").read_text())
    assert "ours" not in rep and not (out / "report.md").exists() and not list(out.glob("*.png"))


def test_project_round_trip_and_run_from_it(tmp_path, tube_folder):
    proj_file = tmp_path / "shot.aaquad.json"
    out1, out2 = tmp_path / "a", tmp_path / "b"
    assert (
        main(
            [
                "run",
                str(tube_folder),
                "--quads",
                "150",
                "--alpha",
                "0.3",
                "--out",
                str(out1),
                "--no-report",
                "--no-evaluate",
                "--formats",
                "obj",
                "--save-project",
                str(proj_file),
            ]
        )
        == 0
    )
    proj = load_project(proj_file)
    assert proj.params.field.alpha == 0.3 and proj.params.param.target_quads == 150
    assert proj.path == str(tube_folder.resolve())
    assert json.loads(proj_file.read_text())["input"]["path"] == "tube"  # relative: travels with the data
    assert (
        main(
            ["run", "--project", str(proj_file), "--out", str(out2), "--no-report", "--no-evaluate", "--formats", "obj"]
        )
        == 0
    )
    r1, r2 = (json.loads((o / "report.json").read_text()) for o in (out1, out2))

    def timeless(d):  # the same result, apart from how long it took
        return {k: timeless(v) if isinstance(v, dict) else v for k, v in d.items() if k != "seconds"}

    assert r1["parameters"] == r2["parameters"]
    assert timeless(r1["quads"]) == timeless(r2["quads"])
    # SEQUENCE and --project together are refused
    assert main(["run", str(tube_folder), "--project", str(proj_file), "--out", str(tmp_path / "c")]) == 2


def test_project_files_are_checked(tmp_path):
    p = tmp_path / "p.aaquad.json"
    params = PipelineParams(field=FieldParams(alpha=0.45), param=ParamParams(target_quads=900))
    save_project(p, Project(demo="twisting-bar", params=params, view={"frame": 3}))
    back = load_project(p)
    assert back.params == params and back.view == {"frame": 3} and back.demo == "twisting-bar"
    assert back.open_sequence().n_frames > 1
    data = json.loads(p.read_text())
    data["aaquad_project"] = PROJECT_FORMAT + 1
    p.write_text(json.dumps(data))
    with pytest.raises(InputError, match="newer aaquad"):
        load_project(p)
    p.write_text("{not json")
    with pytest.raises(InputError, match="invalid JSON"):
        load_project(p)
    p.write_text(json.dumps({"something": 1}))
    with pytest.raises(InputError, match="not an aaquad project"):
        load_project(p)
    data["aaquad_project"] = 1
    data["parameters"]["field"]["alpha"] = 7.0
    p.write_text(json.dumps(data))
    with pytest.raises(InputError, match="alpha"):
        load_project(p)
    with pytest.raises(InputError, match="not found"):
        load_project(tmp_path / "missing.json")
