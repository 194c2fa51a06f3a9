"""The ``roa`` tool: JSON summary, PNG and params file; progress lines without a terminal."""

import io
import json
from pathlib import Path

from invpend_ros.tools import roa as cli


def test_cli_json_png_and_params_file(tmp_path, capsys):
    params = tmp_path / "p.yaml"
    params.write_text("/**:\n  ros__parameters:\n    model: double\n    control_rate: 100.0\n"
                      "/**/controller:\n  ros__parameters:\n    integral: lqi\n"
                      "    force_limit: 30.0\n/**/plant:\n  ros__parameters:\n"
                      "    physics_rate: 100.0\n    fall_angle: 1.0\n")
    out = tmp_path / "roa.png"
    assert cli.main(["--params-file", str(params), "--grid", "9", "--horizon", "2",
                     "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["model"] == "double" and summary["integral"] == "lqi"
    assert summary["force_limit"] == 30.0 and summary["fall_angle"] == 1.0
    assert summary["grid"] == [9, 9] and 0.0 < summary["stabilised_fraction"] < 1.0
    assert set(summary["largest_angle"]) == {"symmetric", "antisymmetric"}
    assert out.stat().st_size > 10000


def test_progress_lines_without_a_terminal():
    stream = io.StringIO()
    bar = cli.ProgressBar(stream)
    for done in range(0, 101, 5):
        bar(done, 100)
    lines = stream.getvalue().splitlines()
    assert lines[0].startswith("roa: 0%") and lines[-1] == "roa: 100% (100/100)"
    assert len(lines) == 11


def test_both_laws_under_the_same_limits(tmp_path, capsys):
    """``--law both``: the saturated LQR and the MPC side by side, their area ratio."""
    cfg = Path(__file__).resolve().parents[2] / "config" / "single_mpc.yaml"
    out = tmp_path / "roa.png"
    assert cli.main(["--params-file", str(cfg), "--grid", "3", "--horizon", "0.5",
                     "--span", "0.02", "0.05", "--law", "both", "--out", str(out)]) == 0
    summary = json.loads(capsys.readouterr().out)
    lqr, mpc = summary["lqr"], summary["mpc"]
    assert lqr["law"] == "lqr" and mpc["law"] == "mpc"
    assert lqr["force_limit"] == mpc["force_limit"] == 20.0
    assert lqr["track_limit"] == mpc["track_limit"] == 0.5
    assert summary["area_mpc_over_lqr"] == mpc["stabilised_fraction"] / lqr["stabilised_fraction"]
    assert out.stat().st_size > 10000
