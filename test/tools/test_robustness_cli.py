"""The ``robustness`` executable: JSON keys, table, plots, one-line errors with exit code 2."""

import json
import os
import subprocess
import sys

import pytest

from invpend_ros.tools.robustness import main
from invpend_ros.tools.harness_parts.processes import with_package_path

KEYS = {"model", "measured", "time_mode", "design_delay_s", "spectral_radius", "gain_margin",
        "phase_margin_deg", "delay_margin_s", "sensitivity_peak",
        "complementary_sensitivity_peak", "fundamental_sensitivity_bound", "sensor_sets"}
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SINGLE, DOUBLE = (os.path.join(ROOT, "config", f"{n}.yaml") for n in ("single", "double"))


def _run(capsys, *argv):
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_json_has_exactly_the_issue_keys(capsys):
    rc, out, _ = _run(capsys, "--params-file", SINGLE, "--json")
    assert rc == 0
    rep = json.loads(out)
    assert set(rep) == KEYS
    assert rep["model"] == "single" and rep["measured"] == ["cart_position"]
    assert rep["time_mode"] == "realtime" and rep["design_delay_s"] == 0.0
    assert rep["fundamental_sensitivity_bound"] == pytest.approx(23.6, rel=0.02)
    lo, hi = rep["gain_margin"]
    assert lo < 1.0 < hi and rep["spectral_radius"] < 1.0
    assert [s["measured"] for s in rep["sensor_sets"]] == [
        ["cart_position"], ["cart_position", "pole1_angle"],
        ["cart_position", "pole1_angle", "cart_velocity", "pole1_velocity"]]
    assert [set(s) for s in rep["sensor_sets"]] == [
        {"measured", "fundamental_sensitivity_bound"}] * 3


def test_design_delay_follows_actuation(tmp_path, capsys):
    cfg = tmp_path / "delayed.yaml"
    text = open(os.path.join(ROOT, "config/single_full_state.yaml"), encoding="utf-8").read()
    cfg.write_text(text.replace("    time_mode: realtime\n",
                                "    time_mode: realtime\n    actuation: next_tick\n"
                                "    actuation_delay: 0.004\n"))
    rc, out, _ = _run(capsys, "--params-file", str(cfg), "--json")
    assert rc == 0 and json.loads(out)["design_delay_s"] == pytest.approx(0.014)
    rc, out, _ = _run(capsys, "--params-file", str(cfg), "--json", "--time-mode", "lockstep")
    rep = json.loads(out)
    assert rep["time_mode"] == "lockstep" and rep["design_delay_s"] == pytest.approx(0.004)


def test_table_and_plots(tmp_path, capsys):
    rc, out, err = _run(capsys, "--params-file", DOUBLE, "--out", str(tmp_path))
    assert rc == 0
    assert "gain margin" in out and "delay margin" in out and "Ms = max|S|" in out
    for name in ("nyquist.png", "sensitivity.png"):
        with open(tmp_path / name, "rb") as fh:
            assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    assert "wrote" in err


@pytest.mark.parametrize("argv, message", [
    (["--params-file", "missing.yaml"], "--params-file: cannot read"),
    (["--params-file", SINGLE, "--time-mode", "sim"], "--time-mode"),
    ([], "--params-file"),
])
def test_bad_arguments_one_line_exit_2(capsys, argv, message):
    rc, out, err = _run(capsys, *argv)
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and message in err


def test_bad_config_one_line_exit_2_without_traceback(tmp_path):
    cfg = tmp_path / "bad.yaml"
    text = open(SINGLE, encoding="utf-8").read()
    cfg.write_text(text.replace("    Q: [1.0, 10.0, 10.0, 100.0]",
                                "    Q: [1.0, -10.0, 10.0, 100.0]"))
    env = with_package_path(os.environ)
    proc = subprocess.run([sys.executable, "-m", "invpend_ros.tools.robustness",
                           "--params-file", str(cfg)], capture_output=True, text=True,
                          env=env, cwd=ROOT, timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.startswith("robustness: Q: must be positive semidefinite")
    assert proc.stderr.count("\n") == 1


def _with_plant_line(tmp_path, line):
    cfg = tmp_path / "truth.yaml"
    text = open(SINGLE, encoding="utf-8").read()
    cfg.write_text(text.replace("    physics_rate: 400.0\n", f"    physics_rate: 400.0\n{line}\n"))
    return str(cfg)


@pytest.mark.parametrize("line, stable", [
    ("    actuation_delay: 0.01", False),      # a period the design does not know (ρ 1.008)
    ("    link_masses: [0.9]", False),         # issue 10: falls at 11.5 s
    ("    link_masses: [1.1]", True),          # issue 10: up, not settled after the run
])
def test_plant_section_is_the_truth(tmp_path, capsys, line, stable):
    rc, out, _ = _run(capsys, "--params-file", _with_plant_line(tmp_path, line), "--json")
    rep = json.loads(out)
    assert rc == 0 and rep["design_delay_s"] == 0.0
    assert (rep["spectral_radius"] < 1.0) == stable
    rc, out, _ = _run(capsys, "--params-file", _with_plant_line(tmp_path, line))
    assert "the plant differs from what the estimator and controller believe: " + \
        line.split(":")[0].strip() in out


@pytest.mark.parametrize("g", [0.995, 1.25])
def test_plant_actuator_gain_scales_the_true_gain_margin(tmp_path, capsys, g):
    """A plant-only actuator_gain g is analysed: the true loop's margins are the design's / g.

    single.yaml's design tolerates gains 0.986…1.007 (README): 0.995 stays stable, 1.25 does not
    (an unstable loop has no margins: factors 1, 1).
    """
    rc, out, _ = _run(capsys, "--params-file", SINGLE, "--json")
    lo, hi = json.loads(out)["gain_margin"]
    cfg = _with_plant_line(tmp_path, f"    actuator_gain: {g}")
    rc, out, _ = _run(capsys, "--params-file", cfg, "--json")
    rep = json.loads(out)
    stable = lo < g < hi
    assert rc == 0 and (rep["spectral_radius"] < 1.0) == stable
    assert rep["gain_margin"] == (pytest.approx([lo / g, hi / g], rel=1e-6) if stable
                                  else [1.0, 1.0])
    rc, out, _ = _run(capsys, "--params-file", cfg)
    assert "believe: actuator_gain" in out


def test_law_mpc_reports_the_unconstrained_margins_with_a_note(capsys):
    """config/single_mpc.yaml: the LQI's margins (the same as law lqr), and a note saying so."""
    mpc = os.path.join(ROOT, 'config', 'single_mpc.yaml')
    assert main(['--params-file', mpc]) == 0
    text = capsys.readouterr().out
    assert 'law mpc: these are the margins of its unconstrained law' in text
    lines = [line for line in text.splitlines() if line.startswith('  ')]
    assert main(['--params-file', mpc, '--json']) == 0
    assert 'law mpc' not in capsys.readouterr().out             # the JSON keys stay as they are
    assert lines and all('law' not in line for line in lines)
