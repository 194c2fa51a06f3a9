"""The ``campaign`` CLI: bad input, Dask local and external clusters, replay through the nodes."""

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from invpend_ros.analysis import monte_carlo as cs
from invpend_ros.analysis.monte_carlo import truth_from_params
from invpend_ros.assembly.designed_loop import build_belief
from invpend_ros.tools import campaign
from invpend_ros.tools.harness_parts import table as table_io
from invpend_ros.tools.harness_parts.processes import with_package_path
from invpend_ros.tools.harness import Scenario

ROOT = Path(__file__).resolve().parents[2]
SINGLE = ROOT / "config" / "single.yaml"
KEYS = {"samples", "success_rate", "ci95", "scheduler", "workers", "trajectories_per_s",
        "cases", "nodes_check"}
SMALL = ["--params-file", str(SINGLE), "--time-mode", "lockstep", "--duration", "3",
         "--vary", "link_masses=10%", "--vary", "cart_mass=4.0..6.0", "--samples", "6",
         "--seed", "11", "--json"]


def _env():
    return with_package_path(os.environ)


def _campaign(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "invpend_ros.tools.campaign", *args],
                          capture_output=True, text=True, timeout=timeout, env=_env(), cwd=ROOT)


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _direct(doc):
    """Verdicts of the report's cases computed without Dask."""
    sc = Scenario(params_file=SINGLE, time_mode="lockstep")
    p = sc.params()
    belief = build_belief(p["estimator"], p["controller"], 300)
    return cs.simulate_cases(belief, p["plant"], [c["plant"] for c in doc["cases"]], 300)


@pytest.mark.parametrize("args, message", [
    (["--vary", "masses=20%"], "--vary 'masses=20%': unknown NAME 'masses'"),
    (["--vary", "link_masses=20"], "bad SPEC '20'"),
    (["--samples", "0"], "--samples: must be >= 1"),
    (["--nodes", "-1"], "--nodes: must be >= 0"),
    (["--samples", "many"], "argument --samples: invalid int value: 'many'"),
    (["--workers", "0"], "--workers: must be >= 1"),
    (["--params-file", "/nonexistent.yaml"], "not found"),
    (["--vary", "cart_mass=-2..-1"], "configuration: cart_mass: must be positive"),
    (["--nodes", "1", "--time-mode", "realtime"], "--nodes: replay is deterministic in"),
])
def test_bad_input_is_one_line_and_exit_2(args, message):
    """Unknown NAME, bad SPEC, a refused configuration: one line on stderr, exit 2."""
    p = _campaign("--samples", "2", *args) if "--samples" not in args else _campaign(*args)
    assert p.returncode == 2, p.stdout + p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("campaign: ") and message in lines[0], \
        p.stderr


def test_a_silent_scheduler_is_one_line_and_exit_2():
    """Nothing listens on the port: one line naming --scheduler, exit 2, inside the timeout."""
    assert campaign.CONNECT_TIMEOUT_S < 10
    address = f"tcp://127.0.0.1:{_free_port()}"
    p = _campaign("--samples", "2", "--scheduler", address, timeout=60)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"campaign: --scheduler {address}: no answer")


def test_local_cluster_run_writes_the_report(tmp_path, capsys):
    """A LocalCluster of 2 workers: keys as specified, verdicts as without Dask, files."""
    code = campaign.main([*SMALL, "--workers", "2", "--out", str(tmp_path)])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc) == KEYS
    assert doc["samples"] == 6 and doc["workers"] == 2 and doc["scheduler"] == "local"
    assert doc["nodes_check"] == {"replayed": 0, "agree": 0}
    assert set(doc["cases"][0]) == {"plant", "stabilised", "fell"}
    assert set(doc["cases"][0]["plant"]) == {"link_masses", "cart_mass", "seed"}
    assert [{k: c[k] for k in ("stabilised", "fell")} for c in doc["cases"]] == _direct(doc)
    k = sum(c["stabilised"] for c in doc["cases"])
    assert doc["success_rate"] == k / 6 and doc["ci95"][0] <= k / 6 <= doc["ci95"][1]
    assert json.loads((tmp_path / "campaign.json").read_text())["cases"] == doc["cases"]
    rows = (tmp_path / "cases.csv").read_text().splitlines()
    assert rows[0] == "link_masses[0],cart_mass,seed,stabilised,fell" and len(rows) == 7
    assert (tmp_path / "success.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_progress_bar_counts_tasks(capsys):
    """The bar rewrites one stderr line per finished task and ends the line at the last."""
    campaign._progress(1, 4)
    campaign._progress(4, 4)
    err = capsys.readouterr().err
    assert err.startswith("\rcampaign [") and "1/4 tasks" in err and err.endswith("4/4 tasks\n")


def test_wilson_interval_against_a_textbook_value():
    """Eight of ten: the Wilson 95 % interval worked by hand is [0.4902, 0.9433]."""
    lo, hi = campaign.wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)


