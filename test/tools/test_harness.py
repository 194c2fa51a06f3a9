"""Harness: parameter plumbing (pure) and end-to-end runs of the three nodes."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from invpend_ros.params import files as paramfile
from invpend_ros.tools.harness_parts import evaluate as analysis
from invpend_ros.tools.harness_parts import mcap_io
from invpend_ros.tools.harness_parts import processes
from invpend_ros.tools.harness_parts import recorder as record
from invpend_ros.tools.harness_parts import run_files as report
from invpend_ros.tools.harness_parts import scenario
from invpend_ros.analysis import run_metrics as summary
from invpend_ros.tools.harness_parts import table as run_table

ROOT = Path(__file__).resolve().parents[2]
SINGLE = ROOT / "config" / "single.yaml"


def _scenario(tmp_path, text=None, **kw):
    path = SINGLE
    if text is not None:
        path = tmp_path / "p.yaml"
        path.write_text(text)
    return scenario.Scenario(params_file=path, **kw)


PARAMS = """
/**:
  ros__parameters: {model: single, time_mode: realtime, control_rate: 100.0}
/**/plant:
  ros__parameters: {seed: 2, initial_state: [0.0, 0.1, 0.0, 0.0]}
/**/controller:
  ros__parameters: {Q: [1.0, 10.0, 10.0, 100.0], setpoint: 0.5}
/ns/controller:
  ros__parameters: {setpoint: 0.7}
"""


def test_node_params_merge_wildcards_and_namespace():
    """Wildcard sections first, then the node's own; a namespaced section wins inside it."""
    doc = yaml.safe_load(PARAMS)
    assert paramfile.node_params(doc, "plant") == {"model": "single", "time_mode": "realtime",
                                                   "control_rate": 100.0, "seed": 2,
                                                   "initial_state": [0.0, 0.1, 0.0, 0.0]}
    assert paramfile.node_params(doc, "controller")["setpoint"] == 0.5
    assert paramfile.node_params(doc, "controller", "/ns")["setpoint"] == 0.7
    assert paramfile.node_params(doc, "estimator") == {"model": "single",
                                                       "time_mode": "realtime",
                                                       "control_rate": 100.0}


def test_parse_set():
    """NODE.PARAM=VALUE with YAML values; bad forms are one-line HarnessErrors."""
    assert scenario.parse_set("controller.Q=[1.0,2.0]") == ("controller", "Q", [1.0, 2.0])
    assert scenario.parse_set("plant.seed=3") == ("plant", "seed", 3)
    assert scenario.parse_set("all.time_mode=lockstep") == ("*", "time_mode", "lockstep")
    assert scenario.parse_set("plant.a.b=x") == ("plant", "a.b", "x")
    for bad in ("controller.Q", "Q=1", "monitor.x=1", "plant.x=[1,"):
        with pytest.raises(scenario.HarnessError):
            scenario.parse_set(bad)


def test_overrides_and_yaml(tmp_path):
    """Set time_mode everywhere, use_sim_time in lockstep, seed etc.; type values like the file."""
    sc = _scenario(tmp_path, PARAMS, time_mode="lockstep", seed=7, initial_state=[0, 0.2, 0, 0],
                   sets=["controller.Q=[1,2,3,4]", "plant.seed=9", "*.control_rate=50"],
                   namespace="ns")
    ov = sc.overrides()
    assert ov["plant"] == {"time_mode": "lockstep", "use_sim_time": True, "seed": 9,
                           "observers": 1,
                           "initial_state": [0.0, 0.2, 0.0, 0.0], "control_rate": 50.0}
    assert ov["controller"]["Q"] == [1.0, 2.0, 3.0, 4.0]
    assert all(type(v) is float for v in ov["controller"]["Q"])
    assert ov["estimator"] == {"time_mode": "lockstep", "use_sim_time": True,
                               "control_rate": 50.0}
    doc = yaml.safe_load(scenario.override_yaml(sc))
    assert set(doc) == {"/ns/plant", "/ns/estimator", "/ns/controller"}
    assert doc["/ns/plant"]["ros__parameters"]["seed"] == 9
    assert sc.params()["controller"]["setpoint"] == 0.7
    realtime = _scenario(tmp_path, PARAMS).overrides()
    assert realtime["plant"] == {"time_mode": "realtime", "observers": 1}
    with pytest.raises(scenario.HarnessError):
        _scenario(tmp_path, PARAMS, time_mode="fast").overrides()
    with pytest.raises(scenario.HarnessError):
        _scenario(tmp_path, "[1, 2]").overrides()


def test_last_error_line():
    """The node's ConfigError line beats ERROR logs, which beat exceptions and the last line."""
    text = ("[INFO] [1.0] [controller]: starting\n\x1b[31m[ERROR] [1.1] [controller]: boom"
            "\x1b[0m\n[controller] Q: expected 4 numbers\nbye\n")
    assert processes.last_error_line(text) == "[controller] Q: expected 4 numbers"
    assert processes.last_error_line("[ERROR] [1.1] [plant]: boom\nbye") == \
        "[ERROR] [1.1] [plant]: boom"
    tb = "Traceback (most recent call last):\n  File x\nValueError: bad thing\n"
    assert processes.last_error_line(tb) == "ValueError: bad thing"
    assert processes.last_error_line("a\n\nlast\n\n") == "last"
    assert processes.last_error_line("") == "(no output)"


def test_node_command_falls_back_to_module(monkeypatch):
    """Without an installed package: ``python -m invpend_ros.nodes.start <exe>``."""
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(ROOT / "no-such-prefix"))
    cmd, installed = processes.node_command("plant")
    assert not installed and cmd == [sys.executable, "-m", "invpend_ros.nodes.start", "plant"]


