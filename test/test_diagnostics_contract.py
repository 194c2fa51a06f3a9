"""Diagnostics contract: every key read in invpend_ros/ is one that its producer writes.

Statically, the consumers (monitor view, harness, bench) are scanned for the keys they read
from a node's status (``values.get("failure")``, ``plant["latency_max_us"]``,
``ifc.SATURATION_SHARE``…); each must be in that node's tuple of
:data:`invpend_ros.interface.DIAGNOSTICS_KEYS`.  Live, one lockstep run checks that every node
publishes exactly its tuple.
"""

import ast
from pathlib import Path
import re
import signal

from invpend_ros import interface as ifc
from invpend_ros.monitor_view import WATCH_KEYS
from invpend_ros.params import for_node
from loop_util import LoopRun
from nodes_util import CONFIG, lockstep_layer
import pytest

ROOT = Path(__file__).resolve().parents[1] / 'invpend_ros'
CONSUMERS = ('monitor_view.py', 'tools/analysis.py', 'bench/loops.py')
PRODUCER_HINTS = (('plant', r'plant|\bpv\b'), ('controller', r'controller|\bctrl\b'),
                  ('estimator', r'estimator'))
#: The harness reads node parameters from dicts named like the node: those keys are not
#: diagnostics reads (a name that is both, e.g. the controller's force_limit, passes either way).
PARAMETERS = {n: {p.name for p in for_node(n)} for n in ifc.DIAGNOSTICS_KEYS}
KEY_CONSTANTS = {getattr(ifc, n): n for n in dir(ifc) if n.isupper()
                 and isinstance(getattr(ifc, n), str)}


def _producer(text):
    for node, pattern in PRODUCER_HINTS:
        if re.search(pattern, text):
            return node
    return None


def _key(node):
    """Return the key an expression names: a string literal or an ``ifc.NAME`` constant."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
            and node.value.id == 'ifc':
        return getattr(ifc, node.attr)
    return None


def _reads(path):
    """List (producer, key, line) for every key read from a node's status in ``path``."""
    tree = ast.parse(path.read_text())
    out = []
    for func in ast.walk(tree):
        if not isinstance(func, (ast.FunctionDef, ast.Module)):
            continue
        for node in ast.walk(func):
            if isinstance(node, ast.Subscript) and isinstance(node.ctx, ast.Load):
                receiver, key = node.value, _key(node.slice)
            elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) \
                    and node.func.attr == 'get' and node.args:
                receiver, key = node.func.value, _key(node.args[0])
            elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                    and node.func.id == '_val' and len(node.args) == 2:
                receiver, key = node.args[0], _key(node.args[1])
            else:
                continue
            args = func.args.args if isinstance(func, ast.FunctionDef) else []
            context = ' '.join([ast.unparse(receiver), getattr(func, 'name', '')]
                               + [a.arg for a in args])
            producer = _producer(context)
            if key is not None and producer is not None and key not in ifc.DIAGNOSTICS_KEYS \
                    and key not in PARAMETERS[producer]:
                out.append((producer, key, node.lineno))
    return out


def test_consumers_read_only_keys_their_producer_writes():
    reads = [(c, *r) for c in CONSUMERS for r in _reads(ROOT / c)]
    assert {r[0] for r in reads} == set(CONSUMERS), reads   # the scan finds reads in each
    unknown = [r for r in reads if r[2] not in ifc.DIAGNOSTICS_KEYS[r[1]]]
    assert not unknown, f'read but not written (file, producer, key, line): {unknown}'


def test_the_scan_finds_a_key_nobody_writes(tmp_path):
    old = tmp_path / 'view.py'
    old.write_text('def at_limit(force, controller):\n'
                   '    values = controller.values if controller else {}\n'
                   '    return values.get("at_limit", "")\n')
    assert _reads(old) == [('controller', 'at_limit', 3)]


def test_substring_and_constant_reads():
    """The harness finds the plant latency by substring; the monitor lists plant keys."""
    for q in ('p50', 'p99'):
        assert any('latency' in k and q in k for k in ifc.PLANT_KEYS), q
    assert set(WATCH_KEYS) <= set(ifc.PLANT_KEYS)
    named = set(KEY_CONSTANTS) - set(ifc.TOPICS) - set(ifc.TIME_MODES) - {ifc.FORCE_FRAME}
    written = set().union(*ifc.DIAGNOSTICS_KEYS.values())
    assert named <= written, named - written


@pytest.mark.ros
def test_every_node_publishes_exactly_its_keys(tmp_path):
    run = LoopRun([CONFIG / 'single.yaml', lockstep_layer(tmp_path)], tmp_path, 'lockstep')
    try:
        run.wait_started()
        for node in ifc.DIAGNOSTICS_KEYS:
            assert run.wait_diag(node, lambda *e: True, timeout=15.0, after=0.0), node
    finally:
        codes = run.stop(signal.SIGINT)
    for node, keys in ifc.DIAGNOSTICS_KEYS.items():
        assert list(run.diag[node][2]) == list(keys), node
    assert all(code == 0 for code, _ in codes.values()), codes