@pytest.fixture
def dask_cluster():
    """Start a ``dask scheduler`` and one ``dask worker`` process on a free loopback port."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = str(Path(sys.executable).with_name("dask"))
    common = dict(env=_env(), cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    sched = subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                              "--no-dashboard"], **common)
    worker = subprocess.Popen([dask, "worker", address, "--nworkers", "1", "--nthreads", "1",
                               "--no-dashboard", "--host", "127.0.0.1"], **common)
    try:
        from distributed import Client
        with Client(address, timeout="60s") as client:
            client.wait_for_workers(1, timeout=60)
        yield address
    finally:
        for proc in (worker, sched):
            proc.terminate()
        for proc in (worker, sched):
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def test_external_scheduler_and_worker_processes(dask_cluster):
    """``--scheduler`` uses the running cluster: its one worker, the same verdicts."""
    p = _campaign(*SMALL, "--scheduler", dask_cluster)
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert doc["scheduler"] == dask_cluster and doc["workers"] == 1
    assert [{k: c[k] for k in ("stabilised", "fell")} for c in doc["cases"]] == _direct(doc)


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize("params, vary", [
    (SINGLE, ["link_masses=0.6..1.3"]),
    (SINGLE.with_name("single_full_state.yaml"), ["actuator_gain=0.3..1.5",
                                                  "actuation_delay=0.0..0.3"])])
def test_replay_through_the_nodes_agrees(tmp_path, params, vary):
    """Three samples through the real nodes in lockstep: same verdicts, same trajectories.

    The actuator (plant-only gain and delay, spanning the margins 0.49 and 172 ms) too.
    """
    from support.nodes import fresh_namespace
    args = campaign.build_parser().parse_args(
        ["--params-file", str(params), "--time-mode", "lockstep", "--duration", "4",
         *[a for v in vary for a in ("--vary", v)], "--samples", "3", "--seed", "5",
         "--nodes", "3", "--compose", "--out", str(tmp_path)])
    plan = campaign.make_plan(args)
    truths = [truth_from_params(plan.params["plant"], c) for c in plan.cases]
    batch = cs.simulate(plan.belief, truths, plan.steps)
    verdicts = cs.verdicts(batch, plan.belief, truths)
    check = campaign.replay(plan, args, verdicts, lambda _m: None, fresh_namespace())
    assert check["replayed"] == 3 and check["agree"] == 3, (check, verdicts)
    for i, run in enumerate(check["runs"]):
        table = table_io.read_csv(Path(run["out"]) / "run.csv")
        k = np.round(table["t"] / 0.01).astype(int)
        true = table_io.state_block(table, "true")
        assert len(k) > 0.8 * (plan.steps + 1), "too many steps lost by the recorder"
        assert np.abs(true - batch.x[k, i]).max() < 1e-9, i


def _single_with(tmp_path, name, shared):
    """config/single.yaml with ``shared`` added to its ``/**`` section."""
    import yaml

    data = yaml.safe_load(SINGLE.read_text())
    data["/**"]["ros__parameters"].update(shared)
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def test_a_known_delay_is_designed_for_and_an_unknown_one_fails(tmp_path, capsys):
    """--vary actuation_delay around 2T: known in /** the loop balances, plant-only it falls.

    single.yaml's delay margin is below one period (robustness: 7.8 ms), so 2T unknown is
    far outside it; designed for (the belief's actuation_delay = 2T) it is the nominal loop.
    """
    vary = ["--time-mode", "lockstep", "--vary", "actuation_delay=0.018..0.022",
            "--samples", "12", "--seed", "3", "--workers", "1", "--json"]
    rates = {}
    for name, shared in (("known", {"actuation_delay": 0.02}), ("unknown", {})):
        path = _single_with(tmp_path, f"{name}.yaml", shared)
        assert campaign.main(["--params-file", str(path), *vary]) == 0
        doc = json.loads(capsys.readouterr().out)
        delays = [c["plant"]["actuation_delay"] for c in doc["cases"]]
        assert all(0.018 <= d <= 0.022 for d in delays)
        rates[name] = (doc["success_rate"], sum(c["fell"] for c in doc["cases"]))
    assert rates["known"][0] >= 0.9 and rates["known"][1] == 0, rates
    assert rates["unknown"] == (0.0, 12), rates