def test_format_report_and_plant_diagnostics():
    """The printed summary names every metric; plant latency is read from its diagnostics."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    d = DiagnosticArray(status=[DiagnosticStatus(
        name="plant: loop", hardware_id="/plant",
        values=[KeyValue(key="latency_p50_us", value="1500"),
                KeyValue(key="latency_p99_us", value="4000"),
                KeyValue(key="failure", value="none")])])
    samples = [record.Sample(1, 1, d)]
    assert analysis.plant_latency(samples, "") == (1.5, 4.0)
    assert analysis.plant_latency(samples, "other") == (None, None)
    assert analysis.plant_failure(samples, "") == ""
    d.status[0].values[2].value = "fell"
    assert analysis.plant_failure(samples, "") == "fell"
    t = np.arange(0, 3.0, 0.01)
    true = np.zeros((t.size, 4))
    s = summary.summarize(t, true, true, np.zeros(t.size), wall_t=t)
    s.update(time_mode="lockstep", missing_steps=0, exit_codes={"plant": 0},
             stop_signals={"plant": "SIGINT"}, force_limit=None)
    s["latency_ms"].update(p50=1.5, p99=4.0, source="plant diagnostics")
    text = report.format_report(s, Path("runs/x"))
    for word in ("stabilised: yes", "settling time: 0.000 s", "peak |θ|", "peak |force|",
                 "RMS estimation error", "1.5 / 4 ms [plant diagnostics]", "real-time factor: 1",
                 "exit codes: plant 0"):
        assert word in text, word


def _harness(*args, timeout=120):
    env = processes.with_package_path(os.environ)
    return subprocess.run([sys.executable, "-m", "invpend_ros.tools.harness", *args],
                          capture_output=True, text=True, timeout=timeout, env=env, cwd=ROOT)


def test_cli_errors_without_ros(tmp_path):
    """Setup errors are one line on stderr with exit 2, no traceback."""
    p = _harness("--params-file", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "o"))
    assert p.returncode == 2 and "not found" in p.stderr and "Traceback" not in p.stderr
    p = _harness("--set", "controller.Q", "--out", str(tmp_path / "o"))
    assert p.returncode == 2 and "NODE.PARAM=VALUE" in p.stderr and "Traceback" not in p.stderr


@pytest.mark.ros
@pytest.mark.slow
def test_lockstep_run_end_to_end(tmp_path):
    """
    A lockstep run on the single config completes, stabilises and writes every artefact.

    10 s, not 5: with config/single.yaml (cart-only LQG + LQI) the cart is still about 0.47 m
    from the setpoint at t = 5 s, which the "stabilised" definition (|x − setpoint| < 0.1 m
    over the final 2 s) rightly refuses.
    """
    out = tmp_path / "run"
    p = _harness("--duration", "10", "--time-mode", "lockstep", "--out", str(out),
                 "--require-stable", "--json")
    assert p.returncode == 0, p.stdout + p.stderr
    s = json.loads(p.stdout)  # stdout carries only the JSON (DDS log lines go to stderr)
    assert s["completed"] and s["stabilised"], s["stabilised_reason"]
    # Lockstep: every step must arrive (RELIABLE, the writers keep 100 samples, 1 s at 100 Hz,
    # for a recorder that falls behind): none may be missing.
    assert s["first_step_t_s"] == 0.0 and s["steps"] == 1001, s["missing_steps"]
    assert s["missing_steps"] == 0
    assert s["exit_codes"] == {"plant": 0, "estimator": 0, "controller": 0}
    # Regression bands, not derived bounds (the seeded lockstep run is deterministic): the
    # start is θ = 0.1 rad (a lower bound holds by construction); the loop must not let it
    # grow to 2×.
    assert s["settling_time_s"] is not None and 0 < s["settling_time_s"] < 8
    assert s["peak_abs_theta_rad"] < 0.2
    assert s["latency_ms"]["p50"] > 0 and s["real_time_factor"] > 0
    assert s["rms_estimation_error"]["cart_position"] < 0.01
    for name in ("run.csv", "run.mcap", "run.png", "summary.json", "overrides.yaml"):
        assert (out / name).stat().st_size > 0, name
    table = run_table.read_csv(out / "run.csv")
    assert table["t"].size == s["steps"] and table["t"][-1] == pytest.approx(10.0)
    assert np.allclose(table["t"], np.round(table["t"] / 0.01) * 0.01)  # on the 100 Hz grid
    assert (np.diff(table["t"]) > 0).all()
    topics = {}
    for topic, _log, _pub, msg in mcap_io.read_mcap(out / "run.mcap"):
        topics[topic] = topics.get(topic, 0) + 1
    assert {"/true_state", "/measurement", "/state_estimate", "/state_covariance", "/force",
            "/diagnostics"} <= set(topics)
    assert topics["/true_state"] >= s["steps"]
    assert (out / "run.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.ros
def test_bad_override_ends_run_with_node_reason(tmp_path):
    """An invalid Q makes the controller exit at once: non-zero exit, its one-line reason."""
    p = _harness("--duration", "5", "--time-mode", "lockstep", "--out", str(tmp_path / "bad"),
                 "--set", "controller.Q=[1.0,2.0]", "--no-plot", timeout=90)
    assert p.returncode == 2, p.stdout + p.stderr
    text = p.stdout + p.stderr
    assert "controller exited early with code" in text
    assert "Q: expected 4 numbers" in text
    assert "Traceback" not in text
    s = json.loads((tmp_path / "bad" / "summary.json").read_text())
    assert not s["completed"] and "Q:" in s["error"]
    assert all(c is not None for c in s["exit_codes"].values())
