"""The loop split across two network namespaces ("hosts") joined by a delayed veth link.

The plant and the harness's recorder run in one namespace, the estimator and the controller in
the other (:mod:`invpend_ros.tools.netns`); DDS discovers over the link (SUBNET range, UDPv4),
and every sample crosses it with the added one-way delay.  Needs root and iproute2: skipped,
with the reason, where namespaces cannot be made (a failure under ``INVPEND_NO_SKIP``).
"""

import os
import subprocess

from conftest import require
from invpend_ros.tools.netns_parts import link as netns_link
from invpend_ros.tools.netns_parts import sweep
from invpend_ros.tools.harness_parts import table as run_table
import numpy as np
import pytest

from support.nodes import CONFIG

DELAY_MS = 2.0


def namespaces():
    p = subprocess.run(['ip', 'netns', 'list'], capture_output=True, text=True)
    return {line.split()[0] for line in p.stdout.splitlines() if line.strip()}


@pytest.fixture(scope='module')
def available():
    reason = netns_link.unavailable()
    require(not reason, reason)


def test_tolerance_bookkeeping():
    """Pure: a delay is tolerated only if every run at it and below balanced."""
    rows = [{'config': 'c', 'delay_ms': d, 'verdict': v, 'settling_time_s': 1.0,
             'peak_abs_theta_rad': 0.1, 'latency_p50_ms': 2.0 * d, 'latency_p99_ms': 3.0 * d}
            for d, v in ((0, 'balanced'), (2, 'balanced'), (2, 'balanced'), (5, 'balanced'),
                         (5, 'fell'), (10, 'balanced'))]
    assert sweep.tolerated(rows) == 2
    assert sweep.tolerated(rows[4:5]) is None
    g = sweep.grouped(rows)
    assert [(r['delay_ms'], r['balanced'], r['runs'], r['failures']) for r in g] == [
        (0, 1, 1, []), (2, 2, 2, []), (5, 1, 2, ['fell']), (10, 1, 1, [])]
    assert '1/2 balanced (fell)' in sweep.format_table(g)
    assert sweep.verdict({'completed': True, 'fell': False, 'stabilised': False}) == 'unsettled'
    assert sweep.verdict({'completed': False}) == 'error'


@pytest.mark.usefixtures('available')
def test_link_is_removed_even_when_the_run_fails():
    before = namespaces()
    with pytest.raises(RuntimeError, match='boom'):
        with netns_link.SplitLink(1.0) as link:
            made = namespaces() - before
            assert {link.plant_ns, link.control_ns} <= made
            raise RuntimeError('boom')
    assert namespaces() == before


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.wallclock
@pytest.mark.usefixtures('available')
def test_split_loop_balances_across_a_delayed_link(tmp_path):
    """Realtime single_full_state.yaml, 8 s, 2 ms each way: up, and the round trip shows it.

    The nodes run at ``nice -10`` (as in the sweep of docs/deployment.md) so that other jobs
    on a shared machine add less delay of their own.  Not double.yaml: its realtime loop
    tolerates 5 ms each way on an idle link, but on this shared 2-core machine the load adds
    enough that about one run in six started to diverge; the single pendulum with every state
    measured stood 80 ms (docs/deployment.md).
    """
    before = namespaces()
    s = sweep.run_split(CONFIG / 'single_full_state.yaml', DELAY_MS, 8.0, tmp_path / 'run',
                        domain_id=int(os.environ['ROS_DOMAIN_ID']), nice=-10)
    assert namespaces() == before, 'namespaces left behind'
    assert s['completed'], (s.get('error'), (tmp_path / 'run' / 'harness.stderr.log').read_text()
                            [-3000:] if (tmp_path / 'run' / 'harness.stderr.log').exists()
                            else '')
    table = run_table.read_csv(tmp_path / 'run' / 'run.csv')
    th = table['true_pole1_angle']
    late = table['t'] >= table['t'][-1] - 2.0
    assert not s['fell'], s['stabilised_reason']
    assert np.abs(th[late]).max() < 0.05          # measured 0.004-0.013 over 6-8 s
    assert np.abs(table['true_cart_position'][late]).max() < 0.5   # centring: 0.2-0.3 m
    lat = s['latency_ms']
    print(f"\nsplit loop, {DELAY_MS:g} ms each way ({s['link']['backend']}): latency p50 "
          f"{lat['p50']:.2f} ms, p99 {lat['p99']:.2f} ms; settled at {s['settling_time_s']} s")
    # sensor-to-actuation latency on the plant's clock: at least the round trip 2 × 2 ms
    assert lat['p50'] >= 2 * DELAY_MS, lat
    assert s['link']['plant'].endswith(netns_link.PLANT_ADDR)
