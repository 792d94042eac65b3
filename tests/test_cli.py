import subprocess
import sys

import numpy as np
from conftest import summary_fields, tree_digest

from core.cli import main


def test_info_describes_a_folder(tube_folder, capsys):
    assert main(["info", str(tube_folder), "--all-frames"]) == 0
    fields = summary_fields(capsys.readouterr().out)
    assert fields["frames"].split()[0] == "6"
    assert fields["boundaries"].startswith("2 loop(s)")
    assert fields["genus"] == "0"


def test_analyze_writes_documented_arrays(tube_folder, tmp_path, capsys):
    before = tree_digest(tube_folder)
    out_file = tmp_path / "out" / "analysis.npz"
    assert (
        main(
            [
                "analyze",
                str(tube_folder),
                "--frames",
                "0:6:1",
                "--reference",
                "2",
                "--out",
                str(out_file),
                "--keep-frame-stretch",
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "stretch s_t" in text and "M face-frames/s" in text
    with np.load(out_file) as d:
        m = d["faces"].shape[0]
        assert d["theta_bar"].shape == (m,) and d["direction"].shape == (m, 3)
        assert d["stretch"].shape == (m,) and d["weight"].shape == (m,)
        assert d["frame_stretch"].shape == (6, m)
        assert int(d["reference"]) == 2 and "tangent basis" in str(d["tangent_basis"]).lower()
        np.testing.assert_allclose(np.linalg.norm(d["direction"], axis=1), 1.0)
        # directions lie in the reference faces' planes
        assert np.max(np.abs((d["direction"] * d["normal"]).sum(1))) < 1e-12
    assert tree_digest(tube_folder) == before
    assert [p.name for p in out_file.parent.iterdir()] == ["analysis.npz"]  # no temporary left behind


def test_demo_and_bad_input_exit_codes(tmp_path):
    assert main(["analyze", "--demo", "twisting-bar"]) == 0
    (tmp_path / "broken.obj").write_text("v 0 0 0\nf 1 2 3\n")
    r = subprocess.run(
        [sys.executable, "-m", "core.cli", "info", str(tmp_path / "broken.obj")], capture_output=True, text=True
    )
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "broken.obj" in lines[0] and "does not exist" in lines[0]
    assert "Traceback" not in r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "core.cli", "analyze", "--demo", "--smin", "5"], capture_output=True, text=True
    )
    assert r.returncode == 2 and "s_min" in r.stderr and "Traceback" not in r.stderr


def test_run_flags_reach_the_parameters():
    from core.cli import _field_params, _quad_params, build_parser

    flags = ["--no-boundary-slide", "--metric-mean", "logarithmic", "--unfold"]
    args = build_parser().parse_args(["run", "demo:bending-tube", "--quads", "300", "--out", "x", *flags])
    assert _quad_params(args).slide_boundary is False and _quad_params(args).unfold is True
    assert _field_params(args).metric_mean == "logarithmic"
    default = build_parser().parse_args(["run", "demo:bending-tube", "--quads", "300", "--out", "x"])
    assert _quad_params(default).slide_boundary is True and _quad_params(default).unfold is False
    assert _field_params(default).metric_mean == "arithmetic"
