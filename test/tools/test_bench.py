"""Smoke test of the one-command benchmark: every section is there with finite numbers.

Runs ``bench --smoke`` (one short row per section and mode, a minute or two); no thresholds:
the machine is shared and the numbers of so short a run mean nothing.
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _numbers(obj, path=''):
    if isinstance(obj, bool):
        return
    if isinstance(obj, (int, float)):
        yield path, obj
    elif isinstance(obj, dict):
        for k, v in obj.items():
            yield from _numbers(v, f'{path}.{k}')
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _numbers(v, f'{path}[{i}]')


@pytest.mark.ros
@pytest.mark.slow
def test_bench_smoke(tmp_path):
    out = tmp_path / 'bench.json'
    proc = subprocess.run([sys.executable, '-m', 'invpend_ros.bench.run', '--smoke',
                           '--json', str(out)], cwd=ROOT, capture_output=True, text=True,
                          timeout=480, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(out.read_text())
    for section in ('machine', 'floor', 'realtime', 'lockstep', 'profile', 'params', 'core',
                    'robustness', 'mpc', 'soak',
                    'goals'):
        assert section in result, section
    assert 'error' not in result['floor'], result['floor']
    hop = result['floor']['500']['one_hop_us']
    closed = result['floor']['closed_loop']
    rts = {r['processes']: r for r in result['realtime']}
    lss = {r['processes']: r for r in result['lockstep']}
    assert len(result['realtime']) == len(result['lockstep']) == 2   # one row per mode
    assert set(rts) == set(lss) == {'three', 'composed'}
    required = [hop['p50'], hop['p99'], closed['round_trips_per_s'],
                result['core']['step'][0]['ours']['p50_us'],
                result['core']['batch'][0]['state_steps_per_s']]
    for mode, cpu_keys in (('three', ('plant', 'estimator', 'controller')), ('composed',
                                                                             ('loop',))):
        rt, ls = rts[mode], lss[mode]
        assert rt['error'] is None and ls['error'] is None, (mode, rt['error'], ls['error'])
        required += [rt['latency_us']['p50'], rt['latency_us']['p99'], rt['latency_us']['max'],
                     rt['no_fresh_force_share'], ls['real_time_factor']]
        required += [rt['cpu_percent'][k] for k in cpu_keys]
    assert lss['composed']['rtf_over_three_processes'] is not None
    (prof,) = result['profile']
    assert prof['error'] is None, prof['error']
    loop = [p for p in prof['profiles'] if p['process'] == 'loop']
    assert loop and loop[0]['steps'] > 0, prof['profiles']
    required += [loop[0]['window_us_per_step'], loop[0]['us_per_step']['publish'],
                 result['publish_check']['get_subscription_count_us']]
    (params,) = result['params']
    assert params['error'] is None and params['calls'] == 3, params
    required += [params['latency_ms'][k]['p50'] for k in ('get', 'set_same', 'set_new')]
    rob = result['robustness']
    required += [r['cli']['wall_s'] for r in rob['robustness']]
    required += [r['samples_per_s'] for r in rob['campaign']['rows']]
    (solve,) = result['mpc']['solve']
    assert [r['law'] for r in result['mpc']['realtime']] == ['lqr', 'mpc']
    assert all(r['error'] is None for r in result['mpc']['realtime']), result['mpc']['realtime']
    required += [solve['mpc_us']['p99'], solve['lqr_us']['p99'],
                 result['mpc']['realtime'][1]['latency_us']['p99']]
    assert all(isinstance(v, (int, float)) and math.isfinite(v) for v in required), required
    for path, v in _numbers(result):
        assert math.isfinite(v), path   # JSON has no NaN/inf: missing values are null
    assert '### Realtime loop' in proc.stdout and '### Lockstep' in proc.stdout
    assert '### Robustness and campaigns' in proc.stdout
    assert '### Where a lockstep step goes' in proc.stdout
    assert '### Parameter set latency' in proc.stdout
    assert '### Law mpc' in proc.stdout
    soak = result['soak']   # issue 19: a row with the memory of every process
    assert soak['error'] is None and soak['missing_steps'] == 0, soak
    assert all(soak['rss'][n] for n in ('plant', 'estimator', 'controller', 'harness')), soak
    assert '### Soak' in proc.stdout
